//! Every setting of a training run in one struct ([`Config`]), and the named presets:
//! one per row of Table 1 of Bhatt et al. (2019), plus the configurations of its
//! Figures 4, 7 and 8.
//!
//! # Sources, and what is not verified
//!
//! * **Paper-era Fujimoto code** (TD3.py / OurDDPG.py as of the TD3 paper, 2018;
//!   `shared/reference/facts.md`): actor and critic 400-300 ReLU, actor output tanh,
//!   Adam 1e-3 for both, batch 100, γ 0.99, τ 0.005, exploration noise N(0, 0.1),
//!   target policy noise 0.2 clipped at 0.5, policy delay 2 (TD3), evaluation every
//!   5000 steps over 10 noise-free episodes on an env seeded seed + 100.
//!   OurDDPG = DDPG with Fujimoto's changes: one critic on cat(s, a) from the first
//!   layer, 400-300, no L2, batch 100, Adam 1e-3 for both networks.
//! * **Table 1 of the CrossNorm paper** (learning rate, τ, batch, optimizer, α per row):
//!   the table itself could not be re-read while writing this file (no copy of the
//!   paper's tables was reachable); the values below are the task brief's recollection
//!   of it, which agrees with the paper's text: the `-no-tn` rows drop the target
//!   networks (τ = 1: the target is the current network), the CrossNorm rows use
//!   α = ½ and no target networks (the paper's main claim is that CrossNorm removes the
//!   need for them), CrossRenorm uses α = 0.99 with batch renormalization.
//!   Every value marked *unverified* should be checked against the PDF (arXiv
//!   1902.05605v2, Table 1) before quoting results as a reproduction.
//! * **SAC** (Haarnoja et al. 2018, "applications" version): 256-256, Adam 3e-4 for
//!   actor, critics and temperature, batch 256, τ 0.005, automatic entropy tuning with
//!   target entropy −|A|.
//! * **Random start steps**: 1000 for Walker2d/Hopper (and every other env), 10 000 for
//!   HalfCheetah/Ant (task brief; the paper-era TD3 code used 1000 for Hopper/Walker
//!   and 10 000 for HalfCheetah/Ant in its run scripts).
//! * **Batch renormalization** (CrossRenorm): r_max 3, d_max 5 and the momentum/eps of
//!   CrossQ (facts.md) — *unverified* for the 2019 paper, which does not state them in
//!   the text that was available; renorm starts after [`Config::renorm_start`] updates.
//!
//! A preset is a complete [`Config`]; every field can be overridden from the command
//! line (`crossnorm train --preset td3 --batch-size 256 ...`), and `config.json` of a
//! run records the resolved values.

use serde::{Deserialize, Serialize};

/// The learning algorithm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// Fujimoto's OurDDPG: one critic, deterministic actor updated every step.
    Ddpg,
    /// TD3: twin critics (clipped double Q), target policy smoothing, delayed actor.
    Td3,
    /// Soft actor-critic with automatic entropy tuning.
    Sac,
}

/// Normalization of the critic's features.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum CriticNorm {
    None,
    /// BatchNorm on the input and after every hidden activation; (s, a) and
    /// (s′, a′) go through separate passes, each normalized by its own statistics
    /// (the naive application the paper shows to fail).
    BatchNorm,
    /// LayerNorm after every hidden activation (not on the input).
    LayerNorm,
    /// CrossNorm (paper Alg. 1) on the input and after every hidden activation, one
    /// concatenated pass over [(s, a); (s′, a′)].
    CrossNorm,
    /// CrossNorm with batch renormalization (Ioffe 2017).
    CrossRenorm,
    /// Batch renormalization with separate passes, like `batchnorm` (implemented as the
    /// CrossNorm layer at α = ½ applied to each batch alone, which is exactly batch
    /// renormalization of that batch; the batch size must be even).
    BatchRenorm,
}

