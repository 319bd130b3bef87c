//! The phase-diagram job as a typed request: what `crossnorm phase-diagram` and the
//! Python `phase_diagram()` both build, validate and execute (neither parses the
//! other's arguments).
//!
//! ```
//! use crossnorm::linear::baird;
//! use crossnorm::run::phase::{PhaseRequest, PhaseSettings, PhaseSource};
//!
//! let settings = PhaseSettings {
//!     alpha: vec![0.0, 0.5],
//!     beta: vec![0.5],
//!     ..PhaseSettings::default()
//! };
//! settings.validate()?; // one-line errors naming the flag
//! let source = PhaseSource {
//!     problem: baird::problem(),
//!     mdp: Some(baird::mdp()),
//!     label: "baird".into(),
//! };
//! let request = PhaseRequest { source, settings };
//! let output = request.execute(&|_done| {})?; // arrays, verdicts, summary: no disk
//! assert_eq!(output.result.pixels.len(), 2);
//! # let out = std::env::temp_dir().join(format!("crossnorm-doc-{}", std::process::id()));
//! output.write(&out)?; // the run directory, all at once
//! # std::fs::remove_dir_all(&out)?;
//! # Ok::<(), anyhow::Error>(())
//! ```
//!
//! A shell that solves the grid in its own chunks (Python, to answer Ctrl-C between
//! them) uses the steps [`PhaseRequest::prepare`], [`PhaseJob::prepared`],
//! [`PhaseJob::grid`] and [`PhaseJob::finish`] instead of `execute`.
use std::borrow::Cow;
use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Result};

use crate::linear::mdp::MdpFile;
use crate::linear::solve::PixelResult;
use crate::linear::{
    variant, AlgorithmProblem, AlgorithmSettings, FeatureNorm, Grid, GridResult, Param, ParamAxes,
    ParamGrid, PixelParams, Prepared, Problem, SolveSettings, Variant,
};
use crate::phase_diagram::{
    problem_json, write_run, write_tile, Extras, PhaseSummary, RunMeta, TileSummary,
};

/// The default α and β axis, `LO:HI:COUNT` (inclusive, like linspace).
pub const DEFAULT_AXIS: &str = "-1:2:201";

/// Tile `index` (from 0) of `count`: β rows `[rows·index/count, rows·(index+1)/count)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tile {
    pub index: usize,
    pub count: usize,
}

impl Tile {
    /// The half-open β row range of this tile among `rows` rows.
    pub fn rows(&self, rows: usize) -> (usize, usize) {
        (
            rows * self.index / self.count,
            rows * (self.index + 1) / self.count,
        )
    }
}

/// Everything a phase diagram is solved with, apart from the problem.
#[derive(Clone, Debug)]
pub struct PhaseSettings {
    /// α values (columns), finite and strictly ascending.
    pub alpha: Vec<f64>,
    /// β values (rows), finite and strictly ascending.
    pub beta: Vec<f64>,
    /// Solve only this tile's β rows (no heatmap; `phase-diagram merge` joins tiles).
    pub tile: Option<Tile>,
    /// Expected updates T, step size η, method.
    pub solve: SolveSettings,
    /// Discount override (None: the problem's own).
    pub gamma: Option<f64>,
    /// Feature and update variant (scale, feature norm, eps, ℓ2).
    pub variant: Variant,
    /// Top of the heatmap's colour scale (None: ln V̄(θ₀) + 30).
    pub vmax: Option<f64>,
    /// Also λ*(α, β) and the contraction test (TD(0) only).
    pub lambda_star: bool,
    pub contraction: bool,
    /// The expected update (TD(0) by default) and its parameters.
    pub algorithm: AlgorithmSettings,
    /// A grid over two parameters other than (α, β): `alpha` and `beta` then hold one
    /// value each (the fixed α and β; ignored for one that is an axis), and the η, γ,
    /// ℓ2 and algorithm parameters above are the fixed values of the others.
    pub axes: Option<ParamAxes>,
}

impl Default for PhaseSettings {
    fn default() -> Self {
        let axis = crate::linear::Axis::parse("--alpha", DEFAULT_AXIS)
            .expect("the default axis parses")
            .values();
        PhaseSettings {
            alpha: axis.clone(),
            beta: axis,
            tile: None,
            solve: SolveSettings::default(),
            gamma: None,
            variant: Variant::default(),
            vmax: None,
            lambda_star: false,
            contraction: false,
            algorithm: AlgorithmSettings::default(),
            axes: None,
        }
    }
}

