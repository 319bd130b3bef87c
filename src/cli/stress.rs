//! `crossnorm stress`: random-MDP stress sweeps, counterexample search, and
//! `crossnorm stress merge DIR... --out DIR` for shard outputs.
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Args as ClapArgs, Subcommand};

use super::MergeArgs;

use crate::linear::random::FeatureDist;
use crate::stress::{
    families::{Family, FeatureKind, MdpSettings},
    run, search,
    sweep::{parse_points, parse_points_of, parse_shard, shard_range, SweepConfig},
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
    /// Output directory (created if absent).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
}

fn parse_families(list: &str) -> Result<Vec<Family>> {
    let mut out = Vec::new();
    for name in list.split(',').map(str::trim) {
        let f = match name {
            "dense" => Family::Dense,
            "sparse" => Family::Sparse,
            "star" => Family::Star,
            "near-on-policy" => Family::NearOnPolicy,
            _ => bail!("--family: unknown family {name:?}, expected dense, sparse, star or near-on-policy (comma-separated)"),
        };
        if !out.contains(&f) {
            out.push(f);
        }
    }
    Ok(out)
}

impl SweepArgs {
    /// `--algorithm` and its parameters (one value each), None for TD(0); refused with
    /// what only TD(0) has here (`--lambda-star`, `--search`, `--l2`).
    fn algorithm_settings(&self) -> Result<Option<crate::linear::AlgorithmSettings>> {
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
        let settings = crate::linear::AlgorithmSettings {
            algorithm: a.algorithm(),
            trace_decay: one("--trace-decay", &a.trace_decay)?,
            eta_w: one("--eta-w", &a.eta_w)?,
            tau: one("--tau", &a.tau)?,
            target_period: a.target_period,
        };
        settings.validate().map_err(anyhow::Error::msg)?;
        if settings.is_td0() {
            return Ok(None);
        }
        let name = settings.algorithm.name();
        if self.lambda_star {
            bail!("--lambda-star: defined for --algorithm td0 only, not {name}");
        }
        if self.search {
            bail!("--search: climbs TD(0)'s growth rate only, not --algorithm {name}");
        }
        if self.variant.variant()?.l2 != 0.0 {
            bail!("--l2: not combined with --algorithm {name} in stress (phase-diagram takes both)");
        }
        Ok(Some(settings))
    }

    /// Validate every flag into a [`SweepConfig`] (before anything is written).
    pub fn config(&self) -> Result<SweepConfig> {
        let families = parse_families(self.family.as_deref().expect("required"))?;
        let count = self.count.expect("required");
        if count == 0 {
            bail!("--count: value 0 is invalid, expected at least 1 MDP");
        }
        // Sizes before anything is allocated (the points, the MDPs, the rates).
        crate::limits::at_most("--count", count, crate::limits::MAX_COUNT)?;
        if !(self.eta.is_finite() && self.eta > 0.0) {
            bail!(
                "--eta: value {} is invalid, expected a finite step size > 0",
                self.eta
            );
        }
        let mdp = MdpSettings {
            states: self.states.expect("required"),
            actions: self.actions,
            features: self.features.expect("required"),
            feature_kind: self.feature_kind,
            feature_dist: self.feature_dist,
            gamma: self.gamma,
            reach: self.reach,
            mix: self.mix,
            concentration: self.concentration,
        };
        mdp.check_limits().map_err(anyhow::Error::msg)?;
        let points = parse_points(&self.points, self.line).map_err(anyhow::Error::msg)?;
        let config = SweepConfig {
            families,
            mdp,
            count,
            seed: self.seed,
            eta: self.eta,
            marginal_tol: crate::linear::SolveSettings::default().marginal_tol,
            points,
            max_counterexamples: self.max_counterexamples,
            variant: Some(self.variant.variant()?).filter(|v| !v.is_default()),
            lambda_star: self.lambda_star,
            algorithm: self.algorithm_settings()?,
        };
        for &f in &config.families {
            config.spec(f).validate().map_err(anyhow::Error::msg)?;
        }
        Ok(config)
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

fn sweep(args: SweepArgs) -> Result<()> {
    let config = args.config()?;
    let out = args.out.clone().expect("required");
    crate::io::check_out_dir(&out)?;
    let shard = args
        .shard
        .as_deref()
        .map(parse_shard)
        .transpose()
        .map_err(anyhow::Error::msg)?;
    if args.search {
        if config.lambda_star {
            // The search maximizes a growth rate; λ* would be a second objective.
            bail!("--search: not available with --lambda-star (the search climbs the growth rate at --search-point, under the variant flags if any)");
        }
        if shard.is_some() {
            bail!("--shard: not available with --search (each search start is independent; run several seeds)");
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
        let report = search::run_search(&config, &target, args.steps, &out)?;
        print!("{}", search::report_table(&report));
        return Ok(());
    }
    let range = shard.map_or((0, config.count), |s| shard_range(config.count, s));
    let what = match &args.shard {
        Some(s) => format!("--count {} --shard {s}", config.count),
        None => format!("--count {}", config.count),
    };
    config
        .check_values(&what, range.1 - range.0)
        .map_err(anyhow::Error::msg)?;
    let swept = run::run_sweep(&config, args.shard.clone(), range, &out)?;
    draw(&out, &swept)?;
    let summary = swept.summary;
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

/// DIR/stress.png: divergence per point and family, and the histogram of growth rates.
pub fn draw(out: &std::path::Path, result: &run::SweepOutput) -> Result<()> {
    crate::plot::stress::write_figure(&out.join("stress.png"), &result.summary, &result.rates)
}
