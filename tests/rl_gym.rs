//! `crossnorm train` on gymnasium envs (needs `--features python` and the .venv with
//! gymnasium[mujoco]): an end-to-end MuJoCo run, TD3 learning Pendulum-v1, the
//! discrete-action-space error, and a non-finite observation mid-run.
#![cfg(feature = "python")]
use std::time::Instant;

mod common;
use common::{crossnorm, evaluations, Train};

/// A few thousand steps of Hopper-v5 with the paper's TD3 CrossNorm preset at full size:
/// every evaluation, log value and stored transition is finite, and the buffer export
/// has Hopper's shapes.
#[test]
fn hopper_end_to_end_is_finite() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hopper");
    Train::new("td3-crossnorm", "Hopper-v5", 2000, &out)
        .args(&[
            "--eval-every",
            "1000",
            "--eval-episodes",
            "2",
            "--log-every",
            "500",
        ])
        .args(&["--save-buffer", "--seed", "1"])
        .assert()
        .success();
    let evals = evaluations(&out);
    assert_eq!(
        evals.iter().map(|e| e.0).collect::<Vec<_>>(),
        [0, 1000, 2000]
    );
    assert!(
        evals.iter().all(|e| e.1.is_finite() && e.2.is_finite()),
        "{evals:?}"
    );
    let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
    for line in log.lines().skip(3) {
        // Rows after the 1000 random start steps carry losses.
        for v in line.split(',').take(5) {
            assert!(v.parse::<f64>().unwrap().is_finite(), "log row {line}");
        }
    }
    let obs: ndarray::Array2<f32> = ndarray_npy::read_npy(out.join("buffer/obs.npy")).unwrap();
    let action: ndarray::Array2<f32> =
        ndarray_npy::read_npy(out.join("buffer/action.npy")).unwrap();
    assert_eq!(obs.dim(), (2000, 11));
    assert_eq!(action.dim(), (2000, 3));
    assert!(obs.iter().all(|v| v.is_finite()));
}

/// TD3 learns Pendulum-v1.
///
/// Returns per 200-step episode lie in about [−1900, 0]: an untrained policy scores
/// ≈ −1400 ± 300, a policy that swings the pendulum up and holds it ≈ −150 ± 100
/// (start states vary). With 64-64 networks and batch 100 (paper-era TD3 otherwise) the
/// swing-up appears between 4000 and 8000 steps; at 10 000 steps seeds 0–4 scored
/// −121 … −271 (seed 0: −186 already at 8000). The threshold −500 sits far from
/// both clusters: a policy that does not swing up scores below ≈ −900, and it leaves
/// more than 200 of margin below the worst learned seed.
#[test]
fn td3_learns_pendulum() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pendulum");
    let t = Instant::now();
    Train::new("td3", "Pendulum-v1", 10000, &out)
        .hidden("64,64", "64,64")
        .schedule(1000, 2000, 10)
        .args(&["--seed", "0"])
        .assert()
        .success();
    eprintln!("td3_learns_pendulum: {:.1} s", t.elapsed().as_secs_f64());
    let evals = evaluations(&out);
    assert!(
        evals[0].1 < -900.0,
        "untrained policy scores {} (expected < −900)",
        evals[0].1
    );
    let last = evals.last().unwrap().1;
    assert!(
        last > -500.0,
        "TD3 after 10000 steps scores {last}, expected > −500: {evals:?}"
    );
}

/// SAC (automatic entropy tuning; its actor gradient is derived by hand through the
/// tanh-Gaussian reparameterization) learns Pendulum-v1 too: same setting as the TD3
/// test; seeds 0–2 scored −190, −193, −217 at 10 000 steps (−1200 … −1400 before
/// the swing-up, which appears between 6000 and 8000 steps). Threshold −500 as for TD3.
#[test]
fn sac_learns_pendulum() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pendulum-sac");
    Train::new("sac", "Pendulum-v1", 10000, &out)
        .hidden("64,64", "64,64")
        .schedule(1000, 2000, 10)
        .args(&["--seed", "0"])
        .assert()
        .success();
    let last = evaluations(&out).last().unwrap().1;
    assert!(
        last > -500.0,
        "SAC after 10000 steps scores {last}, expected > −500"
    );
}

#[test]
fn discrete_action_space_is_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = Train::new("td3", "CartPole-v1", 10, &dir.path().join("r"))
        .command()
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("Discrete action space"));
}

/// A real MuJoCo env (Hopper-v5) behind a gymnasium wrapper that returns NaN in its
/// 700th observation, registered from a module on PYTHONPATH (`module:EnvId`).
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
        crossnorm()
            .args(args)
            .env("PYTHONPATH", dir.path())
            .output()
            .unwrap()
    };
    // Exit 2, one line, naming the problem; no temporary file left behind.
    let assert_refused = |out: &std::process::Output| {
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
        assert!(stderr.contains("is not a finite"), "stderr: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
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
    assert_refused(&first);
    let ckpt = out.join("checkpoint.bin");
    let before = std::fs::read(&ckpt).expect("a checkpoint from before step 700");
    assert!(std::fs::read_dir(&out).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains(".tmp-")));
    // The checkpoint loads: resuming gets as far as the (new process's) 700th step.
    let again = run(&["train", "--quiet", "--resume", out.to_str().unwrap()]);
    assert_refused(&again);
    assert!(std::fs::read(&ckpt).unwrap().len() >= before.len());
}
