//! The feature and update variants (joint-std, layernorm, ℓ2), λ* and the contraction
//! test, each against an independent computation written out here: the literal TD(0)
//! loop on features transformed by hand, solves at λ* ± ε, a direct symmetric
//! eigenvalue check, and standardization by hand-computed mixture moments.
use std::borrow::Cow;

use crossnorm::linear::{
    baird,
    problem::{ProblemFile, Rows},
    solve::{Prepared, SolveSettings, Verdict},
    variant::{self, layer_normalized_mdp},
    FeatureNorm, Method, Problem, Scale, Variant,
};
use faer::Mat;
use rand::{Rng, SeedableRng};

/// n rows of k features, random weights, rewards and θ₀ (rows as plain vectors).
struct Raw {
    d: Vec<f64>,
    phi: Vec<Vec<f64>>,
    next: Vec<Vec<f64>>,
    r: Vec<f64>,
    theta0: Vec<f64>,
    gamma: f64,
}

fn raw(n: usize, k: usize, seed: u64) -> Raw {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let w: Vec<f64> = (0..n).map(|_| rng.random_range(0.2..1.0)).collect();
    let s: f64 = w.iter().sum();
    let mut vecs = |lo: f64, hi: f64| -> Vec<Vec<f64>> {
        (0..n)
            .map(|_| (0..k).map(|_| rng.random_range(lo..hi)).collect())
            .collect()
    };
    let phi = vecs(-1.0, 2.0);
    let next = vecs(-1.0, 2.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + 1000);
    Raw {
        d: w.iter().map(|x| x / s).collect(),
        phi,
        next,
        r: (0..n).map(|_| rng.random_range(-1.0..1.0)).collect(),
        theta0: (0..k).map(|_| rng.random_range(-2.0..2.0)).collect(),
        gamma: 0.9,
    }
}

fn to_mat(v: &[Vec<f64>]) -> Mat<f64> {
    Mat::from_fn(v.len(), v[0].len(), |i, j| v[i][j])
}

fn problem_of(r: &Raw) -> Problem {
    Problem::from_rows(
        "hand",
        r.gamma,
        Rows {
            weights: r.d.clone(),
            phi: to_mat(&r.phi),
            next_phi: to_mat(&r.next),
            reward: r.r.clone(),
        },
        r.theta0.clone(),
    )
    .unwrap()
}

/// LayerNorm of one vector by hand: (x − mean)/sqrt(var + eps) over all components.
fn ln_by_hand(x: &[f64], eps: f64) -> Vec<f64> {
    let k = x.len() as f64;
    let mean = x.iter().sum::<f64>() / k;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / k;
    x.iter().map(|v| (v - mean) / (var + eps).sqrt()).collect()
}

/// Per-feature joint-batch standardization by hand: σ² of the ½–½ mixture of the
/// off-policy rows (φᵢ, dᵢ) and the on-policy rows (φ′ᵢ, dᵢ) about its own mean.
fn joint_std_by_hand(r: &Raw, eps: f64) -> Vec<f64> {
    let k = r.phi[0].len();
    (0..k)
        .map(|j| {
            let mut mean = 0.0;
            for i in 0..r.d.len() {
                mean += 0.5 * r.d[i] * (r.phi[i][j] + r.next[i][j]);
            }
            let mut var = 0.0;
            for i in 0..r.d.len() {
                var +=
                    0.5 * r.d[i] * ((r.phi[i][j] - mean).powi(2) + (r.next[i][j] - mean).powi(2));
            }
            1.0 / (var + eps).sqrt()
        })
        .collect()
}

