//! `crossnorm sweep --executor slurm` on a real Slurm cluster (scripts/slurm-cluster.sh
//! starts one; .ci/run starts it and sets CROSSNORM_SLURM=1). The same scenarios as
//! tests/sweep_local.rs; preemption here is Slurm's own `scontrol requeue`.
//!
//! Without CROSSNORM_SLURM=1 these tests return at once, saying so; with it set, a
//! cluster that does not answer fails them.
mod sweep_common;

use std::process::Command;
use std::sync::Mutex;

use sweep_common::*;

/// The cluster has one node of 2 CPUs: one scenario at a time keeps timings sane.
static CLUSTER: Mutex<()> = Mutex::new(());

#[test]
fn slurm_stress_sweep_in_four_array_tasks_merges_like_one_run() {
    if !slurm_wanted() {
        return;
    }
    let _g = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    stress_sweep_merges_like_one_run(Exec::Slurm);
}

#[test]
fn slurm_phase_diagram_in_four_tiles_merges_bit_identical() {
    if !slurm_wanted() {
        return;
    }
    let _g = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    tiles_merge_bit_identical(Exec::Slurm);
}

#[test]
fn slurm_failing_task_is_named_and_rerun_alone() {
    if !slurm_wanted() {
        return;
    }
    let _g = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    failing_task_is_reported_and_rerun_alone(Exec::Slurm);
}

fn squeue_state(element: &str) -> String {
    let out = Command::new("squeue")
        .args(["-h", "-j", element, "-o", "%T"])
        .output()
        .unwrap();
    text(&out.stdout).trim().to_string()
}

fn scontrol(args: &[&str]) {
    let out = Command::new("scontrol").args(args).output().unwrap();
    assert!(out.status.success(), "scontrol {args:?}: {}", text(&out.stderr));
}

/// An element requeued by Slurm mid-run (SIGTERM, checkpoint, back to the queue)
/// resumes and ends with the evaluations.csv of an uninterrupted run.
#[test]
fn slurm_requeued_training_element_resumes_byte_identical() {
    if !slurm_wanted() {
        return;
    }
    let _g = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sweep");
    let mut args = train_args();
    args.extend(["--out".into(), dir.to_str().unwrap().into()]);
    args.extend(["--executor", "slurm"].map(String::from));
    let job = ok(&args.iter().map(String::as_str).collect::<Vec<_>>())
        .trim()
        .to_string();
    assert!(job.chars().all(|c| c.is_ascii_digit()), "job id {job:?}");
    let element = format!("{job}_0");
    let first = dir.join("runs/td3__PointMass-v0__0");
    wait_for("element 0 to be mid-run", 300, || evaluations(&first) >= 2);
    scontrol(&["requeue", &element]);
    // Requeued elements wait for their BeginTime (about two minutes); start it now.
    wait_for("element 0 to be back in the queue", 120, || {
        squeue_state(&element) == "PENDING"
    });
    scontrol(&["update", &format!("JobId={element}"), "StartTime=now"]);
    let w = crossnorm(&["sweep", "wait", dir.to_str().unwrap(), "--poll", "1"]);
    assert!(w.status.success(), "{}{}", text(&w.stdout), text(&w.stderr));
    let log = text(&bytes(&dir.join("logs/0.log")));
    assert!(log.contains("restart 1"), "element 0 did not run twice:\n{log}");
    let interrupted: Vec<usize> = (0..4).filter(|&i| interrupted_at(&dir, i).is_some()).collect();
    assert!(interrupted.contains(&0), "element 0 did not stop on SIGTERM:\n{log}");
    check_against_uninterrupted(&dir, &interrupted);
}
