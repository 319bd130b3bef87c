//! Sixteen pixels at a time: the whole solve of a small rank-n problem (Baird's
//! counterexample, its random-feature variants, tabular MDP files with at most 7
//! rows), vectorized across pixels instead of within one.
//!
//! A Baird pixel is a 7 × 7 system: too small for one pixel's arithmetic to fill a
//! SIMD register, yet every step (building K = D G Φ̂ᵀ, the squarings of the augmented
//! matrix, the Hessenberg reduction and Francis QR for the rate) does the same
//! operations on every pixel of the grid. So values are stored with the pixel
//! innermost, `[f64; 16]` per matrix entry (two AVX-512 registers: the QR and the
//! Hessenberg reduction are chains of dependent divisions and square roots, and two
//! independent chains side by side nearly halve their cost per pixel), and each loop
//! body works on sixteen pixels at once. The QR iteration is data dependent (shifts,
//! deflation, iteration counts): each lane keeps its own state, the bookkeeping is
//! done lane by lane, and the O(n²) bulge chase runs in lockstep, every update
//! blended into the lanes it belongs to.
//!
//! The squaring, its rescaling and the bulge chase are written in AVX-512 intrinsics
//! (`avx512::LaneRegs`) for CPUs that have it: the compiler scalarized the per-lane branches
//! and exponent arithmetic of the portable forms. Both forms do the same operations
//! in the same order and give the same bits (tested).
//!
//! What each lane computes:
//! - K, u, H, v₀ exactly as the scalar path's `System::new` does (same operations,
//!   same order, through `arith` and its lane-wise forms in `simd`), and the eigenvalues
//!   of K exactly as `qr::eigenvalues` does (the same Householder steps, the same QR
//!   bookkeeping `qr::QrState`, the same bulge-chase arithmetic), so rates, raw rates
//!   and verdicts are bit for bit those of the scalar path (tested);
//! - the power B^T z with fused multiply-adds (half the operations of the scalar
//!   path's fixed-size kernel), so ln V̄ agrees with the scalar path to rounding
//!   (tested), not bit for bit.
//!
//! Lanes never mix: a pixel's result depends only on (problem, α, β), not on the batch
//! it lands in, the thread count or the CPU (a fused multiply-add rounds the same in
//! hardware and in software). Every entry point (grid, single pixel) sends problems
//! that fit through here, so they all agree. Lanes whose rate needs eigenvectors (an
//! eigenvalue near 0) or whose QR does not converge are handed back without a rate:
//! the dispatcher takes the scalar path's.
use super::super::problem::Problem;
use super::arith::sum_init;
use super::qr::{Entries, QrState, Step};
use super::rate::{eigenvalue_rates, raw_rate_floor, zero_band, LN_ZERO};
#[cfg(target_arch = "x86_64")]
use super::simd::{avx512, lane_bits};
use super::simd::{
    dot, dot_shared, max_abs_lanes, scales, LaneVec, AVX2, AVX512, LANES, ONE, PORTABLE, ZERO,
};

/// Storage size of a matrix: the augmented (r + 1) × (r + 1) system fits for r ≤ 7.
const N: usize = 8;

/// Whether the lanes take this problem (with the `power` method): a rank-n problem
/// (n < k rows, evaluated on its rows) with at most N − 1 rows, all of positive weight
/// (so eigenvalues alone decide the rate, as in the scalar path's `rates`).
pub(super) fn fits(problem: &Problem) -> bool {
    let Some(rows) = &problem.rows else {
        return false;
    };
    let n = rows.phi.nrows();
    n >= 1
        && n < problem.k()
        && n < N
        && problem.eval_weights.len() == n
        && rows.weights.iter().all(|w| *w > 0.0)
}

/// What the lanes measure of one pixel (see [`super::rate::Measured`]).
#[derive(Clone, Copy, Debug)]
pub(super) struct LaneResult {
    pub ln_vbar: f64,
    pub ln_theta: f64,
    pub max_phi: f64,
    /// (rate, raw rate); None where the rate needs eigenvectors (an eigenvalue in the
    /// ambiguous band) or the QR did not converge: the caller takes the scalar rate.
    pub rates: Option<(f64, f64)>,
}

/// Measure up to [`LANES`] pixels (α, β) of a problem that [`fits`], by T squarings
/// with step η. A pixel's result does not depend on the others in `pts`.
pub(super) fn measure(
    problem: &Problem,
    pts: &[(f64, f64)],
    eta: f64,
    iters: u64,
) -> Vec<LaneResult> {
    assert!(
        !pts.is_empty() && pts.len() <= LANES && fits(problem),
        "lanes::measure: 1..=LANES pixels of a problem that fits"
    );
    let (mut alpha, mut beta) = (ZERO, ZERO);
    for l in 0..LANES {
        // Spare lanes repeat the last pixel: lanes never mix, so any values do.
        (alpha[l], beta[l]) = pts[l.min(pts.len() - 1)];
    }
    let c = measure_best_build(&Batch {
        problem,
        alpha,
        beta,
        eta,
        iters,
    });
    (0..pts.len())
        .map(|l| LaneResult {
            ln_vbar: c.ln_vbar[l],
            ln_theta: c.ln_theta[l],
            max_phi: c.max_phi[l],
            rates: c.rate_ok[l].then_some((c.rate[l], c.raw[l])),
        })
        .collect()
}

/// A batch's measurements, lane by lane.
struct BatchMeasure {
    ln_vbar: LaneVec,
    ln_theta: LaneVec,
    max_phi: LaneVec,
    rate: LaneVec,
    raw: LaneVec,
    /// false: the rate needs the scalar path (ambiguous eigenvalue or no QR convergence).
    rate_ok: [bool; LANES],
}

/// One batch's input: LANES pixels (α, β) of a problem, T updates of step η.
struct Batch<'a> {
    problem: &'a Problem,
    alpha: LaneVec,
    beta: LaneVec,
    eta: f64,
    iters: u64,
}

