//! Sampled TD over an (α, β) grid as a typed request (`crossnorm sampled`): S seeds
//! per pixel of minibatch TD(0) with estimated recentering ([`crate::linear::sampled`]),
//! the divergence fraction with its Wilson interval, the quartiles of ln V̄ at T, and
//! the expected update's verdict at the same parameters beside them.
use std::path::Path;

use anyhow::{bail, Result};
use rayon::prelude::*;
use serde_json::{json, Value};

use crate::linear::sampled::{stream_seed, wilson, Recenter, SampledSettings, Sampler};
use crate::linear::{Prepared, Problem, Scale, SolveSettings, Variant, Verdict};

/// A parameter of a sampled grid: α, β, η, γ, the batch size B or the momentum κ.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SampledParam {
    Alpha,
    Beta,
    Eta,
    Gamma,
    Batch,
    Momentum,
}

impl SampledParam {
    /// In the order a grid takes its axes: the first range is the columns (x).
    pub const ALL: [SampledParam; 6] = [
        SampledParam::Alpha,
        SampledParam::Beta,
        SampledParam::Eta,
        SampledParam::Gamma,
        SampledParam::Batch,
        SampledParam::Momentum,
    ];

    /// summary.json's name (and the Python keyword).
    pub fn name(self) -> &'static str {
        match self {
            SampledParam::Alpha => "alpha",
            SampledParam::Beta => "beta",
            SampledParam::Eta => "eta",
            SampledParam::Gamma => "gamma",
            SampledParam::Batch => "batch",
            SampledParam::Momentum => "momentum",
        }
    }

    /// The CLI's flag.
    pub fn flag(self) -> &'static str {
        match self {
            SampledParam::Alpha => "--alpha",
            SampledParam::Beta => "--beta",
            SampledParam::Eta => "--eta",
            SampledParam::Gamma => "--gamma",
            SampledParam::Batch => "--batch",
            SampledParam::Momentum => "--momentum",
        }
    }

    /// A figure's axis label.
    pub fn label(self) -> &'static str {
        match self {
            SampledParam::Alpha => "α  (weight of E[φ(s, a)], the replay batch)",
            SampledParam::Beta => "β  (weight of E[φ(s', π(s'))], the policy batch)",
            SampledParam::Eta => "η  (step size)",
            SampledParam::Gamma => "γ  (discount)",
            SampledParam::Batch => "B  (rows per minibatch)",
            SampledParam::Momentum => "κ  (momentum of the running statistics)",
        }
    }
}

/// The two axes of a sampled grid over parameters other than (α, β): x the columns,
/// y the rows, each with its values and whether it was given on a log scale (the
/// heatmaps then draw log₁₀ of the values).
#[derive(Clone, Debug, PartialEq)]
pub struct SampledAxes {
    pub x: SampledParam,
    pub x_values: Vec<f64>,
    pub x_log: bool,
    pub y: SampledParam,
    pub y_values: Vec<f64>,
    pub y_log: bool,
}

impl SampledAxes {
    pub fn has(&self, p: SampledParam) -> bool {
        self.x == p || self.y == p
    }

    /// summary.json's `axes`: `[{name, values, log}, {…}]`, columns first.
    pub fn summary(&self) -> Value {
        json!([
            {"name": self.x.name(), "values": self.x_values, "log": self.x_log},
            {"name": self.y.name(), "values": self.y_values, "log": self.y_log},
        ])
    }
}

/// A parameter's value as given: one number, or a range (an axis).
#[derive(Clone, Debug, PartialEq)]
pub enum ParamValue {
    Value(f64),
    /// The values and whether the range was logarithmic.
    Range(Vec<f64>, bool),
}

/// The grid the parameters given describe: (α, β) over their values (each
/// [`DEFAULT_AXIS`] when absent) unless a parameter other than α and β is a range;
/// then exactly two parameters are ranges, the axes, columns first in
/// [`SampledParam::ALL`]'s order, and an absent α or β is 0. Also the scalar value of
/// each other parameter given (an axis's first value).
pub struct GridSpec {
    pub alpha: Vec<f64>,
    pub beta: Vec<f64>,
    pub axes: Option<SampledAxes>,
    values: Vec<(SampledParam, f64)>,
}

