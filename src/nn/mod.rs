//! Hand-written neural-network layers on faer, with explicit forward and backward passes.
//!
//! * Batches are [`faer::Mat`]s with **rows = samples** and **columns = features**. faer
//!   stores matrices column-major, so every feature is one contiguous column; the
//!   normalization layers reduce over these columns.
//! * Every layer is generic over the scalar [`Float`] (`f32` in production, `f64` for the
//!   finite-difference checks in `tests/nn_gradcheck.rs`).
//! * Parameters, their gradients and non-trainable buffers (running statistics) live in
//!   flat `Vec<T>`s, exposed as slices for optimizers ([`optim`]), Polyak-averaged target
//!   networks ([`Mlp::polyak`]) and checkpoints (every layer, [`Mlp`] and the optimizers
//!   are `serde`-serializable; the caches kept for backward are not serialized).
//! * [`Module::backward`] returns dL/dx and **accumulates** into the parameter gradients;
//!   call [`Module::zero_grad`] between updates.
//! * [`Module`] is the trait every layer implements, [`Layer`] the enum of the concrete
//!   layers that an [`Mlp`] holds (the PyTorch / candle naming).
//!
//! Input views passed to the layers must have unit row stride (any [`Mat`], or a row or
//! column range of one); a transposed view is rejected by an assertion.

/// The [`Module`] accessors of a layer that keeps its parameters, their gradients
/// (and, for [`buffer_accessors`], its running statistics) in fields named `params`,
/// `grads` (and `buffers`): one definition instead of one copy per layer.
macro_rules! param_accessors {
    () => {
        fn params(&self) -> &[T] {
            &self.params
        }
        fn params_mut(&mut self) -> &mut [T] {
            &mut self.params
        }
        fn grads(&self) -> &[T] {
            &self.grads
        }
        fn params_and_grads_mut(&mut self) -> (&mut [T], &[T]) {
            (&mut self.params, &self.grads)
        }
        fn zero_grad(&mut self) {
            self.grads.fill(T::ZERO);
        }
    };
}

macro_rules! buffer_accessors {
    () => {
        fn buffers(&self) -> &[T] {
            &self.buffers
        }
        fn buffers_mut(&mut self) -> &mut [T] {
            &mut self.buffers
        }
    };
}

/// `running_mean()` and `running_var()` of a normalization layer whose `buffers` are
/// `[running_mean (F), running_var (F)]` with F = `self.features` (as made by
/// `norm_common::running_buffers`).
macro_rules! running_stat_accessors {
    () => {
        /// Per-feature running average of the batch means.
        pub fn running_mean(&self) -> &[T] {
            &self.buffers[..self.features]
        }
        /// Per-feature running average of the (unbiased) batch variances.
        pub fn running_var(&self) -> &[T] {
            &self.buffers[self.features..]
        }
    };
}

pub mod activation;
pub mod batchnorm;
pub mod crossnorm;
pub mod layernorm;
pub mod linear;
pub mod matrix;
pub mod mlp;
mod norm_common;
pub mod optim;

pub use activation::{Relu, Tanh};
pub use batchnorm::{BatchNorm1d, BatchNormConfig};
pub use crossnorm::{CrossNorm, CrossNormConfig, RenormConfig};
pub use layernorm::{LayerNorm, LayerNormConfig};
pub use linear::Linear;
pub use matrix::{hcat, hcat_into, rows_into, rows_to_mat, vcat, vcat_into};
pub use mlp::{Activation, EvalScratch, Layer, Mlp, MlpConfig, Norm};
pub use optim::{
    Adam, AdamConfig, Optimizer, OptimizerConfig, RmsProp, RmsPropConfig, SlotOptimizer,
};

use faer::{Mat, MatRef};
use serde::{de::DeserializeOwned, Serialize};

pub(crate) use crate::simd::{col, widest_simd};

