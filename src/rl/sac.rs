//! Soft actor-critic (Haarnoja et al. 2018) with automatic entropy tuning, as in
//! CleanRL's `sac_continuous_action.py`: tanh-squashed Gaussian policy, twin critics
//! with (optional) Polyak targets, target entropy −|A|, actor and temperature updated
//! every `policy_delay`-th update (1: every update, CleanRL's; CrossQ: 3).
//!
//! The policy net outputs (μ, r) per action dimension; log σ = −5 + 3.5 (tanh r + 1)
//! (CleanRL's bounds −5, 2; [`LogStd::Tanh`]) or log σ = clamp(r, −20, 2)
//! (Stable-Baselines3's and CrossQ's; [`LogStd::Clip`]). With ε ~ N(0, I):
//! u = μ + σ ε, a = tanh u and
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
//!
//! CrossQ (the `crossq*` presets) runs this update with its critic's concatenated
//! train-mode pass (no target networks), an actor with batch renormalization
//! ([`ActorNorm`](super::presets::ActorNorm)): the next action a′ ~ π(·|s′) comes from
//! the actor in eval mode (running statistics), the actor's own update runs it in train
//! mode (its batch statistics, with their gradient), and the critics are in eval mode
//! in the actor loss.

use faer::Mat;
use serde::{Deserialize, Serialize};

use super::presets::{Config, LogStd};
use super::update::{mean, stats_inputs, Core, UpdateBatch, UpdateStats};
use crate::nn::{hcat, rows_to_mat};
use crate::nn::{Adam, AdamConfig, Optimizer};

/// CleanRL's bounds of log σ ([`LogStd::Tanh`]).
const LOG_STD_MIN: f32 = -5.0;
const LOG_STD_MAX: f32 = 2.0;
/// Stable-Baselines3's and CrossQ's clip of log σ ([`LogStd::Clip`]).
const CLIP_LOG_STD_MIN: f32 = -20.0;
const CLIP_LOG_STD_MAX: f32 = 2.0;
const HALF_LN_2PI: f32 = 0.918_938_5;

/// log σ from the raw output r.
fn log_std(kind: LogStd, r: f32) -> f32 {
    match kind {
        LogStd::Tanh => LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (r.tanh() + 1.0),
        LogStd::Clip => r.clamp(CLIP_LOG_STD_MIN, CLIP_LOG_STD_MAX),
    }
}

/// dL/dr from dL/dlog σ = `d` at the raw output r.
fn log_std_backward(kind: LogStd, r: f32, d: f32) -> f32 {
    match kind {
        LogStd::Tanh => {
            let t = r.tanh();
            d * 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (1.0 - t * t)
        }
        // torch.clamp's gradient: 1 on the closed interval, 0 outside.
        LogStd::Clip => {
            if (CLIP_LOG_STD_MIN..=CLIP_LOG_STD_MAX).contains(&r) {
                d
            } else {
                0.0
            }
        }
    }
}

fn one() -> usize {
    1
}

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
    /// The actor and the temperature step at updates d, 2d, … Absent from older
    /// checkpoints, which mean 1.
    #[serde(default = "one")]
    policy_delay: usize,
    /// Absent from older checkpoints, which mean CleanRL's tanh bounds.
    #[serde(default)]
    log_std: LogStd,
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
            policy_delay: config.policy_delay,
            log_std: config.sac_log_std,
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
        let log_std = Mat::from_fn(n, a, |i, j| log_std(self.log_std, raw_log_std[(i, j)]));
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

    /// The actor step (L = mean(α log π(a|s) − min Q(s, a)), a = tanh(μ + σε), the
    /// actor in train mode, the critics in eval mode) and the temperature step, at the
    /// temperature `alpha` of this update's start; returns the actor loss.
    fn actor_and_temperature_step(
        &mut self,
        m: &super::update::BatchMats,
        alpha: f32,
        rng: &mut impl rand::Rng,
    ) -> f64 {
        let n = m.obs.nrows();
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
                grad[(i, a + j)] = log_std_backward(self.log_std, s.raw_log_std[(i, j)], d_log_std);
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
        actor_loss
    }

    /// One SAC update.
    pub fn update(&mut self, input: &UpdateBatch, rng: &mut impl rand::Rng) -> UpdateStats {
        self.core.updates += 1;
        let (batch, m) = (input.batch, &input.mats);
        let n = batch.size;
        let alpha = self.alpha();

        // Critic. a′ ~ π(·|s′) from the current policy in eval mode (SAC keeps no target
        // actor), the soft clipped double-Q target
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

        // Delayed actor and temperature (every update with d = 1).
        let actor_loss = self
            .core
            .updates
            .is_multiple_of(self.policy_delay as u64)
            .then(|| self.actor_and_temperature_step(m, alpha, rng));
        self.core.polyak();
        UpdateStats {
            actor_loss,
            alpha: Some(alpha as f64),
            ..critic
        }
    }
}

