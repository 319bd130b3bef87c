//! A lean entry point for sweeps over many small problems (the stress sweeps): the same
//! growth rate and verdict as [`super::growth_rate`], from eigenvalues only.
//!
//! [`super::growth_rate`] builds the pixel's system K (Â in the full form, D G Φ̂ᵀ in the
//! rank-n form, see `solve.rs`), takes its eigen-decomposition and keeps the largest
//! ln|1 + ηλ| over eigenvalues λ that are not zero (|λ| > ZERO_TOL·max(1, ‖K‖_F)) and
//! whose eigenvectors predictions can see. In exact arithmetic every eigenvector with
//! λ ≠ 0 is visible: in the full form Âv = Φ̂ᵀDGv, so v = Φ̂ᵀ(DGv)/λ lies in range(Φ̂ᵀ),
//! which meets null(Φ̂) only in 0; in the rank-n form Φ̂ᵀc = 0 gives Kc = 0. The visibility
//! test therefore only guards against eigenvalues that are zero up to rounding
//! (a defective zero eigenvalue is computed as ≈ √ε‖K‖, above ZERO_TOL). So:
//!
//! * eigenvalues only, by Hessenberg reduction and Francis double-shift QR on a reused
//!   buffer (no allocation per call; faer's general `eigen` costs ≈ 40 µs on 7×7);
//! * every eigenvalue with ZERO_TOL·s < |λ| ≤ [`AMBIGUOUS`]·s (s = max(1, ‖K‖_F)), where
//!   rounding could have made a zero look non-zero, and any QR failure, hands the point
//!   to [`super::growth_rate`] itself, which decides with eigenvectors.
//!
//! `tests` check the rate against [`super::growth_rate`] on random problems of every shape.
use super::{
    solve::{verdict_of, SolveSettings, Verdict, ZERO_TOL},
    Problem,
};

/// Eigenvalues with |λ| ≤ AMBIGUOUS·max(1, ‖K‖_F) (and above the zero tolerance) are
/// decided by the full eigen-decomposition in [`super::growth_rate`].
pub const AMBIGUOUS: f64 = 1e-6;

/// Buffers reused across calls (one per worker thread).
#[derive(Default, Debug)]
pub struct RateWorkspace {
    k: Vec<f64>,
    phi_hat: Vec<f64>,
    g: Vec<f64>,
    m: Vec<f64>,
    wr: Vec<f64>,
    wi: Vec<f64>,
    /// How many points were handed to the full decomposition (for diagnostics).
    pub fallbacks: u64,
}

/// The growth rate of `problem` at (α, β): (rate, raw_rate, verdict), equal (to rounding)
/// to [`super::growth_rate`].
pub fn growth_rate_fast(
    problem: &Problem,
    alpha: f64,
    beta: f64,
    settings: &SolveSettings,
    ws: &mut RateWorkspace,
) -> (f64, f64, Verdict) {
    let eta = settings.eta;
    let k = problem.k();
    let mom = &problem.moments;
    ws.m.clear();
    ws.m.extend(mom.mu.iter().zip(&mom.mu_next).map(|(a, b)| alpha * a + beta * b));
    let gamma = problem.gamma;
    // Build K (r × r, row-major) exactly as `solve.rs` does.
    let (r, hidden_ones) = match &problem.rows {
        Some(rows) if rows.phi.nrows() < k => {
            let n = rows.phi.nrows();
            ws.phi_hat.resize(n * k, 0.0);
            ws.g.resize(n * k, 0.0);
            for i in 0..n {
                for j in 0..k {
                    let ph = rows.phi[(i, j)] - ws.m[j];
                    ws.phi_hat[i * k + j] = ph;
                    ws.g[i * k + j] = gamma * (rows.next_phi[(i, j)] - ws.m[j]) - ph;
                }
            }
            ws.k.resize(n * n, 0.0);
            for i in 0..n {
                let d = rows.weights[i];
                let gi = &ws.g[i * k..(i + 1) * k];
                for j in 0..n {
                    let pj = &ws.phi_hat[j * k..(j + 1) * k];
                    let dot: f64 = gi.iter().zip(pj).map(|(a, b)| a * b).sum();
                    ws.k[i * n + j] = d * dot;
                }
            }
            (n, true)
        }
        _ => {
            let (mu, mun, m) = (&mom.mu, &mom.mu_next, &ws.m);
            ws.k.resize(k * k, 0.0);
            for i in 0..k {
                for j in 0..k {
                    let mm = m[i] * m[j];
                    let x = mom.x[(i, j)] - mu[i] * m[j] - m[i] * mun[j] + mm;
                    let c = mom.c[(i, j)] - mu[i] * m[j] - m[i] * mu[j] + mm;
                    ws.k[i * k + j] = gamma * x - c;
                }
            }
            (k, false)
        }
    };
    let scale = ws.k.iter().map(|v| v * v).sum::<f64>().sqrt().max(1.0);
    let (zero, ambiguous) = (ZERO_TOL * scale, AMBIGUOUS * scale);
    ws.wr.resize(r, 0.0);
    ws.wi.resize(r, 0.0);
    if !ws.k.iter().all(|v| v.is_finite()) || hqr_eigenvalues(&mut ws.k, r, &mut ws.wr, &mut ws.wi).is_err() {
        ws.fallbacks += 1;
        return super::growth_rate(problem, alpha, beta, settings);
    }
    let ln_abs = |re: f64, im: f64| 0.5 * (2.0 * eta * re + eta * eta * (re * re + im * im)).ln_1p();
    let mut rate = f64::NEG_INFINITY;
    let mut raw = if hidden_ones { 0.0 } else { f64::NEG_INFINITY };
    for c in 0..r {
        let (re, im) = (ws.wr[c], ws.wi[c]);
        let lr = ln_abs(re, im);
        raw = raw.max(lr);
        let size = re.hypot(im);
        if size <= zero {
            continue;
        }
        if size <= ambiguous {
            ws.fallbacks += 1;
            return super::growth_rate(problem, alpha, beta, settings);
        }
        rate = rate.max(lr);
    }
    if rate == f64::NEG_INFINITY {
        rate = 0.0;
    }
    (rate, raw, verdict_of(rate, settings.marginal_tol))
}

