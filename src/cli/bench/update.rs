//! `crossnorm bench update`: gradient updates per second on synthetic Walker2d-sized
//! data (obs 17, action 6, 100 000 random transitions), beside the PyTorch peer
//! `benches/peers/td3_torch.py` run in the same invocation at the same sizes, batch and
//! thread count (`--threads`, rayon: the twin critics run on two threads).
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use clap::Args as ClapArgs;
use rand::{Rng, SeedableRng};

use crate::rl::agent::Agent;
use crate::rl::buffer::{Batch, ReplayBuffer};
use crate::rl::presets::{self, Algo, CriticNorm};

#[derive(ClapArgs, Debug, Clone)]
pub struct UpdateArgs {
    /// Presets to time, comma-separated (network sizes, batch and learning rates are set
    /// by the flags below; normalization, targets and the rest come from the preset).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "td3,td3-crossnorm,td3-crossrenorm"
    )]
    pub preset: Vec<String>,
    /// Hidden widths of actor and critics (Fig. 3 / Fig. 2 of the paper: 400,300).
    #[arg(long, value_delimiter = ',', default_value = "256,256")]
    pub hidden: Vec<usize>,
    /// Minibatch size (Fig. 3 TD3: 256; Fig. 2 DDPG: 100).
    #[arg(long, default_value_t = 256)]
    pub batch_size: usize,
    /// Timed updates per preset (after 200 warm-up updates, as the peer).
    #[arg(long, default_value_t = 2000)]
    pub updates: usize,
    /// Repetitions; the best is reported, for crossnorm and the peer alike.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Python with torch for the peer (default: $CROSSNORM_PEER_PYTHON, else python3);
    /// `none` skips it.
    #[arg(long)]
    pub python: Option<String>,
    /// Folder of the peer scripts.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/peers"))]
    pub peer_dir: PathBuf,
}

const OBS: usize = 17;
const ACT: usize = 6;

/// Seconds of CPU time this process has used (user + system, all threads), from
/// /proc/self/stat; `None` where that is not readable. On a shared machine updates per
/// CPU-second are steadier than wall-clock rates.
pub fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesized command name; utime and stime are the 12th and 13th.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0) // USER_HZ is 100 on Linux
}

/// One timing: updates per wall-clock second and per CPU-second.
#[derive(Clone, Copy, Debug)]
pub struct Rate {
    pub wall: f64,
    pub cpu: Option<f64>,
}

/// Updates per second of `name` at the given sizes.
pub fn time_preset(
    name: &str,
    hidden: &[usize],
    batch_size: usize,
    updates: usize,
) -> Result<Rate> {
    let mut c = presets::preset(name)?;
    c.actor_hidden = hidden.to_vec();
    c.critic_hidden = hidden.to_vec();
    c.batch_size = batch_size;
    c.actor_lr = 3e-4;
    c.critic_lr = 3e-4;
    if c.stats_batch.is_some() {
        c.stats_batch = Some(2048);
    }
    c.validate()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let n = 100_000;
    let mut buffer = ReplayBuffer::new(OBS, ACT, n);
    let normal = |rng: &mut rand_chacha::ChaCha8Rng, k: usize| {
        (0..k)
            .map(|_| rng.sample::<f32, _>(rand_distr::StandardNormal))
            .collect::<Vec<_>>()
    };
    for _ in 0..n {
        let (o, o2, r) = (
            normal(&mut rng, OBS),
            normal(&mut rng, OBS),
            normal(&mut rng, 1)[0],
        );
        let a: Vec<f32> = (0..ACT).map(|_| rng.random_range(-1.0..1.0)).collect();
        buffer.push(&o, &a, r, &o2, false);
    }
    let mut agent = Agent::new(&c, OBS, ACT, &mut rng);
    let mut batch = Batch::new(c.batch_size, OBS, ACT);
    let mut big = c.stats_batch.map(|m| Batch::new(m, OBS, ACT));
    let mut step = |agent: &mut Agent, rng: &mut rand_chacha::ChaCha8Rng| match &mut big {
        Some(big) => {
            buffer.sample(rng, big);
            let b = batch.size;
            batch.obs.copy_from_slice(&big.obs[..b * OBS]);
            batch.action.copy_from_slice(&big.action[..b * ACT]);
            batch.reward.copy_from_slice(&big.reward[..b]);
            batch.next_obs.copy_from_slice(&big.next_obs[..b * OBS]);
            batch.not_done.copy_from_slice(&big.not_done[..b]);
            agent.update(&batch, Some(big), rng)
        }
        None => {
            buffer.sample(rng, &mut batch);
            agent.update(&batch, None, rng)
        }
    };
    for _ in 0..200 {
        step(&mut agent, &mut rng);
    }
    let cpu0 = cpu_seconds();
    let t = Instant::now();
    for _ in 0..updates {
        std::hint::black_box(step(&mut agent, &mut rng));
    }
    let wall = t.elapsed().as_secs_f64();
    let cpu = cpu0
        .zip(cpu_seconds())
        .map(|(a, b)| b - a)
        .filter(|&s| s > 0.0)
        .map(|s| updates as f64 / s);
    Ok(Rate {
        wall: updates as f64 / wall,
        cpu,
    })
}

