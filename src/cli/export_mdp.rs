//! `crossnorm export-mdp`: write a built-in problem (Baird, random-feature Baird) as an
//! MDP file, to edit by hand or to ship in mdps/.
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args as ClapArgs;

use crate::linear::{baird, random, random::FeatureDist};

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    /// `baird` or `random-baird`.
    #[arg(long, default_value = "baird")]
    pub problem: String,
    /// Seed of the random features (random-baird).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of random features k (random-baird).
    #[arg(long, default_value_t = 8)]
    pub features: usize,
    /// Distribution of the random features (random-baird).
    #[arg(long, value_enum, default_value_t = FeatureDist::Gaussian)]
    pub feature_dist: FeatureDist,
    /// The MDP file to write.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let mdp = match args.problem.as_str() {
        "baird" => baird::mdp(),
        "random-baird" => {
            if args.features == 0 {
                bail!("--features: value 0 is invalid, expected a positive number of features");
            }
            random::random_baird(args.features, args.feature_dist, args.seed)
        }
        other => bail!("--problem: unknown built-in {other:?}, expected baird or random-baird"),
    };
    if args.out.is_dir() {
        bail!("--out {}: is a directory, expected a file path", args.out.display());
    }
    crate::io::write_json(&args.out, &mdp)
}
