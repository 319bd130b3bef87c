//! The files of a solved phase diagram — grid.npy, rate.npy, problem.json, the
//! heatmaps and summary.json — written the same way by `crossnorm phase-diagram` (one
//! run, or `merge` of its tiles) and by the Python module's `phase_diagram(out=…)`.
use std::path::Path;

use anyhow::Result;
use serde_json::{json, Value};

use crate::linear::points::PAPER_POINTS;
use crate::linear::{GridResult, Method, Prepared, Problem, SolveSettings, Verdict};

/// What summary.json and the heatmap say besides the grid itself.
#[derive(Clone, Debug)]
pub struct RunMeta {
    pub problem: String,
    pub features: usize,
    /// Rows of a sampled (feature-rows) problem, `None` for an exact one.
    pub rows: Option<usize>,
    pub gamma: f64,
    pub settings: SolveSettings,
    /// The heatmap's colour ceiling.
    pub vmax: f64,
    /// The paper's named points, solved directly ([`paper_points`]).
    pub points: Vec<Value>,
}

impl RunMeta {
    /// The meta of `problem` (`prepared` from it) solved with `settings`: its named
    /// points solved directly, and `vmax` defaulting to the start's ln V̄ + 30.
    pub fn new(
        problem: &Problem,
        prepared: &Prepared,
        settings: SolveSettings,
        vmax: Option<f64>,
    ) -> Self {
        Self {
            problem: problem.name.clone(),
            features: problem.k(),
            rows: problem.rows.as_ref().map(|r| r.phi.nrows()),
            gamma: problem.gamma,
            vmax: vmax.unwrap_or_else(|| problem.start_ln_vbar() + 30.0),
            points: paper_points(prepared, &settings),
            settings,
        }
    }
}

/// The paper's named points solved directly, whether or not they lie on the grid: one
/// `{name, alpha, beta, ln_vbar, rate, raw_rate, verdict, floor}` object each. One batch
/// gives the same bits as one solve per point (a pixel's result depends only on the
/// problem, α and β).
pub fn paper_points(prepared: &Prepared, settings: &SolveSettings) -> Vec<Value> {
    let at: Vec<(f64, f64)> = PAPER_POINTS.iter().map(|p| (p.alpha, p.beta)).collect();
    PAPER_POINTS
        .iter()
        .zip(prepared.solve_many(&at, settings))
        .map(|(pt, p)| {
            json!({"name": pt.name, "alpha": pt.alpha, "beta": pt.beta, "ln_vbar": p.ln_vbar,
                   "rate": p.rate, "raw_rate": p.raw_rate, "verdict": p.verdict, "floor": p.floor})
        })
        .collect()
}

/// summary.json of `result`; `threads` is the size of the pool that solved it.
pub fn summary_json(
    meta: &RunMeta,
    result: &GridResult,
    solve_seconds: f64,
    threads: usize,
) -> Value {
    json!({
        "problem": meta.problem,
        "features": meta.features,
        "inert_features": result.inert_features,
        "rows": meta.rows,
        "alpha": result.alpha,
        "beta": result.beta,
        "iters": meta.settings.iters,
        "eta": meta.settings.eta,
        "gamma": meta.gamma,
        "method": meta.settings.method,
        "solve_seconds": solve_seconds,
        "floor": result.floor(),
        "below_floor": result.below_floor(),
        "threads": threads,
        "converging": result.count(Verdict::Converges),
        "diverging": result.count(Verdict::Diverges),
        "marginal": result.count(Verdict::Marginal),
        "marginal_tol": meta.settings.marginal_tol,
        "points": meta.points,
        "vmax": meta.vmax,
        "crossnorm_version": env!("CARGO_PKG_VERSION"),
    })
}

/// problem.json's bytes: the problem as pretty JSON and a newline.
pub fn problem_json(problem: &Problem) -> Result<Vec<u8>> {
    let mut bytes = serde_json::to_vec_pretty(&problem.to_json())?;
    bytes.push(b'\n');
    Ok(bytes)
}

/// grid.npy (ln V̄) and rate.npy, β rows × α columns.
pub fn write_grids(out: &Path, result: &GridResult) -> Result<()> {
    let (nb, na) = (result.beta.len(), result.alpha.len());
    crate::io::write_atomic(
        &out.join("grid.npy"),
        &crate::io::npy_f64_2d(nb, na, &result.ln_vbar()),
    )?;
    crate::io::write_atomic(
        &out.join("rate.npy"),
        &crate::io::npy_f64_2d(nb, na, &result.rate()),
    )
}

/// grid.npy, rate.npy, problem.json, the heatmaps, then summary.json (last: its presence
/// marks a complete result), each written to a temporary name and renamed.
pub fn write_run(
    out: &Path,
    result: &GridResult,
    problem_json: &[u8],
    meta: &RunMeta,
    summary: &Value,
) -> Result<()> {
    write_grids(out, result)?;
    crate::io::write_atomic(&out.join("problem.json"), problem_json)?;
    crate::plot::heatmap::write_heatmaps(
        out,
        result,
        &crate::plot::heatmap::HeatmapLabels {
            title: &format!(
                "{} — ln V̄ after T = {} updates, η = {}",
                meta.problem, meta.settings.iters, meta.settings.eta
            ),
            subtitle: &format!(
                "expected TD(0), features recentered by m = α E[φ] + β E[φ'];  γ = {}, k = {}, {}",
                meta.gamma,
                meta.features,
                match meta.settings.method {
                    Method::Power => "power",
                    Method::Iterate => "iterate",
                }
            ),
            vmax: Some(meta.vmax),
        },
    )?;
    crate::io::write_json(&out.join("summary.json"), summary)
}
