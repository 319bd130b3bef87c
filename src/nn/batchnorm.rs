//! Batch normalization over the batch dimension (PyTorch's `BatchNorm1d` on N × F input).

use super::norm_common::{
    affine_params, assert_features_eps, assert_grad_shape, running_buffers, scale_shift, NormCache,
};
use super::{assert_features, col, dot, reshape, sum, sum_sq_dev, Float, Mode, Module};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// Settings of [`BatchNorm1d`]; `Default` is PyTorch's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BatchNormConfig {
    /// Added to the variance before the square root. PyTorch: 1e-5.
    pub eps: f64,
    /// running ← (1 − momentum)·running + momentum·batch; 1.0 keeps only the last batch.
    /// PyTorch: 0.1.
    pub momentum: f64,
    /// Learnable per-feature scale γ and shift β. PyTorch: true.
    pub affine: bool,
}

impl Default for BatchNormConfig {
    fn default() -> Self {
        Self {
            eps: 1e-5,
            momentum: 0.1,
            affine: true,
        }
    }
}

/// Batch normalization of each feature column.
///
/// Train mode, for a batch of N samples and one feature:
///   μ = (1/N) Σᵢ xᵢ,  σ² = (1/N) Σᵢ (xᵢ − μ)²  (biased),  x̂ᵢ = (xᵢ − μ)/√(σ² + ε),
///   yᵢ = γ x̂ᵢ + β;
///   running_mean ← (1 − m)·running_mean + m·μ,
///   running_var  ← (1 − m)·running_var  + m·σ²·N/(N − 1)  (unbiased), as in PyTorch.
/// Eval mode: x̂ = (x − running_mean)/√(running_var + ε).
///
/// Backward in train mode, with gᵢ = γ·dL/dyᵢ and s = √(σ² + ε):
///   dL/dxᵢ = (1/s)·(gᵢ − mean(g) − x̂ᵢ·mean(g ⊙ x̂)),  dL/dγ += Σ dL/dyᵢ x̂ᵢ,  dL/dβ += Σ dL/dyᵢ;
/// in eval mode dL/dxᵢ = gᵢ/s with the running s.
///
/// Layout: params `[γ (F), β (F)]` (empty without affine); buffers
/// `[running_mean (F), running_var (F)]`, initialized to 0 and 1.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
pub struct BatchNorm1d<T> {
    features: usize,
    config: BatchNormConfig,
    params: Vec<T>,
    grads: Vec<T>,
    buffers: Vec<T>,
    #[serde(skip)]
    cache: NormCache<T>,
}

impl<T: Float> BatchNorm1d<T> {
    #[track_caller]
    pub fn new(features: usize, config: BatchNormConfig) -> Self {
        assert_features_eps("BatchNorm1d", features, config.eps);
        assert!(
            (0.0..=1.0).contains(&config.momentum),
            "BatchNorm1d: momentum must lie in [0, 1], got {}",
            config.momentum
        );
        let (params, grads) = affine_params(features, config.affine);
        Self {
            features,
            config,
            params,
            grads,
            buffers: running_buffers(features),
            cache: NormCache::default(),
        }
    }

    pub fn config(&self) -> &BatchNormConfig {
        &self.config
    }
    running_stat_accessors!();

    /// (γ_j, β_j), or (1, 0) without affine.
    fn scale_shift(&self, j: usize) -> (T, T) {
        scale_shift(&self.params, self.features, self.config.affine, j)
    }

    /// Shared forward: normalizes each column with (mean, inv_std) from `stats`, writes x̂
    /// into `normalized` and y into `y`; returns the inverse standard deviations.
    fn normalize(
        &self,
        x: MatRef<'_, T>,
        normalized: &mut Mat<T>,
        y: &mut Mat<T>,
        mut stats: impl FnMut(usize, &[T]) -> (T, T),
    ) -> Vec<T> {
        assert_features("BatchNorm1d", self.features, x.ncols());
        reshape(normalized, x.nrows(), x.ncols());
        reshape(y, x.nrows(), x.ncols());
        let mut inv_stds = Vec::with_capacity(self.features);
        for j in 0..self.features {
            let xj = col(x, j);
            let (mean, inv_std) = stats(j, xj);
            let (gamma, beta) = self.scale_shift(j);
            let zj = normalized.col_as_slice_mut(j);
            for ((z, yv), &v) in zj.iter_mut().zip(y.col_as_slice_mut(j)).zip(xj) {
                *z = (v - mean) * inv_std;
                *yv = gamma * *z + beta;
            }
            inv_stds.push(inv_std);
        }
        inv_stds
    }

