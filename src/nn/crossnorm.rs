//! Cross-normalization (Bhatt et al. 2019, Algorithm 1), with the optional batch
//! renormalization of Ioffe (2017) used by CrossQ.
//!
//! # How an agent drives it
//!
//! * **Concatenated pass.** The critic input in train mode is the concatenated batch
//!   `[off; on]` of 2N rows: rows `0..N` the off-policy pairs (s, a) from the replay
//!   buffer, rows `N..2N` the on-policy pairs (s′, π(s′)). Linear layers and activations
//!   act row-wise, so one [`crate::nn::Mlp::forward_train`] yields Q(s, a) (first N rows)
//!   and Q(s′, π(s′)) (last N rows). For the TD target's stop-gradient, pass a `grad_out`
//!   whose last N rows are zero to backward: gradients still reach every row through the
//!   shared statistics, exactly as `q_next.detach()` after a joint forward in PyTorch.
//! * **Eval mode** ([`Mode::Eval`], or `forward_eval`) normalizes with the running
//!   averages, e.g. for acting and for the actor loss through the critic.
//! * **Statistics from a larger batch** (the "CrossNorm 2048" preset): call
//!   [`CrossNorm::forward_stats`] (or [`crate::nn::Mlp::forward_stats_with`]) on the large
//!   `[off; on]` batch first. It computes the statistics (updating running averages and
//!   the step counter) and holds them; the next train-mode `forward` — on the smaller
//!   batch, which need not be concatenated — normalizes with those held statistics,
//!   treating them as constants in backward, and releases them.
//! * **Renorm** switches on by itself once [`CrossNorm::steps`] — the number of
//!   train-mode passes that computed batch statistics — reaches `renorm.start`; checkpoint
//!   the layer (serde) or use [`CrossNorm::set_steps`] to resume.

use super::norm_common::{affine_params, assert_grad_shape, running_buffers, scale_shift};
use super::{assert_features, col, dot, reshape, sum, sum_sq_dev, Float, Mode, Module};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// Batch renormalization settings (Ioffe 2017). Defaults are sb3-contrib's `BatchRenorm`
/// as used by CrossQ: start after 100 000 steps, r_max 3, d_max 5.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenormConfig {
    /// Train-mode passes with plain (cross-)normalization before renormalization starts:
    /// pass k = 1, 2, … renormalizes iff k > start.
    pub start: u64,
    /// r is clipped to [1/r_max, r_max].
    pub r_max: f64,
    /// d is clipped to [−d_max, d_max].
    pub d_max: f64,
}

impl Default for RenormConfig {
    fn default() -> Self {
        Self {
            start: 100_000,
            r_max: 3.0,
            d_max: 5.0,
        }
    }
}

/// Settings of [`CrossNorm`]. `Default`: α = ½ (BatchNorm on the concatenated batch) with
/// PyTorch's BatchNorm eps 1e-5 and momentum 0.1, affine, no renorm;
/// [`CrossNormConfig::crossq`] gives CrossQ's settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CrossNormConfig {
    /// Weight of the off-policy half mean: μ_α = α μ_off + β μ_on.
    pub alpha: f64,
    /// Weight of the on-policy half mean; `None` means β = 1 − α (the paper's α-form).
    pub beta: Option<f64>,
    /// Added to the variance before the square root.
    pub eps: f64,
    /// running ← (1 − momentum)·running + momentum·batch (PyTorch convention).
    pub momentum: f64,
    /// Learnable per-feature scale γ and shift β.
    pub affine: bool,
    /// Only re-center: x̂ = x − μ_α, no division by σ.
    pub mean_only: bool,
    /// Batch renormalization once enough steps have passed.
    pub renorm: Option<RenormConfig>,
}

impl Default for CrossNormConfig {
    fn default() -> Self {
        Self {
            alpha: 0.5,
            beta: None,
            eps: 1e-5,
            momentum: 0.1,
            affine: true,
            mean_only: false,
            renorm: None,
        }
    }
}