/// `values` of axis `name` (`alpha` / `beta`) are non-empty, finite, strictly ascending.
pub(crate) fn check_axis(name: &str, values: &[f64]) -> Result<()> {
    if values.is_empty() {
        bail!("--{name}: is empty, expected at least one value");
    }
    crate::limits::at_most(
        &format!("--{name}"),
        values.len(),
        crate::limits::MAX_AXIS_POINTS,
    )?;
    if let Some((i, x)) = values.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        bail!("--{name}[{i}]: value {x} is not finite, expected finite values");
    }
    if let Some(i) = (1..values.len()).find(|&i| values[i] <= values[i - 1]) {
        bail!(
            "--{name}[{i}]: value {} is not above --{name}[{}] = {}, expected strictly ascending values",
            values[i],
            i - 1,
            values[i - 1]
        );
    }
    Ok(())
}

/// The values of axis `p` are valid values of that parameter for `base`.
fn check_param_values(p: Param, values: &[f64], base: &PixelParams) -> Result<()> {
    let flag = p.flag();
    for (i, &v) in values.iter().enumerate() {
        let bad = |why: &str| anyhow::anyhow!("{flag}[{i}]: value {v} {why}");
        match p {
            Param::Eta if !(v > 0.0) => {
                return Err(bad("is invalid, expected a finite step size > 0"))
            }
            Param::Gamma if !(0.0..=1.0).contains(&v) => return Err(bad("is outside [0, 1]")),
            Param::L2 if !(v >= 0.0) => return Err(bad("is invalid, expected λ ≥ 0")),
            Param::TraceDecay | Param::Tau | Param::EtaW => {
                base.with(p, v)
                    .algorithm
                    .validate()
                    .map_err(anyhow::Error::msg)?;
            }
            _ => {}
        }
    }
    Ok(())
}

impl PhaseSettings {
    /// The fixed parameters of every pixel of a grid over `axes` (before the axes set
    /// theirs), γ being `gamma` (the problem's, or the override).
    pub fn base_params(&self, gamma: f64) -> PixelParams {
        PixelParams {
            alpha: self.alpha.first().copied().unwrap_or(0.0),
            beta: self.beta.first().copied().unwrap_or(0.0),
            eta: self.solve.eta,
            gamma,
            l2: self.variant.l2,
            algorithm: self.algorithm,
        }
    }

    /// The grid's column and row values: (α, β), or the two axes' values.
    pub fn columns_rows(&self) -> (&[f64], &[f64]) {
        match &self.axes {
            Some(a) => (&a.x_values, &a.y_values),
            None => (&self.alpha, &self.beta),
        }
    }

