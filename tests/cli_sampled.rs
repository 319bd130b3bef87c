//! `crossnorm sampled`: same bytes on any thread count, the flags' errors, and the
//! sampled verdict meeting the expected one where it should.
use std::path::Path;
use std::time::Duration;

use assert_cmd::Command;

mod common;
use common::crossnorm;

fn sampled(out: &Path, threads: &str, extra: &[&str]) -> Command {
    let mut c = crossnorm();
    c.args([
        "--threads",
        threads,
        "sampled",
        "--alpha=-1:2:5",
        "--beta=-1:2:4",
        "--iters",
        "4000",
    ])
    .args(extra)
    .arg("--out")
    .arg(out);
    c.timeout(Duration::from_secs(120));
    c
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn same_bytes_on_one_and_two_threads_for_every_recentering() {
    let dir = tempfile::tempdir().unwrap();
    for (i, (rec, scale, transitions)) in [
        ("exact", "none", false),
        ("batch", "none", false),
        ("running", "none", false),
        ("stats-batch:512", "none", false),
        ("running", "joint-std", false),
        ("batch", "joint-std", true),
    ]
    .into_iter()
    .enumerate()
    {
        let (a, b) = (
            dir.path().join(format!("{i}-1")),
            dir.path().join(format!("{i}-2")),
        );
        let mut flags = vec![
            "--recenter",
            rec,
            "--scale",
            scale,
            "--batch",
            "32",
            "--seeds",
            "3",
        ];
        if transitions {
            flags.push("--transitions");
        }
        sampled(&a, "1", &flags).assert().success();
        sampled(&b, "2", &flags).assert().success();
        for f in [
            "divergence.npy",
            "ln_v_median.npy",
            "ln_v_q25.npy",
            "expected_ln_v.npy",
            "divergence.png",
            "agreement.png",
        ] {
            assert_eq!(read(&a.join(f)), read(&b.join(f)), "{rec}: {f}");
        }
        let s: serde_json::Value = serde_json::from_slice(&read(&a.join("summary.json"))).unwrap();
        assert_eq!(s["recenter"], rec);
        assert_eq!(s["scale"], scale);
        assert_eq!(s["seeds"], 3);
    }
}

#[test]
fn bad_flags_exit_2_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    for (args, want) in [
        (vec!["--batch", "0"], "error: --batch: value 0 is invalid"),
        (vec!["--seeds", "0"], "error: --seeds: value 0 is invalid"),
        (
            vec!["--recenter", "median"],
            "error: --recenter \"median\": expected exact, batch, running or stats-batch:N",
        ),
        (
            vec!["--recenter", "running", "--momentum", "2"],
            "error: --momentum: value 2 is outside (0, 1]",
        ),
        (
            vec!["--recenter", "stats-batch:0"],
            "error: --recenter \"stats-batch:0\"",
        ),
        (
            vec!["--threshold", "nan"],
            "error: --threshold: value NaN is invalid",
        ),
        (
            vec!["--scale", "joint-std", "--norm-eps", "0"],
            "error: --norm-eps: value 0 is invalid with --scale joint-std",
        ),
        (
            vec!["--r-max", "0.5"],
            "error: --r-max: value 0.5 is invalid, expected r_max ≥ 1",
        ),
        (
            vec!["--d-max", "-1"],
            "error: --d-max: value -1 is invalid, expected d_max ≥ 0",
        ),
        (
            vec!["--trace", "20/0", "--seeds", "3"],
            "error: --trace \"20/0\": expected P/S with pixel P < 20 and seed S < 3",
        ),
    ] {
        let out = dir.path().join("out");
        let o = sampled(&out, "2", &args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let line = String::from_utf8_lossy(&o.stderr)
            .lines()
            .next()
            .unwrap_or("")
            .to_string();
        assert!(line.starts_with(want), "{args:?}: {line}");
        assert!(!out.exists(), "{args:?}");
    }
}

/// With the exact mean and a large batch, the sampled runs diverge exactly where the
/// expected update does by the same rule (Baird, 20 pixels).
#[test]
fn exact_recentering_with_a_large_batch_meets_the_expected_verdict() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exact");
    let mut c = crossnorm();
    c.args([
        "sampled",
        "--alpha=-1:2:5",
        "--beta=-1:2:4",
        "--iters",
        "30000",
        "--seeds",
        "2",
        "--recenter",
        "exact",
        "--batch",
        "4096",
        "--out",
    ])
    .arg(&out);
    c.timeout(Duration::from_secs(300)).assert().success();
    let s: serde_json::Value = serde_json::from_slice(&read(&out.join("summary.json"))).unwrap();
    assert_eq!(s["agree"], 20, "{s}");
    assert!(s["sampled_diverging_pixels"].as_u64().unwrap() > 0, "{s}");
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&read(&dir.join("summary.json"))).unwrap()
}

