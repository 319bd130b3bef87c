//! Sixteen pixels at a time for the algorithms beyond TD(0) ([`super::algorithm`]) on
//! small MDP problems: the lane machinery of [`super::lanes`] (pixel innermost, the
//! squarings with folded rescaling, the lockstep Hessenberg QR) applied to each
//! algorithm's map in the span of the recentered rows.
//!
//! **The reduced map.** On an MDP problem with n < k rows (Baird, random-baird, a small
//! MDP file) every update of θ, w and θ̄ lies in the span of the recentered rows
//! Φ̂ = Φ − 1mᵀ (Φ̂′ = PΦ̂, so Φ̂′ᵀ = Φ̂ᵀPᵀ): θ = θ₀ + Φ̂ᵀc, w = Φ̂ᵀe, θ̄ = θ₀ + Φ̂ᵀc̄.
//! With H = Φ̂Φ̂ᵀ, KG = GΦ̂ᵀ (G = γΦ̂′ − Φ̂), X = Φ̂′Φ̂ᵀ, g₀ = Gθ₀ and δ₀ = r + g₀:
//! - `td-lambda`, `etd` (state c, dimension n): Δc = ηW(δ₀ + KG c), W = D(I − γλP)⁻¹ or
//!   diag(f)(I − γλP)⁻¹ (the prepared [`super::algorithm::AlgorithmProblem`]'s weights);
//! - `tdc` (c, e; 2n): Δc = ηD(δ₀ + KG c) − ηγPᵀDHe, Δe = η_w D(δ₀ + KG c) − η_w DHe;
//! - `gtd2`: Δc = η(I − γPᵀ)DHe, Δe as TDC;
//! - `target` with Polyak τ (c, c̄; 2n): Δc = ηD(δ₀ + γX c̄ − H c) with
//!   δ₀ here r + γΦ̂′θ₀ − Φ̂θ₀ (= r + g₀), Δc̄ = τ(c + Δc − c̄).
//!
//! The k-dimensional (or 2k) dense map of the reference path has, besides this map's
//! eigenvalues, only directions outside the span: eigenvalue 0 (TD(λ), ETD, TDC, GTD2,
//! θ-directions of `target`) or −τ (θ̄-directions of `target`), neither visible.
//!
//! **Visibility.** V = Φ̂θ = Φ̂θ₀ + Hc sees an eigenvector iff Hc ≠ 0. An eigenvector with
//! Hc = 0 has Φ̂ᵀc = 0, so KG c = (γP − I)Hc = 0 and X c = PHc = 0, which leaves:
//! TD(λ)/ETD: Kx = 0, eigenvalue 0; TDC/GTD2: λe = −η_w DHe, so λ = −η_w μ for an
//! eigenvalue μ of DH (or 0); `target`: λ = −τ (or 0). So the rate is the largest
//! ln|1 + λ| over the eigenvalues above the zero band, as long as the largest is not
//! within [`EXCLUDED_TOL`] of one of those values (for TDC with H invertible: unless the
//! eigenvector of DH at μ is one Pᵀ does not annihilate, so the mode is visible; GTD2
//! with H invertible has no invisible mode) nor in the ambiguous band of the rate rule
//! (a zero moved by rounding): such lanes, and those whose QR did not converge, are
//! handed back without a rate, and the dispatcher takes the dense path's (eigenvectors
//! decide there). Eigenvalues other than the largest do not set the rate, so where they
//! lie does not matter.
//!
//! Lanes never mix: a pixel's result depends only on (problem, algorithm, α, β). ln V̄
//! and the rates agree with the dense reference path to rounding (tested), not bit for
//! bit (a different, smaller matrix is squared).
use super::super::problem::Problem;
use super::algorithm::{Algorithm, AlgorithmProblem, PixelParams};
use super::arith::sum_init;
use super::lanes::{apply, hessenberg, hessenberg_qr, square};
use super::rate::{eigenvalue_rates, raw_rate_floor, AMBIGUOUS, LN_ZERO, ZERO_TOL};
use super::simd::{dot, dot_shared, LaneVec, AVX2, AVX512, LANES, ONE, PORTABLE, ZERO};
use faer::Mat;

