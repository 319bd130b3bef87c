//! `crossnorm sampled`: minibatch TD(0) with estimated recentering over an (α, β) grid,
//! S seeds per pixel, beside the expected update's verdict (docs/method.md, "Sampled TD").
use std::path::PathBuf;

use anyhow::Result;
use clap::Args as ClapArgs;

use crate::cli::phase_diagram::ParamArg;
use crate::cli::phase_diagram::ProblemArgs;
use crate::linear::sampled::{Recenter, Renorm, SampledSettings, Sampler};
use crate::linear::Scale;
use crate::run::sampled::{execute_mdp, SampledGridSettings};

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    #[command(flatten)]
    pub source: ProblemArgs,
    /// α: a range LO:HI:COUNT or one value [default: -1:2:31, or 0 when two other
    /// parameters are the axes].
    #[arg(long, allow_hyphen_values = true)]
    pub alpha: Option<String>,
    /// β: a range LO:HI:COUNT or one value [default: -1:2:31, or 0 when two other
    /// parameters are the axes].
    #[arg(long, allow_hyphen_values = true)]
    pub beta: Option<String>,
    /// Updates T per run.
    #[arg(long, default_value_t = crate::run::sampled::DEFAULT_ITERS)]
    pub iters: u64,
    /// Step size η, or a range (LO:HI:COUNT, log:LO:HI:COUNT) as an axis.
    #[arg(long, default_value = "0.001", allow_hyphen_values = true)]
    pub eta: String,
    /// Discount γ (default: the problem's own), or a range as an axis.
    #[arg(long, allow_hyphen_values = true)]
    pub gamma: Option<String>,
    /// Rows per minibatch B (drawn i ~ d with replacement), or a range of whole numbers
    /// as an axis (log:16:2048:8 gives 16, 32, …, 2048).
    #[arg(long, default_value = "256", allow_hyphen_values = true)]
    pub batch: String,
    /// Seeds (runs) per pixel S.
    #[arg(long, default_value_t = crate::run::sampled::DEFAULT_SEEDS)]
    pub seeds: u64,
    /// The root seed of the sampling (`--seed` is random-baird's features): run (pixel
    /// p, seed s) draws from its own stream of (run seed, p, s).
    #[arg(long, default_value_t = 0)]
    pub run_seed: u64,
    /// How m is estimated: exact, batch (this minibatch's means: CrossNorm), running
    /// (a running average of them: CrossRenorm) or stats-batch:N (a separate batch of N
    /// rows).
    #[arg(long, default_value = crate::run::sampled::DEFAULT_RECENTER)]
    pub recenter: String,
    /// κ of `--recenter running`: m̄ ← (1 − κ) m̄ + κ m̂; or a range as an axis.
    #[arg(long, default_value = "0.01", allow_hyphen_values = true)]
    pub momentum: String,
    /// none, or joint-std: divide the recentered features by the joint batch's standard
    /// deviation, as the CrossNorm layer does (exact: the expected one; batch,
    /// stats-batch: the batch's own; running: CrossRenorm's r/d against running averages).
    #[arg(long, value_enum, default_value_t = Scale::None)]
    pub scale: Scale,
    /// eps of joint-std: (x − m̂)/sqrt(σ̂² + eps).
    #[arg(long, default_value_t = crate::linear::transform::DEFAULT_EPS, allow_hyphen_values = true)]
    pub norm_eps: f64,
    /// r_max of running with joint-std: r is clipped to [1/r_max, r_max] (inf: no clipping).
    #[arg(long, default_value_t = Renorm::default().r_max, allow_hyphen_values = true)]
    pub r_max: f64,
    /// d_max of running with joint-std: d is clipped to [−d_max, d_max] (inf: no clipping).
    #[arg(long, default_value_t = Renorm::default().d_max, allow_hyphen_values = true)]
    pub d_max: f64,
    /// A run diverges if ln V̄ ends more than this above ln V̄(θ₀) (or θ overflows).
    #[arg(long, default_value_t = crate::run::sampled::DEFAULT_THRESHOLD)]
    pub threshold: f64,
    /// Draw full transitions (s ~ d, a ~ μ, s′ ~ P, per-decision ρ = π/μ; state-action
    /// features: (s, a) ~ dμ, s′ ~ P, a′ ~ π) instead of rows with their expected next
    /// features: MDP problems (Baird, random-baird, MDP files) with a behaviour policy.
    #[arg(long)]
    pub transitions: bool,
    /// Also write trace.npy: the row counts of every minibatch of run (pixel P, seed S)
    /// as a [T × rows] (stats-batch: 2T × rows, minibatch then statistics batch) array
    /// (with --transitions each draw's (s, a, s′[, a′]), [T·B (+ T·N), 3 or 4]), for a
    /// replay outside crossnorm.
    #[arg(long, value_name = "P/S")]
    pub trace: Option<String>,
    /// Output directory (created if absent).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
}