/// [`measure_lanes`] compiled for the best instruction set this CPU has.
fn measure_best_build(batch: &Batch) -> BatchMeasure {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,fma")]
        fn avx512(batch: &Batch) -> BatchMeasure {
            measure_lanes::<AVX512>(batch)
        }
        #[target_feature(enable = "avx2,fma")]
        fn avx2(batch: &Batch) -> BatchMeasure {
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

/// `AVX512`: compiled for CPUs with AVX-512F and FMA (hand-written squaring).
#[inline(always)]
fn measure_lanes<const KERNEL: u8>(batch: &Batch) -> BatchMeasure {
    let Batch {
        problem,
        ref alpha,
        ref beta,
        eta,
        iters,
    } = *batch;
    let rows = problem.rows.as_ref().expect("fits: a row problem");
    let (n, kf, gamma) = (rows.phi.nrows(), problem.k(), problem.gamma);
    let mo = &problem.moments;

    // ---- System::new, rank-n form ----
    // m, Φ̂ and G in this thread's scratch (every entry is written before it is read).
    let mut scratch = SCRATCH.take();
    scratch.resize(scratch.len().max(kf + 2 * n * kf), ZERO);
    let (m, rest) = scratch.split_at_mut(kf);
    let (ph, g) = rest.split_at_mut(n * kf);
    let g = &mut g[..n * kf];
    for (j, mj) in m.iter_mut().enumerate() {
        for l in 0..LANES {
            mj[l] = alpha[l] * mo.mu[j] + beta[l] * mo.mu_next[j];
        }
    }
    for i in 0..n {
        for j in 0..kf {
            let (p, q) = (rows.phi[(i, j)], rows.next_phi[(i, j)]);
            let (c, gi) = (&mut ph[i * kf + j], &mut g[i * kf + j]);
            for l in 0..LANES {
                c[l] = p - m[j][l];
                gi[l] = gamma * (q - m[j][l]) - c[l];
            }
        }
    }
    let mut k = [[ZERO; N]; N];
    let mut h = [[ZERO; N]; N];
    let mut u = [ZERO; N];
    let mut v0 = [ZERO; N];
    let mut max_phi = ZERO;
    for i in 0..n {
        let gi = &g[i * kf..(i + 1) * kf];
        let pi = &ph[i * kf..(i + 1) * kf];
        let d = rows.weights[i];
        for j in 0..n {
            let pj = &ph[j * kf..(j + 1) * kf];
            let kg = dot(gi, pj);
            for l in 0..LANES {
                k[i][j][l] = d * kg[l];
            }
            // H is symmetric, and dot(φ̂ⱼ, φ̂ᵢ) rounds exactly like dot(φ̂ᵢ, φ̂ⱼ).
            h[i][j] = if j < i { h[j][i] } else { dot(pi, pj) };
        }
        let gt = dot_shared(gi, &problem.theta0);
        for l in 0..LANES {
            u[i][l] = eta * d * (rows.reward[i] + gt[l]);
        }
        v0[i] = dot_shared(pi, &problem.theta0);
        // max_row_norm: ‖φ̂ᵢ‖ = √(Σ φ̂ᵢⱼ²), summed like `.sum()`.
        let mut sq = [sum_init(); LANES];
        for c in pi {
            for l in 0..LANES {
                sq[l] += c[l] * c[l];
            }
        }
        for l in 0..LANES {
            max_phi[l] = max_phi[l].max(sq[l].sqrt());
        }
    }

    // ---- System::power: B = [[I + ηK, u], [0, 1]] applied T times to [0; 1] ----
    let mut b = [[ZERO; N]; N];
    for i in 0..n {
        for j in 0..n {
            let one = if i == j { 1.0 } else { 0.0 };
            for l in 0..LANES {
                b[i][j][l] = eta * k[i][j][l] + one;
            }
        }
        b[i][n] = u[i];
    }
    b[n][n] = ONE;
    let mut z = [ZERO; N];
    z[n] = ONE;
    let (mut b_exp, mut z_exp) = ([0i64; LANES], [0i64; LANES]);
    // B^(2^j) = 2^b_exp · S · pend: S is stored unscaled and its power-of-two scale
    // `pend` is folded into the next product (two buffers, no separate scaling pass).
    let mut bufs = [b, [[ZERO; N]; N]];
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
            square::<KERNEL, N>(&b0[0], n, &mut pend, &mut b1[0])
        } else {
            square::<KERNEL, N>(&b1[0], n, &mut pend, &mut b0[0])
        };
        cur = 1 - cur;
        for l in 0..LANES {
            b_exp[l] = 2 * b_exp[l] + e[l];
        }
    }

    // ---- System::evaluate ----
    let mut ln_vbar = ZERO;
    let mut ln_theta = ZERO;
    let mut vbar = [sum_init(); LANES];
    for i in 0..n {
        // H x, column j added after column j − 1.
        let mut hx = ZERO;
        for j in 0..n {
            for l in 0..LANES {
                hx[l] += h[j][i][l] * z[j][l];
            }
        }
        let w = problem.eval_weights[i];
        for l in 0..LANES {
            vbar[l] += w * (hx[l] + z[n][l] * v0[i][l]).abs();
        }
    }
    let mut theta_sq = [sum_init(); LANES];
    for f in 0..kf {
        let mut th = ZERO;
        for l in 0..LANES {
            th[l] = z[n][l] * problem.theta0[f];
        }
        for (i, zi) in z.iter().enumerate().take(n) {
            for l in 0..LANES {
                th[l] += zi[l] * ph[i * kf + f][l];
            }
        }
        for l in 0..LANES {
            theta_sq[l] += th[l] * th[l];
        }
    }
    for l in 0..LANES {
        let scale = z_exp[l] as f64 * std::f64::consts::LN_2;
        ln_vbar[l] = if vbar[l] > 0.0 {
            scale + vbar[l].ln()
        } else if vbar[l].is_nan() {
            f64::INFINITY
        } else {
            LN_ZERO
        };
        ln_theta[l] = scale + theta_sq[l].sqrt().ln();
    }

    // ---- System::rates: eigenvalues of K ----
    let mut k_norm = ZERO;
    let mut norm_sq = [sum_init(); LANES];
    for ki in k.iter().take(n) {
        for kij in ki.iter().take(n) {
            for l in 0..LANES {
                norm_sq[l] += kij[l] * kij[l];
            }
        }
    }
    for l in 0..LANES {
        k_norm[l] = norm_sq[l].sqrt();
    }
    SCRATCH.set(scratch);
    hessenberg(&mut k, n);
    let qr = hessenberg_qr::<KERNEL, N>(&mut k, n);
    let (mut rate, mut raw) = (ZERO, ZERO);
    let mut rate_ok = [true; LANES];
    for (l, st) in qr.iter().enumerate() {
        if st.failed {
            rate_ok[l] = false;
            continue;
        }
        // Rank-n systems always have hidden directions with eigenvalue 1: raw ≥ 0.
        let (r, w, clear) = eigenvalue_rates(
            &st.values[..st.count],
            eta,
            zero_band(k_norm[l]),
            raw_rate_floor(true),
        );
        rate_ok[l] = clear;
        rate[l] = r;
        raw[l] = w;
    }
    BatchMeasure {
        ln_vbar,
        ln_theta,
        max_phi,
        rate,
        raw,
        rate_ok,
    }
}

/// z ← B̂ z per lane (B̂ = S · pend), rescaled by a power of two.
#[inline(always)]
pub(super) fn apply<const M: usize>(
    s: &[[LaneVec; M]; M],
    pend: &LaneVec,
    b_exp: &[i64; LANES],
    z: &mut [LaneVec; M],
    z_exp: &mut [i64; LANES],
) {
    let mut nz = [ZERO; M];
    for (nzi, si) in nz.iter_mut().zip(s) {
        let mut acc = ZERO;
        for (sij, zj) in si.iter().zip(z.iter()) {
            for l in 0..LANES {
                acc[l] = sij[l].mul_add(zj[l], acc[l]);
            }
        }
        for l in 0..LANES {
            nzi[l] = acc[l] * pend[l];
        }
    }
    let (inv, e) = scales(&max_abs_lanes(std::slice::from_ref(&nz)));
    for l in 0..LANES {
        z_exp[l] += b_exp[l] + e[l];
    }
    for v in nz.iter_mut() {
        for l in 0..LANES {
            v[l] *= inv[l];
        }
    }
    *z = nz;
}

