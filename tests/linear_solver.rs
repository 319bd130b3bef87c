//! The linear solver against published numbers, against itself (power vs iterate),
//! and the CrossNorm paper's Figure 6 claims on Baird.
use crossnorm::linear::{
    baird, random::FeatureDist, solve::iterate_theta, Axis, Grid, Method, Problem, Rows,
    SolveSettings, Verdict,
};
use crossnorm::linear::{growth_rate, solve_pixel};
use faer::Mat;
use rand::{Rng, SeedableRng};

fn settings(method: Method, eta: f64, iters: u64) -> SolveSettings {
    SolveSettings {
        eta,
        iters,
        method,
        ..SolveSettings::default()
    }
}

/// Baird's counterexample (Sutton & Barto, 2nd ed., §11.2): A = Φᵀ D (γ P_π − I) Φ
/// has eigenvalues −0.5714 (×5), 0, +0.02218, +0.23925.
#[test]
fn baird_unnormalized_eigenvalues_match_published() {
    let p = baird::problem();
    let (a, _) = p.moments.recentered(p.gamma, &[0.0; 8]);
    let mut ev: Vec<f64> = a
        .eigenvalues()
        .unwrap()
        .iter()
        .map(|z| {
            assert!(z.im.abs() < 1e-10, "complex eigenvalue {z:?}");
            z.re
        })
        .collect();
    ev.sort_by(f64::total_cmp);
    let want = [
        -0.5714, -0.5714, -0.5714, -0.5714, -0.5714, 0.0, 0.02218, 0.23925,
    ];
    for (got, want) in ev.iter().zip(want) {
        assert!((got - want).abs() < 5e-5, "eigenvalues {ev:?}");
    }
    // ρ(I + ηA) = 1 + 0.239η > 1: the (0, 0) pixel's rate is ln(1 + 0.23925 η).
    let (rate, raw, verdict) = growth_rate(&p, 0.0, 0.0, &SolveSettings::default());
    assert!((rate - (0.23925e-3f64).ln_1p()).abs() < 1e-8, "rate {rate}");
    assert_eq!(raw, rate);
    assert_eq!(verdict, Verdict::Diverges);
}

/// Semi-gradient DP, η = 0.01, 1000 sweeps from (1,1,1,1,1,1,10,1):
/// w ≈ (114.43 ×6, 6.85, 335.00) (Zhang's chapter11/counterexample.py).
#[test]
fn baird_weights_after_1000_sweeps_match_published() {
    let p = baird::problem();
    let (w, _) = iterate_theta(&p, 0.0, 0.0, 0.01, 1000);
    for wi in &w[..6] {
        assert!((wi - 114.43).abs() < 0.01, "{w:?}");
    }
    assert!((w[6] - 6.85).abs() < 0.01, "{w:?}");
    assert!((w[7] - 335.00).abs() < 0.01, "{w:?}");
    // The power method reproduces the same θ: compare ln V̄.
    let pw = solve_pixel(&p, 0.0, 0.0, &settings(Method::Power, 0.01, 1000));
    let it = solve_pixel(&p, 0.0, 0.0, &settings(Method::Iterate, 0.01, 1000));
    assert!(
        (pw.ln_vbar - it.ln_vbar).abs() < 1e-11,
        "{} vs {}",
        pw.ln_vbar,
        it.ln_vbar
    );
}

/// A random tabular problem with n rows and k features (both n < k and n ≥ k
/// exercise the rank-n and the full form of the power method).
fn random_problem(n: usize, k: usize, seed: u64, reward: bool) -> Problem {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let w: Vec<f64> = (0..n).map(|_| rng.random_range(0.2..1.0)).collect();
    let s: f64 = w.iter().sum();
    let rows = Rows {
        weights: w.iter().map(|x| x / s).collect(),
        phi: Mat::from_fn(n, k, |_, _| rng.random_range(-1.0..1.0)),
        next_phi: Mat::from_fn(n, k, |_, _| rng.random_range(-1.0..1.0)),
        reward: (0..n)
            .map(|_| {
                if reward {
                    rng.random_range(-1.0..1.0)
                } else {
                    0.0
                }
            })
            .collect(),
    };
    let theta0 = (0..k).map(|_| rng.random_range(-2.0..2.0)).collect();
    Problem::from_rows(format!("random-{n}x{k}-{seed}"), 0.9, rows, theta0).unwrap()
}

