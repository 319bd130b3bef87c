//! `crossnorm sweep --executor slurm` on a real Slurm cluster (scripts/slurm-cluster.sh
//! starts one; .ci/run starts it and sets CROSSNORM_SLURM=1). The same scenarios as
//! tests/sweep_local.rs; preemption here is Slurm's own `scontrol requeue`.
//!
//! Every test here is `#[ignore]`d: a plain `cargo test` (and scripts/test.sh without
//! CROSSNORM_SLURM=1) lists them as ignored rather than passing them unrun. `.ci/run`
//! starts a cluster and runs them with `--include-ignored` (through scripts/test.sh);
//! run so, a cluster that does not answer fails them.
mod sweep_common;

use std::process::Command;
use std::sync::Mutex;

use sweep_common::*;

/// The cluster has one node of 2 CPUs: one scenario at a time keeps timings sane.
static CLUSTER: Mutex<()> = Mutex::new(());

#[test]
#[ignore = "needs a Slurm cluster: .ci/run starts one and runs these with --include-ignored"]
fn slurm_stress_sweep_in_four_array_tasks_merges_like_one_run() {
    require_slurm_cluster();
    let _g = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    stress_sweep_merges_like_one_run(Exec::Slurm);
}

#[test]
#[ignore = "needs a Slurm cluster: .ci/run starts one and runs these with --include-ignored"]
fn slurm_phase_diagram_in_four_tiles_merges_bit_identical() {
    require_slurm_cluster();
    let _g = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    tiles_merge_bit_identical(Exec::Slurm);
}

#[test]
#[ignore = "needs a Slurm cluster: .ci/run starts one and runs these with --include-ignored"]
fn slurm_failing_task_is_named_and_rerun_alone() {
    require_slurm_cluster();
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

/// Run a Slurm client command, retrying for a while on "try again later" (slurmctld
/// refuses to alter an array while another of its elements is being requeued).
fn slurm_cmd(program: &str, args: &[&str]) {
    for attempt in 0.. {
        let out = Command::new(program).args(args).output().unwrap();
        if out.status.success() {
            return;
        }
        let err = text(&out.stderr);
        assert!(
            err.contains("try again later") && attempt < 50,
            "{program} {args:?}: {err}"
        );
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
}

fn scontrol(args: &[&str]) {
    slurm_cmd("scontrol", args);
}

/// Two elements stopped mid-run, the two ways Slurm stops one: element 0 requeued by
/// Slurm (`scontrol requeue`: SIGTERM to every process, then back to the queue), element
/// 1 warned as before its time limit (`scancel --batch --signal=TERM`, what
/// `--signal=B:TERM@120` sends: the batch script forwards it and requeues itself).
/// Both write their checkpoint, resume, and end with the evaluations.csv of an
/// uninterrupted run.
#[test]
#[ignore = "needs a Slurm cluster: .ci/run starts one and runs these with --include-ignored"]
fn slurm_requeued_training_elements_resume_byte_identical() {
    require_slurm_cluster();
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
    let elements = [format!("{job}_0"), format!("{job}_1")];
    let runs = [
        dir.join("runs/td3__PointMass-v0__0"),
        dir.join("runs/td3__PointMass-v0__1"),
    ];
    wait_for("elements 0 and 1 to be mid-run", 300, || {
        runs.iter().all(|r| evaluations(r) >= 2)
    });
    // One after the other: slurmctld refuses to alter an array while one of its
    // elements is being requeued.
    let back_in_queue = |e: &str| {
        wait_for(&format!("element {e} to be back in the queue"), 120, || {
            squeue_state(e) == "PENDING"
        })
    };
    scontrol(&["requeue", &elements[0]]);
    back_in_queue(&elements[0]);
    slurm_cmd("scancel", &["--batch", "--signal=TERM", &elements[1]]);
    back_in_queue(&elements[1]);
    // Requeued elements wait for their BeginTime (about two minutes); start them now.
    for e in &elements {
        scontrol(&["update", &format!("JobId={e}"), "StartTime=now"]);
    }
    let w = crossnorm(&["sweep", "wait", dir.to_str().unwrap(), "--poll", "1"]);
    assert!(w.status.success(), "{}{}", text(&w.stdout), text(&w.stderr));
    for i in [0, 1] {
        let log = text(&bytes(&dir.join(format!("logs/{i}.log"))));
        assert!(
            log.contains("restart 1"),
            "element {i} did not run twice:\n{log}"
        );
        assert!(
            interrupted_at(&dir, i).is_some(),
            "element {i} did not stop on SIGTERM:\n{log}"
        );
    }
    let log1 = text(&bytes(&dir.join("logs/1.log")));
    assert!(
        log1.contains("requeueing"),
        "element 1 did not requeue itself:\n{log1}"
    );
    let interrupted: Vec<usize> = (0..4)
        .filter(|&i| interrupted_at(&dir, i).is_some())
        .collect();
    check_against_uninterrupted(&dir, &interrupted);
}