/// Optimizer of the actor and critic(s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum OptimizerKind {
    Adam,
    Rmsprop,
}

/// Every setting of a run. The defaults ([`Config::default`]) are paper-era TD3.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Config {
    /// The preset this was resolved from (informational; checkpoints compare it).
    pub preset: String,
    pub algo: Algo,
    /// Hidden widths of the actor.
    pub actor_hidden: Vec<usize>,
    /// Hidden widths of each critic.
    pub critic_hidden: Vec<usize>,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub optimizer: OptimizerKind,
    /// Minibatch size of an update (of the off-policy half; a CrossNorm pass has twice
    /// as many rows).
    pub batch_size: usize,
    /// Discount γ.
    pub gamma: f64,
    /// Polyak rate of the target networks, θ′ ← τ θ + (1 − τ) θ′.
    pub tau: f64,
    /// Keep target networks. `false` is τ = 1: targets come from the current networks
    /// (with stop-gradient) and no copies are kept.
    pub target_networks: bool,
    pub critic_norm: CriticNorm,
    /// CrossNorm mixture weight α (μ_α = α μ_off + (1 − α) μ_on); ½ is BatchNorm over
    /// the concatenated batch.
    pub cross_alpha: f64,
    /// Statistics of CrossNorm layers from a separate pass over this many transitions
    /// (the "TD3 CrossNorm 2048" row); the update itself trains on `batch_size` of them.
    pub stats_batch: Option<usize>,
    /// Normalization layers: eps added to the variance.
    pub norm_eps: f64,
    /// Normalization layers: running-average momentum (PyTorch convention).
    pub norm_momentum: f64,
    /// CrossRenorm: updates of plain CrossNorm before renormalization starts.
    pub renorm_start: u64,
    pub renorm_r_max: f64,
    pub renorm_d_max: f64,
    /// Std of the Gaussian exploration noise, in units of half the action range.
    pub exploration_noise: f64,
    /// TD3 target policy smoothing: noise std and clip (units of half the action range).
    pub policy_noise: f64,
    pub noise_clip: f64,
    /// Critic updates per actor (and target) update; 1 for DDPG and SAC.
    pub policy_delay: usize,
    /// SAC: initial temperature α.
    pub sac_init_alpha: f64,
    /// SAC: learning rate of log α.
    pub sac_alpha_lr: f64,
    /// SAC: automatic entropy tuning towards target entropy −|A| (off: α fixed).
    pub sac_autotune: bool,
    /// Uniformly random actions for this many env steps before the policy acts and
    /// training starts. `None`: by env (10 000 for HalfCheetah / Ant, else 1000).
    pub start_steps: Option<usize>,
    /// Evaluate every this many env steps (and at step 0).
    pub eval_every: usize,
    pub eval_episodes: usize,
    /// Replay capacity (transitions).
    pub buffer_capacity: usize,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            preset: "td3".into(),
            algo: Algo::Td3,
            actor_hidden: vec![400, 300],
            critic_hidden: vec![400, 300],
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            optimizer: OptimizerKind::Adam,
            batch_size: 100,
            gamma: 0.99,
            tau: 0.005,
            target_networks: true,
            critic_norm: CriticNorm::None,
            cross_alpha: 0.5,
            stats_batch: None,
            norm_eps: 1e-5,
            norm_momentum: 0.1,
            renorm_start: 100_000,
            renorm_r_max: 3.0,
            renorm_d_max: 5.0,
            exploration_noise: 0.1,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            sac_init_alpha: 1.0,
            sac_alpha_lr: 3e-4,
            sac_autotune: true,
            start_steps: None,
            eval_every: 5000,
            eval_episodes: 10,
            buffer_capacity: crate::rl::buffer::DEFAULT_CAPACITY,
        }
    }
}

/// Why a [`Config`] cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("unknown preset `{0}`; known presets: {known}", known = names().join(", "))]
    UnknownPreset(String),
    #[error("setting `{field}` = {value} is invalid; expected {expected}")]
    Invalid {
        field: &'static str,
        value: String,
        expected: &'static str,
    },
}

