//! θ_T and every eigenvalue of Â(α, β) from A₀'s eigenbasis: a pixel without dense
//! matrices.
//!
//! In A₀'s eigenbasis (y = V⁻¹θ) the pixel's matrix is diagonal plus rank 2,
//! L = Λ + Ũ S̃ W̃ (Ũ = V⁻¹P̃, W̃ = P̃ᵀV), and its characteristic polynomial is
//! p(z) = det(zI − L) = Πⱼ(z − λⱼ) · f(z), f the secular function of the parent
//! module, each evaluation O(k).
//!
//! **All k roots.** The Ehrlich–Aberth iteration on p, started next to the poles
//! (L's roots are A₀'s eigenvalues moved by a rank-2 update): for each root z,
//! z ← z − N/(1 − N Σ_{l≠i} 1/(z − z_l)), N = p/p′. p′/p = Σⱼ 1/(z − λⱼ) + f′/f, with
//! the nearest pole s taken out of f analytically (rank-1 residue, so
//! (z − λₛ) f(z) = t det A − tr(adj(A) R), t = z − λₛ, A = I − S̃ M_reg, R = S̃ cₛ):
//! no cancellation between 1/(z − λₛ) and f′/f next to a pole. A pixel starts from
//! the roots at the nearest point of a fixed lattice of anchors in (α, β) (spacing
//! [`ANCHOR`]), each solved once from the starts next to the poles and cached: the
//! pixel's bits are a function of (α, β) alone, not of the grid or the threads.
//!
//! **Certificate.** Weierstrass' inclusion (Braess & Hadeler): with the k distinct
//! approximations zᵢ and Wᵢ = p(zᵢ)/Π_{l≠i}(zᵢ − z_l), the discs |z − zᵢ| ≤ k|Wᵢ|
//! hold every root of p, and a connected component of m discs holds exactly m. |p(zᵢ)|
//! is bounded above by its computed value plus a bound on the rounding of f's sums,
//! so each root's eigenvalue is known to within its disc's radius, or, where discs
//! overlap, the extent of its component. The rates then follow from the whole
//! spectrum by the rule of the full path, and they stand when every value that could
//! set them is known to 10⁻¹³ per update (`rates_from_spectrum` in the scalar path:
//! a value known less well must lie below both rates even at its disc's edge, or in
//! the zero band with a growth within the tolerance of 0). The candidates' eigenvectors
//! for the visibility test come from the expansion below, each checked by its
//! residual against the dense Â.
//!
//! **θ_T.** With right and left eigenvectors rᵢ = (zᵢ − Λ)⁻¹ Ũ S̃ gᵢ and
//! lᵢᵀ = hᵢᵀ W̃ (zᵢ − Λ)⁻¹ (gᵢ, hᵢ the right and left null vectors of the 2 × 2
//! I − M(zᵢ)S̃), μᵢ = 1 + ηzᵢ and c = V⁻¹ η b̂,
//!
//! ```text
//! y_T = Σᵢ rᵢ [ (lᵢᵀy₀) μᵢᵀ + (lᵢᵀc) (μᵢᵀ − 1)/(μᵢ − 1) ] / (lᵢᵀrᵢ),     θ_T = V y_T,
//! ```
//!
//! the T updates in closed form (Σ_{t<T} μᵗ = T at μ = 1), kept on a common log-scale
//! so a divergent pixel stays finite. Both vectors are scaled by t = zᵢ − λₛ so that
//! a root next to its pole gives finite entries. Its error is the eigenbasis'
//! rounding times the cancellation of the sum: the pixel is handed to the dense power
//! when Σᵢ‖termᵢ‖/‖y_T‖ · maxᵢ κᵢ (κᵢ = ‖lᵢ‖‖rᵢ‖/|lᵢᵀrᵢ|, the eigenvalue's condition
//! number) exceeds [`CANCEL_MAX`].
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use faer::c64;

use super::super::phases::{self, count, Count, Phase};
use super::{x_of, LowRank};

mod fused;

/// Aberth sweeps before the pixel is handed back.
const MAX_SWEEPS: usize = 80;
/// A root is final when its step is below this times max(|z|, the pole scale).
const STEP_TOL: f64 = 1e-14;
/// ... or when its step stopped shrinking (halving) while below this.
const STALL_TOL: f64 = 1e-9;
/// ... or when its steps shrink cubically below this (see `aberth`).
const CUBIC_TOL: f64 = 1e-6;
/// The largest cancellation × condition number accepted for θ_T: with the
/// eigenbasis rounded to ≈ 10⁻¹⁵ relative, an error of θ_T below ≈ 10⁻⁹ relative.
pub(super) const CANCEL_MAX: f64 = 1e6;

/// One pixel's result on the spectral path.
pub(in crate::linear::solve) struct SpectralPixel {
    /// Every eigenvalue of Â (re, im), each conjugate pair both ways, and for each the
    /// index of its root.
    pub values: Vec<(f64, f64)>,
    pub value_root: Vec<usize>,
    /// How far each value may be from an eigenvalue: its inclusion disc's radius, or
    /// the extent of the connected discs it shares a component with (which hold as
    /// many eigenvalues as roots).
    pub uncertainty: Vec<f64>,
    /// Every disc finite and the spectrum closed under conjugation.
    pub certified: bool,
    /// θ_T = e^scale · theta, or None when the expansion failed its check.
    pub theta: Option<(Vec<f64>, f64)>,
    /// What each root's right eigenvector is formed from, where the expansion formed
    /// them all ([`LowRank::root_vector`] forms one again, bit for bit): only the
    /// rates' candidates need theirs, so the expansion keeps none of its k vectors.
    pub vectors: Option<RootVectors>,
}

/// The inputs of [`fused::root_vectors`] for every root of a pixel (u_d from `da` by
/// [`fill_ud`], the floor from the basis).
pub(in crate::linear::solve) struct RootVectors {
    s: [f64; 4],
    da: [f64; 2],
    clustered: bool,
    roots: Vec<RootInputs>,
}

/// One root's inputs: z, t = z − λₛ, the index of its nearest pole s, (q, h) and
/// that pole's own entries.
struct RootInputs {
    z: c64,
    t: c64,
    sk: usize,
    qh: ([c64; 2], [c64; 2]),
    at_pole: (c64, c64),
}

