//! `crossnorm bench`: throughput benchmarks, each beside its peer script in the
//! repository's benches/peers, measured in the same invocation, with the ratio.
//! Absolute times on shared machines are noisy; the ratio is what to compare.
use std::path::{Path, PathBuf};
use std::process::Command as Process;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args as ClapArgs, Subcommand};

use crate::linear::{baird, random, Axis, Grid, SolveSettings};

#[derive(Subcommand, Debug, Clone)]
pub enum Which {
    /// Baird 201×201 at T = 50 000 against benches/peers/phase_numpy_power.py, and a
    /// 64-feature random-baird grid.
    Phase(PhaseArgs),
    /// Gradient updates/s (default 256-256, batch 256, synthetic Walker2d-sized data)
    /// against benches/peers/td3_torch.py, plus the CrossNorm / CrossRenorm presets.
    Update(super::bench_update::UpdateArgs),
    /// A training run after the random phase (evaluations with --eval-every): env
    /// steps/s and the share of env stepping, sampling, updates and the rest, against
    /// benches/peers/sb3_td3.py (Stable-Baselines3 TD3).
    Train(super::bench_train::TrainArgs),
    /// Environment steps/s through crossnorm's Env trait (gymnasium through pyo3, or
    /// the built-in PointMass-v0), fixed action, resets included. No peer.
    Env(EnvArgs),
    /// One problem's N×N phase diagram by the full eigenvalue path (the peer), the
    /// low-rank rate path and the spectral path, in one invocation: times, the largest
    /// rate and ln V̄ differences from the full path, verdict agreement, and how many
    /// pixels each fast path decided itself.
    Lowrank(LowrankArgs),
}

#[derive(ClapArgs, Debug, Clone)]
pub struct LowrankArgs {
    /// A problem.json (e.g. from `crossnorm features`), an MDP file, or a built-in.
    #[command(flatten)]
    pub source: super::phase_diagram::ProblemArgs,
    /// Grid side N (N × N pixels over α, β ∈ [−1, 2]).
    #[arg(long, default_value_t = 101)]
    pub n: usize,
    /// Updates T.
    #[arg(long, default_value_t = 50_000)]
    pub iters: u64,
    /// Repetitions of each path, alternating (the best time of each is reported).
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Also time each path's phases (summed over threads, from its last repetition)
    /// and count its fallbacks.
    #[arg(long)]
    pub phases: bool,
}

#[derive(ClapArgs, Debug, Clone)]
pub struct EnvArgs {
    /// A gymnasium id (needs the `python` feature) or PointMass-v0.
    #[arg(long, default_value = "Walker2d-v5")]
    pub env: String,
    /// Steps to time.
    #[arg(long, default_value_t = 50_000)]
    pub steps: usize,
}

