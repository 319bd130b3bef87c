//! Layers and optimizers against values computed by PyTorch (float64).
//!
//! The data in tests/data/golden/*.json comes from tests/data/golden/gen_golden.py
//! (`torch.nn.BatchNorm1d`, `torch.nn.LayerNorm`, `torch.optim.Adam`,
//! `torch.optim.RMSprop`); these tests need only the JSON, not torch. In f64 the
//! implementations agree to round-off, so the tolerance is 1e-10 relative.

use crossnorm::nn::{
    Adam, AdamConfig, BatchNorm1d, BatchNormConfig, LayerNorm, LayerNormConfig, Linear, Module,
    Optimizer, RmsProp, RmsPropConfig,
};
use faer::Mat;
use serde_json::Value;

const TOL: f64 = 1e-10;

/// One optimizer step on the layer's parameters.
type StepFn = Box<dyn FnMut(&mut Linear<f64>)>;

fn load(name: &str) -> Value {
    let path = format!("{}/tests/data/golden/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn vector(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// A row-major nested list as a matrix (rows = samples).
fn matrix(v: &Value) -> Mat<f64> {
    let rows: Vec<Vec<f64>> = v
        .as_array()
        .expect("array of rows")
        .iter()
        .map(vector)
        .collect();
    Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn assert_close(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: lengths differ");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= TOL * (1.0 + w.abs()),
            "{what}[{k}]: got {g:.15e}, PyTorch {w:.15e}"
        );
    }
}

fn assert_mat_close(what: &str, got: &Mat<f64>, want: &Value) {
    let want = matrix(want);
    assert_eq!(got.shape(), want.shape(), "{what}: shapes differ");
    for i in 0..got.nrows() {
        let row = |m: &Mat<f64>| (0..m.ncols()).map(|j| m[(i, j)]).collect::<Vec<_>>();
        assert_close(&format!("{what} row {i}"), &row(got), &row(&want));
    }
}

fn affine_params(case: &Value) -> Vec<f64> {
    [vector(&case["weight"]), vector(&case["bias"])].concat()
}

#[test]
fn batchnorm_matches_pytorch() {
    for (c, case) in load("batchnorm.json")
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        let config = BatchNormConfig {
            eps: case["eps"].as_f64().unwrap(),
            momentum: case["momentum"].as_f64().unwrap(),
            affine: case["affine"].as_bool().unwrap(),
        };
        let features = vector(&case["steps"][0]["running_mean"]).len();
        let mut bn = BatchNorm1d::<f64>::new(features, config);
        bn.params_mut().copy_from_slice(&affine_params(case));
        let name = format!(
            "case {c} (momentum {}, affine {})",
            config.momentum, config.affine
        );
        for (s, step) in case["steps"].as_array().unwrap().iter().enumerate() {
            bn.zero_grad();
            let y = bn.forward_train(matrix(&step["x"]).as_ref());
            assert_mat_close(&format!("{name} step {s}: y"), &y, &step["y"]);
            assert_close(
                &format!("{name} step {s}: running_mean"),
                bn.running_mean(),
                &vector(&step["running_mean"]),
            );
            assert_close(
                &format!("{name} step {s}: running_var"),
                bn.running_var(),
                &vector(&step["running_var"]),
            );
            let grad_x = bn.backward(matrix(&step["w"]).as_ref());
            assert_mat_close(
                &format!("{name} step {s}: grad_x"),
                &grad_x,
                &step["grad_x"],
            );
            let grad_params = [vector(&step["grad_weight"]), vector(&step["grad_bias"])].concat();
            assert_close(
                &format!("{name} step {s}: grad γ, β"),
                bn.grads(),
                &grad_params,
            );
        }
        let y = bn.forward_eval(matrix(&case["eval"]["x"]).as_ref());
        assert_mat_close(&format!("{name} eval: y"), &y, &case["eval"]["y"]);
    }
}

#[test]
fn layernorm_matches_pytorch() {
    for (c, case) in load("layernorm.json")
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        let config = LayerNormConfig {
            eps: case["eps"].as_f64().unwrap(),
            elementwise_affine: case["affine"].as_bool().unwrap(),
        };
        let x = matrix(&case["x"]);
        let mut ln = LayerNorm::<f64>::new(x.ncols(), config);
        ln.params_mut().copy_from_slice(&affine_params(case));
        let y = ln.forward_train(x.as_ref());
        assert_mat_close(&format!("case {c}: y"), &y, &case["y"]);
        assert_mat_close(
            &format!("case {c}: eval y"),
            &ln.forward_eval(x.as_ref()),
            &case["y"],
        );
        let grad_x = ln.backward(matrix(&case["w"]).as_ref());
        assert_mat_close(&format!("case {c}: grad_x"), &grad_x, &case["grad_x"]);
        let grad_params = [vector(&case["grad_weight"]), vector(&case["grad_bias"])].concat();
        assert_close(&format!("case {c}: grad γ, β"), ln.grads(), &grad_params);
    }
}

/// PyTorch's run: Linear(3, 2) on fixed (x, target) with loss mean((x Wᵀ + b − t)²), so
/// dL/dy = 2 (y − t)/(rows · cols); params recorded after every step.
#[test]
fn optimizers_match_pytorch() {
    for (c, case) in load("optim.json").as_array().unwrap().iter().enumerate() {
        let s = &case["settings"];
        let num = |k: &str| s[k].as_f64().unwrap();
        let mut optimizer: StepFn = match case["optimizer"].as_str().unwrap() {
            "adam" => {
                let mut adam = Adam::new(AdamConfig {
                    lr: num("lr"),
                    beta1: num("beta1"),
                    beta2: num("beta2"),
                    eps: num("eps"),
                });
                Box::new(move |layer| adam.step(std::iter::once(layer.params_and_grads_mut())))
            }
            "rmsprop" => {
                let mut rms = RmsProp::new(RmsPropConfig {
                    lr: num("lr"),
                    alpha: num("alpha"),
                    eps: num("eps"),
                    momentum: num("momentum"),
                    centered: s["centered"].as_bool().unwrap(),
                });
                Box::new(move |layer| rms.step(std::iter::once(layer.params_and_grads_mut())))
            }
            other => panic!("unknown optimizer {other}"),
        };
        let (x, target) = (matrix(&case["x"]), matrix(&case["target"]));
        let mut layer = Linear::from_params(3, 2, vector(&case["initial"]));
        let scale = 2.0 / (target.nrows() * target.ncols()) as f64;
        for (k, want) in case["params"].as_array().unwrap().iter().enumerate() {
            layer.zero_grad();
            let y = layer.forward_train(x.as_ref());
            let grad_y = Mat::from_fn(y.nrows(), y.ncols(), |i, j| {
                scale * (y[(i, j)] - target[(i, j)])
            });
            layer.backward(grad_y.as_ref());
            optimizer(&mut layer);
            assert_close(
                &format!("case {c} ({}) step {k}", case["optimizer"]),
                layer.params(),
                &vector(want),
            );
        }
    }
}
