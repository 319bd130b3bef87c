//! A training run: Fujimoto's `main.py` loop with evaluations, a training log,
//! resumable checkpoints and an optional replay-buffer export.
//!
//! # Protocol
//!
//! * One root seed. Per purpose, a ChaCha8 stream of it: network init (stream 0),
//!   exploration noise and random start actions (1), minibatch sampling and the agents'
//!   own noise (2). Training episode k resets the env with seed
//!   [`episode_seed`]`(seed, k)` (so a resumed run meets the same start states without
//!   saving the simulator); evaluations run on a separate env whose first reset of
//!   every evaluation is seeded `seed + 100`.
//! * Step t (0-based): a uniform random action while t < start_steps, else the
//!   policy's with N(0, exploration_noise) (DDPG/TD3) or a policy sample (SAC); the
//!   transition is stored with `not_done = 0` only on true termination (time-limit
//!   truncation bootstraps); then, once t ≥ start_steps, one gradient update per env
//!   step (current TD3.py; the 2018 code trained at episode ends instead).
//! * Evaluation at step 0 and after every `eval_every` env steps: `eval_episodes`
//!   noise-free episodes, mean and std of the return → `evaluations.csv`.
//! * Checkpoints at the first episode end after every `checkpoint_every` steps (an
//!   episode boundary: no simulator state to save), atomically. Resuming restores
//!   everything and continues to the result of an uninterrupted run.
//!
//! # Run directory
//!
//! `config.json` (every resolved setting), `evaluations.csv` (`step,mean_return,std_return`),
//! `log.csv` (every `log_every` steps: `step,episodes,critic_loss,mean_q,actor_loss,alpha,updates_per_s,last_return`,
//! averages since the previous row), `checkpoint.bin`, and with `save_buffer` the
//! buffer as `buffer/{obs,action,reward,next_obs,not_done}.npy` + `buffer.json`.

use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::agent::{to_env_action, Agent};
use super::buffer::{Batch, ReplayBuffer};
use super::checkpoint;
use super::eval::evaluate;
use super::presets::{check_hidden, Config};
use crate::env::{make_env, Env};

/// Everything that defines a run (written to `config.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    pub env: String,
    pub seed: u64,
    /// Total env steps.
    pub steps: usize,
    /// Resolved from `config.start_steps` and the env.
    pub start_steps: usize,
    pub checkpoint_every: usize,
    pub log_every: usize,
    pub save_buffer: bool,
    pub config: Config,
}

/// Everything that changes during a run, except the buffer (the checkpoint header).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState {
    pub run: RunConfig,
    pub agent: Agent,
    /// Env steps done.
    pub step: usize,
    /// Training episodes finished.
    pub episode: u64,
    pub last_return: Option<f64>,
    /// ChaCha8 word positions of the exploration and sampling streams (as strings:
    /// u128).
    explore_pos: String,
    sample_pos: String,
    pub evaluations: Vec<(usize, f64, f64)>,
    /// The sums of the log row in progress, so that the row spanning a resume is the
    /// uninterrupted run's.
    log: LogWindow,
}

/// The sums of one log row so far (the updates since the previous row), as a
/// checkpoint keeps them: floats as their IEEE bits, so that they come back exactly
/// (and a NaN survives JSON).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct LogWindow {
    updates: u64,
    critic_loss: u64,
    mean_q: u64,
    actor_updates: u64,
    actor_loss: u64,
    alpha: Option<u64>,
}

const STREAM_INIT: u64 = 0;
const STREAM_EXPLORE: u64 = 1;
const STREAM_SAMPLE: u64 = 2;

/// The ChaCha8 stream `stream` of `seed`.
pub fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// The reset seed of training episode `episode` (SplitMix64 of seed and index).
pub fn episode_seed(seed: u64, episode: u64) -> u64 {
    let mut z = seed ^ episode.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) & 0x7FFF_FFFF // gymnasium seeds are non-negative; keep them small
}

/// Seed of the evaluation env (Fujimoto: seed + 100).
pub fn eval_seed(seed: u64) -> u64 {
    seed + 100
}

/// What a caller sees of a finished (or stopped) run.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub evaluations: Vec<(usize, f64, f64)>,
    pub steps: usize,
    /// Where the time of the training steps (after the random phase) went.
    pub timings: Timings,
}

