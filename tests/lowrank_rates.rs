//! The low-rank and spectral paths against the full eigenvalue path on buffer-like
//! problems built here: rates and raw rates equal to 1e-12 per update, identical
//! verdicts, ln V̄ untouched by the low-rank path (both run the same power) and within
//! 1e-7 on the spectral path.
mod common;

use common::critic::critic_like;
use crossnorm::linear::{
    Axis, Grid, GridResult, Prepared, Problem, RatePath, SolveSettings, Verdict,
};

/// The n × n grid over [−1, 2]², its settings (T = 5 000) and the full path's result.
fn full_grid(p: &Problem, n: usize, eta: f64) -> (Grid, SolveSettings, GridResult) {
    let axis = Axis {
        lo: -1.0,
        hi: 2.0,
        count: n,
    };
    let grid = Grid::new(&axis, &axis);
    let settings = SolveSettings {
        eta,
        iters: 5_000,
        ..SolveSettings::default()
    };
    let full = grid.solve_prepared(
        &Prepared::with_rate_path(p, RatePath::Full),
        &settings,
        &|_| {},
    );
    (grid, settings, full)
}

/// Solves the grid both ways and checks the low-rank path's rates; returns how many
/// pixels it certified.
fn compare(p: &Problem, n: usize, eta: f64) -> usize {
    let (grid, settings, full) = full_grid(p, n, eta);
    let fast_prepared = Prepared::with_rate_path(p, RatePath::LowRank);
    assert!(
        fast_prepared.uses_lowrank(),
        "{}: the path must apply",
        p.name
    );
    let fast = grid.solve_prepared(&fast_prepared, &settings, &|_| {});
    let mut verdicts = [0usize; 3];
    for ((f, q), i) in full.pixels.iter().zip(&fast.pixels).zip(0..) {
        let at = format!("{} pixel {i}: full {f:?}, low-rank {q:?}", p.name);
        assert!((f.rate - q.rate).abs() <= 1e-12, "{at}");
        assert!((f.raw_rate - q.raw_rate).abs() <= 1e-12, "{at}");
        assert_eq!(f.verdict, q.verdict, "{at}");
        assert_eq!(f.ln_vbar.to_bits(), q.ln_vbar.to_bits(), "{at}");
        assert_eq!(f.floor.to_bits(), q.floor.to_bits(), "{at}");
        verdicts[match f.verdict {
            Verdict::Converges => 0,
            Verdict::Diverges => 1,
            Verdict::Marginal => 2,
        }] += 1;
    }
    let (certified, fell_back) = fast_prepared.lowrank_counts();
    assert_eq!(certified + fell_back, grid.len());
    eprintln!(
        "{}: {certified} of {} pixels certified; converge/diverge/marginal {verdicts:?}",
        p.name,
        grid.len()
    );
    certified
}

/// k = 48 with one feature that never fires on φ (exact zero eigenvalues of Â, which
/// the rule's zero band skips), and k = 60 without: the low-rank path agrees with the
/// full path everywhere, and certifies most pixels itself (so the comparison is of the
/// low-rank path, not of its fallback).
#[test]
fn lowrank_rates_equal_the_full_path() {
    for (p, eta) in [
        (critic_like(48, 400, 120, 0.9, Some(5), 1), 1e-3),
        (critic_like(60, 500, 150, 0.7, None, 2), 1e-2),
    ] {
        let n = 13;
        let certified = compare(&p, n, eta);
        assert!(
            certified * 10 >= n * n,
            "{}: only {certified} of {} pixels certified",
            p.name,
            n * n
        );
    }
}

/// Single pixels give what they give inside a grid (no dependence on neighbours or
/// threads): the path's result is a function of (problem, α, β).
#[test]
fn lowrank_pixel_alone_equals_pixel_in_grid() {
    let p = critic_like(48, 400, 120, 0.9, Some(5), 1);
    let prepared = Prepared::with_rate_path(&p, RatePath::LowRank);
    let settings = SolveSettings {
        iters: 5_000,
        ..SolveSettings::default()
    };
    let pts = [(0.0, 0.0), (0.5, 0.5), (1.0, 0.0), (-0.7, 1.3), (2.0, 2.0)];
    let many = prepared.solve_many(&pts, &settings);
    for (&(a, b), m) in pts.iter().zip(&many) {
        let one = prepared.solve(a, b, &settings);
        assert_eq!(one.rate.to_bits(), m.rate.to_bits(), "({a}, {b})");
        assert_eq!(one.raw_rate.to_bits(), m.raw_rate.to_bits(), "({a}, {b})");
    }
}

