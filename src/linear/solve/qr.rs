//! Eigenvalues of small dense real matrices, without allocation-heavy generality.
//!
//! A grid pixel needs the spectrum of an r × r matrix with r ≈ 7–65, tens of thousands
//! of times. faer's `eigenvalues()` is built for large blocked problems and spends most
//! of its time on set-up at these sizes, so pixels use this classic unblocked path:
//! Householder reduction to upper Hessenberg form, then Francis double-shift QR
//! iterations with deflation (Golub & Van Loan, *Matrix Computations*, §7.4–7.5),
//! eigenvalues only. It agrees with faer to rounding (tested below).
//!
//! The QR's bookkeeping ([`QrState::next_step`]: deflation, shifts, the start of each
//! step) is written once over [`Entries`]; the lane path runs it per lane on its
//! batch of matrices and chases the bulges of all lanes in lockstep, so both paths
//! find the same eigenvalues bit for bit.

/// Eigenvalues (re, im) of the row-major n × n matrix `a` (n ≤ [`MAX`]); `a` is
/// overwritten. Returns `None` if the QR iteration does not converge (60 sweeps per
/// eigenvalue).
pub(super) fn eigenvalues(a: &mut [f64], n: usize, out: &mut Vec<(f64, f64)>) -> Option<()> {
    assert_eq!(a.len(), n * n, "eigenvalues: a must be n × n");
    out.clear();
    hessenberg(a, n);
    hessenberg_qr(a, n, out)
}

#[inline]
fn at(a: &[f64], n: usize, i: usize, j: usize) -> f64 {
    a[i * n + j]
}

/// In-place similarity reduction to upper Hessenberg form by Householder reflections:
/// for each column k, P = I − 2vvᵀ/(vᵀv) zeroes a[k+2.., k]; A ← P A P.
fn hessenberg(a: &mut [f64], n: usize) {
    let mut buf = [0.0; 128];
    let mut heap = Vec::new();
    let (v, w) = if 2 * n <= buf.len() {
        buf[..2 * n].split_at_mut(n)
    } else {
        heap.resize(2 * n, 0.0);
        heap.split_at_mut(n)
    };
    for k in 0..n.saturating_sub(2) {
        let norm: f64 = (k + 1..n)
            .map(|i| at(a, n, i, k).powi(2))
            .sum::<f64>()
            .sqrt();
        if norm == 0.0 {
            continue;
        }
        let x0 = at(a, n, k + 1, k);
        let alpha = if x0 >= 0.0 { -norm } else { norm };
        for (i, vi) in v.iter_mut().enumerate() {
            *vi = if i <= k { 0.0 } else { at(a, n, i, k) };
        }
        v[k + 1] -= alpha;
        let vtv: f64 = v[k + 1..].iter().map(|x| x * x).sum();
        if vtv == 0.0 {
            continue;
        }
        let beta = 2.0 / vtv;
        // A ← (I − β v vᵀ) A: w = β vᵀA accumulated row by row (contiguous, the same
        // summation order over i as a column-wise dot), then A −= v wᵀ.
        w.iter_mut().for_each(|x| *x = 0.0);
        for i in k + 1..n {
            let vi = v[i];
            for (wj, aij) in w.iter_mut().zip(&a[i * n..(i + 1) * n]) {
                *wj += vi * aij;
            }
        }
        w.iter_mut().for_each(|x| *x *= beta);
        for i in k + 1..n {
            let vi = v[i];
            for (aij, wj) in a[i * n..(i + 1) * n].iter_mut().zip(w.iter()) {
                *aij -= wj * vi;
            }
        }
        // A ← A (I − β v vᵀ)
        for i in 0..n {
            let row = &mut a[i * n..(i + 1) * n];
            let s: f64 = (k + 1..n).map(|j| row[j] * v[j]).sum();
            let s = beta * s;
            for j in k + 1..n {
                row[j] -= s * v[j];
            }
        }
        for i in k + 2..n {
            a[i * n + k] = 0.0;
        }
    }
}

