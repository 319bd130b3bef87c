//! The files of a solved phase diagram — grid.npy, rate.npy, problem.json, the
//! heatmaps and summary.json — written the same way by `crossnorm phase-diagram` (one
//! run, or `merge` of its tiles) and by the Python module's `phase_diagram(out=…)`.
//!
//! summary.json is [`PhaseSummary`]: one typed struct written by every run, tile and
//! merge, and read back by `phase-diagram merge` ([`crate::run::merge`]).
use std::path::Path;

use anyhow::Result;
use serde::{Deserialize, Serialize};

use crate::linear::points::PAPER_POINTS;
use crate::linear::{
    variant, AlgorithmSettings, FeatureNorm, Grid, GridResult, Method, Param, ParamAxes,
    PixelParams, Prepared, Problem, Scale, SolveSettings, Variant, Verdict,
};

/// Verdict codes of a tile's `pixels.npy` and of the Python verdict arrays (one
/// encoding everywhere): 0 converges.
pub const CONVERGES: u8 = 0;
/// 1 diverges.
pub const DIVERGES: u8 = 1;
/// 2 marginal (the growth rate within the marginal tolerance of 0).
pub const MARGINAL: u8 = 2;

/// The code of `v`: [`CONVERGES`], [`DIVERGES`] or [`MARGINAL`].
pub fn verdict_code(v: Verdict) -> u8 {
    match v {
        Verdict::Converges => CONVERGES,
        Verdict::Diverges => DIVERGES,
        Verdict::Marginal => MARGINAL,
    }
}

/// The verdict of a code as a float64 array stores it (None for anything but 0, 1, 2).
pub fn verdict_from_code(c: f64) -> Option<Verdict> {
    [Verdict::Converges, Verdict::Diverges, Verdict::Marginal]
        .into_iter()
        .find(|&v| f64::from(verdict_code(v)) == c)
}

/// A float that may be non-finite: written as serde_json writes every non-finite float
/// (`null`), and read back from `null` as NaN (the file cannot tell ±∞ from NaN).
mod nullable {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(*v)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// One of the paper's named points solved directly (an entry of summary.json's
/// `points`). Fields in the order summary.json lists them (alphabetical).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointSummary {
    pub alpha: f64,
    pub beta: f64,
    #[serde(with = "nullable")]
    pub floor: f64,
    /// ln V̄ after T updates (+∞ for `iterate` where it overflows: `null`).
    #[serde(with = "nullable")]
    pub ln_vbar: f64,
    pub name: String,
    #[serde(with = "nullable")]
    pub rate: f64,
    #[serde(with = "nullable")]
    pub raw_rate: f64,
    pub verdict: Verdict,
}

/// summary.json's `tile` (a `--tile I/N` run): which tile, its β rows `[lo, hi)` and
/// the whole β axis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TileSummary {
    pub beta_all: Vec<f64>,
    pub count: usize,
    pub index: usize,
    pub rows: [usize; 2],
}

/// summary.json's `lambda_star` (`--lambda-star`): pixel counts by λ*, and the largest
/// finite λ* (null when none is).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LambdaStarSummary {
    pub infinite: usize,
    pub max_finite: Option<f64>,
    pub positive: usize,
    pub undetermined: usize,
    pub zero: usize,
}

/// summary.json's `contraction` (`--contraction`): pixel counts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContractionSummary {
    pub contracting: usize,
    pub contracting_not_converging: usize,
    pub converging_not_contracting: usize,
}

/// A parameter's field in summary.json: its one value, or (a parameter on an axis of a
/// grid over other parameters than (α, β), and `alpha` / `beta` of an (α, β) grid) the
/// list of its values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ParamValue {
    One(f64),
    Axis(Vec<f64>),
}

impl ParamValue {
    /// The one value (None for a list).
    pub fn one(&self) -> Option<f64> {
        match self {
            ParamValue::One(v) => Some(*v),
            ParamValue::Axis(_) => None,
        }
    }

    /// The values: the list, or the one value alone.
    pub fn values(&self) -> Vec<f64> {
        match self {
            ParamValue::One(v) => vec![*v],
            ParamValue::Axis(v) => v.clone(),
        }
    }
}

/// One entry of summary.json's `axes` (a grid over two parameters other than (α, β)), as
/// [`ParamAxes::summary`] makes it and [`ParamAxes::from_summary`] reads it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisSummary {
    pub log: bool,
    pub name: String,
    pub values: Vec<f64>,
}

