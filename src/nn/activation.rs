//! Element-wise activations.

use super::{col, copy_of, reshape, Float, Layer, Mode};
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

/// dL/dx = dL/dy ⊙ f'(y), with f' expressed through the cached output y.
fn backward_through<T: Float>(y: &Mat<T>, grad_out: MatRef<'_, T>, df: impl Fn(T) -> T) -> Mat<T> {
    assert!(
        grad_out.shape() == y.shape(),
        "activation backward: grad_out is {:?}, the last forward output was {:?}",
        grad_out.shape(),
        y.shape()
    );
    let mut grad_in = Mat::zeros(y.nrows(), y.ncols());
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
    grad_in
}

fn relu<T: Float>(v: T) -> T {
    if v > T::ZERO {
        v
    } else {
        T::ZERO
    }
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

impl<T: Float> Layer<T> for Relu<T> {
    fn forward(&mut self, x: MatRef<'_, T>, _mode: Mode) -> Mat<T> {
        map_into(x, &mut self.output.0, relu);
        copy_of(self.output.0.as_ref())
    }
    fn forward_eval(&self, x: MatRef<'_, T>) -> Mat<T> {
        let mut y = Mat::new();
        map_into(x, &mut y, relu);
        y
    }
    fn backward(&mut self, grad_out: MatRef<'_, T>) -> Mat<T> {
        backward_through(&self.output.0, grad_out, |y| {
            if y > T::ZERO {
                T::ONE
            } else {
                T::ZERO
            }
        })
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

impl<T: Float> Layer<T> for Tanh<T> {
    fn forward(&mut self, x: MatRef<'_, T>, _mode: Mode) -> Mat<T> {
        map_into(x, &mut self.output.0, T::tanh);
        copy_of(self.output.0.as_ref())
    }
    fn forward_eval(&self, x: MatRef<'_, T>) -> Mat<T> {
        let mut y = Mat::new();
        map_into(x, &mut y, T::tanh);
        y
    }
    fn backward(&mut self, grad_out: MatRef<'_, T>) -> Mat<T> {
        backward_through(&self.output.0, grad_out, |y| T::ONE - y * y)
    }
}
