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
    c.args([
        "phase-diagram",
        "--alpha=-1:2:9",
        "--beta=-1:2:8",
        "--iters",
        "3000",
    ])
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

/// `phase-diagram merge TILES... --out OUT`, expected to succeed.
fn merge(tiles: &[std::path::PathBuf], out: &Path) {
    crossnorm()
        .args(["phase-diagram", "merge"])
        .args(tiles)
        .arg("--out")
        .arg(out)
        .assert()
        .success();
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
    merge(&tiles, &merged);
    for f in ["grid.npy", "rate.npy", "problem.json"] {
        assert_eq!(npy(&whole.join(f)), npy(&merged.join(f)), "{f}");
    }
    let summary = |d: &Path| -> serde_json::Value {
        serde_json::from_slice(&npy(&d.join("summary.json"))).unwrap()
    };
    let (w, m) = (summary(&whole), summary(&merged));
    assert_eq!(
        w["algorithm"],
        serde_json::json!({"name": "target", "target_period": 10})
    );
    assert_eq!(w["algorithm"], m["algorithm"]);
    assert_eq!(w["points"], m["points"]);
    // A tile of another algorithm does not merge with these.
    let other = dir.path().join("other");
    phase(&other, &["--algorithm", "tdc", "--tile", "2/3"])
        .assert()
        .success();
    let mut mixed = tiles[..2].to_vec();
    mixed.push(other);
    let out = dir.path().join("mixed");
    let mut c = crossnorm();
    c.args(["phase-diagram", "merge"])
        .args(&mixed)
        .arg("--out")
        .arg(&out);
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

fn summary_of(d: &Path) -> serde_json::Value {
    serde_json::from_slice(&npy(&d.join("summary.json"))).unwrap()
}

fn grid_of(d: &Path) -> ndarray::Array2<f64> {
    ndarray_npy::read_npy(d.join("grid.npy")).unwrap()
}

/// A grid over (η, τ): each pixel is the one-pixel run at its values, bit for bit; the
/// summary names the axes and holds the fixed values; tiles merge into it.
#[test]
fn any_two_parameters_as_axes() {
    let dir = tempfile::tempdir().unwrap();
    let run = |out: &Path, extra: &[&str]| {
        let mut c = crossnorm();
        c.args(["phase-diagram", "--algorithm", "target", "--iters", "2000"])
            .args(extra)
            .arg("--out")
            .arg(out);
        c.timeout(Duration::from_secs(120));
        c.assert().success();
    };
    let whole = dir.path().join("whole");
    let axes = [
        "--eta",
        "log:1e-3:1e-1:5",
        "--tau",
        "0.01:0.5:4",
        "--alpha",
        "0.3",
    ];
    run(&whole, &axes);
    let s = summary_of(&whole);
    assert_eq!(s["axes"][0]["name"], "eta");
    assert_eq!(s["axes"][0]["log"], true);
    assert_eq!(s["axes"][1]["name"], "tau");
    assert_eq!(s["alpha"], 0.3);
    assert_eq!(s["beta"], 0.0);
    assert_eq!(s["eta"].as_array().unwrap().len(), 5);
    assert_eq!(s["algorithm"]["tau"].as_array().unwrap().len(), 4);
    assert_eq!(s["points"], serde_json::json!([]));
    let g = grid_of(&whole);
    assert_eq!(g.shape(), [4, 5]);
    let etas: Vec<f64> = s["eta"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let taus: Vec<f64> = s["algorithm"]["tau"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(etas[0], 1e-3);
    assert_eq!(etas[4], 1e-1);
    assert!((etas[2] - 1e-2).abs() < 1e-15);
    for (iy, ix) in [(0, 0), (3, 4), (2, 1)] {
        let one = dir.path().join(format!("one-{iy}-{ix}"));
        let (eta, tau) = (format!("{:e}", etas[ix]), format!("{:e}", taus[iy]));
        run(
            &one,
            &[
                "--eta", &eta, "--tau", &tau, "--alpha", "0.3", "--beta", "0",
            ],
        );
        let v = grid_of(&one)[[0, 0]];
        assert_eq!(
            v.to_bits(),
            g[[iy, ix]].to_bits(),
            "pixel ({iy}, {ix}): {v} vs {}",
            g[[iy, ix]]
        );
    }
    let mut tiles = Vec::new();
    for i in 0..2 {
        let t = dir.path().join(format!("t{i}"));
        let tile = format!("{i}/2");
        let mut a = axes.to_vec();
        a.extend(["--tile", &tile]);
        run(&t, &a);
        tiles.push(t);
    }
    let merged = dir.path().join("merged");
    merge(&tiles, &merged);
    assert_eq!(npy(&whole.join("grid.npy")), npy(&merged.join("grid.npy")));
    assert_eq!(npy(&whole.join("rate.npy")), npy(&merged.join("rate.npy")));
    let m = summary_of(&merged);
    for key in ["axes", "alpha", "beta", "eta", "algorithm"] {
        assert_eq!(s[key], m[key], "{key}");
    }
}

#[test]
fn axis_errors_name_the_flags() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--algorithm", "target", "--tau", "0.1:0.5:3"],
            "error: --tau: 1 range given, expected exactly two parameters as ranges",
        ),
        (
            vec![
                "--algorithm",
                "target",
                "--tau",
                "0.1:0.5:3",
                "--eta",
                "log:1e-3:1e-2:3",
                "--alpha=0:1:3",
            ],
            "error: --alpha, --eta, --tau: 3 ranges given",
        ),
        (
            vec!["--eta", "log:0:1e-2:3", "--gamma", "0.5:0.9:3"],
            "error: --eta \"log:0:1e-2:3\": LO 0 is not positive",
        ),
        (
            vec!["--eta", "log:1e-3:1e-2:3", "--gamma", "0.5:1.5:3"],
            "error: --gamma[2]: value 1.5 is outside [0, 1]",
        ),
        (
            vec!["--eta", "log:1e-3:1e-2:3", "--tau", "0.1:0.5:3"],
            "error: --tau: used only by --algorithm target, not by --algorithm td0",
        ),
        (
            vec![
                "--eta",
                "log:1e-3:1e-2:3",
                "--gamma",
                "0.5:0.9:3",
                "--lambda-star",
            ],
            "error: --lambda-star / --contraction: defined over the (α, β) grid only",
        ),
        (vec!["--eta", "x"], "error: --eta \"x\": not a number"),
    ];
    for (i, (args, want)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("out{i}"));
        let mut c = crossnorm();
        c.args(["phase-diagram", "--iters", "10"])
            .args(args)
            .arg("--out")
            .arg(&out);
        let line = fails_with_2(c);
        assert!(line.starts_with(want), "{args:?}: {line}");
        assert!(!out.exists());
    }
    // stress takes --l2 as one value.
    let mut c = crossnorm();
    c.args([
        "stress",
        "--family",
        "dense",
        "--states",
        "3",
        "--features",
        "2",
        "--count",
        "2",
        "--l2",
        "0:1:3",
        "--out",
    ])
    .arg(dir.path().join("stress"));
    let line = fails_with_2(c);
    assert!(
        line.starts_with("error: --l2 \"0:1:3\": a range is an axis of `phase-diagram` only"),
        "{line}"
    );
}

