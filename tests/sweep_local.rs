//! `crossnorm sweep` with the local executor: the four scenarios that
//! tests/sweep_slurm.rs runs on a real Slurm cluster, and the bad-input checks.
mod sweep_common;

use std::process::{Command, Stdio};

use sweep_common::*;

#[test]
fn stress_sweep_in_four_tasks_merges_like_one_run() {
    stress_sweep_merges_like_one_run(Exec::Local);
}

#[test]
fn phase_diagram_in_four_tiles_merges_bit_identical() {
    tiles_merge_bit_identical(Exec::Local);
}

#[test]
fn failing_task_is_named_and_rerun_alone() {
    failing_task_is_reported_and_rerun_alone(Exec::Local);
}

/// SIGTERM to a local sweep: the running training tasks write their checkpoint at the
/// next episode end and stop (exit 75); the same command again resumes them, and each
/// ends with the evaluations.csv of an uninterrupted run, byte for byte.
#[test]
fn sigterm_then_rerun_resumes_byte_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sweep");
    let mut args = train_args();
    args.extend(["--out".into(), dir.to_str().unwrap().into()]);
    args.extend(["--executor", "local", "--jobs", "2"].map(String::from));
    let mut child = Command::new(bin())
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let first = dir.join("runs/td3__PointMass-v0__0");
    wait_for("task 0 to be mid-run", 300, || evaluations(&first) >= 2);
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(75), "the interrupted sweep's exit code");
    let interrupted: Vec<usize> = (0..4)
        .filter(|&i| interrupted_at(&dir, i).is_some())
        .collect();
    assert!(interrupted.contains(&0), "task 0 did not stop on SIGTERM");
    assert!(first.join("checkpoint.bin").is_file());
    let status = ok(&["sweep", "status", dir.to_str().unwrap()]);
    assert!(
        status.contains("0 failed") && status.contains("0 running"),
        "{status}"
    );

    let (good, log) = sweep(
        Exec::Local,
        &dir,
        &train_args().iter().map(String::as_str).collect::<Vec<_>>(),
    );
    assert!(good, "{log}");
    check_against_uninterrupted(&dir, &interrupted);
    ok(&["sweep", "collect", dir.to_str().unwrap()]);
    assert!(dir.join("merged/curves-PointMass-v0.png").is_file());
}

/// Bad input: one line on stderr, exit code 2, nothing written or submitted.
fn rejected(args: &[&str], path: Option<&str>, expect: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sweep");
    let mut a: Vec<&str> = args.to_vec();
    a.extend(["--out", dir.to_str().unwrap()]);
    let mut cmd = Command::new(bin());
    cmd.args(&a).stdin(Stdio::null());
    if let Some(p) = path {
        cmd.env("PATH", p);
    }
    let out = cmd.output().unwrap();
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{a:?}: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "{a:?}: not one line: {err}"
    );
    assert!(err.contains(expect), "{a:?}: expected {expect:?} in {err}");
    assert!(!dir.exists(), "{a:?} left {} behind", dir.display());
}

const SMALL_STRESS: [&str; 10] = [
    "sweep",
    "stress",
    "--family",
    "dense",
    "--states",
    "5",
    "--features",
    "3",
    "--count",
    "20",
];

#[test]
fn bad_input_is_one_line_exit_2_and_writes_nothing() {
    let empty = tempfile::tempdir().unwrap();
    let mut a = SMALL_STRESS.to_vec();
    a.extend(["--shards", "2", "--executor", "slurm"]);
    rejected(
        &a,
        Some(empty.path().to_str().unwrap()),
        "sbatch is not on PATH",
    );

    let mut a = SMALL_STRESS.to_vec();
    a.extend(["--shards", "2", "--bogus", "3"]);
    rejected(&a, None, "--bogus");
    let mut a = SMALL_STRESS.to_vec();
    a.extend(["--shards", "21"]);
    rejected(&a, None, "--shards 21");

    let train = [
        "sweep",
        "train",
        "--env",
        "PointMass-v0",
        "--seeds",
        "0-1",
        "--steps",
        "100",
    ];
    let mut a = train.to_vec();
    a.extend(["--preset", "td3,no-such-preset"]);
    rejected(&a, None, "no-such-preset");
    let mut a = train.to_vec();
    a[2..4].copy_from_slice(&["--env", "NoSuchEnv-v0"]);
    a.extend(["--preset", "td3"]);
    rejected(&a, None, "NoSuchEnv-v0");
    let mut a = train.to_vec();
    a[5] = "3-1";
    a.extend(["--preset", "td3"]);
    rejected(&a, None, "--seeds \"3-1\"");
    let mut a = train.to_vec();
    a.extend(["--preset", "td3", "--critic-lr=-1"]);
    rejected(&a, None, "critic_lr");

    rejected(
        &["sweep", "phase-diagram", "--beta=0:1:3", "--tiles", "4"],
        None,
        "--tiles 4",
    );
    rejected(
        &[
            "sweep",
            "phase-diagram",
            "--tiles",
            "2",
            "--slurm-time",
            "soon",
        ],
        None,
        "--slurm-time",
    );
}

