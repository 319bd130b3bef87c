//! Every setting of a training run in one struct ([`Config`]), and the named presets:
//! one per row of Table 1 of Bhatt et al. (2019, arXiv 1902.05605, appendix), plus the
//! configurations of its Figures 7 and 8 (from their captions), and CrossQ (Bhatt et
//! al., ICLR 2024) as its official code runs it (`crossq`, `crossq-1024`,
//! `crossq-256`; sources field by field in each preset's `source`, [`Paper::CrossQ`]).
//!
//! # Sources
//!
//! * **Table 1** gives, per row, the figure, learning rate (actor and critic), τ (or no
//!   target networks), batch size, optimizer and α. Every preset below sets exactly
//!   those values; its [`Preset::source`] names the row.
//! * **"The remaining hyperparameters were the same as in Fujimoto et al. (2018)"**
//!   (Table 1 caption): the paper-era TD3.py / OurDDPG.py: actor and critic 400-300
//!   ReLU, actor output tanh, γ 0.99, exploration noise N(0, 0.1), target policy noise
//!   0.2 clipped at 0.5, policy delay 2 (TD3; 1 for OurDDPG), evaluation every 5000
//!   steps over 10 noise-free episodes on an env seeded seed + 100.
//! * **Appendix text**: CrossNorm at α = ½ is PyTorch BatchNorm over the concatenated
//!   batch with momentum 1 (running statistics = the last joint batch's); CrossRenorm
//!   is α = 0.99 with renormalization switched on after 5000 optimization steps;
//!   random exploration for 1000 steps on Walker and Hopper, 10 000 on HalfCheetah and
//!   Ant ([`Config::start_steps_for`]); Humanoid (A.1) uses learning rate 5·10⁻⁴ for
//!   actor and critic in every configuration ([`Config::for_env`]).
//! * **SAC** (Haarnoja et al. 2018): 256-256, automatic entropy tuning towards −|A|,
//!   temperature learning rate 3·10⁻⁴; learning rate and batch from Table 1.
//!
//! # Where the paper says nothing (the choices made here)
//!
//! * BatchNorm (separate passes) and LayerNorm: PyTorch defaults (eps 10⁻⁵, momentum
//!   0.1; the paper used PyTorch's layers).
//! * CrossRenorm and batch renormalization: eps 10⁻³, momentum 0.01, r_max 3, d_max 5
//!   (CrossQ / sb3-contrib `BatchRenorm`; the paper's custom layer is not published).
//! * Figs. 7 and 8 (batch renormalization on separate passes, no target networks): the
//!   settings of the CrossNorm row of the same algorithm (TD3: 1e-3, batch 256; DDPG:
//!   1e-4, batch 100; RMSprop, which the appendix found better without target networks).
//! * SAC's temperature learning rate (Table 1's "LR" is actor and critic): 3·10⁻⁴.
//! * RMSprop: PyTorch's defaults (smoothing 0.99, eps 10⁻⁸, no momentum).
//!
//! A preset is a complete [`Config`]; every field can be overridden from the command
//! line (`crossnorm train --preset td3 --batch-size 100 ...`), and `config.json` of a
//! run records the resolved values (per env: [`Config::for_env`]).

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
    #[value(alias = "batchnorm")]
    BatchNorm,
    /// LayerNorm after every hidden activation (not on the input).
    #[value(alias = "layernorm")]
    LayerNorm,
    /// CrossNorm (paper Alg. 1) on the input and after every hidden activation, one
    /// concatenated pass over [(s, a); (s′, a′)].
    #[value(alias = "crossnorm")]
    CrossNorm,
    /// CrossNorm with batch renormalization (Ioffe 2017).
    #[value(alias = "crossrenorm")]
    CrossRenorm,
    /// CrossNorm that only re-centers (x − μ_α, no division by σ): the mean-only
    /// variant of the paper's Fig. 5, one concatenated pass like `crossnorm`.
    #[serde(rename = "crossnorm-mean-only")]
    #[value(alias = "crossnorm-mean-only")]
    CrossNormMeanOnly,
    /// Batch renormalization with separate passes, like `batchnorm` (implemented as the
    /// CrossNorm layer at α = ½ applied to each batch alone, which is exactly batch
    /// renormalization of that batch; the batch size must be even).
    #[value(alias = "batchrenorm")]
    BatchRenorm,
}

/// Optimizer of the actor and critic(s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum OptimizerKind {
    Adam,
    Rmsprop,
}

