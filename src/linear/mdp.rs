//! Tabular MDP files (JSON) and their reduction to a [`Problem`].
//!
//! ```json
//! {
//!   "name": "baird",
//!   "gamma": 0.99,
//!   "states": 7, "actions": 2,
//!   "transitions": [[[P(s'|s,a) for s'] for a] for s],
//!   "rewards": [[r(s,a) for a] for s],
//!   "target_policy": [[π(a|s) for a] for s],
//!   "behaviour_policy": [[μ(a|s) for a] for s],
//!   "state_distribution": [d(s) for s],
//!   "state_features": [[φ(s) for k] for s],
//!   "theta0": [k numbers]
//! }
//! ```
//!
//! Exactly one of `state_features` (n × k) and `state_action_features`
//! (n × A × k) is given. `state_distribution` is the behaviour's state distribution;
//! when it is absent, it is the stationary distribution of the chain under
//! `behaviour_policy`. `behaviour_policy` is required for state-action features (the
//! rows are (s, a) pairs weighted d(s) μ(a|s)).
//!
//! Reduction (expected off-policy TD(0), importance weights folded into expectations):
//! * state features: one row per state s, weight d(s), φ'(s) = Σₐ π(a|s) Σ_{s'} P(s'|s,a) φ(s'),
//!   reward Σₐ π(a|s) r(s,a);
//! * state-action features: one row per (s, a), weight d(s) μ(a|s),
//!   φ'(s,a) = Σ_{s'} P(s'|s,a) Σ_{a'} π(a'|s') φ(s',a'), reward r(s,a).
use faer::Mat;
use serde::{Deserialize, Serialize};

use super::problem::{check_distribution, check_gamma, invalid, Problem, ProblemError, Rows};

#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MdpFile {
    pub name: String,
    pub gamma: f64,
    pub states: usize,
    pub actions: usize,
    /// `P[s][a][s']`.
    pub transitions: Vec<Vec<Vec<f64>>>,
    /// r(s, a).
    pub rewards: Vec<Vec<f64>>,
    /// π(a|s).
    pub target_policy: Vec<Vec<f64>>,
    /// μ(a|s).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub behaviour_policy: Option<Vec<Vec<f64>>>,
    /// d(s) under the behaviour.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub state_distribution: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub state_features: Option<Vec<Vec<f64>>>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub state_action_features: Option<Vec<Vec<Vec<f64>>>>,
    pub theta0: Vec<f64>,
    /// Free text (where the MDP came from); ignored by the solver.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub comment: Option<String>,
}

fn check_len<T>(field: &str, v: &[T], want: usize, what: &str) -> Result<(), ProblemError> {
    if v.len() != want {
        return Err(invalid(
            field,
            format!("has length {}, expected {want} ({what})", v.len()),
        ));
    }
    Ok(())
}

fn check_policy(field: &str, p: &[Vec<f64>], n: usize, na: usize) -> Result<(), ProblemError> {
    check_len(field, p, n, "states")?;
    for (s, row) in p.iter().enumerate() {
        let f = format!("{field}[{s}]");
        check_len(&f, row, na, "actions")?;
        check_distribution(&f, row)?;
    }
    Ok(())
}

fn check_finite_rows(
    field: &str,
    rows: &[Vec<f64>],
    k: usize,
    what: &str,
) -> Result<(), ProblemError> {
    for (i, r) in rows.iter().enumerate() {
        let f = format!("{field}[{i}]");
        check_len(&f, r, k, what)?;
        if let Some((j, v)) = r.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(invalid(
                format!("{f}[{j}]"),
                format!("value {v} is not finite"),
            ));
        }
        if let Some((j, v)) = r
            .iter()
            .enumerate()
            .find(|(_, v)| v.abs() > crate::limits::MAX_PROBLEM_MAGNITUDE)
        {
            return Err(invalid(
                format!("{f}[{j}]"),
                super::problem::magnitude_detail(*v),
            ));
        }
    }
    Ok(())
}

