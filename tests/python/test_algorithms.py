"""The algorithms beyond TD(0) against a NumPy replay of their formulas (docs/method.md,
"Algorithms beyond TD(0)"), written from Baird's definition here, independent of the
crate's matrices; and the CLI's --algorithm output against the package's."""
import json

import numpy as np
import pytest

import crossnorm as cn
from conftest import bits

GAMMA = 0.99


def baird_arrays():
    """Sutton & Barto's Baird: 7 states, 8 features, uniform d, the target always goes
    to state 7, rewards 0, θ₀ = (1, 1, 1, 1, 1, 1, 10, 1)."""
    phi = np.zeros((7, 8))
    for s in range(6):
        phi[s, s], phi[s, 7] = 2.0, 1.0
    phi[6, 6], phi[6, 7] = 1.0, 2.0
    p = np.zeros((7, 7))
    p[:, 6] = 1.0
    d = np.full(7, 1 / 7)
    r = np.zeros(7)
    theta0 = np.array([1, 1, 1, 1, 1, 1, 10, 1], dtype=float)
    return phi, p, d, r, theta0


def replay(algo, alpha, beta, iters, eta, lam=0.0, eta_w=None, tau=0.005, period=None):
    """θ_T of the expected update, literally, and ln V̄ = ln Σ d |Φ̃θ_T|."""
    phi, p, d, r, theta = baird_arrays()
    nxt = p @ phi
    m = alpha * d @ phi + beta * d @ nxt
    ft, fn = phi - m, nxt - m
    n = len(d)
    eta_w = 10 * eta if eta_w is None else eta_w
    dm = np.diag(d)
    z = np.linalg.inv(np.eye(n) - GAMMA * lam * p)
    if algo == "etd":
        p_lam = np.eye(n) - z @ (np.eye(n) - GAMMA * p)
        f = np.linalg.solve((np.eye(n) - p_lam).T, d)
        weight = np.diag(f)
    else:
        weight = dm
    w = np.zeros(8)
    target = theta.copy()
    for t in range(iters):
        delta = r + GAMMA * fn @ theta - ft @ theta
        if algo in ("td-lambda", "etd"):
            theta = theta + eta * ft.T @ weight @ z @ delta
        elif algo in ("tdc", "gtd2"):
            corr = ft.T @ dm @ delta
            fw = ft @ w
            if algo == "tdc":
                step = corr - GAMMA * fn.T @ dm @ fw
            else:
                step = (ft - GAMMA * fn).T @ dm @ fw
            w = w + eta_w * (corr - ft.T @ dm @ fw)
            theta = theta + eta * step
        elif algo == "target":
            delta_t = r + GAMMA * fn @ target - ft @ theta
            theta = theta + eta * ft.T @ dm @ delta_t
            if period is None:
                target = (1 - tau) * target + tau * theta
            elif (t + 1) % period == 0:
                target = theta.copy()
    return np.log(np.sum(d * np.abs(ft @ theta)))


CASES = [
    ("td-lambda", dict(trace_decay=0.0), dict(lam=0.0)),
    ("td-lambda", dict(trace_decay=0.9), dict(lam=0.9)),
    ("etd", dict(trace_decay=0.0), dict(lam=0.0)),
    ("etd", dict(trace_decay=0.6), dict(lam=0.6)),
    ("tdc", dict(), dict()),
    ("tdc", dict(eta_w=0.05), dict(eta_w=0.05)),
    ("gtd2", dict(eta_w=0.02), dict(eta_w=0.02)),
    ("target", dict(tau=0.05), dict(tau=0.05)),
    ("target", dict(target_period=25), dict(period=25)),
]


@pytest.mark.parametrize("algo,kw,replay_kw", CASES)
@pytest.mark.parametrize("alpha,beta", [(0.0, 0.0), (0.3, 0.2), (1.0, 0.0), (-0.5, 1.2)])
def test_algorithms_equal_a_numpy_replay_of_their_formula(algo, kw, replay_kw, alpha, beta):
    iters, eta = 1500, 2e-3
    want = replay(algo, alpha, beta, iters, eta, **replay_kw)
    for method in ("power", "iterate"):
        got = cn.solve(cn.baird(), alpha, beta, iters, eta=eta, method=method, algorithm=algo, **kw)
        assert got.ln_v == pytest.approx(want, rel=1e-9, abs=1e-9), (method, got.ln_v, want)


