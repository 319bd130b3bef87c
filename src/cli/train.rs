//! `crossnorm train`: one training run (see [`crate::rl::train`] for the protocol and
//! the files of a run directory).
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args as ClapArgs;

use crate::rl::presets::{self, Algo, Config, CriticNorm, OptimizerKind};
use crate::rl::train::{self, RunConfig, TrainOptions};

/// Preset overrides: every field of a preset can be replaced from the command line.
#[derive(ClapArgs, Debug, Clone, Default)]
pub struct Overrides {
    #[arg(long, value_enum)]
    pub algo: Option<Algo>,
    /// Actor hidden widths, comma-separated (e.g. 256,256).
    #[arg(long, value_delimiter = ',')]
    pub actor_hidden: Option<Vec<usize>>,
    /// Critic hidden widths, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub critic_hidden: Option<Vec<usize>>,
    #[arg(long)]
    pub actor_lr: Option<f64>,
    #[arg(long)]
    pub critic_lr: Option<f64>,
    #[arg(long, value_enum)]
    pub optimizer: Option<OptimizerKind>,
    #[arg(long)]
    pub batch_size: Option<usize>,
    #[arg(long)]
    pub gamma: Option<f64>,
    #[arg(long)]
    pub tau: Option<f64>,
    /// true / false.
    #[arg(long)]
    pub target_networks: Option<bool>,
    #[arg(long, value_enum)]
    pub critic_norm: Option<CriticNorm>,
    #[arg(long)]
    pub cross_alpha: Option<f64>,
    /// CrossNorm statistics from a pass over this many transitions (0: off).
    #[arg(long)]
    pub stats_batch: Option<usize>,
    /// With --stats-batch: the gradient flows through those statistics (the training
    /// rows' loss inside one train-mode pass over the statistics batch) instead of
    /// holding them as constants (false, every preset).
    #[arg(long)]
    pub stats_grad: Option<bool>,
    #[arg(long)]
    pub norm_eps: Option<f64>,
    #[arg(long)]
    pub norm_momentum: Option<f64>,
    #[arg(long)]
    pub renorm_start: Option<u64>,
    #[arg(long)]
    pub renorm_r_max: Option<f64>,
    #[arg(long)]
    pub renorm_d_max: Option<f64>,
    #[arg(long)]
    pub exploration_noise: Option<f64>,
    #[arg(long)]
    pub policy_noise: Option<f64>,
    #[arg(long)]
    pub noise_clip: Option<f64>,
    #[arg(long)]
    pub policy_delay: Option<usize>,
    #[arg(long)]
    pub sac_init_alpha: Option<f64>,
    #[arg(long)]
    pub sac_alpha_lr: Option<f64>,
    #[arg(long)]
    pub sac_autotune: Option<bool>,
    /// Random-action steps before training (default: 10000 for HalfCheetah/Ant, else 1000).
    #[arg(long)]
    pub start_steps: Option<usize>,
    /// Evaluate every N env steps.
    #[arg(long)]
    pub eval_every: Option<usize>,
    /// Episodes per evaluation.
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    #[arg(long)]
    pub buffer_capacity: Option<usize>,
}

impl Overrides {
    /// `base` with every given override applied.
    pub fn apply(&self, mut c: Config) -> Config {
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = &self.$f { c.$f = v.clone(); } )* };
        }
        set!(
            algo,
            actor_hidden,
            critic_hidden,
            actor_lr,
            critic_lr,
            optimizer,
            batch_size,
            gamma,
            tau,
            target_networks,
            critic_norm,
            cross_alpha,
            norm_eps,
            norm_momentum,
            renorm_start,
            renorm_r_max,
            renorm_d_max,
            exploration_noise,
            policy_noise,
            noise_clip,
            policy_delay,
            sac_init_alpha,
            sac_alpha_lr,
            sac_autotune,
            eval_every,
            eval_episodes,
            buffer_capacity,
            stats_grad
        );
        if let Some(m) = self.stats_batch {
            c.stats_batch = (m > 0).then_some(m);
        }
        if let Some(s) = self.start_steps {
            c.start_steps = Some(s);
        }
        c
    }
}