/// The per-problem part of the spectral path (built with [`LowRank`]).
pub(super) struct Basis {
    /// λⱼ, split for the vector loops.
    lam_re: Vec<f64>,
    lam_im: Vec<f64>,
    /// cⱼ's entries (11, 12, 21, 22) as re, im: eight columns of length k.
    c: [Vec<f64>; 8],
    /// V (k × k row-major, split).
    v_re: Vec<f64>,
    v_im: Vec<f64>,
    /// Ũ = V⁻¹P̃'s columns and W̃ = P̃ᵀV's rows, split.
    u_re: [Vec<f64>; 2],
    u_im: [Vec<f64>; 2],
    w_re: [Vec<f64>; 2],
    w_im: [Vec<f64>; 2],
    /// V⁻¹θ₀ and V⁻¹b, split.
    y0_re: Vec<f64>,
    y0_im: Vec<f64>,
    yb_re: Vec<f64>,
    yb_im: Vec<f64>,
    /// A fixed irregular vector (the inverse steps' generic part).
    generic: Vec<f64>,
    rbar: f64,
    /// 10⁻⁴ max|λⱼ|: the starts' offset from the poles and the steps' absolute floor.
    zscale: f64,
    /// Roots at the anchors solved so far (None where they did not converge).
    anchors: Anchors,
    /// The expansion's pole arrays, padded to whole lane blocks.
    pad: fused::Padded,
}

impl Basis {
    /// How close to its pole a root's start vector is held (the `floor` of
    /// [`fused::root_vectors`]).
    fn vector_floor(&self) -> f64 {
        1e-13 * self.zscale
    }
}

type Roots = (Vec<f64>, Vec<f64>);
/// The anchors' roots by lattice point.
type Anchors = Mutex<HashMap<(i64, i64), Option<Arc<Roots>>>>;
/// A complex vector as (re, im).
type Vector = (Vec<f64>, Vec<f64>);

/// The anchors' spacing in α and β.
const ANCHOR: f64 = 0.125;

impl Basis {
    pub(super) fn new(
        lam: &[c64],
        coef: &[[f64; 8]],
        v: faer::MatRef<c64>,
        u: faer::MatRef<c64>,
        w: faer::MatRef<c64>,
        (y0, yb, rbar): (Vec<c64>, Vec<c64>, f64),
    ) -> Basis {
        let k = lam.len();
        let c = std::array::from_fn(|e| coef.iter().map(|c| c[e]).collect());
        let lmax = lam.iter().map(|l| l.norm()).fold(0.0f64, f64::max);
        let mut basis = Basis {
            lam_re: lam.iter().map(|l| l.re).collect(),
            lam_im: lam.iter().map(|l| l.im).collect(),
            c,
            v_re: (0..k * k).map(|i| v[(i / k, i % k)].re).collect(),
            v_im: (0..k * k).map(|i| v[(i / k, i % k)].im).collect(),
            u_re: std::array::from_fn(|a| (0..k).map(|j| u[(j, a)].re).collect()),
            u_im: std::array::from_fn(|a| (0..k).map(|j| u[(j, a)].im).collect()),
            w_re: std::array::from_fn(|a| (0..k).map(|j| w[(a, j)].re).collect()),
            w_im: std::array::from_fn(|a| (0..k).map(|j| w[(a, j)].im).collect()),
            y0_re: y0.iter().map(|v| v.re).collect(),
            y0_im: y0.iter().map(|v| v.im).collect(),
            yb_re: yb.iter().map(|v| v.re).collect(),
            yb_im: yb.iter().map(|v| v.im).collect(),
            generic: (0..k)
                .map(|j| 1.0 + 0.37 * ((j * 7919) % 101) as f64 / 101.0)
                .collect(),
            rbar,
            zscale: 1e-4 * lmax.max(1e-300),
            anchors: Mutex::new(HashMap::new()),
            pad: fused::Padded::default(),
        };
        basis.pad = fused::Padded::new(&basis);
        basis
    }
}

/// Lanes of the pole loops: eight independent partial sums per quantity, added in a
/// fixed order (the same bits from every vector width).
const L: usize = 8;

/// Σ over poles j ≠ skip of tⱼ = 1/(z − λⱼ), tⱼcⱼ and (with `DERIV`) −tⱼ²cⱼ.
#[derive(Clone, Copy, Default)]
struct Sums {
    t: c64,
    m: [c64; 4],
    dm: [c64; 4],
}

/// One block of L poles: every quantity a lane-wise array operation, so each line
/// is one vector instruction.
#[inline(always)]
fn pole_block<const DERIV: bool>(
    z: c64,
    lr: &[f64; L],
    li: &[f64; L],
    cc: [&[f64; L]; 8],
    acc: &mut [[f64; L]; 18],
) {
    let mut tr = [0.0f64; L];
    let mut ti = [0.0f64; L];
    let mut inv = [0.0f64; L];
    for l in 0..L {
        let (dr, di) = (z.re - lr[l], z.im - li[l]);
        inv[l] = 1.0 / (dr * dr + di * di);
        tr[l] = dr * inv[l];
        ti[l] = -di * inv[l];
    }
    for l in 0..L {
        acc[0][l] += tr[l];
        acc[1][l] += ti[l];
    }
    for e in 0..4 {
        let (cr, ci) = (cc[2 * e], cc[2 * e + 1]);
        let (mut re, mut im) = (acc[2 + 2 * e], acc[3 + 2 * e]);
        for l in 0..L {
            re[l] += cr[l] * tr[l] - ci[l] * ti[l];
            im[l] += cr[l] * ti[l] + ci[l] * tr[l];
        }
        acc[2 + 2 * e] = re;
        acc[3 + 2 * e] = im;
    }
    if DERIV {
        let mut t2r = [0.0f64; L];
        let mut t2i = [0.0f64; L];
        for l in 0..L {
            t2r[l] = tr[l] * tr[l] - ti[l] * ti[l];
            t2i[l] = 2.0 * tr[l] * ti[l];
        }
        for e in 0..4 {
            let (cr, ci) = (cc[2 * e], cc[2 * e + 1]);
            let (mut re, mut im) = (acc[10 + 2 * e], acc[11 + 2 * e]);
            for l in 0..L {
                re[l] -= cr[l] * t2r[l] - ci[l] * t2i[l];
                im[l] -= cr[l] * t2i[l] + ci[l] * t2r[l];
            }
            acc[10 + 2 * e] = re;
            acc[11 + 2 * e] = im;
        }
    }
}

