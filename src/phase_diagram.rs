//! The files of a solved phase diagram — grid.npy, rate.npy, problem.json, the
//! heatmaps and summary.json — written the same way by `crossnorm phase-diagram` (one
//! run, or `merge` of its tiles) and by the Python module's `phase_diagram(out=…)`.
use std::path::Path;

use anyhow::{Context, Result};
use serde_json::{json, Value};

use crate::linear::points::PAPER_POINTS;
use crate::linear::{
    variant, AlgorithmSettings, Param, ParamAxes, PixelParams, Grid, GridResult, Method, Prepared, Problem, SolveSettings, Variant, Verdict,
};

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
    /// The feature and update variant solved (recorded in summary.json unless default).
    pub variant: Variant,
    /// The expected update solved (recorded in summary.json unless TD(0)).
    pub algorithm: AlgorithmSettings,
    /// A grid over two parameters other than (α, β), and the fixed values of the rest.
    pub axes: Option<(ParamAxes, PixelParams)>,
}

impl RunMeta {
    /// The meta of `problem` (`prepared` from it) solved with `settings`: its named
    /// points solved directly, and `vmax` defaulting to the start's ln V̄ + 30.
    /// `problem` is the untransformed problem (its name, k, rows and θ₀), `prepared` the
    /// one solved (under `variant`).
    pub fn new(
        problem: &Problem,
        prepared: &Prepared,
        settings: SolveSettings,
        vmax: Option<f64>,
        variant: Variant,
    ) -> Self {
        Self {
            problem: problem.name.clone(),
            features: problem.k(),
            rows: problem.rows.as_ref().map(|r| r.phi.nrows()),
            gamma: problem.gamma,
            vmax: vmax.unwrap_or_else(|| problem.start_ln_vbar() + 30.0),
            // The named points are (α, β) points: a grid over other parameters has none.
            points: if prepared.param_grid().is_some() {
                Vec::new()
            } else {
                paper_points(prepared, &settings)
            },
            settings,
            variant,
            algorithm: prepared
                .algorithm()
                .map(|a| *a.settings())
                .unwrap_or_default(),
            axes: None,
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

/// summary.json of `result`; `threads` is the size of the pool that solved it. A
/// non-default variant adds `scale`, `feature_norm`, `norm_eps` and `l2`; the default's
/// summary has none of them, so it stays as it was before the variants existed.
pub fn summary_json(
    meta: &RunMeta,
    result: &GridResult,
    solve_seconds: f64,
    threads: usize,
) -> Value {
    let mut summary = json!({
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
    });
    if !meta.variant.is_default() {
        let v = &meta.variant;
        summary["scale"] = json!(v.scale);
        summary["feature_norm"] = json!(v.feature_norm);
        summary["norm_eps"] = json!(v.norm_eps);
        summary["l2"] = json!(v.l2);
    }
    if !meta.algorithm.is_td0() {
        summary["algorithm"] = meta.algorithm.summary(meta.settings.eta);
    }
    if let Some((axes, base)) = &meta.axes {
        // Each parameter's field holds its fixed value, or the axis's values.
        let values = |p: Param| -> Value {
            if axes.x == p {
                json!(axes.x_values)
            } else if axes.y == p {
                json!(axes.y_values)
            } else {
                json!(base.get(p))
            }
        };
        summary["axes"] = axes.summary();
        for p in [Param::Alpha, Param::Beta, Param::Eta, Param::Gamma] {
            summary[p.name()] = values(p);
        }
        if axes.has(Param::L2) || !meta.variant.is_default() {
            summary["l2"] = values(Param::L2);
        }
        for p in [Param::TraceDecay, Param::Tau, Param::EtaW] {
            if axes.has(p) {
                summary["algorithm"][p.name()] = values(p);
            }
        }
        if axes.has(Param::Eta) && !axes.has(Param::EtaW) && base.algorithm.eta_w.is_none() {
            // The default η_w = 10 η follows η along its axis.
            if let Some(a) = summary.get_mut("algorithm").and_then(|a| a.as_object_mut()) {
                if a.remove("eta_w").is_some() {
                    a.insert(
                        "eta_w_per_eta".into(),
                        json!(crate::linear::solve::algorithm::DEFAULT_ETA_W_RATIO),
                    );
                }
            }
        }
    }
    summary
}

/// The variant recorded in a summary.json (the default where its fields are absent).
/// Errors name the file and the field.
pub fn variant_of(summary: &Value, file: &Path) -> Result<Variant> {
    let mut v = Variant::default();
    let field = |name: &str| summary.get(name).filter(|x| !x.is_null()).cloned();
    let bad = |name: &str| format!("{}: field `{name}`", file.display());
    if let Some(x) = field("scale") {
        v.scale = serde_json::from_value(x).with_context(|| bad("scale"))?;
    }
    if let Some(x) = field("feature_norm") {
        v.feature_norm = serde_json::from_value(x).with_context(|| bad("feature_norm"))?;
    }
    if let Some(x) = field("norm_eps") {
        v.norm_eps = serde_json::from_value(x).with_context(|| bad("norm_eps"))?;
    }
    if let Some(x) = field("l2") {
        v.l2 = serde_json::from_value(x).with_context(|| bad("l2"))?;
    }
    Ok(v)
}

/// λ* and the contraction flag per pixel, when asked for (row-major like the grid).
#[derive(Clone, Debug, Default)]
pub struct Extras {
    pub lambda_star: Option<Vec<f64>>,
    pub contraction: Option<Vec<bool>>,
}

impl Extras {
    /// `want` = (λ*, contraction). λ* is computed on `features` (the variant without ℓ2:
    /// λ* is the ℓ2 it would need), contraction on `run` (with the run's ℓ2).
    pub fn compute(
        want: (bool, bool),
        grid: &Grid,
        features: &Prepared,
        run: &Prepared,
        settings: &SolveSettings,
    ) -> Extras {
        Extras {
            lambda_star: want
                .0
                .then(|| variant::lambda_star_grid(&grid.alpha, &grid.beta, features, settings)),
            contraction: want.1.then(|| {
                variant::contraction_grid(&grid.alpha, &grid.beta, run.problem(), settings)
            }),
        }
    }

    /// summary.json's account of them: how many pixels are stable without ℓ2, need some,
    /// cannot be stabilized; and where the stable and contraction regions differ.
    pub fn summarize(&self, result: &GridResult, summary: &mut Value) {
        if let Some(ls) = &self.lambda_star {
            let finite: Vec<f64> = ls
                .iter()
                .copied()
                .filter(|v| v.is_finite() && *v > 0.0)
                .collect();
            summary["lambda_star"] = json!({
                "zero": ls.iter().filter(|v| **v == 0.0).count(),
                "positive": finite.len(),
                "infinite": ls.iter().filter(|v| v.is_infinite()).count(),
                "undetermined": ls.iter().filter(|v| v.is_nan()).count(),
                "max_finite": finite.iter().copied().fold(None, |a: Option<f64>, v| Some(a.map_or(v, |a| a.max(v)))),
            });
        }
        if let Some(c) = &self.contraction {
            let stable = |i: usize| result.pixels[i].verdict == Verdict::Converges;
            summary["contraction"] = json!({
                "contracting": c.iter().filter(|v| **v).count(),
                "converging_not_contracting": (0..c.len()).filter(|&i| stable(i) && !c[i]).count(),
                "contracting_not_converging": (0..c.len()).filter(|&i| !stable(i) && c[i]).count(),
            });
        }
    }
}

/// lambda_star.npy (float64; 0 stable already, inf no λ stabilizes, NaN no eigenvalue
/// counts) and contraction.npy (float64 1/0), when computed.
pub fn write_extras(out: &Path, nb: usize, na: usize, extras: &Extras) -> Result<()> {
    if let Some(ls) = &extras.lambda_star {
        crate::io::write_atomic(
            &out.join("lambda_star.npy"),
            &crate::io::npy_f64_2d(nb, na, ls),
        )?;
    }
    if let Some(c) = &extras.contraction {
        let v: Vec<f64> = c.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect();
        crate::io::write_atomic(
            &out.join("contraction.npy"),
            &crate::io::npy_f64_2d(nb, na, &v),
        )?;
    }
    Ok(())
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

/// Every file a phase-diagram run or tile may write into its `--out`: a new run
/// removes them all before its own set appears, so no file of an earlier run (a stale
/// lambda_star.npy, a tile's pixels.npy) is left beside it.
pub const RUN_FILES: [&str; 10] = [
    "grid.npy",
    "rate.npy",
    "pixels.npy",
    "lambda_star.npy",
    "lambda_star.png",
    "contraction.npy",
    "problem.json",
    "heatmap.png",
    "heatmap.svg",
    "summary.json",
];

/// grid.npy, rate.npy, the extras (lambda_star.npy/.png, contraction.npy), problem.json,
/// the heatmaps and summary.json, all written into a staging directory and then moved
/// into `out` at once (summary.json last: its presence marks a complete result), so a
/// failed run leaves `out` as it was and a new one leaves nothing of an old one.
pub fn write_run(
    out: &Path,
    result: &GridResult,
    problem_json: &[u8],
    meta: &RunMeta,
    extras: &Extras,
    summary: &Value,
) -> Result<()> {
    let staging = crate::io::Staging::new(out)?;
    write_run_files(staging.path(), result, problem_json, meta, extras, summary)?;
    staging.publish(&RUN_FILES, "summary.json")
}

/// A tile's files (grid.npy, rate.npy, pixels.npy, the extras, problem.json,
/// summary.json), staged and published like [`write_run`]'s. `pixels` holds per pixel
/// (raw rate, floor, verdict code), what the merged heatmap and counts need.
pub fn write_tile(
    out: &Path,
    result: &GridResult,
    pixels: &[f64],
    problem_json: &[u8],
    extras: &Extras,
    summary: &Value,
) -> Result<()> {
    let staging = crate::io::Staging::new(out)?;
    let dir = staging.path();
    write_grids(dir, result)?;
    let (nb, na) = (result.beta.len(), result.alpha.len());
    crate::io::write_atomic(
        &dir.join("pixels.npy"),
        &crate::io::npy_f64_2d(nb * na, 3, pixels),
    )?;
    write_extras(dir, nb, na, extras)?;
    crate::io::write_atomic(&dir.join("problem.json"), problem_json)?;
    crate::io::write_json(&dir.join("summary.json"), summary)?;
    staging.publish(&RUN_FILES, "summary.json")
}

fn write_run_files(
    out: &Path,
    result: &GridResult,
    problem_json: &[u8],
    meta: &RunMeta,
    extras: &Extras,
    summary: &Value,
) -> Result<()> {
    write_grids(out, result)?;
    let (nb, na) = (result.beta.len(), result.alpha.len());
    write_extras(out, nb, na, extras)?;
    crate::io::write_atomic(&out.join("problem.json"), problem_json)?;
    let label = meta.variant.label();
    let label = if label.is_empty() {
        String::new()
    } else {
        format!(";  {label}")
    };
    if let Some(ls) = &extras.lambda_star {
        crate::plot::heatmap::write_lambda_star(
            &out.join("lambda_star.png"),
            &result.alpha,
            &result.beta,
            ls,
            &format!(
                "{} — λ*, the least ℓ2 that makes each pixel converge, η = {}",
                meta.problem, meta.settings.eta
            ),
            &format!(
                "θ ← θ + η(Âθ + b̂ − λθ), exact from the visible eigenvalues of Â;  γ = {}, k = {}{label}",
                meta.gamma, meta.features,
            ),
        )?;
    }
    let method = match meta.settings.method {
        Method::Power => "power",
        Method::Iterate => "iterate",
    };
    let (title, subtitle, plotted, axis_labels) = match &meta.axes {
        None => (
            format!(
                "{} — ln V̄ after T = {} updates, η = {}",
                meta.problem, meta.settings.iters, meta.settings.eta
            ),
            format!(
                "{}{}, features recentered by m = α E[φ] + β E[φ'];  γ = {}, k = {}, {method}",
                meta.algorithm.algorithm.title(),
                match meta.algorithm.label(meta.settings.eta) {
                    l if l.is_empty() => l,
                    l => format!(" ({l})"),
                },
                meta.gamma,
                meta.features,
            ) + &label,
            None,
            None,
        ),
        Some((axes, base)) => {
            // The fixed parameters, named as the flags set them.
            let mut fixed: Vec<String> = Vec::new();
            let algo_params: &[Param] = match meta.algorithm.algorithm {
                crate::linear::Algorithm::TdLambda | crate::linear::Algorithm::Etd => {
                    &[Param::TraceDecay]
                }
                crate::linear::Algorithm::Tdc | crate::linear::Algorithm::Gtd2 => &[Param::EtaW],
                crate::linear::Algorithm::Target if meta.algorithm.target_period.is_none() => {
                    &[Param::Tau]
                }
                _ => &[],
            };
            let symbol = |p: Param| p.label().split("  ").next().unwrap_or("").to_string();
            for &p in [Param::Alpha, Param::Beta, Param::Eta, Param::Gamma]
                .iter()
                .chain(algo_params)
            {
                if !axes.has(p) {
                    fixed.push(format!("{} = {}", symbol(p), base.get(p)));
                }
            }
            if let Some(k) = meta.algorithm.target_period {
                fixed.push(format!("hard copy every {k} updates"));
            }
            if !axes.has(Param::L2) && base.l2 != 0.0 {
                fixed.push(format!("ℓ2 λ = {}", base.l2));
            }
            let mut plotted = result.clone();
            (plotted.alpha, plotted.beta) = axes.plotted(&result.alpha, &result.beta);
            (
                format!(
                    "{} — ln V̄ after T = {} updates over {} and {}",
                    meta.problem,
                    meta.settings.iters,
                    symbol(axes.x),
                    symbol(axes.y)
                ),
                format!(
                    "{}, m = α E[φ] + β E[φ'];  {};  k = {}, {method}",
                    meta.algorithm.algorithm.title(),
                    fixed.join(", "),
                    meta.features,
                ) + &label,
                Some(plotted),
                Some(axes.labels()),
            )
        }
    };
    crate::plot::heatmap::write_heatmaps(
        out,
        plotted.as_ref().unwrap_or(result),
        &crate::plot::heatmap::HeatmapLabels {
            title: &title,
            subtitle: &subtitle,
            vmax: Some(meta.vmax),
            hatch: extras.contraction.as_deref(),
            axes: axis_labels.as_ref().map(|(x, y)| (x.as_str(), y.as_str())),
        },
    )?;
    crate::io::write_json(&out.join("summary.json"), summary)
}
