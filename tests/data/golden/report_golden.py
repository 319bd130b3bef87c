"""Golden statistics of `crossnorm report`, checked by tests/report_cli.rs.

Run once from the repository root with any Python that has NumPy and SciPy:
    python tests/data/golden/report_golden.py
It writes the fixture runs (tests/data/golden/report/runs/ENV/PRESET/sK/, config.json +
evaluations.csv, synthetic learning curves from a seeded NumPy generator) and
tests/data/golden/report.json with the numbers the Rust side must reproduce.

What is independent of the Rust code: the per-run metrics (NumPy trapezoid, mask of the
last 10 % of steps), the IQM (scipy.stats.trim_mean(x, 0.25), rliable's definition),
the percentile intervals (numpy.percentile, linear), the probability of improvement
(scipy.stats.mannwhitneyu's U / nm, rliable's definition).

What is shared: the bootstrap's random stream. The Rust report draws its resample
indices from SplitMix64 (index = floor(x * n / 2**64)) seeded with root ^ FNV-1a(label);
this script replays that stream in Python integers, so the golden intervals come from
the very same resamples and the test can compare them to 1e-9 instead of within a
Monte-Carlo tolerance. To show that the replayed stream is an ordinary bootstrap, the
script also checks every single-env interval against scipy.stats.bootstrap (percentile
method, its own RNG, 20 000 resamples) within a Monte-Carlo tolerance.
"""

import json
import os

import numpy as np
from scipy import stats

HERE = os.path.dirname(os.path.abspath(__file__))
RUNS = os.path.join(HERE, "report", "runs")
MASK = (1 << 64) - 1
REPS = 2000
SEED = 7
LEVEL = 0.95
REFERENCE = "td3"
PAIRS = [("td3-crossrenorm", "td3"), ("sac", "td3")]
METRICS = ["final", "auc"]
# Table 1 order of the presets used here (the report sorts presets that way).
ORDER = ["td3", "td3-crossrenorm", "sac"]
# (env, preset) -> number of seeds: unequal strata, and n < 4 (nothing trimmed).
SEEDS = {
    ("Hopper-v5", "td3"): 5,
    ("Hopper-v5", "td3-crossrenorm"): 5,
    ("Hopper-v5", "sac"): 4,
    ("Walker2d-v5", "td3"): 4,
    ("Walker2d-v5", "td3-crossrenorm"): 6,
    ("Walker2d-v5", "sac"): 3,
}
STEPS = list(range(0, 10001, 500))


class SplitMix64:
    def __init__(self, seed):
        self.state = seed & MASK

    def next(self):
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        return z ^ (z >> 31)

    def below(self, n):
        return (self.next() * n) >> 64


def stream_seed(root, label):
    h = 0xCBF29CE484222325
    for b in label.encode():
        h = ((h ^ b) * 0x100000001B3) & MASK
    return root ^ h


def iqm(x, axis=None):
    """rliable's IQM; `axis` lets scipy.stats.bootstrap vectorize the cross-check."""
    v = stats.trim_mean(np.asarray(x, dtype=np.float64), 0.25, axis=axis)
    return float(v) if axis is None else v


def prob_greater(x, y):
    u = stats.mannwhitneyu(x, y, alternative="greater", method="asymptotic").statistic
    return float(u) / (len(x) * len(y))


def bootstrap(strata, label, stat):
    rng = SplitMix64(stream_seed(SEED, label))
    dist = []
    for _ in range(REPS):
        sample = [[s[rng.below(len(s))] for _ in range(len(s))] for s in strata]
        dist.append(stat(sample))
    tail = 50.0 * (1.0 - LEVEL)
    lo, hi = np.percentile(np.array(dist), [tail, 100.0 - tail])
    return float(lo), float(hi)


def write_runs():
    gen = np.random.default_rng(20190215)
    ceiling = {"Hopper-v5": 3000.0, "Walker2d-v5": 4000.0}
    speed = {"td3": 1.0, "td3-crossrenorm": 1.6, "sac": 0.8}
    for (env, preset), n in SEEDS.items():
        for seed in range(n):
            d = os.path.join(RUNS, env, preset, f"s{seed}")
            os.makedirs(d, exist_ok=True)
            config = {"env": env, "seed": seed, "steps": STEPS[-1], "config": {"preset": preset}}
            with open(os.path.join(d, "config.json"), "w") as f:
                json.dump(config, f, indent=2)
                f.write("\n")
            top = ceiling[env] * gen.uniform(0.5, 1.1)
            rate = speed[preset] * gen.uniform(0.5, 1.5) / 3000.0
            lines = ["step,mean_return,std_return"]
            for t in STEPS:
                r = top * (1.0 - np.exp(-rate * t)) + gen.normal(0.0, 60.0) - 20.0
                lines.append(f"{t},{r:.3f},{abs(gen.normal(0, 30)):.3f}")
            with open(os.path.join(d, "evaluations.csv"), "w") as f:
                f.write("\n".join(lines) + "\n")