/// Flops (2 per multiply-add) of the GEMMs of one update of `algo` (TD3 or DDPG) at
/// the given hidden widths and batch, on obs 17 / action 6: forward N·in·out·2,
/// backward twice that (dW and dX). TD3: target actor and both target critics forward,
/// both critics forward + backward, and every second update the actor step (actor
/// forward + backward, critic 1 forward + backward); DDPG: one critic, actor every
/// update.
///
/// With `concatenated` (CrossNorm and CrossRenorm without target networks) there is no
/// target-critic pass: each critic runs forward and backward over the 2N rows
/// [(s, a); (s′, a′)], the target half receiving gradient through the shared statistics.
pub fn gemm_flops(algo: Algo, hidden: &[usize], batch: usize, concatenated: bool) -> f64 {
    let b = batch as f64;
    let net = |input: usize, out: usize| {
        let sizes: Vec<f64> = [&[input][..], hidden, &[out]]
            .concat()
            .into_iter()
            .map(|v| v as f64)
            .collect();
        sizes.windows(2).map(|w| w[0] * w[1]).sum::<f64>() * 2.0 * b
    };
    let actor = net(OBS, ACT);
    let critic = net(OBS + ACT, 1);
    let (critics, actor_every) = match algo {
        Algo::Td3 => (2.0, 2.0),
        _ => (1.0, 1.0),
    };
    let critic_step = if concatenated {
        actor + critics * critic * 2.0 * 3.0
    } else {
        actor + critics * critic + critics * critic * 3.0
    };
    let actor_step = actor * 3.0 + critic * 3.0;
    critic_step + actor_step / actor_every
}

/// One core's f32 FMA peak, GFLOP/s: two FMA pipes of the detected SIMD width (512
/// bits with AVX-512F, 256 with AVX2 + FMA, else 128) at the measured clock
/// ([`super::phase::measured_clock_hz`]), 2 flops per FMA. An upper bound: cores whose
/// AVX-512 runs on 256-bit pipes (Zen 4) reach half of it.
pub fn core_peak_gflops() -> f64 {
    let bits = match crate::linear::solve::kernel_name() {
        "avx512" => 512.0,
        "avx2" => 256.0,
        _ => 128.0,
    };
    2.0 * (bits / 32.0) * 2.0 * super::phase::measured_clock_hz() / 1e9
}