impl AxisSummary {
    /// The two entries of `axes`.
    pub fn of(axes: &ParamAxes) -> Vec<AxisSummary> {
        serde_json::from_value(axes.summary())
            .expect("AxisSummary has every field of ParamAxes::summary")
    }

    /// The axes the entries record; the error names the field.
    pub fn axes(entries: &[AxisSummary]) -> Result<ParamAxes, String> {
        let v = serde_json::to_value(entries).map_err(|e| e.to_string())?;
        Ok(ParamAxes::from_summary(Some(&v))?.expect("a list is not null"))
    }
}

/// summary.json's `algorithm` (an expected update other than TD(0)): its name and the
/// parameter it records (the values of its axis where that parameter is one, and
/// `eta_w_per_eta` where the default η_w = 10 η follows an η axis), as
/// [`AlgorithmSettings::summary`] makes the object and
/// [`AlgorithmSettings::from_summary`] reads it (this type only gives it its fields).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlgorithmSummary {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta_w: Option<ParamValue>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta_w_per_eta: Option<f64>,
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_period: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau: Option<ParamValue>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace_decay: Option<ParamValue>,
}

impl AlgorithmSummary {
    /// The record of `settings` at step size `eta`.
    pub fn of(settings: &AlgorithmSettings, eta: f64) -> Self {
        serde_json::from_value(settings.summary(eta))
            .expect("AlgorithmSummary has every field of AlgorithmSettings::summary")
    }

    /// The settings it records; the error names the field.
    pub fn settings(&self) -> Result<AlgorithmSettings, String> {
        let v = serde_json::to_value(self).map_err(|e| e.to_string())?;
        AlgorithmSettings::from_summary(Some(&v))
    }
}

/// summary.json of a phase-diagram run, tile or merge. The fields are declared in the
/// order the file lists them (alphabetical, as it always was: tools read it), and the
/// optional ones are absent, not null, when not set: `algorithm` for TD(0), `axes` but
/// for a grid over two parameters other than (α, β), the variant (`feature_norm`, `l2`,
/// `norm_eps`, `scale`) for the default variant (`l2` alone for an ℓ2 axis),
/// `lambda_star` / `contraction` unless asked for, `tile` but for a tile, `tiles` but for
/// a merge.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseSummary {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub algorithm: Option<AlgorithmSummary>,
    /// The α axis (the grid's columns); with `axes`, α's value or its axis's values.
    pub alpha: ParamValue,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axes: Option<Vec<AxisSummary>>,
    pub below_floor: usize,
    /// The β axis (the grid's rows, of a tile its rows); with `axes`, as `alpha`.
    pub beta: ParamValue,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contraction: Option<ContractionSummary>,
    pub converging: usize,
    pub crossnorm_version: String,
    pub diverging: usize,
    pub eta: ParamValue,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feature_norm: Option<FeatureNorm>,
    pub features: usize,
    #[serde(with = "nullable")]
    pub floor: f64,
    pub gamma: ParamValue,
    pub inert_features: usize,
    pub iters: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub l2: Option<ParamValue>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda_star: Option<LambdaStarSummary>,
    pub marginal: usize,
    pub marginal_tol: f64,
    pub method: Method,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub norm_eps: Option<f64>,
    pub points: Vec<PointSummary>,
    pub problem: String,
    /// Rows of a sampled (feature-rows) problem; null for an exact one.
    pub rows: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<Scale>,
    pub solve_seconds: f64,
    pub threads: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tile: Option<TileSummary>,
    /// The number of tiles a merged result was joined from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tiles: Option<usize>,
    pub vmax: f64,
}