/// Normalization of the actor (the policy net).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ActorNorm {
    /// None (every preset of the CrossNorm paper).
    #[default]
    None,
    /// Batch renormalization (CrossQ's `brn_actor`) on the observation input and after
    /// every hidden activation, with the critic's settings (`norm_eps`,
    /// `norm_momentum`, `renorm_start`, `renorm_r_max`, `renorm_d_max`). Train mode
    /// only in the actor's own update, on its N observations; every other pass (acting,
    /// evaluation, the next action of the TD target) runs in eval mode. SAC only.
    #[value(alias = "batchrenorm")]
    BatchRenorm,
}

/// SAC: how the policy net's raw log-std output r becomes log σ.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum LogStd {
    /// CleanRL's bounds: log σ = −5 + 3.5 (tanh r + 1), in (−5, 2).
    #[default]
    Tanh,
    /// Stable-Baselines3's and CrossQ's: log σ = clamp(r, −20, 2), zero gradient
    /// outside.
    Clip,
}

/// Every setting of a run. The defaults ([`Config::default`]) are paper-era TD3 with
/// Table 1's Fig. 3 batch of 256 (the `td3` preset).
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
    /// With `stats_batch`, how the training batch (the statistics batch's first
    /// `batch_size` rows) uses those statistics. `false` (every preset): they are held as
    /// constants, with no gradient through them, as eval-mode BatchNorm after a
    /// momentum-1 statistics pass. `true`: the loss of the training rows is taken inside
    /// one train-mode pass over the whole statistics batch, with the gradient through its
    /// statistics. Table 1's note ("a forward pass of batch size 2048 only to get the
    /// mean and variance") reads as the first; the second is the other reading, kept to
    /// test it. Absent from older config.json files, which mean `false`.
    #[serde(default)]
    pub stats_grad: bool,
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
    /// Critic updates per actor (and target) update: TD3 2, DDPG 1; SAC 1 (the
    /// actor and the temperature every update), CrossQ 3.
    pub policy_delay: usize,
    /// Adam's β₁ and β₂ for actor and critic (not the temperature's, which keeps the
    /// defaults). Absent from older config.json files, which mean PyTorch's 0.9, 0.999.
    #[serde(default = "default_beta1")]
    pub adam_beta1: f64,
    #[serde(default = "default_beta2")]
    pub adam_beta2: f64,
    /// Normalization of the actor. Absent from older config.json files: none.
    #[serde(default)]
    pub actor_norm: ActorNorm,
    /// SAC: the log-std bounds. Absent from older config.json files: CleanRL's tanh.
    #[serde(default)]
    pub sac_log_std: LogStd,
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
            batch_size: 256,
            gamma: 0.99,
            tau: 0.005,
            target_networks: true,
            critic_norm: CriticNorm::None,
            cross_alpha: 0.5,
            stats_batch: None,
            stats_grad: false,
            norm_eps: 1e-5,
            norm_momentum: 0.1,
            renorm_start: 5000,
            renorm_r_max: 3.0,
            renorm_d_max: 5.0,
            exploration_noise: 0.1,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            adam_beta1: default_beta1(),
            adam_beta2: default_beta2(),
            actor_norm: ActorNorm::None,
            sac_log_std: LogStd::Tanh,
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

fn default_beta1() -> f64 {
    0.9
}

fn default_beta2() -> f64 {
    0.999
}

/// Learning rate of actor and critic on Humanoid (paper appendix A.1).
pub const HUMANOID_LR: f64 = 5e-4;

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
    /// A size above the stated limits (docs/cli.md, Limits), or a hidden-layer list that
    /// cannot build a network; the message names the flag and the value.
    #[error("{0}")]
    Size(String),
}

