//! DDPG as in Fujimoto's `OurDDPG.py`: one critic on cat(s, a), deterministic actor
//! updated every step, Polyak targets (optional), no target policy smoothing — with the
//! critic normalizations of the CrossNorm paper (see [`super::critic`]).

use serde::{Deserialize, Serialize};

use super::update::{stats_inputs, Core, UpdateBatch, UpdateStats};

/// A DDPG agent: the shared [`Core`] with one critic; built by
/// [`Agent::new`](super::agent::Agent::new).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Ddpg {
    /// Flattened: the checkpoint keeps the agent's fields at its top level.
    #[serde(flatten)]
    pub core: Core,
}

impl Ddpg {
    /// One DDPG update. `_rng` is unused (no target noise); kept for a uniform signature.
    pub fn update(&mut self, input: &UpdateBatch, _rng: &mut impl rand::Rng) -> UpdateStats {
        self.core.updates += 1;
        let (batch, m) = (input.batch, &input.mats);

        // Critic: y = r + γ · not_done · Q′(s′, π′(s′)),  L = mean (Q(s, a) − y)².
        let next_action = self.core.target_action(&m.next_obs);
        let stats = stats_inputs(input.stats, |next_obs| self.core.target_action(next_obs));
        let (q, q_next) = self.core.critic_values(m, &next_action, stats);
        let gamma = self.core.gamma();
        let y: Vec<f32> = (0..batch.size)
            .map(|i| batch.reward[i] + gamma * batch.not_done[i] * q_next[0][i])
            .collect();
        let critic = self.core.critic_regression(&q, &y);

        // Actor: L = −mean Q(s, π(s)) with the critic in eval mode; then Polyak targets.
        let actor_loss = self.core.deterministic_actor_step(&m.obs);
        self.core.polyak();
        UpdateStats {
            actor_loss: Some(actor_loss),
            ..critic
        }
    }
}
