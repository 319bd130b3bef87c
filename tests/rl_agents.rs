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

/// The statistics batch of `td3-crossnorm-2048` (M = 9 rows per half here, the
/// training batch of 4 among them), in both readings. The forward is the same: Q(s, a)
/// normalized by the 2M rows' statistics. `stats_grad` must give the gradient of that
/// loss (the statistics move with θ, checked by central differences as above); the
/// default holds the statistics as constants, so its gradient is that of a pass
/// normalized by fixed statistics, which misses their dependence on θ. h = 1e-3: over
/// 2M = 18 rows, h = 1e-2 moves some pre-activations across their ReLU kink.
#[test]
fn statistics_batch_gradient_flows_through_the_statistics_only_with_stats_grad() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let (m, n) = (9, 4);
    let s = Mat::from_fn(m, 3, |_, _| rng.random_range(-1.0f32..1.0));
    let s_next = Mat::from_fn(m, 3, |_, j| rng.random_range(0.0f32..2.0) + j as f32);
    let (sa, sa_next) = (
        Mat::from_fn(n, 3, |i, j| s[(i, j)]),
        Mat::from_fn(n, 3, |i, j| s_next[(i, j)]),
    );
    let build = |grad: bool| {
        let mut c = presets::preset("td3-crossnorm-2048").unwrap();
        c.critic_hidden = vec![6, 5];
        c.batch_size = n;
        c.stats_batch = Some(m);
        c.stats_grad = grad;
        c.validate().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        Critics::new(&c, 3, 1, &mut rng)
    };
    let pass = |critics: &mut Critics| {
        critics.q_train(
            sa.as_ref(),
            sa_next.as_ref(),
            Some((s.as_ref(), s_next.as_ref())),
        )
    };
    let (mut held, mut through) = (build(false), build(true));
    let (q, q_next) = pass(&mut held);
    let (q_b, q_next_b) = pass(&mut through);
    for (a, b) in q[0]
        .iter()
        .zip(&q_b[0])
        .chain(q_next[0].iter().zip(&q_next_b[0]))
    {
        assert!(
            (a - b).abs() < 1e-4,
            "the readings' forwards differ: {a} vs {b}"
        );
    }
    let y: Vec<f32> = q_next[0].iter().map(|v| 1.0 + 0.99 * v).collect();
    let dq: Vec<f32> = q[0]
        .iter()
        .zip(&y)
        .map(|(&q, &y)| 2.0 * (q - y) / n as f32)
        .collect();
    let loss = |critics: &mut Critics| -> f64 {
        let (q, _) = pass(critics);
        q[0].iter()
            .zip(&y)
            .map(|(&q, &y)| ((q - y) as f64).powi(2))
            .sum::<f64>()
            / n as f64
    };
    let h = 1e-3f32;
    let (mut agree, mut off, mut checked) = (0, 0, 0);
    for critics in [&mut held, &mut through] {
        pass(critics);
        critics.backward(std::slice::from_ref(&dq));
    }
    let grads = |c: &Critics| -> Vec<Vec<f32>> {
        c.nets[0]
            .layers()
            .iter()
            .map(|l| l.grads().to_vec())
            .collect()
    };
    let (g_held, g_through) = (grads(&held), grads(&through));
    for l in 0..g_through.len() {
        for i in 0..g_through[l].len() {
            let p0 = through.nets[0].layers()[l].params()[i];
            through.nets[0].layers_mut()[l].params_mut()[i] = p0 + h;
            let up = loss(&mut through);
            through.nets[0].layers_mut()[l].params_mut()[i] = p0 - h;
            let down = loss(&mut through);
            through.nets[0].layers_mut()[l].params_mut()[i] = p0;
            let fd = (up - down) / (2.0 * h as f64);
            let g = g_through[l][i] as f64;
            assert!(
                (fd - g).abs() < 2e-3 + 0.02 * fd.abs(),
                "stats_grad: layer {l} param {i}: backward {g}, finite difference {fd}"
            );
            checked += 1;
            let gh = g_held[l][i] as f64;
            if (fd - gh).abs() < 2e-3 + 0.02 * fd.abs() {
                agree += 1;
            } else {
                off += 1;
            }
        }
    }
    assert!(checked > 80, "only {checked} parameters checked");
    // Held statistics: the layers after the last statistics (its affine and the output
    // Linear) get the full gradient, the layers before it do not.
    assert!(
        off > checked / 4,
        "held statistics agree with the full gradient at {agree} of {checked} parameters"
    );
}