#[derive(ClapArgs, Debug, Clone)]
pub struct PhaseArgs {
    /// Grid side N (N × N pixels over α, β ∈ [−1, 2]).
    #[arg(long, default_value_t = 201)]
    pub n: usize,
    /// Updates T.
    #[arg(long, default_value_t = 50_000)]
    pub iters: u64,
    /// Repetitions (the best of them is reported, for both crossnorm and the peer).
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Python with NumPy for the peer (e.g. a venv's python); `none` skips the peer.
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// The peer script.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/peers/phase_numpy_power.py"))]
    pub peer: PathBuf,
}

pub fn run(which: Which) -> Result<()> {
    match which {
        Which::Phase(a) => phase(a),
        Which::Update(a) => super::bench_update::run(a),
        Which::Train(a) => super::bench_train::run(a),
        Which::Env(a) => env_steps(a),
        Which::Lowrank(a) => lowrank(a),
    }
}

fn lowrank(a: LowrankArgs) -> Result<()> {
    use crate::linear::{Prepared, RatePath};
    let problem = a.source.spec()?.build()?;
    if a.n == 0 {
        bail!("--n: value 0 is invalid, expected a grid side of at least 1");
    }
    let axis = Axis {
        lo: -1.0,
        hi: if a.n == 1 { -1.0 } else { 2.0 },
        count: a.n,
    };
    let grid = Grid::new(&axis, &axis);
    let settings = SolveSettings {
        iters: a.iters,
        ..SolveSettings::default()
    };
    let threads = rayon::current_num_threads();
    // Full (the reference: dense power, dense eigenvalues), LowRank (dense power,
    // low-rank rates) and Spectral (what `phase-diagram` runs at this k), alternated.
    let paths = [RatePath::Full, RatePath::LowRank, RatePath::Spectral];
    let mut best = [f64::INFINITY; 3];
    let mut out: [Option<crate::linear::GridResult>; 3] = [None, None, None];
    let mut counts = [(0usize, 0usize, 0usize); 3];
    let mut phases: [Option<String>; 3] = [None, None, None];
    for _ in 0..a.repeat.max(1) {
        for (i, &path) in paths.iter().enumerate() {
            crate::linear::solve::phases::enable(a.phases);
            let t = Instant::now();
            let prepared = Prepared::with_rate_path(&problem, path);
            if path != RatePath::Full && !prepared.uses_lowrank() {
                bail!(
                    "--problem {}: the low-rank path does not apply (a rank-n problem, or A₀'s \
                     eigenvectors too ill-conditioned)",
                    a.source.problem
                );
            }
            out[i] = Some(grid.solve_prepared(&prepared, &settings, &|_| {}));
            best[i] = best[i].min(t.elapsed().as_secs_f64());
            let (c, f) = prepared.lowrank_counts();
            counts[i] = (c, f, prepared.spectral_count());
            if a.phases {
                phases[i] = Some(phase_table(grid.len()));
            }
            crate::linear::solve::phases::enable(false);
        }
    }
    let [full, low, spec] = out.map(|o| o.expect("one run"));
    let px = grid.len();
    println!(
        "phase-diagram {} (k = {}, {} after inert features) {}x{} T={} ({threads} threads)",
        problem.name,
        problem.k(),
        problem.k() - full.inert_features,
        a.n,
        a.n,
        a.iters
    );
    println!(
        "full path (dense power, dense eigenvalues): {:.2} s, {:.0} pixels/s",
        best[0],
        px as f64 / best[0]
    );
    if let Some(t) = &phases[0] {
        print!("{t}");
    }
    let names = [
        "",
        "low-rank path (dense power, low-rank rates)",
        "spectral path (θ_T and every eigenvalue from A₀'s eigenbasis)",
    ];
    for (i, q) in [(1, &low), (2, &spec)] {
        let (mut d_rate, mut d_raw, mut d_ln, mut agree) = (0.0f64, 0.0f64, 0.0f64, 0usize);
        for (f, q) in full.pixels.iter().zip(&q.pixels) {
            d_rate = d_rate.max((f.rate - q.rate).abs());
            d_raw = d_raw.max((f.raw_rate - q.raw_rate).abs());
            d_ln = d_ln.max((f.ln_vbar - q.ln_vbar).abs());
            agree += usize::from(f.verdict == q.verdict);
        }
        let (c, f, th) = counts[i];
        println!(
            "{}: {:.2} s, {:.0} pixels/s; rates certified {c}, fell back {f}; θ_T spectral {th} of {px}",
            names[i],
            best[i],
            px as f64 / best[i],
        );
        println!(
            "  ratio (full / this): {:.2}x; against the full path: max |rate difference| \
             {d_rate:.3e} per update, max |raw rate difference| {d_raw:.3e}, max |ln V̄ \
             difference| {d_ln:.3e}; verdicts agree on {agree} of {px} pixels",
            best[0] / best[i]
        );
        if let Some(t) = &phases[i] {
            print!("{t}");
        }
    }
    Ok(())
}

/// The phase totals of the run just made, per pixel of `px`, and the counters.
fn phase_table(px: usize) -> String {
    let (phases, counts) = crate::linear::solve::phases::totals();
    let total: f64 = phases.iter().map(|p| p.seconds).sum();
    let mut out = format!(
        "  phases (seconds summed over threads: {total:.2} s, {:.3} ms per pixel):\n",
        total * 1e3 / px as f64
    );
    for p in phases.iter().filter(|p| p.calls > 0) {
        // Padded by displayed width (a combining macron takes no column).
        let width = p.name.chars().filter(|&c| c != '\u{304}').count();
        out += &format!(
            "    {}{} {:>8} calls {:>9.3} ms per pixel {:>5.1} %\n",
            p.name,
            " ".repeat(30usize.saturating_sub(width)),
            p.calls,
            p.seconds * 1e3 / px as f64,
            100.0 * p.seconds / total.max(f64::MIN_POSITIVE)
        );
    }
    let events: Vec<String> = counts
        .iter()
        .filter(|c| c.2 > 0)
        .map(|(_, name, n)| format!("{name} {n}"))
        .collect();
    if !events.is_empty() {
        out += &format!("    counts: {}\n", events.join("; "));
    }
    out
}

fn env_steps(a: EnvArgs) -> Result<()> {
    let mut env = crate::env::make_env(&a.env, 0)?;
    let action: Vec<f32> = (0..env.action_dim())
        .map(|i| 0.2 * ((i as f32) * 1.7).sin())
        .collect();
    env.reset(None)?;
    let start = Instant::now();
    for _ in 0..a.steps {
        if env.step(&action)?.done() {
            env.reset(None)?;
        }
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "{} through crossnorm::env: {:.0} steps/s ({} steps in {secs:.2} s, resets included)",
        a.env,
        a.steps as f64 / secs,
        a.steps
    );
    Ok(())
}

/// Hidden widths as the peers' `--hidden` flag takes them: "400,300".
pub fn widths(hidden: &[usize]) -> String {
    hidden
        .iter()
        .map(|h| h.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// Run a peer script and read `KEY value` from its stdout.
pub fn run_peer(python: &str, script: &Path, args: &[String], key: &str) -> Result<f64> {
    Ok(run_peer_keys(python, script, args, &[key])?[0])
}

/// [`run_peer`] for a peer that prints several `KEY VALUE` lines: the values of `keys`,
/// in that order, each required.
pub fn run_peer_keys(
    python: &str,
    script: &Path,
    args: &[String],
    keys: &[&str],
) -> Result<Vec<f64>> {
    if !script.is_file() {
        bail!("peer {}: not found (pass --peer PATH)", script.display());
    }
    let out = Process::new(python)
        .arg(script)
        .args(args)
        .output()
        .with_context(|| format!("--python {python}: cannot run"))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        bail!(
            "peer {} failed: {}",
            script.display(),
            err.lines().last().unwrap_or("(no output)")
        );
    }
    keys.iter()
        .map(|key| {
            stdout
                .lines()
                .find_map(|l| l.strip_prefix(key).and_then(|v| v.trim().parse().ok()))
                .with_context(|| {
                    format!("peer {}: no `{key}` line in its output", script.display())
                })
        })
        .collect()
}

fn phase(a: PhaseArgs) -> Result<()> {
    let axis = Axis {
        lo: -1.0,
        hi: 2.0,
        count: a.n,
    };
    let grid = Grid::new(&axis, &axis);
    let settings = SolveSettings {
        iters: a.iters,
        ..SolveSettings::default()
    };
    let time = |p: &crate::linear::Problem| {
        (0..a.repeat.max(1))
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(grid.solve(p, &settings, &|_| {}));
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let px = grid.len() as f64;
    let threads = rayon::current_num_threads();
    let ours = time(&baird::problem());
    println!(
        "phase-diagram baird {}x{} T={} ({threads} threads): {ours:.4} s, {:.0} pixels/s",
        a.n,
        a.n,
        a.iters,
        px / ours
    );
    if a.python != "none" {
        let peer_args = vec![a.n.to_string(), a.iters.to_string()];
        let peer = (0..a.repeat.max(1))
            .map(|_| run_peer(&a.python, &a.peer, &peer_args, "compute_seconds"))
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .fold(f64::INFINITY, f64::min);
        println!(
            "peer phase_numpy_power.py {}x{} T={}: {peer:.4} s, {:.0} pixels/s",
            a.n,
            a.n,
            a.iters,
            px / peer
        );
        println!("ratio (peer / crossnorm): {:.1}x", peer / ours);
    }
    let rb = random::random_baird(64, random::FeatureDist::Gaussian, 1).to_problem()?;
    let t64 = time(&rb);
    println!(
        "phase-diagram random-baird k=64 {}x{} T={}: {t64:.4} s, {:.0} pixels/s",
        a.n,
        a.n,
        a.iters,
        px / t64
    );
    Ok(())
}