/// The hand-derived gradients of [`Sac::update`] against central differences in f64.
///
/// One real update on a tiny agent and batch; the ε of the actor's sample are replayed
/// from a clone of the update's rng (the update draws the ε of a′ ~ π(·|s′), then those
/// of the actor's sample, through [`Sac::squash`]). The losses are then written out
/// again here from their definitions, in f64, on f64 copies of the networks (the same
/// parameters, exactly):
///
/// ```text
/// log σⱼ = −5 + 3.5 (tanh rⱼ + 1),  uⱼ = μⱼ + σⱼ εⱼ,  aⱼ = tanh uⱼ,
/// log π(a|s) = Σⱼ [ log N(εⱼ; 0, 1) − log σⱼ − log(1 − aⱼ² + 10⁻⁶) ]
/// ```
///
/// (u has density N(ε; 0, 1)/σ, and da/du = 1 − a², so the density of a divides by
/// 1 − a²; CleanRL adds 10⁻⁶ inside the log.) Actor: L(θ) = mean_i [α log π(aᵢ|sᵢ) −
/// minₖ Qₖ(sᵢ, aᵢ)], the critics after this update's critic step, in eval mode.
/// Temperature: L(λ) = −e^λ · mean_i (log π(aᵢ|sᵢ) + H̄), λ = log α, log π held fixed.
///
/// Step and tolerance: central differences in f64 with h = 1e-5 err by
/// O(h² L''') + O(ε₆₄ |L| / h) ≈ 1e-10, so what is left is the f32 rounding of the
/// analytic gradient the update computes (unit roundoff 6e-8, a few dozen roundings per
/// entry through the actor, the critic's input gradient and the sum over the batch:
/// ≲ 1e-6 of the largest entry; 2e-7 at most in these cases). The tolerance is 1e-5 of
/// the largest analytic entry. A dropped or wrong term of the hand derivation moves
/// some entry by far more: the tanh correction 2a(1 − a²)/(1 − a² + 10⁻⁶) by 2e-4 of
/// the largest (it is small while |a| is far from 1), −α/N of d/dlog σ, the
/// (1 − tanh² r) of the log-std squashing or α in the temperature's gradient by 1e-2
/// and more.
#[cfg(test)]
mod gradient_tests {
    use super::*;
    use crate::nn::{Mlp, Module};
    use crate::rl::agent::Agent;
    use crate::rl::buffer::Batch;
    use crate::rl::presets::{self, ActorNorm, CriticNorm};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const H: f64 = 1e-5;
    const REL_TOL: f64 = 1e-5;

    /// One setting: rng seed, |S|, |A|, batch size, actor hidden widths, critic norm,
    /// actor norm, log-std bounds, and a bias added to the raw log-std output of action
    /// dimension 0 (to put it beyond a clip: its gradient is then zero).
    struct Case {
        seed: u64,
        obs: usize,
        act: usize,
        n: usize,
        hidden: &'static [usize],
        norm: CriticNorm,
        actor_norm: ActorNorm,
        log_std: LogStd,
        log_std_bias: f32,
    }

    /// The settings of the CleanRL-style `sac` preset in the first four cases.
    const SAC: (ActorNorm, LogStd, f32) = (ActorNorm::None, LogStd::Tanh, 0.0);

