//! The sweep scenarios, each run once with the local executor (tests/sweep_local.rs)
//! and once on a real Slurm cluster (tests/sweep_slurm.rs): both executors run the same
//! `crossnorm sweep task`, so both must give the same files.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exec {
    Local,
    Slurm,
}

impl Exec {
    fn flags(self) -> Vec<&'static str> {
        match self {
            Exec::Local => vec!["--executor", "local", "--jobs", "2"],
            Exec::Slurm => vec!["--executor", "slurm"],
        }
    }
}

pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_crossnorm"))
}

pub fn crossnorm(args: &[&str]) -> Output {
    Command::new(bin())
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("the crossnorm binary runs")
}

pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// `crossnorm ARGS` must succeed; its stdout.
pub fn ok(args: &[&str]) -> String {
    let out = crossnorm(args);
    assert!(
        out.status.success(),
        "crossnorm {args:?} failed ({}):\n{}{}",
        out.status,
        text(&out.stdout),
        text(&out.stderr)
    );
    text(&out.stdout)
}

/// Fails the calling test unless a Slurm cluster answers (`sinfo` lists a node): the
/// Slurm tests are `#[ignore]`d, so this runs only where they were asked for (`.ci/run`
/// starts a cluster with scripts/slurm-cluster.sh and runs them with
/// `--include-ignored`), and there a missing or dead cluster is a failure.
pub fn require_slurm_cluster() {
    let hint = "start one with `sudo scripts/slurm-cluster.sh start && eval \"$(scripts/slurm-cluster.sh env)\"`";
    match Command::new("sinfo").args(["-h", "-o", "%T"]).output() {
        Ok(o) if o.status.success() && !text(&o.stdout).trim().is_empty() => {}
        Ok(o) => panic!(
            "this test needs a Slurm cluster, but it does not answer (sinfo: {}{}); {hint}",
            text(&o.stdout),
            text(&o.stderr)
        ),
        Err(e) => panic!(
            "this test needs a Slurm cluster, but sinfo cannot run ({e}): is slurm-wlm installed? then {hint}"
        ),
    }
}

/// Run a sweep command with the executor; for Slurm, then `sweep wait`. Returns
/// whether the sweep (for Slurm: the wait) succeeded, and the combined output.
pub fn sweep(exec: Exec, dir: &Path, args: &[&str]) -> (bool, String) {
    let mut a: Vec<&str> = args.to_vec();
    a.extend(["--out", dir.to_str().unwrap()]);
    a.extend(exec.flags());
    let out = crossnorm(&a);
    let mut log = format!("{}{}", text(&out.stdout), text(&out.stderr));
    match exec {
        Exec::Local => (out.status.success(), log),
        Exec::Slurm => {
            assert!(out.status.success(), "submitting {a:?} failed:\n{log}");
            let w = crossnorm(&["sweep", "wait", dir.to_str().unwrap(), "--poll", "1"]);
            log.push_str(&text(&w.stdout));
            log.push_str(&text(&w.stderr));
            (w.status.success(), log)
        }
    }
}

pub fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap()
}

pub fn bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

// ------------------------------------------------------------------ 1. stress

const STRESS: [&str; 12] = [
    "--family",
    "dense,star",
    "--states",
    "6",
    "--features",
    "3",
    "--count",
    "240",
    "--seed",
    "7",
    "--max-counterexamples",
    "4",
];

/// A stress sweep in 4 tasks, collected, gives the summary, rates and counterexamples
/// of one `crossnorm stress` run.
pub fn stress_sweep_merges_like_one_run(exec: Exec) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sweep");
    let mut args = vec!["sweep", "stress"];
    args.extend(STRESS);
    args.extend(["--shards", "4"]);
    let (good, log) = sweep(exec, &dir, &args);
    assert!(good, "{log}");
    ok(&["sweep", "collect", dir.to_str().unwrap()]);
    let one = tmp.path().join("one");
    let mut a = vec!["--threads", "1", "stress"];
    a.extend(STRESS);
    a.extend(["--out", one.to_str().unwrap()]);
    ok(&a);
    let merged = dir.join("merged");
    let strip = |mut v: serde_json::Value| {
        let o = v.as_object_mut().unwrap();
        o.remove("timing");
        o.remove("shard");
        v
    };
    assert_eq!(
        strip(json(&merged.join("summary.json"))),
        strip(json(&one.join("summary.json")))
    );
    for f in [
        "rates-dense.npy",
        "rates-star.npy",
        "counterexamples/index.json",
    ] {
        assert_eq!(bytes(&merged.join(f)), bytes(&one.join(f)), "{f} differs");
    }
    assert!(
        merged.join("stress.png").is_file(),
        "collect drew no figure"
    );
    let file = json(&dir.join("sweep.json"));
    assert_eq!(file["tasks"].as_array().unwrap().len(), 4);
    assert!(file["tasks"][3]["command"]
        .as_str()
        .unwrap()
        .contains("--shard 3/4"));
}

