//! Eigenvalues of small dense real matrices, without allocation-heavy generality.
//!
//! A grid pixel needs the spectrum of an r × r matrix with r ≈ 7–65, tens of thousands
//! of times. faer's `eigenvalues()` is built for large blocked problems and spends most
//! of its time on set-up at these sizes, so pixels use this classic unblocked path:
//! Householder reduction to upper Hessenberg form, then Francis double-shift QR
//! iterations with deflation (Golub & Van Loan, *Matrix Computations*, §7.4–7.5),
//! eigenvalues only. It agrees with faer to rounding (tested below).

/// Eigenvalues (re, im) of the row-major n × n matrix `a`; `a` is overwritten.
/// Returns `None` if the QR iteration does not converge (60 sweeps per eigenvalue).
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

/// Francis double-shift QR on an upper Hessenberg matrix (eigenvalues only).
fn hessenberg_qr(h: &mut [f64], n: usize, out: &mut Vec<(f64, f64)>) -> Option<()> {
    let idx = |i: usize, j: usize| i * n + j;
    let anorm: f64 = (0..n)
        .flat_map(|i| (i.saturating_sub(1)..n).map(move |j| (i, j)))
        .map(|(i, j)| h[idx(i, j)].abs())
        .sum();
    let eps = f64::EPSILON;
    let mut nn = n as isize - 1;
    let mut t = 0.0; // accumulated exceptional shifts
    while nn >= 0 {
        let mut its = 0;
        loop {
            let nu = nn as usize;
            // Find l: the top of the unreduced block ending at nn.
            let mut l = nu;
            while l >= 1 {
                let mut s = h[idx(l - 1, l - 1)].abs() + h[idx(l, l)].abs();
                if s == 0.0 {
                    s = anorm;
                }
                if h[idx(l, l - 1)].abs() <= eps * s {
                    h[idx(l, l - 1)] = 0.0;
                    break;
                }
                l -= 1;
            }
            let mut x = h[idx(nu, nu)];
            if l == nu {
                out.push((x + t, 0.0));
                nn -= 1;
                break;
            }
            let mut y = h[idx(nu - 1, nu - 1)];
            let mut w = h[idx(nu, nu - 1)] * h[idx(nu - 1, nu)];
            if l == nu - 1 {
                // A 2 × 2 block: its eigenvalues in closed form.
                let p = 0.5 * (y - x);
                let q = p * p + w;
                let z = q.abs().sqrt();
                x += t;
                if q >= 0.0 {
                    let z = p + z.copysign(p);
                    let e1 = x + z;
                    let e2 = if z != 0.0 { x - w / z } else { e1 };
                    out.push((e1, 0.0));
                    out.push((e2, 0.0));
                } else {
                    out.push((x + p, z));
                    out.push((x + p, -z));
                }
                nn -= 2;
                break;
            }
            if its == 60 {
                return None;
            }
            if its == 10 || its == 20 || its == 40 {
                // Exceptional shift to break cycles.
                t += x;
                for i in 0..=nu {
                    h[idx(i, i)] -= x;
                }
                let s = h[idx(nu, nu - 1)].abs() + h[idx(nu - 1, nu - 2)].abs();
                x = 0.75 * s;
                y = x;
                w = -0.4375 * s * s;
            }
            its += 1;
            // Look for two consecutive small subdiagonal elements; form the first
            // column (p, q, r) of the double-shift polynomial there.
            let (mut p, mut q, mut r);
            let mut m = nu - 2;
            loop {
                let z = h[idx(m, m)];
                let rr = x - z;
                let ss = y - z;
                p = (rr * ss - w) / h[idx(m + 1, m)] + h[idx(m, m + 1)];
                q = h[idx(m + 1, m + 1)] - z - rr - ss;
                r = h[idx(m + 2, m + 1)];
                let s = p.abs() + q.abs() + r.abs();
                p /= s;
                q /= s;
                r /= s;
                if m == l {
                    break;
                }
                let u = h[idx(m, m - 1)].abs() * (q.abs() + r.abs());
                let v =
                    p.abs() * (h[idx(m - 1, m - 1)].abs() + z.abs() + h[idx(m + 1, m + 1)].abs());
                if u <= eps * v {
                    break;
                }
                m -= 1;
            }
            for i in m + 2..=nu {
                h[idx(i, i - 2)] = 0.0;
                if i != m + 2 {
                    h[idx(i, i - 3)] = 0.0;
                }
            }
            // The double QR step on rows l..=nn, chasing the bulge down.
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
                        if l != m {
                            h[idx(k, k - 1)] = -h[idx(k, k - 1)];
                        }
                    } else {
                        h[idx(k, k - 1)] = -s * x;
                    }
                    p += s;
                    let (is, ip) = (1.0 / s, 1.0 / p);
                    x = p * is;
                    y = q * is;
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
                    for i in l..=mmin {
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
    }
    Some(())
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
