//! One pixel at a time, for any problem: the reference path.
//!
//! A pixel's linear system ([`System`]) is built in the full form (K = Â, state θ) or,
//! when a problem has fewer rows than features, in the rank-n form (K = D G Φ̂ᵀ, state
//! c with θ = θ₀ + Φ̂ᵀ c); see the parent module for the math. `power` raises the
//! augmented matrix to T (the fixed-size kernel of `fixed` up to 32 × 32, faer
//! products above), `rates` applies the rule of [`super::rate`] to K's spectrum, with
//! eigenvectors only where eigenvalues alone cannot decide.
mod fixed;

use faer::{Accum, Mat, MatRef, Par};
use serde::{Deserialize, Serialize};

use super::super::problem::Problem;
use super::arith::{dot, norm, sum_init};
use super::lowrank::LowRank;
use super::qr;
use super::rate::{
    eigenvalue_rates, ln_growth, raw_rate_floor, visible_rate, zero_band, DroppedFeatures,
    Measured, LN_ZERO, VISIBLE_TOL,
};

/// The linear system of one pixel: state x ∈ ℝʳ, x ← (I + ηK) x + u, V = H x + v₀.
/// Matrices are flat row-major: pixels are small and many, so allocation and
/// general-purpose matrix set-up would dominate.
struct System {
    r: usize,
    /// K (r × r): Â in the full form, D G Φ̂ᵀ in the rank-n form.
    k: Vec<f64>,
    /// u = η b̂ (full) or η D (r + G θ₀) (rank-n).
    u: Vec<f64>,
    /// x₀ = θ₀ (full) or 0 (rank-n).
    x0: Vec<f64>,
    /// H (n_eval × r, column-major): Φ̂ₑ (full) or Φ̂ₑ Φ̂ᵀ (rank-n, symmetric).
    h: Vec<f64>,
    /// v₀ = 0 (full) or Φ̂ₑ θ₀ (rank-n): the part of V that θ₀ carries outside span{φ̂ᵢ}.
    v0: Vec<f64>,
    /// Only in the rank-n form: Φ̂ (n × k), to recover θ = θ₀ + Φ̂ᵀ c.
    lift: Option<Vec<f64>>,
    /// max over evaluation rows of ‖φₑ − m‖ (for the floor).
    max_phi: f64,
    /// ‖K‖_F, on first use ([`System::k_norm`]).
    k_norm: std::cell::OnceCell<f64>,
}

fn matvec(a: &[f64], cols: usize, x: &[f64]) -> Vec<f64> {
    a.chunks_exact(cols).map(|row| dot(row, x)).collect()
}

/// Rows of `phi` minus m, flat row-major.
fn centered(phi: MatRef<f64>, m: &[f64]) -> Vec<f64> {
    let (n, k) = (phi.nrows(), phi.ncols());
    let mut out = Vec::with_capacity(n * k);
    for i in 0..n {
        out.extend((0..k).map(|j| phi[(i, j)] - m[j]));
    }
    out
}

fn max_row_norm(a: &[f64], cols: usize) -> f64 {
    a.chunks_exact(cols).map(norm).fold(0.0, f64::max)
}

impl System {
    /// `with_output`: also build H, v₀ and the floor's ‖φ̂‖ (not needed for rates of
    /// tabular problems, whose eigenvalues alone decide unless one is ambiguous).
    fn new(problem: &Problem, m: &[f64], eta: f64, with_output: bool) -> System {
        let kf = problem.k();
        match &problem.rows {
            // Rank-n form. For row problems the evaluation rows are the rows themselves.
            Some(rows) if rows.phi.nrows() < kf => {
                let n = rows.phi.nrows();
                let phi_h = centered(rows.phi.as_ref(), m);
                let mut g = vec![0.0; n * kf];
                for i in 0..n {
                    for j in 0..kf {
                        g[i * kf + j] =
                            problem.gamma * (rows.next_phi[(i, j)] - m[j]) - phi_h[i * kf + j];
                    }
                }
                let mut k = vec![0.0; n * n];
                let mut h = vec![0.0; if with_output { n * n } else { 0 }];
                let mut u = vec![0.0; n];
                for i in 0..n {
                    let gi = &g[i * kf..(i + 1) * kf];
                    let pi = &phi_h[i * kf..(i + 1) * kf];
                    let d = rows.weights[i];
                    for j in 0..n {
                        let pj = &phi_h[j * kf..(j + 1) * kf];
                        k[i * n + j] = d * dot(gi, pj);
                        if with_output {
                            h[i * n + j] = dot(pi, pj);
                        }
                    }
                    u[i] = eta * d * (rows.reward[i] + dot(gi, &problem.theta0));
                }
                System {
                    r: n,
                    k,
                    u,
                    x0: vec![0.0; n],
                    v0: if with_output {
                        matvec(&phi_h, kf, &problem.theta0)
                    } else {
                        Vec::new()
                    },
                    h,
                    max_phi: if with_output {
                        max_row_norm(&phi_h, kf)
                    } else {
                        f64::NAN
                    },
                    lift: Some(phi_h),
                    k_norm: Default::default(),
                }
            }
            _ => {
                // Â and b̂ as in `Moments::recentered` (the same arithmetic), written
                // straight into row-major K.
                let (mo, gamma) = (&problem.moments, problem.gamma);
                // X and C row by row from their row-major copies (contiguous, so the
                // loop vectorizes; the same expression per entry, so the same bits).
                let (xr, cr) = problem.row_major_moments();
                let mut k = vec![0.0; kf * kf];
                for (i, row) in k.chunks_exact_mut(kf).enumerate() {
                    let (mu_i, m_i) = (mo.mu[i], m[i]);
                    let (xi, ci) = (&xr[i * kf..(i + 1) * kf], &cr[i * kf..(i + 1) * kf]);
                    let (mu, mun) = (&mo.mu[..kf], &mo.mu_next[..kf]);
                    for (j, out) in row.iter_mut().enumerate() {
                        let mm = m_i * m[j];
                        let x = xi[j] - mu_i * m[j] - m_i * mun[j] + mm;
                        let c = ci[j] - mu_i * m[j] - m_i * mu[j] + mm;
                        *out = gamma * x - c;
                    }
                }
                let ne = problem.eval_phi.nrows();
                // H = Φₑ − 1mᵀ, column-major (written once, not zeroed first); row norms
                // accumulate in the order of a row-wise sum.
                let mut h = Vec::with_capacity(ne * kf);
                let mut row_sq = vec![0.0; ne];
                for j in 0..kf {
                    let mj = m[j];
                    let start = h.len();
                    h.extend(
                        crate::simd::col(problem.eval_phi.as_ref(), j)
                            .iter()
                            .map(|v| v - mj),
                    );
                    for (sq, d) in row_sq.iter_mut().zip(&h[start..]) {
                        *sq += *d * *d;
                    }
                }
                System {
                    r: kf,
                    k,
                    u: (0..kf).map(|i| eta * (mo.b[i] - mo.rbar * m[i])).collect(),
                    x0: problem.theta0.clone(),
                    v0: vec![0.0; ne],
                    max_phi: row_sq.iter().fold(0.0f64, |a, v| a.max(v.sqrt())),
                    h,
                    lift: None,
                    k_norm: Default::default(),
                }
            }
        }
    }

