//! The fixed-buffer divergence study (paper Fig. 5): DDPG without target networks
//! trained on a fixed replay buffer only — no environment steps — once per critic
//! normalization and seed, logging ln of the mean |Q| over a fixed random batch of
//! (s, a) from the buffer every `log_every` updates.
//!
//! Every run starts from the `ddpg-no-tn` preset (OurDDPG, τ = 1: targets from the
//! current networks) and changes only the critic normalization:
//!
//! * `none` — plain DDPG without target networks;
//! * `crossnorm` — CrossNorm α = ½ (mean and variance of the joint [off; on] batch);
//! * `crossnorm-mean-only` — CrossNorm α = ½ recentering only, no division by σ.
//!
//! Seeds: run (variant, seed) initializes its networks from ChaCha8 stream 0 of `seed`
//! and samples minibatches from stream 2, so every variant sees the same minibatch
//! sequence for a seed. The evaluation batch is one fixed sample (seed `eval_seed`)
//! shared by all runs. Runs are independent and run in parallel (rayon over runs,
//! faer sequential inside); results do not depend on the thread count.

use anyhow::{bail, Result};
use rayon::prelude::*;
use serde::Serialize;

use super::agent::Agent;
use super::buffer::{Batch, ReplayBuffer};
use super::features::eval_indices;
use super::presets::{self, Config, CriticNorm};
use super::train::stream;
use crate::nn::{hcat, rows_to_mat, Mlp};

/// The critic normalization of one arm of the study.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// No normalization.
    None,
    /// CrossNorm, α = ½.
    Crossnorm,
    /// CrossNorm, α = ½, mean-only (recentering, no scaling).
    CrossnormMeanOnly,
}

impl Variant {
    pub fn name(self) -> &'static str {
        match self {
            Variant::None => "none",
            Variant::Crossnorm => "crossnorm",
            Variant::CrossnormMeanOnly => "crossnorm-mean-only",
        }
    }

    /// `ddpg-no-tn` with this critic normalization.
    pub fn config(self) -> Config {
        let mut c = presets::preset("ddpg-no-tn").expect("the preset exists");
        c.critic_norm = match self {
            Variant::None => CriticNorm::None,
            Variant::Crossnorm => CriticNorm::CrossNorm,
            Variant::CrossnormMeanOnly => CriticNorm::CrossNormMeanOnly,
        };
        c.cross_alpha = 0.5;
        c
    }
}

/// Settings of the study.
#[derive(Clone, Debug, Serialize)]
pub struct StudyOptions {
    pub variants: Vec<Variant>,
    /// Seeds 0..seeds.
    pub seeds: u64,
    /// Gradient updates per run.
    pub updates: usize,
    /// Log every this many updates (and at update 0).
    pub log_every: usize,
    /// Rows of the fixed evaluation batch.
    pub eval_rows: usize,
    /// Seed of the evaluation batch.
    pub eval_seed: u64,
    /// Critic hidden widths (default: the preset's 400-300).
    pub critic_hidden: Option<Vec<usize>>,
}

/// One logged point of a run.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Point {
    pub update: usize,
    /// ln mean |Q(s, a)| over the evaluation batch (critic in eval mode).
    pub ln_mean_abs_q: f64,
    /// Mean critic loss since the previous point.
    pub critic_loss: f64,
}

/// One (variant, seed) run.
#[derive(Clone, Debug, Serialize)]
pub struct RunLog {
    pub variant: Variant,
    pub seed: u64,
    pub points: Vec<Point>,
    /// The update at which Q or the loss first became non-finite (the run stops there).
    pub overflow_at: Option<usize>,
    pub seconds: f64,
}

/// ln mean |Q| of `critic` over the rows `sa`.
fn ln_mean_abs_q(critic: &Mlp<f32>, sa: faer::MatRef<'_, f32>) -> f64 {
    let q = critic.forward_eval(sa);
    let mean = q
        .col_as_slice(0)
        .iter()
        .map(|&v| (v as f64).abs())
        .sum::<f64>()
        / q.nrows() as f64;
    mean.ln()
}