#[inline(always)]
fn pole_sums<const DERIV: bool>(b: &Basis, z: c64, lo: usize, hi: usize, acc: &mut [[f64; L]; 18]) {
    let n = hi - lo;
    let (lr, li) = (&b.lam_re[lo..hi], &b.lam_im[lo..hi]);
    let cs: [&[f64]; 8] = std::array::from_fn(|e| &b.c[e][lo..hi]);
    let body = n - n % L;
    for c in (0..body).step_by(L) {
        #[inline(always)]
        fn lanes(x: &[f64], c: usize) -> &[f64; L] {
            x[c..c + L].try_into().expect("L lanes")
        }
        let ccr: [&[f64; L]; 8] = [
            lanes(cs[0], c),
            lanes(cs[1], c),
            lanes(cs[2], c),
            lanes(cs[3], c),
            lanes(cs[4], c),
            lanes(cs[5], c),
            lanes(cs[6], c),
            lanes(cs[7], c),
        ];
        pole_block::<DERIV>(z, lanes(lr, c), lanes(li, c), ccr, acc);
    }
    if body < n {
        // The tail as one block padded with poles far away (terms exactly 0 but for
        // rounding in lanes that only ever hold padding).
        let pad = |x: &[f64], fill: f64| -> [f64; L] {
            std::array::from_fn(|l| if body + l < n { x[body + l] } else { fill })
        };
        let cc: [[f64; L]; 8] = std::array::from_fn(|e| pad(cs[e], 0.0));
        let ccr: [&[f64; L]; 8] = std::array::from_fn(|e| &cc[e]);
        let mut tail = [[0.0f64; L]; 18];
        pole_block::<DERIV>(z, &pad(lr, 1e300), &pad(li, 0.0), ccr, &mut tail);
        for (a, t) in acc.iter_mut().zip(&tail) {
            for l in 0..L {
                a[l] += t[l];
            }
        }
    }
}

/// The sums over every pole but `skip`, in two vectorized runs.
#[inline(always)]
fn sums_without<const DERIV: bool>(b: &Basis, z: c64, skip: usize) -> Sums {
    let mut acc = [[0.0f64; L]; 18];
    let k = b.lam_re.len();
    pole_sums::<DERIV>(b, z, 0, skip, &mut acc);
    pole_sums::<DERIV>(b, z, skip + 1, k, &mut acc);
    let red = |a: &[f64; L]| ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]));
    let cx = |i: usize| c64::new(red(&acc[i]), red(&acc[i + 1]));
    Sums {
        t: cx(0),
        m: std::array::from_fn(|e| cx(2 + 2 * e)),
        dm: std::array::from_fn(|e| cx(10 + 2 * e)),
    }
}

/// N = S M for real S and complex M (2 × 2 row-major).
#[inline]
fn s_times(s: &[f64; 4], m: &[c64; 4]) -> [c64; 4] {
    super::s_times(s, m)
}

/// M S for complex M and real S.
#[inline]
fn times_s(m: &[c64; 4], s: &[f64; 4]) -> [c64; 4] {
    [
        m[0] * s[0] + m[1] * s[2],
        m[0] * s[1] + m[1] * s[3],
        m[2] * s[0] + m[3] * s[2],
        m[2] * s[1] + m[3] * s[3],
    ]
}

#[inline]
fn det2(a: &[c64; 4]) -> c64 {
    a[0] * a[3] - a[1] * a[2]
}

/// tr(adj(A) R) for 2 × 2 A, R: adj [[a, b], [c, d]] = [[d, −b], [−c, a]].
#[inline]
fn tr_adj(a: &[c64; 4], r: &[c64; 4]) -> c64 {
    a[3] * r[0] - a[1] * r[2] - a[2] * r[1] + a[0] * r[3]
}

/// The pole nearest to z (the first of equals): lane-wise minima over blocks of L
/// poles, then the smallest distance across lanes, ties to the smaller index.
#[inline(always)]
fn nearest_pole(b: &Basis, z: c64) -> usize {
    let k = b.lam_re.len();
    let (lr, li) = (&b.lam_re[..k], &b.lam_im[..k]);
    let body = k - k % L;
    let mut bd = [f64::INFINITY; L];
    let mut bj = [0u64; L];
    for c in (0..body).step_by(L) {
        let a: &[f64; L] = lr[c..c + L].try_into().expect("L lanes");
        let e: &[f64; L] = li[c..c + L].try_into().expect("L lanes");
        for l in 0..L {
            let (dr, di) = (z.re - a[l], z.im - e[l]);
            let d = dr * dr + di * di;
            let better = d < bd[l];
            bd[l] = if better { d } else { bd[l] };
            bj[l] = if better { (c + l) as u64 } else { bj[l] };
        }
    }
    let mut best = (f64::INFINITY, 0usize);
    for l in 0..L {
        if bd[l] < best.0 || (bd[l] == best.0 && (bj[l] as usize) < best.1) {
            best = (bd[l], bj[l] as usize);
        }
    }
    for j in body..k {
        let d = (z.re - lr[j]) * (z.re - lr[j]) + (z.im - li[j]) * (z.im - li[j]);
        if d < best.0 {
            best = (d, j);
        }
    }
    best.1
}

#[inline(always)]
fn aberth_run(z: c64, rr: &[f64], ri: &[f64], acc: &mut [[f64; L]; 2]) {
    let n = rr.len();
    let body = n - n % L;
    let step = |j: usize, l: usize, acc: &mut [[f64; L]; 2]| {
        let (dr, di) = (z.re - rr[j], z.im - ri[j]);
        let inv = 1.0 / (dr * dr + di * di);
        acc[0][l] += dr * inv;
        acc[1][l] -= di * inv;
    };
    for c in (0..body).step_by(L) {
        let a: &[f64; L] = rr[c..c + L].try_into().expect("L lanes");
        let b: &[f64; L] = ri[c..c + L].try_into().expect("L lanes");
        for l in 0..L {
            let (dr, di) = (z.re - a[l], z.im - b[l]);
            let inv = 1.0 / (dr * dr + di * di);
            acc[0][l] += dr * inv;
            acc[1][l] -= di * inv;
        }
    }
    for j in body..n {
        step(j, j - body, acc);
    }
}

/// Σ_{l≠i} 1/(z − z_l), in lanes.
#[inline(always)]
fn aberth_sum(z: c64, roots_re: &[f64], roots_im: &[f64], i: usize) -> c64 {
    let mut acc = [[0.0f64; L]; 2];
    aberth_run(z, &roots_re[..i], &roots_im[..i], &mut acc);
    aberth_run(z, &roots_re[i + 1..], &roots_im[i + 1..], &mut acc);
    let red = |a: &[f64; L]| ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]));
    c64::new(red(&acc[0]), red(&acc[1]))
}

