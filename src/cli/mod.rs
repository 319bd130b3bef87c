//! Command-line interface: one file per subcommand, each with a clap `Args` struct.
use clap::{Parser, Subcommand};

pub mod bench;

pub mod export_mdp;
pub mod features;
pub mod fixed_buffer;
pub mod phase_diagram;
pub mod plot;
pub mod presets;
pub mod report;
pub mod sampled;
pub mod stress;
pub mod sweep;
pub mod train;

/// `merge DIR... --out DIR` of `phase-diagram` (its `--tile` runs) and `stress` (its
/// `--shard` runs).
#[derive(clap::Args, Debug, Clone)]
pub struct MergeArgs {
    /// Output directories of the runs to merge.
    #[arg(required = true)]
    pub dirs: Vec<std::path::PathBuf>,
    /// Output directory of the merged result.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

/// crossnorm: where off-policy TD diverges, and why feature normalization fixes it.
#[derive(Parser, Debug)]
#[command(name = "crossnorm", version, about, long_about = None)]
pub struct Cli {
    /// Worker threads for parallel sweeps (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    #[command(subcommand)]
    pub command: Command,
}

// Parsed once per process: boxing the large variants would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand, Debug)]
pub enum Command {
    /// ln V̄ heatmap of expected TD(0) over an (α, β) grid of recentering mixtures.
    PhaseDiagram(phase_diagram::Args),
    /// Throughput benchmarks beside the peer scripts in benches/peers.
    #[command(subcommand)]
    Bench(bench::Which),
    /// Write a built-in problem (baird, random-baird) as an MDP file.
    ExportMdp(export_mdp::Args),
    /// Random-MDP stress sweeps: divergence fractions per (α, β) point, counterexamples.
    Stress(stress::Args),
    /// Minibatch TD(0) with estimated recentering over an (α, β) grid, S seeds a pixel,
    /// beside the expected update's verdict.
    Sampled(sampled::Args),
    /// Train DDPG / TD3 / SAC with a normalized critic (a preset of the paper's Table 1).
    Train(train::Args),
    /// The training presets: a Table 1-style list, or every field of one.
    Presets(presets::Args),
    /// Figures of training runs (learning curves).
    #[command(subcommand)]
    Plot(plot::Which),
    /// Statistics of training runs: final return and AUC with IQM and bootstrap intervals.
    Report(report::Args),
    /// A trained critic's last-layer features over a replay buffer, as a problem.json.
    Features(features::Args),
    /// DDPG without target networks on a fixed buffer: ln mean |Q| per critic norm (Fig. 5).
    FixedBuffer(fixed_buffer::Args),
    /// Many training runs, stress shards or phase-diagram tiles, on this machine or as a
    /// Slurm job array, preemption-safe; status, wait, collect.
    Sweep(sweep::Args),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    // One level of parallelism: rayon over pixels / MDPs, faer inside sequential.
    faer::set_global_parallelism(faer::Par::Seq);
    if let Some(t) = cli.threads {
        crate::limits::check_threads(t)?;
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .ok();
    }
    match cli.command {
        Command::PhaseDiagram(args) => phase_diagram::run(args),
        Command::Stress(args) => stress::run(args),
        Command::Sampled(args) => sampled::run(args),
        Command::ExportMdp(args) => export_mdp::run(args),
        Command::Bench(which) => bench::run(which),
        Command::Train(args) => train::run(args),
        Command::Presets(args) => presets::run(args),
        Command::Plot(which) => plot::run(which),
        Command::Report(args) => report::run(args),
        Command::Features(args) => features::run(args),
        Command::FixedBuffer(args) => fixed_buffer::run(args),
        Command::Sweep(args) => sweep::run(args),
    }
}
