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

    /// Row statistics of `x`: μᵢ into `mean` and 1/sᵢ into `inv_std`.
    ///
    /// Accumulated column by column (columns are contiguous), so every row's sums run
    /// over j in order whatever the SIMD width: the bits do not depend on it.
    #[inline(always)]
    fn row_stats(&self, x: MatRef<'_, T>, mean: &mut Vec<T>, inv_std: &mut Vec<T>) {
        let (n, f) = x.shape();
        let inv_f = T::from_f64(1.0 / f as f64);
        mean.clear();
        mean.resize(n, T::ZERO);
        for j in 0..f {
            mean.iter_mut().zip(col(x, j)).for_each(|(m, &v)| *m += v);
        }
        mean.iter_mut().for_each(|m| *m *= inv_f);
        inv_std.clear();
        inv_std.resize(n, T::ZERO);
        for j in 0..f {
            for ((s, &m), &v) in inv_std.iter_mut().zip(mean.iter()).zip(col(x, j)) {
                *s += (v - m) * (v - m);
            }
        }
        let eps = T::from_f64(self.config.eps);
        inv_std
            .iter_mut()
            .for_each(|s| *s = T::ONE / (*s * inv_f + eps).sqrt());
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
        let mut mean = Vec::new();
        reshape(normalized, n, f);
        reshape(y, n, f);
        // Element-wise over rows: the widest SIMD, same bits (see `widest_simd`).
        super::widest_simd(
            #[inline(always)]
            || {
                self.row_stats(x, &mut mean, inv_std);
                for j in 0..f {
                    let (gamma, beta) = self.scale_shift(j);
                    let zj = normalized.col_as_slice_mut(j);
                    let yj = y.col_as_slice_mut(j);
                    let xj = col(x, j);
                    for (((zv, yv), &v), (&m, &s)) in zj
                        .iter_mut()
                        .zip(yj.iter_mut())
                        .zip(xj)
                        .zip(mean.iter().zip(inv_std.iter()))
                    {
                        *zv = (v - m) * s;
                        *yv = gamma * *zv + beta;
                    }
                }
            },
        );
    }

    /// y only, for eval passes: the same arithmetic as [`Self::normalize`] (x̂ is
    /// rounded to T there too before γ multiplies it), without writing x̂ anywhere.
    fn normalize_eval(&self, x: MatRef<'_, T>, y: &mut Mat<T>) {
        assert_features("LayerNorm", self.features, x.ncols());
        let (n, f) = x.shape();
        let (mut mean, mut inv_std) = (Vec::new(), Vec::new());
        reshape(y, n, f);
        super::widest_simd(
            #[inline(always)]
            || {
                self.row_stats(x, &mut mean, &mut inv_std);
                for j in 0..f {
                    let (gamma, beta) = self.scale_shift(j);
                    let yj = y.col_as_slice_mut(j);
                    let xj = col(x, j);
                    for ((yv, &v), (&m, &s)) in
                        yj.iter_mut().zip(xj).zip(mean.iter().zip(inv_std.iter()))
                    {
                        let z = (v - m) * s;
                        *yv = gamma * z + beta;
                    }
                }
            },
        );
    }
}

impl<T: Float> Module<T> for LayerNorm<T> {
    fn forward_into(&mut self, x: MatRef<'_, T>, _mode: Mode, y: &mut Mat<T>) {
        let mut cache = std::mem::take(&mut self.cache);
        self.normalize(x, &mut cache.normalized, &mut cache.inv_std, y);
        self.cache = cache;
    }

    fn forward_eval_into(&self, x: MatRef<'_, T>, y: &mut Mat<T>) {
        self.normalize_eval(x, y);
    }

    fn backward_into(&mut self, grad_out: MatRef<'_, T>, grad_in: &mut Mat<T>) {
        let (n, f) = self.cache.normalized.shape();
        assert_grad_shape("LayerNorm", grad_out.shape(), (n, f));
        let inv_f = T::from_f64(1.0 / f as f64);
        let affine = self.config.elementwise_affine;
        reshape(grad_in, n, f);
        let Self {
            params,
            grads,
            cache,
            ..
        } = self;
        let (z, inv_std) = (&cache.normalized, &cache.inv_std);
        let gamma_of = |j: usize| scale_shift(params, f, affine, j).0;
        // Element-wise over rows: the widest SIMD, same bits (see `widest_simd`).
        super::widest_simd(
            #[inline(always)]
            || {
                // Per-sample means over features of g and g ⊙ x̂.
                let mut mean_g = vec![T::ZERO; n];
                let mut mean_gz = vec![T::ZERO; n];
                for j in 0..f {
                    let gamma = gamma_of(j);
                    let dy = col(grad_out, j);
                    let zj = z.col_as_slice(j);
                    for ((mg, mgz), (&d, &zv)) in mean_g
                        .iter_mut()
                        .zip(mean_gz.iter_mut())
                        .zip(dy.iter().zip(zj))
                    {
                        let g = gamma * d;
                        *mg += g;
                        *mgz += g * zv;
                    }
                    if affine {
                        grads[j] += super::dot(dy, zj);
                        grads[f + j] += super::sum(dy);
                    }
                }
                mean_g
                    .iter_mut()
                    .chain(mean_gz.iter_mut())
                    .for_each(|m| *m *= inv_f);
                for j in 0..f {
                    let gamma = gamma_of(j);
                    let dy = col(grad_out, j);
                    let zj = z.col_as_slice(j);
                    let dx = grad_in.col_as_slice_mut(j);
                    for ((dxv, (&d, &zv)), ((&s, &mg), &mgz)) in dx
                        .iter_mut()
                        .zip(dy.iter().zip(zj))
                        .zip(inv_std.iter().zip(&mean_g).zip(&mean_gz))
                    {
                        *dxv = s * (gamma * d - mg - zv * mgz);
                    }
                }
            },
        );
    }

    param_accessors!();
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The eval pass (y only) and the train pass (x̂ kept for backward) must agree bit
    /// for bit: the target critics of the no-target-network presets use the first, the
    /// critic step the second. 37 rows exercise the SIMD loops' tails.
    #[test]
    fn eval_pass_equals_train_pass_bit_for_bit() {
        let (n, f) = (37, 29);
        let x = Mat::<f32>::from_fn(n, f, |i, j| ((i * 31 + j * 17) % 23) as f32 * 0.37 - 3.1);
        let mut layer = LayerNorm::<f32>::new(f, LayerNormConfig::default());
        for (k, p) in layer.params.iter_mut().enumerate() {
            *p = 0.5 + 0.01 * k as f32;
        }
        let mut train = Mat::new();
        layer.forward_into(x.as_ref(), Mode::Train, &mut train);
        let mut eval = Mat::new();
        layer.forward_eval_into(x.as_ref(), &mut eval);
        assert_eq!(train.shape(), (n, f));
        for j in 0..f {
            for i in 0..n {
                assert_eq!(
                    train[(i, j)].to_bits(),
                    eval[(i, j)].to_bits(),
                    "({i}, {j})"
                );
            }
        }
        // And each row of the output is normalized (γ, β undone).
        for i in 0..n {
            let z: Vec<f64> = (0..f)
                .map(|j| {
                    let (g, b) = layer.scale_shift(j);
                    ((train[(i, j)] - b) / g) as f64
                })
                .collect();
            let mean = z.iter().sum::<f64>() / f as f64;
            let var = z.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / f as f64;
            assert!(
                mean.abs() < 1e-5 && (var - 1.0).abs() < 1e-3,
                "row {i}: {mean} {var}"
            );
        }
    }
}