    /// H x for the system state x (H is n_eval × r, column-major).
    fn h_mul(&self, x: &[f64]) -> Vec<f64> {
        let ne = self.h.len() / self.r;
        let mut out = vec![0.0; ne];
        faer::linalg::matmul::matmul(
            faer::MatMut::from_column_major_slice_mut(&mut out, ne, 1),
            Accum::Replace,
            faer::MatRef::from_column_major_slice(&self.h, ne, self.r),
            faer::MatRef::from_column_major_slice(x, self.r, 1),
            1.0,
            Par::Seq,
        );
        out
    }

    fn dim(&self) -> usize {
        self.r
    }

    /// ‖K‖_F: a sequential sum over r² entries, which a pixel needs up to four times
    /// (zero band, rates, each eigenvector's residual), so it is summed once.
    fn k_norm(&self) -> f64 {
        *self.k_norm.get_or_init(|| norm(&self.k))
    }

    /// ln V̄ and ln‖θ‖ for a state given as e^scale · (x, last), where `last` is the
    /// coefficient of the constant (1 in exact arithmetic, up to the common scale).
    fn evaluate(&self, problem: &Problem, x: &[f64], last: f64, scale: f64) -> (f64, f64) {
        let hx = self.h_mul(x);
        let vbar: f64 = problem
            .eval_weights
            .iter()
            .zip(hx.iter().zip(&self.v0))
            .map(|(w, (a, b))| w * (a + last * b).abs())
            .sum();
        let theta_norm = match &self.lift {
            Some(lift) => {
                let kf = problem.k();
                let mut theta: Vec<f64> = problem.theta0.iter().map(|t| last * t).collect();
                for (c, row) in x.iter().zip(lift.chunks_exact(kf)) {
                    theta.iter_mut().zip(row).for_each(|(t, p)| *t += c * p);
                }
                norm(&theta)
            }
            None => norm(x),
        };
        let ln_vbar = if vbar > 0.0 {
            scale + vbar.ln()
        } else if vbar.is_nan() {
            f64::INFINITY
        } else {
            LN_ZERO
        };
        (ln_vbar, scale + theta_norm.ln())
    }

    /// θ_T by repeated squaring of B = [[I + ηK, u], [0, 1]] applied to z = [x₀; 1].
    /// Powers of one matrix commute, so z is multiplied by B^(2^j) for each set bit j of
    /// T as the squarings are formed: log₂T squarings and matrix–vector products.
    /// Every product is divided by its largest entry, whose log is added to a scale.
    fn power(&self, problem: &Problem, eta: f64, iters: u64) -> (f64, f64) {
        let r = self.dim();
        let n1 = r + 1;
        // Row-major flat buffers: at these sizes a plain loop beats a general GEMM call.
        let mut b = vec![0.0; n1 * n1];
        for i in 0..r {
            for j in 0..r {
                b[i * n1 + j] = eta * self.k[i * r + j] + if i == j { 1.0 } else { 0.0 };
            }
            b[i * n1 + r] = self.u[i];
        }
        b[r * n1 + r] = 1.0;
        let z0: Vec<f64> = self
            .x0
            .iter()
            .copied()
            .chain(std::iter::once(1.0))
            .collect();
        if n1 <= fixed::MAX_FIXED {
            let mut z = vec![0.0; n1];
            let z_scale = fixed::power(&b, n1, &z0, iters, &mut z);
            return self.evaluate(problem, &z[..r], z[r], z_scale);
        }
        let mut sq = vec![0.0; n1 * n1];
        let mut b_scale = 0.0f64;
        let mut z = z0;
        let mut nz = vec![0.0; n1];
        let mut z_scale = 0.0f64;
        // z ← e^b_scale · B̂ z, rescaled by its largest entry.
        let mut apply = |b: &[f64], b_scale: f64, z: &mut Vec<f64>, z_scale: &mut f64| {
            // faer's matrix–vector product: ≈ 3× a scalar loop at this size.
            faer::linalg::matmul::matmul(
                faer::MatMut::from_column_major_slice_mut(&mut nz, n1, 1),
                Accum::Replace,
                faer::MatRef::from_row_major_slice(b, n1, n1),
                faer::MatRef::from_column_major_slice(z, n1, 1),
                1.0,
                Par::Seq,
            );
            let mx = nz.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            *z_scale += b_scale;
            if mx > 0.0 && mx.is_finite() {
                nz.iter_mut().for_each(|v| *v /= mx);
                *z_scale += mx.ln();
            }
            std::mem::swap(z, &mut nz);
        };
        // Square only up to B^(2^g), then apply it q = T >> g times: a GEMM costs about
        // n1/5 matrix–vector products here (n1 = 219: 0.41 ms against 11 µs), so log₂T
        // squarings would waste most of their work on the top bits (k = 218–257,
        // T = 50 000: 10 squarings + 48 products instead of 15 squarings and 6 products).
        let log2t = 64 - iters.leading_zeros();
        let g = (0..=log2t)
            .min_by(|&a, &b| {
                let cost = |g: u32| g as f64 + (iters >> g) as f64 * 5.0 / n1 as f64;
                cost(a).total_cmp(&cost(b))
            })
            .unwrap_or(0);
        let mut t = iters;
        for level in 0..=g {
            if level == g {
                for _ in 0..t {
                    apply(&b, b_scale, &mut z, &mut z_scale);
                }
                break;
            }
            if t & 1 == 1 {
                apply(&b, b_scale, &mut z, &mut z_scale);
            }
            t >>= 1;
            if t == 0 {
                break;
            }
            square(&b, &mut sq, n1);
            let mx = sq.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            b_scale *= 2.0;
            if mx > 0.0 && mx.is_finite() {
                let inv = 1.0 / mx;
                b.iter_mut().zip(&sq).for_each(|(d, s)| *d = s * inv);
                b_scale += mx.ln();
            } else {
                std::mem::swap(&mut b, &mut sq);
            }
        }
        self.evaluate(problem, &z[..r], z[r], z_scale)
    }

