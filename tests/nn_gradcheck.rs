//! Every backward pass against central finite differences in f64, plus CrossNorm
//! identities (α = ½ is BatchNorm on the concatenated batch) and a hand-worked example of
//! the paper's Algorithm 1.
//!
//! Loss: L = Σ w ⊙ y for a fixed random w, so dL/dy = w. Central differences
//! (L(θ + h) − L(θ − h))/2h with h = 1e-5 have truncation error O(h²·L''') ≈ 1e-10 and
//! round-off O(ε·|L|/h) ≈ 1e-10 here; the tolerance is 1e-6 relative to the largest
//! analytic gradient entry (at least 1).

use crossnorm::nn::{
    BatchNorm1d, BatchNormConfig, CrossNorm, CrossNormConfig, Layer, LayerNorm, LayerNormConfig,
    Linear, Mlp, Mode, Module, Relu, RenormConfig, Tanh,
};
use faer::{Mat, MatRef};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const H: f64 = 1e-5;
const REL_TOL: f64 = 1e-6;

fn randn(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Mat<f64> {
    Mat::from_fn(rows, cols, |_, _| StandardNormal.sample(rng))
}

/// Entries pushed away from 0 by at least 0.1, so ReLU's kink is never crossed by ±h.
fn randn_off_zero(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Mat<f64> {
    randn(rows, cols, rng).map_values(|v| v + 0.1 * v.signum())
}

trait MapValues {
    fn map_values(self, f: impl Fn(f64) -> f64) -> Mat<f64>;
}
impl MapValues for Mat<f64> {
    fn map_values(self, f: impl Fn(f64) -> f64) -> Mat<f64> {
        Mat::from_fn(self.nrows(), self.ncols(), |i, j| f(self[(i, j)]))
    }
}

fn dot(w: &Mat<f64>, y: &Mat<f64>) -> f64 {
    assert_eq!(w.shape(), y.shape());
    let mut s = 0.0;
    for j in 0..w.ncols() {
        for i in 0..w.nrows() {
            s += w[(i, j)] * y[(i, j)];
        }
    }
    s
}

/// What the checker needs from a layer or a network: a pure train-mode function of x and
/// of the flat parameters (evaluated on clones, so running statistics never leak between
/// evaluations), and its backward.
trait Model: Clone {
    fn run(&mut self, x: MatRef<'_, f64>) -> Mat<f64>;
    fn back(&mut self, g: MatRef<'_, f64>) -> Mat<f64>;
    fn params(&self) -> Vec<f64>;
    fn set_param(&mut self, k: usize, value: f64);
    fn grads(&self) -> Vec<f64>;
}

#[derive(Clone)]
struct InMode<L>(L, Mode);

impl<L: Module<f64> + Clone> Model for InMode<L> {
    fn run(&mut self, x: MatRef<'_, f64>) -> Mat<f64> {
        self.0.forward(x, self.1)
    }
    fn back(&mut self, g: MatRef<'_, f64>) -> Mat<f64> {
        self.0.backward(g)
    }
    fn params(&self) -> Vec<f64> {
        self.0.params().to_vec()
    }
    fn set_param(&mut self, k: usize, value: f64) {
        self.0.params_mut()[k] = value;
    }
    fn grads(&self) -> Vec<f64> {
        self.0.grads().to_vec()
    }
}

impl Model for Mlp<f64> {
    fn run(&mut self, x: MatRef<'_, f64>) -> Mat<f64> {
        self.forward_train(x)
    }
    fn back(&mut self, g: MatRef<'_, f64>) -> Mat<f64> {
        self.backward(g)
    }
    fn params(&self) -> Vec<f64> {
        Mlp::params(self).flatten().copied().collect()
    }
    fn set_param(&mut self, mut k: usize, value: f64) {
        for layer in self.layers_mut() {
            let p = layer.params_mut();
            if k < p.len() {
                p[k] = value;
                return;
            }
            k -= p.len();
        }
        panic!("parameter index out of range");
    }
    fn grads(&self) -> Vec<f64> {
        self.layers()
            .iter()
            .flat_map(|l| l.grads().to_vec())
            .collect()
    }
}

fn assert_close(what: &str, analytic: &[f64], numeric: &[f64]) {
    assert_eq!(analytic.len(), numeric.len(), "{what}: lengths differ");
    let scale = analytic.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for (k, (a, n)) in analytic.iter().zip(numeric).enumerate() {
        assert!(
            (a - n).abs() <= REL_TOL * scale,
            "{what}[{k}]: analytic {a:.12e} vs finite difference {n:.12e} (scale {scale:.3e})"
        );
    }
}

/// Checks dL/dx and dL/dθ of `model` at `x` against central differences.
fn gradcheck(name: &str, model: &impl Model, x: &Mat<f64>, rng: &mut ChaCha8Rng) {
    let y = model.clone().run(x.as_ref());
    let w = randn(y.nrows(), y.ncols(), rng);
    let loss_at_x = |x: &Mat<f64>| dot(&w, &model.clone().run(x.as_ref()));

    let mut analytic = model.clone();
    analytic.run(x.as_ref());
    let grad_x = analytic.back(w.as_ref());
    // Accumulated into zero-initialized gradients of a fresh layer.
    let grad_params = analytic.grads();

    let (rows, cols) = x.shape();
    let mut numeric_x = Vec::with_capacity(rows * cols);
    let mut analytic_x = Vec::with_capacity(rows * cols);
    for j in 0..cols {
        for i in 0..rows {
            let (mut plus, mut minus) = (x.clone(), x.clone());
            plus[(i, j)] += H;
            minus[(i, j)] -= H;
            numeric_x.push((loss_at_x(&plus) - loss_at_x(&minus)) / (2.0 * H));
            analytic_x.push(grad_x[(i, j)]);
        }
    }
    assert_close(&format!("{name}: dL/dx"), &analytic_x, &numeric_x);

    let params = model.params();
    let numeric_params: Vec<f64> = (0..params.len())
        .map(|k| {
            let loss_with = |value: f64| {
                let mut m = model.clone();
                m.set_param(k, value);
                dot(&w, &m.run(x.as_ref()))
            };
            (loss_with(params[k] + H) - loss_with(params[k] - H)) / (2.0 * H)
        })
        .collect();
    assert_close(&format!("{name}: dL/dθ"), &grad_params, &numeric_params);
}

/// Random affine parameters so γ ≠ 1, b ≠ 0 in the checks.
fn randomize_params<L: Module<f64>>(mut layer: L, rng: &mut ChaCha8Rng) -> L {
    for p in layer.params_mut() {
        *p = 1.0 + 0.5 * Distribution::<f64>::sample(&StandardNormal, rng);
    }
    layer
}

/// A batch of 2N = 8 rows whose halves differ in mean and spread, as (s, a) and (s′, π(s′)).
fn concatenated_batch(features: usize, rng: &mut ChaCha8Rng) -> Mat<f64> {
    let off = randn(4, features, rng);
    let on = randn(4, features, rng);
    Mat::from_fn(8, features, |i, j| {
        if i < 4 {
            2.0 * off[(i, j)] + 1.0
        } else {
            0.5 * on[(i - 4, j)] - 0.7
        }
    })
}

#[test]
fn linear() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let layer = Linear::<f64>::new(4, 3, &mut rng);
    let x = randn(5, 4, &mut rng);
    gradcheck("Linear", &InMode(layer, Mode::Train), &x, &mut rng);
}

#[test]
fn activations() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let x = randn_off_zero(6, 3, &mut rng);
    gradcheck(
        "ReLU",
        &InMode(Relu::<f64>::new(), Mode::Train),
        &x,
        &mut rng,
    );
    gradcheck(
        "Tanh",
        &InMode(Tanh::<f64>::new(), Mode::Train),
        &x,
        &mut rng,
    );
}

#[test]
fn batchnorm_train_and_eval() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let x = randn(7, 3, &mut rng).map_values(|v| 3.0 * v + 1.0);
    for affine in [true, false] {
        let config = BatchNormConfig {
            affine,
            ..BatchNormConfig::default()
        };
        let mut layer = randomize_params(BatchNorm1d::<f64>::new(3, config), &mut rng);
        gradcheck(
            &format!("BatchNorm1d affine={affine} train"),
            &InMode(layer.clone(), Mode::Train),
            &x,
            &mut rng,
        );
        layer.forward_train(randn(7, 3, &mut rng).as_ref()); // non-trivial running stats
        gradcheck(
            &format!("BatchNorm1d affine={affine} eval"),
            &InMode(layer, Mode::Eval),
            &x,
            &mut rng,
        );
    }
}

#[test]
fn layernorm() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let x = randn(5, 6, &mut rng).map_values(|v| 2.0 * v - 0.5);
    for elementwise_affine in [true, false] {
        let layer = randomize_params(
            LayerNorm::<f64>::new(
                6,
                LayerNormConfig {
                    elementwise_affine,
                    ..LayerNormConfig::default()
                },
            ),
            &mut rng,
        );
        gradcheck(
            &format!("LayerNorm affine={elementwise_affine}"),
            &InMode(layer, Mode::Train),
            &x,
            &mut rng,
        );
    }
}

