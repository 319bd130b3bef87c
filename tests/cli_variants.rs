//! End-to-end tests of the variant flags (`--scale`, `--feature-norm`, `--norm-eps`,
//! `--l2`, `--lambda-star`, `--contraction`) of `phase-diagram`, `stress` and `sweep`:
//! the real binary, a fresh temporary directory each.
use std::path::Path;

mod common;
use common::{crossnorm, summary};

const GRID: [&str; 3] = ["--alpha=-1:2:9", "--beta=-1:2:7", "--iters=2000"];

fn run(args: &[&str], out: &Path) {
    crossnorm()
        .args(args)
        .arg("--out")
        .arg(out)
        .assert()
        .success();
}

/// `base` run in `n` parts (`--{flag}=i/n`, into `dir/{flag}{i}`), then merged with
/// `{command} merge` into `dir/merged`: (the part directories, the merged one).
fn run_parts_and_merge(
    dir: &Path,
    base: &[&str],
    flag: &str,
    n: usize,
) -> (Vec<std::path::PathBuf>, std::path::PathBuf) {
    let parts: Vec<_> = (0..n)
        .map(|i| {
            let d = dir.join(format!("{flag}{i}"));
            let part = format!("--{flag}={i}/{n}");
            let mut a = base.to_vec();
            a.push(&part);
            run(&a, &d);
            d
        })
        .collect();
    let merged = dir.join("merged");
    crossnorm()
        .args([base[0], "merge"])
        .args(&parts)
        .arg("--out")
        .arg(&merged)
        .assert()
        .success();
    (parts, merged)
}

