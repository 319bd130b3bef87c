"""Type stubs of the compiled part of crossnorm (crossnorm._crossnorm)."""
from os import PathLike
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

#: Codes of ``PhaseDiagram.verdict`` (and of a tile's pixels.npy).
CONVERGES: int  # 0
DIVERGES: int  # 1
MARGINAL: int  # 2

# Aliases of the stubs only (private: not names of the module).
_ArrayLike = npt.ArrayLike
_Axis = Union[str, npt.ArrayLike]
_Path = Union[str, PathLike]

class Problem:
    """A policy-evaluation problem in reduced form: rows with weights d (sum 1), features
    phi (n x k), expected next features next_phi (n x k), rewards (n), discount gamma and
    start vector theta0 (k). Validated as the CLI validates a problem.json; a bad array
    raises ValueError naming the field and the value."""

    def __init__(
        self,
        *,
        weights: _ArrayLike,
        phi: _ArrayLike,
        next_phi: _ArrayLike,
        reward: _ArrayLike,
        theta0: _ArrayLike,
        gamma: float = 0.99,
        name: str = "custom",
    ) -> None: ...
    @staticmethod
    def from_mdp(path: _Path) -> "Problem":
        """A tabular MDP file (the format of mdps/*.json)."""
    @staticmethod
    def load(path: _Path) -> "Problem":
        """A problem.json (or an MDP file), as the CLI's --problem FILE reads it."""
    def save(self, path: _Path) -> None:
        """Write problem.json atomically; load() reads back the same doubles."""
    def moments(self) -> Dict[str, Any]:
        """mu, mu_next, C, X, b (arrays) and rbar (float)."""
    @property
    def name(self) -> str: ...
    @property
    def gamma(self) -> float: ...
    @property
    def k(self) -> int: ...
    @property
    def n(self) -> Optional[int]: ...
    @property
    def theta0(self) -> npt.NDArray[np.float64]: ...
    @property
    def weights(self) -> Optional[npt.NDArray[np.float64]]: ...
    @property
    def phi(self) -> Optional[npt.NDArray[np.float64]]: ...
    @property
    def next_phi(self) -> Optional[npt.NDArray[np.float64]]: ...
    @property
    def reward(self) -> Optional[npt.NDArray[np.float64]]: ...
    @property
    def eval_phi(self) -> npt.NDArray[np.float64]: ...
    @property
    def eval_weights(self) -> npt.NDArray[np.float64]: ...

class PhaseDiagram:
    """Arrays of shape [len(beta), len(alpha)] (rows beta ascending, columns alpha
    ascending, as the CLI's grid.npy) and the CLI's summary."""

    alpha: npt.NDArray[np.float64]
    beta: npt.NDArray[np.float64]
    ln_v: npt.NDArray[np.float64]
    rate: npt.NDArray[np.float64]
    raw_rate: npt.NDArray[np.float64]
    pixel_floor: npt.NDArray[np.float64]
    verdict: npt.NDArray[np.int8]
    """CONVERGES 0, DIVERGES 1, MARGINAL 2."""
    floor: float
    vmax: float
    """Top of the heatmap's colour scale: the vmax given, else ln V-bar at theta0 + 30."""
    summary: Dict[str, Any]
    problem: Problem
    lambda_star: Optional[npt.NDArray[np.float64]]
    contraction: Optional[npt.NDArray[np.bool_]]
    def colour_range(self, vmax: Optional[float] = None) -> Tuple[float, float]:
        """The CLI heatmap's colour range (lo, hi), capped at vmax (None: no cap);
        colour_range(res.vmax) is heatmap.png's."""

class PointResult:
    alpha: float
    beta: float
    ln_v: float
    rate: float
    raw_rate: float
    floor: float
    verdict: str
    theta: Optional[npt.NDArray[np.float64]]

class StressResult:
    rates: Dict[str, npt.NDArray[np.float64]]
    points: List[str]
    point_values: npt.NDArray[np.float64]
    summary: Dict[str, Any]
    lambda_star: Optional[Dict[str, npt.NDArray[np.float64]]]
    counterexamples: List[Dict[str, Any]]

def baird() -> Problem:
    """Baird's counterexample: 7 states, 8 features, gamma 0.99."""

def random_baird(k: int = 8, dist: str = "gaussian", seed: int = 0) -> Problem:
    """Baird's MDP with k seeded random features per state (uniform, gaussian or relu)."""

# A parameter of phase_diagram: one number, or an axis (a range string
# "LO:HI:COUNT" / "log:LO:HI:COUNT", or a 1-D array).
_Param = Union[float, str, Sequence[float], npt.ArrayLike]

