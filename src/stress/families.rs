//! Seeded families of random off-policy evaluation problems, each an [`MdpFile`].
//!
//! Every MDP is drawn from its own ChaCha8 stream seeded by [`mdp_seed`]`(root, index)`,
//! so MDP `i` of a sweep is the same on any machine, shard or thread count.
//!
//! Common to all families (n states, A actions, k features, discount γ):
//! * features: one vector per state (n × k, [`FeatureKind::State`]) or per state-action
//!   pair (n × A × k, [`FeatureKind::StateAction`]), entries i.i.d. from
//!   [`FeatureDist`]: `gaussian` N(0, 1), `uniform` U[0, 1), or `relu` max(0, N(0, 1))
//!   (non-negative and sparse, like a ReLU critic's last layer);
//! * rewards r(s, a) ~ N(0, 1) (0 for `star`), θ₀ ~ N(0, 1)ᵏ. Neither changes the growth
//!   rate; both matter for the ln V̄ that `phase-diagram` draws;
//! * Dir(1) below is the flat Dirichlet: uniform on the probability simplex.
//!
//! Families (transitions P(·|s, a), target π(·|s), behaviour μ(·|s), state distribution d):
//! * `dense`: P(·|s,a) ~ Dir(1ₙ), π(·|s) ~ Dir(1_A), μ(·|s) ~ Dir(1_A), and d ~ Dir(1ₙ)
//!   drawn independently — unrelated to the target's (or the behaviour's) stationary
//!   distribution;
//! * `sparse`: as `dense`, but each (s, a) reaches only `reach` distinct states, drawn
//!   uniformly without replacement, with Dir(1) probabilities over them;
//! * `star`: Baird's structure generalized to n states and random features: action 0
//!   ("dashed") goes uniformly to one of the spokes 0..n−2, action 1 ("solid") to the
//!   hub n−1; the target always takes solid, the behaviour takes solid w.p. 1/n, so d is
//!   uniform (the behaviour's stationary distribution, as in Baird). Always 2 actions;
//! * `near-on-policy`: P and π as `dense`, μ = (1 − ε) π + ε Dir(1_A) and
//!   d = (1 − ε) d_π + ε Dir(1ₙ), d_π the stationary distribution of the target chain
//!   P_π(s'|s) = Σₐ π(a|s) P(s'|s,a). At ε = 0 this is on-policy TD, which is stable for
//!   any features (Tsitsiklis & Van Roy 1997): a control for the unnormalized point.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::linear::{mdp::MdpFile, random::FeatureDist};

/// A random-MDP family (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    Dense,
    Sparse,
    Star,
    NearOnPolicy,
}

impl Family {
    pub fn name(self) -> &'static str {
        match self {
            Family::Dense => "dense",
            Family::Sparse => "sparse",
            Family::Star => "star",
            Family::NearOnPolicy => "near-on-policy",
        }
    }
}

/// Whether features belong to states or to state-action pairs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum FeatureKind {
    State,
    StateAction,
}

/// The settings a family draws its MDPs with, besides the family itself: sizes, the
/// feature law, the discount and the knobs of particular families. A sweep holds one
/// for all its families ([`crate::stress::sweep::SweepConfig`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MdpSettings {
    pub states: usize,
    pub actions: usize,
    pub features: usize,
    pub feature_kind: FeatureKind,
    pub feature_dist: FeatureDist,
    pub gamma: f64,
    /// `sparse`: states reachable from each (s, a).
    pub reach: usize,
    /// `near-on-policy`: ε, the weight of the off-policy perturbation.
    pub mix: f64,
    /// c of the symmetric Dirichlet Dir(c) that draws transition rows and the state
    /// distribution (`dense`, `sparse`, `near-on-policy`); c < 1 makes them peaked.
    pub concentration: f64,
}

impl MdpSettings {
    /// `n = …, A = …, k = …`: the sizes, as the counterexamples' comments state them.
    pub fn sizes_text(&self) -> String {
        format!(
            "n = {}, A = {}, k = {}",
            self.states, self.actions, self.features
        )
    }

