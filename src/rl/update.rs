//! What DDPG, TD3 and SAC share in their updates: the networks and optimizers with
//! the update steps common to the three ([`Core`]), the input of one update
//! ([`UpdateBatch`]) and its metrics ([`UpdateStats`]), the critic regression
//! ([`critic_mse`]) and TD3's target smoothing ([`smooth`]). Below the algorithms
//! (`ddpg`, `td3`, `sac`), which are below the [`Agent`](super::agent::Agent) enum
//! that dispatches to them.

use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

use super::buffer::Batch;
use super::critic::Critics;
use super::presets::{Config, OptimizerKind};
use crate::nn::{hcat, Adam, AdamConfig, EvalScratch, Mlp, Optimizer, RmsProp, RmsPropConfig};

/// Adam or RMSprop over f32 tensors (serde, for checkpoints).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Optim {
    Adam(Adam<f32>),
    RmsProp(RmsProp<f32>),
}

impl Optim {
    /// `config`'s optimizer (and, for Adam, its β₁, β₂) at learning rate `lr`.
    pub fn new(config: &Config, lr: f64) -> Self {
        match config.optimizer {
            OptimizerKind::Adam => Optim::Adam(Adam::new(AdamConfig {
                lr,
                beta1: config.adam_beta1,
                beta2: config.adam_beta2,
                ..AdamConfig::default()
            })),
            OptimizerKind::Rmsprop => Optim::RmsProp(RmsProp::new(RmsPropConfig {
                lr,
                ..RmsPropConfig::default()
            })),
        }
    }

    /// One step over every parameter tensor of `nets`, in order.
    pub fn step(&mut self, nets: &mut [Mlp<f32>]) {
        let tensors = nets.iter_mut().flat_map(|n| n.tensors_mut());
        match self {
            Optim::Adam(o) => o.step(tensors),
            Optim::RmsProp(o) => o.step(tensors),
        }
    }
}

/// What DDPG, TD3 and SAC share: the actor (and its target copy, DDPG and TD3 only),
/// the critics, one optimizer for each, γ, τ and the update count — with the steps
/// common to their updates.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Core {
    pub actor: Mlp<f32>,
    /// `None` without target networks, and always for SAC.
    pub actor_target: Option<Mlp<f32>>,
    pub critics: Critics,
    actor_opt: Optim,
    critic_opt: Optim,
    gamma: f64,
    tau: f64,
    /// Updates so far (TD3: drives the policy delay).
    pub updates: u64,
    /// Reused buffers of the eval-mode actor passes.
    #[serde(skip)]
    scratch: EvalScratch<f32>,
}

impl Core {
    /// `actor` and `critics` with `config`'s optimizers, γ and τ; the actor gets a
    /// target copy if `actor_target` and `config.target_networks`.
    pub fn new(config: &Config, actor: Mlp<f32>, critics: Critics, actor_target: bool) -> Self {
        Self {
            actor_target: (actor_target && config.target_networks).then(|| actor.clone()),
            actor,
            critics,
            actor_opt: Optim::new(config, config.actor_lr),
            critic_opt: Optim::new(config, config.critic_lr),
            gamma: config.gamma,
            tau: config.tau,
            updates: 0,
            scratch: EvalScratch::default(),
        }
    }

    /// π′: the target actor if any, else the actor.
    pub fn target_actor(&self) -> &Mlp<f32> {
        self.actor_target.as_ref().unwrap_or(&self.actor)
    }

    /// γ of the TD target, in the f32 the targets are computed in.
    pub fn gamma(&self) -> f32 {
        self.gamma as f32
    }

    /// Q(s, a) and the stop-gradient Q(s′, a′) of every critic, from one
    /// [`Critics::q_train`] on cat(s, a) and cat(s′, a′), a′ = `next_action` (and the
    /// statistics batch of a CrossNorm-2048 critic, see [`stats_inputs`]).
    pub fn critic_values(
        &mut self,
        m: &BatchMats,
        next_action: &Mat<f32>,
        stats: Option<(Mat<f32>, Mat<f32>)>,
    ) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
        let (sa, sa_next) = m.critic_inputs(next_action);
        self.critics.q_train(
            sa.as_ref(),
            sa_next.as_ref(),
            stats.as_ref().map(|(a, b)| (a.as_ref(), b.as_ref())),
        )
    }

    /// The critic regression onto the TD target `y`: L = Σₖ mean (Qₖ(s, a) − y)², its
    /// backward and one optimizer step. Returns the update's critic metrics: L and the
    /// mean Q(s, a) of the first critic (the actor's fields unset).
    pub fn critic_regression(&mut self, q: &[Vec<f32>], y: &[f32]) -> UpdateStats {
        let (critic_loss, dq) = critic_mse(q, y);
        self.critics.backward(&dq);
        self.critic_opt.step(&mut self.critics.nets);
        UpdateStats {
            critic_loss,
            mean_q: mean(&q[0]),
            ..UpdateStats::default()
        }
    }

    /// π′(s′) in eval mode: the target actor if any, else the actor, in the core's
    /// reused buffers.
    pub fn target_action(&mut self, next_obs: &Mat<f32>) -> Mat<f32> {
        let actor = self.actor_target.as_ref().unwrap_or(&self.actor);
        crate::nn::matrix::copy(actor.forward_eval_with(next_obs.as_ref(), &mut self.scratch))
    }

    /// The actor step after a train-mode [`Mlp::forward_train`] of the actor: backward
    /// from dL/d(output) `grad` (gradients zeroed first), then one optimizer step.
    pub fn actor_step(&mut self, grad: MatRef<'_, f32>) {
        self.actor.zero_grad();
        self.actor.backward(grad);
        self.actor_opt.step(std::slice::from_mut(&mut self.actor));
    }

    /// The deterministic-actor step of DDPG and TD3: L = −mean Q₁(s, π(s)) with the
    /// critic in eval mode; returns L.
    pub fn deterministic_actor_step(&mut self, obs: &Mat<f32>) -> f64 {
        let n = obs.nrows();
        let pi = self.actor.forward_train(obs.as_ref());
        let q = self
            .critics
            .q_eval_cached(0, hcat(obs.as_ref(), pi.as_ref()).as_ref());
        let dx = self.critics.input_grad(0, &vec![-1.0 / n as f32; n]);
        let dpi = dx.as_ref().subcols(obs.ncols(), pi.ncols());
        let mut grad = Mat::zeros(n, pi.ncols());
        grad.copy_from(dpi);
        self.actor_step(grad.as_ref());
        -mean(&q)
    }

    /// θ′ ← τ θ + (1 − τ) θ′ for the target critics, then the target actor (no-op for
    /// those without targets).
    pub fn polyak(&mut self) {
        let tau = self.tau as f32;
        self.critics.polyak(tau);
        if let Some(t) = &mut self.actor_target {
            t.polyak(&self.actor, tau);
        }
    }
}

