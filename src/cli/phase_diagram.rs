//! `crossnorm phase-diagram`: ln V̄ of an expected TD update (TD(0) by default) over an
//! (α, β) grid.
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Result};
use clap::{Args as ClapArgs, Subcommand};

use super::MergeArgs;

use crate::linear::{
    load::ProblemSpec, random::FeatureDist, variant, Axis, FeatureNorm, GridResult, Method,
    Problem, Scale, SolveSettings, Variant, Verdict,
};
use crate::phase_diagram::RunMeta;
use crate::run::phase::{PhaseRequest, PhaseSettings, PhaseSource, Tile};

/// The feature and update variants (shared by `phase-diagram` and `stress`).
#[derive(ClapArgs, Debug, Clone)]
pub struct VariantArgs {
    /// Scaling of the recentered features: none, or joint-std (divide each feature by the
    /// standard deviation of the joint off-/on-policy batch, as the CrossNorm layer does).
    #[arg(long, value_enum, default_value_t = Scale::None)]
    pub scale: Scale,
    /// eps of joint-std and layernorm: x / sqrt(σ² + eps).
    #[arg(long, default_value_t = variant::DEFAULT_EPS, allow_hyphen_values = true)]
    pub norm_eps: f64,
    /// Per-row normalization of the features before anything else: none, or layernorm
    /// (mean 0, variance 1 across each row's components; a bias feature is kept).
    #[arg(long, value_enum, default_value_t = FeatureNorm::None)]
    pub feature_norm: FeatureNorm,
    /// ℓ2 regularization λ ≥ 0: θ ← θ + η(Âθ + b̂ − λθ) (phase-diagram: or a range as
    /// an axis).
    #[arg(long, default_value = "0", allow_hyphen_values = true)]
    pub l2: String,
}

impl VariantArgs {
    /// The variant, validated (a one-line error naming the flag and the value).
    pub fn variant(&self) -> Result<Variant> {
        let l2 = match ParamArg::parse("--l2", &self.l2)? {
            ParamArg::Value(v) => v,
            ParamArg::Range(..) => bail!(
                "--l2 {:?}: a range is an axis of `phase-diagram` only, expected one value",
                self.l2
            ),
        };
        self.variant_with_l2(l2)
    }

    /// The variant with ℓ2 `l2` (a phase diagram whose axis is ℓ2 passes 0).
    pub fn variant_with_l2(&self, l2: f64) -> Result<Variant> {
        let v = Variant {
            scale: self.scale,
            feature_norm: self.feature_norm,
            norm_eps: self.norm_eps,
            l2,
        };
        v.validate().map_err(anyhow::Error::msg)?;
        Ok(v)
    }
}

/// The expected update and its parameters (docs/method.md, "Algorithms").
#[derive(ClapArgs, Debug, Clone, Default)]
pub struct AlgorithmArgs {
    /// The expected update: td0 (semi-gradient TD(0)), td-lambda (off-policy TD(λ),
    /// MDP problems), etd (emphatic TD(λ), MDP problems), tdc, gtd2, or target (TD(0)
    /// bootstrapping from a target network).
    #[arg(long, default_value = "td0", value_parser = clap::builder::PossibleValuesParser::new(
        crate::linear::Algorithm::ALL.map(|a| a.name())))]
    pub algorithm: String,
    /// λ of td-lambda and etd, in [0, 1] (default 0). Not the ℓ2 λ of --l2.
    #[arg(long, value_name = "LAMBDA", allow_hyphen_values = true)]
    pub trace_decay: Option<String>,
    /// The second step size of tdc and gtd2, for w (default 10 η).
    #[arg(long, allow_hyphen_values = true)]
    pub eta_w: Option<String>,
    /// Polyak rate of the target network, in (0, 1] (target; default 0.005).
    #[arg(long, allow_hyphen_values = true)]
    pub tau: Option<String>,
    /// Copy θ into the target network every K updates instead of Polyak averaging (target).
    #[arg(long, value_name = "K")]
    pub target_period: Option<u64>,
}