    /// The numbers one MDP of these settings holds: transitions n·A·n, rewards and both
    /// policies 3·n·A, the state distribution n, features n·k or n·A·k, and θ₀ k.
    pub fn mdp_entries(&self) -> u128 {
        let (n, a, k) = (
            self.states as u128,
            self.actions as u128,
            self.features as u128,
        );
        let features = match self.feature_kind {
            FeatureKind::State => n * k,
            FeatureKind::StateAction => n * a * k,
        };
        n * a * n + 3 * n * a + n + features + k
    }

    /// The sizes against the stated limits ([`crate::limits`]), checked before anything
    /// is allocated: `--states` and `--actions` at most
    /// [`MAX_MDP_DIM`](crate::limits::MAX_MDP_DIM), `--features` at most
    /// [`MAX_FEATURES`](crate::limits::MAX_FEATURES) (what every problem may have), and
    /// one MDP at most [`MAX_MDP_ENTRIES`](crate::limits::MAX_MDP_ENTRIES) numbers. The
    /// error names the flags and the values.
    pub fn check_limits(&self) -> Result<(), String> {
        use crate::limits::{at_most, MAX_FEATURES, MAX_MDP_DIM, MAX_MDP_ENTRIES};
        for (flag, v, max) in [
            ("--states", self.states, MAX_MDP_DIM),
            ("--features", self.features, MAX_FEATURES),
            ("--actions", self.actions, MAX_MDP_DIM),
        ] {
            at_most(flag, v, max).map_err(|e| e.to_string())?;
        }
        let entries = self.mdp_entries();
        if entries > MAX_MDP_ENTRIES as u128 {
            return Err(format!(
                "--states {} --actions {} --features {}: one MDP holds {entries} numbers \
                 (n·A·n transitions and the features), above the limit of {MAX_MDP_ENTRIES} \
                 (docs/cli.md, Limits)",
                self.states, self.actions, self.features
            ));
        }
        Ok(())
    }

    /// `{kind:?} features, {law}` (e.g. `StateAction features, gaussian`), likewise.
    pub fn features_text(&self) -> String {
        format!(
            "{:?} features, {}",
            self.feature_kind,
            self.feature_dist.name()
        )
    }
}

/// Everything that defines a family's distribution over MDPs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FamilySpec {
    pub family: Family,
    #[serde(flatten)]
    pub mdp: MdpSettings,
}

impl FamilySpec {
    /// Check the sizes; the error names the flag and the value.
    pub fn validate(&self) -> Result<(), String> {
        self.mdp.check_limits()?;
        if self.mdp.states == 0 {
            return Err("--states: value 0 is invalid, expected at least 1 state".into());
        }
        if self.mdp.features == 0 {
            return Err("--features: value 0 is invalid, expected at least 1 feature".into());
        }
        if self.mdp.actions == 0 {
            return Err("--actions: value 0 is invalid, expected at least 1 action".into());
        }
        if self.family == Family::Star {
            if self.mdp.actions != 2 {
                return Err(format!("--actions: value {} is invalid for family star, which has exactly 2 actions (dashed, solid)", self.mdp.actions));
            }
            if self.mdp.states < 2 {
                return Err(format!("--states: value {} is invalid for family star, expected at least 2 (spokes and a hub)", self.mdp.states));
            }
        }
        if self.family == Family::Sparse && self.mdp.reach == 0 {
            return Err("--reach: value 0 is invalid, expected at least 1 reachable state".into());
        }
        if !(0.0..=1.0).contains(&self.mdp.mix) {
            return Err(format!("--mix: value {} is outside [0, 1]", self.mdp.mix));
        }
        if !(self.mdp.concentration.is_finite() && self.mdp.concentration > 0.0) {
            return Err(format!(
                "--concentration: value {} is invalid, expected a finite number > 0",
                self.mdp.concentration
            ));
        }
        if !(0.0..=1.0).contains(&self.mdp.gamma) {
            return Err(format!(
                "--gamma: value {} is outside [0, 1]",
                self.mdp.gamma
            ));
        }
        Ok(())
    }

    /// MDP `index` of a sweep with root seed `root`.
    pub fn generate(&self, root: u64, index: u64) -> MdpFile {
        let seed = mdp_seed(root, index);
        let mut m = self.generate_seeded(seed);
        m.name = format!(
            "stress-{}-n{}-a{}-k{}-{}-{}-root{}-i{}",
            self.family.name(),
            self.mdp.states,
            self.mdp.actions,
            self.mdp.features,
            match self.mdp.feature_kind {
                FeatureKind::State => "s",
                FeatureKind::StateAction => "sa",
            },
            self.mdp.feature_dist.name(),
            root,
            index
        );
        m
    }

