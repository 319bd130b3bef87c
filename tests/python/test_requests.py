"""Python and the CLI build the same typed requests: stress equals the CLI's (summary,
counterexamples, the output directory) apart from the timing; one verdict encoding
(the CLI's 0/1/2) with named constants; the heatmap's vmax and colour range come from
the library."""
import json
import os
import re

import numpy as np
import pytest

import crossnorm as cn
from conftest import bits, read_summary

STRESS_FLAGS = ["--family", "dense,star", "--states", "6", "--features", "4", "--count", "90",
                "--seed", "3", "--points", "0.5:0.5,2:-1", "--line", "3", "--l2", "1e-4",
                "--lambda-star", "--max-counterexamples", "4"]
STRESS_KW = dict(seed=3, points=[(0.5, 0.5), (2.0, -1.0)], line=3, l2=1e-4, lambda_star=True,
                 max_counterexamples=4)


def without_timing(s):
    s = dict(s)
    assert set(s.pop("timing")) == {"seconds", "mdps_per_second", "threads"}
    return s


def test_stress_equals_the_clis_summary_apart_from_timing(cli, tmp_path):
    cli("stress", *STRESS_FLAGS, "--out", tmp_path / "cli")
    res = cn.stress(["dense", "star"], 6, 4, 90, **STRESS_KW)
    want = read_summary(tmp_path / "cli")
    assert without_timing(res.summary) == without_timing(want)
    assert want["counterexamples_saved"] > 0
    index = json.loads((tmp_path / "cli" / "counterexamples" / "index.json").read_text())
    assert res.counterexamples == index
    for fam in ["dense", "star"]:
        assert np.array_equal(bits(res.rates[fam]), bits(np.load(tmp_path / "cli" / f"rates-{fam}.npy")))
        assert np.array_equal(bits(res.lambda_star[fam]),
                              bits(np.load(tmp_path / "cli" / f"lambda-{fam}.npy")))
    # The keywords' defaults are the flags' (no keyword: the CLI without the flag).
    cli("stress", "--family", "sparse", "--states", "5", "--features", "3", "--count", "40",
        "--out", tmp_path / "plain")
    plain = cn.stress("sparse", 5, 3, 40)
    assert without_timing(plain.summary) == without_timing(read_summary(tmp_path / "plain"))


def normalized(text):
    """summary.json's text with the timing values taken out."""
    return re.sub(r'"(seconds|mdps_per_second)": [-0-9.e+]+', r'"\1": T', text)


def test_stress_out_writes_the_clis_files(cli, tmp_path):
    cli("stress", *STRESS_FLAGS, "--out", tmp_path / "cli")
    cn.stress("dense,star", 6, 4, 90, out=tmp_path / "py", **STRESS_KW)

    def tree(d):
        return sorted(os.path.relpath(os.path.join(r, f), d)
                      for r, _, fs in os.walk(d) for f in fs)

    assert tree(tmp_path / "py") == tree(tmp_path / "cli")
    for name in tree(tmp_path / "cli"):
        a, b = (tmp_path / "py" / name).read_bytes(), (tmp_path / "cli" / name).read_bytes()
        if name == "summary.json":
            assert normalized(a.decode()) == normalized(b.decode())
        else:
            assert a == b, name


