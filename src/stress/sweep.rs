//! The sweep itself: MDP `i` of family F is generated from `mdp_seed(seed, i)`, reduced
//! to a [`Problem`] and its growth rate evaluated at every point (α, β) — the same rate
//! and verdict as `phase-diagram` ([`crate::linear::growth_rate`]).
//!
//! Work is split into index ranges: `--shard I/N` takes the I-th of N contiguous slices
//! of 0..count, and a run processes its slice in chunks (rayon over MDPs inside a chunk,
//! faer at `Par::Seq`), so no result depends on shards, chunks or threads.
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::families::{Family, FamilySpec, MdpSettings};
use crate::linear::points::point_name;
use crate::linear::{
    growth_rate, lambda_star, mdp::MdpFile, AlgorithmProblem, AlgorithmSettings, Problem,
    SolveSettings, Variant,
};

/// One recentering point `m = α E[φ] + β E[φ']`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub name: String,
    pub alpha: f64,
    pub beta: f64,
}

impl Point {
    pub fn new(alpha: f64, beta: f64) -> Point {
        Point {
            name: point_name(alpha, beta),
            alpha,
            beta,
        }
    }

    /// (0, 0): no normalization, the baseline every other point is compared with.
    pub fn is_none(&self) -> bool {
        self.alpha == 0.0 && self.beta == 0.0
    }
}

/// Parse `a:b,a:b,...`; add `line` points on α + β = 1 (α = i/(line−1)), drop exact
/// duplicates, and put (0, 0) first (added when absent: it is the baseline).
pub fn parse_points(list: &str, line: usize) -> Result<Vec<Point>, String> {
    parse_points_of("--points", list, line)
}

/// [`parse_points`] of the value of `flag` (errors name it): at most
/// [`MAX_POINTS`](crate::limits::MAX_POINTS) points with the line's.
pub fn parse_points_of(flag: &str, list: &str, line: usize) -> Result<Vec<Point>, String> {
    points_of(flag, &parse_pairs(flag, list, line)?, line)
}

/// The `(α, β)` items of a list `a:b,a:b,...` given to `flag` (errors name it and the
/// item), finite; with `line` more to come, at most
/// [`MAX_POINTS`](crate::limits::MAX_POINTS) in all.
pub fn parse_pairs(flag: &str, list: &str, line: usize) -> Result<Vec<(f64, f64)>, String> {
    let bad = |item: &str, why: &str| {
        format!("{flag} {list:?}: item {item:?} {why}, expected a:b,a:b,... with finite numbers")
    };
    check_point_count(flag, list.split(',').count(), line)?;
    let mut pairs = Vec::new();
    for item in list.split(',') {
        let item = item.trim();
        let parts: Vec<&str> = item.split(':').collect();
        if parts.len() != 2 {
            return Err(bad(item, "is not of the form a:b"));
        }
        let a: f64 = parts[0]
            .trim()
            .parse()
            .map_err(|_| bad(item, "has a non-numeric α"))?;
        let b: f64 = parts[1]
            .trim()
            .parse()
            .map_err(|_| bad(item, "has a non-numeric β"))?;
        if !a.is_finite() || !b.is_finite() {
            return Err(bad(item, "is not finite"));
        }
        pairs.push((a, b));
    }
    Ok(pairs)
}

/// `items` points given to `flag` and `line` on the line: at most
/// [`MAX_POINTS`](crate::limits::MAX_POINTS) in all.
fn check_point_count(flag: &str, items: usize, line: usize) -> Result<(), String> {
    use crate::limits::{at_most, MAX_POINTS};
    at_most("--line", line, MAX_POINTS).map_err(|e| e.to_string())?;
    if items.saturating_add(line) > MAX_POINTS {
        return Err(format!(
            "{flag} and --line: {items} + {line} points exceed the limit of {MAX_POINTS} \
             (docs/cli.md, Limits)"
        ));
    }
    Ok(())
}

