//! A trained critic's last-layer features over a replay buffer, reduced to a linear
//! policy-evaluation [`Problem`] (paper Fig. 6(b)).
//!
//! For every buffer transition i = (s, a, r, s′, not_done):
//!
//! ```text
//! φᵢ  = [f(s, a), 1]          f = the critic up to (and including) its last hidden
//! φ′ᵢ = [f(s′, π(s′)), 1]         activation / normalization, in eval mode; π = the actor
//! ```
//!
//! so k = last hidden width + 1: the constant 1 is the bias feature, and with
//! θ₀ = [w; b] (the critic's output layer) θ₀ᵀφ is the critic's own Q(s, a). Rows are
//! weighted uniformly (dᵢ = 1/n, the replay distribution).
//!
//! Rewards: by default rᵢ = 0 and φ′ᵢ is not masked, as in the paper (the question is
//! whether expected TD on these features diverges, for which the reward does not
//! matter). [`RewardMode::Real`] keeps the buffer's rewards and uses
//! not_done · φ′ᵢ, the TD target of the actual task.
//!
//! The buffer is streamed in chunks (features in f32 through the networks, converted
//! to f64) straight into a [`MomentsAccumulator`]: at most one chunk of φ and φ′ is in
//! memory, never n × k. A fixed sample of evaluation rows (indices drawn with a
//! ChaCha8 RNG of `seed`) gives V̄.

use std::path::Path;

use anyhow::{bail, Result};
use faer::{Mat, MatRef, Par};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::buffer::ReplayBuffer;
use crate::linear::{problem::MomentsAccumulator, Problem};
use crate::nn::{Layer, Mlp};

/// Which reward and next features the problem uses.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum RewardMode {
    /// r = 0, φ′ unmasked (the paper's Fig. 6(b)).
    Zero,
    /// The buffer's rewards, φ′ masked by not_done.
    Real,
}

/// Settings of [`critic_problem`].
#[derive(Clone, Debug)]
pub struct FeatureOptions {
    /// Rows per chunk through the networks.
    pub chunk: usize,
    /// Size of the evaluation sample (all rows if the buffer is smaller).
    pub eval_rows: usize,
    /// Seed of the evaluation sample.
    pub seed: u64,
    pub rewards: RewardMode,
    pub gamma: f64,
    /// Also keep this many sampled rows (φ, φ′, r) of the buffer's transitions
    /// (`features --samples N`; 0: none; all rows when N ≥ n), drawn without
    /// replacement by a ChaCha8 RNG of `seed` on its own stream.
    pub samples: usize,
}

impl Default for FeatureOptions {
    fn default() -> Self {
        Self {
            chunk: 8192,
            eval_rows: 1024,
            seed: 0,
            rewards: RewardMode::Zero,
            gamma: 0.99,
            samples: 0,
        }
    }
}

/// The rows `features --samples N` keeps: `count` distinct indices of `n` (all, in
/// order, when `count ≥ n`), sorted, from a ChaCha8 RNG of `seed` on stream 1 (the
/// evaluation sample is stream 0).
pub fn sample_indices(n: usize, count: usize, seed: u64) -> Vec<usize> {
    if count >= n {
        return (0..n).collect();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    let mut idx = rand::seq::index::sample(&mut rng, n, count).into_vec();
    idx.sort_unstable();
    idx
}

/// Bytes the sampled rows of `features --samples N` take: φ and φ′, N × k × 2 × 8
/// (weights and rewards add N × 16).
pub fn samples_bytes(rows: usize, k: usize) -> u128 {
    rows as u128 * k as u128 * 2 * 8 + rows as u128 * 16
}

/// The feature map of a critic: the layers before its final Linear, and that layer's
/// weights as θ₀ = [w; b].
pub struct CriticFeatures<'a> {
    pub critic: &'a Mlp<f32>,
    pub actor: &'a Mlp<f32>,
    /// Layers of the critic that produce f (all but the final Linear).
    pub prefix: usize,
    /// Hidden width (k − 1).
    pub hidden: usize,
    /// Input width of the critic (obs + action).
    pub input: usize,
    /// `features --feature-norm layernorm`: f is layer-normalized (mean 0, variance 1
    /// across its `hidden` components, this eps, no affine) before the bias feature 1
    /// is appended, which stays out of the statistics.
    pub layer_norm_eps: Option<f64>,
}

impl<'a> CriticFeatures<'a> {
    /// Errors (a plain message) unless `critic` ends in a Linear with one output.
    pub fn new(critic: &'a Mlp<f32>, actor: &'a Mlp<f32>) -> Result<Self> {
        let layers = critic.layers();
        let Some(Layer::Linear(last)) = layers.last() else {
            bail!("the critic does not end in a Linear layer")
        };
        if last.out_features() != 1 {
            bail!(
                "the critic's last layer has {} outputs, expected 1",
                last.out_features()
            );
        }
        let Some(Layer::Linear(first)) = layers.iter().find(|l| matches!(l, Layer::Linear(_)))
        else {
            unreachable!()
        };
        Ok(Self {
            critic,
            actor,
            prefix: layers.len() - 1,
            hidden: last.in_features(),
            input: first.in_features(),
            layer_norm_eps: None,
        })
    }

