//! What the agents share: the critic ensemble with its normalization plumbing
//! ([`Critics`]), optimizers, network builders, batch-to-matrix helpers, and the
//! [`Agent`] enum the trainer drives.
//!
//! Actions inside the agents and the replay buffer are **normalized to [−1, 1]** per
//! dimension (the actor ends in tanh); the trainer maps them to the env's box
//! `[low, high]` per dimension (see [`to_env_action`]), so asymmetric bounds are
//! handled and every noise scale is in units of half the action range, as
//! `max_action · noise` is in Fujimoto's code.
//!
//! # Critic passes, by normalization
//!
//! | critic norm            | Q(s, a) (gradient)            | Q(s′, a′) (stop-gradient)                         |
//! |------------------------|-------------------------------|---------------------------------------------------|
//! | none, LayerNorm        | train pass on (s, a)          | eval pass of the target (or current) critic         |
//! | BatchNorm, BatchRenorm | train pass on (s, a)          | separate train pass of the target (or current) critic on (s′, a′) |
//! | CrossNorm, CrossRenorm | rows 0..N of one train pass over [(s, a); (s′, a′)] | rows N..2N of that pass (current critic), or of the target critic's own concatenated pass |
//!
//! In the concatenated pass the target half gets zero output gradient, so gradients
//! reach it only through the shared statistics — `q_next.detach()` after a joint
//! forward in PyTorch. The actor loss always runs the critic in eval mode (running
//! statistics, treated as constants).

use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

use super::presets::{Algo, Config, CriticNorm, OptimizerKind};
use super::{ddpg::Ddpg, sac::Sac, td3::Td3};
use crate::nn::{
    Activation, Adam, AdamConfig, BatchNormConfig, CrossNormConfig, LayerNormConfig, Mlp,
    MlpConfig, Mode, Norm, Optimizer, RenormConfig, RmsProp, RmsPropConfig,
};
use crate::rl::buffer::Batch;

/// Row-major `n × width` data as a matrix.
pub fn rows_to_mat(data: &[f32], n: usize, width: usize) -> Mat<f32> {
    debug_assert_eq!(data.len(), n * width);
    Mat::from_fn(n, width, |i, j| data[i * width + j])
}

/// `[a | b]`: the columns of `a` then those of `b` (e.g. cat(s, a)).
pub fn hcat(a: MatRef<'_, f32>, b: MatRef<'_, f32>) -> Mat<f32> {
    assert_eq!(a.nrows(), b.nrows(), "hcat: row counts differ");
    let mut out = Mat::zeros(a.nrows(), a.ncols() + b.ncols());
    out.as_mut().subcols_mut(0, a.ncols()).copy_from(a);
    out.as_mut().subcols_mut(a.ncols(), b.ncols()).copy_from(b);
    out
}

/// `[a; b]`: the rows of `a` then those of `b` (the concatenated batch [off; on]).
pub fn vcat(a: MatRef<'_, f32>, b: MatRef<'_, f32>) -> Mat<f32> {
    assert_eq!(a.ncols(), b.ncols(), "vcat: column counts differ");
    let mut out = Mat::zeros(a.nrows() + b.nrows(), a.ncols());
    out.as_mut().subrows_mut(0, a.nrows()).copy_from(a);
    out.as_mut().subrows_mut(a.nrows(), b.nrows()).copy_from(b);
    out
}

/// Column 0 of `m`, rows `start..start + len`, as a vector.
fn column(m: &Mat<f32>, start: usize, len: usize) -> Vec<f32> {
    m.col_as_slice(0)[start..start + len].to_vec()
}

/// A policy action in [−1, 1] mapped to the env's box: low + (a + 1)/2 · (high − low).
pub fn to_env_action(action: &[f32], low: &[f32], high: &[f32]) -> Vec<f32> {
    action
        .iter()
        .zip(low.iter().zip(high))
        .map(|(&a, (&l, &h))| l + 0.5 * (a.clamp(-1.0, 1.0) + 1.0) * (h - l))
        .collect()
}

/// Adam or RMSprop over f32 tensors (serde, for checkpoints).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Optim {
    Adam(Adam<f32>),
    RmsProp(RmsProp<f32>),
}