/// The points of a sweep: `pairs` (given to `flag`: errors name it and the index) and
/// `line` points on α + β = 1 (α = i/(line−1)), exact duplicates dropped, (0, 0) first
/// (added when absent: it is the baseline).
pub fn points_of(flag: &str, pairs: &[(f64, f64)], line: usize) -> Result<Vec<Point>, String> {
    check_point_count(flag, pairs.len(), line)?;
    if let Some((i, (a, b))) = pairs
        .iter()
        .enumerate()
        .find(|(_, (a, b))| !a.is_finite() || !b.is_finite())
    {
        return Err(format!(
            "{flag}[{i}]: (α, β) = ({a}, {b}) is not finite, expected finite numbers"
        ));
    }
    let mut points: Vec<Point> = pairs.iter().map(|&(a, b)| Point::new(a, b)).collect();
    if line == 1 {
        return Err(
            "--line: value 1 is invalid, expected 0 (no line) or K ≥ 2 points on α + β = 1".into(),
        );
    }
    for i in 0..line {
        let alpha = i as f64 / (line - 1) as f64;
        points.push(Point::new(alpha, 1.0 - alpha));
    }
    // Exact duplicates by value (−0 is 0), in linear time: a million points stay fast.
    let key = |p: &Point| ((p.alpha + 0.0).to_bits(), (p.beta + 0.0).to_bits());
    let mut out: Vec<Point> = vec![Point::new(0.0, 0.0)];
    let mut seen: std::collections::HashSet<(u64, u64)> = out.iter().map(key).collect();
    for p in points {
        if seen.insert(key(&p)) {
            out.push(p);
        }
    }
    Ok(out)
}

/// Everything that determines a sweep's results (two outputs merge only if equal).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepConfig {
    pub families: Vec<Family>,
    /// The settings every family draws with; flattened, so summary.json lists them
    /// beside `families`.
    #[serde(flatten)]
    pub mdp: MdpSettings,
    /// MDPs per family.
    pub count: u64,
    pub seed: u64,
    pub eta: f64,
    pub marginal_tol: f64,
    pub points: Vec<Point>,
    /// Counterexample files written per family (the summary counts all of them).
    pub max_counterexamples: usize,
    /// The feature and update variant (`--scale`, `--feature-norm`, `--norm-eps`,
    /// `--l2`); None, and absent from summary.json, for the default.
    #[serde(flatten, default, skip_serializing_if = "Option::is_none")]
    pub variant: Option<Variant>,
    /// Whether λ* (the least stabilizing ℓ2) is computed per MDP and point.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub lambda_star: bool,
    /// The expected update whose rate is taken (`--algorithm`); None, and absent from
    /// summary.json, for TD(0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub algorithm: Option<AlgorithmSettings>,
    /// Also sampled TD per MDP and point (`--sampled`): the exact recentering against
    /// an estimated one, on the same minibatches. None, and absent, without.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sampled: Option<SampledStress>,
}

/// `stress --sampled RECENTER`: S seeds of T minibatch TD(0) updates of B rows per MDP
/// and point, with the exact mean and with `recenter` (`batch`, `running`,
/// `stats-batch:N`), seed s of both on the same stream (the same minibatches).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampledStress {
    pub recenter: String,
    pub momentum: f64,
    pub batch: u64,
    pub seeds: u64,
    pub iters: u64,
    pub threshold: f64,
}

impl SampledStress {
    /// The settings of its runs under `recenter` (η of the sweep; joint-std if the
    /// sweep's variant has it).
    pub fn settings(
        &self,
        recenter: crate::linear::sampled::Recenter,
        eta: f64,
        variant: Option<&crate::linear::Variant>,
    ) -> crate::linear::sampled::SampledSettings {
        crate::linear::sampled::SampledSettings {
            eta,
            iters: self.iters,
            batch: self.batch,
            recenter,
            threshold: self.threshold,
            scale: variant.map_or(crate::linear::Scale::None, |v| v.scale),
            norm_eps: variant.map_or(crate::linear::transform::DEFAULT_EPS, |v| v.norm_eps),
            renorm: Default::default(),
            gamma: None,
            transitions: false,
        }
    }

    /// The estimated recentering, parsed.
    pub fn estimate(&self) -> Result<crate::linear::sampled::Recenter, String> {
        let r = crate::linear::sampled::Recenter::parse(&self.recenter, self.momentum)
            .map_err(|e| e.replace("--recenter", "--sampled"))?;
        if r == crate::linear::sampled::Recenter::Exact {
            return Err(
                "--sampled \"exact\": the exact recentering is the baseline every MDP runs; expected batch, running or stats-batch:N".into(),
            );
        }
        Ok(r)
    }