impl PhaseSummary {
    /// The summary of `result`; `threads` is the size of the pool that solved it. A
    /// non-default variant records `scale`, `feature_norm`, `norm_eps` and `l2`; the
    /// default's summary has none of them, so it stays as it was before the variants
    /// existed. No extras, tile or tiles ([`Extras::summarize`] adds the extras).
    pub fn new(meta: &RunMeta, result: &GridResult, solve_seconds: f64, threads: usize) -> Self {
        let v = (!meta.variant.is_default()).then_some(meta.variant);
        let mut summary = PhaseSummary {
            algorithm: (!meta.algorithm.is_td0())
                .then(|| AlgorithmSummary::of(&meta.algorithm, meta.settings.eta)),
            alpha: ParamValue::Axis(result.alpha.clone()),
            axes: None,
            below_floor: result.below_floor(),
            beta: ParamValue::Axis(result.beta.clone()),
            contraction: None,
            converging: result.count(Verdict::Converges),
            crossnorm_version: env!("CARGO_PKG_VERSION").into(),
            diverging: result.count(Verdict::Diverges),
            eta: ParamValue::One(meta.settings.eta),
            feature_norm: v.map(|v| v.feature_norm),
            features: meta.features,
            floor: result.floor(),
            gamma: ParamValue::One(meta.gamma),
            inert_features: result.inert_features,
            iters: meta.settings.iters,
            l2: v.map(|v| ParamValue::One(v.l2)),
            lambda_star: None,
            marginal: result.count(Verdict::Marginal),
            marginal_tol: meta.settings.marginal_tol,
            method: meta.settings.method,
            norm_eps: v.map(|v| v.norm_eps),
            points: meta.points.clone(),
            problem: meta.problem.clone(),
            rows: meta.rows,
            scale: v.map(|v| v.scale),
            solve_seconds,
            threads,
            tile: None,
            tiles: None,
            vmax: meta.vmax,
        };
        if let Some((axes, base)) = &meta.axes {
            // Each parameter's field holds its fixed value, or the axis's values.
            let values = |p: Param| {
                if axes.x == p {
                    ParamValue::Axis(axes.x_values.clone())
                } else if axes.y == p {
                    ParamValue::Axis(axes.y_values.clone())
                } else {
                    ParamValue::One(base.get(p))
                }
            };
            summary.axes = Some(AxisSummary::of(axes));
            summary.alpha = values(Param::Alpha);
            summary.beta = values(Param::Beta);
            summary.eta = values(Param::Eta);
            summary.gamma = values(Param::Gamma);
            if axes.has(Param::L2) || !meta.variant.is_default() {
                summary.l2 = Some(values(Param::L2));
            }
            // (An algorithm's parameter is an axis only of that algorithm.)
            if let Some(a) = &mut summary.algorithm {
                for (p, field) in [
                    (Param::TraceDecay, &mut a.trace_decay),
                    (Param::Tau, &mut a.tau),
                    (Param::EtaW, &mut a.eta_w),
                ] {
                    if axes.has(p) {
                        *field = Some(values(p));
                    }
                }
                // The default η_w = 10 η follows η along its axis.
                if axes.has(Param::Eta)
                    && !axes.has(Param::EtaW)
                    && base.algorithm.eta_w.is_none()
                    && a.eta_w.take().is_some()
                {
                    a.eta_w_per_eta = Some(crate::linear::solve::algorithm::DEFAULT_ETA_W_RATIO);
                }
            }
        }
        summary
    }

    /// The grid's axes over parameters other than (α, β), if it is such a grid; the
    /// error names the field.
    pub fn param_axes(&self) -> Result<Option<ParamAxes>, String> {
        self.axes.as_deref().map(AxisSummary::axes).transpose()
    }

    /// The grid's column values: the α axis, or the first of `axes`.
    pub fn columns(&self) -> Vec<f64> {
        match &self.axes {
            Some(a) if !a.is_empty() => a[0].values.clone(),
            _ => self.alpha.values(),
        }
    }

    /// The variant the summary records (the default's value for each field absent; ℓ2 0
    /// where it is an axis, as the run's variant has it).
    pub fn variant(&self) -> Variant {
        let d = Variant::default();
        Variant {
            scale: self.scale.unwrap_or(d.scale),
            feature_norm: self.feature_norm.unwrap_or(d.feature_norm),
            norm_eps: self.norm_eps.unwrap_or(d.norm_eps),
            l2: self.l2.as_ref().map_or(d.l2, |l| l.one().unwrap_or(0.0)),
        }
    }

    /// The solver settings the summary records. η on an axis: its first value, the step
    /// size the run's settings hold then.
    pub fn solve_settings(&self) -> SolveSettings {
        SolveSettings {
            eta: first(&self.eta),
            iters: self.iters,
            method: self.method,
            marginal_tol: self.marginal_tol,
        }
    }