/// One squaring: B̂ = S · pend → out = S² · pend² (fused multiply-adds, products
/// summed over k in order; scaling by powers of two is exact, so this rounds like
/// squaring B̂ itself). Returns e per lane with out's largest entry in [2^e, 2^(e+1)),
/// and sets pend = 2^−e: B̂² = 2^e · out · pend. Where 2^−e is far from 1 (an
/// all-but-vanishing square) out is scaled at once and pend = 1, so pend² never
/// leaves the normal range. Entries beyond the system's size are zero and stay zero.
#[inline(always)]
pub(super) fn square<const KERNEL: u8, const M: usize>(
    s: &[[LaneVec; M]; M],
    n: usize,
    pend: &mut LaneVec,
    out: &mut [[LaneVec; M]; M],
) -> [i64; LANES] {
    #[cfg(target_arch = "x86_64")]
    if KERNEL == AVX512 {
        // SAFETY: KERNEL is AVX512 only in the build for CPUs with AVX-512F and FMA.
        return unsafe { square_avx512(s, n, pend, out) };
    }
    let mut p2 = ZERO;
    for l in 0..LANES {
        p2[l] = pend[l] * pend[l];
    }
    #[cfg(target_arch = "x86_64")]
    let mx = if KERNEL == AVX2 {
        // SAFETY: KERNEL is AVX2 only in the build for CPUs with AVX2 and FMA.
        unsafe { square_avx2(s, n, &p2, out) }
    } else {
        square_portable(s, n, &p2, out)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let mx = square_portable(s, n, &p2, out);
    let (inv, e) = scales(&mx);
    let far: [bool; LANES] = std::array::from_fn(|l| !(PEND_MIN..=PEND_MAX).contains(&inv[l]));
    if far.iter().any(|f| *f) {
        for row in out.iter_mut() {
            for v in row.iter_mut() {
                for l in 0..LANES {
                    v[l] = if far[l] { v[l] * inv[l] } else { v[l] };
                }
            }
        }
    }
    for l in 0..LANES {
        pend[l] = if far[l] { 1.0 } else { inv[l] };
    }
    e
}

/// Seconds per squaring of one batch ([`LANES`] pixels) of the augmented n-dimensional
/// system (n + 1 rows, storage 8 for n ≤ 7 as TD(0)'s, 16 up to 15 as the algorithms'),
/// with the kernel this CPU runs: the best of `reps` runs of 64 squarings (what `bench
/// phase` turns into cycles per pixel-squaring). Also the multiply-adds per lane of one
/// squaring as the kernel does them (whole blocks of eight columns for AVX2 and AVX-512,
/// all storage columns for the portable code).
pub fn time_squarings(n: usize, reps: usize) -> (f64, usize) {
    assert!((1..16).contains(&n), "time_squarings: 1 ≤ n ≤ 15");
    if n < N {
        time_squarings_in::<N>(n, reps)
    } else {
        time_squarings_in::<16>(n, reps)
    }
}

fn time_squarings_in<const M: usize>(n: usize, reps: usize) -> (f64, usize) {
    let mut a = Box::new([[ZERO; M]; M]);
    for i in 0..n {
        for j in 0..=n {
            for l in 0..LANES {
                // I + a small irregular part: powers neither vanish nor overflow.
                let x = ((i * 7 + j * 3 + l) % 11) as f64 * 1e-3 - 5e-3;
                a[i][j][l] = x + if i == j { 1.0 } else { 0.0 };
            }
        }
    }
    a[n][n] = ONE;
    let kernel = super::simd::kernel_name();
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) {
        let mut bufs = Box::new([*a, [[ZERO; M]; M]]);
        let mut pend = ONE;
        let t = std::time::Instant::now();
        for step in 0..64 {
            let (b0, b1) = bufs.split_at_mut(1);
            let (src, dst) = if step % 2 == 0 {
                (&b0[0], &mut b1[0])
            } else {
                (&b1[0], &mut b0[0])
            };
            let e = match kernel {
                "avx512" => square::<AVX512, M>(src, n, &mut pend, dst),
                "avx2" => square::<AVX2, M>(src, n, &mut pend, dst),
                _ => square::<PORTABLE, M>(src, n, &mut pend, dst),
            };
            std::hint::black_box(e);
        }
        best = best.min(t.elapsed().as_secs_f64() / 64.0);
        std::hint::black_box(&bufs);
    }
    // Multiply-adds per lane as each kernel loops: the portable code over all storage
    // columns; AVX-512 over blocks of eight; AVX2 row pairs over blocks of four and an
    // odd n's last row over blocks of eight.
    let blocks = |rows: usize, width: usize| rows * n * (n + 1).div_ceil(width) * width;
    let fmas = match kernel {
        "portable" => n * n * M,
        "avx2" => blocks(n - n % 2, 4) + blocks(n % 2, 8),
        _ => blocks(n, 8),
    };
    (best, fmas + n)
}

/// The range of pending scales kept lazy (see [`square`]): 2^±400.
const PEND_MIN: f64 = 3.8725919148493183e-121;
const PEND_MAX: f64 = 2.5822498780869086e120;

/// Row n of S² · p2: S's row n is (0, …, 0, c) (the augmented system's constant), so
/// it is (0, …, 0, c² · p2), the product the full sum would round to. Returns
/// |c² · p2| per lane (rows beyond n are zero in both buffers and stay so).
#[inline(always)]
fn last_row<const M: usize>(
    s: &[[LaneVec; M]; M],
    n: usize,
    p2: &LaneVec,
    out: &mut [[LaneVec; M]; M],
) -> LaneVec {
    let mut mx = ZERO;
    for l in 0..LANES {
        let c = s[n][n][l];
        out[n][n][l] = c * c * p2[l];
        mx[l] = out[n][n][l].abs();
    }
    mx
}

/// out = S² · p2 per lane, rows 0..n by fused multiply-adds; returns the largest |entry| per lane (NaNs ignored).
#[inline(always)]
fn square_portable<const M: usize>(
    s: &[[LaneVec; M]; M],
    n: usize,
    p2: &LaneVec,
    out: &mut [[LaneVec; M]; M],
) -> LaneVec {
    let mut mx = last_row(s, n, p2, out);
    for (out_row, s_row) in out.iter_mut().zip(s.iter()).take(n) {
        let mut acc = [ZERO; M];
        for (sik, s_k) in s_row.iter().zip(s.iter()).take(n) {
            for (a, skj) in acc.iter_mut().zip(s_k) {
                for l in 0..LANES {
                    a[l] = sik[l].mul_add(skj[l], a[l]);
                }
            }
        }
        // Row n of S is (0, …, 0, c) and rows beyond it are zero: of k ≥ n, only
        // k = n adds anything, and only to column n.
        for l in 0..LANES {
            acc[n][l] = s_row[n][l].mul_add(s[n][n][l], acc[n][l]);
        }
        for (o, a) in out_row.iter_mut().zip(&acc) {
            for l in 0..LANES {
                o[l] = a[l] * p2[l];
                // = f64::max (mx is never NaN), in a form that vectorizes.
                let v = o[l].abs();
                mx[l] = if v > mx[l] { v } else { mx[l] };
            }
        }
    }
    mx
}