#[derive(ClapArgs, Debug, Clone)]
#[command(args_override_self = true)]
pub struct Args {
    /// Preset (see `crossnorm presets`); with --resume, must match the checkpoint's.
    #[arg(long)]
    pub preset: Option<String>,
    /// Environment id: a gymnasium id (needs `--features python`) or PointMass-v0.
    #[arg(long)]
    pub env: Option<String>,
    /// Total env steps.
    #[arg(long)]
    pub steps: Option<usize>,
    /// Root seed of everything.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Checkpoint at the first episode end after every N steps.
    #[arg(long, default_value_t = 10_000)]
    pub checkpoint_every: usize,
    /// Training-log row every N steps.
    #[arg(long, default_value_t = 1000)]
    pub log_every: usize,
    /// Write the replay buffer as .npy arrays to OUT/buffer at the end.
    #[arg(long)]
    pub save_buffer: bool,
    /// Continue the run in DIR from its checkpoint (the run's settings come from it).
    #[arg(long, value_name = "DIR", conflicts_with = "out")]
    pub resume: Option<PathBuf>,
    /// Run directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub overrides: Overrides,
}

pub fn run(args: Args) -> Result<()> {
    // SIGTERM (preemption, a time limit): checkpoint at the next episode end and stop.
    crate::sweep::signal::install();
    let options = TrainOptions {
        progress: !args.quiet,
        ..TrainOptions::default()
    };
    if let Some(dir) = &args.resume {
        let expect = match &args.preset {
            Some(p) => Some(args.overrides.apply(presets::resolve(p, &run_env(dir)?)?)),
            None => None,
        };
        let outcome = train::resume(dir, args.steps, expect.as_ref(), &options)?;
        report(&outcome, dir);
        return Ok(());
    }
    let Some(preset) = &args.preset else {
        bail!("--preset is required (see `crossnorm presets`)")
    };
    let Some(env) = &args.env else {
        bail!("--env is required (e.g. Walker2d-v5, Hopper-v5, PointMass-v0)")
    };
    let Some(steps) = args.steps else {
        bail!("--steps is required")
    };
    let Some(out) = &args.out else {
        bail!("--out DIR is required")
    };
    if args.checkpoint_every == 0 || args.log_every == 0 {
        bail!("--checkpoint-every and --log-every: expected positive integers");
    }
    // Per-env values first (Humanoid's learning rate), so that explicit flags win.
    let config = args.overrides.apply(presets::resolve(preset, env)?);
    config.validate()?;
    let run = RunConfig {
        env: env.clone(),
        seed: args.seed,
        steps,
        start_steps: config.start_steps_for(env),
        checkpoint_every: args.checkpoint_every,
        log_every: args.log_every,
        save_buffer: args.save_buffer,
        config,
    };
    let outcome = train::start(run, out, &options)?;
    report(&outcome, out);
    Ok(())
}

/// The env of the run in `dir`, from its config.json (to resolve `--preset` for the
/// comparison with the checkpoint).
fn run_env(dir: &std::path::Path) -> Result<String> {
    let path = dir.join("config.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("{}: cannot read (is it a run directory?)", path.display()))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    match value["env"].as_str() {
        Some(env) => Ok(env.to_owned()),
        None => bail!("{}: field `env` missing or not a string", path.display()),
    }
}

fn report(outcome: &train::Outcome, dir: &std::path::Path) {
    if let Some((step, mean, std)) = outcome.evaluations.last() {
        println!(
            "{} steps; last evaluation at step {step}: {mean:.1} ± {std:.1}; results in {}",
            outcome.steps,
            dir.display()
        );
    }
}