fn npy(p: &Path) -> ndarray::Array2<f64> {
    ndarray_npy::read_npy(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn phase_diagram_variant_writes_lambda_star_contraction_and_records_the_variant() {
    let dir = tempfile::tempdir().unwrap();
    let (out, plain) = (dir.path().join("js"), dir.path().join("plain"));
    let mut args = vec!["phase-diagram", "--scale", "joint-std", "--l2", "0.01"];
    args.extend(["--lambda-star", "--contraction"]);
    args.extend(GRID);
    run(&args, &out);
    let mut p = vec!["phase-diagram"];
    p.extend(GRID);
    run(&p, &plain);
    for f in [
        "lambda_star.npy",
        "lambda_star.png",
        "contraction.npy",
        "heatmap.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    for f in ["lambda_star.npy", "contraction.npy"] {
        assert!(
            !plain.join(f).exists(),
            "{f} written without being asked for"
        );
    }
    let (ls, c) = (
        npy(&out.join("lambda_star.npy")),
        npy(&out.join("contraction.npy")),
    );
    assert_eq!(ls.shape(), &[7, 9]);
    assert!(c.iter().all(|v| *v == 0.0 || *v == 1.0));
    assert!(ls.iter().all(|v| !v.is_nan() && *v >= 0.0));
    let s = summary(&out);
    assert_eq!(s["scale"], "joint-std");
    assert_eq!(s["feature_norm"], "none");
    assert_eq!(s["norm_eps"], 1e-5);
    assert_eq!(s["l2"], 0.01);
    assert_eq!(
        s["contraction"]["contracting"].as_u64().unwrap(),
        c.iter().filter(|v| **v == 1.0).count() as u64
    );
    assert_eq!(
        s["lambda_star"]["zero"].as_u64().unwrap(),
        ls.iter().filter(|v| **v == 0.0).count() as u64
    );
    // The default records no variant, and its problem.json is the same untransformed problem.
    let d = summary(&plain);
    for key in [
        "scale",
        "feature_norm",
        "norm_eps",
        "l2",
        "lambda_star",
        "contraction",
    ] {
        assert!(d.get(key).is_none(), "default summary has {key}");
    }
    assert_eq!(
        std::fs::read(out.join("problem.json")).unwrap(),
        std::fs::read(plain.join("problem.json")).unwrap()
    );
    // λ* = 0 exactly where λ = 0 converges: pixels converging at λ = 0.01 include them.
    let rate = npy(&out.join("rate.npy"));
    for (l, r) in ls.iter().zip(rate.iter()) {
        if *l < 0.01 * (1.0 - 1e-9) {
            assert!(*r < 0.0, "λ* = {l} < λ = 0.01 but rate {r}");
        }
    }
}

/// A run can be redone from its two files: problem.json plus summary.json's variant.
#[test]
fn a_variant_run_is_redone_from_problem_json_and_summary() {
    let dir = tempfile::tempdir().unwrap();
    let first = dir.path().join("first");
    let mut args = vec![
        "phase-diagram",
        "--feature-norm",
        "layernorm",
        "--l2",
        "1e-3",
    ];
    args.extend(GRID);
    run(&args, &first);
    let s = summary(&first);
    let problem = first.join("problem.json");
    let (eps, l2) = (s["norm_eps"].to_string(), s["l2"].to_string());
    let redo = dir.path().join("redo");
    let mut again = vec!["phase-diagram", "--problem", problem.to_str().unwrap()];
    again.extend(["--feature-norm", s["feature_norm"].as_str().unwrap()]);
    again.extend([
        "--scale",
        s["scale"].as_str().unwrap(),
        "--norm-eps",
        &eps,
        "--l2",
        &l2,
    ]);
    again.extend(GRID);
    run(&again, &redo);
    for f in ["grid.npy", "rate.npy"] {
        assert_eq!(
            std::fs::read(first.join(f)).unwrap(),
            std::fs::read(redo.join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn tiles_with_lambda_star_merge_like_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let mut base = vec![
        "phase-diagram",
        "--feature-norm",
        "layernorm",
        "--lambda-star",
        "--contraction",
    ];
    base.extend(GRID);
    let one = dir.path().join("one");
    run(&base, &one);
    let (tiles, merged) = run_parts_and_merge(dir.path(), &base, "tile", 3);
    for f in ["grid.npy", "rate.npy", "lambda_star.npy", "contraction.npy"] {
        assert_eq!(
            std::fs::read(merged.join(f)).unwrap(),
            std::fs::read(one.join(f)).unwrap(),
            "{f}"
        );
    }
    let (m, o) = (summary(&merged), summary(&one));
    for key in ["feature_norm", "lambda_star", "contraction", "converging"] {
        assert_eq!(m[key], o[key], "{key}");
    }
    // A tile of another variant does not merge.
    let other = dir.path().join("other");
    let mut a = vec!["phase-diagram", "--tile=2/3"];
    a.extend(GRID);
    run(&a, &other);
    crossnorm()
        .args(["phase-diagram", "merge"])
        .args([&tiles[0], &tiles[1], &other])
        .arg("--out")
        .arg(dir.path().join("bad"))
        .assert()
        .code(2);
}

const STRESS: [&str; 8] = [
    "stress",
    "--family",
    "dense,star",
    "--states",
    "6",
    "--features",
    "4",
    "--seed=3",
];

#[test]
fn stress_variant_reports_lambda_star_and_shards_merge() {
    let dir = tempfile::tempdir().unwrap();
    let variant = [
        "--feature-norm",
        "layernorm",
        "--l2",
        "1e-3",
        "--lambda-star",
    ];
    let one = dir.path().join("one");
    let mut a: Vec<&str> = STRESS.to_vec();
    a.extend(variant);
    a.extend(["--count", "120"]);
    run(&a, &one);
    let s = summary(&one);
    assert_eq!(s["config"]["feature_norm"], "layernorm");
    assert_eq!(s["config"]["l2"], 1e-3);
    assert_eq!(s["config"]["lambda_star"], true);
    let lam = npy(&one.join("lambda-dense.npy"));
    let pts = s["config"]["points"].as_array().unwrap().len();
    assert_eq!(lam.shape(), &[120, pts]);
    let stats = &s["families"][0]["points"][0]["lambda_star"];
    let total: u64 = ["zero", "positive", "infinite", "undetermined"]
        .iter()
        .map(|k| stats[k].as_u64().unwrap())
        .sum();
    assert_eq!(total, 120);
    assert_eq!(
        stats["zero"].as_u64().unwrap(),
        lam.column(0).iter().filter(|v| **v == 0.0).count() as u64
    );
    // MDPs that converge at λ = 1e-3 have λ* < 1e-3 (up to the threshold itself).
    let rates = npy(&one.join("rates-dense.npy"));
    for (l, r) in lam.iter().zip(rates.iter()) {
        if *r < -1e-12 {
            assert!(
                *l <= 1e-3 * (1.0 + 1e-6),
                "converges at λ = 1e-3 with λ* = {l}"
            );
        }
    }
    let (parts, merged) = run_parts_and_merge(dir.path(), &a, "shard", 2);
    for f in ["rates-dense.npy", "lambda-dense.npy", "lambda-star.npy"] {
        assert_eq!(
            std::fs::read(merged.join(f)).unwrap(),
            std::fs::read(one.join(f)).unwrap(),
            "{f}"
        );
    }
    assert_eq!(summary(&merged)["families"], s["families"]);
    // The default sweep's outputs do not merge with the variant's.
    let plain = dir.path().join("plain");
    let mut c: Vec<&str> = STRESS.to_vec();
    c.extend(["--count", "120", "--shard=1/2"]);
    run(&c, &plain);
    let out = crossnorm()
        .args(["stress", "merge"])
        .arg(&parts[0])
        .arg(&plain)
        .arg("--out")
        .arg(dir.path().join("bad"))
        .assert()
        .code(2);
    let err = String::from_utf8(out.get_output().stderr.clone()).unwrap();
    assert!(err.contains("config."), "{err}");
}

/// `sweep phase-diagram` passes the variant flags to its tiles: collected, it equals
/// one run.
#[test]
fn sweep_phase_diagram_passes_the_variant_through() {
    let dir = tempfile::tempdir().unwrap();
    let grid = [
        "--scale",
        "joint-std",
        "--lambda-star",
        "--alpha=-1:2:7",
        "--beta=-1:2:5",
        "--iters=1000",
    ];
    let sweep = dir.path().join("sweep");
    let mut a = vec!["sweep", "phase-diagram", "--tiles", "2"];
    a.extend(grid);
    run(&a, &sweep);
    crossnorm()
        .args(["sweep", "collect"])
        .arg(&sweep)
        .assert()
        .success();
    let one = dir.path().join("one");
    let mut b = vec!["phase-diagram"];
    b.extend(grid);
    run(&b, &one);
    for f in ["grid.npy", "lambda_star.npy"] {
        assert_eq!(
            std::fs::read(sweep.join("merged").join(f)).unwrap(),
            std::fs::read(one.join(f)).unwrap(),
            "{f}"
        );
    }
}

/// Bad variant input: one line on stderr, exit 2, nothing written.
#[test]
fn bad_variant_input_is_one_line_exit_2_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    // A moments-only problem (a buffer's), without next_sq as files written before it.
    let moments = dir.path().join("moments.json");
    std::fs::write(
        &moments,
        r#"{"name": "m", "gamma": 0.9, "theta0": [1, 1],
            "moments": {"mu": [0.5, 1], "mu_next": [0.4, 1], "c": [[0.5, 0.5], [0.5, 1]],
                        "x": [[0.3, 0.4], [0.5, 1]], "b": [0, 0], "rbar": 0},
            "eval_phi": [[1, 1], [0, 1]]}"#,
    )
    .unwrap();
    let m = moments.to_str().unwrap();
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (vec!["phase-diagram", "--l2", "-0.1"], vec!["--l2", "-0.1"]),
        (vec!["phase-diagram", "--l2", "nan"], vec!["--l2", "NaN"]),
        (
            vec!["phase-diagram", "--scale", "joint-std", "--norm-eps", "0"],
            vec!["--norm-eps", "0"],
        ),
        (
            vec![
                "phase-diagram",
                "--feature-norm",
                "layernorm",
                "--norm-eps=-1",
            ],
            vec!["--norm-eps", "-1"],
        ),
        (
            vec!["phase-diagram", "--norm-eps", "inf"],
            vec!["--norm-eps", "inf"],
        ),
        (
            vec![
                "phase-diagram",
                "--problem",
                m,
                "--feature-norm",
                "layernorm",
            ],
            vec!["moments.json", "features --feature-norm layernorm"],
        ),
        (
            vec!["phase-diagram", "--problem", m, "--scale", "joint-std"],
            vec!["moments.json", "moments.next_sq"],
        ),
        (
            vec![
                "stress",
                "--family",
                "dense",
                "--states",
                "4",
                "--features",
                "3",
                "--count",
                "5",
                "--l2=-1",
            ],
            vec!["--l2", "-1"],
        ),
    ];
    for (i, (args, needles)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("out{i}"));
        let assert = crossnorm()
            .args(args)
            .args(GRID.iter().filter(|_| args[0] == "phase-diagram"))
            .arg("--out")
            .arg(&out)
            .assert()
            .code(2);
        let stderr = String::from_utf8(assert.get_output().stderr.clone()).unwrap();
        assert_eq!(
            stderr.trim_end().lines().count(),
            1,
            "{args:?}: one line: {stderr}"
        );
        for n in needles {
            assert!(stderr.contains(n), "{args:?}: expected {n:?} in: {stderr}");
        }
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    // The same moments file solves with the default variant (old files still load).
    run(
        &[
            "phase-diagram",
            "--problem",
            m,
            "--alpha=0:1:3",
            "--beta=0:1:3",
            "--iters=100",
        ],
        &dir.path().join("ok"),
    );
}

#[test]
fn search_climbs_the_variant_rate_and_its_counterexamples_reload_under_it() {
    // Under joint-std + ℓ2 the search maximizes the variant's rate at CrossNorm's point;
    // each saved counterexample diverges when drawn with the flags its comment names,
    // and the search report records the variant.
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("s");
    let variant = ["--scale", "joint-std", "--l2", "1e-4"];
    let mut a = vec![
        "stress",
        "--family",
        "sparse",
        "--states",
        "5",
        "--features",
        "4",
        "--count",
        "6",
        "--seed",
        "3",
        "--search",
        "--steps",
        "300",
    ];
    a.extend(variant);
    run(&a, &out);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("search.json")).unwrap()).unwrap();
    assert_eq!(report["config"]["scale"], "joint-std");
    assert_eq!(report["config"]["l2"], 1e-4);
    let mut saved = 0;
    for r in report["results"].as_array().unwrap() {
        assert!(r["final_rate"].as_f64().unwrap() >= r["start_rate"].as_f64().unwrap());
        let Some(f) = r["file"].as_str() else {
            continue;
        };
        saved += 1;
        let file = out.join("counterexamples").join(f);
        let mdp: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        let comment = mdp["comment"].as_str().unwrap();
        assert!(
            comment.ends_with("--problem THIS_FILE --scale joint-std --l2 0.0001"),
            "{comment}"
        );
        let one = [
            "--alpha",
            "0.5:0.5:1",
            "--beta",
            "0.5:0.5:1",
            "--iters",
            "1000",
        ];
        let with = t.path().join(format!("with-{f}"));
        let mut a = vec!["phase-diagram", "--problem", file.to_str().unwrap()];
        a.extend(one);
        a.extend(variant);
        run(&a, &with);
        assert_eq!(summary(&with)["diverging"], 1, "{f} under the variant");
        // The rate the report gives is the variant's, not plain recentering's.
        let rate = summary(&with)["points"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == "crossnorm")
            .unwrap()["rate"]
            .as_f64()
            .unwrap();
        let reported = r["final_rate"].as_f64().unwrap();
        assert!(
            (rate - reported).abs() <= 1e-12 * reported.abs().max(1e-6),
            "{f}: phase-diagram rate {rate} vs the search's {reported}"
        );
    }
    assert!(
        saved > 0,
        "no counterexample under the variant: the test shows nothing"
    );
    // --lambda-star stays refused with --search, in one line, exit 2.
    let bad = t.path().join("bad");
    let assert = crossnorm()
        .args(a_search_lambda())
        .arg("--out")
        .arg(&bad)
        .assert()
        .code(2);
    let stderr = String::from_utf8(assert.get_output().stderr.clone()).unwrap();
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("--lambda-star"), "{stderr}");
    assert!(!bad.exists());
}

fn a_search_lambda() -> Vec<&'static str> {
    vec![
        "stress",
        "--family",
        "sparse",
        "--states",
        "5",
        "--features",
        "4",
        "--count",
        "2",
        "--search",
        "--steps",
        "10",
        "--lambda-star",
    ]
}