    /// Per point of `config`, the fractions of seeds that diverge with the exact mean
    /// and with the estimate, [exact₀, estimated₀, exact₁, …], for MDP `index` of
    /// `family` reduced to `problem` (the raw reduction: no ℓ2 or layernorm).
    pub fn fractions(
        &self,
        config: &SweepConfig,
        family: super::families::Family,
        index: u64,
        problem: &Problem,
    ) -> Vec<f64> {
        use crate::linear::sampled::{stream_seed, Recenter, Sampler};
        let sampler = Sampler::new(problem).expect("an MDP's problem has rows");
        let estimate = self.estimate().expect("validated");
        let variant = config.variant.as_ref();
        let exact = self.settings(Recenter::Exact, config.eta, variant);
        let est = self.settings(estimate, config.eta, variant);
        // One stream family per (family, MDP), one stream per (point, seed).
        let root = super::families::mdp_seed(config.seed, index)
            ^ (family as u64 + 1).wrapping_mul(0xA24B_AED4_963E_E407);
        let mut out = Vec::with_capacity(2 * config.points.len());
        for (p, pt) in config.points.iter().enumerate() {
            let streams: Vec<u64> = (0..self.seeds)
                .map(|seed| stream_seed(root, p as u64, seed))
                .collect();
            let diverged = |s: &crate::linear::sampled::SampledSettings| {
                let runs = sampler.run_seeds((pt.alpha, pt.beta), s, &streams);
                runs.iter().filter(|r| r.diverged).count() as f64 / self.seeds as f64
            };
            out.push(diverged(&exact));
            out.push(diverged(&est));
        }
        out
    }
}

impl SweepConfig {
    pub fn spec(&self, family: Family) -> FamilySpec {
        FamilySpec {
            family,
            mdp: self.mdp,
        }
    }

    /// MDP `mdp` reduced under the config's variant: the problem the verdict is taken
    /// on (layernorm, joint-std and ℓ2 applied), and, with `--lambda-star`, the one λ*
    /// is computed on (without ℓ2). Errors name no file: the caller does.
    pub fn problems(&self, mdp: &MdpFile) -> Result<(Problem, Option<Problem>), String> {
        let Some(v) = &self.variant else {
            let p = mdp.to_problem().map_err(|e| e.to_string())?;
            return Ok(if self.lambda_star {
                (p.clone(), Some(p))
            } else {
                (p, None)
            });
        };
        let features = v.features_mdp(mdp).map_err(|e| e.to_string())?;
        let run = v
            .regularized(std::borrow::Cow::Borrowed(&features))
            .into_owned();
        Ok((run, self.lambda_star.then_some(features)))
    }

    /// The growth rates (and λ*) a run over `rows` MDPs of every family holds in
    /// memory, at most [`MAX_STRESS_VALUES`](crate::limits::MAX_STRESS_VALUES); `what`
    /// names the run in the error (e.g. `--count 10 (--shard 0/2)`).
    pub fn check_values(&self, what: &str, rows: u64) -> Result<(), String> {
        use crate::limits::MAX_STRESS_VALUES;
        let per_mdp = self.points.len() as u128
            * self.families.len() as u128
            * if self.lambda_star { 2 } else { 1 };
        let values = rows as u128 * per_mdp;
        if values > MAX_STRESS_VALUES {
            return Err(format!(
                "{what}: {rows} MDPs × {} points × {} families{} are {values} values, \
                 above the limit of {MAX_STRESS_VALUES} (docs/cli.md, Limits); use --shard I/N",
                self.points.len(),
                self.families.len(),
                if self.lambda_star { " × 2 (λ*)" } else { "" }
            ));
        }
        Ok(())
    }

    /// What `--search` keeps of every start (its climbed MDP and its rates), at most
    /// [`MAX_STRESS_VALUES`](crate::limits::MAX_STRESS_VALUES) numbers.
    pub fn check_search_values(&self) -> Result<(), String> {
        use crate::limits::MAX_STRESS_VALUES;
        let starts = self.count as u128 * self.families.len() as u128;
        let values = starts * (self.mdp.mdp_entries() + 2 * self.points.len() as u128);
        if values > MAX_STRESS_VALUES {
            return Err(format!(
                "--count {} (--search): {starts} starts keep {values} numbers (each its climbed \
                 MDP), above the limit of {MAX_STRESS_VALUES} (docs/cli.md, Limits)",
                self.count
            ));
        }
        Ok(())
    }

    pub fn solve_settings(&self) -> SolveSettings {
        SolveSettings {
            eta: self.eta,
            marginal_tol: self.marginal_tol,
            ..SolveSettings::default()
        }
    }
}

