//! `crossnorm._crossnorm`: the linear toolkit of crossnorm as a Python extension module.
//!
//! Every entry point builds the library's typed request the CLI builds
//! (`crossnorm::run::phase::PhaseRequest`, `crossnorm::run::stress::StressRequest`) or
//! calls the function the CLI calls (`growth_rate`), so arrays equal the CLI's `grid.npy`
//! / `rate.npy` / `rates-FAMILY.npy` bit for bit and summaries are the CLI's own. The solver
//! runs with the GIL released, in chunks of grid rows (or MDPs) with a signal check
//! between chunks, so Ctrl-C interrupts a long grid; each pixel's value depends only on
//! (problem, α, β), never on the chunk it lands in.
//!
//! Keywords go into the requests' settings as typed values (None: the library's default,
//! which is the CLI's) and are validated by the library with the CLI's messages; no
//! argument strings are built. Problem arrays are validated by `Problem::from_rows`.
use std::path::PathBuf;
use std::time::Instant;

use clap::ValueEnum;
use numpy::ndarray::{Array1, Array2, Ix1, Ix2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyList, PyString};
use serde_json::Value;

use crossnorm::linear::load::{load_file, load_mdp, LoadError, ProblemSpec};
use crossnorm::linear::random::FeatureDist;
use crossnorm::linear::solve::iterate_theta;
use crossnorm::linear::{
    Algorithm, AlgorithmProblem, AlgorithmSettings, Axis, FeatureNorm, Grid, Method, Param,
    ParamAxes, PixelResult, Prepared, Problem, ProblemError, Rows, Scale, SolveSettings, Variant,
    Verdict,
};
use crossnorm::phase_diagram::{verdict_code, CONVERGES, DIVERGES, MARGINAL};
use crossnorm::run::phase::{PhaseRequest, PhaseSettings, PhaseSource, DEFAULT_AXIS};
use crossnorm::run::stress::{family, parse_families, StressRequest, StressSettings};
use crossnorm::stress::families::FeatureKind;
use crossnorm::stress::sweep::parse_pairs;

/// The crossnorm crate's version (this crate's version is kept equal to it).
const CROSSNORM_VERSION: &str = env!("CARGO_PKG_VERSION");

/// Each solver chunk aims at this many seconds between two signal checks: long enough
/// that the barrier at a chunk's end (at most one 128-pixel work item idle per thread)
/// costs under 1 %, short enough that Ctrl-C answers at once.
const CHUNK_SECONDS: f64 = 0.1;

// ---------------------------------------------------------------------------------
// Errors

fn value_error(msg: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(msg.to_string())
}

fn problem_error(e: ProblemError) -> PyErr {
    value_error(e)
}

fn load_error(e: LoadError) -> PyErr {
    match e {
        LoadError::Read { .. } => PyOSError::new_err(e.to_string()),
        _ => value_error(e),
    }
}

/// An anyhow error as the CLI prints it (the cause chain on one line).
fn chain(e: &anyhow::Error) -> String {
    e.chain()
        .map(|c| c.to_string())
        .collect::<Vec<_>>()
        .join(": ")
}

// ---------------------------------------------------------------------------------
// Arrays in and out

/// `numpy.asarray(obj, dtype=float64)`: lists, tuples and arrays of any real dtype.
fn as_f64<'py>(
    py: Python<'py>,
    field: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let np = py.import("numpy")?;
    let not_real = |e: String| {
        value_error(format!(
            "field \"{field}\": not an array of real numbers ({e})"
        ))
    };
    // First as it is, to see its dtype: a cast to float64 would drop an imaginary part
    // (with only a NumPy warning) and turn objects into whatever float() makes of them.
    let raw = np
        .call_method1("asarray", (obj,))
        .map_err(|e| not_real(e.to_string()))?;
    let dtype = raw.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    // b bool, i signed, u unsigned integer, f float: the real dtypes.
    if !matches!(kind.as_str(), "b" | "i" | "u" | "f") {
        return Err(not_real(format!(
            "dtype {} is not real, expected bool, integer or float",
            dtype.str()?
        )));
    }
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", np.getattr("float64")?)?;
    let arr = np
        .call_method("asarray", (raw,), Some(&kwargs))
        .map_err(|e| not_real(e.to_string()))?;
    Ok(arr.cast_into::<PyArrayDyn<f64>>()?)
}

fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

fn vec1(py: Python<'_>, field: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let arr = as_f64(py, field, obj)?;
    let ro = arr.readonly();
    let view = ro.as_array();
    if view.ndim() != 1 {
        return Err(value_error(format!(
            "field \"{field}\": has shape {}, expected a 1-D array",
            shape_str(view.shape())
        )));
    }
    let v = view.into_dimensionality::<Ix1>().expect("checked 1-D");
    Ok(v.iter().copied().collect())
}

fn mat2(py: Python<'_>, field: &str, obj: &Bound<'_, PyAny>) -> PyResult<faer::Mat<f64>> {
    let arr = as_f64(py, field, obj)?;
    let ro = arr.readonly();
    let view = ro.as_array();
    if view.ndim() != 2 {
        return Err(value_error(format!(
            "field \"{field}\": has shape {}, expected a 2-D array (rows × features)",
            shape_str(view.shape())
        )));
    }
    let v = view.into_dimensionality::<Ix2>().expect("checked 2-D");
    Ok(faer::Mat::from_fn(v.nrows(), v.ncols(), |i, j| v[[i, j]]))
}

fn mat_to_py<'py>(py: Python<'py>, m: &faer::Mat<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

fn vec_to_py<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    Array1::from(v.to_vec()).into_pyarray(py)
}

/// Row-major `rows × cols` values as a 2-D array, taking ownership (no copy).
fn grid_to_py<T: numpy::Element>(
    py: Python<'_>,
    rows: usize,
    cols: usize,
    v: Vec<T>,
) -> Bound<'_, PyArray2<T>> {
    Array2::from_shape_vec((rows, cols), v)
        .expect("one value per pixel")
        .into_pyarray(py)
}

/// A JSON value (a summary) as Python objects: dict, list, str, int, float, bool, None.
fn json_to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else if let Some(u) = n.as_u64() {
                u.into_pyobject(py)?.into_any()
            } else {
                PyFloat::new(py, n.as_f64().expect("a JSON number")).into_any()
            }
        }
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(a) => {
            let list = PyList::empty(py);
            for x in a {
                list.append(json_to_py(py, x)?)?;
            }
            list.into_any()
        }
        Value::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

fn verdict_name(v: Verdict) -> &'static str {
    match v {
        Verdict::Converges => "converges",
        Verdict::Diverges => "diverges",
        Verdict::Marginal => "marginal",
    }
}

// ---------------------------------------------------------------------------------
// Problem

/// A policy-evaluation problem in reduced form (rows dᵢ, φᵢ, φ'ᵢ, rᵢ; γ; θ₀), with its
/// moments μ, μ', C, X, b, r̄ computed once.
///
/// ``Problem(weights=d, phi=Phi, next_phi=Phi_next, reward=r, theta0=theta0, gamma=0.99)``
/// builds one from arrays (shapes n, n×k, n×k, n, k), validated as the CLI validates a
/// problem.json: ValueError names the field and the bad value. ``Problem.from_mdp(path)``,
/// ``Problem.load(path)``, ``crossnorm.baird()`` and ``crossnorm.random_baird(k, dist, seed)``
/// are the other sources.
#[pyclass(name = "Problem", module = "crossnorm", frozen)]
pub struct PyProblem {
    inner: Problem,
    /// The MDP behind the problem (Baird, random-baird, an MDP file): what
    /// ``sampled(transitions=True)`` draws from.
    mdp: Option<crossnorm::linear::mdp::MdpFile>,
}