#[test]
fn power_equals_iterate_for_moderate_t() {
    for (case, (n, k)) in [(4, 4), (6, 3), (3, 9), (10, 10), (5, 12)]
        .into_iter()
        .enumerate()
    {
        for seed in 0..4u64 {
            let p = random_problem(n, k, 100 * case as u64 + seed, seed % 2 == 0);
            for (a, b) in [(0.0, 0.0), (0.5, 0.5), (1.3, -0.4), (-0.7, 1.9)] {
                for t in [1u64, 7, 200, 3000] {
                    let pw = solve_pixel(&p, a, b, &settings(Method::Power, 0.05, t));
                    let it = solve_pixel(&p, a, b, &settings(Method::Iterate, 0.05, t));
                    if !it.ln_vbar.is_finite() {
                        continue;
                    }
                    // ln V̄ agree to 1e-9 relative (V̄ itself to the same relative error).
                    let tol = 1e-9 * it.ln_vbar.abs().max(1.0);
                    assert!(
                        (pw.ln_vbar - it.ln_vbar).abs() < tol,
                        "{}: (α, β) = ({a}, {b}), T = {t}: power {} vs iterate {}",
                        p.name,
                        pw.ln_vbar,
                        it.ln_vbar
                    );
                }
            }
        }
    }
}

/// At the paper's T = 50 000 the methods agree above the floor (Baird, 21×21 grid):
/// their difference in V̄ is rounding noise of absolute size ≤ e^floor, so ln V̄ agree
/// to 10⁻⁶ once V̄ is ~14 nats above the floor, and to e^(floor − ln V̄) in between.
#[test]
fn power_equals_iterate_above_floor_on_baird_at_paper_t() {
    let p = baird::problem();
    let grid = Grid::new(
        &Axis::parse("a", "-1:2:21").unwrap(),
        &Axis::parse("b", "-1:2:21").unwrap(),
    );
    let pw = grid.solve(&p, &settings(Method::Power, 1e-3, 50_000), &|_| {});
    let it = grid.solve(&p, &settings(Method::Iterate, 1e-3, 50_000), &|_| {});
    let floor = pw.floor();
    assert!(
        (-32.0..-20.0).contains(&floor),
        "Baird's floor {floor} should be near −28"
    );
    let mut checked = 0;
    for (a, b) in pw.pixels.iter().zip(&it.pixels) {
        let noise = (floor - a.ln_vbar).exp();
        if a.ln_vbar > floor {
            assert!(
                (a.ln_vbar - b.ln_vbar).abs() <= noise + 1e-9 * a.ln_vbar.abs().max(1.0),
                "{a:?} vs {b:?}"
            );
            checked += 1;
        }
        if a.ln_vbar > floor + 14.0 {
            assert!((a.ln_vbar - b.ln_vbar).abs() <= 1e-6, "{a:?} vs {b:?}");
        }
    }
    assert!(checked > 400, "only {checked} pixels above the floor");
}

#[test]
fn power_stays_finite_where_iterate_overflows() {
    let p = baird::problem();
    let s_it = settings(Method::Iterate, 0.05, 200_000);
    let it = solve_pixel(&p, 0.0, -1.0, &s_it);
    assert!(
        !it.ln_vbar.is_finite(),
        "iterate should overflow, got {}",
        it.ln_vbar
    );
    let pw = solve_pixel(
        &p,
        0.0,
        -1.0,
        &SolveSettings {
            method: Method::Power,
            ..s_it
        },
    );
    assert!(
        pw.ln_vbar.is_finite() && pw.ln_vbar > 709.0,
        "power gives {}",
        pw.ln_vbar
    );
    // …and it grows at the predicted rate: ln V̄(2T) − ln V̄(T) ≈ rate · T.
    let pw2 = solve_pixel(
        &p,
        0.0,
        -1.0,
        &SolveSettings {
            iters: 400_000,
            ..pw_settings(&s_it)
        },
    );
    let slope = (pw2.ln_vbar - pw.ln_vbar) / 200_000.0;
    assert!(
        (slope - pw.rate).abs() < 1e-3 * pw.rate.abs(),
        "slope {slope} vs rate {}",
        pw.rate
    );
}

fn pw_settings(s: &SolveSettings) -> SolveSettings {
    SolveSettings {
        method: Method::Power,
        ..*s
    }
}