impl Args {
    pub fn settings(&self) -> Result<SampledGridSettings> {
        use crate::run::sampled::{whole_rows, GridSpec, ParamValue, SampledParam as P};
        let arg = |p: P, s: Option<&str>| -> Result<Option<ParamValue>> {
            Ok(match s.map(|s| ParamArg::parse(p.flag(), s)).transpose()? {
                None => None,
                Some(ParamArg::Value(v)) => Some(ParamValue::Value(v)),
                Some(ParamArg::Range(v, log)) => Some(ParamValue::Range(v, log)),
            })
        };
        let given = [
            (P::Alpha, arg(P::Alpha, self.alpha.as_deref())?),
            (P::Beta, arg(P::Beta, self.beta.as_deref())?),
            (P::Eta, arg(P::Eta, Some(&self.eta))?),
            (P::Gamma, arg(P::Gamma, self.gamma.as_deref())?),
            (P::Batch, arg(P::Batch, Some(&self.batch))?),
            (P::Momentum, arg(P::Momentum, Some(&self.momentum))?),
        ];
        let grid = GridSpec::from_given(&given)?;
        let value = |p: P| grid.value(p).expect("the flag has a default");
        let s = SampledGridSettings {
            alpha: grid.alpha.clone(),
            beta: grid.beta.clone(),
            run: SampledSettings {
                eta: value(P::Eta),
                iters: self.iters,
                batch: whole_rows("--batch", value(P::Batch))?,
                recenter: Recenter::parse(&self.recenter, value(P::Momentum))
                    .map_err(anyhow::Error::msg)?,
                threshold: self.threshold,
                scale: self.scale,
                norm_eps: self.norm_eps,
                renorm: Renorm {
                    r_max: self.r_max,
                    d_max: self.d_max,
                },
                gamma: grid.value(P::Gamma),
                transitions: self.transitions,
            },
            seeds: self.seeds,
            seed: self.run_seed,
            axes: grid.axes,
            trace: self
                .trace
                .as_deref()
                .map(crate::run::sampled::TraceRun::parse)
                .transpose()?,
        };
        s.validate()?;
        Ok(s)
    }
}

pub fn run(args: Args) -> Result<()> {
    let out = args.out.clone().expect("--out is required");
    crate::io::check_out_dir(&out)?;
    let settings = args.settings()?;
    let spec = args.source.spec()?;
    let problem = spec.build()?;
    Sampler::new(&problem).map_err(|e| anyhow::anyhow!("{}: {e}", args.source.problem))?;
    let mdp = if settings.run.transitions {
        spec.mdp()?
    } else {
        None
    };
    let output = execute_mdp(&problem, mdp.as_ref(), &settings, &|_| {})?;
    output.write(&out)?;
    let s = &output.summary;
    println!(
        "{}: {}×{} pixels × {} seeds in {:.2} s: {} pixels diverge on most seeds, {} by the expected update, {} agree; wrote {}",
        problem.name,
        output.alpha.len(),
        output.beta.len(),
        settings.seeds,
        s["seconds"].as_f64().unwrap_or(0.0),
        s["sampled_diverging_pixels"],
        s["expected_diverging_pixels"],
        s["agree"],
        out.display()
    );
    Ok(())
}