/// Storage size of a reduced matrix: the augmented 2n + 1 system fits for n ≤ 7.
const M: usize = 16;
/// Storage of the n × n DH whose spectrum TDC/GTD2 exclude.
const MS: usize = 8;
/// H counts as invertible where DH's eigenvalues span less than 10⁶ in modulus.
const H_INVERTIBLE: f64 = 1e-6;

/// How close (relative to max(‖K‖_F, |value|)) the largest eigenvalue may come to a
/// value that invisible directions can have before the lane is handed back.
pub(super) const EXCLUDED_TOL: f64 = 1e-6;

/// Whether the lanes take this (problem, algorithm): a rank-n MDP problem of at most 7
/// rows of positive weight, evaluated on its rows, whose transitions are valid; no ℓ2
/// (−ℓ2θ₀ leaves the span); target networks with Polyak averaging (a hard copy takes
/// the dense path).
pub(super) fn fits(problem: &Problem, algorithm: &AlgorithmProblem, params: &PixelParams) -> bool {
    let Some(rows) = &problem.rows else {
        return false;
    };
    let n = rows.phi.nrows();
    let s = &params.algorithm;
    let reduced = match s.algorithm {
        Algorithm::Td0 => return false,
        Algorithm::TdLambda | Algorithm::Etd => n,
        Algorithm::Tdc | Algorithm::Gtd2 => 2 * n,
        Algorithm::Target if s.target_period.is_none() => 2 * n,
        Algorithm::Target => return false,
    };
    n >= 1
        && n < problem.k()
        && reduced < M
        && params.l2 == 0.0
        && algorithm.transitions_valid()
        && problem.eval_weights.len() == n
        && problem.eval_phi.nrows() == n
        && (0..n).all(|i| (0..problem.k()).all(|j| problem.eval_phi[(i, j)] == rows.phi[(i, j)]))
        && rows.weights.iter().all(|w| *w > 0.0)
}

/// What the lanes measure of one pixel.
#[derive(Clone, Copy, Debug)]
pub(super) struct AlgoLaneResult {
    pub ln_vbar: f64,
    /// ln of the norm of the whole state (θ, and w or θ̄ where the algorithm has them).
    pub ln_state: f64,
    pub max_phi: f64,
    /// (rate, raw rate); None where the dense path must decide (see the module docs).
    pub rates: Option<(f64, f64)>,
}

/// ‖z₀‖ of the dense path's start: ‖θ₀‖, or √2‖θ₀‖ for `target` (θ̄₀ = θ₀).
pub(super) fn start_norm(problem: &Problem, algorithm: &AlgorithmProblem) -> f64 {
    let t = super::arith::norm(&problem.theta0);
    if algorithm.settings().algorithm == Algorithm::Target {
        std::f64::consts::SQRT_2 * t
    } else {
        t
    }
}

struct Batch<'a> {
    problem: &'a Problem,
    algorithm: &'a AlgorithmProblem,
    /// The parameters every lane shares (all but α and β).
    params: &'a PixelParams,
    /// TD(λ)/ETD: W(I − γλP)⁻¹ at these parameters.
    w: Option<&'a Mat<f64>>,
    alpha: LaneVec,
    beta: LaneVec,
    iters: u64,
}

/// Measure up to [`LANES`] pixels (α, β) of a (problem, algorithm) that [`fits`] at
/// `params` (its α and β unused), T updates; `w` is the trace weighting of TD(λ)/ETD at
/// these parameters.
pub(super) fn measure(
    problem: &Problem,
    algorithm: &AlgorithmProblem,
    params: &PixelParams,
    w: Option<&Mat<f64>>,
    pts: &[(f64, f64)],
    iters: u64,
) -> Vec<AlgoLaneResult> {
    assert!(
        !pts.is_empty() && pts.len() <= LANES && fits(problem, algorithm, params),
        "algo_lanes::measure: 1..=LANES pixels of a problem that fits"
    );
    let (mut alpha, mut beta) = (ZERO, ZERO);
    for l in 0..LANES {
        (alpha[l], beta[l]) = pts[l.min(pts.len() - 1)];
    }
    let batch = Batch {
        problem,
        algorithm,
        params,
        w,
        alpha,
        beta,
        iters,
    };
    let out = measure_best_build(&batch);
    out.into_iter().take(pts.len()).collect()
}