/// ln V̄ after `iters` literal updates θ ← θ + η(Σᵢ dᵢ φ̂ᵢ (rᵢ + (γφ̂′ᵢ − φ̂ᵢ)ᵀθ) − λθ),
/// φ̂ = φ − m, m = α E[φ] + β E[φ′], over rows already transformed; V̄ = Σ dᵢ|θᵀφ̂ᵢ|.
fn literal_ln_vbar(r: &Raw, alpha: f64, beta: f64, eta: f64, lambda: f64, iters: usize) -> f64 {
    let (n, k) = (r.d.len(), r.phi[0].len());
    let m: Vec<f64> = (0..k)
        .map(|j| {
            (0..n)
                .map(|i| r.d[i] * (alpha * r.phi[i][j] + beta * r.next[i][j]))
                .sum()
        })
        .collect();
    let ph: Vec<Vec<f64>> = r
        .phi
        .iter()
        .map(|p| p.iter().zip(&m).map(|(a, b)| a - b).collect())
        .collect();
    let nx: Vec<Vec<f64>> = r
        .next
        .iter()
        .map(|p| p.iter().zip(&m).map(|(a, b)| a - b).collect())
        .collect();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut theta = r.theta0.clone();
    for _ in 0..iters {
        let mut step: Vec<f64> = theta.iter().map(|t| -lambda * t).collect();
        for i in 0..n {
            let delta = r.r[i] + r.gamma * dot(&nx[i], &theta) - dot(&ph[i], &theta);
            for j in 0..k {
                step[j] += r.d[i] * ph[i][j] * delta;
            }
        }
        for j in 0..k {
            theta[j] += eta * step[j];
        }
    }
    (0..n)
        .map(|i| r.d[i] * dot(&ph[i], &theta).abs())
        .sum::<f64>()
        .ln()
}

fn settings(iters: u64) -> SolveSettings {
    SolveSettings {
        iters,
        ..SolveSettings::default()
    }
}

/// ln V̄ of the solver (power) for the variant on the untransformed problem.
fn solver_ln_vbar(p: &Problem, v: &Variant, alpha: f64, beta: f64, iters: u64) -> f64 {
    let features = v.features(p).unwrap();
    Prepared::with_l2(&features, v.l2)
        .solve(alpha, beta, &settings(iters))
        .ln_vbar
}

const POINTS: [(f64, f64); 5] = [
    (0.0, 0.0),
    (0.5, 0.5),
    (0.99, 0.01),
    (1.0, 0.0),
    (-0.4, 1.3),
];

/// Each variant's `power` ln V̄ against the literal loop on features transformed by
/// hand, on tabular problems in the full form (n > k) and the rank-n form (n < k).
#[test]
fn variants_power_matches_the_literal_loop_on_hand_transformed_features() {
    let eps = 1e-5;
    for (n, k, seed) in [(6, 4, 1), (3, 5, 2)] {
        let base = raw(n, k, seed);
        let p = problem_of(&base);
        let ln = Raw {
            phi: base.phi.iter().map(|x| ln_by_hand(x, eps)).collect(),
            next: base.next.iter().map(|x| ln_by_hand(x, eps)).collect(),
            ..raw(n, k, seed)
        };
        let scale_rows = |r: &Raw, d: &[f64]| Raw {
            phi: r
                .phi
                .iter()
                .map(|x| x.iter().zip(d).map(|(a, s)| a * s).collect())
                .collect(),
            next: r
                .next
                .iter()
                .map(|x| x.iter().zip(d).map(|(a, s)| a * s).collect())
                .collect(),
            ..raw(n, k, seed)
        };
        let js = scale_rows(&base, &joint_std_by_hand(&base, eps));
        let ln_js = scale_rows(&ln, &joint_std_by_hand(&ln, eps));
        let cases: [(Variant, &Raw); 6] = [
            (Variant::default(), &base),
            (
                Variant {
                    scale: Scale::JointStd,
                    ..Variant::default()
                },
                &js,
            ),
            (
                Variant {
                    feature_norm: FeatureNorm::Layernorm,
                    ..Variant::default()
                },
                &ln,
            ),
            (
                Variant {
                    l2: 0.05,
                    ..Variant::default()
                },
                &base,
            ),
            (
                Variant {
                    feature_norm: FeatureNorm::Layernorm,
                    l2: 0.05,
                    ..Variant::default()
                },
                &ln,
            ),
            (
                Variant {
                    feature_norm: FeatureNorm::Layernorm,
                    scale: Scale::JointStd,
                    l2: 0.02,
                    ..Variant::default()
                },
                &ln_js,
            ),
        ];
        for (v, hand) in cases {
            for (a, b) in POINTS {
                let iters = 3000;
                let want = literal_ln_vbar(hand, a, b, 1e-3, v.l2, iters);
                let got = solver_ln_vbar(&p, &v, a, b, iters as u64);
                assert!(
                    (got - want).abs() < 1e-9 * want.abs().max(1.0),
                    "n = {n}, k = {k}, {v:?} at ({a}, {b}): power {got} vs literal {want}"
                );
            }
        }
    }
}

