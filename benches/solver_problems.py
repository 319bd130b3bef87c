#!/usr/bin/env python3
"""MDP files that send `crossnorm phase-diagram` through each branch of the scalar solver.

Usage: solver_problems.py OUT_DIR

Writes (seeded, so the same files every time):
  baird-k7.json      Baird's MDP with its first 7 features: 7 rows, k = 7, the full form
                     with an 8 x 8 augmented matrix (the fixed-size power kernel, N = 8).
  dense-n60-k40.json 60 states, 40 Gaussian features: augmented 41 x 41 (the general
                     power with the plain squaring loop; eigenvalues by the small QR).
  dense-n120-k100.json 120 states, 100 features: augmented 101 x 101 (faer products;
                     eigenvalues by faer's blocked QR).
Baird itself, random-baird and the 7-state MDP files of mdps/ take the 16-lane path.
"""
import json
import os
import sys

import numpy as np


def dense(n, k, seed):
    rng = np.random.default_rng(seed)
    a = 2
    p = rng.dirichlet(np.full(n, 0.3), size=(n, a))
    return {
        "name": f"dense-n{n}-k{k}",
        "gamma": 0.99,
        "states": n,
        "actions": a,
        "transitions": p.tolist(),
        "rewards": rng.normal(size=(n, a)).tolist(),
        "target_policy": rng.dirichlet(np.ones(a), size=n).tolist(),
        "behaviour_policy": rng.dirichlet(np.ones(a), size=n).tolist(),
        "state_features": rng.normal(size=(n, k)).tolist(),
        "theta0": rng.normal(size=k).tolist(),
    }


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    here = os.path.dirname(os.path.abspath(__file__))
    with open(os.path.join(here, "..", "mdps", "baird.json")) as f:
        baird = json.load(f)
    baird["name"] = "baird-k7"
    baird["state_features"] = [row[:7] for row in baird["state_features"]]
    baird["theta0"] = baird["theta0"][:7]
    baird.pop("comment", None)
    files = {"baird-k7.json": baird}
    files["dense-n60-k40.json"] = dense(60, 40, 1)
    files["dense-n120-k100.json"] = dense(120, 100, 2)
    for name, mdp in files.items():
        with open(os.path.join(out, name), "w") as f:
            json.dump(mdp, f)
        print(os.path.join(out, name))


if __name__ == "__main__":
    main()
