//! `crossnorm bench phase`: Baird's phase diagram against
//! benches/peers/phase_numpy_power.py, and a 64-feature random-baird grid.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Args as ClapArgs;

use super::peer::run_peer;
use crate::linear::{
    baird, random, Algorithm, AlgorithmProblem, AlgorithmSettings, Axis, Grid, Prepared,
    SolveSettings,
};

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
    // The algorithms beyond TD(0) on the same grid, and their time over TD(0)'s.
    let baird = baird::problem();
    for name in ["td-lambda", "etd", "tdc", "gtd2", "target"] {
        let settings_a = AlgorithmSettings::new(Algorithm::parse(name).expect("known algorithm"));
        let ap = AlgorithmProblem::new(&baird, settings_a, 0.0).map_err(anyhow::Error::msg)?;
        let prepared = Prepared::for_algorithm(&baird, 0.0, Some(ap));
        let t = (0..a.repeat.max(1))
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(grid.solve_prepared(&prepared, &settings, &|_| {}));
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min);
        println!(
            "phase-diagram baird --algorithm {name} {}x{} T={}: {t:.4} s, {:.1}x td0",
            a.n,
            a.n,
            a.iters,
            t / ours
        );
    }
    // The squaring kernel against its FMA bound at the measured clock.
    let kernel = crate::linear::solve::kernel_name();
    let hz = measured_clock_hz();
    // Doubles per FMA instruction of the kernel; two FMA pipes of that width assumed.
    let width = match kernel {
        "avx512" => 8.0,
        "avx2" => 4.0,
        _ => 1.0,
    };
    println!(
        "kernel {kernel}; clock {:.2} GHz (measured: a chain of dependent 1-cycle decrements)",
        hz / 1e9
    );
    for (what, n) in [("td0 baird", 7), ("tdc/gtd2/target baird", 14)] {
        let (secs, fmas) = crate::linear::solve::time_squarings(n, 50 * a.repeat.max(1));
        let cycles = secs * hz / 16.0;
        let bound = fmas as f64 / (2.0 * width);
        println!(
            "squaring ({what}, {}x{} augmented): {cycles:.0} cycles per pixel-squaring, FMA bound {bound:.0} ({fmas} FMAs on 2 pipes of {width} doubles): {:.2}x the bound",
            n + 1,
            n + 1,
            cycles / bound
        );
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

/// Core clock in Hz under the current load: a loop of dependent decrements, one cycle
/// each (the decrement's latency; the branch fuses with it), timed for about 0.1 s.
pub fn measured_clock_hz() -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        let iters: u64 = 300_000_000;
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let t = Instant::now();
            let mut n = iters;
            // SAFETY: a register-only loop; no memory is touched.
            unsafe {
                std::arch::asm!("2:", "dec {0}", "jnz 2b", inout(reg) n, options(nomem, nostack));
            }
            std::hint::black_box(n);
            best = best.min(t.elapsed().as_secs_f64());
        }
        iters as f64 / best
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        f64::NAN
    }
}