impl GridSpec {
    /// The scalar of `p` (its value, or its axis's first value), if given.
    pub fn value(&self, p: SampledParam) -> Option<f64> {
        self.values.iter().find(|(q, _)| *q == p).map(|(_, v)| *v)
    }

    pub fn from_given(given: &[(SampledParam, Option<ParamValue>)]) -> Result<GridSpec> {
        let get = |p: SampledParam| {
            given
                .iter()
                .find(|(q, _)| *q == p)
                .and_then(|(_, v)| v.clone())
        };
        // B's values within 10⁻⁹ of a whole number are that number (a log range of
        // powers of two); others stay, for validation to name.
        let whole = |p: SampledParam, v: f64| {
            let r = v.round();
            if p == SampledParam::Batch && r >= 1.0 && (v - r).abs() <= 1e-9 * r {
                r
            } else {
                v
            }
        };
        let mut ranges: Vec<(SampledParam, Vec<f64>, bool)> = given
            .iter()
            .filter_map(|(p, v)| match v {
                Some(ParamValue::Range(values, log)) => {
                    Some((*p, values.iter().map(|&v| whole(*p, v)).collect(), *log))
                }
                _ => None,
            })
            .collect();
        ranges.sort_by_key(|r| r.0);
        let values = given
            .iter()
            .filter_map(|(p, v)| match v {
                Some(ParamValue::Value(x)) => Some((*p, *x)),
                Some(ParamValue::Range(xs, _)) => xs.first().map(|x| (*p, *x)),
                None => None,
            })
            .collect();
        let other = ranges
            .iter()
            .any(|(p, _, _)| !matches!(p, SampledParam::Alpha | SampledParam::Beta));
        if !other {
            let default = || {
                crate::linear::Axis::parse("--alpha", DEFAULT_AXIS)
                    .expect("the default axis parses")
                    .values()
            };
            let ab = |p: SampledParam| match get(p) {
                None => default(),
                Some(ParamValue::Value(v)) => vec![v],
                Some(ParamValue::Range(v, _)) => v,
            };
            return Ok(GridSpec {
                alpha: ab(SampledParam::Alpha),
                beta: ab(SampledParam::Beta),
                axes: None,
                values,
            });
        }
        if ranges.len() != 2 {
            let flags: Vec<&str> = ranges.iter().map(|(p, _, _)| p.flag()).collect();
            bail!(
                "{}: {} range{} given, expected exactly two parameters as ranges (the grid's axes; the others one value each)",
                flags.join(", "),
                ranges.len(),
                if ranges.len() == 1 { "" } else { "s" }
            );
        }
        let fixed = |p: SampledParam| match get(p) {
            Some(ParamValue::Value(v)) => v,
            _ => 0.0,
        };
        let (x, y) = (ranges[0].clone(), ranges[1].clone());
        Ok(GridSpec {
            alpha: vec![fixed(SampledParam::Alpha)],
            beta: vec![fixed(SampledParam::Beta)],
            axes: Some(SampledAxes {
                x: x.0,
                x_values: x.1,
                x_log: x.2,
                y: y.0,
                y_values: y.1,
                y_log: y.2,
            }),
            values,
        })
    }
}

/// B from a number: a whole number of rows (within 10⁻⁹ of one, so that a log range of
/// powers of two is exact); the error names `flag` (`--batch` or `--batch[i]`).
pub fn whole_rows(flag: &str, v: f64) -> Result<u64> {
    let r = v.round();
    if !(v.is_finite() && r >= 1.0 && (v - r).abs() <= 1e-9 * r) {
        bail!("{flag}: value {v} is invalid, expected a whole number B ≥ 1 of rows");
    }
    crate::limits::at_most(flag, r as u64, crate::linear::sampled::MAX_BATCH)?;
    Ok(r as u64)
}

