//! The local executor: `jobs` tasks at a time on this machine, each a child process
//! `crossnorm sweep task DIR --index I` (single-threaded) with its output appended to
//! `DIR/logs/I.log` — the very command a Slurm element runs.
//!
//! SIGTERM or SIGINT to the runner stops it from starting more tasks and forwards
//! SIGTERM to the running ones, which save their state; running the same sweep again
//! continues where they stopped.
use std::fs;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result};

use crate::signal;

/// How the tasks given to [`run`] ended.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LocalOutcome {
    pub done: Vec<usize>,
    pub failed: Vec<usize>,
    /// Stopped by a signal after saving their state, or never started because of it.
    pub interrupted: Vec<usize>,
}

/// Run `indices` of the sweep in `dir` (absolute), at most `jobs` at once, with the
/// `crossnorm` binary `exe`.
pub fn run(dir: &Path, exe: &Path, indices: &[usize], jobs: usize) -> Result<LocalOutcome> {
    signal::install_for(&[libc::SIGTERM, libc::SIGINT]);
    fs::create_dir_all(dir.join("logs"))
        .with_context(|| format!("{}: cannot create directory", dir.join("logs").display()))?;
    let mut queue: std::collections::VecDeque<usize> = indices.iter().copied().collect();
    let mut running: Vec<(usize, Child)> = Vec::new();
    let mut outcome = LocalOutcome::default();
    let mut forwarded = false;
    loop {
        let stop = signal::requested();
        while !stop && running.len() < jobs.max(1) {
            let Some(i) = queue.pop_front() else { break };
            let log_path = super::log_path(dir, i);
            let log = fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&log_path)
                .with_context(|| format!("{}: cannot open", log_path.display()))?;
            let err = log
                .try_clone()
                .with_context(|| format!("{}: cannot open", log_path.display()))?;
            let child = Command::new(exe)
                .arg("sweep")
                .arg("task")
                .arg(dir)
                .arg("--index")
                .arg(i.to_string())
                .stdin(Stdio::null())
                .stdout(log)
                .stderr(err)
                .spawn()
                .with_context(|| format!("{}: cannot start", exe.display()))?;
            running.push((i, child));
        }
        if stop && !forwarded {
            for (_, child) in &running {
                // SAFETY: kill(2) on our own child's pid.
                unsafe {
                    libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
                }
            }
            outcome.interrupted.extend(queue.drain(..));
            forwarded = true;
        }
        let mut k = 0;
        while k < running.len() {
            match running[k].1.try_wait() {
                Ok(Some(status)) => {
                    let (i, _) = running.swap_remove(k);
                    match status.code() {
                        Some(0) => outcome.done.push(i),
                        Some(signal::EXIT_INTERRUPTED) => outcome.interrupted.push(i),
                        _ if status.code().is_none() && stop => outcome.interrupted.push(i),
                        _ => outcome.failed.push(i),
                    }
                }
                Ok(None) => k += 1,
                Err(e) => return Err(e).context("waiting for a task"),
            }
        }
        if running.is_empty() && (queue.is_empty() || stop) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    for v in [
        &mut outcome.done,
        &mut outcome.failed,
        &mut outcome.interrupted,
    ] {
        v.sort_unstable();
    }
    Ok(outcome)
}