fn npy(path: &Path) -> Vec<f64> {
    let a: ndarray::Array2<f64> = ndarray_npy::read_npy(path).unwrap();
    a.iter().copied().collect()
}

/// Any two of α, β, η, γ, B, κ as the axes: pixel (x, y) runs with those values (its
/// expected update too: η and γ enter it, B and κ do not), and pixel 0 is the run of
/// the same stream with the values given as scalars.
#[test]
fn batch_momentum_and_eta_gamma_axes() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, args: &[&str]| {
        let out = dir.path().join(name);
        let mut c = crossnorm();
        c.args(["sampled", "--iters", "3000", "--seeds", "2"])
            .args(args)
            .arg("--out")
            .arg(&out);
        c.timeout(Duration::from_secs(120)).assert().success();
        out
    };
    let bk = run(
        "bk",
        &[
            "--recenter",
            "running",
            "--alpha",
            "0.4",
            "--beta",
            "0.5",
            "--batch",
            "log:16:256:5",
            "--momentum",
            "0.01:0.1:3",
        ],
    );
    let s = summary(&bk);
    assert_eq!(s["axes"][0]["name"], "batch");
    assert_eq!(
        s["axes"][0]["values"],
        serde_json::json!([16.0, 32.0, 64.0, 128.0, 256.0])
    );
    assert_eq!(s["axes"][0]["log"], true);
    assert_eq!(s["axes"][1]["name"], "momentum");
    assert!(s["batch"].is_null() && s["momentum"].is_null(), "{s}");
    let med = npy(&bk.join("ln_v_median.npy"));
    assert_eq!(med.len(), 15);
    let one = run(
        "one",
        &[
            "--recenter",
            "running",
            "--alpha",
            "0.4",
            "--beta",
            "0.5",
            "--batch",
            "16",
            "--momentum",
            "0.01",
        ],
    );
    assert_eq!(
        npy(&one.join("ln_v_median.npy"))[0].to_bits(),
        med[0].to_bits()
    );
    // B and κ leave the expected update alone.
    let e = npy(&bk.join("expected_ln_v.npy"));
    assert!(e.iter().all(|v| v.to_bits() == e[0].to_bits()));
    assert_eq!(
        npy(&one.join("expected_ln_v.npy"))[0].to_bits(),
        e[0].to_bits()
    );

    let eg = run(
        "eg",
        &[
            "--recenter",
            "exact",
            "--batch",
            "64",
            "--alpha",
            "0.5",
            "--beta",
            "0.5",
            "--eta",
            "log:1e-3:1e-2:2",
            "--gamma",
            "0.5:0.99:2",
        ],
    );
    let e = npy(&eg.join("expected_ln_v.npy"));
    let med = npy(&eg.join("ln_v_median.npy"));
    for (i, (eta, gamma)) in [
        ("0.001", "0.5"),
        ("0.01", "0.5"),
        ("0.001", "0.99"),
        ("0.01", "0.99"),
    ]
    .into_iter()
    .enumerate()
    {
        let one = run(
            &format!("eg{i}"),
            &[
                "--recenter",
                "exact",
                "--batch",
                "64",
                "--alpha",
                "0.5",
                "--beta",
                "0.5",
                "--eta",
                eta,
                "--gamma",
                gamma,
            ],
        );
        assert_eq!(
            npy(&one.join("expected_ln_v.npy"))[0].to_bits(),
            e[i].to_bits(),
            "η = {eta}, γ = {gamma}"
        );
        if i == 0 {
            assert_eq!(
                npy(&one.join("ln_v_median.npy"))[0].to_bits(),
                med[0].to_bits()
            );
        }
    }
    assert_ne!(e[0], e[3]);
}

