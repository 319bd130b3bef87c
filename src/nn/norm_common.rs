//! Pieces shared by the normalization layers ([`super::BatchNorm1d`],
//! [`super::LayerNorm`], [`super::CrossNorm`]): their settings checks, parameter and
//! buffer layouts, forward cache and the shape check of their backward passes.

use super::{Float, Mode};
use faer::Mat;

/// Asserts the settings every normalization layer has: at least one feature, ε ≥ 0.
#[track_caller]
pub(crate) fn assert_features_eps(layer: &str, features: usize, eps: f64) {
    assert!(features > 0, "{layer} needs at least one feature");
    assert!(eps >= 0.0, "{layer}: eps must be ≥ 0, got {eps}");
}

/// What the backward of [`super::BatchNorm1d`] or [`super::LayerNorm`] needs from the
/// last forward (not serialized: a restored layer runs a forward before a backward).
#[derive(Clone, Debug)]
pub(crate) struct NormCache<T> {
    /// x̂ of the last forward.
    pub normalized: Mat<T>,
    /// 1/√(σ² + ε): per feature for BatchNorm, per sample for LayerNorm.
    pub inv_std: Vec<T>,
    /// The mode of the last forward (LayerNorm's is always the default, `Train`).
    pub mode: Mode,
}

impl<T> Default for NormCache<T> {
    fn default() -> Self {
        Self {
            normalized: Mat::new(),
            inv_std: Vec::new(),
            mode: Mode::Train,
        }
    }
}

/// Initial affine parameters `[γ = 1 (F), β = 0 (F)]` (empty without affine) and their
/// zeroed gradients.
pub(crate) fn affine_params<T: Float>(features: usize, affine: bool) -> (Vec<T>, Vec<T>) {
    let params = if affine {
        [vec![T::ONE; features], vec![T::ZERO; features]].concat()
    } else {
        Vec::new()
    };
    let grads = vec![T::ZERO; params.len()];
    (params, grads)
}

/// (γⱼ, βⱼ) from parameters laid out as [`affine_params`], or (1, 0) without affine.
pub(crate) fn scale_shift<T: Float>(
    params: &[T],
    features: usize,
    affine: bool,
    j: usize,
) -> (T, T) {
    if affine {
        (params[j], params[features + j])
    } else {
        (T::ONE, T::ZERO)
    }
}

/// Initial running statistics `[running_mean = 0 (F), running_var = 1 (F)]`.
pub(crate) fn running_buffers<T: Float>(features: usize) -> Vec<T> {
    [vec![T::ZERO; features], vec![T::ONE; features]].concat()
}

/// Asserts that backward's `grad_out` has the shape of the last forward's output.
#[track_caller]
pub(crate) fn assert_grad_shape(layer: &str, got: (usize, usize), expected: (usize, usize)) {
    assert!(
        got == expected,
        "{layer}::backward: grad_out is {got:?}, the last forward was {expected:?}"
    );
}