impl AlgorithmArgs {
    /// The algorithm named by --algorithm.
    pub fn algorithm(&self) -> crate::linear::Algorithm {
        crate::linear::Algorithm::parse(&self.algorithm).expect("clap checked the name")
    }
}

/// A parameter flag's value: one number, or a range (an axis of the grid).
#[derive(Clone, Debug, PartialEq)]
pub enum ParamArg {
    Value(f64),
    Range(Vec<f64>, bool),
}

impl ParamArg {
    /// `s` of flag `flag`: a number, `LO:HI:COUNT` or `log:LO:HI:COUNT`.
    pub fn parse(flag: &str, s: &str) -> Result<ParamArg> {
        if s.contains(':') {
            let (v, log) = crate::linear::parse_range(flag, s).map_err(anyhow::Error::msg)?;
            return Ok(ParamArg::Range(v, log));
        }
        s.trim().parse::<f64>().map(ParamArg::Value).map_err(|_| {
            anyhow::anyhow!(
                "{flag} {s:?}: not a number, expected a value, LO:HI:COUNT or log:LO:HI:COUNT"
            )
        })
    }

    fn value(&self) -> Option<f64> {
        match self {
            ParamArg::Value(v) => Some(*v),
            ParamArg::Range(..) => None,
        }
    }
}

/// Which problem: a built-in or a file (shared by every command that takes `--problem`).
#[derive(ClapArgs, Debug, Clone)]
pub struct ProblemArgs {
    /// `baird`, `random-baird`, or a JSON file (an MDP file or a problem.json).
    #[arg(long, default_value = "baird")]
    pub problem: String,
    /// Seed of the random features (random-baird).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of random features k (random-baird).
    #[arg(long, default_value_t = 8)]
    pub features: usize,
    /// Distribution of the random features (random-baird).
    #[arg(long, value_enum, default_value_t = FeatureDist::Gaussian)]
    pub feature_dist: FeatureDist,
}

impl ProblemArgs {
    pub fn spec(&self) -> Result<ProblemSpec> {
        Ok(match self.problem.as_str() {
            "baird" => ProblemSpec::Baird,
            "random-baird" => {
                crate::linear::random::check_features(self.features).map_err(anyhow::Error::msg)?;
                ProblemSpec::RandomBaird {
                    features: self.features,
                    dist: self.feature_dist,
                    seed: self.seed,
                }
            }
            path => ProblemSpec::File(PathBuf::from(path)),
        })
    }
}

#[derive(ClapArgs, Debug, Clone)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<PhaseDiagramCommand>,
    #[command(flatten)]
    pub source: ProblemArgs,
    /// α: a range LO:HI:COUNT (inclusive, like linspace) or one value [default:
    /// -1:2:201, or 0 when two other parameters are the axes].
    #[arg(long, allow_hyphen_values = true)]
    pub alpha: Option<String>,
    /// β: a range LO:HI:COUNT or one value [default: -1:2:201, or 0 when two other
    /// parameters are the axes].
    #[arg(long, allow_hyphen_values = true)]
    pub beta: Option<String>,
    /// Number of expected updates T.
    #[arg(long, default_value_t = 50_000)]
    pub iters: u64,
    /// Step size η, or a range (LO:HI:COUNT, log:LO:HI:COUNT) as an axis.
    #[arg(long, default_value = "0.001", allow_hyphen_values = true)]
    pub eta: String,
    /// Discount γ (default: the problem's own, 0.99 for Baird), or a range as an axis.
    #[arg(long, allow_hyphen_values = true)]
    pub gamma: Option<String>,
    /// `power` (repeated squaring, finite for divergent pixels) or `iterate` (the literal loop).
    #[arg(long, value_enum, default_value_t = Method::Power)]
    pub method: Method,
    #[command(flatten)]
    pub variant: VariantArgs,
    /// Also compute λ*(α, β), the smallest ℓ2 λ ≥ 0 that makes each pixel converge
    /// (lambda_star.npy, lambda_star.png): one full eigendecomposition per pixel.
    #[arg(long)]
    pub lambda_star: bool,
    /// Also test whether the update contracts on the visible subspace, (Â + Âᵀ)/2 − λI
    /// negative definite there (contraction.npy, hatched on the heatmap).
    #[arg(long)]
    pub contraction: bool,
    #[command(flatten)]
    pub algorithm: AlgorithmArgs,
    /// Top of the colour scale; larger ln V̄ saturate (default: ln V̄ at θ₀ + 30).
    #[arg(long)]
    pub vmax: Option<f64>,
    /// Solve only tile I (from 0) of N: a contiguous block of the β rows (no heatmap;
    /// `phase-diagram merge` joins the N tiles into the result of one run).
    #[arg(long, value_name = "I/N")]
    pub tile: Option<String>,
    /// Output directory (created if absent).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
}