    /// The expected update the summary records (TD(0) where `algorithm` is absent); the
    /// error names the field.
    pub fn algorithm(&self) -> Result<AlgorithmSettings, String> {
        match &self.algorithm {
            None => Ok(AlgorithmSettings::default()),
            Some(a) => a.settings(),
        }
    }

    /// What the heatmap and a merged summary take from a run's summary: the problem's
    /// name, sizes, γ, settings, vmax, points, variant, algorithm and axes with the fixed
    /// parameters, as the run had them (the error names the field). `problem_gamma` is
    /// problem.json's γ, the run's where γ is an axis.
    pub fn meta(&self, problem_gamma: f64) -> Result<RunMeta, String> {
        let algorithm = self.algorithm()?;
        let settings = self.solve_settings();
        let gamma = self.gamma.one().unwrap_or(problem_gamma);
        let axes = self.param_axes()?.map(|a| {
            // A run's fixed parameters: α and β 0 where they are axes, η the run's step
            // size, γ the problem's, ℓ2 the variant's.
            let base = PixelParams {
                alpha: self.alpha.one().unwrap_or(0.0),
                beta: self.beta.one().unwrap_or(0.0),
                eta: settings.eta,
                gamma,
                l2: self.variant().l2,
                algorithm,
            };
            (a, base)
        });
        Ok(RunMeta {
            problem: self.problem.clone(),
            features: self.features,
            rows: self.rows,
            gamma,
            settings,
            vmax: self.vmax,
            points: self.points.clone(),
            variant: self.variant(),
            algorithm,
            axes,
        })
    }

    /// The first setting in which two tiles' summaries differ, so that they are not tiles
    /// of one diagram: (field, its value here, its value in `other`) as JSON text. The
    /// settings every tile of one diagram shares are the problem and its sizes, the α
    /// axis, the solver settings, vmax, the variant, the algorithm and the tiling (count,
    /// whole β axis).
    pub fn tile_difference(&self, other: &PhaseSummary) -> Option<(&'static str, String, String)> {
        fn text<T: Serialize>(v: &T) -> String {
            serde_json::to_string(v).unwrap_or_else(|e| format!("<{e}>"))
        }
        macro_rules! first_difference {
            ($($name:literal: $a:expr, $b:expr;)*) => {
                $(if $a != $b {
                    return Some(($name, text(&$a), text(&$b)));
                })*
            };
        }
        let (t, u) = (self.tile.as_ref(), other.tile.as_ref());
        first_difference! {
            "axes": self.axes, other.axes;
            "problem": self.problem, other.problem;
            "features": self.features, other.features;
            "inert_features": self.inert_features, other.inert_features;
            "rows": self.rows, other.rows;
            "alpha": self.alpha, other.alpha;
            "iters": self.iters, other.iters;
            "eta": self.eta, other.eta;
            "gamma": self.gamma, other.gamma;
            "method": self.method, other.method;
            "marginal_tol": self.marginal_tol, other.marginal_tol;
            "vmax": self.vmax, other.vmax;
            "scale": self.scale, other.scale;
            "feature_norm": self.feature_norm, other.feature_norm;
            "norm_eps": self.norm_eps, other.norm_eps;
            "l2": self.l2, other.l2;
            "algorithm": self.algorithm, other.algorithm;
            "tile.count": t.map(|t| t.count), u.map(|u| u.count);
            "tile.beta_all": t.map(|t| &t.beta_all), u.map(|u| &u.beta_all);
        }
        None
    }
}

/// The one value of a parameter's field, or the first of its axis's.
fn first(v: &ParamValue) -> f64 {
    match v {
        ParamValue::One(x) => *x,
        ParamValue::Axis(xs) => xs.first().copied().unwrap_or(0.0),
    }
}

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
    pub points: Vec<PointSummary>,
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

