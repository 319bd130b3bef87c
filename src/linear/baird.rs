//! Baird's counterexample (Sutton & Barto, 2nd ed., §11.2), exactly.
//!
//! 7 states, 8 weights: states 1–6 have v = 2wᵢ + w₈, state 7 has v = w₇ + 2w₈.
//! Behaviour: dashed (to one of states 1–6 uniformly) w.p. 6/7, solid (to state 7)
//! w.p. 1/7, so the state distribution is uniform; target: always solid. Rewards 0,
//! γ = 0.99, start w = (1,1,1,1,1,1,10,1).
use super::mdp::MdpFile;

pub const STATES: usize = 7;
pub const FEATURES: usize = 8;
pub const GAMMA: f64 = 0.99;

/// Baird's features φ(s) (rows = states 1..7).
pub fn features() -> Vec<Vec<f64>> {
    (0..STATES)
        .map(|s| {
            let mut f = vec![0.0; FEATURES];
            if s < 6 {
                f[s] = 2.0;
                f[7] = 1.0;
            } else {
                f[6] = 1.0;
                f[7] = 2.0;
            }
            f
        })
        .collect()
}

/// Baird's start vector, generalized to k features: all ones, entry k−1 (1-based) = 10.
/// For k = 8 this is (1,1,1,1,1,1,10,1).
pub fn theta0(k: usize) -> Vec<f64> {
    let mut t = vec![1.0; k];
    if k >= 2 {
        t[k - 2] = 10.0;
    }
    t
}

/// Baird's MDP with the given state features (n = 7 rows of length k).
/// Actions: 0 = dashed (uniform over states 1–6), 1 = solid (to state 7).
pub fn mdp_with_features(name: &str, features: Vec<Vec<f64>>) -> MdpFile {
    let k = features[0].len();
    let dashed: Vec<f64> = (0..STATES)
        .map(|t| if t < 6 { 1.0 / 6.0 } else { 0.0 })
        .collect();
    let solid: Vec<f64> = (0..STATES)
        .map(|t| if t == 6 { 1.0 } else { 0.0 })
        .collect();
    MdpFile {
        name: name.to_string(),
        gamma: GAMMA,
        states: STATES,
        actions: 2,
        transitions: vec![vec![dashed, solid]; STATES],
        rewards: vec![vec![0.0, 0.0]; STATES],
        target_policy: vec![vec![0.0, 1.0]; STATES],
        behaviour_policy: Some(vec![vec![6.0 / 7.0, 1.0 / 7.0]; STATES]),
        state_distribution: None,
        state_features: Some(features),
        state_action_features: None,
        theta0: theta0(k),
        comment: None,
    }
}

/// Baird's counterexample as an MDP file (the contents of mdps/baird.json).
pub fn mdp() -> MdpFile {
    let mut m = mdp_with_features("baird", features());
    m.comment = Some(
        "Baird's counterexample, Sutton & Barto (2nd ed.) §11.2; actions: 0 dashed, 1 solid".into(),
    );
    m
}

/// The Baird problem, ready to solve.
pub fn problem() -> super::Problem {
    mdp().to_problem().expect("Baird's MDP is valid")
}