    const CASES: [Case; 6] = [
        Case {
            seed: 1,
            obs: 3,
            act: 1,
            n: 4,
            hidden: &[5],
            norm: CriticNorm::None,
            actor_norm: SAC.0,
            log_std: SAC.1,
            log_std_bias: SAC.2,
        },
        Case {
            seed: 2,
            obs: 4,
            act: 2,
            n: 6,
            hidden: &[6],
            norm: CriticNorm::LayerNorm,
            actor_norm: SAC.0,
            log_std: SAC.1,
            log_std_bias: SAC.2,
        },
        Case {
            seed: 3,
            obs: 2,
            act: 3,
            n: 5,
            hidden: &[4, 4],
            norm: CriticNorm::CrossNorm,
            actor_norm: SAC.0,
            log_std: SAC.1,
            log_std_bias: SAC.2,
        },
        Case {
            seed: 4,
            obs: 5,
            act: 2,
            n: 8,
            hidden: &[7],
            norm: CriticNorm::BatchNorm,
            actor_norm: SAC.0,
            log_std: SAC.1,
            log_std_bias: SAC.2,
        },
        // CrossQ: batch renormalization in the actor (its batch statistics, in the
        // warm-up before renormalization, with their gradient), the critic's joint
        // pass at α = ½, log σ clipped to [−20, 2].
        Case {
            seed: 5,
            obs: 3,
            act: 2,
            n: 6,
            hidden: &[5, 4],
            norm: CriticNorm::CrossRenorm,
            actor_norm: ActorNorm::BatchRenorm,
            log_std: LogStd::Clip,
            log_std_bias: 0.0,
        },
        // The clip's flat side: dimension 0's raw log σ ≈ −30 < −20 (zero gradient),
        // dimension 1's inside.
        Case {
            seed: 6,
            obs: 4,
            act: 2,
            n: 8,
            hidden: &[6],
            norm: CriticNorm::None,
            actor_norm: ActorNorm::BatchRenorm,
            log_std: LogStd::Clip,
            log_std_bias: -30.0,
        },
    ];

    /// An f64 copy of `net`: the same layers, parameters and running statistics, exactly
    /// (every f32 is an f64).
    fn to_f64(net: &Mlp<f32>) -> Mlp<f64> {
        let mut out: Mlp<f64> = serde_json::from_value(serde_json::to_value(net).unwrap()).unwrap();
        for (d, s) in out.layers_mut().iter_mut().zip(net.layers()) {
            for (d, s) in d.params_mut().iter_mut().zip(s.params()) {
                *d = *s as f64;
            }
            for (d, s) in d.buffers_mut().iter_mut().zip(s.buffers()) {
                *d = *s as f64;
            }
        }
        out
    }

    /// The update of one case: the agent before and after it, its stats, and what the
    /// f64 losses need.
    struct Run {
        before: Sac,
        after: Sac,
        stats: UpdateStats,
        /// s, ε of the actor's sample, α, and the critics after the critic step (f64).
        obs: Mat<f64>,
        eps: Mat<f64>,
        alpha: f64,
        critics: Vec<Mlp<f64>>,
        log_std: LogStd,
    }

    fn run(case: &Case) -> Run {
        let mut config = presets::preset("sac").unwrap();
        config.actor_hidden = case.hidden.to_vec();
        config.critic_hidden = vec![6, 5];
        config.critic_norm = case.norm;
        config.batch_size = case.n;
        config.actor_norm = case.actor_norm;
        config.sac_log_std = case.log_std;
        if case.norm == CriticNorm::CrossRenorm {
            // CrossQ's joint BatchRenorm (the warm-up: plain batch statistics).
            config.cross_alpha = 0.5;
            config.norm_eps = 1e-3;
            config.norm_momentum = 0.01;
            config.renorm_start = 100_000;
        }
        // α large enough that the entropy terms weigh as much as Q's gradient.
        config.sac_init_alpha = 0.7;
        config.validate().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(case.seed);
        let mut agent = Agent::new(&config, case.obs, case.act, &mut rng);
        if case.log_std_bias != 0.0 {
            let Agent::Sac(sac) = &mut agent else {
                unreachable!()
            };
            let last = sac.core.actor.layers_mut().last_mut().unwrap();
            let p = last.params_mut();
            // The last Linear's biases are its last 2|A| parameters: (μ, r) per dimension.
            let r0 = p.len() - case.act;
            p[r0] += case.log_std_bias;
        }
        let (o, a, n) = (case.obs, case.act, case.n);
        let mut batch = Batch::new(n, o, a);
        let mut uniform = |v: &mut Vec<f32>, lo: f32, hi: f32| {
            v.iter_mut()
                .for_each(|x| *x = rand::Rng::random_range(&mut rng, lo..hi));
        };
        uniform(&mut batch.obs, -1.5, 1.5);
        uniform(&mut batch.action, -1.0, 1.0);
        uniform(&mut batch.reward, -1.0, 1.0);
        uniform(&mut batch.next_obs, -1.5, 1.5);
        batch.not_done = (0..n).map(|i| (i % 3 != 0) as u8 as f32).collect();
        let Agent::Sac(before) = agent.clone() else {
            unreachable!()
        };
        let mut replay = rng.clone();
        let stats = agent.update(&batch, None, &mut rng);
        let Agent::Sac(after) = agent else {
            unreachable!()
        };

        // The ε depend on the shapes only.
        let obs32 = rows_to_mat(&batch.obs, n, o);
        let out = before.core.actor.forward_eval(obs32.as_ref());
        let _next = before.squash(&out, &mut replay);
        let sample = before.squash(&out, &mut replay);
        Run {
            log_std: case.log_std,
            stats,
            obs: Mat::from_fn(n, o, |i, j| obs32[(i, j)] as f64),
            eps: Mat::from_fn(n, a, |i, j| sample.eps[(i, j)] as f64),
            alpha: before.alpha() as f64,
            critics: after.core.critics.nets.iter().map(to_f64).collect(),
            before,
            after,
        }
    }