/// Checks a list of hidden-layer widths given by `flag` (`--actor-hidden`,
/// `--critic-hidden`): one or more widths, each in 1..=[`MAX_HIDDEN_UNITS`], and the
/// weights of the network `input` → widths → `output` within [`MAX_NETWORK_BYTES`]
/// (`input` and `output` 0 where not known yet: the hidden-to-hidden weights dominate).
/// The one check of such lists: [`Config::validate`] (train, sweeps) and `fixed-buffer`
/// call it, before any network is allocated.
///
/// [`MAX_HIDDEN_UNITS`]: crate::limits::MAX_HIDDEN_UNITS
/// [`MAX_NETWORK_BYTES`]: crate::limits::MAX_NETWORK_BYTES
pub fn check_hidden(
    flag: &str,
    widths: &[usize],
    input: usize,
    output: usize,
) -> Result<(), ConfigError> {
    use crate::limits::{MAX_HIDDEN_UNITS, MAX_NETWORK_BYTES};
    let shown = widths
        .iter()
        .map(|w| w.to_string())
        .collect::<Vec<_>>()
        .join(",");
    if widths.is_empty() || widths.contains(&0) {
        return Err(ConfigError::Size(format!(
            "{flag}: value `{shown}` is invalid, expected one or more positive widths, \
             comma-separated (e.g. 400,300)"
        )));
    }
    if let Some(&w) = widths.iter().find(|&&w| w > MAX_HIDDEN_UNITS) {
        return Err(ConfigError::Size(format!(
            "{flag}: value `{shown}`: width {w} exceeds the limit of {MAX_HIDDEN_UNITS} units \
             per layer (docs/cli.md, Limits)"
        )));
    }
    // Weights and biases of every Linear layer, in f32.
    let mut params: u128 = 0;
    let mut prev = input as u128;
    for &w in widths.iter().chain(std::iter::once(&output)) {
        params += (prev + 1) * w as u128;
        prev = w as u128;
    }
    let bytes = params * 4;
    if bytes > MAX_NETWORK_BYTES {
        return Err(ConfigError::Size(format!(
            "{flag}: value `{shown}` makes a network of {bytes} bytes, above the limit of \
             {MAX_NETWORK_BYTES} bytes (docs/cli.md, Limits)"
        )));
    }
    Ok(())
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

    /// This config as it runs on `env_id`: Humanoid (paper appendix A.1) trains actor
    /// and critic with learning rate 5·10⁻⁴ in every configuration. Apply it to a preset
    /// before the command-line overrides, so that an explicit `--actor-lr` still wins;
    /// the start steps are resolved separately ([`Config::start_steps_for`]) into the
    /// run's `start_steps`.
    pub fn for_env(mut self, env_id: &str) -> Self {
        if env_id.starts_with("Humanoid") {
            self.actor_lr = HUMANOID_LR;
            self.critic_lr = HUMANOID_LR;
        }
        self
    }

    /// The sizes of this config against the stated limits (docs/cli.md, Limits), before
    /// anything is allocated: the replay capacity, the minibatch rows and their
    /// activations through the widest hidden layer. Part of [`Config::validate`].
    pub fn check_sizes(&self) -> Result<(), ConfigError> {
        use crate::limits::{
            at_most, product_at_most, MAX_ACTIVATIONS, MAX_BATCH_ROWS, MAX_BUFFER_CAPACITY,
        };
        let size = |e: anyhow::Error| ConfigError::Size(e.to_string());
        at_most(
            "--buffer-capacity",
            self.buffer_capacity,
            MAX_BUFFER_CAPACITY,
        )
        .map_err(size)?;
        at_most("--batch-size", self.batch_size, MAX_BATCH_ROWS).map_err(size)?;
        if let Some(m) = self.stats_batch {
            at_most("--stats-batch", m, MAX_BATCH_ROWS).map_err(size)?;
        }
        let widest = self
            .actor_hidden
            .iter()
            .chain(&self.critic_hidden)
            .copied()
            .max()
            .unwrap_or(0);
        let (flag, rows) = match self.stats_batch {
            Some(m) => ("--stats-batch", m),
            None => ("--batch-size", self.batch_size),
        };
        product_at_most(
            flag,
            "one layer's activations (2 × rows × widest hidden layer)",
            &[2, rows, widest],
            MAX_ACTIVATIONS,
        )
        .map_err(size)?;
        Ok(())
    }

    /// Whether the critic runs one concatenated pass over [(s, a); (s′, a′)].
    pub fn cross(&self) -> bool {
        matches!(
            self.critic_norm,
            CriticNorm::CrossNorm | CriticNorm::CrossRenorm | CriticNorm::CrossNormMeanOnly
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
        check_hidden("--actor-hidden", &self.actor_hidden, 0, 0)?;
        check_hidden("--critic-hidden", &self.critic_hidden, 0, 0)?;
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
                    "unset unless critic_norm is crossnorm, crossrenorm or crossnorm-mean-only",
                );
            }
        }
        if self.stats_grad && self.stats_batch.is_none() {
            return bad(
                "stats_grad",
                "true".into(),
                "false unless stats_batch is set",
            );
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
        for (field, v) in [
            ("adam_beta1", self.adam_beta1),
            ("adam_beta2", self.adam_beta2),
        ] {
            if !(0.0..1.0).contains(&v) {
                return bad(field, v.to_string(), "a number in [0, 1)");
            }
        }
        if self.actor_norm != ActorNorm::None {
            if self.algo != Algo::Sac {
                return bad(
                    "actor_norm",
                    "batchrenorm".into(),
                    "none unless algo is sac (a target actor would not track the running \
                     statistics)",
                );
            }
            if !self.batch_size.is_multiple_of(2) {
                return bad(
                    "batch_size",
                    self.batch_size.to_string(),
                    "an even number with actor_norm batchrenorm",
                );
            }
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
        self.check_sizes()?;
        if self.critic_norm == CriticNorm::BatchRenorm && !self.batch_size.is_multiple_of(2) {
            return bad(
                "batch_size",
                self.batch_size.to_string(),
                "an even number with critic_norm batchrenorm",
            );
        }
        let renorm = matches!(
            self.critic_norm,
            CriticNorm::CrossRenorm | CriticNorm::BatchRenorm
        ) || self.actor_norm == ActorNorm::BatchRenorm;
        // Written so that NaN fails too.
        if renorm && !(self.renorm_r_max >= 1.0 && self.renorm_d_max >= 0.0) {
            return bad(
                "renorm_r_max/renorm_d_max",
                format!("{}/{}", self.renorm_r_max, self.renorm_d_max),
                "r_max ≥ 1 and d_max ≥ 0",
            );
        }
        Ok(())
    }
}