/// [`square_portable`] with AVX2 intrinsics, four lanes at a time: per pair of output
/// rows and group of four lanes, the accumulators of four columns of both rows stay in
/// registers (8 of the 16 ymm), then the next four (an odd n's last row: eight columns
/// at a time). The same fused multiply-adds in the same order and
/// the same maximum, so the same bits (columns beyond the system's come out zero, as
/// in the portable squaring).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn square_avx2<const M: usize>(
    s: &[[LaneVec; M]; M],
    n: usize,
    p2: &LaneVec,
    out: &mut [[LaneVec; M]; M],
) -> LaneVec {
    use super::simd::avx2::{Quad, GROUPS};
    const BLOCK: usize = 8;
    const PAIR_BLOCK: usize = 4;
    const { assert!(M % BLOCK == 0) };
    let mut mx = last_row(s, n, p2, out);
    let (snn, mut i) = (&s[n][n], 0);
    // Rows two at a time, four columns per pass: each loaded S[k][j] serves both rows
    // (six loads per eight multiply-adds instead of nine).
    while i + 1 < n {
        for g in 0..GROUPS {
            let p2g = Quad::ld(p2, g);
            let mut mxg = Quad::ld(&mx, g);
            for cb in (0..=n).step_by(PAIR_BLOCK) {
                let mut acc = [[Quad::splat(0.0); PAIR_BLOCK]; 2];
                for kk in 0..n {
                    let (a0, a1) = (Quad::ld(&s[i][kk], g), Quad::ld(&s[i + 1][kk], g));
                    for (j, skj) in s[kk][cb..cb + PAIR_BLOCK].iter().enumerate() {
                        let b = Quad::ld(skj, g);
                        acc[0][j] = a0.fmadd(b, acc[0][j]);
                        acc[1][j] = a1.fmadd(b, acc[1][j]);
                    }
                }
                for (r, acc_r) in acc.iter_mut().enumerate() {
                    // k = n, column n only (see `square_portable`).
                    let (sin, snn) = (Quad::ld(&s[i + r][n], g), Quad::ld(snn, g));
                    for (j, a) in acc_r.iter_mut().enumerate() {
                        if cb + j == n {
                            *a = sin.fmadd(snn, *a);
                        }
                    }
                    for (a, o) in acc_r.iter().zip(&mut out[i + r][cb..cb + PAIR_BLOCK]) {
                        let v = a.mul(p2g);
                        v.st(o, g);
                        // max(|v|, mx): mx where |v| is NaN, as the portable comparison.
                        mxg = v.abs().max(mxg);
                    }
                }
            }
            mxg.st(&mut mx, g);
        }
        i += 2;
    }
    // The last row of an odd n: eight columns per pass.
    while i < n {
        for g in 0..GROUPS {
            let p2g = Quad::ld(p2, g);
            let mut mxg = Quad::ld(&mx, g);
            // Whole blocks of eight columns (a constant count keeps them in
            // registers); columns beyond n are zero in S and come out zero.
            for cb in (0..=n).step_by(BLOCK) {
                let mut acc = [Quad::splat(0.0); BLOCK];
                for kk in 0..n {
                    let sik = Quad::ld(&s[i][kk], g);
                    let s_k = &s[kk][cb..cb + BLOCK];
                    for (a, skj) in acc.iter_mut().zip(s_k) {
                        *a = sik.fmadd(Quad::ld(skj, g), *a);
                    }
                }
                // k = n, column n only; a select per column keeps the accumulators in
                // registers.
                let (sin, snn) = (Quad::ld(&s[i][n], g), Quad::ld(snn, g));
                for (j, a) in acc.iter_mut().enumerate() {
                    if cb + j == n {
                        *a = sin.fmadd(snn, *a);
                    }
                }
                for (a, o) in acc.iter().zip(&mut out[i][cb..cb + BLOCK]) {
                    let v = a.mul(p2g);
                    v.st(o, g);
                    mxg = v.abs().max(mxg);
                }
            }
            mxg.st(&mut mx, g);
        }
        i += 1;
    }
    mx
}

/// [`square`] with AVX-512 intrinsics: the squaring of [`square_portable`] with each
/// output row's accumulators in registers (the portable loop spills them), then the
/// rescaling of [`scales`] and the pending-scale update, all in registers. The same
/// fused operations in the same order, and exact scalings, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn square_avx512<const M: usize>(
    s: &[[LaneVec; M]; M],
    n: usize,
    pend: &mut LaneVec,
    out: &mut [[LaneVec; M]; M],
) -> [i64; LANES] {
    use avx512::LaneRegs;
    use std::arch::x86_64::*;
    let zero = LaneRegs::splat(0.0);
    let p = LaneRegs::ld(pend);
    let p2 = p.mul(p);
    // Row n: (0, …, 0, c² · p2), see `last_row`.
    let c = LaneRegs::ld(&s[n][n]);
    let cn = c.mul(c).mul(p2);
    cn.st(&mut out[n][n]);
    let mut mx = cn.abs();
    for i in 0..n {
        // Read S through an opaque reference per row: otherwise all of its vectors
        // are hoisted out of the row loop, and most of them spilled to the stack.
        let s = std::hint::black_box(s);
        let (out_i, s_i) = (&mut out[i], &s[i]);
        let mut acc = [zero; M];
        for (sik, s_k) in s_i.iter().zip(s.iter()).take(n) {
            let sik = LaneRegs::ld(sik);
            for (a, skj) in acc.iter_mut().zip(s_k) {
                *a = sik.fmadd(LaneRegs::ld(skj), *a);
            }
        }
        // k = n, column n only (see `square_portable`); a select per column keeps
        // the accumulators in registers.
        let last = LaneRegs::ld(&s_i[n]).fmadd(LaneRegs::ld(&s[n][n]), acc[n.min(M - 1)]);
        for (j, a) in acc.iter_mut().enumerate() {
            if j == n {
                *a = last;
            }
        }
        let mut m = [zero; M];
        for ((o, a), mj) in out_i.iter_mut().zip(acc).zip(m.iter_mut()) {
            let v = a.mul(p2);
            v.st(o);
            // max(|v|, 0) is 0 where |v| is NaN: the row's maximum below ignores
            // NaNs, like f64::max, in a tree instead of a chain (a maximum of
            // non-NaN values is exact in any order).
            *mj = v.abs().max(zero);
        }
        let mut width = M;
        while width > 1 {
            let half = width.div_ceil(2);
            for j in 0..width / 2 {
                m[j] = m[j].max(m[j + half]);
            }
            width = half;
        }
        mx = m[0].max(mx);
    }
    let mut inv = zero;
    let mut ea = [0i64; LANES];
    let mut far: avx512::LaneMask = 0;
    for (h, ((mx, inv), ea)) in
        mx.0.iter()
            .zip(inv.0.iter_mut())
            .zip(ea.chunks_exact_mut(8))
            .enumerate()
    {
        // `pow2_scale` in registers: 23 and 2023 are the biased ±1000.
        let mx = *mx;
        let biased = _mm512_and_si512(
            _mm512_srli_epi64::<52>(_mm512_castpd_si512(mx)),
            _mm512_set1_epi64(0x7ff),
        );
        let ok = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(mx, _mm512_setzero_pd())
            & _mm512_cmpneq_epi64_mask(biased, _mm512_set1_epi64(0x7ff));
        let b = _mm512_min_epu64(
            _mm512_max_epu64(biased, _mm512_set1_epi64(23)),
            _mm512_set1_epi64(2023),
        );
        let sc = _mm512_castsi512_pd(_mm512_slli_epi64::<52>(_mm512_sub_epi64(
            _mm512_set1_epi64(2046),
            b,
        )));
        *inv = _mm512_mask_blend_pd(ok, _mm512_set1_pd(1.0), sc);
        let e = _mm512_maskz_sub_epi64(ok, b, _mm512_set1_epi64(1023));
        // SAFETY: ea holds 8 i64.
        unsafe { _mm512_storeu_si512(ea.as_mut_ptr().cast(), e) };
        let near = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(*inv, _mm512_set1_pd(PEND_MIN))
            & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(*inv, _mm512_set1_pd(PEND_MAX));
        far |= avx512::LaneMask::from(!near) << (8 * h);
    }
    if far != 0 {
        for row in out.iter_mut() {
            for v in row.iter_mut() {
                let x = LaneRegs::ld(v);
                LaneRegs::blend(far, x, x.mul(inv)).st(v);
            }
        }
    }
    LaneRegs::blend(far, inv, LaneRegs::splat(1.0)).st(pend);
    ea
}