def test_algorithm_grid_equals_cli_and_summary_records_it(cli, tmp_path):
    cli("phase-diagram", "--algorithm", "tdc", "--eta-w", "0.02", "--alpha=-1:2:21",
        "--beta=-1:2:17", "--iters", "5000", "--out", tmp_path)
    res = cn.phase_diagram(cn.baird(), alpha="-1:2:21", beta="-1:2:17", iters=5000,
                           algorithm="tdc", eta_w=0.02)
    assert np.array_equal(bits(res.ln_v), bits(np.load(tmp_path / "grid.npy")))
    assert np.array_equal(bits(res.rate), bits(np.load(tmp_path / "rate.npy")))
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["algorithm"] == {"name": "tdc", "eta_w": 0.02}


def test_td0_summary_has_no_algorithm_field(cli, tmp_path):
    cli("phase-diagram", "--alpha=0:1:3", "--beta=0:1:3", "--iters", "100", "--out", tmp_path)
    assert "algorithm" not in json.loads((tmp_path / "summary.json").read_text())


@pytest.mark.parametrize("kw,msg", [
    (dict(algorithm="sarsa"), "algorithm: \"sarsa\" is not one of td0, td-lambda, etd, tdc, gtd2, target"),
    (dict(algorithm="tdc", tau=0.1), "--tau: used only by --algorithm target, not by --algorithm tdc"),
    (dict(algorithm="td-lambda", trace_decay=2.0), "--trace-decay: value 2 is outside [0, 1]"),
    (dict(algorithm="target", tau=0.1, target_period=5), "--target-period 5: a hard copy"),
])
def test_algorithm_keywords_are_validated(kw, msg):
    with pytest.raises(ValueError) as e:
        cn.solve(cn.baird(), 0.0, 0.0, 10, **kw)
    assert str(e.value).startswith(msg), str(e.value)


def test_td_lambda_on_a_problem_without_transitions_is_refused():
    phi, p, d, r, theta0 = baird_arrays()
    prob = cn.Problem(weights=d, phi=phi, next_phi=p @ phi, reward=r, theta0=theta0, name="rows")
    with pytest.raises(ValueError, match="needs the target policy's transitions"):
        cn.solve(prob, 0.0, 0.0, 10, algorithm="td-lambda")


def test_any_two_parameters_as_axes_equal_cli(cli, tmp_path):
    cli("phase-diagram", "--algorithm", "target", "--eta", "log:1e-3:1e-1:6", "--tau",
        "0.01:0.5:5", "--alpha", "0.25", "--iters", "3000", "--out", tmp_path)
    res = cn.phase_diagram(cn.baird(), algorithm="target", eta="log:1e-3:1e-1:6",
                           tau=np.linspace(0.01, 0.5, 5), alpha=0.25, iters=3000)
    assert res.ln_v.shape == (5, 6)
    assert np.array_equal(bits(res.ln_v), bits(np.load(tmp_path / "grid.npy")))
    assert np.array_equal(bits(res.rate), bits(np.load(tmp_path / "rate.npy")))
    s = json.loads((tmp_path / "summary.json").read_text())
    assert [a["name"] for a in s["axes"]] == ["eta", "tau"]
    assert res.summary["axes"][0]["values"] == s["axes"][0]["values"]
    assert np.array_equal(res.alpha, np.array(s["eta"]))
    with pytest.raises(ValueError, match="eta, tau, gamma: 3 axes given|eta, gamma, tau: 3 axes given"):
        cn.phase_diagram(cn.baird(), algorithm="target", eta="log:1e-3:1e-1:3",
                         tau=[0.1, 0.2], gamma=[0.5, 0.9])


