//! Layer normalization over the features of each sample (PyTorch's `LayerNorm(F)`).

use super::norm_common::{
    affine_params, assert_features_eps, assert_grad_shape, scale_shift, NormCache,
};
use super::{assert_features, col, reshape, Float, Mode, Module};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// Settings of [`LayerNorm`]; `Default` is PyTorch's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LayerNormConfig {
    /// Added to the variance before the square root. PyTorch: 1e-5.
    pub eps: f64,
    /// Learnable per-feature scale γ and shift β. PyTorch: true.
    pub elementwise_affine: bool,
}

impl Default for LayerNormConfig {
    fn default() -> Self {
        Self {
            eps: 1e-5,
            elementwise_affine: true,
        }
    }
}

/// Layer normalization of each row (sample) over its F features:
///   μᵢ = (1/F) Σⱼ xᵢⱼ,  σᵢ² = (1/F) Σⱼ (xᵢⱼ − μᵢ)²,  x̂ᵢⱼ = (xᵢⱼ − μᵢ)/√(σᵢ² + ε),
///   yᵢⱼ = γⱼ x̂ᵢⱼ + βⱼ.
/// The same in train and eval mode (no running statistics).
///
/// Backward, with gᵢⱼ = γⱼ·dL/dyᵢⱼ and sᵢ = √(σᵢ² + ε), means taken over j:
///   dL/dxᵢⱼ = (1/sᵢ)·(gᵢⱼ − meanⱼ(gᵢ) − x̂ᵢⱼ·meanⱼ(gᵢ ⊙ x̂ᵢ)),
///   dL/dγⱼ += Σᵢ dL/dyᵢⱼ x̂ᵢⱼ,  dL/dβⱼ += Σᵢ dL/dyᵢⱼ.
///
/// Layout: params `[γ (F), β (F)]` (empty without affine).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
pub struct LayerNorm<T> {
    features: usize,
    config: LayerNormConfig,
    params: Vec<T>,
    grads: Vec<T>,
    #[serde(skip)]
    cache: NormCache<T>,
}

impl<T: Float> LayerNorm<T> {
    #[track_caller]
    pub fn new(features: usize, config: LayerNormConfig) -> Self {
        assert_features_eps("LayerNorm", features, config.eps);
        let (params, grads) = affine_params(features, config.elementwise_affine);
        Self {
            features,
            config,
            params,
            grads,
            cache: NormCache::default(),
        }
    }

    pub fn config(&self) -> &LayerNormConfig {
        &self.config
    }

    fn scale_shift(&self, j: usize) -> (T, T) {
        scale_shift(
            &self.params,
            self.features,
            self.config.elementwise_affine,
            j,
        )
    }

    /// Writes x̂ into `normalized`, 1/sᵢ into `inv_std` and y into `y`.
    fn normalize(
        &self,
        x: MatRef<'_, T>,
        normalized: &mut Mat<T>,
        inv_std: &mut Vec<T>,
        y: &mut Mat<T>,
    ) {
        assert_features("LayerNorm", self.features, x.ncols());
        let (n, f) = x.shape();
        let inv_f = T::from_f64(1.0 / f as f64);
        // Row statistics accumulated column by column (columns are contiguous).
        let mut mean = vec![T::ZERO; n];
        for j in 0..f {
            mean.iter_mut().zip(col(x, j)).for_each(|(m, &v)| *m += v);
        }
        mean.iter_mut().for_each(|m| *m *= inv_f);
        inv_std.clear();
        inv_std.resize(n, T::ZERO);
        for j in 0..f {
            for ((s, &m), &v) in inv_std.iter_mut().zip(&mean).zip(col(x, j)) {
                *s += (v - m) * (v - m);
            }
        }
        let eps = T::from_f64(self.config.eps);
        inv_std
            .iter_mut()
            .for_each(|s| *s = T::ONE / (*s * inv_f + eps).sqrt());
        reshape(normalized, n, f);
        reshape(y, n, f);
        for j in 0..f {
            let (gamma, beta) = self.scale_shift(j);
            let zj = normalized.col_as_slice_mut(j);
            let yj = y.col_as_slice_mut(j);
            let xj = col(x, j);
            for i in 0..n {
                zj[i] = (xj[i] - mean[i]) * inv_std[i];
                yj[i] = gamma * zj[i] + beta;
            }
        }
    }
}

impl<T: Float> Module<T> for LayerNorm<T> {
    fn forward_into(&mut self, x: MatRef<'_, T>, _mode: Mode, y: &mut Mat<T>) {
        let mut cache = std::mem::take(&mut self.cache);
        self.normalize(x, &mut cache.normalized, &mut cache.inv_std, y);
        self.cache = cache;
    }

    fn forward_eval_into(&self, x: MatRef<'_, T>, y: &mut Mat<T>) {
        self.normalize(x, &mut Mat::new(), &mut Vec::new(), y);
    }

    fn backward_into(&mut self, grad_out: MatRef<'_, T>, grad_in: &mut Mat<T>) {
        let (n, f) = self.cache.normalized.shape();
        assert_grad_shape("LayerNorm", grad_out.shape(), (n, f));
        let inv_f = T::from_f64(1.0 / f as f64);
        let z = &self.cache.normalized;
        // Per-sample means over features of g and g ⊙ x̂.
        let mut mean_g = vec![T::ZERO; n];
        let mut mean_gz = vec![T::ZERO; n];
        for j in 0..f {
            let (gamma, _) = self.scale_shift(j);
            let dy = col(grad_out, j);
            let zj = z.col_as_slice(j);
            for i in 0..n {
                let g = gamma * dy[i];
                mean_g[i] += g;
                mean_gz[i] += g * zj[i];
            }
            if self.config.elementwise_affine {
                self.grads[j] += super::dot(dy, zj);
                self.grads[f + j] += super::sum(dy);
            }
        }
        mean_g
            .iter_mut()
            .chain(mean_gz.iter_mut())
            .for_each(|m| *m *= inv_f);
        reshape(grad_in, n, f);
        for j in 0..f {
            let (gamma, _) = self.scale_shift(j);
            let dy = col(grad_out, j);
            let zj = z.col_as_slice(j);
            let dx = grad_in.col_as_slice_mut(j);
            for i in 0..n {
                dx[i] = self.cache.inv_std[i] * (gamma * dy[i] - mean_g[i] - zj[i] * mean_gz[i]);
            }
        }
    }

    param_accessors!();
}
