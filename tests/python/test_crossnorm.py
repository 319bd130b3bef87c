"""The Python package against the CLI: same arrays bit for bit, the CLI's validation
messages, problem files round-tripping, the GIL released, Ctrl-C, the heatmap helper."""
import json
import os
import queue
import signal
import threading

import numpy as np
import pytest

import crossnorm as cn
from conftest import bits, read_summary


def random_rows(n=6, k=4, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.1, 1.0, n)
    return dict(
        weights=d / d.sum(),
        phi=rng.normal(size=(n, k)),
        next_phi=rng.normal(size=(n, k)),
        reward=rng.normal(size=n),
        theta0=rng.normal(size=k),
        gamma=0.9,
    )


# --- bit for bit against the CLI ------------------------------------------------------


def test_baird_grid_and_rate_equal_cli_files(cli, tmp_path):
    cli("phase-diagram", "--problem", "baird", "--out", tmp_path)
    res = cn.phase_diagram(cn.baird(), alpha=np.linspace(-1, 2, 201), beta=np.linspace(-1, 2, 201),
                           iters=50_000, eta=1e-3)
    grid, rate = np.load(tmp_path / "grid.npy"), np.load(tmp_path / "rate.npy")
    assert res.ln_v.shape == res.rate.shape == res.verdict.shape == (201, 201)
    assert np.array_equal(bits(res.ln_v), bits(grid))
    assert np.array_equal(bits(res.rate), bits(rate))
    s = read_summary(tmp_path)
    assert (res.verdict == cn.DIVERGES).sum() == s["diverging"]
    assert (res.verdict == cn.CONVERGES).sum() == s["converging"]
    assert (res.verdict == cn.MARGINAL).sum() == s["marginal"]


@pytest.mark.parametrize("k,dist,seed,n", [(8, "uniform", 1, 41), (64, "gaussian", 1, 21), (3, "relu", 5, 31)])
def test_random_baird_equal_cli_files(cli, tmp_path, k, dist, seed, n):
    axis = f"-1:2:{n}"
    cli("phase-diagram", "--problem", "random-baird", "--features", k, "--feature-dist", dist,
        "--seed", seed, "--alpha", axis, "--beta", axis, "--out", tmp_path)
    p = cn.random_baird(k, dist, seed)
    res = cn.phase_diagram(p, alpha=axis, beta=axis)
    assert np.array_equal(bits(res.ln_v), bits(np.load(tmp_path / "grid.npy")))
    assert np.array_equal(bits(res.rate), bits(np.load(tmp_path / "rate.npy")))
    # np.linspace gives the CLI's axis values exactly, so arrays in give the same grid.
    res2 = cn.phase_diagram(p, alpha=np.linspace(-1, 2, n), beta=np.linspace(-1, 2, n))
    assert np.array_equal(bits(res2.ln_v), bits(res.ln_v))


def test_iterate_method_gamma_override_and_non_square_grid_equal_cli(cli, tmp_path):
    cli("phase-diagram", "--problem", "baird", "--method", "iterate", "--iters", "3000",
        "--eta", "0.01", "--gamma", "0.9", "--alpha", "-0.5:1.5:9", "--beta", "0:1:5",
        "--out", tmp_path)
    res = cn.phase_diagram(cn.baird(), alpha="-0.5:1.5:9", beta="0:1:5", method="iterate",
                           iters=3000, eta=0.01, gamma=0.9)
    assert res.ln_v.shape == (5, 9)
    assert np.array_equal(bits(res.ln_v), bits(np.load(tmp_path / "grid.npy")))
    assert np.array_equal(bits(res.rate), bits(np.load(tmp_path / "rate.npy")))
    assert res.problem.gamma == 0.9


def test_summary_is_the_clis(cli, tmp_path):
    cli("phase-diagram", "--problem", "random-baird", "--features", "8", "--alpha", "-1:2:31",
        "--beta", "-1:2:31", "--out", tmp_path)
    res = cn.phase_diagram(cn.random_baird(8), alpha="-1:2:31", beta="-1:2:31")
    want = read_summary(tmp_path)
    got = res.summary
    assert set(got) == set(want)
    for key in set(want) - {"solve_seconds", "threads"}:
        assert got[key] == want[key], key
    assert got["solve_seconds"] > 0 and got["threads"] >= 1
    assert res.floor == want["floor"]