fn measure_best_build(batch: &Batch) -> Vec<AlgoLaneResult> {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,fma")]
        fn avx512(batch: &Batch) -> Vec<AlgoLaneResult> {
            measure_lanes::<AVX512>(batch)
        }
        #[target_feature(enable = "avx2,fma")]
        fn avx2(batch: &Batch) -> Vec<AlgoLaneResult> {
            measure_lanes::<AVX2>(batch)
        }
        let fma = std::is_x86_feature_detected!("fma");
        if fma && std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F and FMA, checked just above.
            return unsafe { avx512(batch) };
        }
        if fma && std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            return unsafe { avx2(batch) };
        }
    }
    measure_lanes::<PORTABLE>(batch)
}

type Mat16 = [[LaneVec; M]; M];

#[inline(always)]
fn measure_lanes<const KERNEL: u8>(batch: &Batch) -> Vec<AlgoLaneResult> {
    let Batch {
        problem,
        algorithm,
        params,
        w,
        ref alpha,
        ref beta,
        iters,
    } = *batch;
    let rows = problem.rows.as_ref().expect("fits: a row problem");
    let (n, kf, gamma, eta) = (rows.phi.nrows(), problem.k(), params.gamma, params.eta);
    let settings = &params.algorithm;
    let algo = settings.algorithm;
    let mo = &problem.moments;
    let p = problem.transition.as_ref().expect("fits: transitions");
    let d = &rows.weights;

    // m, Φ̂, Φ̂′ and G per lane.
    let mut m = vec![ZERO; kf];
    for (j, mj) in m.iter_mut().enumerate() {
        for l in 0..LANES {
            mj[l] = alpha[l] * mo.mu[j] + beta[l] * mo.mu_next[j];
        }
    }
    let mut ph = vec![ZERO; n * kf];
    let mut pn = vec![ZERO; n * kf];
    let mut g = vec![ZERO; n * kf];
    for i in 0..n {
        for j in 0..kf {
            let (a, b) = (rows.phi[(i, j)], rows.next_phi[(i, j)]);
            let x = i * kf + j;
            for l in 0..LANES {
                ph[x][l] = a - m[j][l];
                pn[x][l] = b - m[j][l];
                g[x][l] = gamma * pn[x][l] - ph[x][l];
            }
        }
    }
    let row = |v: &[LaneVec], i: usize| -> std::ops::Range<usize> {
        debug_assert!(v.len() >= (i + 1) * kf);
        i * kf..(i + 1) * kf
    };
    // H, KG, X (n × n), g₀ = Gθ₀, v₀ = Φ̂θ₀, δ₀ = r + g₀.
    let mut h = [[ZERO; MS]; MS];
    let mut kg = [[ZERO; MS]; MS];
    let mut xm = [[ZERO; MS]; MS];
    let mut v0 = [ZERO; MS];
    let mut delta0 = [ZERO; MS];
    let mut max_phi = ZERO;
    for i in 0..n {
        for j in 0..n {
            h[i][j] = if j < i {
                h[j][i]
            } else {
                dot(&ph[row(&ph, i)], &ph[row(&ph, j)])
            };
            kg[i][j] = dot(&g[row(&g, i)], &ph[row(&ph, j)]);
            if algo == Algorithm::Target {
                xm[i][j] = dot(&pn[row(&pn, i)], &ph[row(&ph, j)]);
            }
        }
        v0[i] = dot_shared(&ph[row(&ph, i)], &problem.theta0);
        let g0 = dot_shared(&g[row(&g, i)], &problem.theta0);
        for l in 0..LANES {
            delta0[i][l] = rows.reward[i] + g0[l];
        }
        let mut sq = [sum_init(); LANES];
        for c in &ph[row(&ph, i)] {
            for l in 0..LANES {
                sq[l] += c[l] * c[l];
            }
        }
        for l in 0..LANES {
            max_phi[l] = max_phi[l].max(sq[l].sqrt());
        }
    }
    // DH (n × n): the TDC/GTD2 e-block, and its spectrum for the exclusion (H itself
    // is kept for the readout and the eigenvectors of the exclusion).
    let mut dh = [[ZERO; MS]; MS];
    for i in 0..n {
        for j in 0..n {
            for l in 0..LANES {
                dh[i][j][l] = d[i] * h[i][j][l];
            }
        }
    }

    // K (dimension r) and u: the per-update increment Δx = K x + u.
    let r = if matches!(algo, Algorithm::TdLambda | Algorithm::Etd) {
        n
    } else {
        2 * n
    };
    let mut k: Box<Mat16> = Box::new([[ZERO; M]; M]);
    let mut u = [ZERO; M];
    // D-weighted TD part: ηD(δ₀ + KG c) in rows 0..n (TD(λ)/ETD: ηW(δ₀ + KG c)).
    let td_rows = |k: &mut Mat16, u: &mut [LaneVec; M], scale: f64, off: usize| {
        for i in 0..n {
            for j in 0..n {
                for l in 0..LANES {
                    k[off + i][j][l] = scale * d[i] * kg[i][j][l];
                }
            }
            for l in 0..LANES {
                u[off + i][l] = scale * d[i] * delta0[i][l];
            }
        }
    };
    match algo {
        Algorithm::TdLambda | Algorithm::Etd => {
            let w = w.expect("TD(λ)/ETD are measured with W");
            for i in 0..n {
                for j in 0..n {
                    let mut acc = ZERO;
                    for q in 0..n {
                        let wiq = w[(i, q)];
                        for l in 0..LANES {
                            acc[l] += wiq * kg[q][j][l];
                        }
                    }
                    for l in 0..LANES {
                        k[i][j][l] = eta * acc[l];
                    }
                }
                let mut acc = ZERO;
                for q in 0..n {
                    let wiq = w[(i, q)];
                    for l in 0..LANES {
                        acc[l] += wiq * delta0[q][l];
                    }
                }
                for l in 0..LANES {
                    u[i][l] = eta * acc[l];
                }
            }
        }
        Algorithm::Tdc | Algorithm::Gtd2 => {
            let ew = settings.eta_w_at(eta);
            // e-rows: η_w D(δ₀ + KG c) − η_w DH e.
            td_rows(&mut k, &mut u, ew, n);
            for i in 0..n {
                for j in 0..n {
                    for l in 0..LANES {
                        k[n + i][n + j][l] = -ew * dh[i][j][l];
                    }
                }
            }
            if algo == Algorithm::Tdc {
                td_rows(&mut k, &mut u, eta, 0);
                // −ηγ PᵀDH in the c-rows, e-columns.
                for i in 0..n {
                    for j in 0..n {
                        let mut acc = ZERO;
                        for q in 0..n {
                            let pq = p[(q, i)];
                            for l in 0..LANES {
                                acc[l] += pq * dh[q][j][l];
                            }
                        }
                        for l in 0..LANES {
                            k[i][n + j][l] = -eta * gamma * acc[l];
                        }
                    }
                }
            } else {
                // η(I − γPᵀ)DH in the c-rows, e-columns; the c-rows have no u.
                for i in 0..n {
                    for j in 0..n {
                        let mut acc = ZERO;
                        for q in 0..n {
                            let pq = p[(q, i)];
                            for l in 0..LANES {
                                acc[l] += pq * dh[q][j][l];
                            }
                        }
                        for l in 0..LANES {
                            k[i][n + j][l] = eta * (dh[i][j][l] - gamma * acc[l]);
                        }
                    }
                }
            }
        }
        Algorithm::Target => {
            let tau = settings.tau_value();
            // c-rows: ηD(δ₀ − Hc + γX c̄).
            for i in 0..n {
                for j in 0..n {
                    for l in 0..LANES {
                        k[i][j][l] = -eta * d[i] * h[i][j][l];
                        k[i][n + j][l] = eta * d[i] * gamma * xm[i][j][l];
                    }
                }
                for l in 0..LANES {
                    u[i][l] = eta * d[i] * delta0[i][l];
                }
            }
            // c̄-rows: τ(c + Δc − c̄) = τ·(c-rows) + τ[I, −I].
            for i in 0..n {
                for j in 0..2 * n {
                    let eye = if j == i {
                        tau
                    } else if j == n + i {
                        -tau
                    } else {
                        0.0
                    };
                    for l in 0..LANES {
                        k[n + i][j][l] = tau * k[i][j][l] + eye;
                    }
                }
                for l in 0..LANES {
                    u[n + i][l] = tau * u[i][l];
                }
            }
        }
        Algorithm::Td0 => unreachable!("fits refuses TD(0)"),
    }

    // ---- power: B = [[I + K, u], [0, 1]] applied T times to [0; 1] ----
    let mut bufs: Box<[Mat16; 2]> = Box::new([[[ZERO; M]; M]; 2]);
    for i in 0..r {
        for j in 0..r {
            let one = if i == j { 1.0 } else { 0.0 };
            for l in 0..LANES {
                bufs[0][i][j][l] = k[i][j][l] + one;
            }
        }
        bufs[0][i][r] = u[i];
    }
    bufs[0][r][r] = ONE;
    let mut z = [ZERO; M];
    z[r] = ONE;
    let (mut b_exp, mut z_exp) = ([0i64; LANES], [0i64; LANES]);
    let mut cur = 0;
    let mut pend = ONE;
    let mut t = iters;
    loop {
        if t & 1 == 1 {
            apply(&bufs[cur], &pend, &b_exp, &mut z, &mut z_exp);
        }
        t >>= 1;
        if t == 0 {
            break;
        }
        let (b0, b1) = bufs.split_at_mut(1);
        let e = if cur == 0 {
            square::<KERNEL, M>(&b0[0], r, &mut pend, &mut b1[0])
        } else {
            square::<KERNEL, M>(&b1[0], r, &mut pend, &mut b0[0])
        };
        cur = 1 - cur;
        for l in 0..LANES {
            b_exp[l] = 2 * b_exp[l] + e[l];
        }
    }

    // ---- evaluate: V = z_r v₀ + H c; the state (θ, and w or θ̄) in feature space ----
    let mut vbar = [sum_init(); LANES];
    for i in 0..n {
        let mut hx = ZERO;
        for j in 0..n {
            for l in 0..LANES {
                hx[l] += h[j][i][l] * z[j][l];
            }
        }
        let w = problem.eval_weights[i];
        for l in 0..LANES {
            vbar[l] += w * (hx[l] + z[r][l] * v0[i][l]).abs();
        }
    }
    let mut state_sq = [sum_init(); LANES];
    let parts = if r == n { 1 } else { 2 };
    for part in 0..parts {
        // θ = z_r θ₀ + Φ̂ᵀc; w = Φ̂ᵀe; θ̄ = z_r θ₀ + Φ̂ᵀc̄.
        let with_theta0 = part == 0 || algo == Algorithm::Target;
        for f in 0..kf {
            let mut th = ZERO;
            if with_theta0 {
                for l in 0..LANES {
                    th[l] = z[r][l] * problem.theta0[f];
                }
            }
            for i in 0..n {
                let zi = &z[part * n + i];
                for l in 0..LANES {
                    th[l] += zi[l] * ph[i * kf + f][l];
                }
            }
            for l in 0..LANES {
                state_sq[l] += th[l] * th[l];
            }
        }
    }

    // ---- rates: eigenvalues of K, and of DH for TDC/GTD2 ----
    let mut norm_sq = [sum_init(); LANES];
    for ki in k.iter().take(r) {
        for kij in ki.iter().take(r) {
            for l in 0..LANES {
                norm_sq[l] += kij[l] * kij[l];
            }
        }
    }
    hessenberg(&mut *k, r);
    let qr = hessenberg_qr::<KERNEL, M>(&mut *k, r);
    let dh_qr = if matches!(algo, Algorithm::Tdc | Algorithm::Gtd2) {
        hessenberg(&mut dh, n);
        Some(hessenberg_qr::<KERNEL, MS>(&mut dh, n))
    } else {
        None
    };
    let ew = settings.eta_w_at(eta);
    let tau = if algo == Algorithm::Target {
        settings.tau_value()
    } else {
        f64::NAN
    };
    (0..LANES)
        .map(|l| {
            let scale = z_exp[l] as f64 * std::f64::consts::LN_2;
            let ln_vbar = if vbar[l] > 0.0 {
                scale + vbar[l].ln()
            } else if vbar[l].is_nan() {
                f64::INFINITY
            } else {
                LN_ZERO
            };
            let ln_state = scale + state_sq[l].sqrt().ln();
            let st = &qr[l];
            let rates = if st.failed || dh_qr.as_ref().is_some_and(|q| q[l].failed) {
                None
            } else {
                let values = &st.values[..st.count];
                // The dense path's band: η·(ZERO_TOL, AMBIGUOUS)·max(1, ‖K‖_F/η).
                let k_norm = norm_sq[l].sqrt();
                let s = (k_norm / eta).max(1.0);
                let band = (eta * ZERO_TOL * s, eta * AMBIGUOUS * s);
                let (rate, raw, _) = eigenvalue_rates(values, 1.0, band, raw_rate_floor(true));
                let near = |re: f64, im: f64, v: f64| {
                    let tol = EXCLUDED_TOL * k_norm.max(v.abs());
                    (re - v).abs() <= tol && im.abs() <= tol
                };
                // TDC/GTD2 with H invertible have no zero eigenvalue (Kx = 0 gives
                // (I − γPᵀ)DHe = 0, so e = 0, then (γP − I)Hc = 0, so c = 0): a small
                // eigenvalue is not a zero moved by rounding, and the ambiguous band
                // does not apply.
                let no_zero_modes = || {
                    dh_qr.as_ref().is_some_and(|q| {
                        let mus = &q[l].values[..q[l].count];
                        let (lo, hi) = mus.iter().fold((f64::INFINITY, 0.0f64), |(a, b), v| {
                            let m = v.0.hypot(v.1);
                            (a.min(m), b.max(m))
                        });
                        lo > H_INVERTIBLE * hi
                    })
                };
                // Whether the largest eigenvalue may belong to an invisible mode.
                let excluded = |re: f64, im: f64| -> bool {
                    match algo {
                        Algorithm::Target => near(re, im, -tau),
                        Algorithm::Tdc | Algorithm::Gtd2 => {
                            let q = &dh_qr.as_ref().expect("made for TDC/GTD2")[l];
                            let mus = &q.values[..q.count];
                            let Some(&(mu, _)) =
                                mus.iter().find(|&&(mu, _)| near(re, im, -ew * mu))
                            else {
                                return false;
                            };
                            let (lo, hi) = mus.iter().fold((f64::INFINITY, 0.0f64), |(a, b), v| {
                                (a.min(v.0.abs()), b.max(v.0.abs()))
                            });
                            // H invertible: GTD2 has no invisible mode, TDC only those
                            // of DH-eigenvectors that Pᵀ annihilates.
                            if !(lo > H_INVERTIBLE * hi) {
                                return true;
                            }
                            if algo == Algorithm::Gtd2 || algorithm.transitions_full_rank() {
                                return false;
                            }
                            tdc_mode_invisible(n, &h, d, p, l, mu, mus)
                        }
                        _ => false,
                    }
                };
                // Only the largest counted eigenvalue sets the rate: it must not be in
                // the ambiguous band (a zero moved by rounding, visible or not) nor
                // an excluded value; others may be either.
                let top = top_eigenvalue(values, band.0);
                let ok = top.is_none_or(|(re, im)| {
                    (re * re + im * im > band.1 * band.1 || no_zero_modes()) && !excluded(re, im)
                });
                ok.then_some((rate, raw))
            };
            AlgoLaneResult {
                ln_vbar,
                ln_state,
                max_phi: max_phi[l],
                rates,
            }
        })
        .collect()
}

