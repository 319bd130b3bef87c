//! gymnasium environments through pyo3 (MuJoCo's Walker2d-v5, Hopper-v5, … and any
//! other gymnasium id with a flat Box observation space and a Box action space).
//!
//! The interpreter is embedded (pyo3 `auto-initialize`), so its packages come from a
//! virtual environment found at first use, in this order:
//! `$VIRTUAL_ENV`, then `.venv` in the current directory or any parent, then `.venv`
//! next to this crate's `Cargo.toml`. Its `site-packages` is added with
//! `site.addsitedir` (so `.pth` files work) ahead of the interpreter's own paths, so
//! the venv's numpy wins over a system one.
//!
//! Stepping is the hot path (the trainer steps millions of times): the bound `step`
//! method is looked up once, actions are written into one preallocated float32 numpy
//! array through the buffer protocol, and observations are copied out of the returned
//! array's buffer in one `memcpy`-like call, without building Python floats.
//!
//! Every Python exception is turned into a one-line [`EnvError`]: `Type: message`,
//! never a traceback.

use std::path::{Path, PathBuf};

use pyo3::buffer::{PyBuffer, PyUntypedBuffer};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple};

use super::{first_non_finite, Env, EnvError, Step, INSTALL_HINT};

/// Time limit added when a gymnasium env registers none, so that truncation exists.
pub const DEFAULT_TIME_LIMIT: usize = 1000;

/// A gymnasium env (`gymnasium.make(id)`, with gymnasium's own time limit).
pub struct GymEnv {
    id: String,
    env: Py<PyAny>,
    /// `env.step` and `env.reset`, bound once to skip an attribute lookup per call.
    step_fn: Py<PyAny>,
    reset_fn: Py<PyAny>,
    /// The float32 numpy array handed to every `step`; see [`GymEnv::step`].
    action_array: Py<PyAny>,
    action_buffer: PyBuffer<f32>,
    obs_dim: usize,
    low: Vec<f32>,
    high: Vec<f32>,
    max_episode_steps: usize,
    /// The seed given to [`super::make_env`], used by the first `reset(None)`.
    pending_seed: Option<u64>,
    /// `None` before the first reset; `Some(true)` once the episode has ended.
    done: Option<bool>,
    /// Scratch for observations that arrive as float64 (MuJoCo), reused every step.
    obs_f64: Vec<f64>,
}

impl GymEnv {
    /// Make `id` with gymnasium; `seed` seeds the first `reset(None)`.
    pub fn new(id: &str, seed: u64) -> Result<Self, EnvError> {
        Python::attach(|py| {
            let gym = python_modules(py)?;
            let err = |during: &'static str| move |e: PyErr| python_error(py, id, during, e);

            let env = gym
                .gymnasium
                .bind(py)
                .call_method1("make", (id,))
                .map_err(|e| make_error(py, gym, id, e))?;
            let spec_steps = env
                .getattr("spec")
                .and_then(|spec| {
                    if spec.is_none() {
                        Ok(None)
                    } else {
                        spec.getattr("max_episode_steps")?
                            .extract::<Option<usize>>()
                    }
                })
                .map_err(err("reading env.spec"))?;
            let (env, max_episode_steps) = match spec_steps {
                Some(steps) => (env, steps),
                None => {
                    let wrapped = gym
                        .gymnasium
                        .bind(py)
                        .getattr("wrappers")
                        .and_then(|w| w.call_method1("TimeLimit", (env, DEFAULT_TIME_LIMIT)))
                        .map_err(err("adding a TimeLimit"))?;
                    (wrapped, DEFAULT_TIME_LIMIT)
                }
            };

            let (low, high) = action_bounds(
                py,
                gym,
                id,
                &env.getattr("action_space")
                    .map_err(err("reading action_space"))?,
            )?;
            let obs_dim = observation_dim(
                py,
                gym,
                id,
                &env.getattr("observation_space")
                    .map_err(err("reading observation_space"))?,
            )?;

            let numpy = gym.numpy.bind(py);
            let action_array = numpy
                .call_method1(
                    "zeros",
                    (
                        low.len(),
                        numpy.getattr("float32").map_err(err("numpy.float32"))?,
                    ),
                )
                .map_err(err("allocating the action array"))?;
            let action_buffer =
                PyBuffer::<f32>::get(&action_array).map_err(err("buffer of the action array"))?;

            Ok(Self {
                id: id.to_string(),
                step_fn: env
                    .getattr("step")
                    .map_err(err("reading env.step"))?
                    .unbind(),
                reset_fn: env
                    .getattr("reset")
                    .map_err(err("reading env.reset"))?
                    .unbind(),
                env: env.unbind(),
                action_array: action_array.unbind(),
                action_buffer,
                obs_dim,
                low,
                high,
                max_episode_steps,
                pending_seed: Some(seed),
                done: None,
                obs_f64: vec![0.0; obs_dim],
            })
        })
    }