def test_stress_keywords_are_validated_with_cli_messages(tmp_path):
    with pytest.raises(ValueError, match=r"--states: value -1 is invalid"):
        cn.stress("dense", -1, 3, 10)
    with pytest.raises(ValueError, match=r"--points\[1\]: \(α, β\) = \(NaN, 0\) is not finite"):
        cn.stress("dense", 5, 3, 10, points=[(0.5, 0.5), (float("nan"), 0.0)])
    with pytest.raises(ValueError, match=r"--points \"0.5\": item \"0.5\" is not of the form a:b"):
        cn.stress("dense", 5, 3, 10, points="0.5")
    with pytest.raises(ValueError, match=r"--family: unknown family \"ring\""):
        cn.stress(["dense", "ring"], 5, 3, 10)
    with pytest.raises(ValueError, match=r"--actions: value 3 is invalid for family star"):
        cn.stress("star", 5, 3, 10, actions=3)
    with pytest.raises(ValueError, match="feature_kind"):
        cn.stress("dense", 5, 3, 10, feature_kind="pixels")
    with pytest.raises(ValueError, match=r"--l2"):
        cn.stress("dense", 5, 3, 10, l2=-1.0)
    # Nothing is written when the keywords are refused.
    with pytest.raises(ValueError):
        cn.stress("dense", 5, 3, 0, out=tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_verdict_codes_are_the_clis(cli, tmp_path):
    assert (cn.CONVERGES, cn.DIVERGES, cn.MARGINAL) == (0, 1, 2)
    # A tile's pixels.npy stores the verdict code in its third column.
    cli("phase-diagram", "--alpha=-1:2:21", "--beta=-1:2:17", "--tile", "0/1", "--out", tmp_path)
    res = cn.phase_diagram(cn.baird(), alpha="-1:2:21", beta="-1:2:17")
    assert res.verdict.dtype == np.int8
    codes = np.load(tmp_path / "pixels.npy")[:, 2]
    assert np.array_equal(res.verdict.ravel().astype(np.float64), codes)
    s = read_summary(tmp_path)
    for code, key in [(cn.CONVERGES, "converging"), (cn.DIVERGES, "diverging"),
                      (cn.MARGINAL, "marginal")]:
        assert (res.verdict == code).sum() == s[key]
    assert s["converging"] > 0 and s["diverging"] > 0
    # Each pixel's code is its verdict's (solve names it).
    names = {cn.CONVERGES: "converges", cn.DIVERGES: "diverges", cn.MARGINAL: "marginal"}
    for ib, ia in [(0, 0), (8, 10), (16, 20)]:
        pt = cn.solve(cn.baird(), res.alpha[ia], res.beta[ib])
        assert pt.verdict == names[int(res.verdict[ib, ia])]


def colour_range_of_arrays(res, vmax):
    """The heatmap's colour range computed here from the arrays (a check of the library's)."""
    ln_v, floor_px, floor = res.ln_v, res.pixel_floor, res.floor
    ok = np.isfinite(ln_v) & ~(ln_v < floor_px)
    if ok.any():
        lo, hi = ln_v[ok].min(), ln_v[ok].max()
    else:
        lo = floor if np.isfinite(floor) else 0.0
        hi = lo + 1.0
    if np.isfinite(floor):
        lo = max(lo, floor)
    if vmax is not None and np.isfinite(vmax):
        hi = min(hi, vmax)
    if not hi - lo >= 1e-9:
        hi = lo + 1.0
    return float(lo), float(hi)


def test_vmax_and_colour_range_come_from_the_library(cli, tmp_path):
    cli("phase-diagram", "--alpha=-1:2:31", "--beta=-1:2:31", "--out", tmp_path / "a")
    res = cn.phase_diagram(cn.baird(), alpha="-1:2:31", beta="-1:2:31")
    assert res.vmax == res.summary["vmax"] == read_summary(tmp_path / "a")["vmax"]
    assert cn.plot.default_vmax(res) == res.vmax
    assert res.colour_range(res.vmax) == colour_range_of_arrays(res, res.vmax)
    assert res.colour_range() == colour_range_of_arrays(res, None)
    assert res.colour_range()[1] > res.vmax  # Baird's diverging pixels saturate
    assert cn.plot.colour_range(res, res.vmax) == res.colour_range(res.vmax)
    # A vmax given is the run's (summary.json's, the heatmap's).
    cli("phase-diagram", "--alpha=-1:2:31", "--beta=-1:2:31", "--vmax", "12.5", "--out",
        tmp_path / "b")
    given = cn.phase_diagram(cn.baird(), alpha="-1:2:31", beta="-1:2:31", vmax=12.5)
    assert given.vmax == 12.5 == read_summary(tmp_path / "b")["vmax"]
    assert given.colour_range(given.vmax)[1] == 12.5


def test_heatmap_uses_the_results_vmax():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = cn.phase_diagram(cn.baird(), alpha="-1:2:21", beta="-1:2:21", vmax=10.0)
    ax = cn.plot.heatmap(res)
    bar = ax.figure.axes[-1]  # the colour bar's axes
    assert bar.get_ylim() == pytest.approx(res.colour_range(10.0))
    assert res.colour_range(10.0)[1] == 10.0
    plt.close(ax.figure)
