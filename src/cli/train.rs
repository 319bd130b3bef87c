//! `crossnorm train`: one training run (see [`crate::rl::train`] for the protocol and
//! the files of a run directory).
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args as ClapArgs;

use crate::rl::presets::{self, ActorNorm, Algo, Config, CriticNorm, LogStd, OptimizerKind};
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
    /// Adam's β₁ for actor and critic.
    #[arg(long)]
    pub adam_beta1: Option<f64>,
    /// Adam's β₂ for actor and critic.
    #[arg(long)]
    pub adam_beta2: Option<f64>,
    /// Normalization of the actor (SAC only): none or batchrenorm.
    #[arg(long, value_enum)]
    pub actor_norm: Option<ActorNorm>,
    /// SAC's log-std bounds: tanh (CleanRL, −5..2) or clip (SB3 and CrossQ, −20..2).
    #[arg(long, value_enum)]
    pub sac_log_std: Option<LogStd>,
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
            adam_beta1,
            adam_beta2,
            actor_norm,
            sac_log_std,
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
    /// Total env steps (with --resume: may extend the run).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Root seed of everything [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Checkpoint at the first episode end after every N steps [default: 10000].
    #[arg(long)]
    pub checkpoint_every: Option<usize>,
    /// Training-log row every N steps [default: 1000].
    #[arg(long)]
    pub log_every: Option<usize>,
    /// Write the replay buffer as .npy arrays to OUT/buffer at the end.
    #[arg(long)]
    pub save_buffer: bool,
    /// Continue the run in DIR from its checkpoint (the run's settings come from it; a
    /// setting given that differs from the checkpoint's is refused; --steps may extend).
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
    crate::signal::install();
    let options = TrainOptions {
        progress: !args.quiet,
        ..TrainOptions::default()
    };
    if let Some(dir) = &args.resume {
        let outcome = train::resume(
            dir,
            args.steps,
            |run| same_settings(&args, run, dir),
            &options,
        )?;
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
    let checkpoint_every = args.checkpoint_every.unwrap_or(10_000);
    let log_every = args.log_every.unwrap_or(1000);
    if checkpoint_every == 0 || log_every == 0 {
        bail!("--checkpoint-every and --log-every: expected positive integers");
    }
    // Per-env values first (Humanoid's learning rate), so that explicit flags win.
    let config = args.overrides.apply(presets::resolve(preset, env)?);
    config.validate()?;
    let run = RunConfig {
        env: env.clone(),
        seed: args.seed.unwrap_or(0),
        steps,
        start_steps: config.start_steps_for(env),
        checkpoint_every,
        log_every,
        save_buffer: args.save_buffer,
        config,
    };
    let outcome = train::start(run, out, &options)?;
    report(&outcome, out);
    Ok(())
}

/// `--resume`: every setting given on the command line must equal the checkpoint's
/// (`run`), since a resumed run keeps the settings it started with. Only `--steps`
/// (extending the run), `--quiet` and the global `--threads` (which changes no result)
/// may differ.
fn same_settings(args: &Args, run: &RunConfig, dir: &std::path::Path) -> Result<()> {
    let refuse = |flag: &str, given: String, saved: String| -> Result<()> {
        bail!(
            "--resume {}: {flag} {given} differs from the checkpoint's {saved}; a resumed run \
             keeps its settings (omit {flag}, or start a new run with another --out)",
            dir.display()
        )
    };
    if let Some(p) = &args.preset {
        if *p != run.config.preset {
            bail!(
                "--resume {}: the checkpoint is from preset `{}`, not `{p}`; resume without \
                 --preset or use another --out",
                dir.display(),
                run.config.preset
            );
        }
    }
    if let Some(env) = &args.env {
        if *env != run.env {
            refuse("--env", env.clone(), run.env.clone())?;
        }
    }
    let given = [
        (
            "--seed",
            args.seed.map(|v| v.to_string()),
            run.seed.to_string(),
        ),
        (
            "--checkpoint-every",
            args.checkpoint_every.map(|v| v.to_string()),
            run.checkpoint_every.to_string(),
        ),
        (
            "--log-every",
            args.log_every.map(|v| v.to_string()),
            run.log_every.to_string(),
        ),
        (
            "--save-buffer",
            args.save_buffer.then(|| "true".to_string()),
            run.save_buffer.to_string(),
        ),
        (
            "--start-steps",
            args.overrides.start_steps.map(|v| v.to_string()),
            run.start_steps.to_string(),
        ),
    ];
    for (flag, given, saved) in given {
        if let Some(given) = given.filter(|g| *g != saved) {
            refuse(flag, given, saved)?;
        }
    }
    // The preset overrides: applied to the checkpoint's settings, any field that changes
    // was given with another value (start_steps is compared resolved, above).
    let mut applied = args.overrides.apply(run.config.clone());
    applied.start_steps = run.config.start_steps;
    if applied != run.config {
        let a = serde_json::to_value(&applied)?;
        let b = serde_json::to_value(&run.config)?;
        if let (Some(a), Some(b)) = (a.as_object(), b.as_object()) {
            if let Some((field, value)) = a.iter().find(|(k, v)| b.get(k.as_str()) != Some(*v)) {
                let flag = format!("--{}", field.replace('_', "-"));
                refuse(&flag, shown(value), shown(&b[field]))?;
            }
        }
    }
    Ok(())
}

/// A setting's JSON value as it would be typed: strings bare, lists comma-separated.
fn shown(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Array(xs) => xs.iter().map(shown).collect::<Vec<_>>().join(","),
        serde_json::Value::Null => "none".into(),
        v => v.to_string(),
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
