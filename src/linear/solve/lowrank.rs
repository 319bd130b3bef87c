//! The large-k rate path: the leading eigenvalues of Â(α, β) from one
//! eigendecomposition of Â(0, 0) and a rank-2 update, certified by counting.
//!
//! **The update.** With m = αμ + βμ' = P a, P = [μ, μ'], a = (α, β)ᵀ,
//! [`crate::linear::Moments::recentered`] expands to
//!
//! ```text
//! Â(α, β) = A₀ + (1 − γ) μ mᵀ + m (μ − γμ' − (1 − γ) m)ᵀ = A₀ + P S Pᵀ,
//! A₀ = γX − C,     S = (1 − γ) e₁aᵀ + a (e₁ − γe₂ − (1 − γ) a)ᵀ      (2 × 2),
//! ```
//!
//! a perturbation of rank at most 2 whose column and row spaces are span{μ, μ'} at
//! every pixel. With A₀ = V Λ V⁻¹ (once per problem) and P̃ = P D⁻¹ (D = diag(‖μ‖,
//! ‖μ'‖), S̃ = D S D), det(zI − Â) = det(zI − A₀) · f(z) with the secular function
//!
//! ```text
//! f(z) = det(I₂ − S̃ M(z)),     M(z) = P̃ᵀ (zI − A₀)⁻¹ P̃ = Σⱼ cⱼ / (z − λⱼ),
//! cⱼ = (P̃ᵀvⱼ)(wⱼᵀP̃)  (vⱼ, wⱼᵀ: column j of V, row j of V⁻¹; 2 × 2, rank 1),
//! ```
//!
//! which costs O(k) per evaluation instead of the O(k³) of a dense eigensolve.
//!
//! **Finding the leading roots.** Newton's method on f, started from the Ritz values
//! of Â on a fixed subspace (span{P, A₀P, A₀²P} and A₀'s leading eigenvectors, so
//! that the projected matrix costs O(w²) per pixel) and from A₀'s leading eigenvalues;
//! a pole of f whose residue vanishes is an eigenvalue of Â that f cannot show (an
//! eigenvector of A₀ that the update does not touch) and is taken as one.
//!
//! **Certificate.** The rate is max ln|1 + ηλ|, i.e. the largest
//! x(λ) = 2η Re λ + η²|λ|² (|1 + ηλ|² = 1 + x). For x_lo just below the leading
//! non-zero root found, {x > x_lo} is the outside of the circle |z + 1/η| = √(1 + x_lo)/η.
//! On a polygon Γ inscribed in that circle (so its inside has x < x_lo) the argument
//! principle counts Â's eigenvalues outside Γ exactly:
//!
//! ```text
//! #Â outside Γ = #A₀ outside Γ − wind(f, Γ).
//! ```
//!
//! The winding number is summed chord by chord: a chord [z_a, z_b] of length h is
//! accepted only when a bound on |f(z) − f(z_a)| over it, from
//! |1/(z − λ) − 1/(z_a − λ)| ≤ h / (dist(λ, chord) · |z_a − λ|), is below |f(z_a)|/2;
//! then f has no zero on it and its argument changes by the principal value of
//! arg f(z_b)/f(z_a). Chords that fail are halved. When the count equals the number of
//! roots found outside Γ, those roots are every eigenvalue of Â with x above the inside
//! of Γ, and the rule ([`super::rate::eigenvalue_rates`]) applied to them gives the rate
//! and the raw rate of the full spectrum. Otherwise (a root missed, two roots closer
//! than Newton separates them, a near-defective or ill-conditioned A₀, a chord too close
//! to a root or a pole) the pixel takes the full eigenvalue path.
use faer::{c64, Mat};

use super::super::problem::Problem;
use super::qr;

mod spectral;
pub(super) use spectral::SpectralPixel;

/// Leading eigenvectors of A₀ in the Ritz basis.
const RITZ_POLES: usize = 8;
/// Newton starts taken from the Ritz values, and from A₀'s eigenvalues.
const STARTS: usize = 6;
const NEWTON_ITERS: usize = 30;
/// Accepted chords per count before the pixel is handed to the full path.
const MAX_CHORDS: usize = 4000;
/// Halvings of one initial chord before giving up (a root or pole on the contour).
const MAX_DEPTH: u32 = 60;
/// A₀ = VΛV⁻¹ is used only when ‖V‖_F ‖V⁻¹‖_F is below this.
const COND_MAX: f64 = 1e8;