/// The spectral path (every eigenvalue and θ_T from A₀'s eigenbasis) against the full
/// path on the same problems: rates and raw rates within 1e-12 per update, the same
/// verdicts, ln V̄ within 1e-7 wherever it is above the floor, and most pixels' rates
/// from the spectral path itself (so the comparison is not of its fallbacks). θ_T:
/// from the expansion at most pixels of the k = 60 problem; the k = 48 one, whose
/// dead feature makes Â defective at most pixels (its eigenvectors do not span), must
/// hand those to the dense power (the expansion's span check).
#[test]
fn spectral_path_equals_the_full_path() {
    for (p, eta, theta_min) in [
        (critic_like(48, 400, 120, 0.9, Some(5), 1), 1e-3, 0.0),
        (critic_like(60, 500, 150, 0.7, None, 2), 1e-2, 0.5),
    ] {
        let (grid, settings, full) = full_grid(&p, 13, eta);
        let prepared = Prepared::with_rate_path(&p, RatePath::Spectral);
        assert!(prepared.uses_lowrank(), "{}: the path must apply", p.name);
        let spec = grid.solve_prepared(&prepared, &settings, &|_| {});
        let (mut d_rate, mut d_ln) = (0.0f64, 0.0f64);
        for ((f, q), i) in full.pixels.iter().zip(&spec.pixels).zip(0..) {
            let at = format!("{} pixel {i}: full {f:?}, spectral {q:?}", p.name);
            assert!((f.rate - q.rate).abs() <= 1e-12, "{at}");
            assert!((f.raw_rate - q.raw_rate).abs() <= 1e-12, "{at}");
            assert_eq!(f.verdict, q.verdict, "{at}");
            assert!((f.floor - q.floor).abs() <= 1e-9, "{at}");
            if f.ln_vbar > f.floor + 1.0 {
                assert!((f.ln_vbar - q.ln_vbar).abs() <= 1e-7, "{at}");
                d_ln = d_ln.max((f.ln_vbar - q.ln_vbar).abs());
            }
            d_rate = d_rate.max((f.rate - q.rate).abs());
        }
        let (certified, _) = prepared.lowrank_counts();
        let theta = prepared.spectral_count();
        eprintln!(
            "{}: rates certified {certified}, θ_T spectral {theta} of {}; max |Δrate| {d_rate:.1e}, max |Δ ln V̄| {d_ln:.1e}",
            p.name,
            grid.len()
        );
        assert!(
            certified * 2 >= grid.len(),
            "{}: {certified} certified",
            p.name
        );
        assert!(
            theta as f64 >= theta_min * grid.len() as f64,
            "{}: θ_T spectral at {theta}",
            p.name
        );
    }
}

/// A spectral pixel's bits are a function of (problem, α, β): the same inside a
/// coarse grid, inside a fine grid that shares it, alone, and on one thread or two
/// (the warm starts come from a fixed lattice of anchors, not from neighbours).
#[test]
fn spectral_pixel_bits_do_not_depend_on_the_grid_or_threads() {
    let p = critic_like(48, 400, 120, 0.9, Some(5), 1);
    let settings = SolveSettings {
        iters: 5_000,
        ..SolveSettings::default()
    };
    let axis = |count| Axis {
        lo: -1.0,
        hi: 2.0,
        count,
    };
    let solve = |count: usize, threads: usize| {
        let grid = Grid::new(&axis(count), &axis(count));
        let prepared = Prepared::with_rate_path(&p, RatePath::Spectral);
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| grid.solve_prepared(&prepared, &settings, &|_| {}))
    };
    let bits = |r: &crossnorm::linear::PixelResult| {
        (
            r.rate.to_bits(),
            r.raw_rate.to_bits(),
            r.ln_vbar.to_bits(),
            r.verdict,
        )
    };
    let coarse = solve(7, 1);
    let coarse2 = solve(7, 2);
    let fine = solve(13, 2);
    for i in 0..7 {
        for j in 0..7 {
            let c = &coarse.pixels[i * 7 + j];
            assert_eq!(
                bits(c),
                bits(&coarse2.pixels[i * 7 + j]),
                "({i}, {j}), 1 vs 2 threads"
            );
            assert_eq!(
                bits(c),
                bits(&fine.pixels[2 * i * 13 + 2 * j]),
                "({i}, {j}) in the fine grid"
            );
        }
    }
    let prepared = Prepared::with_rate_path(&p, RatePath::Spectral);
    for &(a, b) in &[(0.5, 0.5), (-0.5, 1.5), (2.0, -1.0)] {
        let one = prepared.solve(a, b, &settings);
        let idx = |x: f64| ((x + 1.0) / 0.5).round() as usize;
        assert_eq!(
            bits(&one),
            bits(&coarse.pixels[idx(b) * 7 + idx(a)]),
            "({a}, {b}) alone"
        );
    }
}