def read_runs():
    # Seed order within each (env, preset): the order the report resamples by position.
    runs = {}
    for (env, preset), n in SEEDS.items():
        for seed in range(n):
            d = os.path.join(RUNS, env, preset, f"s{seed}")
            a = np.loadtxt(os.path.join(d, "evaluations.csv"), delimiter=",", skiprows=1)
            t, r = a[:, 0], a[:, 1]
            T = t[-1]
            final = float(np.mean(r[10 * t >= 9 * T]))
            auc = float(np.trapezoid(r, t) / T)
            runs.setdefault((env, preset), []).append({"final": final, "auc": auc})
    return runs


def main():
    write_runs()
    runs = read_runs()
    envs = sorted({e for e, _ in SEEDS})
    vals = lambda env, preset, m: [r[m] for r in runs[(env, preset)]]
    rows = []
    for env in envs:
        for preset in ORDER:
            for m in METRICS:
                x = vals(env, preset, m)
                lo, hi = bootstrap([x], f"iqm/{m}/{env}/{preset}", lambda s: iqm(s[0]))
                # Monte-Carlo cross-check against SciPy's own bootstrap.
                ref = stats.bootstrap(
                    (np.array(x),), iqm, n_resamples=20000, vectorized=True, method="percentile",
                    confidence_level=LEVEL, random_state=np.random.default_rng(1),
                ).confidence_interval
                width = max(hi - lo, 1e-9)
                assert abs(ref.low - lo) < 0.1 * width and abs(ref.high - hi) < 0.1 * width, (
                    env, preset, m, (lo, hi), (ref.low, ref.high))
                rows.append({
                    "preset": preset, "env": env, "metric": m, "runs": len(x),
                    "mean": float(np.mean(x)), "iqm": iqm(x), "iqm_low": lo, "iqm_high": hi,
                })
    normalized = []
    for m in METRICS:
        denom = {env: float(np.mean(vals(env, REFERENCE, m))) for env in envs}
        for preset in ORDER:
            strata = [[v / denom[env] for v in vals(env, preset, m)] for env in envs]
            flat = [v for s in strata for v in s]
            lo, hi = bootstrap(strata, f"normalized/{m}/{preset}",
                               lambda s: iqm([v for st in s for v in st]))
            normalized.append({"preset": preset, "metric": m, "envs": envs, "runs": len(flat),
                               "iqm": iqm(flat), "iqm_low": lo, "iqm_high": hi})
    improvements = []
    for a, b in PAIRS:
        for m in METRICS:
            per_env = [[env, prob_greater(vals(env, a, m), vals(env, b, m))] for env in envs]
            strata = []
            for env in envs:
                strata += [vals(env, a, m), vals(env, b, m)]
            lo, hi = bootstrap(strata, f"poi/{m}/{a}:{b}", lambda s: float(np.mean(
                [prob_greater(s[i], s[i + 1]) for i in range(0, len(s), 2)])))
            improvements.append({"a": a, "b": b, "metric": m, "per_env": per_env,
                                 "p": float(np.mean([p for _, p in per_env])),
                                 "low": lo, "high": hi})
    golden = {
        "command": ["report", "--reps", str(REPS), "--seed", str(SEED), "--reference",
                    REFERENCE] + [x for a, b in PAIRS for x in ("--pair", f"{a}:{b}")],
        "splitmix64_seed0_first": [f"{w:#018x}" for w in (lambda r: [r.next(), r.next()])(SplitMix64(0))],
        "rows": rows,
        "normalized": normalized,
        "improvements": improvements,
    }
    with open(os.path.join(HERE, "report.json"), "w") as f:
        json.dump(golden, f, indent=1)
        f.write("\n")
    print(f"wrote {len(rows)} rows, {len(normalized)} normalized, {len(improvements)} pairs")


if __name__ == "__main__":
    main()
