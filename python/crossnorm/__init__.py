"""crossnorm: where off-policy TD(0) diverges, and why feature normalization fixes it.

The linear toolkit of the crossnorm Rust crate, from Python: build a policy-evaluation
problem from NumPy arrays (or Baird's counterexample, an MDP file, a problem.json), sweep
the (alpha, beta) recentering mixtures m = alpha E[phi] + beta E[phi'] and get ln V-bar,
growth rates and verdicts as NumPy arrays, equal bit for bit to the CLI's files::

    import numpy as np, crossnorm as cn
    p = cn.Problem(weights=d, phi=Phi, next_phi=Phi_next, reward=r, theta0=theta0, gamma=0.99)
    res = cn.phase_diagram(p, alpha=np.linspace(-1, 2, 201), beta=np.linspace(-1, 2, 201))
    res.ln_v, res.rate, res.verdict, res.summary
    cn.plot.heatmap(res)          # with Matplotlib installed
"""
from ._crossnorm import (
    CONVERGES,
    DIVERGES,
    MARGINAL,
    PhaseDiagram,
    PointResult,
    Problem,
    StressResult,
    __version__,
    baird,
    growth_rate,
    phase_diagram,
    random_baird,
    sampled,
    solve,
    stress,
)
from . import plot

__all__ = [
    "CONVERGES",
    "DIVERGES",
    "MARGINAL",
    "PhaseDiagram",
    "PointResult",
    "Problem",
    "StressResult",
    "__version__",
    "baird",
    "growth_rate",
    "phase_diagram",
    "plot",
    "random_baird",
    "sampled",
    "solve",
    "stress",
]