/// g(z) = (z − λₛ) f(z) and an estimate of its rounding: that of the final 2 × 2
/// combination of the computed sums, 16ε times the size of its terms.
#[inline(always)]
fn g_rounded(b: &Basis, s: &[f64; 4], sums: &Sums, z: c64, skip: usize) -> (c64, f64) {
    let one = c64::new(1.0, 0.0);
    let t = z - c64::new(b.lam_re[skip], b.lam_im[skip]);
    let n = s_times(s, &sums.m);
    let a = [one - n[0], -n[1], -n[2], one - n[3]];
    let cs: [c64; 4] = std::array::from_fn(|e| c64::new(b.c[2 * e][skip], b.c[2 * e + 1][skip]));
    let r = s_times(s, &cs);
    let g = t * det2(&a) - tr_adj(&a, &r);
    let size = t.norm()
        * (1.0 + n[0].norm() + n[3].norm() + n[0].norm() * n[3].norm() + n[1].norm() * n[2].norm())
        + a[3].norm() * r[0].norm()
        + a[1].norm() * r[2].norm()
        + a[2].norm() * r[1].norm()
        + a[0].norm() * r[3].norm();
    (g, 16.0 * f64::EPSILON * size)
}

/// Starts next to the poles: each moved by zscale in a direction that turns with j
/// (distinct even for equal poles, never on the real axis).
fn cold_starts(b: &Basis) -> (Vec<f64>, Vec<f64>) {
    let k = b.lam_re.len();
    let zs = b.zscale;
    (0..k)
        .map(|j| {
            let phi = 0.1 + 2.0 * std::f64::consts::PI * 0.37 * j as f64 / k as f64;
            (b.lam_re[j] + zs * phi.cos(), b.lam_im[j] + zs * phi.sin())
        })
        .unzip()
}

/// The Ehrlich–Aberth iteration from the given starts: the roots (re, im), or None
/// when it does not converge in [`MAX_SWEEPS`].
#[inline(always)]
fn aberth(
    b: &Basis,
    s: &[f64; 4],
    mut zr: Vec<f64>,
    mut zi: Vec<f64>,
) -> Option<(Vec<f64>, Vec<f64>)> {
    let k = b.lam_re.len();
    let zs = b.zscale;
    let s = *s;
    let mut done = vec![false; k];
    let mut prev = vec![f64::INFINITY; k];
    let mut step = vec![c64::new(0.0, 0.0); k];
    let mut converged = false;
    // Root evaluations, for `bench lowrank --phases` (counted once, at the exit).
    let mut updates = 0u64;
    for _ in 0..MAX_SWEEPS {
        for i in 0..k {
            if done[i] {
                step[i] = c64::new(0.0, 0.0);
                continue;
            }
            updates += 1;
            let z = c64::new(zr[i], zi[i]);
            let skip = nearest_pole(b, z);
            let sums = sums_without::<true>(b, z, skip);
            let (g, dg) = removed(b, &s, &sums, z, skip);
            if g == c64::new(0.0, 0.0) {
                step[i] = c64::new(0.0, 0.0);
                done[i] = true;
                continue;
            }
            let newton = (sums.t + dg / g).inv();
            let ab = aberth_sum(z, &zr, &zi, i);
            let corr = newton / (c64::new(1.0, 0.0) - newton * ab);
            if !(corr.re.is_finite() && corr.im.is_finite()) {
                count(Count::RootUpdates, updates);
                return None;
            }
            step[i] = corr;
        }
        for i in 0..k {
            if done[i] {
                continue;
            }
            let corr = step[i];
            zr[i] -= corr.re;
            zi[i] -= corr.im;
            let size = corr.norm();
            let scale = c64::new(zr[i], zi[i]).norm().max(zs);
            // Done when the step is at rounding level, when it stopped shrinking, or
            // when the last two steps show the cubic convergence that makes the next
            // one below STEP_TOL: with sₙ ≈ C sₙ₋₁³, the next is ≈ sₙ⁴/sₙ₋₁³ (relative
            // sizes; only once sₙ ≤ CUBIC_TOL, in the asymptotic regime). That saves
            // the update that would only confirm it; the certificate bounds the rest.
            let (rel, rel_prev) = (size / scale, prev[i] / scale);
            let cubic = rel <= CUBIC_TOL
                && rel_prev.is_finite()
                && rel.powi(4) <= STEP_TOL * rel_prev.powi(3);
            if size <= STEP_TOL * scale
                || (size <= STALL_TOL * scale && size > 0.5 * prev[i])
                || cubic
            {
                done[i] = true;
            }
            prev[i] = size;
        }
        if done.iter().all(|&d| d) {
            converged = true;
            break;
        }
    }
    count(Count::RootUpdates, updates);
    if !converged {
        return None;
    }
    Some((zr, zi))
}

/// (g, g′) with g(z) = (z − λₛ) f(z), the secular function with pole s removed.
#[inline(always)]
fn removed(b: &Basis, s: &[f64; 4], sums: &Sums, z: c64, skip: usize) -> (c64, c64) {
    let one = c64::new(1.0, 0.0);
    let t = z - c64::new(b.lam_re[skip], b.lam_im[skip]);
    let n = s_times(s, &sums.m);
    let a = [one - n[0], -n[1], -n[2], one - n[3]];
    let dn = s_times(s, &sums.dm);
    let da = [-dn[0], -dn[1], -dn[2], -dn[3]];
    let cs: [c64; 4] = std::array::from_fn(|e| c64::new(b.c[2 * e][skip], b.c[2 * e + 1][skip]));
    let r = s_times(s, &cs);
    let det = det2(&a);
    let ddet = da[0] * a[3] + a[0] * da[3] - da[1] * a[2] - a[1] * da[2];
    let g = t * det - tr_adj(&a, &r);
    let dg = det + t * ddet - tr_adj(&da, &r);
    (g, dg)
}

impl LowRank {
    /// The roots at the anchor nearest to (α, β), solved from cold starts once.
    #[inline(always)]
    fn anchor_roots(&self, b: &Basis, alpha: f64, beta: f64) -> Option<Arc<Roots>> {
        let key = (
            (alpha / ANCHOR).round() as i64,
            (beta / ANCHOR).round() as i64,
        );
        if let Some(r) = b.anchors.lock().expect("anchor cache").get(&key) {
            return r.clone();
        }
        let (a, c) = (key.0 as f64 * ANCHOR, key.1 as f64 * ANCHOR);
        let s = self.s_tilde(a, c);
        let roots = if s.iter().all(|&v| v == 0.0) {
            None
        } else {
            let (r, i) = cold_starts(b);
            // (Timed by start/add, not a closure: a closure that is not
            // `#[inline(always)]` loses the vector width of `crate::simd::widest_simd`.)
            let started = phases::start();
            let roots = aberth(b, &s, r, i).map(|(r, i)| Arc::new((r, i)));
            phases::add(Phase::Anchor, started);
            roots
        };
        // Another thread may have put the same (bit-identical) roots in meanwhile.
        b.anchors
            .lock()
            .expect("anchor cache")
            .insert(key, roots.clone());
        roots
    }

