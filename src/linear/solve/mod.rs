//! Solving one pixel: ln V̄ after T expected TD(0) updates, the growth rate and a verdict.
//!
//! For a recentering m the expected semi-gradient update is
//!
//! ```text
//! θ ← θ + η (Â θ + b̂),     V(row) = θᵀ(φ − m),     V̄ = Σₑ wₑ |V(e)|
//! ```
//!
//! * [`Method::Iterate`] runs that loop literally: the reference.
//! * [`Method::Power`] computes the same θ_T from the augmented matrix
//!   `[[I + ηK, u], [0, 1]]` raised to T by repeated squaring, rescaling every product
//!   and keeping its log-scale, so a divergent pixel gives a finite ln V̄.
//!
//! **The rank-n form.** θ only ever moves inside span{φ̂ᵢ}: Âθ + b̂ = Σᵢ dᵢ φ̂ᵢ δᵢ(θ) with
//! δᵢ(θ) = rᵢ + (γφ̂'ᵢ − φ̂ᵢ)ᵀθ. Writing θ_t = θ₀ + Φ̂ᵀ c_t (c₀ = 0, c ∈ ℝⁿ) gives
//!
//! ```text
//! c ← c + η (D G Φ̂ᵀ c + D (r + G θ₀)),     G = γ Φ̂' − Φ̂  (n × k)
//! ```
//!
//! an n-dimensional system with the same nonzero spectrum as Â (the nonzero eigenvalues
//! of F·DG and DG·F agree). When a tabular problem has fewer rows than features (a
//! 7-state Baird variant with 64 random features) the solver works with n + 1 instead
//! of k + 1 dimensions — the same θ_T, hundreds of times cheaper.
//!
//! **Growth rate.** The asymptotic ln-growth per update is max ln|1 + ηλ| over the
//! eigenvalues λ of K (= Â, or DGΦ̂ᵀ in the rank-n form) whose eigenvectors predictions
//! can see (‖H v‖ > [`VISIBLE_TOL`]·‖H‖‖v‖, H the map from system state to V).
//! Eigenvalue-1 directions (λ = 0) hold their component fixed and do not decide the
//! verdict; invisible ones (Baird: 8 features, 7 states; recentering adds more) never
//! reach V. So the raw spectral radius of I + ηÂ is exactly 1 at α = β = ½ on Baird,
//! yet the rate is negative and V̄ → 0.
//!
//! **Floor.** Rounding in θ (size ‖θ‖) accumulates like a random walk over T updates,
//! so below ln(ε √T ‖θ‖ max‖φ̂ₑ‖) the two methods disagree and ln V̄ is noise.
//!
//! **Layout.** This module dispatches; the work is done by two paths that share one
//! rule ([`rate`]) and one set of rounding-critical primitives (`arith`, `qr`):
//! * `scalar`: one pixel at a time, any problem (the reference);
//! * `lanes`: sixteen pixels at a time for small rank-n problems (Baird and its
//!   random-feature variants), with its lane type in `simd`. Lanes give the scalar
//!   path's rates bit for bit; lanes whose rate needs eigenvectors are handed back
//!   here and take the scalar rate.
mod algo_lanes;
pub mod algorithm;
mod arith;
mod lanes;
mod lowrank;
pub mod phases;
mod qr;
mod rate;
mod scalar;
mod simd;

use std::sync::atomic::{AtomicUsize, Ordering};

pub use lanes::time_squarings;
pub use simd::kernel_name;

use serde::{Deserialize, Serialize};

use super::problem::Problem;
use rate::{DroppedFeatures, Measured, Rule};

pub use rate::{
    lambda_star as lambda_star_of, verdict_of, PixelResult, Verdict, AMBIGUOUS, LN_ZERO,
    VISIBLE_TOL, ZERO_TOL,
};
pub use scalar::{iterate_theta, Method};

/// Pixels the batched path solves at once; grid work items are multiples of it.
pub const BATCH: usize = simd::LANES;

/// Solver settings; defaults are the paper's (η = 10⁻³, T = 50 000, power).
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct SolveSettings {
    pub eta: f64,
    pub iters: u64,
    pub method: Method,
    /// |rate| ≤ this (per update) is `marginal`: numerically indistinguishable from 0.
    /// Rates are ln|1 + ηλ| from eigenvalues accurate to about ε‖Â‖, so 10⁻¹² is
    /// far above noise, yet far below real slow modes (off the line α + β = 1, Baird
    /// has modes at −3·10⁻¹⁰ per update: they do converge, over ~10¹⁰ updates).
    pub marginal_tol: f64,
}

