//! TD3 (Fujimoto et al. 2018): twin critics with the clipped double-Q target, target
//! policy smoothing and delayed actor / target updates — `TD3.py` as one update
//! function, with the critic normalizations of the CrossNorm paper (see
//! [`super::agent`] for how each normalization runs the critic).

use faer::Mat;
use serde::{Deserialize, Serialize};

use super::presets::Config;
use super::update::{smooth, stats_inputs, Core, UpdateBatch, UpdateStats};

/// A TD3 agent: the shared [`Core`] with twin critics, and the target smoothing noise
/// and policy delay; built by [`Agent::new`](super::agent::Agent::new).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Td3 {
    /// Flattened: the checkpoint keeps the agent's fields at its top level.
    #[serde(flatten)]
    pub core: Core,
    policy_noise: f64,
    noise_clip: f64,
    policy_delay: usize,
}

impl Td3 {
    /// `core` with `config`'s target smoothing and policy delay.
    pub fn new(config: &Config, core: Core) -> Self {
        Self {
            core,
            policy_noise: config.policy_noise,
            noise_clip: config.noise_clip,
            policy_delay: config.policy_delay,
        }
    }

    /// a′ = clip(π′(s′) + clip(N(0, σ), −c, c), −1, 1), π′ the target actor if any.
    fn next_action(&mut self, next_obs: &Mat<f32>, rng: &mut impl rand::Rng) -> Mat<f32> {
        let mut a = self.core.target_action(next_obs);
        smooth(&mut a, self.policy_noise, self.noise_clip, rng);
        a
    }

    /// One TD3 update.
    pub fn update(&mut self, input: &UpdateBatch, rng: &mut impl rand::Rng) -> UpdateStats {
        self.core.updates += 1;
        let (batch, m) = (input.batch, &input.mats);

        // Critic. Target policy smoothing, then the clipped double-Q target
        //   y = r + γ · not_done · min(Q₁′(s′, a′), Q₂′(s′, a′)),
        // and L = Σₖ mean (Qₖ(s, a) − y)².
        let next_action = self.next_action(&m.next_obs, rng);
        let stats = stats_inputs(input.stats, |next_obs| self.next_action(next_obs, rng));
        let (q, q_next) = self.core.critic_values(m, &next_action, stats);
        let gamma = self.core.gamma();
        let y: Vec<f32> = (0..batch.size)
            .map(|i| {
                let target_q = q_next[0][i].min(q_next[1][i]);
                batch.reward[i] + gamma * batch.not_done[i] * target_q
            })
            .collect();
        let critic = self.core.critic_regression(&q, &y);

        // Delayed actor: L = −mean Q₁(s, π(s)) (critic in eval mode), then Polyak targets.
        let mut actor_loss = None;
        if self.core.updates.is_multiple_of(self.policy_delay as u64) {
            actor_loss = Some(self.core.deterministic_actor_step(&m.obs));
            self.core.polyak();
        }
        UpdateStats {
            actor_loss,
            ..critic
        }
    }
}

