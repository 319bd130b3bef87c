//! crossnorm: stability of off-policy TD learning under feature normalization.
//!
//! The linear half (`linear`, `stress`, `plot`) needs no Python; the deep-RL half
//! (`nn`, `rl`, `env`) reaches gymnasium / MuJoCo through pyo3 behind the `python`
//! cargo feature (see `env`).

pub mod cli;
pub mod env;
pub mod io;
pub mod limits;
pub mod linear;
pub mod nn;
pub mod phase_diagram;
pub mod plot;
pub mod report;
pub mod rl;
pub mod run;
pub mod signal;
pub mod simd;
pub mod stress;
pub mod sweep;