#[test]
fn bad_axes_exit_2_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    for (args, want) in [
        (
            vec!["--batch", "16:64:3", "--momentum", "0.01:0.1:3"],
            "error: --momentum: a range is an axis of --recenter running only",
        ),
        (
            vec!["--batch", "2.5"],
            "error: --batch: value 2.5 is invalid, expected a whole number B ≥ 1 of rows",
        ),
        (
            vec!["--batch", "10:11:3", "--eta", "log:1e-3:1e-2:2"],
            "error: --batch[1]: value 10.5 is invalid, expected a whole number",
        ),
        (
            vec![
                "--batch",
                "16:64:3",
                "--eta",
                "log:1e-3:1e-2:2",
                "--gamma",
                "0.5:0.9:2",
            ],
            "error: --eta, --gamma, --batch: 3 ranges given, expected exactly two",
        ),
        (
            vec!["--batch", "16:64:3"],
            "error: --batch: 1 range given, expected exactly two",
        ),
        (
            vec!["--batch", "16:64:3", "--gamma", "0.5:1.5:2"],
            "error: --gamma[1]: value 1.5 is outside [0, 1]",
        ),
    ] {
        let out = dir.path().join("out");
        let mut c = crossnorm();
        c.args(["sampled", "--iters", "10"])
            .args(&args)
            .arg("--out")
            .arg(&out);
        let o = c.timeout(Duration::from_secs(60)).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let line = String::from_utf8_lossy(&o.stderr)
            .lines()
            .next()
            .unwrap_or("")
            .to_string();
        assert!(line.starts_with(want), "{args:?}: {line}");
        assert!(!out.exists(), "{args:?}");
    }
}

/// `--transitions` on Baird: full transitions with ρ = π/μ meet the expected verdict
/// with the exact mean (9 pixels, both diverging and converging ones); on a problem
/// file without its MDP the flag is exit 2 naming the problem.
#[test]
fn transitions_meet_the_expected_verdict_and_need_an_mdp() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tr");
    let mut c = crossnorm();
    c.args([
        "sampled",
        "--alpha=-0.5:1.5:3",
        "--beta=-0.5:1.5:3",
        "--iters",
        "20000",
        "--seeds",
        "2",
        "--recenter",
        "exact",
        "--batch",
        "256",
        "--transitions",
        "--trace",
        "4/1",
        "--out",
    ])
    .arg(&out);
    c.timeout(Duration::from_secs(300)).assert().success();
    let s = summary(&out);
    assert_eq!(s["transitions"], true);
    assert_eq!(s["agree"], 9, "{s}");
    let d = s["sampled_diverging_pixels"].as_u64().unwrap();
    assert!(d > 0 && d < 9, "{s}");
    let tr: ndarray::Array2<f64> = ndarray_npy::read_npy(out.join("trace.npy")).unwrap();
    assert_eq!(tr.shape(), &[20000 * 256, 3]);

    // A tabular problem.json (no MDP behind it).
    let pd = dir.path().join("pd");
    crossnorm()
        .args([
            "phase-diagram",
            "--alpha",
            "0",
            "--beta",
            "0",
            "--iters",
            "10",
            "--out",
        ])
        .arg(&pd)
        .assert()
        .success();
    let bad = dir.path().join("bad");
    let o = crossnorm()
        .args(["sampled", "--problem"])
        .arg(pd.join("problem.json"))
        .args(["--iters", "10", "--transitions", "--out"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.starts_with("error: --transitions: problem baird is not an MDP"),
        "{err}"
    );
    assert!(!bad.exists());
}