fn crossnorm(config: CrossNormConfig, rng: &mut ChaCha8Rng) -> CrossNorm<f64> {
    randomize_params(CrossNorm::new(3, config), rng)
}

#[test]
fn crossnorm_alpha_beta_mean_only_affine_off() {
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let x = concatenated_batch(3, &mut rng);
    let cases = [
        (
            "α = 0.3",
            CrossNormConfig {
                alpha: 0.3,
                ..CrossNormConfig::default()
            },
        ),
        (
            "α = 1",
            CrossNormConfig {
                alpha: 1.0,
                ..CrossNormConfig::default()
            },
        ),
        (
            "β-form α = 0.7, β = 0.1",
            CrossNormConfig {
                alpha: 0.7,
                beta: Some(0.1),
                ..CrossNormConfig::default()
            },
        ),
        (
            "mean-only α = 0.8",
            CrossNormConfig {
                alpha: 0.8,
                mean_only: true,
                ..CrossNormConfig::default()
            },
        ),
        (
            "affine off α = 0.2",
            CrossNormConfig {
                alpha: 0.2,
                affine: false,
                ..CrossNormConfig::default()
            },
        ),
    ];
    for (name, config) in cases {
        let layer = crossnorm(config, &mut rng);
        gradcheck(
            &format!("CrossNorm {name} train"),
            &InMode(layer.clone(), Mode::Train),
            &x,
            &mut rng,
        );
        let mut trained = layer;
        trained.forward_train(concatenated_batch(3, &mut rng).as_ref());
        gradcheck(
            &format!("CrossNorm {name} eval"),
            &InMode(trained, Mode::Eval),
            &x,
            &mut rng,
        );
    }
}

