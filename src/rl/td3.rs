//! TD3 (Fujimoto et al. 2018): twin critics with the clipped double-Q target, target
//! policy smoothing and delayed actor / target updates — `TD3.py` as one update
//! function, with the critic normalizations of the CrossNorm paper (see
//! [`super::agent`] for how each normalization runs the critic).

use faer::Mat;
use serde::{Deserialize, Serialize};

use super::update::{smooth, stats_inputs, Core, UpdateBatch, UpdateStats};
use super::presets::Config;

/// A TD3 agent: the shared [`Core`] with twin critics, and the target smoothing noise
/// and policy delay; built by [`Agent::new`](super::agent::Agent::new).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Td3 {
    /// Flattened: the checkpoint keeps the agent's fields at its top level.
    #[serde(flatten)]
    pub core: Core,
    policy_noise: f64,
    noise_clip: f64,
    policy_delay: usize,
}

impl Td3 {
    /// `core` with `config`'s target smoothing and policy delay.
    pub fn new(config: &Config, core: Core) -> Self {
        Self {
            core,
            policy_noise: config.policy_noise,
            noise_clip: config.noise_clip,
            policy_delay: config.policy_delay,
        }
    }

    /// a′ = clip(π′(s′) + clip(N(0, σ), −c, c), −1, 1), π′ the target actor if any.
    fn next_action(&mut self, next_obs: &Mat<f32>, rng: &mut impl rand::Rng) -> Mat<f32> {
        let mut a = self.core.target_action(next_obs);
        smooth(&mut a, self.policy_noise, self.noise_clip, rng);
        a
    }

    /// One TD3 update.
    pub fn update(&mut self, input: &UpdateBatch, rng: &mut impl rand::Rng) -> UpdateStats {
        self.core.updates += 1;
        let (batch, m) = (input.batch, &input.mats);

        // Critic. Target policy smoothing, then the clipped double-Q target
        //   y = r + γ · not_done · min(Q₁′(s′, a′), Q₂′(s′, a′)),
        // and L = Σₖ mean (Qₖ(s, a) − y)².
        let next_action = self.next_action(&m.next_obs, rng);
        let stats = stats_inputs(input.stats, |next_obs| self.next_action(next_obs, rng));
        let (q, q_next) = self.core.critic_values(m, &next_action, stats);
        let gamma = self.core.gamma();
        let y: Vec<f32> = (0..batch.size)
            .map(|i| {
                let target_q = q_next[0][i].min(q_next[1][i]);
                batch.reward[i] + gamma * batch.not_done[i] * target_q
            })
            .collect();
        let critic = self.core.critic_regression(&q, &y);

        // Delayed actor: L = −mean Q₁(s, π(s)) (critic in eval mode), then Polyak targets.
        let mut actor_loss = None;
        if self.core.updates.is_multiple_of(self.policy_delay as u64) {
            actor_loss = Some(self.core.deterministic_actor_step(&m.obs));
            self.core.polyak();
        }
        UpdateStats {
            actor_loss,
            ..critic
        }
    }
}