/// faer's own single-thread f32 GEMM rate, GFLOP/s, measured here: (at 1024 × 1024 ×
/// 1024, at the update's GEMM shapes). The second is the limit a trainer built on faer
/// can reach at these sizes: every forward (N × in)·(in × out) and both backward
/// products (xᵀ·G and G·Wᵀ) of each actor and critic layer, timed back to back.
pub fn measured_gemm_limit(hidden: &[usize], batch: usize) -> (f64, f64) {
    use faer::linalg::matmul::matmul;
    use faer::{Accum, Mat, Par};
    fn rate(shapes: &[(usize, usize, usize)], min_seconds: f64) -> f64 {
        let mut mats: Vec<(Mat<f32>, Mat<f32>, Mat<f32>)> = shapes
            .iter()
            .map(|&(m, k, n)| {
                (
                    Mat::from_fn(m, k, |i, j| ((i * 7 + j * 3) % 11) as f32 * 0.1),
                    Mat::from_fn(k, n, |i, j| ((i * 5 + j) % 13) as f32 * 0.1),
                    Mat::zeros(m, n),
                )
            })
            .collect();
        let flops: f64 = shapes
            .iter()
            .map(|&(m, k, n)| 2.0 * (m * k * n) as f64)
            .sum();
        let round = |mats: &mut Vec<(Mat<f32>, Mat<f32>, Mat<f32>)>| {
            for (a, b, c) in mats.iter_mut() {
                matmul(
                    c.as_mut(),
                    Accum::Replace,
                    a.as_ref(),
                    b.as_ref(),
                    1.0,
                    Par::Seq,
                );
            }
        };
        round(&mut mats);
        let (mut rounds, t) = (0usize, Instant::now());
        while rounds < 3 || t.elapsed().as_secs_f64() < min_seconds {
            round(&mut mats);
            rounds += 1;
        }
        std::hint::black_box(&mats);
        rounds as f64 * flops / t.elapsed().as_secs_f64() / 1e9
    }
    (
        rate(&[(1024, 1024, 1024)], 1.0),
        rate(&update_shapes(hidden, batch), 1.0),
    )
}

/// The update's GEMM shapes (M, K, N): every forward (N × in)·(in × out) and both
/// backward products (xᵀ·G and G·Wᵀ) of each actor and critic layer.
pub fn update_shapes(hidden: &[usize], batch: usize) -> Vec<(usize, usize, usize)> {
    let mut shapes = Vec::new();
    for (input, output) in [(OBS, ACT), (OBS + ACT, 1)] {
        let sizes = [&[input][..], hidden, &[output]].concat();
        for w in sizes.windows(2) {
            let (i, o) = (w[0], w[1]);
            shapes.push((batch, i, o)); // forward x·W
            shapes.push((i, batch, o)); // dW = xᵀ·G
            shapes.push((batch, o, i)); // dX = G·Wᵀ
        }
    }
    shapes
}