/// Everything a sampled grid is run with, apart from the problem.
#[derive(Clone, Debug)]
pub struct SampledGridSettings {
    /// α values (columns), or with `axes` one fixed value (ignored if α is an axis).
    pub alpha: Vec<f64>,
    /// β values (rows), or with `axes` one fixed value (ignored if β is an axis).
    pub beta: Vec<f64>,
    /// The settings of every run; with `axes` the fixed values of the parameters that
    /// are not axes (η, γ, B and κ of `running`).
    pub run: SampledSettings,
    pub seeds: u64,
    pub seed: u64,
    /// A grid over two of α, β, η, γ, B, κ other than (α, β) itself.
    pub axes: Option<SampledAxes>,
    /// Also export the draws of run (pixel, seed) (`--trace P/S`): trace.npy.
    pub trace: Option<TraceRun>,
}

/// The run whose draws are exported: pixel `pixel` (row-major) and seed `seed`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TraceRun {
    pub pixel: usize,
    pub seed: u64,
}

impl TraceRun {
    /// `P/S`; the error names `--trace`.
    pub fn parse(s: &str) -> Result<TraceRun> {
        let bad = || anyhow::anyhow!("--trace {s:?}: expected P/S, a pixel and a seed index");
        let (p, q) = s.split_once('/').ok_or_else(bad)?;
        Ok(TraceRun {
            pixel: p.trim().parse().map_err(|_| bad())?,
            seed: q.trim().parse().map_err(|_| bad())?,
        })
    }
}

/// The most entries trace.npy may hold (T × rows, or its 2T with a statistics batch):
/// 2²⁷ float64, 1 GiB.
pub const MAX_TRACE_ENTRIES: u64 = 1 << 27;

/// One pixel's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampledPixel {
    pub alpha: f64,
    pub beta: f64,
    pub run: SampledSettings,
}

/// The largest number of seeds per pixel.
pub const MAX_SEEDS: u64 = 100_000;

/// The defaults of `crossnorm sampled` and the Python `sampled()`.
pub const DEFAULT_AXIS: &str = "-1:2:31";
pub const DEFAULT_ITERS: u64 = 20_000;
pub const DEFAULT_ETA: f64 = 1e-3;
pub const DEFAULT_BATCH: u64 = 256;
pub const DEFAULT_SEEDS: u64 = 16;
pub const DEFAULT_RECENTER: &str = "batch";
pub const DEFAULT_MOMENTUM: f64 = 0.01;
pub const DEFAULT_THRESHOLD: f64 = 10.0;

impl SampledGridSettings {
    /// The grid's column and row values: (α, β), or the two axes' values.
    pub fn columns_rows(&self) -> (&[f64], &[f64]) {
        match &self.axes {
            Some(a) => (&a.x_values, &a.y_values),
            None => (&self.alpha, &self.beta),
        }
    }

    /// The number of pixels.
    pub fn pixels(&self) -> usize {
        let (c, r) = self.columns_rows();
        c.len() * r.len()
    }

    /// Pixel `idx` (row-major: rows the second axis).
    pub fn pixel(&self, idx: usize) -> SampledPixel {
        let (cols, rows) = self.columns_rows();
        let (x, y) = (cols[idx % cols.len()], rows[idx / cols.len()]);
        let mut p = SampledPixel {
            alpha: self.alpha[0],
            beta: self.beta[0],
            run: self.run,
        };
        let Some(axes) = &self.axes else {
            p.beta = y;
            p.alpha = x;
            return p;
        };
        for (param, v) in [(axes.x, x), (axes.y, y)] {
            match param {
                SampledParam::Alpha => p.alpha = v,
                SampledParam::Beta => p.beta = v,
                SampledParam::Eta => p.run.eta = v,
                SampledParam::Gamma => p.run.gamma = Some(v),
                // Validated: whole numbers.
                SampledParam::Batch => p.run.batch = v.round() as u64,
                SampledParam::Momentum => p.run.recenter = Recenter::Running { momentum: v },
            }
        }
        p
    }