/// `stress --algorithm`: the gradient-TD methods converge on every random MDP where
/// TD(0) diverges on some; the summary records the algorithm (TD(0)'s does not); flags
/// only TD(0) has here are refused.
#[test]
fn stress_over_algorithms() {
    let dir = tempfile::tempdir().unwrap();
    let stress = |out: &Path, extra: &[&str]| -> serde_json::Value {
        let mut c = crossnorm();
        c.args([
            "stress",
            "--family",
            "dense",
            "--states",
            "7",
            "--features",
            "4",
            "--count",
            "300",
        ])
        .args(extra)
        .arg("--out")
        .arg(out);
        c.timeout(Duration::from_secs(120));
        c.assert().success();
        summary_of(out)
    };
    let diverging_at_none = |s: &serde_json::Value| -> u64 {
        s["families"][0]["points"][0]["diverging"].as_u64().unwrap()
    };
    let td0 = stress(&dir.path().join("td0"), &[]);
    assert!(td0["config"].get("algorithm").is_none());
    assert!(
        diverging_at_none(&td0) > 10,
        "{}",
        td0["families"][0]["points"][0]
    );
    let tdc = stress(
        &dir.path().join("tdc"),
        &["--algorithm", "tdc", "--eta-w", "0.02"],
    );
    assert_eq!(
        tdc["config"]["algorithm"],
        serde_json::json!({"name": "tdc", "eta_w": 0.02})
    );
    assert_eq!(diverging_at_none(&tdc), 0);
    // TD(λ) at λ = 0 is TD(0): the same verdicts.
    let tdl = stress(&dir.path().join("tdl"), &["--algorithm", "td-lambda"]);
    assert_eq!(diverging_at_none(&tdl), diverging_at_none(&td0));
    for (args, want) in [
        (
            vec!["--algorithm", "tdc", "--search"],
            "error: --search: climbs TD(0)'s growth rate only",
        ),
        (
            vec!["--algorithm", "etd", "--lambda-star"],
            "error: --lambda-star: defined for --algorithm td0 only",
        ),
        (
            vec!["--algorithm", "target", "--tau", "0.1:0.2:3"],
            "error: --tau \"0.1:0.2:3\": a range is an axis of `phase-diagram` only",
        ),
    ] {
        let out = dir.path().join("bad");
        let mut c = crossnorm();
        c.args([
            "stress",
            "--family",
            "dense",
            "--states",
            "7",
            "--features",
            "4",
            "--count",
            "3",
        ])
        .args(&args)
        .arg("--out")
        .arg(&out);
        let line = fails_with_2(c);
        assert!(line.starts_with(want), "{args:?}: {line}");
        assert!(!out.exists());
    }
}