/// Entries of one upper Hessenberg matrix, as the QR bookkeeping reads and writes them:
/// a flat row-major matrix here, one lane of a batch of matrices in the lane path.
pub(super) trait Entries {
    fn at(&self, i: usize, j: usize) -> f64;
    fn set(&mut self, i: usize, j: usize, v: f64);
}

/// A flat row-major n × n matrix.
struct Flat<'a> {
    a: &'a mut [f64],
    n: usize,
}

impl Entries for Flat<'_> {
    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f64 {
        self.a[i * self.n + j]
    }
    #[inline(always)]
    fn set(&mut self, i: usize, j: usize, v: f64) {
        self.a[i * self.n + j] = v;
    }
}

/// Where the next double-shift step runs (rows and columns `lo..=nu` of the active
/// block, the bulge starting at row `m`) and the first column (p, q, r) of its shift
/// polynomial.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Step {
    pub lo: usize,
    pub m: usize,
    pub nu: usize,
    pub p: f64,
    pub q: f64,
    pub r: f64,
}

/// One matrix's Francis QR between double-shift steps: the eigenvalues found so far
/// and where the iteration stands.
#[derive(Clone, Copy, Debug)]
pub(super) struct QrState<const N: usize> {
    /// Eigenvalues found, `values[..count]`, in the order they deflate.
    pub values: [(f64, f64); N],
    pub count: usize,
    /// The QR did not converge (60 sweeps without a deflation).
    pub failed: bool,
    /// Σ |hᵢⱼ| over the Hessenberg band, the deflation test's scale where the
    /// neighbouring diagonal entries are both 0.
    anorm: f64,
    /// Last row of the active block (−1: done).
    nn: isize,
    /// Sweeps since the last deflation.
    its: u32,
    /// Accumulated exceptional shifts.
    t: f64,
}

impl<const N: usize> QrState<N> {
    /// The start of the QR of an n × n upper Hessenberg matrix (n ≤ N).
    pub(super) fn new(h: &impl Entries, n: usize) -> Self {
        assert!(n <= N, "QrState: n = {n} > {N}");
        // Σ in the order of a row-wise `.sum()` (from the same initial value).
        let mut anorm = super::arith::sum_init();
        for i in 0..n {
            for j in i.saturating_sub(1)..n {
                anorm += h.at(i, j).abs();
            }
        }
        QrState {
            values: [(0.0, 0.0); N],
            count: 0,
            failed: false,
            anorm,
            nn: n as isize - 1,
            its: 0,
            t: 0.0,
        }
    }

    fn push(&mut self, v: (f64, f64)) {
        self.values[self.count] = v;
        self.count += 1;
    }

