//! `crossnorm features --run RUN_DIR --out DIR`: a trained critic's last-layer features
//! over a replay buffer, reduced to a `problem.json` for `phase-diagram --problem`.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args as ClapArgs;

use crate::nn::{Layer, Mlp};
use crate::rl::agent::critic_config;
use crate::rl::buffer::ReplayBuffer;
use crate::rl::checkpoint;
use crate::rl::features::{critic_problem, CriticFeatures, FeatureOptions, RewardMode};
use crate::rl::train::{stream, TrainState};

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    /// Training run directory (holds checkpoint.bin; the critic and actor come from it).
    #[arg(long)]
    pub run: PathBuf,
    /// Buffer directory (.npy arrays). Default: RUN/buffer if present, else the
    /// checkpoint's own buffer.
    #[arg(long)]
    pub buffer: Option<PathBuf>,
    /// Which critic: q1 (every agent) or q2 (TD3's twin).
    #[arg(long, default_value = "q1", value_parser = ["q1", "q2"])]
    pub critic: String,
    /// Use a freshly initialized critic of the same shape (seeded by --seed) instead of
    /// the trained one, as a comparison; the actor stays the trained one.
    #[arg(long)]
    pub untrained: bool,
    /// zero: r = 0 and unmasked φ′ (the paper); real: the buffer's rewards and
    /// not_done-masked φ′.
    #[arg(long, value_enum, default_value_t = RewardMode::Zero)]
    pub rewards: RewardMode,
    /// Discount γ of the problem (default: the run's).
    #[arg(long)]
    pub gamma: Option<f64>,
    /// Seed of the evaluation sample (and of the --untrained critic).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Rows of the fixed evaluation sample.
    #[arg(long, default_value_t = 1024)]
    pub eval_rows: usize,
    /// Buffer rows per chunk through the networks.
    #[arg(long, default_value_t = 8192)]
    pub chunk: usize,
    /// none, or layernorm: normalize each row's hidden features (mean 0, variance 1 across
    /// them, no affine; the bias feature stays 1) while streaming, as `phase-diagram
    /// --feature-norm layernorm` does to rows (a moments problem cannot be normalized later).
    #[arg(long, value_enum, default_value_t = crate::linear::FeatureNorm::None)]
    pub feature_norm: crate::linear::FeatureNorm,
    /// eps of --feature-norm layernorm.
    #[arg(long, default_value_t = crate::linear::transform::DEFAULT_EPS)]
    pub norm_eps: f64,
    /// Also write N sampled rows (φ, φ′, weight, reward) of the buffer's transitions
    /// (distinct, seeded by --seed; all rows if N ≥ the buffer's), so that `crossnorm
    /// sampled` can draw minibatches from them: samples_*.npy beside problem.json,
    /// N × k × 2 × 8 bytes for φ and φ′.
    #[arg(long, default_value_t = 0)]
    pub samples: usize,
    /// Output directory: problem.json and features.json.
    #[arg(long)]
    pub out: PathBuf,
}

fn obs_dim_of(actor: &Mlp<f32>) -> usize {
    match actor
        .layers()
        .iter()
        .find(|l| matches!(l, Layer::Linear(_)))
    {
        Some(Layer::Linear(l)) => l.in_features(),
        _ => 0,
    }
}

