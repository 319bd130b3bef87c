//! Faults during `crossnorm train`: a checkpoint write that fails part-way (as on a
//! full disk) and an environment that returns a non-finite observation. Both must be a
//! one-line error with exit code 2 that leaves the last good checkpoint intact.
use std::path::{Path, PathBuf};

use assert_cmd::Command;

fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("crossnorm")
}

fn assert_one_line_exit_2(out: &std::process::Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(
        stderr.contains(needle),
        "stderr `{stderr}` lacks `{needle}`"
    );
    assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
}

fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp-"))
        .collect()
}

/// Writes beyond a size limit fail with EFBIG (RLIMIT_FSIZE, SIGXFSZ ignored): the
/// same error path as ENOSPC on a full disk, without needing one. The limit sits just
/// above the size of the first run's checkpoint, so the resumed run's next (larger)
/// checkpoint cannot be written.
#[test]
fn a_failed_checkpoint_write_is_an_error_and_keeps_the_last_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let common = [
        "--quiet",
        "--actor-hidden",
        "32,32",
        "--critic-hidden",
        "32,32",
        "--start-steps",
        "200",
        "--eval-every",
        "250",
        "--eval-episodes",
        "1",
    ];
    Command::new(bin())
        .args([
            "train",
            "--preset",
            "td3",
            "--env",
            "PointMass-v0",
            "--steps",
            "600",
        ])
        .args(["--checkpoint-every", "100", "--out", out.to_str().unwrap()])
        .args(common)
        .assert()
        .success();
    let ckpt = out.join("checkpoint.bin");
    let before = std::fs::read(&ckpt).unwrap();
    let limit = before.len() + 512;
    let result = std::process::Command::new("sh")
        .arg("-c")
        .arg(r#"trap "" XFSZ; exec prlimit --fsize="$LIMIT" "$0" "$@""#)
        .arg(bin())
        .args([
            "train",
            "--quiet",
            "--resume",
            out.to_str().unwrap(),
            "--steps",
            "3000",
        ])
        .env("LIMIT", limit.to_string())
        .output()
        .expect("sh and prlimit (util-linux) run");
    assert_one_line_exit_2(&result, "cannot write checkpoint");
    assert_eq!(
        std::fs::read(&ckpt).unwrap(),
        before,
        "last checkpoint intact"
    );
    assert!(
        leftovers(&out).is_empty(),
        "temporary files left: {:?}",
        leftovers(&out)
    );
    // And it still resumes.
    Command::new(bin())
        .args([
            "train",
            "--resume",
            out.to_str().unwrap(),
            "--steps",
            "700",
            "--quiet",
        ])
        .assert()
        .success();
}

/// A real MuJoCo env (Hopper-v5) behind a gymnasium wrapper that returns NaN in its
/// 700th observation, registered from a module on PYTHONPATH (`module:EnvId`).
#[cfg(feature = "python")]
#[test]
fn a_non_finite_observation_is_an_error_and_keeps_the_last_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("nan_hopper.py"),
        r#"import gymnasium as gym
import numpy as np


class NanAfter(gym.Wrapper):
    """Hopper-v5 whose 700th step (counted across episodes) observes NaN."""

    def __init__(self, env):
        super().__init__(env)
        self.steps = 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        if self.steps == 700:
            obs = np.array(obs, dtype=np.float64)
            obs[3] = np.nan
        return obs, reward, terminated, truncated, info


gym.register("NanHopper-v0", entry_point=lambda **kw: NanAfter(gym.make("Hopper-v5", **kw)))
"#,
    )
    .unwrap();
    let out = dir.path().join("run");
    let run = |args: &[&str]| {
        Command::new(bin())
            .args(args)
            .env("PYTHONPATH", dir.path())
            .output()
            .unwrap()
    };
    let first = run(&[
        "train",
        "--quiet",
        "--preset",
        "td3",
        "--env",
        "nan_hopper:NanHopper-v0",
        "--steps",
        "2000",
        "--start-steps",
        "1000",
        "--eval-every",
        "5000",
        "--checkpoint-every",
        "100",
        "--actor-hidden",
        "32,32",
        "--critic-hidden",
        "32,32",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_one_line_exit_2(&first, "is not a finite");
    let ckpt = out.join("checkpoint.bin");
    let before = std::fs::read(&ckpt).expect("a checkpoint from before step 700");
    assert!(leftovers(&out).is_empty());
    // The checkpoint loads: resuming gets as far as the (new process's) 700th step.
    let again = run(&["train", "--quiet", "--resume", out.to_str().unwrap()]);
    assert_one_line_exit_2(&again, "is not a finite");
    assert!(std::fs::read(&ckpt).unwrap().len() >= before.len());
}
