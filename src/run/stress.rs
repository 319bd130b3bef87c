//! The random-MDP stress sweep as a typed request: what `crossnorm stress` and the
//! Python `stress()` both build, validate and execute (neither parses the other's
//! arguments).
//!
//! ```text
//! let settings = StressSettings { lambda_star: true, ..StressSettings::new(families, 6, 4, 1000) };
//! let request = StressRequest { settings };
//! let output = request.execute()?;   // rates, λ*, counterexamples, summary: no disk
//! output.write(out_dir)?;            // the output directory
//! ```
//!
//! A shell that evaluates the MDPs in its own chunks (the CLI, to write a readable
//! partial result after each; Python, to answer Ctrl-C between them) uses the steps of
//! [`StressJob`] instead: [`StressJob::next`], [`StressJob::evaluate`] (pure, any
//! thread), [`StressJob::absorb`], [`StressJob::summary`] and [`StressJob::finish`]. MDP
//! `i`'s rates depend only on (seed, i), so no result depends on the chunks.
use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Result};

use crate::linear::points::PAPER_POINTS;
use crate::linear::random::FeatureDist;
use crate::linear::{AlgorithmSettings, SolveSettings, Variant};
use crate::stress::families::{Family, FeatureKind, MdpSettings};
use crate::stress::run::{build_summary, find_counterexamples, Counterexample, SweepDir};
use crate::stress::summary::{family_stats_with, Summary, Timing};
use crate::stress::sweep::{points_of, run_range_full, shard_range, SampledStress, SweepConfig};

/// The family named `name` (`dense`, `sparse`, `star`, `near-on-policy`).
pub fn family(name: &str) -> Result<Family> {
    Ok(match name {
        "dense" => Family::Dense,
        "sparse" => Family::Sparse,
        "star" => Family::Star,
        "near-on-policy" => Family::NearOnPolicy,
        _ => bail!("--family: unknown family {name:?}, expected dense, sparse, star or near-on-policy (comma-separated)"),
    })
}

/// The families of a comma-separated list (`--family dense,star`), each once.
pub fn parse_families(list: &str) -> Result<Vec<Family>> {
    let mut out = Vec::new();
    for name in list.split(',').map(str::trim) {
        let f = family(name)?;
        if !out.contains(&f) {
            out.push(f);
        }
    }
    Ok(out)
}

/// Shard `index` (from 0) of `count`: the index-th of `count` contiguous slices of the
/// MDP indices 0..count MDPs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    /// `I/N`, as summary.json's `shard` records it.
    pub fn label(&self) -> String {
        format!("{}/{}", self.index, self.count)
    }
}

/// Everything a sweep is run with: the families and their MDPs, the points, the solver
/// settings, the variant and the algorithm. [`StressSettings::new`] gives the CLI's
/// defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct StressSettings {
    /// The families swept, in order (a family given twice is swept once).
    pub families: Vec<Family>,
    /// States, actions, features, their kind and law, γ, reach, mix, concentration.
    pub mdp: MdpSettings,
    /// MDPs per family.
    pub count: u64,
    /// Root seed: MDP i is drawn from a seed derived from (seed, i) alone.
    pub seed: u64,
    /// The points (α, β) given (`--points`); (0, 0), the baseline, is always added.
    pub points: Vec<(f64, f64)>,
    /// Also this many points on the line α + β = 1 (`--line`; 0 for none).
    pub line: usize,
    /// Step size η.
    pub eta: f64,
    /// Counterexample files kept per family (the summary counts every diverging MDP).
    pub max_counterexamples: usize,
    /// Run only this slice of the MDP indices (`--shard I/N`).
    pub shard: Option<Shard>,
    /// The feature and update variant (`--scale`, `--feature-norm`, `--norm-eps`, `--l2`).
    pub variant: Variant,
    /// Also λ*, the least ℓ2 that makes each MDP converge at each point.
    pub lambda_star: bool,
    /// The expected update whose growth rate is taken (`--algorithm` and its
    /// parameters; TD(0) by default).
    pub algorithm: AlgorithmSettings,
    /// Also sampled TD per MDP and point, exact against estimated recentering
    /// (`--sampled RECENTER`).
    pub sampled: Option<SampledStress>,
}

/// The CLI's defaults of the MDP settings (`--actions 2 --feature-kind state
/// --feature-dist gaussian --gamma 0.99 --reach 2 --mix 0.01 --concentration 0.3`).
pub fn default_mdp(states: usize, features: usize) -> MdpSettings {
    MdpSettings {
        states,
        actions: 2,
        features,
        feature_kind: FeatureKind::State,
        feature_dist: FeatureDist::Gaussian,
        gamma: 0.99,
        reach: 2,
        mix: 0.01,
        concentration: 0.3,
    }
}