/// The `iterate` method runs the same transformed problem: it agrees with `power`.
#[test]
fn iterate_and_power_agree_under_every_variant() {
    let p = baird::problem();
    for v in [
        Variant {
            scale: Scale::JointStd,
            ..Variant::default()
        },
        Variant {
            feature_norm: FeatureNorm::Layernorm,
            l2: 1e-3,
            ..Variant::default()
        },
    ] {
        let features = v.features(&p).unwrap();
        let prepared = Prepared::with_l2(&features, v.l2);
        for (a, b) in POINTS {
            let pw = prepared.solve(a, b, &settings(2000));
            let it = prepared.solve(
                a,
                b,
                &SolveSettings {
                    method: Method::Iterate,
                    ..settings(2000)
                },
            );
            assert!(
                (pw.ln_vbar - it.ln_vbar).abs() < 1e-8,
                "{v:?} ({a}, {b}): {pw:?} vs {it:?}"
            );
            assert_eq!(pw.rate.to_bits(), it.rate.to_bits());
        }
    }
}

/// An MDP with stochastic transitions: layernorm normalizes the MDP's feature vectors
/// before the expectation, so φ′(s) = Σ P(s′|s) LN(φ(s′)) (not LN of the average).
#[test]
fn layernorm_of_an_mdp_normalizes_before_the_expectation() {
    let mut m = baird::mdp();
    // Dashed goes uniformly to states 1–6: a stochastic successor for the target too.
    m.target_policy = vec![vec![0.5, 0.5]; 7];
    let eps = 1e-5;
    let ln = layer_normalized_mdp(&m, eps);
    let f = m.state_features.as_ref().unwrap();
    let normed: Vec<Vec<f64>> = f.iter().map(|x| ln_by_hand(x, eps)).collect();
    let p = ln.to_problem().unwrap();
    let rows = p.rows.as_ref().unwrap();
    for s in 0..7 {
        for j in 0..8 {
            let want = 0.5 * (0..6).map(|t| normed[t][j] / 6.0).sum::<f64>() + 0.5 * normed[6][j];
            assert!((rows.next_phi[(s, j)] - want).abs() < 1e-14);
            assert!((rows.phi[(s, j)] - normed[s][j]).abs() < 1e-15);
        }
    }
    // Baird's own target is deterministic: row-level and MDP-level layernorm agree.
    let v = Variant {
        feature_norm: FeatureNorm::Layernorm,
        ..Variant::default()
    };
    let a = v.features_mdp(&baird::mdp()).unwrap();
    let b = v.features(&baird::problem()).unwrap().into_owned();
    for (x, y) in [(&a.moments.c, &b.moments.c), (&a.moments.x, &b.moments.x)] {
        for i in 0..8 {
            for j in 0..8 {
                assert!((x[(i, j)] - y[(i, j)]).abs() < 1e-14);
            }
        }
    }
}