/// The paper a preset reproduces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Paper {
    /// Bhatt et al. (2019), CrossNorm: Table 1 and the figure captions.
    CrossNorm,
    /// Bhatt et al. (ICLR 2024), CrossQ, as its official code (adityab/CrossQ) runs it.
    CrossQ,
}

/// One named preset: its name, the figures of the CrossNorm paper it appears in (Table
/// 1's "Fig." column, or the caption it comes from; none for CrossQ), the paper, where
/// its values come from, and the settings.
pub struct Preset {
    pub name: &'static str,
    pub figures: &'static [u32],
    pub paper: Paper,
    pub source: &'static str,
    pub build: fn() -> Config,
}

impl Preset {
    /// This preset as it runs on `env_id`: [`Config::for_env`] for the CrossNorm
    /// paper's presets (Humanoid's learning rate is that paper's, appendix A.1); CrossQ
    /// runs every env with the same settings (train.py sets no per-env learning rate).
    pub fn for_env(&self, env_id: &str) -> Config {
        let c = (self.build)();
        match self.paper {
            Paper::CrossNorm => c.for_env(env_id),
            Paper::CrossQ => c,
        }
    }
}

/// OurDDPG.py (paper era, Table 1's DDPG rows): one critic on cat(s, a), the actor
/// updated every step, no target policy smoothing, Adam 1e-3, batch 100.
fn ddpg() -> Config {
    Config {
        preset: "ddpg".into(),
        algo: Algo::Ddpg,
        batch_size: 100,
        policy_delay: 1,
        policy_noise: 0.0,
        noise_clip: 0.0,
        ..Config::default()
    }
}

/// TD3.py (paper era) with Table 1's Fig. 3 TD3 row: Adam 1e-3, τ 5e-3, batch 256.
fn td3() -> Config {
    Config::default()
}

