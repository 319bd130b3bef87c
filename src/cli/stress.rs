//! `crossnorm stress`: random-MDP stress sweeps, counterexample search, and
//! `crossnorm stress merge DIR... --out DIR` for shard outputs.
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use clap::{Args as ClapArgs, Subcommand};

use super::MergeArgs;

use crate::linear::random::FeatureDist;
use crate::linear::AlgorithmSettings;
use crate::run::stress::{
    parse_families, write_figure, Chunking, Shard, StressRequest, StressSettings,
};
use crate::stress::{
    families::{FeatureKind, MdpSettings},
    run::{self, SweepDir},
    search,
    sweep::{parse_pairs, parse_points_of, parse_shard, SweepConfig},
};

#[derive(ClapArgs, Debug, Clone)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<StressCommand>,
    #[command(flatten)]
    pub sweep: SweepArgs,
}

#[derive(Subcommand, Debug, Clone)]
pub enum StressCommand {
    /// Combine the outputs of `--shard` runs (same settings, disjoint slices) into one summary.
    Merge(MergeArgs),
}

#[derive(ClapArgs, Debug, Clone)]
pub struct SweepArgs {
    /// Family or comma-separated families: dense, sparse, star, near-on-policy.
    #[arg(long, required = true)]
    pub family: Option<String>,
    /// Number of states n.
    #[arg(long, required = true)]
    pub states: Option<usize>,
    /// Number of features k (k < n, k = n and k > n are all allowed).
    #[arg(long, required = true)]
    pub features: Option<usize>,
    /// Number of actions A (star always has 2).
    #[arg(long, default_value_t = 2)]
    pub actions: usize,
    /// MDPs per family (with --search: hill-climbing restarts).
    #[arg(long, required = true)]
    pub count: Option<u64>,
    /// Root seed; MDP i is drawn from a seed derived from (seed, i) alone.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Points α:β,α:β,... ((0, 0), the baseline, is always included).
    #[arg(long, default_value_t = crate::linear::points::points_arg(), allow_hyphen_values = true)]
    pub points: String,
    /// Also test K points on the line α + β = 1 (α = i/(K−1)); 0 for none.
    #[arg(long, default_value_t = 0)]
    pub line: usize,
    /// Features of states or of state-action pairs.
    #[arg(long, value_enum, default_value_t = FeatureKind::State)]
    pub feature_kind: FeatureKind,
    /// Distribution of feature entries: gaussian N(0,1), uniform U[0,1), relu max(0, N(0,1)).
    #[arg(long, value_enum, default_value_t = FeatureDist::Gaussian)]
    pub feature_dist: FeatureDist,
    /// Dirichlet concentration c of transition rows and state distributions (c < 1: peaked).
    #[arg(long, default_value_t = 0.3)]
    pub concentration: f64,
    /// sparse: states reachable from each (s, a).
    #[arg(long, default_value_t = 2)]
    pub reach: usize,
    /// near-on-policy: weight ε of the off-policy perturbation of μ and d.
    #[arg(long, default_value_t = 0.01)]
    pub mix: f64,
    /// Step size η.
    #[arg(long, default_value_t = 1e-3)]
    pub eta: f64,
    /// Discount γ.
    #[arg(long, default_value_t = 0.99)]
    pub gamma: f64,
    /// Counterexample MDP files saved per family (all are counted in the summary).
    #[arg(long, default_value_t = 200)]
    pub max_counterexamples: usize,
    /// Run the I-th (from 0) of N disjoint slices of the MDP indices.
    #[arg(long)]
    pub shard: Option<String>,
    /// Hunt for counterexamples: hill-climb transitions, features and behaviour to maximize
    /// the growth rate at --search-point, from --count starting MDPs.
    #[arg(long)]
    pub search: bool,
    /// The point whose growth rate --search maximizes.
    #[arg(long, default_value = "0.5:0.5", allow_hyphen_values = true)]
    pub search_point: String,
    /// Hill-climbing steps per start (--search).
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    #[command(flatten)]
    pub variant: crate::cli::phase_diagram::VariantArgs,
    /// Also compute λ*, the least ℓ2 λ ≥ 0 that makes each MDP converge at each point
    /// (lambda-FAMILY.npy, quantiles in summary.json and the table).
    #[arg(long)]
    pub lambda_star: bool,
    #[command(flatten)]
    pub algorithm: crate::cli::phase_diagram::AlgorithmArgs,
    /// Also run sampled TD on every MDP and point: --sampled-seeds runs of
    /// --sampled-iters minibatch updates with the exact mean and with this estimate
    /// (batch, running or stats-batch:N), seed s of both on the same minibatches
    /// (sampled-FAMILY.npy; how often the estimate breaks what the exact mean keeps
    /// stable, in summary.json and the table).
    #[arg(long, value_name = "RECENTER")]
    pub sampled: Option<String>,
    /// Rows per minibatch B of --sampled.
    #[arg(long, default_value_t = crate::run::sampled::DEFAULT_BATCH)]
    pub sampled_batch: u64,
    /// Seeds per MDP and point of --sampled.
    #[arg(long, default_value_t = 8)]
    pub sampled_seeds: u64,
    /// Updates T per run of --sampled.
    #[arg(long, default_value_t = crate::run::sampled::DEFAULT_ITERS)]
    pub sampled_iters: u64,
    /// κ of --sampled running.
    #[arg(long, default_value_t = crate::run::sampled::DEFAULT_MOMENTUM)]
    pub sampled_momentum: f64,
    /// A sampled run diverges if ln V̄ ends more than this above ln V̄(θ₀) (or overflows).
    #[arg(long, default_value_t = crate::run::sampled::DEFAULT_THRESHOLD)]
    pub sampled_threshold: f64,
    /// Output directory (created if absent).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
}