    /// The spectral path for the pixel with S̃ = `s`: every eigenvalue (certified or
    /// not) and θ_T, or None when the roots did not converge.
    pub(in crate::linear::solve) fn spectral(
        &self,
        s: [f64; 4],
        (alpha, beta): (f64, f64),
        eta: f64,
        iters: u64,
    ) -> Option<SpectralPixel> {
        let b = self.basis.as_ref()?;
        if s.iter().all(|&v| v == 0.0) {
            // Â = A₀: no rank-2 structure to solve for (its spectrum is Λ itself, but
            // f ≡ 1 leaves nothing to certify the expansion with).
            return None;
        }
        crate::simd::widest_simd(
            #[inline(always)]
            || self.spectral_in(b, s, (alpha, beta), eta, iters),
        )
    }

    #[inline(always)]
    fn spectral_in(
        &self,
        b: &Basis,
        s: [f64; 4],
        (alpha, beta): (f64, f64),
        eta: f64,
        iters: u64,
    ) -> Option<SpectralPixel> {
        let k = b.lam_re.len();
        // Warm starts from the roots at the nearest anchor of a fixed lattice (a pure
        // function of (α, β), so the pixel's bits do not depend on the grid or the
        // threads); cold starts next to the poles where there is none or it fails.
        let anchor = self.anchor_roots(b, alpha, beta);
        let started = phases::start();
        let warm = match anchor.as_ref() {
            Some(a) => aberth(b, &s, a.0.clone(), a.1.clone()),
            None => None,
        };
        let roots = match warm {
            Some(w) => Some(w),
            None => {
                let (r, i) = cold_starts(b);
                aberth(b, &s, r, i)
            }
        };
        phases::add(Phase::Roots, started);
        let (zr, zi) = roots?;
        // Final sums at each root: the certificate and the eigenvectors need them.
        let certificate = phases::start();
        let mut near = vec![0usize; k];
        let mut m_reg = vec![[c64::new(0.0, 0.0); 4]; k];
        let mut radius = vec![0.0f64; k];
        let mut certified = true;
        for i in 0..k {
            let z = c64::new(zr[i], zi[i]);
            let skip = nearest_pole(b, z);
            let sums = sums_without::<false>(b, z, skip);
            let (g, bound) = g_rounded(b, &s, &sums, z, skip);
            near[i] = skip;
            m_reg[i] = sums.m;
            // |p(zᵢ)|/Π_{l≠i}|zᵢ − z_l| = |g| Π_{j≠s}|zᵢ − λⱼ| / Π_{l≠i}|zᵢ − z_l|.
            match ln_ratio(b, &zr, &zi, i, skip) {
                Some(ln_r) => {
                    let r = (k as f64).ln() + (g.norm() + bound).ln() + ln_r;
                    radius[i] = r.exp();
                    if !radius[i].is_finite() {
                        certified = false;
                    }
                }
                None => {
                    certified = false;
                    radius[i] = f64::INFINITY;
                }
            }
        }
        // Connected components of overlapping discs (a component of m discs holds m
        // eigenvalues): each root is then known to within its component's extent,
        // bounded by the sum of the members' diameters.
        let mut parent: Vec<usize> = (0..k).collect();
        fn find(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        if certified {
            // Overlapping discs overlap on the real axis too: a sweep over the discs
            // by left edge tests only pairs whose real extents meet (with a margin
            // for the edges' rounding), instead of all k²/2. Each component's root is
            // its smallest index whatever the order of the unions.
            let mut order: Vec<usize> = (0..k).collect();
            order.sort_by(|&a, &c| (zr[a] - radius[a]).total_cmp(&(zr[c] - radius[c])));
            for (p, &i) in order.iter().enumerate() {
                let right = zr[i] + radius[i];
                let reach = right + 1e-9 * (right.abs() + radius[i] + b.zscale);
                for &l in &order[p + 1..] {
                    if zr[l] - radius[l] > reach {
                        break;
                    }
                    let (dr, di) = (zr[i] - zr[l], zi[i] - zi[l]);
                    let r = radius[i] + radius[l];
                    if dr * dr + di * di <= r * r {
                        let (a, c) = (find(&mut parent, i), find(&mut parent, l));
                        parent[a.max(c)] = a.min(c);
                    }
                }
            }
        }
        let mut extent = vec![0.0f64; k];
        let mut members = vec![0usize; k];
        for i in 0..k {
            let c = find(&mut parent, i);
            extent[c] += 2.0 * radius[i];
            members[c] += 1;
        }
        let unc: Vec<f64> = (0..k)
            .map(|i| {
                let c = find(&mut parent, i);
                if members[c] > 1 {
                    extent[c]
                } else {
                    radius[i]
                }
            })
            .collect();
        // The spectrum of a real matrix, as the rule expects it: roots whose
        // uncertainty reaches the real axis are real, the others exact conjugate pairs
        // (one representative each side), with as many above the axis as below.
        let mut values: Vec<(f64, f64)> = Vec::with_capacity(k);
        let mut value_root: Vec<usize> = Vec::with_capacity(k);
        let mut uncertainty: Vec<f64> = Vec::with_capacity(k);
        let (mut above, mut below) = (0usize, 0usize);
        // An imaginary part below 10⁻¹⁶ max|λⱼ| (under the poles' own rounding) is
        // taken as 0 too: a root on a decoupled pole can get a disc far smaller.
        let im_floor = 1e-12 * b.zscale;
        for i in 0..k {
            if zi[i].abs() <= unc[i].max(im_floor) {
                values.push((zr[i], 0.0));
                value_root.push(i);
                uncertainty.push(unc[i].max(zi[i].abs()));
            } else if zi[i] > 0.0 {
                values.push((zr[i], zi[i]));
                values.push((zr[i], -zi[i]));
                value_root.extend([i, i]);
                uncertainty.extend([unc[i], unc[i]]);
                above += 1;
            } else {
                below += 1;
            }
        }
        if above != below {
            certified = false;
            values = zr.iter().copied().zip(zi.iter().copied()).collect();
            value_root = (0..k).collect();
            uncertainty = unc.clone();
        }
        phases::add(Phase::Certificate, certificate);
        let mut vectors = Vec::with_capacity(k);
        let mut clustered = false;
        let da = [self.scale[0] * alpha, self.scale[1] * beta];
        let started = phases::start();
        let theta = self.expand(
            b,
            &s,
            da,
            eta,
            iters,
            (&zr, &zi),
            (&near, &m_reg),
            (&mut vectors, &mut clustered),
        );
        phases::add(Phase::Expansion, started);
        // Every root's eigenvector, or none (the expansion stopped part-way).
        let vectors = (vectors.len() == k).then_some(RootVectors {
            s,
            da,
            clustered,
            roots: vectors,
        });
        Some(SpectralPixel {
            values,
            value_root,
            uncertainty,
            certified,
            theta,
            vectors,
        })
    }

    /// θ_T from the roots (see the module's doc), or None when its check fails;
    /// pushes what each root's right eigenvector is formed from to `vectors` as it goes
    /// and sets `clustered_out` to the cluster test's result.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn expand(
        &self,
        b: &Basis,
        s: &[f64; 4],
        da: [f64; 2],
        eta: f64,
        iters: u64,
        (zr, zi): (&[f64], &[f64]),
        (near, m_reg): (&[usize], &[[c64; 4]]),
        (vectors, clustered_out): (&mut Vec<RootInputs>, &mut bool),
    ) -> Option<(Vec<f64>, f64)> {
        let k = zr.len();
        let one = c64::new(1.0, 0.0);
        let zero = c64::new(0.0, 0.0);
        // Two roots closer than inverse iteration separates them (a near-defective
        // pair, e.g. the double zero on α + β = 1): the dense power.
        // (Their eigenvectors are still computed: the rates' visibility needs only
        // those of the leading roots, and the residual check rejects bad ones.)
        let gap = CLUSTER_GAP * b.zscale;
        let mut clustered = false;
        // Pairs within the gap in the plane are within it on the real axis: a sweep
        // by real part (a margin for rounding) instead of all k²/2 pairs.
        let mut order: Vec<usize> = (0..k).collect();
        order.sort_by(|&a, &c| zr[a].total_cmp(&zr[c]));
        'pairs: for (p, &i) in order.iter().enumerate() {
            let reach = zr[i] + gap + 1e-9 * (zr[i].abs() + gap);
            for &l in &order[p + 1..] {
                if zr[l] > reach {
                    break;
                }
                let (dr, di) = (zr[i] - zr[l], zi[i] - zi[l]);
                if dr * dr + di * di < gap * gap {
                    clustered = true;
                    break 'pairs;
                }
            }
        }
        *clustered_out = clustered;
        let tf = iters as f64;
        let ln_mag: Vec<f64> = (0..k)
            .map(|i| 0.5 * tf * x_of(eta, c64::new(zr[i], zi[i])).ln_1p())
            .collect();
        let scale = ln_mag.iter().copied().fold(0.0f64, f64::max);
        if !scale.is_finite() {
            return None;
        }
        let e_neg = (-scale).exp();
        let pad = &b.pad;
        let kp = pad.kp;
        let mut y = CVec::zeros(kp);
        let mut w = fused::Work::new(kp);
        let mut ud = fused::Parts::zeros(kp);
        fill_ud(b, da, &mut ud);
        // The same expansion at T = 0 must give back y₀ and c = η(yb − r̄ ud): a check
        // that the eigenvectors span (an incomplete or ill-conditioned set fails it).
        let mut rec0 = CVec::zeros(kp);
        let mut recc = CVec::zeros(kp);
        let mut kappa = 0.0f64;
        let mut terms = 0.0f64;
        let floor = b.vector_floor();
        for i in 0..k {
            let z = c64::new(zr[i], zi[i]);
            let sk = near[i];
            let t = z - c64::new(b.lam_re[sk], b.lam_im[sk]);
            // Start vectors from the secular formula, scaled by t (finite next to the
            // pole): r̃ⱼ = τⱼ (Ũ S̃ g)ⱼ, l̃ⱼ = τⱼ (hᵀW̃)ⱼ, τⱼ = t/(z − λⱼ), τₛ = 1.
            let ms = times_s(&m_reg[i], s);
            let cs: [c64; 4] =
                std::array::from_fn(|e| c64::new(b.c[2 * e][sk], b.c[2 * e + 1][sk]));
            let css = times_s(&cs, s);
            let bm = [
                t * (one - ms[0]) - css[0],
                -(t * ms[1]) - css[1],
                -(t * ms[2]) - css[2],
                t * (one - ms[3]) - css[3],
            ];
            let (g0, g1) =
                if bm[0].norm_sqr() + bm[1].norm_sqr() >= bm[2].norm_sqr() + bm[3].norm_sqr() {
                    (-bm[1], bm[0])
                } else {
                    (-bm[3], bm[2])
                };
            let (h0, h1) =
                if bm[0].norm_sqr() + bm[2].norm_sqr() >= bm[1].norm_sqr() + bm[3].norm_sqr() {
                    (bm[2], -bm[0])
                } else {
                    (bm[3], -bm[1])
                };
            let q = [g0 * s[0] + g1 * s[1], g0 * s[2] + g1 * s[3]];
            let h = [h0, h1];
            // The pole's own entries (τₛ = 1).
            let cx =
                |re: &[Vec<f64>; 2], im: &[Vec<f64>; 2], a: usize| c64::new(re[a][sk], im[a][sk]);
            let (u0, u1) = (cx(&b.u_re, &b.u_im, 0), cx(&b.u_re, &b.u_im, 1));
            let (w0, w1) = (cx(&b.w_re, &b.w_im, 0), cx(&b.w_re, &b.w_im, 1));
            let at_pole = (u0 * q[0] + u1 * q[1], h[0] * w0 + h[1] * w1);
            // The start vectors, one inverse-iteration step each, (L − z) x = v and
            // (L − z)ᵀ x = v, by Sherman–Morrison–Woodbury (L = Λ + Ũ S̃ W̃ is diagonal
            // plus rank 2), and the left vector's inner products, in four passes.
            let dots = fused::root_vectors(
                pad,
                s,
                z,
                t,
                sk,
                floor,
                (q, h),
                at_pole,
                &ud,
                clustered,
                &mut w,
            )?;
            vectors.push(RootInputs {
                z,
                t,
                sk,
                qh: (q, h),
                at_pole,
            });
            let Some([den, a0, ab, ar]) = dots else {
                continue;
            };
            let r = &w.r;
            if den == zero {
                return None;
            }
            kappa = kappa.max(1.0 / den.norm());
            let ez = z * eta;
            let phase = tf * ez.im.atan2(1.0 + ez.re);
            let mag = (ln_mag[i] - scale).exp();
            let pw = c64::new(mag * phase.cos(), mag * phase.sin());
            let sum = if ez == zero {
                c64::new(tf * e_neg, 0.0)
            } else if scale == 0.0 {
                // expm1 of T log μ, without cancellation for μᵀ near 1.
                let a = ln_mag[i];
                let em1 = c64::new(
                    a.exp_m1() * phase.cos() - 2.0 * (0.5 * phase).sin().powi(2),
                    a.exp() * phase.sin(),
                );
                em1 / ez
            } else {
                (pw - c64::new(e_neg, 0.0)) / ez
            };
            let cb = (ab - ar * b.rbar) * eta;
            let coef = (a0 * pw + cb * sum) / den;
            if !(coef.re.is_finite() && coef.im.is_finite()) {
                return None;
            }
            terms += coef.norm();
            let (q0, qc) = (a0 / den, cb / den);
            let (rr, ri) = (&r.re[..k], &r.im[..k]);
            let (yr, yi) = (&mut y.re[..k], &mut y.im[..k]);
            let (ar_, ai_) = (&mut rec0.re[..k], &mut rec0.im[..k]);
            let (cr_, ci_) = (&mut recc.re[..k], &mut recc.im[..k]);
            for j in 0..k {
                yr[j] += coef.re * rr[j] - coef.im * ri[j];
                yi[j] += coef.re * ri[j] + coef.im * rr[j];
                ar_[j] += q0.re * rr[j] - q0.im * ri[j];
                ai_[j] += q0.re * ri[j] + q0.im * rr[j];
                cr_[j] += qc.re * rr[j] - qc.im * ri[j];
                ci_[j] += qc.re * ri[j] + qc.im * rr[j];
            }
        }
        // A cluster first: its pixels form no left vectors, so the span check below
        // would refuse them too and count them as its own.
        if clustered {
            count(Count::ClusterRefused, 1);
            return None;
        }
        {
            let mut d0 = CVec::zeros(k);
            let mut dc = CVec::zeros(k);
            let mut cv = CVec::zeros(k);
            for j in 0..k {
                d0.re[j] = rec0.re[j] - b.y0_re[j];
                d0.im[j] = rec0.im[j] - b.y0_im[j];
                cv.re[j] = eta * (b.yb_re[j] - b.rbar * ud.re[j]);
                cv.im[j] = eta * (b.yb_im[j] - b.rbar * ud.im[j]);
                dc.re[j] = recc.re[j] - cv.re[j];
                dc.im[j] = recc.im[j] - cv.im[j];
            }
            let y0n = b
                .y0_re
                .iter()
                .chain(&b.y0_im)
                .map(|v| v * v)
                .sum::<f64>()
                .sqrt();
            if !(d0.norm() <= SPAN_TOL * y0n && dc.norm() <= SPAN_TOL * cv.norm()) {
                count(Count::SpanRefused, 1);
                return None;
            }
        }
        let yn = y.norm();
        if !(yn > 0.0 && (terms / yn) * kappa <= CANCEL_MAX) {
            count(Count::CancelRefused, 1);
            return None;
        }
        // θ = Re(V y).
        let mut theta = vec![0.0f64; k];
        for (i, th) in theta.iter_mut().enumerate() {
            let (vr, vi) = (&b.v_re[i * k..(i + 1) * k], &b.v_im[i * k..(i + 1) * k]);
            *th = cdot(vr, vi, &y.re, &y.im).re;
        }
        if !theta.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some((theta, scale))
    }
}