/// A rejected [`CrossNormConfig`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CrossNormConfigError {
    #[error("CrossNorm config: `{field}` = {value} is invalid; expected {expected}")]
    Invalid {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error(
        "CrossNorm config: `mean_only` cannot be combined with `renorm` (renorm rescales by \
         σ_batch/σ_running, and mean-only normalization never divides by σ); turn one off"
    )]
    MeanOnlyWithRenorm,
}

impl CrossNormConfig {
    /// CrossQ's critic normalization (sb3-contrib `BatchRenorm` on the concatenated
    /// batch): α = ½, eps 0.001, momentum 0.01, affine, renorm after 100 000 steps with
    /// r_max 3, d_max 5.
    pub fn crossq() -> Self {
        Self {
            eps: 1e-3,
            momentum: 0.01,
            renorm: Some(RenormConfig::default()),
            ..Self::default()
        }
    }

    /// β, resolving the α-form.
    pub fn beta(&self) -> f64 {
        self.beta.unwrap_or(1.0 - self.alpha)
    }

    pub fn validate(&self) -> Result<(), CrossNormConfigError> {
        let invalid = |field, value, expected| {
            Err(CrossNormConfigError::Invalid {
                field,
                value,
                expected,
            })
        };
        if !self.alpha.is_finite() {
            return invalid("alpha", self.alpha, "a finite number");
        }
        if !self.beta().is_finite() {
            return invalid("beta", self.beta(), "a finite number");
        }
        if !self.eps.is_finite() || self.eps < 0.0 {
            return invalid("eps", self.eps, "a finite number ≥ 0");
        }
        if !(0.0..=1.0).contains(&self.momentum) {
            return invalid("momentum", self.momentum, "a number in [0, 1]");
        }
        if let Some(renorm) = &self.renorm {
            if self.mean_only {
                return Err(CrossNormConfigError::MeanOnlyWithRenorm);
            }
            if renorm.r_max.is_nan() || renorm.r_max < 1.0 {
                return invalid("renorm.r_max", renorm.r_max, "a number ≥ 1");
            }
            if renorm.d_max.is_nan() || renorm.d_max < 0.0 {
                return invalid("renorm.d_max", renorm.d_max, "a number ≥ 0");
            }
        }
        Ok(())
    }
}