#[pymethods]
impl PyProblem {
    #[new]
    #[pyo3(signature = (*, weights, phi, next_phi, reward, theta0, gamma = 0.99, name = "custom"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        weights: &Bound<'_, PyAny>,
        phi: &Bound<'_, PyAny>,
        next_phi: &Bound<'_, PyAny>,
        reward: &Bound<'_, PyAny>,
        theta0: &Bound<'_, PyAny>,
        gamma: f64,
        name: &str,
    ) -> PyResult<Self> {
        let rows = Rows {
            weights: vec1(py, "weights", weights)?,
            phi: mat2(py, "phi", phi)?,
            next_phi: mat2(py, "next_phi", next_phi)?,
            reward: vec1(py, "reward", reward)?,
        };
        let theta0 = vec1(py, "theta0", theta0)?;
        let inner = Problem::from_rows(name, gamma, rows, theta0).map_err(problem_error)?;
        Ok(PyProblem { inner, mdp: None })
    }

    /// A tabular MDP file (the format of mdps/*.json), reduced as the CLI reduces it.
    #[staticmethod]
    fn from_mdp(path: PathBuf) -> PyResult<Self> {
        let mdp = load_mdp(&path).map_err(load_error)?;
        let inner = mdp.to_problem().map_err(|cause| {
            load_error(LoadError::Invalid {
                path: path.clone(),
                cause,
            })
        })?;
        Ok(PyProblem {
            inner,
            mdp: Some(mdp),
        })
    }

    /// A problem.json (rows, or moments and evaluation rows) or an MDP file, as the CLI's
    /// ``--problem FILE`` reads it.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let spec = ProblemSpec::File(path.clone());
        Ok(PyProblem {
            inner: load_file(&path).map_err(load_error)?,
            mdp: spec.mdp().map_err(load_error)?,
        })
    }

    /// Write the problem as problem.json (atomically: a temporary name, then rename).
    /// ``Problem.load`` reads back the very same doubles.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        crossnorm::io::write_json(&path, &self.inner.to_json())
            .map_err(|e| PyOSError::new_err(chain(&e)))
    }

    /// The moments as a dict of arrays: ``mu`` (μ = Σ dᵢφᵢ), ``mu_next`` (μ' = Σ dᵢφ'ᵢ),
    /// ``C`` (Σ dᵢφᵢφᵢᵀ), ``X`` (Σ dᵢφᵢφ'ᵢᵀ), ``b`` (Σ dᵢrᵢφᵢ) and ``rbar`` (r̄ = Σ dᵢrᵢ).
    fn moments<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = &self.inner.moments;
        let d = PyDict::new(py);
        d.set_item("mu", vec_to_py(py, &m.mu))?;
        d.set_item("mu_next", vec_to_py(py, &m.mu_next))?;
        d.set_item("C", mat_to_py(py, &m.c))?;
        d.set_item("X", mat_to_py(py, &m.x))?;
        d.set_item("b", vec_to_py(py, &m.b))?;
        d.set_item("rbar", m.rbar)?;
        Ok(d)
    }

    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }
    /// Discount γ.
    #[getter]
    fn gamma(&self) -> f64 {
        self.inner.gamma
    }
    /// Number of features k.
    #[getter]
    fn k(&self) -> usize {
        self.inner.k()
    }
    /// Number of rows n (None for a buffer-sized problem stored as moments).
    #[getter]
    fn n(&self) -> Option<usize> {
        self.inner.rows.as_ref().map(|r| r.phi.nrows())
    }
    #[getter]
    fn theta0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec_to_py(py, &self.inner.theta0)
    }
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner.rows.as_ref().map(|r| vec_to_py(py, &r.weights))
    }
    #[getter]
    fn phi<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        self.inner.rows.as_ref().map(|r| mat_to_py(py, &r.phi))
    }
    #[getter]
    fn next_phi<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        self.inner.rows.as_ref().map(|r| mat_to_py(py, &r.next_phi))
    }
    #[getter]
    fn reward<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner.rows.as_ref().map(|r| vec_to_py(py, &r.reward))
    }
    /// Rows predictions are evaluated on (V̄ is their weighted mean |V|).
    #[getter]
    fn eval_phi<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.eval_phi)
    }
    #[getter]
    fn eval_weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec_to_py(py, &self.inner.eval_weights)
    }

    fn __repr__(&self) -> String {
        let p = &self.inner;
        match &p.rows {
            Some(r) => format!(
                "Problem(name={:?}, n={}, k={}, gamma={})",
                p.name,
                r.phi.nrows(),
                p.k(),
                p.gamma
            ),
            None => format!(
                "Problem(name={:?}, moments, eval rows={}, k={}, gamma={})",
                p.name,
                p.eval_phi.nrows(),
                p.k(),
                p.gamma
            ),
        }
    }
}

/// Baird's counterexample (Sutton & Barto §11.2): 7 states, 8 features, γ = 0.99.
#[pyfunction]
fn baird() -> PyProblem {
    PyProblem {
        inner: crossnorm::linear::baird::problem(),
        mdp: Some(crossnorm::linear::baird::mdp()),
    }
}

fn parse_enum<T: ValueEnum>(param: &str, s: &str) -> PyResult<T> {
    T::from_str(s, false).map_err(|_| {
        let names: Vec<String> = T::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value().map(|p| p.get_name().to_string()))
            .collect();
        value_error(format!(
            "{param}: {s:?} is invalid, expected one of {}",
            names.join(", ")
        ))
    })
}

/// Baird's MDP with k seeded random features per state (the paper's Fig. 6(c)), as the
/// CLI's ``--problem random-baird --features K --feature-dist DIST --seed SEED``.
/// ``dist``: ``uniform`` U[0, 1), ``gaussian`` N(0, 1) or ``relu`` max(0, N(0, 1)).
#[pyfunction]
#[pyo3(signature = (k = 8, dist = "gaussian", seed = 0))]
fn random_baird(k: usize, dist: &str, seed: u64) -> PyResult<PyProblem> {
    crossnorm::linear::random::check_features(k).map_err(value_error)?;
    let spec = ProblemSpec::RandomBaird {
        features: k,
        dist: parse_enum::<FeatureDist>("dist", dist)?,
        seed,
    };
    Ok(PyProblem {
        inner: spec.build().map_err(load_error)?,
        mdp: spec.mdp().map_err(load_error)?,
    })
}

// ---------------------------------------------------------------------------------
// Settings: the keywords as the library's typed settings

/// The phase-diagram settings of the keyword arguments (None: the library's default,
/// which is the CLI's), validated by the library with the CLI's messages.
#[allow(clippy::too_many_arguments)]
fn phase_settings(
    iters: Option<i64>,
    eta: Option<f64>,
    gamma: Option<f64>,
    method: Option<&str>,
    vmax: Option<f64>,
    variant: &VariantKw,
    algorithm: AlgorithmSettings,
    alpha: Vec<f64>,
    beta: Vec<f64>,
) -> PyResult<PhaseSettings> {
    let mut solve = SolveSettings::default();
    if let Some(i) = iters {
        solve.iters = u64::try_from(i).map_err(|_| {
            value_error(format!(
                "--iters: value {i} is invalid, expected a positive number of updates"
            ))
        })?;
    }
    if let Some(e) = eta {
        solve.eta = e;
    }
    if let Some(m) = method {
        solve.method = parse_enum::<Method>("method", m)?;
    }
    let settings = PhaseSettings {
        alpha,
        beta,
        tile: None,
        solve,
        gamma,
        variant: variant.variant()?,
        vmax,
        lambda_star: variant.lambda_star,
        contraction: variant.contraction,
        algorithm,
        axes: None,
    };
    settings.validate().map_err(|e| value_error(chain(&e)))?;
    Ok(settings)
}