/// The sign of the growth rate predicts the long-run trend of the literal loop.
#[test]
fn growth_rate_sign_matches_iterate_trend() {
    let mut seen = [0usize; 2];
    for seed in 0..40u64 {
        // n ≥ k and no rewards: the TD fixed point is V = 0, so ln V̄ trends with the rate.
        let p = random_problem(6, 5, 1000 + seed, false);
        for (a, b) in [(0.0, 0.0), (0.5, 0.5), (1.0, 0.0)] {
            let s = settings(Method::Iterate, 0.05, 4000);
            let r1 = solve_pixel(&p, a, b, &s);
            if r1.rate.abs() < 1e-3 {
                continue; // too slow to show a trend in a test-sized horizon
            }
            let r2 = solve_pixel(&p, a, b, &SolveSettings { iters: 8000, ..s });
            let trend = r2.ln_vbar - r1.ln_vbar;
            assert_eq!(
                trend > 0.0,
                r1.rate > 0.0,
                "{} ({a},{b}): rate {} but trend {trend}",
                p.name,
                r1.rate
            );
            seen[(r1.rate > 0.0) as usize] += 1;
        }
    }
    assert!(
        seen[0] > 5 && seen[1] > 5,
        "both signs must occur: {seen:?}"
    );
}

/// The raw spectral radius of I + ηÂ is exactly 1 at (½, ½) on Baird (eigenvalue-1
/// directions predictions never see), yet the pixel converges and V̄ → 0.
#[test]
fn baird_crossnorm_pixel_converges_although_raw_radius_is_one() {
    let p = baird::problem();
    let r = solve_pixel(&p, 0.5, 0.5, &SolveSettings::default());
    assert!(r.raw_rate.abs() < 1e-15, "raw ln ρ = {}", r.raw_rate);
    assert!(r.rate < -1e-4, "visible rate {}", r.rate);
    assert_eq!(r.verdict, Verdict::Converges);
    assert!(r.ln_vbar < -20.0, "ln V̄ = {}", r.ln_vbar);
    // The full k-dimensional form agrees (rank-n form off): build the same problem from moments.
    let full = Problem::from_moments(
        "baird-moments",
        p.gamma,
        p.moments.clone(),
        p.eval_phi.clone(),
        p.theta0.clone(),
    )
    .unwrap();
    let f = solve_pixel(&full, 0.5, 0.5, &SolveSettings::default());
    assert!((f.rate - r.rate).abs() < 1e-12, "{} vs {}", f.rate, r.rate);
    assert!((f.raw_rate).abs() < 1e-15);
    assert_eq!(f.verdict, Verdict::Converges);
}

/// The rank-n and full forms give the same ln V̄ and rate (random-Baird, k > n).
#[test]
fn rank_n_form_equals_full_form() {
    for (k, dist) in [
        (12, FeatureDist::Gaussian),
        (20, FeatureDist::Uniform),
        (9, FeatureDist::Relu),
    ] {
        let p = crossnorm::linear::random::random_baird(k, dist, 3)
            .to_problem()
            .unwrap();
        let full = Problem::from_moments(
            "full",
            p.gamma,
            p.moments.clone(),
            p.eval_phi.clone(),
            p.theta0.clone(),
        )
        .unwrap();
        for (a, b) in [(0.0, 0.0), (0.5, 0.5), (0.99, 0.01), (1.5, -0.3)] {
            let s = SolveSettings {
                iters: 5000,
                ..SolveSettings::default()
            };
            let x = solve_pixel(&p, a, b, &s);
            let y = solve_pixel(&full, a, b, &s);
            assert!(
                (x.ln_vbar - y.ln_vbar).abs() < 1e-8 * x.ln_vbar.abs().max(1.0),
                "k={k} ({a},{b}): {x:?} {y:?}"
            );
            if y.rate.abs() > 1e-10 {
                assert!(
                    (x.rate - y.rate).abs() < 1e-9 * y.rate.abs().max(1e-6),
                    "k={k} ({a},{b}): {x:?} {y:?}"
                );
            }
        }
    }
}

/// The CrossNorm paper's Figure 6 claims (Section 4): (0,0) diverges; along β = 1 − α policy evaluation
/// converges for all β > 0; (1, 0) lies very close to the strongly divergent region.
#[test]
fn baird_figure6_claims_hold() {
    let p = baird::problem();
    let s = SolveSettings::default();
    assert_eq!(growth_rate(&p, 0.0, 0.0, &s).2, Verdict::Diverges);
    for i in 1..=200 {
        let beta = i as f64 * 0.01; // β ∈ (0, 2]
        let (rate, _, v) = growth_rate(&p, 1.0 - beta, beta, &s);
        assert_eq!(v, Verdict::Converges, "β = {beta}: rate {rate}");
    }
    // (1, 0) converges, but a small step towards β < 0 diverges.
    assert_eq!(growth_rate(&p, 1.0, 0.0, &s).2, Verdict::Converges);
    let nearest = (1..=50)
        .map(|i| i as f64 * 0.01)
        .find(|d| growth_rate(&p, 1.0, -d, &s).2 == Verdict::Diverges);
    let d = nearest.expect("a divergent pixel below (1, 0)");
    assert!(d <= 0.2, "divergent region starts {d} below (1, 0)");
}

