//! `crossnorm bench sampled`: minibatch TD(0) with batch recentering on Baird
//! (`crossnorm sampled`'s inner loop) against benches/peers/sampled_numpy.py, the same
//! loop in NumPy vectorized over the seeds, in one invocation: MDP steps (rows drawn
//! and updated on) per second of both, and the ratio.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Args as ClapArgs;
use rayon::prelude::*;

use super::peer::run_peer_keys;
use crate::linear::sampled::{stream_seed, Recenter, Renorm, SampledSettings, Sampler};
use crate::linear::{baird, Scale};

#[derive(ClapArgs, Debug, Clone)]
pub struct SampledArgs {
    /// Seeds S (runs; crossnorm spreads them over its threads, the peer vectorizes
    /// over them).
    #[arg(long, default_value_t = 256)]
    pub seeds: u64,
    /// Updates T per run.
    #[arg(long, default_value_t = 2000)]
    pub iters: u64,
    /// Rows per minibatch B.
    #[arg(long, default_value_t = 256)]
    pub batch: u64,
    /// The recentering (the peer implements `batch` only; with another the peer is skipped).
    #[arg(long, default_value = "batch")]
    pub recenter: String,
    /// Full transitions instead of rows (`sampled --transitions`; no peer).
    #[arg(long)]
    pub transitions: bool,
    /// Repetitions (the best of them is reported, for both crossnorm and the peer).
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Python with NumPy for the peer (e.g. a venv's python); `none` skips the peer.
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// The peer script.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/peers/sampled_numpy.py"))]
    pub peer: PathBuf,
}

/// The widest SIMD the CPU runs the inner loops with ([`crate::simd`]'s choice).
pub fn simd_level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "AVX-512";
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            return "AVX2";
        }
        return "SSE2";
    }
    #[allow(unreachable_code)]
    "baseline"
}

pub fn sampled(a: SampledArgs) -> Result<()> {
    let (alpha, beta) = (0.5, 0.5);
    let problem = baird::problem();
    let mdp = baird::mdp();
    let sampler = if a.transitions {
        Sampler::with_mdp(&problem, &mdp)
    } else {
        Sampler::new(&problem)
    }
    .map_err(anyhow::Error::msg)?;
    let settings = SampledSettings {
        eta: 1e-3,
        iters: a.iters,
        batch: a.batch,
        recenter: Recenter::parse(&a.recenter, 0.01).map_err(anyhow::Error::msg)?,
        threshold: 10.0,
        scale: Scale::None,
        norm_eps: crate::linear::transform::DEFAULT_EPS,
        renorm: Renorm::default(),
        gamma: None,
        transitions: a.transitions,
    };
    let steps = (a.seeds * a.iters * a.batch) as f64;
    let mut median = 0.0;
    let ours = (0..a.repeat.max(1))
        .map(|_| {
            let t = Instant::now();
            // The seeds in blocks of 4 lanes over the threads, as `sampled` runs a pixel.
            let streams: Vec<u64> = (0..a.seeds).map(|s| stream_seed(0, 0, s)).collect();
            let mut ln: Vec<f64> = streams
                .par_chunks(crate::linear::sampled::LANES)
                .flat_map_iter(|q| {
                    sampler
                        .run_seeds((alpha, beta), &settings, q)
                        .into_iter()
                        .map(|r| r.ln_vbar)
                })
                .collect();
            let secs = t.elapsed().as_secs_f64();
            ln.sort_by(f64::total_cmp);
            median = ln[ln.len() / 2];
            secs
        })
        .fold(f64::INFINITY, f64::min);
    let threads = rayon::current_num_threads();
    let cmd: Vec<String> = std::env::args().collect();
    println!("command: {}", cmd.join(" "));
    println!(
        "CPU SIMD level: {} (the inner loops run as crate::simd::widest_simd compiles them)",
        simd_level()
    );
    println!(
        "sampled baird B={} S={} T={} recenter {}{} at (α, β) = (½, ½) ({threads} threads): {ours:.4} s, {:.4e} MDP steps/s, {:.1} ns per seed-update; median ln V̄_T {median:.4}",
        a.batch,
        a.seeds,
        a.iters,
        a.recenter,
        if a.transitions { " transitions" } else { "" },
        steps / ours,
        1e9 * ours * threads as f64 / (a.seeds * a.iters) as f64,
    );
    if a.python != "none" && a.recenter == "batch" && !a.transitions {
        let args = vec![
            a.seeds.to_string(),
            a.iters.to_string(),
            a.batch.to_string(),
            alpha.to_string(),
            beta.to_string(),
            "0.001".to_string(),
        ];
        let runs = (0..a.repeat.max(1))
            .map(|_| {
                run_peer_keys(
                    &a.python,
                    &a.peer,
                    &args,
                    &["compute_seconds", "ln_vbar_median"],
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let best = runs
            .iter()
            .min_by(|x, y| x[0].total_cmp(&y[0]))
            .expect("one repetition");
        println!(
            "peer sampled_numpy.py B={} S={} T={} (NumPy, one thread): {:.4} s, {:.4e} MDP steps/s; median ln V̄_T {:.4}",
            a.batch,
            a.seeds,
            a.iters,
            best[0],
            steps / best[0],
            best[1]
        );
        println!("ratio (peer / crossnorm): {:.1}x", best[0] / ours);
    }
    Ok(())
}