impl SweepArgs {
    /// The request's settings from the flags: the lists and the shard parsed (errors name
    /// the flag and the item), everything else as given ([`StressSettings::validate`]
    /// checks it).
    pub fn settings(&self) -> Result<StressSettings> {
        let families = parse_families(self.family.as_deref().expect("required"))?;
        let points =
            parse_pairs("--points", &self.points, self.line).map_err(anyhow::Error::msg)?;
        let shard = self
            .shard
            .as_deref()
            .map(parse_shard)
            .transpose()
            .map_err(anyhow::Error::msg)?
            .map(|(index, count)| Shard { index, count });
        Ok(StressSettings {
            families,
            mdp: MdpSettings {
                states: self.states.expect("required"),
                actions: self.actions,
                features: self.features.expect("required"),
                feature_kind: self.feature_kind,
                feature_dist: self.feature_dist,
                gamma: self.gamma,
                reach: self.reach,
                mix: self.mix,
                concentration: self.concentration,
            },
            count: self.count.expect("required"),
            seed: self.seed,
            points,
            line: self.line,
            eta: self.eta,
            max_counterexamples: self.max_counterexamples,
            shard,
            variant: self.variant.variant()?,
            lambda_star: self.lambda_star,
            algorithm: self.algorithm_settings()?,
            sampled: self
                .sampled
                .as_ref()
                .map(|r| crate::stress::sweep::SampledStress {
                    recenter: r.clone(),
                    momentum: self.sampled_momentum,
                    batch: self.sampled_batch,
                    seeds: self.sampled_seeds,
                    iters: self.sampled_iters,
                    threshold: self.sampled_threshold,
                }),
        })
    }

    /// `--algorithm` and its parameters, one value each (a range is refused here);
    /// [`StressSettings::config`] validates them with the rest.
    fn algorithm_settings(&self) -> Result<AlgorithmSettings> {
        use crate::cli::phase_diagram::ParamArg;
        let a = &self.algorithm;
        let one = |flag: &str, v: &Option<String>| -> Result<Option<f64>> {
            match v.as_deref().map(|s| ParamArg::parse(flag, s)).transpose()? {
                None => Ok(None),
                Some(ParamArg::Value(x)) => Ok(Some(x)),
                Some(ParamArg::Range(..)) => bail!(
                    "{flag} {:?}: a range is an axis of `phase-diagram` only, expected one value",
                    v.as_deref().unwrap_or_default()
                ),
            }
        };
        Ok(AlgorithmSettings {
            algorithm: a.algorithm(),
            trace_decay: one("--trace-decay", &a.trace_decay)?,
            eta_w: one("--eta-w", &a.eta_w)?,
            tau: one("--tau", &a.tau)?,
            target_period: a.target_period,
        })
    }

    /// Validate every flag into a [`SweepConfig`] (before anything is written).
    pub fn config(&self) -> Result<SweepConfig> {
        self.settings()?.config()
    }
}

pub fn run(args: Args) -> Result<()> {
    match args.command {
        Some(StressCommand::Merge(m)) => {
            let merged = run::merge(&m.dirs, &m.out)?;
            draw(&m.out, &merged)?;
            let summary = merged.summary;
            print!("{}", crate::stress::summary::table(&summary));
            eprintln!(
                "merged {} outputs ({} MDPs) into {}",
                m.dirs.len(),
                summary.mdps_covered,
                m.out.display()
            );
            Ok(())
        }
        None => sweep(args.sweep),
    }
}

