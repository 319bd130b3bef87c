//! Pieces shared by the normalization layers ([`super::BatchNorm1d`],
//! [`super::LayerNorm`], [`super::CrossNorm`]): their parameter and buffer layouts and the
//! shape check of their backward passes.

use super::Float;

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