/// The CrossNorm layer.
///
/// # Forward (train mode, statistics from this batch)
///
/// Input: 2N rows `[off; on]`. Per feature, with M = 2N:
///
/// ```text
/// μ_off = (1/N) Σ_{i<N} xᵢ,   μ_on = (1/N) Σ_{i≥N} xᵢ,   μ_α = α μ_off + β μ_on
/// m     = (μ_off + μ_on)/2                      (joint mean)
/// σ²    = (1/M) Σᵢ (xᵢ − m)²                    (biased joint variance, about m)
/// s     = √(σ² + ε)                             (s = 1 when mean_only)
/// zᵢ    = (xᵢ − μ_α)/s
/// x̂ᵢ    = r zᵢ + d                              (r = 1, d = 0 without active renorm)
/// yᵢ    = γ x̂ᵢ + b                              (γ = 1, b = 0 without affine)
/// ```
///
/// so at α = β = ½ it is BatchNorm on the concatenated batch. σ² is always taken about
/// the joint mean m, not about μ_α: the scale is the spread of the joint batch.
///
/// Running averages (PyTorch convention, momentum p):
/// running_mean ← (1 − p) running_mean + p μ_α,
/// running_var ← (1 − p) running_var + p σ² M/(M − 1) (unbiased).
///
/// Active renorm (Ioffe 2017), with the running averages *before* this step's update and
/// σ_run = √(running_var + ε):
/// r = clip(s/σ_run, 1/r_max, r_max),  d = clip((μ_α − running_mean)/σ_run, −d_max, d_max),
/// both treated as constants (stop-gradient).
///
/// Eval mode: zᵢ = (xᵢ − running_mean)/√(running_var + ε) (mean_only: xᵢ − running_mean),
/// r = 1, d = 0.
///
/// # Backward
///
/// Let gᵢ = γ·dL/dyᵢ, so dL/dzᵢ = r gᵢ. With cᵢ = ∂μ_α/∂xᵢ = α/N for i < N and β/N for
/// i ≥ N, ∂m/∂xₖ = 1/M and ∂σ²/∂xₖ = (2/M)(xₖ − m) (the Σ(xᵢ − m) term vanishes),
/// ∂s/∂xₖ = (xₖ − m)/(M s). Then
///
/// ```text
/// ∂zᵢ/∂xₖ = (δᵢₖ − cₖ)/s − (xᵢ − μ_α)/s² · ∂s/∂xₖ = (δᵢₖ − cₖ)/s − zᵢ (xₖ − m)/(M s²)
/// dL/dxₖ  = Σᵢ r gᵢ ∂zᵢ/∂xₖ
///         = (r/s) · [ gₖ − cₖ Σᵢ gᵢ − ((xₖ − m)/s) · (1/M) Σᵢ gᵢ zᵢ ]
/// ```
///
/// where (xₖ − m)/s = zₖ + (μ_α − m)/s. At α = β = ½ (cₖ = 1/M, m = μ_α, r = 1) this is
/// BatchNorm's gradient. Mean-only: dL/dxₖ = gₖ − cₖ Σᵢ gᵢ. With constant statistics
/// (eval mode, or held statistics from [`CrossNorm::forward_stats`]): dL/dxₖ = (r/s) gₖ.
/// Parameters: dL/dγ += Σᵢ dL/dyᵢ x̂ᵢ,  dL/db += Σᵢ dL/dyᵢ.
///
/// Layout: params `[γ (F), b (F)]` (empty without affine); buffers
/// `[running_mean (F), running_var (F)]`, initialized to 0 and 1.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
pub struct CrossNorm<T> {
    features: usize,
    config: CrossNormConfig,
    params: Vec<T>,
    grads: Vec<T>,
    buffers: Vec<T>,
    steps: u64,
    #[serde(skip)]
    held: Option<Normalization<T>>,
    #[serde(skip)]
    cache: Cache<T>,
}

/// Per-feature affine normalization zᵢ = (xᵢ − mean)·inv_std, x̂ᵢ = r zᵢ + d.
#[derive(Clone, Debug)]
struct Normalization<T> {
    mean: Vec<T>,
    inv_std: Vec<T>,
    r: Vec<T>,
    d: Vec<T>,
    /// (μ_α − m)/s per feature; used by backward when the statistics came from the batch.
    shift: Vec<T>,
}

impl<T: Float> Normalization<T> {
    fn with_capacity(f: usize) -> Self {
        Self {
            mean: Vec::with_capacity(f),
            inv_std: Vec::with_capacity(f),
            r: Vec::with_capacity(f),
            d: Vec::with_capacity(f),
            shift: Vec::with_capacity(f),
        }
    }
}

#[derive(Clone, Debug)]
struct Cache<T> {
    z: Mat<T>,
    norm: Normalization<T>,
    /// Whether the statistics were computed from the cached batch (so gradients flow
    /// through them) or were constants.
    batch_stats: bool,
}

impl<T> Default for Cache<T> {
    fn default() -> Self {
        Self {
            z: Mat::new(),
            norm: Normalization {
                mean: Vec::new(),
                inv_std: Vec::new(),
                r: Vec::new(),
                d: Vec::new(),
                shift: Vec::new(),
            },
            batch_stats: false,
        }
    }
}

impl<T: Float> CrossNorm<T> {
    /// Panics if `config` fails [`CrossNormConfig::validate`] (check it first where the
    /// config comes from a file).
    #[track_caller]
    pub fn new(features: usize, config: CrossNormConfig) -> Self {
        assert!(features > 0, "CrossNorm needs at least one feature");
        if let Err(err) = config.validate() {
            panic!("{err}");
        }
        let (params, grads) = affine_params(features, config.affine);
        Self {
            features,
            config,
            params,
            grads,
            buffers: running_buffers(features),
            steps: 0,
            held: None,
            cache: Cache::default(),
        }
    }

