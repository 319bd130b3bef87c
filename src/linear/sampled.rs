//! Sampled TD(0) with estimated recentering statistics: the stochastic counterpart of
//! the expected-update phase diagram (docs/method.md, "Sampled TD").
//!
//! Each update draws a minibatch of B rows i ~ d (with their φᵢ, expected next φ'ᵢ and
//! rᵢ), recenters by an estimate m̂ of m = α μ + β μ', and takes the semi-gradient step
//!
//! ```text
//! θ ← θ + η (1/B) Σ_b (r_b + γ φ̃'_bᵀθ − φ̃_bᵀθ) φ̃_b,     φ̃ = φ − m̂,  φ̃' = φ' − m̂
//! ```
//!
//! whose expectation under `exact` recentering is the expected TD(0) update. The
//! estimate m̂ ([`Recenter`]): `exact` (m itself: sampling noise only in the TD step),
//! `batch` (α·mean_B φ + β·mean_B φ' of this minibatch: CrossNorm), `running`
//! (m̄ ← (1 − κ)m̄ + κ m̂_batch, started at the first minibatch's m̂: CrossRenorm's running
//! mean, used in place of m̂) and `stats-batch:N` (m̂ from a separate minibatch of N rows,
//! the TD3 CrossNorm 2048 reading). With fixed features the gradient never flows
//! through m̂, so the two readings of CrossNorm 2048 of the deep half (statistics held
//! or differentiated) are the same update here.
//!
//! A minibatch of B draws from n rows is drawn as its multinomial row counts when
//! n ≤ B (conditional binomials: the same distribution as B categorical draws, in
//! O(n) per update), and as B categorical draws otherwise. Every (pixel, seed) has
//! its own ChaCha8 stream, seeded from (seed, pixel index, seed index): a tile or a
//! shard of seeds gives the same numbers, on any number of threads.
//!
//! After T updates (or when θ has run away), ln V̄ = ln Σₑ wₑ |θᵀ(φₑ − m)| with the
//! exact m (the quantity the expected analysis tracks). A run *diverges* if θ is not
//! finite or ln V̄_T exceeds ln V̄₀ + `threshold` (V̄₀ at θ₀, same m).
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Binomial, Distribution};

use super::Problem;

/// How the recentering mean is estimated at each update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Recenter {
    Exact,
    Batch,
    Running { momentum: f64 },
    StatsBatch { rows: u64 },
}

impl Recenter {
    /// `exact`, `batch`, `running` (with `momentum`) or `stats-batch:N`.
    pub fn parse(s: &str, momentum: f64) -> Result<Recenter, String> {
        let bad = || {
            format!(
                "--recenter {s:?}: expected exact, batch, running or stats-batch:N (N ≥ 1 rows)"
            )
        };
        Ok(match s {
            "exact" => Recenter::Exact,
            "batch" => Recenter::Batch,
            "running" => {
                if !(momentum > 0.0 && momentum <= 1.0) {
                    return Err(format!("--momentum: value {momentum} is outside (0, 1]"));
                }
                Recenter::Running { momentum }
            }
            _ => {
                let n: u64 = s
                    .strip_prefix("stats-batch:")
                    .and_then(|n| n.parse().ok())
                    .filter(|&n| n >= 1)
                    .ok_or_else(bad)?;
                crate::limits::at_most("--recenter stats-batch:N", n, MAX_BATCH)
                    .map_err(|e| e.to_string())?;
                Recenter::StatsBatch { rows: n }
            }
        })
    }

    pub fn name(&self) -> String {
        match self {
            Recenter::Exact => "exact".into(),
            Recenter::Batch => "batch".into(),
            Recenter::Running { .. } => "running".into(),
            Recenter::StatsBatch { rows } => format!("stats-batch:{rows}"),
        }
    }
}

/// The largest minibatch (and statistics batch).
pub const MAX_BATCH: u64 = 1 << 20;

/// The settings of one sampled run (a pixel's seeds share them).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampledSettings {
    pub eta: f64,
    pub iters: u64,
    pub batch: u64,
    pub recenter: Recenter,
    /// ln V̄_T − ln V̄₀ above this is a divergence.
    pub threshold: f64,
}