    /// The same features, layer-normalized with `eps` (see `layer_norm_eps`).
    pub fn with_layer_norm(self, eps: f64) -> Self {
        Self {
            layer_norm_eps: Some(eps),
            ..self
        }
    }

    /// k = hidden + 1 (the bias feature).
    pub fn k(&self) -> usize {
        self.hidden + 1
    }

    /// θ₀ = [w; b] of the output layer, so θ₀ᵀφ = Q(s, a).
    pub fn theta0(&self) -> Vec<f64> {
        let Some(Layer::Linear(last)) = self.critic.layers().last() else {
            unreachable!("checked in new")
        };
        let w = last.weight();
        (0..self.hidden)
            .map(|i| w[(i, 0)] as f64)
            .chain(std::iter::once(last.bias()[0] as f64))
            .collect()
    }

    /// [f(x), 1] in f64 for the rows of `x` (= cat(s, a)).
    pub fn phi(&self, x: MatRef<'_, f32>) -> Mat<f64> {
        let h = self.critic.forward_eval_prefix(x, self.prefix);
        let mut phi = Mat::from_fn(h.nrows(), self.k(), |i, j| {
            if j < self.hidden {
                h[(i, j)] as f64
            } else {
                1.0
            }
        });
        if let Some(eps) = self.layer_norm_eps {
            let bias: Vec<bool> = (0..self.k()).map(|j| j == self.hidden).collect();
            let mut row = vec![0.0; self.k()];
            for i in 0..phi.nrows() {
                (0..self.k()).for_each(|j| row[j] = phi[(i, j)]);
                crate::linear::transform::layer_norm_in_place(&mut row, &bias, eps);
                (0..self.k()).for_each(|j| phi[(i, j)] = row[j]);
            }
        }
        phi
    }

    /// φ and φ′ of buffer rows `rows` (row-major slices of the buffer's arrays).
    pub fn phi_pair(&self, buffer: &ReplayBuffer, rows: &[usize]) -> (Mat<f64>, Mat<f64>) {
        let (o, a) = (buffer.obs_dim(), buffer.action_dim());
        let (obs, act, next) = (buffer.obs(), buffer.actions(), buffer.next_obs());
        let n = rows.len();
        let next_obs = Mat::from_fn(n, o, |i, j| next[rows[i] * o + j]);
        let pi = self.actor.forward_eval(next_obs.as_ref());
        let sa = Mat::from_fn(n, o + a, |i, j| {
            if j < o {
                obs[rows[i] * o + j]
            } else {
                act[rows[i] * a + j - o]
            }
        });
        let sa_next = Mat::from_fn(n, o + a, |i, j| {
            if j < o {
                next_obs[(i, j)]
            } else {
                pi[(i, j - o)]
            }
        });
        (self.phi(sa.as_ref()), self.phi(sa_next.as_ref()))
    }
}

/// Rows `idx` of the buffer as the problem sees them (φ, φ′, r; with
/// [`RewardMode::Real`] the rewards and not_done-masked φ′), weighted 1/|idx|, in
/// chunks of `options.chunk` through the networks (rows in parallel pieces).
pub fn sampled_rows(
    buffer: &ReplayBuffer,
    features: &CriticFeatures<'_>,
    options: &FeatureOptions,
    idx: &[usize],
) -> crate::linear::Rows {
    let (n, k) = (idx.len(), features.k());
    let mut phi = Mat::zeros(n, k);
    let mut next = Mat::zeros(n, k);
    let chunk = options.chunk.max(1);
    let threads = rayon::current_num_threads().max(1);
    let mut lo = 0;
    while lo < n {
        let hi = (lo + chunk).min(n);
        let piece = (hi - lo).div_ceil(threads);
        let pieces: Vec<(usize, Mat<f64>, Mat<f64>)> = (lo..hi)
            .step_by(piece)
            .collect::<Vec<_>>()
            .into_par_iter()
            .map(|p| {
                let (a, b) = features.phi_pair(buffer, &idx[p..(p + piece).min(hi)]);
                (p, a, b)
            })
            .collect();
        for (p, a, b) in &pieces {
            phi.as_mut().subrows_mut(*p, a.nrows()).copy_from(a);
            next.as_mut().subrows_mut(*p, b.nrows()).copy_from(b);
        }
        lo = hi;
    }
    let (rewards, not_done) = (buffer.rewards(), buffer.not_done());
    let reward = match options.rewards {
        RewardMode::Zero => vec![0.0; n],
        RewardMode::Real => {
            for (i, &row) in idx.iter().enumerate() {
                if not_done[row] == 0.0 {
                    for j in 0..k {
                        next[(i, j)] = 0.0;
                    }
                }
            }
            idx.iter().map(|&row| rewards[row] as f64).collect()
        }
    };
    crate::linear::Rows {
        weights: vec![1.0 / n as f64; n],
        phi,
        next_phi: next,
        reward,
    }
}