impl Config {
    /// Random start steps for `env_id` (see [`Config::start_steps`]).
    pub fn start_steps_for(&self, env_id: &str) -> usize {
        self.start_steps.unwrap_or_else(|| {
            if env_id.starts_with("HalfCheetah") || env_id.starts_with("Ant") {
                10_000
            } else {
                1000
            }
        })
    }

    /// Whether the critic runs one concatenated pass over [(s, a); (s′, a′)].
    pub fn cross(&self) -> bool {
        matches!(
            self.critic_norm,
            CriticNorm::CrossNorm | CriticNorm::CrossRenorm
        )
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field, value: String, expected| {
            Err(ConfigError::Invalid {
                field,
                value,
                expected,
            })
        };
        if self.actor_hidden.is_empty() || self.actor_hidden.contains(&0) {
            return bad(
                "actor_hidden",
                format!("{:?}", self.actor_hidden),
                "one or more positive widths",
            );
        }
        if self.critic_hidden.is_empty() || self.critic_hidden.contains(&0) {
            return bad(
                "critic_hidden",
                format!("{:?}", self.critic_hidden),
                "one or more positive widths",
            );
        }
        for (field, v) in [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("sac_alpha_lr", self.sac_alpha_lr),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v.to_string(), "a positive number");
            }
        }
        if self.batch_size < 2 {
            return bad(
                "batch_size",
                self.batch_size.to_string(),
                "an integer ≥ 2 (normalization needs two rows)",
            );
        }
        if let Some(m) = self.stats_batch {
            if m < self.batch_size {
                return bad("stats_batch", m.to_string(), "at least batch_size");
            }
            if !self.cross() {
                return bad(
                    "stats_batch",
                    m.to_string(),
                    "unset unless critic_norm is crossnorm or crossrenorm",
                );
            }
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma", self.gamma.to_string(), "a number in [0, 1]");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", self.tau.to_string(), "a number in (0, 1]");
        }
        if !self.cross_alpha.is_finite() {
            return bad(
                "cross_alpha",
                self.cross_alpha.to_string(),
                "a finite number",
            );
        }
        if !(self.norm_eps.is_finite() && self.norm_eps >= 0.0) {
            return bad("norm_eps", self.norm_eps.to_string(), "a number ≥ 0");
        }
        if !(0.0..=1.0).contains(&self.norm_momentum) {
            return bad(
                "norm_momentum",
                self.norm_momentum.to_string(),
                "a number in [0, 1]",
            );
        }
        for (field, v) in [
            ("exploration_noise", self.exploration_noise),
            ("policy_noise", self.policy_noise),
            ("noise_clip", self.noise_clip),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, v.to_string(), "a number ≥ 0");
            }
        }
        if self.policy_delay == 0 {
            return bad("policy_delay", "0".into(), "a positive integer");
        }
        if !(self.sac_init_alpha.is_finite() && self.sac_init_alpha > 0.0) {
            return bad(
                "sac_init_alpha",
                self.sac_init_alpha.to_string(),
                "a positive number",
            );
        }
        if self.eval_every == 0 {
            return bad("eval_every", "0".into(), "a positive integer");
        }
        if self.eval_episodes == 0 {
            return bad("eval_episodes", "0".into(), "a positive integer");
        }
        if self.buffer_capacity == 0 {
            return bad("buffer_capacity", "0".into(), "a positive integer");
        }
        if self.critic_norm == CriticNorm::BatchRenorm && !self.batch_size.is_multiple_of(2) {
            return bad(
                "batch_size",
                self.batch_size.to_string(),
                "an even number with critic_norm batchrenorm",
            );
        }
        if matches!(
            self.critic_norm,
            CriticNorm::CrossRenorm | CriticNorm::BatchRenorm
        ) && (self.renorm_r_max < 1.0 || self.renorm_d_max < 0.0)
        {
            return bad(
                "renorm_r_max/renorm_d_max",
                format!("{}/{}", self.renorm_r_max, self.renorm_d_max),
                "r_max ≥ 1 and d_max ≥ 0",
            );
        }
        Ok(())
    }
}

