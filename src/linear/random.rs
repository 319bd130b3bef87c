//! Random-feature variants of Baird's counterexample (the paper's Figure 6(c)).
//!
//! Same MDP as [`super::baird`] (7 states, uniform behaviour distribution, target
//! always to state 7, rewards 0, γ = 0.99), with k features per state drawn i.i.d.
//! from a seeded ChaCha8 stream:
//! * `uniform`: U[0, 1) — non-negative like Baird's own features;
//! * `gaussian`: N(0, 1);
//! * `relu`: max(0, N(0, 1)) — the sparse non-negative features of a ReLU critic's last layer.
//!
//! θ₀ is Baird's start generalized to k features (all ones, entry k−1 = 10).
use rand::SeedableRng;
use rand_distr::{Distribution, Normal, Uniform};
use serde::{Deserialize, Serialize};

use super::{baird, mdp::MdpFile};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum FeatureDist {
    Uniform,
    Gaussian,
    Relu,
}

impl FeatureDist {
    pub fn name(self) -> &'static str {
        match self {
            FeatureDist::Uniform => "uniform",
            FeatureDist::Gaussian => "gaussian",
            FeatureDist::Relu => "relu",
        }
    }

    /// Draw `n` feature vectors of length `k`.
    pub fn sample(self, n: usize, k: usize, rng: &mut impl rand::Rng) -> Vec<Vec<f64>> {
        let normal = Normal::new(0.0f64, 1.0).expect("valid");
        let uniform = Uniform::new(0.0f64, 1.0).expect("valid");
        (0..n)
            .map(|_| {
                (0..k)
                    .map(|_| match self {
                        FeatureDist::Uniform => uniform.sample(rng),
                        FeatureDist::Gaussian => normal.sample(rng),
                        FeatureDist::Relu => normal.sample(rng).max(0.0),
                    })
                    .collect()
            })
            .collect()
    }
}

/// The random-baird feature count `k` if it is valid (1 ≤ k ≤
/// [`crate::limits::MAX_FEATURES`]), else the one-line error naming `--features`.
pub fn check_features(k: usize) -> Result<usize, String> {
    if k == 0 {
        return Err(
            "--features: value 0 is invalid, expected a positive number of features".into(),
        );
    }
    if k > crate::limits::MAX_FEATURES {
        return Err(format!(
            "--features: value {k} exceeds the limit of {} features (docs/cli.md, Limits)",
            crate::limits::MAX_FEATURES
        ));
    }
    Ok(k)
}

/// Baird's MDP with k seeded random features per state.
pub fn random_baird(k: usize, dist: FeatureDist, seed: u64) -> MdpFile {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let features = dist.sample(baird::STATES, k, &mut rng);
    let mut m = baird::mdp_with_features(
        &format!("random-baird-k{k}-{}-s{seed}", dist.name()),
        features,
    );
    m.comment = Some(format!(
        "Baird's MDP with {k} random {} features per state, seed {seed} (crossnorm random-baird)",
        dist.name()
    ));
    m
}