/// TD3's two additions to DDPG against their definitions (Fujimoto et al. 2018, §5.3 and
/// `TD3.py`): the target action a′ = clip(π′(s′) + clip(ε, −c, c), −1, 1) with
/// ε ~ N(0, σ²) drawn per entry (σ = `policy_noise`, c = `noise_clip`, actions normalized
/// to [−1, 1]), and the policy delay: update t (counted from 1) steps the critics, and
/// the actor and every target network only when t is a multiple of d = `policy_delay`.
#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Module;
    use crate::rl::agent::Agent;
    use crate::rl::buffer::Batch;
    use crate::rl::presets;
    use crate::rl::update::BatchMats;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn td3(config: &presets::Config, obs: usize, act: usize, seed: u64) -> Td3 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        match Agent::new(config, obs, act, &mut rng) {
            Agent::Td3(a) => a,
            _ => unreachable!(),
        }
    }

    fn config(hidden: usize) -> presets::Config {
        let mut c = presets::preset("td3").unwrap();
        c.actor_hidden = vec![hidden];
        c.critic_hidden = vec![hidden, hidden];
        c
    }

    /// A TD3 agent over |S| = 2, |A| = 3 whose target actor is the constant
    /// π′(s′) = (tanh b₀, tanh 0, tanh −b₀) = (0.9, 0, −0.9), b₀ = atanh 0.9 (the last
    /// Linear's weights zeroed, its bias set), with smoothing σ, c.
    fn constant_target(sigma: f64, clip: f64) -> (Td3, [f32; 3]) {
        let mut agent = td3(&config(4), 2, 3, 1);
        agent.policy_noise = sigma;
        agent.noise_clip = clip;
        let b0 = 0.9f32.atanh();
        let target = agent.core.actor_target.as_mut().unwrap();
        let last = target
            .layers_mut()
            .iter_mut()
            .rev()
            .find(|l| !l.params().is_empty())
            .unwrap();
        let p = last.params_mut();
        let bias = p.len() - 3;
        p.iter_mut().for_each(|v| *v = 0.0);
        p[bias..].copy_from_slice(&[b0, 0.0, -b0]);
        (agent, [b0.tanh(), 0.0, -b0.tanh()])
    }

    const ROWS: usize = 4000;

    /// a′ for `ROWS` next states, column by column.
    fn smoothed(agent: &mut Td3) -> Vec<Vec<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let next_obs = Mat::from_fn(ROWS, 2, |_, _| rng.random_range(-1.0f32..1.0));
        let a = agent.next_action(&next_obs, &mut rng);
        (0..3)
            .map(|j| (0..ROWS).map(|i| a[(i, j)]).collect())
            .collect()
    }

    fn fraction(v: &[f32], f: impl Fn(f32) -> bool) -> f64 {
        v.iter().filter(|&&x| f(x)).count() as f64 / v.len() as f64
    }

    /// σ = 0.5, c = 0.3. With π′ = 0 (column 1) a′ = clip(0.5 ξ, −0.3, 0.3), ξ ~ N(0, 1):
    /// never beyond ±0.3, and exactly ±0.3 with probability P(|ξ| > 0.6) = 2(1 − Φ(0.6))
    /// = 0.5485. With π′ = ±0.9 (columns 0, 2) the action bound clips: a′ = ±1 exactly
    /// with probability P(ξ > 0.2) = 1 − Φ(0.2) = 0.4207, and never below 0.9 − 0.3 =
    /// 0.6 (above −0.6). Proportions over 4000 draws have a standard error below 0.008;
    /// the tolerance is 0.03.
    #[test]
    fn target_smoothing_clips_the_noise_then_the_action() {
        let (mut agent, pi) = constant_target(0.5, 0.3);
        let a = smoothed(&mut agent);
        assert!(a[1].iter().all(|&x| x.abs() <= 0.3), "noise beyond ±c");
        let at_clip = fraction(&a[1], |x| x.abs() == 0.3);
        assert!((at_clip - 0.5485).abs() < 0.03, "P(|ε| = c) = {at_clip}");
        // Symmetric, so both clips occur about equally.
        let at_plus = fraction(&a[1], |x| x == 0.3);
        assert!(
            (at_plus - 0.5485 / 2.0).abs() < 0.03,
            "P(ε = +c) = {at_plus}"
        );
        for (j, sign) in [(0, 1.0f32), (2, -1.0)] {
            let v = &a[j];
            assert!(
                v.iter()
                    .all(|&x| x.abs() <= 1.0 && sign * x >= sign * pi[j] - 0.3),
                "column {j}: outside [−1, 1] or beyond π′ ∓ c"
            );
            let at_bound = fraction(v, |x| x == sign);
            assert!(
                (at_bound - 0.4207).abs() < 0.03,
                "column {j}: P(a′ = {sign}) = {at_bound}"
            );
            // Below the bound a′ − π′ = clip(ε) is unclipped by the bound: the ε < −c
            // tail sits exactly at π′ − c, P(ξ < −0.6) = 0.2743.
            let at_low = fraction(v, |x| x == pi[j] - sign * 0.3);
            assert!(
                (at_low - 0.2743).abs() < 0.03,
                "column {j}: P(a′ = π′ ∓ c) = {at_low}"
            );
        }
    }

    /// σ = 0.1 with c = 10 (no noise clipping): around π′ = 0 the sample std of a′ is σ
    /// (standard error σ/√8000 ≈ 1.1 %, tolerance 4 %) and the mean 0 (tolerance
    /// 4σ/√4000); around π′ = 0.9 the bound clips a′ = 1 with probability
    /// P(ξ > 1) = 0.1587. σ = 0 is no smoothing at all: a′ = π′ exactly.
    #[test]
    fn target_smoothing_noise_has_std_policy_noise() {
        let (mut agent, pi) = constant_target(0.1, 10.0);
        let a = smoothed(&mut agent);
        let n = ROWS as f64;
        let mean = a[1].iter().map(|&x| x as f64).sum::<f64>() / n;
        let std = (a[1].iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!((std - 0.1).abs() < 0.004, "std {std}");
        assert!(mean.abs() < 4.0 * 0.1 / n.sqrt(), "mean {mean}");
        let at_bound = fraction(&a[0], |x| x == 1.0);
        assert!((at_bound - 0.1587).abs() < 0.025, "P(a′ = 1) = {at_bound}");

        let mut agent = constant_target(0.0, 0.5).0;
        let a = smoothed(&mut agent);
        for j in 0..3 {
            assert!(
                a[j].iter().all(|&x| x == pi[j]),
                "column {j} moved at σ = 0"
            );
        }
    }

    /// Seven updates with d = 1, 2, 3: the critics change at every update; the actor,
    /// the target actor and the target critics change exactly at updates d, 2d, … ≤ 7
    /// (7, 3 and 2 of them), and only those report an actor loss.
    #[test]
    fn policy_delay_steps_actor_and_targets_every_d_updates() {
        let flat = |nets: &[&crate::nn::Mlp<f32>]| -> Vec<f32> {
            nets.iter()
                .flat_map(|n| n.params().flatten().copied().collect::<Vec<_>>())
                .collect()
        };
        let snapshot = |a: &Td3| {
            let c = &a.core.critics;
            [
                flat(&[&a.core.actor]),
                flat(&[a.core.actor_target.as_ref().unwrap()]),
                flat(&c.nets.iter().collect::<Vec<_>>()),
                flat(&c.targets.as_ref().unwrap().iter().collect::<Vec<_>>()),
            ]
        };
        for d in [1, 2, 3] {
            let mut c = config(8);
            c.policy_delay = d;
            c.batch_size = 16;
            let mut agent = td3(&c, 3, 2, 10 + d as u64);
            let mut rng = ChaCha8Rng::seed_from_u64(d as u64);
            let mut batch = Batch::new(16, 3, 2);
            for v in [&mut batch.obs, &mut batch.action, &mut batch.next_obs] {
                v.iter_mut()
                    .for_each(|x| *x = rng.random_range(-1.0f32..1.0));
            }
            batch.reward.iter_mut().for_each(|x| *x = rng.random());
            batch.not_done.fill(1.0);
            let mut changed = [vec![], vec![], vec![], vec![]];
            let mut with_actor_loss = vec![];
            for t in 1..=7u64 {
                let before = snapshot(&agent);
                let input = UpdateBatch {
                    batch: &batch,
                    mats: BatchMats::new(&batch),
                    stats: None,
                };
                let stats = agent.update(&input, &mut rng);
                for (k, (b, a)) in before.iter().zip(snapshot(&agent)).enumerate() {
                    if *b != a {
                        changed[k].push(t);
                    }
                }
                if stats.actor_loss.is_some() {
                    with_actor_loss.push(t);
                }
            }
            let every_d: Vec<u64> = (1..=7).filter(|t| t % d as u64 == 0).collect();
            let names = ["actor", "target actor", "critics", "target critics"];
            let want = [&every_d, &every_d, &(1..=7).collect(), &every_d];
            for k in 0..4 {
                assert_eq!(
                    &changed[k], want[k],
                    "d = {d}: the {} changed at these updates",
                    names[k]
                );
            }
            assert_eq!(with_actor_loss, every_d, "d = {d}: actor losses");
        }
    }
}