/// TDC with H invertible: whether −η_w μ may be the eigenvalue of an invisible mode
/// (0, e), i.e. DHe = μe with Pᵀe = 0. With μ a simple eigenvalue of DH (else: true,
/// undecided), e = D^½y for the eigenvector y of the symmetric D^½HD^½ at μ, and the
/// mode is invisible iff ‖Pᵀe‖ ≤ 10⁻⁸‖P‖_F‖e‖.
fn tdc_mode_invisible(
    n: usize,
    h: &[[LaneVec; MS]; MS],
    d: &[f64],
    p: &faer::Mat<f64>,
    l: usize,
    mu: f64,
    mus: &[(f64, f64)],
) -> bool {
    let scale = mus.iter().fold(0.0f64, |a, v| a.max(v.0.abs()));
    if mus
        .iter()
        .filter(|v| (v.0 - mu).abs() <= EXCLUDED_TOL * scale)
        .count()
        != 1
    {
        return true;
    }
    let sd: Vec<f64> = d.iter().map(|v| v.sqrt()).collect();
    let s = faer::Mat::from_fn(n, n, |i, j| sd[i] * h[i][j][l] * sd[j]);
    let Ok(evd) = s.self_adjoint_eigen(faer::Side::Lower) else {
        return true;
    };
    let Some(c) =
        (0..n).min_by(|&a, &b| (evd.S()[a] - mu).abs().total_cmp(&(evd.S()[b] - mu).abs()))
    else {
        return true;
    };
    let e: Vec<f64> = (0..n).map(|i| sd[i] * evd.U()[(i, c)]).collect();
    let pte = (0..n)
        .map(|j| (0..n).map(|i| p[(i, j)] * e[i]).sum::<f64>().powi(2))
        .sum::<f64>()
        .sqrt();
    pte <= 1e-8 * p.norm_l2() * super::arith::norm(&e)
}