/// Wall-clock seconds of the training steps (those after the random phase) of a run, by
/// part: `total` from the first training step to the end of the loop; `env` the action
/// choice and the env step, of which `policy` is the action choice (the actor's forward
/// on one observation and the exploration noise); `sample` the minibatch draw; `update`
/// the gradient updates; `eval` the evaluations. The rest (`total` minus the parts) is
/// the loop's own work: storing transitions, logs, checkpoints.
#[derive(Clone, Copy, Debug, Default)]
pub struct Timings {
    pub steps: usize,
    pub total: f64,
    pub env: f64,
    pub policy: f64,
    pub sample: f64,
    pub update: f64,
    pub eval: f64,
}

impl Timings {
    /// `total` minus the timed parts.
    pub fn rest(&self) -> f64 {
        (self.total - self.env - self.sample - self.update - self.eval).max(0.0)
    }
}

/// Options of [`start`] and [`resume`] beyond the run's definition.
#[derive(Default)]
pub struct TrainOptions {
    /// Show a progress bar on stderr (hidden when stderr is not a terminal).
    pub progress: bool,
    /// No evaluations (`evaluations.csv` stays empty): for `bench train`.
    pub skip_evaluation: bool,
}

fn write_evaluations(dir: &Path, evals: &[(usize, f64, f64)]) -> Result<()> {
    let text = super::evaluations::format(evals);
    crate::io::write_atomic(&dir.join(super::evaluations::FILE), text.as_bytes())
}

/// Evaluates the agent at `state.step` ([`evaluate`] on the evaluation env, reset with
/// [`eval_seed`]), appends the row to `state.evaluations` and rewrites `evaluations.csv`.
fn record_evaluation(
    state: &mut TrainState,
    eval_env: &mut dyn Env,
    episodes: usize,
    out: &Path,
) -> Result<()> {
    let (mean, std) = evaluate(&state.agent, eval_env, eval_seed(state.run.seed), episodes)?;
    state.evaluations.push((state.step, mean, std));
    write_evaluations(out, &state.evaluations)
}

const LOG_HEADER: &str =
    "step,episodes,critic_loss,mean_q,actor_loss,alpha,updates_per_s,last_return\n";

/// Keeps the header and the rows of `log.csv` with step ≤ `step` (on resume).
fn truncate_log(path: &Path, step: usize) -> Result<()> {
    let text = fs::read_to_string(path).unwrap_or_default();
    let mut out = String::from(LOG_HEADER);
    for line in text.lines().skip(1) {
        if line
            .split(',')
            .next()
            .and_then(|s| s.parse::<usize>().ok())
            .is_some_and(|s| s <= step)
        {
            out.push_str(line);
            out.push('\n');
        }
    }
    crate::io::write_atomic(path, out.as_bytes())
}

/// Running averages for one log row.
#[derive(Default)]
struct LogAcc {
    updates: u64,
    critic_loss: f64,
    mean_q: f64,
    actor_updates: u64,
    actor_loss: f64,
    alpha: Option<f64>,
    since: Option<Instant>,
}

impl LogAcc {
    /// The sums of a checkpoint's row in progress (the clock starts again).
    fn restore(w: &LogWindow) -> Self {
        Self {
            updates: w.updates,
            critic_loss: f64::from_bits(w.critic_loss),
            mean_q: f64::from_bits(w.mean_q),
            actor_updates: w.actor_updates,
            actor_loss: f64::from_bits(w.actor_loss),
            alpha: w.alpha.map(f64::from_bits),
            since: None,
        }
    }

    /// The sums, for a checkpoint.
    fn window(&self) -> LogWindow {
        LogWindow {
            updates: self.updates,
            critic_loss: self.critic_loss.to_bits(),
            mean_q: self.mean_q.to_bits(),
            actor_updates: self.actor_updates,
            actor_loss: self.actor_loss.to_bits(),
            alpha: self.alpha.map(f64::to_bits),
        }
    }
}

/// Files whose presence marks `dir` as holding a run (of this build or another):
/// a new run is never started over them.
pub const RUN_FILES: [&str; 5] = [
    checkpoint::FILE,
    "config.json",
    "evaluations.csv",
    "log.csv",
    "finished",
];