def test_out_writes_the_clis_files(cli, tmp_path):
    cli("phase-diagram", "--problem", "baird", "--alpha", "-1:2:21", "--beta", "-1:2:21",
        "--out", tmp_path / "cli")
    cn.phase_diagram(cn.baird(), alpha="-1:2:21", beta="-1:2:21", out=tmp_path / "py")
    # One request, one writer: the same bytes, apart from the timing and pool size.
    assert sorted(os.listdir(tmp_path / "py")) == sorted(os.listdir(tmp_path / "cli"))
    for name in ["grid.npy", "rate.npy", "problem.json", "heatmap.png", "heatmap.svg"]:
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    py, cli_s = read_summary(tmp_path / "py"), read_summary(tmp_path / "cli")
    for s in (py, cli_s):
        del s["solve_seconds"], s["threads"]
    assert py == cli_s
    assert not [f for f in os.listdir(tmp_path / "py") if ".tmp-" in f]


@pytest.mark.parametrize("problem,flags,kw", [
    ("baird", ["--scale", "joint-std", "--l2", "1e-3"], dict(scale="joint-std", l2=1e-3)),
    ("baird", ["--feature-norm", "layernorm", "--norm-eps", "1e-4"],
     dict(feature_norm="layernorm", norm_eps=1e-4)),
])
def test_variants_lambda_star_and_contraction_equal_cli(cli, tmp_path, problem, flags, kw):
    # The variant keywords are the CLI's flags: the same grid, rate, λ*, contraction
    # flags and summary, bit for bit.
    axis = "-1:2:13"
    cli("phase-diagram", "--problem", problem, "--alpha", axis, "--beta", axis, "--iters", "5000",
        *flags, "--lambda-star", "--contraction", "--out", tmp_path / "cli")
    res = cn.phase_diagram(cn.baird(), alpha=axis, beta=axis, iters=5000, lambda_star=True,
                           contraction=True, out=tmp_path / "py", **kw)
    d = tmp_path / "cli"
    assert np.array_equal(bits(res.ln_v), bits(np.load(d / "grid.npy")))
    assert np.array_equal(bits(res.rate), bits(np.load(d / "rate.npy")))
    assert np.array_equal(bits(res.lambda_star), bits(np.load(d / "lambda_star.npy")))
    assert res.contraction.dtype == np.bool_
    assert np.array_equal(res.contraction.astype(np.float64), np.load(d / "contraction.npy"))
    want = read_summary(d)
    for key in set(want) - {"solve_seconds", "threads"}:
        assert res.summary[key] == want[key], key
    for name in ["grid.npy", "rate.npy", "lambda_star.npy", "contraction.npy", "problem.json"]:
        assert (tmp_path / "py" / name).read_bytes() == (d / name).read_bytes(), name
    # Without the keywords there is no variant and nothing extra.
    plain = cn.phase_diagram(cn.baird(), alpha=axis, beta=axis, iters=5000)
    assert plain.lambda_star is None and plain.contraction is None
    assert "scale" not in plain.summary


def test_variant_keywords_are_validated_with_cli_messages():
    with pytest.raises(ValueError, match="--l2"):
        cn.phase_diagram(cn.baird(), alpha="0:1:3", beta="0:1:3", l2=-1.0)
    with pytest.raises(ValueError, match="scale"):
        cn.phase_diagram(cn.baird(), alpha="0:1:3", beta="0:1:3", scale="std")
    with pytest.raises(ValueError, match="--norm-eps"):
        cn.phase_diagram(cn.baird(), alpha="0:1:3", beta="0:1:3", scale="joint-std", norm_eps=0.0)


def test_thread_count_and_chunking_do_not_change_results():
    p = cn.random_baird(8, "gaussian", 3)
    a = cn.phase_diagram(p, alpha="-1:2:37", beta="-1:2:23", threads=1)
    b = cn.phase_diagram(p, alpha="-1:2:37", beta="-1:2:23", threads=2)
    assert np.array_equal(bits(a.ln_v), bits(b.ln_v))
    assert np.array_equal(bits(a.rate), bits(b.rate))
    # Each row alone, one call per row: the same pixels as the whole grid.
    beta = np.linspace(-1, 2, 23)
    rows = [cn.phase_diagram(p, alpha="-1:2:37", beta=[b_]).ln_v for b_ in beta]
    assert np.array_equal(bits(np.vstack(rows)), bits(a.ln_v))