    /// (rate, raw_rate): max ln|1 + ηλ| over visible non-zero eigenvalues of K, and over all.
    ///
    /// When predictions are evaluated on every row with positive weight (tabular
    /// problems), every eigenvector with λ ≠ 0 is visible, so eigenvalues suffice:
    /// in the full form Φ̂v = 0 gives Âv = γΦ̂ᵀDΦ̂'v ∈ rowspace(Φ̂) while v ⊥ rowspace(Φ̂),
    /// so λv = 0; in the rank-n form Φ̂Φ̂ᵀw = 0 gives Φ̂ᵀw = 0 and so Kw = 0. Other
    /// problems (an evaluation sample of a buffer) test ‖Hv‖ per eigenvector.
    /// None: eigenvectors are needed but the system was built without its output map.
    fn rates(&self, eta: f64, has_hidden_ones: bool, vis: &Visibility) -> Option<(f64, f64)> {
        let r = self.dim();
        let band = zero_band(self.k_norm());
        let zero = band.0;
        let raw_floor = raw_rate_floor(has_hidden_ones);
        let mut ev = None;
        if vis.eigenvalues_suffice {
            let mut flat = self.k.clone();
            let mut small = Vec::with_capacity(r);
            // Beyond ~64, faer's blocked solver wins over the unblocked one.
            let values = if r <= 64 && qr::eigenvalues(&mut flat, r, &mut small).is_some() {
                small
            } else {
                match eigenvalues_large(self.k_mat().as_ref()) {
                    Some(e) => e,
                    None => return Some((f64::NAN, f64::NAN)),
                }
            };
            let (rate, raw, clear) = eigenvalue_rates(&values, eta, band, raw_floor);
            if clear {
                return Some((rate, raw));
            }
            ev = Some((values, raw));
        }
        if self.h.is_empty() {
            return None;
        }
        if r > TARGETED_MIN_DIM {
            let (values, raw) = match ev {
                Some(v) => v,
                None => match eigenvalues_large(self.k_mat().as_ref()) {
                    Some(e) => {
                        let raw = eigenvalue_rates(&e, eta, band, raw_floor).1;
                        (e, raw)
                    }
                    None => return Some((f64::NAN, f64::NAN)),
                },
            };
            if let Some(rate) = self.targeted_rate(eta, &values, zero, vis) {
                return Some((visible_rate(rate), raw));
            }
        }
        let Ok(evd) = self.k_mat().eigen() else {
            return Some((f64::NAN, f64::NAN));
        };
        let (u, s) = (evd.U(), evd.S());
        let visible = self.visible_eigenvectors(u, vis.gram.as_ref());
        let mut rate = f64::NEG_INFINITY;
        let mut raw = raw_floor;
        for c in 0..r {
            let lam = s[c];
            let lr = ln_growth(eta, lam.re, lam.im);
            raw = raw.max(lr);
            if lam.re.hypot(lam.im) > zero && visible[c] {
                rate = rate.max(lr);
            }
        }
        Some((visible_rate(rate), raw))
    }

    /// (rate, raw_rate) from `values`: every eigenvalue of K above some level, which
    /// holds the leading one with |λ| > zero (the low-rank path's certified set). The
    /// same rule as [`System::rates`] on the whole spectrum: eigenvalues decide when
    /// every eigenvector is visible, else the candidates' eigenvectors, in decreasing
    /// ln|1 + ηλ|. None when every candidate in `values` is invisible (the visible one
    /// may lie below the level) or an eigenvector fails its check.
    fn rates_from_leading(
        &self,
        eta: f64,
        has_hidden_ones: bool,
        vis: &Visibility,
        values: &[(f64, f64)],
    ) -> Option<(f64, f64)> {
        let band = zero_band(self.k_norm());
        let (rate, raw, _clear) =
            eigenvalue_rates(values, eta, band, raw_rate_floor(has_hidden_ones));
        // `clear` only picks how the full path finds the same maximum when every
        // eigenvector is visible.
        if vis.eigenvalues_suffice {
            return Some((rate, raw));
        }
        if self.h.is_empty() {
            return None;
        }
        match self.targeted_rate(eta, values, band.0, vis)? {
            r if r == f64::NEG_INFINITY => None,
            r => Some((visible_rate(r), raw)),
        }
    }

    /// (rate, raw rate) from the spectral path's whole spectrum, or None where it
    /// cannot decide them: a value at the zero band's edge (where the full path's
    /// rounding could put it on either side), a candidate's eigenvector failing its
    /// residual check, or a value whose uncertainty exceeds [`SPECTRAL_RATE_TOL`] per
    /// update unless even its upper bound lies below the rate (then where it is
    /// exactly changes neither rate).
    fn rates_from_spectrum(
        &self,
        eta: f64,
        has_hidden_ones: bool,
        vis: &Visibility,
        sp: &super::lowrank::SpectralPixel,
        lr: &LowRank,
    ) -> Option<(f64, f64)> {
        if !sp.certified {
            return None;
        }
        let band = zero_band(self.k_norm());
        let zero = band.0;
        let edge = sp
            .values
            .iter()
            .zip(&sp.uncertainty)
            .any(|(&(re, im), &u)| {
                let size = re.hypot(im);
                size + u > zero / 8.0 && size - u < 8.0 * zero
            });
        if edge {
            return None;
        }
        let (rate, raw) = if vis.eigenvalues_suffice {
            let (rate, raw, _) =
                eigenvalue_rates(&sp.values, eta, band, raw_rate_floor(has_hidden_ones));
            (rate, raw)
        } else {
            if self.h.is_empty() {
                return None;
            }
            let vectors = sp.vectors.as_ref()?;
            let raw = eigenvalue_rates(&sp.values, eta, band, raw_rate_floor(has_hidden_ones)).1;
            // Every candidate may be tried: each eigenvector costs O(k²) here, not an LU.
            let best =
                self.targeted_rate_by(eta, &sp.values, zero, vis, usize::MAX, |i, re, im| {
                    // In the ambiguous band (a zero that rounding may have split, e.g. a
                    // defective one at ≈ √ε s) the eigenvector is ill-determined and its
                    // visibility is left to the path the full one uses.
                    if re.hypot(im) <= band.1 {
                        return None;
                    }
                    let v = lr.root_vector(vectors, sp.value_root[i])?;
                    let v = lr.in_problem_coordinates(&v)?;
                    // The conjugate's eigenvector for the value below the axis.
                    let v = if im < 0.0 {
                        (v.0, v.1.iter().map(|x| -x).collect())
                    } else {
                        v
                    };
                    let n = (norm(&v.0).powi(2) + norm(&v.1).powi(2)).sqrt();
                    let v = (
                        v.0.iter().map(|x| x / n).collect(),
                        v.1.iter().map(|x| x / n).collect(),
                    );
                    self.is_eigenvector(re, im, &v).then_some(v)
                })?;
            if best == f64::NEG_INFINITY {
                return None;
            }
            (visible_rate(best), raw)
        };
        // A value not known to the tolerance must not be able to set either rate:
        // its growth's upper bound below both (and the rate from a value, not the
        // nothing-visible 0), or, inside the zero band (counted by the raw rate only),
        // a growth within the tolerance of 0 whatever it is.
        let level = rate.min(raw);
        for (&(re, im), &u) in sp.values.iter().zip(&sp.uncertainty) {
            if eta * u <= SPECTRAL_RATE_TOL {
                continue;
            }
            let size = re.hypot(im);
            if size + u <= zero / 8.0 && eta * (size + u) <= SPECTRAL_RATE_TOL {
                continue;
            }
            let mag = (1.0 + eta * re).hypot(eta * im);
            let upper = ln_growth(eta, re, im) + eta * u / (mag - eta * u).max(0.0);
            if !(upper < level - SPECTRAL_RATE_TOL) || rate == 0.0 {
                return None;
            }
        }
        Some((rate, raw))
    }

