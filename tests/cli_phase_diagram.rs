//! End-to-end tests of `crossnorm phase-diagram` and `export-mdp`: the real binary,
//! a fresh temporary directory each.
use std::path::Path;

use assert_cmd::Command;
use predicates::prelude::*;

mod common;
use common::{crossnorm, summary};

fn small_grid(cmd: &mut Command) -> &mut Command {
    cmd.args(["--alpha=-1:2:7", "--beta=-1:2:5", "--iters", "2000"])
}

#[test]
fn writes_every_format_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("baird");
    small_grid(
        crossnorm()
            .args(["phase-diagram", "--problem", "baird", "--out"])
            .arg(&out),
    )
    .assert()
    .success();
    for f in [
        "grid.npy",
        "rate.npy",
        "summary.json",
        "problem.json",
        "heatmap.png",
        "heatmap.svg",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let grid: ndarray::Array2<f64> = ndarray_npy::read_npy(out.join("grid.npy")).unwrap();
    assert_eq!(grid.shape(), &[5, 7], "rows β, columns α");
    let rate: ndarray::Array2<f64> = ndarray_npy::read_npy(out.join("rate.npy")).unwrap();
    assert_eq!(rate.shape(), &[5, 7]);
    let s = summary(&out);
    for key in [
        "problem",
        "alpha",
        "beta",
        "iters",
        "eta",
        "gamma",
        "method",
        "solve_seconds",
        "floor",
        "threads",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(s["alpha"].as_array().unwrap().len(), 7);
    assert_eq!(s["iters"], 2000);
    let total = s["converging"].as_u64().unwrap()
        + s["diverging"].as_u64().unwrap()
        + s["marginal"].as_u64().unwrap();
    assert_eq!(total, 35);
    // Pixel (α, β) = (0, 0) is column 2, row 1 (α = −1, −0.5, 0, …; β = −1, −0.25, 0.5 …: no):
    // β = linspace(−1, 2, 5) = −1, −0.25, 0.5, 1.25, 2 and α = −1, −0.5, 0, …; the rate at
    // (α = 0, β = 0.5) lies on no special line; (α = 0.5, β = 0.5) is on α + β = 1: converges.
    assert!(
        rate[[2, 3]] < 0.0,
        "(0.5, 0.5) must converge, rate {}",
        rate[[2, 3]]
    );
    // No temporary files left behind.
    let names: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(
        names.iter().all(|n| !n.to_string_lossy().starts_with('.')),
        "{names:?}"
    );
    // problem.json round-trips through --problem and gives the same grid.
    let out2 = dir.path().join("again");
    small_grid(
        crossnorm()
            .args(["phase-diagram", "--problem"])
            .arg(out.join("problem.json"))
            .arg("--out")
            .arg(&out2),
    )
    .assert()
    .success();
    let grid2: ndarray::Array2<f64> = ndarray_npy::read_npy(out2.join("grid.npy")).unwrap();
    assert_eq!(grid, grid2);
}

#[test]
fn shipped_baird_file_equals_builtin() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    small_grid(
        crossnorm()
            .args(["phase-diagram", "--problem", "baird", "--out"])
            .arg(&a),
    )
    .assert()
    .success();
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("mdps/baird.json");
    small_grid(
        crossnorm()
            .args(["phase-diagram", "--problem"])
            .arg(file)
            .arg("--out")
            .arg(&b),
    )
    .assert()
    .success();
    let ga: ndarray::Array2<f64> = ndarray_npy::read_npy(a.join("grid.npy")).unwrap();
    let gb: ndarray::Array2<f64> = ndarray_npy::read_npy(b.join("grid.npy")).unwrap();
    assert_eq!(ga, gb);
}

#[test]
fn same_result_for_one_and_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let run = |threads: &str, name: &str| {
        let out = dir.path().join(name);
        small_grid(crossnorm().args([
            "--threads",
            threads,
            "phase-diagram",
            "--problem",
            "random-baird",
            "--features",
            "12",
        ]))
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
        std::fs::read(out.join("grid.npy")).unwrap()
    };
    assert_eq!(run("1", "one"), run("2", "two"));
}