    fn running_stats(&self, j: usize) -> (T, T) {
        let eps = T::from_f64(self.config.eps);
        let var = self.buffers[self.features + j];
        (self.buffers[j], T::ONE / (var + eps).sqrt())
    }
}

impl<T: Float> Module<T> for BatchNorm1d<T> {
    fn forward_into(&mut self, x: MatRef<'_, T>, mode: Mode, y: &mut Mat<T>) {
        let mut normalized = std::mem::replace(&mut self.cache.normalized, Mat::new());
        let inv_std = match mode {
            Mode::Eval => self.normalize(x, &mut normalized, y, |j, _| self.running_stats(j)),
            Mode::Train => {
                let n = x.nrows();
                assert!(
                    n > 1,
                    "BatchNorm1d in train mode needs more than one sample, got {n}"
                );
                let inv_n = T::from_f64(1.0 / n as f64);
                let unbias = T::from_f64(n as f64 / (n as f64 - 1.0));
                let eps = T::from_f64(self.config.eps);
                let mut batch = Vec::with_capacity(self.features);
                let out = self.normalize(x, &mut normalized, y, |_, xj| {
                    let mean = sum(xj) * inv_n;
                    let var = sum_sq_dev(xj, mean) * inv_n;
                    batch.push((mean, var));
                    (mean, T::ONE / (var + eps).sqrt())
                });
                let m = T::from_f64(self.config.momentum);
                let keep = T::ONE - m;
                let (means, vars) = self.buffers.split_at_mut(self.features);
                for ((rm, rv), (mean, var)) in means.iter_mut().zip(vars).zip(batch) {
                    *rm = keep * *rm + m * mean;
                    *rv = keep * *rv + m * var * unbias;
                }
                out
            }
        };
        self.cache = NormCache {
            normalized,
            inv_std,
            mode,
        };
    }

    fn forward_eval_into(&self, x: MatRef<'_, T>, y: &mut Mat<T>) {
        self.normalize(x, &mut Mat::new(), y, |j, _| self.running_stats(j));
    }

    fn backward_into(&mut self, grad_out: MatRef<'_, T>, grad_in: &mut Mat<T>) {
        let cache = &self.cache;
        let (n, f) = cache.normalized.shape();
        assert_grad_shape("BatchNorm1d", grad_out.shape(), (n, f));
        let inv_n = T::from_f64(1.0 / n as f64);
        reshape(grad_in, n, f);
        for j in 0..f {
            let dy = col(grad_out, j);
            let z = cache.normalized.col_as_slice(j);
            let (gamma, _) = self.scale_shift(j);
            let sum_dy = sum(dy);
            let sum_dy_z = dot(dy, z);
            if self.config.affine {
                self.grads[j] += sum_dy_z;
                self.grads[f + j] += sum_dy;
            }
            let scale = gamma * cache.inv_std[j];
            let dx = grad_in.col_as_slice_mut(j);
            match cache.mode {
                Mode::Eval => dx.iter_mut().zip(dy).for_each(|(d, &g)| *d = scale * g),
                Mode::Train => {
                    let (mean_dy, mean_dy_z) = (sum_dy * inv_n, sum_dy_z * inv_n);
                    for ((d, &g), &zv) in dx.iter_mut().zip(dy).zip(z) {
                        *d = scale * (g - mean_dy - zv * mean_dy_z);
                    }
                }
            }
        }
    }

    param_accessors!();
    buffer_accessors!();
}
