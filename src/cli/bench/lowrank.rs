//! `crossnorm bench lowrank`: one problem's phase diagram by the full eigenvalue path,
//! the low-rank rate path and the spectral path, with their differences.

use std::time::Instant;

use anyhow::{bail, Result};
use clap::Args as ClapArgs;

use crate::linear::{Axis, Grid, SolveSettings};

#[derive(ClapArgs, Debug, Clone)]
pub struct LowrankArgs {
    /// A problem.json (e.g. from `crossnorm features`), an MDP file, or a built-in.
    #[command(flatten)]
    pub source: crate::cli::phase_diagram::ProblemArgs,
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

pub fn lowrank(a: LowrankArgs) -> Result<()> {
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
