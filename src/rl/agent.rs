//! The [`Agent`] enum the trainer drives, dispatching to DDPG, TD3 and SAC, with the
//! actor's network builder. What the three share in their updates ([`Core`], the
//! update's input and metrics) is in [`super::update`], below them; the critics and
//! their passes per normalization are in [`super::critic`]; each algorithm's TD target
//! is written out in its own file.
//!
//! Actions inside the agents and the replay buffer are **normalized to [−1, 1]** per
//! dimension (the actor ends in tanh); the trainer maps them to the env's box
//! `[low, high]` per dimension (see [`to_env_action`]), so asymmetric bounds are
//! handled and every noise scale is in units of half the action range, as
//! `max_action · noise` is in Fujimoto's code.

use serde::{Deserialize, Serialize};

pub use super::critic::{critic_config, Critics};
use super::presets::{ActorNorm, Algo, Config};
pub use super::update::UpdateStats;
use super::update::{BatchMats, Core, UpdateBatch};
use super::{ddpg::Ddpg, sac::Sac, td3::Td3};
use crate::nn::{Activation, CrossNormConfig, Mlp, MlpConfig, Norm, RenormConfig};
use crate::rl::buffer::Batch;

/// A policy action in [−1, 1] mapped to the env's box: low + (a + 1)/2 · (high − low).
pub fn to_env_action(action: &[f32], low: &[f32], high: &[f32]) -> Vec<f32> {
    action
        .iter()
        .zip(low.iter().zip(high))
        .map(|(&a, (&l, &h))| l + 0.5 * (a.clamp(-1.0, 1.0) + 1.0) * (h - l))
        .collect()
}

/// The MLP of a deterministic actor: obs → hidden (ReLU) → action (tanh).
pub fn actor_config(obs_dim: usize, hidden: &[usize], out: usize, tanh: bool) -> MlpConfig {
    MlpConfig {
        sizes: [&[obs_dim][..], hidden, &[out]].concat(),
        activation: Activation::Relu,
        output_activation: tanh.then_some(Activation::Tanh),
        norm: None,
        norm_input: false,
    }
}

/// The actor's normalization layer for `config` ([`ActorNorm`]): batch
/// renormalization is the CrossNorm layer at α = ½ (mean and variance of the whole
/// batch, which is batch renormalization of it; the batch must have an even number of
/// rows), with the critic's eps, momentum and renormalization settings, placed on the
/// observation input and after every hidden activation. Each layer counts its own
/// train-mode passes — one per actor update — for the renormalization start.
pub fn actor_norm(config: &Config) -> Option<Norm> {
    match config.actor_norm {
        ActorNorm::None => None,
        ActorNorm::BatchRenorm => Some(Norm::CrossNorm(CrossNormConfig {
            alpha: 0.5,
            eps: config.norm_eps,
            momentum: config.norm_momentum,
            renorm: Some(RenormConfig {
                start: config.renorm_start,
                r_max: config.renorm_r_max,
                d_max: config.renorm_d_max,
            }),
            ..CrossNormConfig::default()
        })),
    }
}

/// The agent of a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Agent {
    Ddpg(Ddpg),
    Td3(Td3),
    Sac(Sac),
}

impl Agent {
    /// A fresh agent for `config`; networks are initialized from `rng`, the actor first,
    /// then the critics in order. DDPG and TD3 have a tanh actor s → a (with a target
    /// copy when `config.target_networks`) and one or two critics; SAC has a policy net
    /// s → (μ, r) without a target (CleanRL's) and two critics.
    pub fn new(
        config: &Config,
        obs_dim: usize,
        action_dim: usize,
        rng: &mut impl rand::Rng,
    ) -> Self {
        let deterministic = config.algo != Algo::Sac;
        let (actor_out, critic_count) = match config.algo {
            Algo::Ddpg => (action_dim, 1),
            Algo::Td3 => (action_dim, 2),
            Algo::Sac => (2 * action_dim, 2),
        };
        let mut actor_mlp = actor_config(obs_dim, &config.actor_hidden, actor_out, deterministic);
        actor_mlp.norm = actor_norm(config);
        actor_mlp.norm_input = actor_mlp.norm.is_some();
        let actor = Mlp::new(&actor_mlp, rng);
        let critics = Critics::new(config, obs_dim + action_dim, critic_count, rng);
        let core = Core::new(config, actor, critics, deterministic);
        match config.algo {
            Algo::Ddpg => Agent::Ddpg(Ddpg { core }),
            Algo::Td3 => Agent::Td3(Td3::new(config, core)),
            Algo::Sac => Agent::Sac(Sac::new(config, action_dim, core)),
        }
    }

    /// The noise-free action in [−1, 1] (evaluation).
    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        match self {
            Agent::Ddpg(Ddpg { core }) | Agent::Td3(Td3 { core, .. }) => act_one(&core.actor, obs),
            Agent::Sac(a) => a.act(obs),
        }
    }

    /// The networks of a DDPG or TD3 agent, whose actor is the deterministic tanh policy
    /// s → a; `None` for SAC (a Gaussian policy net).
    pub fn deterministic_core(&self) -> Option<&Core> {
        match self {
            Agent::Ddpg(Ddpg { core }) | Agent::Td3(Td3 { core, .. }) => Some(core),
            Agent::Sac(_) => None,
        }
    }

    /// The exploration action in [−1, 1]: Gaussian noise of std `noise` around the
    /// deterministic action (DDPG, TD3), or a sample of the policy (SAC).
    pub fn explore(&self, obs: &[f32], noise: f64, rng: &mut impl rand::Rng) -> Vec<f32> {
        match self {
            Agent::Ddpg(_) | Agent::Td3(_) => self
                .act(obs)
                .into_iter()
                .map(|a| {
                    (a + noise as f32 * rng.sample::<f32, _>(rand_distr::StandardNormal))
                        .clamp(-1.0, 1.0)
                })
                .collect(),
            Agent::Sac(a) => a.sample(obs, rng),
        }
    }

    /// One gradient update on `batch`; `stats` is the larger batch of a CrossNorm-2048
    /// critic (its first `batch.size` rows are `batch`).
    pub fn update(
        &mut self,
        batch: &Batch,
        stats: Option<&Batch>,
        rng: &mut impl rand::Rng,
    ) -> UpdateStats {
        let input = UpdateBatch {
            batch,
            mats: BatchMats::new(batch),
            stats,
        };
        match self {
            Agent::Ddpg(a) => a.update(&input, rng),
            Agent::Td3(a) => a.update(&input, rng),
            Agent::Sac(a) => a.update(&input, rng),
        }
    }
}

/// Deterministic-actor action for one observation.
pub fn act_one(actor: &Mlp<f32>, obs: &[f32]) -> Vec<f32> {
    let x = crate::nn::rows_to_mat(obs, 1, obs.len());
    let y = actor.forward_eval(x.as_ref());
    (0..y.ncols()).map(|j| y[(0, j)]).collect()
}