/// A bias feature (the same nonzero constant everywhere) stays out of the layernorm
/// statistics and keeps its value; the other components get mean 0 and variance ≈ 1.
#[test]
fn layernorm_keeps_the_bias_feature() {
    let mut r = raw(5, 4, 7);
    for row in r.phi.iter_mut().chain(r.next.iter_mut()) {
        row[3] = 1.0;
    }
    let p = problem_of(&r);
    let q = variant::layer_normalized(&p, 1e-5).unwrap();
    let rows = q.rows.as_ref().unwrap();
    for i in 0..5 {
        let x: Vec<f64> = (0..3).map(|j| rows.phi[(i, j)]).collect();
        let want = ln_by_hand(&r.phi[i][..3], 1e-5);
        for j in 0..3 {
            assert!((x[j] - want[j]).abs() < 1e-14);
        }
        assert_eq!(rows.phi[(i, 3)], 1.0);
        assert_eq!(rows.next_phi[(i, 3)], 1.0);
    }
}

/// joint-std at α = β = ½ is standardization by the mixture's moments: on a 3-state
/// example, with the moments of the ½–½ mixture of (φ, d) and (φ′, d) computed by hand,
/// Â = Σ dᵢ zᵢ(γz′ᵢ − zᵢ)ᵀ and b̂ = Σ dᵢ rᵢ zᵢ with z = (φ − m̄)/sqrt(σ² + eps). The
/// second feature is constant (σ = 0): eps keeps it finite, as in BatchNorm.
#[test]
fn joint_std_at_one_half_is_standardization_by_the_mixture_moments() {
    let (d, gamma, eps): ([f64; 3], f64, f64) = ([0.5, 0.3, 0.2], 0.9, 1e-5);
    let phi = [[1.0, 1.0], [2.0, 1.0], [0.0, 1.0]];
    let next = [[2.0, 1.0], [0.0, 1.0], [2.0, 1.0]];
    let r = [1.0, -1.0, 0.5];
    // Mixture mean and variance of feature 0, by hand:
    // off: 0.5·1 + 0.3·2 + 0.2·0 = 1.1; on: 0.5·2 + 0.3·0 + 0.2·2 = 1.4; m̄ = 1.25.
    // E[φ²]: off 0.5 + 1.2 + 0 = 1.7; on 2 + 0 + 0.8 = 2.8; mixture 2.25 − 1.25² = 0.6875.
    let mbar = [1.25, 1.0];
    let var: [f64; 2] = [0.6875, 0.0];
    let z = |x: &[f64; 2]| [0, 1].map(|j| (x[j] - mbar[j]) / (var[j] + eps).sqrt());
    let p = Problem::from_rows(
        "three",
        gamma,
        Rows {
            weights: d.to_vec(),
            phi: Mat::from_fn(3, 2, |i, j| phi[i][j]),
            next_phi: Mat::from_fn(3, 2, |i, j| next[i][j]),
            reward: r.to_vec(),
        },
        vec![1.0, 1.0],
    )
    .unwrap();
    let v = variant::joint_variance(&p.moments).unwrap();
    assert!((v[0] - var[0]).abs() < 1e-15 && v[1].abs() < 1e-15, "{v:?}");
    let s = variant::joint_std_scaled(&p, eps).unwrap();
    let m = s.moments.mixture(0.5, 0.5);
    let (a, b) = s.moments.recentered(gamma, &m);
    for i in 0..2 {
        let mut bi = 0.0;
        for row in 0..3 {
            bi += d[row] * r[row] * z(&phi[row])[i];
        }
        assert!((b[i] - bi).abs() < 1e-12, "b̂[{i}] = {} vs {bi}", b[i]);
        for j in 0..2 {
            let mut aij = 0.0;
            for row in 0..3 {
                let (zi, zn) = (z(&phi[row]), z(&next[row]));
                aij += d[row] * zi[i] * (gamma * zn[j] - zi[j]);
            }
            assert!(
                (a[(i, j)] - aij).abs() < 1e-10 * aij.abs().max(1.0),
                "Â[{i},{j}]"
            );
            assert!(a[(i, j)].is_finite());
        }
    }
    // The constant feature is scaled by 1/sqrt(eps) and, recentered at α + β = 1, is 0.
    assert!((s.moments.mu[1] - 1.0 / eps.sqrt()).abs() < 1e-9);
}

