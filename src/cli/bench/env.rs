//! `crossnorm bench env`: environment steps/s through crossnorm's Env trait. No peer.

use std::time::Instant;

use anyhow::Result;
use clap::Args as ClapArgs;

#[derive(ClapArgs, Debug, Clone)]
pub struct EnvArgs {
    /// A gymnasium id (needs the `python` feature) or PointMass-v0.
    #[arg(long, default_value = "Walker2d-v5")]
    pub env: String,
    /// Steps to time.
    #[arg(long, default_value_t = 50_000)]
    pub steps: usize,
}

pub fn env_steps(a: EnvArgs) -> Result<()> {
    let mut env = crate::env::make_env(&a.env, 0)?;
    let action: Vec<f32> = (0..env.action_dim())
        .map(|i| 0.2 * ((i as f32) * 1.7).sin())
        .collect();
    env.reset(None)?;
    let start = Instant::now();
    for _ in 0..a.steps {
        if env.step(&action)?.done() {
            env.reset(None)?;
        }
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "{} through crossnorm::env: {:.0} steps/s ({} steps in {secs:.2} s, resets included)",
        a.env,
        a.steps as f64 / secs,
        a.steps
    );
    Ok(())
}