    /// Deflate what has converged (recording its eigenvalues: 1 × 1 blocks, and 2 × 2
    /// blocks in closed form), then set up the next double-shift step: exceptional
    /// shifts after 10, 20 and 40 sweeps to break cycles, and the bulge's start at two
    /// consecutive small subdiagonal entries. None: every eigenvalue is found (or the
    /// QR failed). The caller chases the bulge of the returned step before calling again.
    #[inline(always)]
    pub(super) fn next_step(&mut self, h: &mut impl Entries) -> Option<Step> {
        let eps = f64::EPSILON;
        while self.nn >= 0 && !self.failed {
            let nu = self.nn as usize;
            // The top of the unreduced block ending at nu.
            let mut lo = nu;
            while lo >= 1 {
                let mut s = h.at(lo - 1, lo - 1).abs() + h.at(lo, lo).abs();
                if s == 0.0 {
                    s = self.anorm;
                }
                if h.at(lo, lo - 1).abs() <= eps * s {
                    h.set(lo, lo - 1, 0.0);
                    break;
                }
                lo -= 1;
            }
            let mut x = h.at(nu, nu);
            if lo == nu {
                self.push((x + self.t, 0.0));
                self.nn -= 1;
                self.its = 0;
                continue;
            }
            let mut y = h.at(nu - 1, nu - 1);
            let mut w = h.at(nu, nu - 1) * h.at(nu - 1, nu);
            if lo == nu - 1 {
                // A 2 × 2 block: its eigenvalues in closed form.
                let p = 0.5 * (y - x);
                let q = p * p + w;
                let z = q.abs().sqrt();
                x += self.t;
                if q >= 0.0 {
                    let z = p + z.copysign(p);
                    let e1 = x + z;
                    let e2 = if z != 0.0 { x - w / z } else { e1 };
                    self.push((e1, 0.0));
                    self.push((e2, 0.0));
                } else {
                    self.push((x + p, z));
                    self.push((x + p, -z));
                }
                self.nn -= 2;
                self.its = 0;
                continue;
            }
            if self.its == 60 {
                self.failed = true;
                return None;
            }
            if self.its == 10 || self.its == 20 || self.its == 40 {
                // Exceptional shift to break cycles.
                self.t += x;
                for i in 0..=nu {
                    h.set(i, i, h.at(i, i) - x);
                }
                let s = h.at(nu, nu - 1).abs() + h.at(nu - 1, nu - 2).abs();
                x = 0.75 * s;
                y = x;
                w = -0.4375 * s * s;
            }
            self.its += 1;
            // Look for two consecutive small subdiagonal elements; form the first
            // column (p, q, r) of the double-shift polynomial there.
            let (mut p, mut q, mut r);
            let mut m = nu - 2;
            loop {
                let z = h.at(m, m);
                let rr = x - z;
                let ss = y - z;
                p = (rr * ss - w) / h.at(m + 1, m) + h.at(m, m + 1);
                q = h.at(m + 1, m + 1) - z - rr - ss;
                r = h.at(m + 2, m + 1);
                let s = p.abs() + q.abs() + r.abs();
                p /= s;
                q /= s;
                r /= s;
                if m == lo {
                    break;
                }
                let u = h.at(m, m - 1).abs() * (q.abs() + r.abs());
                let v = p.abs() * (h.at(m - 1, m - 1).abs() + z.abs() + h.at(m + 1, m + 1).abs());
                if u <= eps * v {
                    break;
                }
                m -= 1;
            }
            for i in m + 2..=nu {
                h.set(i, i - 2, 0.0);
                if i != m + 2 {
                    h.set(i, i - 3, 0.0);
                }
            }
            return Some(Step { lo, m, nu, p, q, r });
        }
        None
    }
}

/// Francis double-shift QR on an upper Hessenberg matrix (eigenvalues only).
fn hessenberg_qr(h: &mut [f64], n: usize, out: &mut Vec<(f64, f64)>) -> Option<()> {
    let mut st = QrState::<MAX>::new(&Flat { a: h, n }, n);
    while let Some(step) = st.next_step(&mut Flat { a: h, n }) {
        chase(h, n, step);
    }
    out.extend_from_slice(&st.values[..st.count]);
    (!st.failed).then_some(())
}

/// Largest matrix of [`eigenvalues`] (the scalar path calls it up to 64 × 64).
pub(super) const MAX: usize = 64;