/// λ* is the exact threshold: at λ* (1 + ε) the pixel converges, at λ* (1 − ε) it does
/// not; λ* = 0 where the pixel converges without ℓ2.
#[test]
fn lambda_star_is_the_threshold_of_convergence() {
    let s = settings(1000);
    let mut problems = vec![("baird", baird::problem())];
    for (n, k, seed) in [(6, 4, 3), (3, 5, 4), (8, 8, 5)] {
        problems.push(("rows", problem_of(&raw(n, k, seed))));
    }
    let v = Variant {
        scale: Scale::JointStd,
        ..Variant::default()
    };
    let js = v.features(&baird::problem()).unwrap().into_owned();
    problems.push(("baird joint-std", js));
    let mut positive = 0;
    for (name, p) in &problems {
        let prepared = Prepared::new(p);
        for a in [-1.0, -0.5, 0.0, 0.3, 0.5, 1.0, 1.7] {
            for b in [-1.0, 0.0, 0.4, 0.5, 2.0] {
                let ls = prepared.lambda_star(a, b, &s);
                let verdict = |lambda: f64| Prepared::with_l2(p, lambda).solve(a, b, &s).verdict;
                assert!(!ls.is_nan(), "{name} ({a}, {b})");
                if ls == 0.0 {
                    assert_eq!(
                        verdict(0.0),
                        Verdict::Converges,
                        "{name} ({a}, {b}): λ* = 0"
                    );
                } else if ls.is_finite() {
                    positive += 1;
                    let eps = 1e-4;
                    assert_eq!(
                        verdict(ls * (1.0 + eps)),
                        Verdict::Converges,
                        "{name} ({a}, {b}) above λ* = {ls}"
                    );
                    assert_ne!(
                        verdict(ls * (1.0 - eps)),
                        Verdict::Converges,
                        "{name} ({a}, {b}) below λ* = {ls}"
                    );
                    assert_ne!(verdict(0.0), Verdict::Converges);
                }
            }
        }
    }
    assert!(
        positive > 10,
        "too few pixels need ℓ2 ({positive}) to test the threshold"
    );
}

/// The λ* formula on eigenvalues: at the returned λ the binding eigenvalue sits on the
/// verdict's boundary ln|1 + η(μ − λ)| = −tol; infeasible oscillation gives +∞.
#[test]
fn lambda_star_formula_on_eigenvalues() {
    let (eta, tol) = (1e-3, 1e-12);
    let values = [(0.5, 3.0), (-0.2, 0.0), (0.1, -40.0)];
    let ls = crossnorm::linear::solve::lambda_star_of(&values, eta, tol);
    let ln =
        |(a, b): (f64, f64), l: f64| 0.5 * ((1.0 + eta * (a - l)).powi(2) + (eta * b).powi(2)).ln();
    let worst = values
        .iter()
        .map(|&v| ln(v, ls))
        .fold(f64::NEG_INFINITY, f64::max);
    assert!((worst + tol).abs() < 1e-15, "{worst}");
    assert_eq!(
        crossnorm::linear::solve::lambda_star_of(&[(0.0, 1.5e3)], eta, tol),
        f64::INFINITY
    );
    assert_eq!(
        crossnorm::linear::solve::lambda_star_of(&[(-1.0, 0.0)], eta, tol),
        0.0
    );
    assert!(crossnorm::linear::solve::lambda_star_of(&[], eta, tol).is_nan());
}

