//! `crossnorm plot curves RUN_DIR...`: learning curves of training runs.
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Args as ClapArgs, Subcommand};

use crate::plot::curves;

#[derive(Subcommand, Debug, Clone)]
pub enum Which {
    /// Mean ± ½ std across seeds of the evaluation return, per (preset, env), uniformly
    /// smoothed (the paper's Figures 1–4); one PNG + SVG per env.
    Curves(CurvesArgs),
}

#[derive(ClapArgs, Debug, Clone)]
pub struct CurvesArgs {
    /// Run directories (each with config.json and evaluations.csv).
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Moving-average window in evaluation points (1: no smoothing).
    #[arg(long, default_value_t = 5)]
    pub smooth: usize,
    /// Output directory.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
}

pub fn run(which: Which) -> Result<()> {
    match which {
        Which::Curves(a) => {
            if a.smooth == 0 {
                bail!("--smooth 0: expected a window of at least 1 point");
            }
            let runs = a
                .runs
                .iter()
                .map(|d| curves::read_run(d))
                .collect::<Result<Vec<_>>>()?;
            crate::io::create_out_dir(&a.out)?;
            crate::io::remove_stale_temps(&a.out);
            for p in curves::write_curves(&a.out, &runs, a.smooth)? {
                println!("{}", p.display());
            }
            Ok(())
        }
    }
}