    impl Run {
        /// log π(aᵢ|sᵢ) of every row and minₖ Qₖ(sᵢ, aᵢ), in f64 from the definitions.
        fn log_pi_and_min_q(&self, actor: &Mlp<f64>) -> (Vec<f64>, Vec<f64>) {
            let (lo, hi) = (LOG_STD_MIN as f64, LOG_STD_MAX as f64);
            let (n, a) = self.eps.shape();
            // The actor in train mode, as in its update: a normalized actor's batch
            // statistics are functions of θ (a clone: its running averages move).
            let out = actor.clone().forward_train(self.obs.as_ref());
            let mut action = Mat::<f64>::zeros(n, a);
            let mut log_pi = vec![0.0; n];
            for i in 0..n {
                for j in 0..a {
                    let (mu, r, e) = (out[(i, j)], out[(i, a + j)], self.eps[(i, j)]);
                    let log_std = match self.log_std {
                        LogStd::Tanh => lo + 0.5 * (hi - lo) * (r.tanh() + 1.0),
                        LogStd::Clip => r.clamp(CLIP_LOG_STD_MIN as f64, CLIP_LOG_STD_MAX as f64),
                    };
                    let act = (mu + log_std.exp() * e).tanh();
                    action[(i, j)] = act;
                    let log_normal = -0.5 * e * e - 0.5 * (2.0 * std::f64::consts::PI).ln();
                    log_pi[i] += log_normal - log_std - (1.0 - act * act + 1e-6).ln();
                }
            }
            let sa = hcat(self.obs.as_ref(), action.as_ref());
            let q: Vec<Mat<f64>> = self
                .critics
                .iter()
                .map(|c| c.forward_eval(sa.as_ref()))
                .collect();
            let min_q = (0..n)
                .map(|i| {
                    // min is not differentiable at a tie: keep ±h away from one.
                    assert!(
                        (q[0][(i, 0)] - q[1][(i, 0)]).abs() > 1e-3,
                        "row {i}: Q₁ ≈ Q₂, pick another seed"
                    );
                    q[0][(i, 0)].min(q[1][(i, 0)])
                })
                .collect();
            (log_pi, min_q)
        }

        fn actor_loss(&self, actor: &Mlp<f64>) -> f64 {
            let (log_pi, min_q) = self.log_pi_and_min_q(actor);
            let n = log_pi.len() as f64;
            log_pi
                .iter()
                .zip(&min_q)
                .map(|(lp, q)| self.alpha * lp - q)
                .sum::<f64>()
                / n
        }
    }

    fn assert_close(what: &str, analytic: &[f64], numeric: &[f64]) {
        assert_eq!(analytic.len(), numeric.len(), "{what}: lengths differ");
        let scale = analytic.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(scale > 1e-3, "{what}: a vanishing gradient checks nothing");
        for (k, (a, n)) in analytic.iter().zip(numeric).enumerate() {
            assert!(
                (a - n).abs() <= REL_TOL * scale,
                "{what}[{k}]: analytic {a:.9e} vs finite difference {n:.9e} (scale {scale:.3e})"
            );
        }
    }