pub fn run(args: Args) -> Result<()> {
    crate::io::check_out_dir(&args.out)?;
    if !(args.norm_eps.is_finite() && args.norm_eps > 0.0) {
        bail!(
            "--norm-eps: value {} is invalid, expected a finite eps > 0",
            args.norm_eps
        );
    }
    if args.eval_rows == 0 || args.chunk == 0 {
        bail!("--eval-rows and --chunk: expected positive integers");
    }
    let ckpt = args.run.join(checkpoint::FILE);
    if !ckpt.is_file() {
        bail!(
            "{}: no checkpoint (is --run a training run directory?)",
            ckpt.display()
        );
    }
    let (state, ckpt_buffer): (TrainState, ReplayBuffer) = checkpoint::load(&args.run)?;
    let config = state.run.config.clone();
    let Some(core) = state.agent.deterministic_core() else {
        bail!(
            "{}: a SAC run; features need a deterministic actor (DDPG or TD3)",
            ckpt.display()
        )
    };
    let (actor, critics) = (&core.actor, &core.critics);
    let index = if args.critic == "q2" { 1 } else { 0 };
    let Some(trained) = critics.nets.get(index) else {
        bail!(
            "--critic q2: {} holds {} critic(s), expected 2 (a TD3 run)",
            ckpt.display(),
            critics.nets.len()
        )
    };
    let (obs_dim, action_dim) = (obs_dim_of(actor), ckpt_buffer.action_dim());
    let default_dir = args.run.join("buffer");
    let buffer_dir: Option<&Path> = args
        .buffer
        .as_deref()
        .or(default_dir.is_dir().then_some(default_dir.as_path()));
    let (buffer, source) = match buffer_dir {
        Some(dir) => {
            drop(ckpt_buffer);
            let b = ReplayBuffer::load(dir, None, None)?;
            if (b.obs_dim(), b.action_dim()) != (obs_dim, action_dim) {
                bail!(
                    "{}: observation/action widths {}/{}, but the networks of {} take {}/{}",
                    dir.join("obs.npy").display(),
                    b.obs_dim(),
                    b.action_dim(),
                    ckpt.display(),
                    obs_dim,
                    action_dim
                );
            }
            (b, dir.to_path_buf())
        }
        None => (ckpt_buffer, ckpt.clone()),
    };
    let fresh;
    let critic = if args.untrained {
        fresh = Mlp::new(
            &critic_config(&config, obs_dim + action_dim),
            &mut stream(args.seed, 0),
        );
        &fresh
    } else {
        trained
    };
    let mut features =
        CriticFeatures::new(critic, actor).with_context(|| ckpt.display().to_string())?;
    let layernorm = args.feature_norm == crate::linear::FeatureNorm::Layernorm;
    if layernorm {
        features = features.with_layer_norm(args.norm_eps);
    }
    let options = FeatureOptions {
        chunk: args.chunk,
        eval_rows: args.eval_rows,
        seed: args.seed,
        rewards: args.rewards,
        gamma: args.gamma.unwrap_or(config.gamma),
        samples: args.samples,
    };
    let sample_rows = args.samples.min(buffer.len());
    let bytes = crate::rl::features::samples_bytes(sample_rows, features.k());
    if bytes > crate::limits::MAX_PROBLEM_BYTES {
        bail!(
            "--samples {}: {sample_rows} rows × k = {} × 2 × 8 bytes = {bytes} bytes of φ and φ′, above the limit of {} bytes (docs/cli.md, Limits)",
            args.samples,
            features.k(),
            crate::limits::MAX_PROBLEM_BYTES
        );
    }
    let name = format!(
        "{}-{}{}{}-k{}",
        state.run.env,
        args.critic,
        if args.untrained { "-untrained" } else { "" },
        if layernorm { "-layernorm" } else { "" },
        features.k()
    );
    let (problem, stats) = critic_problem(&name, &buffer, &features, &options, &source)?;
    crate::io::create_out_dir(&args.out)?;
    crate::io::remove_stale_temps(&args.out);
    let mut file = problem.to_json();
    let names = crate::linear::problem::SamplesFile::standard(0);
    if let Some(rows) = &problem.samples {
        // The rows first, so problem.json never names a file that is not there.
        let (n, k) = (rows.phi.nrows(), rows.phi.ncols());
        let flat = |m: &faer::Mat<f64>| -> Vec<f64> {
            (0..n)
                .flat_map(|i| (0..k).map(move |j| m[(i, j)]))
                .collect()
        };
        let dir = &args.out;
        crate::io::write_atomic(
            &dir.join(&names.phi),
            &crate::io::npy_f64_2d(n, k, &flat(&rows.phi)),
        )?;
        crate::io::write_atomic(
            &dir.join(&names.next_phi),
            &crate::io::npy_f64_2d(n, k, &flat(&rows.next_phi)),
        )?;
        crate::io::write_atomic(
            &dir.join(&names.weights),
            &crate::io::npy_f64_1d(&rows.weights),
        )?;
        crate::io::write_atomic(
            &dir.join(&names.reward),
            &crate::io::npy_f64_1d(&rows.reward),
        )?;
        file.samples = Some(crate::linear::problem::SamplesFile::standard(n));
    }
    crate::io::write_json(&args.out.join("problem.json"), &file)?;
    if problem.samples.is_none() {
        // An earlier run's rows, which this problem.json no longer names.
        for name in [&names.phi, &names.next_phi, &names.weights, &names.reward] {
            let _ = std::fs::remove_file(args.out.join(name));
        }
    }
    let mut meta = serde_json::json!({
        "run": args.run,
        "buffer": source,
        "env": state.run.env,
        "preset": config.preset,
        "checkpoint_step": state.step,
        "critic": args.critic,
        "untrained": args.untrained,
        "rewards": args.rewards,
        "gamma": options.gamma,
        "seed": args.seed,
        "bias_feature": "last column, constant 1",
        "theta0": "the critic's output layer [w; b] (V = the critic's own Q at alpha = beta = 0)",
        "rows": stats.rows,
        "k": stats.k,
        "eval_rows": stats.eval_rows,
        "mean_abs_q_eval": stats.mean_abs_q,
        "samples": problem.samples.as_ref().map_or(0, |r| r.phi.nrows()),
        "seconds": stats.seconds,
    });
    if layernorm {
        meta["feature_norm"] = serde_json::json!(args.feature_norm);
        meta["norm_eps"] = serde_json::json!(args.norm_eps);
    }
    crate::io::write_json(&args.out.join("features.json"), &meta)?;
    println!(
        "{}: {} rows → k = {} features in {:.2} s (mean |Q| on the evaluation sample {:.4}){}",
        args.out.join("problem.json").display(),
        stats.rows,
        stats.k,
        stats.seconds,
        stats.mean_abs_q,
        match &problem.samples {
            Some(r) => format!("; {} sampled rows", r.phi.nrows()),
            None => String::new(),
        }
    );
    Ok(())
}
