//! `crossnorm export-mdp`: write a built-in problem (Baird, random-feature Baird) as an
//! MDP file, to edit by hand or to ship in mdps/.
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args as ClapArgs;

use super::phase_diagram::ProblemArgs;
use crate::linear::{baird, load::ProblemSpec, random};

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    /// `--problem` is `baird` or `random-baird` here.
    #[command(flatten)]
    pub source: ProblemArgs,
    /// The MDP file to write.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let mdp = match args.source.spec()? {
        ProblemSpec::Baird => baird::mdp(),
        ProblemSpec::RandomBaird {
            features,
            dist,
            seed,
        } => random::random_baird(features, dist, seed),
        ProblemSpec::File(p) => bail!(
            "--problem {}: expected a built-in, baird or random-baird",
            p.display()
        ),
    };
    if args.out.is_dir() {
        bail!(
            "--out {}: is a directory, expected a file path",
            args.out.display()
        );
    }
    crate::io::write_json(&args.out, &mdp)
}