impl StressSettings {
    /// `count` MDPs of `states` states and `features` features per family, everything
    /// else the CLI's default (the paper's named points, η = 10⁻³, seed 0, 200
    /// counterexamples per family, no shard, no variant, no λ*).
    pub fn new(families: Vec<Family>, states: usize, features: usize, count: u64) -> Self {
        StressSettings {
            families,
            mdp: default_mdp(states, features),
            count,
            seed: 0,
            points: PAPER_POINTS.iter().map(|p| (p.alpha, p.beta)).collect(),
            line: 0,
            eta: SolveSettings::default().eta,
            max_counterexamples: 200,
            shard: None,
            variant: Variant::default(),
            lambda_star: false,
            algorithm: AlgorithmSettings::default(),
            sampled: None,
        }
    }

    /// The sweep's config from the settings, checked: every one-line error names the
    /// flag (as the CLI spells it) and the value. Sizes are checked before anything is
    /// allocated. The shard and the size of the run's results are [`validate`]'s.
    ///
    /// [`validate`]: StressSettings::validate
    pub fn config(&self) -> Result<SweepConfig> {
        if self.families.is_empty() {
            bail!("--family: no family given, expected dense, sparse, star or near-on-policy (comma-separated)");
        }
        let mut families = Vec::new();
        for &f in &self.families {
            if !families.contains(&f) {
                families.push(f);
            }
        }
        if self.count == 0 {
            bail!("--count: value 0 is invalid, expected at least 1 MDP");
        }
        crate::limits::at_most("--count", self.count, crate::limits::MAX_COUNT)?;
        if !(self.eta.is_finite() && self.eta > 0.0) {
            bail!(
                "--eta: value {} is invalid, expected a finite step size > 0",
                self.eta
            );
        }
        self.mdp.check_limits().map_err(anyhow::Error::msg)?;
        let points = points_of("--points", &self.points, self.line).map_err(anyhow::Error::msg)?;
        self.variant.validate().map_err(anyhow::Error::msg)?;
        let algorithm = &self.algorithm;
        algorithm.validate().map_err(anyhow::Error::msg)?;
        if !algorithm.is_td0() {
            let name = algorithm.algorithm.name();
            if self.lambda_star {
                bail!("--lambda-star: defined for --algorithm td0 only, not {name}");
            }
            if self.variant.l2 != 0.0 {
                bail!("--l2: not combined with --algorithm {name} in stress (phase-diagram takes both)");
            }
        }
        if let Some(sc) = &self.sampled {
            sc.estimate().map_err(anyhow::Error::msg)?;
            if sc.batch == 0 {
                bail!("--sampled-batch: value 0 is invalid, expected B ≥ 1 rows");
            }
            crate::limits::at_most(
                "--sampled-batch",
                sc.batch,
                crate::linear::sampled::MAX_BATCH,
            )?;
            if sc.seeds == 0 {
                bail!("--sampled-seeds: value 0 is invalid, expected S ≥ 1 seeds");
            }
            crate::limits::at_most("--sampled-seeds", sc.seeds, crate::run::sampled::MAX_SEEDS)?;
            if sc.iters == 0 {
                bail!("--sampled-iters: value 0 is invalid, expected a positive number of updates");
            }
            if !(sc.threshold.is_finite() && sc.threshold > 0.0) {
                bail!(
                    "--sampled-threshold: value {} is invalid, expected a finite growth of ln V̄ > 0",
                    sc.threshold
                );
            }
            let v = &self.variant;
            if v.feature_norm != crate::linear::FeatureNorm::None || v.l2 != 0.0 {
                bail!("--sampled: not combined with --feature-norm or --l2 (sampled TD takes --scale only)");
            }
            if !self.algorithm.is_td0() {
                bail!(
                    "--sampled: sampled TD is TD(0), not --algorithm {}",
                    self.algorithm.algorithm.name()
                );
            }
            if let Some(s) = self.shard {
                bail!(
                    "--shard {}: a sampled sweep (--sampled) is not sharded; run it whole",
                    s.label()
                );
            }
        }
        let config = SweepConfig {
            families,
            mdp: self.mdp,
            count: self.count,
            seed: self.seed,
            eta: self.eta,
            marginal_tol: SolveSettings::default().marginal_tol,
            points,
            max_counterexamples: self.max_counterexamples,
            variant: Some(self.variant).filter(|v| !v.is_default()),
            lambda_star: self.lambda_star,
            algorithm: Some(self.algorithm).filter(|a| !a.is_td0()),
            sampled: self.sampled.clone(),
        };
        for &f in &config.families {
            config.spec(f).validate().map_err(anyhow::Error::msg)?;
        }
        Ok(config)
    }