    /// An MDP from an explicit seed (no name beyond the family's).
    pub fn generate_seeded(&self, seed: u64) -> MdpFile {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (n, na, k) = (self.mdp.states, self.mdp.actions, self.mdp.features);
        let rng = &mut rng;
        let (transitions, target, behaviour, dist) = match self.family {
            Family::Dense | Family::NearOnPolicy => {
                let c = self.mdp.concentration;
                let p: Vec<Vec<Vec<f64>>> = (0..n)
                    .map(|_| (0..na).map(|_| dirichlet(n, c, rng)).collect())
                    .collect();
                let pi: Vec<Vec<f64>> = (0..n).map(|_| dirichlet1(na, rng)).collect();
                let mu0: Vec<Vec<f64>> = (0..n).map(|_| dirichlet1(na, rng)).collect();
                let d0 = dirichlet(n, c, rng);
                if self.family == Family::Dense {
                    (p, pi, mu0, d0)
                } else {
                    let eps = self.mdp.mix;
                    let d_pi = stationary(&chain(&p, &pi));
                    let mu = pi.iter().zip(&mu0).map(|(a, b)| mix(a, b, eps)).collect();
                    let d = mix(&d_pi, &d0, eps);
                    (p, pi, mu, d)
                }
            }
            Family::Sparse => {
                let reach = self.mdp.reach.min(n);
                let mut order: Vec<usize> = (0..n).collect();
                let p = (0..n)
                    .map(|_| {
                        (0..na)
                            .map(|_| {
                                // Partial Fisher–Yates: the first `reach` entries are a uniform subset.
                                for i in 0..reach {
                                    let j = rng.random_range(i..n);
                                    order.swap(i, j);
                                }
                                let w = dirichlet(reach, self.mdp.concentration, rng);
                                let mut row = vec![0.0; n];
                                for (i, wi) in w.into_iter().enumerate() {
                                    row[order[i]] = wi;
                                }
                                row
                            })
                            .collect()
                    })
                    .collect();
                let pi = (0..n).map(|_| dirichlet1(na, rng)).collect();
                let mu = (0..n).map(|_| dirichlet1(na, rng)).collect();
                (p, pi, mu, dirichlet(n, self.mdp.concentration, rng))
            }
            Family::Star => {
                let spokes = n - 1;
                let dashed: Vec<f64> = (0..n)
                    .map(|t| if t < spokes { 1.0 / spokes as f64 } else { 0.0 })
                    .collect();
                let solid: Vec<f64> = (0..n)
                    .map(|t| if t == spokes { 1.0 } else { 0.0 })
                    .collect();
                let p = vec![vec![dashed, solid]; n];
                let pi = vec![vec![0.0, 1.0]; n];
                let mu = vec![vec![spokes as f64 / n as f64, 1.0 / n as f64]; n];
                (p, pi, mu, vec![1.0 / n as f64; n])
            }
        };
        let (state_features, state_action_features) = match self.mdp.feature_kind {
            FeatureKind::State => (Some(self.mdp.feature_dist.sample(n, k, rng)), None),
            FeatureKind::StateAction => (
                None,
                Some(
                    (0..n)
                        .map(|_| self.mdp.feature_dist.sample(na, k, rng))
                        .collect::<Vec<_>>(),
                ),
            ),
        };
        let rewards = if self.family == Family::Star {
            vec![vec![0.0; na]; n]
        } else {
            (0..n)
                .map(|_| (0..na).map(|_| StandardNormal.sample(rng)).collect())
                .collect()
        };
        let theta0 = (0..k).map(|_| StandardNormal.sample(rng)).collect();
        MdpFile {
            name: format!("stress-{}", self.family.name()),
            gamma: self.mdp.gamma,
            states: n,
            actions: na,
            transitions,
            rewards,
            target_policy: target,
            behaviour_policy: Some(behaviour),
            state_distribution: Some(dist),
            state_features,
            state_action_features,
            theta0,
            comment: None,
        }
    }
}