/// Metrics of one update, for the training log.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Sum over critics of mean (Q − y)².
    pub critic_loss: f64,
    /// Mean Q(s, a) of the first critic over the batch.
    pub mean_q: f64,
    /// The actor loss when the actor was updated.
    pub actor_loss: Option<f64>,
    /// SAC's temperature.
    pub alpha: Option<f64>,
}

/// Mean of `v` in f64.
pub fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64
}

/// The input of one algorithm's update: the minibatch (r, not_done), its matrices s, a,
/// s′, and the larger statistics batch of a CrossNorm-2048 critic, if any.
pub struct UpdateBatch<'a> {
    pub batch: &'a Batch,
    pub mats: BatchMats,
    pub stats: Option<&'a Batch>,
}

/// The matrices of a batch: s, a, s′ (rows = transitions).
pub struct BatchMats {
    pub obs: Mat<f32>,
    pub action: Mat<f32>,
    pub next_obs: Mat<f32>,
}

impl BatchMats {
    pub fn new(b: &Batch) -> Self {
        let (o, a) = (b.obs.len() / b.size, b.action.len() / b.size);
        Self {
            obs: crate::nn::rows_to_mat(&b.obs, b.size, o),
            action: crate::nn::rows_to_mat(&b.action, b.size, a),
            next_obs: crate::nn::rows_to_mat(&b.next_obs, b.size, o),
        }
    }

    /// The critic's inputs cat(s, a) and cat(s′, a′), a′ = `next_action`.
    pub fn critic_inputs(&self, next_action: &Mat<f32>) -> (Mat<f32>, Mat<f32>) {
        (
            hcat(self.obs.as_ref(), self.action.as_ref()),
            hcat(self.next_obs.as_ref(), next_action.as_ref()),
        )
    }
}

/// The critic's inputs for the statistics batch of a CrossNorm-2048 critic, if any (see
/// [`Critics::q_train`]), a′ = `next_action(s′)`.
pub fn stats_inputs(
    stats: Option<&Batch>,
    next_action: impl FnOnce(&Mat<f32>) -> Mat<f32>,
) -> Option<(Mat<f32>, Mat<f32>)> {
    stats.map(|b| {
        let sm = BatchMats::new(b);
        sm.critic_inputs(&next_action(&sm.next_obs))
    })
}

/// The critic loss L = Σₖ mean((Qₖ − y)²) over the critics, and dL/dQₖ = 2(Qₖ − y)/N:
/// the regression step shared by DDPG, TD3 and SAC.
pub fn critic_mse(q: &[Vec<f32>], y: &[f32]) -> (f64, Vec<Vec<f32>>) {
    let n = y.len();
    let mut loss = 0.0;
    let dq = q
        .iter()
        .map(|qk| {
            loss += qk
                .iter()
                .zip(y)
                .map(|(&q, &y)| ((q - y) as f64).powi(2))
                .sum::<f64>()
                / n as f64;
            qk.iter()
                .zip(y)
                .map(|(&q, &y)| 2.0 * (q - y) / n as f32)
                .collect()
        })
        .collect();
    (loss, dq)
}

/// Adds clipped Gaussian noise (TD3 target policy smoothing) and clamps to [−1, 1].
pub fn smooth(actions: &mut Mat<f32>, std: f64, clip: f64, rng: &mut impl rand::Rng) {
    if std == 0.0 {
        return;
    }
    let (std, clip) = (std as f32, clip as f32);
    for j in 0..actions.ncols() {
        for v in actions.col_as_slice_mut(j) {
            let eps = (std * rng.sample::<f32, _>(rand_distr::StandardNormal)).clamp(-clip, clip);
            *v = (*v + eps).clamp(-1.0, 1.0);
        }
    }
}
