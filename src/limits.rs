//! The stated limits of every command (docs/cli.md, "Limits"): sizes are checked
//! against them before anything is allocated, so a huge value is a one-line error
//! (exit 2) naming the flag, never an allocation abort or a panic.
//!
//! The limits are far above what any run here needs and far below what would exhaust
//! the memory of a workstation; each comment gives what a value at the limit costs.

use anyhow::{bail, Result};

/// Worker threads (`--threads`): more than any machine this runs on has cores.
pub const MAX_THREADS: usize = 1024;

/// Points along one grid axis (`--alpha a:b:n`, `--beta`, …).
pub const MAX_AXIS_POINTS: usize = 100_000;

/// Pixels of one phase diagram (all axes multiplied): 10⁸ pixels are 0.8 GB per
/// float64 map, and a run keeps a few maps.
pub const MAX_GRID_PIXELS: usize = 100_000_000;

/// Bytes that one problem's rows (weights, φ, φ′, rewards) may take: 8 GiB.
pub const MAX_PROBLEM_BYTES: u128 = 8 << 30;

/// States, features or actions of one random MDP (`stress --states/--features/--actions`,
/// `random_baird(k)`): a dense 10⁴-state MDP's transition matrix is 0.8 GB.
pub const MAX_MDP_DIM: usize = 10_000;

/// Features k of one problem: the solver keeps a few k × k float64 matrices per
/// thread (134 MB each at the limit).
pub const MAX_FEATURES: usize = 4096;

/// Random MDPs of one stress sweep (`--count`) and points of one `--line`.
pub const MAX_COUNT: u64 = 1_000_000_000;

/// Bootstrap resamples of `report --reps`.
pub const MAX_REPS: usize = 10_000_000;

/// Transitions of a replay buffer (`--buffer-capacity`): 10⁸ Hopper transitions are
/// about 10 GB of f32.
pub const MAX_BUFFER_CAPACITY: usize = 100_000_000;

/// Units of one hidden layer (`--critic-hidden`, `--actor-hidden`).
pub const MAX_HIDDEN_UNITS: usize = 65_536;

/// Bytes one network's weights may take: 4 GiB of f32.
pub const MAX_NETWORK_BYTES: u128 = 4 << 30;

/// Largest magnitude of any number in a problem (features, next features, rewards,
/// θ₀, moments, weights). The solver multiplies a handful of such numbers together
/// (moments are products of two features, a squaring of I + ηÂ multiplies two moments,
/// V̄ multiplies a feature by θ): at 10⁵⁰ each such product stays below float64's
/// 1.8·10³⁰⁸, so the rescaled power path never meets an infinity. A θ₀ entry of 10³⁰⁰
/// made V̄(θ₀) overflow, every pixel −708 and the heatmap's range infinite.
pub const MAX_PROBLEM_MAGNITUDE: f64 = 1e50;

/// The thread count of `--threads` (Python `threads=`) if it is valid: 1 to
/// [`MAX_THREADS`].
pub fn check_threads(t: usize) -> Result<usize> {
    if t == 0 {
        bail!("--threads: value 0 is invalid, expected a positive integer");
    }
    at_most("--threads", t, MAX_THREADS)
}

/// `value` of `flag` is at most `max`, else the one-line error
/// "FLAG: value V exceeds the limit of MAX (docs/cli.md, Limits)".
pub fn at_most<T: PartialOrd + std::fmt::Display>(flag: &str, value: T, max: T) -> Result<T> {
    if value > max {
        bail!("{flag}: value {value} exceeds the limit of {max} (docs/cli.md, Limits)");
    }
    Ok(value)
}

/// The product of `dims` (checked), at most `max`: the size of an allocation described
/// by `what` (e.g. "the grid (α × β)").
pub fn product_at_most(flag: &str, what: &str, dims: &[usize], max: usize) -> Result<usize> {
    let mut n: u128 = 1;
    for &d in dims {
        n = n.saturating_mul(d as u128);
    }
    if n > max as u128 {
        bail!("{flag}: {what} has {n} elements, above the limit of {max} (docs/cli.md, Limits)");
    }
    Ok(n as usize)
}

/// Rows of one minibatch (`train --batch-size`, `--stats-batch`).
pub const MAX_BATCH_ROWS: usize = 1 << 20;

/// Activations of one layer for one minibatch (rows, twice the batch for a CrossNorm
/// pass, × the widest hidden layer): 2³⁰ f32 are 4 GiB, and a pass keeps a few layers.
pub const MAX_ACTIVATIONS: usize = 1 << 30;

/// Bytes one replay buffer may reserve (capacity × (2 obs + action + 2) f32): 64 GiB.
pub const MAX_BUFFER_BYTES: u128 = 64 << 30;

/// Runs of one `fixed-buffer` study (variants × `--seeds`).
pub const MAX_STUDY_RUNS: u128 = 100_000;

/// Logged points of one `fixed-buffer` study (runs × (`--updates` / `--log-every` + 1)):
/// 10⁸ points are 2.4 GB.
pub const MAX_LOG_POINTS: u128 = 100_000_000;

/// Numbers in one random MDP of `stress` (transitions n·A·n, features n·k or n·A·k,
/// rewards and policies): 10⁸ are 0.8 GB of f64, held once per worker thread.
pub const MAX_MDP_ENTRIES: usize = 100_000_000;

/// Points of one stress sweep (`--points` and `--line` together): each point is a
/// column of every rates array and one growth rate per MDP.
pub const MAX_POINTS: usize = 1_000_000;

/// Growth rates (and λ*) one stress run or merge holds in memory: MDPs of its slice ×
/// points × families (× 2 with `--lambda-star`); 2³⁰ are 8 GiB of f64.
pub const MAX_STRESS_VALUES: u128 = 1 << 30;

/// Tasks of one `sweep` (`--shards`, `--tiles`, presets × envs × seeds): sweep.json
/// holds each task's command line.
pub const MAX_TASKS: usize = 100_000;

/// Seconds between two looks of `sweep wait --poll` at the queue: a day.
pub const MAX_POLL_SECONDS: f64 = 86_400.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_most_names_the_flag_and_both_values() {
        assert_eq!(at_most("--reps", 5usize, 10).unwrap(), 5);
        let e = at_most("--reps", 11usize, 10).unwrap_err().to_string();
        assert_eq!(
            e,
            "--reps: value 11 exceeds the limit of 10 (docs/cli.md, Limits)"
        );
    }

    #[test]
    fn product_does_not_overflow() {
        let e = product_at_most("--alpha", "the grid", &[usize::MAX, usize::MAX], 100)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("--alpha: the grid has "), "{e}");
        assert_eq!(
            product_at_most("--alpha", "the grid", &[3, 4], 100).unwrap(),
            12
        );
    }
}