    fn validate_axes(&self, a: &ParamAxes) -> Result<()> {
        if a.x >= a.y {
            bail!(
                "{} and {}: the axes must be two different parameters, columns first in the order --alpha, --beta, --eta, --gamma, --trace-decay, --l2, --tau, --eta-w",
                a.x.flag(),
                a.y.flag()
            );
        }
        if (a.x, a.y) == (Param::Alpha, Param::Beta) {
            bail!("--alpha and --beta: the default axes are given as alpha and beta, not as axes");
        }
        for (name, v, p) in [
            ("alpha", &self.alpha, Param::Alpha),
            ("beta", &self.beta, Param::Beta),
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
        check_axis(&a.x.flag()[2..], &a.x_values)?;
        check_axis(&a.y.flag()[2..], &a.y_values)?;
        let base = self.base_params(0.5);
        check_param_values(a.x, &a.x_values, &base)?;
        check_param_values(a.y, &a.y_values, &base)?;
        if self.lambda_star || self.contraction {
            bail!(
                "--lambda-star / --contraction: defined over the (α, β) grid only, not over {} and {}",
                a.x.flag(),
                a.y.flag()
            );
        }
        Ok(())
    }

    /// Check every setting: the one-line error names the flag (as the CLI spells it) and
    /// the value, and says what is accepted.
    pub fn validate(&self) -> Result<()> {
        check_axis("alpha", &self.alpha)?;
        check_axis("beta", &self.beta)?;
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
        if let Some(t) = self.tile {
            let rows = rows.len();
            if t.count == 0 || t.index >= t.count {
                bail!(
                    "--tile {}/{}: expected I/N with 0 ≤ I < N",
                    t.index,
                    t.count
                );
            }
            if t.count > rows {
                bail!(
                    "--tile {}/{}: more tiles than the {rows} β rows of --beta, expected N at most {rows}",
                    t.index,
                    t.count
                );
            }
        }
        if self.solve.iters == 0 {
            bail!("--iters: value 0 is invalid, expected a positive number of updates");
        }
        if !(self.solve.eta.is_finite() && self.solve.eta > 0.0) {
            bail!(
                "--eta: value {} is invalid, expected a finite step size > 0",
                self.solve.eta
            );
        }
        if let Some(v) = self.vmax.filter(|v| !v.is_finite()) {
            bail!("--vmax: value {v} is invalid, expected a finite top of the colour scale");
        }
        if let Some(g) = self.gamma.filter(|g| !(0.0..=1.0).contains(g)) {
            bail!("--gamma: value {g} is outside [0, 1]");
        }
        self.variant.validate().map_err(anyhow::Error::msg)?;
        self.algorithm.validate().map_err(anyhow::Error::msg)?;
        if !self.algorithm.is_td0() {
            let name = self.algorithm.algorithm.name();
            if self.lambda_star {
                bail!("--lambda-star: defined for --algorithm td0 only (the ℓ2 that stabilizes TD(0)), not {name}");
            }
            if self.contraction {
                bail!("--contraction: defined for --algorithm td0 only, not {name}");
            }
        }
        Ok(())
    }
}

/// The problem of a request and what the variants need of its source.
#[derive(Clone, Debug)]
pub struct PhaseSource {
    /// The untransformed problem (problem.json records it).
    pub problem: Problem,
    /// The MDP behind it (Baird, random-baird, an MDP file): `--feature-norm layernorm`
    /// normalizes the MDP's own φ(s) before the reduction. None for a reduced problem
    /// (a problem file, or a Python `Problem`): layernorm then normalizes its rows.
    pub mdp: Option<MdpFile>,
    /// How errors of the variant name the source (the `--problem` argument).
    pub label: String,
}

/// A phase-diagram job: the problem and the settings.
#[derive(Clone, Debug)]
pub struct PhaseRequest {
    pub source: PhaseSource,
    pub settings: PhaseSettings,
}

/// A validated request with its problem under the variant (and the γ override), ready to
/// solve: [`PhaseJob::prepared`] once, the pixels of [`PhaseJob::grid`], then
/// [`PhaseJob::finish`].
pub struct PhaseJob<'r> {
    request: &'r PhaseRequest,
    /// The untransformed problem with the γ override.
    problem: Cow<'r, Problem>,
    /// The problem under the variant's feature transforms (no ℓ2).
    features: Problem,
    /// What an algorithm other than TD(0) needs of `features`, made once.
    algorithm: Option<AlgorithmProblem>,
}

impl PhaseRequest {
    /// Validate the settings and transform the problem.
    pub fn prepare(&self) -> Result<PhaseJob<'_>> {
        self.settings.validate()?;
        let problem = match self.settings.gamma {
            Some(g) => {
                let mut p = self.source.problem.clone();
                p.gamma = g;
                Cow::Owned(p)
            }
            None => Cow::Borrowed(&self.source.problem),
        };
        let variant = &self.settings.variant;
        let named = |e: variant::VariantError| anyhow::anyhow!("{}: {e}", self.source.label);
        let features = match (&self.source.mdp, variant.feature_norm) {
            (Some(mdp), FeatureNorm::Layernorm) => {
                let mut p = variant.features_mdp(mdp).map_err(named)?;
                p.gamma = problem.gamma;
                p
            }
            _ => variant.features(&problem).map_err(named)?.into_owned(),
        };
        let algorithm = if self.settings.algorithm.is_td0() && self.settings.axes.is_none() {
            None
        } else {
            Some(
                AlgorithmProblem::new(&features, self.settings.algorithm, variant.l2)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", self.source.label))?,
            )
        };
        Ok(PhaseJob {
            request: self,
            problem,
            features,
            algorithm,
        })
    }

    /// The whole job: validate, solve every pixel (`progress(done)` as they finish, from
    /// any thread), λ* and contraction if asked, the summary. Nothing touches the disk.
    pub fn execute(&self, progress: &(dyn Fn(usize) + Sync)) -> Result<PhaseOutput> {
        let job = self.prepare()?;
        let prepared = job.prepared();
        let t0 = Instant::now();
        let result = job
            .grid()
            .solve_prepared(&prepared, &job.solve_settings(), progress);
        let solve_seconds = t0.elapsed().as_secs_f64();
        Ok(job.finish(
            &prepared,
            result.pixels,
            solve_seconds,
            rayon::current_num_threads(),
        ))
    }
}

