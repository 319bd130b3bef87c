//! The critic pass of a CrossNorm agent: one concatenated pass over [(s, a); (s′, a′)]
//! whose target half is stop-gradient. The gradient [`Critics::backward`] leaves in the
//! parameters must be d/dθ of L(θ) = mean (Q_θ(s, a) − y)² with y held at its value at
//! θ₀ — while Q_θ(s, a) still depends on the (s′, a′) rows through the shared batch
//! statistics. Checked by central differences (f32 networks: h = 1e-2, tolerance
//! 2e-3 + 2 % relative, above the f32 rounding of ≈ 1e-5/h; LayerNorm over 6 features
//! is curved enough that h = 1e-2 truncates by ≈ 4 %, so it uses h = 2e-3).
use crossnorm::nn::Module;
use crossnorm::rl::critic::Critics;
use crossnorm::rl::presets::{self, CriticNorm};
use faer::Mat;
use rand::{Rng, SeedableRng};

fn setup(norm: CriticNorm) -> (Critics, Mat<f32>, Mat<f32>) {
    let mut c = presets::preset("td3-crossnorm").unwrap();
    c.critic_norm = norm;
    c.critic_hidden = vec![6, 5];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let critics = Critics::new(&c, 3, 1, &mut rng);
    let sa = Mat::from_fn(4, 3, |_, _| rng.random_range(-1.0f32..1.0));
    // The on-policy half lives elsewhere, so its statistics differ from the off half's.
    let sa_next = Mat::from_fn(4, 3, |_, j| rng.random_range(0.0f32..2.0) + j as f32);
    (critics, sa, sa_next)
}

fn loss(critics: &mut Critics, sa: &Mat<f32>, sa_next: &Mat<f32>, y: &[f32]) -> f64 {
    let (q, _) = critics.q_train(sa.as_ref(), sa_next.as_ref(), None);
    q[0].iter()
        .zip(y)
        .map(|(&q, &y)| ((q - y) as f64).powi(2))
        .sum::<f64>()
        / y.len() as f64
}

#[test]
fn concatenated_pass_gradient_is_stop_gradient_through_shared_statistics() {
    for norm in [
        CriticNorm::CrossNorm,
        CriticNorm::None,
        CriticNorm::LayerNorm,
    ] {
        let (mut critics, sa, sa_next) = setup(norm);
        let (q, q_next) = critics.q_train(sa.as_ref(), sa_next.as_ref(), None);
        let y: Vec<f32> = q_next[0].iter().map(|v| 1.0 + 0.99 * v).collect();
        let dq = vec![q[0]
            .iter()
            .zip(&y)
            .map(|(&q, &y)| 2.0 * (q - y) / 4.0)
            .collect::<Vec<f32>>()];
        critics.backward(&dq);
        let analytic: Vec<Vec<f32>> = critics.nets[0]
            .layers()
            .iter()
            .map(|l| l.grads().to_vec())
            .collect();
        let h = if norm == CriticNorm::LayerNorm {
            2e-3f32
        } else {
            1e-2
        };
        let mut checked = 0;
        for (l, grads) in analytic.iter().enumerate() {
            for (i, &g) in grads.iter().enumerate().step_by(3) {
                let p0 = critics.nets[0].layers()[l].params()[i];
                critics.nets[0].layers_mut()[l].params_mut()[i] = p0 + h;
                let up = loss(&mut critics, &sa, &sa_next, &y);
                critics.nets[0].layers_mut()[l].params_mut()[i] = p0 - h;
                let down = loss(&mut critics, &sa, &sa_next, &y);
                critics.nets[0].layers_mut()[l].params_mut()[i] = p0;
                let fd = (up - down) / (2.0 * h as f64);
                assert!(
                    (fd - g as f64).abs() < 2e-3 + 0.02 * fd.abs(),
                    "{norm:?}: layer {l} param {i}: backward {g}, finite difference {fd}"
                );
                checked += 1;
            }
        }
        assert!(checked > 20, "{norm:?}: only {checked} parameters checked");
    }
}

/// The statistics really are shared: with CrossNorm, changing only the (s′, a′) rows
/// changes Q(s, a); without normalization it does not.
#[test]
fn target_half_moves_q_only_through_the_statistics() {
    for (norm, shared) in [(CriticNorm::CrossNorm, true), (CriticNorm::None, false)] {
        let (mut critics, sa, sa_next) = setup(norm);
        let (q1, _) = critics.q_train(sa.as_ref(), sa_next.as_ref(), None);
        let shifted = Mat::from_fn(4, 3, |i, j| sa_next[(i, j)] + 3.0);
        let (q2, _) = critics.q_train(sa.as_ref(), shifted.as_ref(), None);
        assert_eq!(q1 != q2, shared, "{norm:?}");
    }
}