/// The scalar type of the layers: `f32` or `f64`.
///
/// A thin extension of faer's [`faer::traits::RealField`] (needed by its matmul) with the
/// handful of elementary functions the layers use.
pub trait Float:
    faer::traits::RealField
    + Copy
    + Default
    + core::fmt::Debug
    + core::ops::Neg<Output = Self>
    + Send
    + Sync
    + Serialize
    + DeserializeOwned
    + 'static
{
    const ZERO: Self;
    const ONE: Self;
    /// Rounds an `f64` to this type.
    fn from_f64(x: f64) -> Self;
    fn to_f64(self) -> f64;
    fn sqrt(self) -> Self;
    fn tanh(self) -> Self;
}

macro_rules! impl_float {
    ($t:ty) => {
        impl Float for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            #[inline(always)]
            fn from_f64(x: f64) -> Self {
                x as $t
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline(always)]
            fn tanh(self) -> Self {
                <$t>::tanh(self)
            }
        }
    };
}
impl_float!(f32);
impl_float!(f64);

/// Whether a normalization layer uses batch statistics (`Train`) or its running averages
/// (`Eval`). Layers without statistics behave the same in both.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
pub enum Mode {
    #[default]
    Train,
    Eval,
}

/// A differentiable layer acting on batches (rows = samples), named as in PyTorch and
/// candle; [`Layer`] is the enum of the concrete layers.
///
/// The `*_into` methods write into a caller-owned matrix, resized only when its shape
/// changes, so a network that keeps one output and one gradient matrix per layer runs an
/// update without allocating; [`Module::forward`] and [`Module::backward`] are the same
/// passes returning fresh matrices.
pub trait Module<T: Float> {
    /// Forward pass that keeps what [`Module::backward_into`] needs, writing y into `out`
    /// (every element overwritten).
    ///
    /// In [`Mode::Train`] normalization layers use (and update the running averages from)
    /// batch statistics; in [`Mode::Eval`] they use their running averages, and backward
    /// then treats those as constants (e.g. the actor loss through a critic in eval mode).
    fn forward_into(&mut self, x: MatRef<'_, T>, mode: Mode, out: &mut Mat<T>);

    /// Inference-only forward pass in eval mode into `out`: no cache, no state change.
    fn forward_eval_into(&self, x: MatRef<'_, T>, out: &mut Mat<T>);

    /// [`Module::forward_eval_into`] into a new matrix.
    fn forward_eval(&self, x: MatRef<'_, T>) -> Mat<T> {
        let mut out = Mat::new();
        self.forward_eval_into(x, &mut out);
        out
    }

    /// Given dL/dy for the output of the last forward, writes dL/dx into `grad_in` (every
    /// element overwritten) and adds dL/dθ to the parameter gradients.
    fn backward_into(&mut self, grad_out: MatRef<'_, T>, grad_in: &mut Mat<T>);

    /// [`Module::forward_into`] into a new matrix.
    fn forward(&mut self, x: MatRef<'_, T>, mode: Mode) -> Mat<T> {
        let mut out = Mat::new();
        self.forward_into(x, mode, &mut out);
        out
    }

    /// [`Module::backward_into`] into a new matrix: returns dL/dx.
    fn backward(&mut self, grad_out: MatRef<'_, T>) -> Mat<T> {
        let mut grad_in = Mat::new();
        self.backward_into(grad_out, &mut grad_in);
        grad_in
    }

    /// `forward(x, Mode::Train)`.
    fn forward_train(&mut self, x: MatRef<'_, T>) -> Mat<T> {
        self.forward(x, Mode::Train)
    }

    /// All trainable parameters as one flat slice (layout documented on each layer).
    fn params(&self) -> &[T] {
        &[]
    }
    fn params_mut(&mut self) -> &mut [T] {
        &mut []
    }
    /// Accumulated gradients, same layout as [`Module::params`].
    fn grads(&self) -> &[T] {
        &[]
    }
    /// Parameters (mutable) and gradients together, for an optimizer step.
    fn params_and_grads_mut(&mut self) -> (&mut [T], &[T]) {
        (&mut [], &[])
    }
    /// Sets the accumulated gradients to zero.
    fn zero_grad(&mut self) {}

    /// Non-trainable state that checkpoints and target networks copy (running means and
    /// variances), as one flat slice.
    fn buffers(&self) -> &[T] {
        &[]
    }
    fn buffers_mut(&mut self) -> &mut [T] {
        &mut []
    }
}

/// An owned copy of `x`. (faer's `Mat::clone` / `to_owned` copy element by element, ~30×
/// slower than `copy_from` on a 512 × 256 batch.)
pub(crate) fn copy_of<T: Float>(x: MatRef<'_, T>) -> Mat<T> {
    let mut out = Mat::zeros(x.nrows(), x.ncols());
    out.copy_from(x);
    out
}

/// Copies `src` into `dst` (see [`reshape`] for how `dst` is resized).
pub(crate) fn store<T: Float>(dst: &mut Mat<T>, src: MatRef<'_, T>) {
    reshape(dst, src.nrows(), src.ncols());
    dst.copy_from(src);
}

/// Makes `dst` an `nrows × ncols` matrix whose contents the caller overwrites.
///
/// A buffer that alternates between shapes (a CrossNorm critic's layers see 2N rows in
/// the critic step and N rows in the actor step) keeps its allocation: shrinking only
/// changes the dimensions, growing within the capacity writes zeros into the new
/// elements only. Reallocating a zeroed matrix at every change of shape cost about 8 %
/// of a td3-crossnorm update in `memset` and page faults. Every caller overwrites the
/// whole matrix, so the values it held before never reach a result.
pub(crate) fn reshape<T: Float>(dst: &mut Mat<T>, nrows: usize, ncols: usize) {
    if dst.shape() != (nrows, ncols) {
        dst.resize_with(nrows, ncols, |_, _| T::ZERO);
    }
}

/// Independent partial sums in the reductions below: a single running sum is one long
/// dependency chain that the compiler may not reorder (floating-point addition is not
/// associative); eight of them vectorize.
const LANES: usize = 8;

/// Σᵢ f(xᵢ, yᵢ) over equally long slices, with [`LANES`] partial sums.
#[inline(always)]
fn reduce2<T: Float>(x: &[T], y: &[T], f: impl Fn(T, T) -> T) -> T {
    assert_eq!(x.len(), y.len());
    let mut acc = [T::ZERO; LANES];
    let (xc, yc) = (x.chunks_exact(LANES), y.chunks_exact(LANES));
    let tail = xc
        .remainder()
        .iter()
        .zip(yc.remainder())
        .fold(T::ZERO, |a, (&u, &v)| a + f(u, v));
    for (xs, ys) in xc.zip(yc) {
        for k in 0..LANES {
            acc[k] += f(xs[k], ys[k]);
        }
    }
    acc.iter().fold(tail, |a, &v| a + v)
}

/// Σᵢ xᵢ.
#[inline(always)]
pub(crate) fn sum<T: Float>(x: &[T]) -> T {
    reduce2(x, x, |u, _| u)
}

/// Σᵢ xᵢ yᵢ.
#[inline(always)]
pub(crate) fn dot<T: Float>(x: &[T], y: &[T]) -> T {
    reduce2(x, y, |u, v| u * v)
}

/// Σᵢ (xᵢ − c)².
#[inline(always)]
pub(crate) fn sum_sq_dev<T: Float>(x: &[T], c: T) -> T {
    reduce2(x, x, |u, _| (u - c) * (u - c))
}

#[track_caller]
pub(crate) fn assert_features(layer: &str, expected: usize, got: usize) {
    assert!(
        expected == got,
        "{layer}: input has {got} feature columns, the layer was built for {expected}"
    );
}
