//! `crossnorm bench phase`: Baird's phase diagram against
//! benches/peers/phase_numpy_power.py, and a 64-feature random-baird grid.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Args as ClapArgs;

use super::peer::run_peer;
use crate::linear::{baird, random, Axis, Grid, SolveSettings};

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

pub fn phase(a: PhaseArgs) -> Result<()> {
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