    /// The rate from eigenvalues alone plus one eigenvector per candidate: candidates
    /// (λ ≠ 0, one of each conjugate pair) in decreasing ln|1 + ηλ| get their
    /// eigenvector by inverse iteration until one is visible. The same rule as testing
    /// every eigenvector of `eigen()` (λ counts if |λ| > `zero` and its eigenvector is
    /// visible, possibly-perturbed zeros included), at the cost of eigenvalues (≈ 30 %
    /// less at k = 218) and an LU per candidate tried. None (use every eigenvector)
    /// when an inverse iteration fails its residual check or more than
    /// [`TARGETED_TRIES`] candidates are invisible.
    fn targeted_rate(
        &self,
        eta: f64,
        values: &[(f64, f64)],
        zero: f64,
        vis: &Visibility,
    ) -> Option<f64> {
        self.targeted_rate_by(eta, values, zero, vis, TARGETED_TRIES, |_, re, im| {
            self.inverse_iteration(re, im)
        })
    }

    /// [`System::targeted_rate`] with the eigenvector of `values[i]` from `vector(i,
    /// re, im)` (None: use every eigenvector), trying at most `tries` candidates.
    fn targeted_rate_by(
        &self,
        eta: f64,
        values: &[(f64, f64)],
        zero: f64,
        vis: &Visibility,
        tries: usize,
        vector: impl Fn(usize, f64, f64) -> Option<(Vec<f64>, Vec<f64>)>,
    ) -> Option<f64> {
        let mut cand: Vec<(f64, f64, f64, usize)> = values
            .iter()
            .enumerate()
            .filter(|&(_, &(re, im))| re.hypot(im) > zero && im >= 0.0)
            .map(|(i, &(re, im))| (ln_growth(eta, re, im), re, im, i))
            .collect();
        cand.sort_by(|a, b| b.0.total_cmp(&a.0));
        let trace = vis
            .gram
            .as_ref()
            .map(|g| (0..self.r).map(|i| g[(i, i)]).sum::<f64>());
        for (tried, &(lr, re, im, i)) in cand.iter().enumerate() {
            if tried >= tries {
                return None;
            }
            super::phases::count(super::phases::Count::CandidatesTried, 1);
            let (v_re, v_im) = vector(i, re, im)?;
            if self.vector_visible(&v_re, &v_im, vis.gram.as_ref(), trace) {
                return Some(lr);
            }
        }
        Some(f64::NEG_INFINITY)
    }

    /// An eigenvector of K for the computed eigenvalue λ = re + i·im: three steps of
    /// inverse iteration from a fixed start, accepted only if ‖Kv − λv‖ ≤ 10⁻¹⁰‖K‖_F‖v‖.
    /// A λ that makes K − λI exactly singular (an eigenvalue computed without error)
    /// is shifted by 10⁻¹⁴‖K‖_F, then 10⁻¹²‖K‖_F.
    fn inverse_iteration(&self, re: f64, im: f64) -> Option<(Vec<f64>, Vec<f64>)> {
        [0.0, 1e-14, 1e-12].iter().find_map(|&d| {
            let scale = self.k_norm().max(1.0);
            let v = self.inverse_steps(re + d * scale, im)?;
            self.is_eigenvector(re, im, &v).then_some(v)
        })
    }

    /// Whether unit v = re + i·im is an eigenvector of K for λ = (l_re, l_im): the
    /// residual ‖Kv − λv‖ within 10⁻¹⁰ max(1, ‖K‖_F).
    fn is_eigenvector(&self, l_re: f64, l_im: f64, (v_re, v_im): &(Vec<f64>, Vec<f64>)) -> bool {
        let scale = self.k_norm().max(1.0);
        let r = self.r;
        let (k_re, k_im) = (matvec(&self.k, r, v_re), matvec(&self.k, r, v_im));
        let res: f64 = (0..r)
            .map(|i| {
                let d_re = k_re[i] - (l_re * v_re[i] - l_im * v_im[i]);
                let d_im = k_im[i] - (l_re * v_im[i] + l_im * v_re[i]);
                d_re * d_re + d_im * d_im
            })
            .sum::<f64>()
            .sqrt();
        res <= 1e-10 * scale
    }

    /// Three inverse-iteration steps with shift σ = re + i·im (real arithmetic for a
    /// real σ); None if K − σI is singular in floating point. The result has unit norm.
    fn inverse_steps(&self, re: f64, im: f64) -> Option<(Vec<f64>, Vec<f64>)> {
        use faer::c64;
        let r = self.r;
        let kij = |i: usize, j: usize| self.k[i * r + j];
        if im == 0.0 {
            let x = inverse_iterate(Mat::<f64>::from_fn(r, r, |i, j| {
                kij(i, j) - if i == j { re } else { 0.0 }
            }))?;
            return Some(((0..r).map(|i| x[(i, 0)]).collect(), vec![0.0; r]));
        }
        let shift = c64::new(re, im);
        let x = inverse_iterate(Mat::<c64>::from_fn(r, r, |i, j| {
            c64::new(kij(i, j), 0.0) - if i == j { shift } else { c64::new(0.0, 0.0) }
        }))?;
        Some((
            (0..r).map(|i| x[(i, 0)].re).collect(),
            (0..r).map(|i| x[(i, 0)].im).collect(),
        ))
    }
}

/// Three steps x ← M⁻¹x / ‖M⁻¹x‖ from a fixed, irregular start (no accidental
/// orthogonality to the eigenvector); None if a step is not finite.
fn inverse_iterate<T: faer::traits::ComplexField<Real = f64>>(shifted: Mat<T>) -> Option<Mat<T>> {
    use faer::linalg::solvers::Solve;
    use faer::traits::math_utils::{from_f64, mul_real};
    let lu = shifted.partial_piv_lu();
    let mut x = Mat::<T>::from_fn(shifted.nrows(), 1, |i, _| {
        from_f64::<T>(1.0 + ((i * 7919) % 97) as f64 / 97.0)
    });
    for _ in 0..3 {
        lu.solve_in_place(x.as_mut());
        let n = x.norm_l2();
        if !(n.is_finite() && n > 0.0) {
            return None;
        }
        x.col_mut(0)
            .iter_mut()
            .for_each(|v| *v = mul_real(v, &(1.0 / n)));
    }
    Some(x)
}