def test_stress_rates_equal_cli(cli, tmp_path):
    cli("stress", "--family", "dense,star", "--states", "5", "--features", "3", "--count", "40",
        "--seed", "7", "--line", "3", "--out", tmp_path)
    res = cn.stress(["dense", "star"], 5, 3, 40, seed=7, line=3)
    for fam in ["dense", "star"]:
        want = np.load(tmp_path / f"rates-{fam}.npy")
        assert res.rates[fam].shape == want.shape == (40, len(res.points))
        assert np.array_equal(bits(res.rates[fam]), bits(want))
    want = read_summary(tmp_path)
    assert res.summary["families"] == want["families"]
    assert res.summary["config"] == want["config"]


def test_stress_variants_and_lambda_star_equal_cli(cli, tmp_path):
    cli("stress", "--family", "dense,sparse", "--states", "5", "--features", "4", "--count", "60",
        "--seed", "4", "--feature-norm", "layernorm", "--l2", "1e-3", "--lambda-star",
        "--out", tmp_path)
    res = cn.stress("dense,sparse", 5, 4, 60, seed=4, feature_norm="layernorm", l2=1e-3,
                    lambda_star=True)
    for fam in ["dense", "sparse"]:
        assert np.array_equal(bits(res.rates[fam]), bits(np.load(tmp_path / f"rates-{fam}.npy")))
        assert np.array_equal(bits(res.lambda_star[fam]),
                              bits(np.load(tmp_path / f"lambda-{fam}.npy")))
    want = read_summary(tmp_path)
    assert res.summary["config"] == want["config"]
    assert res.summary["families"] == want["families"]
    assert cn.stress("dense", 5, 4, 10, seed=4).lambda_star is None


def test_stress_and_options_validated_with_cli_messages():
    with pytest.raises(ValueError, match="--count: value 0 is invalid"):
        cn.stress("dense", 5, 3, 0)
    with pytest.raises(ValueError, match="--family: unknown family \"nope\""):
        cn.stress("nope", 5, 3, 10)
    with pytest.raises(ValueError, match="--iters: value 0 is invalid, expected a positive number of updates"):
        cn.phase_diagram(cn.baird(), iters=0)
    with pytest.raises(ValueError, match="--eta: value -1 is invalid"):
        cn.phase_diagram(cn.baird(), eta=-1.0)
    with pytest.raises(ValueError, match=r"--alpha \"2:1:5\": the range is empty or reversed"):
        cn.phase_diagram(cn.baird(), alpha="2:1:5")
    with pytest.raises(ValueError, match=r"--gamma: value 1.5 is outside \[0, 1\]"):
        cn.phase_diagram(cn.baird(), gamma=1.5)
    with pytest.raises(ValueError, match="--threads: value 0 is invalid"):
        cn.phase_diagram(cn.baird(), threads=0)
    with pytest.raises(ValueError, match="method"):
        cn.phase_diagram(cn.baird(), method="magic")
    with pytest.raises(ValueError, match="strictly ascending"):
        cn.phase_diagram(cn.baird(), alpha=[0.0, 0.5, 0.5])
    with pytest.raises(ValueError, match="not finite"):
        cn.phase_diagram(cn.baird(), beta=[0.0, np.nan])


# --- one point -------------------------------------------------------------------------


def test_solve_is_the_grid_pixel_and_theta_gives_its_value():
    p = cn.random_baird(8, "uniform", 1)
    res = cn.phase_diagram(p, alpha="-1:2:7", beta="-1:2:7")
    a, b = res.alpha[3], res.beta[5]
    pt = cn.solve(p, a, b)
    assert bits(pt.ln_v) == bits(res.ln_v[5, 3]) and bits(pt.rate) == bits(res.rate[5, 3])
    names = {cn.CONVERGES: "converges", cn.DIVERGES: "diverges", cn.MARGINAL: "marginal"}
    assert pt.verdict == names[int(res.verdict[5, 3])]
    # theta_T of the literal loop reproduces the iterate method's ln V-bar: V = (phi - m) theta.
    it = cn.solve(p, 0.5, 0.5, 5000, method="iterate", theta=True)
    m = p.moments()
    mix = 0.5 * m["mu"] + 0.5 * m["mu_next"]
    v = np.sum(p.eval_weights * np.abs((p.eval_phi - mix) @ it.theta))
    assert it.theta.shape == (8,)
    assert np.isclose(np.log(v), it.ln_v, rtol=1e-12, atol=1e-12)


