//! Turning a `--problem` argument into a [`Problem`]: a built-in name or a JSON file
//! (a tabular MDP file, or a `problem.json` written by `phase-diagram` / `features`).
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::{baird, mdp::MdpFile, problem::ProblemFile, random, Problem, ProblemError};

#[derive(Debug, Error)]
pub enum LoadError {
    // The causes are part of the one-line message, not chained sources, so the CLI
    // prints each once.
    #[error("{path}: cannot read: {cause}")]
    Read {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("{path}: malformed JSON: {cause}")]
    Json {
        path: PathBuf,
        cause: serde_json::Error,
    },
    #[error("{path}: {cause}")]
    Invalid { path: PathBuf, cause: ProblemError },
}

/// Where a problem comes from.
#[derive(Clone, Debug)]
pub enum ProblemSpec {
    Baird,
    RandomBaird {
        features: usize,
        dist: random::FeatureDist,
        seed: u64,
    },
    File(PathBuf),
}

impl ProblemSpec {
    pub fn build(&self) -> Result<Problem, LoadError> {
        match self {
            ProblemSpec::Baird => Ok(baird::problem()),
            ProblemSpec::RandomBaird {
                features,
                dist,
                seed,
            } => {
                let m = random::random_baird(*features, *dist, *seed);
                m.to_problem().map_err(|cause| LoadError::Invalid {
                    path: "random-baird".into(),
                    cause,
                })
            }
            ProblemSpec::File(p) => load_file(p),
        }
    }

    /// The MDP behind the problem, for sources that are MDPs (Baird, random-baird, an
    /// MDP file); None for a reduced problem file. What `--feature-norm layernorm`
    /// normalizes, before the reduction.
    pub fn mdp(&self) -> Result<Option<MdpFile>, LoadError> {
        match self {
            ProblemSpec::Baird => Ok(Some(baird::mdp())),
            ProblemSpec::RandomBaird {
                features,
                dist,
                seed,
            } => Ok(Some(random::random_baird(*features, *dist, *seed))),
            ProblemSpec::File(p) => {
                let text = std::fs::read_to_string(p).map_err(|cause| LoadError::Read {
                    path: p.clone(),
                    cause,
                })?;
                let value: serde_json::Value =
                    serde_json::from_str(&text).map_err(|cause| LoadError::Json {
                        path: p.clone(),
                        cause,
                    })?;
                if value.get("transitions").is_none() {
                    return Ok(None);
                }
                load_mdp(p).map(Some)
            }
        }
    }
}

/// An MDP file (has `transitions`) or a reduced problem file (has `phi` or `moments`).
pub fn load_file(path: &Path) -> Result<Problem, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|cause| LoadError::Read {
        path: path.into(),
        cause,
    })?;
    let json = |cause| LoadError::Json {
        path: path.into(),
        cause,
    };
    let value: serde_json::Value = serde_json::from_str(&text).map_err(json)?;
    let invalid = |cause| LoadError::Invalid {
        path: path.into(),
        cause,
    };
    match file_kind(&value) {
        Some(FileKind::Mdp) => {
            let mdp: MdpFile = serde_json::from_value(value).map_err(json)?;
            mdp.to_problem().map_err(invalid)
        }
        Some(FileKind::Problem) => {
            let file: ProblemFile = serde_json::from_value(value).map_err(json)?;
            file.into_problem().map_err(invalid)
        }
        None => Err(invalid(kind_error(&value))),
    }
}

/// The two kinds of problem file.
enum FileKind {
    Mdp,
    Problem,
}

/// Fields only an MDP file has, and only a reduced problem file has.
const MDP_FIELDS: [&str; 6] = [
    "transitions",
    "states",
    "actions",
    "rewards",
    "target_policy",
    "behaviour_policy",
];
const PROBLEM_FIELDS: [&str; 4] = ["phi", "next_phi", "moments", "eval_phi"];

/// Which kind a JSON object is: by `transitions` (an MDP) or `phi` / `moments` (a
/// problem); None when it has neither, and [`kind_error`] says which field is missing.
fn file_kind(value: &serde_json::Value) -> Option<FileKind> {
    if value.get("transitions").is_some() {
        Some(FileKind::Mdp)
    } else if value.get("phi").is_some() || value.get("moments").is_some() {
        Some(FileKind::Problem)
    } else {
        None
    }
}

/// The error of a file that is neither kind: the field its other fields call for.
fn kind_error(value: &serde_json::Value) -> ProblemError {
    let has = |names: &[&str]| names.iter().any(|f| value.get(*f).is_some());
    if !value.is_object() {
        return super::problem::invalid(
            "(top level)",
            "is not a JSON object, expected an MDP file or a problem file",
        );
    }
    if has(&MDP_FIELDS) {
        super::problem::invalid(
            "transitions",
            "is missing, expected P(s'|s, a) for every state and action (an MDP file)",
        )
    } else if has(&PROBLEM_FIELDS) {
        super::problem::invalid(
            "phi",
            "is missing (and so is `moments`), expected the feature rows of a problem file",
        )
    } else {
        super::problem::invalid(
            "transitions",
            "is missing, and so are `phi` and `moments`: expected an MDP file (with `transitions`) or a problem file (with `phi` or `moments`)",
        )
    }
}

/// Read an MDP file (for tools that need the MDP itself, not its reduction).
pub fn load_mdp(path: &Path) -> Result<MdpFile, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|cause| LoadError::Read {
        path: path.into(),
        cause,
    })?;
    let mdp: MdpFile = serde_json::from_str(&text).map_err(|cause| LoadError::Json {
        path: path.into(),
        cause,
    })?;
    mdp.validate().map_err(|cause| LoadError::Invalid {
        path: path.into(),
        cause,
    })?;
    Ok(mdp)
}