impl Optim {
    pub fn new(kind: OptimizerKind, lr: f64) -> Self {
        match kind {
            OptimizerKind::Adam => Optim::Adam(Adam::new(AdamConfig {
                lr,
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

/// The MLP of a critic on cat(s, a), with the normalization placed as in the paper:
/// after every hidden activation, and on the input except for LayerNorm.
pub fn critic_config(config: &Config, input: usize) -> MlpConfig {
    let renorm = RenormConfig {
        start: config.renorm_start,
        r_max: config.renorm_r_max,
        d_max: config.renorm_d_max,
    };
    let cross = |alpha: f64, renorm: Option<RenormConfig>| {
        Norm::CrossNorm(CrossNormConfig {
            alpha,
            eps: config.norm_eps,
            momentum: config.norm_momentum,
            renorm,
            ..CrossNormConfig::default()
        })
    };
    let (norm, norm_input) = match config.critic_norm {
        CriticNorm::None => (None, false),
        CriticNorm::BatchNorm => (
            Some(Norm::BatchNorm(BatchNormConfig {
                eps: config.norm_eps,
                momentum: config.norm_momentum,
                affine: true,
            })),
            true,
        ),
        CriticNorm::LayerNorm => (
            Some(Norm::LayerNorm(LayerNormConfig {
                eps: config.norm_eps,
                elementwise_affine: true,
            })),
            false,
        ),
        CriticNorm::CrossNorm => (Some(cross(config.cross_alpha, None)), true),
        CriticNorm::CrossRenorm => (Some(cross(config.cross_alpha, Some(renorm))), true),
        CriticNorm::BatchRenorm => (Some(cross(0.5, Some(renorm))), true),
    };
    MlpConfig {
        sizes: [&[input][..], &config.critic_hidden, &[1]].concat(),
        activation: Activation::Relu,
        output_activation: None,
        norm,
        norm_input,
    }
}

/// How the critic computes Q(s, a) and Q(s′, a′) (see the module table).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
enum PassKind {
    RowWise,
    Separate,
    Concatenated,
}

/// One or two critics (TD3/SAC: twin), optionally with target copies.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Critics {
    pub nets: Vec<Mlp<f32>>,
    /// `None` without target networks: targets come from `nets` with stop-gradient.
    pub targets: Option<Vec<Mlp<f32>>>,
    kind: PassKind,
    /// Rows N of the last [`Critics::q_train`] (the off-policy half).
    #[serde(skip)]
    rows: usize,
}

impl Critics {
    /// `count` critics of `config`'s shape on inputs of width `input`, initialized from
    /// `rng` in order; targets start as copies.
    pub fn new(config: &Config, input: usize, count: usize, rng: &mut impl rand::Rng) -> Self {
        let mlp = critic_config(config, input);
        let nets: Vec<Mlp<f32>> = (0..count).map(|_| Mlp::new(&mlp, rng)).collect();
        let kind = match config.critic_norm {
            CriticNorm::None | CriticNorm::LayerNorm => PassKind::RowWise,
            CriticNorm::BatchNorm | CriticNorm::BatchRenorm => PassKind::Separate,
            CriticNorm::CrossNorm | CriticNorm::CrossRenorm => PassKind::Concatenated,
        };
        let targets = config.target_networks.then(|| nets.clone());
        Self {
            nets,
            targets,
            kind,
            rows: 0,
        }
    }

    /// Train-mode pass for the critic loss: returns, per critic, Q(s, a) (cached for
    /// [`Critics::backward`]) and the stop-gradient Q(s′, a′) of the target (or current)
    /// critic. `stats`, for CrossNorm critics only, is a larger `([s, a], [s′, a′])`
    /// pair whose statistics the layers compute first and then apply to this batch.
    pub fn q_train(
        &mut self,
        sa: MatRef<'_, f32>,
        sa_next: MatRef<'_, f32>,
        stats: Option<(MatRef<'_, f32>, MatRef<'_, f32>)>,
    ) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
        let n = sa.nrows();
        self.rows = n;
        let mut q = Vec::with_capacity(self.nets.len());
        let mut q_next = Vec::with_capacity(self.nets.len());
        match self.kind {
            PassKind::RowWise => {
                for (k, net) in self.nets.iter_mut().enumerate() {
                    let next_net = self.targets.as_ref().map_or(&*net, |t| &t[k]);
                    q_next.push(column(&next_net.forward_eval(sa_next), 0, n));
                    q.push(column(&net.forward_train(sa), 0, n));
                }
            }
            PassKind::Separate => {
                for (k, net) in self.nets.iter_mut().enumerate() {
                    // First, so that the (s, a) pass below is the one cached for backward.
                    let out = match &mut self.targets {
                        Some(t) => t[k].forward(sa_next, Mode::Train),
                        None => net.forward(sa_next, Mode::Train),
                    };
                    q_next.push(column(&out, 0, n));
                    q.push(column(&net.forward_train(sa), 0, n));
                }
            }
            PassKind::Concatenated => {
                let joint = vcat(sa, sa_next);
                let big = stats.map(|(s, s_next)| vcat(s, s_next));
                for (k, net) in self.nets.iter_mut().enumerate() {
                    if let Some(big) = &big {
                        net.forward_stats(big.as_ref());
                    }
                    let out = net.forward_train(joint.as_ref());
                    q.push(column(&out, 0, n));
                    match &mut self.targets {
                        Some(t) => {
                            if let Some(big) = &big {
                                t[k].forward_stats(big.as_ref());
                            }
                            q_next.push(column(&t[k].forward_train(joint.as_ref()), n, n));
                        }
                        None => q_next.push(column(&out, n, n)),
                    }
                }
            }
        }
        (q, q_next)
    }

    /// Backward of the critic loss from dL/dQ(s, a) per critic (the target half, if
    /// any, gets zero gradient). Zeroes the gradients first.
    pub fn backward(&mut self, dq: &[Vec<f32>]) {
        let n = self.rows;
        for (net, dq) in self.nets.iter_mut().zip(dq) {
            net.zero_grad();
            let rows = if self.kind == PassKind::Concatenated {
                2 * n
            } else {
                n
            };
            let grad = Mat::from_fn(rows, 1, |i, _| if i < n { dq[i] } else { 0.0 });
            net.backward(grad.as_ref());
        }
    }

    /// Eval-mode pass of critic `k` on `sa` (running statistics as constants), cached for
    /// [`Critics::input_grad`]: the actor loss.
    pub fn q_eval_cached(&mut self, k: usize, sa: MatRef<'_, f32>) -> Vec<f32> {
        column(&self.nets[k].forward(sa, Mode::Eval), 0, sa.nrows())
    }

    /// dL/d(input) of critic `k` given dL/dQ after [`Critics::q_eval_cached`]. Also
    /// accumulates into the critic's parameter gradients, which [`Critics::backward`]
    /// clears before the next critic step.
    pub fn input_grad(&mut self, k: usize, dq: &[f32]) -> Mat<f32> {
        let grad = Mat::from_fn(dq.len(), 1, |i, _| dq[i]);
        self.nets[k].backward(grad.as_ref())
    }

    /// θ′ ← τ θ + (1 − τ) θ′ for every target network (no-op without targets).
    pub fn polyak(&mut self, tau: f32) {
        if let Some(targets) = &mut self.targets {
            for (t, n) in targets.iter_mut().zip(&self.nets) {
                t.polyak(n, tau);
            }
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

/// The agent of a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Agent {
    Ddpg(Ddpg),
    Td3(Td3),
    Sac(Sac),
}

impl Agent {
    /// A fresh agent for `config`; networks are initialized from `rng` (actor first).
    pub fn new(
        config: &Config,
        obs_dim: usize,
        action_dim: usize,
        rng: &mut impl rand::Rng,
    ) -> Self {
        match config.algo {
            Algo::Ddpg => Agent::Ddpg(Ddpg::new(config, obs_dim, action_dim, rng)),
            Algo::Td3 => Agent::Td3(Td3::new(config, obs_dim, action_dim, rng)),
            Algo::Sac => Agent::Sac(Sac::new(config, obs_dim, action_dim, rng)),
        }
    }

    /// The noise-free action in [−1, 1] (evaluation).
    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        match self {
            Agent::Ddpg(a) => a.act(obs),
            Agent::Td3(a) => a.act(obs),
            Agent::Sac(a) => a.act(obs),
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
        match self {
            Agent::Ddpg(a) => a.update(batch, stats, rng),
            Agent::Td3(a) => a.update(batch, stats, rng),
            Agent::Sac(a) => a.update(batch, stats, rng),
        }
    }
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
            obs: rows_to_mat(&b.obs, b.size, o),
            action: rows_to_mat(&b.action, b.size, a),
            next_obs: rows_to_mat(&b.next_obs, b.size, o),
        }
    }
}

/// TD target y = r + γ · not_done · q_next.
pub fn td_target(batch: &Batch, gamma: f64, q_next: impl Fn(usize) -> f32) -> Vec<f32> {
    (0..batch.size)
        .map(|i| batch.reward[i] + gamma as f32 * batch.not_done[i] * q_next(i))
        .collect()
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

/// The deterministic-actor step shared by DDPG and TD3: L = −mean Q₁(s, π(s)) with the
/// critic in eval mode; returns L.
pub fn deterministic_actor_step(
    actor: &mut Mlp<f32>,
    opt: &mut Optim,
    critics: &mut Critics,
    obs: &Mat<f32>,
) -> f64 {
    let n = obs.nrows();
    let pi = actor.forward_train(obs.as_ref());
    let q = critics.q_eval_cached(0, hcat(obs.as_ref(), pi.as_ref()).as_ref());
    let dx = critics.input_grad(0, &vec![-1.0 / n as f32; n]);
    let dpi = dx.as_ref().subcols(obs.ncols(), pi.ncols());
    let mut grad = Mat::zeros(n, pi.ncols());
    grad.copy_from(dpi);
    actor.zero_grad();
    actor.backward(grad.as_ref());
    opt.step(std::slice::from_mut(actor));
    -mean(&q)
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

/// Deterministic-actor action for one observation.
pub fn act_one(actor: &Mlp<f32>, obs: &[f32]) -> Vec<f32> {
    let x = rows_to_mat(obs, 1, obs.len());
    let y = actor.forward_eval(x.as_ref());
    (0..y.ncols()).map(|j| y[(0, j)]).collect()
}