/// The eigenvalue of largest ln|1 + λ| among those above the zero band, if any.
fn top_eigenvalue(values: &[(f64, f64)], zero: f64) -> Option<(f64, f64)> {
    let z2 = zero * zero;
    values
        .iter()
        .filter(|(re, im)| re * re + im * im > z2)
        .map(|&(re, im)| (2.0 * re + re * re + im * im, (re, im)))
        .fold(None, |best: Option<(f64, (f64, f64))>, (x, v)| match best {
            Some((bx, _)) if bx >= x => best,
            _ => Some((x, v)),
        })
        .map(|(_, v)| v)
}

#[cfg(test)]
mod tests {
    use super::super::algorithm::AlgorithmSettings;
    use super::super::{Prepared, SolveSettings};
    use super::*;
    use crate::linear::{baird, random};

    fn algorithms() -> Vec<AlgorithmSettings> {
        let with = |a: Algorithm, f: &dyn Fn(&mut AlgorithmSettings)| {
            let mut s = AlgorithmSettings::new(a);
            f(&mut s);
            s
        };
        vec![
            AlgorithmSettings::new(Algorithm::TdLambda),
            with(Algorithm::TdLambda, &|s| s.trace_decay = Some(0.9)),
            with(Algorithm::Etd, &|s| s.trace_decay = Some(0.5)),
            AlgorithmSettings::new(Algorithm::Etd),
            AlgorithmSettings::new(Algorithm::Tdc),
            with(Algorithm::Tdc, &|s| s.eta_w = Some(0.05)),
            AlgorithmSettings::new(Algorithm::Gtd2),
            AlgorithmSettings::new(Algorithm::Target),
            with(Algorithm::Target, &|s| s.tau = Some(0.3)),
        ]
    }