/// Starts a new run in `out` (created; must not hold a run already: none of
/// [`RUN_FILES`]).
pub fn start(run: RunConfig, out: &Path, options: &TrainOptions) -> Result<Outcome> {
    run.config.validate()?;
    crate::io::check_out_dir(out)?;
    if let Some(found) = RUN_FILES.iter().find(|f| out.join(f).exists()) {
        bail!(
            "--out {}: already holds a run ({found}); use --resume {} if it has a checkpoint, or another --out",
            out.display(),
            out.display()
        );
    }
    let env = make_env(&run.env, run.seed)?;
    let eval_env = make_env(&run.env, eval_seed(run.seed))?;
    let (obs_dim, action_dim) = (env.obs_dim(), env.action_dim());
    let cfg = &run.config;
    check_hidden("--actor-hidden", &cfg.actor_hidden, obs_dim, action_dim)?;
    check_hidden(
        "--critic-hidden",
        &cfg.critic_hidden,
        obs_dim + action_dim,
        1,
    )?;
    let bytes = ReplayBuffer::bytes_for(obs_dim, action_dim, cfg.buffer_capacity);
    if bytes > crate::limits::MAX_BUFFER_BYTES {
        bail!(
            "--buffer-capacity: value {} makes a replay buffer of {bytes} bytes on {} (obs {obs_dim}, action {action_dim}), above the limit of {} bytes (docs/cli.md, Limits)",
            cfg.buffer_capacity,
            run.env,
            crate::limits::MAX_BUFFER_BYTES
        );
    }
    // Full capacity even for short runs, so that a resumed, extended run stores what an
    // uninterrupted one would (the reservation is not resident until filled). Reserved
    // before anything is written, so a refused reservation leaves no directory behind.
    let buffer = ReplayBuffer::try_new(obs_dim, action_dim, cfg.buffer_capacity)
        .with_context(|| format!("--buffer-capacity {}", cfg.buffer_capacity))?;
    let mut init = stream(run.seed, STREAM_INIT);
    let agent = Agent::new(&run.config, obs_dim, action_dim, &mut init);
    crate::io::create_out_dir(out)?;
    crate::io::remove_stale_temps(out);
    crate::io::write_json(&out.join("config.json"), &run)?;
    let state = TrainState {
        run,
        agent,
        step: 0,
        episode: 0,
        last_return: None,
        explore_pos: "0".into(),
        sample_pos: "0".into(),
        evaluations: Vec::new(),
        log: LogWindow::default(),
    };
    crate::io::write_atomic(&out.join("log.csv"), LOG_HEADER.as_bytes())?;
    run_loop(state, buffer, env, eval_env, out, options)
}

/// Resumes the run in `dir` from its checkpoint; `steps`, if given, replaces the total.
/// `check` sees the checkpoint's settings first (verified by its checksum) and may
/// refuse them: the caller's way to reject settings given that differ from the run's.
pub fn resume(
    dir: &Path,
    steps: Option<usize>,
    check: impl FnOnce(&RunConfig) -> Result<()>,
    options: &TrainOptions,
) -> Result<Outcome> {
    let (mut state, buffer): (TrainState, ReplayBuffer) = checkpoint::load(dir)?;
    check(&state.run)?;
    if let Some(steps) = steps {
        if steps < state.step {
            bail!(
                "--steps {steps}: the checkpoint is already at step {}; expected at least that",
                state.step
            );
        }
        state.run.steps = steps;
    }
    let env = make_env(&state.run.env, state.run.seed)?;
    let eval_env = make_env(&state.run.env, eval_seed(state.run.seed))?;
    if (env.obs_dim(), env.action_dim()) != (buffer.obs_dim(), buffer.action_dim()) {
        bail!(
            "--resume {}: checkpoint is for obs/action sizes {}/{}, env {} has {}/{}",
            dir.display(),
            buffer.obs_dim(),
            buffer.action_dim(),
            state.run.env,
            env.obs_dim(),
            env.action_dim()
        );
    }
    crate::io::remove_stale_temps(dir);
    crate::io::write_json(&dir.join("config.json"), &state.run)?;
    write_evaluations(dir, &state.evaluations)?;
    truncate_log(&dir.join("log.csv"), state.step)?;
    run_loop(state, buffer, env, eval_env, dir, options)
}

