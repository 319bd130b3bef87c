//! Fully connected layer y = x·W + 1·bᵀ.

use super::{assert_features, reshape, store, Float, Mode, Module};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use serde::{Deserialize, Serialize};

/// From this many outputs a 1-row forward runs as the transposed product (see
/// `Linear::affine_one_row`); measured bit-identical from 48 outputs on for inputs
/// 17 to 1024 wide, 64 keeps a margin.
const ONE_ROW_TRANSPOSED_MIN_OUT: usize = 64;

/// `Linear(in, out)`: y = x·W + 1·bᵀ for a batch x of shape N × in.
///
/// Parameter layout ([`Module::params`]): `[W, b]` where W is the in × out matrix stored
/// column-major — the same bytes as PyTorch's `weight` (out × in, row-major), so the flat
/// slice equals `torch.cat([weight.flatten(), bias])` — followed by the `out` biases.
///
/// Backward, with G = dL/dy:  dL/dx = G·Wᵀ,  dL/dW += xᵀ·G,  dL/db += Gᵀ·1.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
pub struct Linear<T> {
    in_features: usize,
    out_features: usize,
    params: Vec<T>,
    grads: Vec<T>,
    #[serde(skip)]
    input: Cache<T>,
}

#[derive(Clone, Debug)]
struct Cache<T>(Mat<T>);
impl<T> Default for Cache<T> {
    fn default() -> Self {
        Self(Mat::new())
    }
}

impl<T: Float> Linear<T> {
    /// PyTorch's default initialization (`kaiming_uniform_(a = √5)` for the weight, which
    /// is U(−1/√in, 1/√in), and U(−1/√in, 1/√in) for the bias), drawn from `rng` in the
    /// order W (row-major out × in, i.e. our flat order), then b.
    pub fn new(in_features: usize, out_features: usize, rng: &mut impl rand::Rng) -> Self {
        assert!(
            in_features > 0 && out_features > 0,
            "Linear needs in, out > 0"
        );
        let bound = 1.0 / (in_features as f64).sqrt();
        let len = in_features * out_features + out_features;
        let params = (0..len)
            .map(|_| T::from_f64(rng.random_range(-bound..bound)))
            .collect();
        Self::from_params(in_features, out_features, params)
    }

    /// A layer with the given flat parameters `[W, b]` (layout as on [`Linear`]).
    #[track_caller]
    pub fn from_params(in_features: usize, out_features: usize, params: Vec<T>) -> Self {
        assert!(
            params.len() == in_features * out_features + out_features,
            "Linear({in_features}, {out_features}) needs {} parameters, got {}",
            in_features * out_features + out_features,
            params.len()
        );
        Self {
            in_features,
            out_features,
            grads: vec![T::ZERO; params.len()],
            params,
            input: Cache::default(),
        }
    }

    pub fn in_features(&self) -> usize {
        self.in_features
    }
    pub fn out_features(&self) -> usize {
        self.out_features
    }

    /// W as an in × out matrix.
    pub fn weight(&self) -> MatRef<'_, T> {
        MatRef::from_column_major_slice(
            &self.params[..self.in_features * self.out_features],
            self.in_features,
            self.out_features,
        )
    }

    pub fn bias(&self) -> &[T] {
        &self.params[self.in_features * self.out_features..]
    }

    /// y = x·W + 1·bᵀ into `out`: the bias is written first and the GEMM adds x·W to it
    /// (one pass over y, no zero fill).
    pub(crate) fn affine_into(&self, x: MatRef<'_, T>, out: &mut Mat<T>) {
        assert_features("Linear", self.in_features, x.ncols());
        if x.nrows() == 1 && self.out_features >= ONE_ROW_TRANSPOSED_MIN_OUT {
            self.affine_one_row(x, out);
            return;
        }
        reshape(out, x.nrows(), self.out_features);
        for (j, &b) in self.bias().iter().enumerate() {
            out.col_as_slice_mut(j).fill(b);
        }
        matmul(out.as_mut(), Accum::Add, x, self.weight(), T::ONE, Par::Seq);
    }

    /// One row (an action for one observation): yᵀ = Wᵀ·xᵀ + b as a column.
    ///
    /// faer runs a 1 × in by in × out product through a GEMM microkernel of which one
    /// row of 16 is used (≈ 250 µs for a 400 × 300 layer); the transposed product, out × 1,
    /// fills its rows (≈ 60 µs). Both sum each output over the inputs in the same order, so
    /// the bits are those of the 1-row product: `one_row_path_has_the_bits_of_the_row_product`
    /// checks it at the networks' shapes. Below [`ONE_ROW_TRANSPOSED_MIN_OUT`] outputs
    /// (the actor's last layer) faer takes other kernels whose sums differ, so those stay on
    /// the row product; they cost ≈ 2 µs.
    fn affine_one_row(&self, x: MatRef<'_, T>, out: &mut Mat<T>) {
        let mut column = Mat::from_fn(self.out_features, 1, |i, _| self.bias()[i]);
        matmul(
            column.as_mut(),
            Accum::Add,
            self.weight().transpose(),
            x.transpose(),
            T::ONE,
            Par::Seq,
        );
        reshape(out, 1, self.out_features);
        for j in 0..self.out_features {
            out[(0, j)] = column[(j, 0)];
        }
    }

    /// Backward given the input `x` of the forward pass (so a network that keeps its
    /// activations need not have the layer copy them): dL/dW += xᵀ·G, dL/db += Gᵀ·1,
    /// and dL/dx = G·Wᵀ into `grad_in` if given (the first layer of a network whose input
    /// needs no gradient skips that GEMM).
    pub(crate) fn backward_from(
        &mut self,
        x: MatRef<'_, T>,
        grad_out: MatRef<'_, T>,
        grad_in: Option<&mut Mat<T>>,
    ) {
        assert!(
            grad_out.shape() == (x.nrows(), self.out_features),
            "Linear::backward: grad_out is {:?}, expected {:?} (call forward first)",
            grad_out.shape(),
            (x.nrows(), self.out_features)
        );
        let (n_in, n_out) = (self.in_features, self.out_features);
        let (grad_w, grad_b) = self.grads.split_at_mut(n_in * n_out);
        let grad_w = MatMut::from_column_major_slice_mut(grad_w, n_in, n_out);
        matmul(
            grad_w,
            Accum::Add,
            x.transpose(),
            grad_out,
            T::ONE,
            Par::Seq,
        );
        for (j, gb) in grad_b.iter_mut().enumerate() {
            *gb += super::sum(super::col(grad_out, j));
        }
        if let Some(grad_in) = grad_in {
            reshape(grad_in, x.nrows(), n_in);
            matmul(
                grad_in.as_mut(),
                Accum::Replace,
                grad_out,
                self.weight().transpose(),
                T::ONE,
                Par::Seq,
            );
        }
    }
}

