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
            let mut file: ProblemFile = serde_json::from_value(value).map_err(json)?;
            let samples = file.samples.take();
            if samples.is_some() && file.phi.is_some() {
                return Err(invalid(super::problem::invalid(
                    "samples",
                    "given with phi; sampled rows belong to a moments problem (a tabular one is sampled from its rows)",
                )));
            }
            let mut problem = file.into_problem().map_err(invalid)?;
            if let Some(sf) = samples {
                let rows = load_samples(path, &sf, problem.k())?;
                problem.samples = Some(std::sync::Arc::new(rows));
            }
            Ok(problem)
        }
        None => Err(invalid(kind_error(&value))),
    }
}

/// The two kinds of problem file.
enum FileKind {
    Mdp,
    Problem,
}

/// The sampled rows a problem file names (`samples`), read from the .npy files beside
/// it; errors name the problem file, the field and the .npy file.
fn load_samples(
    path: &Path,
    sf: &super::problem::SamplesFile,
    k: usize,
) -> Result<super::Rows, LoadError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let bad = |field: &str, detail: String| LoadError::Invalid {
        path: path.into(),
        cause: super::problem::invalid(format!("samples.{field}"), detail),
    };
    // Plain names beside the problem file: a problem file names no other directory.
    let file = |field: &str, name: &str| -> Result<PathBuf, LoadError> {
        let p = Path::new(name);
        if p.components().count() != 1
            || !matches!(p.components().next(), Some(std::path::Component::Normal(_)))
        {
            return Err(bad(
                field,
                format!(
                    "{name:?} is not a file name, expected a .npy file beside the problem file"
                ),
            ));
        }
        Ok(dir.join(p))
    };
    let read2 = |field: &str, name: &str| -> Result<faer::Mat<f64>, LoadError> {
        let f = file(field, name)?;
        let a: ndarray::Array2<f64> = ndarray_npy::read_npy(&f).map_err(|e| {
            bad(
                field,
                format!("{}: {e}, expected float64 [N, k]", f.display()),
            )
        })?;
        Ok(faer::Mat::from_fn(a.nrows(), a.ncols(), |i, j| a[(i, j)]))
    };
    let read1 = |field: &str, name: &str| -> Result<Vec<f64>, LoadError> {
        let f = file(field, name)?;
        let a: ndarray::Array1<f64> = ndarray_npy::read_npy(&f)
            .map_err(|e| bad(field, format!("{}: {e}, expected float64 [N]", f.display())))?;
        Ok(a.to_vec())
    };
    let rows = super::Rows {
        phi: read2("phi", &sf.phi)?,
        next_phi: read2("next_phi", &sf.next_phi)?,
        weights: read1("weights", &sf.weights)?,
        reward: read1("reward", &sf.reward)?,
    };
    if rows.phi.nrows() != sf.rows {
        return Err(bad(
            "rows",
            format!(
                "is {}, but {} has {} rows",
                sf.rows,
                sf.phi,
                rows.phi.nrows()
            ),
        ));
    }
    super::problem::check_samples(&rows, k).map_err(|cause| LoadError::Invalid {
        path: path.into(),
        cause,
    })?;
    Ok(rows)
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
