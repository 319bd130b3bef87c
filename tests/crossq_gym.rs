//! CrossQ (`crossq-256`) on Hopper-v5 (needs `--features python` and the .venv with
//! gymnasium[mujoco]): a run stopped by SIGTERM and resumed ends byte for byte where an
//! uninterrupted run does, and the checkpoint it stopped with holds every BatchRenorm
//! layer's own step counter (critic layers: one train-mode pass per update; actor
//! layers: one per actor update, every third).
#![cfg(feature = "python")]
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{crossnorm, evaluations, read};

const STEPS: usize = 1500;
const START: usize = 300;
/// Plain batch statistics for the first 300 train-mode passes of each layer: the
/// critic's layers renormalize from update 301 (step 601), the actor's from its 301st
/// update (update 903, step 1203), both after the interruption below (near step 500).
const RENORM_START: u64 = 300;
const DELAY: u64 = 3;

fn flags(out: &Path) -> Vec<String> {
    let n = |v: usize| v.to_string();
    let mut f: Vec<String> = [
        "train",
        "--quiet",
        "--preset",
        "crossq-256",
        "--env",
        "Hopper-v5",
        "--seed",
        "2",
        "--eval-every",
        "250",
        "--eval-episodes",
        "2",
        "--log-every",
        "250",
        // No periodic checkpoint: the resumed run can only have resumed from the one
        // written on SIGTERM.
        "--checkpoint-every",
        "1000000",
        "--save-buffer",
    ]
    .map(String::from)
    .to_vec();
    f.extend(["--steps".into(), n(STEPS)]);
    f.extend(["--start-steps".into(), n(START)]);
    f.extend(["--renorm-start".into(), RENORM_START.to_string()]);
    f.extend(["--out".into(), out.to_str().unwrap().into()]);
    f
}

fn log_without_timing(dir: &Path) -> String {
    let text = read(&dir.join("log.csv"));
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "updates_per_s").unwrap();
    text.lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f.remove(col);
            f.join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The JSON header of DIR/checkpoint.bin: (train state, buffer metadata).
fn checkpoint_header(dir: &Path) -> serde_json::Value {
    let bytes = std::fs::read(dir.join("checkpoint.bin")).unwrap();
    assert_eq!(&bytes[..8], b"CNCKPT02");
    let len = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    serde_json::from_slice(&bytes[16..16 + len]).unwrap()
}

/// The `steps` of every CrossNorm layer of a serialized network, in order.
fn counters(net: &serde_json::Value) -> Vec<u64> {
    net["layers"]
        .as_array()
        .expect("a network has layers")
        .iter()
        .filter_map(|l| l.get("CrossNorm"))
        .map(|c| {
            c["steps"]
                .as_u64()
                .expect("a CrossNorm layer has a step counter")
        })
        .collect()
}

#[test]
fn sigterm_and_resume_give_the_bytes_of_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let (full, part) = (dir.path().join("full"), dir.path().join("part"));
    crossnorm().args(flags(&full)).assert().success();

    let mut child = Command::new(assert_cmd::cargo::cargo_bin("crossnorm"))
        .args(flags(&part))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Mid-run: after the evaluation at step 500 (the third row after step 0's).
    let t0 = Instant::now();
    while evaluations_so_far(&part) < 3 {
        assert!(t0.elapsed() < Duration::from_secs(600), "timed out");
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended before the interruption: {status}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(75), "exit code: {stderr}");
    let step: usize = stderr
        .split("interrupted by SIGTERM at step ")
        .nth(1)
        .and_then(|s| s.split(';').next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or_else(|| panic!("no interruption step in: {stderr}"));
    assert!((500..STEPS).contains(&step), "interrupted at step {step}");

    // The counters in the checkpoint: every critic layer counts the updates so far,
    // every actor layer the actor updates (updates 3, 6, …).
    let state = checkpoint_header(&part)[0].clone();
    assert_eq!(state["step"], step);
    let sac = &state["agent"]["Sac"];
    let updates = (step - START) as u64;
    assert_eq!(sac["updates"], updates);
    let (input, hidden) = (1, 2);
    assert_eq!(
        counters(&sac["actor"]),
        vec![updates / DELAY; input + hidden],
        "actor counters at step {step}"
    );
    let nets = sac["critics"]["nets"].as_array().unwrap();
    assert_eq!(nets.len(), 2);
    for net in nets {
        assert_eq!(
            counters(net),
            vec![updates; input + hidden],
            "critic counters"
        );
    }
    assert!(
        sac["critics"]["targets"].is_null(),
        "CrossQ keeps no target networks"
    );

    crossnorm()
        .args(["train", "--quiet", "--resume", part.to_str().unwrap()])
        .assert()
        .success();
    assert_eq!(
        read(&full.join("evaluations.csv")),
        read(&part.join("evaluations.csv")),
        "evaluations.csv of the resumed run (interrupted at step {step})"
    );
    assert_eq!(evaluations(&full).len(), 1 + STEPS / 250);
    assert_eq!(
        read(&full.join("config.json")),
        read(&part.join("config.json"))
    );
    assert_eq!(
        log_without_timing(&full),
        log_without_timing(&part),
        "log.csv"
    );
    for array in ["obs", "action", "reward", "next_obs", "not_done"] {
        let file = format!("buffer/{array}.npy");
        assert!(
            std::fs::read(full.join(&file)).unwrap() == std::fs::read(part.join(&file)).unwrap(),
            "{file} differs"
        );
    }
}

/// Rows of DIR/evaluations.csv so far (0 before the file exists).
fn evaluations_so_far(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("evaluations.csv"))
        .map(|s| s.lines().count().saturating_sub(1))
        .unwrap_or(0)
}