/// `--shard I/N` (I counted from 0): the I-th of N contiguous slices of 0..count.
pub fn parse_shard(s: &str) -> Result<(u64, u64), String> {
    let bad = |why: &str| format!("--shard {s:?}: {why}, expected I/N with 0 ≤ I < N");
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| bad("is not of the form I/N"))?;
    let i: u64 = i
        .trim()
        .parse()
        .map_err(|_| bad("I is not a non-negative integer"))?;
    let n: u64 = n
        .trim()
        .parse()
        .map_err(|_| bad("N is not a positive integer"))?;
    if n == 0 {
        return Err(bad("N is 0"));
    }
    if i >= n {
        return Err(bad(&format!("I = {i} is outside 0..={}", n - 1)));
    }
    Ok((i, n))
}

/// The index range of shard I of N over `count` MDPs.
pub fn shard_range(count: u64, shard: (u64, u64)) -> (u64, u64) {
    let at = |i: u64| ((count as u128 * i as u128) / shard.1 as u128) as u64;
    (at(shard.0), at(shard.0 + 1))
}

impl SweepConfig {
    /// The growth rate, raw rate and verdict of `problem` (from [`SweepConfig::problems`])
    /// at (α, β) under the config's algorithm.
    pub fn rate(
        &self,
        problem: &Problem,
        alpha: f64,
        beta: f64,
        settings: &SolveSettings,
    ) -> (f64, f64, crate::linear::Verdict) {
        match self.algorithm.filter(|a| !a.is_td0()) {
            None => growth_rate(problem, alpha, beta, settings),
            Some(a) => match AlgorithmProblem::new(problem, a, 0.0) {
                Ok(ap) => ap.growth_rate(problem, alpha, beta, settings),
                // Validated against the families before the run: unreachable in practice.
                Err(_) => (f64::NAN, f64::NAN, crate::linear::Verdict::Diverges),
            },
        }
    }

    /// Growth rates of one problem at every point, under the config's algorithm.
    pub fn rates(&self, problem: &Problem, settings: &SolveSettings) -> Vec<f64> {
        match self.algorithm.filter(|a| !a.is_td0()) {
            None => rates_of(problem, &self.points, settings),
            Some(a) => {
                let ap = AlgorithmProblem::new(problem, a, 0.0);
                self.points
                    .iter()
                    .map(|p| match &ap {
                        Ok(ap) => ap.growth_rate(problem, p.alpha, p.beta, settings).0,
                        Err(_) => f64::NAN,
                    })
                    .collect()
            }
        }
    }
}

/// TD(0)'s growth rates of one problem at every point.
pub fn rates_of(problem: &Problem, points: &[Point], settings: &SolveSettings) -> Vec<f64> {
    points
        .iter()
        .map(|p| growth_rate(problem, p.alpha, p.beta, settings).0)
        .collect()
}

/// Rates of MDPs lo..hi of one family, row-major (MDP, point), in parallel over MDPs.
pub fn run_range(config: &SweepConfig, family: Family, lo: u64, hi: u64) -> Vec<f64> {
    run_range_full(config, family, lo, hi).0
}

/// Rates of MDPs lo..hi (as [`run_range`]) under the config's variant, and their λ*
/// (same layout) when the config asks for it.
pub fn run_range_full(
    config: &SweepConfig,
    family: Family,
    lo: u64,
    hi: u64,
) -> (Vec<f64>, Option<Vec<f64>>) {
    let spec = config.spec(family);
    let settings = config.solve_settings();
    let rows: Vec<(Vec<f64>, Vec<f64>)> = (lo..hi)
        .into_par_iter()
        .map(|i| {
            // Family MDPs are valid, and a validated variant applies to any MDP.
            let (problem, base) = config
                .problems(&spec.generate(config.seed, i))
                .expect("family MDPs are valid");
            let lambdas = match base {
                Some(base) => config
                    .points
                    .iter()
                    .map(|p| lambda_star(&base, p.alpha, p.beta, &settings))
                    .collect(),
                None => Vec::new(),
            };
            (config.rates(&problem, &settings), lambdas)
        })
        .collect();
    let lambdas = config
        .lambda_star
        .then(|| rows.iter().flat_map(|r| r.1.iter().copied()).collect());
    (rows.into_iter().flat_map(|r| r.0).collect(), lambdas)
}
