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

use super::transform::{joint_variance, Scale};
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
                check_momentum("--momentum", momentum)?;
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

/// κ in (0, 1]; the error names `flag`.
pub fn check_momentum(flag: &str, momentum: f64) -> Result<(), String> {
    if !(momentum > 0.0 && momentum <= 1.0) {
        return Err(format!("{flag}: value {momentum} is outside (0, 1]"));
    }
    Ok(())
}

/// The largest minibatch (and statistics batch).
pub const MAX_BATCH: u64 = 1 << 20;

/// CrossRenorm's clipping (Ioffe 2017) of `running` with `--scale joint-std`:
/// r ∈ [1/r_max, r_max], d ∈ [−d_max, d_max]. The defaults are the CrossRenorm
/// presets' (sb3-contrib's BatchRenorm as CrossQ uses it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Renorm {
    pub r_max: f64,
    pub d_max: f64,
}

impl Default for Renorm {
    fn default() -> Self {
        let c = crate::nn::crossnorm::RenormConfig::default();
        Renorm {
            r_max: c.r_max,
            d_max: c.d_max,
        }
    }
}

/// The settings of one sampled run (a pixel's seeds share them).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampledSettings {
    pub eta: f64,
    pub iters: u64,
    pub batch: u64,
    pub recenter: Recenter,
    /// ln V̄_T − ln V̄₀ above this is a divergence.
    pub threshold: f64,
    /// `joint-std`: divide the recentered features by the estimated joint standard
    /// deviation (the CrossNorm layer's), sqrt(σ̂² + `norm_eps`).
    pub scale: Scale,
    pub norm_eps: f64,
    /// r_max / d_max of `running` with joint-std.
    pub renorm: Renorm,
    /// Discount γ (None: the problem's own).
    pub gamma: Option<f64>,
    /// Draw full transitions (s ~ d, a ~ μ, s′ ~ P, ρ = π/μ) instead of rows with
    /// their expected next features: MDP problems ([`Sampler::with_mdp`]).
    pub transitions: bool,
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
    /// σⱼ² of the joint batch under the problem's moments (what the expected
    /// joint-std scales by); None without the on-policy second moment.
    joint_var: Option<Vec<f64>>,
    /// The MDP's transitions, for `--transitions`.
    mdp: Option<Transitions>,
    /// Inversion tables of minibatch row counts, per minibatch size ([`CountTable`]).
    tables: std::sync::Mutex<Vec<(u64, std::sync::Arc<CountTable>)>>,
}

/// Seeds run side by side in SIMD lanes (four float64: one AVX2 register).
pub const LANES: usize = 4;

/// The largest conditional-binomial table (entries over all rows and remainders):
/// 2²² (48 MiB with its guide); larger minibatches draw their counts by BTPE.
pub const MAX_TABLE_ENTRIES: usize = 1 << 22;

/// The tables one run uses.
struct DenseTables {
    batch: Option<std::sync::Arc<CountTable>>,
    stats: Option<std::sync::Arc<CountTable>>,
}

/// Tables of the multinomial row counts of a minibatch of `b` draws, drawn row by row
/// as conditional binomials: row i's count given `left` draws not yet placed is
/// Binomial(left, pᵢ), pᵢ = dᵢ/(dᵢ + … + dₙ) (the last row takes what is left). For
/// every (i, left) the table holds Walker's alias table of that binomial over the
/// counts whose probability exceeds 2⁻⁶⁴ (what is left out weighs less than 2⁻⁵⁵, below
/// the resolution of the uniform that picks the count), so a count costs one uniform,
/// two table reads and no loop.
struct CountTable {
    b: u64,
    /// (first count, length, start in `prob`/`alias`) of (i, left), at i·(b + 1) + left.
    spans: Vec<(u32, u32, u32)>,
    /// Alias tables: keep slot j with probability prob[j], else take alias[j] (both
    /// relative to the span's first count).
    prob: Vec<f64>,
    alias: Vec<u32>,
}

/// Row i's count of `left` draws (out of b) from the uniform u, by the alias table
/// of (i, left) in (spans, prob, alias).
#[inline(always)]
fn count_of(
    (spans, prob, alias): (&[(u32, u32, u32)], &[f64], &[u32]),
    b: usize,
    i: usize,
    left: usize,
    u: f64,
) -> usize {
    let (lo, len, at) = spans[i * (b + 1) + left];
    let x = u * len as f64;
    let j = (x as usize).min(len as usize - 1);
    let at = at as usize + j;
    let slot = if x - (j as f64) < prob[at] {
        j as u32
    } else {
        alias[at]
    };
    (lo + slot) as usize
}

/// Uniforms drawn at once per lane by [`CountTable::draw_lanes`].
const UNIFORMS: usize = 16;

/// Counts whose binomial probability is below this are left out of the tables.
const COUNT_TAIL: f64 = 5.421010862427522e-20; // 2⁻⁶⁴

impl CountTable {
    fn new(weights: &[f64], b: u64) -> CountTable {
        let n = weights.len();
        // pᵢ exactly as the BTPE path forms it.
        let mut p = Vec::with_capacity(n);
        let mut mass = 1.0f64;
        for (i, &w) in weights.iter().enumerate() {
            p.push(if i + 1 == n || mass <= 0.0 {
                1.0
            } else {
                (w / mass).clamp(0.0, 1.0)
            });
            mass -= w;
        }
        let bu = b as usize;
        // ln k! for k ≤ b.
        let mut lf = vec![0.0f64; bu + 1];
        for k in 1..=bu {
            lf[k] = lf[k - 1] + (k as f64).ln();
        }
        let rows = n.saturating_sub(1);
        let mut spans = Vec::with_capacity(rows * (bu + 1));
        let (mut prob, mut alias) = (Vec::new(), Vec::new());
        let mut pmf = vec![0.0f64; bu + 1];
        let (mut small, mut large) = (Vec::new(), Vec::new());
        for &pi in p.iter().take(rows) {
            for left in 0..=bu {
                // The support kept, [lo, hi].
                let (lo, hi) = if left == 0 || pi <= 0.0 {
                    pmf[0] = 1.0;
                    (0, 0)
                } else if pi >= 1.0 {
                    pmf[left] = 1.0;
                    (left, left)
                } else {
                    let (lp, lq) = (pi.ln(), (-pi).ln_1p());
                    for x in 0..=left {
                        pmf[x] = (lf[left] - lf[x] - lf[left - x]
                            + x as f64 * lp
                            + (left - x) as f64 * lq)
                            .exp();
                    }
                    let lo = (0..=left).find(|&x| pmf[x] > COUNT_TAIL).unwrap_or(0);
                    let hi = (0..=left)
                        .rev()
                        .find(|&x| pmf[x] > COUNT_TAIL)
                        .unwrap_or(left);
                    (lo, hi)
                };
                let len = hi - lo + 1;
                let total: f64 = pmf[lo..=hi].iter().sum();
                let at = prob.len();
                spans.push((lo as u32, len as u32, at as u32));
                // Vose's alias method on the scaled probabilities len·pmf/total.
                prob.extend(pmf[lo..=hi].iter().map(|v| v * len as f64 / total));
                alias.extend(0..len as u32);
                small.clear();
                large.clear();
                for j in 0..len {
                    if prob[at + j] < 1.0 {
                        small.push(j);
                    } else {
                        large.push(j);
                    }
                }
                while let (Some(&sj), Some(&lj)) = (small.last(), large.last()) {
                    small.pop();
                    alias[at + sj] = lj as u32;
                    prob[at + lj] -= 1.0 - prob[at + sj];
                    if prob[at + lj] < 1.0 {
                        large.pop();
                        small.push(lj);
                    }
                }
                // What is left is 1 up to rounding.
                for &j in small.iter().chain(&large) {
                    prob[at + j] = 1.0;
                }
                pmf[..=left].iter_mut().for_each(|v| *v = 0.0);
            }
        }
        CountTable {
            b,
            spans,
            prob,
            alias,
        }
    }

