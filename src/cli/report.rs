//! `crossnorm report RUN_DIR... --out DIR`: final return and AUC per (preset, env) with
//! mean, IQM and stratified-bootstrap intervals, probabilities of improvement and the
//! normalized across-env IQM (see [`crate::report`]).
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args as ClapArgs;

use crate::plot::curves;
use crate::report::{self, Options};

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    /// Run directories (each with config.json and evaluations.csv).
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Output directory (report.csv, report.md, report.json, intervals.png/.svg).
    #[arg(long)]
    pub out: PathBuf,
    /// Probability of improvement P(A > B) for this pair of presets, `A:B` (repeatable).
    #[arg(long = "pair", value_name = "A:B")]
    pub pairs: Vec<String>,
    /// Normalize each env's returns by this preset's mean there, for the across-env IQM.
    #[arg(long)]
    pub reference: Option<String>,
    /// Bootstrap resamples per interval (at least 2000).
    #[arg(long, default_value_t = 10_000)]
    pub reps: usize,
    /// Root seed of the bootstrap.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Cut every run at this env step (each must have reached it), to compare
    /// unfinished sweeps at a common length.
    #[arg(long)]
    pub at_step: Option<usize>,
}

pub fn run(args: Args) -> Result<()> {
    let mut pairs = Vec::new();
    for p in &args.pairs {
        match p.split_once(':') {
            Some((a, b)) if !a.is_empty() && !b.is_empty() && !b.contains(':') => {
                pairs.push((a.to_owned(), b.to_owned()))
            }
            _ => bail!("--pair {p}: expected two preset names as A:B (e.g. td3-crossrenorm:td3)"),
        }
    }
    crate::limits::at_most("--reps", args.reps, crate::limits::MAX_REPS)?;
    if args.at_step == Some(0) {
        bail!("--at-step 0: expected a positive step");
    }
    crate::io::check_out_dir(&args.out)?;
    let runs = args
        .runs
        .iter()
        .map(|d| curves::read_run(d))
        .collect::<Result<Vec<_>>>()?;
    let report = report::build(
        &runs,
        Options {
            reps: args.reps,
            seed: args.seed,
            level: 0.95,
            reference: args.reference.clone(),
            pairs,
            at_step: args.at_step,
        },
    )?;
    crate::io::create_out_dir(&args.out)?;
    crate::io::remove_stale_temps(&args.out);
    for p in report::write(&args.out, &report)? {
        println!("{}", p.display());
    }
    Ok(())
}