/// A parameter keyword of `phase_diagram`.
enum ParamKw {
    Absent,
    Value(f64),
    /// An axis: its values and whether it is logarithmic ("log:LO:HI:COUNT").
    Range(Vec<f64>, bool),
}

/// None, a number, a range string ("LO:HI:COUNT", "log:LO:HI:COUNT") or a 1-D array.
fn param_kw(py: Python<'_>, p: Param, obj: Option<&Bound<'_, PyAny>>) -> PyResult<ParamKw> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(ParamKw::Absent);
    };
    if let Ok(s) = obj.cast::<PyString>() {
        let (v, log) =
            crossnorm::linear::parse_range(p.flag(), &s.to_cow()?).map_err(value_error)?;
        return Ok(ParamKw::Range(v, log));
    }
    if let Ok(x) = obj.extract::<f64>() {
        return Ok(ParamKw::Value(x));
    }
    Ok(ParamKw::Range(keyword_vec(py, p.name(), obj)?, false))
}

/// The algorithm keywords of `phase_diagram` and `solve` (the CLI's --algorithm,
/// --trace-decay, --eta-w, --tau, --target-period).
#[derive(Default)]
struct AlgorithmKw<'a> {
    algorithm: Option<&'a str>,
    trace_decay: Option<f64>,
    eta_w: Option<f64>,
    tau: Option<f64>,
    target_period: Option<i64>,
}

impl AlgorithmKw<'_> {
    /// The settings (validated with the rest by [`PhaseSettings::validate`]).
    fn settings(&self) -> PyResult<AlgorithmSettings> {
        let algorithm = match self.algorithm {
            None => Algorithm::Td0,
            Some(name) => Algorithm::parse(name).ok_or_else(|| {
                let names: Vec<&str> = Algorithm::ALL.iter().map(|a| a.name()).collect();
                value_error(format!(
                    "algorithm: {name:?} is not one of {}",
                    names.join(", ")
                ))
            })?,
        };
        let target_period = self
            .target_period
            .map(|k| {
                u64::try_from(k).map_err(|_| {
                    value_error(format!(
                        "--target-period: value {k} is invalid, expected K ≥ 1 updates"
                    ))
                })
            })
            .transpose()?;
        Ok(AlgorithmSettings {
            algorithm,
            trace_decay: self.trace_decay,
            eta_w: self.eta_w,
            tau: self.tau,
            target_period,
        })
    }
}

/// The variant keywords of `phase_diagram` and `stress` (the CLI's --scale,
/// --feature-norm, --norm-eps, --l2, --lambda-star, --contraction); the library's
/// defaults and validation are the CLI's.
#[derive(Default)]
struct VariantKw<'a> {
    scale: Option<&'a str>,
    feature_norm: Option<&'a str>,
    norm_eps: Option<f64>,
    l2: Option<f64>,
    lambda_star: bool,
    contraction: bool,
}

impl VariantKw<'_> {
    /// The variant (unvalidated: [`PhaseSettings::validate`] checks it).
    fn variant(&self) -> PyResult<Variant> {
        let mut v = Variant::default();
        if let Some(s) = self.scale {
            v.scale = parse_enum::<Scale>("scale", s)?;
        }
        if let Some(f) = self.feature_norm {
            v.feature_norm = parse_enum::<FeatureNorm>("feature_norm", f)?;
        }
        if let Some(e) = self.norm_eps {
            v.norm_eps = e;
        }
        if let Some(l) = self.l2 {
            v.l2 = l;
        }
        Ok(v)
    }
}

/// An axis: a "LO:HI:COUNT" string (the CLI's form), or a 1-D array of finite, strictly
/// ascending values (rows β ascending, columns α ascending, as in grid.npy).
fn axis_values(
    py: Python<'_>,
    param: &str,
    obj: Option<&Bound<'_, PyAny>>,
    cli_default: &str,
) -> PyResult<Vec<f64>> {
    let flag = format!("--{param}");
    let from_str = |s: &str| {
        Axis::parse(&flag, s)
            .map(|a| a.values())
            .map_err(value_error)
    };
    let Some(obj) = obj else {
        return from_str(cli_default);
    };
    if let Ok(s) = obj.cast::<PyString>() {
        return from_str(&s.to_cow()?);
    }
    keyword_vec(py, param, obj)
}

/// A 1-D array keyword `param`, its errors naming the keyword (not a problem field).
fn keyword_vec(py: Python<'_>, param: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    vec1(py, param, obj).map_err(|e| {
        value_error(
            e.to_string()
                .replace(&format!("field \"{param}\""), param)
                .replace("ValueError: ", ""),
        )
    })
}

fn thread_pool(threads: Option<usize>) -> PyResult<Option<rayon::ThreadPool>> {
    if let Some(t) = threads {
        crossnorm::limits::check_threads(t).map_err(|e| value_error(chain(&e)))?;
    }
    match threads {
        None => Ok(None),
        Some(t) => rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .map(Some)
            .map_err(|e| PyOSError::new_err(format!("--threads {t}: {e}"))),
    }
}