    /// [`CountTable::draw`] of L lanes at once, row by row (lane l's uniforms in the
    /// same order as alone).
    #[inline(always)]
    fn draw_lanes<const L: usize>(&self, rngs: &mut [ChaCha8Rng; L], counts: &mut [[u64; L]]) {
        let n = counts.len();
        let bu = self.b as usize;
        let mut left = [bu; L];
        // n − 1 uniforms per lane and minibatch, drawn at once (a row whose draws are
        // all placed already takes its uniform too: the consumption is fixed).
        let mut raw = [[0u64; UNIFORMS]; L];
        let (spans, prob, alias) = (&self.spans[..], &self.prob[..], &self.alias[..]);
        for (i0, block) in (0..n.saturating_sub(1)).step_by(UNIFORMS).map(|i| (i, i)) {
            let m = UNIFORMS.min(n - 1 - i0);
            for l in 0..L {
                rngs[l].fill(&mut raw[l][..m]);
            }
            for (q, c) in counts[block..block + m].iter_mut().enumerate() {
                let i = i0 + q;
                for l in 0..L {
                    let u = (raw[l][q] >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
                    let count = if left[l] == 0 {
                        0
                    } else {
                        count_of((spans, prob, alias), bu, i, left[l], u)
                    };
                    c[l] = count as u64;
                    left[l] -= count;
                }
            }
        }
        if let Some(last) = counts.last_mut() {
            for l in 0..L {
                last[l] = left[l] as u64;
            }
        }
    }
}

/// What drawing full transitions needs, over the problem's rows: cumulative
/// distributions of μ(·|s), π(·|s) and P(·|s, a), and ρ = π/μ.
struct Transitions {
    states: usize,
    actions: usize,
    /// Rows are states (ρ = π/μ for the action drawn), else (s, a) pairs (the action
    /// is part of the row; a′ ~ π at s′, ρ = 1).
    state_features: bool,
    /// [s · A + a]: Σ_{b ≤ a} μ(b|s), Σ_{b ≤ a} π(b|s).
    mu_cum: Vec<f64>,
    pi_cum: Vec<f64>,
    /// [(s · A + a) · S + t]: Σ_{u ≤ t} P(u|s, a).
    p_cum: Vec<f64>,
    /// [s · A + a]: π(a|s)/μ(a|s) (0 where π is 0), and r(s, a).
    rho: Vec<f64>,
    reward: Vec<f64>,
}

/// The index of the category a uniform u ∈ [0, 1) falls in, by the cumulative `cum`
/// (its last entry the total mass): the first entry above u · total.
#[inline(always)]
fn categorical(cum: &[f64], u: f64) -> usize {
    let total = *cum.last().unwrap_or(&1.0);
    cum.partition_point(|&c| c <= u * total).min(cum.len() - 1)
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

/// Σ aⱼbⱼ in four partial sums (j mod 4), added as (s₀ + s₁) + (s₂ + s₃), then the
/// tail: one fixed order, so SIMD of any width gives the same bits.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        s += x * y;
    }
    s
}

/// y += a x.
#[inline(always)]
fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// a[l] += w[l] · x, lane by lane (one vector operation for L = 4 under AVX2).
#[inline(always)]
fn fma_lanes<const L: usize>(a: &mut [f64; L], w: &[f64; L], x: f64) {
    for l in 0..L {
        a[l] += w[l] * x;
    }
}

/// a[j][l] += w[l] · row[j] for every feature j.
#[inline(always)]
fn axpy_lanes<const L: usize>(a: &mut [[f64; L]], w: &[f64; L], row: &[f64]) {
    for (aj, &x) in a.iter_mut().zip(row) {
        fma_lanes(aj, w, x);
    }
}

/// Per lane l, Σⱼ x[j][l] y[j][l], summed in feature order (one vector accumulator:
/// the lanes are the vector, the features its loop).
#[inline(always)]
fn lane_dot<const L: usize>(x: &[[f64; L]], y: &[[f64; L]]) -> [f64; L] {
    let mut s = [0.0f64; L];
    for (xj, yj) in x.iter().zip(y) {
        for l in 0..L {
            s[l] += xj[l] * yj[l];
        }
    }
    s
}

/// Per lane l, Σⱼ u[j][l] row[j] ([`lane_dot`] with a row shared by the lanes).
#[inline(always)]
fn lane_dot_row<const L: usize>(u: &[[f64; L]], row: &[f64]) -> [f64; L] {
    let mut s = [0.0f64; L];
    for (uj, &x) in u.iter().zip(row) {
        fma_lanes(&mut s, uj, x);
    }
    s
}

/// A minibatch as its distinct rows in ascending order with their counts.
#[derive(Default)]
struct Batch {
    rows: Vec<usize>,
    counts: Vec<u64>,
    /// With transitions: the row of φ(s′) (or φ(s′, a′)) in φ, ρ = π/μ, r(s, a) of
    /// each entry (entries are distinct (s, a, s′[, a′]), in order).
    next: Vec<usize>,
    rho: Vec<f64>,
    reward: Vec<f64>,
    /// Scratch of the categorical draws.
    draws: Vec<usize>,
    /// Scratch of the transition draws: (key, row, next) per draw.
    keys: Vec<(u64, usize, usize)>,
    /// Whether the entries are transitions (next rows of φ) or rows (of φ′).
    transitions: bool,
}

/// Per-run buffers, allocated once per run (nothing is allocated per update).
struct Work {
    batch: Batch,
    stats_batch: Batch,
    /// mean φ, mean φ′ of the minibatch (or statistics batch).
    mean: Vec<f64>,
    mean_next: Vec<f64>,
    /// m̂ = α mean φ + β mean φ′.
    m_hat: Vec<f64>,
    /// σ̂² of the joint batch (joint-std only).
    var: Vec<f64>,
    /// The recentered (and scaled) feature is a ⊙ φ + c.
    a: Vec<f64>,
    c: Vec<f64>,
    /// θ ⊙ a and the gradient's Σ δ φ.
    u: Vec<f64>,
    g: Vec<f64>,
    /// The running mean and variance of `running` (None until the first minibatch).
    run_mean: Vec<f64>,
    run_var: Vec<f64>,
    running: bool,
}

impl Work {
    fn new(k: usize) -> Work {
        let z = || vec![0.0; k];
        Work {
            batch: Batch::default(),
            stats_batch: Batch::default(),
            mean: z(),
            mean_next: z(),
            m_hat: z(),
            var: z(),
            a: z(),
            c: z(),
            u: z(),
            g: z(),
            run_mean: z(),
            run_var: z(),
            running: false,
        }
    }
}