fn renorm_config() -> CrossNormConfig {
    CrossNormConfig {
        alpha: 0.4,
        renorm: Some(RenormConfig {
            start: 0,
            ..RenormConfig::default()
        }),
        ..CrossNormConfig::crossq()
    }
}

/// Sets the running averages of a 3-feature layer.
fn set_running(layer: &mut CrossNorm<f64>, mean: [f64; 3], var: [f64; 3]) {
    let buffers = layer.buffers_mut();
    buffers[..3].copy_from_slice(&mean);
    buffers[3..].copy_from_slice(&var);
}

#[test]
fn crossnorm_renorm_with_clipped_r_and_d_matches_finite_differences() {
    // With r and d at their clip bounds they are locally constant in x, so the
    // stop-gradient backward is the exact derivative. Running std √(1e-6 + 1e-3) ≈ 0.03
    // ≪ batch std, so r = r_max; running means ±2 away from μ_α give d = ∓d_max.
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let x = concatenated_batch(3, &mut rng);
    let mut layer = crossnorm(renorm_config(), &mut rng);
    let mu_alpha: Vec<f64> = (0..3)
        .map(|j| {
            let half = |r: std::ops::Range<usize>| r.map(|i| x[(i, j)]).sum::<f64>() / 4.0;
            0.4 * half(0..4) + 0.6 * half(4..8)
        })
        .collect();
    set_running(
        &mut layer,
        [mu_alpha[0] - 2.0, mu_alpha[1] + 2.0, mu_alpha[2] - 2.0],
        [1e-6; 3],
    );
    assert!(layer.renorm_active());
    gradcheck(
        "CrossNorm renorm clipped",
        &InMode(layer, Mode::Train),
        &x,
        &mut rng,
    );
}

