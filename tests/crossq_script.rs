//! experiments/crossq.sh with TRAIN=0: it trains nothing, lists the runs that have not
//! finished, and draws the curves and the report over the finished `crossq-256` runs and
//! the sb3-contrib peer's (`sb3-crossq-256`), pairing the two. The crossnorm runs are
//! real (tiny PointMass-v0 runs); the peer's directories are written in the layout
//! benches/peers/sb3_crossq.py writes (config.json with `env`, `seed` and
//! `config.preset`; evaluations.csv; finished), since the peer needs PyTorch, which the
//! tests must not.
use std::path::Path;
use std::process::Command;

mod common;
use common::{crossnorm, read};

const STEPS: usize = 400;

fn peer_run(dir: &Path, seed: u64, returns: &[f64]) {
    std::fs::create_dir_all(dir).unwrap();
    let config = serde_json::json!({
        "env": "PointMass-v0",
        "seed": seed,
        "steps": STEPS,
        "start_steps": 100,
        "config": {"preset": "sb3-crossq-256", "algo": "sb3_contrib.CrossQ"},
        "peer": {"script": "benches/peers/sb3_crossq.py"},
    });
    std::fs::write(dir.join("config.json"), config.to_string()).unwrap();
    let mut evals = String::from("step,mean_return,std_return\n");
    for (k, r) in returns.iter().enumerate() {
        evals.push_str(&format!("{},{r},0.5\n", k * 100));
    }
    std::fs::write(dir.join("evaluations.csv"), evals).unwrap();
    std::fs::write(dir.join("finished"), format!("{STEPS}\n")).unwrap();
}

#[test]
fn train_0_draws_the_report_over_both_and_lists_the_missing_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let results = tmp.path().join("results");
    let root = results.join("crossq/PointMass-v0");
    for seed in 0..2u64 {
        let dir = root.join(format!("crossq-256/s{seed}"));
        crossnorm()
            .args([
                "train",
                "--quiet",
                "--preset",
                "crossq-256",
                "--env",
                "PointMass-v0",
            ])
            .args(["--steps", &STEPS.to_string(), "--seed", &seed.to_string()])
            .args(["--actor-hidden", "16,16", "--critic-hidden", "16,16"])
            .args([
                "--batch-size",
                "32",
                "--start-steps",
                "100",
                "--eval-every",
                "100",
            ])
            .args(["--eval-episodes", "1", "--out", dir.to_str().unwrap()])
            .assert()
            .success();
        std::fs::write(dir.join("finished"), format!("{STEPS}\n")).unwrap();
    }
    // Seed 2 of ours never finished; the peer has seeds 0 and 1.
    std::fs::create_dir_all(root.join("crossq-256/s2")).unwrap();
    peer_run(
        &root.join("sb3-crossq-256/s0"),
        0,
        &[10.0, 10.0, 40.0, 80.0, 120.0],
    );
    peer_run(
        &root.join("sb3-crossq-256/s1"),
        1,
        &[12.0, 12.0, 30.0, 60.0, 90.0],
    );

    let figures = tmp.path().join("figures");
    let out = Command::new("bash")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/crossq.sh"))
        .env("CROSSNORM", env!("CARGO_BIN_EXE_crossnorm"))
        .env("TRAIN", "0")
        .env("STEPS", STEPS.to_string())
        .env("SEEDS", "3")
        .env("ENVS", "PointMass-v0")
        .env("REPS", "2000")
        .env("RESULTS", &results)
        .env("FIG_OUT", &figures)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("missing"), "{stdout}");
    assert!(stdout.contains("crossq-256/s2"), "{stdout}");
    assert!(stdout.contains("sb3-crossq-256/s2"), "{stdout}");
    assert!(figures.join("curves-PointMass-v0.png").is_file());
    let report = read(&figures.join("report.csv"));
    for preset in ["crossq-256", "sb3-crossq-256"] {
        assert!(
            report
                .lines()
                .any(|l| l.starts_with(&format!("{preset},PointMass-v0,final,2,"))),
            "report.csv lacks {preset}'s two runs:\n{report}"
        );
    }
    let md = read(&figures.join("report.md"));
    assert!(
        md.contains("| crossq-256 | sb3-crossq-256 |"),
        "report.md lacks the pair:\n{md}"
    );
}