#[derive(Subcommand, Debug, Clone)]
pub enum PhaseDiagramCommand {
    /// Join the outputs of `--tile I/N` runs (same settings, every tile once) into the
    /// grid.npy, rate.npy, summary.json and heatmap of one run.
    Merge(MergeArgs),
}

impl Args {
    /// The request's settings from the flags, validated ([`PhaseSettings::validate`]:
    /// axes, grid size, tile, T, η, γ, vmax, the variant).
    pub fn phase_settings(&self) -> Result<PhaseSettings> {
        use crate::linear::{Param, ParamAxes};
        let arg = |p: Param, s: Option<&str>| -> Result<Option<ParamArg>> {
            s.map(|s| ParamArg::parse(p.flag(), s)).transpose()
        };
        let a = &self.algorithm;
        let given: Vec<(Param, Option<ParamArg>)> = vec![
            (Param::Alpha, arg(Param::Alpha, self.alpha.as_deref())?),
            (Param::Beta, arg(Param::Beta, self.beta.as_deref())?),
            (Param::Eta, arg(Param::Eta, Some(&self.eta))?),
            (Param::Gamma, arg(Param::Gamma, self.gamma.as_deref())?),
            (
                Param::TraceDecay,
                arg(Param::TraceDecay, a.trace_decay.as_deref())?,
            ),
            (Param::L2, arg(Param::L2, Some(&self.variant.l2))?),
            (Param::Tau, arg(Param::Tau, a.tau.as_deref())?),
            (Param::EtaW, arg(Param::EtaW, a.eta_w.as_deref())?),
        ];
        let get = |p: Param| {
            given
                .iter()
                .find(|(q, _)| *q == p)
                .and_then(|(_, v)| v.clone())
        };
        let ranges: Vec<(Param, Vec<f64>, bool)> = given
            .iter()
            .filter_map(|(p, v)| match v {
                Some(ParamArg::Range(values, log)) => Some((*p, values.clone(), *log)),
                _ => None,
            })
            .collect();
        let other_axes = ranges
            .iter()
            .any(|(p, _, _)| !matches!(p, Param::Alpha | Param::Beta));
        let default_axis = || {
            Axis::parse("--alpha", crate::run::phase::DEFAULT_AXIS)
                .expect("the default axis parses")
                .values()
        };
        let (alpha, beta, axes) = if !other_axes {
            let ab = |p: Param| match get(p) {
                None => default_axis(),
                Some(ParamArg::Value(v)) => vec![v],
                Some(ParamArg::Range(v, _)) => v,
            };
            (ab(Param::Alpha), ab(Param::Beta), None)
        } else {
            if ranges.len() != 2 {
                let flags: Vec<&str> = ranges.iter().map(|(p, _, _)| p.flag()).collect();
                bail!(
                    "{}: {} range{} given, expected exactly two parameters as ranges (the grid's axes; the others one value each)",
                    flags.join(", "),
                    ranges.len(),
                    if ranges.len() == 1 { "" } else { "s" }
                );
            }
            let fixed = |p: Param| get(p).and_then(|v| v.value()).unwrap_or(0.0);
            let (x, y) = (&ranges[0], &ranges[1]);
            (
                vec![fixed(Param::Alpha)],
                vec![fixed(Param::Beta)],
                Some(ParamAxes {
                    x: x.0,
                    x_values: x.1.clone(),
                    x_log: x.2,
                    y: y.0,
                    y_values: y.1.clone(),
                    y_log: y.2,
                }),
            )
        };
        let rows = axes.as_ref().map_or(beta.len(), |a| a.y_values.len());
        let tile = self
            .tile
            .as_deref()
            .map(|t| parse_tile(t, rows))
            .transpose()?
            .map(|(index, count, _, _)| Tile { index, count });
        // An axis's own scalar setting takes its first value (each pixel sets its own).
        let scalar = |p: Param| -> Option<f64> {
            match get(p) {
                Some(ParamArg::Value(v)) => Some(v),
                Some(ParamArg::Range(v, _)) => v.first().copied(),
                None => None,
            }
        };
        let on_axis = |p: Param| axes.as_ref().is_some_and(|a| a.has(p));
        let algo_value = |p: Param| if on_axis(p) { None } else { scalar(p) };
        let settings = PhaseSettings {
            alpha,
            beta,
            tile,
            solve: SolveSettings {
                eta: scalar(Param::Eta).expect("--eta has a default"),
                iters: self.iters,
                method: self.method,
                ..SolveSettings::default()
            },
            gamma: if on_axis(Param::Gamma) {
                None
            } else {
                scalar(Param::Gamma)
            },
            variant: self.variant.variant_with_l2(if on_axis(Param::L2) {
                0.0
            } else {
                scalar(Param::L2).unwrap_or(0.0)
            })?,
            vmax: self.vmax,
            lambda_star: self.lambda_star,
            contraction: self.contraction,
            algorithm: crate::linear::AlgorithmSettings {
                algorithm: a.algorithm(),
                trace_decay: algo_value(Param::TraceDecay),
                eta_w: algo_value(Param::EtaW),
                tau: algo_value(Param::Tau),
                target_period: a.target_period,
            },
            axes,
        };
        settings.validate()?;
        Ok(settings)
    }

