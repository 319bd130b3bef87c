//! `crossnorm sampled`: minibatch TD(0) with estimated recentering over an (α, β) grid,
//! S seeds per pixel, beside the expected update's verdict (docs/method.md, "Sampled TD").
use std::path::PathBuf;

use anyhow::Result;
use clap::Args as ClapArgs;

use crate::cli::phase_diagram::ProblemArgs;
use crate::linear::sampled::{Recenter, Renorm, SampledSettings, Sampler};
use crate::linear::{Axis, Scale};
use crate::run::sampled::{execute, SampledGridSettings};

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    #[command(flatten)]
    pub source: ProblemArgs,
    /// α range LO:HI:COUNT.
    #[arg(long, default_value = crate::run::sampled::DEFAULT_AXIS, allow_hyphen_values = true)]
    pub alpha: String,
    /// β range LO:HI:COUNT.
    #[arg(long, default_value = crate::run::sampled::DEFAULT_AXIS, allow_hyphen_values = true)]
    pub beta: String,
    /// Updates T per run.
    #[arg(long, default_value_t = crate::run::sampled::DEFAULT_ITERS)]
    pub iters: u64,
    /// Step size η.
    #[arg(long, default_value_t = crate::run::sampled::DEFAULT_ETA)]
    pub eta: f64,
    /// Rows per minibatch B (drawn i ~ d with replacement).
    #[arg(long, default_value_t = crate::run::sampled::DEFAULT_BATCH)]
    pub batch: u64,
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
    /// κ of `--recenter running`: m̄ ← (1 − κ) m̄ + κ m̂.
    #[arg(long, default_value_t = crate::run::sampled::DEFAULT_MOMENTUM)]
    pub momentum: f64,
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
    /// Also write trace.npy: the row counts of every minibatch of run (pixel P, seed S)
    /// as a [T × rows] (stats-batch: 2T × rows, minibatch then statistics batch) array,
    /// for a replay outside crossnorm.
    #[arg(long, value_name = "P/S")]
    pub trace: Option<String>,
    /// Output directory (created if absent).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
}

impl Args {
    pub fn settings(&self) -> Result<SampledGridSettings> {
        let alpha = Axis::parse("--alpha", &self.alpha).map_err(anyhow::Error::msg)?;
        let beta = Axis::parse("--beta", &self.beta).map_err(anyhow::Error::msg)?;
        let s = SampledGridSettings {
            alpha: alpha.values(),
            beta: beta.values(),
            run: SampledSettings {
                eta: self.eta,
                iters: self.iters,
                batch: self.batch,
                recenter: Recenter::parse(&self.recenter, self.momentum)
                    .map_err(anyhow::Error::msg)?,
                threshold: self.threshold,
                scale: self.scale,
                norm_eps: self.norm_eps,
                renorm: Renorm {
                    r_max: self.r_max,
                    d_max: self.d_max,
                },
            },
            seeds: self.seeds,
            seed: self.run_seed,
        };
        s.validate()?;
        Ok(s)
    }
}

fn parse_trace(s: &str, pixels: usize, seeds: u64) -> Result<(usize, u64)> {
    let bad = || {
        anyhow::anyhow!("--trace {s:?}: expected P/S with pixel P < {pixels} and seed S < {seeds}")
    };
    let (p, q) = s.split_once('/').ok_or_else(bad)?;
    let (p, q): (usize, u64) = (
        p.trim().parse().map_err(|_| bad())?,
        q.trim().parse().map_err(|_| bad())?,
    );
    if p >= pixels || q >= seeds {
        return Err(bad());
    }
    Ok((p, q))
}

pub fn run(args: Args) -> Result<()> {
    let out = args.out.clone().expect("--out is required");
    crate::io::check_out_dir(&out)?;
    let settings = args.settings()?;
    let problem = args.source.spec()?.build()?;
    Sampler::new(&problem).map_err(|e| anyhow::anyhow!("{}: {e}", args.source.problem))?;
    let pixels = settings.alpha.len() * settings.beta.len();
    let trace = args
        .trace
        .as_deref()
        .map(|t| parse_trace(t, pixels, settings.seeds))
        .transpose()?;
    let output = execute(&problem, &settings, &|_| {})?;
    output.write(&out)?;
    if let Some((p, s)) = trace {
        let sampler = Sampler::new(&problem).map_err(anyhow::Error::msg)?;
        let na = settings.alpha.len();
        let ab = (settings.alpha[p % na], settings.beta[p / na]);
        let mut counts = Vec::new();
        let stream = crate::linear::sampled::stream_seed(settings.seed, p as u64, s);
        sampler.run(ab, &settings.run, stream, Some(&mut counts));
        let n = problem.rows.as_ref().map_or(1, |r| r.phi.nrows());
        let data: Vec<f64> = counts.iter().map(|&c| c as f64).collect();
        crate::io::write_atomic(
            &out.join("trace.npy"),
            &crate::io::npy_f64_2d(data.len() / n, n, &data),
        )?;
    }
    let s = &output.summary;
    println!(
        "{}: {}×{} pixels × {} seeds in {:.2} s: {} pixels diverge on most seeds, {} by the expected update, {} agree; wrote {}",
        problem.name,
        settings.alpha.len(),
        settings.beta.len(),
        settings.seeds,
        s["seconds"].as_f64().unwrap_or(0.0),
        s["sampled_diverging_pixels"],
        s["expected_diverging_pixels"],
        s["agree"],
        out.display()
    );
    Ok(())
}