fn in_pool<R: Send>(pool: Option<&rayon::ThreadPool>, f: impl FnOnce() -> R + Send) -> R {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

/// Next chunk length from the last one's length and time: aim at [`CHUNK_SECONDS`],
/// growing at most 16× at a time.
fn next_chunk(len: usize, seconds: f64, cap: usize) -> usize {
    let scaled = (len as f64 * CHUNK_SECONDS / seconds.max(1e-6)) as usize;
    scaled.clamp(1, len.saturating_mul(16)).min(cap.max(1))
}

/// Solve the grid (β rows × α columns) without the GIL, a chunk of rows at a time with a
/// signal check between chunks. The same pixels as one `Grid::solve_prepared` call.
fn solve_grid(
    py: Python<'_>,
    prepared: &Prepared,
    settings: &SolveSettings,
    alpha: &[f64],
    beta: &[f64],
    pool: Option<&rayon::ThreadPool>,
) -> PyResult<Vec<PixelResult>> {
    let nb = beta.len();
    let mut pixels = Vec::with_capacity(alpha.len() * nb);
    // One row first: its time sizes the next chunk, so a slow problem answers Ctrl-C
    // after one row and a fast one is done in a few chunks.
    let (mut row, mut rows) = (0, 1);
    while row < nb {
        let hi = (row + rows).min(nb);
        let sub = Grid {
            alpha: alpha.to_vec(),
            beta: beta[row..hi].to_vec(),
        };
        let t = Instant::now();
        let r = py.detach(|| in_pool(pool, || sub.solve_prepared(prepared, settings, &|_| {})));
        let seconds = t.elapsed().as_secs_f64();
        pixels.extend(r.pixels);
        py.check_signals()?;
        rows = next_chunk(hi - row, seconds, nb - hi);
        row = hi;
    }
    Ok(pixels)
}

// ---------------------------------------------------------------------------------
// Phase diagram

/// The result of :func:`phase_diagram`: arrays of shape [len(beta), len(alpha)] (rows β
/// ascending, columns α ascending, as grid.npy) and the summary the CLI writes.
#[pyclass(name = "PhaseDiagram", module = "crossnorm", frozen)]
pub struct PyPhaseDiagram {
    /// α values (columns).
    #[pyo3(get)]
    alpha: Py<PyArray1<f64>>,
    /// β values (rows).
    #[pyo3(get)]
    beta: Py<PyArray1<f64>>,
    /// ln V̄ after T updates (the CLI's grid.npy).
    #[pyo3(get)]
    ln_v: Py<PyArray2<f64>>,
    /// Asymptotic ln-growth per update of the prediction-visible spectrum (rate.npy).
    #[pyo3(get)]
    rate: Py<PyArray2<f64>>,
    /// ln ρ(I + ηÂ), every direction counted.
    #[pyo3(get)]
    raw_rate: Py<PyArray2<f64>>,
    /// Per-pixel floating-point floor: ln V̄ below it is noise.
    #[pyo3(get)]
    pixel_floor: Py<PyArray2<f64>>,
    /// int8: ``CONVERGES`` 0, ``DIVERGES`` 1, ``MARGINAL`` 2 (the codes of a tile's
    /// pixels.npy).
    #[pyo3(get)]
    verdict: Py<PyArray2<i8>>,
    /// The grid's floor (the summary's ``floor``).
    #[pyo3(get)]
    floor: f64,
    /// Top of the heatmap's colour scale: the ``vmax`` given, or ln V̄ at θ₀ + 30 (the
    /// summary's ``vmax``).
    #[pyo3(get)]
    vmax: f64,
    /// The CLI's summary.json as a dict.
    #[pyo3(get)]
    summary: Py<PyDict>,
    /// The problem solved (γ overridden if ``gamma`` was given; its features as given,
    /// before any ``scale``/``feature_norm``, as the CLI's problem.json).
    #[pyo3(get)]
    problem: Py<PyProblem>,
    /// λ*(α, β), the least ℓ2 that makes each pixel converge (the CLI's
    /// lambda_star.npy: 0 stable already, inf none does, NaN undetermined); None unless
    /// ``lambda_star=True``.
    #[pyo3(get)]
    lambda_star: Option<Py<PyArray2<f64>>>,
    /// Whether the update contracts on the visible subspace (bool; the CLI's
    /// contraction.npy); None unless ``contraction=True``.
    #[pyo3(get)]
    contraction: Option<Py<PyArray2<bool>>>,
}

#[pymethods]
impl PyPhaseDiagram {
    /// The heatmap's colour range ``(lo, hi)`` of ln V̄, as the CLI's heatmap takes it:
    /// from the grid's floor (or the smallest value above it) to the largest finite
    /// value, capped at ``vmax`` (None: no cap). ``colour_range(res.vmax)`` is the
    /// range of the CLI's heatmap.png.
    #[pyo3(signature = (vmax = None))]
    fn colour_range(&self, py: Python<'_>, vmax: Option<f64>) -> PyResult<(f64, f64)> {
        let ln_v = self.ln_v.bind(py).readonly();
        let floor = self.pixel_floor.bind(py).readonly();
        let (ln_v, floor_px) = (ln_v.as_array(), floor.as_array());
        if ln_v.shape() != floor_px.shape() {
            return Err(value_error(format!(
                "ln_v has shape {}, but pixel_floor {}",
                shape_str(ln_v.shape()),
                shape_str(floor_px.shape())
            )));
        }
        Ok(crossnorm::plot::heatmap::colour_range_of(
            ln_v.iter().copied().zip(floor_px.iter().copied()),
            self.floor,
            vmax,
        ))
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let s = self.summary.bind(py);
        let get = |k: &str| -> PyResult<String> {
            Ok(match s.get_item(k)? {
                Some(v) => v.str()?.to_string(),
                None => "?".into(),
            })
        };
        Ok(format!(
            "PhaseDiagram(problem={:?}, {}×{} pixels, converging={}, diverging={}, marginal={}, floor={:.1})",
            get("problem")?,
            self.beta.bind(py).len(),
            self.alpha.bind(py).len(),
            get("converging")?,
            get("diverging")?,
            get("marginal")?,
            self.floor
        ))
    }
}

/// ln V̄ of expected TD(0) over an (α, β) grid of recentering mixtures m = α μ + β μ'.
///
/// alpha, beta: 1-D arrays (finite, strictly ascending) or "LO:HI:COUNT" strings
/// (default "-1:2:201", like the CLI). iters (T, default 50 000), eta (η, default
/// 1e-3), gamma (default: the problem's own), method ("power" or "iterate"), threads
/// (default: all cores; results do not depend on it), vmax and out are the CLI's options:
/// with ``out`` the CLI's files (grid.npy, rate.npy, problem.json, heatmap.png/.svg,
/// summary.json) are written there too. The variants are the CLI's flags: scale
/// ("none" or "joint-std"), feature_norm ("none" or "layernorm"), norm_eps (default
/// 1e-5), l2 (λ ≥ 0, default 0), lambda_star and contraction (bool: also compute
/// λ* and the contraction flag per pixel, the ``lambda_star`` and ``contraction``
/// attributes). The GIL is released while solving; Ctrl-C interrupts
/// (KeyboardInterrupt). Arrays equal the CLI's bit for bit.
#[pyfunction]
#[pyo3(signature = (problem, alpha = None, beta = None, *, iters = None, eta = None, gamma = None, method = None, threads = None, vmax = None, out = None, scale = None, feature_norm = None, norm_eps = None, l2 = None, lambda_star = false, contraction = false, algorithm = None, trace_decay = None, eta_w = None, tau = None, target_period = None))]
#[allow(clippy::too_many_arguments)]
fn phase_diagram(
    py: Python<'_>,
    problem: &Bound<'_, PyProblem>,
    alpha: Option<&Bound<'_, PyAny>>,
    beta: Option<&Bound<'_, PyAny>>,
    iters: Option<i64>,
    eta: Option<&Bound<'_, PyAny>>,
    gamma: Option<&Bound<'_, PyAny>>,
    method: Option<&str>,
    threads: Option<usize>,
    vmax: Option<f64>,
    out: Option<PathBuf>,
    scale: Option<&str>,
    feature_norm: Option<&str>,
    norm_eps: Option<f64>,
    l2: Option<&Bound<'_, PyAny>>,
    lambda_star: bool,
    contraction: bool,
    algorithm: Option<&str>,
    trace_decay: Option<&Bound<'_, PyAny>>,
    eta_w: Option<&Bound<'_, PyAny>>,
    tau: Option<&Bound<'_, PyAny>>,
    target_period: Option<i64>,
) -> PyResult<PyPhaseDiagram> {
    // Validate everything before solving or touching `out`, as the CLI does: the
    // library's request checks every setting, with the CLI's messages.
    if let Some(dir) = &out {
        crossnorm::io::check_out_dir(dir).map_err(|e| value_error(chain(&e)))?;
    }
    // Each parameter: absent, one number, or an axis (a range string or a 1-D array).
    let given = [
        (Param::Eta, param_kw(py, Param::Eta, eta)?),
        (Param::Gamma, param_kw(py, Param::Gamma, gamma)?),
        (
            Param::TraceDecay,
            param_kw(py, Param::TraceDecay, trace_decay)?,
        ),
        (Param::L2, param_kw(py, Param::L2, l2)?),
        (Param::Tau, param_kw(py, Param::Tau, tau)?),
        (Param::EtaW, param_kw(py, Param::EtaW, eta_w)?),
    ];
    let value = |p: Param| -> Option<f64> {
        given
            .iter()
            .find(|(q, _)| *q == p)
            .and_then(|(_, v)| match v {
                ParamKw::Value(x) => Some(*x),
                _ => None,
            })
    };
    let other_axes: Vec<(Param, Vec<f64>, bool)> = given
        .iter()
        .filter_map(|(p, v)| match v {
            ParamKw::Range(values, log) => Some((*p, values.clone(), *log)),
            _ => None,
        })
        .collect();
    let (alpha, beta, axes) = if other_axes.is_empty() {
        (
            axis_values(py, "alpha", alpha, DEFAULT_AXIS)?,
            axis_values(py, "beta", beta, DEFAULT_AXIS)?,
            None,
        )
    } else {
        // α and β: 0 unless given; given as an axis they join the other axes.
        let mut ranges = Vec::new();
        let mut fixed = [0.0, 0.0];
        for (i, (p, obj)) in [(Param::Alpha, alpha), (Param::Beta, beta)]
            .into_iter()
            .enumerate()
        {
            match param_kw(py, p, obj)? {
                ParamKw::Absent => {}
                ParamKw::Value(v) => fixed[i] = v,
                ParamKw::Range(v, log) => ranges.push((p, v, log)),
            }
        }
        ranges.extend(other_axes);
        ranges.sort_by_key(|r| r.0);
        if ranges.len() != 2 {
            let names: Vec<&str> = ranges.iter().map(|r| r.0.name()).collect();
            return Err(value_error(format!(
                "{}: {} axes given, expected exactly two parameters as ranges or arrays (the grid's axes; the others one value each)",
                names.join(", "),
                ranges.len()
            )));
        }
        let (x, y) = (ranges[0].clone(), ranges[1].clone());
        (
            vec![fixed[0]],
            vec![fixed[1]],
            Some(ParamAxes {
                x: x.0,
                x_values: x.1,
                x_log: x.2,
                y: y.0,
                y_values: y.1,
                y_log: y.2,
            }),
        )
    };
    let on_axis = |p: Param| axes.as_ref().is_some_and(|a| a.has(p));
    let first = |p: Param| -> Option<f64> {
        value(p).or_else(|| {
            axes.as_ref().and_then(|a| {
                if a.x == p {
                    a.x_values.first().copied()
                } else if a.y == p {
                    a.y_values.first().copied()
                } else {
                    None
                }
            })
        })
    };
    let kw = VariantKw {
        scale,
        feature_norm,
        norm_eps,
        l2: if on_axis(Param::L2) {
            None
        } else {
            value(Param::L2)
        },
        lambda_star,
        contraction,
    };
    let algo = AlgorithmKw {
        algorithm,
        trace_decay: value(Param::TraceDecay),
        eta_w: value(Param::EtaW),
        tau: value(Param::Tau),
        target_period,
    }
    .settings()?;
    let gamma = if on_axis(Param::Gamma) {
        None
    } else {
        value(Param::Gamma)
    };
    let mut settings = phase_settings(
        iters,
        first(Param::Eta),
        gamma,
        method,
        vmax,
        &kw,
        algo,
        alpha,
        beta,
    )?;
    if axes.is_some() {
        settings.axes = axes;
        settings.validate().map_err(|e| value_error(chain(&e)))?;
    }
    let pool = thread_pool(threads)?;
    let inner = &problem.get().inner;
    let request = PhaseRequest {
        source: PhaseSource {
            problem: inner.clone(),
            // A Python Problem is reduced already: layernorm normalizes its rows.
            mdp: None,
            label: format!("problem {:?}", inner.name),
        },
        settings,
    };
    let job = request.prepare().map_err(|e| value_error(chain(&e)))?;
    let prepared = py.detach(|| job.prepared());
    let grid = job.grid();
    let t0 = Instant::now();
    let pixels = solve_grid(
        py,
        &prepared,
        &job.solve_settings(),
        &grid.alpha,
        &grid.beta,
        pool.as_ref(),
    )?;
    let solve_seconds = t0.elapsed().as_secs_f64();
    let threads_used = pool
        .as_ref()
        .map_or_else(rayon::current_num_threads, |p| p.current_num_threads());
    // The CLI's summary.json and, with `out`, its files, made by the same request.
    let output = py.detach(|| {
        in_pool(pool.as_ref(), || {
            job.finish(&prepared, pixels, solve_seconds, threads_used)
        })
    });
    if let Some(dir) = &out {
        py.detach(|| output.write(dir))
            .map_err(|e| PyOSError::new_err(chain(&e)))?;
    }
    let (result, extras, summary, solved) = (
        &output.result,
        &output.extras,
        &output.summary,
        &output.problem,
    );

    let (nb, na) = (result.beta.len(), result.alpha.len());
    // One pass over the pixels into the five arrays, which NumPy then takes over.
    let n = result.pixels.len();
    let (mut ln_v, mut rate, mut raw_rate, mut pixel_floor, mut verdict) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for p in &result.pixels {
        ln_v.push(p.ln_vbar);
        rate.push(p.rate);
        raw_rate.push(p.raw_rate);
        pixel_floor.push(p.floor);
        verdict.push(verdict_code(p.verdict) as i8);
    }
    let ln_v = grid_to_py(py, nb, na, ln_v).unbind();
    let rate = grid_to_py(py, nb, na, rate).unbind();
    let raw_rate = grid_to_py(py, nb, na, raw_rate).unbind();
    let pixel_floor = grid_to_py(py, nb, na, pixel_floor).unbind();
    let verdict = grid_to_py(py, nb, na, verdict).unbind();
    let floor = result.floor();
    let summary = serde_json::to_value(summary).map_err(value_error)?;
    let summary = json_to_py(py, &summary)?.cast_into::<PyDict>()?.unbind();
    Ok(PyPhaseDiagram {
        alpha: vec_to_py(py, &result.alpha).unbind(),
        beta: vec_to_py(py, &result.beta).unbind(),
        ln_v,
        rate,
        raw_rate,
        pixel_floor,
        verdict,
        floor,
        vmax: output.meta.vmax,
        summary,
        problem: Py::new(
            py,
            PyProblem {
                inner: solved.clone(),
                mdp: None,
            },
        )?,
        lambda_star: extras
            .lambda_star
            .as_ref()
            .map(|ls| grid_to_py(py, nb, na, ls.clone()).unbind()),
        contraction: extras.contraction.as_ref().map(|c| {
            let c: Vec<bool> = c.clone();
            Array2::from_shape_vec((nb, na), c)
                .expect("one flag per pixel")
                .into_pyarray(py)
                .unbind()
        }),
    })
}

// ---------------------------------------------------------------------------------
// One point

/// The result of :func:`solve` at one (α, β).
#[pyclass(name = "PointResult", module = "crossnorm", frozen, get_all)]
pub struct PyPointResult {
    alpha: f64,
    beta: f64,
    /// ln V̄ after T updates (as the grid's pixel).
    ln_v: f64,
    /// Growth rate per update of the prediction-visible spectrum.
    rate: f64,
    /// ln ρ(I + ηÂ), every direction counted.
    raw_rate: f64,
    /// ln V̄ below this is floating-point noise.
    floor: f64,
    /// "converges", "diverges" or "marginal".
    verdict: &'static str,
    /// θ_T of the literal loop θ ← θ + η(Âθ + b̂) over all k features (None unless
    /// asked for; inf/nan where it overflows).
    theta: Option<Py<PyArray1<f64>>>,
}

#[pymethods]
impl PyPointResult {
    fn __repr__(&self) -> String {
        format!(
            "PointResult(alpha={}, beta={}, ln_v={}, rate={:e}, verdict={:?})",
            self.alpha, self.beta, self.ln_v, self.rate, self.verdict
        )
    }
}

/// Solve one (α, β) point: ln V̄ after T updates, growth rate, floor and verdict (the
/// same numbers as that grid pixel), and with ``theta=True`` θ_T from the literal loop
/// of T updates.
#[pyfunction]
#[pyo3(signature = (problem, alpha, beta, iters = None, *, eta = None, gamma = None, method = None, theta = false, algorithm = None, trace_decay = None, eta_w = None, tau = None, target_period = None))]
#[allow(clippy::too_many_arguments)]
fn solve(
    py: Python<'_>,
    problem: &Bound<'_, PyProblem>,
    alpha: f64,
    beta: f64,
    iters: Option<i64>,
    eta: Option<f64>,
    gamma: Option<f64>,
    method: Option<&str>,
    theta: bool,
    algorithm: Option<&str>,
    trace_decay: Option<f64>,
    eta_w: Option<f64>,
    tau: Option<f64>,
    target_period: Option<i64>,
) -> PyResult<PyPointResult> {
    check_point(alpha, beta)?;
    let algo = AlgorithmKw {
        algorithm,
        trace_decay,
        eta_w,
        tau,
        target_period,
    }
    .settings()?;
    let phase = phase_settings(
        iters,
        eta,
        gamma,
        method,
        None,
        &VariantKw::default(),
        algo,
        vec![alpha],
        vec![beta],
    )?;
    let settings = phase.solve;
    let solved = with_gamma(&problem.get().inner, phase.gamma)?;
    let algo_problem = if algo.is_td0() {
        None
    } else {
        Some(
            AlgorithmProblem::new(&solved, algo, 0.0)
                .map_err(|e| value_error(format!("problem {:?}: {e}", solved.name)))?,
        )
    };
    let (p, th) = py.detach(|| {
        let m = solved.moments.mixture(alpha, beta);
        match algo_problem {
            None => (
                Prepared::new(&solved).solve(alpha, beta, &settings),
                theta.then(|| iterate_theta(&solved, alpha, beta, settings.eta, settings.iters).0),
            ),
            Some(a) => (
                a.solve(&solved, alpha, beta, &settings),
                theta.then(|| a.iterate(&solved, &m, settings.eta, settings.iters)),
            ),
        }
    });
    Ok(PyPointResult {
        alpha,
        beta,
        ln_v: p.ln_vbar,
        rate: p.rate,
        raw_rate: p.raw_rate,
        floor: p.floor,
        verdict: verdict_name(p.verdict),
        theta: th.map(|t| vec_to_py(py, &t).unbind()),
    })
}

fn check_point(alpha: f64, beta: f64) -> PyResult<()> {
    for (name, v) in [("alpha", alpha), ("beta", beta)] {
        if !v.is_finite() {
            return Err(value_error(format!(
                "{name}: value {v} is not finite, expected a finite number"
            )));
        }
    }
    Ok(())
}

fn with_gamma(problem: &Problem, gamma: Option<f64>) -> PyResult<std::borrow::Cow<'_, Problem>> {
    match gamma {
        None => Ok(std::borrow::Cow::Borrowed(problem)),
        Some(g) if !(0.0..=1.0).contains(&g) => {
            Err(value_error(format!("--gamma: value {g} is outside [0, 1]")))
        }
        Some(g) => {
            let mut p = problem.clone();
            p.gamma = g;
            Ok(std::borrow::Cow::Owned(p))
        }
    }
}