/// SplitMix64's finalizer: a bijective 64-bit mix.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of MDP `index` in a sweep with root seed `root`: depends on nothing else
/// (not on shards, chunks or threads).
pub fn mdp_seed(root: u64, index: u64) -> u64 {
    splitmix64(splitmix64(root) ^ index)
}

/// A flat Dirichlet draw (uniform on the simplex): normalized Exp(1) variables.
/// Every entry is strictly positive.
pub fn dirichlet1(len: usize, rng: &mut impl Rng) -> Vec<f64> {
    // 1 − U ∈ (0, 1], so −ln is finite; a tiny floor keeps every entry > 0.
    let mut v: Vec<f64> = (0..len)
        .map(|_| (-(1.0 - rng.random::<f64>()).ln()).max(1e-300))
        .collect();
    let s: f64 = v.iter().sum();
    v.iter_mut().for_each(|x| *x /= s);
    v
}

/// A symmetric Dirichlet Dir(c) draw: normalized Gamma(c, 1) variables (Exp(1) at c = 1),
/// every entry floored at 10⁻³⁰⁰ before normalizing so distributions stay positive.
pub fn dirichlet(len: usize, c: f64, rng: &mut impl Rng) -> Vec<f64> {
    if c == 1.0 {
        return dirichlet1(len, rng);
    }
    let gamma = rand_distr::Gamma::new(c, 1.0).expect("concentration validated > 0");
    let mut v: Vec<f64> = (0..len).map(|_| gamma.sample(rng).max(1e-300)).collect();
    let s: f64 = v.iter().sum();
    v.iter_mut().for_each(|x| *x /= s);
    v
}

fn mix(a: &[f64], b: &[f64], eps: f64) -> Vec<f64> {
    a.iter()
        .zip(b)
        .map(|(x, y)| (1.0 - eps) * x + eps * y)
        .collect()
}

/// P_π(s'|s) = Σₐ π(a|s) P(s'|s,a), row-major n × n.
pub fn chain(p: &[Vec<Vec<f64>>], pi: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let n = p.len();
    (0..n)
        .map(|s| {
            (0..n)
                .map(|t| pi[s].iter().zip(&p[s]).map(|(w, row)| w * row[t]).sum())
                .collect()
        })
        .collect()
}

