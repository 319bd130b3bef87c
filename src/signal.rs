//! SIGTERM as a request to stop at the next safe point.
//!
//! Slurm announces preemption and the end of a time limit with SIGTERM (the sweep's
//! batch script asks for it 120 s ahead with `--signal=B:TERM@120`). A training run
//! has no simulator state to save mid-episode, so the handler only raises a flag; the
//! training loop looks at it at every episode end, writes its checkpoint there and
//! stops with [`Interrupted`], which the binary turns into exit code
//! [`EXIT_INTERRUPTED`]. The requeued task resumes from that checkpoint.
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

/// Exit code of a task stopped by SIGTERM after saving its state (sysexits'
/// EX_TEMPFAIL: "try again later"); the batch script requeues on it.
pub const EXIT_INTERRUPTED: i32 = 75;

static REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_term(_signal: libc::c_int) {
    // Only an atomic store: nothing else is async-signal-safe.
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Route SIGTERM to the flag (instead of ending the process at once).
pub fn install() {
    install_for(&[libc::SIGTERM]);
}

/// Route each of `signals` to the flag.
pub fn install_for(signals: &[libc::c_int]) {
    let handler = on_term as extern "C" fn(libc::c_int) as libc::sighandler_t;
    for &s in signals {
        // SAFETY: the handler only stores to an atomic; glibc's signal() keeps
        // SA_RESTART semantics, so blocking reads and writes are not cut short.
        unsafe {
            libc::signal(s, handler);
        }
    }
}

/// Whether a stop was requested since the process started.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// A training run stopped on request, its state saved.
#[derive(Debug, thiserror::Error)]
#[error("interrupted by SIGTERM at step {step}; checkpoint written to {}, the next run of this task resumes from it", dir.join("checkpoint.bin").display())]
pub struct Interrupted {
    pub step: usize,
    pub dir: PathBuf,
}