/// The per-problem part: A₀'s spectrum, the secular function's coefficients and the
/// Ritz basis, for a problem solved in the full form (K = Â).
pub(super) struct LowRank {
    gamma: f64,
    /// ‖μ‖, ‖μ'‖ (1 where zero).
    scale: [f64; 2],
    /// A₀'s eigenvalues λⱼ: the poles of f.
    lam: Vec<c64>,
    /// cⱼ's entries (11, 12, 21, 22) as (re, im) pairs, one array per pole.
    coef: Vec<[f64; 8]>,
    /// Ritz basis size w, H₀ = Wᵀ A₀ W (w × w row-major), Q = Wᵀ P̃ (w × 2 row-major).
    w: usize,
    h0: Vec<f64>,
    q: Vec<f64>,
    /// The spectral path's part: A₀'s eigenbasis, θ₀ and b in it.
    basis: Option<spectral::Basis>,
}

type C4 = [c64; 4];

/// x(λ) = 2η Re λ + η²|λ|²: |1 + ηλ|² − 1, which orders eigenvalues as the rate does.
#[inline]
fn x_of(eta: f64, z: c64) -> f64 {
    2.0 * eta * z.re + eta * eta * (z.re * z.re + z.im * z.im)
}

/// f = det(I − N) for a 2 × 2 N (entries 11, 12, 21, 22).
#[inline]
fn det_i_minus(n: &C4) -> c64 {
    let one = c64::new(1.0, 0.0);
    (one - n[0]) * (one - n[3]) - n[1] * n[2]
}

/// N = S M for real S and complex M (2 × 2).
#[inline]
fn s_times(s: &[f64; 4], m: &C4) -> C4 {
    [
        m[0] * s[0] + m[2] * s[1],
        m[1] * s[0] + m[3] * s[1],
        m[0] * s[2] + m[2] * s[3],
        m[1] * s[2] + m[3] * s[3],
    ]
}

/// One vertex of the contour: its angle, position and f there.
#[derive(Clone, Copy)]
struct Vertex {
    theta: f64,
    z: c64,
    f: c64,
}