def test_growth_rate_on_baird_matches_the_published_spectrum():
    # Unnormalized Baird: rho(I + eta A) = 1 + 0.23925 eta (Sutton & Barto, Fig. 11.1-11.2).
    rate, raw, verdict = cn.growth_rate(cn.baird(), 0.0, 0.0)
    assert verdict == "diverges"
    assert abs(rate - np.log1p(0.23925e-3)) < 1e-8
    rate, raw, verdict = cn.growth_rate(cn.baird(), 0.5, 0.5)
    assert verdict == "converges" and rate < 0


# --- problems: validation, files, moments ----------------------------------------------


def cli_message(cli, tmp_path, problem_json):
    """The CLI's one-line error for a problem file: (whole line, the part after the path)."""
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(problem_json))
    proc = cli("phase-diagram", "--problem", path, "--out", tmp_path / "o", check=False)
    assert proc.returncode == 2
    line = proc.stderr.strip().splitlines()[-1]
    prefix = f"error: {path}: "
    assert line.startswith(prefix), line
    return line, line[len(prefix):], path


def as_problem_json(rows):
    return {"name": "bad", "gamma": rows["gamma"], "theta0": np.asarray(rows["theta0"]).tolist(),
            "weights": np.asarray(rows["weights"]).tolist(),
            "phi": np.asarray(rows["phi"]).tolist(),
            "next_phi": np.asarray(rows["next_phi"]).tolist(),
            "reward": np.asarray(rows["reward"]).tolist()}


