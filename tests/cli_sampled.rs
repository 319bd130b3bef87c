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
    for (i, (rec, scale)) in [
        ("exact", "none"),
        ("batch", "none"),
        ("running", "none"),
        ("stats-batch:512", "none"),
        ("running", "joint-std"),
    ]
    .into_iter()
    .enumerate()
    {
        let (a, b) = (
            dir.path().join(format!("{i}-1")),
            dir.path().join(format!("{i}-2")),
        );
        let flags = [
            "--recenter",
            rec,
            "--scale",
            scale,
            "--batch",
            "32",
            "--seeds",
            "3",
        ];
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