    pub fn config(&self) -> &CrossNormConfig {
        &self.config
    }
    running_stat_accessors!();
    /// Train-mode passes so far that computed statistics (drives the renorm start).
    pub fn steps(&self) -> u64 {
        self.steps
    }
    pub fn set_steps(&mut self, steps: u64) {
        self.steps = steps;
    }
    /// Whether the next statistics-computing pass renormalizes.
    pub fn renorm_active(&self) -> bool {
        self.config.renorm.is_some_and(|r| self.steps >= r.start)
    }

    /// Computes the statistics of the concatenated batch `x = [off; on]` (2N rows),
    /// updates the running averages and the step counter, holds the statistics for the
    /// next train-mode [`Module::forward`] and returns this batch normalized with them.
    pub fn forward_stats(&mut self, x: MatRef<'_, T>) -> Mat<T> {
        let mut y = Mat::new();
        self.forward_stats_into(x, &mut Mat::new(), &mut y);
        y
    }

    /// [`CrossNorm::forward_stats`] into `y`, with `z` (x̂) as scratch: no allocation once
    /// the buffers have the shape.
    pub fn forward_stats_into(&mut self, x: MatRef<'_, T>, z: &mut Mat<T>, y: &mut Mat<T>) {
        let norm = self.batch_normalization(x);
        self.apply(x, &norm, z, y);
        self.held = Some(norm);
    }

    /// Batch statistics of `x = [off; on]`, with renorm's r, d; updates running
    /// averages and the step counter.
    fn batch_normalization(&mut self, x: MatRef<'_, T>) -> Normalization<T> {
        assert_features("CrossNorm", self.features, x.ncols());
        let rows = x.nrows();
        assert!(
            rows >= 2 && rows.is_multiple_of(2),
            "CrossNorm in train mode needs the concatenated batch [off; on] with an even \
             number ≥ 2 of rows, got {rows}"
        );
        let n = rows / 2;
        let c = &self.config;
        let (alpha, beta) = (T::from_f64(c.alpha), T::from_f64(c.beta()));
        let eps = T::from_f64(c.eps);
        let inv_n = T::from_f64(1.0 / n as f64);
        let inv_rows = T::from_f64(1.0 / rows as f64);
        let unbias = T::from_f64(rows as f64 / (rows as f64 - 1.0));
        let momentum = T::from_f64(c.momentum);
        let renorm = self.config.renorm.filter(|_| self.renorm_active());
        let mut norm = Normalization::with_capacity(self.features);
        let (running_mean, running_var) = self.buffers.split_at_mut(self.features);
        // Element-wise over 2N rows per feature: the widest SIMD, same bits.
        super::widest_simd(
            #[inline(always)]
            || {
                for j in 0..self.features {
                    let xj = col(x, j);
                    let (sum_off, sum_on) = (sum(&xj[..n]), sum(&xj[n..]));
                    let mean = alpha * sum_off * inv_n + beta * sum_on * inv_n;
                    let joint = (sum_off + sum_on) * inv_rows;
                    let var = sum_sq_dev(xj, joint) * inv_rows;
                    let std = (var + eps).sqrt();
                    let (inv_std, shift) = if self.config.mean_only {
                        (T::ONE, T::ZERO)
                    } else {
                        (T::ONE / std, (mean - joint) / std)
                    };
                    let (r, d) = match renorm {
                        Some(rc) => {
                            let run_std = (running_var[j] + eps).sqrt();
                            let r_max = T::from_f64(rc.r_max);
                            let d_max = T::from_f64(rc.d_max);
                            (
                                clamp(std / run_std, T::ONE / r_max, r_max),
                                clamp((mean - running_mean[j]) / run_std, -d_max, d_max),
                            )
                        }
                        None => (T::ONE, T::ZERO),
                    };
                    running_mean[j] = (T::ONE - momentum) * running_mean[j] + momentum * mean;
                    running_var[j] = (T::ONE - momentum) * running_var[j] + momentum * var * unbias;
                    norm.mean.push(mean);
                    norm.inv_std.push(inv_std);
                    norm.shift.push(shift);
                    norm.r.push(r);
                    norm.d.push(d);
                }
            },
        );
        self.steps += 1;
        norm
    }