// ------------------------------------------------------------------ 2. phase diagram

/// A 4-tile phase-diagram sweep of a problem file merges into the arrays of one run,
/// bit for bit, with the same counts; the problem file is copied into the sweep.
pub fn tiles_merge_bit_identical(exec: Exec) {
    let tmp = tempfile::tempdir().unwrap();
    let problem =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("mdps/random-baird-k8-gaussian-s1.json");
    let grid = [
        "--problem",
        problem.to_str().unwrap(),
        "--alpha=-1:2:11",
        "--beta=-1:2:9",
        "--iters",
        "3000",
    ];
    let dir = tmp.path().join("sweep");
    let mut args = vec!["sweep", "phase-diagram"];
    args.extend(grid);
    args.extend(["--tiles", "4"]);
    let (good, log) = sweep(exec, &dir, &args);
    assert!(good, "{log}");
    assert_eq!(
        bytes(&dir.join("inputs/random-baird-k8-gaussian-s1.json")),
        bytes(&problem)
    );
    ok(&["sweep", "collect", dir.to_str().unwrap()]);
    let one = tmp.path().join("one");
    let mut a = vec!["phase-diagram"];
    a.extend(grid);
    a.extend(["--out", one.to_str().unwrap()]);
    ok(&a);
    let merged = dir.join("merged");
    for f in ["grid.npy", "rate.npy", "problem.json"] {
        assert_eq!(bytes(&merged.join(f)), bytes(&one.join(f)), "{f} differs");
    }
    assert!(merged.join("heatmap.png").is_file());
    let (m, o) = (
        json(&merged.join("summary.json")),
        json(&one.join("summary.json")),
    );
    for key in [
        "alpha",
        "beta",
        "converging",
        "diverging",
        "marginal",
        "floor",
        "below_floor",
        "points",
        "problem",
        "iters",
        "eta",
        "gamma",
        "method",
    ] {
        assert_eq!(m[key], o[key], "summary.json: {key}");
    }
    let conv = o["converging"].as_u64().unwrap() + o["diverging"].as_u64().unwrap();
    assert!(conv > 0 && o["beta"].as_array().unwrap().len() == 9);
}

// ------------------------------------------------------------------ 3. preemption

pub const TRAIN_STEPS: usize = 8000;