    /// dL/dθ over every actor parameter, as the update left it in the actor's gradients
    /// (zeroed before its backward, untouched by the optimizer step), against
    /// (L(θ + h eₖ) − L(θ − h eₖ)) / 2h.
    #[test]
    fn actor_gradient_matches_central_differences() {
        for case in &CASES {
            let run = run(case);
            let actor = to_f64(&run.before.core.actor);
            // The replayed ε are the update's: its reported loss is L(θ₀).
            let loss = run.actor_loss(&actor);
            let reported = run.stats.actor_loss.unwrap();
            assert!(
                (loss - reported).abs() <= 1e-5 * (1.0 + loss.abs()),
                "seed {}: L(θ₀) = {loss} but the update reports {reported}",
                case.seed
            );
            let analytic: Vec<f64> = run
                .after
                .core
                .actor
                .layers()
                .iter()
                .flat_map(|l| l.grads().iter().map(|&g| g as f64))
                .collect();
            let mut numeric = Vec::new();
            for l in 0..actor.layers().len() {
                for k in 0..actor.layers()[l].params().len() {
                    let at = |delta: f64| {
                        let mut m = actor.clone();
                        m.layers_mut()[l].params_mut()[k] += delta;
                        run.actor_loss(&m)
                    };
                    numeric.push((at(H) - at(-H)) / (2.0 * H));
                }
            }
            assert_close(
                &format!("seed {} ({:?} critic): dL/dθ", case.seed, case.norm),
                &analytic,
                &numeric,
            );
        }
    }

    /// The gradient the update hands to log α's Adam — its first moment after one step
    /// from zero is m = (1 − β₁) g — against the central difference in λ = log α of
    /// L(λ) = −e^λ · mean(log π + H̄), log π of the actor's sample (before its step).
    #[test]
    fn temperature_gradient_matches_central_difference() {
        for case in &CASES {
            let run = run(case);
            let (log_pi, _) = run.log_pi_and_min_q(&to_f64(&run.before.core.actor));
            let target_entropy = -(case.act as f64);
            assert_eq!(run.before.target_entropy as f64, target_entropy);
            let mean_log_pi = log_pi.iter().sum::<f64>() / log_pi.len() as f64;
            let loss = |lambda: f64| -lambda.exp() * (mean_log_pi + target_entropy);
            let lambda = run.before.log_alpha[0] as f64;
            let numeric = (loss(lambda + H) - loss(lambda - H)) / (2.0 * H);

            let state = serde_json::to_value(&run.after.alpha_opt).unwrap();
            let slot = &state["slots"][0];
            assert_eq!(slot["step"], 1);
            let m = slot["exp_avg"][0].as_f64().unwrap();
            let analytic = m / (1.0 - AdamConfig::default().beta1) as f32 as f64;
            // The f32 terms it is made of: α, mean log π and H̄.
            let scale = run.alpha * (mean_log_pi.abs() + target_entropy.abs());
            assert!(
                (analytic - numeric).abs() <= REL_TOL * scale,
                "seed {}: dL/dlog α analytic {analytic:.9e} vs finite difference \
                 {numeric:.9e} (scale {scale:.3e})",
                case.seed
            );
            // And log α moved against it.
            let moved = run.after.log_alpha[0] - run.before.log_alpha[0];
            assert!(moved != 0.0 && (moved > 0.0) == (numeric < 0.0));
        }
    }
}

/// The policy delay and the normalization counters of CrossQ's update: with d = 1, 2, 3
/// the critics step at every update, the actor and the temperature only at updates
/// d, 2d, … (which alone report an actor loss); every CrossNorm layer of the critics
/// counts one train-mode pass per update (the joint pass), every one of the actor one
/// per actor update — the counters that start each layer's renormalization.
#[cfg(test)]
mod delay_tests {
    use super::*;
    use crate::nn::{Layer, Mlp};
    use crate::rl::agent::Agent;
    use crate::rl::buffer::Batch;
    use crate::rl::presets;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn flat(nets: &[&Mlp<f32>]) -> Vec<f32> {
        nets.iter()
            .flat_map(|n| n.params().flatten().copied().collect::<Vec<_>>())
            .collect()
    }