/// One named preset: its name, what it reproduces, and the settings.
pub struct Preset {
    pub name: &'static str,
    pub source: &'static str,
    pub build: fn() -> Config,
}

fn ddpg() -> Config {
    // OurDDPG.py (paper era): one critic, actor updated every step, no target smoothing.
    Config {
        preset: "ddpg".into(),
        algo: Algo::Ddpg,
        policy_delay: 1,
        policy_noise: 0.0,
        noise_clip: 0.0,
        ..Config::default()
    }
}

fn td3() -> Config {
    Config::default()
}

fn sac() -> Config {
    Config {
        preset: "sac".into(),
        algo: Algo::Sac,
        actor_hidden: vec![256, 256],
        critic_hidden: vec![256, 256],
        actor_lr: 3e-4,
        critic_lr: 3e-4,
        batch_size: 256,
        policy_delay: 1,
        policy_noise: 0.0,
        noise_clip: 0.0,
        ..Config::default()
    }
}

fn with(name: &str, base: fn() -> Config, f: impl FnOnce(&mut Config)) -> Config {
    let mut c = base();
    c.preset = name.into();
    f(&mut c);
    c
}

fn crossrenorm(c: &mut Config) {
    c.critic_norm = CriticNorm::CrossRenorm;
    c.cross_alpha = 0.99;
    c.target_networks = false;
    // CrossQ's BatchRenorm settings (facts.md); unverified for the 2019 paper.
    c.norm_eps = 1e-3;
    c.norm_momentum = 0.01;
}