impl LowRank {
    /// None when the problem does not suit the path: A₀'s eigenvectors are too
    /// ill-conditioned (or its decomposition fails its residual check).
    pub(super) fn new(problem: &Problem) -> Option<LowRank> {
        let mo = &problem.moments;
        let (k, gamma) = (problem.k(), problem.gamma);
        // A₀ = Â(0, 0), as `recentered` forms it at m = 0.
        let a0 = Mat::<f64>::from_fn(k, k, |i, j| gamma * mo.x[(i, j)] - mo.c[(i, j)]);
        let nrm = |v: &[f64]| {
            let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if n > 0.0 {
                n
            } else {
                1.0
            }
        };
        let scale = [nrm(&mo.mu), nrm(&mo.mu_next)];
        let p = Mat::<f64>::from_fn(k, 2, |i, j| {
            if j == 0 {
                mo.mu[i] / scale[0]
            } else {
                mo.mu_next[i] / scale[1]
            }
        });
        let evd = a0.eigen().ok()?;
        let (v, lam) = (evd.U(), evd.S());
        let lam: Vec<c64> = (0..k).map(|j| lam[j]).collect();
        if lam.iter().any(|l| !(l.re.is_finite() && l.im.is_finite())) {
            return None;
        }
        // Residual ‖A₀V − VΛ‖_F against ‖A₀‖_F ‖V‖_F.
        let a0c = Mat::<c64>::from_fn(k, k, |i, j| c64::new(a0[(i, j)], 0.0));
        let av = &a0c * v;
        let res: f64 = (0..k)
            .flat_map(|j| (0..k).map(move |i| (i, j)))
            .map(|(i, j)| (av[(i, j)] - v[(i, j)] * lam[j]).norm_sqr())
            .sum::<f64>()
            .sqrt();
        let (a_norm, v_norm) = (a0.norm_l2(), v.norm_l2());
        if !(res <= 1e-10 * a_norm.max(1.0) * v_norm) {
            return None;
        }
        use faer::linalg::solvers::{DenseSolveCore, Solve};
        let lu = v.partial_piv_lu();
        let v_inv = lu.inverse();
        let cond = v_norm * v_inv.norm_l2();
        if !(cond.is_finite() && cond < COND_MAX) {
            return None;
        }
        let pc = Mat::<c64>::from_fn(k, 2, |i, j| c64::new(p[(i, j)], 0.0));
        let h = lu.solve(&pc); // V⁻¹ P̃ (k × 2)
        let g = pc.transpose() * v; // P̃ᵀ V (2 × k)
        let coef: Vec<[f64; 8]> = (0..k)
            .map(|j| {
                let mut c = [0.0; 8];
                for (ab, (a, b)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
                    let v = g[(a, j)] * h[(j, b)];
                    (c[2 * ab], c[2 * ab + 1]) = (v.re, v.im);
                }
                c
            })
            .collect();
        // The Ritz basis: P̃, A₀P̃, A₀²P̃ and the real and imaginary parts of A₀'s
        // leading eigenvectors (by Re λ), orthonormalized twice by Gram–Schmidt.
        let mut cols: Vec<Vec<f64>> = Vec::new();
        let mut krylov = p.clone();
        for step in 0..3 {
            if step > 0 {
                krylov = &a0 * &krylov;
            }
            for j in 0..2 {
                cols.push((0..k).map(|i| krylov[(i, j)]).collect());
            }
        }
        let mut order: Vec<usize> = (0..k).collect();
        order.sort_by(|&i, &j| lam[j].re.total_cmp(&lam[i].re));
        for &j in order.iter().filter(|&&j| lam[j].im >= 0.0).take(RITZ_POLES) {
            cols.push((0..k).map(|i| v[(i, j)].re).collect());
            if lam[j].im > 0.0 {
                cols.push((0..k).map(|i| v[(i, j)].im).collect());
            }
        }
        let mut basis: Vec<Vec<f64>> = Vec::new();
        for mut c in cols {
            let n0 = nrm(&c);
            for _ in 0..2 {
                for b in &basis {
                    let d: f64 = c.iter().zip(b).map(|(x, y)| x * y).sum();
                    c.iter_mut().zip(b).for_each(|(x, y)| *x -= d * y);
                }
            }
            let n1 = nrm(&c);
            if n1 > 1e-8 * n0 && basis.len() < qr::MAX {
                c.iter_mut().for_each(|x| *x /= n1);
                basis.push(c);
            }
        }
        let to_c = |x: &[f64]| Mat::<c64>::from_fn(k, 1, |i, _| c64::new(x[i], 0.0));
        let (y0, yb) = (lu.solve(to_c(&problem.theta0)), lu.solve(to_c(&mo.b)));
        let col = |m: Mat<c64>| (0..k).map(|i| m[(i, 0)]).collect::<Vec<c64>>();
        let spectral = spectral::Basis::new(
            &lam,
            &coef,
            v,
            h.as_ref(),
            g.as_ref(),
            (col(y0), col(yb), mo.rbar),
        );
        let w = basis.len();
        let wm = Mat::<f64>::from_fn(k, w, |i, j| basis[j][i]);
        let h0m = wm.transpose() * (&a0 * &wm);
        let qm = wm.transpose() * &p;
        Some(LowRank {
            gamma,
            scale,
            lam,
            coef,
            w,
            h0: (0..w * w).map(|i| h0m[(i / w, i % w)]).collect(),
            q: (0..w * 2).map(|i| qm[(i / 2, i % 2)]).collect(),
            basis: Some(spectral),
        })
    }

    /// S̃ = D S D for the pixel (α, β), row-major.
    pub(super) fn s_tilde(&self, alpha: f64, beta: f64) -> [f64; 4] {
        let g = self.gamma;
        let (u1, u2) = (1.0 - (1.0 - g) * alpha, -g - (1.0 - g) * beta);
        let s = [
            (1.0 - g) * alpha + alpha * u1,
            (1.0 - g) * beta + alpha * u2,
            beta * u1,
            beta * u2,
        ];
        let [d1, d2] = self.scale;
        [
            s[0] * d1 * d1,
            s[1] * d1 * d2,
            s[2] * d2 * d1,
            s[3] * d2 * d2,
        ]
    }