/// Every entry of a vector finite and within the magnitude limit; the error names
/// `field[j]`.
fn check_finite_vec(field: &str, v: &[f64]) -> Result<(), ProblemError> {
    if let Some((j, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(invalid(
            format!("{field}[{j}]"),
            format!("value {x} is not finite"),
        ));
    }
    if let Some((j, x)) = v
        .iter()
        .enumerate()
        .find(|(_, x)| x.abs() > crate::limits::MAX_PROBLEM_MAGNITUDE)
    {
        return Err(invalid(
            format!("{field}[{j}]"),
            super::problem::magnitude_detail(*x),
        ));
    }
    Ok(())
}

impl MdpFile {
    /// Check every field; the error names the field, its value, and what is accepted.
    pub fn validate(&self) -> Result<(), ProblemError> {
        let (n, na) = (self.states, self.actions);
        if n == 0 {
            return Err(invalid("states", "value 0, expected at least 1"));
        }
        if na == 0 {
            return Err(invalid("actions", "value 0, expected at least 1"));
        }
        check_gamma(self.gamma)?;
        check_len("transitions", &self.transitions, n, "states")?;
        for (s, per_a) in self.transitions.iter().enumerate() {
            check_len(&format!("transitions[{s}]"), per_a, na, "actions")?;
            for (a, row) in per_a.iter().enumerate() {
                let f = format!("transitions[{s}][{a}]");
                check_len(&f, row, n, "states")?;
                check_distribution(&f, row)?;
            }
        }
        check_finite_rows("rewards", &self.rewards, na, "actions")?;
        check_len("rewards", &self.rewards, n, "states")?;
        check_policy("target_policy", &self.target_policy, n, na)?;
        if let Some(mu) = &self.behaviour_policy {
            check_policy("behaviour_policy", mu, n, na)?;
        }
        if let Some(d) = &self.state_distribution {
            check_len("state_distribution", d, n, "states")?;
            check_distribution("state_distribution", d)?;
        } else if self.behaviour_policy.is_none() {
            return Err(invalid(
                "state_distribution",
                "is missing, and so is behaviour_policy; give either",
            ));
        }
        let k = self.theta0.len();
        if k == 0 {
            return Err(invalid(
                "theta0",
                "is empty, expected one entry per feature",
            ));
        }
        check_finite_vec("theta0", &self.theta0)?;
        match (&self.state_features, &self.state_action_features) {
            (Some(f), None) => {
                check_len("state_features", f, n, "states")?;
                check_finite_rows("state_features", f, k, "features, the length of theta0")?;
            }
            (None, Some(f)) => {
                check_len("state_action_features", f, n, "states")?;
                for (s, per_a) in f.iter().enumerate() {
                    let field = format!("state_action_features[{s}]");
                    check_len(&field, per_a, na, "actions")?;
                    check_finite_rows(&field, per_a, k, "features, the length of theta0")?;
                }
                if self.behaviour_policy.is_none() {
                    return Err(invalid(
                        "behaviour_policy",
                        "is missing; state-action features need μ(a|s)",
                    ));
                }
            }
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "state_action_features",
                    "given together with state_features; give exactly one",
                ))
            }
            (None, None) => {
                return Err(invalid(
                    "state_features",
                    "is missing (and so is state_action_features)",
                ))
            }
        }
        Ok(())
    }

    /// The behaviour's state distribution: given, or the stationary distribution of
    /// P_μ(s'|s) = Σₐ μ(a|s) P(s'|s,a), solved from dᵀ(P_μ − I) = 0, Σd = 1.
    pub fn behaviour_distribution(&self) -> Result<Vec<f64>, ProblemError> {
        if let Some(d) = &self.state_distribution {
            return Ok(d.clone());
        }
        let mu = self.behaviour_policy.as_ref().expect("validated");
        let n = self.states;
        let p_mu = |s: usize, t: usize| {
            (0..self.actions)
                .map(|a| mu[s][a] * self.transitions[s][a][t])
                .sum::<f64>()
        };
        // Rows 0..n-1 of (P_μᵀ − I) d = 0, the last replaced by Σd = 1.
        let a = Mat::from_fn(n, n, |i, j| {
            if i == n - 1 {
                1.0
            } else {
                p_mu(j, i) - if i == j { 1.0 } else { 0.0 }
            }
        });
        let mut rhs = Mat::zeros(n, 1);
        rhs[(n - 1, 0)] = 1.0;
        let sol = faer::linalg::solvers::Solve::solve(&a.full_piv_lu(), rhs.as_ref());
        let d: Vec<f64> = (0..n).map(|i| sol[(i, 0)]).collect();
        let ok = d.iter().all(|v| v.is_finite() && *v > -1e-9)
            && (d.iter().sum::<f64>() - 1.0).abs() < 1e-6;
        if !ok {
            return Err(invalid(
                "behaviour_policy",
                "its chain has no unique stationary distribution; give state_distribution",
            ));
        }
        Ok(d.into_iter().map(|v| v.max(0.0)).collect())
    }

    /// Validate, then reduce to rows (see the module docs).
    pub fn to_problem(&self) -> Result<Problem, ProblemError> {
        self.validate()?;
        let (n, na, k) = (self.states, self.actions, self.theta0.len());
        let d = self.behaviour_distribution()?;
        let pi = &self.target_policy;
        let p = &self.transitions;
        let rows = match (&self.state_features, &self.state_action_features) {
            (Some(f), _) => {
                let next = Mat::from_fn(n, k, |s, j| {
                    (0..na)
                        .map(|a| pi[s][a] * (0..n).map(|t| p[s][a][t] * f[t][j]).sum::<f64>())
                        .sum()
                });
                Rows {
                    weights: d,
                    phi: Mat::from_fn(n, k, |s, j| f[s][j]),
                    next_phi: next,
                    reward: (0..n)
                        .map(|s| (0..na).map(|a| pi[s][a] * self.rewards[s][a]).sum())
                        .collect(),
                }
            }
            (None, Some(f)) => {
                let mu = self.behaviour_policy.as_ref().expect("validated");
                // E_{a'~π}[φ(s', a')] per next state.
                let f_pi: Vec<Vec<f64>> = (0..n)
                    .map(|t| {
                        (0..k)
                            .map(|j| (0..na).map(|a| pi[t][a] * f[t][a][j]).sum())
                            .collect()
                    })
                    .collect();
                let idx = |i: usize| (i / na, i % na);
                Rows {
                    weights: (0..n * na)
                        .map(|i| d[idx(i).0] * mu[idx(i).0][idx(i).1])
                        .collect(),
                    phi: Mat::from_fn(n * na, k, |i, j| f[idx(i).0][idx(i).1][j]),
                    next_phi: Mat::from_fn(n * na, k, |i, j| {
                        let (s, a) = idx(i);
                        (0..n).map(|t| p[s][a][t] * f_pi[t][j]).sum()
                    }),
                    reward: (0..n * na)
                        .map(|i| self.rewards[idx(i).0][idx(i).1])
                        .collect(),
                }
            }
            _ => unreachable!("validated"),
        };
        let transition = self.row_transition();
        let mut problem =
            Problem::from_rows(self.name.clone(), self.gamma, rows, self.theta0.clone())?;
        problem.transition = Some(transition);
        Ok(problem)
    }

    /// The target policy's transition matrix over the rows of [`MdpFile::to_problem`]:
    /// P(s, t) = Σₐ π(a|s) p(t|s, a) for state features, P((s, a), (t, a')) =
    /// p(t|s, a) π(a'|t) for state-action features; so that φ' = PΦ row by row.
    pub fn row_transition(&self) -> Mat<f64> {
        let (n, na) = (self.states, self.actions);
        let (pi, p) = (&self.target_policy, &self.transitions);
        if self.state_features.is_some() {
            Mat::from_fn(n, n, |s, t| (0..na).map(|a| pi[s][a] * p[s][a][t]).sum())
        } else {
            Mat::from_fn(n * na, n * na, |i, j| {
                let ((s, a), (t, b)) = ((i / na, i % na), (j / na, j % na));
                p[s][a][t] * pi[t][b]
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Baird's behaviour chain (dashed 6/7, solid 1/7) has the uniform stationary distribution.
    #[test]
    fn baird_stationary_distribution_is_uniform() {
        let d = crate::linear::baird::mdp()
            .behaviour_distribution()
            .unwrap();
        for v in d {
            assert!((v - 1.0 / 7.0).abs() < 1e-12);
        }
    }

    /// Two states, two actions, state-action features (one-hot): rows are (s, a) with
    /// weight d(s)μ(a|s); φ'(s,a) = Σ_{s'} P(s'|s,a) Σ_{a'} π(a'|s') φ(s',a').
    #[test]
    fn state_action_reduction_by_hand() {
        let one_hot = |i: usize| {
            (0..4)
                .map(|j| if i == j { 1.0 } else { 0.0 })
                .collect::<Vec<f64>>()
        };
        let m = MdpFile {
            name: "two".into(),
            gamma: 0.5,
            states: 2,
            actions: 2,
            // action 0 stays, action 1 switches
            transitions: vec![
                vec![vec![1.0, 0.0], vec![0.0, 1.0]],
                vec![vec![0.0, 1.0], vec![1.0, 0.0]],
            ],
            rewards: vec![vec![1.0, 2.0], vec![3.0, 4.0]],
            target_policy: vec![vec![1.0, 0.0], vec![0.25, 0.75]],
            behaviour_policy: Some(vec![vec![0.5, 0.5], vec![0.5, 0.5]]),
            state_distribution: Some(vec![0.4, 0.6]),
            state_features: None,
            state_action_features: Some(vec![
                vec![one_hot(0), one_hot(1)],
                vec![one_hot(2), one_hot(3)],
            ]),
            theta0: vec![0.0; 4],
            comment: None,
        };
        let p = m.to_problem().unwrap();
        let r = p.rows.as_ref().unwrap();
        assert_eq!(r.weights, vec![0.2, 0.2, 0.3, 0.3]);
        assert_eq!(r.reward, vec![1.0, 2.0, 3.0, 4.0]);
        // (s=0, a=1) switches to s'=1, where π = (0.25, 0.75): φ' = 0.25 e₂ + 0.75 e₃.
        assert_eq!(
            (0..4).map(|j| r.next_phi[(1, j)]).collect::<Vec<_>>(),
            vec![0.0, 0.0, 0.25, 0.75]
        );
        // (s=1, a=1) switches to s'=0, where π = (1, 0): φ' = e₀.
        assert_eq!(
            (0..4).map(|j| r.next_phi[(3, j)]).collect::<Vec<_>>(),
            vec![1.0, 0.0, 0.0, 0.0]
        );
    }

    #[test]
    fn missing_behaviour_for_state_action_features_is_an_error() {
        let mut m = crate::linear::baird::mdp();
        m.state_distribution = Some(vec![1.0 / 7.0; 7]);
        m.behaviour_policy = None;
        m.state_action_features = Some(vec![vec![vec![1.0; 8]; 2]; 7]);
        m.state_features = None;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("behaviour_policy"), "{e}");
    }
}