/// Minibatch TD(0) with estimated recentering over an (alpha, beta) grid, ``seeds``
/// runs a pixel, beside the expected update (``crossnorm sampled``; None means its
/// default). ``alpha``, ``beta``, ``eta``, ``gamma``, ``batch`` and ``momentum`` each take
/// a number, or a range string / 1-D array as an axis (any two, as the CLI's flags).
/// Returns a dict of arrays [rows, columns] (``divergence``,
/// ``divergence_lo``, ``divergence_hi``, ``ln_v_q25``, ``ln_v_median``, ``ln_v_q75``,
/// ``expected_verdict``, ``expected_ln_v``), ``alpha``, ``beta`` (the columns' and rows'
/// values) and ``summary`` (the CLI's summary.json, with ``axes``); with ``out`` the
/// CLI's files are written there too. ``trace=(P, S)`` (the CLI's ``--trace P/S``) adds
/// ``trace``: the row counts of every minibatch of run (pixel P, seed S), [T, rows].
/// ``transitions=True`` (an MDP's problem: ``baird()``, ``random_baird()``,
/// ``Problem.from_mdp``) draws full transitions with per-decision ρ = π/μ.
#[pyfunction]
#[pyo3(signature = (problem, alpha = None, beta = None, *, iters = None, eta = None, gamma = None, batch = None, seeds = None, run_seed = 0, recenter = None, momentum = None, threshold = None, scale = None, norm_eps = None, r_max = None, d_max = None, trace = None, transitions = false, threads = None, out = None))]
#[allow(clippy::too_many_arguments)]
fn sampled<'py>(
    py: Python<'py>,
    problem: &Bound<'py, PyProblem>,
    alpha: Option<&Bound<'py, PyAny>>,
    beta: Option<&Bound<'py, PyAny>>,
    iters: Option<u64>,
    eta: Option<&Bound<'py, PyAny>>,
    gamma: Option<&Bound<'py, PyAny>>,
    batch: Option<&Bound<'py, PyAny>>,
    seeds: Option<u64>,
    run_seed: u64,
    recenter: Option<&str>,
    momentum: Option<&Bound<'py, PyAny>>,
    threshold: Option<f64>,
    scale: Option<&str>,
    norm_eps: Option<f64>,
    r_max: Option<f64>,
    d_max: Option<f64>,
    trace: Option<(usize, u64)>,
    transitions: bool,
    threads: Option<usize>,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    use crossnorm::linear::sampled::{Recenter, Renorm, SampledSettings};
    use crossnorm::run::sampled as rs;
    if let Some(dir) = &out {
        crossnorm::io::check_out_dir(dir).map_err(|e| value_error(chain(&e)))?;
    }
    use rs::{ParamValue, SampledParam as P};
    // Each parameter: absent, one number, or an axis (a range string or a 1-D array).
    let kw = |p: P, obj: Option<&Bound<'py, PyAny>>| -> PyResult<Option<ParamValue>> {
        let Some(obj) = obj.filter(|o| !o.is_none()) else {
            return Ok(None);
        };
        if let Ok(s) = obj.cast::<PyString>() {
            let (v, log) =
                crossnorm::linear::parse_range(p.flag(), &s.to_cow()?).map_err(value_error)?;
            return Ok(Some(ParamValue::Range(v, log)));
        }
        if let Ok(x) = obj.extract::<f64>() {
            return Ok(Some(ParamValue::Value(x)));
        }
        Ok(Some(ParamValue::Range(
            keyword_vec(py, p.name(), obj)?,
            false,
        )))
    };
    let or = |v: Option<ParamValue>, default: f64| v.or(Some(ParamValue::Value(default)));
    let given = [
        (P::Alpha, kw(P::Alpha, alpha)?),
        (P::Beta, kw(P::Beta, beta)?),
        (P::Eta, or(kw(P::Eta, eta)?, rs::DEFAULT_ETA)),
        (P::Gamma, kw(P::Gamma, gamma)?),
        (P::Batch, or(kw(P::Batch, batch)?, rs::DEFAULT_BATCH as f64)),
        (
            P::Momentum,
            or(kw(P::Momentum, momentum)?, rs::DEFAULT_MOMENTUM),
        ),
    ];
    let grid = rs::GridSpec::from_given(&given).map_err(|e| value_error(chain(&e)))?;
    let value = |p: P| grid.value(p).expect("a default is given");
    let settings = rs::SampledGridSettings {
        alpha: grid.alpha.clone(),
        beta: grid.beta.clone(),
        run: SampledSettings {
            eta: value(P::Eta),
            iters: iters.unwrap_or(rs::DEFAULT_ITERS),
            batch: rs::whole_rows("--batch", value(P::Batch))
                .map_err(|e| value_error(chain(&e)))?,
            recenter: Recenter::parse(recenter.unwrap_or(rs::DEFAULT_RECENTER), value(P::Momentum))
                .map_err(value_error)?,
            threshold: threshold.unwrap_or(rs::DEFAULT_THRESHOLD),
            scale: match scale {
                Some(s) => parse_enum::<Scale>("scale", s)?,
                None => Scale::None,
            },
            norm_eps: norm_eps.unwrap_or(crossnorm::linear::transform::DEFAULT_EPS),
            renorm: Renorm {
                r_max: r_max.unwrap_or(Renorm::default().r_max),
                d_max: d_max.unwrap_or(Renorm::default().d_max),
            },
            gamma: grid.value(P::Gamma),
            transitions,
        },
        seeds: seeds.unwrap_or(rs::DEFAULT_SEEDS),
        seed: run_seed,
        axes: grid.axes,
        trace: trace.map(|(pixel, seed)| rs::TraceRun { pixel, seed }),
    };
    settings.validate().map_err(|e| value_error(chain(&e)))?;
    let pool = thread_pool(threads)?;
    let (inner, mdp) = (&problem.get().inner, problem.get().mdp.as_ref());
    let output = py
        .detach(|| {
            in_pool(pool.as_ref(), || {
                rs::execute_mdp(inner, mdp, &settings, &|_| {})
            })
        })
        .map_err(|e| value_error(chain(&e)))?;
    if let Some(dir) = &out {
        output.write(dir).map_err(|e| value_error(chain(&e)))?;
    }
    let (nb, na) = (output.beta.len(), output.alpha.len());
    let d = PyDict::new(py);
    d.set_item("alpha", vec_to_py(py, &output.alpha))?;
    d.set_item("beta", vec_to_py(py, &output.beta))?;
    for (name, v) in [
        ("divergence", &output.divergence),
        ("divergence_lo", &output.divergence_lo),
        ("divergence_hi", &output.divergence_hi),
        ("ln_v_q25", &output.ln_v_q25),
        ("ln_v_median", &output.ln_v_median),
        ("ln_v_q75", &output.ln_v_q75),
        ("expected_verdict", &output.expected_verdict),
        ("expected_ln_v", &output.expected_ln_v),
    ] {
        d.set_item(name, grid_to_py(py, nb, na, v.clone()))?;
    }
    if let Some(t) = &output.trace {
        d.set_item("trace", grid_to_py(py, t.rows, t.cols, t.data.clone()))?;
    }
    d.set_item("summary", json_to_py(py, &output.summary)?)?;
    Ok(d)
}

