//! `crossnorm phase-diagram`: ln V̄ of expected TD(0) over an (α, β) grid.
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use clap::Args as ClapArgs;
use serde_json::json;

use crate::linear::{
    load::ProblemSpec, random::FeatureDist, solve::Prepared, Axis, Grid, Method, Problem,
    SolveSettings, Verdict,
};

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
                if self.features == 0 {
                    bail!("--features: value 0 is invalid, expected a positive number of features");
                }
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
pub struct Args {
    #[command(flatten)]
    pub source: ProblemArgs,
    /// α range LO:HI:COUNT (inclusive, like linspace).
    #[arg(long, default_value = "-1:2:201", allow_hyphen_values = true)]
    pub alpha: String,
    /// β range LO:HI:COUNT (inclusive, like linspace).
    #[arg(long, default_value = "-1:2:201", allow_hyphen_values = true)]
    pub beta: String,
    /// Number of expected updates T.
    #[arg(long, default_value_t = 50_000)]
    pub iters: u64,
    /// Step size η.
    #[arg(long, default_value_t = 1e-3)]
    pub eta: f64,
    /// Discount γ (default: the problem's own, 0.99 for Baird).
    #[arg(long)]
    pub gamma: Option<f64>,
    /// `power` (repeated squaring, finite for divergent pixels) or `iterate` (the literal loop).
    #[arg(long, value_enum, default_value_t = Method::Power)]
    pub method: Method,
    /// Top of the colour scale; larger ln V̄ saturate (default: ln V̄ at θ₀ + 30).
    #[arg(long)]
    pub vmax: Option<f64>,
    /// Output directory (created if absent).
    #[arg(long)]
    pub out: PathBuf,
}

impl Args {
    pub fn settings(&self) -> Result<SolveSettings> {
        if self.iters == 0 {
            bail!("--iters: value 0 is invalid, expected a positive number of updates");
        }
        if !(self.eta.is_finite() && self.eta > 0.0) {
            bail!(
                "--eta: value {} is invalid, expected a finite step size > 0",
                self.eta
            );
        }
        Ok(SolveSettings {
            eta: self.eta,
            iters: self.iters,
            method: self.method,
            ..SolveSettings::default()
        })
    }
}

/// Load the problem named by the flags and apply a `--gamma` override.
pub fn load_problem(args: &Args) -> Result<Problem> {
    let mut problem = args.source.spec()?.build()?;
    if let Some(g) = args.gamma {
        if !(0.0..=1.0).contains(&g) {
            bail!("--gamma: value {g} is outside [0, 1]");
        }
        problem.gamma = g;
    }
    Ok(problem)
}

/// ln V̄ at θ₀ without recentering: the scale the colour bar is anchored to.
fn start_ln_vbar(problem: &Problem) -> f64 {
    let v: f64 = (0..problem.eval_phi.nrows())
        .map(|e| {
            let dot: f64 = (0..problem.k())
                .map(|j| problem.eval_phi[(e, j)] * problem.theta0[j])
                .sum();
            problem.eval_weights[e] * dot.abs()
        })
        .sum();
    v.max(f64::MIN_POSITIVE).ln()
}

pub fn run(args: Args) -> Result<()> {
    // Validate everything before touching --out, so bad input leaves nothing behind.
    crate::io::check_out_dir(&args.out)?;
    let alpha = Axis::parse("--alpha", &args.alpha).map_err(anyhow::Error::msg)?;
    let beta = Axis::parse("--beta", &args.beta).map_err(anyhow::Error::msg)?;
    let settings = args.settings()?;
    let problem = load_problem(&args)?;
    let grid = Grid::new(&alpha, &beta);

    let bar = indicatif::ProgressBar::new(grid.len() as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} pixels, {per_sec}, eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_message(format!("phase-diagram {}", problem.name));
    let t0 = Instant::now();
    let prepared = Prepared::new(&problem);
    let result = grid.solve_prepared(&prepared, &settings, &|d| bar.set_position(d as u64));
    let solve_seconds = t0.elapsed().as_secs_f64();
    bar.finish_and_clear();

    let out = crate::io::create_out_dir(&args.out)?;
    let (nb, na) = (result.beta.len(), result.alpha.len());
    crate::io::write_atomic(
        &out.join("grid.npy"),
        &crate::io::npy_f64_2d(nb, na, &result.ln_vbar()),
    )?;
    crate::io::write_atomic(
        &out.join("rate.npy"),
        &crate::io::npy_f64_2d(nb, na, &result.rate()),
    )?;
    crate::io::write_json(&out.join("problem.json"), &problem.to_json())?;

    // The paper's named points, solved directly (whether or not they lie on the grid).
    let points: Vec<_> = crate::linear::points::PAPER_POINTS
        .iter()
        .map(|pt| {
            let (name, a, b) = (pt.name, pt.alpha, pt.beta);
            let p = prepared.solve(a, b, &settings);
            json!({"name": name, "alpha": a, "beta": b, "ln_vbar": p.ln_vbar, "rate": p.rate,
                   "raw_rate": p.raw_rate, "verdict": p.verdict, "floor": p.floor})
        })
        .collect();
    let summary = json!({
        "problem": problem.name,
        "features": problem.k(),
        "inert_features": result.inert_features,
        "rows": problem.rows.as_ref().map(|r| r.phi.nrows()),
        "alpha": result.alpha,
        "beta": result.beta,
        "iters": settings.iters,
        "eta": settings.eta,
        "gamma": problem.gamma,
        "method": settings.method,
        "solve_seconds": solve_seconds,
        "floor": result.floor(),
        "below_floor": result.below_floor(),
        "threads": rayon::current_num_threads(),
        "converging": result.count(Verdict::Converges),
        "diverging": result.count(Verdict::Diverges),
        "marginal": result.count(Verdict::Marginal),
        "marginal_tol": settings.marginal_tol,
        "points": points,
        "crossnorm_version": env!("CARGO_PKG_VERSION"),
    });
    crate::plot::heatmap::write_heatmaps(
        &out,
        &result,
        &crate::plot::heatmap::HeatmapLabels {
            title: &format!(
                "{} — ln V̄ after T = {} updates, η = {}",
                problem.name, settings.iters, settings.eta
            ),
            subtitle: &format!(
                "expected TD(0), features recentered by m = α E[φ] + β E[φ'];  γ = {}, k = {}, {}",
                problem.gamma,
                problem.k(),
                match settings.method {
                    Method::Power => "power",
                    Method::Iterate => "iterate",
                }
            ),
            vmax: Some(args.vmax.unwrap_or_else(|| start_ln_vbar(&problem) + 30.0)),
        },
    )?;
    // summary.json last: its presence marks a complete result.
    crate::io::write_json(&out.join("summary.json"), &summary)?;
    let inert = match result.inert_features {
        0 => String::new(),
        n => format!(" ({n} of {} features inert, dropped)", problem.k()),
    };
    eprintln!(
        "{}{inert}: {}×{} pixels in {:.2} s ({} threads): {} converge, {} diverge, {} marginal; floor ln V̄ = {:.1}; wrote {}",
        problem.name,
        nb,
        na,
        solve_seconds,
        rayon::current_num_threads(),
        result.count(Verdict::Converges),
        result.count(Verdict::Diverges),
        result.count(Verdict::Marginal),
        result.floor(),
        out.display()
    );
    Ok(())
}