    /// The running averages as constant statistics.
    fn running_normalization(&self) -> Normalization<T> {
        let eps = T::from_f64(self.config.eps);
        let f = self.features;
        Normalization {
            mean: self.running_mean().to_vec(),
            inv_std: if self.config.mean_only {
                vec![T::ONE; f]
            } else {
                self.running_var()
                    .iter()
                    .map(|&v| T::ONE / (v + eps).sqrt())
                    .collect()
            },
            r: vec![T::ONE; f],
            d: vec![T::ZERO; f],
            shift: vec![T::ZERO; f],
        }
    }

    /// y = γ (r z + d) + b into `y`, with z = (x − mean)·inv_std written into `z`.
    fn apply(&self, x: MatRef<'_, T>, norm: &Normalization<T>, z: &mut Mat<T>, y: &mut Mat<T>) {
        assert_features("CrossNorm", self.features, x.ncols());
        reshape(z, x.nrows(), x.ncols());
        reshape(y, x.nrows(), x.ncols());
        // Element-wise over 2N rows per feature: the widest SIMD, same bits.
        super::widest_simd(
            #[inline(always)]
            || {
                for j in 0..self.features {
                    let (gamma, b) = self.scale_shift(j);
                    let (mean, inv_std, r, d) =
                        (norm.mean[j], norm.inv_std[j], norm.r[j], norm.d[j]);
                    let zj = z.col_as_slice_mut(j);
                    for ((zv, yv), &v) in zj.iter_mut().zip(y.col_as_slice_mut(j)).zip(col(x, j)) {
                        *zv = (v - mean) * inv_std;
                        *yv = gamma * (r * *zv + d) + b;
                    }
                }
            },
        );
    }

    fn scale_shift(&self, j: usize) -> (T, T) {
        scale_shift(&self.params, self.features, self.config.affine, j)
    }
}

fn clamp<T: Float>(v: T, lo: T, hi: T) -> T {
    if v < lo {
        lo
    } else if v > hi {
        hi
    } else {
        v
    }
}

impl<T: Float> Module<T> for CrossNorm<T> {
    fn forward_into(&mut self, x: MatRef<'_, T>, mode: Mode, y: &mut Mat<T>) {
        let (norm, batch_stats) = match mode {
            Mode::Eval => (self.running_normalization(), false),
            Mode::Train => match self.held.take() {
                Some(held) => (held, false),
                None => (self.batch_normalization(x), true),
            },
        };
        let mut z = std::mem::replace(&mut self.cache.z, Mat::new());
        self.apply(x, &norm, &mut z, y);
        self.cache = Cache {
            z,
            norm,
            batch_stats,
        };
    }

    fn forward_eval_into(&self, x: MatRef<'_, T>, y: &mut Mat<T>) {
        self.apply(x, &self.running_normalization(), &mut Mat::new(), y);
    }