fn restore(seed: u64, which: u64, pos: &str) -> Result<ChaCha8Rng> {
    let mut rng = stream(seed, which);
    rng.set_word_pos(
        pos.parse::<u128>()
            .with_context(|| format!("checkpoint: bad RNG position `{pos}`"))?,
    );
    Ok(rng)
}

fn run_loop(
    mut state: TrainState,
    mut buffer: ReplayBuffer,
    mut env: Box<dyn Env>,
    mut eval_env: Box<dyn Env>,
    out: &Path,
    options: &TrainOptions,
) -> Result<Outcome> {
    let run = state.run.clone();
    let cfg = &run.config;
    let mut explore_rng = restore(run.seed, STREAM_EXPLORE, &state.explore_pos)?;
    let mut sample_rng = restore(run.seed, STREAM_SAMPLE, &state.sample_pos)?;
    let (obs_dim, action_dim) = (env.obs_dim(), env.action_dim());
    let (low, high) = (env.action_low().to_vec(), env.action_high().to_vec());
    let mut batch = Batch::new(cfg.batch_size, obs_dim, action_dim);
    let mut big = cfg.stats_batch.map(|m| Batch::new(m, obs_dim, action_dim));
    let log_path = out.join("log.csv");
    let mut log = LogAcc::restore(&state.log);
    let mut last_checkpoint = state.step;
    let mut timings = Timings::default();
    let mut loop_start: Option<Instant> = None;
    let evaluating = !options.skip_evaluation;

    if evaluating && state.step == 0 && state.evaluations.is_empty() {
        record_evaluation(&mut state, eval_env.as_mut(), cfg.eval_episodes, out)?;
    }

    let bar = options.progress.then(|| {
        let bar = indicatif::ProgressBar::new(run.steps as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} steps  {per_sec}  ETA {eta}  {msg}",
            )
            .expect("valid template"),
        );
        bar.set_position(state.step as u64);
        bar
    });

    let mut obs = env.reset(Some(episode_seed(run.seed, state.episode)))?;
    let mut episode_return = 0.0;
    let mut episode_steps = 0usize;
    while state.step < run.steps {
        let t = state.step;
        let training = t >= run.start_steps;
        if training {
            loop_start.get_or_insert_with(Instant::now);
            timings.steps += 1;
        }
        let clock = Instant::now();
        let action = if t < run.start_steps {
            (0..action_dim)
                .map(|_| explore_rng.random_range(-1.0f32..=1.0))
                .collect()
        } else {
            state
                .agent
                .explore(&obs, cfg.exploration_noise, &mut explore_rng)
        };
        let chosen = Instant::now();
        let step = env.step(&to_env_action(&action, &low, &high))?;
        if training {
            timings.policy += (chosen - clock).as_secs_f64();
            timings.env += clock.elapsed().as_secs_f64();
        }
        // The gymnasium bridge already rejects these; any other Env must not poison the buffer.
        if let Some(i) = step.obs.iter().position(|v| !v.is_finite()) {
            bail!(
                "env {}: step {}: observation value {} at index {i} is not finite",
                run.env,
                state.step,
                step.obs[i]
            );
        }
        if !step.reward.is_finite() {
            bail!(
                "env {}: step {}: reward {} is not finite",
                run.env,
                state.step,
                step.reward
            );
        }
        buffer.push_step(&obs, &action, &step);
        episode_return += step.reward;
        episode_steps += 1;
        state.step += 1;

        if training {
            let clock = Instant::now();
            let stats = match &mut big {
                Some(big) => {
                    buffer.sample(&mut sample_rng, big);
                    head_into(big, &mut batch);
                    Some(&*big)
                }
                None => {
                    buffer.sample(&mut sample_rng, &mut batch);
                    None
                }
            };
            log.since.get_or_insert_with(Instant::now);
            let sampled = Instant::now();
            timings.sample += (sampled - clock).as_secs_f64();
            let u = state.agent.update(&batch, stats, &mut sample_rng);
            timings.update += sampled.elapsed().as_secs_f64();
            log.updates += 1;
            log.critic_loss += u.critic_loss;
            log.mean_q += u.mean_q;
            if let Some(a) = u.actor_loss {
                log.actor_updates += 1;
                log.actor_loss += a;
            }
            log.alpha = u.alpha;
            if !(u.critic_loss.is_finite() && u.mean_q.is_finite()) {
                bail!(
                    "step {}: the critic diverged (loss {}, mean Q {}); the last good checkpoint in {} is intact",
                    state.step,
                    u.critic_loss,
                    u.mean_q,
                    out.display()
                );
            }
        }

        if evaluating && state.step.is_multiple_of(cfg.eval_every) {
            let clock = Instant::now();
            record_evaluation(&mut state, eval_env.as_mut(), cfg.eval_episodes, out)?;
            if training {
                timings.eval += clock.elapsed().as_secs_f64();
            }
        }
        if state.step.is_multiple_of(run.log_every) {
            write_log_row(&log_path, &state, &mut log)?;
        }

        if step.done() {
            state.last_return = Some(episode_return);
            if let Some(bar) = &bar {
                bar.set_message(format!(
                    "last return {episode_return:.1} ({episode_steps} steps)"
                ));
            }
            state.episode += 1;
            episode_return = 0.0;
            episode_steps = 0;
            let stop = crate::signal::requested();
            if (stop || state.step - last_checkpoint >= run.checkpoint_every)
                && state.step < run.steps
            {
                state.explore_pos = explore_rng.get_word_pos().to_string();
                state.sample_pos = sample_rng.get_word_pos().to_string();
                state.log = log.window();
                checkpoint::save(out, &state, &buffer)?;
                last_checkpoint = state.step;
                if stop {
                    let dir = out.to_path_buf();
                    return Err(crate::signal::Interrupted {
                        step: state.step,
                        dir,
                    }
                    .into());
                }
            }
            obs = env.reset(Some(episode_seed(run.seed, state.episode)))?;
        } else {
            obs = step.obs;
        }
        if let Some(bar) = &bar {
            bar.set_position(state.step as u64);
        }
    }
    timings.total = loop_start.map_or(0.0, |t| t.elapsed().as_secs_f64());
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    if run.save_buffer {
        buffer.save(&out.join("buffer"))?;
    }
    Ok(Outcome {
        evaluations: state.evaluations,
        steps: state.step,
        timings,
    })
}