/// Eigenvalues (re, im) of a large dense matrix: faer's blocked Hessenberg + multishift
/// QR, with fewer shifts (10) and a smaller deflation window (16) than faer's
/// LAPACK-style defaults (32 and n/log₂n at n = 150–589), which on the 218 × 218 Walker2d
/// matrices takes 20–30 % less time (same eigenvalues to 2·10⁻¹³).
fn eigenvalues_large(a: MatRef<f64>) -> Option<Vec<(f64, f64)>> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::evd::{self, ComputeEigenvectors, EvdParams, SchurParams};
    extern "C" fn shifts(_dim: usize, _active: usize) -> usize {
        10
    }
    extern "C" fn window(_dim: usize, _active: usize) -> usize {
        16
    }
    let n = a.nrows();
    let mut params: EvdParams = faer::Auto::<f64>::auto();
    params.schur = SchurParams {
        recommended_shift_count: shifts,
        recommended_deflation_window: window,
        ..faer::Auto::<f64>::auto()
    };
    let no = ComputeEigenvectors::No;
    let mut mem = MemBuffer::new(evd::evd_scratch::<f64>(n, no, no, Par::Seq, params.into()));
    let mut s_re = faer::diag::Diag::<f64>::zeros(n);
    let mut s_im = faer::diag::Diag::<f64>::zeros(n);
    evd::evd_real(
        a,
        s_re.as_mut(),
        s_im.as_mut(),
        None,
        None,
        Par::Seq,
        MemStack::new(&mut mem),
        params.into(),
    )
    .ok()?;
    Some((0..n).map(|i| (s_re[i], s_im[i])).collect())
}

/// Above this dimension the rate takes eigenvalues plus targeted eigenvectors
/// ([`System::targeted_rate`]) instead of every eigenvector.
const TARGETED_MIN_DIM: usize = 64;
/// Invisible candidates tried before falling back to every eigenvector.
const TARGETED_TRIES: usize = 4;

/// The largest uncertainty of a spectral value, as η·u (an error of its rate per
/// update), that it may have and still decide the rates.
const SPECTRAL_RATE_TOL: f64 = 1e-13;

impl System {
    /// Which eigenvectors (columns of `u`) predictions see ([`System::vector_visible`]).
    fn visible_eigenvectors(&self, u: MatRef<faer::c64>, gram: Option<&Mat<f64>>) -> Vec<bool> {
        let r = self.r;
        let trace = gram.map(|g| (0..r).map(|i| g[(i, i)]).sum::<f64>());
        (0..r)
            .map(|c| {
                let v_re: Vec<f64> = (0..r).map(|i| u[(i, c)].re).collect();
                let v_im: Vec<f64> = (0..r).map(|i| u[(i, c)].im).collect();
                self.vector_visible(&v_re, &v_im, gram, trace)
            })
            .collect()
    }

    /// Whether predictions see v = re + i·im: ‖Hv‖ > VISIBLE_TOL·‖H‖_F·‖v‖, through
    /// the Gram matrix when there is one (uniform evaluation weights:
    /// ‖Hv‖²/‖H‖_F² = v*Gv / tr G, and v*Gv = reᵀG re + imᵀG im for real symmetric G).
    /// `trace` is tr G when `gram` is given.
    fn vector_visible(
        &self,
        re: &[f64],
        im: &[f64],
        gram: Option<&Mat<f64>>,
        trace: Option<f64>,
    ) -> bool {
        let r = self.r;
        let v_sq = dot(re, re) + dot(im, im);
        match (gram, trace) {
            (Some(g), Some(trace)) => {
                // xᵀGx = Σᵢ xᵢ (Σⱼ g(j, i) xⱼ), each inner sum in order over j as an
                // iterator's sum. G's rows, copied out once, let every i's sum advance
                // by one j per pass (independent sums side by side, vectorized over i;
                // the same bits), for both parts in the same pass.
                // (In 16 × 16 tiles: a plain transpose writes a cache line per entry.)
                let cols: Vec<&[f64]> = (0..r).map(|i| crate::simd::col(g.as_ref(), i)).collect();
                let mut rows = vec![0.0f64; r * r];
                for j0 in (0..r).step_by(16) {
                    let j1 = (j0 + 16).min(r);
                    for (i, col) in cols.iter().enumerate() {
                        for (j, v) in col[j0..j1].iter().enumerate() {
                            rows[(j0 + j) * r + i] = *v;
                        }
                    }
                }
                let (re, im) = (&re[..r], &im[..r]);
                let mut in_re = vec![sum_init(); r];
                let mut in_im = vec![sum_init(); r];
                for (j, row) in rows.chunks_exact(r).enumerate() {
                    let (xr, xi) = (re[j], im[j]);
                    for ((a, b), g) in in_re.iter_mut().zip(in_im.iter_mut()).zip(row) {
                        *a += g * xr;
                        *b += g * xi;
                    }
                }
                let quad = |x: &[f64], inner: &[f64]| -> f64 {
                    x.iter().zip(inner).map(|(a, b)| a * b).sum()
                };
                quad(re, &in_re) + quad(im, &in_im) > VISIBLE_TOL * VISIBLE_TOL * trace * v_sq
            }
            _ => {
                let hv = norm(&self.h_mul(re)).hypot(norm(&self.h_mul(im)));
                hv > VISIBLE_TOL * norm(&self.h) * v_sq.sqrt()
            }
        }
    }

    fn k_mat(&self) -> Mat<f64> {
        Mat::from_fn(self.r, self.r, |i, j| self.k[i * self.r + j])
    }
}

/// How predictions see a pixel's directions, decided once per pixel.
struct Visibility {
    /// Every eigenvector with λ ≠ 0 reaches V, so eigenvalues alone decide the rate.
    eigenvalues_suffice: bool,
    /// Buffer problems: the evaluation Gram matrix Gₑ = Σ wₑ φ̂ₑφ̂ₑᵀ at this m, so that
    /// ‖Hv‖² = nₑ v*Gₑv tests an eigenvector in O(k²) instead of O(nₑ k).
    gram: Option<Mat<f64>>,
}