#[test]
fn a_different_sweep_on_an_existing_dir_is_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sweep");
    let d = dir.to_str().unwrap();
    let mut a = SMALL_STRESS.to_vec();
    a.extend(["--shards", "2", "--out", d, "--dry-run"]);
    ok(&a);
    let before = bytes(&dir.join("sweep.json"));
    a[9] = "30";
    let out = crossnorm(&a);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("holds a different sweep") && err.trim_end().lines().count() == 1,
        "{err}"
    );
    assert_eq!(bytes(&dir.join("sweep.json")), before);
    // A directory that is not a sweep is not taken over either.
    let other = tmp.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine\n").unwrap();
    a[9] = "20";
    let at = a.iter().position(|s| *s == d).unwrap();
    a[at] = other.to_str().unwrap();
    let out = crossnorm(&a);
    assert_eq!(out.status.code(), Some(2));
    assert!(!other.join("sweep.json").exists());
}

/// The batch script asks for what preemption safety needs, and lists only the
/// elements still to run.
#[test]
fn slurm_dry_run_writes_the_array_script() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sweep");
    let mut a = SMALL_STRESS.to_vec();
    a.extend([
        "--shards",
        "4",
        "--out",
        dir.to_str().unwrap(),
        "--executor",
        "slurm",
        "--dry-run",
        "--jobs",
        "3",
        "--slurm-time",
        "01:30:00",
        "--slurm-mem",
        "2G",
        "--slurm-partition",
        "short",
        "--slurm-arg",
        "--qos=low",
    ]);
    let out = ok(&a);
    let script = text(&bytes(&dir.join("sweep.sbatch")));
    for line in [
        "#SBATCH --array=0-3%3",
        "#SBATCH --signal=B:TERM@120",
        "#SBATCH --requeue",
        "#SBATCH --time=01:30:00",
        "#SBATCH --mem=2G",
        "#SBATCH --partition=short",
        "#SBATCH --qos=low",
        "#SBATCH --cpus-per-task=1",
        "sweep task",
        "scontrol requeue",
    ] {
        assert!(script.contains(line), "{line} missing from\n{script}");
    }
    assert!(out.contains("sweep.sbatch"));
    let file = json(&dir.join("sweep.json"));
    assert_eq!(
        file["submissions"].as_array().unwrap().len(),
        0,
        "a dry run submitted"
    );
    // Two shards done: a second dry run lists only the other two.
    ok(&["sweep", "task", dir.to_str().unwrap(), "--index", "0"]);
    ok(&["sweep", "task", dir.to_str().unwrap(), "--index", "2"]);
    ok(&a);
    let script = text(&bytes(&dir.join("sweep.sbatch")));
    assert!(script.contains("#SBATCH --array=1,3%3"), "{script}");
}

/// `phase-diagram merge` refuses tiles of different diagrams and an incomplete set.
#[test]
fn merge_refuses_mismatched_or_missing_tiles() {
    let tmp = tempfile::tempdir().unwrap();
    let tile = |name: &str, iters: &str, t: &str| {
        let out = tmp.path().join(name);
        ok(&[
            "phase-diagram",
            "--alpha=-1:2:5",
            "--beta=-1:2:4",
            "--iters",
            iters,
            "--tile",
            t,
            "--out",
            out.to_str().unwrap(),
        ]);
        out
    };
    let (a, b, c) = (
        tile("a", "1000", "0/2"),
        tile("b", "1000", "1/2"),
        tile("c", "2000", "1/2"),
    );
    let merged = tmp.path().join("merged");
    let m = |dirs: &[&std::path::Path]| {
        let mut args = vec!["phase-diagram", "merge"];
        args.extend(dirs.iter().map(|d| d.to_str().unwrap()));
        args.extend(["--out", merged.to_str().unwrap()]);
        crossnorm(&args)
    };
    let out = m(&[&a, &c]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("field `iters`"),
        "{}",
        text(&out.stderr)
    );
    let out = m(&[&a]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("expected each of 0..2 once"),
        "{}",
        text(&out.stderr)
    );
    assert!(!merged.exists());
    assert!(m(&[&b, &a]).status.success());
    let grid: ndarray::Array2<f64> = ndarray_npy::read_npy(merged.join("grid.npy")).unwrap();
    assert_eq!(grid.shape(), &[4, 5]);
}
