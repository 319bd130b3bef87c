//! Turning a `--problem` argument into a [`Problem`]: a built-in name or a JSON file
//! (a tabular MDP file, or a `problem.json` written by `phase-diagram` / `features`).
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::{baird, mdp::MdpFile, problem::ProblemFile, random, Problem, ProblemError};

#[derive(Debug, Error)]
pub enum LoadError {
    #[error("{path}: cannot read: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}: malformed JSON: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
    #[error("{path}: {source}")]
    Invalid { path: PathBuf, source: ProblemError },
}

/// Where a problem comes from.
#[derive(Clone, Debug)]
pub enum ProblemSpec {
    Baird,
    RandomBaird { features: usize, dist: random::FeatureDist, seed: u64 },
    File(PathBuf),
}

impl ProblemSpec {
    pub fn build(&self) -> Result<Problem, LoadError> {
        match self {
            ProblemSpec::Baird => Ok(baird::problem()),
            ProblemSpec::RandomBaird { features, dist, seed } => {
                let m = random::random_baird(*features, *dist, *seed);
                m.to_problem().map_err(|source| LoadError::Invalid { path: "random-baird".into(), source })
            }
            ProblemSpec::File(p) => load_file(p),
        }
    }
}

/// An MDP file (has `transitions`) or a reduced problem file (has `phi` or `moments`).
pub fn load_file(path: &Path) -> Result<Problem, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|source| LoadError::Read { path: path.into(), source })?;
    let json = |source| LoadError::Json { path: path.into(), source };
    let value: serde_json::Value = serde_json::from_str(&text).map_err(json)?;
    let invalid = |source| LoadError::Invalid { path: path.into(), source };
    if value.get("transitions").is_some() {
        let mdp: MdpFile = serde_json::from_value(value).map_err(json)?;
        mdp.to_problem().map_err(invalid)
    } else {
        let file: ProblemFile = serde_json::from_value(value).map_err(json)?;
        file.into_problem().map_err(invalid)
    }
}

/// Read an MDP file (for tools that need the MDP itself, not its reduction).
pub fn load_mdp(path: &Path) -> Result<MdpFile, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|source| LoadError::Read { path: path.into(), source })?;
    let mdp: MdpFile = serde_json::from_str(&text).map_err(|source| LoadError::Json { path: path.into(), source })?;
    mdp.validate().map_err(|source| LoadError::Invalid { path: path.into(), source })?;
    Ok(mdp)
}