    /// M(z) and, with `deriv`, M'(z) = −Σ cⱼ/(z − λⱼ)².
    fn m_at(&self, z: c64, deriv: bool) -> (C4, C4) {
        self.m_without(z, deriv, usize::MAX)
    }

    /// M(z) and M'(z) without pole `skip`'s term.
    fn m_without(&self, z: c64, deriv: bool, skip: usize) -> (C4, C4) {
        let mut m = [0.0f64; 8];
        let mut dm = [0.0f64; 8];
        for (j, (l, c)) in self.lam.iter().zip(&self.coef).enumerate() {
            if j == skip {
                continue;
            }
            let (wr, wi) = (z.re - l.re, z.im - l.im);
            let d = 1.0 / (wr * wr + wi * wi);
            let (ir, ii) = (wr * d, -wi * d);
            for ab in 0..4 {
                let (cr, ci) = (c[2 * ab], c[2 * ab + 1]);
                m[2 * ab] += cr * ir - ci * ii;
                m[2 * ab + 1] += cr * ii + ci * ir;
            }
            if deriv {
                let (i2r, i2i) = (ir * ir - ii * ii, 2.0 * ir * ii);
                for ab in 0..4 {
                    let (cr, ci) = (c[2 * ab], c[2 * ab + 1]);
                    dm[2 * ab] -= cr * i2r - ci * i2i;
                    dm[2 * ab + 1] -= cr * i2i + ci * i2r;
                }
            }
        }
        let c = |v: &[f64; 8], ab: usize| c64::new(v[2 * ab], v[2 * ab + 1]);
        (
            std::array::from_fn(|ab| c(&m, ab)),
            std::array::from_fn(|ab| c(&dm, ab)),
        )
    }

    /// cⱼ as a 2 × 2 complex matrix.
    fn c_of(&self, j: usize) -> C4 {
        let c = &self.coef[j];
        std::array::from_fn(|ab| c64::new(c[2 * ab], c[2 * ab + 1]))
    }

    /// Newton's method on f from `z`: the root, if it converges to one.
    fn newton(&self, s: &[f64; 4], mut z: c64) -> Option<c64> {
        let one = c64::new(1.0, 0.0);
        for it in 0..NEWTON_ITERS {
            let (m, dm) = self.m_at(z, true);
            let (n, dn) = (s_times(s, &m), s_times(s, &dm));
            let f = det_i_minus(&n);
            let df = -(dn[0] * (one - n[3]) + (one - n[0]) * dn[3] + dn[1] * n[2] + n[1] * dn[2]);
            let step = f / df;
            if !(step.re.is_finite() && step.im.is_finite()) {
                return None;
            }
            z -= step;
            if step.norm() <= 1e-15 * z.norm().max(1e-3) && it > 0 {
                // f must be small on the scale of its terms (not a pole's far side).
                let (m, _) = self.m_at(z, false);
                let n = s_times(s, &m);
                let size =
                    1.0 + n[0].norm() + n[3].norm() + (n[0] * n[3]).norm() + (n[1] * n[2]).norm();
                return (det_i_minus(&n).norm() <= 1e-8 * size).then_some(z);
            }
        }
        None
    }

    /// Newton's method near pole j on g(z) = (z − λⱼ) f(z), which has no pole there:
    /// with A = I − S̃ M_reg (pole j left out) and R = S̃ cⱼ (rank 1),
    /// g = t det A − tr(adj(A) R), t = z − λⱼ.
    fn newton_near(&self, s: &[f64; 4], j: usize, mut z: c64) -> Option<c64> {
        let one = c64::new(1.0, 0.0);
        let lj = self.lam[j];
        let cj = self.c_of(j);
        let r = s_times(s, &cj);
        // tr(adj(A) R) for A = [[a, b], [c, d]]: d R11 − b R21 − c R12 + a R22.
        let tr_adj = |a: &C4| a[3] * r[0] - a[1] * r[2] - a[2] * r[1] + a[0] * r[3];
        for it in 0..NEWTON_ITERS {
            let (m, dm) = self.m_without(z, true, j);
            let (n, dn) = (s_times(s, &m), s_times(s, &dm));
            let a = [one - n[0], -n[1], -n[2], one - n[3]];
            let da = [-dn[0], -dn[1], -dn[2], -dn[3]];
            let det = a[0] * a[3] - a[1] * a[2];
            let ddet = da[0] * a[3] + a[0] * da[3] - da[1] * a[2] - a[1] * da[2];
            let t = z - lj;
            let g = t * det - tr_adj(&a);
            let dg = det + t * ddet - tr_adj(&da);
            let step = g / dg;
            if !(step.re.is_finite() && step.im.is_finite()) {
                return None;
            }
            z -= step;
            if step.norm() <= 1e-15 * z.norm().max(1e-3) && it > 0 {
                let size = (t * det).norm() + tr_adj(&a).norm();
                return (g.norm() <= 1e-8 * size.max(f64::MIN_POSITIVE)).then_some(z);
            }
        }
        None
    }