fn search(args: &SweepArgs, settings: &StressSettings, out: &std::path::Path) -> Result<()> {
    let config = settings.config()?;
    crate::io::check_out_dir(out)?;
    if let Some(a) = config.algorithm {
        bail!(
            "--search: climbs TD(0)'s growth rate only, not --algorithm {}",
            a.algorithm.name()
        );
    }
    if config.lambda_star {
        // The search maximizes a growth rate; λ* would be a second objective.
        bail!("--search: not available with --lambda-star (the search climbs the growth rate at --search-point, under the variant flags if any)");
    }
    if settings.shard.is_some() {
        bail!("--shard: not available with --search (each search start is independent; run several seeds)");
    }
    if settings.sampled.is_some() {
        bail!(
            "--sampled: not available with --search (the search climbs the expected growth rate)"
        );
    }
    if args.search_point.contains(',') {
        bail!(
            "--search-point {:?}: a list, expected one point a:b with finite numbers",
            args.search_point
        );
    }
    let point =
        parse_points_of("--search-point", &args.search_point, 0).map_err(anyhow::Error::msg)?;
    let target = point.last().expect("non-empty").clone();
    if args.steps == 0 {
        bail!("--steps: value 0 is invalid, expected at least 1 hill-climbing step");
    }
    config.check_search_values().map_err(anyhow::Error::msg)?;
    let report = search::run_search(&config, &target, args.steps, out)?;
    print!("{}", search::report_table(&report));
    Ok(())
}

fn sweep(args: SweepArgs) -> Result<()> {
    let settings = args.settings()?;
    let out = args.out.clone().expect("required");
    if args.search {
        return search(&args, &settings, &out);
    }
    // Validate everything before touching --out, so bad input leaves nothing behind.
    let request = StressRequest { settings };
    let mut job = request.prepare()?;
    crate::io::check_out_dir(&out)?;
    let bar = indicatif::ProgressBar::new(job.planned()).with_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} MDPs, {per_sec}, eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let threads = rayon::current_num_threads();
    let np = job.config().points.len();
    // The run directory is written as the sweep goes: the chunks, the counterexamples
    // and summary.json after each chunk, so an interrupted sweep leaves a partial result.
    let dir = SweepDir::create(&out)?;
    let mut chunking = Chunking::default();
    while let Some((family, lo, hi)) = job.next(chunking.len) {
        bar.set_message(format!("stress {}", family.name()));
        let t = Instant::now();
        let chunk = job.evaluate(family, lo, hi);
        chunking.after(hi - lo, t.elapsed().as_secs_f64());
        dir.chunk(family, (lo, hi), np, &chunk.rates, chunk.lambdas.as_deref())?;
        let found = job.absorb(chunk)?;
        dir.counterexamples(&found)?;
        bar.set_position(job.done());
        dir.progress(&job.counterexamples(), &job.summary(threads))?;
    }
    bar.finish_and_clear();
    let output = job.finish(threads);
    output.finish_writing(dir)?;
    write_figure(&out, &output.summary, &output.rates)?;
    let summary = output.summary;
    print!("{}", crate::stress::summary::table(&summary));
    eprintln!(
        "{} MDPs in {:.2} s ({:.0} MDPs/s, {} threads), {} counterexample files; wrote {}",
        summary.mdps_covered,
        summary.timing.seconds,
        summary.timing.mdps_per_second,
        summary.timing.threads,
        summary.counterexamples_saved,
        out.display()
    );
    Ok(())
}

/// DIR/stress.png of a merged output (`stress merge`, `sweep collect`).
pub fn draw(out: &std::path::Path, result: &run::SweepOutput) -> Result<()> {
    write_figure(out, &result.summary, &result.rates)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        sweep: SweepArgs,
    }

    fn settings(extra: &[&str]) -> Result<StressSettings> {
        let mut argv = vec![
            "stress",
            "--family",
            "dense,star,dense",
            "--states",
            "6",
            "--features",
            "4",
            "--count",
            "30",
            "--out",
            "x",
        ];
        argv.extend(extra);
        Cli::try_parse_from(argv)?.sweep.settings()
    }

    /// The flags' defaults are the library's ([`StressSettings::new`]): the Python
    /// keywords left at None take the same values.
    #[test]
    fn flag_defaults_are_the_settings_defaults() {
        let want = StressSettings::new(
            vec![
                crate::stress::families::Family::Dense,
                crate::stress::families::Family::Star,
            ],
            6,
            4,
            30,
        );
        assert_eq!(settings(&[]).unwrap(), want);
    }

    #[test]
    fn flags_become_settings() {
        let s = settings(&[
            "--points=0.5:0.5,-1:2",
            "--line=3",
            "--shard=1/4",
            "--l2=1e-3",
            "--lambda-star",
            "--mix=0.2",
        ])
        .unwrap();
        assert_eq!(s.points, [(0.5, 0.5), (-1.0, 2.0)]);
        assert_eq!((s.line, s.shard), (3, Some(Shard { index: 1, count: 4 })));
        assert_eq!((s.variant.l2, s.lambda_star, s.mdp.mix), (1e-3, true, 0.2));
        let config = s.config().unwrap();
        // (0, 0) first, the two given, the line's three but (½, ½), which is given.
        let names: Vec<&str> = config.points.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["none", "crossnorm", "-1:2", "0:1", "1:0"]);
        assert_eq!(s.range().unwrap(), (7, 15));
        assert!(settings(&["--shard=4/4"])
            .unwrap_err()
            .to_string()
            .starts_with("--shard \"4/4\""));
    }
}