/// The growth rate alone at one (α, β), without the T-step solve (what stress sweeps
/// compute per MDP and point): ``(rate, raw_rate, verdict)``.
#[pyfunction]
#[pyo3(signature = (problem, alpha, beta, *, eta = None, gamma = None))]
fn growth_rate(
    py: Python<'_>,
    problem: &Bound<'_, PyProblem>,
    alpha: f64,
    beta: f64,
    eta: Option<f64>,
    gamma: Option<f64>,
) -> PyResult<(f64, f64, &'static str)> {
    check_point(alpha, beta)?;
    let phase = phase_settings(
        None,
        eta,
        gamma,
        None,
        None,
        &VariantKw::default(),
        AlgorithmSettings::default(),
        vec![alpha],
        vec![beta],
    )?;
    let settings = phase.solve;
    let solved = with_gamma(&problem.get().inner, phase.gamma)?;
    let (rate, raw, v) =
        py.detach(|| crossnorm::linear::growth_rate(&solved, alpha, beta, &settings));
    Ok((rate, raw, verdict_name(v)))
}

// ---------------------------------------------------------------------------------
// Stress sweeps

/// The result of :func:`stress`.
#[pyclass(name = "StressResult", module = "crossnorm", frozen, get_all)]
pub struct PyStressResult {
    /// family name → growth rates, shape [count, len(points)] (the CLI's rates-FAMILY.npy).
    rates: Py<PyDict>,
    /// Point names, the columns of each rates array.
    points: Py<PyList>,
    /// (α, β) of each point, shape [len(points), 2].
    point_values: Py<PyArray2<f64>>,
    /// The CLI's summary.json as a dict.
    summary: Py<PyDict>,
    /// family name → λ* per MDP and point, shape as `rates` (the CLI's
    /// lambda-FAMILY.npy); None unless ``lambda_star=True``.
    lambda_star: Option<Py<PyDict>>,
    /// The counterexamples kept (the CLI's counterexamples/index.json): dicts with
    /// ``file``, ``family``, ``index`` (the MDP), ``points`` (where it diverges) and
    /// ``rates`` (its growth rates there).
    counterexamples: Py<PyList>,
}