/// The double QR step on rows lo..=nu, chasing the bulge from row m down.
fn chase(
    h: &mut [f64],
    n: usize,
    Step {
        lo,
        m,
        nu,
        mut p,
        mut q,
        mut r,
    }: Step,
) {
    let idx = |i: usize, j: usize| i * n + j;
    let mut x = 0.0;
    let mut k = m;
    while k < nu {
        if k != m {
            p = h[idx(k, k - 1)];
            q = h[idx(k + 1, k - 1)];
            r = if k != nu - 1 {
                h[idx(k + 2, k - 1)]
            } else {
                0.0
            };
            x = p.abs() + q.abs() + r.abs();
            if x != 0.0 {
                // Scaling by a reciprocal (one division, not three): p, q, r
                // only fix the reflector's direction.
                let ix = 1.0 / x;
                p *= ix;
                q *= ix;
                r *= ix;
            }
        }
        let s = (p * p + q * q + r * r).sqrt().copysign(p);
        if s != 0.0 {
            if k == m {
                if lo != m {
                    h[idx(k, k - 1)] = -h[idx(k, k - 1)];
                }
            } else {
                h[idx(k, k - 1)] = -s * x;
            }
            p += s;
            let (is, ip) = (1.0 / s, 1.0 / p);
            x = p * is;
            let y = q * is;
            let z = r * is;
            q *= ip;
            r *= ip;
            for j in k..=nu {
                let mut pp = h[idx(k, j)] + q * h[idx(k + 1, j)];
                if k != nu - 1 {
                    pp += r * h[idx(k + 2, j)];
                    h[idx(k + 2, j)] -= pp * z;
                }
                h[idx(k + 1, j)] -= pp * y;
                h[idx(k, j)] -= pp * x;
            }
            let mmin = if nu < k + 3 { nu } else { k + 3 };
            for i in lo..=mmin {
                let mut pp = x * h[idx(i, k)] + y * h[idx(i, k + 1)];
                if k != nu - 1 {
                    pp += z * h[idx(i, k + 2)];
                    h[idx(i, k + 2)] -= pp * r;
                }
                h[idx(i, k + 1)] -= pp * q;
                h[idx(i, k)] -= pp;
            }
        }
        k += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn sorted(mut v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        v
    }

    /// Agrees with faer's general eigensolver, sizes 1..=40, random and structured.
    #[test]
    fn matches_faer_on_random_matrices() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for n in 1..=40usize {
            for trial in 0..3 {
                let a: Vec<f64> = (0..n * n)
                    .map(|i| {
                        // trial 2: a matrix with repeated structure (block of equal rows).
                        if trial == 2 && (i / n) % 3 == 0 {
                            ((i % n) as f64).cos()
                        } else {
                            rng.random_range(-1.0..1.0)
                        }
                    })
                    .collect();
                let m = faer::Mat::from_fn(n, n, |i, j| a[i * n + j]);
                let want = sorted(
                    m.eigenvalues()
                        .unwrap()
                        .iter()
                        .map(|z| (z.re, z.im))
                        .collect(),
                );
                let mut got = Vec::new();
                eigenvalues(&mut a.clone(), n, &mut got).expect("converges");
                let got = sorted(got);
                let scale = m.norm_l2().max(1.0);
                // Match each faer eigenvalue to the nearest of ours.
                for w in &want {
                    let d = got
                        .iter()
                        .map(|g| (g.0 - w.0).hypot(g.1 - w.1))
                        .fold(f64::INFINITY, f64::min);
                    // Repeated eigenvalues are only accurate to about √ε.
                    assert!(
                        d < 1e-6 * scale,
                        "n = {n}, trial {trial}: {w:?} not found in {got:?}"
                    );
                }
                let tr: f64 = (0..n).map(|i| a[i * n + i]).sum();
                let sum: f64 = got.iter().map(|g| g.0).sum();
                assert!(
                    (tr - sum).abs() < 1e-10 * scale * n as f64,
                    "trace {tr} vs Σλ {sum}"
                );
            }
        }
    }

    #[test]
    fn baird_spectrum() {
        let p = crate::linear::baird::problem();
        let (a, _) = p.moments.recentered(p.gamma, &[0.0; 8]);
        let mut flat: Vec<f64> = (0..64).map(|i| a[(i / 8, i % 8)]).collect();
        let mut ev = Vec::new();
        eigenvalues(&mut flat, 8, &mut ev).unwrap();
        let mut re: Vec<f64> = ev.iter().map(|e| e.0).collect();
        re.sort_by(f64::total_cmp);
        assert!(
            (re[7] - 0.23925).abs() < 5e-5 && (re[6] - 0.02218).abs() < 5e-5,
            "{re:?}"
        );
        assert!(re[..5].iter().all(|v| (v + 0.5714).abs() < 5e-5), "{re:?}");
    }
}