/// `qr::eigenvalues`' Householder reduction per lane (lanes with nothing to reflect keep their values).
#[inline(always)]
pub(super) fn hessenberg<const M: usize>(a: &mut [[LaneVec; M]; M], n: usize) {
    for k in 0..n.saturating_sub(2) {
        let mut nsq = [sum_init(); LANES];
        for ai in &a[k + 1..n] {
            for l in 0..LANES {
                nsq[l] += ai[k][l].powi(2);
            }
        }
        let mut v = [ZERO; M];
        let mut act = [false; LANES];
        let mut beta = ZERO;
        let mut vtv = [sum_init(); LANES];
        for (vi, ai) in v[k + 1..n].iter_mut().zip(&a[k + 1..n]) {
            *vi = ai[k];
        }
        for l in 0..LANES {
            let norm = nsq[l].sqrt();
            let x0 = a[k + 1][k][l];
            let alpha = if x0 >= 0.0 { -norm } else { norm };
            v[k + 1][l] -= alpha;
            act[l] = norm != 0.0;
        }
        for vi in &v[k + 1..n] {
            for l in 0..LANES {
                vtv[l] += vi[l] * vi[l];
            }
        }
        for l in 0..LANES {
            act[l] &= vtv[l] != 0.0;
            beta[l] = 2.0 / vtv[l];
        }
        if !act.iter().any(|x| *x) {
            continue;
        }
        // A ← (I − β v vᵀ) A.
        let mut w = [ZERO; M];
        for (vi, ai) in v[k + 1..n].iter().zip(&a[k + 1..n]) {
            for (wj, aij) in w[..n].iter_mut().zip(&ai[..n]) {
                for l in 0..LANES {
                    wj[l] += vi[l] * aij[l];
                }
            }
        }
        for wj in &mut w[..n] {
            for l in 0..LANES {
                wj[l] *= beta[l];
            }
        }
        // Every lane active (the common case): the same update without the blend,
        // which the compiler does not vectorize.
        let all = act.iter().all(|x| *x);
        for (vi, ai) in v[k + 1..n].iter().zip(&mut a[k + 1..n]) {
            for (aij, wj) in ai[..n].iter_mut().zip(&w[..n]) {
                if all {
                    for l in 0..LANES {
                        aij[l] -= wj[l] * vi[l];
                    }
                } else {
                    for l in 0..LANES {
                        let new = aij[l] - wj[l] * vi[l];
                        aij[l] = if act[l] { new } else { aij[l] };
                    }
                }
            }
        }
        // A ← A (I − β v vᵀ).
        for ai in &mut a[..n] {
            let mut s = [sum_init(); LANES];
            for (aij, vj) in ai[k + 1..n].iter().zip(&v[k + 1..n]) {
                for l in 0..LANES {
                    s[l] += aij[l] * vj[l];
                }
            }
            for l in 0..LANES {
                s[l] *= beta[l];
            }
            for (aij, vj) in ai[k + 1..n].iter_mut().zip(&v[k + 1..n]) {
                if all {
                    for l in 0..LANES {
                        aij[l] -= s[l] * vj[l];
                    }
                } else {
                    for l in 0..LANES {
                        let new = aij[l] - s[l] * vj[l];
                        aij[l] = if act[l] { new } else { aij[l] };
                    }
                }
            }
        }
        for ai in &mut a[(k + 2).min(n)..n] {
            for l in 0..LANES {
                if act[l] {
                    ai[k][l] = 0.0;
                }
            }
        }
    }
}

thread_local! {
    /// Room for m, Φ̂ and G of [`core`], kept per thread (three allocations per batch
    /// otherwise).
    static SCRATCH: std::cell::Cell<Vec<LaneVec>> = const { std::cell::Cell::new(Vec::new()) };
}

/// One lane of a batch of matrices, as the QR bookkeeping sees it.
struct Lane<'a, const M: usize> {
    h: &'a mut [[LaneVec; M]; M],
    l: usize,
}

impl<const M: usize> Entries for Lane<'_, M> {
    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f64 {
        self.h[i][j][self.l]
    }
    #[inline(always)]
    fn set(&mut self, i: usize, j: usize, v: f64) {
        self.h[i][j][self.l] = v;
    }
}

/// The QR of every lane: the bookkeeping of [`QrState::next_step`] is each lane's own
/// (scalar code), the bulge chase runs for all lanes at once. Each lane's
/// eigenvalues and whether its QR failed are in its state.
#[inline(always)]
pub(super) fn hessenberg_qr<const KERNEL: u8, const M: usize>(
    h: &mut [[LaneVec; M]; M],
    n: usize,
) -> [QrState<M>; LANES] {
    let mut st: [QrState<M>; LANES] =
        std::array::from_fn(|l| QrState::new(&Lane { h: &mut *h, l }, n));
    loop {
        let mut steps: [Option<Step>; LANES] = [None; LANES];
        for l in 0..LANES {
            steps[l] = st[l].next_step(&mut Lane { h: &mut *h, l });
        }
        let (mut kmin, mut kmax) = (usize::MAX, 0);
        for s in steps.iter().flatten() {
            kmin = kmin.min(s.m);
            kmax = kmax.max(s.nu);
        }
        if kmin == usize::MAX {
            break;
        }
        let mut p = ZERO;
        let mut q = ZERO;
        let mut r = ZERO;
        for l in 0..LANES {
            if let Some(s) = steps[l] {
                (p[l], q[l], r[l]) = (s.p, s.q, s.r);
            }
        }
        let lane = |f: fn(&Step) -> usize, dflt: usize| -> [usize; LANES] {
            let mut o = [dflt; LANES];
            for l in 0..LANES {
                if let Some(s) = &steps[l] {
                    o[l] = f(s);
                }
            }
            o
        };
        let lo = lane(|s| s.lo, 0);
        let ms = lane(|s| s.m, usize::MAX);
        let nus = lane(|s| s.nu, 0);
        #[cfg(target_arch = "x86_64")]
        let (negate, row, lo_le): (
            avx512::LaneMask,
            [avx512::LaneMask; M],
            [avx512::LaneMask; M],
        ) = (
            lane_bits(|l| lo[l] != ms[l]),
            std::array::from_fn(|j| lane_bits(|l| j <= nus[l])),
            std::array::from_fn(|i| lane_bits(|l| lo[l] <= i)),
        );
        for k in kmin..kmax {
            let mut act = [false; LANES];
            let mut last = [false; LANES];
            let mut first = [false; LANES];
            for l in 0..LANES {
                act[l] = ms[l] <= k && k < nus[l];
                last[l] = k + 1 == nus[l];
                first[l] = k == ms[l];
            }
            #[cfg(target_arch = "x86_64")]
            if KERNEL == AVX512 || KERNEL == AVX2 {
                let near = |i: usize| if i <= k + 3 { avx512::LaneMask::MAX } else { 0 };
                let masks = StepMasks {
                    act: lane_bits(|l| act[l]),
                    last: lane_bits(|l| last[l]),
                    first: lane_bits(|l| first[l]),
                    negate,
                    row,
                    col: std::array::from_fn(|i| lo_le[i] & row[i] & near(i)),
                };
                if KERNEL == AVX512 {
                    // SAFETY: KERNEL is AVX512 only in the build for CPUs with AVX-512F
                    // and FMA.
                    unsafe { bulge_step_avx512(h, k, kmax, &masks, &mut p, &mut q, &mut r) };
                } else {
                    // SAFETY: KERNEL is AVX2 only in the build for CPUs with AVX2 and FMA.
                    unsafe { bulge_step_avx2(h, k, kmax, &masks, &mut p, &mut q, &mut r) };
                }
                continue;
            }
            let (mut x, mut y, mut zz) = (ZERO, ZERO, ZERO);
            let mut live = [false; LANES];
            // The reflector of each lane, branch-free so that it vectorizes: every
            // lane computes both the first-step and the later-step form, and keeps
            // the one it needs (inactive lanes keep p, q, r and h unchanged).
            let km1 = k.saturating_sub(1);
            for l in 0..LANES {
                let (hp, hq, hr) = (h[k][km1][l], h[k + 1][km1][l], h[k + 2][km1][l]);
                let rn = if last[l] { 0.0 } else { hr };
                let xn = hp.abs() + hq.abs() + rn.abs();
                let ix = 1.0 / xn;
                let (pd, qd, rd) = (hp * ix, hq * ix, rn * ix);
                let nz = xn != 0.0;
                let (pn, qn, rn) = if nz { (pd, qd, rd) } else { (hp, hq, rn) };
                let f = first[l];
                let pp = if f { p[l] } else { pn };
                let qq = if f { q[l] } else { qn };
                let rr = if f { r[l] } else { rn };
                let xx = if f { 0.0 } else { xn };
                let s = (pp * pp + qq * qq + rr * rr).sqrt().copysign(pp);
                let on = act[l] && s != 0.0;
                live[l] = on;
                let hold = h[k][km1][l];
                let negate = lo[l] != ms[l];
                let hnew = if f {
                    if negate {
                        -hold
                    } else {
                        hold
                    }
                } else {
                    -s * xx
                };
                h[k][km1][l] = if on { hnew } else { hold };
                let p2 = pp + s;
                let (is, ip) = (1.0 / s, 1.0 / p2);
                let (xs, ys, zs) = (p2 * is, qq * is, rr * is);
                let (q2, r2) = (qq * ip, rr * ip);
                x[l] = xs;
                y[l] = ys;
                zz[l] = zs;
                p[l] = if on {
                    p2
                } else if act[l] {
                    pp
                } else {
                    p[l]
                };
                q[l] = if on {
                    q2
                } else if act[l] {
                    qq
                } else {
                    q[l]
                };
                r[l] = if on {
                    r2
                } else if act[l] {
                    rr
                } else {
                    r[l]
                };
            }
            if !live.iter().any(|v| *v) {
                continue;
            }
            // Row update on rows k..k+2, columns k..=nu (per lane).
            for j in k..=kmax {
                let (top, rest) = h.split_at_mut(k + 1);
                let hk = &mut top[k][j];
                let (r1, r2) = rest.split_at_mut(1);
                let hk1 = &mut r1[0][j];
                let hk2 = &mut r2[0][j];
                for l in 0..LANES {
                    let on = live[l] && j <= nus[l];
                    let three = !last[l];
                    let mut pp = hk[l] + q[l] * hk1[l];
                    let pp3 = pp + r[l] * hk2[l];
                    pp = if three { pp3 } else { pp };
                    let n2 = hk2[l] - pp * zz[l];
                    let n1 = hk1[l] - pp * y[l];
                    let n0 = hk[l] - pp * x[l];
                    hk2[l] = if on && three { n2 } else { hk2[l] };
                    hk1[l] = if on { n1 } else { hk1[l] };
                    hk[l] = if on { n0 } else { hk[l] };
                }
            }
            // Column update on columns k..k+2, rows lo..=min(nu, k + 3) (per lane).
            for (i, hi) in h.iter_mut().enumerate().take((k + 4).min(kmax + 1)) {
                for l in 0..LANES {
                    let on = live[l] && lo[l] <= i && i <= nus[l].min(k + 3);
                    let three = !last[l];
                    let mut pp = x[l] * hi[k][l] + y[l] * hi[k + 1][l];
                    let pp3 = pp + zz[l] * hi[k + 2][l];
                    pp = if three { pp3 } else { pp };
                    let n2 = hi[k + 2][l] - pp * r[l];
                    let n1 = hi[k + 1][l] - pp * q[l];
                    let n0 = hi[k][l] - pp;
                    hi[k + 2][l] = if on && three { n2 } else { hi[k + 2][l] };
                    hi[k + 1][l] = if on { n1 } else { hi[k + 1][l] };
                    hi[k][l] = if on { n0 } else { hi[k][l] };
                }
            }
        }
    }
    st
}

