//! A buffer-sized problem shaped like a critic's last layer, built in code, for the
//! tests of the low-rank and spectral pixel paths.
use crossnorm::linear::{Moments, Problem, Rows};
use faer::{Mat, Par};
use rand::{Rng, SeedableRng};

/// A buffer-sized problem shaped like a critic's last layer: n transitions of k − 1
/// ReLU features (non-negative, with large means, so recentering moves Â by a lot)
/// and a constant bias feature; φ' is φ mixed with noise by `persist`, features
/// `dead` (if any) never fire on φ but do on φ' (C is then singular and Â has exact
/// zero eigenvalues, as on trained critics). Evaluation rows: the first `ne` rows.
pub fn critic_like(
    k: usize,
    n: usize,
    ne: usize,
    persist: f64,
    dead: Option<usize>,
    seed: u64,
) -> Problem {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let w = Mat::from_fn(6, k - 1, |_, _| rng.random_range(-1.0..1.0));
    let bias: Vec<f64> = (0..k - 1).map(|_| rng.random_range(-0.3..1.0)).collect();
    let relu = |s: &[f64]| -> Vec<f64> {
        (0..k - 1)
            .map(|j| (0..6).map(|i| s[i] * w[(i, j)]).sum::<f64>() + bias[j])
            .map(|v| v.max(0.0))
            .chain(std::iter::once(1.0))
            .collect()
    };
    let mut phi = Mat::zeros(n, k);
    let mut next = Mat::zeros(n, k);
    for r in 0..n {
        let s: Vec<f64> = (0..6).map(|_| rng.random_range(-1.0..1.0)).collect();
        let s2: Vec<f64> = s
            .iter()
            .map(|x| persist * x + (1.0 - persist) * rng.random_range(-1.0..1.0))
            .collect();
        let (f, f2) = (relu(&s), relu(&s2));
        for j in 0..k {
            phi[(r, j)] = f[j];
            next[(r, j)] = f2[j];
        }
        if let Some(d) = dead {
            phi[(r, d)] = 0.0;
        }
    }
    let rows = Rows {
        weights: vec![1.0 / n as f64; n],
        phi,
        next_phi: next,
        reward: vec![0.0; n],
    };
    let moments = Moments::from_rows(&rows, Par::Seq);
    let eval = rows.phi.as_ref().subrows(0, ne).to_owned();
    let theta0 = (0..k).map(|_| rng.random_range(-0.5..0.5)).collect();
    Problem::from_moments(format!("critic-like-k{k}"), 0.99, moments, eval, theta0).unwrap()
}