/// The stationary distribution of a row-stochastic chain: dᵀ(P − I) = 0, Σd = 1, solved
/// by LU (the chains of the `dense` family are irreducible, so it is unique).
pub fn stationary(p: &[Vec<f64>]) -> Vec<f64> {
    let n = p.len();
    let a = faer::Mat::from_fn(n, n, |i, j| {
        if i == n - 1 {
            1.0
        } else {
            p[j][i] - if i == j { 1.0 } else { 0.0 }
        }
    });
    let mut rhs = faer::Mat::zeros(n, 1);
    rhs[(n - 1, 0)] = 1.0;
    let sol = faer::linalg::solvers::Solve::solve(&a.full_piv_lu(), rhs.as_ref());
    let d: Vec<f64> = (0..n).map(|i| sol[(i, 0)].max(0.0)).collect();
    let s: f64 = d.iter().sum();
    d.into_iter().map(|v| v / s).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::{growth_rate, SolveSettings, Verdict};

    fn spec(family: Family, kind: FeatureKind, n: usize, k: usize) -> FamilySpec {
        FamilySpec {
            family,
            mdp: MdpSettings {
                states: n,
                actions: if family == Family::Star { 2 } else { 3 },
                features: k,
                feature_kind: kind,
                feature_dist: FeatureDist::Relu,
                gamma: 0.99,
                reach: 2,
                mix: 0.01,
                concentration: 0.3,
            },
        }
    }

    const FAMILIES: [Family; 4] = [
        Family::Dense,
        Family::Sparse,
        Family::Star,
        Family::NearOnPolicy,
    ];

    /// Every family gives valid MDP files: rows sum to 1, distributions positive, sizes right.
    #[test]
    fn every_family_produces_valid_mdps() {
        for family in FAMILIES {
            for kind in [FeatureKind::State, FeatureKind::StateAction] {
                for (n, k) in [(5, 3), (7, 7), (7, 8), (12, 20)] {
                    let s = spec(family, kind, n, k);
                    s.validate().unwrap();
                    for i in 0..20 {
                        let m = s.generate(9, i);
                        m.validate().unwrap_or_else(|e| {
                            panic!("{family:?} {kind:?} n={n} k={k} i={i}: {e}")
                        });
                        let d = m.state_distribution.as_ref().unwrap();
                        assert!(d.iter().all(|v| *v > 0.0), "{family:?}: d has a zero entry");
                        assert!((d.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                        for row in m.transitions.iter().flatten() {
                            assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                            assert!(row.iter().all(|p| *p >= 0.0));
                        }
                        for pol in [&m.target_policy, m.behaviour_policy.as_ref().unwrap()] {
                            assert!(pol
                                .iter()
                                .all(|r| (r.iter().sum::<f64>() - 1.0).abs() < 1e-12));
                        }
                        if family == Family::Sparse {
                            assert!(m.transitions.iter().flatten().all(|r| r
                                .iter()
                                .filter(|p| **p > 0.0)
                                .count()
                                <= 2));
                        }
                        assert_eq!(m.theta0.len(), k);
                        m.to_problem().unwrap();
                    }
                }
            }
        }
    }

    /// Regression: a misplaced `.max` once made every flat Dirichlet draw exactly uniform.
    /// Dir(1) on 2 entries has E[max] = 3/4 and Dir(c) draws are not uniform either.
    #[test]
    fn dirichlet_draws_are_random_with_the_right_mean() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mean_max: f64 = (0..4000)
            .map(|_| dirichlet1(2, &mut rng).into_iter().fold(0.0, f64::max))
            .sum::<f64>()
            / 4000.0;
        assert!((mean_max - 0.75).abs() < 0.02, "E[max] = {mean_max}");
        let v = dirichlet(5, 0.3, &mut rng);
        assert!(v.iter().any(|x| (x - 0.2).abs() > 1e-3), "{v:?}");
        let m = spec(Family::Dense, FeatureKind::State, 5, 3).generate(2, 0);
        assert!(m.target_policy.iter().any(|r| (r[0] - r[1]).abs() > 1e-3));
    }

    /// Same (root, index) ⇒ the same MDP; different indices ⇒ different MDPs.
    #[test]
    fn seeds_depend_only_on_root_and_index() {
        let s = spec(Family::Dense, FeatureKind::State, 7, 8);
        assert_eq!(s.generate(3, 17), s.generate(3, 17));
        assert_ne!(s.generate(3, 17).transitions, s.generate(3, 18).transitions);
        assert_ne!(s.generate(3, 17).transitions, s.generate(4, 17).transitions);
    }

    /// The generators are not trivial: plain TD (0, 0) converges on nearly all
    /// near-on-policy MDPs, and diverges on a positive fraction of dense ones.
    #[test]
    fn near_on_policy_is_stable_and_dense_is_not() {
        let settings = SolveSettings::default();
        let frac = |family: Family| {
            let mut s = spec(family, FeatureKind::State, 7, 8);
            s.mdp.feature_dist = FeatureDist::Gaussian;
            s.mdp.actions = 2;
            let diverging = (0..400)
                .filter(|&i| {
                    growth_rate(&s.generate(5, i).to_problem().unwrap(), 0.0, 0.0, &settings).2
                        == Verdict::Diverges
                })
                .count();
            diverging as f64 / 400.0
        };
        let (near, dense) = (frac(Family::NearOnPolicy), frac(Family::Dense));
        assert!(near <= 0.01, "near-on-policy diverges at (0, 0) for {near}");
        assert!(dense >= 0.05, "dense diverges at (0, 0) for only {dense}");
    }

    /// At ε = 0 the near-on-policy family is on-policy: d is the target's stationary distribution.
    #[test]
    fn near_on_policy_at_zero_mix_is_stationary() {
        let mut s = spec(Family::NearOnPolicy, FeatureKind::State, 6, 3);
        s.mdp.mix = 0.0;
        let m = s.generate(1, 0);
        let d = m.state_distribution.clone().unwrap();
        let p = chain(&m.transitions, &m.target_policy);
        for t in 0..6 {
            let next: f64 = (0..6).map(|s| d[s] * p[s][t]).sum();
            assert!((next - d[t]).abs() < 1e-12, "dᵀP_π ≠ dᵀ at {t}");
        }
    }
}