impl<'r> PhaseJob<'r> {
    /// The problem prepared for solving (ℓ2 added); borrow it for the pixels and finish.
    pub fn prepared(&self) -> Prepared<'_> {
        let s = &self.request.settings;
        if let (Some(axes), Some(algorithm)) = (&s.axes, &self.algorithm) {
            return Prepared::with_params(
                &self.features,
                algorithm.clone(),
                ParamGrid {
                    x: axes.x,
                    y: axes.y,
                    base: s.base_params(self.features.gamma),
                },
            );
        }
        Prepared::for_algorithm(
            &self.features,
            self.request.settings.variant.l2,
            self.algorithm.clone(),
        )
    }

    /// The pixels to solve: all α, and the tile's β rows (the very values of the whole
    /// axis, so each row is bit-identical to one run's).
    /// With parameter axes, `alpha` holds the columns' values and `beta` the rows'.
    pub fn grid(&self) -> Grid {
        let (cols, rows) = self.request.settings.columns_rows();
        let beta = match self.request.settings.tile {
            Some(t) => {
                let (lo, hi) = t.rows(rows.len());
                rows[lo..hi].to_vec()
            }
            None => rows.to_vec(),
        };
        Grid {
            alpha: cols.to_vec(),
            beta,
        }
    }

    pub fn solve_settings(&self) -> SolveSettings {
        self.request.settings.solve
    }

    /// The output of `pixels` (row-major over [`PhaseJob::grid`], solved on `prepared`
    /// from [`PhaseJob::prepared`]): the extras if asked, the meta and the summary.
    /// `threads` is the size of the pool that solved them.
    pub fn finish(
        &self,
        prepared: &Prepared,
        pixels: Vec<PixelResult>,
        solve_seconds: f64,
        threads: usize,
    ) -> PhaseOutput {
        let s = &self.request.settings;
        let grid = self.grid();
        let settings = s.solve;
        let extras = if s.lambda_star || s.contraction {
            let base = Prepared::new(&self.features);
            Extras::compute(
                (s.lambda_star, s.contraction),
                &grid,
                &base,
                prepared,
                &settings,
            )
        } else {
            Extras::default()
        };
        let result = GridResult {
            alpha: grid.alpha,
            beta: grid.beta,
            pixels,
            inert_features: prepared.dropped(),
        };
        let mut meta = RunMeta::new(&self.problem, prepared, settings, s.vmax, s.variant);
        meta.axes = s
            .axes
            .clone()
            .map(|a| (a, s.base_params(self.features.gamma)));
        let mut summary = PhaseSummary::new(&meta, &result, solve_seconds, threads);
        extras.summarize(&result, &mut summary);
        let rows_all = s.columns_rows().1;
        summary.tile = s.tile.map(|t| {
            let (lo, hi) = t.rows(rows_all.len());
            TileSummary {
                beta_all: rows_all.to_vec(),
                count: t.count,
                index: t.index,
                rows: [lo, hi],
            }
        });
        PhaseOutput {
            result,
            extras,
            meta,
            summary,
            problem: self.problem.clone().into_owned(),
            tile: s.tile,
            solve_seconds,
            threads,
        }
    }
}

/// A solved phase diagram (or tile): everything the run directory holds, in memory.
pub struct PhaseOutput {
    pub result: GridResult,
    pub extras: Extras,
    pub meta: RunMeta,
    /// summary.json's contents.
    pub summary: PhaseSummary,
    /// The untransformed problem (with the γ override), problem.json's contents.
    pub problem: Problem,
    pub tile: Option<Tile>,
    pub solve_seconds: f64,
    pub threads: usize,
}

/// Verdicts as a tile's `pixels.npy` stores them (float64): 0 converges, 1 diverges, 2
/// marginal, the codes of [`crate::phase_diagram::verdict_code`].
pub fn verdict_code(v: crate::linear::Verdict) -> f64 {
    f64::from(crate::phase_diagram::verdict_code(v))
}

impl PhaseOutput {
    /// Write the run directory `out` (created if absent): every file staged and published
    /// at once ([`crate::io::Staging`]), so a failure leaves `out` as it was.
    pub fn write(&self, out: &Path) -> Result<()> {
        let problem_file = problem_json(&self.problem)?;
        match self.tile {
            None => write_run(
                out,
                &self.result,
                &problem_file,
                &self.meta,
                &self.extras,
                &self.summary,
            ),
            Some(_) => {
                // Per pixel what the merged heatmap and counts need.
                let pixels: Vec<f64> = self
                    .result
                    .pixels
                    .iter()
                    .flat_map(|p| [p.raw_rate, p.floor, verdict_code(p.verdict)])
                    .collect();
                write_tile(
                    out,
                    &self.result,
                    &pixels,
                    &problem_file,
                    &self.extras,
                    &self.summary,
                )
            }
        }
    }
}