#[test]
fn crossnorm_renorm_unclipped_scales_the_plain_gradient_by_r() {
    // y = γ (r z + d) + b with r, d constants: dL/dx = r · (dL/dx without renorm), and
    // dL/dγ, dL/db are exact derivatives (r, d do not depend on γ, b).
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let x = concatenated_batch(3, &mut rng);
    let mut renorm = crossnorm(renorm_config(), &mut rng);
    let (running_mean, running_var) = ([0.2, -0.1, 0.3], [1.5, 0.8, 2.0]);
    set_running(&mut renorm, running_mean, running_var);
    let mut plain = CrossNorm::<f64>::new(
        3,
        CrossNormConfig {
            renorm: None,
            ..renorm_config()
        },
    );
    plain.params_mut().copy_from_slice(renorm.params());

    let w = randn(8, 3, &mut rng);
    let y = renorm.clone().forward_train(x.as_ref());
    let mut r_layer = renorm.clone();
    r_layer.forward_train(x.as_ref());
    let grad_renorm = r_layer.backward(w.as_ref());
    plain.forward_train(x.as_ref());
    let grad_plain = plain.backward(w.as_ref());

    let eps = renorm.config().eps;
    for j in 0..3 {
        let column: Vec<f64> = (0..8).map(|i| x[(i, j)]).collect();
        let joint = column.iter().sum::<f64>() / 8.0;
        let var = column
            .iter()
            .map(|v| (v - joint) * (v - joint))
            .sum::<f64>()
            / 8.0;
        let r = ((var + eps).sqrt() / (running_var[j] + eps).sqrt()).clamp(1.0 / 3.0, 3.0);
        assert!(
            r > 1.0 / 3.0 && r < 3.0,
            "feature {j}: r = {r} should be unclipped"
        );
        for i in 0..8 {
            let expected = r * grad_plain[(i, j)];
            assert!((grad_renorm[(i, j)] - expected).abs() <= 1e-12 * (1.0 + expected.abs()));
        }
    }
    assert!(dot(&w, &y).is_finite());
    // Parameter gradients by finite differences on γ, b (x fixed).
    for (k, (&param, &analytic)) in renorm.params().iter().zip(r_layer.grads()).enumerate() {
        let loss_with = |value: f64| {
            let mut m = renorm.clone();
            m.params_mut()[k] = value;
            dot(&w, &m.forward_train(x.as_ref()))
        };
        let numeric = (loss_with(param + H) - loss_with(param - H)) / (2.0 * H);
        assert!(
            (numeric - analytic).abs() <= REL_TOL * (1.0 + analytic.abs()),
            "θ[{k}]: {analytic} vs {numeric}"
        );
    }
}

#[test]
fn crossnorm_with_held_statistics_from_a_larger_batch() {
    // Statistics from a 16-row stats pass, training on an 8-row batch: the held
    // statistics (and renorm's r, d) are constants of the training pass.
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for config in [
        CrossNormConfig {
            alpha: 0.3,
            ..CrossNormConfig::default()
        },
        renorm_config(),
    ] {
        let mut layer = crossnorm(config, &mut rng);
        set_running(&mut layer, [0.1, 0.2, 0.3], [0.5, 1.0, 2.0]);
        let big = Mat::from_fn(16, 3, |i, j| {
            concatenated_batch(3, &mut rng)[(i % 8, j)] + 0.1 * i as f64
        });
        layer.forward_stats(big.as_ref());
        let x = concatenated_batch(3, &mut rng);
        gradcheck(
            "CrossNorm held statistics",
            &InMode(layer, Mode::Train),
            &x,
            &mut rng,
        );
    }
}

#[test]
fn crossnorm_critic_mlp() {
    use crossnorm::nn::{Activation, MlpConfig, Norm};
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let config = MlpConfig {
        sizes: vec![3, 6, 5, 2],
        activation: Activation::Relu,
        output_activation: None,
        norm: Some(Norm::CrossNorm(CrossNormConfig {
            alpha: 0.3,
            ..CrossNormConfig::default()
        })),
        norm_input: true,
    };
    let mut net = Mlp::<f64>::new(&config, &mut rng);
    for layer in net.layers_mut() {
        if let Layer::CrossNorm(cn) = layer {
            for p in cn.params_mut() {
                *p += 0.3 * Distribution::<f64>::sample(&StandardNormal, &mut rng);
            }
        }
    }
    let x = concatenated_batch(3, &mut rng);
    gradcheck("CrossNorm critic MLP", &net, &x, &mut rng);
}

#[test]
fn backward_accumulates_parameter_gradients() {
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let mut layer = Linear::<f64>::new(3, 2, &mut rng);
    let x = randn(4, 3, &mut rng);
    let g = randn(4, 2, &mut rng);
    layer.forward_train(x.as_ref());
    layer.backward(g.as_ref());
    let once = layer.grads().to_vec();
    layer.backward(g.as_ref());
    for (twice, once) in layer.grads().iter().zip(&once) {
        assert!((twice - 2.0 * once).abs() <= 1e-14 * (1.0 + once.abs()));
    }
    layer.zero_grad();
    assert!(layer.grads().iter().all(|&g| g == 0.0));
}

