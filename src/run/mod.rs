//! Typed requests, one per job: each has a `validate()` giving the one-line errors of
//! the command line (file, field or flag, value), an `execute()` that returns typed
//! results without touching the disk, and a separate, atomic step that writes the run
//! directory. The CLI (`cli/`) and the Python package (`python/`) are thin shells that
//! build these requests from their arguments; neither parses the other's.
//!
//! Built so far: the phase diagram ([`phase`]), the merge of its tiles ([`merge`]),
//! the stress sweep ([`stress`]) and sampled TD ([`sampled`]). The other jobs (train,
//! features, fixed-buffer, report, `stress merge`, `stress --search`) are still driven
//! from `cli/` directly.

pub mod merge;
pub mod phase;
pub mod sampled;
pub mod stress;