    /// Poles of f that are eigenvalues of Â: f = r/(z − λⱼ) + f_reg near λⱼ, and Â has an
    /// eigenvalue within |r / f_reg(λⱼ)| of λⱼ (at λⱼ itself when r = 0, which f shows
    /// as neither a root nor a pole).
    fn removable(&self, s: &[f64; 4], j: usize) -> bool {
        let lj = self.lam[j];
        let mut m = [c64::new(0.0, 0.0); 4];
        for i in (0..self.lam.len()).filter(|&i| i != j) {
            let inv = c64::new(1.0, 0.0) / (lj - self.lam[i]);
            let ci = self.c_of(i);
            for (mab, c) in m.iter_mut().zip(ci) {
                *mab += c * inv;
            }
        }
        let n = s_times(s, &m);
        let one = c64::new(1.0, 0.0);
        let a = [one - n[0], -n[1], -n[2], one - n[3]];
        let cj = self.c_of(j);
        let r = s_times(s, &cj);
        // Residue −tr(adj(A) R), adj [[a, b], [c, d]] = [[d, −b], [−c, a]].
        let res = a[3] * r[0] - a[1] * r[2] - a[2] * r[1] + a[0] * r[3];
        let det = a[0] * a[3] - a[1] * a[2];
        det.norm() > 0.0 && res.norm() <= 1e-13 * lj.norm().max(1.0) * det.norm()
    }

