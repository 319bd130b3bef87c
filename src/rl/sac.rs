//! Soft actor-critic (Haarnoja et al. 2018) with automatic entropy tuning, as in
//! CleanRL's `sac_continuous_action.py`: tanh-squashed Gaussian policy, twin critics
//! with (optional) Polyak targets, target entropy −|A|, actor updated every step.
//!
//! The policy net outputs (μ, r) per action dimension; log σ = −5 + 3.5 (tanh r + 1)
//! (CleanRL's bounds −5, 2). With ε ~ N(0, I): u = μ + σ ε, a = tanh u and
//!
//! ```text
//! log π(a|s) = Σⱼ [ −½ εⱼ² − log σⱼ − ½ log 2π − log(1 − aⱼ² + 10⁻⁶) ]
//! ```
//!
//! Actor loss L = mean_i [α log π(aᵢ|sᵢ) − minₖ Qₖ(sᵢ, aᵢ)] (critics in eval mode),
//! differentiated by hand through the reparameterization:
//! dL/duⱼ = dL/daⱼ (1 − aⱼ²) + (α/N) · 2aⱼ(1 − aⱼ²)/(1 − aⱼ² + 10⁻⁶),
//! dL/dμⱼ = dL/duⱼ, dL/dlog σⱼ = −α/N + dL/duⱼ σⱼ εⱼ.
//! Temperature: L(log α) = −α · mean(log π + H̄) with log π detached, H̄ = −|A|.

use faer::Mat;
use serde::{Deserialize, Serialize};

use super::update::{mean, stats_inputs, Core, UpdateBatch, UpdateStats};
use super::presets::Config;
use crate::nn::{hcat, rows_to_mat};
use crate::nn::{Adam, AdamConfig, Optimizer};

const LOG_STD_MIN: f32 = -5.0;
const LOG_STD_MAX: f32 = 2.0;
const HALF_LN_2PI: f32 = 0.918_938_5;

/// A SAC agent: the shared [`Core`] (policy net, twin critics) and the temperature;
/// built by [`Agent::new`](super::agent::Agent::new).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Sac {
    /// Flattened: the checkpoint keeps the agent's fields at its top level.
    #[serde(flatten)]
    pub core: Core,
    /// `[log α]`, a one-parameter tensor for its Adam.
    log_alpha: Vec<f32>,
    alpha_opt: Adam<f32>,
    autotune: bool,
    target_entropy: f32,
    action_dim: usize,
}

/// A squashed-Gaussian sample of a batch: actions, log-probabilities and what the
/// actor's backward needs.
struct Sample {
    action: Mat<f32>,
    log_prob: Vec<f32>,
    eps: Mat<f32>,
    std: Mat<f32>,
    raw_log_std: Mat<f32>,
}

impl Sac {
    /// `core`, whose actor outputs (μ, r) per dimension of `action_dim`, with `config`'s
    /// temperature settings.
    pub fn new(config: &Config, action_dim: usize, core: Core) -> Self {
        Self {
            core,
            log_alpha: vec![config.sac_init_alpha.ln() as f32],
            alpha_opt: Adam::new(AdamConfig {
                lr: config.sac_alpha_lr,
                ..AdamConfig::default()
            }),
            autotune: config.sac_autotune,
            target_entropy: -(action_dim as f32),
            action_dim,
        }
    }

    pub fn alpha(&self) -> f32 {
        self.log_alpha[0].exp()
    }