BAD = {
    "wrong next_phi shape": lambda r: {**r, "next_phi": r["next_phi"][:-1]},
    "wrong weights length": lambda r: {**r, "weights": np.append(r["weights"], 0.0)},
    "wrong theta0 length": lambda r: {**r, "theta0": r["theta0"][:-1]},
    "negative weight": lambda r: {**r, "weights": np.r_[-0.1, r["weights"][1:] + 0.1 / 5]},
    "weights do not sum to 1": lambda r: {**r, "weights": r["weights"] * 0.9},
    "gamma above 1": lambda r: {**r, "gamma": 1.5},
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_arrays_raise_the_clis_message(cli, tmp_path, case):
    rows = BAD[case](random_rows())
    line, msg, path = cli_message(cli, tmp_path, as_problem_json(rows))
    with pytest.raises(ValueError) as e:
        cn.Problem(**rows)
    assert str(e.value) == msg
    with pytest.raises(ValueError) as e:
        cn.Problem.load(path)
    assert f"error: {e.value}" == line


def test_nan_and_wrong_dimensions_raise_value_error():
    rows = random_rows()
    phi = rows["phi"].copy()
    phi[2, 1] = np.nan
    with pytest.raises(ValueError) as e:
        cn.Problem(**{**rows, "phi": phi})
    # Entry [2, 1] of a 6 x 4 matrix is entry 9 in row-major order, as the CLI counts.
    assert str(e.value) == 'field "phi[9]": value NaN is not finite, expected a finite number'
    with pytest.raises(ValueError, match=r'field "reward\[0\]": value inf is not finite'):
        cn.Problem(**{**rows, "reward": np.r_[np.inf, rows["reward"][1:]]})
    with pytest.raises(ValueError, match=r'field "phi": has shape \(24,\), expected a 2-D array'):
        cn.Problem(**{**rows, "phi": rows["phi"].ravel()})
    with pytest.raises(ValueError, match=r'field "weights": has shape \(6, 1\), expected a 1-D array'):
        cn.Problem(**{**rows, "weights": rows["weights"][:, None]})
    with pytest.raises(ValueError, match='field "phi"'):
        cn.Problem(**{**rows, "phi": [["a", "b"]]})
    # (A problem.json stores rows as nested lists: there a short row is reported as
    # 'field "next_phi[0]": has length 3, expected 4' before shapes are compared.)
    with pytest.raises(ValueError) as e:
        cn.Problem(**{**rows, "next_phi": rows["next_phi"][:, :-1]})
    assert str(e.value) == 'field "next_phi": is 6×3, expected 6×4 like phi'


def test_complex_object_and_string_arrays_raise_value_error():
    # Issue 34 (13): complex arrays lost their imaginary part with only a NumPy warning.
    rows = random_rows()
    for bad, dtype in [
        (rows["phi"] + 1j, "complex128"),
        (rows["phi"].astype(object), "object"),
        (rows["phi"].astype(str), "<U"),
    ]:
        with pytest.raises(ValueError) as e:
            cn.Problem(**{**rows, "phi": bad})
        assert str(e.value).startswith('field "phi": not an array of real numbers (dtype ' + dtype), str(e.value)
    with pytest.raises(ValueError, match=r'field "theta0": not an array of real numbers \(dtype complex64'):
        cn.Problem(**{**rows, "theta0": rows["theta0"].astype(np.complex64)})
    # Real dtypes of every kind are accepted: bool, integers, float32.
    cn.Problem(**{**rows, "phi": (rows["phi"] > 0), "theta0": np.arange(4, dtype=np.int16),
                  "reward": rows["reward"].astype(np.float32)})
    with pytest.raises(ValueError, match="not an array of real numbers"):
        cn.phase_diagram(cn.baird(), alpha=np.array([0.0, 0.5]) + 0j, beta=[0.0], iters=10)


def test_limits_raise_value_error_not_abort():
    # Issue 34 (2, 12): sizes and values that aborted or were written as null.
    with pytest.raises(ValueError, match=r"^--features: value 100000000000 exceeds the limit of 4096"):
        cn.random_baird(100000000000)
    with pytest.raises(ValueError, match=r"^--threads: value 100000 exceeds the limit of 1024"):
        cn.phase_diagram(cn.baird(), alpha=[0.0], beta=[0.0], iters=10, threads=100000)
    for v in [float("nan"), float("inf")]:
        with pytest.raises(ValueError, match="--vmax: value .* is invalid, expected a finite top"):
            cn.phase_diagram(cn.baird(), alpha=[0.0], beta=[0.0], iters=10, vmax=v)
    with pytest.raises(ValueError, match=r"COUNT 100000000000 exceeds the limit of 100000 points"):
        cn.phase_diagram(cn.baird(), alpha="0:1:100000000000", beta=[0.0], iters=10)
    rows = random_rows()
    with pytest.raises(ValueError, match=r'field "theta0\[1\]": value 1e300 is above the magnitude limit'):
        cn.Problem(**{**rows, "theta0": np.r_[0.0, 1e300, 0.0, 0.0]})


def test_mdp_probabilities_not_summing_to_one_raise_the_clis_message(cli, tmp_path):
    mdp = json.loads((cn_root() / "mdps" / "baird.json").read_text())
    mdp["transitions"][2][0][0] += 0.05
    path = tmp_path / "mdp.json"
    path.write_text(json.dumps(mdp))
    proc = cli("phase-diagram", "--problem", path, "--out", tmp_path / "o", check=False)
    assert proc.returncode == 2
    with pytest.raises(ValueError) as e:
        cn.Problem.from_mdp(path)
    assert f"error: {e.value}" == proc.stderr.strip().splitlines()[-1]
    assert 'field "transitions[2][0]": sums to' in str(e.value)


def cn_root():
    from conftest import ROOT
    return ROOT


def test_from_mdp_is_baird():
    a = cn.Problem.from_mdp(cn_root() / "mdps" / "baird.json")
    b = cn.baird()
    for x, y in [(a.phi, b.phi), (a.next_phi, b.next_phi), (a.weights, b.weights), (a.theta0, b.theta0)]:
        assert np.array_equal(bits(x), bits(y))
    assert (a.n, a.k, a.gamma) == (7, 8, 0.99)


def test_problem_round_trips_through_save_and_load(tmp_path):
    rows = random_rows(n=9, k=5, seed=3)
    p = cn.Problem(**rows, name="mine")
    p.save(tmp_path / "problem.json")
    q = cn.Problem.load(tmp_path / "problem.json")
    assert (q.name, q.gamma, q.n, q.k) == ("mine", 0.9, 9, 5)
    for field in ["weights", "phi", "next_phi", "reward", "theta0"]:
        assert np.array_equal(bits(getattr(q, field)), bits(rows[field])), field
    mp, mq = p.moments(), q.moments()
    for key in mp:
        assert np.array_equal(bits(mp[key]), bits(mq[key])), key
    a = cn.phase_diagram(p, alpha="-1:2:9", beta="-1:2:9")
    b = cn.phase_diagram(q, alpha="-1:2:9", beta="-1:2:9")
    assert np.array_equal(bits(a.ln_v), bits(b.ln_v))
    # A buffer-sized problem (moments + evaluation rows) round-trips too.
    walker = tmp_path / "w.json"
    m = p.moments()
    walker.write_text(json.dumps({
        "name": "moments", "gamma": 0.9, "theta0": rows["theta0"].tolist(),
        "moments": {"mu": m["mu"].tolist(), "mu_next": m["mu_next"].tolist(), "c": m["C"].tolist(),
                    "x": m["X"].tolist(), "b": m["b"].tolist(), "rbar": m["rbar"]},
        "eval_phi": rows["phi"].tolist()}))
    w = cn.Problem.load(walker)
    assert w.n is None and w.phi is None
    w.save(tmp_path / "w2.json")
    w2 = cn.Problem.load(tmp_path / "w2.json")
    assert np.array_equal(bits(w2.moments()["C"]), bits(m["C"]))


def test_moments_are_the_weighted_sums():
    rows = random_rows(n=7, k=3, seed=11)
    m = cn.Problem(**rows).moments()
    d, phi, nphi, r = rows["weights"], rows["phi"], rows["next_phi"], rows["reward"]
    np.testing.assert_allclose(m["mu"], d @ phi, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(m["mu_next"], d @ nphi, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(m["C"], phi.T @ (d[:, None] * phi), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(m["X"], phi.T @ (d[:, None] * nphi), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(m["b"], phi.T @ (d * r), rtol=1e-13, atol=1e-15)
    assert np.isclose(m["rbar"], d @ r, rtol=1e-13)


def test_file_errors():
    with pytest.raises(OSError, match="cannot read"):
        cn.Problem.load("/nonexistent/problem.json")


# --- the GIL and Ctrl-C ----------------------------------------------------------------


def slow_grid():
    """A grid that takes tens of seconds: the literal loop, 200 000 updates per pixel."""
    return dict(problem=cn.baird(), alpha="-1:2:61", beta="-1:2:61", method="iterate",
                iters=200_000, threads=1)


def test_gil_is_released_while_a_grid_runs():
    g = slow_grid()
    done = threading.Event()

    def solve():
        try:
            cn.phase_diagram(g["problem"], g["alpha"], "0:1:3", method="iterate",
                             iters=200_000, threads=1)
        finally:
            done.set()

    worker = threading.Thread(target=solve, daemon=True)
    worker.start()
    # Ping-pong with a third thread: each round trip needs the GIL twice. Were the solver
    # holding the GIL, none could happen until it finished.
    ping, pong = queue.Queue(), queue.Queue()

    def echo():
        for _ in range(500):
            pong.put(ping.get())

    t = threading.Thread(target=echo, daemon=True)
    t.start()
    rounds = 0
    for i in range(500):
        ping.put(i)
        assert pong.get() == i
        rounds += 1
    assert rounds == 500
    assert not done.is_set(), "the grid finished before the other threads ran"
    worker.join()


def test_ctrl_c_interrupts_a_long_grid():
    g = slow_grid()
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            cn.phase_diagram(g.pop("problem"), **g)
    finally:
        timer.cancel()


# --- the heatmap helper ----------------------------------------------------------------


def test_heatmap_draws(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = cn.phase_diagram(cn.baird(), alpha="-1:2:41", beta="-1:2:41")
    ax = cn.plot.heatmap(res)
    images = ax.get_images()
    assert len(images) == 1
    rgba = np.asarray(images[0].get_array())
    assert rgba.shape == (41, 41, 4)
    # Diverging (0, 0) and converging (1/2, 1/2) pixels take different colours.
    ia0, ib0 = 13, 13  # alpha = beta = 0 on -1:2:41
    ia5, ib5 = 20, 20  # alpha = beta = 0.5
    assert res.verdict[ib0, ia0] == cn.DIVERGES and res.verdict[ib5, ia5] == cn.CONVERGES
    assert not np.allclose(rgba[ib0, ia0], rgba[ib5, ia5])
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "(0, 0): no normalization" in labels and "(½, ½): CrossNorm" in labels
    assert len(ax.collections[0].get_segments()) > 0  # the converge/diverge boundary
    ax.figure.savefig(tmp_path / "h.png")
    assert (tmp_path / "h.png").stat().st_size > 10_000
    plt.close(ax.figure)
    # On a given Axes.
    fig, axes = plt.subplots(1, 2)
    assert cn.plot.heatmap(res, ax=axes[1], vmax=5.0) is axes[1]
    plt.close(fig)


def test_help_shows_parameters():
    doc = cn.phase_diagram.__doc__
    assert "alpha" in doc and "iters" in doc and "Ctrl-C" in doc
    assert "(problem, alpha=None, beta=None, *, iters=None" in cn.phase_diagram.__text_signature__
    assert "weights" in cn.Problem.__init__.__doc__ or "weights" in cn.Problem.__doc__