/// Lane masks (bit l for lane l) of one bulge-chase position k, see [`hessenberg_qr`].
#[cfg(target_arch = "x86_64")]
struct StepMasks<const M: usize> {
    act: avx512::LaneMask,
    last: avx512::LaneMask,
    first: avx512::LaneMask,
    /// The first reflector negates h[k][k−1] (the step starts below the active block).
    negate: avx512::LaneMask,
    /// row[j]: column j is inside the lane's block (j ≤ nu).
    row: [avx512::LaneMask; M],
    /// col[i]: row i is inside the lane's column update (lo ≤ i ≤ min(nu, k + 3)).
    col: [avx512::LaneMask; M],
}

/// The bulge chase at position k of [`hessenberg_qr`] (reflector, row update, column
/// update) in AVX-512 intrinsics: the same operations in the same order, unfused, so
/// the same bits; blends instead of per-lane branches.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
// j indexes three rows of h at once.
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
fn bulge_step_avx512<const M: usize>(
    h: &mut [[LaneVec; M]; M],
    k: usize,
    kmax: usize,
    m: &StepMasks<M>,
    p: &mut LaneVec,
    q: &mut LaneVec,
    r: &mut LaneVec,
) {
    use avx512::LaneRegs;
    let zero = LaneRegs::splat(0.0);
    let one = LaneRegs::splat(1.0);
    let km1 = k.saturating_sub(1);
    let (hp, hq, hr) = (
        LaneRegs::ld(&h[k][km1]),
        LaneRegs::ld(&h[k + 1][km1]),
        LaneRegs::ld(&h[k + 2][km1]),
    );
    let rn = LaneRegs::blend(m.last, hr, zero);
    let xn = hp.abs().add(hq.abs()).add(rn.abs());
    let ix = one.div(xn);
    let nz = xn.nonzero();
    let pn = LaneRegs::blend(nz, hp, hp.mul(ix));
    let qn = LaneRegs::blend(nz, hq, hq.mul(ix));
    let rn = LaneRegs::blend(nz, rn, rn.mul(ix));
    let (p0, q0, r0) = (LaneRegs::ld(p), LaneRegs::ld(q), LaneRegs::ld(r));
    let pp = LaneRegs::blend(m.first, pn, p0);
    let qq = LaneRegs::blend(m.first, qn, q0);
    let rr = LaneRegs::blend(m.first, rn, r0);
    let xx = LaneRegs::blend(m.first, xn, zero);
    // copysign(√ss, pp): √ss has its sign bit clear (ss is a sum of squares).
    let s = pp
        .mul(pp)
        .add(qq.mul(qq))
        .add(rr.mul(rr))
        .sqrt()
        .with_sign_of(pp);
    let on = m.act & s.nonzero();
    let hold = LaneRegs::ld(&h[k][km1]);
    let hfirst = LaneRegs::blend(m.negate, hold, hold.neg());
    let hnew = LaneRegs::blend(m.first, s.neg().mul(xx), hfirst);
    LaneRegs::blend(on, hold, hnew).st(&mut h[k][km1]);
    let p2 = pp.add(s);
    let (is, ip) = (one.div(s), one.div(p2));
    let x = p2.mul(is);
    let y = qq.mul(is);
    let zz = rr.mul(is);
    let q2 = qq.mul(ip);
    let r2 = rr.mul(ip);
    let keep = |old: LaneRegs, held: LaneRegs, new: LaneRegs| {
        LaneRegs::blend(on, LaneRegs::blend(m.act, old, held), new)
    };
    let (pv, qv, rv) = (keep(p0, pp, p2), keep(q0, qq, q2), keep(r0, rr, r2));
    pv.st(p);
    qv.st(q);
    rv.st(r);
    if on == 0 {
        return;
    }
    let three = !m.last;
    // Row update on rows k..k+2, columns k..=nu (per lane).
    for j in k..=kmax {
        let upd = on & m.row[j];
        let (a0, a1, a2) = (
            LaneRegs::ld(&h[k][j]),
            LaneRegs::ld(&h[k + 1][j]),
            LaneRegs::ld(&h[k + 2][j]),
        );
        let t = a0.add(qv.mul(a1));
        let t = LaneRegs::blend(three, t, t.add(rv.mul(a2)));
        let n2 = a2.sub(t.mul(zz));
        let n1 = a1.sub(t.mul(y));
        let n0 = a0.sub(t.mul(x));
        LaneRegs::blend(upd & three, a2, n2).st(&mut h[k + 2][j]);
        LaneRegs::blend(upd, a1, n1).st(&mut h[k + 1][j]);
        LaneRegs::blend(upd, a0, n0).st(&mut h[k][j]);
    }
    // Column update on columns k..k+2, rows lo..=min(nu, k + 3) (per lane).
    for (i, hi) in h.iter_mut().enumerate().take((k + 4).min(kmax + 1)) {
        let upd = on & m.col[i];
        let (a0, a1, a2) = (
            LaneRegs::ld(&hi[k]),
            LaneRegs::ld(&hi[k + 1]),
            LaneRegs::ld(&hi[k + 2]),
        );
        let t = x.mul(a0).add(y.mul(a1));
        let t = LaneRegs::blend(three, t, t.add(zz.mul(a2)));
        let n2 = a2.sub(t.mul(rv));
        let n1 = a1.sub(t.mul(qv));
        let n0 = a0.sub(t);
        LaneRegs::blend(upd & three, a2, n2).st(&mut hi[k + 2]);
        LaneRegs::blend(upd, a1, n1).st(&mut hi[k + 1]);
        LaneRegs::blend(upd, a0, n0).st(&mut hi[k]);
    }
}

