//! `phase-diagram --algorithm`: the flags' errors (exit 2, the first line of stderr,
//! nothing written), tiles of an algorithm merging into its one-run output, and the
//! power against the literal loop through the CLI.
use std::path::Path;
use std::time::Duration;

use assert_cmd::Command;

mod common;
use common::crossnorm;

fn phase(out: &Path, extra: &[&str]) -> Command {
    let mut c = crossnorm();
    c.args(["phase-diagram", "--alpha=-1:2:9", "--beta=-1:2:8", "--iters", "3000"])
        .args(extra)
        .arg("--out")
        .arg(out);
    c.timeout(Duration::from_secs(120));
    c
}

fn fails_with_2(mut cmd: Command) -> String {
    let out = cmd.output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "expected exit 2, got {:?}; stderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stderr)
        .lines()
        .next()
        .unwrap_or("")
        .to_string()
}

fn npy(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn bad_algorithm_flags_exit_2_naming_the_flag_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    // A problem file has no transitions: TD(λ) is refused, naming the problem.
    let first = dir.path().join("first");
    phase(&first, &[]).assert().success();
    let problem = first.join("problem.json");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--algorithm".into(), "td-lambda".into(), "--problem".into(), problem.display().to_string()],
            "error: PROBLEM: --algorithm td-lambda needs the target policy's transitions",
        ),
        (
            vec!["--algorithm".into(), "tdc".into(), "--tau".into(), "0.1".into()],
            "error: --tau: used only by --algorithm target, not by --algorithm tdc",
        ),
        (
            vec!["--trace-decay".into(), "0.5".into()],
            "error: --trace-decay: used only by --algorithm td-lambda and etd, not by --algorithm td0",
        ),
        (
            vec!["--algorithm".into(), "etd".into(), "--trace-decay".into(), "1.5".into()],
            "error: --trace-decay: value 1.5 is outside [0, 1]",
        ),
        (
            vec!["--algorithm".into(), "target".into(), "--tau".into(), "0".into()],
            "error: --tau: value 0 is outside (0, 1]",
        ),
        (
            vec!["--algorithm".into(), "target".into(), "--target-period".into(), "0".into()],
            "error: --target-period: value 0 is invalid, expected K ≥ 1 updates",
        ),
        (
            vec!["--algorithm".into(), "gtd2".into(), "--eta-w".into(), "-1".into()],
            "error: --eta-w: value -1 is invalid, expected a finite step size > 0",
        ),
        (
            vec!["--algorithm".into(), "tdc".into(), "--lambda-star".into()],
            "error: --lambda-star: defined for --algorithm td0 only",
        ),
        (
            vec!["--algorithm".into(), "sarsa".into()],
            "error: invalid value 'sarsa' for '--algorithm <ALGORITHM>'",
        ),
    ];
    for (i, (args, want)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("out{i}"));
        let args: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
        let line = fails_with_2(phase(&out, &args));
        let want = want.replace("PROBLEM", &problem.display().to_string());
        assert!(line.starts_with(&want), "{args:?}: {line}");
        assert!(!out.exists(), "{args:?}: {} was created", out.display());
    }
}

#[test]
fn tiles_of_an_algorithm_merge_into_its_one_run_output() {
    let dir = tempfile::tempdir().unwrap();
    let flags = ["--algorithm", "target", "--target-period", "10"];
    let whole = dir.path().join("whole");
    phase(&whole, &flags).assert().success();
    let mut tiles = Vec::new();
    for i in 0..3 {
        let t = dir.path().join(format!("t{i}"));
        let tile = format!("{i}/3");
        let mut f = flags.to_vec();
        f.extend(["--tile", &tile]);
        phase(&t, &f).assert().success();
        tiles.push(t);
    }
    let merged = dir.path().join("merged");
    crossnorm()
        .args(["phase-diagram", "merge"])
        .args(&tiles)
        .arg("--out")
        .arg(&merged)
        .assert()
        .success();
    for f in ["grid.npy", "rate.npy", "problem.json"] {
        assert_eq!(npy(&whole.join(f)), npy(&merged.join(f)), "{f}");
    }
    let summary = |d: &Path| -> serde_json::Value {
        serde_json::from_slice(&npy(&d.join("summary.json"))).unwrap()
    };
    let (w, m) = (summary(&whole), summary(&merged));
    assert_eq!(w["algorithm"], serde_json::json!({"name": "target", "target_period": 10}));
    assert_eq!(w["algorithm"], m["algorithm"]);
    assert_eq!(w["points"], m["points"]);
    // A tile of another algorithm does not merge with these.
    let other = dir.path().join("other");
    phase(&other, &["--algorithm", "tdc", "--tile", "2/3"]).assert().success();
    let mut mixed = tiles[..2].to_vec();
    mixed.push(other);
    let out = dir.path().join("mixed");
    let mut c = crossnorm();
    c.args(["phase-diagram", "merge"]).args(&mixed).arg("--out").arg(&out);
    let line = fails_with_2(c);
    assert!(line.contains("field `algorithm`"), "{line}");
    assert!(!out.exists());
}

/// For every algorithm, the grid by power and by the literal loop agree to rounding.
#[test]
fn power_equals_the_literal_loop_through_the_cli() {
    let dir = tempfile::tempdir().unwrap();
    for algo in [
        &["--algorithm", "td-lambda", "--trace-decay", "0.7"][..],
        &["--algorithm", "etd", "--trace-decay", "0.3"][..],
        &["--algorithm", "tdc"][..],
        &["--algorithm", "gtd2"][..],
        &["--algorithm", "target", "--tau", "0.02"][..],
        &["--algorithm", "target", "--target-period", "7"][..],
    ] {
        let (p, i) = (dir.path().join("p"), dir.path().join("i"));
        let _ = std::fs::remove_dir_all(&p);
        let _ = std::fs::remove_dir_all(&i);
        phase(&p, algo).assert().success();
        let mut it = algo.to_vec();
        it.extend(["--method", "iterate"]);
        phase(&i, &it).assert().success();
        let read = |d: &Path| -> Vec<f64> {
            let a: ndarray::Array2<f64> = ndarray_npy::read_npy(d.join("grid.npy")).unwrap();
            a.iter().copied().collect()
        };
        let (a, b) = (read(&p), read(&i));
        assert_eq!(a.len(), 72);
        // Rounding of size e^floor in V̄ moves ln V̄ by about e^(floor − ln V̄).
        let summary: serde_json::Value =
            serde_json::from_slice(&npy(&p.join("summary.json"))).unwrap();
        let floor = summary["floor"].as_f64().unwrap();
        for (x, y) in a.iter().zip(&b) {
            let noise = 10.0 * (floor - y).exp();
            assert!(
                (x - y).abs() <= 1e-9 * y.abs().max(1.0) + noise,
                "{algo:?}: power {x} iterate {y} (floor {floor})"
            );
        }
    }
}