/// Tabular problems evaluated on all their rows (all weights positive; see `rates`)
/// need no eigenvectors; buffer problems need none when their evaluation rows see
/// every direction at this m, i.e. when Gₑ = Cₑ − μₑmᵀ − mμₑᵀ + mmᵀ has
/// λ_min > VISIBLE_TOL²·tr Gₑ (bounded below through its Cholesky factor).
fn visibility(problem: &Problem, m: &[f64]) -> Visibility {
    if let Some(rows) = &problem.rows {
        return Visibility {
            eigenvalues_suffice: rows.weights.iter().all(|w| *w > 0.0),
            gram: None,
        };
    }
    let Some((mu_e, c_e)) = &problem.eval_moments else {
        return Visibility {
            eigenvalues_suffice: false,
            gram: None,
        };
    };
    let k = m.len();
    // Gₑ column by column (contiguous; the same expression per entry as an element-wise
    // build, so the same bits).
    let mut g = Mat::<f64>::zeros(k, k);
    let (mu_e, m) = (&mu_e[..k], &m[..k]);
    for j in 0..k {
        let (mu_j, m_j) = (mu_e[j], m[j]);
        let src = crate::simd::col(c_e.as_ref(), j);
        let dst = g
            .col_mut(j)
            .try_as_col_major_mut()
            .expect("a Mat's columns are contiguous");
        for ((out, c), (mu_i, m_i)) in dst
            .as_slice_mut()
            .iter_mut()
            .zip(src)
            .zip(mu_e.iter().zip(m))
        {
            *out = c - mu_i * m_j - m_i * mu_j + m_i * m_j;
        }
    }
    // Two features constant over the evaluation rows (values cᵢ, cⱼ) leave the
    // direction (cⱼ − mⱼ)eᵢ − (cᵢ − mᵢ)eⱼ unseen at every m: G is singular, whatever
    // its rounding, so not every eigenvector can be taken as visible (a trained
    // critic's bias feature and a unit that is off on every evaluation state do it).
    // O(k) for a problem without such columns: each test stops at its first change.
    let constant = (0..k)
        .filter(|&j| {
            let col = problem.eval_phi.col(j);
            col.nrows() > 0 && col.iter().all(|&v| v == col[0])
        })
        .take(2)
        .count();
    if constant == 2 {
        return Visibility {
            eigenvalues_suffice: false,
            gram: Some(g),
        };
    }
    // Every eigenvector passes the test of `visible_eigenvectors` when
    // v*Gv > VISIBLE_TOL²·tr G·‖v‖² for every v, i.e. λ_min(G) > VISIBLE_TOL²·tr G.
    // With G = LLᵀ, λ_min(G) = 1/‖L⁻¹‖₂² ≥ 1/‖L⁻¹‖_F², a safe lower bound that costs
    // one triangular inverse (k³/3) instead of eigenvectors (≈ 25 k³).
    let trace: f64 = (0..k).map(|i| g[(i, i)]).sum();
    let full_rank = match g.llt(faer::Side::Lower) {
        Ok(llt) => {
            let mut inv = Mat::<f64>::identity(k, k);
            faer::linalg::triangular_solve::solve_lower_triangular_in_place(
                llt.L(),
                inv.as_mut(),
                Par::Seq,
            );
            let inv_fro_sq = inv.squared_norm_l2();
            inv_fro_sq.is_finite() && 1.0 / inv_fro_sq > VISIBLE_TOL * VISIBLE_TOL * trace
        }
        Err(_) => false,
    };
    Visibility {
        eigenvalues_suffice: full_rank,
        gram: Some(g),
    }
}

/// out = a · a for row-major n × n `a` (i-k-j order, contiguous inner loop).
fn square(a: &[f64], out: &mut [f64], n: usize) {
    if n > 48 {
        let am = faer::MatRef::from_row_major_slice(a, n, n);
        let om = faer::MatMut::from_row_major_slice_mut(out, n, n);
        faer::linalg::matmul::matmul(om, Accum::Replace, am, am, 1.0, Par::Seq);
        return;
    }
    out.iter_mut().for_each(|v| *v = 0.0);
    for i in 0..n {
        let row = &mut out[i * n..(i + 1) * n];
        for k in 0..n {
            let aik = a[i * n + k];
            if aik != 0.0 {
                for (o, b) in row.iter_mut().zip(&a[k * n..(k + 1) * n]) {
                    *o += aik * b;
                }
            }
        }
    }
}

/// θ_T by the literal loop θ ← θ + η(Âθ + b̂), in the full k-dimensional space.
/// Returns (θ_T, V̄); an overflowing θ gives non-finite values.
pub fn iterate_theta(
    problem: &Problem,
    alpha: f64,
    beta: f64,
    eta: f64,
    iters: u64,
) -> (Vec<f64>, f64) {
    let m = problem.moments.mixture(alpha, beta);
    let (a, b) = problem.moments.recentered(problem.gamma, &m);
    let k = problem.k();
    let mut theta = problem.theta0.clone();
    let mut next = vec![0.0; k];
    for _ in 0..iters {
        for i in 0..k {
            let mut acc = b[i];
            for j in 0..k {
                acc += a[(i, j)] * theta[j];
            }
            next[i] = theta[i] + eta * acc;
        }
        std::mem::swap(&mut theta, &mut next);
    }
    let phi_e = centered(problem.eval_phi.as_ref(), &m);
    let v = matvec(&phi_e, k, &theta);
    let vbar: f64 = problem
        .eval_weights
        .iter()
        .zip(&v)
        .map(|(w, x)| w * x.abs())
        .sum();
    (theta, vbar)
}

/// How the T updates are taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Repeated squaring of the augmented matrix with log-scaling (finite for divergent pixels).
    Power,
    /// The literal loop of T updates (the reference; divergent pixels overflow to inf).
    Iterate,
}