pub fn run(a: UpdateArgs) -> Result<()> {
    let threads = rayon::current_num_threads();
    let hidden_s = super::peer::widths(&a.hidden);
    println!(
        "bench update: hidden {hidden_s}, batch {}, {} updates, {threads} thread(s), best of {}",
        a.batch_size,
        a.updates,
        a.repeat.max(1)
    );
    let (square, at_shapes) = measured_gemm_limit(&a.hidden, a.batch_size);
    println!(
        "faer f32 GEMM, 1 thread, measured now: {square:.1} GFLOP/s at 1024³, {at_shapes:.1} GFLOP/s at this update's layer shapes"
    );
    let mut reference: Option<(Algo, f64)> = None;
    for name in &a.preset {
        let preset = presets::preset(name)?;
        let algo = preset.algo;
        let mut best: Option<Rate> = None;
        for _ in 0..a.repeat.max(1) {
            let r = time_preset(name, &a.hidden, a.batch_size, a.updates)?;
            if best.is_none_or(|b| r.wall > b.wall) {
                best = Some(r);
            }
        }
        let r = best.expect("at least one repetition");
        let cpu = r
            .cpu
            .map(|c| format!(", {c:.1} per CPU-second"))
            .unwrap_or_default();
        if matches!(algo, Algo::Td3 | Algo::Ddpg) && (name == "td3" || name == "ddpg") {
            let flops = gemm_flops(algo, &a.hidden, a.batch_size, false);
            let gflops = r.wall * flops / 1e9;
            let peak = core_peak_gflops();
            println!(
                "crossnorm {name:<22} {:8.1} updates/s{cpu}  ({:.2} GFLOP per update, {gflops:.1} GFLOP/s, {:.0}% of the {:.0} GFLOP/s f32 FMA peak of {threads} core(s) ({} kernel width, 2 FMA pipes, measured clock), {:.0}% of faer's measured rate at these shapes on {threads} core(s))",
                r.wall,
                flops / 1e9,
                100.0 * gflops / (peak * threads as f64),
                peak * threads as f64,
                crate::linear::solve::kernel_name(),
                100.0 * gflops / (at_shapes * threads as f64),
            );
            if reference.is_none() {
                reference = Some((algo, r.wall));
            }
        } else {
            let concatenated = !preset.target_networks
                && preset.stats_batch.is_none()
                && matches!(
                    preset.critic_norm,
                    CriticNorm::CrossNorm | CriticNorm::CrossRenorm | CriticNorm::CrossNormMeanOnly
                );
            // The ratio its GEMM flops allow: td3's flops over this preset's.
            let bound = (concatenated && matches!(algo, Algo::Td3 | Algo::Ddpg)).then(|| {
                gemm_flops(algo, &a.hidden, a.batch_size, false)
                    / gemm_flops(algo, &a.hidden, a.batch_size, true)
            });
            let rel = reference
                .map(|(ref_algo, base)| {
                    let bound = bound
                        .filter(|_| ref_algo == algo)
                        .map(|b| format!("; its GEMM flops allow at most {b:.2}x"))
                        .unwrap_or_default();
                    format!("  ({:.2}x the first td3/ddpg row{bound})", r.wall / base)
                })
                .unwrap_or_default();
            println!("crossnorm {name:<22} {:8.1} updates/s{cpu}{rel}", r.wall);
        }
    }
    let python = super::peer::peer_python(&a.python);
    if python != "none" {
        // The GEMM ceiling of a vendor BLAS on this CPU, next to faer's measured above.
        let shapes = update_shapes(&a.hidden, a.batch_size)
            .iter()
            .map(|(m, k, n)| format!("{m},{k},{n}"))
            .collect::<Vec<_>>()
            .join(";");
        let gemm = super::peer::run_peer_keys(
            &python,
            &a.peer_dir.join("gemm_torch.py"),
            &["--shapes".to_string(), shapes],
            &["gemm_square_gflops", "gemm_shapes_gflops"],
        )?;
        println!(
            "peer gemm_torch.py (PyTorch f32 GEMM, 1 thread): {:.1} GFLOP/s at 1024³, {:.1} GFLOP/s at this update's layer shapes (faer: {square:.1}, {at_shapes:.1})",
            gemm[0], gemm[1]
        );
        let Some((algo, ours)) = reference else {
            bail!("--preset: the peer times td3 or ddpg; name one of them to compare");
        };
        let algo_s = if algo == Algo::Td3 { "td3" } else { "ddpg" };
        let script = a.peer_dir.join("td3_torch.py");
        let args: Vec<String> = [
            "--updates",
            &a.updates.to_string(),
            "--threads",
            &threads.to_string(),
            "--hidden",
            &hidden_s,
            "--batch-size",
            &a.batch_size.to_string(),
            "--algo",
            algo_s,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let peer = (0..a.repeat.max(1))
            .map(|_| super::peer::run_peer(&python, &script, &args, "updates_per_second"))
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .fold(0.0, f64::max);
        println!(
            "peer td3_torch.py --algo {algo_s} (PyTorch, {threads} thread(s)) {peer:8.1} updates/s"
        );
        println!("ratio {algo_s} (crossnorm / peer): {:.2}x", ours / peer);
    }
    Ok(())
}