    fn problems() -> Vec<Problem> {
        let mut ps = vec![baird::problem()];
        for (k, seed) in [(8, 1), (12, 2)] {
            ps.push(
                random::random_baird(k, random::FeatureDist::Gaussian, seed)
                    .to_problem()
                    .unwrap(),
            );
        }
        ps
    }

    /// Every pixel of the lane path equals the dense reference path of
    /// `AlgorithmProblem::solve` to rounding: ln V̄, rate, raw rate, floor, verdict; and
    /// most lanes decide their rate themselves (the path is in use; the others are
    /// those whose slowest-decaying mode may be an invisible one).
    #[test]
    fn lanes_equal_the_dense_path() {
        let pts = super::super::lanes::tests::points();
        let (mut decided, mut total) = (0, 0);
        for p in problems() {
            for a in algorithms() {
                let ap = AlgorithmProblem::new(&p, a, 0.0).unwrap();
                for (eta, iters) in [(1e-3, 50_000), (1e-2, 3001)] {
                    let s = SolveSettings {
                        eta,
                        iters,
                        ..SolveSettings::default()
                    };
                    let params = ap.params(&p, 0.0, 0.0, eta);
                    assert!(fits(&p, &ap, &params), "{} {a:?}", p.name);
                    let w = ap.trace_for(&p, &params);
                    let prepared = Prepared::for_algorithm(&p, 0.0, Some(ap.clone()));
                    let fast = prepared.solve_many(&pts, &s);
                    let mut own = 0;
                    for c in pts.chunks(LANES) {
                        own += measure(&p, &ap, &params, w.as_deref(), c, iters)
                            .iter()
                            .filter(|r| r.rates.is_some())
                            .count();
                    }
                    (decided, total) = (decided + own, total + pts.len());
                    for (f, &(al, be)) in fast.iter().zip(&pts) {
                        let d = ap.solve(&p, al, be, &s);
                        let at = format!("{} {a:?} η {eta} ({al}, {be})", p.name);
                        let noise = 10.0 * (d.floor - d.ln_vbar).exp();
                        assert!(
                            (f.ln_vbar - d.ln_vbar).abs()
                                <= 1e-9 * d.ln_vbar.abs().max(1.0) + noise,
                            "{at}: ln V̄ {} vs dense {}",
                            f.ln_vbar,
                            d.ln_vbar
                        );
                        // Rates per update: relative 1e-9, and 1e-12 absolute for the
                        // rounding of eigenvalues at 0.
                        let close = |x: f64, y: f64| {
                            x == y || (x - y).abs() <= 1e-9 * x.abs().max(y.abs()) + 1e-12
                        };
                        assert!(close(f.rate, d.rate), "{at}: rate {} vs {}", f.rate, d.rate);
                        assert!(
                            close(f.raw_rate, d.raw_rate),
                            "{at}: raw {} vs {}",
                            f.raw_rate,
                            d.raw_rate
                        );
                        assert!(
                            (f.floor - d.floor).abs() <= 1e-9 * d.floor.abs(),
                            "{at}: floor {} vs {}",
                            f.floor,
                            d.floor
                        );
                        assert_eq!(f.verdict, d.verdict, "{at}");
                    }
                }
            }
        }
        // Pixels whose slowest mode is ~1e-9 per update (in the ambiguous band) or may
        // be invisible are decided by the dense path; the rest, most, by the lanes.
        assert!(
            decided * 100 >= total * 95,
            "only {decided} of {total} lanes decided their rate"
        );
    }