/// The fixed evaluation sample: `count` distinct row indices of `n` (all of them, in
/// order, when `count ≥ n`), from a ChaCha8 RNG of `seed`, sorted.
pub fn eval_indices(n: usize, count: usize, seed: u64) -> Vec<usize> {
    if count >= n {
        return (0..n).collect();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut idx = rand::seq::index::sample(&mut rng, n, count).into_vec();
    idx.sort_unstable();
    idx
}

/// What [`critic_problem`] measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FeatureStats {
    pub rows: usize,
    pub k: usize,
    pub eval_rows: usize,
    pub seconds: f64,
    /// Mean |θ₀ᵀφ| over the evaluation rows: the critic's mean |Q| there.
    pub mean_abs_q: f64,
}

/// Streams `buffer` through `features` into moments and builds the [`Problem`].
/// Errors name `source` (the file the features came from) on non-finite features.
pub fn critic_problem(
    name: &str,
    buffer: &ReplayBuffer,
    features: &CriticFeatures<'_>,
    options: &FeatureOptions,
    source: &Path,
) -> Result<(Problem, FeatureStats)> {
    let start = std::time::Instant::now();
    let n = buffer.len();
    if n == 0 {
        bail!("{}: the buffer is empty", source.display());
    }
    if buffer.obs_dim() + buffer.action_dim() != features.input {
        bail!(
            "{}: the critic takes {} inputs, but the buffer has obs {} + action {} = {}",
            source.display(),
            features.input,
            buffer.obs_dim(),
            buffer.action_dim(),
            buffer.obs_dim() + buffer.action_dim()
        );
    }
    let k = features.k();
    let chunk = options.chunk.max(1);
    let threads = rayon::current_num_threads().max(1);
    let check = |m: &Mat<f64>, what: &str, first_row: usize| -> Result<()> {
        for j in 0..m.ncols() {
            if let Some(i) = m.col_as_slice(j).iter().position(|v| !v.is_finite()) {
                bail!(
                    "{}: {what} of buffer row {} feature {j} is {}, expected finite features (the critic diverged?)",
                    source.display(),
                    first_row + i,
                    m[(i, j)]
                );
            }
        }
        Ok(())
    };
    let mut acc = MomentsAccumulator::new(k);
    let (rewards, not_done) = (buffer.rewards(), buffer.not_done());
    let mut lo = 0;
    while lo < n {
        let hi = (lo + chunk).min(n);
        // Features of the chunk in parallel pieces (faer sequential inside), then one
        // parallel GEMM per moment.
        let piece = (hi - lo).div_ceil(threads);
        let pieces: Vec<(Mat<f64>, Mat<f64>)> = (lo..hi)
            .step_by(piece)
            .collect::<Vec<_>>()
            .into_par_iter()
            .map(|p| features.phi_pair(buffer, &(p..(p + piece).min(hi)).collect::<Vec<_>>()))
            .collect();
        let rows = hi - lo;
        let mut phi = Mat::zeros(rows, k);
        let mut next = Mat::zeros(rows, k);
        let mut at = 0;
        for (p, q) in &pieces {
            phi.as_mut().subrows_mut(at, p.nrows()).copy_from(p);
            next.as_mut().subrows_mut(at, q.nrows()).copy_from(q);
            at += p.nrows();
        }
        drop(pieces);
        check(&phi, "φ", lo)?;
        check(&next, "φ′", lo)?;
        let reward: Vec<f64> = match options.rewards {
            RewardMode::Zero => vec![0.0; rows],
            RewardMode::Real => {
                for i in 0..rows {
                    if not_done[lo + i] == 0.0 {
                        for j in 0..k {
                            next[(i, j)] = 0.0;
                        }
                    }
                }
                rewards[lo..hi].iter().map(|&r| r as f64).collect()
            }
        };
        acc.add(phi.as_ref(), next.as_ref(), &reward, Par::rayon(threads));
        lo = hi;
    }
    let moments = acc.finish();
    let idx = eval_indices(n, options.eval_rows, options.seed);
    let (eval_phi, _) = features.phi_pair(buffer, &idx);
    check(&eval_phi, "φ (evaluation sample)", 0)?;
    let theta0 = features.theta0();
    let mean_abs_q = (0..eval_phi.nrows())
        .map(|i| {
            (0..k)
                .map(|j| eval_phi[(i, j)] * theta0[j])
                .sum::<f64>()
                .abs()
        })
        .sum::<f64>()
        / eval_phi.nrows() as f64;
    let eval_rows = eval_phi.nrows();
    let mut problem = Problem::from_moments(name, options.gamma, moments, eval_phi, theta0)
        .map_err(|e| anyhow::anyhow!("{}: {e}", source.display()))?;
    if options.samples > 0 {
        let idx = sample_indices(n, options.samples, options.seed);
        let rows = sampled_rows(buffer, features, options, &idx);
        check(&rows.phi, "φ (sampled rows)", 0)?;
        check(&rows.next_phi, "φ′ (sampled rows)", 0)?;
        problem.samples = Some(std::sync::Arc::new(rows));
    }
    Ok((
        problem,
        FeatureStats {
            rows: n,
            k,
            eval_rows,
            seconds: start.elapsed().as_secs_f64(),
            mean_abs_q,
        },
    ))
}