    /// Every eigenvalue of Â(α, β) above the inside of a certified contour that lies
    /// below the leading eigenvalue with |λ| > `zero` (the rule's zero band), or None
    /// when the pixel cannot be certified.
    pub(super) fn leading(
        &self,
        alpha: f64,
        beta: f64,
        eta: f64,
        zero: f64,
    ) -> Option<Vec<(f64, f64)>> {
        let s = self.s_tilde(alpha, beta);
        let k = self.lam.len();
        // Ritz values of Â on the fixed basis: H = H₀ + Q S̃ Qᵀ.
        let w = self.w;
        let mut h = self.h0.clone();
        for i in 0..w {
            let (qi0, qi1) = (self.q[2 * i], self.q[2 * i + 1]);
            let (t0, t1) = (qi0 * s[0] + qi1 * s[2], qi0 * s[1] + qi1 * s[3]);
            for j in 0..w {
                h[i * w + j] += t0 * self.q[2 * j] + t1 * self.q[2 * j + 1];
            }
        }
        let mut ritz = Vec::with_capacity(w);
        qr::eigenvalues(&mut h, w, &mut ritz)?;
        let by_x = |v: &mut Vec<c64>| v.sort_by(|a, b| x_of(eta, *b).total_cmp(&x_of(eta, *a)));
        let mut starts: Vec<c64> = ritz
            .iter()
            .filter(|r| r.1 >= 0.0)
            .map(|&(re, im)| c64::new(re, im))
            .collect();
        by_x(&mut starts);
        starts.truncate(STARTS);
        let mut poles: Vec<usize> = (0..k).filter(|&j| self.lam[j].im >= 0.0).collect();
        poles.sort_by(|&i, &j| {
            let (xi, xj) = (x_of(eta, self.lam[i]), x_of(eta, self.lam[j]));
            xj.total_cmp(&xi)
        });
        poles.truncate(STARTS);
        let mut found: Vec<c64> = Vec::new();
        for &j in &poles {
            let l = self.lam[j];
            if self.removable(&s, j) {
                found.push(l);
            }
            if let Some(z) = self.newton_near(&s, j, l) {
                found.push(z);
            }
        }
        for &z0 in &starts {
            if let Some(z) = self.newton(&s, z0) {
                found.push(z);
            }
        }
        // One representative per root (Im ≥ 0, real when Im is rounding), then
        // the conjugates.
        let mut roots: Vec<c64> = Vec::new();
        for z in found {
            let mut z = if z.im < 0.0 { z.conj() } else { z };
            if z.im <= 1e-10 * z.norm().max(1e-300) {
                z.im = 0.0;
            }
            if !roots
                .iter()
                .any(|r| (*r - z).norm() <= 1e-9 * z.norm().max(1e-3))
            {
                roots.push(z);
            }
        }
        let conj: Vec<c64> = roots
            .iter()
            .filter(|z| z.im > 0.0)
            .map(|z| z.conj())
            .collect();
        roots.extend(conj);
        by_x(&mut roots);
        // A root at the zero band's edge could fall on either side of it in the full
        // path: not certified. Roots in the band are counted as a group (a double zero
        // is two eigenvalues that Newton finds as one).
        if roots
            .iter()
            .any(|z| z.norm() > zero / 8.0 && z.norm() < 8.0 * zero)
        {
            return None;
        }
        let (zeros, roots): (Vec<c64>, Vec<c64>) =
            roots.into_iter().partition(|z| z.norm() <= zero);
        let top = *roots.first()?;
        let target = x_of(eta, top);
        let tol = 1e-13 * 2.0 * eta * top.norm().max(1.0);
        let x_next = roots
            .iter()
            .copied()
            .chain(self.lam.iter().copied())
            .map(|z| x_of(eta, z))
            .filter(|&x| x < target - tol)
            .fold(-1.0f64, f64::max);
        let mut delta = ((target - x_next) / 2.0).min(2.0 * eta * 1e-3 * top.norm().max(1.0));
        for _ in 0..2 {
            let x_lo = target - delta;
            if 1.0 + x_lo > 1e-6 {
                if let Some(out) = self.certify(&s, eta, x_lo, (zero, &roots, &zeros)) {
                    return Some(out.into_iter().map(|z| (z.re, z.im)).collect());
                }
            }
            delta /= 64.0;
        }
        None
    }

    fn vertex(&self, s: &[f64; 4], center: f64, rho: f64, theta: f64) -> Vertex {
        let z = c64::new(center + rho * theta.cos(), rho * theta.sin());
        let n = s_times(s, &self.m_at(z, false).0);
        Vertex {
            theta,
            z,
            f: det_i_minus(&n),
        }
    }

    /// Whether the chord [a, b] is no longer than its distance to every pole
    /// of f and every root found: only then can its endpoints and midpoint show how
    /// the argument of f turns along it (a root–pole pair that the chord passes between
    /// turns it by 2π within their separation).
    fn chord_clear(&self, a: c64, b: c64, roots: &[c64]) -> bool {
        let d = b - a;
        let (h, dd) = (d.norm(), d.norm_sqr());
        let near = |p: c64| {
            let pa = p - a;
            let t = ((pa.re * d.re + pa.im * d.im) / dd).clamp(0.0, 1.0);
            (pa - d * t).norm_sqr() < h * h
        };
        !(self
            .lam
            .iter()
            .copied()
            .chain(roots.iter().copied())
            .any(near))
    }