/// Eigenvalues (wr + i·wi) of the n × n row-major matrix `a` (destroyed): reduction to
/// upper Hessenberg form by stabilized elementary similarity transforms, then the
/// Francis double-shift QR iteration with deflation (EISPACK `elmhes` + `hqr`, in the
/// form of Numerical Recipes §11.5–11.6). Err when an eigenvalue needs > 30 iterations.
pub fn hqr_eigenvalues(a: &mut [f64], n: usize, wr: &mut [f64], wi: &mut [f64]) -> Result<(), ()> {
    assert_eq!(a.len(), n * n, "hqr_eigenvalues: a is not n × n");
    assert!(wr.len() >= n && wi.len() >= n, "hqr_eigenvalues: output too short");
    if n == 0 {
        return Ok(());
    }
    // --- Hessenberg reduction (0-based). ---
    for m in 1..n.saturating_sub(1) {
        let mut x = 0.0f64;
        let mut piv = m;
        for j in m..n {
            if a[j * n + m - 1].abs() > x.abs() {
                x = a[j * n + m - 1];
                piv = j;
            }
        }
        if piv != m {
            for j in (m - 1)..n {
                a.swap(piv * n + j, m * n + j);
            }
            for j in 0..n {
                a.swap(j * n + piv, j * n + m);
            }
        }
        if x != 0.0 {
            for i in (m + 1)..n {
                let mut y = a[i * n + m - 1];
                if y != 0.0 {
                    y /= x;
                    a[i * n + m - 1] = y;
                    for j in m..n {
                        a[i * n + j] -= y * a[m * n + j];
                    }
                    for j in 0..n {
                        a[j * n + m] += y * a[j * n + i];
                    }
                }
            }
        }
    }
    // The multipliers below the subdiagonal are not part of the Hessenberg matrix.
    for i in 2..n {
        for j in 0..i - 1 {
            a[i * n + j] = 0.0;
        }
    }
    // --- QR iteration, 1-based indices as in the reference. ---
    let idx = |i: usize, j: usize| (i - 1) * n + (j - 1);
    let sign = |a: f64, b: f64| if b >= 0.0 { a.abs() } else { -a.abs() };
    let mut anorm = 0.0;
    for i in 1..=n {
        for j in i.saturating_sub(1).max(1)..=n {
            anorm += a[idx(i, j)].abs();
        }
    }
    let mut nn = n;
    let mut t = 0.0;
    while nn >= 1 {
        let mut its = 0;
        loop {
            let mut l = nn;
            while l >= 2 {
                let mut s = a[idx(l - 1, l - 1)].abs() + a[idx(l, l)].abs();
                if s == 0.0 {
                    s = anorm;
                }
                if a[idx(l, l - 1)].abs() + s == s {
                    a[idx(l, l - 1)] = 0.0;
                    break;
                }
                l -= 1;
            }
            let mut x = a[idx(nn, nn)];
            if l == nn {
                wr[nn - 1] = x + t;
                wi[nn - 1] = 0.0;
                nn -= 1;
            } else {
                let mut y = a[idx(nn - 1, nn - 1)];
                let mut w = a[idx(nn, nn - 1)] * a[idx(nn - 1, nn)];
                if l == nn - 1 {
                    let p = 0.5 * (y - x);
                    let q = p * p + w;
                    let mut z = q.abs().sqrt();
                    x += t;
                    if q >= 0.0 {
                        z = p + sign(z, p);
                        wr[nn - 2] = x + z;
                        wr[nn - 1] = x + z;
                        if z != 0.0 {
                            wr[nn - 1] = x - w / z;
                        }
                        wi[nn - 2] = 0.0;
                        wi[nn - 1] = 0.0;
                    } else {
                        wr[nn - 2] = x + p;
                        wr[nn - 1] = x + p;
                        wi[nn - 2] = -z;
                        wi[nn - 1] = z;
                    }
                    nn -= 2;
                } else {
                    if its == 30 {
                        return Err(());
                    }
                    if its == 10 || its == 20 {
                        // Exceptional shift.
                        t += x;
                        for i in 1..=nn {
                            a[idx(i, i)] -= x;
                        }
                        let s = a[idx(nn, nn - 1)].abs() + a[idx(nn - 1, nn - 2)].abs();
                        x = 0.75 * s;
                        y = x;
                        w = -0.4375 * s * s;
                    }
                    its += 1;
                    let (mut p, mut q, mut r, mut z);
                    let mut m = nn - 2;
                    loop {
                        z = a[idx(m, m)];
                        r = x - z;
                        let s0 = y - z;
                        p = (r * s0 - w) / a[idx(m + 1, m)] + a[idx(m, m + 1)];
                        q = a[idx(m + 1, m + 1)] - z - r - s0;
                        r = a[idx(m + 2, m + 1)];
                        let s = p.abs() + q.abs() + r.abs();
                        p /= s;
                        q /= s;
                        r /= s;
                        if m == l {
                            break;
                        }
                        let u = a[idx(m, m - 1)].abs() * (q.abs() + r.abs());
                        let v = p.abs() * (a[idx(m - 1, m - 1)].abs() + z.abs() + a[idx(m + 1, m + 1)].abs());
                        if u + v == v {
                            break;
                        }
                        m -= 1;
                    }
                    for i in (m + 2)..=nn {
                        a[idx(i, i - 2)] = 0.0;
                        if i != m + 2 {
                            a[idx(i, i - 3)] = 0.0;
                        }
                    }
                    let mut kk = m;
                    while kk < nn {
                        if kk != m {
                            p = a[idx(kk, kk - 1)];
                            q = a[idx(kk + 1, kk - 1)];
                            r = 0.0;
                            if kk != nn - 1 {
                                r = a[idx(kk + 2, kk - 1)];
                            }
                            x = p.abs() + q.abs() + r.abs();
                            if x != 0.0 {
                                p /= x;
                                q /= x;
                                r /= x;
                            }
                        }
                        let s = sign((p * p + q * q + r * r).sqrt(), p);
                        if s != 0.0 {
                            if kk == m {
                                if l != m {
                                    a[idx(kk, kk - 1)] = -a[idx(kk, kk - 1)];
                                }
                            } else {
                                a[idx(kk, kk - 1)] = -s * x;
                            }
                            p += s;
                            x = p / s;
                            y = q / s;
                            z = r / s;
                            q /= p;
                            r /= p;
                            for j in kk..=nn {
                                p = a[idx(kk, j)] + q * a[idx(kk + 1, j)];
                                if kk != nn - 1 {
                                    p += r * a[idx(kk + 2, j)];
                                    a[idx(kk + 2, j)] -= p * z;
                                }
                                a[idx(kk + 1, j)] -= p * y;
                                a[idx(kk, j)] -= p * x;
                            }
                            let mmin = if nn < kk + 3 { nn } else { kk + 3 };
                            for i in l..=mmin {
                                p = x * a[idx(i, kk)] + y * a[idx(i, kk + 1)];
                                if kk != nn - 1 {
                                    p += z * a[idx(i, kk + 2)];
                                    a[idx(i, kk + 2)] -= p * r;
                                }
                                a[idx(i, kk + 1)] -= p * q;
                                a[idx(i, kk)] -= p;
                            }
                        }
                        kk += 1;
                    }
                }
            }
            if nn < 2 || l + 1 >= nn {
                break;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::{growth_rate, mdp::MdpFile, problem::Rows, random::FeatureDist};
    use faer::Mat;
    use rand::{Rng, SeedableRng};

    fn sorted(mut v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
        v.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap().then(a.1.partial_cmp(&b.1).unwrap()));
        v
    }

    /// The QR eigenvalues match faer's on random, triangular-ish and defective matrices.
    #[test]
    fn hqr_matches_faer_eigenvalues() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for n in [1usize, 2, 3, 5, 7, 8, 13, 30] {
            for trial in 0..20 {
                let m = Mat::from_fn(n, n, |i, j| {
                    let v: f64 = rng.random_range(-1.0..1.0);
                    if trial % 4 == 1 && i > j { 0.0 } else { v }
                });
                let mut a: Vec<f64> = (0..n * n).map(|x| m[(x / n, x % n)]).collect();
                let (mut wr, mut wi) = (vec![0.0; n], vec![0.0; n]);
                hqr_eigenvalues(&mut a, n, &mut wr, &mut wi).unwrap();
                let ours = sorted(wr.into_iter().zip(wi).collect());
                let theirs = sorted(m.eigenvalues().unwrap().into_iter().map(|c| (c.re, c.im)).collect());
                let tol = 1e-9 * (n as f64) * m.norm_l2().max(1.0);
                for (o, t) in ours.iter().zip(&theirs) {
                    assert!((o.0 - t.0).abs() < tol && (o.1 - t.1).abs() < tol, "n={n} trial={trial}: {o:?} vs {t:?}");
                }
            }
        }
    }

    fn random_problem(n: usize, k: usize, seed: u64, dist: FeatureDist) -> Problem {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut simplex = |len: usize| {
            let v: Vec<f64> = (0..len).map(|_| -(1.0 - rng.random::<f64>()).ln()).collect();
            let s: f64 = v.iter().sum();
            v.into_iter().map(|x| x / s).collect::<Vec<_>>()
        };
        let d = simplex(n);
        let p: Vec<Vec<f64>> = (0..n).map(|_| simplex(n)).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + 1000);
        let f = dist.sample(n, k, &mut rng);
        let phi = Mat::from_fn(n, k, |i, j| f[i][j]);
        let next_phi = Mat::from_fn(n, k, |i, j| (0..n).map(|t| p[i][t] * f[t][j]).sum());
        Problem::from_rows("r", 0.99, Rows { weights: d, phi, next_phi, reward: vec![0.0; n] }, vec![1.0; k]).unwrap()
    }

    /// The same rate and verdict as `growth_rate`, on random problems with k < n, k = n,
    /// k > n, on Baird (invisible directions) and at the points where recentering makes
    /// features rank-deficient (α = 1, β = 0).
    #[test]
    fn fast_rate_equals_growth_rate() {
        let settings = SolveSettings::default();
        let mut ws = RateWorkspace::default();
        let mut problems: Vec<Problem> = vec![crate::linear::baird::problem()];
        let mut seed = 0;
        for (n, k) in [(7, 8), (7, 7), (7, 3), (3, 12), (20, 20), (30, 6)] {
            for dist in [FeatureDist::Gaussian, FeatureDist::Uniform, FeatureDist::Relu] {
                for _ in 0..6 {
                    seed += 1;
                    problems.push(random_problem(n, k, seed, dist));
                }
            }
        }
        problems.push(crate::linear::random::random_baird(8, FeatureDist::Relu, 3).to_problem().unwrap());
        let baird_mdp: MdpFile = crate::linear::baird::mdp();
        problems.push(baird_mdp.to_problem().unwrap());
        let points = [(0.0, 0.0), (0.5, 0.5), (0.99, 0.01), (1.0, 0.0), (0.0, 1.0), (0.3, 0.7), (-0.5, 1.5), (2.0, -1.0)];
        for p in &problems {
            for &(a, b) in &points {
                let (r0, raw0, v0) = growth_rate(p, a, b, &settings);
                let (r1, raw1, v1) = growth_rate_fast(p, a, b, &settings, &mut ws);
                let tol = 1e-9 * settings.eta * (1.0 + r0.abs() / settings.eta);
                assert!((r0 - r1).abs() <= tol, "{} at ({a}, {b}): rate {r0} vs fast {r1}", p.name);
                assert!((raw0 - raw1).abs() <= tol, "{} at ({a}, {b}): raw {raw0} vs fast {raw1}", p.name);
                assert_eq!(v0, v1, "{} at ({a}, {b}): verdict (rate {r0} vs {r1})", p.name);
            }
        }
    }
}