impl LowRank {
    /// Root `i`'s right eigenvector in A₀'s eigenbasis (re, im, unit norm), formed
    /// again from the inputs the expansion kept: the same passes on the same inputs,
    /// so the same bits as the vector the expansion formed.
    pub(in crate::linear::solve) fn root_vector(
        &self,
        rv: &RootVectors,
        i: usize,
    ) -> Option<Vector> {
        let b = self.basis.as_ref()?;
        let k = b.lam_re.len();
        let r = rv.roots.get(i)?;
        crate::simd::widest_simd(
            #[inline(always)]
            || {
                let mut w = fused::Work::new(b.pad.kp);
                let mut ud = fused::Parts::zeros(b.pad.kp);
                fill_ud(b, rv.da, &mut ud);
                fused::root_vectors(
                    &b.pad,
                    &rv.s,
                    r.z,
                    r.t,
                    r.sk,
                    b.vector_floor(),
                    r.qh,
                    r.at_pole,
                    &ud,
                    rv.clustered,
                    &mut w,
                )?;
                Some((w.r.re[..k].to_vec(), w.r.im[..k].to_vec()))
            },
        )
    }

    /// V x: a vector of A₀'s eigenbasis in the problem's coordinates (re, im).
    pub(in crate::linear::solve) fn in_problem_coordinates(
        &self,
        x: &(Vec<f64>, Vec<f64>),
    ) -> Option<(Vec<f64>, Vec<f64>)> {
        let b = self.basis.as_ref()?;
        let k = x.0.len();
        Some(crate::simd::widest_simd(
            #[inline(always)]
            || {
                let mut re = vec![0.0f64; k];
                let mut im = vec![0.0f64; k];
                for i in 0..k {
                    let (vr, vi) = (&b.v_re[i * k..(i + 1) * k], &b.v_im[i * k..(i + 1) * k]);
                    let d = cdot(vr, vi, &x.0, &x.1);
                    re[i] = d.re;
                    im[i] = d.im;
                }
                (re, im)
            },
        ))
    }
}

