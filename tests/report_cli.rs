//! `crossnorm report` against golden statistics computed once by
//! tests/data/golden/report_golden.py (NumPy / SciPy; the runs it reads are
//! tests/data/golden/report/runs). The per-run metrics, IQM, percentiles and the
//! probability of improvement are computed there independently; the bootstrap replays
//! the report's SplitMix64 index stream, so intervals are compared to 1e-9 relative,
//! not within a Monte-Carlo tolerance (the script itself checks them against
//! scipy.stats.bootstrap). Then bad input: one-line errors, exit 2, nothing written.
use std::path::{Path, PathBuf};

use assert_cmd::Command;
use serde_json::Value;

fn crossnorm() -> Command {
    Command::cargo_bin("crossnorm").unwrap()
}

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden")
}

/// Every fixture run directory, sorted.
fn fixture_runs() -> Vec<PathBuf> {
    let mut runs = Vec::new();
    for env in std::fs::read_dir(golden_dir().join("report/runs")).unwrap() {
        for preset in std::fs::read_dir(env.unwrap().path()).unwrap() {
            for seed in std::fs::read_dir(preset.unwrap().path()).unwrap() {
                runs.push(seed.unwrap().path());
            }
        }
    }
    runs.sort();
    runs
}

/// `a` and `b` equal: numbers to 1e-9 relative, the rest exactly.
fn assert_close(a: &Value, b: &Value, path: &str) {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-9 * x.abs().max(1.0),
                "{path}: golden {x}, report {y}"
            );
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{path}: lengths");
            for (i, (x, y)) in x.iter().zip(y).enumerate() {
                assert_close(x, y, &format!("{path}[{i}]"));
            }
        }
        (Value::Object(x), Value::Object(_)) => {
            for (k, v) in x {
                assert_close(v, &b[k], &format!("{path}.{k}"));
            }
        }
        _ => assert_eq!(a, b, "{path}"),
    }
}

#[test]
fn report_matches_the_golden_statistics() {
    let golden: Value =
        serde_json::from_str(&std::fs::read_to_string(golden_dir().join("report.json")).unwrap())
            .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report");
    // Inputs in reverse order: the report does not depend on it.
    let mut runs = fixture_runs();
    runs.reverse();
    assert_eq!(runs.len(), 27);
    let args: Vec<String> = golden["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_owned())
        .collect();
    crossnorm()
        .args(&args)
        .args(&runs)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    for key in ["rows", "normalized", "improvements"] {
        assert_close(&golden[key], &report[key], key);
    }

    // report.csv carries the same rows, in the same order.
    let csv = std::fs::read_to_string(out.join("report.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("preset,env,metric,runs,mean,iqm,iqm_low,iqm_high")
    );
    let rows = golden["rows"].as_array().unwrap();
    for (line, row) in lines.by_ref().zip(rows) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(
            f[..4],
            [
                row["preset"].as_str().unwrap(),
                row["env"].as_str().unwrap(),
                row["metric"].as_str().unwrap(),
                &row["runs"].to_string()
            ]
        );
        for (i, key) in ["mean", "iqm", "iqm_low", "iqm_high"].iter().enumerate() {
            let v: f64 = f[4 + i].parse().unwrap();
            let g = row[key].as_f64().unwrap();
            assert!((v - g).abs() <= 1e-9 * g.abs().max(1.0), "{line}: {key}");
        }
    }
    assert_eq!(csv.lines().count(), 1 + rows.len());

    // report.md has the tables; the interval plot exists in both formats.
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "## final",
        "## auc",
        "normalized by td3",
        "| td3-crossrenorm | td3 | final |",
    ] {
        assert!(md.contains(needle), "report.md lacks `{needle}`");
    }
    let png = std::fs::read(out.join("intervals.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let svg = std::fs::read_to_string(out.join("intervals.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("Walker2d-v5"));
    // Nothing temporary left behind.
    for e in std::fs::read_dir(&out).unwrap() {
        let name = e.unwrap().file_name().into_string().unwrap();
        assert!(!name.starts_with('.'), "left over: {name}");
    }
}

/// The same seed gives the same intervals; another seed moves them (the bootstrap is
/// real, and seeded).
#[test]
fn the_bootstrap_is_seeded() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, seed: &str| -> String {
        let out = dir.path().join(name);
        crossnorm()
            .arg("report")
            .args(fixture_runs())
            .args(["--reps", "2000", "--seed", seed, "--out"])
            .arg(&out)
            .assert()
            .success();
        std::fs::read_to_string(out.join("report.csv")).unwrap()
    };
    let (a, b, c) = (run("a", "1"), run("b", "1"), run("c", "2"));
    assert_eq!(a, b);
    assert_ne!(a, c);
}

/// Copies the fixture runs of `env` into `dst` (to damage them).
fn copy_runs(dst: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for (i, src) in fixture_runs().iter().enumerate() {
        let d = dst.join(format!("r{i}"));
        std::fs::create_dir_all(&d).unwrap();
        for f in ["config.json", "evaluations.csv"] {
            std::fs::copy(src.join(f), d.join(f)).unwrap();
        }
        out.push(d);
    }
    out
}

fn assert_exit_2(extra: &[&str], runs: &[PathBuf], out: &Path, needle: &str) {
    let o = crossnorm()
        .arg("report")
        .args(runs)
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{extra:?}");
    let err = String::from_utf8(o.stderr).unwrap();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(needle), "expected `{needle}` in: {err}");
    assert!(!out.exists(), "{extra:?}: output written despite the error");
}

#[test]
fn bad_input_is_a_one_line_error_with_exit_2_and_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let runs = copy_runs(&dir.path().join("runs"));
    let out = dir.path().join("out");
    assert_exit_2(
        &["--pair", "td3"],
        &runs,
        &out,
        "--pair td3: expected two preset names as A:B",
    );
    assert_exit_2(
        &["--pair", "td3:ddpg"],
        &runs,
        &out,
        "no run of preset ddpg",
    );
    assert_exit_2(&["--reference", "sac2"], &runs, &out, "--reference sac2");
    assert_exit_2(
        &["--reps", "100"],
        &runs,
        &out,
        "--reps 100: expected at least 2000",
    );
    assert_exit_2(
        &["--at-step", "20000"],
        &runs,
        &out,
        "before --at-step 20000",
    );
    // The same run twice.
    let twice = [runs.clone(), vec![runs[0].clone()]].concat();
    assert_exit_2(&[], &twice, &out, "appears twice");
    // A run of another length in the same group.
    let ev = runs[0].join("evaluations.csv");
    let text = std::fs::read_to_string(&ev).unwrap();
    let short: Vec<&str> = text.lines().take(text.lines().count() - 2).collect();
    std::fs::write(&ev, short.join("\n") + "\n").unwrap();
    assert_exit_2(&[], &runs, &out, "at step 9000");
    // ... which --at-step makes comparable.
    crossnorm()
        .arg("report")
        .args(&runs)
        .args(["--at-step", "9000", "--out"])
        .arg(&out)
        .assert()
        .success();
    std::fs::remove_dir_all(&out).unwrap();
    // A non-finite return.
    std::fs::write(&ev, "step,mean_return,std_return\n0,1.0,0\n500,NaN,0\n").unwrap();
    assert_exit_2(&[], &runs, &out, "mean_return at step 500 is NaN");
    // Not a run directory.
    assert_exit_2(
        &[],
        &[dir.path().to_path_buf()],
        &out,
        "config.json: cannot read",
    );
}
