//! `PointMass-v0`: a point mass on a plane, pushed towards the origin.
//!
//! Small enough that an agent learns it in a few thousand steps, yet it has what the
//! trainers must handle correctly: true termination (leaving the arena) distinct from
//! time-limit truncation, and action bounds that differ per dimension (a trainer that
//! clamps every dimension to the first one's bound loses half of the y thrust).
//!
//! State `(x, y, vx, vy)`, observed as is. With `dt = 0.1`, damping `c = 0.5` and the
//! force `f = clamp(a, low, high)` (actuator saturation):
//!
//! ```text
//! v ← (1 − c·dt) v + f·dt        p ← p + v·dt
//! r = exp(−|p|²) − 0.01 Σᵢ (fᵢ / highᵢ)²
//! ```
//!
//! The reward is positive near the origin, so leaving the arena (`|x| > 2` or
//! `|y| > 2`, terminal) forfeits future reward rather than escaping a penalty.
//! Episodes start at `p ~ U[−1, 1]²`, `v ~ U[−0.2, 0.2]²` and are truncated after
//! 200 steps.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{first_non_finite, Env, EnvError, Step};

pub const POINT_MASS_ID: &str = "PointMass-v0";

const DT: f64 = 0.1;
const DAMPING: f64 = 0.5;
const ARENA: f64 = 2.0;
const ACTION_COST: f64 = 0.01;
const MAX_EPISODE_STEPS: usize = 200;
const ACTION_LOW: [f32; 2] = [-1.0, -2.0];
const ACTION_HIGH: [f32; 2] = [1.0, 2.0];

/// The `PointMass-v0` task; deterministic given its seed (ChaCha8).
#[derive(Clone, Debug)]
pub struct PointMass {
    rng: ChaCha8Rng,
    position: [f64; 2],
    velocity: [f64; 2],
    steps: usize,
    /// `None` before the first reset; `Some(true)` once the episode has ended.
    done: Option<bool>,
}

impl PointMass {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            position: [0.0; 2],
            velocity: [0.0; 2],
            steps: 0,
            done: None,
        }
    }

    fn observation(&self) -> Vec<f32> {
        vec![
            self.position[0] as f32,
            self.position[1] as f32,
            self.velocity[0] as f32,
            self.velocity[1] as f32,
        ]
    }
}

impl Env for PointMass {
    fn id(&self) -> &str {
        POINT_MASS_ID
    }

    fn obs_dim(&self) -> usize {
        4
    }

    fn action_dim(&self) -> usize {
        2
    }

    fn action_low(&self) -> &[f32] {
        &ACTION_LOW
    }

    fn action_high(&self) -> &[f32] {
        &ACTION_HIGH
    }

    fn max_episode_steps(&self) -> usize {
        MAX_EPISODE_STEPS
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        for i in 0..2 {
            self.position[i] = self.rng.random_range(-1.0..=1.0);
            self.velocity[i] = self.rng.random_range(-0.2..=0.2);
        }
        self.steps = 0;
        self.done = Some(false);
        Ok(self.observation())
    }

    #[track_caller]
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        assert_eq!(
            action.len(),
            2,
            "{POINT_MASS_ID}: action has {} entries, expected 2",
            action.len()
        );
        match self.done {
            None => {
                return Err(EnvError::StepBeforeReset {
                    id: POINT_MASS_ID.into(),
                })
            }
            Some(true) => {
                return Err(EnvError::StepAfterDone {
                    id: POINT_MASS_ID.into(),
                })
            }
            Some(false) => {}
        }
        if let Some((index, value)) = first_non_finite(action.iter().map(|&a| a as f64)) {
            return Err(EnvError::NonFiniteAction {
                id: POINT_MASS_ID.into(),
                index,
                value: value as f32,
            });
        }
        let mut cost = 0.0;
        for i in 0..2 {
            let force = action[i].clamp(ACTION_LOW[i], ACTION_HIGH[i]) as f64;
            cost += (force / ACTION_HIGH[i] as f64).powi(2);
            self.velocity[i] = (1.0 - DAMPING * DT) * self.velocity[i] + force * DT;
            self.position[i] += self.velocity[i] * DT;
        }
        let [x, y] = self.position;
        let reward = (-(x * x + y * y)).exp() - ACTION_COST * cost;
        self.steps += 1;
        let terminated = x.abs() > ARENA || y.abs() > ARENA;
        // Leaving the arena on the last allowed step is reported as terminated only.
        // (gymnasium may set both flags; consumers let `terminated` win either way.)
        let truncated = !terminated && self.steps >= MAX_EPISODE_STEPS;
        self.done = Some(terminated || truncated);
        Ok(Step {
            obs: self.observation(),
            reward,
            terminated,
            truncated,
        })
    }
}