/// [`bulge_step_avx512`] with AVX2 intrinsics, one group of four lanes at a time (the
/// reflector and the three rows of a group fit in the 16 ymm registers): the same
/// operations in the same order, unfused, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
fn bulge_step_avx2<const M: usize>(
    h: &mut [[LaneVec; M]; M],
    k: usize,
    kmax: usize,
    m: &StepMasks<M>,
    p: &mut LaneVec,
    q: &mut LaneVec,
    r: &mut LaneVec,
) {
    use super::simd::avx2::{Mask, Quad, GROUPS};
    let zero = Quad::splat(0.0);
    let one = Quad::splat(1.0);
    let km1 = k.saturating_sub(1);
    for g in 0..GROUPS {
        let bits = |b: avx512::LaneMask| Mask::of(b, g);
        let (act, last, first, negate) = (bits(m.act), bits(m.last), bits(m.first), bits(m.negate));
        let three = bits(!m.last);
        let (hp, hq, hr) = (
            Quad::ld(&h[k][km1], g),
            Quad::ld(&h[k + 1][km1], g),
            Quad::ld(&h[k + 2][km1], g),
        );
        let rn = Quad::blend(last, hr, zero);
        let xn = hp.abs().add(hq.abs()).add(rn.abs());
        let ix = one.div(xn);
        let nz = xn.nonzero();
        let pn = Quad::blend(nz, hp, hp.mul(ix));
        let qn = Quad::blend(nz, hq, hq.mul(ix));
        let rn = Quad::blend(nz, rn, rn.mul(ix));
        let (p0, q0, r0) = (Quad::ld(p, g), Quad::ld(q, g), Quad::ld(r, g));
        let pp = Quad::blend(first, pn, p0);
        let qq = Quad::blend(first, qn, q0);
        let rr = Quad::blend(first, rn, r0);
        let xx = Quad::blend(first, xn, zero);
        let s = pp
            .mul(pp)
            .add(qq.mul(qq))
            .add(rr.mul(rr))
            .sqrt()
            .with_sign_of(pp);
        let on = act.and(s.nonzero());
        let hold = Quad::ld(&h[k][km1], g);
        let hfirst = Quad::blend(negate, hold, hold.neg());
        let hnew = Quad::blend(first, s.neg().mul(xx), hfirst);
        Quad::blend(on, hold, hnew).st(&mut h[k][km1], g);
        let p2 = pp.add(s);
        let (is, ip) = (one.div(s), one.div(p2));
        let x = p2.mul(is);
        let y = qq.mul(is);
        let zz = rr.mul(is);
        let q2 = qq.mul(ip);
        let r2 = rr.mul(ip);
        let keep =
            |old: Quad, held: Quad, new: Quad| Quad::blend(on, Quad::blend(act, old, held), new);
        let (pv, qv, rv) = (keep(p0, pp, p2), keep(q0, qq, q2), keep(r0, rr, r2));
        pv.st(p, g);
        qv.st(q, g);
        rv.st(r, g);
        if !on.any() {
            continue;
        }
        // Row update on rows k..k+2, columns k..=nu (per lane).
        for j in k..=kmax {
            let upd = on.and(bits(m.row[j]));
            let (a0, a1, a2) = (
                Quad::ld(&h[k][j], g),
                Quad::ld(&h[k + 1][j], g),
                Quad::ld(&h[k + 2][j], g),
            );
            let t = a0.add(qv.mul(a1));
            let t = Quad::blend(three, t, t.add(rv.mul(a2)));
            let n2 = a2.sub(t.mul(zz));
            let n1 = a1.sub(t.mul(y));
            let n0 = a0.sub(t.mul(x));
            Quad::blend(upd.and(three), a2, n2).st(&mut h[k + 2][j], g);
            Quad::blend(upd, a1, n1).st(&mut h[k + 1][j], g);
            Quad::blend(upd, a0, n0).st(&mut h[k][j], g);
        }
        // Column update on columns k..k+2, rows lo..=min(nu, k + 3) (per lane).
        for (i, hi) in h.iter_mut().enumerate().take((k + 4).min(kmax + 1)) {
            let upd = on.and(bits(m.col[i]));
            let (a0, a1, a2) = (
                Quad::ld(&hi[k], g),
                Quad::ld(&hi[k + 1], g),
                Quad::ld(&hi[k + 2], g),
            );
            let t = x.mul(a0).add(y.mul(a1));
            let t = Quad::blend(three, t, t.add(zz.mul(a2)));
            let n2 = a2.sub(t.mul(rv));
            let n1 = a1.sub(t.mul(qv));
            let n0 = a0.sub(t);
            Quad::blend(upd.and(three), a2, n2).st(&mut hi[k + 2], g);
            Quad::blend(upd, a1, n1).st(&mut hi[k + 1], g);
            Quad::blend(upd, a0, n0).st(&mut hi[k], g);
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::linear::random;
    use crate::linear::solve::qr;
    use crate::linear::solve::simd::avx512_kernels_testable;
    use rand::{Rng, SeedableRng};

    /// (α, β) over [−1, 2]² and the named points.
    pub(in crate::linear::solve) fn points() -> Vec<(f64, f64)> {
        let axis: Vec<f64> = (0..11).map(|i| -1.0 + 0.3 * i as f64).collect();
        let mut pts: Vec<(f64, f64)> = axis
            .iter()
            .flat_map(|&b| axis.iter().map(move |&a| (a, b)))
            .collect();
        pts.extend([(0.5, 0.5), (0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (0.25, 0.75)]);
        pts
    }

    /// Eigenvalues of one lane: up to M values and their count.
    type LaneEig<const M: usize> = ([(f64, f64); M], usize);

    /// Each lane's eigenvalues from [`hessenberg_qr`], None where its QR failed.
    fn lane_qr<const KERNEL: u8, const M: usize>(
        h: &mut [[LaneVec; M]; M],
        n: usize,
    ) -> [Option<LaneEig<M>>; LANES] {
        let st = hessenberg_qr::<KERNEL, M>(h, n);
        std::array::from_fn(|l| (!st[l].failed).then_some((st[l].values, st[l].count)))
    }

    /// The SIMD kernels this CPU can run, to compare with the portable code (a skip
    /// of a required one fails, see `avx2_kernels_testable`).
    pub(in crate::linear::solve) fn simd_kernels(test: &str) -> Vec<u8> {
        let mut k = Vec::new();
        if super::super::simd::avx2_kernels_testable(test) {
            k.push(AVX2);
        }
        if avx512_kernels_testable(test) {
            k.push(AVX512);
        }
        k
    }

    /// The lockstep QR gives each lane exactly the eigenvalues of `qr::eigenvalues`, on
    /// matrices whose lanes deflate at different times (random, triangular, with
    /// repeated and zero eigenvalues, complex pairs).
    /// Both at TD(0)'s size (8) and at the algorithms' (16); every SIMD kernel gives the
    /// portable code's bits.
    #[test]
    fn lockstep_qr_equals_the_scalar_qr() {
        let kernels = simd_kernels("lockstep_qr_equals_the_scalar_qr");
        lockstep_case::<N>(&kernels, 30);
        lockstep_case::<16>(&kernels, 8);
    }

    fn lockstep_case<const M: usize>(kernels: &[u8], trials: usize) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for n in 1..M {
            for trial in 0..trials {
                let mut a = [[ZERO; M]; M];
                let mut flat = vec![vec![0.0; n * n]; LANES];
                for l in 0..LANES {
                    let kind = (trial + l) % 5;
                    for i in 0..n {
                        for j in 0..n {
                            let x: f64 = rng.random_range(-1.0..1.0);
                            let v = match kind {
                                0 => x,
                                1 if j < i => 0.0,      // triangular
                                2 if i % 2 == 1 => 0.5, // repeated rows
                                3 => {
                                    if i == j {
                                        0.0
                                    } else if j == (i + 1) % n {
                                        1.0
                                    } else {
                                        0.0
                                    }
                                } // rotation
                                4 => x * 1e-6 + if i == j { 1.0 } else { 0.0 },
                                _ => x,
                            };
                            a[i][j][l] = v;
                            flat[l][i * n + j] = v;
                        }
                    }
                }
                hessenberg(&mut a, n);
                let start = a;
                let got = lane_qr::<PORTABLE, M>(&mut a, n);
                for &kernel in kernels {
                    let mut wide = start;
                    let fast = if kernel == AVX2 {
                        lane_qr::<AVX2, M>(&mut wide, n)
                    } else {
                        lane_qr::<AVX512, M>(&mut wide, n)
                    };
                    for (f, g) in fast.iter().zip(&got) {
                        let bits = |e: &Option<LaneEig<M>>| {
                            e.map(|(v, c)| {
                                v[..c]
                                    .iter()
                                    .map(|x| (x.0.to_bits(), x.1.to_bits()))
                                    .collect::<Vec<_>>()
                            })
                        };
                        assert_eq!(
                            bits(f),
                            bits(g),
                            "n={n} trial {trial}: kernel {kernel} chase"
                        );
                    }
                }
                for l in 0..LANES {
                    let mut want = Vec::new();
                    let ok = qr::eigenvalues(&mut flat[l], n, &mut want);
                    match (&got[l], ok) {
                        (Some((vals, cnt)), Some(())) => {
                            assert_eq!(*cnt, n);
                            for (g, w) in vals[..n].iter().zip(&want) {
                                assert_eq!(
                                    g.0.to_bits(),
                                    w.0.to_bits(),
                                    "n={n} trial {trial} lane {l}"
                                );
                                assert_eq!(
                                    g.1.to_bits(),
                                    w.1.to_bits(),
                                    "n={n} trial {trial} lane {l}"
                                );
                            }
                        }
                        (None, None) => {}
                        (g, w) => panic!("n={n} trial {trial} lane {l}: {g:?} vs {w:?}"),
                    }
                }
            }
        }
    }

    /// The AVX2, AVX-512 and portable squarings give the same bits (at sizes 8 and 16), and out · pend = S² · p2 /
    /// 2^e with the largest entry in [1, 2), also where the square all but vanishes
    /// (lanes 6 and 7: pend would leave 2^±400, so out is scaled at once).
    #[test]
    fn squaring_builds_agree_and_scale_exactly() {
        let kernels = simd_kernels("squaring_builds_agree_and_scale_exactly");
        squaring_case::<N>(&kernels);
        squaring_case::<16>(&kernels);
    }

    fn squaring_case<const M: usize>(kernels: &[u8]) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for n in 1..M {
            let mut sm = [[ZERO; M]; M];
            let mut pend = ZERO;
            for l in 0..LANES {
                let tiny = if l >= 6 { 1e-130 } else { 1.0 };
                for row in sm.iter_mut().take(n) {
                    for v in row.iter_mut().take(n + 1) {
                        v[l] = tiny * rng.random_range(-1.0..1.0);
                    }
                }
                sm[n][n][l] = tiny;
                pend[l] = 2f64.powi(rng.random_range(-3..3));
            }
            let run = |kernel: u8| {
                let (mut out, mut p) = ([[ZERO; M]; M], pend);
                let e = match kernel {
                    AVX512 => square::<AVX512, M>(&sm, n, &mut p, &mut out),
                    AVX2 => square::<AVX2, M>(&sm, n, &mut p, &mut out),
                    _ => square::<PORTABLE, M>(&sm, n, &mut p, &mut out),
                };
                (out, p, e)
            };
            let (out, p, e) = run(PORTABLE);
            for &kernel in kernels {
                let (o2, p2, e2) = run(kernel);
                assert_eq!((p, e), (p2, e2), "kernel {kernel}");
                for i in 0..M {
                    for j in 0..M {
                        for l in 0..LANES {
                            assert_eq!(out[i][j][l].to_bits(), o2[i][j][l].to_bits());
                        }
                    }
                }
            }
            for l in 0..LANES {
                assert_eq!(p[l] == 1.0, l >= 6 || e[l] == 0, "lane {l}: pend {}", p[l]);
                let mut mx = 0.0f64;
                for i in 0..M {
                    for j in 0..M {
                        let pp = pend[l] * pend[l];
                        let want: f64 = (0..M).map(|k| sm[i][k][l] * sm[k][j][l]).sum::<f64>() * pp;
                        let size: f64 = (0..M)
                            .map(|k| (sm[i][k][l] * sm[k][j][l]).abs())
                            .sum::<f64>()
                            * pp;
                        let got = out[i][j][l] * p[l] * 2f64.powi(e[l] as i32);
                        assert!((got - want).abs() <= 1e-14 * size, "n={n} lane {l}");
                        mx = mx.max((out[i][j][l] * p[l]).abs());
                    }
                }
                assert!((1.0..2.0).contains(&mx), "n={n} lane {l}: max {mx}");
            }
        }
    }

    /// The baseline build (no AVX, FMA in software) gives the bits of the build this
    /// CPU runs: a result never depends on the CPU's features.
    #[test]
    fn every_build_gives_the_same_bits() {
        // Without AVX-512 this compares the AVX2 build (or the baseline) instead.
        avx512_kernels_testable("every_build_gives_the_same_bits");
        let p = random::random_baird(8, random::FeatureDist::Gaussian, 4)
            .to_problem()
            .unwrap();
        let pts = points();
        for c in pts.chunks_exact(LANES).take(6) {
            let alpha: LaneVec = LaneVec(std::array::from_fn(|l| c[l].0));
            let beta: LaneVec = LaneVec(std::array::from_fn(|l| c[l].1));
            let batch = Batch {
                problem: &p,
                alpha,
                beta,
                eta: 1e-3,
                iters: 50_000,
            };
            let fast = measure_best_build(&batch);
            let base = measure_lanes::<PORTABLE>(&batch);
            for (x, y) in [
                (fast.ln_vbar, base.ln_vbar),
                (fast.ln_theta, base.ln_theta),
                (fast.rate, base.rate),
                (fast.raw, base.raw),
                (fast.max_phi, base.max_phi),
            ] {
                for l in 0..LANES {
                    assert_eq!(x[l].to_bits(), y[l].to_bits(), "pixel {:?}", c[l]);
                }
            }
            assert_eq!(fast.rate_ok, base.rate_ok);
        }
    }
}