/// Copies the first `dst.size` rows of `src` into `dst`.
fn head_into(src: &Batch, dst: &mut Batch) {
    let n = dst.size;
    let (o, a) = (dst.obs.len() / n, dst.action.len() / n);
    dst.obs.copy_from_slice(&src.obs[..n * o]);
    dst.action.copy_from_slice(&src.action[..n * a]);
    dst.reward.copy_from_slice(&src.reward[..n]);
    dst.next_obs.copy_from_slice(&src.next_obs[..n * o]);
    dst.not_done.copy_from_slice(&src.not_done[..n]);
}

fn write_log_row(path: &PathBuf, state: &TrainState, log: &mut LogAcc) -> Result<()> {
    let n = log.updates.max(1) as f64;
    let ups = log
        .since
        .map(|t| log.updates as f64 / t.elapsed().as_secs_f64().max(1e-9))
        .unwrap_or(0.0);
    let fmt = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
    let row = format!(
        "{},{},{},{},{},{},{:.1},{}\n",
        state.step,
        state.episode,
        if log.updates > 0 {
            (log.critic_loss / n).to_string()
        } else {
            String::new()
        },
        if log.updates > 0 {
            (log.mean_q / n).to_string()
        } else {
            String::new()
        },
        fmt((log.actor_updates > 0).then(|| log.actor_loss / log.actor_updates as f64)),
        fmt(log.alpha),
        ups,
        fmt(state.last_return),
    );
    let mut f = fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .with_context(|| format!("{}: cannot open", path.display()))?;
    f.write_all(row.as_bytes())
        .with_context(|| format!("{}: cannot write", path.display()))?;
    *log = LogAcc::default();
    Ok(())
}

/// Checks that `id` names a usable env (continuous actions, finite first observation)
/// without starting a run.
pub fn check_env(id: &str, seed: u64) -> Result<()> {
    let mut env = make_env(id, seed)?;
    env.reset(Some(seed))?;
    Ok(())
}