/// One pixel: ln V̄ after T updates by `method`, ln‖θ_T‖, the rates and max‖φₑ − m‖.
/// With `fast`, the rates come from the low-rank path where it applies (full form,
/// every eigenvector visible) and certifies the pixel; the bool says whether it did.
pub(super) fn pixel(
    problem: &Problem,
    dropped: &DroppedFeatures,
    (alpha, beta): (f64, f64),
    eta: f64,
    iters: u64,
    method: Method,
    fast: Option<(&LowRank, bool)>,
) -> (Measured, PixelPath) {
    use super::phases::{count, time, Count, Phase};
    let m = problem.moments.mixture(alpha, beta);
    let sys = time(Phase::System, || System::new(problem, &m, eta, true));
    let full_form = sys.lift.is_none();
    // The spectral path: θ_T and every eigenvalue from A₀'s eigenbasis.
    let spectral = match fast {
        Some((lr, true)) if full_form && method == Method::Power => {
            lr.spectral(lr.s_tilde(alpha, beta), (alpha, beta), eta, iters)
        }
        _ => None,
    };
    let from_spectral = spectral
        .as_ref()
        .and_then(|sp| sp.theta.as_ref())
        .map(|(theta, scale)| time(Phase::Value, || sys.evaluate(problem, theta, 1.0, *scale)));
    let theta_spectral = from_spectral.is_some();
    let (ln_vbar, ln_theta) = match (from_spectral, method) {
        (Some(v), _) => v,
        (None, Method::Power) => time(Phase::Power, || sys.power(problem, eta, iters)),
        (None, Method::Iterate) => {
            let (theta, vbar) = iterate_theta(problem, alpha, beta, eta, iters);
            let ln_vbar = if vbar.is_finite() {
                if vbar > 0.0 {
                    vbar.ln()
                } else {
                    LN_ZERO
                }
            } else {
                f64::INFINITY
            };
            (ln_vbar, norm(&theta).ln())
        }
    };
    let vis = time(Phase::Visibility, || visibility(problem, &m));
    count(
        Count::EigenvaluesSuffice,
        u64::from(vis.eigenvalues_suffice),
    );
    let hidden = sys.lift.is_some() || dropped.count > 0;
    let zero = zero_band(sys.k_norm()).0;
    // The certified spectrum, unless a root lies at the zero band's edge (where the
    // full path's rounding could put it on either side); then the low-rank path's
    // certified leading eigenvalues; the same rule after either.
    let all_roots = match (spectral.as_ref(), fast) {
        (Some(sp), Some((lr, _))) => time(Phase::SpectrumRates, || {
            sys.rates_from_spectrum(eta, hidden, &vis, sp, lr)
        }),
        _ => None,
    };
    let quick = all_roots.or_else(|| match fast {
        Some((lr, _)) if full_form => time(Phase::LeadingRates, || {
            lr.leading(alpha, beta, eta, zero)
                .and_then(|values| sys.rates_from_leading(eta, hidden, &vis, &values))
        }),
        _ => None,
    });
    let certified = quick.is_some();
    let rates = quick.unwrap_or_else(|| {
        time(Phase::FullRates, || sys.rates(eta, hidden, &vis)).expect("built with output")
    });
    (
        Measured {
            ln_vbar,
            ln_theta,
            rates,
            max_phi: sys.max_phi,
        },
        PixelPath {
            rates_certified: certified,
            theta_spectral,
        },
    )
}

/// How a pixel of a problem with the low-rank part was solved.
#[derive(Clone, Copy, Debug)]
pub(super) struct PixelPath {
    /// Its rate came from certified eigenvalues (all of them, or the leading ones).
    pub rates_certified: bool,
    /// θ_T came from the spectral expansion (not the dense power).
    pub theta_spectral: bool,
}

/// (rate, raw_rate) of one pixel, eigenvectors where needed (`has_dropped`: the
/// problem was reduced, so eigenvalue-1 directions exist beyond K's).
pub(super) fn rates(problem: &Problem, has_dropped: bool, m: &[f64], eta: f64) -> (f64, f64) {
    let sys = System::new(problem, m, eta, true);
    let vis = visibility(problem, m);
    sys.rates(eta, sys.lift.is_some() || has_dropped, &vis)
        .expect("built with output")
}

/// The eigenvalues of K that the rate rule counts at recentering m: |λ| above the zero
/// band and, unless eigenvalues alone decide (and λ is outside the ambiguous band),
/// an eigenvector that predictions see. Tested on every eigenvector of a full
/// decomposition, the reference form of the rule ([`System::rates`]), whatever k.
pub(super) fn counted_eigenvalues(problem: &Problem, m: &[f64], eta: f64) -> Vec<(f64, f64)> {
    let sys = System::new(problem, m, eta, true);
    let vis = visibility(problem, m);
    let (zero, ambiguous) = zero_band(sys.k_norm());
    let Ok(evd) = sys.k_mat().eigen() else {
        return vec![(f64::NAN, f64::NAN)];
    };
    let (u, s) = (evd.U(), evd.S());
    let visible = sys.visible_eigenvectors(u, vis.gram.as_ref());
    (0..sys.r)
        .filter_map(|c| {
            let size = s[c].re.hypot(s[c].im);
            let seen = (vis.eigenvalues_suffice && size > ambiguous) || visible[c];
            (size > zero && seen).then_some((s[c].re, s[c].im))
        })
        .collect()
}