    /// Copy the observation array `obs` out through the buffer protocol (float64 or
    /// float32 arrays; anything else goes through `numpy.asarray(obs, float64)` first).
    fn read_observation(
        &mut self,
        py: Python<'_>,
        obs: &Bound<'_, PyAny>,
    ) -> Result<Vec<f32>, EnvError> {
        let err = |e: PyErr| python_error(py, &self.id, "reading the observation", e);
        let buffer = match PyUntypedBuffer::get(obs) {
            Ok(buffer) => buffer,
            Err(_) => {
                // Not an array (a list, a scalar): let numpy convert it once.
                let numpy = python_modules(py)?.numpy.bind(py);
                let array = numpy
                    .call_method1("asarray", (obs, numpy.getattr("float64").map_err(err)?))
                    .map_err(err)?;
                PyUntypedBuffer::get(&array).map_err(err)?
            }
        };
        if buffer.item_count() != self.obs_dim {
            return Err(EnvError::ObservationShape {
                id: self.id.clone(),
                found: buffer.shape().to_vec(),
                expected: self.obs_dim,
            });
        }
        let mut out = vec![0.0f32; self.obs_dim];
        if let Ok(typed) = buffer.as_typed::<f32>() {
            typed.copy_to_slice(py, &mut out).map_err(err)?;
            if let Some((index, value)) = first_non_finite(out.iter().map(|&v| v as f64)) {
                return Err(EnvError::NonFiniteObservation {
                    id: self.id.clone(),
                    index,
                    value,
                });
            }
        } else if let Ok(typed) = buffer.as_typed::<f64>() {
            typed.copy_to_slice(py, &mut self.obs_f64).map_err(err)?;
            for (index, (&value, narrowed)) in self.obs_f64.iter().zip(out.iter_mut()).enumerate() {
                *narrowed = value as f32;
                // Checked after narrowing: a finite f64 beyond f32's range becomes infinite.
                if !narrowed.is_finite() {
                    return Err(EnvError::NonFiniteObservation {
                        id: self.id.clone(),
                        index,
                        value,
                    });
                }
            }
        } else {
            let numpy = python_modules(py)?.numpy.bind(py);
            let array = numpy
                .call_method1("asarray", (obs, numpy.getattr("float32").map_err(err)?))
                .map_err(err)?;
            return self.read_observation(py, &array);
        }
        Ok(out)
    }
}

impl Env for GymEnv {
    fn id(&self) -> &str {
        &self.id
    }

    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn action_dim(&self) -> usize {
        self.low.len()
    }

    fn action_low(&self) -> &[f32] {
        &self.low
    }

    fn action_high(&self) -> &[f32] {
        &self.high
    }

    fn max_episode_steps(&self) -> usize {
        self.max_episode_steps
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        let seed = seed.or(self.pending_seed.take());
        self.pending_seed = None;
        Python::attach(|py| {
            let err = |e: PyErr| python_error(py, &self.id, "reset", e);
            let kwargs = PyDict::new(py);
            if let Some(seed) = seed {
                kwargs.set_item("seed", seed).map_err(err)?;
            }
            let out = self
                .reset_fn
                .bind(py)
                .call((), Some(&kwargs))
                .map_err(err)?;
            let obs = out.get_item(0).map_err(err)?;
            let obs = self.read_observation(py, &obs)?;
            self.done = Some(false);
            Ok(obs)
        })
    }

