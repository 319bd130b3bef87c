//! Element-wise activations.

use super::{col, reshape, store, Float, Mode, Module};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug)]
struct Cache<T>(Mat<T>);
impl<T> Default for Cache<T> {
    fn default() -> Self {
        Self(Mat::new())
    }
}

/// Applies `f` element-wise to `x`, writing into `out` (resized as needed).
fn map_into<T: Float>(x: MatRef<'_, T>, out: &mut Mat<T>, f: impl Fn(T) -> T) {
    reshape(out, x.nrows(), x.ncols());
    for j in 0..x.ncols() {
        for (o, &v) in out.col_as_slice_mut(j).iter_mut().zip(col(x, j)) {
            *o = f(v);
        }
    }
}

/// dL/dx = dL/dy ⊙ f'(y) into `grad_in`, with f' expressed through the cached output y.
fn backward_through<T: Float>(
    y: &Mat<T>,
    grad_out: MatRef<'_, T>,
    grad_in: &mut Mat<T>,
    df: impl Fn(T) -> T,
) {
    assert!(
        grad_out.shape() == y.shape(),
        "activation backward: grad_out is {:?}, the last forward output was {:?}",
        grad_out.shape(),
        y.shape()
    );
    reshape(grad_in, y.nrows(), y.ncols());
    for j in 0..y.ncols() {
        let g = col(grad_out, j);
        for ((gi, &yv), &gv) in grad_in
            .col_as_slice_mut(j)
            .iter_mut()
            .zip(y.col_as_slice(j))
            .zip(g)
        {
            *gi = gv * df(yv);
        }
    }
}

#[inline(always)]
fn relu<T: Float>(v: T) -> T {
    if v > T::ZERO {
        v
    } else {
        T::ZERO
    }
}

/// ReLU's derivative through its output: 1 where y > 0, else 0.
#[inline(always)]
fn relu_slope<T: Float>(y: T) -> T {
    if y > T::ZERO {
        T::ONE
    } else {
        T::ZERO
    }
}

/// y ← max(y, 0) in place: a ReLU fused after the Linear layer that wrote y (an
/// [`crate::nn::Mlp`] runs Linear + ReLU so, with one buffer for both).
pub(crate) fn relu_in_place<T: Float>(y: &mut Mat<T>) {
    super::widest_simd(
        #[inline(always)]
        || {
            for j in 0..y.ncols() {
                y.col_as_slice_mut(j).iter_mut().for_each(|v| *v = relu(*v));
            }
        },
    )
}

/// g ← g ⊙ 1[y > 0] in place: the backward of [`relu_in_place`] from its output y. The
/// product (not a select) keeps the bits of [`Relu::backward`], signed zeros included.
pub(crate) fn relu_backward_in_place<T: Float>(y: MatRef<'_, T>, g: &mut Mat<T>) {
    assert!(g.shape() == y.shape(), "ReLU backward: shapes differ");
    super::widest_simd(
        #[inline(always)]
        || {
            for j in 0..y.ncols() {
                for (gv, &yv) in g.col_as_slice_mut(j).iter_mut().zip(col(y, j)) {
                    *gv *= relu_slope(yv);
                }
            }
        },
    )
}

/// ReLU: y = max(x, 0); dy/dx = 1 where y > 0, else 0 (0 at x = 0, as in PyTorch).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Relu<T> {
    #[serde(skip)]
    output: Cache<T>,
}

impl<T: Float> Relu<T> {
    pub fn new() -> Self {
        Self {
            output: Cache::default(),
        }
    }
}

impl<T: Float> Module<T> for Relu<T> {
    fn forward_into(&mut self, x: MatRef<'_, T>, _mode: Mode, out: &mut Mat<T>) {
        map_into(x, out, relu);
        store(&mut self.output.0, out.as_ref());
    }
    fn forward_eval_into(&self, x: MatRef<'_, T>, out: &mut Mat<T>) {
        map_into(x, out, relu);
    }
    fn backward_into(&mut self, grad_out: MatRef<'_, T>, grad_in: &mut Mat<T>) {
        backward_through(&self.output.0, grad_out, grad_in, relu_slope)
    }
}

/// Tanh: y = tanh(x); dy/dx = 1 − y².
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Tanh<T> {
    #[serde(skip)]
    output: Cache<T>,
}

impl<T: Float> Tanh<T> {
    pub fn new() -> Self {
        Self {
            output: Cache::default(),
        }
    }
}

impl<T: Float> Module<T> for Tanh<T> {
    fn forward_into(&mut self, x: MatRef<'_, T>, _mode: Mode, out: &mut Mat<T>) {
        map_into(x, out, T::tanh);
        store(&mut self.output.0, out.as_ref());
    }
    fn forward_eval_into(&self, x: MatRef<'_, T>, out: &mut Mat<T>) {
        map_into(x, out, T::tanh);
    }
    fn backward_into(&mut self, grad_out: MatRef<'_, T>, grad_in: &mut Mat<T>) {
        backward_through(&self.output.0, grad_out, grad_in, |y| T::ONE - y * y)
    }
}