    /// --gamma as one value (None: the problem's own).
    pub fn gamma_value(&self) -> Result<Option<f64>> {
        match self
            .gamma
            .as_deref()
            .map(|g| ParamArg::parse("--gamma", g))
            .transpose()?
        {
            Some(ParamArg::Range(..)) => Ok(None),
            Some(ParamArg::Value(g)) => Ok(Some(g)),
            None => Ok(None),
        }
    }

    /// The solver settings (T, η, method), validated with the rest of the flags.
    pub fn settings(&self) -> Result<SolveSettings> {
        Ok(self.phase_settings()?.solve)
    }

    /// The problem named by `--problem` (no γ override: the request applies it), with
    /// the MDP behind it when `--feature-norm layernorm` needs it.
    pub fn source(&self, variant: &Variant) -> Result<PhaseSource> {
        let spec = self.source.spec()?;
        let problem = spec.build()?;
        let mdp = if variant.feature_norm == FeatureNorm::Layernorm {
            spec.mdp()?
        } else {
            None
        };
        Ok(PhaseSource {
            problem,
            mdp,
            label: self.source.problem.clone(),
        })
    }
}

/// Load the problem named by the flags and apply a `--gamma` override.
pub fn load_problem(args: &Args) -> Result<Problem> {
    let mut problem = args.source.spec()?.build()?;
    if let Some(g) = args.gamma_value()? {
        if !(0.0..=1.0).contains(&g) {
            bail!("--gamma: value {g} is outside [0, 1]");
        }
        problem.gamma = g;
    }
    Ok(problem)
}