SAMPLED_CASES = [("batch", []), ("running", ["--momentum", "0.1"]), ("stats-batch:64", []),
                 ("exact", []), ("exact", ["--scale", "joint-std"]),
                 ("batch", ["--scale", "joint-std"]), ("stats-batch:64", ["--scale", "joint-std"]),
                 ("running", ["--momentum", "0.1", "--scale", "joint-std"]),
                 ("running", ["--momentum", "0.1", "--scale", "joint-std", "--r-max", "1.2",
                              "--d-max", "0.3", "--norm-eps", "1e-3"])]


@pytest.mark.parametrize("recenter,extra", SAMPLED_CASES)
def test_sampled_run_equals_a_numpy_replay_of_its_minibatches(cli, tmp_path, recenter, extra):
    """One pixel's sampled trajectory, replayed in NumPy from the row counts `--trace`
    exports: the same ln V̄ to 1e-12. joint-std divides by the joint batch's standard
    deviation about its ½–½ mean; `running` with joint-std is CrossRenorm's renorm against
    the running averages before the update (docs/method.md, "Sampled TD")."""
    iters, batch, eta, alpha, beta = 3000, 16, 2e-3, 0.3, 0.6
    cli("sampled", f"--alpha={alpha}:{alpha}:1", f"--beta={beta}:{beta}:1", "--iters", iters,
        "--batch", batch, "--eta", eta, "--seeds", 1, "--recenter", recenter, *extra,
        "--trace", "0/0", "--out", tmp_path)
    flag = lambda name, default: float(extra[extra.index(name) + 1]) if name in extra else default
    scaled = "joint-std" in extra
    eps, r_max, d_max = flag("--norm-eps", 1e-5), flag("--r-max", 3.0), flag("--d-max", 5.0)
    counts = np.load(tmp_path / "trace.npy")
    phi, p, d, r, theta = baird_arrays()
    nxt = p @ phi
    m_exact = alpha * d @ phi + beta * d @ nxt
    if scaled:
        mbar = 0.5 * (d @ phi + d @ nxt)
        var = 0.5 * d @ (phi - mbar) ** 2 + 0.5 * d @ (nxt - mbar) ** 2
        scale_exact = 1 / np.sqrt(var + eps)
    else:
        scale_exact = np.ones(8)
    stats = recenter.startswith("stats-batch")
    assert counts.shape == ((2 if stats else 1) * iters, 7)
    unbias = 2 * batch / (2 * batch - 1)
    run_mean = run_var = None
    for t in range(iters):
        c = counts[2 * t] if stats else counts[t]
        if recenter == "exact":
            a, off = scale_exact, -scale_exact * m_exact
        else:
            sc = counts[2 * t + 1] if stats else c
            w = sc / sc.sum()
            m = alpha * w @ phi + beta * w @ nxt
            mbar = 0.5 * (w @ phi + w @ nxt)
            var = 0.5 * w @ (phi - mbar) ** 2 + 0.5 * w @ (nxt - mbar) ** 2
            sd = np.sqrt(var + eps) if scaled else np.ones(8)
            a, off = 1 / sd, -m / sd
            if recenter == "running":
                if run_mean is None:
                    run_mean, run_var = m, var * unbias
                else:
                    if scaled:
                        sr = np.sqrt(run_var + eps)
                        rr = np.clip(sd / sr, 1 / r_max, r_max)
                        dd = np.clip((m - run_mean) / sr, -d_max, d_max)
                        a, off = rr / sd, dd - rr * m / sd
                    else:
                        a, off = np.ones(8), -run_mean
                    run_mean = 0.9 * run_mean + 0.1 * m
                    run_var = 0.9 * run_var + 0.1 * var * unbias
        ft, fn = phi * a + off, nxt * a + off
        delta = r + GAMMA * fn @ theta - ft @ theta
        theta = theta + eta * ft.T @ (c / batch * delta)
    want = np.log(np.sum(d * np.abs(((phi - m_exact) * scale_exact) @ theta)))
    got = np.load(tmp_path / "ln_v_median.npy")[0, 0]
    assert got == pytest.approx(want, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("recenter,extra", [("exact", []), ("batch", ["--scale", "joint-std"]),
                                            ("stats-batch:32", [])])
def test_sampled_transitions_equal_a_numpy_replay(cli, tmp_path, recenter, extra):
    """--transitions on Baird, replayed from the exported (s, a, s′) of every draw:
    δ = r + γ φ̃(s′)ᵀθ − φ̃(s)ᵀθ weighted by ρ = π(a|s)/μ(a|s) (0 dashed, 7 solid), the
    on-policy mean ρ-weighted; the same ln V̄ to 1e-12."""
    iters, batch, eta, alpha, beta = 500, 16, 2e-3, 0.3, 0.6
    cli("sampled", f"--alpha={alpha}", f"--beta={beta}:{beta}:1", "--iters", iters,
        "--batch", batch, "--eta", eta, "--seeds", 1, "--recenter", recenter, *extra,
        "--transitions", "--trace", "0/0", "--out", tmp_path)
    draws = np.load(tmp_path / "trace.npy").astype(int)
    phi, p, d, r, theta = baird_arrays()
    nxt = p @ phi
    m_exact = alpha * d @ phi + beta * d @ nxt
    rho = np.array([0.0, 7.0])  # π/μ: dashed (6/7 → 0), solid (1/7 → 1)
    scaled = "joint-std" in extra
    n_stats = 32 if recenter.startswith("stats") else 0
    assert draws.shape == (iters * (batch + n_stats), 3)
    at = 0
    for t in range(iters):
        mb = draws[at:at + batch]
        sb = draws[at + batch:at + batch + n_stats] if n_stats else mb
        at += batch + n_stats
        if recenter == "exact":
            a, off = np.ones(8), -m_exact
        else:
            w_on = rho[sb[:, 1]] / len(sb)
            mean, mean_next = phi[sb[:, 0]].mean(0), w_on @ phi[sb[:, 2]]
            m = alpha * mean + beta * mean_next
            sd = np.ones(8)
            if scaled:
                mbar = 0.5 * (mean + mean_next)
                var = 0.5 * ((phi[sb[:, 0]] - mbar) ** 2).mean(0) + 0.5 * w_on @ (phi[sb[:, 2]] - mbar) ** 2
                sd = np.sqrt(var + 1e-5)
            a, off = 1 / sd, -m / sd
        ft, fn = phi[mb[:, 0]] * a + off, phi[mb[:, 2]] * a + off
        delta = rho[mb[:, 1]] * (GAMMA * fn @ theta - ft @ theta)
        theta = theta + eta * ft.T @ delta / batch
    scale = np.ones(8)
    if scaled:
        mbar = 0.5 * (d @ phi + d @ nxt)
        scale = 1 / np.sqrt(0.5 * d @ (phi - mbar) ** 2 + 0.5 * d @ (nxt - mbar) ** 2 + 1e-5)
    want = np.log(np.sum(d * np.abs(((phi - m_exact) * scale) @ theta)))
    got = np.load(tmp_path / "ln_v_median.npy")[0, 0]
    assert got == pytest.approx(want, rel=1e-12, abs=1e-12)
    assert json.loads((tmp_path / "summary.json").read_text())["transitions"] is True


@pytest.mark.parametrize("scale", [None, "joint-std"])
def test_sampled_equals_the_cli_files(cli, tmp_path, scale):
    flags = ["--alpha=-1:2:4", "--beta=0:1:3", "--iters", "2000", "--batch", "32", "--seeds", "3",
             "--recenter", "running", "--momentum", "0.1", "--run-seed", "5", "--trace", "3/1"]
    kw = {}
    if scale:
        flags += ["--scale", scale, "--r-max", "2", "--d-max", "1"]
        kw = dict(scale=scale, r_max=2.0, d_max=1.0)
    cli("sampled", *flags, "--out", tmp_path / "cli")
    res = cn.sampled(cn.baird(), alpha="-1:2:4", beta="0:1:3", iters=2000, batch=32, seeds=3,
                     recenter="running", momentum=0.1, run_seed=5, trace=(3, 1), out=tmp_path / "py",
                     **kw)
    assert res["trace"].shape == (2000, 7)
    assert np.array_equal(res["trace"], np.load(tmp_path / "cli" / "trace.npy"))
    assert (tmp_path / "cli" / "trace.npy").read_bytes() == (tmp_path / "py" / "trace.npy").read_bytes()
    for name in ["divergence", "ln_v_median", "ln_v_q25", "expected_ln_v", "expected_verdict"]:
        assert np.array_equal(bits(res[name]), bits(np.load(tmp_path / "cli" / f"{name}.npy"))), name
        assert (tmp_path / "cli" / f"{name}.npy").read_bytes() == (tmp_path / "py" / f"{name}.npy").read_bytes()
    assert res["summary"]["recenter"] == "running"
    assert res["summary"]["scale"] == (scale or "none")
    with pytest.raises(ValueError, match="--batch: value 0 is invalid"):
        cn.sampled(cn.baird(), batch=0)
    with pytest.raises(ValueError, match="--recenter \"median\""):
        cn.sampled(cn.baird(), recenter="median")
    with pytest.raises(ValueError, match="scale"):
        cn.sampled(cn.baird(), scale="median")
    with pytest.raises(ValueError, match="--trace \"12/0\": expected P/S with pixel P < 12"):
        cn.sampled(cn.baird(), alpha="-1:2:4", beta="0:1:3", iters=10, trace=(12, 0))


def test_sampled_axes_equal_the_cli(cli, tmp_path):
    """B and κ as the axes, from the Python keywords as from the CLI's flags."""
    cli("sampled", "--batch", "log:16:64:3", "--momentum", "0.05:0.2:2", "--recenter", "running",
        "--alpha", "0.3", "--beta", "0.6", "--iters", "1000", "--seeds", "2", "--out", tmp_path)
    res = cn.sampled(cn.baird(), batch=[16, 32, 64], momentum="0.05:0.2:2", recenter="running",
                     alpha=0.3, beta=0.6, iters=1000, seeds=2)
    assert res["divergence"].shape == (2, 3)
    assert np.array_equal(res["alpha"], [16, 32, 64])
    for name in ["ln_v_median", "expected_ln_v"]:
        assert np.array_equal(bits(res[name]), bits(np.load(tmp_path / f"{name}.npy"))), name
    assert [a["name"] for a in res["summary"]["axes"]] == ["batch", "momentum"]
    with pytest.raises(ValueError, match="a range is an axis of --recenter running only"):
        cn.sampled(cn.baird(), batch=[16, 32], momentum=[0.1, 0.2], iters=10)


def test_stress_algorithm_equals_cli(cli, tmp_path):
    cli("stress", "--family", "dense", "--states", "7", "--features", "4", "--count", "200",
        "--algorithm", "target", "--tau", "0.05", "--out", tmp_path)
    res = cn.stress("dense", 7, 4, 200, algorithm="target", tau=0.05)
    cli_rates = np.load(tmp_path / "rates-dense.npy")
    assert np.array_equal(bits(res.rates["dense"]), bits(cli_rates))
    assert res.summary["config"]["algorithm"] == {"name": "target", "tau": 0.05}
    with pytest.raises(ValueError, match="--lambda-star: defined for --algorithm td0 only"):
        cn.stress("dense", 7, 4, 10, algorithm="tdc", lambda_star=True)


def test_sampled_transitions_equal_the_cli(cli, tmp_path):
    cli("sampled", "--alpha=0:1:2", "--beta=0:1:2", "--iters", "500", "--batch", "32", "--seeds", "2",
        "--transitions", "--out", tmp_path)
    res = cn.sampled(cn.baird(), alpha="0:1:2", beta="0:1:2", iters=500, batch=32, seeds=2,
                     transitions=True)
    assert np.array_equal(bits(res["ln_v_median"]), bits(np.load(tmp_path / "ln_v_median.npy")))
    assert res["summary"]["transitions"] is True
    custom = cn.Problem(weights=np.full(7, 1 / 7), phi=np.eye(7, 8), next_phi=np.eye(7, 8),
                        reward=np.zeros(7), theta0=np.ones(8))
    with pytest.raises(ValueError, match="--transitions: problem custom is not an MDP"):
        cn.sampled(custom, iters=10, transitions=True)