    /// The MDP indices swept: the shard's slice of 0..count, or all of them.
    pub fn range(&self) -> Result<(u64, u64)> {
        match self.shard {
            None => Ok((0, self.count)),
            Some(s) if s.count == 0 || s.index >= s.count => {
                bail!("--shard \"{}\": expected I/N with 0 ≤ I < N", s.label())
            }
            Some(s) => Ok(shard_range(self.count, (s.index, s.count))),
        }
    }

    /// Check every setting ([`StressSettings::config`], the shard, and the results the
    /// run holds in memory).
    pub fn validate(&self) -> Result<()> {
        self.checked().map(drop)
    }

    fn checked(&self) -> Result<(SweepConfig, (u64, u64))> {
        let config = self.config()?;
        let range = self.range()?;
        let what = match self.shard {
            Some(s) => format!("--count {} --shard {}", self.count, s.label()),
            None => format!("--count {}", self.count),
        };
        config
            .check_values(&what, range.1 - range.0)
            .map_err(anyhow::Error::msg)?;
        Ok((config, range))
    }
}

/// A stress job: the settings.
#[derive(Clone, Debug)]
pub struct StressRequest {
    pub settings: StressSettings,
}

/// One evaluated chunk: MDPs `lo..hi` of `family`, their growth rates (row-major, one
/// row per MDP, one column per point) and λ* (the same layout) when asked for.
pub struct Chunk {
    pub family: Family,
    pub lo: u64,
    pub hi: u64,
    pub rates: Vec<f64>,
    pub lambdas: Option<Vec<f64>>,
    /// With `--sampled`: per MDP and point the fractions of seeds diverging with the
    /// exact and with the estimated mean (row-major, 2 columns per point).
    pub sampled: Option<Vec<f64>>,
}

/// What one family's MDPs gave so far.
struct FamilyRun {
    family: Family,
    rates: Vec<f64>,
    lambdas: Vec<f64>,
    sampled: Vec<f64>,
    saved: Vec<Counterexample>,
}

/// A validated request being run, a chunk of MDPs at a time.
pub struct StressJob {
    config: SweepConfig,
    shard: Option<String>,
    range: (u64, u64),
    /// The families started, in order (the last is being run).
    runs: Vec<FamilyRun>,
    /// The next MDP of the last family started.
    at: u64,
    done: u64,
    started: Instant,
}

impl StressRequest {
    /// Validate the settings ([`StressSettings::validate`]) and start the job.
    pub fn prepare(&self) -> Result<StressJob> {
        let (config, range) = self.settings.checked()?;
        Ok(StressJob {
            config,
            shard: self.settings.shard.map(|s| s.label()),
            range,
            runs: Vec::new(),
            at: range.0,
            done: 0,
            started: Instant::now(),
        })
    }

    /// The whole job in chunks of about a second, with the current thread pool: rates,
    /// λ*, counterexamples (each confirmed), summary. Nothing touches the disk.
    pub fn execute(&self) -> Result<StressOutput> {
        let mut job = self.prepare()?;
        let mut chunks = Chunking::default();
        while let Some((family, lo, hi)) = job.next(chunks.len) {
            let t = Instant::now();
            let chunk = job.evaluate(family, lo, hi);
            chunks.after(hi - lo, t.elapsed().as_secs_f64());
            job.absorb(chunk)?;
        }
        Ok(job.finish(rayon::current_num_threads()))
    }
}

/// Chunk lengths that aim at `target_seconds` per chunk, within `min..=max` MDPs.
#[derive(Clone, Copy, Debug)]
pub struct Chunking {
    /// The next chunk's length.
    pub len: u64,
    pub target_seconds: f64,
    pub min: u64,
    pub max: u64,
}

impl Default for Chunking {
    /// The CLI's: 2048 MDPs first, then about 1 s per chunk (summary.json stays fresh
    /// without costing throughput), 256 to 2²⁰ MDPs.
    fn default() -> Self {
        Chunking {
            len: 2048,
            target_seconds: 1.0,
            min: 256,
            max: 1 << 20,
        }
    }
}