/// Every run of the training sweep; no checkpoint of its own before the end, so a
/// resumed run can only have resumed from the checkpoint written on SIGTERM.
pub fn train_flags() -> Vec<String> {
    [
        "--steps",
        &TRAIN_STEPS.to_string(),
        "--actor-hidden",
        "32,32",
        "--critic-hidden",
        "32,32",
        "--start-steps",
        "200",
        "--eval-every",
        "500",
        "--eval-episodes",
        "2",
        "--log-every",
        "500",
        "--checkpoint-every",
        "1000000",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

pub const PRESETS: &str = "td3,ddpg";
pub const SEEDS: &str = "0-1";

pub fn train_args() -> Vec<String> {
    let mut a: Vec<String> = [
        "sweep",
        "train",
        "--preset",
        PRESETS,
        "--env",
        "PointMass-v0",
        "--seeds",
        SEEDS,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    a.extend(train_flags());
    a
}

/// Rows of a run's evaluations.csv so far.
pub fn evaluations(run: &Path) -> usize {
    std::fs::read_to_string(run.join("evaluations.csv"))
        .map(|s| s.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

/// Poll `cond` every 100 ms for up to `secs`.
pub fn wait_for(what: &str, secs: u64, mut cond: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        assert!(
            t0.elapsed() < Duration::from_secs(secs),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The step at which task `index` reported stopping on SIGTERM, from its log.
pub fn interrupted_at(dir: &Path, index: usize) -> Option<usize> {
    let log = std::fs::read_to_string(dir.join(format!("logs/{index}.log"))).ok()?;
    let at = log.split("interrupted by SIGTERM at step ").nth(1)?;
    at.split(';').next()?.trim().parse().ok()
}

/// The runs of the sweep in `dir` that were interrupted mid-run end with
/// evaluations.csv byte-identical to an uninterrupted `crossnorm train`.
pub fn check_against_uninterrupted(dir: &Path, interrupted: &[usize]) {
    assert!(!interrupted.is_empty());
    let file = json(&dir.join("sweep.json"));
    let tmp = tempfile::tempdir().unwrap();
    for &i in interrupted {
        let step = interrupted_at(dir, i)
            .unwrap_or_else(|| panic!("task {i}: no interruption in its log"));
        assert!(
            step > 0 && step < TRAIN_STEPS,
            "task {i} interrupted at step {step}"
        );
        let task = &file["tasks"][i];
        let argv: Vec<String> = task["argv"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect();
        // The same command, in a fresh place.
        let fresh = tmp.path().join(format!("fresh-{i}"));
        let mut args: Vec<&str> = argv.iter().map(String::as_str).collect();
        let at = args.iter().position(|a| *a == "--out").unwrap();
        args[at + 1] = fresh.to_str().unwrap();
        ok(&args);
        let run = dir.join(task["out"].as_str().unwrap());
        assert_eq!(
            text(&bytes(&run.join("evaluations.csv"))),
            text(&bytes(&fresh.join("evaluations.csv"))),
            "task {i}: a resumed run differs from an uninterrupted one"
        );
        assert_eq!(evaluations(&run), TRAIN_STEPS / 500 + 1);
    }
    // collect: the learning curves and the report over every task of the sweep.
    ok(&["sweep", "collect", dir.to_str().unwrap()]);
    let report = String::from_utf8(bytes(&dir.join("merged").join("report.csv"))).unwrap();
    let tasks = file["tasks"].as_array().unwrap().len();
    assert!(
        report.starts_with("preset,env,metric,runs,mean,iqm,iqm_low,iqm_high"),
        "{report}"
    );
    // One `final` and one `auc` row per (preset, env), counting every task's run once.
    let runs: usize = report
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(2) == Some("final"))
        .map(|l| l.split(',').nth(3).unwrap().parse::<usize>().unwrap())
        .sum();
    assert_eq!(runs, tasks, "{report}");
}

// ------------------------------------------------------------------ 4. a failing task

/// One task fails (its output path is blocked by a file): `status` names it with its
/// log line, `wait` exits non-zero, and after the fix the same command reruns only it.
pub fn failing_task_is_reported_and_rerun_alone(exec: Exec) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sweep");
    let mut args = vec!["sweep", "stress"];
    args.extend(STRESS);
    args.extend(["--shards", "3"]);
    // Define the sweep without running it, then block shard 1's output directory.
    let mut dry = args.clone();
    dry.extend(["--out", dir.to_str().unwrap(), "--dry-run"]);
    ok(&dry);
    std::fs::create_dir_all(dir.join("shards")).unwrap();
    std::fs::write(dir.join("shards/shard-001"), "in the way\n").unwrap();

    let (good, log) = sweep(exec, &dir, &args);
    assert!(
        !good,
        "a sweep with a failing task reported success:\n{log}"
    );
    let status = ok(&["sweep", "status", dir.to_str().unwrap()]);
    let line = status
        .lines()
        .find(|l| l.trim_start().starts_with("1 "))
        .unwrap_or_else(|| panic!("no line for task 1:\n{status}"));
    assert!(
        line.contains("failed") && line.contains("shard-001"),
        "{status}"
    );
    assert!(
        status.contains("2 done") && status.contains("1 failed"),
        "{status}"
    );
    let wait = crossnorm(&["sweep", "wait", dir.to_str().unwrap()]);
    assert_eq!(wait.status.code(), Some(1), "{}", text(&wait.stderr));
    let before: Vec<Vec<u8>> = [0, 2]
        .iter()
        .map(|i| bytes(&dir.join(format!("logs/{i}.log"))))
        .collect();

    std::fs::remove_file(dir.join("shards/shard-001")).unwrap();
    let (good, log) = sweep(exec, &dir, &args);
    assert!(good, "{log}");
    let file = json(&dir.join("sweep.json"));
    let subs = file["submissions"].as_array().unwrap();
    assert_eq!(
        subs.last().unwrap()["indices"],
        serde_json::json!([1]),
        "{subs:?}"
    );
    let after: Vec<Vec<u8>> = [0, 2]
        .iter()
        .map(|i| bytes(&dir.join(format!("logs/{i}.log"))))
        .collect();
    assert_eq!(before, after, "a finished task ran again");
    assert!(ok(&["sweep", "status", dir.to_str().unwrap()]).contains("3 done"));
    ok(&["sweep", "collect", dir.to_str().unwrap()]);
    // Nothing left to do: the same command again submits nothing.
    let (good, log) = sweep(exec, &dir, &args);
    assert!(good && log.contains("0 to run"), "{log}");
    assert_eq!(
        json(&dir.join("sweep.json"))["submissions"]
            .as_array()
            .unwrap()
            .len(),
        subs.len()
    );
}