def phase_diagram(
    problem: Problem,
    alpha: Optional[_Axis] = None,
    beta: Optional[_Axis] = None,
    *,
    iters: Optional[int] = None,
    eta: Optional[_Param] = None,
    gamma: Optional[_Param] = None,
    method: Optional[str] = None,
    threads: Optional[int] = None,
    vmax: Optional[float] = None,
    out: Optional[_Path] = None,
    scale: Optional[str] = None,
    feature_norm: Optional[str] = None,
    norm_eps: Optional[float] = None,
    l2: Optional[_Param] = None,
    lambda_star: bool = False,
    contraction: bool = False,
    algorithm: Optional[str] = None,
    trace_decay: Optional[_Param] = None,
    eta_w: Optional[_Param] = None,
    tau: Optional[_Param] = None,
    target_period: Optional[int] = None,
) -> PhaseDiagram:
    """ln V-bar of an expected TD update (TD(0) by default) over an (alpha, beta) grid;
    None means the CLI's default (alpha = beta = "-1:2:201", iters 50 000, eta 1e-3, the
    problem's gamma, "power", all cores, no variant, "td0"). scale ("none"/"joint-std"),
    feature_norm ("none"/"layernorm"), norm_eps, l2, lambda_star and contraction are the
    CLI's variant flags; algorithm ("td0", "td-lambda", "etd", "tdc", "gtd2", "target"),
    trace_decay, eta_w, tau and target_period its algorithm flags. Any two of alpha,
    beta, eta, gamma, trace_decay, l2, tau, eta_w may be axes (ranges or arrays; the
    others one value, alpha = beta = 0 unless given): then the result's alpha and beta
    hold the columns' and rows' values and summary["axes"] names them. With out, the
    CLI's files are written there too."""

def solve(
    problem: Problem,
    alpha: float,
    beta: float,
    iters: Optional[int] = None,
    *,
    eta: Optional[float] = None,
    gamma: Optional[float] = None,
    method: Optional[str] = None,
    theta: bool = False,
    algorithm: Optional[str] = None,
    trace_decay: Optional[float] = None,
    eta_w: Optional[float] = None,
    tau: Optional[float] = None,
    target_period: Optional[int] = None,
) -> PointResult:
    """One (alpha, beta) point: ln V-bar, rate, floor, verdict and (theta=True) the
    state after T updates of the literal loop: theta_T, followed by w (tdc, gtd2) or
    the target network (target with Polyak averaging)."""

def sampled(
    problem: Problem,
    alpha: Optional[_Param] = None,
    beta: Optional[_Param] = None,
    *,
    iters: Optional[int] = None,
    eta: Optional[_Param] = None,
    gamma: Optional[_Param] = None,
    batch: Optional[_Param] = None,
    seeds: Optional[int] = None,
    run_seed: int = 0,
    recenter: Optional[str] = None,
    momentum: Optional[_Param] = None,
    threshold: Optional[float] = None,
    scale: Optional[str] = None,
    norm_eps: Optional[float] = None,
    r_max: Optional[float] = None,
    d_max: Optional[float] = None,
    trace: Optional[Tuple[int, int]] = None,
    transitions: bool = False,
    threads: Optional[int] = None,
    out: Optional[_Path] = None,
) -> Dict[str, Any]:
    """Minibatch TD(0) with estimated recentering ("exact", "batch", "running",
    "stats-batch:N") over an (alpha, beta) grid, seeds runs a pixel, beside the expected
    update (crossnorm sampled; None means its default; scale="joint-std" divides by the
    estimated joint std, running then clipping r, d by r_max, d_max as CrossRenorm):
    a dict of [len(beta), len(alpha)]
    arrays (divergence, divergence_lo, divergence_hi, ln_v_q25, ln_v_median, ln_v_q75,
    expected_verdict, expected_ln_v), alpha, beta and summary. alpha, beta, eta, gamma,
    batch and momentum take a number, or a range string / array as an axis (any two);
    trace=(P, S) adds "trace", the row counts of every minibatch of that run;
    transitions=True (a problem from an MDP) draws full transitions s ~ d, a ~ mu,
    s' ~ P with the importance ratio rho = pi/mu."""

def growth_rate(
    problem: Problem,
    alpha: float,
    beta: float,
    *,
    eta: Optional[float] = None,
    gamma: Optional[float] = None,
) -> Tuple[float, float, str]:
    """(rate, raw_rate, verdict) at one point, without the T-step solve."""

def stress(
    family: Union[str, Sequence[str]],
    states: int,
    features: int,
    count: int,
    *,
    actions: Optional[int] = None,
    seed: Optional[int] = None,
    points: Optional[Union[str, Iterable[Tuple[float, float]]]] = None,
    line: Optional[int] = None,
    feature_kind: Optional[str] = None,
    feature_dist: Optional[str] = None,
    concentration: Optional[float] = None,
    reach: Optional[int] = None,
    mix: Optional[float] = None,
    eta: Optional[float] = None,
    gamma: Optional[float] = None,
    threads: Optional[int] = None,
    max_counterexamples: Optional[int] = None,
    scale: Optional[str] = None,
    feature_norm: Optional[str] = None,
    norm_eps: Optional[float] = None,
    l2: Optional[float] = None,
    lambda_star: bool = False,
    out: Optional[_Path] = None,
    algorithm: Optional[str] = None,
    trace_decay: Optional[float] = None,
    eta_w: Optional[float] = None,
    tau: Optional[float] = None,
    target_period: Optional[int] = None,
) -> StressResult:
    """Random-MDP stress sweep: per-family growth rates [count, points], the
    counterexamples and the summary (the CLI's); the variant keywords are the CLI's flags
    (lambda_star: λ* per family, MDP and point). With out, the CLI's files are written
    there."""