/// The largest relative error of the T = 0 expansion of y₀ and c accepted for θ_T.
///
/// 10⁻⁸, not 10⁻⁹: on the Walker2d critic's 101 × 101 diagram the refused pixels'
/// errors are mostly 10⁻⁹–10⁻⁸ (897 of 1 368), each refusal costs a dense power
/// (≈ 8 ms; those 897 were about a tenth of the grid's time), and ln V̄ then stays
/// within 10⁻⁷ of the full path (9.9·10⁻⁸ measured; there, one 8-bit colour step of
/// the heatmap is ≈ 0.2 in ln V̄). Rates never depend on it.
const SPAN_TOL: f64 = 1e-8;

/// Two roots closer than this times the pole scale hand θ_T to the dense power.
const CLUSTER_GAP: f64 = 1e-3;

/// A complex vector as separate real and imaginary parts (for the vector loops).
struct CVec {
    re: Vec<f64>,
    im: Vec<f64>,
}

impl CVec {
    fn zeros(k: usize) -> CVec {
        CVec {
            re: vec![0.0; k],
            im: vec![0.0; k],
        }
    }

    #[inline(always)]
    fn norm(&self) -> f64 {
        let n = self.re.len();
        let (re, im) = (&self.re[..n], &self.im[..n]);
        let mut acc = [0.0f64; L];
        let body = n - n % L;
        for c in (0..body).step_by(L) {
            let a: &[f64; L] = re[c..c + L].try_into().expect("L lanes");
            let b: &[f64; L] = im[c..c + L].try_into().expect("L lanes");
            for l in 0..L {
                acc[l] += a[l] * a[l] + b[l] * b[l];
            }
        }
        // See `cdot`.
        let mut acc = std::hint::black_box(acc);
        for j in body..n {
            acc[j - body] += re[j] * re[j] + im[j] * im[j];
        }
        (((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))).sqrt()
    }
}