    fn backward_into(&mut self, grad_out: MatRef<'_, T>, grad_in: &mut Mat<T>) {
        let cache = &self.cache;
        let (rows, f) = cache.z.shape();
        assert_grad_shape("CrossNorm", grad_out.shape(), (rows, f));
        let n = rows / 2;
        let c = &self.config;
        let c_off = T::from_f64(c.alpha / n as f64);
        let c_on = T::from_f64(c.beta() / n as f64);
        let inv_rows = T::from_f64(1.0 / rows as f64);
        reshape(grad_in, rows, f);
        let (params, grads) = (&self.params, &mut self.grads);
        // Element-wise over 2N rows per feature: the widest SIMD, same bits.
        super::widest_simd(
            #[inline(always)]
            || {
                for j in 0..f {
                    let dy = col(grad_out, j);
                    let z = cache.z.col_as_slice(j);
                    let norm = &cache.norm;
                    let (r, d) = (norm.r[j], norm.d[j]);
                    let (gamma, _) = scale_shift(params, f, c.affine, j);
                    let (sum_dy, sum_dy_z) = (sum(dy), dot(dy, z));
                    if c.affine {
                        // Σ dyᵢ x̂ᵢ = r Σ dyᵢ zᵢ + d Σ dyᵢ.
                        grads[j] += r * sum_dy_z + d * sum_dy;
                        grads[f + j] += sum_dy;
                    }
                    let scale = r * norm.inv_std[j] * gamma;
                    let dx = grad_in.col_as_slice_mut(j);
                    if !cache.batch_stats {
                        dx.iter_mut().zip(dy).for_each(|(o, &g)| *o = scale * g);
                        continue;
                    }
                    // In units of dL/dy: gᵢ = γ dyᵢ is folded into `scale`.
                    let (off_term, on_term) = (c_off * sum_dy, c_on * sum_dy);
                    let (dx_off, dx_on) = dx.split_at_mut(n);
                    if c.mean_only {
                        dx_off
                            .iter_mut()
                            .zip(&dy[..n])
                            .for_each(|(o, &g)| *o = scale * (g - off_term));
                        dx_on
                            .iter_mut()
                            .zip(&dy[n..])
                            .for_each(|(o, &g)| *o = scale * (g - on_term));
                    } else {
                        let mean_dy_z = sum_dy_z * inv_rows;
                        let shift = norm.shift[j];
                        let grad =
                            |g: T, zv: T, term: T| scale * (g - term - (zv + shift) * mean_dy_z);
                        for ((o, &g), &zv) in dx_off.iter_mut().zip(&dy[..n]).zip(&z[..n]) {
                            *o = grad(g, zv, off_term);
                        }
                        for ((o, &g), &zv) in dx_on.iter_mut().zip(&dy[n..]).zip(&z[n..]) {
                            *o = grad(g, zv, on_term);
                        }
                    }
                }
            },
        );
    }

    param_accessors!();
    buffer_accessors!();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_validation_names_the_field() {
        let bad = CrossNormConfig {
            momentum: 1.5,
            ..CrossNormConfig::default()
        };
        let err = bad.validate().unwrap_err();
        assert!(err.to_string().contains("`momentum` = 1.5"), "{err}");
        let both = CrossNormConfig {
            mean_only: true,
            ..CrossNormConfig::crossq()
        };
        assert_eq!(
            both.validate(),
            Err(CrossNormConfigError::MeanOnlyWithRenorm)
        );
        assert_eq!(CrossNormConfig::crossq().validate(), Ok(()));
    }

    #[test]
    fn renorm_starts_after_the_configured_number_of_passes() {
        let config = CrossNormConfig {
            renorm: Some(RenormConfig {
                start: 2,
                ..RenormConfig::default()
            }),
            ..CrossNormConfig::default()
        };
        let mut layer = CrossNorm::<f64>::new(1, config);
        let x = faer::mat![[1.0], [2.0], [3.0], [5.0]];
        for expected in [false, false, true] {
            assert_eq!(layer.renorm_active(), expected);
            layer.forward_train(x.as_ref());
        }
        assert_eq!(layer.steps(), 3);
    }

    #[test]
    fn held_statistics_are_used_once() {
        let mut layer = CrossNorm::<f64>::new(1, CrossNormConfig::default());
        let big = faer::mat![[0.0], [2.0], [4.0], [6.0]];
        layer.forward_stats(big.as_ref());
        // Held: μ_α = 3, σ² = 5, so x = 3 maps to 0 whatever the small batch is.
        let small = faer::mat![[3.0], [100.0]];
        assert_eq!(layer.forward_train(small.as_ref())[(0, 0)], 0.0);
        assert_eq!(layer.steps(), 1);
        // Released: the next pass uses its own batch (mean 51.5).
        assert!(layer.forward_train(small.as_ref())[(0, 0)] < -0.99);
    }
}
