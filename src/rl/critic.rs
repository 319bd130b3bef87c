//! The critics and how each normalization runs them: the paper's central mechanism.
//!
//! # Critic passes, by normalization
//!
//! | critic norm            | Q(s, a) (gradient)            | Q(s′, a′) (stop-gradient)                         |
//! |------------------------|-------------------------------|---------------------------------------------------|
//! | none, LayerNorm        | train pass on (s, a)          | separate eval pass of the target (or current) critic on (s′, a′) |
//! | BatchNorm, BatchRenorm | train pass on (s, a)          | a second train pass, of the target (or current) critic on (s′, a′): two passes in train mode, each with its own batch statistics |
//! | CrossNorm, CrossRenorm, mean-only CrossNorm | rows 0..N of one train pass over the concatenated 2N rows [(s, a); (s′, a′)] | rows N..2N of that pass (current critic), or of the target critic's own concatenated pass |
//!
//! In the concatenated pass the target half gets zero output gradient, so gradients
//! reach it only through the shared statistics — `q_next.detach()` after a joint
//! forward in PyTorch. The actor loss always runs the critic in eval mode (running
//! statistics, treated as constants).
//!
//! Twin critics are independent until the TD target: with more than one rayon thread
//! each critic's passes run on its own thread. Every critic's arithmetic is the same
//! sequential code either way, so the results do not depend on the thread count.

use faer::{Mat, MatRef};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::presets::{Config, CriticNorm};
use crate::nn::{
    vcat_into, Activation, BatchNormConfig, CrossNormConfig, EvalScratch, LayerNormConfig, Mlp,
    MlpConfig, Mode, Norm, RenormConfig,
};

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
        CriticNorm::CrossNormMeanOnly => (
            Some(Norm::CrossNorm(CrossNormConfig {
                alpha: config.cross_alpha,
                eps: config.norm_eps,
                momentum: config.norm_momentum,
                mean_only: true,
                ..CrossNormConfig::default()
            })),
            true,
        ),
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
    /// With a statistics batch: the training rows' loss inside one train-mode pass over
    /// it, the gradient through its statistics ([`Config::stats_grad`]). Absent from
    /// older checkpoints, which mean `false`.
    #[serde(default)]
    stats_grad: bool,
    /// Rows N of the last [`Critics::q_train`] (the off-policy half).
    #[serde(skip)]
    rows: usize,
    /// Rows of the last train-mode pass whose backward [`Critics::backward`] runs: N
    /// (row-wise, separate), 2N (concatenated) or 2M (statistics batch with gradient).
    #[serde(skip)]
    pass_rows: usize,
    /// Reused inputs and per-critic eval buffers (no allocation per update).
    #[serde(skip)]
    work: Work,
}

#[derive(Clone, Debug)]
struct Work {
    joint: Mat<f32>,
    big: Mat<f32>,
    scratch: Vec<EvalScratch<f32>>,
}

impl Default for Work {
    fn default() -> Self {
        Self {
            joint: Mat::new(),
            big: Mat::new(),
            scratch: Vec::new(),
        }
    }
}

/// Column 0 of `m`, rows `start..start + len`, as a vector.
fn column(m: MatRef<'_, f32>, start: usize, len: usize) -> Vec<f32> {
    m.col(0)
        .try_as_col_major()
        .expect("a network output is a column-major matrix")
        .as_slice()[start..start + len]
        .to_vec()
}

/// Critic k with its target (if any) and its eval buffers.
type Job<'a> = (
    &'a mut Mlp<f32>,
    Option<&'a mut Mlp<f32>>,
    &'a mut EvalScratch<f32>,
);

impl Critics {
    /// `count` critics of `config`'s shape on inputs of width `input`, initialized from
    /// `rng` in order; targets start as copies.
    pub fn new(config: &Config, input: usize, count: usize, rng: &mut impl rand::Rng) -> Self {
        let mlp = critic_config(config, input);
        let nets: Vec<Mlp<f32>> = (0..count).map(|_| Mlp::new(&mlp, rng)).collect();
        let kind = match config.critic_norm {
            CriticNorm::None | CriticNorm::LayerNorm => PassKind::RowWise,
            CriticNorm::BatchNorm | CriticNorm::BatchRenorm => PassKind::Separate,
            CriticNorm::CrossNorm | CriticNorm::CrossRenorm | CriticNorm::CrossNormMeanOnly => {
                PassKind::Concatenated
            }
        };
        let targets = config.target_networks.then(|| nets.clone());
        Self {
            nets,
            targets,
            kind,
            stats_grad: config.stats_grad,
            rows: 0,
            pass_rows: 0,
            work: Work::default(),
        }
    }