/// Same problem, same grid: bit-identical results for 1 and 2 threads.
#[test]
fn grid_is_thread_count_independent() {
    let p = crossnorm::linear::random::random_baird(16, FeatureDist::Gaussian, 5)
        .to_problem()
        .unwrap();
    let grid = Grid::new(
        &Axis::parse("a", "-1:2:23").unwrap(),
        &Axis::parse("b", "-1:2:17").unwrap(),
    );
    let s = SolveSettings::default();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| grid.solve(&p, &s, &|_| {}))
    };
    let (one, two) = (run(1), run(2));
    for (a, b) in one.pixels.iter().zip(&two.pixels) {
        assert_eq!(a.ln_vbar.to_bits(), b.ln_vbar.to_bits());
        assert_eq!(a.rate.to_bits(), b.rate.to_bits());
    }
}

/// A buffer-form problem (moments + evaluation rows) from random rows.
fn buffer_problem(n: usize, k: usize, seed: u64, zero_cols: &[usize]) -> Problem {
    let p = random_problem(n, k, seed, true);
    let mut rows = p.rows.clone().unwrap();
    for &j in zero_cols {
        for i in 0..n {
            rows.phi[(i, j)] = 0.0;
            rows.next_phi[(i, j)] = 0.0;
        }
    }
    let moments = crossnorm::linear::Moments::from_rows(&rows, faer::Par::Seq);
    Problem::from_moments("buffer", p.gamma, moments, rows.phi.clone(), p.theta0).unwrap()
}

/// Features that never fire (dead ReLU units) are dropped before a grid is solved;
/// the grid's pixels equal the full problem's, solved without dropping.
#[test]
fn inert_features_are_dropped_without_changing_results() {
    let p = buffer_problem(30, 12, 7, &[2, 5, 11]);
    assert_eq!(p.inert_features(), vec![2, 5, 11]);
    assert!(buffer_problem(30, 12, 7, &[]).inert_features().is_empty());
    let s = SolveSettings {
        iters: 4000,
        eta: 0.02,
        ..SolveSettings::default()
    };
    let axis = Axis::parse("--alpha", "-1:2:5").unwrap();
    let grid = Grid::new(&axis, &axis);
    let res = grid.solve(&p, &s, &|_| {});
    assert_eq!(res.inert_features, 3);
    for (ib, &b) in grid.beta.iter().enumerate() {
        for (ia, &a) in grid.alpha.iter().enumerate() {
            let (got, want) = (res.at(ia, ib), solve_pixel(&p, a, b, &s));
            let close = |x: f64, y: f64, tol: f64| (x - y).abs() <= tol * y.abs().max(1.0);
            assert!(
                close(got.ln_vbar, want.ln_vbar, 1e-10),
                "({a},{b}): {got:?} vs {want:?}"
            );
            assert!(
                close(got.rate, want.rate, 1e-9),
                "({a},{b}): {got:?} vs {want:?}"
            );
            assert!(
                close(got.floor, want.floor, 1e-12),
                "({a},{b}): {got:?} vs {want:?}"
            );
            assert_eq!(got.verdict, want.verdict, "({a},{b})");
            // The dropped directions have eigenvalue 1 of I + ηÂ: raw ρ counts them.
            assert!(got.raw_rate >= 0.0 && close(got.raw_rate, want.raw_rate, 1e-9));
        }
    }
}

/// Beyond the fixed-size kernel (k + 1 > 32) power squares to B^(2^g) and then takes
/// matrix–vector products: still the same θ_T as the literal loop.
#[test]
fn blocked_power_equals_iterate_for_large_k() {
    let p = buffer_problem(60, 40, 11, &[]);
    for (a, b) in [(0.0, 0.0), (0.5, 0.5), (1.2, -0.3)] {
        for t in [1u64, 37, 1000, 5000] {
            let pw = solve_pixel(&p, a, b, &settings(Method::Power, 0.01, t));
            let it = solve_pixel(&p, a, b, &settings(Method::Iterate, 0.01, t));
            assert!(it.ln_vbar.is_finite());
            assert!(
                (pw.ln_vbar - it.ln_vbar).abs() < 1e-9 * it.ln_vbar.abs().max(1.0),
                "({a},{b}) T={t}: power {} vs iterate {}",
                pw.ln_vbar,
                it.ln_vbar
            );
        }
    }
}