impl<'a> Sampler<'a> {
    /// A problem with rows (tabular), or a moments problem with sampled rows (`features
    /// --samples`: minibatches are drawn from those, the exact m and V̄ are the
    /// problem's); the error names it.
    pub fn new(problem: &'a Problem) -> Result<Sampler<'a>, String> {
        let rows = problem
            .rows
            .as_ref()
            .or(problem.samples.as_deref())
            .ok_or_else(|| {
                format!(
                    "problem {}: sampled TD draws rows, and this problem has only moments (a buffer problem without sampled rows: make them with `crossnorm features --samples N`)",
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
            joint_var: joint_variance(&problem.moments).ok(),
            mdp: None,
            tables: Default::default(),
        })
    }

    /// [`Sampler::new`] of an MDP's problem (`mdp.to_problem()`), able to draw full
    /// transitions. The error names the field: transitions need `behaviour_policy`, and
    /// μ(a|s) > 0 wherever π(a|s) > 0 at a state of positive weight (else ρ = π/μ is
    /// undefined and the sampled update misses the expected one).
    pub fn with_mdp(
        problem: &'a Problem,
        mdp: &crate::linear::mdp::MdpFile,
    ) -> Result<Sampler<'a>, String> {
        let mut s = Self::new(problem)?;
        let (n, na) = (mdp.states, mdp.actions);
        let mu = mdp.behaviour_policy.as_ref().ok_or_else(|| {
            format!(
                "--transitions: field \"behaviour_policy\" of {} is missing; drawing a ~ μ(·|s) needs it",
                mdp.name
            )
        })?;
        let state_features = mdp.state_features.is_some();
        let rows = if state_features { n } else { n * na };
        if rows != s.n {
            return Err(format!(
                "--transitions: the MDP {} has {rows} rows, its problem {}",
                mdp.name, s.n
            ));
        }
        let d = mdp.behaviour_distribution().map_err(|e| e.to_string())?;
        let pi = &mdp.target_policy;
        if state_features {
            for st in 0..n {
                for a in 0..na {
                    if d[st] > 0.0 && pi[st][a] > 0.0 && mu[st][a] <= 0.0 {
                        return Err(format!(
                            "--transitions: field \"behaviour_policy[{st}][{a}]\" is 0 where target_policy[{st}][{a}] = {}: ρ = π/μ is undefined (the behaviour never takes an action the target does)",
                            pi[st][a]
                        ));
                    }
                }
            }
        }
        let cum = |v: &[f64]| -> Vec<f64> {
            let mut acc = 0.0;
            v.iter()
                .map(|x| {
                    acc += x;
                    acc
                })
                .collect()
        };
        let mut t = Transitions {
            states: n,
            actions: na,
            state_features,
            mu_cum: Vec::with_capacity(n * na),
            pi_cum: Vec::with_capacity(n * na),
            p_cum: Vec::with_capacity(n * na * n),
            rho: Vec::with_capacity(n * na),
            reward: Vec::with_capacity(n * na),
        };
        for st in 0..n {
            t.mu_cum.extend(cum(&mu[st]));
            t.pi_cum.extend(cum(&pi[st]));
            for a in 0..na {
                t.p_cum.extend(cum(&mdp.transitions[st][a]));
                t.rho.push(if pi[st][a] > 0.0 {
                    pi[st][a] / mu[st][a]
                } else {
                    0.0
                });
                t.reward.push(mdp.rewards[st][a]);
            }
        }
        s.mdp = Some(t);
        Ok(s)
    }

    /// Whether runs with `s` can be made on this problem (joint-std needs the
    /// on-policy second moment of the exact scale); the error names the field.
    pub fn check(&self, s: &SampledSettings) -> Result<(), String> {
        if s.scale == Scale::JointStd && self.joint_var.is_none() {
            return Err(crate::linear::transform::VariantError::MissingNextSq.to_string());
        }
        if s.transitions && self.mdp.is_none() {
            return Err(format!(
                "--transitions: problem {} is not an MDP (Baird, random-baird or an MDP file): it has rows with expected next features, not transitions",
                self.problem.name
            ));
        }
        Ok(())
    }

    /// The number of rows minibatches are drawn from.
    pub fn rows(&self) -> usize {
        self.n
    }

    /// Columns of a trace of runs with `s`: the row counts of each minibatch (one
    /// column per row), or with transitions the (s, a, s′) of each draw (state
    /// features; (s, a, s′, a′) for state-action features), one trace row per draw.
    pub fn trace_columns(&self, s: &SampledSettings) -> usize {
        match (&self.mdp, s.transitions) {
            (Some(t), true) => {
                if t.state_features {
                    3
                } else {
                    4
                }
            }
            _ => self.n,
        }
    }

    /// Trace rows per update: a minibatch (and a statistics batch): counts (one row
    /// each), or draws (B and N rows).
    pub fn trace_rows_per_update(&self, s: &SampledSettings) -> u64 {
        let stats = match s.recenter {
            Recenter::StatsBatch { rows } => Some(rows),
            _ => None,
        };
        if s.transitions {
            s.batch + stats.unwrap_or(0)
        } else {
            1 + u64::from(stats.is_some())
        }
    }

    /// D = diag 1/sqrt(σ² + eps) of the expected joint-std (ones without scaling).
    fn exact_scale(&self, s: &SampledSettings) -> Vec<f64> {
        match (s.scale, &self.joint_var) {
            (Scale::JointStd, Some(v)) => v.iter().map(|v| 1.0 / (v + s.norm_eps).sqrt()).collect(),
            _ => vec![1.0; self.k],
        }
    }

    /// A minibatch of `b` draws into `batch`: rows with their expected next features,
    /// or with `transitions` full transitions; draws appended to `trace`.
    #[inline(always)]
    fn draw(
        &self,
        rng: &mut ChaCha8Rng,
        b: u64,
        transitions: bool,
        batch: &mut Batch,
        trace: Option<&mut Vec<u64>>,
    ) {
        batch.transitions = transitions;
        if transitions {
            self.draw_transitions(rng, b, batch, trace);
            return;
        }
        self.draw_rows(rng, b, batch);
        if let Some(tr) = trace {
            self.trace_counts(batch, tr);
        }
        batch.next.clear();
        batch.next.extend_from_slice(&batch.rows);
        batch.rho.clear();
        batch.rho.resize(batch.rows.len(), 1.0);
        batch.reward.clear();
        batch
            .reward
            .extend(batch.rows.iter().map(|&i| self.reward[i]));
    }

    /// `b` transitions: state features s ~ d, a ~ μ(·|s), s′ ~ P(·|s, a), ρ = π(a|s)/μ(a|s),
    /// next row s′; state-action features (s, a) ~ d μ, s′ ~ P(·|s, a), a′ ~ π(·|s′),
    /// ρ = 1, next row (s′, a′). Three (four) uniforms per draw, in that order; equal
    /// draws are merged into one entry with their count, entries in (row, next) order.
    #[inline(always)]
    fn draw_transitions(
        &self,
        rng: &mut ChaCha8Rng,
        b: u64,
        batch: &mut Batch,
        mut trace: Option<&mut Vec<u64>>,
    ) {
        let t = self.mdp.as_ref().expect("checked: the problem is an MDP");
        let (ns, na) = (t.states, t.actions);
        batch.keys.clear();
        for _ in 0..b {
            let u: f64 = rng.random();
            let i = categorical(&self.cumulative, u);
            let (st, a, row) = if t.state_features {
                let u: f64 = rng.random();
                (i, categorical(&t.mu_cum[i * na..(i + 1) * na], u), i)
            } else {
                (i / na, i % na, i)
            };
            let sa = st * na + a;
            let u: f64 = rng.random();
            let next_state = categorical(&t.p_cum[sa * ns..(sa + 1) * ns], u);
            let next = if t.state_features {
                next_state
            } else {
                let u: f64 = rng.random();
                let a2 = categorical(&t.pi_cum[next_state * na..(next_state + 1) * na], u);
                next_state * na + a2
            };
            if let Some(tr) = trace.as_deref_mut() {
                tr.extend_from_slice(&[st as u64, a as u64, next_state as u64]);
                if !t.state_features {
                    tr.push((next % na) as u64);
                }
            }
            // The entry is (row, action, next row): one key in (row, a, next) order.
            let key = ((row * na + a) * self.n + next) as u64;
            batch.keys.push((key, row, next));
        }
        batch.keys.sort_unstable_by_key(|k| k.0);
        batch.rows.clear();
        batch.counts.clear();
        batch.next.clear();
        batch.rho.clear();
        batch.reward.clear();
        let mut last = u64::MAX;
        for &(key, row, next) in &batch.keys {
            if key == last {
                *batch.counts.last_mut().expect("an entry was pushed") += 1;
                continue;
            }
            last = key;
            let a = ((key / self.n as u64) % na as u64) as usize;
            let sa = if t.state_features { row * na + a } else { row };
            batch.rows.push(row);
            batch.counts.push(1);
            batch.next.push(next);
            batch
                .rho
                .push(if t.state_features { t.rho[sa] } else { 1.0 });
            batch.reward.push(t.reward[sa]);
        }
    }

    /// The rows of a minibatch of `b` draws, with their counts, into `batch`.
    #[inline(always)]
    fn draw_rows(&self, rng: &mut ChaCha8Rng, b: u64, batch: &mut Batch) {
        batch.rows.clear();
        batch.counts.clear();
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
                if c > 0 {
                    batch.rows.push(i);
                    batch.counts.push(c);
                }
                left -= c;
                mass -= self.weights[i];
            }
        } else {
            let total = *self.cumulative.last().unwrap_or(&1.0);
            batch.draws.clear();
            for _ in 0..b {
                let u: f64 = rng.random::<f64>() * total;
                let i = self.cumulative.partition_point(|&c| c <= u).min(self.n - 1);
                batch.draws.push(i);
            }
            batch.draws.sort_unstable();
            for &i in &batch.draws {
                if batch.rows.last() == Some(&i) {
                    *batch.counts.last_mut().expect("a row was pushed") += 1;
                } else {
                    batch.rows.push(i);
                    batch.counts.push(1);
                }
            }
        }
    }

    /// Appends a minibatch's counts over all rows to `trace`.
    #[inline(always)]
    fn trace_counts(&self, batch: &Batch, trace: &mut Vec<u64>) {
        let at = trace.len();
        trace.resize(at + self.n, 0);
        for (&i, &c) in batch.rows.iter().zip(&batch.counts) {
            trace[at + i] = c;
        }
    }

    /// m̂ = α mean φ + β mean φ′ of a minibatch of `b` draws, and with `scaled` the
    /// joint batch's variance about its ½–½ mean,
    /// σ̂² = ½ Σ w (φ − m̄)² + ½ Σ w (φ′ − m̄)², m̄ = ½(mean φ + mean φ′).
    #[inline(always)]
    fn stats(&self, b: u64, (alpha, beta): (f64, f64), scaled: bool, w: &mut Work) {
        let batch = std::mem::take(&mut w.batch);
        self.stats_of(&batch, b, (alpha, beta), scaled, w);
        w.batch = batch;
    }

    /// [`Sampler::stats`] of another batch.
    #[inline(always)]
    fn stats_of(
        &self,
        batch: &Batch,
        b: u64,
        (alpha, beta): (f64, f64),
        scaled: bool,
        w: &mut Work,
    ) {
        let k = self.k;
        let table = self.next_table(batch);
        w.mean.iter_mut().for_each(|v| *v = 0.0);
        w.mean_next.iter_mut().for_each(|v| *v = 0.0);
        for e in 0..batch.rows.len() {
            let (i, j, c) = (batch.rows[e], batch.next[e], batch.counts[e] as f64);
            axpy(&mut w.mean, c / b as f64, &self.phi[i * k..(i + 1) * k]);
            // The on-policy half importance-weighted (ρ = 1 without transitions).
            let f = c * batch.rho[e] / b as f64;
            axpy(&mut w.mean_next, f, &table[j * k..(j + 1) * k]);
        }
        for j in 0..k {
            w.m_hat[j] = alpha * w.mean[j] + beta * w.mean_next[j];
        }
        if !scaled {
            return;
        }
        // m̄ in `c` (scratch until the affine map is set).
        for j in 0..k {
            w.c[j] = 0.5 * (w.mean[j] + w.mean_next[j]);
        }
        w.var.iter_mut().for_each(|v| *v = 0.0);
        for e in 0..batch.rows.len() {
            let (i, n, c) = (batch.rows[e], batch.next[e], batch.counts[e] as f64);
            let (f, fn_) = (0.5 * (c / b as f64), 0.5 * (c * batch.rho[e] / b as f64));
            let (row, nrow) = (&self.phi[i * k..(i + 1) * k], &table[n * k..(n + 1) * k]);
            for j in 0..k {
                let (x, y) = (row[j] - w.c[j], nrow[j] - w.c[j]);
                w.var[j] += f * (x * x) + fn_ * (y * y);
            }
        }
    }

    /// Where the entries' next features are: the rows' expected φ′, or with
    /// transitions the rows of φ (φ(s′) or φ(s′, a′)).
    #[inline(always)]
    fn next_table(&self, batch: &Batch) -> &[f64] {
        if batch.transitions {
            &self.phi
        } else {
            &self.next
        }
    }

    /// The affine map of the batch's own statistics: a = 1/ŝ, c = −m̂/ŝ with
    /// ŝ = sqrt(σ̂² + eps) (joint-std), else a = 1, c = −m̂.
    #[inline(always)]
    fn set_batch_affine(scaled: bool, eps: f64, w: &mut Work) {
        for j in 0..w.a.len() {
            if scaled {
                let s = (w.var[j] + eps).sqrt();
                w.a[j] = 1.0 / s;
                w.c[j] = -w.m_hat[j] / s;
            } else {
                w.a[j] = 1.0;
                w.c[j] = -w.m_hat[j];
            }
        }
    }

    /// ln V̄ at (α, β) of θ₀ (joint-std: with the exact scale of `s`): the start every
    /// run's growth is measured from.
    pub fn ln_v0(&self, alpha: f64, beta: f64, s: &SampledSettings) -> f64 {
        let m = self.problem.moments.mixture(alpha, beta);
        self.ln_vbar(&self.problem.theta0, &m, &self.exact_scale(s))
    }

    /// ln V̄ of θ with the exact recentering m and scale D: Σₑ wₑ |θᵀD(φₑ − m)|.
    fn ln_vbar(&self, theta: &[f64], m: &[f64], d: &[f64]) -> f64 {
        let p = self.problem;
        let k = self.k;
        let v: f64 = (0..p.eval_phi.nrows())
            .map(|e| {
                let dot: f64 = (0..k)
                    .map(|j| (p.eval_phi[(e, j)] - m[j]) * d[j] * theta[j])
                    .sum();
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
        ab: (f64, f64),
        s: &SampledSettings,
        stream: u64,
        trace: Option<&mut Vec<u64>>,
    ) -> SampledRun {
        if self.dense(s) {
            let tables = self.tables_for(s);
            let [r] = crate::simd::widest_simd(
                #[inline(always)]
                || self.run_dense::<1>(ab, s, [stream], &tables, trace),
            );
            r
        } else {
            crate::simd::widest_simd(
                #[inline(always)]
                || self.run_entries(ab, s, stream, trace),
            )
        }
    }

    /// The runs of `streams` (a pixel's seeds): [`Sampler::run`] of each, the same bits,
    /// four at a time in SIMD lanes where minibatches are row counts.
    pub fn run_seeds(
        &self,
        ab: (f64, f64),
        s: &SampledSettings,
        streams: &[u64],
    ) -> Vec<SampledRun> {
        if !self.dense(s) {
            return streams
                .iter()
                .map(|&st| self.run(ab, s, st, None))
                .collect();
        }
        let tables = self.tables_for(s);
        let mut out = Vec::with_capacity(streams.len());
        let mut quads = streams.chunks_exact(LANES);
        for q in &mut quads {
            let q: [u64; LANES] = q.try_into().expect("chunks of LANES");
            out.extend(crate::simd::widest_simd(
                #[inline(always)]
                || self.run_dense::<LANES>(ab, s, q, &tables, None),
            ));
        }
        for &st in quads.remainder() {
            out.extend(crate::simd::widest_simd(
                #[inline(always)]
                || self.run_dense::<1>(ab, s, [st], &tables, None),
            ));
        }
        out
    }

    /// Whether runs with `s` draw their minibatches as row counts (n ≤ B rows, no
    /// transitions): the lane path, where every row is visited every update.
    fn dense(&self, s: &SampledSettings) -> bool {
        !s.transitions && self.n as u64 <= s.batch
    }

    /// The inversion tables of the minibatch (and statistics batch) sizes of `s`.
    fn tables_for(&self, s: &SampledSettings) -> DenseTables {
        let stats = match s.recenter {
            Recenter::StatsBatch { rows } if self.n as u64 <= rows => self.table(rows),
            _ => None,
        };
        DenseTables {
            batch: self.table(s.batch),
            stats,
        }
    }

    /// The conditional-binomial tables of minibatches of `b` draws, built once per size
    /// and kept; None where they would be too large ([`MAX_TABLE_ENTRIES`]).
    fn table(&self, b: u64) -> Option<std::sync::Arc<CountTable>> {
        let entries = (self.n as u128).saturating_sub(1) * (b as u128 + 1) * (b as u128 + 2) / 2;
        if entries > MAX_TABLE_ENTRIES as u128 {
            return None;
        }
        let mut cache = self.tables.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, t)) = cache.iter().find(|(size, _)| *size == b) {
            return Some(t.clone());
        }
        let t = std::sync::Arc::new(CountTable::new(&self.weights, b));
        cache.push((b, t.clone()));
        Some(t)
    }

    /// Row counts (length n) of a minibatch of `b` draws without a table: conditional
    /// binomials by BTPE when n ≤ b, else `b` categorical draws.
    #[inline(always)]
    fn draw_counts(&self, rng: &mut ChaCha8Rng, b: u64, counts: &mut [u64]) {
        counts.iter_mut().for_each(|c| *c = 0);
        if (self.n as u64) <= b {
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
            for _ in 0..b {
                let u: f64 = rng.random();
                counts[categorical(&self.cumulative, u)] += 1;
            }
        }
    }

    /// Row counts of a minibatch of `b` draws in every lane, `counts[i][l]`: with a
    /// table the lanes' draws interleaved row by row (independent chains side by side;
    /// each lane still takes its uniforms in its own order), else lane by lane.
    #[inline(always)]
    fn draw_lanes<const L: usize>(
        &self,
        rngs: &mut [ChaCha8Rng; L],
        b: u64,
        table: Option<&CountTable>,
        scratch: &mut [u64],
        counts: &mut [[u64; L]],
    ) {
        match table {
            Some(t) => t.draw_lanes(rngs, counts),
            None => {
                for (l, rng) in rngs.iter_mut().enumerate() {
                    self.draw_counts(rng, b, scratch);
                    for (c, &x) in counts.iter_mut().zip(scratch.iter()) {
                        c[l] = x;
                    }
                }
            }
        }
    }

    /// L seeds at once (the lanes: `streams`), minibatches as row counts over all n rows
    /// (n ≤ B). Every row is visited every update, a row drawn 0 times with weight 0, and
    /// each lane's arithmetic is the same sequence of IEEE operations as in a lane of
    /// its own: a seed's bits do not depend on the seeds beside it. State is one
    /// [f64; L] per feature (a feature's lanes are one vector); nothing is allocated
    /// after the start.
    #[inline(always)]
    fn run_dense<const L: usize>(
        &self,
        (alpha, beta): (f64, f64),
        s: &SampledSettings,
        streams: [u64; L],
        tables: &DenseTables,
        mut trace: Option<&mut Vec<u64>>,
    ) -> [SampledRun; L] {
        type V<const L: usize> = [f64; L];
        let (n, k) = (self.n, self.k);
        let gamma = s.gamma.unwrap_or(self.problem.gamma);
        let scaled = s.scale == Scale::JointStd;
        let eps = s.norm_eps;
        let m = self.problem.moments.mixture(alpha, beta);
        let d_exact = self.exact_scale(s);
        let theta0 = &self.problem.theta0;
        let ln_v0 = self.ln_vbar(theta0, &m, &d_exact);
        let mut rngs: [ChaCha8Rng; L] = streams.map(ChaCha8Rng::seed_from_u64);
        let z = |len: usize| vec![[0.0f64; L]; len];
        let mut theta: Vec<V<L>> = theta0.iter().map(|&t| [t; L]).collect();
        let mut a: Vec<V<L>> = d_exact.iter().map(|&d| [d; L]).collect();
        let mut c: Vec<V<L>> = d_exact.iter().zip(&m).map(|(&d, &m)| [-d * m; L]).collect();
        let (mut mean, mut mean_next, mut m_hat, mut var) = (z(k), z(k), z(k), z(k));
        let (mut mbar, mut run_mean, mut run_var) = (z(k), z(k), z(k));
        let (mut u, mut g) = (z(k), z(k));
        // w[i][l]: row i's count / B in lane l (ws: of the statistics batch).
        let (mut w, mut ws) = (z(n), z(n));
        let mut counts = vec![0u64; n];
        let mut lane_counts = vec![[0u64; L]; n];
        let unbias = 2.0 * s.batch as f64 / (2.0 * s.batch as f64 - 1.0);
        let mut running = false;
        let mut out = [SampledRun {
            ln_vbar: 0.0,
            diverged: false,
            updates: s.iters,
        }; L];
        let mut stopped = [false; L];
        let mut lane_theta = vec![0.0; k];
        let phi = &self.phi;
        let next = &self.next;
        let rows = || phi.chunks_exact(k).zip(next.chunks_exact(k));
        let bf = s.batch as f64;
        let lane_of = |theta: &[V<L>], l: usize, into: &mut Vec<f64>| {
            for (x, t) in into.iter_mut().zip(theta) {
                *x = t[l];
            }
        };
        for t in 0..s.iters {
            self.draw_lanes(
                &mut rngs,
                s.batch,
                tables.batch.as_deref(),
                &mut counts,
                &mut lane_counts,
            );
            if let Some(tr) = trace.as_deref_mut() {
                tr.extend(lane_counts.iter().map(|c| c[0]));
            }
            for (wi, ci) in w.iter_mut().zip(&lane_counts) {
                for l in 0..L {
                    wi[l] = ci[l] as f64 / bf;
                }
            }
            if let Recenter::StatsBatch { rows } = s.recenter {
                self.draw_lanes(
                    &mut rngs,
                    rows,
                    tables.stats.as_deref(),
                    &mut counts,
                    &mut lane_counts,
                );
                if let Some(tr) = trace.as_deref_mut() {
                    tr.extend(lane_counts.iter().map(|c| c[0]));
                }
                for (wi, ci) in ws.iter_mut().zip(&lane_counts) {
                    for l in 0..L {
                        wi[l] = ci[l] as f64 / rows as f64;
                    }
                }
            }
            if s.recenter != Recenter::Exact {
                let wsrc = if matches!(s.recenter, Recenter::StatsBatch { .. }) {
                    &ws
                } else {
                    &w
                };
                mean.iter_mut().for_each(|v| *v = [0.0; L]);
                mean_next.iter_mut().for_each(|v| *v = [0.0; L]);
                for ((row, nrow), wi) in rows().zip(wsrc) {
                    axpy_lanes(&mut mean, wi, row);
                    axpy_lanes(&mut mean_next, wi, nrow);
                }
                for ((h, mj), nj) in m_hat.iter_mut().zip(&mean).zip(&mean_next) {
                    for l in 0..L {
                        h[l] = alpha * mj[l] + beta * nj[l];
                    }
                }
                if scaled {
                    for ((b, mj), nj) in mbar.iter_mut().zip(&mean).zip(&mean_next) {
                        for l in 0..L {
                            b[l] = 0.5 * (mj[l] + nj[l]);
                        }
                    }
                    var.iter_mut().for_each(|v| *v = [0.0; L]);
                    for ((row, nrow), wi) in rows().zip(wsrc) {
                        for ((vj, bj), (&x, &y)) in
                            var.iter_mut().zip(&mbar).zip(row.iter().zip(nrow))
                        {
                            for l in 0..L {
                                let f = 0.5 * wi[l];
                                let (dx, dy) = (x - bj[l], y - bj[l]);
                                vj[l] += f * (dx * dx) + f * (dy * dy);
                            }
                        }
                    }
                }
                let renorm = match s.recenter {
                    Recenter::Running { momentum } if running => Some(momentum),
                    Recenter::Running { .. } => {
                        // Started at the first minibatch's statistics, used as they are.
                        running = true;
                        for (((rm, rv), h), v) in run_mean
                            .iter_mut()
                            .zip(run_var.iter_mut())
                            .zip(&m_hat)
                            .zip(&var)
                        {
                            for l in 0..L {
                                rm[l] = h[l];
                                rv[l] = v[l] * unbias;
                            }
                        }
                        None
                    }
                    _ => None,
                };
                match renorm {
                    None => {
                        for (((aj, cj), h), v) in
                            a.iter_mut().zip(c.iter_mut()).zip(&m_hat).zip(&var)
                        {
                            for l in 0..L {
                                if scaled {
                                    let sd = (v[l] + eps).sqrt();
                                    aj[l] = 1.0 / sd;
                                    cj[l] = -h[l] / sd;
                                } else {
                                    aj[l] = 1.0;
                                    cj[l] = -h[l];
                                }
                            }
                        }
                    }
                    Some(momentum) => {
                        let Renorm { r_max, d_max } = s.renorm;
                        for (((aj, cj), (h, v)), (rm, rv)) in a
                            .iter_mut()
                            .zip(c.iter_mut())
                            .zip(m_hat.iter().zip(&var))
                            .zip(run_mean.iter_mut().zip(run_var.iter_mut()))
                        {
                            for l in 0..L {
                                if scaled {
                                    let sb = (v[l] + eps).sqrt();
                                    let sr = (rv[l] + eps).sqrt();
                                    let r = (sb / sr).clamp(1.0 / r_max, r_max);
                                    let d = ((h[l] - rm[l]) / sr).clamp(-d_max, d_max);
                                    aj[l] = r / sb;
                                    cj[l] = d - r * h[l] / sb;
                                } else {
                                    aj[l] = 1.0;
                                    cj[l] = -rm[l];
                                }
                                rm[l] = (1.0 - momentum) * rm[l] + momentum * h[l];
                                if scaled {
                                    rv[l] = (1.0 - momentum) * rv[l] + momentum * v[l] * unbias;
                                }
                            }
                        }
                    }
                }
            }
            // The TD step of every lane: `td_step`'s formulas.
            for ((uj, tj), aj) in u.iter_mut().zip(&theta).zip(&a) {
                for l in 0..L {
                    uj[l] = tj[l] * aj[l];
                }
            }
            let s0 = lane_dot(&theta, &c);
            g.iter_mut().for_each(|v| *v = [0.0; L]);
            let mut sum_delta = [0.0f64; L];
            for (((row, nrow), wi), &ri) in rows().zip(&w).zip(&self.reward) {
                let v = lane_dot_row(&u, row);
                let vn = lane_dot_row(&u, nrow);
                let mut delta = [0.0f64; L];
                for l in 0..L {
                    let (v, vn) = (v[l] + s0[l], vn[l] + s0[l]);
                    delta[l] = wi[l] * (ri + gamma * vn - v);
                    sum_delta[l] += delta[l];
                }
                axpy_lanes(&mut g, &delta, row);
            }
            for (((tj, aj), cj), gj) in theta.iter_mut().zip(&a).zip(&c).zip(&g) {
                for l in 0..L {
                    tj[l] += s.eta * (aj[l] * gj[l] + cj[l] * sum_delta[l]);
                }
            }
            if t % 256 == 255 {
                for l in 0..L {
                    if stopped[l] {
                        continue;
                    }
                    lane_of(&theta, l, &mut lane_theta);
                    let lv = self.ln_vbar(&lane_theta, &m, &d_exact);
                    if !(lv < ln_v0 + 700.0) {
                        stopped[l] = true;
                        out[l] = self.finish_run(&lane_theta, &m, &d_exact, ln_v0, s, t + 1);
                    }
                }
                if stopped.iter().all(|x| *x) {
                    break;
                }
            }
        }
        for l in 0..L {
            if !stopped[l] {
                lane_of(&theta, l, &mut lane_theta);
                out[l] = self.finish_run(&lane_theta, &m, &d_exact, ln_v0, s, s.iters);
            }
        }
        out
    }

    /// A run's result from its last θ.
    fn finish_run(
        &self,
        theta: &[f64],
        m: &[f64],
        d: &[f64],
        ln_v0: f64,
        s: &SampledSettings,
        updates: u64,
    ) -> SampledRun {
        let ln_vbar = self.ln_vbar(theta, m, d);
        let finite = theta.iter().all(|v| v.is_finite());
        SampledRun {
            ln_vbar: if finite { ln_vbar } else { f64::INFINITY },
            diverged: !finite || !(ln_vbar <= ln_v0 + s.threshold),
            updates,
        }
    }

    /// The entries path: any minibatch (sorted draws from more rows than B, or full
    /// transitions), one seed at a time.
    #[inline(always)]
    fn run_entries(
        &self,
        (alpha, beta): (f64, f64),
        s: &SampledSettings,
        stream: u64,
        mut trace: Option<&mut Vec<u64>>,
    ) -> SampledRun {
        let k = self.k;
        let gamma = s.gamma.unwrap_or(self.problem.gamma);
        let scaled = s.scale == Scale::JointStd;
        let eps = s.norm_eps;
        let m = self.problem.moments.mixture(alpha, beta);
        let d_exact = self.exact_scale(s);
        let mut theta = self.problem.theta0.clone();
        let ln_v0 = self.ln_vbar(&theta, &m, &d_exact);
        let mut rng = ChaCha8Rng::seed_from_u64(stream);
        let mut w = Work::new(k);
        // Exact: the expected recentering (and scale), a = D, c = −D m, throughout.
        for j in 0..k {
            w.a[j] = d_exact[j];
            w.c[j] = -d_exact[j] * m[j];
        }
        // The joint batch of `running` has 2B rows: its variance enters the running
        // average unbiased, × 2B/(2B − 1), as the layer's.
        let unbias = 2.0 * s.batch as f64 / (2.0 * s.batch as f64 - 1.0);
        let mut updates = 0u64;
        for t in 0..s.iters {
            self.draw(
                &mut rng,
                s.batch,
                s.transitions,
                &mut w.batch,
                trace.as_deref_mut(),
            );
            match s.recenter {
                Recenter::Exact => {}
                Recenter::Batch => {
                    self.stats(s.batch, (alpha, beta), scaled, &mut w);
                    Self::set_batch_affine(scaled, eps, &mut w);
                }
                Recenter::StatsBatch { rows } => {
                    let mut sb = std::mem::take(&mut w.stats_batch);
                    self.draw(&mut rng, rows, s.transitions, &mut sb, trace.as_deref_mut());
                    self.stats_of(&sb, rows, (alpha, beta), scaled, &mut w);
                    w.stats_batch = sb;
                    Self::set_batch_affine(scaled, eps, &mut w);
                }
                Recenter::Running { momentum } => {
                    self.stats(s.batch, (alpha, beta), scaled, &mut w);
                    if !w.running {
                        // Started at the first minibatch's statistics, used as they are.
                        w.running = true;
                        for j in 0..k {
                            w.run_mean[j] = w.m_hat[j];
                            w.run_var[j] = w.var[j] * unbias;
                        }
                        Self::set_batch_affine(scaled, eps, &mut w);
                    } else {
                        // The running statistics before this update's (the layer's
                        // renorm): without scaling m̄ replaces m̂; with joint-std
                        // x̂ = r (x − m̂)/ŝ + d, r = clip(ŝ/σ̄), d = clip((m̂ − m̄)/σ̄).
                        let Renorm { r_max, d_max } = s.renorm;
                        for j in 0..k {
                            if scaled {
                                let sb = (w.var[j] + eps).sqrt();
                                let sr = (w.run_var[j] + eps).sqrt();
                                let r = (sb / sr).clamp(1.0 / r_max, r_max);
                                let d = ((w.m_hat[j] - w.run_mean[j]) / sr).clamp(-d_max, d_max);
                                w.a[j] = r / sb;
                                w.c[j] = d - r * w.m_hat[j] / sb;
                            } else {
                                w.a[j] = 1.0;
                                w.c[j] = -w.run_mean[j];
                            }
                            w.run_mean[j] =
                                (1.0 - momentum) * w.run_mean[j] + momentum * w.m_hat[j];
                            if scaled {
                                w.run_var[j] =
                                    (1.0 - momentum) * w.run_var[j] + momentum * w.var[j] * unbias;
                            }
                        }
                    }
                }
            }
            self.td_step(&mut theta, s, gamma, &mut w);
            updates = t + 1;
            // Stop a run that has run away (every 256 updates: the check costs a pass).
            if t % 256 == 255 {
                let l = self.ln_vbar(&theta, &m, &d_exact);
                if !(l < ln_v0 + 700.0) {
                    break;
                }
            }
        }
        let ln_vbar = self.ln_vbar(&theta, &m, &d_exact);
        let finite = theta.iter().all(|v| v.is_finite());
        SampledRun {
            ln_vbar: if finite { ln_vbar } else { f64::INFINITY },
            diverged: !finite || !(ln_vbar <= ln_v0 + s.threshold),
            updates,
        }
    }

    /// θ ← θ + η (1/B) Σ_b δ_b φ̃_b with φ̃ = a ⊙ φ + c: since φ̃ᵀθ = uᵀφ + cᵀθ with
    /// u = a ⊙ θ, and Σ δ φ̃ = a ⊙ Σ δ φ + c Σ δ, each row costs three k-long passes.
    #[inline(always)]
    fn td_step(&self, theta: &mut [f64], s: &SampledSettings, gamma: f64, w: &mut Work) {
        let k = self.k;
        for j in 0..k {
            w.u[j] = theta[j] * w.a[j];
        }
        let s0 = dot(theta, &w.c);
        w.g.iter_mut().for_each(|v| *v = 0.0);
        let mut sum_delta = 0.0;
        let b = &w.batch;
        let table = self.next_table(b);
        for e in 0..b.rows.len() {
            let (i, n) = (b.rows[e], b.next[e]);
            let (row, nrow) = (&self.phi[i * k..(i + 1) * k], &table[n * k..(n + 1) * k]);
            let v = dot(&w.u, row) + s0;
            let vn = dot(&w.u, nrow) + s0;
            let weight = b.counts[e] as f64 * b.rho[e] / s.batch as f64;
            let delta = weight * (b.reward[e] + gamma * vn - v);
            axpy(&mut w.g, delta, row);
            sum_delta += delta;
        }
        for j in 0..k {
            theta[j] += s.eta * (w.a[j] * w.g[j] + w.c[j] * sum_delta);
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
            scale: Scale::None,
            norm_eps: crate::linear::transform::DEFAULT_EPS,
            renorm: Renorm::default(),
            gamma: None,
            transitions: false,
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
        let mut batch = Batch::default();
        let mut total = vec![0u64; 7];
        for _ in 0..2000 {
            s.draw_rows(&mut rng, 64, &mut batch);
            assert_eq!(batch.counts.iter().sum::<u64>(), 64);
            assert!(batch.rows.windows(2).all(|w| w[0] < w[1]));
            for (&i, &c) in batch.rows.iter().zip(&batch.counts) {
                total[i] += c;
            }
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

    /// joint-std: T = 1 with a huge batch is the expected joint-std update (the problem
    /// with features Dφ, Dφ′), for the exact scale and for the batch's own statistics.
    #[test]
    fn joint_std_with_a_huge_batch_is_the_expected_joint_std_update() {
        let p = baird::problem();
        let s = Sampler::new(&p).unwrap();
        let eps = crate::linear::transform::DEFAULT_EPS;
        let scaled = crate::linear::transform::joint_std_scaled(&p, eps).unwrap();
        let (a, b) = (0.3, 0.4);
        let expected = crate::linear::solve::iterate_theta(&scaled, a, b, 1e-3, 1)
            .1
            .ln();
        for (rec, tol) in [(Recenter::Exact, 1e-3), (Recenter::Batch, 1e-2)] {
            let st = SampledSettings {
                scale: Scale::JointStd,
                ..settings(rec, 1 << 20, 1)
            };
            let r = s.run((a, b), &st, 7, None);
            assert!(
                (r.ln_vbar - expected).abs() < tol,
                "{rec:?}: {} vs {expected}",
                r.ln_vbar
            );
        }
        // Without scaling, Baird's features are not standardized: a different update.
        let plain = s.run((a, b), &settings(Recenter::Exact, 1 << 20, 1), 7, None);
        assert!((plain.ln_vbar - expected).abs() > 0.1);
    }

    /// With r_max = 1 and d_max = 0 CrossRenorm's r and d are 1 and 0: `running` is
    /// the batch's own normalization, bit for bit; with loose clipping it is not.
    #[test]
    fn renorm_clipped_to_nothing_is_batch_normalization() {
        let p = baird::problem();
        let s = Sampler::new(&p).unwrap();
        let base = SampledSettings {
            scale: Scale::JointStd,
            ..settings(Recenter::Batch, 16, 2000)
        };
        let running = |renorm| SampledSettings {
            recenter: Recenter::Running { momentum: 0.1 },
            renorm,
            ..base
        };
        let batch = s.run((0.5, 0.5), &base, 11, None);
        let tight = s.run(
            (0.5, 0.5),
            &running(Renorm {
                r_max: 1.0,
                d_max: 0.0,
            }),
            11,
            None,
        );
        assert_eq!(batch, tight);
        let loose = s.run((0.5, 0.5), &running(Renorm::default()), 11, None);
        assert_ne!(batch.ln_vbar, loose.ln_vbar);
    }

    /// joint-std needs the on-policy second moment; a moments file without it is an
    /// error naming the field.
    #[test]
    fn joint_std_without_next_sq_is_an_error() {
        let mut p = baird::problem();
        p.moments.next_sq = None;
        let s = Sampler::new(&p).unwrap();
        let st = SampledSettings {
            scale: Scale::JointStd,
            ..settings(Recenter::Batch, 16, 10)
        };
        let e = s.check(&st).unwrap_err();
        assert!(e.contains("moments.next_sq"), "{e}");
        assert!(s.check(&settings(Recenter::Batch, 16, 10)).is_ok());
    }

    /// The two-state, two-action MDP with state-action features of the mdp tests, with
    /// rewards (so b̂ ≠ 0) and θ₀ ≠ 0.
    fn state_action_mdp() -> crate::linear::mdp::MdpFile {
        let one_hot = |i: usize| (0..4).map(|j| if i == j { 1.0 } else { 0.0 }).collect();
        crate::linear::mdp::MdpFile {
            name: "two".into(),
            gamma: 0.9,
            states: 2,
            actions: 2,
            transitions: vec![
                vec![vec![1.0, 0.0], vec![0.0, 1.0]],
                vec![vec![0.0, 1.0], vec![1.0, 0.0]],
            ],
            rewards: vec![vec![1.0, 2.0], vec![3.0, 4.0]],
            target_policy: vec![vec![1.0, 0.0], vec![0.25, 0.75]],
            behaviour_policy: Some(vec![vec![0.5, 0.5], vec![0.5, 0.5]]),
            state_distribution: Some(vec![0.4, 0.6]),
            state_features: None,
            state_action_features: Some(vec![
                vec![one_hot(0), one_hot(1)],
                vec![one_hot(2), one_hot(3)],
            ]),
            theta0: vec![1.0, -2.0, 0.5, 3.0],
            comment: None,
        }
    }

    /// Full transitions: T = 1 with a huge batch is the expected update, for state
    /// features with ρ = π/μ (Baird: ρ = 0 or 7) and for state-action features (a′ ~ π),
    /// with each recentering's estimate.
    #[test]
    fn transitions_with_a_huge_batch_are_the_expected_update() {
        let baird = baird::mdp();
        let two = state_action_mdp();
        for mdp in [&baird, &two] {
            let p = mdp.to_problem().unwrap();
            let s = Sampler::with_mdp(&p, mdp).unwrap();
            let (a, b) = (0.3, 0.4);
            let expected = crate::linear::solve::iterate_theta(&p, a, b, 0.05, 1)
                .1
                .ln();
            for rec in [
                Recenter::Exact,
                Recenter::Batch,
                Recenter::StatsBatch { rows: 1 << 20 },
            ] {
                let st = SampledSettings {
                    eta: 0.05,
                    transitions: true,
                    ..settings(rec, 1 << 20, 1)
                };
                let r = s.run((a, b), &st, 5, None);
                assert!(
                    (r.ln_vbar - expected).abs() < 5e-3,
                    "{} {rec:?}: {} vs {expected}",
                    mdp.name,
                    r.ln_vbar
                );
            }
            // Without transitions the same problem gives the same expectation.
            let rows = s.run(
                (a, b),
                &SampledSettings {
                    eta: 0.05,
                    ..settings(Recenter::Exact, 1 << 20, 1)
                },
                5,
                None,
            );
            assert!((rows.ln_vbar - expected).abs() < 5e-3);
        }
    }

    /// Baird under transitions: TD without recentering diverges, the exact recentering
    /// at (½, ½) converges; the trace holds B (s, a, s′) per update, with ρ's actions.
    #[test]
    fn baird_transitions_verdicts_and_trace() {
        let mdp = baird::mdp();
        let p = mdp.to_problem().unwrap();
        let s = Sampler::with_mdp(&p, &mdp).unwrap();
        let st = SampledSettings {
            transitions: true,
            ..settings(Recenter::Exact, 256, 60_000)
        };
        assert!(s.run((0.0, 0.0), &st, 1, None).diverged);
        assert!(!s.run((0.5, 0.5), &st, 1, None).diverged);
        let mut tr = Vec::new();
        let short = SampledSettings { iters: 10, ..st };
        s.run((0.5, 0.5), &short, 2, Some(&mut tr));
        assert_eq!(s.trace_columns(&short), 3);
        assert_eq!(tr.len(), 10 * 256 * 3);
        for d in tr.chunks(3) {
            let (st, a, next) = (d[0], d[1], d[2]);
            assert!(st < 7 && a < 2);
            // Solid goes to state 7; dashed to one of states 1–6.
            assert!(if a == 1 { next == 6 } else { next < 6 }, "{d:?}");
        }
        let solid = tr.chunks(3).filter(|d| d[1] == 1).count() as f64 / 2560.0;
        assert!((solid - 1.0 / 7.0).abs() < 0.03, "{solid}");
    }

    /// Transitions need the behaviour policy, and μ > 0 wherever π > 0; a problem
    /// without its MDP cannot draw them. The errors name the field.
    #[test]
    fn transitions_errors_name_the_field() {
        let mut mdp = baird::mdp();
        mdp.state_distribution = Some(vec![1.0 / 7.0; 7]);
        let p = mdp.to_problem().unwrap();
        let mut no_mu = mdp.clone();
        no_mu.behaviour_policy = None;
        let e = Sampler::with_mdp(&p, &no_mu).err().unwrap();
        assert!(
            e.contains("behaviour_policy") && e.contains("missing"),
            "{e}"
        );
        let mut blind = mdp.clone();
        blind.behaviour_policy = Some(vec![vec![1.0, 0.0]; 7]);
        let p2 = blind.to_problem().unwrap();
        let e = Sampler::with_mdp(&p2, &blind).err().unwrap();
        assert!(
            e.contains("behaviour_policy[0][1]") && e.contains("ρ = π/μ"),
            "{e}"
        );
        let s = Sampler::new(&p).unwrap();
        let st = SampledSettings {
            transitions: true,
            ..settings(Recenter::Batch, 16, 10)
        };
        assert!(s.check(&st).unwrap_err().contains("--transitions"));
    }

    /// A pixel's seeds four at a time in SIMD lanes give each seed the bits of its own
    /// run, for every recentering, with and without joint-std, from tables (B = 64) and
    /// by BTPE (B = 4096, tables too large), and the remainder of a group of four.
    #[test]
    fn lanes_give_each_seed_the_bits_of_its_own_run() {
        let p =
            crate::linear::random::random_baird(8, crate::linear::random::FeatureDist::Uniform, 1)
                .to_problem()
                .unwrap();
        let s = Sampler::new(&p).unwrap();
        let streams: Vec<u64> = (0..6).map(|i| stream_seed(9, 3, i)).collect();
        for batch in [64, 4096] {
            for rec in [
                Recenter::Exact,
                Recenter::Batch,
                Recenter::Running { momentum: 0.1 },
                Recenter::StatsBatch { rows: 32 },
                Recenter::StatsBatch { rows: 3 },
            ] {
                for scale in [Scale::None, Scale::JointStd] {
                    let st = SampledSettings {
                        eta: 5e-3,
                        scale,
                        ..settings(rec, batch, if batch > 1000 { 300 } else { 3000 })
                    };
                    let many = s.run_seeds((0.4, 0.7), &st, &streams);
                    for (r, &st_) in many.iter().zip(&streams) {
                        let one = s.run((0.4, 0.7), &st, st_, None);
                        assert_eq!(
                            r.ln_vbar.to_bits(),
                            one.ln_vbar.to_bits(),
                            "{batch} {rec:?} {scale:?}"
                        );
                        assert_eq!((r.diverged, r.updates), (one.diverged, one.updates));
                    }
                }
            }
        }
        assert!(s.table(64).is_some() && s.table(4096).is_none());
    }

    /// The tables' counts follow the multinomial: per row the mean B·dᵢ and the
    /// variance B·dᵢ(1 − dᵢ), on unequal weights; every minibatch sums to B.
    #[test]
    fn table_counts_are_multinomial() {
        let w = [0.05, 0.3, 0.15, 0.4, 0.1];
        let t = CountTable::new(&w, 64);
        let mut rngs = [ChaCha8Rng::seed_from_u64(1), ChaCha8Rng::seed_from_u64(2)];
        let mut counts = vec![[0u64; 2]; 5];
        let (reps, mut sum, mut sq) = (40_000, [0.0; 5], [0.0; 5]);
        for _ in 0..reps {
            t.draw_lanes(&mut rngs, &mut counts);
            for l in 0..2 {
                assert_eq!(counts.iter().map(|c| c[l]).sum::<u64>(), 64);
            }
            for (i, c) in counts.iter().enumerate() {
                for l in 0..2 {
                    sum[i] += c[l] as f64;
                    sq[i] += (c[l] * c[l]) as f64;
                }
            }
        }
        let n = 2.0 * reps as f64;
        for i in 0..5 {
            let mean = sum[i] / n;
            let var = sq[i] / n - mean * mean;
            let (m0, v0) = (64.0 * w[i], 64.0 * w[i] * (1.0 - w[i]));
            assert!(
                (mean - m0).abs() < 4.0 * (v0 / n).sqrt() + 1e-9,
                "row {i}: mean {mean} vs {m0}"
            );
            assert!(
                (var / v0 - 1.0).abs() < 0.03,
                "row {i}: variance {var} vs {v0}"
            );
        }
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
