//! `crossnorm bench`: throughput benchmarks, each beside its peer script in the
//! repository's benches/peers, measured in the same invocation, with the ratio.
//! Absolute times on shared machines are noisy; the ratio is what to compare.
//!
//! One file per benchmark; [`peer`] runs the peer scripts for them.

use anyhow::Result;
use clap::Subcommand;

pub mod env;
pub mod lowrank;
pub mod peer;
pub mod phase;
pub mod sampled;
pub mod train;
pub mod update;

pub use env::EnvArgs;
pub use lowrank::LowrankArgs;
pub use phase::PhaseArgs;

#[derive(Subcommand, Debug, Clone)]
pub enum Which {
    /// Baird 201×201 at T = 50 000 against benches/peers/phase_numpy_power.py, and a
    /// 64-feature random-baird grid.
    Phase(PhaseArgs),
    /// Gradient updates/s (default 256-256, batch 256, synthetic Walker2d-sized data)
    /// against benches/peers/td3_torch.py, plus the CrossNorm / CrossRenorm presets.
    Update(update::UpdateArgs),
    /// A training run after the random phase (evaluations with --eval-every): env
    /// steps/s and the share of env stepping, sampling, updates and the rest, against
    /// benches/peers/sb3_td3.py (Stable-Baselines3 TD3).
    Train(train::TrainArgs),
    /// Environment steps/s through crossnorm's Env trait (gymnasium through pyo3, or
    /// the built-in PointMass-v0), fixed action, resets included. No peer.
    Env(EnvArgs),
    /// Minibatch TD(0) with batch recentering on Baird (B = 256 by default), MDP steps/s
    /// against benches/peers/sampled_numpy.py (NumPy, vectorized over the seeds).
    Sampled(sampled::SampledArgs),
    /// One problem's N×N phase diagram by the full eigenvalue path (the peer), the
    /// low-rank rate path and the spectral path, in one invocation: times, the largest
    /// rate and ln V̄ differences from the full path, verdict agreement, and how many
    /// pixels each fast path decided itself.
    Lowrank(LowrankArgs),
}

pub fn run(which: Which) -> Result<()> {
    match which {
        Which::Phase(a) => phase::phase(a),
        Which::Update(a) => update::run(a),
        Which::Train(a) => train::run(a),
        Which::Env(a) => env::env_steps(a),
        Which::Lowrank(a) => lowrank::lowrank(a),
        Which::Sampled(a) => sampled::sampled(a),
    }
}
