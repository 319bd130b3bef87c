//! `crossnorm bench train`: a real training run after the random phase (evaluations
//! only with `--eval-every`) — env steps per second and where the time goes (env stepping, buffer
//! sampling, gradient updates, the rest of the loop) — beside a peer run in the same
//! invocation: for the CrossQ presets (SAC with a batch-renormalized actor) sb3-contrib's
//! CrossQ (`benches/peers/sb3_crossq.py`) with the preset's widths, batch, learning
//! rate, Adam betas, policy delay and renormalization start; for every other preset the
//! Stable-Baselines3 TD3 peer `benches/peers/sb3_td3.py` at the same network sizes, batch
//! and learning rate.
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args as ClapArgs;

use crate::rl::presets::{self, ActorNorm, Algo, Config};
use crate::rl::train::{self, RunConfig, TrainOptions};

#[derive(ClapArgs, Debug, Clone)]
pub struct TrainArgs {
    /// The preset to train (see `crossnorm presets`).
    #[arg(long, default_value = "td3")]
    pub preset: String,
    /// A gymnasium id (needs the `python` feature) or PointMass-v0.
    #[arg(long, default_value = "Walker2d-v5")]
    pub env: String,
    /// Timed training steps (one gradient update each), after the random phase.
    #[arg(long, default_value_t = 5000)]
    pub steps: usize,
    /// Uniformly random steps first (untimed, as the peer's `learning_starts`).
    #[arg(long, default_value_t = 1000)]
    pub start_steps: usize,
    /// Hidden widths of actor and critics (default: the preset's).
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Minibatch size (default: the preset's).
    #[arg(long)]
    pub batch_size: Option<usize>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Evaluate (the preset's episodes, 10 in Table 1's presets) every N steps and
    /// report the evaluations' share of the time; default: no evaluation. With
    /// `--steps 5000 --eval-every 5000` the share is a training run's (Table 1: every 5000
    /// steps); HalfCheetah-v5, whose episodes never end early, gives the largest.
    #[arg(long)]
    pub eval_every: Option<usize>,
    /// Python with stable-baselines3 and gymnasium[mujoco] for the peer (default:
    /// $CROSSNORM_PEER_PYTHON, else python3); `none` skips it.
    #[arg(long)]
    pub python: Option<String>,
    /// Folder of the peer scripts.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/peers"))]
    pub peer_dir: PathBuf,
}

pub fn run(a: TrainArgs) -> Result<()> {
    if a.steps == 0 {
        bail!("--steps: value 0 is invalid, expected a positive integer");
    }
    let mut config = presets::preset(&a.preset)?;
    if let Some(h) = &a.hidden {
        config.actor_hidden = h.clone();
        config.critic_hidden = h.clone();
    }
    if let Some(b) = a.batch_size {
        config.batch_size = b;
    }
    config.start_steps = Some(a.start_steps);
    if let Some(every) = a.eval_every {
        if every == 0 {
            bail!("--eval-every: value 0 is invalid, expected a positive integer");
        }
        config.eval_every = every;
    }
    config.validate()?;
    let total = a.start_steps + a.steps;
    let run = RunConfig {
        env: a.env.clone(),
        seed: a.seed,
        steps: total,
        start_steps: a.start_steps,
        // No checkpoint within the run; one log row at the end.
        checkpoint_every: usize::MAX,
        log_every: total,
        save_buffer: false,
        config: config.clone(),
    };
    let dir = tempfile::tempdir()?;
    let options = TrainOptions {
        progress: false,
        skip_evaluation: a.eval_every.is_none(),
    };
    let outcome = train::start(run, &dir.path().join("run"), &options)?;
    let t = outcome.timings;
    let rate = t.steps as f64 / t.total;
    let pct = |v: f64| 100.0 * v / t.total;
    let (actor, critic) = (
        super::peer::widths(&config.actor_hidden),
        super::peer::widths(&config.critic_hidden),
    );
    let hidden = if actor == critic {
        critic
    } else {
        format!("actor {actor} critic {critic}")
    };
    let threads = rayon::current_num_threads();
    println!(
        "bench train: {} on {}, hidden {hidden}, batch {}, {} random steps then {} training steps, {threads} thread(s)",
        a.preset, a.env, config.batch_size, a.start_steps, t.steps
    );
    println!(
        "crossnorm {:<10} {rate:8.1} env steps/s  (env {:.1}% (of which the policy's action {:.1}%), sampling {:.1}%, updates {:.1}%, rest {:.1}%; outside the update {:.1}%)",
        a.preset,
        pct(t.env),
        pct(t.policy),
        pct(t.sample),
        pct(t.update),
        pct(t.rest()),
        pct(t.total - t.update)
    );
    if a.eval_every.is_some() {
        println!(
            "crossnorm {:<10} evaluations ({} episodes every {} steps): {:.1}% of the time",
            a.preset,
            config.eval_episodes,
            config.eval_every,
            pct(t.eval)
        );
    }
    let python = super::peer::peer_python(&a.python);
    if python != "none" {
        let (script, label, args) = peer(&a, &config, threads);
        let peer = super::peer::run_peer(
            &python,
            &a.peer_dir.join(script),
            &args,
            "env_steps_per_second",
        )?;
        println!("peer {script} ({label}, {threads} thread(s)) {peer:8.1} env steps/s");
        println!("ratio (crossnorm / peer): {:.2}x", rate / peer);
    }
    Ok(())
}

/// The peer script of `config`, its label and its arguments: sb3-contrib's CrossQ for a
/// CrossQ preset (SAC with a batch-renormalized actor), else Stable-Baselines3's TD3.
fn peer(
    a: &TrainArgs,
    config: &Config,
    threads: usize,
) -> (&'static str, &'static str, Vec<String>) {
    let mut args: Vec<String> = vec![
        "--env".into(),
        a.env.clone(),
        "--steps".into(),
        a.steps.to_string(),
        "--start".into(),
        a.start_steps.to_string(),
        "--batch-size".into(),
        config.batch_size.to_string(),
        "--lr".into(),
        config.actor_lr.to_string(),
        "--threads".into(),
        threads.to_string(),
        "--seed".into(),
        a.seed.to_string(),
    ];
    let widths = super::peer::widths;
    if config.algo == Algo::Sac && config.actor_norm == ActorNorm::BatchRenorm {
        args.extend([
            "--actor-hidden".into(),
            widths(&config.actor_hidden),
            "--critic-hidden".into(),
            widths(&config.critic_hidden),
            "--beta1".into(),
            config.adam_beta1.to_string(),
            "--beta2".into(),
            config.adam_beta2.to_string(),
            "--policy-delay".into(),
            config.policy_delay.to_string(),
            "--renorm-start".into(),
            config.renorm_start.to_string(),
        ]);
        ("sb3_crossq.py", "sb3-contrib CrossQ", args)
    } else {
        args.extend(["--hidden".into(), widths(&config.critic_hidden)]);
        ("sb3_td3.py", "Stable-Baselines3 TD3", args)
    }
}