    /// A pixel's result does not depend on the batch it lands in.
    #[test]
    fn lanes_never_mix() {
        let p = baird::problem();
        let pts = super::super::lanes::tests::points();
        for a in algorithms() {
            let ap = AlgorithmProblem::new(&p, a, 0.0).unwrap();
            let params = ap.params(&p, 0.0, 0.0, 1e-3);
            let w = ap.trace_for(&p, &params);
            let w = w.as_deref();
            let batch = measure(&p, &ap, &params, w, &pts[..LANES], 20_000);
            for (i, &pt) in pts[..LANES].iter().enumerate() {
                let one = measure(&p, &ap, &params, w, &[pt], 20_000)[0];
                assert_eq!(one.ln_vbar.to_bits(), batch[i].ln_vbar.to_bits(), "{a:?}");
                assert_eq!(one.rates, batch[i].rates, "{a:?}");
            }
        }
    }

    /// ℓ2, a hard-copy target and problems without transitions take the dense path.
    #[test]
    fn what_does_not_fit() {
        let p = baird::problem();
        let fits_with = |p: &Problem, a: AlgorithmSettings, l2: f64| {
            let ap = AlgorithmProblem::new(p, a, l2).unwrap();
            fits(p, &ap, &ap.params(p, 0.0, 0.0, 1e-3))
        };
        let tdc = AlgorithmSettings::new(Algorithm::Tdc);
        assert!(fits_with(&p, tdc, 0.0));
        assert!(!fits_with(&p, tdc, 0.1));
        let hard = AlgorithmSettings {
            target_period: Some(5),
            ..AlgorithmSettings::new(Algorithm::Target)
        };
        assert!(!fits_with(&p, hard, 0.0));
        let mut no_p = p.clone();
        no_p.transition = None;
        assert!(!fits_with(&no_p, tdc, 0.0));
    }
}