impl Chunking {
    /// The next length after a chunk of `len` MDPs took `seconds`.
    pub fn after(&mut self, len: u64, seconds: f64) {
        self.len = ((len as f64 * self.target_seconds / seconds.max(1e-3)) as u64)
            .clamp(self.min, self.max);
    }
}

impl StressJob {
    pub fn config(&self) -> &SweepConfig {
        &self.config
    }

    /// The MDP indices swept (of every family).
    pub fn range(&self) -> (u64, u64) {
        self.range
    }

    /// MDPs to evaluate in all (every family), and evaluated so far.
    pub fn planned(&self) -> u64 {
        (self.range.1 - self.range.0) * self.config.families.len() as u64
    }

    pub fn done(&self) -> u64 {
        self.done
    }

    /// The next MDPs to evaluate, at most `len` (at least one) of one family: (family,
    /// lo, hi); None when every family is done. Families are run one after the other.
    pub fn next(&mut self, len: u64) -> Option<(Family, u64, u64)> {
        loop {
            let started = self.runs.len();
            if started > 0 && self.at < self.range.1 {
                let family = self.runs[started - 1].family;
                return Some((family, self.at, (self.at + len.max(1)).min(self.range.1)));
            }
            let family = *self.config.families.get(started)?;
            self.runs.push(FamilyRun {
                family,
                rates: Vec::new(),
                lambdas: Vec::new(),
                sampled: Vec::new(),
                saved: Vec::new(),
            });
            self.at = self.range.0;
        }
    }

    /// The growth rates (and λ*) of MDPs `lo..hi` of `family` (rayon over the MDPs, in
    /// the current pool). Pure: it changes nothing, so a shell may run it anywhere.
    pub fn evaluate(&self, family: Family, lo: u64, hi: u64) -> Chunk {
        use rayon::prelude::*;
        let (rates, lambdas) = run_range_full(&self.config, family, lo, hi);
        let sampled = self.config.sampled.as_ref().map(|sc| {
            let spec = self.config.spec(family);
            (lo..hi)
                .into_par_iter()
                .flat_map_iter(|i| {
                    let mdp = spec.generate(self.config.seed, i);
                    let problem = mdp.to_problem().expect("family MDPs are valid");
                    sc.fractions(&self.config, family, i, &problem)
                })
                .collect()
        });
        Chunk {
            family,
            lo,
            hi,
            rates,
            lambdas,
            sampled,
        }
    }

    /// Take in the chunk that [`StressJob::evaluate`] gave for the range
    /// [`StressJob::next`] returned last: its rates, and its counterexamples (up to the
    /// family's `max_counterexamples`), each confirmed on its file's bytes read back.
    /// Returns the new counterexamples with their files' bytes (for a shell that writes
    /// them as they come; the job keeps only the entries).
    pub fn absorb(&mut self, chunk: Chunk) -> Result<Vec<(Counterexample, Vec<u8>)>> {
        let run = self.runs.last_mut().expect("absorb follows next");
        assert!(
            chunk.family == run.family && chunk.lo == self.at && chunk.hi > chunk.lo,
            "absorb: the chunk is not the one `next` asked for"
        );
        let room = self
            .config
            .max_counterexamples
            .saturating_sub(run.saved.len());
        let found = find_counterexamples(&self.config, run.family, chunk.lo, &chunk.rates, room)?;
        run.saved.extend(found.iter().map(|(c, _)| c.clone()));
        run.rates.extend_from_slice(&chunk.rates);
        if let Some(l) = &chunk.lambdas {
            run.lambdas.extend_from_slice(l);
        }
        if let Some(x) = &chunk.sampled {
            run.sampled.extend_from_slice(x);
        }
        self.done += chunk.hi - chunk.lo;
        self.at = chunk.hi;
        Ok(found)
    }

    /// Every counterexample kept so far, family by family.
    pub fn counterexamples(&self) -> Vec<&Counterexample> {
        self.runs.iter().flat_map(|r| r.saved.iter()).collect()
    }

