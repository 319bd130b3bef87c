#!/usr/bin/env python3
"""What calling the solver from Python costs over the CLI: Baird, 201 x 201, T = 50 000.

Runs, interleaved in one invocation, `crossnorm phase-diagram --problem baird` (reading the
`solve_seconds` it reports in summary.json: preparing the problem and solving the grid)
and `crossnorm.phase_diagram(cn.baird(), ...)` timed around the whole Python call (option
parsing, solving, the summary, and the NumPy arrays handed back). Prints both and the
overhead; the target is <= 5 %.

    .venv/bin/python benches/python_overhead.py [--repeat 9] [--bin target/release/crossnorm]
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import crossnorm as cn

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--bin", default=str(ROOT / "target" / "release" / "crossnorm"))
    ap.add_argument("--grid", type=int, default=201)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    axis = f"-1:2:{args.grid}"
    threads = [] if args.threads is None else ["--threads", str(args.threads)]
    problem = cn.baird()
    lin = np.linspace(-1, 2, args.grid)
    # One untimed call each: page in the extension, start rayon's pool in this process
    # (the CLI starts its pool inside solve_seconds on every run; see the first-call line).
    t = time.perf_counter()
    first = cn.phase_diagram(problem, axis, axis, threads=args.threads)
    first_call = time.perf_counter() - t
    cli_s, py_s, py_arr_s, py_inner = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            out = Path(tmp) / f"cli{i}"
            subprocess.run([args.bin, *threads, "phase-diagram", "--problem", "baird",
                            "--alpha", axis, "--beta", axis, "--out", str(out)],
                           check=True, capture_output=True)
            cli_s.append(json.loads((out / "summary.json").read_text())["solve_seconds"])
            t = time.perf_counter()
            res = cn.phase_diagram(problem, axis, axis, threads=args.threads)
            py_s.append(time.perf_counter() - t)
            py_inner.append(res.summary["solve_seconds"])
            t = time.perf_counter()
            cn.phase_diagram(problem, lin, lin, threads=args.threads)
            py_arr_s.append(time.perf_counter() - t)
        grid = np.load(Path(tmp) / "cli0" / "grid.npy")
    same = np.array_equal(grid.view(np.uint64), res.ln_v.view(np.uint64))
    med = statistics.median
    print(f"Baird {args.grid}x{args.grid}, T = 50 000, threads = {res.summary['threads']}, "
          f"{args.repeat} interleaved runs (median, min)")
    print(f"  CLI solve_seconds           {med(cli_s):.4f} s  {min(cli_s):.4f} s")
    print(f"  Python call (axis strings)  {med(py_s):.4f} s  {min(py_s):.4f} s"
          f"   (its own solve_seconds {med(py_inner):.4f} s)")
    print(f"  Python call (np.linspace)   {med(py_arr_s):.4f} s  {min(py_arr_s):.4f} s")
    print(f"  first Python call in the process (starts the thread pool) {first_call:.4f} s")
    print(f"  overhead: {100 * (med(py_s) / med(cli_s) - 1):+.1f} % (median), "
          f"{100 * (min(py_s) / min(cli_s) - 1):+.1f} % (min); target <= +5 %")
    print(f"  arrays equal to the CLI's grid.npy bit for bit: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