    /// tanh(μ(s)): the deterministic action used for evaluation.
    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        let out = self
            .core
            .actor
            .forward_eval(rows_to_mat(obs, 1, obs.len()).as_ref());
        (0..self.action_dim).map(|j| out[(0, j)].tanh()).collect()
    }

    /// One policy sample for one observation (exploration).
    pub fn sample(&self, obs: &[f32], rng: &mut impl rand::Rng) -> Vec<f32> {
        let out = self
            .core
            .actor
            .forward_eval(rows_to_mat(obs, 1, obs.len()).as_ref());
        let s = self.squash(&out, rng);
        (0..self.action_dim).map(|j| s.action[(0, j)]).collect()
    }

    fn squash(&self, out: &Mat<f32>, rng: &mut impl rand::Rng) -> Sample {
        let (n, a) = (out.nrows(), self.action_dim);
        let eps = Mat::from_fn(n, a, |_, _| {
            rng.sample::<f32, _>(rand_distr::StandardNormal)
        });
        let raw_log_std = Mat::from_fn(n, a, |i, j| out[(i, a + j)]);
        let log_std = Mat::from_fn(n, a, |i, j| {
            LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (raw_log_std[(i, j)].tanh() + 1.0)
        });
        let std = Mat::from_fn(n, a, |i, j| log_std[(i, j)].exp());
        let action = Mat::from_fn(n, a, |i, j| {
            (out[(i, j)] + std[(i, j)] * eps[(i, j)]).tanh()
        });
        let log_prob = (0..n)
            .map(|i| {
                (0..a)
                    .map(|j| {
                        let (e, act) = (eps[(i, j)], action[(i, j)]);
                        -0.5 * e * e - log_std[(i, j)] - HALF_LN_2PI - (1.0 - act * act + 1e-6).ln()
                    })
                    .sum()
            })
            .collect();
        Sample {
            action,
            log_prob,
            eps,
            std,
            raw_log_std,
        }
    }

    /// One SAC update.
    pub fn update(&mut self, input: &UpdateBatch, rng: &mut impl rand::Rng) -> UpdateStats {
        self.core.updates += 1;
        let (batch, m) = (input.batch, &input.mats);
        let n = batch.size;
        let alpha = self.alpha();

        // Critic. a′ ~ π(·|s′) from the current policy (SAC keeps no target actor), the
        // soft clipped double-Q target
        //   y = r + γ · not_done · (min(Q₁′(s′, a′), Q₂′(s′, a′)) − α log π(a′|s′)),
        // and L = Σₖ mean (Qₖ(s, a) − y)².
        let out = self.core.target_action(&m.next_obs);
        let next = self.squash(&out, rng);
        let stats = stats_inputs(input.stats, |next_obs| {
            let out = self.core.target_action(next_obs);
            self.squash(&out, rng).action
        });
        let (q, q_next) = self.core.critic_values(m, &next.action, stats);
        let gamma = self.core.gamma();
        let y: Vec<f32> = (0..n)
            .map(|i| {
                let soft_q = q_next[0][i].min(q_next[1][i]) - alpha * next.log_prob[i];
                batch.reward[i] + gamma * batch.not_done[i] * soft_q
            })
            .collect();
        let critic = self.core.critic_regression(&q, &y);

        // Actor: L = mean(α log π(a|s) − min Q(s, a)), a = tanh(μ + σε).
        let out = self.core.actor.forward_train(m.obs.as_ref());
        let s = self.squash(&out, rng);
        let sa = hcat(m.obs.as_ref(), s.action.as_ref());
        let q1 = self.core.critics.q_eval_cached(0, sa.as_ref());
        let q2 = self.core.critics.q_eval_cached(1, sa.as_ref());
        let inv_n = 1.0 / n as f32;
        let dq1: Vec<f32> = (0..n)
            .map(|i| if q1[i] <= q2[i] { -inv_n } else { 0.0 })
            .collect();
        let dq2: Vec<f32> = (0..n)
            .map(|i| if q1[i] <= q2[i] { 0.0 } else { -inv_n })
            .collect();
        let dx1 = self.core.critics.input_grad(0, &dq1);
        let dx2 = self.core.critics.input_grad(1, &dq2);
        let (o, a) = (m.obs.ncols(), self.action_dim);
        let mut grad = Mat::zeros(n, 2 * a);
        for j in 0..a {
            for i in 0..n {
                let act = s.action[(i, j)];
                let one_minus = 1.0 - act * act;
                let d_action = dx1[(i, o + j)] + dx2[(i, o + j)];
                let du = d_action * one_minus
                    + alpha * inv_n * 2.0 * act * one_minus / (one_minus + 1e-6);
                grad[(i, j)] = du;
                let d_log_std = -alpha * inv_n + du * s.std[(i, j)] * s.eps[(i, j)];
                let t = s.raw_log_std[(i, j)].tanh();
                grad[(i, a + j)] = d_log_std * 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (1.0 - t * t);
            }
        }
        self.core.actor_step(grad.as_ref());
        let actor_loss = (0..n)
            .map(|i| (alpha * s.log_prob[i] - q1[i].min(q2[i])) as f64)
            .sum::<f64>()
            / n as f64;

        // Temperature: d/dlog α of −α·mean(log π + H̄).
        if self.autotune {
            let g = -alpha * (mean(&s.log_prob) as f32 + self.target_entropy);
            self.alpha_opt.update(0, &mut self.log_alpha, &[g]);
        }
        self.core.polyak();
        UpdateStats {
            actor_loss: Some(actor_loss),
            alpha: Some(alpha as f64),
            ..critic
        }
    }
}