impl Default for SolveSettings {
    fn default() -> Self {
        SolveSettings {
            eta: 1e-3,
            iters: 50_000,
            method: Method::Power,
            marginal_tol: 1e-12,
        }
    }
}

/// Solve one (α, β) pixel of the problem as given (inert features kept: see
/// [`Prepared`] for many pixels).
pub fn solve_pixel(
    problem: &Problem,
    alpha: f64,
    beta: f64,
    settings: &SolveSettings,
) -> PixelResult {
    Prepared::plain(
        std::borrow::Cow::Borrowed(problem),
        DroppedFeatures::default(),
    )
    .solve(alpha, beta, settings)
}

/// The growth rate alone (no T-step solve): (rate, raw_rate) as in [`PixelResult`],
/// and its verdict. This is what stress sweeps call per MDP and point.
pub fn growth_rate(
    problem: &Problem,
    alpha: f64,
    beta: f64,
    settings: &SolveSettings,
) -> (f64, f64, Verdict) {
    let m = problem.moments.mixture(alpha, beta);
    let (rate, raw) = scalar::growth_rate(problem, &m, settings.eta);
    (rate, raw, verdict_of(rate, settings.marginal_tol))
}

/// λ*(α, β): the smallest ℓ2 λ ≥ 0 for which the pixel converges, exact from the
/// eigenvalues the rate rule counts ([`rate::lambda_star`]: 0 if it converges already,
/// +∞ if no λ does, NaN if no eigenvalue counts). `problem` is the problem without ℓ2.
pub fn lambda_star(problem: &Problem, alpha: f64, beta: f64, settings: &SolveSettings) -> f64 {
    let m = problem.moments.mixture(alpha, beta);
    let values = scalar::counted_eigenvalues(problem, &m, settings.eta);
    rate::lambda_star(&values, settings.eta, settings.marginal_tol)
}

/// A problem prepared for many pixels: its inert features
/// ([`Problem::inert_features`], e.g. ReLU units that never fire on a buffer) are
/// dropped once. Each pixel's ln V̄, rate and verdict are those of the full problem
/// (inert directions have λ = 0 and are invisible); `raw_rate` counts their
/// eigenvalue 1 and the floor their share of ‖θ‖. On a 20k-step Walker2d critic 39 of
/// 257 features are inert: the pixel cost falls with k³, and the evaluation Gram
/// matrix, singular with them, becomes definite, so eigenvalues alone decide the rate.
pub struct Prepared<'a> {
    problem: std::borrow::Cow<'a, Problem>,
    dropped: DroppedFeatures,
    /// The low-rank rate path's per-problem part, when it is used.
    lowrank: Option<lowrank::LowRank>,
    /// Pixels whose rate the low-rank path certified, and those it handed back.
    certified: AtomicUsize,
    fell_back: AtomicUsize,
    /// Whether θ_T is tried from the spectral expansion before the dense power, and
    /// the pixels whose θ_T it gave.
    spectral: bool,
    theta_spectral: AtomicUsize,
    /// An algorithm other than TD(0) ([`algorithm`]): its pixels take its dense path.
    algorithm: Option<algorithm::AlgorithmProblem>,
    /// A grid over two parameters other than (α, β): pixel (x, y) sets them on a base.
    params: Option<ParamGrid>,
}

/// The axes of a grid over any two parameters ([`algorithm::Param`]): pixel (x, y) is
/// `base` with `x` set to the first value and `y` to the second.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamGrid {
    pub x: algorithm::Param,
    pub y: algorithm::Param,
    pub base: algorithm::PixelParams,
}

/// Which way the rates of full-form pixels are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RatePath {
    /// The spectral path for problems with at least [`LOWRANK_MIN_K`] features (after
    /// inert ones are dropped), the full eigenvalue path otherwise.
    Auto,
    /// Every pixel's eigenvalues from its dense Â and θ_T from the dense power (the
    /// reference).
    Full,
    /// The low-rank rates whatever k (falling back per pixel where they cannot be
    /// certified), θ_T from the dense power.
    LowRank,
    /// θ_T and every eigenvalue from A₀'s eigenbasis whatever k, falling back per
    /// pixel to the dense power (θ_T) and to the low-rank then the full rates.
    Spectral,
}

/// From this many features on, `RatePath::Auto` takes the spectral path (with the
/// low-rank rates as its first fallback); the size from which the full path switches
/// to blocked QR (docs/performance.md).
pub const LOWRANK_MIN_K: usize = 64;