    /// Runs `f` for every critic (with its target and eval buffers), in parallel when
    /// there are several critics and rayon threads; results in critic order.
    fn each<R: Send>(
        nets: &mut [Mlp<f32>],
        targets: &mut Option<Vec<Mlp<f32>>>,
        scratch: &mut Vec<EvalScratch<f32>>,
        f: impl Fn(Job<'_>) -> R + Sync + Send,
    ) -> Vec<R> {
        scratch.resize_with(nets.len(), EvalScratch::default);
        let targets: Vec<Option<&mut Mlp<f32>>> = match targets {
            Some(t) => t.iter_mut().map(Some).collect(),
            None => nets.iter().map(|_| None).collect(),
        };
        let jobs: Vec<Job<'_>> = nets
            .iter_mut()
            .zip(targets)
            .zip(scratch.iter_mut())
            .map(|((n, t), s)| (n, t, s))
            .collect();
        if jobs.len() > 1 && rayon::current_num_threads() > 1 {
            jobs.into_par_iter().map(f).collect()
        } else {
            jobs.into_iter().map(f).collect()
        }
    }

    /// Train-mode pass for the critic loss: returns, per critic, Q(s, a) (cached for
    /// [`Critics::backward`]) and the stop-gradient Q(s′, a′) of the target (or current)
    /// critic. `stats`, for CrossNorm critics only, is a larger `([s, a], [s′, a′])`
    /// pair of M rows each whose statistics normalize this batch. By default the layers
    /// compute them in a pass of their own and hold them as constants for this batch's
    /// pass. With [`Config::stats_grad`] this batch replaces rows `0..N` of each half of
    /// `stats`, and Q(s, a) and Q(s′, a′) are rows `0..N` and `M..M + N` of one
    /// train-mode pass over all 2M rows, so the gradient flows through the statistics.
    pub fn q_train(
        &mut self,
        sa: MatRef<'_, f32>,
        sa_next: MatRef<'_, f32>,
        stats: Option<(MatRef<'_, f32>, MatRef<'_, f32>)>,
    ) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
        let n = sa.nrows();
        self.rows = n;
        let Work {
            joint,
            big,
            scratch,
        } = &mut self.work;
        let kind = self.kind;
        let grad_through = self.stats_grad && kind == PassKind::Concatenated && stats.is_some();
        let m = stats.map_or(0, |(s, _)| s.nrows());
        self.pass_rows = match kind {
            _ if grad_through => 2 * m,
            PassKind::Concatenated => 2 * n,
            PassKind::RowWise | PassKind::Separate => n,
        };
        if kind == PassKind::Concatenated {
            if !grad_through {
                vcat_into(sa, sa_next, joint);
            }
            if let Some((s, s_next)) = stats {
                assert!(
                    m >= n,
                    "Critics::q_train: statistics batch of {m} rows < {n}"
                );
                vcat_into(s, s_next, big);
                if grad_through {
                    // This batch is rows 0..N of each half, with its own a′ (and so its
                    // own log π(a′|s′) in SAC's target).
                    big.as_mut().subrows_mut(0, n).copy_from(sa);
                    big.as_mut().subrows_mut(m, n).copy_from(sa_next);
                }
            }
        }
        let (joint, big) = (joint.as_ref(), stats.map(|_| big.as_ref()));
        let pairs = Self::each(
            &mut self.nets,
            &mut self.targets,
            scratch,
            |(net, target, scratch)| match kind {
                PassKind::RowWise => {
                    let q_next = match target {
                        Some(t) => column(t.forward_eval_with(sa_next, scratch), 0, n),
                        None => column(net.forward_eval_with(sa_next, scratch), 0, n),
                    };
                    (column(net.forward_ref(sa, Mode::Train), 0, n), q_next)
                }
                PassKind::Separate => {
                    // First, so that the (s, a) pass below is the one cached for backward.
                    let q_next = match target {
                        Some(t) => column(t.forward_ref(sa_next, Mode::Train), 0, n),
                        None => column(net.forward_ref(sa_next, Mode::Train), 0, n),
                    };
                    (column(net.forward_ref(sa, Mode::Train), 0, n), q_next)
                }
                PassKind::Concatenated if grad_through => {
                    let big = big.expect("grad_through implies a statistics batch");
                    let out = net.forward_ref(big, Mode::Train);
                    let q = column(out, 0, n);
                    let q_next = match target {
                        Some(t) => column(t.forward_ref(big, Mode::Train), m, n),
                        None => column(out, m, n),
                    };
                    (q, q_next)
                }
                PassKind::Concatenated => {
                    if let Some(big) = big {
                        net.forward_stats_with(big, scratch);
                    }
                    let out = net.forward_ref(joint, Mode::Train);
                    let q = column(out, 0, n);
                    let q_next = match target {
                        Some(t) => {
                            if let Some(big) = big {
                                t.forward_stats_with(big, scratch);
                            }
                            column(t.forward_ref(joint, Mode::Train), n, n)
                        }
                        None => column(out, n, n),
                    };
                    (q, q_next)
                }
            },
        );
        pairs.into_iter().unzip()
    }

    /// Backward of the critic loss from dL/dQ(s, a) per critic (the target half, if
    /// any, gets zero gradient). Zeroes the gradients first.
    pub fn backward(&mut self, dq: &[Vec<f32>]) {
        let (n, rows) = (self.rows, self.pass_rows);
        let mut nets: Vec<(&mut Mlp<f32>, &Vec<f32>)> = self.nets.iter_mut().zip(dq).collect();
        let run = |(net, dq): (&mut Mlp<f32>, &Vec<f32>)| {
            net.zero_grad();
            let grad = Mat::from_fn(rows, 1, |i, _| if i < n { dq[i] } else { 0.0 });
            net.backward_params(grad.as_ref());
        };
        if nets.len() > 1 && rayon::current_num_threads() > 1 {
            nets.par_drain(..).for_each(run);
        } else {
            nets.drain(..).for_each(run);
        }
    }

    /// Eval-mode pass of critic `k` on `sa` (running statistics as constants), cached for
    /// [`Critics::input_grad`]: the actor loss.
    pub fn q_eval_cached(&mut self, k: usize, sa: MatRef<'_, f32>) -> Vec<f32> {
        column(self.nets[k].forward_ref(sa, Mode::Eval), 0, sa.nrows())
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