/// All presets, in Table 1 order, then the figure configurations.
pub const PRESETS: &[Preset] = &[
    Preset { name: "ddpg", source: "Table 1: DDPG (OurDDPG, paper-era Fujimoto code)", build: ddpg },
    Preset {
        name: "ddpg-layernorm",
        source: "Table 1: DDPG + LayerNorm critic, target networks",
        build: || with("ddpg-layernorm", ddpg, |c| c.critic_norm = CriticNorm::LayerNorm),
    },
    Preset {
        name: "ddpg-batchnorm",
        source: "Table 1: DDPG + BatchNorm critic (separate passes), target networks",
        build: || with("ddpg-batchnorm", ddpg, |c| c.critic_norm = CriticNorm::BatchNorm),
    },
    Preset {
        name: "ddpg-no-tn",
        source: "Table 1: DDPG without target networks (τ = 1)",
        build: || with("ddpg-no-tn", ddpg, |c| c.target_networks = false),
    },
    Preset {
        name: "ddpg-no-tn-layernorm",
        source: "Table 1: DDPG without target networks, LayerNorm critic",
        build: || {
            with("ddpg-no-tn-layernorm", ddpg, |c| {
                c.target_networks = false;
                c.critic_norm = CriticNorm::LayerNorm;
            })
        },
    },
    Preset {
        name: "ddpg-crossnorm",
        source: "Table 1: DDPG CrossNorm, α = ½, no target networks (unverified: τ)",
        build: || {
            with("ddpg-crossnorm", ddpg, |c| {
                c.target_networks = false;
                c.critic_norm = CriticNorm::CrossNorm;
            })
        },
    },
    Preset { name: "td3", source: "Table 1: TD3 (paper-era Fujimoto code)", build: || with("td3", td3, |_| {}) },
    Preset {
        name: "td3-no-tn-layernorm",
        source: "Table 1: TD3 without target networks, LayerNorm critic",
        build: || {
            with("td3-no-tn-layernorm", td3, |c| {
                c.target_networks = false;
                c.critic_norm = CriticNorm::LayerNorm;
            })
        },
    },
    Preset {
        name: "td3-crossnorm",
        source: "Table 1: TD3 CrossNorm, α = ½, no target networks",
        build: || {
            with("td3-crossnorm", td3, |c| {
                c.target_networks = false;
                c.critic_norm = CriticNorm::CrossNorm;
            })
        },
    },
    Preset {
        name: "td3-crossnorm-2048",
        source: "Table 1: TD3 CrossNorm 2048: statistics from a 2048-transition pass, trains on 256 (unverified: batch)",
        build: || {
            with("td3-crossnorm-2048", td3, |c| {
                c.target_networks = false;
                c.critic_norm = CriticNorm::CrossNorm;
                c.batch_size = 256;
                c.stats_batch = Some(2048);
            })
        },
    },
    Preset {
        name: "td3-crossrenorm",
        source: "Table 1: TD3 CrossRenorm, α = 0.99, batch renormalization, no target networks",
        build: || with("td3-crossrenorm", td3, crossrenorm),
    },
    Preset { name: "sac", source: "Table 1: SAC (256-256, Adam 3e-4, batch 256, automatic entropy tuning)", build: || with("sac", sac, |_| {}) },
    Preset {
        name: "td3-fig4",
        source: "Fig. 4: TD3 baseline of the CrossNorm comparison — unverified; assumed to be current \
                 Fujimoto TD3.py (256-256, Adam 3e-4, batch 256)",
        build: || {
            with("td3-fig4", td3, |c| {
                c.actor_hidden = vec![256, 256];
                c.critic_hidden = vec![256, 256];
                c.actor_lr = 3e-4;
                c.critic_lr = 3e-4;
                c.batch_size = 256;
            })
        },
    },
    Preset {
        name: "ddpg-batchrenorm-no-tn",
        source: "Fig. 8: DDPG without target networks, batch renormalization on separate passes \
                 (eps/momentum/r_max/d_max as CrossRenorm: unverified)",
        build: || {
            with("ddpg-batchrenorm-no-tn", ddpg, |c| {
                crossrenorm(c);
                c.critic_norm = CriticNorm::BatchRenorm;
                c.cross_alpha = 0.5;
            })
        },
    },
    Preset {
        name: "td3-crossrenorm-alpha1",
        source: "Fig. 7: TD3 CrossRenorm with α = 1 (recentering by the replay mean only)",
        build: || {
            with("td3-crossrenorm-alpha1", td3, |c| {
                crossrenorm(c);
                c.cross_alpha = 1.0;
            })
        },
    },
];

/// Preset names, in order.
pub fn names() -> Vec<&'static str> {
    PRESETS.iter().map(|p| p.name).collect()
}

/// The preset called `name`.
pub fn preset(name: &str) -> Result<Config, ConfigError> {
    PRESETS
        .iter()
        .find(|p| p.name == name)
        .map(|p| (p.build)())
        .ok_or_else(|| ConfigError::UnknownPreset(name.into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_is_valid_and_named_after_itself() {
        for p in PRESETS {
            let c = (p.build)();
            assert_eq!(c.preset, p.name);
            c.validate().unwrap_or_else(|e| panic!("{}: {e}", p.name));
        }
        assert!(matches!(preset("nope"), Err(ConfigError::UnknownPreset(_))));
    }

    #[test]
    fn crossnorm_rows_drop_target_networks() {
        for name in [
            "ddpg-crossnorm",
            "td3-crossnorm",
            "td3-crossnorm-2048",
            "td3-crossrenorm",
        ] {
            let c = preset(name).unwrap();
            assert!(c.cross() && !c.target_networks, "{name}");
        }
        assert_eq!(preset("td3-crossrenorm").unwrap().cross_alpha, 0.99);
        assert_eq!(
            preset("td3-crossnorm-2048").unwrap().stats_batch,
            Some(2048)
        );
    }
}
