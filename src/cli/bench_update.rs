//! `crossnorm bench update`: gradient updates per second on synthetic Walker2d-sized
//! data (obs 17, action 6, 100 000 random transitions), with the network sizes of
//! the PyTorch peer td3_torch.py (256-256, batch 256, Adam 3e-4), beside that peer run
//! in the same invocation.
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Args as ClapArgs;
use rand::{Rng, SeedableRng};

use crate::rl::agent::Agent;
use crate::rl::buffer::{Batch, ReplayBuffer};
use crate::rl::presets;

#[derive(ClapArgs, Debug, Clone)]
pub struct UpdateArgs {
    /// Presets to time, comma-separated (network sizes, batch and learning rates are set
    /// to the peer's; normalization, targets and the rest come from the preset).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "td3,td3-crossnorm,td3-crossrenorm"
    )]
    pub preset: Vec<String>,
    /// Timed updates per preset (after 200 warm-up updates, as the peer).
    #[arg(long, default_value_t = 2000)]
    pub updates: usize,
    /// Repetitions; the best is reported, for crossnorm and the peer alike.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Python with torch for the peer; `none` skips it.
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// The peer script.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/peers/td3_torch.py"))]
    pub peer: PathBuf,
}

const OBS: usize = 17;
const ACT: usize = 6;

/// Updates per second of `preset` at the peer's sizes; also returns the GEMM flops of
/// one update (for the fraction of the GEMM-bound limit).
pub fn time_preset(name: &str, updates: usize) -> Result<f64> {
    let mut c = presets::preset(name)?;
    c.actor_hidden = vec![256, 256];
    c.critic_hidden = vec![256, 256];
    c.batch_size = 256;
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
    let t = Instant::now();
    for _ in 0..updates {
        std::hint::black_box(step(&mut agent, &mut rng));
    }
    Ok(updates as f64 / t.elapsed().as_secs_f64())
}

/// Multiply-add flops ×2 of the GEMMs of one TD3 update at the peer's sizes (average
/// over the policy delay of 2): forward N·in·out·2, backward twice that (dW and dX).
pub fn td3_gemm_flops() -> f64 {
    let b = 256.0;
    let net = |sizes: &[f64]| sizes.windows(2).map(|w| w[0] * w[1]).sum::<f64>() * 2.0 * b;
    let actor = net(&[17.0, 256.0, 256.0, 6.0]);
    let critic = net(&[23.0, 256.0, 256.0, 1.0]);
    // Critic step: target actor fwd, 2 target critics fwd, 2 critics fwd + bwd.
    let critic_step = actor + 2.0 * critic + 2.0 * critic * 3.0;
    // Actor step (every 2nd): actor fwd + bwd, critic 1 fwd + bwd.
    let actor_step = actor * 3.0 + critic * 3.0;
    critic_step + actor_step / 2.0
}

pub fn run(a: UpdateArgs) -> Result<()> {
    let flops = td3_gemm_flops();
    let mut td3_ups = None;
    for name in &a.preset {
        let ups = (0..a.repeat.max(1))
            .map(|_| time_preset(name, a.updates))
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .fold(0.0, f64::max);
        if name == "td3" {
            td3_ups = Some(ups);
            println!(
                "crossnorm {name:<22} {ups:8.1} updates/s  ({:.1} GFLOP/s of GEMM, {:.0}% of a 250 GFLOP/s core)",
                ups * flops / 1e9,
                100.0 * ups * flops / 250e9
            );
        } else {
            println!("crossnorm {name:<22} {ups:8.1} updates/s");
        }
    }
    if a.python != "none" {
        let peer = (0..a.repeat.max(1))
            .map(|_| {
                super::bench::run_peer(
                    &a.python,
                    &a.peer,
                    &[a.updates.to_string()],
                    "updates_per_second",
                )
            })
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .fold(0.0, f64::max);
        println!("peer td3_torch.py (PyTorch, 2 threads) {peer:8.1} updates/s");
        if let Some(ours) = td3_ups {
            println!("ratio td3 (crossnorm / peer): {:.2}x", ours / peer);
        }
    }
    Ok(())
}