/// The paper's named points solved directly, whether or not they lie on the grid. One
/// batch gives the same bits as one solve per point (a pixel's result depends only on the
/// problem, α and β).
pub fn paper_points(prepared: &Prepared, settings: &SolveSettings) -> Vec<PointSummary> {
    let at: Vec<(f64, f64)> = PAPER_POINTS.iter().map(|p| (p.alpha, p.beta)).collect();
    PAPER_POINTS
        .iter()
        .zip(prepared.solve_many(&at, settings))
        .map(|(pt, p)| PointSummary {
            alpha: pt.alpha,
            beta: pt.beta,
            floor: p.floor,
            ln_vbar: p.ln_vbar,
            name: pt.name.into(),
            rate: p.rate,
            raw_rate: p.raw_rate,
            verdict: p.verdict,
        })
        .collect()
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
    pub fn summarize(&self, result: &GridResult, summary: &mut PhaseSummary) {
        if let Some(ls) = &self.lambda_star {
            let finite: Vec<f64> = ls
                .iter()
                .copied()
                .filter(|v| v.is_finite() && *v > 0.0)
                .collect();
            summary.lambda_star = Some(LambdaStarSummary {
                zero: ls.iter().filter(|v| **v == 0.0).count(),
                positive: finite.len(),
                infinite: ls.iter().filter(|v| v.is_infinite()).count(),
                undetermined: ls.iter().filter(|v| v.is_nan()).count(),
                max_finite: finite.iter().copied().reduce(f64::max),
            });
        }
        if let Some(c) = &self.contraction {
            let stable = |i: usize| result.pixels[i].verdict == Verdict::Converges;
            summary.contraction = Some(ContractionSummary {
                contracting: c.iter().filter(|v| **v).count(),
                converging_not_contracting: (0..c.len()).filter(|&i| stable(i) && !c[i]).count(),
                contracting_not_converging: (0..c.len()).filter(|&i| !stable(i) && c[i]).count(),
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
    summary: &PhaseSummary,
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
    summary: &PhaseSummary,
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
    summary: &PhaseSummary,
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A summary with every optional field set, and non-finite numbers where they occur.
    fn full() -> PhaseSummary {
        let point = PointSummary {
            alpha: 0.5,
            beta: 0.5,
            floor: -30.25,
            ln_vbar: f64::INFINITY,
            name: "crossnorm".into(),
            rate: -1e-3,
            raw_rate: 2.5e-4,
            verdict: Verdict::Converges,
        };
        PhaseSummary {
            algorithm: Some(AlgorithmSummary {
                eta_w: None,
                eta_w_per_eta: Some(10.0),
                name: "target".into(),
                target_period: Some(50),
                tau: Some(ParamValue::Axis(vec![0.01, 0.1])),
                trace_decay: None,
            }),
            alpha: ParamValue::Axis(vec![-1.0, 0.5]),
            axes: Some(vec![
                AxisSummary {
                    log: true,
                    name: "tau".into(),
                    values: vec![0.01, 0.1],
                },
                AxisSummary {
                    log: false,
                    name: "gamma".into(),
                    values: vec![0.5, 0.9],
                },
            ]),
            below_floor: 3,
            beta: ParamValue::One(0.0),
            contraction: Some(ContractionSummary {
                contracting: 1,
                contracting_not_converging: 0,
                converging_not_contracting: 2,
            }),
            converging: 1,
            crossnorm_version: "0.1.0".into(),
            diverging: 1,
            eta: ParamValue::One(1e-3),
            feature_norm: Some(FeatureNorm::Layernorm),
            features: 8,
            floor: -35.5,
            gamma: ParamValue::Axis(vec![0.5, 0.9]),
            inert_features: 0,
            iters: 50_000,
            l2: Some(ParamValue::One(1e-4)),
            lambda_star: Some(LambdaStarSummary {
                infinite: 0,
                max_finite: Some(0.5),
                positive: 1,
                undetermined: 0,
                zero: 1,
            }),
            marginal: 0,
            marginal_tol: 1e-9,
            method: Method::Iterate,
            norm_eps: Some(1e-5),
            points: vec![point],
            problem: "baird".into(),
            rows: None,
            scale: Some(Scale::JointStd),
            solve_seconds: 0.25,
            threads: 2,
            tile: Some(TileSummary {
                beta_all: vec![0.0, 1.0],
                count: 2,
                index: 0,
                rows: [0, 1],
            }),
            tiles: Some(2),
            vmax: 31.5,
        }
    }

    /// The struct writes its fields in the order summary.json always had: that of a JSON
    /// map (sorted keys), which is how the file was written before it had a type.
    #[test]
    fn fields_are_written_in_the_files_order() {
        let s = full();
        let typed = serde_json::to_vec_pretty(&s).unwrap();
        let untyped = serde_json::to_vec_pretty(&serde_json::to_value(&s).unwrap()).unwrap();
        assert_eq!(
            String::from_utf8(typed).unwrap(),
            String::from_utf8(untyped).unwrap()
        );
        // Absent optional fields are left out, not written as null.
        let mut plain = full();
        (
            plain.contraction,
            plain.lambda_star,
            plain.tile,
            plain.tiles,
        ) = (None, None, None, None);
        (plain.feature_norm, plain.l2, plain.norm_eps, plain.scale) = (None, None, None, None);
        let v = serde_json::to_value(&plain).unwrap();
        for key in [
            "contraction",
            "lambda_star",
            "tile",
            "tiles",
            "feature_norm",
            "l2",
            "norm_eps",
            "scale",
        ] {
            assert!(v.get(key).is_none(), "{key}");
        }
        assert!(v["rows"].is_null() && v.get("rows").is_some());
    }

    /// Reading a summary back and writing it again gives the same bytes; a non-finite
    /// number is written null and read back as NaN.
    #[test]
    fn summaries_round_trip_byte_for_byte() {
        let s = full();
        let bytes = serde_json::to_vec_pretty(&s).unwrap();
        assert!(String::from_utf8_lossy(&bytes).contains("\"ln_vbar\": null"));
        let back: PhaseSummary = serde_json::from_slice(&bytes).unwrap();
        assert!(back.points[0].ln_vbar.is_nan());
        // One value and a list read back as themselves.
        assert_eq!(
            (back.beta.clone(), back.gamma.clone()),
            (s.beta.clone(), s.gamma.clone())
        );
        assert_eq!(back.columns(), [0.01, 0.1]);
        assert_eq!(back.param_axes().unwrap().unwrap().y_values, [0.5, 0.9]);
        assert_eq!(serde_json::to_vec_pretty(&back).unwrap(), bytes);
        assert_eq!(back.variant().scale, Scale::JointStd);
    }

    #[test]
    fn tile_difference_names_the_first_differing_setting() {
        let a = full();
        assert_eq!(a.tile_difference(&a.clone()), None);
        let mut b = full();
        b.iters = 1000;
        b.l2 = None;
        b.axes = None;
        assert_eq!(a.tile_difference(&b).map(|d| d.0), Some("axes"));
        b.axes = a.axes.clone();
        assert_eq!(
            a.tile_difference(&b),
            Some(("iters", "50000".into(), "1000".into()))
        );
        b.iters = a.iters;
        assert_eq!(
            a.tile_difference(&b),
            Some(("l2", "0.0001".into(), "null".into()))
        );
        // What a tile's own rows and timing are may differ.
        let mut c = full();
        (c.beta, c.solve_seconds, c.threads) = (ParamValue::Axis(vec![1.0]), 9.0, 1);
        c.tile.as_mut().unwrap().index = 1;
        assert_eq!(a.tile_difference(&c), None);
    }

    /// Every algorithm's record is the object `AlgorithmSettings::summary` makes, and
    /// reads back as the same settings.
    #[test]
    fn algorithm_records_are_typed() {
        use crate::linear::Algorithm;
        for algorithm in Algorithm::ALL {
            for settings in [
                AlgorithmSettings::new(algorithm),
                AlgorithmSettings {
                    trace_decay: matches!(algorithm, Algorithm::TdLambda | Algorithm::Etd)
                        .then_some(0.5),
                    eta_w: matches!(algorithm, Algorithm::Tdc | Algorithm::Gtd2).then_some(0.02),
                    tau: None,
                    target_period: (algorithm == Algorithm::Target).then_some(10),
                    algorithm,
                },
            ] {
                let record = AlgorithmSummary::of(&settings, 1e-3);
                assert_eq!(
                    serde_json::to_value(&record).unwrap(),
                    settings.summary(1e-3)
                );
                let back = record.settings().unwrap();
                assert_eq!(back.summary(1e-3), settings.summary(1e-3));
            }
        }
    }

    #[test]
    fn verdict_codes() {
        assert_eq!((CONVERGES, DIVERGES, MARGINAL), (0, 1, 2));
        for v in [Verdict::Converges, Verdict::Diverges, Verdict::Marginal] {
            assert_eq!(verdict_from_code(f64::from(verdict_code(v))), Some(v));
        }
        assert_eq!(verdict_from_code(-1.0), None);
        assert_eq!(verdict_from_code(0.5), None);
    }
}