#[pymethods]
impl PyStressResult {
    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let fams: Vec<String> = self
            .rates
            .bind(py)
            .keys()
            .iter()
            .map(|k| k.to_string())
            .collect();
        Ok(format!(
            "StressResult(families=[{}], points={})",
            fams.join(", "),
            self.points.bind(py).len()
        ))
    }
}

/// A non-negative integer keyword (the CLI's `flag`).
fn non_negative(flag: &str, v: i64) -> PyResult<u64> {
    u64::try_from(v).map_err(|_| {
        value_error(format!(
            "{flag}: value {v} is invalid, expected a non-negative integer"
        ))
    })
}

fn size(flag: &str, v: i64) -> PyResult<usize> {
    let v = non_negative(flag, v)?;
    usize::try_from(v).map_err(|_| value_error(format!("{flag}: value {v} is too large")))
}

/// The families of `family`: a comma-separated string or a list of names.
fn families_of(obj: &Bound<'_, PyAny>) -> PyResult<Vec<crossnorm::stress::families::Family>> {
    if let Ok(s) = obj.cast::<PyString>() {
        return parse_families(&s.to_cow()?).map_err(|e| value_error(chain(&e)));
    }
    let mut out = Vec::new();
    for item in obj.try_iter()? {
        let name: String = item?.extract()?;
        out.push(family(name.trim()).map_err(|e| value_error(chain(&e)))?);
    }
    Ok(out)
}

/// The points of `points`: the CLI's "α:β,α:β" string or a list of (α, β) pairs.
fn points_of(obj: &Bound<'_, PyAny>, line: usize) -> PyResult<Vec<(f64, f64)>> {
    if let Ok(s) = obj.cast::<PyString>() {
        return parse_pairs("--points", &s.to_cow()?, line).map_err(value_error);
    }
    obj.try_iter()?
        .map(|item| item?.extract::<(f64, f64)>())
        .collect()
}