/// Tile `I/N` of `rows` β rows: the half-open row range `[rows·I/N, rows·(I+1)/N)`.
pub fn parse_tile(s: &str, rows: usize) -> Result<(usize, usize, usize, usize)> {
    let bad = |why: String| anyhow::anyhow!("--tile {s:?}: {why}, expected I/N with 0 ≤ I < N");
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| bad("is not of the form I/N".into()))?;
    let i: usize = i
        .trim()
        .parse()
        .map_err(|_| bad("I is not a non-negative integer".into()))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| bad("N is not a positive integer".into()))?;
    if n == 0 {
        return Err(bad("N is 0".into()));
    }
    if i >= n {
        return Err(bad(format!("I = {i} is outside 0..={}", n - 1)));
    }
    if n > rows {
        return Err(bad(format!(
            "N = {n} is more tiles than the {rows} β rows of --beta"
        )));
    }
    Ok((i, n, rows * i / n, rows * (i + 1) / n))
}

/// Every tile must hold at least one β row.
pub fn check_tiles(tiles: usize, rows: usize) -> Result<()> {
    if tiles > rows {
        bail!(
            "--tiles {tiles}: more tiles than the {rows} β rows of --beta, expected at most {rows}"
        );
    }
    Ok(())
}

fn report(result: &GridResult, meta: &RunMeta, solve_seconds: f64, threads: usize, out: &Path) {
    let inert = match result.inert_features {
        0 => String::new(),
        n => format!(" ({n} of {} features inert, dropped)", meta.features),
    };
    eprintln!(
        "{}{inert}: {}×{} pixels in {:.2} s ({} threads): {} converge, {} diverge, {} marginal; floor ln V̄ = {:.1}; wrote {}",
        meta.problem,
        result.beta.len(),
        result.alpha.len(),
        solve_seconds,
        threads,
        result.count(Verdict::Converges),
        result.count(Verdict::Diverges),
        result.count(Verdict::Marginal),
        result.floor(),
        out.display()
    );
}

pub fn run(args: Args) -> Result<()> {
    if let Some(PhaseDiagramCommand::Merge(m)) = args.command {
        return merge(&m.dirs, &m.out);
    }
    let out_dir = args.out.clone().expect("--out is required");
    // Validate everything before touching --out, so bad input leaves nothing behind.
    crate::io::check_out_dir(&out_dir)?;
    let settings = args.phase_settings()?;
    let source = args.source(&settings.variant)?;
    let request = PhaseRequest { source, settings };
    let job = request.prepare()?;
    let grid = job.grid();
    let bar = indicatif::ProgressBar::new(grid.len() as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} pixels, {per_sec}, eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_message(format!("phase-diagram {}", request.source.problem.name));
    let prepared = job.prepared();
    let t0 = Instant::now();
    let result = grid.solve_prepared(&prepared, &job.solve_settings(), &|d| {
        bar.set_position(d as u64)
    });
    let solve_seconds = t0.elapsed().as_secs_f64();
    if request.settings.lambda_star || request.settings.contraction {
        bar.set_message("λ* / contraction");
    }
    let output = job.finish(
        &prepared,
        result.pixels,
        solve_seconds,
        rayon::current_num_threads(),
    );
    bar.finish_and_clear();
    output.write(&out_dir)?;
    report(
        &output.result,
        &output.meta,
        output.solve_seconds,
        output.threads,
        &out_dir,
    );
    Ok(())
}

/// `phase-diagram merge`: the N tiles of one diagram into the files of one run
/// ([`crate::run::merge`]), with the very same arrays.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<()> {
    let (merged, out) = crate::run::merge::merge(dirs, out)?;
    let s = &merged.summary;
    report(
        &merged.result,
        &merged.meta,
        s.solve_seconds,
        s.threads,
        &out,
    );
    Ok(())
}