/// Table 1's SAC row: learning rate 1e-3, τ 5e-3, batch 256, Adam; the rest from
/// Haarnoja et al. (2018): 256-256, automatic entropy tuning.
fn sac() -> Config {
    Config {
        preset: "sac".into(),
        algo: Algo::Sac,
        actor_hidden: vec![256, 256],
        critic_hidden: vec![256, 256],
        actor_lr: 1e-3,
        critic_lr: 1e-3,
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

/// LayerNorm without target networks (Adam kept): the Figs. 2 and 3 LayerNorm rows.
fn no_tn_layernorm(c: &mut Config) {
    c.target_networks = false;
    c.critic_norm = CriticNorm::LayerNorm;
}

/// No target networks, RMSprop, the critic normalized by `norm` with mixing `alpha`:
/// every normalized row of Table 1 without target networks.
fn no_tn_rmsprop(c: &mut Config, norm: CriticNorm, alpha: f64) {
    c.target_networks = false;
    c.optimizer = OptimizerKind::Rmsprop;
    c.critic_norm = norm;
    c.cross_alpha = alpha;
}

/// The 1e-4 learning rate of the normalized DDPG rows (BatchNorm, CrossNorm, renormalization).
fn lr_1e4(c: &mut Config) {
    c.actor_lr = 1e-4;
    c.critic_lr = 1e-4;
}

/// CrossNorm at α = ½: PyTorch BatchNorm on the concatenated batch, momentum 1.
fn crossnorm(c: &mut Config) {
    no_tn_rmsprop(c, CriticNorm::CrossNorm, 0.5);
    c.norm_momentum = 1.0;
}

/// Renormalization after 5000 updates (the paper's text); eps, momentum, r_max and
/// d_max are CrossQ's (the paper does not state them).
fn renorm_settings(c: &mut Config) {
    c.renorm_start = 5000;
    c.norm_eps = 1e-3;
    c.norm_momentum = 0.01;
    c.renorm_r_max = 3.0;
    c.renorm_d_max = 5.0;
}

/// CrossRenorm: α = 0.99 with [`renorm_settings`].
fn crossrenorm(c: &mut Config) {
    no_tn_rmsprop(c, CriticNorm::CrossRenorm, 0.99);
    renorm_settings(c);
}

/// Batch renormalization on separate passes (Figs. 7 and 8), with CrossRenorm's
/// renormalization settings.
fn batchrenorm(c: &mut Config) {
    no_tn_rmsprop(c, CriticNorm::BatchRenorm, 0.5);
    renorm_settings(c);
}

/// CrossQ (Bhatt et al., ICLR 2024) as its official code runs it (adityab/CrossQ at
/// a318a26: `train.py -algo crossq`, which builds `sbx.SAC`), with critic width
/// `width`. Where each value comes from is in the [`PRESETS`] entry's `source`, field
/// by field; docs/presets.md sets each against sb3-contrib's `CrossQ`.
fn crossq_with(name: &str, width: usize) -> Config {
    Config {
        preset: name.into(),
        algo: Algo::Sac,
        actor_hidden: vec![256, 256],
        critic_hidden: vec![width, width],
        actor_lr: 1e-3,
        critic_lr: 1e-3,
        optimizer: OptimizerKind::Adam,
        adam_beta1: 0.5,
        adam_beta2: 0.999,
        batch_size: 256,
        gamma: 0.99,
        // No target networks: τ = 1 (train.py sets tau = 1.0).
        tau: 1.0,
        target_networks: false,
        // BatchRenorm over the joint batch: CrossNorm at α = ½ with renormalization.
        critic_norm: CriticNorm::CrossRenorm,
        cross_alpha: 0.5,
        stats_batch: None,
        stats_grad: false,
        norm_eps: 1e-3,
        norm_momentum: 0.01,
        renorm_start: 100_000,
        renorm_r_max: 3.0,
        renorm_d_max: 5.0,
        actor_norm: ActorNorm::BatchRenorm,
        sac_log_std: LogStd::Clip,
        // SAC explores by sampling its policy: no action noise, no target smoothing.
        exploration_noise: 0.0,
        policy_noise: 0.0,
        noise_clip: 0.0,
        policy_delay: 3,
        sac_init_alpha: 1.0,
        sac_alpha_lr: 1e-3,
        sac_autotune: true,
        start_steps: Some(5000),
        ..Config::default()
    }
}

/// Field-by-field sources of the CrossQ presets (`crossq`, `crossq-1024`,
/// `crossq-256`; they differ only in the critic width). Files and lines of
/// adityab/CrossQ at commit a318a26 (train.py, sbx/sac/policies.py, sbx/sac/sac.py).
const CROSSQ_SOURCE: &str = "CrossQ (Bhatt et al., ICLR 2024), official code adityab/CrossQ \
     a318a26, `train.py -algo crossq`. algo SAC with automatic entropy: train.py:172 \
     (sbx SAC), sac.py:149-158 (ent_coef 'auto', initial α 1), target entropy −|A|: \
     sac.py:175. actor 256-256: train.py:71; critic 2048-2048: train.py:131 (crossq-1024: \
     sb3-contrib's default net_arch qf [1024, 1024], crossq/policies.py:406; crossq-256: \
     the width of this project's comparison); 2 critics: train.py:129; ReLU: \
     train.py:46, policies.py:302. lr 1e-3 actor and critic: train.py:50, 197-198; Adam \
     β₁ 0.5, β₂ 0.999: train.py:127, 186-187; temperature Adam with default betas, lr \
     1e-3: sac.py:169-171. batch 256: sac.py:58 (SAC default; the joint pass has 512 \
     rows); γ 0.99: train.py:200; learning starts 5000: train.py:196; buffer 10⁶: \
     train.py:202; UTD 1: train.py:130. policy delay 3 (actor and temperature at updates \
     3, 6, …): train.py:128, sac.py:201, 473-484. no target networks (τ = 1): \
     train.py:135, 67. BatchRenorm (bn_mode brn_actor): train.py:45, 132; critic on \
     [s, a] and after each hidden ReLU: policies.py:207-230; actor on the observation \
     and after each hidden ReLU: policies.py:286-306. momentum 0.99 in flax's convention \
     (running = 0.99 running + 0.01 batch, here norm_momentum 0.01): train.py:133, \
     policies.py:164-167; ε 1e-3: policies.py:72; r_max 3, d_max 5: policies.py:112-123; \
     plain batch statistics while the layer's own train-mode pass counter is below \
     100 000, then renorm with no ramp: policies.py:124-129, 159-168 (the critic's layers \
     count critic updates, the actor's layers actor updates). log σ = clip(r, −20, 2): \
     policies.py:273-274, 310. next action from the actor in eval mode: sac.py:268-271; \
     the critic once in train mode on the concatenated batch: sac.py:311-323; \
     stop-gradient target: sac.py:334; actor update with the actor in train mode and the \
     critic in eval mode: sac.py:366-391. Evaluation: this project's protocol (every \
     5000 steps, 10 episodes; train.py evaluates 1 episode every 16 666 steps, \
     train.py:74, 215-221)";

/// All presets, in Table 1 order (its Fig. 4 TD3 CrossRenorm row is `td3-crossrenorm`,
/// the same settings as the Fig. 3 row), then the figure configurations.
pub const PRESETS: &[Preset] = &[
    Preset {
        name: "ddpg",
        figures: &[1, 2],
        paper: Paper::CrossNorm,
        source: "Table 1 rows DDPG (Figs. 1 and 2): 1e-3, τ 5e-3, batch 100, Adam",
        build: ddpg,
    },
    Preset {
        name: "ddpg-layernorm",
        figures: &[1],
        paper: Paper::CrossNorm,
        source: "Table 1 row DDPG with LayerNorm (Fig. 1): 1e-3, τ 5e-3, batch 100, Adam",
        build: || {
            with("ddpg-layernorm", ddpg, |c| {
                c.critic_norm = CriticNorm::LayerNorm
            })
        },
    },
    Preset {
        name: "ddpg-batchnorm",
        figures: &[1],
        paper: Paper::CrossNorm,
        source: "Table 1 row DDPG with BatchNorm (Fig. 1): 1e-4, τ 5e-3, batch 100, RMSprop; \
                 separate training-mode passes for Q(s, a) and Q(s′, π(s′)) (Section 2.3)",
        build: || {
            with("ddpg-batchnorm", ddpg, |c| {
                c.critic_norm = CriticNorm::BatchNorm;
                lr_1e4(c);
                c.optimizer = OptimizerKind::Rmsprop;
            })
        },
    },
    Preset {
        name: "ddpg-no-tn",
        figures: &[2],
        paper: Paper::CrossNorm,
        source: "Table 1 row DDPG w/o TN (Fig. 2): 1e-3, no target networks, batch 100, Adam",
        build: || with("ddpg-no-tn", ddpg, |c| c.target_networks = false),
    },
    Preset {
        name: "ddpg-no-tn-layernorm",
        figures: &[2],
        paper: Paper::CrossNorm,
        source: "Table 1 row DDPG w/o TN w/ LayerNorm (Fig. 2): 1e-3, no target networks, \
                 batch 100, Adam",
        build: || with("ddpg-no-tn-layernorm", ddpg, no_tn_layernorm),
    },
    Preset {
        name: "ddpg-crossnorm",
        // Fig. 8 compares batch renormalization against it.
        figures: &[2, 8],
        paper: Paper::CrossNorm,
        source: "Table 1 row DDPG CrossNorm (Fig. 2): 1e-4, no target networks, batch 100, \
                 RMSprop, α = ½ (BatchNorm on the joint batch, momentum 1: appendix)",
        build: || {
            with("ddpg-crossnorm", ddpg, |c| {
                crossnorm(c);
                lr_1e4(c);
            })
        },
    },
    Preset {
        name: "td3",
        figures: &[3],
        paper: Paper::CrossNorm,
        source: "Table 1 row TD3 (Fig. 3): 1e-3, τ 5e-3, batch 256, Adam",
        build: || with("td3", td3, |_| {}),
    },
    Preset {
        name: "td3-no-tn-layernorm",
        figures: &[3],
        paper: Paper::CrossNorm,
        source: "Table 1 row TD3 w/o TN w/ LayerNorm (Fig. 3): 1e-3, no target networks, \
                 batch 256, Adam",
        build: || with("td3-no-tn-layernorm", td3, no_tn_layernorm),
    },
    Preset {
        name: "td3-crossnorm",
        figures: &[3],
        paper: Paper::CrossNorm,
        source: "Table 1 row TD3 CrossNorm (Fig. 3): 1e-3, no target networks, batch 256, \
                 RMSprop, α = ½ (momentum 1: appendix)",
        build: || with("td3-crossnorm", td3, crossnorm),
    },
    Preset {
        name: "td3-crossnorm-2048",
        figures: &[3],
        paper: Paper::CrossNorm,
        source: "Table 1 row TD3 CrossNorm 2048 (Fig. 3): as TD3 CrossNorm, the normalization \
                 statistics from a forward pass over 2048 transitions, training on 256",
        build: || {
            with("td3-crossnorm-2048", td3, |c| {
                crossnorm(c);
                c.stats_batch = Some(2048);
            })
        },
    },
    Preset {
        name: "td3-crossrenorm",
        // Fig. 7 compares α = 0.99 (this) with α = 1 and batch renormalization.
        figures: &[3, 4, 7],
        paper: Paper::CrossNorm,
        source: "Table 1 rows TD3 CrossRenorm (Figs. 3 and 4): 1e-3, no target networks, \
                 batch 256, RMSprop, α = 0.99, renormalization after 5000 updates (appendix)",
        build: || with("td3-crossrenorm", td3, crossrenorm),
    },
    Preset {
        name: "td3-fig4",
        figures: &[4],
        paper: Paper::CrossNorm,
        source: "Table 1 row TD3 (Fig. 4): 1e-3, τ 5e-3, batch 100, Adam (the rest as `td3`)",
        build: || with("td3-fig4", td3, |c| c.batch_size = 100),
    },
    Preset {
        name: "sac",
        figures: &[4],
        paper: Paper::CrossNorm,
        source: "Table 1 row SAC (Fig. 4): 1e-3, τ 5e-3, batch 256, Adam. Follows the table, \
                 not Haarnoja's 3e-4 that the Fig. 4 caption's \"original hyperparameters\" \
                 suggest: the table is the paper's per-row statement of what was run",
        build: || with("sac", sac, |_| {}),
    },
    Preset {
        name: "td3-crossrenorm-alpha1",
        figures: &[7],
        paper: Paper::CrossNorm,
        source: "Fig. 7 caption: TD3 CrossRenorm with α = 1.0 (recentering by the replay \
                 half only), the rest as `td3-crossrenorm`",
        build: || {
            with("td3-crossrenorm-alpha1", td3, |c| {
                crossrenorm(c);
                c.cross_alpha = 1.0;
            })
        },
    },
    Preset {
        name: "td3-batchrenorm-no-tn",
        figures: &[7],
        paper: Paper::CrossNorm,
        source: "Fig. 7 caption: TD3 with batch renormalization on separate passes, without \
                 target networks; not in Table 1: settings of `td3-crossrenorm`",
        build: || with("td3-batchrenorm-no-tn", td3, batchrenorm),
    },
    Preset {
        name: "ddpg-batchrenorm-no-tn",
        figures: &[8],
        paper: Paper::CrossNorm,
        source: "Fig. 8 caption: DDPG with batch renormalization on separate passes, without \
                 target networks; not in Table 1: settings of `ddpg-crossnorm` (1e-4, batch \
                 100, RMSprop) with CrossRenorm's renormalization",
        build: || {
            with("ddpg-batchrenorm-no-tn", ddpg, |c| {
                batchrenorm(c);
                lr_1e4(c);
            })
        },
    },
    Preset {
        name: "crossq",
        figures: &[],
        paper: Paper::CrossQ,
        source: CROSSQ_SOURCE,
        build: || crossq_with("crossq", 2048),
    },
    Preset {
        name: "crossq-1024",
        figures: &[],
        paper: Paper::CrossQ,
        source: CROSSQ_SOURCE,
        build: || crossq_with("crossq-1024", 1024),
    },
    Preset {
        name: "crossq-256",
        figures: &[],
        paper: Paper::CrossQ,
        source: CROSSQ_SOURCE,
        build: || crossq_with("crossq-256", 256),
    },
];

/// The presets of figure `fig`, in [`PRESETS`] order.
pub fn figure_presets(fig: u32) -> Vec<&'static str> {
    PRESETS
        .iter()
        .filter(|p| p.figures.contains(&fig))
        .map(|p| p.name)
        .collect()
}

/// Preset names, in order.
pub fn names() -> Vec<&'static str> {
    PRESETS.iter().map(|p| p.name).collect()
}