    /// The same float32 array object is passed to every `env.step` call with the new
    /// action written into it. gymnasium's MuJoCo and classic-control envs copy the
    /// action out (`data.ctrl[:] = action`, `np.clip`), so reusing it is safe there
    /// and saves allocating a numpy array per step.
    #[track_caller]
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        assert_eq!(
            action.len(),
            self.low.len(),
            "{}: action has {} entries, expected {}",
            self.id,
            action.len(),
            self.low.len()
        );
        match self.done {
            None => {
                return Err(EnvError::StepBeforeReset {
                    id: self.id.clone(),
                })
            }
            Some(true) => {
                return Err(EnvError::StepAfterDone {
                    id: self.id.clone(),
                })
            }
            Some(false) => {}
        }
        if let Some((index, value)) = first_non_finite(action.iter().map(|&a| a as f64)) {
            return Err(EnvError::NonFiniteAction {
                id: self.id.clone(),
                index,
                value: value as f32,
            });
        }
        Python::attach(|py| {
            let err = |e: PyErr| python_error(py, &self.id, "step", e);
            self.action_buffer
                .copy_from_slice(py, action)
                .map_err(err)?;
            let out = self
                .step_fn
                .bind(py)
                .call1((self.action_array.bind(py),))
                .map_err(err)?;
            let out = out.cast::<PyTuple>().map_err(|e| err(e.into()))?;
            let reward: f64 = out.get_item(1).and_then(|r| r.extract()).map_err(err)?;
            let terminated = out.get_item(2).and_then(|t| t.is_truthy()).map_err(err)?;
            let truncated = out.get_item(3).and_then(|t| t.is_truthy()).map_err(err)?;
            let obs = self.read_observation(py, &out.get_item(0).map_err(err)?)?;
            if !reward.is_finite() {
                return Err(EnvError::NonFiniteReward {
                    id: self.id.clone(),
                    value: reward,
                });
            }
            self.done = Some(terminated || truncated);
            Ok(Step {
                obs,
                reward,
                terminated,
                truncated,
            })
        })
    }
}

impl Drop for GymEnv {
    fn drop(&mut self) {
        // Frees MuJoCo's model and any viewer; an error while closing has nowhere to go.
        Python::attach(|py| {
            let _ = self.env.bind(py).call_method0("close");
        });
    }
}

/// The Python modules every env needs, imported once per process.
struct Modules {
    gymnasium: Py<PyModule>,
    numpy: Py<PyModule>,
    spaces: Py<PyModule>,
    error: Py<PyModule>,
}