/// (rate, raw_rate) of one pixel, building the output map H only if eigenvalues alone
/// do not decide.
pub(super) fn growth_rate(problem: &Problem, m: &[f64], eta: f64) -> (f64, f64) {
    let vis = visibility(problem, m);
    let sys = System::new(problem, m, eta, false);
    match sys.rates(eta, sys.lift.is_some(), &vis) {
        Some(r) => r,
        None => System::new(problem, m, eta, true)
            .rates(eta, sys.lift.is_some(), &vis)
            .expect("built with output"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::solve::rate::{AMBIGUOUS, ZERO_TOL};
    use crate::linear::{Moments, Rows};
    use rand::{Rng, SeedableRng};

    /// A buffer problem (k = 80 > TARGETED_MIN_DIM) whose 50 evaluation rows cannot see
    /// every direction, so every pixel needs eigenvectors. Feature 0 fires only on the
    /// last 5 rows, with φ = e₀ and φ' = `next0`·e₀: at m = 0, e₀ is an exact
    /// eigenvector of Â with λ = (5/300)(0.99·next0 − 1), yet the evaluation rows never
    /// see it. Elsewhere φ' is `next_scale` times independent noise, plus, with
    /// `rotate`, φ with the feature pairs (1, 2), (3, 4), … up to k/2 rotated, so that
    /// the leading visible eigenvalues are complex at some pixels and real at others.
    fn hidden_mode_problem(next0: f64, rotate: bool, next_scale: f64) -> Problem {
        let (n, k, ne) = (300, 80, 50);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let rare = n - 5;
        let mut phi = Mat::from_fn(n, k, |_, _| rng.random_range(-1.0..1.0));
        let mut next_phi = Mat::from_fn(n, k, |_, _| next_scale * rng.random_range(-1.0..1.0));
        for i in 0..n {
            for j in 0..k {
                let on = if j == 0 { i >= rare } else { i < rare };
                if !on {
                    phi[(i, j)] = 0.0;
                    next_phi[(i, j)] = 0.0;
                } else if j == 0 {
                    phi[(i, j)] = 1.0;
                    next_phi[(i, j)] = next0;
                }
            }
        }
        if rotate {
            let (cs, sn) = (0.3f64.cos(), 0.3f64.sin());
            for i in 0..rare {
                for j in (1..k / 2).step_by(2) {
                    let (p, q) = (phi[(i, j)], phi[(i, j + 1)]);
                    next_phi[(i, j)] += cs * p - sn * q;
                    next_phi[(i, j + 1)] += sn * p + cs * q;
                }
            }
        }
        let rows = Rows {
            weights: vec![1.0 / n as f64; n],
            phi,
            next_phi,
            reward: vec![0.0; n],
        };
        let moments = Moments::from_rows(&rows, Par::Seq);
        let eval = rows.phi.as_ref().subrows(0, ne).to_owned();
        let theta0 = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
        Problem::from_moments("hidden-mode", 0.99, moments, eval, theta0).unwrap()
    }

    /// A random buffer problem whose evaluation rows hold `constant` of its columns
    /// fixed (values 1, 1.5, …); the buffer rows stay random.
    fn eval_constant_problem(constant: usize) -> Problem {
        let (n, k, ne) = (200, 20, 60);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let rows = Rows {
            weights: vec![1.0 / n as f64; n],
            phi: Mat::from_fn(n, k, |_, _| rng.random_range(-1.0..1.0)),
            next_phi: Mat::from_fn(n, k, |_, _| rng.random_range(-1.0..1.0)),
            reward: (0..n).map(|_| rng.random_range(-1.0..1.0)).collect(),
        };
        let moments = Moments::from_rows(&rows, Par::Seq);
        let mut eval = Mat::from_fn(ne, k, |_, _| rng.random_range(-1.0..1.0));
        for c in 0..constant {
            let j = 3 + 4 * c;
            for i in 0..ne {
                eval[(i, j)] = 1.0 + 0.5 * c as f64;
            }
        }
        let theta0 = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
        Problem::from_moments("eval-constant", 0.9, moments, eval, theta0).unwrap()
    }

    /// Two columns constant over the evaluation rows make the Gram matrix singular at
    /// every m (so no eigenvalue may be taken as visible by default); one does not, and
    /// then the Cholesky bound decides as before.
    #[test]
    fn two_eval_constant_features_leave_a_direction_unseen() {
        let two = eval_constant_problem(2);
        let one = eval_constant_problem(1);
        for (alpha, beta) in [(0.0, 0.0), (0.5, 0.5), (1.3, -0.4)] {
            let m = two.moments.mixture(alpha, beta);
            let vis = visibility(&two, &m);
            assert!(!vis.eigenvalues_suffice);
            let g = vis.gram.expect("buffer problems keep the Gram matrix");
            let trace: f64 = (0..g.nrows()).map(|i| g[(i, i)]).sum();
            let lam = g.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
            let min = lam.iter().copied().fold(f64::INFINITY, f64::min);
            assert!(
                min.abs() <= 1e-12 * trace,
                "λ_min {min} against tr G {trace}"
            );
            let m = one.moments.mixture(alpha, beta);
            let vis = visibility(&one, &m);
            let g = vis.gram.as_ref().unwrap();
            let lam = g.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
            let min = lam.iter().copied().fold(f64::INFINITY, f64::min);
            assert!(
                min > 1e-6,
                "one constant column keeps G definite: λ_min {min}"
            );
            assert!(vis.eigenvalues_suffice);
        }
    }

    const PIXELS: [(f64, f64); 6] = [
        (0.0, 0.0),
        (0.5, 0.5),
        (1.0, 0.0),
        (-0.7, 1.3),
        (1.6, -0.4),
        (2.0, 2.0),
    ];

    /// At each pixel: `rates` equals the rule applied to every eigenvector of `eigen()`,
    /// and the targeted path answered itself (no fallback). Returns (rate, raw) per pixel.
    fn assert_targeted_matches_every_eigenvector(p: &Problem, eta: f64) -> Vec<(f64, f64)> {
        PIXELS
            .iter()
            .map(|&(a, b)| {
                let m = p.moments.mixture(a, b);
                let vis = visibility(p, &m);
                assert!(!vis.eigenvalues_suffice, "({a},{b}): 50 rows, 80 features");
                let sys = System::new(p, &m, eta, true);
                let (rate, raw) = sys.rates(eta, false, &vis).unwrap();
                let evd = sys.k_mat().eigen().unwrap();
                let visible = sys.visible_eigenvectors(evd.U(), vis.gram.as_ref());
                let zero = ZERO_TOL * sys.k_norm().max(1.0);
                let (mut want, mut want_raw) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
                for (c, &seen) in visible.iter().enumerate() {
                    let lam = evd.S()[c];
                    let lr = ln_growth(eta, lam.re, lam.im);
                    want_raw = want_raw.max(lr);
                    if seen && lam.re.hypot(lam.im) > zero {
                        want = want.max(lr);
                    }
                }
                let tol = 1e-13 * want.abs().max(1e-3);
                assert!((rate - want).abs() <= tol, "({a},{b}): {rate} vs {want}");
                assert!(
                    (raw - want_raw).abs() <= 1e-13,
                    "({a},{b}): {raw} vs {want_raw}"
                );
                let values = eigenvalues_large(sys.k_mat().as_ref()).unwrap();
                let got = sys.targeted_rate(eta, &values, zero, &vis);
                assert_eq!(
                    got.map(|r| (r - want).abs() <= tol),
                    Some(true),
                    "({a},{b}): the targeted path fell back or differs"
                );
                (rate, raw)
            })
            .collect()
    }

    /// Eigenvalues plus targeted eigenvectors give the same rate as testing every
    /// eigenvector, with real and complex leading candidates; at m = 0 the growing e₀
    /// mode is invisible and both skip it.
    #[test]
    fn targeted_rate_equals_every_eigenvector() {
        let eta = 1e-2;
        let p = hidden_mode_problem(3.0, true, 0.5);
        let got = assert_targeted_matches_every_eigenvector(&p, eta);
        let (rate0, raw0) = got[0];
        let lam0 = (0.99 * 3.0 - 1.0) * 5.0 / 300.0;
        assert!((raw0 - ln_growth(eta, lam0, 0.0)).abs() < 1e-12, "{raw0}");
        assert!(
            rate0 < raw0 - 1e-5,
            "{rate0} vs raw {raw0}: e₀ must not set the rate"
        );
    }

    /// A leading eigenvalue that may be a perturbed zero (ZERO_TOL·s < |λ| ≤ AMBIGUOUS·s,
    /// here λ = 10⁻⁹ of e₀ with every visible mode decaying): the targeted path follows
    /// the same rule at every pixel. At m = 0 it leads, is invisible, and the rate is
    /// negative.
    #[test]
    fn targeted_rate_with_a_near_zero_leading_eigenvalue() {
        let eta = 1e-2;
        let p = hidden_mode_problem((1.0 + 6e-8) / 0.99, false, 0.3);
        let got = assert_targeted_matches_every_eigenvector(&p, eta);
        let lam0 = 1e-9;
        assert!(ZERO_TOL < lam0 && lam0 < AMBIGUOUS);
        assert!(got[0].0 < 0.0, "m = 0: {:?}", got[0]);
        // The near-zero e₀ eigenvalue leads (it sets the raw radius) but is skipped.
        assert!(
            (got[0].1 - eta * lam0).abs() < 1e-13,
            "m = 0 raw: {:?}",
            got[0]
        );
    }
}
