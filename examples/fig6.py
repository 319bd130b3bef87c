#!/usr/bin/env python3
"""CrossNorm paper, Figure 6 (a) and (c), from Python: ln V-bar of expected TD(0) after
T = 50 000 updates (eta = 1e-3, gamma = 0.99) over alpha, beta in [-1, 2] (201 x 201),
for Baird's counterexample (a) and Baird's MDP with random features (c), the same
problems as experiments/fig6.sh.

    pip install ./python matplotlib
    python examples/fig6.py [--out out/fig6-python] [--grid 201]
"""
import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import crossnorm as cn  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RANDOM = ["random-baird-k8-uniform-s1", "random-baird-k8-gaussian-s1", "random-baird-k64-gaussian-s1"]


def main() -> None:
    ap = argparse.ArgumentParser(description="Fig. 6(a) and 6(c) from Python")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "fig6-python")
    ap.add_argument("--grid", type=int, default=201)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    axis = np.linspace(-1, 2, args.grid)

    problems = [("fig6a-baird", cn.baird())]
    problems += [(f"fig6c-{name}", cn.Problem.from_mdp(ROOT / "mdps" / f"{name}.json"))
                 for name in RANDOM]
    for tag, problem in problems:
        res = cn.phase_diagram(problem, alpha=axis, beta=axis, iters=50_000, eta=1e-3)
        s = res.summary
        line = np.isclose(res.alpha[None, :] + res.beta[:, None], 1.0) & (res.beta[:, None] > 0)
        print(f"{tag}: {s['converging']} converge, {s['diverging']} diverge, "
              f"{s['marginal']} marginal in {s['solve_seconds']:.2f} s; "
              f"(0, 0) {s['points'][0]['verdict']}, CrossNorm {s['points'][1]['verdict']}; "
              f"on alpha + beta = 1, beta > 0: {int((res.verdict[line] == cn.CONVERGES).sum())}"
              f" of {int(line.sum())} pixels converge")
        ax = cn.plot.heatmap(res)
        path = args.out / f"{tag}.png"
        ax.figure.savefig(path, dpi=100, bbox_inches="tight")
        plt.close(ax.figure)
        print(f"  wrote {path}")


if __name__ == "__main__":
    main()
