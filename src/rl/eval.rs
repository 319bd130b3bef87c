//! Policy evaluation as in Fujimoto's `eval_policy`: noise-free episodes on a separate
//! env, seeded `seed + 100` at the first reset of every evaluation, so every
//! evaluation sees the same sequence of start states.

use super::agent::{to_env_action, Agent};
use crate::env::{Env, EnvError};

/// Mean and (population) standard deviation of the undiscounted return over
/// `episodes` noise-free episodes.
pub fn evaluate(
    agent: &Agent,
    env: &mut dyn Env,
    seed: u64,
    episodes: usize,
) -> Result<(f64, f64), EnvError> {
    let mut returns = Vec::with_capacity(episodes);
    for episode in 0..episodes {
        let mut obs = env.reset(if episode == 0 { Some(seed) } else { None })?;
        let mut total = 0.0;
        loop {
            let action = to_env_action(&agent.act(&obs), env.action_low(), env.action_high());
            let step = env.step(&action)?;
            total += step.reward;
            if step.done() {
                break;
            }
            obs = step.obs;
        }
        returns.push(total);
    }
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    Ok((mean, var.sqrt()))
}