    /// The summary of what is done so far (complete once every MDP is in); `threads` is
    /// the size of the pool that evaluates them.
    pub fn summary(&self, threads: usize) -> Summary {
        let stats: Vec<_> = self
            .runs
            .iter()
            .map(|r| {
                let lambdas = self.config.lambda_star.then_some(&r.lambdas[..]);
                (
                    family_stats_with(&self.config, r.family, self.range.0, &r.rates, lambdas),
                    r.saved.len(),
                )
            })
            .collect();
        let seconds = self.started.elapsed().as_secs_f64();
        let timing = Timing {
            seconds,
            mdps_per_second: if seconds > 0.0 {
                self.done as f64 / seconds
            } else {
                0.0
            },
            threads,
        };
        let mut summary = build_summary(
            &self.config,
            self.shard.clone(),
            self.range,
            &stats,
            self.planned(),
            timing,
        );
        if self.config.sampled.is_some() {
            summary.sampled = Some(
                self.runs
                    .iter()
                    .map(|r| {
                        crate::stress::summary::sampled_stats(
                            &self.config,
                            r.family,
                            &r.rates,
                            &r.sampled,
                        )
                    })
                    .collect(),
            );
        }
        summary
    }

    /// The finished job (every family's rates; call once [`StressJob::next`] says so).
    pub fn finish(mut self, threads: usize) -> StressOutput {
        assert!(self.next(1).is_none(), "finish: MDPs are left to evaluate");
        let summary = self.summary(threads);
        let lambda_star = self.config.lambda_star;
        let sampled_on = self.config.sampled.is_some();
        let mut rates = Vec::new();
        let mut lambdas = Vec::new();
        let mut sampled = Vec::new();
        let mut counterexamples = Vec::new();
        for r in self.runs {
            rates.push((r.family, r.rates));
            lambdas.push((r.family, r.lambdas));
            sampled.push((r.family, r.sampled));
            counterexamples.extend(r.saved);
        }
        StressOutput {
            config: self.config,
            summary,
            rates,
            lambdas: lambda_star.then_some(lambdas),
            sampled: sampled_on.then_some(sampled),
            counterexamples,
        }
    }
}

/// A finished sweep: everything its output directory holds, in memory (the
/// counterexample files are made again from their entries when written).
#[derive(Clone, Debug)]
pub struct StressOutput {
    pub config: SweepConfig,
    /// summary.json's contents.
    pub summary: Summary,
    /// Growth rates per family (row-major, one row per MDP of the range, one column per
    /// point): rates-FAMILY.npy.
    pub rates: Vec<(Family, Vec<f64>)>,
    /// λ* per family, the same layout (lambda-FAMILY.npy), when asked for.
    pub lambdas: Option<Vec<(Family, Vec<f64>)>>,
    /// With `--sampled`, per family the fractions of seeds diverging per MDP and point,
    /// exact then estimated (sampled-FAMILY.npy, [MDPs, 2 × points]).
    pub sampled: Option<Vec<(Family, Vec<f64>)>>,
    /// counterexamples/index.json's entries.
    pub counterexamples: Vec<Counterexample>,
}

impl StressOutput {
    /// Write the output directory `out` (created if absent), as `crossnorm stress`
    /// leaves it: rates-FAMILY.npy (lambda-FAMILY.npy), counterexamples/ with
    /// index.json, summary.json and stress.png. What an earlier run left there
    /// (counterexamples, chunks, temporaries of dead writers) is removed first.
    pub fn write(&self, out: &Path) -> Result<()> {
        let dir = SweepDir::create(out)?;
        let files = self
            .counterexamples
            .iter()
            .map(|cx| {
                crate::stress::run::counterexample_bytes(&self.config, cx).map(|b| (cx.clone(), b))
            })
            .collect::<Result<Vec<_>>>()?;
        dir.counterexamples(&files)?;
        let out = dir.path().to_path_buf();
        self.finish_writing(dir)?;
        write_figure(&out, &self.summary, &self.rates)
    }

    /// The last step of a sweep written while it ran ([`SweepDir`]): the consolidated
    /// arrays, index.json and summary.json, the chunks removed (no figure).
    pub fn finish_writing(&self, dir: SweepDir) -> Result<()> {
        let np = self.config.points.len();
        for (family, x) in self.sampled.iter().flatten() {
            crate::io::write_atomic(
                &dir.path().join(format!("sampled-{}.npy", family.name())),
                &crate::io::npy_f64_2d(x.len() / (2 * np), 2 * np, x),
            )?;
        }
        let saved: Vec<&Counterexample> = self.counterexamples.iter().collect();
        dir.finish(
            self.config.points.len(),
            &self.rates,
            self.lambdas.as_deref(),
            &saved,
            &self.summary,
        )
    }
}

/// DIR/stress.png: divergence per point and family, and the histogram of growth rates.
pub fn write_figure(out: &Path, summary: &Summary, rates: &[(Family, Vec<f64>)]) -> Result<()> {
    crate::plot::stress::write_figure(&out.join("stress.png"), summary, rates)
}