    /// The winding number of f around the polygon inscribed in |z − center| = ρ
    /// (counter-clockwise) and the polygon, or None when no chord passes the test.
    fn wind(
        &self,
        s: &[f64; 4],
        center: f64,
        rho: f64,
        clear_of: &[c64],
    ) -> Option<(f64, Polygon)> {
        const START: usize = 16;
        let pi = std::f64::consts::PI;
        let first = self.vertex(s, center, rho, -pi);
        let mut verts = vec![first];
        let mut total_arg = 0.0f64;
        let mut chords = 0usize;
        for i in 1..=START {
            let end = if i == START {
                Vertex { theta: pi, ..first }
            } else {
                self.vertex(s, center, rho, -pi + 2.0 * pi * i as f64 / START as f64)
            };
            // Depth-first halving; accepted chords are appended in order. A chord is
            // accepted when it is clear of every known root and pole and the argument
            // of f turns by less than π/8 over each of its halves (so the principal
            // values add up to the true turn).
            let mut stack = vec![(end, 0u32)];
            while let Some(&(b, depth)) = stack.last() {
                let a = *verts.last().expect("a start vertex");
                let mid = self.vertex(s, center, rho, 0.5 * (a.theta + b.theta));
                let (d1, d2) = ((mid.f / a.f).arg(), (b.f / mid.f).arg());
                let finite = d1.is_finite() && d2.is_finite();
                if finite
                    && d1.abs() < pi / 8.0
                    && d2.abs() < pi / 8.0
                    && self.chord_clear(a.z, b.z, clear_of)
                {
                    total_arg += d1 + d2;
                    verts.push(mid);
                    verts.push(b);
                    stack.pop();
                    chords += 2;
                    if chords > MAX_CHORDS {
                        return None;
                    }
                } else {
                    if depth >= MAX_DEPTH || !finite {
                        return None;
                    }
                    let len = stack.len();
                    stack[len - 1].1 = depth + 1;
                    stack.push((mid, depth + 1));
                }
            }
        }
        let wind = total_arg / (2.0 * pi);
        let w = wind.round();
        if (wind - w).abs() > 0.25 {
            return None;
        }
        let max_half = verts
            .windows(2)
            .map(|p| 0.5 * (p[1].theta - p[0].theta))
            .fold(0.0f64, f64::max);
        Some((
            w,
            Polygon {
                center,
                rho,
                inner: rho * max_half.cos() * (1.0 - 1e-9),
                verts,
            },
        ))
    }

    /// The nonzero roots outside the polygon inscribed in |z + 1/η| = √(1 + x_lo)/η
    /// and a representative of the zero band's roots if that band lies outside it, when
    /// the argument principle confirms that these are all of Â's eigenvalues there
    /// (the zero band's, |λ| ≤ `zero`, counted as a group by a second contour).
    fn certify(
        &self,
        s: &[f64; 4],
        eta: f64,
        x_lo: f64,
        (zero, roots, zeros): (f64, &[c64], &[c64]),
    ) -> Option<Vec<c64>> {
        let all: Vec<c64> = roots.iter().chain(zeros).copied().collect();
        let (w, poly) = self.wind(s, -1.0 / eta, (1.0 + x_lo).sqrt() / eta, &all)?;
        let a0_out = self.lam.iter().filter(|&&l| !poly.inside(l)).count() as f64;
        let mut out: Vec<c64> = roots.iter().copied().filter(|&z| !poly.inside(z)).collect();
        let mut expected = out.len() as f64;
        // The disc |z| ≤ zero: wholly outside the polygon (x < x_lo nowhere on it),
        // wholly inside, or not certified.
        let disc_x = (
            x_of(eta, c64::new(-zero, 0.0)),
            x_of(eta, c64::new(zero, 0.0)),
        );
        if disc_x.0 > x_lo {
            let (wz, dz) = self.wind(s, 0.0, zero, &all)?;
            let a0_zero = self.lam.iter().filter(|&&l| dz.inside(l)).count() as f64;
            let n_zero = a0_zero + wz;
            expected += n_zero;
            if n_zero > 0.0 {
                out.push(*zeros.first()?);
            }
        } else if disc_x.1 >= x_lo {
            return None;
        }
        (a0_out - w == expected).then_some(out)
    }
}

/// A convex polygon inscribed in |z − center| = ρ, its vertices counter-clockwise by
/// angle from −π to π.
struct Polygon {
    center: f64,
    rho: f64,
    /// The distance from the center to the nearest chord (slightly less).
    inner: f64,
    verts: Vec<Vertex>,
}

impl Polygon {
    fn inside(&self, p: c64) -> bool {
        let d = p - c64::new(self.center, 0.0);
        let r = d.norm();
        if r >= self.rho {
            return false;
        }
        if r < self.inner {
            return true;
        }
        let phi = d.im.atan2(d.re);
        let v = &self.verts;
        let i = v.partition_point(|v| v.theta <= phi).clamp(1, v.len() - 1);
        let (a, b) = (v[i - 1].z, v[i].z);
        let (e, q) = (b - a, p - a);
        e.re * q.im - e.im * q.re > 0.0
    }
}
