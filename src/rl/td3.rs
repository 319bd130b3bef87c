//! TD3 (Fujimoto et al. 2018): twin critics with the clipped double-Q target, target
//! policy smoothing and delayed actor / target updates — `TD3.py` as one update
//! function, with the critic normalizations of the CrossNorm paper (see
//! [`super::agent`] for how each normalization runs the critic).

use serde::{Deserialize, Serialize};

use super::agent::{
    act_one, critic_mse, deterministic_actor_step, hcat, mean, smooth, td_target, BatchMats,
    Critics, Optim, UpdateStats,
};
use super::presets::Config;
use crate::nn::Mlp;
use crate::rl::buffer::Batch;

/// A TD3 agent: actor, twin critics, optional targets, optimizers, update counter.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Td3 {
    pub actor: Mlp<f32>,
    pub actor_target: Option<Mlp<f32>>,
    pub critics: Critics,
    actor_opt: Optim,
    critic_opt: Optim,
    gamma: f64,
    tau: f64,
    policy_noise: f64,
    noise_clip: f64,
    policy_delay: usize,
    /// Critic updates so far (drives the policy delay).
    pub updates: u64,
}

impl Td3 {
    /// Initializes the actor, then critic 1, then critic 2 from `rng`.
    pub fn new(
        config: &Config,
        obs_dim: usize,
        action_dim: usize,
        rng: &mut impl rand::Rng,
    ) -> Self {
        let actor = Mlp::new(
            &super::agent::actor_config(obs_dim, &config.actor_hidden, action_dim, true),
            rng,
        );
        let critics = Critics::new(config, obs_dim + action_dim, 2, rng);
        Self {
            actor_target: config.target_networks.then(|| actor.clone()),
            actor,
            critics,
            actor_opt: Optim::new(config.optimizer, config.actor_lr),
            critic_opt: Optim::new(config.optimizer, config.critic_lr),
            gamma: config.gamma,
            tau: config.tau,
            policy_noise: config.policy_noise,
            noise_clip: config.noise_clip,
            policy_delay: config.policy_delay,
            updates: 0,
        }
    }

    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        act_one(&self.actor, obs)
    }

    /// a′ = clip(π′(s′) + clip(N(0, σ), −c, c), −1, 1), π′ the target actor if any.
    fn next_action(&self, next_obs: &faer::Mat<f32>, rng: &mut impl rand::Rng) -> faer::Mat<f32> {
        let actor = self.actor_target.as_ref().unwrap_or(&self.actor);
        let mut a = actor.forward_eval(next_obs.as_ref());
        smooth(&mut a, self.policy_noise, self.noise_clip, rng);
        a
    }

    /// One TD3 update.
    pub fn update(
        &mut self,
        batch: &Batch,
        stats: Option<&Batch>,
        rng: &mut impl rand::Rng,
    ) -> UpdateStats {
        self.updates += 1;
        let m = BatchMats::new(batch);

        // Critic: y = r + γ·not_done·min(Q₁′(s′, a′), Q₂′(s′, a′)),  L = Σₖ mean (Qₖ(s, a) − y)².
        let next_action = self.next_action(&m.next_obs, rng);
        let stats_mats = stats.map(|b| {
            let sm = BatchMats::new(b);
            let next = self.next_action(&sm.next_obs, rng);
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
        let y = td_target(batch, self.gamma, |i| q_next[0][i].min(q_next[1][i]));
        let (critic_loss, dq) = critic_mse(&q, &y);
        self.critics.backward(&dq);
        self.critic_opt.step(&mut self.critics.nets);

        // Delayed actor: L = −mean Q₁(s, π(s)) (critic in eval mode), then Polyak targets.
        let mut actor_loss = None;
        if self.updates.is_multiple_of(self.policy_delay as u64) {
            actor_loss = Some(deterministic_actor_step(
                &mut self.actor,
                &mut self.actor_opt,
                &mut self.critics,
                &m.obs,
            ));
            self.critics.polyak(self.tau as f32);
            if let Some(t) = &mut self.actor_target {
                t.polyak(&self.actor, self.tau as f32);
            }
        }
        UpdateStats {
            critic_loss,
            mean_q: mean(&q[0]),
            actor_loss,
            alpha: None,
        }
    }
}