#[test]
fn crossnorm_at_one_half_is_batchnorm_on_the_concatenated_batch() {
    let mut rng = ChaCha8Rng::seed_from_u64(20);
    let mut bn = randomize_params(
        BatchNorm1d::<f64>::new(3, BatchNormConfig::default()),
        &mut rng,
    );
    let mut cn = CrossNorm::<f64>::new(3, CrossNormConfig::default());
    cn.params_mut().copy_from_slice(bn.params());
    for step in 0..3 {
        let x = concatenated_batch(3, &mut rng);
        let w = randn(8, 3, &mut rng);
        let (y_bn, y_cn) = (bn.forward_train(x.as_ref()), cn.forward_train(x.as_ref()));
        let (dx_bn, dx_cn) = (bn.backward(w.as_ref()), cn.backward(w.as_ref()));
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-13 * (1.0 + a.abs());
        for j in 0..3 {
            for i in 0..8 {
                assert!(close(y_bn[(i, j)], y_cn[(i, j)]), "step {step}: y[{i},{j}]");
                assert!(
                    close(dx_bn[(i, j)], dx_cn[(i, j)]),
                    "step {step}: dx[{i},{j}]"
                );
            }
        }
        for (a, b) in bn
            .grads()
            .iter()
            .zip(cn.grads())
            .chain(bn.buffers().iter().zip(cn.buffers()))
        {
            assert!(
                close(*a, *b),
                "step {step}: gradients or running statistics differ: {a} vs {b}"
            );
        }
        let x_eval = randn(5, 3, &mut rng);
        let (e_bn, e_cn) = (
            bn.forward_eval(x_eval.as_ref()),
            cn.forward_eval(x_eval.as_ref()),
        );
        for j in 0..3 {
            for i in 0..5 {
                assert!(
                    close(e_bn[(i, j)], e_cn[(i, j)]),
                    "step {step}: eval y[{i},{j}]"
                );
            }
        }
    }
}

/// Algorithm 1 by hand, one feature, N = 2: off = [1, 3], on = [5, 7], eps = 4 (so that
/// σ² + ε is a perfect square), momentum 0.1, no affine.
///
/// μ_off = 2, μ_on = 6, joint mean m = 4,
/// σ² = ((1−4)² + (3−4)² + (5−4)² + (7−4)²)/4 = 20/4 = 5, s = √(5 + 4) = 3.
/// * α = 0.75 (β = 0.25): μ_α = 1.5 + 1.5 = 3, y = (x − 3)/3 = [−2/3, 0, 2/3, 4/3];
///   running_mean = 0.9·0 + 0.1·3 = 0.3, running_var = 0.9·1 + 0.1·(20/3) = 1.5666…
/// * β-form α = 1, β = 1: μ = 2 + 6 = 8, y = (x − 8)/3 = [−7/3, −5/3, −1, −1/3].
/// * mean-only α = 0.75: y = x − 3 = [−2, 0, 2, 4]; with dL/dy = [1, 0, 0, 0],
///   dL/dxₖ = gₖ − cₖ Σg with c_off = 0.75/2, c_on = 0.25/2:
///   dL/dx = [1 − 0.375, −0.375, −0.125, −0.125] = [0.625, −0.375, −0.125, −0.125].
#[test]
fn crossnorm_algorithm_1_by_hand() {
    let x = faer::mat![[1.0], [3.0], [5.0], [7.0]];
    let base = CrossNormConfig {
        eps: 4.0,
        affine: false,
        ..CrossNormConfig::default()
    };
    let run = |config: CrossNormConfig| {
        let mut layer = CrossNorm::<f64>::new(1, config);
        let y = layer.forward_train(x.as_ref());
        (layer, (0..4).map(|i| y[(i, 0)]).collect::<Vec<f64>>())
    };
    let close = |got: &[f64], want: &[f64]| {
        assert!(
            got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-14),
            "{got:?} vs {want:?}"
        );
    };

    let (layer, y) = run(CrossNormConfig {
        alpha: 0.75,
        ..base
    });
    close(&y, &[-2.0 / 3.0, 0.0, 2.0 / 3.0, 4.0 / 3.0]);
    close(layer.running_mean(), &[0.3]);
    close(layer.running_var(), &[0.9 + 0.1 * 20.0 / 3.0]);

    let (_, y) = run(CrossNormConfig {
        alpha: 1.0,
        beta: Some(1.0),
        ..base
    });
    close(&y, &[-7.0 / 3.0, -5.0 / 3.0, -1.0, -1.0 / 3.0]);

    let (mut layer, y) = run(CrossNormConfig {
        alpha: 0.75,
        mean_only: true,
        ..base
    });
    close(&y, &[-2.0, 0.0, 2.0, 4.0]);
    let dx = layer.backward(faer::mat![[1.0], [0.0], [0.0], [0.0]].as_ref());
    close(
        &(0..4).map(|i| dx[(i, 0)]).collect::<Vec<_>>(),
        &[0.625, -0.375, -0.125, -0.125],
    );
}