/// The preset called `name`.
pub fn preset(name: &str) -> Result<Config, ConfigError> {
    find(name).map(|p| (p.build)())
}

/// The [`Preset`] called `name`.
pub fn find(name: &str) -> Result<&'static Preset, ConfigError> {
    PRESETS
        .iter()
        .find(|p| p.name == name)
        .ok_or_else(|| ConfigError::UnknownPreset(name.into()))
}

/// The preset called `name` as it runs on `env_id` ([`Preset::for_env`]).
pub fn resolve(name: &str, env_id: &str) -> Result<Config, ConfigError> {
    find(name).map(|p| p.for_env(env_id))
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

    #[test]
    fn humanoid_trains_at_5e_4_and_other_envs_keep_the_table() {
        for p in PRESETS {
            let h = resolve(p.name, "Humanoid-v5").unwrap();
            let want = match p.paper {
                Paper::CrossNorm => (5e-4, 5e-4),
                // CrossQ's train.py has one learning rate for every env.
                Paper::CrossQ => (1e-3, 1e-3),
            };
            assert_eq!((h.actor_lr, h.critic_lr), want, "{}", p.name);
            assert_eq!(resolve(p.name, "Walker2d-v5").unwrap(), (p.build)());
        }
    }

    /// Every resolved field of the CrossQ presets, written out from the official code
    /// (the sources in [`CROSSQ_SOURCE`]); the three differ only in the critic width.
    #[test]
    fn crossq_presets_resolve_to_the_official_settings() {
        for (name, width) in [("crossq", 2048), ("crossq-1024", 1024), ("crossq-256", 256)] {
            let p = find(name).unwrap();
            assert_eq!(p.paper, Paper::CrossQ);
            assert!(p.figures.is_empty(), "{name}: not a CrossNorm figure");
            let want = Config {
                preset: name.into(),
                algo: Algo::Sac,
                actor_hidden: vec![256, 256],
                critic_hidden: vec![width, width],
                actor_lr: 1e-3,
                critic_lr: 1e-3,
                optimizer: OptimizerKind::Adam,
                batch_size: 256,
                gamma: 0.99,
                tau: 1.0,
                target_networks: false,
                critic_norm: CriticNorm::CrossRenorm,
                cross_alpha: 0.5,
                stats_batch: None,
                stats_grad: false,
                norm_eps: 1e-3,
                norm_momentum: 0.01,
                renorm_start: 100_000,
                renorm_r_max: 3.0,
                renorm_d_max: 5.0,
                exploration_noise: 0.0,
                policy_noise: 0.0,
                noise_clip: 0.0,
                policy_delay: 3,
                adam_beta1: 0.5,
                adam_beta2: 0.999,
                actor_norm: ActorNorm::BatchRenorm,
                sac_log_std: LogStd::Clip,
                sac_init_alpha: 1.0,
                sac_alpha_lr: 1e-3,
                sac_autotune: true,
                start_steps: Some(5000),
                eval_every: 5000,
                eval_episodes: 10,
                buffer_capacity: 1_000_000,
            };
            for env in ["Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Humanoid-v5"] {
                let c = resolve(name, env).unwrap();
                assert_eq!(c, want, "{name} on {env}");
                assert_eq!(c.start_steps_for(env), 5000, "{name} on {env}");
            }
            // The joint pass: 2 × 256 rows through a critic normalized at α = ½.
            assert!(want.cross());
            want.validate().unwrap();
        }
    }

    /// The settings CrossQ adds are checked: actor normalization only for SAC with an
    /// even batch, Adam's betas in [0, 1), and renorm's bounds also for the actor.
    #[test]
    fn crossq_settings_are_validated() {
        let base = preset("crossq-256").unwrap();
        let field = |c: Config| match c.validate() {
            Err(ConfigError::Invalid { field, .. }) => field,
            other => panic!("expected an invalid field, got {other:?}"),
        };
        assert_eq!(
            field(Config {
                algo: Algo::Td3,
                ..base.clone()
            }),
            "actor_norm"
        );
        assert_eq!(
            field(Config {
                batch_size: 255,
                ..base.clone()
            }),
            "batch_size"
        );
        assert_eq!(
            field(Config {
                adam_beta1: 1.0,
                ..base.clone()
            }),
            "adam_beta1"
        );
        assert_eq!(
            field(Config {
                adam_beta2: -0.1,
                ..base.clone()
            }),
            "adam_beta2"
        );
        assert_eq!(
            field(Config {
                adam_beta2: f64::NAN,
                ..base.clone()
            }),
            "adam_beta2"
        );
        let actor_only = Config {
            critic_norm: CriticNorm::None,
            renorm_r_max: 0.5,
            ..base.clone()
        };
        assert_eq!(field(actor_only), "renorm_r_max/renorm_d_max");
        assert_eq!(
            field(Config {
                renorm_d_max: f64::NAN,
                ..base.clone()
            }),
            "renorm_r_max/renorm_d_max"
        );
        // An odd batch is fine without an actor normalization.
        Config {
            batch_size: 255,
            actor_norm: ActorNorm::None,
            ..preset("sac").unwrap()
        }
        .validate()
        .unwrap();
    }

    #[test]
    fn every_figure_has_presets() {
        for fig in [1, 2, 3, 4, 7, 8] {
            assert!(figure_presets(fig).len() >= 2, "Fig. {fig}");
        }
    }
}