/// Σⱼ xⱼyⱼ for complex x, y given as parts, in L partial sums.
#[inline(always)]
fn cdot(xr: &[f64], xi: &[f64], yr: &[f64], yi: &[f64]) -> c64 {
    let n = xr.len();
    let (xi, yr, yi) = (&xi[..n], &yr[..n], &yi[..n]);
    let (mut ar, mut ai) = ([0.0f64; L], [0.0f64; L]);
    let body = n - n % L;
    for c in (0..body).step_by(L) {
        let a: &[f64; L] = xr[c..c + L].try_into().expect("L lanes");
        let b: &[f64; L] = xi[c..c + L].try_into().expect("L lanes");
        let d: &[f64; L] = yr[c..c + L].try_into().expect("L lanes");
        let e: &[f64; L] = yi[c..c + L].try_into().expect("L lanes");
        for l in 0..L {
            ar[l] += a[l] * d[l] - b[l] * e[l];
            ai[l] += a[l] * e[l] + b[l] * d[l];
        }
    }
    // Opaque to the optimizer (the identity): otherwise LLVM's SLP vectorizer packs
    // ar and ai as complex pairs and shuffles them in every block.
    let (mut ar, mut ai) = (std::hint::black_box(ar), std::hint::black_box(ai));
    for j in body..n {
        ar[j - body] += xr[j] * yr[j] - xi[j] * yi[j];
        ai[j - body] += xr[j] * yi[j] + xi[j] * yr[j];
    }
    let red = |a: &[f64; L]| ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]));
    c64::new(red(&ar), red(&ai))
}

/// ud = Ũ (‖μ‖α, ‖μ′‖β), the recentering's part of b̂ in A₀'s eigenbasis.
#[inline(always)]
fn fill_ud(b: &Basis, da: [f64; 2], ud: &mut fused::Parts) {
    let k = b.lam_re.len();
    let (u0r, u1r, u0i, u1i) = (
        &b.u_re[0][..k],
        &b.u_re[1][..k],
        &b.u_im[0][..k],
        &b.u_im[1][..k],
    );
    let (dr, di) = (&mut ud.re[..k], &mut ud.im[..k]);
    for j in 0..k {
        dr[j] = u0r[j] * da[0] + u1r[j] * da[1];
        di[j] = u0i[j] * da[0] + u1i[j] * da[1];
    }
}

/// ln(Π_{j≠skip}|zᵢ − λⱼ| / Π_{l≠i}|zᵢ − z_l|), or None if a factor is outside
/// [10⁻¹⁵, 10¹⁵] (a root on a pole or on another root).
#[inline(always)]
fn ln_ratio(b: &Basis, zr: &[f64], zi: &[f64], i: usize, skip: usize) -> Option<f64> {
    let z = c64::new(zr[i], zi[i]);
    Some(ln_prod(z, &b.lam_re, &b.lam_im, skip)? - ln_prod(z, zr, zi, i)?)
}

/// ½ ln Π_{j≠leave} |z − xⱼ|², or None if a factor is outside [10⁻³⁰, 10³⁰]: the
/// factors before and after `leave` in two runs of L lanes of partial products, each
/// renormalized by its logarithm when it leaves [10⁻²⁰⁰, 10²⁰⁰] (no index test in
/// the vector loop).
#[inline(always)]
fn ln_prod(z: c64, re: &[f64], im: &[f64], leave: usize) -> Option<f64> {
    let n = re.len();
    let (re, im) = (&re[..n], &im[..n]);
    let mut p = [1.0f64; L];
    let mut ln = [0.0f64; L];
    let mut q = 1.0f64;
    let mut q_ln = 0.0f64;
    let (lo, hi) = if leave < n {
        (leave, leave + 1)
    } else {
        (n, n)
    };
    for (a, e) in [(&re[..lo], &im[..lo]), (&re[hi..], &im[hi..])] {
        ln_prod_run(z, a, e, &mut p, &mut ln, &mut q, &mut q_ln)?;
    }
    let mut total = 0.0f64;
    for l in 0..L {
        total += ln[l] + p[l].ln();
    }
    Some(0.5 * (total + q_ln + q.ln()))
}

/// One run of [`ln_prod`]: whole blocks into the lanes, the rest into q (both
/// renormalized by their logarithms when they leave [10⁻²⁰⁰, 10²⁰⁰]).
#[inline(always)]
fn ln_prod_run(
    z: c64,
    re: &[f64],
    im: &[f64],
    p: &mut [f64; L],
    ln: &mut [f64; L],
    q: &mut f64,
    q_ln: &mut f64,
) -> Option<()> {
    let n = re.len();
    let im = &im[..n];
    let body = n - n % L;
    let mut bad = false;
    for c in (0..body).step_by(L) {
        let a: &[f64; L] = re[c..c + L].try_into().expect("L lanes");
        let e: &[f64; L] = im[c..c + L].try_into().expect("L lanes");
        let mut d = [0.0f64; L];
        for l in 0..L {
            let (dr, di) = (z.re - a[l], z.im - e[l]);
            d[l] = dr * dr + di * di;
        }
        let mut out = false;
        for l in 0..L {
            bad |= !(1e-30..=1e30).contains(&d[l]);
            p[l] *= d[l];
            out |= !(1e-200..=1e200).contains(&p[l]);
        }
        if bad {
            return None;
        }
        if out {
            for l in 0..L {
                ln[l] += p[l].ln();
                p[l] = 1.0;
            }
        }
    }
    for j in body..n {
        let d = (z.re - re[j]) * (z.re - re[j]) + (z.im - im[j]) * (z.im - im[j]);
        if !(1e-30..=1e30).contains(&d) {
            return None;
        }
        *q *= d;
        if !(1e-200..=1e200).contains(q) {
            *q_ln += q.ln();
            *q = 1.0;
        }
    }
    Some(())
}
