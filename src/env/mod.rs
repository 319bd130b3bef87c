//! Continuous-control environments: the [`Env`] trait the trainers step, a pure-Rust
//! toy task ([`toy::PointMass`]) that needs nothing installed, and gymnasium / MuJoCo
//! through pyo3 (`gym`, behind the `python` cargo feature).
//!
//! Python is reached only from this module (style.md), so the linear half and every
//! test that uses the toy env build and run without an interpreter.
//!
//! Conventions every implementation follows:
//! * observations and actions are `f32` (the replay buffer and the networks are
//!   `f32`; MuJoCo's `f64` observations are converted once, here), rewards are `f64`
//!   so that episode returns summed by callers do not lose precision;
//! * an episode ends either by `terminated` (a true terminal state: the TD target must
//!   not bootstrap) or by `truncated` (the time limit: the target still bootstraps
//!   from the real next observation, which `Step::obs` always is);
//! * actions are not clipped for the caller: agents keep each dimension `i` inside
//!   `[action_low()[i], action_high()[i]]` themselves.

use thiserror::Error;

#[cfg(feature = "python")]
pub mod gym;
pub mod toy;

/// The install command printed whenever a Python package is missing.
pub const INSTALL_HINT: &str = "python3 -m venv .venv && .venv/bin/pip install -r requirements.txt";

/// One transition as returned by [`Env::step`].
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The observation reached by the step. On `terminated` or `truncated` this is the
    /// real final observation (not the first one of a new episode): the caller stores
    /// it as `next_obs` and calls [`Env::reset`] itself.
    pub obs: Vec<f32>,
    pub reward: f64,
    /// A terminal state of the task (fell over, left the arena): no bootstrapping.
    pub terminated: bool,
    /// The episode hit [`Env::max_episode_steps`] without terminating. Distinct from
    /// `terminated`: the value of the final state is not zero.
    pub truncated: bool,
}

impl Step {
    /// The episode is over for either reason; the caller must reset before stepping.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A continuous-control environment with a box action space.
///
/// `Send` so that a trainer can own its envs on a worker thread.
pub trait Env: Send {
    /// The id the env was made from (e.g. `"Walker2d-v5"`), for messages and run names.
    fn id(&self) -> &str;
    fn obs_dim(&self) -> usize;
    fn action_dim(&self) -> usize;
    /// Lower bound of each action dimension (length [`Env::action_dim`]).
    fn action_low(&self) -> &[f32];
    /// Upper bound of each action dimension (length [`Env::action_dim`]).
    fn action_high(&self) -> &[f32];
    /// The time limit after which [`Step::truncated`] is set.
    fn max_episode_steps(&self) -> usize;
    /// Start a new episode and return its first observation. `Some(seed)` reseeds the
    /// env's RNG (episodes from the same seed are identical); `None` continues the
    /// current RNG stream, so a sequence of resets after one seeded reset is
    /// reproducible too.
    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError>;
    /// Apply `action` (length [`Env::action_dim`]; panics otherwise, a caller bug;
    /// a NaN or infinite entry is an error).
    /// Stepping after `terminated`/`truncated` without a reset is an error.
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError>;
}

/// Why an environment could not be made or stepped. Every message is one line.
#[derive(Clone, Debug, Error)]
pub enum EnvError {
    #[error("unknown environment id `{id}`: {detail}")]
    UnknownId { id: String, detail: String },
    #[error(
        "env {id} is not built in (built-in: {builtin}); gymnasium envs need the Python \
         bridge: rebuild with `--features python`"
    )]
    PythonFeatureDisabled { id: String, builtin: &'static str },
    #[error("env {id} has a Discrete action space; crossnorm needs a continuous Box action space")]
    DiscreteActionSpace { id: String },
    #[error("env {id} has action space {space}; crossnorm needs a continuous Box action space")]
    UnsupportedActionSpace { id: String, space: String },
    #[error(
        "env {id} has observation space {space}; crossnorm needs a flat Box observation space"
    )]
    UnsupportedObservationSpace { id: String, space: String },
    #[error("Python package `{package}` is missing ({detail}); install it with: {INSTALL_HINT}")]
    MissingPackage { package: String, detail: String },
    #[error("Python setup failed: {detail}")]
    PythonSetup { detail: String },
    #[error("env {id}: observation has shape {found:?}, expected {expected} values")]
    ObservationShape {
        id: String,
        found: Vec<usize>,
        expected: usize,
    },
    #[error("env {id}: observation value {value} at index {index} is not a finite f32")]
    NonFiniteObservation {
        id: String,
        index: usize,
        value: f64,
    },
    #[error("env {id}: non-finite action value {value} at index {index}")]
    NonFiniteAction {
        id: String,
        index: usize,
        value: f32,
    },
    #[error("env {id}: non-finite reward {value}")]
    NonFiniteReward { id: String, value: f64 },
    #[error("env {id}: step called after the episode ended; call reset first")]
    StepAfterDone { id: String },
    #[error("env {id}: step called before the first reset")]
    StepBeforeReset { id: String },
    /// Any other Python exception, reduced to `Type: message` (no traceback).
    #[error("env {id}: {during} failed: {message}")]
    Python {
        id: String,
        during: &'static str,
        message: String,
    },
}

/// The ids that [`make_env`] builds in Rust, without Python.
pub const BUILTIN_IDS: &str = toy::POINT_MASS_ID;

/// Make the env named `id`, seeded with `seed`: the first `reset(None)` uses `seed`,
/// so two envs made with the same id and seed produce the same episodes.
///
/// Built-in ids ([`BUILTIN_IDS`]) are always available; every other id is passed to
/// `gymnasium.make` when the crate is built with `--features python`.
pub fn make_env(id: &str, seed: u64) -> Result<Box<dyn Env>, EnvError> {
    if id == toy::POINT_MASS_ID {
        return Ok(Box::new(toy::PointMass::new(seed)));
    }
    #[cfg(feature = "python")]
    {
        Ok(Box::new(gym::GymEnv::new(id, seed)?))
    }
    #[cfg(not(feature = "python"))]
    {
        Err(EnvError::PythonFeatureDisabled {
            id: id.to_string(),
            builtin: BUILTIN_IDS,
        })
    }
}

/// Return the first non-finite entry of `values` as `(index, value)`.
pub(crate) fn first_non_finite(values: impl IntoIterator<Item = f64>) -> Option<(usize, f64)> {
    values.into_iter().enumerate().find(|(_, v)| !v.is_finite())
}