/// Write `contents` as a problem file, run phase-diagram on it, expect exit 2 with a
/// one-line message containing every `needle`, and no output directory.
fn rejects_file(contents: &str, needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad.json");
    std::fs::write(&file, contents).unwrap();
    let out = dir.path().join("out");
    let assert = crossnorm()
        .args(["phase-diagram", "--problem"])
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .assert()
        .code(2);
    let stderr = String::from_utf8(assert.get_output().stderr.clone()).unwrap();
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    assert!(stderr.contains("bad.json"), "names the file: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "expected {n:?} in: {stderr}");
    }
    assert!(!out.exists(), "nothing may be written for bad input");
}

fn baird_json() -> serde_json::Value {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("mdps/baird.json"))
            .unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn bad_mdp_files_are_rejected_with_field_and_value() {
    rejects_file("{\"name\": \"x\", ", &["malformed JSON"]);
    let mut v = baird_json();
    v["transitions"][2][0][0] = serde_json::json!(0.5);
    rejects_file(
        &v.to_string(),
        &["transitions[2][0]", "sums to", "tolerance"],
    );
    let mut v = baird_json();
    v["target_policy"][1] = serde_json::json!([1.5, -0.5]);
    rejects_file(&v.to_string(), &["target_policy[1]", "-0.5"]);
    let mut v = baird_json();
    v["state_features"][3] = serde_json::json!([1.0, 2.0]);
    rejects_file(
        &v.to_string(),
        &["state_features[3]", "length 2", "expected 8"],
    );
    let mut v = baird_json();
    v["gamma"] = serde_json::json!(1.5);
    rejects_file(&v.to_string(), &["gamma", "1.5"]);
    let mut v = baird_json();
    v["states"] = serde_json::json!(6);
    rejects_file(&v.to_string(), &["transitions", "expected 6"]);
    // Non-finite numbers are not JSON; a literal that overflows f64 is caught by the parser.
    let text = baird_json()
        .to_string()
        .replacen("\"theta0\":[1.0", "\"theta0\":[1e999", 1);
    rejects_file(&text, &["out of range", "line 1"]);
    let mut v = baird_json();
    v["rewards"][0][1] = serde_json::json!("much");
    rejects_file(&v.to_string(), &["malformed JSON", "invalid type"]);
    let mut v = baird_json();
    v.as_object_mut()
        .unwrap()
        .insert("surprise".into(), serde_json::json!(1));
    rejects_file(&v.to_string(), &["unknown field", "surprise"]);
}

fn rejects_args(args: &[&str], needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let assert = crossnorm()
        .arg("phase-diagram")
        .args(args)
        .arg("--out")
        .arg(&out)
        .assert()
        .code(2);
    let stderr = String::from_utf8(assert.get_output().stderr.clone()).unwrap();
    for n in needles {
        assert!(stderr.contains(n), "expected {n:?} in: {stderr}");
    }
    assert!(!out.exists(), "nothing may be written for bad input");
}

#[test]
fn bad_flags_are_rejected() {
    rejects_args(&["--alpha=1:0:5"], &["--alpha", "1:0:5", "reversed"]);
    rejects_args(&["--beta=0:1:0"], &["--beta", "empty"]);
    rejects_args(&["--alpha=0:x:3"], &["--alpha", "HI"]);
    rejects_args(&["--iters", "0"], &["--iters", "0"]);
    rejects_args(&["--eta", "0"], &["--eta", "0"]);
    rejects_args(&["--eta=-1e-3"], &["--eta", "-0.001"]);
    rejects_args(&["--gamma", "1.2"], &["--gamma", "1.2"]);
    rejects_args(
        &["--problem", "random-baird", "--features", "0"],
        &["--features", "0"],
    );
    rejects_args(
        &["--problem", "/nonexistent/p.json"],
        &["/nonexistent/p.json", "cannot read"],
    );
    rejects_args(&["--method", "magic"], &["magic"]);
}

#[test]
fn out_that_is_a_file_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("taken");
    std::fs::write(&file, "keep me").unwrap();
    crossnorm()
        .args(["phase-diagram", "--out"])
        .arg(&file)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("not a directory").and(predicate::str::contains("taken")));
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");
}

#[test]
fn export_mdp_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("rb.json");
    crossnorm()
        .args([
            "export-mdp",
            "--problem",
            "random-baird",
            "--features",
            "5",
            "--seed",
            "9",
            "--out",
        ])
        .arg(&file)
        .assert()
        .success();
    let out = dir.path().join("pd");
    small_grid(
        crossnorm()
            .args(["phase-diagram", "--problem"])
            .arg(&file)
            .arg("--out")
            .arg(&out),
    )
    .assert()
    .success();
    let s = summary(&out);
    assert_eq!(s["features"], 5);
}