    /// The step counters of a network's CrossNorm layers, in order.
    fn counters(net: &Mlp<f32>) -> Vec<u64> {
        net.layers()
            .iter()
            .filter_map(|l| match l {
                Layer::CrossNorm(c) => Some(c.steps()),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn actor_and_temperature_step_every_d_updates_and_each_layer_counts_its_passes() {
        for d in [1usize, 2, 3] {
            let mut c = presets::preset("crossq-256").unwrap();
            c.actor_hidden = vec![8, 8];
            c.critic_hidden = vec![8, 8];
            c.batch_size = 16;
            c.policy_delay = d;
            let mut rng = ChaCha8Rng::seed_from_u64(20 + d as u64);
            let Agent::Sac(mut sac) = Agent::new(&c, 3, 2, &mut rng) else {
                unreachable!()
            };
            // Input and two hidden layers in the actor; the same in each critic.
            assert_eq!(counters(&sac.core.actor), [0, 0, 0]);
            assert!(
                sac.core.critics.targets.is_none(),
                "CrossQ has no target networks"
            );
            let mut batch = Batch::new(16, 3, 2);
            for v in [&mut batch.obs, &mut batch.action, &mut batch.next_obs] {
                v.iter_mut()
                    .for_each(|x| *x = rng.random_range(-1.0f32..1.0));
            }
            batch.reward.iter_mut().for_each(|x| *x = rng.random());
            batch.not_done.fill(1.0);
            let (mut actor_at, mut alpha_at, mut critic_at, mut loss_at) =
                (vec![], vec![], vec![], vec![]);
            for t in 1..=7u64 {
                let actor = flat(&[&sac.core.actor]);
                let critics = flat(&sac.core.critics.nets.iter().collect::<Vec<_>>());
                let log_alpha = sac.log_alpha[0];
                let input = UpdateBatch {
                    batch: &batch,
                    mats: super::super::update::BatchMats::new(&batch),
                    stats: None,
                };
                let stats = sac.update(&input, &mut rng);
                if actor != flat(&[&sac.core.actor]) {
                    actor_at.push(t);
                }
                if critics != flat(&sac.core.critics.nets.iter().collect::<Vec<_>>()) {
                    critic_at.push(t);
                }
                if log_alpha != sac.log_alpha[0] {
                    alpha_at.push(t);
                }
                if stats.actor_loss.is_some() {
                    loss_at.push(t);
                }
                let actor_updates = t / d as u64;
                assert_eq!(
                    counters(&sac.core.actor),
                    [actor_updates; 3],
                    "d = {d}, update {t}: actor counters"
                );
                for net in &sac.core.critics.nets {
                    assert_eq!(
                        counters(net),
                        [t; 3],
                        "d = {d}, update {t}: critic counters"
                    );
                }
            }
            let every_d: Vec<u64> = (1..=7).filter(|t| t % d as u64 == 0).collect();
            assert_eq!(actor_at, every_d, "d = {d}: actor steps");
            assert_eq!(alpha_at, every_d, "d = {d}: temperature steps");
            assert_eq!(loss_at, every_d, "d = {d}: actor losses");
            assert_eq!(
                critic_at,
                (1..=7).collect::<Vec<_>>(),
                "d = {d}: critic steps"
            );
        }
    }

    /// Renormalization starts per layer from its own counter: with the start at 2,
    /// after 4 updates at d = 3 the critics' layers renormalize (4 passes > 2) while
    /// the actor's (1 pass) do not yet.
    #[test]
    fn renormalization_starts_from_each_layers_own_counter() {
        let mut c = presets::preset("crossq-256").unwrap();
        c.actor_hidden = vec![8];
        c.critic_hidden = vec![8];
        c.batch_size = 8;
        c.renorm_start = 2;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let Agent::Sac(mut sac) = Agent::new(&c, 2, 1, &mut rng) else {
            unreachable!()
        };
        let mut batch = Batch::new(8, 2, 1);
        for v in [&mut batch.obs, &mut batch.action, &mut batch.next_obs] {
            v.iter_mut()
                .for_each(|x| *x = rng.random_range(-1.0f32..1.0));
        }
        for _ in 0..4 {
            let input = UpdateBatch {
                batch: &batch,
                mats: super::super::update::BatchMats::new(&batch),
                stats: None,
            };
            sac.update(&input, &mut rng);
        }
        let active = |net: &Mlp<f32>| -> Vec<bool> {
            net.layers()
                .iter()
                .filter_map(|l| match l {
                    Layer::CrossNorm(c) => Some(c.renorm_active()),
                    _ => None,
                })
                .collect()
        };
        assert_eq!(active(&sac.core.actor), [false, false]);
        assert_eq!(active(&sac.core.critics.nets[0]), [true, true]);
    }
}