impl<'a> Prepared<'a> {
    pub fn new(problem: &'a Problem) -> Prepared<'a> {
        Self::with_rate_path(problem, RatePath::Auto)
    }

    /// [`Prepared::new`] with the rate path chosen (the benchmark and tests compare them).
    pub fn with_rate_path(problem: &'a Problem, path: RatePath) -> Prepared<'a> {
        let drop = problem.inert_features();
        let mut prepared = if drop.is_empty() {
            Self::plain(
                std::borrow::Cow::Borrowed(problem),
                DroppedFeatures::default(),
            )
        } else {
            Self::plain(
                std::borrow::Cow::Owned(problem.without_features(&drop)),
                DroppedFeatures {
                    count: drop.len(),
                    theta0_sq: drop.iter().map(|&j| problem.theta0[j].powi(2)).sum(),
                },
            )
        };
        prepared.choose_rate_path(path);
        prepared
    }

    /// Builds the low-rank path's per-problem part if `path` asks for it and the
    /// problem is in the full form: only there (K = Â) has K the rank-2 structure; the
    /// rank-n form of a tabular problem with fewer rows than features is small anyway.
    fn choose_rate_path(&mut self, path: RatePath) {
        let p: &Problem = &self.problem;
        let full_form = p.rows.as_ref().is_none_or(|r| r.phi.nrows() >= p.k());
        let wanted = match path {
            RatePath::Full => false,
            RatePath::LowRank | RatePath::Spectral => true,
            RatePath::Auto => p.k() >= LOWRANK_MIN_K,
        };
        self.spectral = path != RatePath::LowRank;
        self.lowrank = if wanted && full_form {
            lowrank::LowRank::new(p)
        } else {
            None
        };
    }

    fn plain(problem: std::borrow::Cow<'a, Problem>, dropped: DroppedFeatures) -> Prepared<'a> {
        Prepared {
            problem,
            dropped,
            lowrank: None,
            certified: AtomicUsize::new(0),
            fell_back: AtomicUsize::new(0),
            spectral: false,
            theta_spectral: AtomicUsize::new(0),
            algorithm: None,
            params: None,
        }
    }

    /// The problem prepared for a grid over `grid`'s two parameters: every pixel, TD(0)'s
    /// included, on the algorithm's dense path with its own parameters.
    pub fn with_params(
        problem: &'a Problem,
        algorithm: algorithm::AlgorithmProblem,
        grid: ParamGrid,
    ) -> Prepared<'a> {
        let mut p = Prepared::plain(
            std::borrow::Cow::Borrowed(problem),
            DroppedFeatures::default(),
        );
        p.algorithm = Some(algorithm);
        p.params = Some(grid);
        p
    }

    /// The two parameters of the grid, when they are not (α, β).
    pub fn param_grid(&self) -> Option<&ParamGrid> {
        self.params.as_ref()
    }

    /// The problem prepared for `algorithm` with ℓ2 coefficient `l2`: TD(0) is
    /// [`Prepared::with_l2`] (its own paths, bit for bit); any other algorithm solves
    /// every pixel on its dense path ([`algorithm::AlgorithmProblem`], which adds ℓ2 to
    /// the θ-step itself). `algorithm` must have been made from `problem` with `l2`.
    pub fn for_algorithm(
        problem: &'a Problem,
        l2: f64,
        algorithm: Option<algorithm::AlgorithmProblem>,
    ) -> Prepared<'a> {
        match algorithm {
            Some(a) if !a.settings().is_td0() => {
                let mut p = Prepared::plain(
                    std::borrow::Cow::Borrowed(problem),
                    DroppedFeatures::default(),
                );
                p.algorithm = Some(a);
                p
            }
            _ => Prepared::with_l2(problem, l2),
        }
    }

    /// The algorithm solved, when it is not TD(0).
    pub fn algorithm(&self) -> Option<&algorithm::AlgorithmProblem> {
        self.algorithm.as_ref()
    }

    /// The problem prepared, then given the ℓ2 term −λθ
    /// ([`crate::linear::transform::with_l2`]) after its inert features were dropped (so
    /// a buffer keeps the speed of the smaller system; they stay invisible).
    pub fn with_l2(problem: &'a Problem, lambda: f64) -> Prepared<'a> {
        let base = Prepared::new(problem);
        if lambda == 0.0 {
            return base;
        }
        // C + λI keeps Â(α, β) = A₀ − λI + P S Pᵀ: the low-rank path applies as before.
        let mut prepared = Prepared::plain(
            std::borrow::Cow::Owned(crate::linear::transform::with_l2(&base.problem, lambda)),
            base.dropped,
        );
        prepared.choose_rate_path(RatePath::Auto);
        prepared
    }

    /// The problem the pixels are solved on (inert features dropped).
    pub fn problem(&self) -> &Problem {
        &self.problem
    }

    /// λ*(α, β) of the prepared problem ([`lambda_star`]).
    pub fn lambda_star(&self, alpha: f64, beta: f64, settings: &SolveSettings) -> f64 {
        lambda_star(&self.problem, alpha, beta, settings)
    }

    /// How many inert features were dropped.
    pub fn dropped(&self) -> usize {
        self.dropped.count
    }

    /// Pixels solved so far whose θ_T came from the spectral expansion.
    pub fn spectral_count(&self) -> usize {
        self.theta_spectral.load(Ordering::Relaxed)
    }

    /// Whether the low-rank rate path is in use for this problem.
    pub fn uses_lowrank(&self) -> bool {
        self.lowrank.is_some()
    }

    /// (certified, fell back): pixels solved so far whose rate the low-rank path
    /// certified, and those it handed to the full eigenvalue path.
    pub fn lowrank_counts(&self) -> (usize, usize) {
        (
            self.certified.load(Ordering::Relaxed),
            self.fell_back.load(Ordering::Relaxed),
        )
    }

    pub fn solve(&self, alpha: f64, beta: f64, settings: &SolveSettings) -> PixelResult {
        self.solve_many(&[(alpha, beta)], settings)[0]
    }

    /// Solve several pixels (α, β): small rank-n problems [`BATCH`] at a time (the
    /// lane path), others one by one. Each pixel's result depends only on (problem,
    /// α, β): a single pixel goes the same way as a grid of them.
    pub fn solve_many(&self, pts: &[(f64, f64)], settings: &SolveSettings) -> Vec<PixelResult> {
        let p: &Problem = &self.problem;
        if let Some(a) = &self.algorithm {
            let params: Vec<algorithm::PixelParams> = match &self.params {
                Some(g) => pts
                    .iter()
                    .map(|&(x, y)| g.base.with(g.x, x).with(g.y, y))
                    .collect(),
                None => pts
                    .iter()
                    .map(|&(al, be)| a.params(p, al, be, settings.eta))
                    .collect(),
            };
            return self.solve_algorithm(a, &params, settings);
        }
        let rule = Rule::new(
            arith::norm(&p.theta0),
            &self.dropped,
            settings.iters,
            settings.marginal_tol,
        );
        if settings.method == Method::Power && lanes::fits(p) {
            pts.chunks(BATCH)
                .flat_map(|c| lanes::measure(p, c, settings.eta, settings.iters))
                .zip(pts)
                .map(|(lane, &(a, b))| {
                    let rates = lane.rates.unwrap_or_else(|| {
                        let m = p.moments.mixture(a, b);
                        scalar::rates(p, self.dropped.count > 0, &m, settings.eta)
                    });
                    rule.result(Measured {
                        ln_vbar: lane.ln_vbar,
                        ln_theta: lane.ln_theta,
                        rates,
                        max_phi: lane.max_phi,
                    })
                })
                .collect()
        } else {
            let (eta, iters, method) = (settings.eta, settings.iters, settings.method);
            let fast = self.lowrank.as_ref().map(|lr| (lr, self.spectral));
            pts.iter()
                .map(|&pt| {
                    let (measured, path) =
                        scalar::pixel(p, &self.dropped, pt, eta, iters, method, fast);
                    if fast.is_some() {
                        if path.theta_spectral {
                            self.theta_spectral.fetch_add(1, Ordering::Relaxed);
                        }
                        let counter = if path.rates_certified {
                            &self.certified
                        } else {
                            &self.fell_back
                        };
                        counter.fetch_add(1, Ordering::Relaxed);
                    }
                    rule.result(measured)
                })
                .collect()
        }
    }

    /// Pixels of an algorithm other than TD(0), each with all its parameters: runs of
    /// consecutive pixels that share every parameter but (α, β) go through the lane
    /// path where it applies ([`algo_lanes::fits`]), the others through the dense
    /// reference path. A pixel's result depends only on its own parameters.
    fn solve_algorithm(
        &self,
        a: &algorithm::AlgorithmProblem,
        params: &[algorithm::PixelParams],
        settings: &SolveSettings,
    ) -> Vec<PixelResult> {
        let p: &Problem = &self.problem;
        let shared = |q: &algorithm::PixelParams| algorithm::PixelParams {
            alpha: 0.0,
            beta: 0.0,
            ..*q
        };
        let rule = Rule::new(
            algo_lanes::start_norm(p, a),
            &DroppedFeatures::default(),
            settings.iters,
            settings.marginal_tol,
        );
        let mut out = Vec::with_capacity(params.len());
        let mut start = 0;
        while start < params.len() {
            let base = shared(&params[start]);
            let len = params[start..]
                .iter()
                .take_while(|q| shared(q) == base)
                .count();
            let run = &params[start..start + len];
            start += len;
            if settings.method != Method::Power || !algo_lanes::fits(p, a, &base) {
                out.extend(run.iter().map(|q| a.solve_params(p, q, settings)));
                continue;
            }
            let w = a.trace_for(p, &base);
            let pts: Vec<(f64, f64)> = run.iter().map(|q| (q.alpha, q.beta)).collect();
            for (c, qs) in pts.chunks(BATCH).zip(run.chunks(BATCH)) {
                let lanes = algo_lanes::measure(p, a, &base, w.as_deref(), c, settings.iters);
                out.extend(lanes.iter().zip(qs).map(|(lane, q)| {
                    let rates = lane.rates.unwrap_or_else(|| a.rates_params(p, q));
                    rule.result(Measured {
                        ln_vbar: lane.ln_vbar,
                        ln_theta: lane.ln_state,
                        rates,
                        max_phi: lane.max_phi,
                    })
                }));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::lanes::tests::points;
    use super::*;
    use crate::linear::problem::Rows;
    use crate::linear::{baird, random};
    use faer::Mat;
    use rand::{Rng, SeedableRng};

    /// The pixels by the dispatcher (the lanes, for problems that fit).
    fn solve_pixel_many(p: &Problem, pts: &[(f64, f64)], s: &SolveSettings) -> Vec<PixelResult> {
        Prepared::plain(std::borrow::Cow::Borrowed(p), DroppedFeatures::default())
            .solve_many(pts, s)
    }

    /// One pixel by the scalar path, whatever the problem.
    fn scalar_pixel(p: &Problem, a: f64, b: f64, s: &SolveSettings) -> PixelResult {
        let d = DroppedFeatures::default();
        let rule = Rule::new(arith::norm(&p.theta0), &d, s.iters, s.marginal_tol);
        rule.result(scalar::pixel(p, &d, (a, b), s.eta, s.iters, Method::Power, None).0)
    }

    /// A random tabular problem with n rows of k > n features, non-zero rewards and θ₀.
    fn random_rows(n: usize, k: usize, seed: u64) -> Problem {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let w: Vec<f64> = (0..n).map(|_| rng.random_range(0.2..1.0)).collect();
        let s: f64 = w.iter().sum();
        let rows = Rows {
            weights: w.iter().map(|x| x / s).collect(),
            phi: Mat::from_fn(n, k, |_, _| rng.random_range(-1.0..2.0)),
            next_phi: Mat::from_fn(n, k, |_, _| rng.random_range(-1.0..2.0)),
            reward: (0..n).map(|_| rng.random_range(-1.0..1.0)).collect(),
        };
        let theta0 = (0..k).map(|_| rng.random_range(-2.0..2.0)).collect();
        Problem::from_rows(format!("rows-{n}x{k}"), 0.9, rows, theta0).unwrap()
    }

    fn problems() -> Vec<Problem> {
        let mut ps = vec![baird::problem()];
        for (k, dist, seed) in [
            (8, random::FeatureDist::Uniform, 1),
            (12, random::FeatureDist::Gaussian, 2),
            (64, random::FeatureDist::Gaussian, 1),
        ] {
            ps.push(random::random_baird(k, dist, seed).to_problem().unwrap());
        }
        for n in 1..=7 {
            ps.push(random_rows(n, n + 1 + n % 3, 40 + n as u64));
        }
        ps
    }

    /// Rates, raw rates and verdicts are those of the scalar path bit for bit; ln V̄
    /// and the floor agree to rounding (an absolute error in V̄ within 10 floors) wherever
    /// ln V̄ is above the floor, and pixels below it stay near it.
    #[test]
    fn lanes_match_the_scalar_path() {
        for p in problems() {
            for iters in [1u64, 7, 1000, 50_000] {
                let settings = SolveSettings {
                    iters,
                    ..SolveSettings::default()
                };
                assert!(lanes::fits(&p), "{}", p.name);
                let pts = points();
                let got = solve_pixel_many(&p, &pts, &settings);
                for (&(a, b), g) in pts.iter().zip(&got) {
                    let w = scalar_pixel(&p, a, b, &settings);
                    let at = format!("{} T={iters} (α, β) = ({a}, {b}): {g:?} vs {w:?}", p.name);
                    assert_eq!(g.rate.to_bits(), w.rate.to_bits(), "{at}");
                    assert_eq!(g.raw_rate.to_bits(), w.raw_rate.to_bits(), "{at}");
                    assert_eq!(g.verdict, w.verdict, "{at}");
                    assert!((g.floor - w.floor).abs() < 1e-9, "{at}");
                    if w.ln_vbar > w.floor + 1.0 {
                        // Rounding differences are absolute errors in V̄ of the size of
                        // the floor e^floor: relative to V̄, e^(floor − ln V̄).
                        let tol =
                            1e-9 * w.ln_vbar.abs().max(1.0) + 10.0 * (w.floor - w.ln_vbar).exp();
                        assert!((g.ln_vbar - w.ln_vbar).abs() < tol, "{at}");
                    } else {
                        assert!(g.ln_vbar < g.floor + 2.0, "{at}");
                    }
                }
            }
        }
    }

    /// A lane whose eigenvalue lies in the ambiguous band takes the scalar rate.
    /// Two rows of three features built so that at m = 0 (α = β = 0)
    /// K = D G Φ̂ᵀ = [[0, 1], [δ, 0]] exactly: eigenvalues ±√δ = ±2·10⁻⁸, between
    /// ZERO_TOL and AMBIGUOUS (‖K‖ ≈ 1; δ = 4·10⁻¹⁶ is just above the QR's
    /// deflation threshold ε‖K‖, so it is not rounded to a zero).
    #[test]
    fn ambiguous_lanes_take_the_scalar_rate() {
        let (gamma, delta) = (0.5, 4e-16);
        // φ₁ = e₁, φ₂ = e₂; g = γφ' − φ with g₁ = 2e₂, g₂ = 2δ e₁ + e₃ (d = ½, ½).
        let phi = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let g = [[0.0, 2.0, 0.0], [2.0 * delta, 0.0, 1.0]];
        let rows = Rows {
            weights: vec![0.5, 0.5],
            phi: Mat::from_fn(2, 3, |i, j| phi[i][j]),
            next_phi: Mat::from_fn(2, 3, |i, j| (g[i][j] + phi[i][j]) / gamma),
            reward: vec![0.1, -0.2],
        };
        let p = Problem::from_rows("ambiguous", gamma, rows, vec![1.0, -1.0, 0.5]).unwrap();
        let lane = lanes::measure(&p, &[(0.0, 0.0)], 1e-3, 1000)[0];
        assert!(
            lane.rates.is_none(),
            "the lane should defer to the scalar rate"
        );
        let s = SolveSettings {
            iters: 1000,
            ..SolveSettings::default()
        };
        let got = solve_pixel(&p, 0.0, 0.0, &s);
        let want = scalar_pixel(&p, 0.0, 0.0, &s);
        assert_eq!(
            got.rate.to_bits(),
            want.rate.to_bits(),
            "{got:?} vs {want:?}"
        );
        assert_eq!(got.raw_rate.to_bits(), want.raw_rate.to_bits());
        assert_eq!(got.verdict, want.verdict);
    }

    /// A pixel's result does not depend on its lane or on the other pixels of its batch.
    #[test]
    fn batch_neighbours_do_not_matter() {
        let p = baird::problem();
        let s = SolveSettings::default();
        let pts = points();
        for (i, &pt) in pts.iter().enumerate().take(40) {
            let alone = solve_pixel(&p, pt.0, pt.1, &s);
            let mut batch: Vec<(f64, f64)> = pts[i + 1..i + 8].to_vec();
            batch.insert(i % 8, pt);
            let among = solve_pixel_many(&p, &batch, &s)[i % 8];
            for (x, y) in [
                (alone.ln_vbar, among.ln_vbar),
                (alone.rate, among.rate),
                (alone.raw_rate, among.raw_rate),
                (alone.floor, among.floor),
            ] {
                assert_eq!(x.to_bits(), y.to_bits(), "pixel {pt:?}");
            }
        }
    }
}