impl<T: Float> Module<T> for Linear<T> {
    fn forward_into(&mut self, x: MatRef<'_, T>, _mode: Mode, out: &mut Mat<T>) {
        self.affine_into(x, out);
        store(&mut self.input.0, x);
    }

    fn forward_eval_into(&self, x: MatRef<'_, T>, out: &mut Mat<T>) {
        self.affine_into(x, out);
    }

    fn backward_into(&mut self, grad_out: MatRef<'_, T>, grad_in: &mut Mat<T>) {
        let input = std::mem::take(&mut self.input);
        self.backward_from(input.0.as_ref(), grad_out, Some(grad_in));
        self.input = input;
    }

    param_accessors!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn forward_is_x_w_plus_b_in_pytorch_layout() {
        // PyTorch weight [[1, 2, 3], [4, 5, 6]] (out = 2, in = 3), bias [10, 20].
        let layer = Linear::<f64>::from_params(3, 2, vec![1., 2., 3., 4., 5., 6., 10., 20.]);
        let x = faer::mat![[1.0, 0.0, -1.0], [0.5, 1.0, 2.0]];
        let y = layer.forward_eval(x.as_ref());
        // Row 0: [1 − 3 + 10, 4 − 6 + 20]; row 1: [0.5 + 2 + 6 + 10, 2 + 5 + 12 + 20].
        assert_eq!(y, faer::mat![[8.0, 18.0], [18.5, 39.0]]);
    }

    #[test]
    fn init_is_within_pytorch_bound() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let layer = Linear::<f32>::new(16, 8, &mut rng);
        let bound = 0.25;
        assert!(layer.params().iter().all(|w| w.abs() <= bound));
        let spread = layer.params().iter().fold(0.0f32, |m, w| m.max(w.abs()));
        assert!(
            spread > 0.2,
            "weights should fill U(−1/4, 1/4), max |w| = {spread}"
        );
    }

    /// The 1-row forward (an actor choosing one action) runs as the transposed product;
    /// it must give the bits of faer's 1-row product, which every committed training run
    /// used. Inputs of the envs' observation widths and the networks' hidden widths,
    /// outputs of the hidden widths; a third of the inputs are exact zeros (ReLU). f32 is
    /// the trainer's type; f64 is checked too, since the path serves both.
    fn check_one_row_bits<T: Float>(bits: impl Fn(T) -> u64) {
        use rand::Rng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for k in [11, 17, 27, 48, 64, 105, 256, 300, 348, 400] {
            for n in [64, 256, 300, 400] {
                let layer = Linear::<T>::new(k, n, &mut rng);
                for _ in 0..20 {
                    let x = Mat::<T>::from_fn(1, k, |_, _| {
                        if rng.random_bool(0.3) {
                            T::ZERO
                        } else {
                            T::from_f64(rng.random_range(-3.0..3.0))
                        }
                    });
                    let fast = layer.forward_eval(x.as_ref());
                    let mut row = Mat::from_fn(1, n, |_, j| layer.bias()[j]);
                    matmul(
                        row.as_mut(),
                        Accum::Add,
                        x.as_ref(),
                        layer.weight(),
                        T::ONE,
                        Par::Seq,
                    );
                    for j in 0..n {
                        assert_eq!(
                            bits(fast[(0, j)]),
                            bits(row[(0, j)]),
                            "Linear({k}, {n}), output {j}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn one_row_path_has_the_bits_of_the_row_product() {
        check_one_row_bits::<f32>(|v| v.to_bits() as u64);
        check_one_row_bits::<f64>(|v| v.to_bits());
    }
}
