//! `crossnorm fixed-buffer --buffer DIR --out DIR`: DDPG without target networks on a
//! fixed replay buffer, per critic normalization and seed; ln mean |Q| curves (Fig. 5).
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args as ClapArgs;

use crate::rl::buffer::ReplayBuffer;
use crate::rl::fixed_buffer::{aggregate, check_options, run_study, StudyOptions, Variant};

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    /// Buffer directory (.npy arrays, e.g. RUN/buffer of `crossnorm train --save-buffer`).
    #[arg(long)]
    pub buffer: PathBuf,
    /// Critic normalizations, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "none,crossnorm,crossnorm-mean-only"
    )]
    pub variants: Vec<Variant>,
    /// Gradient updates per run.
    #[arg(long, default_value_t = 20_000)]
    pub updates: usize,
    /// Seeds per variant (0..S).
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Log ln mean |Q| every K updates.
    #[arg(long, default_value_t = 500)]
    pub log_every: usize,
    /// Rows of the fixed evaluation batch of (s, a).
    #[arg(long, default_value_t = 1024)]
    pub eval_rows: usize,
    /// Seed of the evaluation batch.
    #[arg(long, default_value_t = 0)]
    pub eval_seed: u64,
    /// Critic hidden widths (default: ddpg-no-tn's 400,300).
    #[arg(long, value_delimiter = ',')]
    pub critic_hidden: Option<Vec<usize>>,
    /// Output directory: log.csv, summary.json, fixed-buffer.png/.svg.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    crate::io::check_out_dir(&args.out)?;
    let mut variants = args.variants.clone();
    variants.dedup();
    let options = StudyOptions {
        variants,
        seeds: args.seeds,
        updates: args.updates,
        log_every: args.log_every,
        eval_rows: args.eval_rows,
        eval_seed: args.eval_seed,
        critic_hidden: args.critic_hidden.clone(),
    };
    // Before the buffer is read (the input width is checked again with it, in run_study).
    check_options(&options, 0)?;
    let buffer = ReplayBuffer::load(&args.buffer, None, None)?;
    let start = std::time::Instant::now();
    let runs = run_study(&buffer, &options)?;
    let seconds = start.elapsed().as_secs_f64();
    crate::io::create_out_dir(&args.out)?;
    crate::io::remove_stale_temps(&args.out);
    let mut csv = String::from("variant,seed,update,ln_mean_abs_q,critic_loss\n");
    for r in &runs {
        for p in &r.points {
            writeln!(
                csv,
                "{},{},{},{},{}",
                r.variant.name(),
                r.seed,
                p.update,
                p.ln_mean_abs_q,
                p.critic_loss
            )
            .unwrap();
        }
    }
    crate::io::write_atomic(&args.out.join("log.csv"), csv.as_bytes())?;
    let series = aggregate(&runs);
    let per_variant: Vec<_> = series
        .iter()
        .map(|(v, rows)| {
            let rs: Vec<_> = runs.iter().filter(|r| r.variant == *v).collect();
            serde_json::json!({
                "variant": v.name(),
                "final_ln_mean_abs_q": rs.iter().map(|r| r.points.last().map(|p| p.ln_mean_abs_q)).collect::<Vec<_>>(),
                "max_ln_mean_abs_q": rows.iter().map(|p| p.3).fold(f64::NEG_INFINITY, f64::max),
                "overflow_at": rs.iter().map(|r| r.overflow_at).collect::<Vec<_>>(),
                "seconds_per_run": rs.iter().map(|r| r.seconds).collect::<Vec<_>>(),
            })
        })
        .collect();
    let summary = serde_json::json!({
        "buffer": args.buffer,
        "transitions": buffer.len(),
        "obs_dim": buffer.obs_dim(),
        "action_dim": buffer.action_dim(),
        "options": options,
        "base_preset": "ddpg-no-tn",
        "seconds": seconds,
        "threads": rayon::current_num_threads(),
        "variants": per_variant,
    });
    crate::io::write_json(&args.out.join("summary.json"), &summary)?;
    let title = format!(
        "DDPG without target networks on a fixed buffer ({} transitions)",
        buffer.len()
    );
    let written = crate::plot::fixed_buffer::write_figure(
        &args.out,
        "fixed-buffer",
        &title,
        &series,
        args.seeds,
    )?;
    for (v, rows) in &series {
        let last = rows.last().map_or(f64::NAN, |p| p.1);
        let max = rows.iter().map(|p| p.3).fold(f64::NEG_INFINITY, f64::max);
        println!(
            "{:>20}: final ln mean|Q| {last:.2} (mean over seeds), max {max:.2}",
            v.name()
        );
    }
    for p in written {
        println!("{}", p.display());
    }
    println!("{} runs in {seconds:.1} s", runs.len());
    Ok(())
}