/// What one (pixel, seed) run gives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampledRun {
    /// ln V̄ at the end (+∞ when θ is not finite).
    pub ln_vbar: f64,
    pub diverged: bool,
    /// Updates taken (fewer than T when θ ran away: ln V̄ past ln V̄₀ + 700).
    pub updates: u64,
}

/// The problem's rows as the sampler uses them: weights, row-major φ, φ', r, and the
/// cumulative weights for categorical draws.
pub struct Sampler<'a> {
    problem: &'a Problem,
    n: usize,
    k: usize,
    phi: Vec<f64>,
    next: Vec<f64>,
    reward: Vec<f64>,
    weights: Vec<f64>,
    cumulative: Vec<f64>,
}

/// The seed of (pixel, seed index) from the run's seed: SplitMix64 of the three.
pub fn stream_seed(seed: u64, pixel: u64, index: u64) -> u64 {
    let mut z = seed
        ^ pixel.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl<'a> Sampler<'a> {
    /// A problem with rows (tabular, or `features --samples` rows); the error names it.
    pub fn new(problem: &'a Problem) -> Result<Sampler<'a>, String> {
        let rows = problem.rows.as_ref().ok_or_else(|| {
            format!(
                "problem {}: sampled TD draws rows, and this problem has only moments (a buffer problem without sampled rows)",
                problem.name
            )
        })?;
        let (n, k) = (rows.phi.nrows(), rows.phi.ncols());
        let flat = |m: &faer::Mat<f64>| -> Vec<f64> {
            (0..n)
                .flat_map(|i| (0..k).map(move |j| (i, j)))
                .map(|(i, j)| m[(i, j)])
                .collect()
        };
        let mut acc = 0.0;
        let cumulative = rows
            .weights
            .iter()
            .map(|w| {
                acc += w;
                acc
            })
            .collect();
        Ok(Sampler {
            problem,
            n,
            k,
            phi: flat(&rows.phi),
            next: flat(&rows.next_phi),
            reward: rows.reward.clone(),
            weights: rows.weights.clone(),
            cumulative,
        })
    }

    /// Row counts of a minibatch of `b` draws, into `counts` (length n).
    fn draw(&self, rng: &mut ChaCha8Rng, b: u64, counts: &mut [u64]) {
        counts.iter_mut().for_each(|c| *c = 0);
        if (self.n as u64) <= b {
            // Multinomial by conditional binomials.
            let (mut left, mut mass) = (b, 1.0f64);
            for i in 0..self.n {
                if left == 0 {
                    break;
                }
                let p = if i + 1 == self.n || mass <= 0.0 {
                    1.0
                } else {
                    (self.weights[i] / mass).clamp(0.0, 1.0)
                };
                let c = if p >= 1.0 {
                    left
                } else {
                    Binomial::new(left, p).expect("p in [0, 1]").sample(rng)
                };
                counts[i] = c;
                left -= c;
                mass -= self.weights[i];
            }
        } else {
            let total = *self.cumulative.last().unwrap_or(&1.0);
            for _ in 0..b {
                let u: f64 = rng.random::<f64>() * total;
                let i = self.cumulative.partition_point(|&c| c <= u).min(self.n - 1);
                counts[i] += 1;
            }
        }
    }

    /// (mean φ, mean φ') of a minibatch's counts.
    fn means(&self, counts: &[u64], b: u64, mean: &mut [f64], mean_next: &mut [f64]) {
        let k = self.k;
        mean.iter_mut().for_each(|v| *v = 0.0);
        mean_next.iter_mut().for_each(|v| *v = 0.0);
        for (i, &c) in counts.iter().enumerate() {
            if c == 0 {
                continue;
            }
            let w = c as f64 / b as f64;
            for j in 0..k {
                mean[j] += w * self.phi[i * k + j];
                mean_next[j] += w * self.next[i * k + j];
            }
        }
    }

    /// ln V̄(θ₀) at (α, β): the start every run's growth is measured from.
    pub fn ln_v0(&self, alpha: f64, beta: f64) -> f64 {
        let m = self.problem.moments.mixture(alpha, beta);
        self.ln_vbar(&self.problem.theta0, &m)
    }

    /// ln V̄ of θ with the exact recentering m.
    fn ln_vbar(&self, theta: &[f64], m: &[f64]) -> f64 {
        let p = self.problem;
        let k = self.k;
        let v: f64 = (0..p.eval_phi.nrows())
            .map(|e| {
                let dot: f64 = (0..k).map(|j| (p.eval_phi[(e, j)] - m[j]) * theta[j]).sum();
                p.eval_weights[e] * dot.abs()
            })
            .sum();
        if !v.is_finite() {
            f64::INFINITY
        } else if v > 0.0 {
            v.ln()
        } else {
            crate::linear::solve::LN_ZERO
        }
    }

    /// One (pixel, seed) run at (α, β) from the stream `stream_seed`. With `trace`, the
    /// row counts of every minibatch (and statistics batch) are appended to it, in order:
    /// what a NumPy replay needs to redo the run.
    pub fn run(
        &self,
        (alpha, beta): (f64, f64),
        s: &SampledSettings,
        stream: u64,
        mut trace: Option<&mut Vec<u64>>,
    ) -> SampledRun {
        let (n, k) = (self.n, self.k);
        let gamma = self.problem.gamma;
        let m = self.problem.moments.mixture(alpha, beta);
        let mut theta = self.problem.theta0.clone();
        let ln_v0 = self.ln_vbar(&theta, &m);
        let mut rng = ChaCha8Rng::seed_from_u64(stream);
        let mut counts = vec![0u64; n];
        let mut stats_counts = vec![0u64; n];
        let (mut mean, mut mean_next) = (vec![0.0; k], vec![0.0; k]);
        let mut m_hat = m.clone();
        let mut running: Option<Vec<f64>> = None;
        let mut grad = vec![0.0; k];
        let mut phit = vec![0.0; k];
        let mut updates = 0u64;
        for t in 0..s.iters {
            self.draw(&mut rng, s.batch, &mut counts);
            if let Some(tr) = trace.as_deref_mut() {
                tr.extend_from_slice(&counts);
            }
            match s.recenter {
                Recenter::Exact => {}
                Recenter::Batch | Recenter::Running { .. } => {
                    self.means(&counts, s.batch, &mut mean, &mut mean_next);
                    for j in 0..k {
                        m_hat[j] = alpha * mean[j] + beta * mean_next[j];
                    }
                    if let Recenter::Running { momentum } = s.recenter {
                        let r = running.get_or_insert_with(|| m_hat.clone());
                        if t > 0 {
                            for j in 0..k {
                                r[j] = (1.0 - momentum) * r[j] + momentum * m_hat[j];
                            }
                        }
                        m_hat.copy_from_slice(r);
                    }
                }
                Recenter::StatsBatch { rows } => {
                    self.draw(&mut rng, rows, &mut stats_counts);
                    if let Some(tr) = trace.as_deref_mut() {
                        tr.extend_from_slice(&stats_counts);
                    }
                    self.means(&stats_counts, rows, &mut mean, &mut mean_next);
                    for j in 0..k {
                        m_hat[j] = alpha * mean[j] + beta * mean_next[j];
                    }
                }
            }
            grad.iter_mut().for_each(|g| *g = 0.0);
            for (i, &c) in counts.iter().enumerate() {
                if c == 0 {
                    continue;
                }
                let (row, nrow) = (
                    &self.phi[i * k..(i + 1) * k],
                    &self.next[i * k..(i + 1) * k],
                );
                let mut v = 0.0;
                let mut vn = 0.0;
                for j in 0..k {
                    phit[j] = row[j] - m_hat[j];
                    v += phit[j] * theta[j];
                    vn += (nrow[j] - m_hat[j]) * theta[j];
                }
                let delta = (c as f64 / s.batch as f64) * (self.reward[i] + gamma * vn - v);
                for j in 0..k {
                    grad[j] += delta * phit[j];
                }
            }
            for j in 0..k {
                theta[j] += s.eta * grad[j];
            }
            updates = t + 1;
            // Stop a run that has run away (every 256 updates: the check costs a pass).
            if t % 256 == 255 {
                let l = self.ln_vbar(&theta, &m);
                if !(l < ln_v0 + 700.0) {
                    break;
                }
            }
        }
        let ln_vbar = self.ln_vbar(&theta, &m);
        let finite = theta.iter().all(|v| v.is_finite());
        SampledRun {
            ln_vbar: if finite { ln_vbar } else { f64::INFINITY },
            diverged: !finite || !(ln_vbar <= ln_v0 + s.threshold),
            updates,
        }
    }
}

/// The 95 % Wilson score interval of `k` successes in `n` trials.
pub fn wilson(k: u64, n: u64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let den = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / den;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / den;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::baird;

    fn settings(recenter: Recenter, batch: u64, iters: u64) -> SampledSettings {
        SampledSettings {
            eta: 1e-3,
            iters,
            batch,
            recenter,
            threshold: 10.0,
        }
    }

    /// T = 1 with a huge batch is the expected update to sampling error ~ 1/√B.
    #[test]
    fn one_update_with_a_huge_batch_is_the_expected_update() {
        let p = baird::problem();
        let s = Sampler::new(&p).unwrap();
        let (a, b) = (0.3, 0.4);
        let r = s.run((a, b), &settings(Recenter::Exact, 1 << 20, 1), 7, None);
        let expected = crate::linear::solve::iterate_theta(&p, a, b, 1e-3, 1)
            .1
            .ln();
        assert!(
            (r.ln_vbar - expected).abs() < 1e-3,
            "{} vs {expected}",
            r.ln_vbar
        );
    }

    /// Counts of a minibatch sum to B and follow d (7 rows of weight 1/7).
    #[test]
    fn minibatch_counts_follow_the_weights() {
        let p = baird::problem();
        let s = Sampler::new(&p).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut counts = vec![0u64; 7];
        let mut total = vec![0u64; 7];
        for _ in 0..2000 {
            s.draw(&mut rng, 64, &mut counts);
            assert_eq!(counts.iter().sum::<u64>(), 64);
            total.iter_mut().zip(&counts).for_each(|(t, c)| *t += c);
        }
        for t in total {
            let f = t as f64 / (2000.0 * 64.0);
            assert!((f - 1.0 / 7.0).abs() < 0.005, "{f}");
        }
    }

    /// Same stream, same run; the trace holds B-sum counts per update.
    #[test]
    fn runs_are_reproducible_and_traced() {
        let p = baird::problem();
        let s = Sampler::new(&p).unwrap();
        let st = settings(Recenter::Batch, 16, 500);
        let mut tr = Vec::new();
        let a = s.run((0.5, 0.5), &st, stream_seed(1, 2, 3), Some(&mut tr));
        let b = s.run((0.5, 0.5), &st, stream_seed(1, 2, 3), None);
        assert_eq!(a, b);
        assert_eq!(tr.len(), 500 * 7);
        assert!(tr.chunks(7).all(|c| c.iter().sum::<u64>() == 16));
        assert_ne!(stream_seed(1, 2, 3), stream_seed(1, 3, 2));
    }

    /// Baird without recentering diverges under sampling as in expectation; CrossNorm's
    /// exact recentering converges.
    #[test]
    fn baird_verdicts_under_sampling() {
        let p = baird::problem();
        let s = Sampler::new(&p).unwrap();
        let st = settings(Recenter::Exact, 64, 60_000);
        assert!(s.run((0.0, 0.0), &st, 1, None).diverged);
        assert!(!s.run((0.5, 0.5), &st, 1, None).diverged);
    }

    #[test]
    fn wilson_interval() {
        let (lo, hi) = wilson(0, 20);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.1611).abs() < 1e-3, "{hi}");
        let (lo, hi) = wilson(10, 20);
        assert!((lo - 0.2993).abs() < 1e-3 && (hi - 0.7007).abs() < 1e-3);
    }
}
