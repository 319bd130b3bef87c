//! DDPG as in Fujimoto's `OurDDPG.py`: one critic on cat(s, a), deterministic actor
//! updated every step, Polyak targets (optional), no target policy smoothing — with the
//! critic normalizations of the CrossNorm paper (see [`super::agent`]).

use serde::{Deserialize, Serialize};

use super::agent::{
    act_one, actor_config, critic_mse, deterministic_actor_step, hcat, mean, td_target, BatchMats,
    Critics, Optim, UpdateStats,
};
use super::presets::Config;
use crate::nn::Mlp;
use crate::rl::buffer::Batch;

/// A DDPG agent.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Ddpg {
    pub actor: Mlp<f32>,
    pub actor_target: Option<Mlp<f32>>,
    pub critics: Critics,
    actor_opt: Optim,
    critic_opt: Optim,
    gamma: f64,
    tau: f64,
    pub updates: u64,
}

impl Ddpg {
    /// Initializes the actor, then the critic from `rng`.
    pub fn new(
        config: &Config,
        obs_dim: usize,
        action_dim: usize,
        rng: &mut impl rand::Rng,
    ) -> Self {
        let actor = Mlp::new(
            &actor_config(obs_dim, &config.actor_hidden, action_dim, true),
            rng,
        );
        let critics = Critics::new(config, obs_dim + action_dim, 1, rng);
        Self {
            actor_target: config.target_networks.then(|| actor.clone()),
            actor,
            critics,
            actor_opt: Optim::new(config.optimizer, config.actor_lr),
            critic_opt: Optim::new(config.optimizer, config.critic_lr),
            gamma: config.gamma,
            tau: config.tau,
            updates: 0,
        }
    }

    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        act_one(&self.actor, obs)
    }

    /// One DDPG update. `_rng` is unused (no target noise); kept for a uniform signature.
    pub fn update(
        &mut self,
        batch: &Batch,
        stats: Option<&Batch>,
        _rng: &mut impl rand::Rng,
    ) -> UpdateStats {
        self.updates += 1;
        let m = BatchMats::new(batch);
        let actor = self.actor_target.as_ref().unwrap_or(&self.actor);

        // Critic: y = r + γ·not_done·Q′(s′, π′(s′)),  L = mean (Q(s, a) − y)².
        let next_action = actor.forward_eval(m.next_obs.as_ref());
        let stats_mats = stats.map(|b| {
            let sm = BatchMats::new(b);
            let next = actor.forward_eval(sm.next_obs.as_ref());
            (
                hcat(sm.obs.as_ref(), sm.action.as_ref()),
                hcat(sm.next_obs.as_ref(), next.as_ref()),
            )
        });
        let (q, q_next) = self.critics.q_train(
            hcat(m.obs.as_ref(), m.action.as_ref()).as_ref(),
            hcat(m.next_obs.as_ref(), next_action.as_ref()).as_ref(),
            stats_mats.as_ref().map(|(a, b)| (a.as_ref(), b.as_ref())),
        );
        let y = td_target(batch, self.gamma, |i| q_next[0][i]);
        let (critic_loss, dq) = critic_mse(&q, &y);
        self.critics.backward(&dq);
        self.critic_opt.step(&mut self.critics.nets);

        // Actor: L = −mean Q(s, π(s)) with the critic in eval mode; then Polyak targets.
        let actor_loss = deterministic_actor_step(
            &mut self.actor,
            &mut self.actor_opt,
            &mut self.critics,
            &m.obs,
        );
        self.critics.polyak(self.tau as f32);
        if let Some(t) = &mut self.actor_target {
            t.polyak(&self.actor, self.tau as f32);
        }
        UpdateStats {
            critic_loss,
            mean_q: mean(&q[0]),
            actor_loss: Some(actor_loss),
            alpha: None,
        }
    }
}