/// Find the venv, put it on `sys.path` and import gymnasium and numpy, once. A failure
/// is remembered: the interpreter state would not change on a second try.
///
/// A `PyOnceLock`, not a `std::sync::OnceLock`: imports release the GIL, and a second
/// thread blocking on a plain lock while attached would never let the first finish.
fn python_modules(py: Python<'_>) -> Result<&'static Modules, EnvError> {
    static MODULES: PyOnceLock<Result<Modules, EnvError>> = PyOnceLock::new();
    MODULES
        .get_or_init(py, || import_modules(py))
        .as_ref()
        .map_err(Clone::clone)
}

fn import_modules(py: Python<'_>) -> Result<Modules, EnvError> {
    let venv = find_venv();
    let searched = match &venv {
        Some(venv) => {
            add_site_packages(py, venv)?;
            format!("venv {}", venv.display())
        }
        None => format!(
            "no venv found: looked at $VIRTUAL_ENV, .venv in the current directory and its parents, and {}/.venv",
            env!("CARGO_MANIFEST_DIR")
        ),
    };
    let import = |name: &str| {
        PyModule::import(py, name).map(Bound::unbind).map_err(|e| {
            // ModuleNotFoundError.name is the module that is missing, which may be a
            // dependency (numpy) rather than the one imported (gymnasium).
            let missing = e
                .value(py)
                .getattr("name")
                .ok()
                .and_then(|n| n.extract::<String>().ok())
                .unwrap_or_else(|| name.to_string());
            let missing = missing.split('.').next().unwrap_or(name).to_string();
            EnvError::MissingPackage {
                package: missing,
                detail: format!("{}; {searched}", exception_line(py, &e)),
            }
        })
    };
    Ok(Modules {
        numpy: import("numpy")?,
        gymnasium: import("gymnasium")?,
        spaces: import("gymnasium.spaces")?,
        error: import("gymnasium.error")?,
    })
}

/// `$VIRTUAL_ENV`, else `.venv` in the current directory or a parent, else `.venv`
/// next to the crate root.
fn find_venv() -> Option<PathBuf> {
    if let Some(venv) = std::env::var_os("VIRTUAL_ENV").filter(|v| !v.is_empty()) {
        return Some(PathBuf::from(venv));
    }
    let cwd = std::env::current_dir().ok();
    let from_cwd = cwd
        .iter()
        .flat_map(|dir| dir.ancestors())
        .map(|dir| dir.join(".venv"))
        .find(|p| p.is_dir());
    from_cwd.or_else(|| {
        Some(Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv")).filter(|p| p.is_dir())
    })
}

/// Add the venv's `site-packages` for the embedded interpreter's version ahead of the
/// existing `sys.path`. A venv made with another Python version cannot be used: its
/// compiled packages (numpy, mujoco) would not load.
fn add_site_packages(py: Python<'_>, venv: &Path) -> Result<(), EnvError> {
    let python_error = |e: PyErr| EnvError::PythonSetup {
        detail: exception_line(py, &e),
    };
    let version: (u32, u32) = py
        .import("sys")
        .and_then(|sys| sys.getattr("version_info"))
        .and_then(|v| Ok((v.get_item(0)?.extract()?, v.get_item(1)?.extract()?)))
        .map_err(python_error)?;
    let unix = venv
        .join("lib")
        .join(format!("python{}.{}", version.0, version.1))
        .join("site-packages");
    let windows = venv.join("Lib").join("site-packages");
    let Some(site_packages) = [unix, windows].into_iter().find(|p| p.is_dir()) else {
        return Err(EnvError::PythonSetup {
            detail: format!(
                "venv {} has no site-packages for Python {}.{} (the version crossnorm was built against); \
                 recreate it with that python3: {INSTALL_HINT}",
                venv.display(),
                version.0,
                version.1
            ),
        });
    };
    let locals = PyDict::new(py);
    locals
        .set_item("site_packages", site_packages.to_string_lossy())
        .map_err(python_error)?;
    py.run(
        c"import site, sys
before = len(sys.path)
site.addsitedir(site_packages)
added = sys.path[before:]
del sys.path[before:]
sys.path[0:0] = added",
        None,
        Some(&locals),
    )
    .map_err(python_error)
}

/// Map an exception from `gymnasium.make(id)` to the error a user can act on.
fn make_error(py: Python<'_>, modules: &Modules, id: &str, e: PyErr) -> EnvError {
    let line = exception_line(py, &e);
    let error = modules.error.bind(py);
    let is = |name: &str| {
        error
            .getattr(name)
            .map(|class| e.is_instance(py, &class))
            .unwrap_or(false)
    };
    if is("UnregisteredEnv")
        || is("DeprecatedEnv")
        || (is("Error") && line.contains("Malformed environment ID"))
    {
        EnvError::UnknownId {
            id: id.to_string(),
            detail: format!("gymnasium says: {}", message_only(py, &e)),
        }
    } else if is("DependencyNotInstalled") {
        let message = message_only(py, &e);
        // gymnasium names the extra to install, e.g. `pip install "gymnasium[mujoco]"`.
        let package = message
            .find("gymnasium[")
            .and_then(|start| {
                message[start..]
                    .find(']')
                    .map(|end| message[start..start + end + 1].to_string())
            })
            .unwrap_or_else(|| "a dependency of gymnasium".to_string());
        EnvError::MissingPackage {
            package,
            detail: format!("needed by {id}: {message}"),
        }
    } else if e.is_instance_of::<pyo3::exceptions::PyImportError>(py) {
        let package = e
            .value(py)
            .getattr("name")
            .ok()
            .and_then(|n| n.extract::<String>().ok())
            .unwrap_or_else(|| "?".into());
        EnvError::MissingPackage {
            package,
            detail: format!("needed by {id}: {line}"),
        }
    } else {
        EnvError::Python {
            id: id.to_string(),
            during: "gymnasium.make",
            message: line,
        }
    }
}

/// Per-dimension bounds of a Box action space; other spaces are refused.
fn action_bounds(
    py: Python<'_>,
    modules: &Modules,
    id: &str,
    space: &Bound<'_, PyAny>,
) -> Result<(Vec<f32>, Vec<f32>), EnvError> {
    let err = |e: PyErr| python_error(py, id, "reading the action space", e);
    let spaces = modules.spaces.bind(py);
    if space
        .is_instance(&spaces.getattr("Discrete").map_err(err)?)
        .map_err(err)?
    {
        return Err(EnvError::DiscreteActionSpace { id: id.to_string() });
    }
    let unsupported = || EnvError::UnsupportedActionSpace {
        id: id.to_string(),
        space: repr(space),
    };
    if !space
        .is_instance(&spaces.getattr("Box").map_err(err)?)
        .map_err(err)?
    {
        return Err(unsupported());
    }
    let shape: Vec<usize> = space
        .getattr("shape")
        .and_then(|s| s.extract())
        .map_err(err)?;
    if shape.len() != 1 {
        return Err(unsupported());
    }
    let low = float_vector(py, modules, &space.getattr("low").map_err(err)?).map_err(err)?;
    let high = float_vector(py, modules, &space.getattr("high").map_err(err)?).map_err(err)?;
    // Agents squash into [low, high]; an unbounded dimension has no such interval.
    if let Some((index, value)) = first_non_finite(low.iter().chain(&high).copied()) {
        return Err(EnvError::UnsupportedActionSpace {
            id: id.to_string(),
            space: format!(
                "{} (dimension {} has bound {value})",
                repr(space),
                index % low.len()
            ),
        });
    }
    Ok((
        low.iter().map(|&v| v as f32).collect(),
        high.iter().map(|&v| v as f32).collect(),
    ))
}

/// Length of a flat Box observation space.
fn observation_dim(
    py: Python<'_>,
    modules: &Modules,
    id: &str,
    space: &Bound<'_, PyAny>,
) -> Result<usize, EnvError> {
    let err = |e: PyErr| python_error(py, id, "reading the observation space", e);
    let is_box = space
        .is_instance(&modules.spaces.bind(py).getattr("Box").map_err(err)?)
        .map_err(err)?;
    let shape: Option<Vec<usize>> = if is_box {
        Some(
            space
                .getattr("shape")
                .and_then(|s| s.extract())
                .map_err(err)?,
        )
    } else {
        None
    };
    match shape.as_deref() {
        Some([n]) => Ok(*n),
        _ => Err(EnvError::UnsupportedObservationSpace {
            id: id.to_string(),
            space: repr(space),
        }),
    }
}

/// `numpy.asarray(x, float64)` copied into a Vec.
fn float_vector(py: Python<'_>, modules: &Modules, x: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let numpy = modules.numpy.bind(py);
    let array = numpy.call_method1("ascontiguousarray", (x, numpy.getattr("float64")?))?;
    PyBuffer::<f64>::get(&array)?.to_vec(py)
}

fn python_error(py: Python<'_>, id: &str, during: &'static str, e: PyErr) -> EnvError {
    EnvError::Python {
        id: id.to_string(),
        during,
        message: exception_line(py, &e),
    }
}

/// `Type: message` on one line (exception messages may span several).
fn exception_line(py: Python<'_>, e: &PyErr) -> String {
    let name = e
        .get_type(py)
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "Exception".into());
    format!("{name}: {}", message_only(py, e))
}

fn message_only(py: Python<'_>, e: &PyErr) -> String {
    let message = e.value(py).str().map(|s| s.to_string()).unwrap_or_default();
    message.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn repr(x: &Bound<'_, PyAny>) -> String {
    x.repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| "<unprintable>".into())
}