/// Runs one (variant, seed).
pub fn run_one(
    buffer: &ReplayBuffer,
    options: &StudyOptions,
    variant: Variant,
    seed: u64,
) -> RunLog {
    let start = std::time::Instant::now();
    let mut config = variant.config();
    if let Some(h) = &options.critic_hidden {
        config.critic_hidden = h.clone();
    }
    let (o, a) = (buffer.obs_dim(), buffer.action_dim());
    let mut agent = Agent::new(&config, o, a, &mut stream(seed, 0));
    let idx = eval_indices(buffer.len(), options.eval_rows, options.eval_seed);
    let (obs, act) = (buffer.obs(), buffer.actions());
    let s = rows_to_mat(
        &idx.iter()
            .flat_map(|&i| obs[i * o..(i + 1) * o].iter().copied())
            .collect::<Vec<_>>(),
        idx.len(),
        o,
    );
    let aa = rows_to_mat(
        &idx.iter()
            .flat_map(|&i| act[i * a..(i + 1) * a].iter().copied())
            .collect::<Vec<_>>(),
        idx.len(),
        a,
    );
    let sa = hcat(s.as_ref(), aa.as_ref());

    let mut sample_rng = stream(seed, 2);
    let mut batch = Batch::new(config.batch_size, o, a);
    let q_of = |agent: &Agent| match agent {
        Agent::Ddpg(d) => ln_mean_abs_q(&d.core.critics.nets[0], sa.as_ref()),
        _ => unreachable!(),
    };
    let mut points = vec![Point {
        update: 0,
        ln_mean_abs_q: q_of(&agent),
        critic_loss: f64::NAN,
    }];
    let (mut loss_sum, mut loss_n) = (0.0, 0usize);
    let mut overflow_at = None;
    for u in 1..=options.updates {
        buffer.sample(&mut sample_rng, &mut batch);
        let stats = agent.update(&batch, None, &mut sample_rng);
        loss_sum += stats.critic_loss;
        loss_n += 1;
        let logged = u % options.log_every == 0 || u == options.updates;
        if !stats.critic_loss.is_finite() || logged {
            let ln_q = q_of(&agent);
            let critic_loss = loss_sum / loss_n as f64;
            if !ln_q.is_finite() || !critic_loss.is_finite() {
                overflow_at = Some(u);
                break;
            }
            if logged {
                points.push(Point {
                    update: u,
                    ln_mean_abs_q: ln_q,
                    critic_loss,
                });
                (loss_sum, loss_n) = (0.0, 0);
            }
        }
    }
    RunLog {
        variant,
        seed,
        points,
        overflow_at,
        seconds: start.elapsed().as_secs_f64(),
    }
}

/// Checks `options` before anything is allocated: positive counts, the critic's hidden
/// widths (the shared [`presets::check_hidden`], for critics taking `input` values), and
/// the study's size against the stated limits (docs/cli.md, Limits): runs (variants ×
/// seeds) and logged points (runs × (updates / log_every + 1)).
pub fn check_options(options: &StudyOptions, input: usize) -> Result<()> {
    use crate::limits::{MAX_LOG_POINTS, MAX_STUDY_RUNS};
    if options.variants.is_empty()
        || options.seeds == 0
        || options.updates == 0
        || options.log_every == 0
    {
        bail!("--variants, --seeds, --updates and --log-every must all be non-empty / positive");
    }
    if options.eval_rows == 0 {
        bail!("--eval-rows: value 0 is invalid, expected a positive number of rows");
    }
    if let Some(h) = &options.critic_hidden {
        presets::check_hidden("--critic-hidden", h, input, 1)?;
    }
    let runs = options.variants.len() as u128 * options.seeds as u128;
    if runs > MAX_STUDY_RUNS {
        bail!(
            "--seeds: value {} makes {runs} runs ({} variants × {} seeds), above the limit of {MAX_STUDY_RUNS} (docs/cli.md, Limits)",
            options.seeds,
            options.variants.len(),
            options.seeds
        );
    }
    let points = runs * (options.updates / options.log_every + 2) as u128;
    if points > MAX_LOG_POINTS {
        bail!(
            "--updates: value {} with --log-every {} logs {points} points over {runs} runs, above the limit of {MAX_LOG_POINTS} (docs/cli.md, Limits)",
            options.updates,
            options.log_every
        );
    }
    Ok(())
}

/// Runs every (variant, seed) of `options` on `buffer`, in parallel.
pub fn run_study(buffer: &ReplayBuffer, options: &StudyOptions) -> Result<Vec<RunLog>> {
    if buffer.len() < 2 {
        bail!(
            "the buffer has {} transitions, expected at least 2",
            buffer.len()
        );
    }
    check_options(options, buffer.obs_dim() + buffer.action_dim())?;
    let jobs: Vec<(Variant, u64)> = options
        .variants
        .iter()
        .flat_map(|&v| (0..options.seeds).map(move |s| (v, s)))
        .collect();
    Ok(jobs
        .into_par_iter()
        .map(|(v, s)| run_one(buffer, options, v, s))
        .collect())
}

/// One variant's curve: (update, mean, min, max) of ln mean |Q| over the seeds.
pub type SeedBand = Vec<(usize, f64, f64, f64)>;

/// Per variant and logged update: (update, mean, min, max) of ln mean |Q| over the seeds
/// that reached it.
pub fn aggregate(runs: &[RunLog]) -> Vec<(Variant, SeedBand)> {
    let mut variants: Vec<Variant> = runs.iter().map(|r| r.variant).collect();
    variants.dedup();
    variants.sort();
    variants.dedup();
    variants
        .into_iter()
        .map(|v| {
            let mut by_update = std::collections::BTreeMap::<usize, Vec<f64>>::new();
            for r in runs.iter().filter(|r| r.variant == v) {
                for p in &r.points {
                    by_update.entry(p.update).or_default().push(p.ln_mean_abs_q);
                }
            }
            let rows = by_update
                .into_iter()
                .map(|(u, xs)| {
                    let mean = xs.iter().sum::<f64>() / xs.len() as f64;
                    let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
                    let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    (u, mean, lo, hi)
                })
                .collect();
            (v, rows)
        })
        .collect()
}