/// The largest eigenvalue of a symmetric matrix, by Jacobi rotations (independent of
/// faer's eigensolvers).
fn jacobi_max(mut a: Vec<Vec<f64>>) -> f64 {
    let n = a.len();
    for _ in 0..100 {
        for p in 0..n {
            for q in p + 1..n {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let (c, s) = (1.0 / (t * t + 1.0).sqrt(), t / (t * t + 1.0).sqrt());
                for k in 0..n {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
            }
        }
    }
    (0..n).map(|i| a[i][i]).fold(f64::NEG_INFINITY, f64::max)
}

/// The contraction flag against a direct check: (Â + Âᵀ)/2 − λI built from the rows
/// by hand, restricted to the span of the recentered rows by Gram–Schmidt, its largest
/// eigenvalue by Jacobi rotations.
#[test]
fn contraction_flag_matches_a_direct_symmetric_eigenvalue_check() {
    let eta = 1e-3;
    let mut seen = [0usize; 2];
    for (n, k, seed, lambda) in [
        (6, 4, 11, 0.0),
        (6, 4, 11, 0.3),
        (3, 5, 12, 0.0),
        (9, 3, 13, 0.1),
    ] {
        let r = raw(n, k, seed);
        let p = problem_of(&r);
        let run = variant::with_l2(&p, lambda);
        for (a, b) in POINTS {
            let m: Vec<f64> = (0..k)
                .map(|j| {
                    (0..n)
                        .map(|i| r.d[i] * (a * r.phi[i][j] + b * r.next[i][j]))
                        .sum()
                })
                .collect();
            let ph: Vec<Vec<f64>> = r
                .phi
                .iter()
                .map(|x| x.iter().zip(&m).map(|(u, v)| u - v).collect())
                .collect();
            let nx: Vec<Vec<f64>> = r
                .next
                .iter()
                .map(|x| x.iter().zip(&m).map(|(u, v)| u - v).collect())
                .collect();
            let mut am = vec![vec![0.0; k]; k];
            for i in 0..n {
                for x in 0..k {
                    for y in 0..k {
                        am[x][y] += r.d[i] * ph[i][x] * (r.gamma * nx[i][y] - ph[i][y]);
                    }
                }
            }
            // Orthonormal basis of span{φ̂ᵢ} by Gram–Schmidt.
            let mut q: Vec<Vec<f64>> = Vec::new();
            for row in &ph {
                let mut v = row.clone();
                for u in &q {
                    let c: f64 = v.iter().zip(u).map(|(x, y)| x * y).sum();
                    v.iter_mut().zip(u).for_each(|(x, y)| *x -= c * y);
                }
                let nv = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                if nv > 1e-8 {
                    q.push(v.iter().map(|x| x / nv).collect());
                }
            }
            let s = |x: usize, y: usize| {
                0.5 * (am[x][y] + am[y][x]) - if x == y { lambda } else { 0.0 }
            };
            let proj: Vec<Vec<f64>> = (0..q.len())
                .map(|i| {
                    (0..q.len())
                        .map(|j| {
                            let mut acc = 0.0;
                            for x in 0..k {
                                for y in 0..k {
                                    acc += q[i][x] * s(x, y) * q[j][y];
                                }
                            }
                            acc
                        })
                        .collect()
                })
                .collect();
            let direct = jacobi_max(proj);
            let got = variant::visible_symmetric_max(&run, a, b);
            assert!(
                (got - direct).abs() < 1e-10 * direct.abs().max(1.0),
                "({a}, {b}) λ = {lambda}: {got} vs {direct}"
            );
            let flag = variant::is_contraction(&run, a, b, eta, 1e-12);
            assert_eq!(flag, eta * direct < -1e-12);
            seen[flag as usize] += 1;
        }
    }
    assert!(seen[0] > 0 && seen[1] > 0, "both outcomes occur: {seen:?}");
}

/// A contraction converges: on Baird, every contracting pixel converges (the converse
/// fails: the stable region is larger).
#[test]
fn contraction_implies_convergence_on_baird() {
    let p = baird::problem();
    let s = settings(1000);
    let prepared = Prepared::new(&p);
    for a in (0..13).map(|i| -1.0 + 0.25 * i as f64) {
        for b in (0..13).map(|i| -1.0 + 0.25 * i as f64) {
            if variant::is_contraction(&p, a, b, 1e-3, 1e-12) {
                assert_eq!(
                    prepared.solve(a, b, &s).verdict,
                    Verdict::Converges,
                    "({a}, {b})"
                );
            }
        }
    }
}

/// Old moments files (without next_sq) still load and solve bit for bit as before;
/// joint-std on them is an error naming the field.
#[test]
fn moments_files_without_next_sq_load_and_solve_the_same() {
    let p = problem_of(&raw(6, 4, 21));
    let b = Problem::from_moments(
        "m",
        0.9,
        p.moments.clone(),
        p.eval_phi.clone(),
        p.theta0.clone(),
    )
    .unwrap();
    let mut json = serde_json::to_value(b.to_json()).unwrap();
    assert!(json["moments"].get("next_sq").is_some());
    json["moments"].as_object_mut().unwrap().remove("next_sq");
    let old = serde_json::from_value::<ProblemFile>(json)
        .unwrap()
        .into_problem()
        .unwrap();
    assert!(old.moments.next_sq.is_none());
    for (a, c) in POINTS {
        let x = Prepared::new(&b).solve(a, c, &settings(500));
        let y = Prepared::new(&old).solve(a, c, &settings(500));
        assert_eq!(x.ln_vbar.to_bits(), y.ln_vbar.to_bits());
        assert_eq!(x.rate.to_bits(), y.rate.to_bits());
    }
    let v = Variant {
        scale: Scale::JointStd,
        ..Variant::default()
    };
    let e = v.features(&old).unwrap_err().to_string();
    assert!(e.contains("moments.next_sq"), "{e}");
    // A moments problem takes joint-std from its moments: the same Â as the rows'.
    let from_rows = v.features(&p).unwrap();
    let from_moments = v.features(&b).unwrap();
    let m = from_rows.moments.mixture(0.5, 0.5);
    let (x, _) = from_rows.moments.recentered(0.9, &m);
    let (y, _) = from_moments
        .moments
        .recentered(0.9, &from_moments.moments.mixture(0.5, 0.5));
    for i in 0..4 {
        for j in 0..4 {
            assert!((x[(i, j)] - y[(i, j)]).abs() < 1e-13);
        }
    }
    // layernorm needs rows.
    let ln = Variant {
        feature_norm: FeatureNorm::Layernorm,
        ..Variant::default()
    };
    assert!(matches!(
        ln.features(&b),
        Err(variant::VariantError::NeedsRows)
    ));
    assert!(matches!(ln.apply(&p), Ok(Cow::Owned(_))));
}

#[test]
fn bad_variants_are_rejected_naming_the_flag() {
    for (v, needle) in [
        (
            Variant {
                l2: -1e-3,
                ..Variant::default()
            },
            "--l2",
        ),
        (
            Variant {
                l2: f64::NAN,
                ..Variant::default()
            },
            "--l2",
        ),
        (
            Variant {
                scale: Scale::JointStd,
                norm_eps: 0.0,
                ..Variant::default()
            },
            "--norm-eps",
        ),
        (
            Variant {
                feature_norm: FeatureNorm::Layernorm,
                norm_eps: -1.0,
                ..Variant::default()
            },
            "--norm-eps",
        ),
        (
            Variant {
                norm_eps: f64::INFINITY,
                ..Variant::default()
            },
            "--norm-eps",
        ),
    ] {
        let e = v.validate().unwrap_err();
        assert!(e.contains(needle) && !e.contains('\n'), "{e}");
    }
    assert!(Variant::default().validate().is_ok());
    // eps only matters where something is normalized.
    assert!(Variant {
        norm_eps: 0.0,
        l2: 1.0,
        ..Variant::default()
    }
    .validate()
    .is_ok());
}
