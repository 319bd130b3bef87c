//! The fixed-buffer study and the feature reduction on a small real buffer recorded
//! from a MuJoCo env (Hopper-v5 through gymnasium; needs `--features python`).
#![cfg(feature = "python")]

mod common;
use common::{crossnorm, Train};

#[test]
fn fixed_buffer_study_and_features_on_a_mujoco_buffer() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    Train::new("ddpg", "Hopper-v5", 1500, &run)
        .hidden("32,32", "32,32")
        .schedule(500, 1500, 1)
        .args(&["--checkpoint-every", "200", "--save-buffer"])
        .assert()
        .success();
    let out = tmp.path().join("fb");
    crossnorm()
        .args([
            "fixed-buffer",
            "--updates",
            "100",
            "--seeds",
            "1",
            "--log-every",
            "50",
            "--critic-hidden",
            "64,64",
            "--buffer",
        ])
        .arg(run.join("buffer"))
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
    assert_eq!(log.lines().count(), 1 + 3 * 3);
    assert!(out.join("fixed-buffer.png").is_file());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        (summary["obs_dim"].as_u64(), summary["action_dim"].as_u64()),
        (Some(11), Some(3))
    );
    let feat = tmp.path().join("feat");
    crossnorm()
        .args(["features", "--run"])
        .arg(&run)
        .arg("--out")
        .arg(&feat)
        .assert()
        .success();
    let p = crossnorm::linear::load::load_file(&feat.join("problem.json")).unwrap();
    assert_eq!(p.k(), 33);
}
