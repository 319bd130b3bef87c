//! How saturated a trained deterministic actor is: over the observations of a training
//! run's replay buffer (from its checkpoint), the fraction of tanh outputs at exactly
//! ±1 in f32 (|pre-activation| above about 9, where tanh's derivative is zero in f32),
//! per action dimension, and the fraction of states where every dimension is.
//!
//!     cargo run --release --features python --example actor_saturation -- RUN_DIR [LAST]
//!
//! LAST (default: the whole buffer) restricts it to the newest LAST transitions. A
//! saturated actor gets no gradient from the critic, so its policy stops changing.
use anyhow::{bail, Context, Result};
use crossnorm::nn::rows_to_mat;
use crossnorm::rl::buffer::ReplayBuffer;
use crossnorm::rl::checkpoint;
use crossnorm::rl::train::TrainState;
use std::path::PathBuf;

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let Some(run) = args.next().map(PathBuf::from) else {
        bail!("usage: actor_saturation RUN_DIR [LAST]");
    };
    let last: Option<usize> = match args.next() {
        Some(v) => Some(
            v.parse()
                .with_context(|| format!("LAST: value {v} is invalid, expected a count"))?,
        ),
        None => None,
    };
    let (state, buffer): (TrainState, ReplayBuffer) = checkpoint::load(&run)?;
    let Some(core) = state.agent.deterministic_core() else {
        bail!("{}: a SAC run (no deterministic actor)", run.display())
    };
    let actor = &core.actor;
    let (dim, n) = (buffer.obs_dim(), buffer.len());
    let from = n - last.unwrap_or(n).min(n);
    let obs = &buffer.obs()[from * dim..n * dim];
    let rows = n - from;
    let mut at_one: Vec<usize> = Vec::new();
    let mut all = 0usize;
    for chunk in obs.chunks(1024 * dim) {
        let k = chunk.len() / dim;
        let y = actor.forward_eval(rows_to_mat(chunk, k, dim).as_ref());
        at_one.resize(y.ncols(), 0);
        for i in 0..k {
            let mut every = true;
            for (j, count) in at_one.iter_mut().enumerate() {
                if y[(i, j)].abs() == 1.0 {
                    *count += 1;
                } else {
                    every = false;
                }
            }
            all += usize::from(every);
        }
    }
    println!(
        "{}: step {}, {} buffer states (transitions {}..{})",
        run.display(),
        state.step,
        rows,
        from,
        n
    );
    let frac = |c: usize| c as f64 / rows.max(1) as f64;
    let per_dim: Vec<String> = at_one.iter().map(|&c| format!("{:.3}", frac(c))).collect();
    println!("at ±1, per action dimension: {}", per_dim.join(" "));
    println!("every dimension at ±1: {:.3}", frac(all));
    Ok(())
}
