//! `crossnorm fixed-buffer` end to end on a small PointMass buffer (no Python): the log,
//! summary and figure are written, every (variant, seed) is logged at the same updates,
//! runs are deterministic by seed; bad input fails with exit 2 and writes nothing.
use std::path::Path;

mod common;
use common::{crossnorm, Train};

fn record_buffer(dir: &Path) {
    Train::new("ddpg", "PointMass-v0", 600, dir)
        .hidden("16,16", "16,16")
        .schedule(600, 600, 1)
        .args(&["--save-buffer"])
        .assert()
        .success();
}

fn study(buffer: &Path, out: &Path) -> assert_cmd::assert::Assert {
    crossnorm()
        .args([
            "fixed-buffer",
            "--updates",
            "60",
            "--seeds",
            "2",
            "--log-every",
            "20",
            "--critic-hidden",
            "32,32",
            "--eval-rows",
            "64",
            "--buffer",
        ])
        .arg(buffer)
        .arg("--out")
        .arg(out)
        .assert()
}

#[test]
fn study_runs_end_to_end_and_is_deterministic() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    record_buffer(&run);
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    study(&run.join("buffer"), &a).success();
    study(&run.join("buffer"), &b).success();
    let log = std::fs::read_to_string(a.join("log.csv")).unwrap();
    assert_eq!(
        log,
        std::fs::read_to_string(b.join("log.csv")).unwrap(),
        "same seeds, same log"
    );
    let mut lines = log.lines();
    assert_eq!(
        lines.next(),
        Some("variant,seed,update,ln_mean_abs_q,critic_loss")
    );
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect();
    // 3 variants × 2 seeds × updates {0, 20, 40, 60}.
    assert_eq!(rows.len(), 3 * 2 * 4);
    for v in ["none", "crossnorm", "crossnorm-mean-only"] {
        let ups: Vec<&str> = rows
            .iter()
            .filter(|r| r[0] == v && r[1] == "0")
            .map(|r| r[2].as_str())
            .collect();
        assert_eq!(ups, ["0", "20", "40", "60"], "{v}");
    }
    assert!(rows
        .iter()
        .all(|r| r[3].parse::<f64>().unwrap().is_finite()));
    for f in ["summary.json", "fixed-buffer.png", "fixed-buffer.svg"] {
        assert!(a.join(f).is_file(), "{f}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["transitions"], 600);
    assert_eq!(summary["variants"].as_array().unwrap().len(), 3);
}

#[test]
fn bad_buffer_exits_2_names_the_file_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let a = study(&tmp.path().join("nowhere"), &out).code(2);
    let err = String::from_utf8_lossy(&a.get_output().stderr).to_string();
    assert!(err.contains("nowhere") && err.contains("obs.npy"), "{err}");
    assert!(!out.exists());
}