    fn validate_axes(&self, a: &SampledAxes) -> Result<()> {
        if a.x >= a.y {
            bail!(
                "{} and {}: the axes must be two different parameters, columns first in the order --alpha, --beta, --eta, --gamma, --batch, --momentum",
                a.x.flag(),
                a.y.flag()
            );
        }
        if (a.x, a.y) == (SampledParam::Alpha, SampledParam::Beta) {
            bail!("--alpha and --beta: the default axes are given as alpha and beta, not as axes");
        }
        for (name, v, p) in [
            ("alpha", &self.alpha, SampledParam::Alpha),
            ("beta", &self.beta, SampledParam::Beta),
        ] {
            if !a.has(p) && v.len() != 1 {
                bail!(
                    "--{name}: {} values, expected one fixed value when the axes are {} and {}",
                    v.len(),
                    a.x.flag(),
                    a.y.flag()
                );
            }
        }
        for (p, values) in [(a.x, &a.x_values), (a.y, &a.y_values)] {
            crate::run::phase::check_axis(&p.flag()[2..], values)?;
            for (i, &v) in values.iter().enumerate() {
                let flag = format!("{}[{i}]", p.flag());
                match p {
                    SampledParam::Eta if !(v > 0.0) => {
                        bail!("{flag}: value {v} is invalid, expected a finite step size > 0")
                    }
                    SampledParam::Gamma if !(0.0..=1.0).contains(&v) => {
                        bail!("{flag}: value {v} is outside [0, 1]")
                    }
                    SampledParam::Batch => {
                        whole_rows(&flag, v)?;
                    }
                    SampledParam::Momentum => {
                        if !matches!(self.run.recenter, Recenter::Running { .. }) {
                            bail!(
                                "--momentum: a range is an axis of --recenter running only, not of --recenter {}",
                                self.run.recenter.name()
                            );
                        }
                        crate::linear::sampled::check_momentum(&flag, v)
                            .map_err(anyhow::Error::msg)?;
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }

    pub fn validate(&self) -> Result<()> {
        crate::run::phase::check_axis("alpha", &self.alpha)?;
        crate::run::phase::check_axis("beta", &self.beta)?;
        if let Some(a) = &self.axes {
            self.validate_axes(a)?;
        }
        let (cols, rows) = self.columns_rows();
        crate::limits::product_at_most(
            "--alpha/--beta",
            "the grid (α × β)",
            &[cols.len(), rows.len()],
            crate::limits::MAX_GRID_PIXELS,
        )?;
        if let Some(t) = self.trace {
            let pixels = self.pixels();
            if t.pixel >= pixels || t.seed >= self.seeds {
                bail!(
                    "--trace \"{}/{}\": expected P/S with pixel P < {pixels} and seed S < {}",
                    t.pixel,
                    t.seed,
                    self.seeds
                );
            }
        }
        let r = &self.run;
        if let Some(g) = r.gamma {
            if !(0.0..=1.0).contains(&g) {
                bail!("--gamma: value {g} is outside [0, 1]");
            }
        }
        if let Recenter::Running { momentum } = r.recenter {
            crate::linear::sampled::check_momentum("--momentum", momentum)
                .map_err(anyhow::Error::msg)?;
        }
        if !(r.eta.is_finite() && r.eta > 0.0) {
            bail!(
                "--eta: value {} is invalid, expected a finite step size > 0",
                r.eta
            );
        }
        if r.iters == 0 {
            bail!("--iters: value 0 is invalid, expected a positive number of updates");
        }
        if r.batch == 0 {
            bail!("--batch: value 0 is invalid, expected B ≥ 1 rows");
        }
        crate::limits::at_most("--batch", r.batch, crate::linear::sampled::MAX_BATCH)?;
        if self.seeds == 0 {
            bail!("--seeds: value 0 is invalid, expected S ≥ 1 seeds per pixel");
        }
        crate::limits::at_most("--seeds", self.seeds, MAX_SEEDS)?;
        if !(r.threshold.is_finite() && r.threshold > 0.0) {
            bail!(
                "--threshold: value {} is invalid, expected a finite growth of ln V̄ > 0",
                r.threshold
            );
        }
        if r.scale == Scale::JointStd && !(r.norm_eps.is_finite() && r.norm_eps > 0.0) {
            bail!(
                "--norm-eps: value {} is invalid with --scale joint-std, expected a finite eps > 0",
                r.norm_eps
            );
        }
        if !(r.renorm.r_max >= 1.0) {
            bail!(
                "--r-max: value {} is invalid, expected r_max ≥ 1 (inf: no clipping)",
                r.renorm.r_max
            );
        }
        if !(r.renorm.d_max >= 0.0) {
            bail!(
                "--d-max: value {} is invalid, expected d_max ≥ 0 (inf: no clipping)",
                r.renorm.d_max
            );
        }
        Ok(())
    }
}

/// Per pixel (row-major, β rows): what `crossnorm sampled` writes.
pub struct SampledOutput {
    /// The columns' values (α, or the first axis's) and the rows' (β, or the second's).
    pub alpha: Vec<f64>,
    pub beta: Vec<f64>,
    /// The axes when they are not (α, β).
    pub axes: Option<SampledAxes>,
    pub divergence: Vec<f64>,
    pub divergence_lo: Vec<f64>,
    pub divergence_hi: Vec<f64>,
    pub ln_v_q25: Vec<f64>,
    pub ln_v_median: Vec<f64>,
    pub ln_v_q75: Vec<f64>,
    /// The expected update's verdict code (0 converges, 1 diverges, 2 marginal): its
    /// asymptotic rate's sign.
    pub expected_verdict: Vec<f64>,
    /// The expected update's ln V̄ after the same T updates.
    pub expected_ln_v: Vec<f64>,
    /// Whether the expected update diverges by the sampled runs' rule (ln V̄_T above
    /// ln V̄(θ₀) + threshold): the like-for-like comparison at finite T.
    pub expected_exceeds: Vec<bool>,
    /// The draws of the `trace` run: a row per minibatch (and statistics batch), a
    /// column per problem row, the row's count in it; with transitions a row per
    /// draw, (s, a, s′) or (s, a, s′, a′).
    pub trace: Option<Trace>,
    pub summary: Value,
}

/// trace.npy: `rows` × `cols` float64, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Trace {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

/// The q-quantile (linear interpolation) of sorted `v`.
fn quantile(v: &[f64], q: f64) -> f64 {
    let x = q * (v.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    if i + 1 < v.len() {
        if f == 0.0 {
            v[i]
        } else {
            v[i] + f * (v[i + 1] - v[i])
        }
    } else {
        v[i]
    }
}

/// Run every (pixel, seed) of `settings` on `problem`; `progress(pixels done)`.
pub fn execute(
    problem: &Problem,
    settings: &SampledGridSettings,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<SampledOutput> {
    execute_mdp(problem, None, settings, progress)
}

/// [`execute`] with the MDP behind the problem (`problem` is `mdp.to_problem()`), which
/// `--transitions` draws from; without it `--transitions` is an error naming the problem.
pub fn execute_mdp(
    problem: &Problem,
    mdp: Option<&crate::linear::mdp::MdpFile>,
    settings: &SampledGridSettings,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<SampledOutput> {
    settings.validate()?;
    let sampler = match mdp {
        Some(m) if settings.run.transitions => Sampler::with_mdp(problem, m),
        _ => Sampler::new(problem),
    }
    .map_err(anyhow::Error::msg)?;
    sampler.check(&settings.run).map_err(anyhow::Error::msg)?;
    let total = settings.pixels();
    if let Some(t) = settings.trace {
        let px = settings.pixel(t.pixel);
        let entries = (px.run.iters as u128)
            * sampler.trace_rows_per_update(&px.run) as u128
            * sampler.trace_columns(&px.run) as u128;
        if entries > MAX_TRACE_ENTRIES as u128 {
            bail!(
                "--trace {}/{}: {entries} entries (T × rows, or T × draws × 3 with transitions), above the limit of {MAX_TRACE_ENTRIES} (1 GiB); trace a shorter run",
                t.pixel,
                t.seed
            );
        }
    }
    let (cols, rows) = settings.columns_rows();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let t0 = std::time::Instant::now();
    let pixels: Vec<(u64, [f64; 3])> = (0..total)
        .into_par_iter()
        .map(|idx| {
            let px = settings.pixel(idx);
            let streams: Vec<u64> = (0..settings.seeds)
                .map(|s| stream_seed(settings.seed, idx as u64, s))
                .collect();
            // Seeds side by side in SIMD lanes: each the bits of its own run.
            let runs = sampler.run_seeds((px.alpha, px.beta), &px.run, &streams);
            let diverged = runs.iter().filter(|r| r.diverged).count() as u64;
            let mut lns: Vec<f64> = runs.iter().map(|r| r.ln_vbar).collect();
            lns.sort_by(f64::total_cmp);
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if d.is_multiple_of(16) || d == total {
                progress(d);
            }
            (
                diverged,
                [
                    quantile(&lns, 0.25),
                    quantile(&lns, 0.5),
                    quantile(&lns, 0.75),
                ],
            )
        })
        .collect();
    let seconds = t0.elapsed().as_secs_f64();
    // The traced run again, recording its draws: the same stream, so the same run.
    let trace = settings.trace.map(|t| {
        let px = settings.pixel(t.pixel);
        let mut counts = Vec::new();
        sampler.run(
            (px.alpha, px.beta),
            &px.run,
            stream_seed(settings.seed, t.pixel as u64, t.seed),
            Some(&mut counts),
        );
        let cols = sampler.trace_columns(&px.run);
        Trace {
            rows: counts.len() / cols,
            cols,
            data: counts.iter().map(|&c| c as f64).collect(),
        }
    });
    let px: Vec<SampledPixel> = (0..total).map(|i| settings.pixel(i)).collect();
    let expected = expected_pixels(problem, settings, &px)?;
    let n = settings.seeds;
    let frac: Vec<f64> = pixels.iter().map(|p| p.0 as f64 / n as f64).collect();
    let ci: Vec<(f64, f64)> = pixels.iter().map(|p| wilson(p.0, n)).collect();
    let expected_code: Vec<f64> = expected
        .iter()
        .map(|p| crate::run::phase::verdict_code(p.verdict))
        .collect();
    let expected_exceeds: Vec<bool> = expected
        .iter()
        .zip(&px)
        .map(|(e, p)| {
            !(e.ln_vbar <= sampler.ln_v0(p.alpha, p.beta, &p.run) + settings.run.threshold)
        })
        .collect();
    let (mut agree, mut sampled_only, mut expected_only) = (0, 0, 0);
    for (f, x) in frac.iter().zip(&expected_exceeds) {
        match (*f > 0.5, *x) {
            (true, false) => sampled_only += 1,
            (false, true) => expected_only += 1,
            _ => agree += 1,
        }
    }
    let r = &settings.run;
    let momentum = match r.recenter {
        Recenter::Running { momentum } => Some(momentum),
        _ => None,
    };
    let on_axis = |p: SampledParam| settings.axes.as_ref().is_some_and(|a| a.has(p));
    // A parameter on an axis has no single value: null (its values are in `axes`).
    let fixed = |p: SampledParam, v: Value| if on_axis(p) { Value::Null } else { v };
    let mut summary = json!({
        "problem": problem.name,
        "features": problem.k(),
        "rows": sampler.rows(),
        "alpha": fixed(SampledParam::Alpha, json!(settings.alpha)),
        "beta": fixed(SampledParam::Beta, json!(settings.beta)),
        "iters": r.iters,
        "eta": fixed(SampledParam::Eta, json!(r.eta)),
        "gamma": fixed(SampledParam::Gamma, json!(r.gamma.unwrap_or(problem.gamma))),
        "batch": fixed(SampledParam::Batch, json!(r.batch)),
        "recenter": r.recenter.name(),
        "transitions": r.transitions,
        "seeds": n,
        "seed": settings.seed,
        "threshold": r.threshold,
        "divergence_rule": "θ not finite, or ln V̄_T > ln V̄(θ₀) + threshold (V̄ with the exact m)",
        "sampled_diverging_pixels": frac.iter().filter(|f| **f > 0.5).count(),
        "expected_diverging_pixels": expected.iter().filter(|p| p.verdict == Verdict::Diverges).count(),
        "expected_exceeding_pixels": expected_exceeds.iter().filter(|x| **x).count(),
        "agree": agree,
        "sampled_diverges_expected_not": sampled_only,
        "expected_diverges_sampled_not": expected_only,
        "seconds": seconds,
        "threads": rayon::current_num_threads(),
        "crossnorm_version": env!("CARGO_PKG_VERSION"),
    });
    if let Some(a) = &settings.axes {
        summary["axes"] = a.summary();
    }
    if let Some(m) = momentum {
        summary["momentum"] = fixed(SampledParam::Momentum, json!(m));
    }
    summary["scale"] = json!(r.scale.name());
    if r.scale == Scale::JointStd {
        summary["norm_eps"] = json!(r.norm_eps);
        if momentum.is_some() {
            // inf (no clipping) as the string "inf": JSON has no infinity.
            let num = |v: f64| {
                if v.is_finite() {
                    json!(v)
                } else {
                    json!("inf")
                }
            };
            summary["r_max"] = num(r.renorm.r_max);
            summary["d_max"] = num(r.renorm.d_max);
        }
    }
    Ok(SampledOutput {
        alpha: cols.to_vec(),
        beta: rows.to_vec(),
        axes: settings.axes.clone(),
        divergence: frac,
        divergence_lo: ci.iter().map(|c| c.0).collect(),
        divergence_hi: ci.iter().map(|c| c.1).collect(),
        ln_v_q25: pixels.iter().map(|p| p.1[0]).collect(),
        ln_v_median: pixels.iter().map(|p| p.1[1]).collect(),
        ln_v_q75: pixels.iter().map(|p| p.1[2]).collect(),
        expected_verdict: expected_code,
        expected_ln_v: expected.iter().map(|p| p.ln_vbar).collect(),
        expected_exceeds,
        trace,
        summary,
    })
}

/// The expected update at each pixel's (α, β, η, γ) and T (B and κ do not enter it):
/// one prepared problem per γ (joint-std: the problem scaled by the exact joint std),
/// its pixels solved together per η.
fn expected_pixels(
    problem: &Problem,
    settings: &SampledGridSettings,
    px: &[SampledPixel],
) -> Result<Vec<crate::linear::PixelResult>> {
    let variant = Variant {
        scale: settings.run.scale,
        norm_eps: settings.run.norm_eps,
        ..Variant::default()
    };
    let mut out: Vec<Option<crate::linear::PixelResult>> = vec![None; px.len()];
    let mut groups: std::collections::BTreeMap<(u64, u64), Vec<usize>> = Default::default();
    for (i, p) in px.iter().enumerate() {
        let g = p.run.gamma.unwrap_or(problem.gamma);
        groups
            .entry((g.to_bits(), p.run.eta.to_bits()))
            .or_default()
            .push(i);
    }
    let mut gammas: Vec<u64> = groups.keys().map(|k| k.0).collect();
    gammas.dedup();
    for g in gammas {
        let gamma = f64::from_bits(g);
        let with_gamma = if gamma == problem.gamma {
            std::borrow::Cow::Borrowed(problem)
        } else {
            let mut p = problem.clone();
            p.gamma = gamma;
            std::borrow::Cow::Owned(p)
        };
        let scaled = variant.apply(&with_gamma)?;
        let prepared = Prepared::new(&scaled);
        for ((_, eta), idx) in groups.range((g, 0)..=(g, u64::MAX)) {
            let solve = SolveSettings {
                eta: f64::from_bits(*eta),
                iters: settings.run.iters,
                ..SolveSettings::default()
            };
            let pts: Vec<(f64, f64)> = idx.iter().map(|&i| (px[i].alpha, px[i].beta)).collect();
            for (&i, r) in idx.iter().zip(prepared.solve_many(&pts, &solve)) {
                out[i] = Some(r);
            }
        }
    }
    Ok(out
        .into_iter()
        .map(|r| r.expect("every pixel is in a group"))
        .collect())
}

/// Every file a sampled run writes (a new run into a used directory removes them all).
pub const FILES: [&str; 12] = [
    "trace.npy",
    "expected_ln_v.npy",
    "divergence.npy",
    "divergence_lo.npy",
    "divergence_hi.npy",
    "ln_v_q25.npy",
    "ln_v_median.npy",
    "ln_v_q75.npy",
    "expected_verdict.npy",
    "divergence.png",
    "agreement.png",
    "summary.json",
];

impl SampledOutput {
    /// The run directory, staged and published at once (summary.json last).
    pub fn write(&self, out: &Path) -> Result<()> {
        let staging = crate::io::Staging::new(out)?;
        let dir = staging.path();
        let (nb, na) = (self.beta.len(), self.alpha.len());
        for (name, v) in [
            ("divergence.npy", &self.divergence),
            ("divergence_lo.npy", &self.divergence_lo),
            ("divergence_hi.npy", &self.divergence_hi),
            ("ln_v_q25.npy", &self.ln_v_q25),
            ("ln_v_median.npy", &self.ln_v_median),
            ("ln_v_q75.npy", &self.ln_v_q75),
            ("expected_verdict.npy", &self.expected_verdict),
            ("expected_ln_v.npy", &self.expected_ln_v),
        ] {
            crate::io::write_atomic(&dir.join(name), &crate::io::npy_f64_2d(nb, na, v))?;
        }
        let s = &self.summary;
        // Axes other than (α, β): labelled by parameter, log₁₀ of a log range.
        let plotted = |v: &[f64], log: bool| -> Vec<f64> {
            v.iter().map(|x| if log { x.log10() } else { *x }).collect()
        };
        let label = |p: SampledParam, log: bool| {
            if log {
                format!("log₁₀ {}", p.label())
            } else {
                p.label().to_string()
            }
        };
        let (xs, ys, labels) = match &self.axes {
            Some(a) => (
                plotted(&self.alpha, a.x_log),
                plotted(&self.beta, a.y_log),
                Some((label(a.x, a.x_log), label(a.y, a.y_log))),
            ),
            None => (self.alpha.clone(), self.beta.clone(), None),
        };
        let axes = labels.as_ref().map(|(x, y)| (x.as_str(), y.as_str()));
        let fixed = |name: &str| match &s[name] {
            Value::Null => "varies".to_string(),
            v => v.to_string(),
        };
        let expected_div: Vec<bool> = self.expected_verdict.iter().map(|v| *v == 1.0).collect();
        let exceeds = &self.expected_exceeds;
        let scale = match s["scale"].as_str() {
            Some("joint-std") => " ÷ joint std",
            _ => "",
        };
        let subtitle = format!(
            "minibatch TD(0), B = {}, recenter {}{scale}, {} seeds, T = {}, η = {}; divergence: ln V̄ grows by > {} (or overflows)",
            fixed("batch"), s["recenter"].as_str().unwrap_or(""), s["seeds"], s["iters"], fixed("eta"), s["threshold"]
        );
        crate::plot::heatmap::write_value_map(
            &dir.join("divergence.png"),
            &crate::plot::heatmap::ValueMap {
                alpha: &xs,
                beta: &ys,
                values: &self.divergence,
                range: (0.0, 1.0),
                title: &format!(
                    "{} — fraction of seeds that diverge",
                    s["problem"].as_str().unwrap_or("")
                ),
                subtitle: &subtitle,
                bar_label: "fraction diverging",
                boundary: Some((&expected_div, "expected TD(0): converge | diverge")),
                legend: &[],
                axes,
            },
        )?;
        // 0: neither diverges, 1: sampled only, 2: expected only, 3: both (the expected
        // update judged by the same rule at the same T).
        let agreement: Vec<f64> = self
            .divergence
            .iter()
            .zip(exceeds)
            .map(|(f, e)| match (*f > 0.5, *e) {
                (false, false) => 0.0,
                (true, false) => 1.0,
                (false, true) => 2.0,
                (true, true) => 3.0,
            })
            .collect();
        crate::plot::heatmap::write_value_map(
            &dir.join("agreement.png"),
            &crate::plot::heatmap::ValueMap {
                alpha: &xs,
                beta: &ys,
                values: &agreement,
                range: (0.0, 3.0),
                title: &format!(
                    "{} — sampled (majority of seeds) against expected verdict",
                    s["problem"].as_str().unwrap_or("")
                ),
                subtitle: &subtitle,
                bar_label: "agreement class",
                boundary: None,
                legend: &[
                    ("neither diverges", 0.0),
                    ("only sampled diverges", 1.0),
                    ("only the expected update diverges", 2.0),
                    ("both diverge", 3.0),
                ],
                axes,
            },
        )?;
        if let Some(t) = &self.trace {
            crate::io::write_atomic(
                &dir.join("trace.npy"),
                &crate::io::npy_f64_2d(t.rows, t.cols, &t.data),
            )?;
        }
        crate::io::write_json(&dir.join("summary.json"), s)?;
        staging.publish(&FILES, "summary.json")
    }
}