/// Random-MDP stress sweep: growth rates of ``count`` MDPs per family at each point, as
/// ``crossnorm stress`` computes them (the same request: same seeds, same rates bit for
/// bit, the same counterexamples and summary). Options are the CLI's flags (None: the
/// CLI's default): family ("dense", "sparse", "star", "near-on-policy", a comma-separated
/// string or a list), states, features, count, actions, seed, points ("α:β,α:β" or a
/// list of (α, β) pairs; (0, 0) is always included), line, feature_kind, feature_dist,
/// concentration, reach, mix, eta, gamma, threads, max_counterexamples, and the variant
/// flags scale, feature_norm, norm_eps, l2 and lambda_star (then ``lambda_star`` holds λ*
/// per family, MDP and point, as the CLI's lambda-FAMILY.npy). With ``out`` the CLI's
/// files are written there (rates-FAMILY.npy, counterexamples/, summary.json,
/// stress.png); without it nothing is. Ctrl-C interrupts.
#[pyfunction]
#[pyo3(signature = (family, states, features, count, *, actions = None, seed = None, points = None, line = None, feature_kind = None, feature_dist = None, concentration = None, reach = None, mix = None, eta = None, gamma = None, threads = None, max_counterexamples = None, scale = None, feature_norm = None, norm_eps = None, l2 = None, lambda_star = false, out = None, algorithm = None, trace_decay = None, eta_w = None, tau = None, target_period = None))]
#[allow(clippy::too_many_arguments)]
fn stress(
    py: Python<'_>,
    family: &Bound<'_, PyAny>,
    states: i64,
    features: i64,
    count: i64,
    actions: Option<i64>,
    seed: Option<u64>,
    points: Option<&Bound<'_, PyAny>>,
    line: Option<i64>,
    feature_kind: Option<&str>,
    feature_dist: Option<&str>,
    concentration: Option<f64>,
    reach: Option<i64>,
    mix: Option<f64>,
    eta: Option<f64>,
    gamma: Option<f64>,
    threads: Option<usize>,
    max_counterexamples: Option<i64>,
    scale: Option<&str>,
    feature_norm: Option<&str>,
    norm_eps: Option<f64>,
    l2: Option<f64>,
    lambda_star: bool,
    out: Option<PathBuf>,
    algorithm: Option<&str>,
    trace_decay: Option<f64>,
    eta_w: Option<f64>,
    tau: Option<f64>,
    target_period: Option<i64>,
) -> PyResult<PyStressResult> {
    // The settings, then the library's validation (the CLI's messages), before anything
    // runs or `out` is touched.
    let mut settings = StressSettings::new(
        families_of(family)?,
        size("--states", states)?,
        size("--features", features)?,
        non_negative("--count", count)?,
    );
    let mdp = &mut settings.mdp;
    if let Some(v) = actions {
        mdp.actions = size("--actions", v)?;
    }
    if let Some(v) = reach {
        mdp.reach = size("--reach", v)?;
    }
    if let Some(k) = feature_kind {
        mdp.feature_kind = parse_enum::<FeatureKind>("feature_kind", k)?;
    }
    if let Some(d) = feature_dist {
        mdp.feature_dist = parse_enum::<FeatureDist>("feature_dist", d)?;
    }
    mdp.concentration = concentration.unwrap_or(mdp.concentration);
    mdp.mix = mix.unwrap_or(mdp.mix);
    mdp.gamma = gamma.unwrap_or(mdp.gamma);
    settings.seed = seed.unwrap_or(settings.seed);
    if let Some(v) = line {
        settings.line = size("--line", v)?;
    }
    if let Some(p) = points {
        settings.points = points_of(p, settings.line)?;
    }
    settings.eta = eta.unwrap_or(settings.eta);
    if let Some(m) = max_counterexamples {
        settings.max_counterexamples = size("--max-counterexamples", m)?;
    }
    settings.variant = VariantKw {
        scale,
        feature_norm,
        norm_eps,
        l2,
        lambda_star,
        contraction: false,
    }
    .variant()?;
    settings.lambda_star = lambda_star;
    settings.algorithm = AlgorithmKw {
        algorithm,
        trace_decay,
        eta_w,
        tau,
        target_period,
    }
    .settings()?;
    let request = StressRequest { settings };
    let mut job = request.prepare().map_err(|e| value_error(chain(&e)))?;
    if let Some(dir) = &out {
        crossnorm::io::check_out_dir(dir).map_err(|e| value_error(chain(&e)))?;
    }
    let pool = thread_pool(threads)?;

    // The job in chunks of MDPs without the GIL, with a signal check between them. MDP
    // i's rates depend only on (seed, i), so chunking changes nothing.
    let mut len = 64u64;
    while let Some((fam, lo, hi)) = job.next(len) {
        let t = Instant::now();
        let chunk = py.detach(|| in_pool(pool.as_ref(), || job.evaluate(fam, lo, hi)));
        let seconds = t.elapsed().as_secs_f64();
        py.detach(|| job.absorb(chunk))
            .map_err(|e| value_error(chain(&e)))?;
        py.check_signals()?;
        len = next_chunk((hi - lo) as usize, seconds, usize::MAX) as u64;
    }
    let threads_used = pool
        .as_ref()
        .map_or_else(rayon::current_num_threads, |p| p.current_num_threads());
    let output = job.finish(threads_used);
    if let Some(dir) = &out {
        py.detach(|| output.write(dir))
            .map_err(|e| PyOSError::new_err(chain(&e)))?;
    }

    let config = &output.config;
    let np = config.points.len();
    let names = PyList::new(py, config.points.iter().map(|p| p.name.clone()))?;
    let values = Array2::from_shape_fn((np, 2), |(i, j)| {
        let p = &config.points[i];
        if j == 0 {
            p.alpha
        } else {
            p.beta
        }
    })
    .into_pyarray(py);
    let summary = serde_json::to_value(&output.summary).map_err(value_error)?;
    let summary = json_to_py(py, &summary)?.cast_into::<PyDict>()?.unbind();
    let counterexamples = serde_json::to_value(&output.counterexamples).map_err(value_error)?;
    let counterexamples = json_to_py(py, &counterexamples)?
        .cast_into::<PyList>()?
        .unbind();
    let rates = PyDict::new(py);
    for (fam, r) in output.rates {
        rates.set_item(fam.name(), grid_to_py(py, r.len() / np, np, r))?;
    }
    let lambdas = match output.lambdas {
        None => None,
        Some(all) => {
            let d = PyDict::new(py);
            for (fam, l) in all {
                d.set_item(fam.name(), grid_to_py(py, l.len() / np, np, l))?;
            }
            Some(d.unbind())
        }
    };
    Ok(PyStressResult {
        rates: rates.unbind(),
        points: names.unbind(),
        point_values: values.unbind(),
        summary,
        lambda_star: lambdas,
        counterexamples,
    })
}

// ---------------------------------------------------------------------------------

#[pymodule]
fn _crossnorm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // One level of parallelism, as the CLI: rayon over pixels, faer inside sequential.
    faer::set_global_parallelism(faer::Par::Seq);
    m.add("__version__", CROSSNORM_VERSION)?;
    // The codes of PhaseDiagram.verdict (and of a tile's pixels.npy).
    m.add("CONVERGES", CONVERGES)?;
    m.add("DIVERGES", DIVERGES)?;
    m.add("MARGINAL", MARGINAL)?;
    m.add_class::<PyProblem>()?;
    m.add_class::<PyPhaseDiagram>()?;
    m.add_class::<PyPointResult>()?;
    m.add_class::<PyStressResult>()?;
    m.add_function(wrap_pyfunction!(baird, m)?)?;
    m.add_function(wrap_pyfunction!(random_baird, m)?)?;
    m.add_function(wrap_pyfunction!(phase_diagram, m)?)?;
    m.add_function(wrap_pyfunction!(solve, m)?)?;
    m.add_function(wrap_pyfunction!(growth_rate, m)?)?;
    m.add_function(wrap_pyfunction!(stress, m)?)?;
    m.add_function(wrap_pyfunction!(sampled, m)?)?;
    Ok(())
}
