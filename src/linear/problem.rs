//! The reduced policy-evaluation problem and its moments.
//!
//! Rows i = 1..n (states, state-action pairs or buffer transitions) with weight dᵢ
//! (Σd = 1), features φᵢ ∈ ℝᵏ, expected next features φ'ᵢ, reward rᵢ, discount γ,
//! start vector θ₀. Moments, computed once (one GEMM each):
//!
//! ```text
//! μ = Σ dᵢ φᵢ   μ' = Σ dᵢ φ'ᵢ   C = Σ dᵢ φᵢ φᵢᵀ   X = Σ dᵢ φᵢ φ'ᵢᵀ   b = Σ dᵢ rᵢ φᵢ   r̄ = Σ dᵢ rᵢ
//! ```
//!
//! Recentering by m = α μ + β μ' then costs O(k²) per grid pixel ([`Moments::recentered`]).
use faer::{Accum, Mat, MatRef, Par};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A bad problem: names the field and the value, and what would be accepted.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ProblemError {
    #[error("field \"{field}\": {detail}")]
    Invalid { field: String, detail: String },
}

pub(crate) fn invalid(field: impl Into<String>, detail: impl Into<String>) -> ProblemError {
    ProblemError::Invalid {
        field: field.into(),
        detail: detail.into(),
    }
}

/// All rows of a tabular problem (kept so `problem.json` can store them and the
/// solver can use the rank-n form when n < k).
#[derive(Clone, Debug)]
pub struct Rows {
    /// dᵢ, Σd = 1.
    pub weights: Vec<f64>,
    /// n × k, row i is φᵢ.
    pub phi: Mat<f64>,
    /// n × k, row i is φ'ᵢ = E_π[φ(S', A') | row i].
    pub next_phi: Mat<f64>,
    /// rᵢ.
    pub reward: Vec<f64>,
}

/// First and second moments of (φ, φ') under d.
#[derive(Clone, Debug)]
pub struct Moments {
    /// μ = Σ dᵢ φᵢ
    pub mu: Vec<f64>,
    /// μ' = Σ dᵢ φ'ᵢ
    pub mu_next: Vec<f64>,
    /// C = Σ dᵢ φᵢ φᵢᵀ (k × k)
    pub c: Mat<f64>,
    /// X = Σ dᵢ φᵢ φ'ᵢᵀ (k × k)
    pub x: Mat<f64>,
    /// b = Σ dᵢ rᵢ φᵢ
    pub b: Vec<f64>,
    /// r̄ = Σ dᵢ rᵢ
    pub rbar: f64,
    /// diag E[φ'φ'ᵀ] = Σ dᵢ φ'ᵢ ⊙ φ'ᵢ, the on-policy half's second moment per feature
    /// (what the joint-std scaling needs beside diag C). Always known for row problems;
    /// None for a moments file written before it was recorded.
    pub next_sq: Option<Vec<f64>>,
}

impl Moments {
    pub fn k(&self) -> usize {
        self.mu.len()
    }

    /// Moments of explicit rows: C = Φᵀ D Φ, X = Φᵀ D Φ' (one GEMM each, `par` inside).
    pub fn from_rows(rows: &Rows, par: Par) -> Moments {
        let (n, k) = (rows.phi.nrows(), rows.phi.ncols());
        let dphi = Mat::from_fn(n, k, |i, j| rows.weights[i] * rows.phi[(i, j)]);
        let mut c = Mat::zeros(k, k);
        let mut x = Mat::zeros(k, k);
        faer::linalg::matmul::matmul(
            c.as_mut(),
            Accum::Replace,
            dphi.transpose(),
            rows.phi.as_ref(),
            1.0,
            par,
        );
        faer::linalg::matmul::matmul(
            x.as_mut(),
            Accum::Replace,
            dphi.transpose(),
            rows.next_phi.as_ref(),
            1.0,
            par,
        );
        let col_sum = |m: MatRef<f64>, scale: &dyn Fn(usize) -> f64| -> Vec<f64> {
            (0..k)
                .map(|j| (0..n).map(|i| scale(i) * m[(i, j)]).sum())
                .collect()
        };
        let mu = col_sum(rows.phi.as_ref(), &|i| rows.weights[i]);
        let mu_next = col_sum(rows.next_phi.as_ref(), &|i| rows.weights[i]);
        let b = col_sum(rows.phi.as_ref(), &|i| rows.weights[i] * rows.reward[i]);
        let rbar = (0..n).map(|i| rows.weights[i] * rows.reward[i]).sum();
        let next_sq = (0..k)
            .map(|j| {
                (0..n)
                    .map(|i| rows.weights[i] * rows.next_phi[(i, j)] * rows.next_phi[(i, j)])
                    .sum()
            })
            .collect();
        Moments {
            mu,
            mu_next,
            c,
            x,
            b,
            rbar,
            next_sq: Some(next_sq),
        }
    }

    /// The recentering mixture m = α μ + β μ' (paper eq. 2).
    pub fn mixture(&self, alpha: f64, beta: f64) -> Vec<f64> {
        self.mu
            .iter()
            .zip(&self.mu_next)
            .map(|(a, b)| alpha * a + beta * b)
            .collect()
    }

    /// Â and b̂ for the recentering m:
    ///
    /// ```text
    /// Â = γ (X − μ mᵀ − m μ'ᵀ + m mᵀ) − (C − μ mᵀ − m μᵀ + m mᵀ)      b̂ = b − r̄ m
    /// ```
    ///
    /// so that the expected semi-gradient TD(0) update is θ ← θ + η (Â θ + b̂).
    pub fn recentered(&self, gamma: f64, m: &[f64]) -> (Mat<f64>, Vec<f64>) {
        let k = self.k();
        assert_eq!(m.len(), k, "recentered: m has the wrong length");
        let (mu, mun) = (&self.mu, &self.mu_next);
        let a = Mat::from_fn(k, k, |i, j| {
            let mm = m[i] * m[j];
            let x = self.x[(i, j)] - mu[i] * m[j] - m[i] * mun[j] + mm;
            let c = self.c[(i, j)] - mu[i] * m[j] - m[i] * mu[j] + mm;
            gamma * x - c
        });
        let b = self
            .b
            .iter()
            .zip(m)
            .map(|(b, m)| b - self.rbar * m)
            .collect();
        (a, b)
    }
}

/// A policy-evaluation problem in reduced form: moments, evaluation rows, γ, θ₀.
#[derive(Clone, Debug)]
pub struct Problem {
    pub name: String,
    pub gamma: f64,
    pub theta0: Vec<f64>,
    pub moments: Moments,
    /// Weights of the evaluation rows (Σ = 1); V̄ = Σ wₑ |θᵀ(φₑ − m)|.
    pub eval_weights: Vec<f64>,
    /// Evaluation rows' features (n_eval × k): all rows of a tabular problem,
    /// a fixed sample of a buffer.
    pub eval_phi: Mat<f64>,
    /// All rows, when the problem is tabular (None for buffer-sized problems).
    pub rows: Option<Rows>,
    /// For buffer-sized problems: (μₑ, Cₑ) = (Σ wₑ φₑ, Σ wₑ φₑφₑᵀ) of the evaluation
    /// rows, so a pixel can test in O(k³/3) whether every direction reaches V.
    pub eval_moments: Option<(Vec<f64>, Mat<f64>)>,
    /// X and C row-major, made on first use (a pixel builds Â row by row from them).
    pub(crate) row_major: RowMajorMoments,
    /// The target policy's transition matrix over the rows (n × n, rows summing to 1),
    /// with φ'ᵢ = Σⱼ Pᵢⱼ φⱼ, when the problem comes from an MDP
    /// ([`crate::linear::mdp::MdpFile::to_problem`]): TD(λ) and emphatic TD need it.
    /// None for problem files, buffers and rows given without an MDP.
    pub transition: Option<Mat<f64>>,
    /// Sampled rows of a moments problem (`features --samples N`): what sampled TD
    /// draws its minibatches from when there are no `rows`. Shared, not copied, by
    /// clones. The moments stay those of every row.
    pub samples: Option<std::sync::Arc<Rows>>,
}

/// The cache behind [`Problem::row_major_moments`]. A clone starts empty: a clone may
/// have its moments changed (ℓ2, the variants) before it is solved.
#[derive(Default)]
pub(crate) struct RowMajorMoments(std::sync::OnceLock<(Vec<f64>, Vec<f64>)>);

impl Clone for RowMajorMoments {
    fn clone(&self) -> Self {
        RowMajorMoments::default()
    }
}

impl std::fmt::Debug for RowMajorMoments {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RowMajorMoments")
    }
}

/// Streams rows (φ, φ', r) in chunks into [`Moments`] with uniform weights 1/n, so a
/// million-row buffer never needs its feature matrices in memory at once.
/// C and X are accumulated with one GEMM per chunk.
#[derive(Clone, Debug)]
pub struct MomentsAccumulator {
    n: u64,
    sum_phi: Vec<f64>,
    sum_next: Vec<f64>,
    c: Mat<f64>,
    x: Mat<f64>,
    b: Vec<f64>,
    r: f64,
    next_sq: Vec<f64>,
}

impl MomentsAccumulator {
    pub fn new(k: usize) -> Self {
        MomentsAccumulator {
            n: 0,
            next_sq: vec![0.0; k],
            sum_phi: vec![0.0; k],
            sum_next: vec![0.0; k],
            c: Mat::zeros(k, k),
            x: Mat::zeros(k, k),
            b: vec![0.0; k],
            r: 0.0,
        }
    }

    /// Add a chunk: rows of `phi`, `next_phi` (chunk × k) and their rewards.
    #[track_caller]
    pub fn add(&mut self, phi: MatRef<f64>, next_phi: MatRef<f64>, reward: &[f64], par: Par) {
        let k = self.sum_phi.len();
        assert!(
            phi.ncols() == k && next_phi.ncols() == k,
            "MomentsAccumulator::add: width is not k"
        );
        assert!(
            phi.nrows() == next_phi.nrows() && phi.nrows() == reward.len(),
            "MomentsAccumulator::add: rows differ"
        );
        faer::linalg::matmul::matmul(self.c.as_mut(), Accum::Add, phi.transpose(), phi, 1.0, par);
        faer::linalg::matmul::matmul(
            self.x.as_mut(),
            Accum::Add,
            phi.transpose(),
            next_phi,
            1.0,
            par,
        );
        for i in 0..phi.nrows() {
            for j in 0..k {
                self.sum_phi[j] += phi[(i, j)];
                self.sum_next[j] += next_phi[(i, j)];
                self.next_sq[j] += next_phi[(i, j)] * next_phi[(i, j)];
                self.b[j] += reward[i] * phi[(i, j)];
            }
            self.r += reward[i];
        }
        self.n += phi.nrows() as u64;
    }

    pub fn rows(&self) -> u64 {
        self.n
    }

    /// The moments of all rows added, each weighted 1/n.
    pub fn finish(self) -> Moments {
        let inv = 1.0 / self.n.max(1) as f64;
        let scale = |v: Vec<f64>| v.into_iter().map(|x| x * inv).collect();
        Moments {
            mu: scale(self.sum_phi),
            mu_next: scale(self.sum_next),
            c: Mat::from_fn(self.c.nrows(), self.c.ncols(), |i, j| self.c[(i, j)] * inv),
            x: Mat::from_fn(self.x.nrows(), self.x.ncols(), |i, j| self.x[(i, j)] * inv),
            b: scale(self.b),
            rbar: self.r * inv,
            next_sq: Some(scale(self.next_sq)),
        }
    }
}

fn check_finite(field: &str, values: impl Iterator<Item = f64>) -> Result<(), ProblemError> {
    for (i, v) in values.enumerate() {
        if !v.is_finite() {
            return Err(invalid(
                format!("{field}[{i}]"),
                format!("value {v} is not finite, expected a finite number"),
            ));
        }
        if v.abs() > crate::limits::MAX_PROBLEM_MAGNITUDE {
            return Err(invalid(format!("{field}[{i}]"), magnitude_detail(v)));
        }
    }
    Ok(())
}

/// At most [`crate::limits::MAX_FEATURES`] features.
fn check_feature_count(field: &str, k: usize) -> Result<(), ProblemError> {
    if k > crate::limits::MAX_FEATURES {
        return Err(invalid(
            field,
            format!(
                "has {k} features, above the limit of {} (docs/cli.md, Limits)",
                crate::limits::MAX_FEATURES
            ),
        ));
    }
    Ok(())
}

/// Why a number above [`crate::limits::MAX_PROBLEM_MAGNITUDE`] is refused.
pub(crate) fn magnitude_detail(v: f64) -> String {
    format!(
        "value {v:e} is above the magnitude limit {:e} (products of such numbers overflow float64), expected |x| ≤ {:e}",
        crate::limits::MAX_PROBLEM_MAGNITUDE,
        crate::limits::MAX_PROBLEM_MAGNITUDE
    )
}

/// Tolerance on Σd = 1 and on probability rows.
pub const PROB_TOL: f64 = 1e-6;

pub(crate) fn check_distribution(field: &str, p: &[f64]) -> Result<(), ProblemError> {
    check_finite(field, p.iter().copied())?;
    if let Some((i, v)) = p.iter().enumerate().find(|(_, v)| **v < 0.0) {
        return Err(invalid(
            format!("{field}[{i}]"),
            format!("value {v} is negative, expected a probability ≥ 0"),
        ));
    }
    let s: f64 = p.iter().sum();
    if (s - 1.0).abs() > PROB_TOL {
        return Err(invalid(
            field,
            format!("sums to {s}, expected 1 (tolerance {PROB_TOL:e})"),
        ));
    }
    Ok(())
}

impl Problem {
    /// ln V̄ at θ₀ without recentering, ln Σₑ wₑ |φₑᵀθ₀| over the evaluation rows (at
    /// least the smallest positive double): the scale the heatmaps' colour bar is
    /// anchored to (+30 by default), by the CLI and the Python module alike.
    pub fn start_ln_vbar(&self) -> f64 {
        let v: f64 = (0..self.eval_phi.nrows())
            .map(|e| {
                let dot: f64 = (0..self.k())
                    .map(|j| self.eval_phi[(e, j)] * self.theta0[j])
                    .sum();
                self.eval_weights[e] * dot.abs()
            })
            .sum();
        v.max(f64::MIN_POSITIVE).ln()
    }

    /// A tabular problem from explicit rows. Validates shapes, finiteness, Σd = 1, γ ∈ [0, 1].
    pub fn from_rows(
        name: impl Into<String>,
        gamma: f64,
        rows: Rows,
        theta0: Vec<f64>,
    ) -> Result<Problem, ProblemError> {
        let (n, k) = (rows.phi.nrows(), rows.phi.ncols());
        if n == 0 {
            return Err(invalid("phi", "has 0 rows, expected at least one"));
        }
        if k == 0 {
            return Err(invalid("phi", "has 0 features, expected at least one"));
        }
        check_feature_count("phi", k)?;
        if rows.next_phi.nrows() != n || rows.next_phi.ncols() != k {
            return Err(invalid(
                "next_phi",
                format!(
                    "is {}×{}, expected {n}×{k} like phi",
                    rows.next_phi.nrows(),
                    rows.next_phi.ncols()
                ),
            ));
        }
        if rows.weights.len() != n {
            return Err(invalid(
                "weights",
                format!(
                    "has length {}, expected {n} (rows of phi)",
                    rows.weights.len()
                ),
            ));
        }
        if rows.reward.len() != n {
            return Err(invalid(
                "reward",
                format!(
                    "has length {}, expected {n} (rows of phi)",
                    rows.reward.len()
                ),
            ));
        }
        if theta0.len() != k {
            return Err(invalid(
                "theta0",
                format!("has length {}, expected {k} (features)", theta0.len()),
            ));
        }
        check_gamma(gamma)?;
        check_distribution("weights", &rows.weights)?;
        check_finite("phi", (0..n * k).map(|i| rows.phi[(i / k, i % k)]))?;
        check_finite(
            "next_phi",
            (0..n * k).map(|i| rows.next_phi[(i / k, i % k)]),
        )?;
        check_finite("reward", rows.reward.iter().copied())?;
        check_finite("theta0", theta0.iter().copied())?;
        let moments = Moments::from_rows(&rows, Par::Seq);
        Ok(Problem {
            name: name.into(),
            gamma,
            theta0,
            moments,
            eval_weights: rows.weights.clone(),
            eval_phi: rows.phi.clone(),
            rows: Some(rows),
            eval_moments: None,
            row_major: RowMajorMoments::default(),
            transition: None,
            samples: None,
        })
    }

    /// A buffer-sized problem from precomputed moments and a sample of evaluation rows
    /// (uniformly weighted).
    pub fn from_moments(
        name: impl Into<String>,
        gamma: f64,
        moments: Moments,
        eval_phi: Mat<f64>,
        theta0: Vec<f64>,
    ) -> Result<Problem, ProblemError> {
        let k = moments.k();
        check_gamma(gamma)?;
        if k == 0 {
            return Err(invalid(
                "moments.mu",
                "has 0 features, expected at least one",
            ));
        }
        check_feature_count("moments.mu", k)?;
        if eval_phi.ncols() != k || eval_phi.nrows() == 0 {
            return Err(invalid(
                "eval_phi",
                format!(
                    "is {}×{}, expected n×{k} with n ≥ 1",
                    eval_phi.nrows(),
                    eval_phi.ncols()
                ),
            ));
        }
        if theta0.len() != k {
            return Err(invalid(
                "theta0",
                format!("has length {}, expected {k} (features)", theta0.len()),
            ));
        }
        for (field, v) in [
            ("moments.mu_next", &moments.mu_next),
            ("moments.b", &moments.b),
        ] {
            if v.len() != k {
                return Err(invalid(
                    field,
                    format!("has length {}, expected {k}", v.len()),
                ));
            }
        }
        for (field, m) in [("moments.c", &moments.c), ("moments.x", &moments.x)] {
            if m.nrows() != k || m.ncols() != k {
                return Err(invalid(
                    field,
                    format!("is {}×{}, expected {k}×{k}", m.nrows(), m.ncols()),
                ));
            }
            check_finite(field, (0..k * k).map(|i| m[(i / k, i % k)]))?;
        }
        check_finite("moments.mu", moments.mu.iter().copied())?;
        check_finite("moments.mu_next", moments.mu_next.iter().copied())?;
        check_finite("moments.b", moments.b.iter().copied())?;
        check_finite("moments.rbar", std::iter::once(moments.rbar))?;
        if let Some(sq) = &moments.next_sq {
            if sq.len() != k {
                return Err(invalid(
                    "moments.next_sq",
                    format!("has length {}, expected {k}", sq.len()),
                ));
            }
            check_finite("moments.next_sq", sq.iter().copied())?;
        }
        let ne = eval_phi.nrows();
        check_finite("eval_phi", (0..ne * k).map(|i| eval_phi[(i / k, i % k)]))?;
        check_finite("theta0", theta0.iter().copied())?;
        let eval_weights = vec![1.0 / ne as f64; ne];
        let mut c_e = Mat::zeros(k, k);
        let w_phi = Mat::from_fn(ne, k, |i, j| eval_weights[i] * eval_phi[(i, j)]);
        faer::linalg::matmul::matmul(
            c_e.as_mut(),
            Accum::Replace,
            w_phi.transpose(),
            eval_phi.as_ref(),
            1.0,
            Par::Seq,
        );
        let mu_e = (0..k)
            .map(|j| (0..ne).map(|i| w_phi[(i, j)]).sum())
            .collect();
        Ok(Problem {
            name: name.into(),
            gamma,
            theta0,
            moments,
            eval_weights,
            eval_phi,
            rows: None,
            eval_moments: Some((mu_e, c_e)),
            row_major: RowMajorMoments::default(),
            transition: None,
            samples: None,
        })
    }

    pub fn k(&self) -> usize {
        self.moments.k()
    }

    /// Features that can neither move nor be seen: φⱼ = φ'ⱼ = 0 on every row (a ReLU
    /// unit that never fires on the buffer). Exactly: μⱼ = μ'ⱼ = bⱼ = 0, row and column
    /// j of C and X zero, and column j of the evaluation rows zero. Then mⱼ = 0 for every
    /// (α, β), row and column j of Â and b̂ⱼ vanish, θⱼ stays at θ₀ⱼ, and predictions
    /// never see it: dropping j changes neither V̄ nor the visible spectrum.
    /// Only buffer problems (no explicit rows) are searched; tabular ones have the
    /// rank-n form instead.
    pub fn inert_features(&self) -> Vec<usize> {
        if self.rows.is_some() {
            return Vec::new();
        }
        let (mo, k) = (&self.moments, self.k());
        let ne = self.eval_phi.nrows();
        (0..k)
            .filter(|&j| {
                mo.mu[j] == 0.0
                    && mo.mu_next[j] == 0.0
                    && mo.b[j] == 0.0
                    && (0..k).all(|i| {
                        mo.c[(i, j)] == 0.0
                            && mo.c[(j, i)] == 0.0
                            && mo.x[(i, j)] == 0.0
                            && mo.x[(j, i)] == 0.0
                    })
                    && (0..ne).all(|e| self.eval_phi[(e, j)] == 0.0)
            })
            .collect()
    }

    /// The same buffer problem without the features in `drop` (sorted, from
    /// [`Problem::inert_features`]). θ₀'s dropped entries are simply left out.
    pub fn without_features(&self, drop: &[usize]) -> Problem {
        assert!(
            self.rows.is_none(),
            "without_features: only buffer problems"
        );
        let keep: Vec<usize> = (0..self.k())
            .filter(|j| drop.binary_search(j).is_err())
            .collect();
        let kk = keep.len();
        let pick = |v: &[f64]| keep.iter().map(|&j| v[j]).collect::<Vec<f64>>();
        let sub = |m: &Mat<f64>| Mat::from_fn(kk, kk, |i, j| m[(keep[i], keep[j])]);
        let mo = &self.moments;
        Problem {
            name: self.name.clone(),
            gamma: self.gamma,
            theta0: pick(&self.theta0),
            moments: Moments {
                mu: pick(&mo.mu),
                mu_next: pick(&mo.mu_next),
                c: sub(&mo.c),
                x: sub(&mo.x),
                b: pick(&mo.b),
                rbar: mo.rbar,
                next_sq: mo.next_sq.as_deref().map(pick),
            },
            eval_weights: self.eval_weights.clone(),
            eval_phi: Mat::from_fn(self.eval_phi.nrows(), kk, |e, j| {
                self.eval_phi[(e, keep[j])]
            }),
            rows: None,
            eval_moments: self
                .eval_moments
                .as_ref()
                .map(|(mu_e, c_e)| (pick(mu_e), sub(c_e))),
            row_major: RowMajorMoments::default(),
            transition: None,
            samples: None,
        }
    }

    /// (X, C) row-major (k × k each), computed once per problem.
    pub(crate) fn row_major_moments(&self) -> &(Vec<f64>, Vec<f64>) {
        self.row_major.0.get_or_init(|| {
            let mo = &self.moments;
            let k = mo.k();
            let rows = |m: &Mat<f64>| -> Vec<f64> {
                let mut out = vec![0.0; k * k];
                for j in 0..k {
                    for i in 0..k {
                        out[i * k + j] = m[(i, j)];
                    }
                }
                out
            };
            (rows(&mo.x), rows(&mo.c))
        })
    }

    /// The reduced problem as `problem.json` (the format `--problem` reads back).
    pub fn to_json(&self) -> ProblemFile {
        let mat = |m: &Mat<f64>| -> Vec<Vec<f64>> {
            (0..m.nrows())
                .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
                .collect()
        };
        match &self.rows {
            Some(r) => ProblemFile {
                name: self.name.clone(),
                gamma: self.gamma,
                theta0: self.theta0.clone(),
                weights: Some(r.weights.clone()),
                phi: Some(mat(&r.phi)),
                next_phi: Some(mat(&r.next_phi)),
                reward: Some(r.reward.clone()),
                moments: None,
                eval_phi: None,
                samples: None,
            },
            None => ProblemFile {
                name: self.name.clone(),
                gamma: self.gamma,
                theta0: self.theta0.clone(),
                weights: None,
                phi: None,
                next_phi: None,
                reward: None,
                moments: Some(MomentsFile {
                    mu: self.moments.mu.clone(),
                    mu_next: self.moments.mu_next.clone(),
                    c: mat(&self.moments.c),
                    x: mat(&self.moments.x),
                    b: self.moments.b.clone(),
                    rbar: self.moments.rbar,
                    next_sq: self.moments.next_sq.clone(),
                }),
                eval_phi: Some(mat(&self.eval_phi)),
                samples: None,
            },
        }
    }
}

pub(crate) fn check_gamma(gamma: f64) -> Result<(), ProblemError> {
    if !(0.0..=1.0).contains(&gamma) {
        return Err(invalid("gamma", format!("value {gamma} is outside [0, 1]")));
    }
    Ok(())
}

/// `problem.json`: the reduced problem actually solved. Tabular problems store all
/// rows (`weights`, `phi`, `next_phi`, `reward`); buffer-sized problems store
/// `moments` and their evaluation rows `eval_phi` instead.
#[derive(Serialize, Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct ProblemFile {
    pub name: String,
    pub gamma: f64,
    pub theta0: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub weights: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub phi: Option<Vec<Vec<f64>>>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub next_phi: Option<Vec<Vec<f64>>>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub reward: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub moments: Option<MomentsFile>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub eval_phi: Option<Vec<Vec<f64>>>,
    /// Sampled rows of a moments problem, in .npy files beside the problem file.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub samples: Option<SamplesFile>,
}

/// `samples` of a problem file: N sampled rows of a buffer (`features --samples N`) in
/// four .npy files named relative to the problem file's directory: `phi` and
/// `next_phi` float64 [N, k], `weights` and `reward` float64 [N].
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SamplesFile {
    pub rows: usize,
    pub phi: String,
    pub next_phi: String,
    pub weights: String,
    pub reward: String,
}

impl SamplesFile {
    /// The file names `features` writes.
    pub fn standard(rows: usize) -> SamplesFile {
        SamplesFile {
            rows,
            phi: "samples_phi.npy".into(),
            next_phi: "samples_next_phi.npy".into(),
            weights: "samples_weights.npy".into(),
            reward: "samples_reward.npy".into(),
        }
    }
}

/// Check sampled rows against a problem of `k` features: shapes, finiteness, weights
/// a distribution; errors name `samples.FIELD`.
pub fn check_samples(rows: &Rows, k: usize) -> Result<(), ProblemError> {
    let n = rows.phi.nrows();
    if n == 0 {
        return Err(invalid("samples.phi", "has 0 rows, expected at least one"));
    }
    for (field, m) in [
        ("samples.phi", &rows.phi),
        ("samples.next_phi", &rows.next_phi),
    ] {
        if m.nrows() != n || m.ncols() != k {
            return Err(invalid(
                field,
                format!(
                    "is {}×{}, expected {n}×{k} (rows × the problem's features)",
                    m.nrows(),
                    m.ncols()
                ),
            ));
        }
        check_finite(field, (0..n * k).map(|i| m[(i / k, i % k)]))?;
    }
    for (field, v) in [
        ("samples.weights", &rows.weights),
        ("samples.reward", &rows.reward),
    ] {
        if v.len() != n {
            return Err(invalid(
                field,
                format!("has length {}, expected {n} (rows of samples.phi)", v.len()),
            ));
        }
    }
    check_distribution("samples.weights", &rows.weights)?;
    check_finite("samples.reward", rows.reward.iter().copied())?;
    Ok(())
}

#[derive(Serialize, Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct MomentsFile {
    pub mu: Vec<f64>,
    pub mu_next: Vec<f64>,
    pub c: Vec<Vec<f64>>,
    pub x: Vec<Vec<f64>>,
    pub b: Vec<f64>,
    pub rbar: f64,
    /// diag E[φ'φ'ᵀ] (optional: files written before it was recorded lack it, and
    /// load as before; only `--scale joint-std` needs it).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub next_sq: Option<Vec<f64>>,
}

/// Rows of nested lists into an n × k matrix; every row must have length k.
pub(crate) fn matrix(
    field: &str,
    rows: &[Vec<f64>],
    k: Option<usize>,
) -> Result<Mat<f64>, ProblemError> {
    let k = k.unwrap_or_else(|| rows.first().map_or(0, |r| r.len()));
    for (i, r) in rows.iter().enumerate() {
        if r.len() != k {
            return Err(invalid(
                format!("{field}[{i}]"),
                format!("has length {}, expected {k}", r.len()),
            ));
        }
    }
    Ok(Mat::from_fn(rows.len(), k, |i, j| rows[i][j]))
}

impl ProblemFile {
    pub fn into_problem(self) -> Result<Problem, ProblemError> {
        match (self.phi, self.moments) {
            (Some(phi), None) => {
                let phi = matrix("phi", &phi, None)?;
                let next_phi = matrix(
                    "next_phi",
                    &self
                        .next_phi
                        .ok_or_else(|| invalid("next_phi", "is missing"))?,
                    Some(phi.ncols()),
                )?;
                let weights = self
                    .weights
                    .ok_or_else(|| invalid("weights", "is missing"))?;
                let reward = self.reward.ok_or_else(|| invalid("reward", "is missing"))?;
                Problem::from_rows(
                    self.name,
                    self.gamma,
                    Rows {
                        weights,
                        phi,
                        next_phi,
                        reward,
                    },
                    self.theta0,
                )
            }
            (None, Some(m)) => {
                let k = m.mu.len();
                let moments = Moments {
                    c: matrix("moments.c", &m.c, Some(k))?,
                    x: matrix("moments.x", &m.x, Some(k))?,
                    mu: m.mu,
                    mu_next: m.mu_next,
                    b: m.b,
                    rbar: m.rbar,
                    next_sq: m.next_sq,
                };
                if moments.c.nrows() != k || moments.x.nrows() != k {
                    return Err(invalid(
                        "moments.c",
                        format!("has {} rows, expected {k}", moments.c.nrows()),
                    ));
                }
                let eval_phi = matrix(
                    "eval_phi",
                    &self
                        .eval_phi
                        .ok_or_else(|| invalid("eval_phi", "is missing"))?,
                    Some(k),
                )?;
                Problem::from_moments(self.name, self.gamma, moments, eval_phi, self.theta0)
            }
            (Some(_), Some(_)) => Err(invalid(
                "moments",
                "given together with phi; a problem file has either rows or moments",
            )),
            (None, None) => Err(invalid(
                "phi",
                "is missing (and so is moments); expected rows or moments",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_rows(n: usize, k: usize, seed: u64) -> Rows {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let w: Vec<f64> = (0..n).map(|_| rng.random_range(0.1..1.0)).collect();
        let s: f64 = w.iter().sum();
        Rows {
            weights: w.iter().map(|x| x / s).collect(),
            phi: Mat::from_fn(n, k, |_, _| rng.random_range(-1.0..1.0)),
            next_phi: Mat::from_fn(n, k, |_, _| rng.random_range(-1.0..1.0)),
            reward: (0..n).map(|_| rng.random_range(-1.0..1.0)).collect(),
        }
    }

    /// Â from the moment formula equals Σ dᵢ φ̂ᵢ (γ φ̂'ᵢ − φ̂ᵢ)ᵀ computed row by row.
    #[test]
    fn row_major_moments_are_the_moments_and_a_clone_recomputes_them() {
        let rows = random_rows(9, 5, 3);
        let p = Problem::from_rows("t", 0.9, rows, vec![0.0; 5]).expect("problem");
        let (x, c) = p.row_major_moments().clone();
        for i in 0..5 {
            for j in 0..5 {
                assert_eq!(x[i * 5 + j], p.moments.x[(i, j)]);
                assert_eq!(c[i * 5 + j], p.moments.c[(i, j)]);
            }
        }
        // A clone whose moments change afterwards (as ℓ2 does) must not see the
        // original's cached copy ([7] is entry (1, 2)).
        let mut q = p.clone();
        q.moments.c[(1, 2)] += 1.0;
        assert_eq!(q.row_major_moments().1[7], c[7] + 1.0);
        assert_eq!(p.row_major_moments().1[7], c[7]);
    }

    #[test]
    fn recentered_matches_rowwise_definition() {
        for (n, k) in [(5, 3), (7, 8), (20, 20)] {
            let rows = random_rows(n, k, (n * k) as u64);
            let m_all = Moments::from_rows(&rows, Par::Seq);
            let m = m_all.mixture(0.3, 0.9);
            let (a, b) = m_all.recentered(0.9, &m);
            for i in 0..k {
                for j in 0..k {
                    let direct: f64 = (0..n)
                        .map(|r| {
                            let ph = rows.phi[(r, i)] - m[i];
                            rows.weights[r]
                                * ph
                                * (0.9 * (rows.next_phi[(r, j)] - m[j]) - (rows.phi[(r, j)] - m[j]))
                        })
                        .sum();
                    assert!(
                        (a[(i, j)] - direct).abs() < 1e-13 * (n as f64),
                        "A[{i},{j}]"
                    );
                }
                let db: f64 = (0..n)
                    .map(|r| rows.weights[r] * rows.reward[r] * (rows.phi[(r, i)] - m[i]))
                    .sum();
                assert!((b[i] - db).abs() < 1e-13 * n as f64);
            }
        }
    }

    /// Streaming in uneven chunks equals the moments of the whole matrix.
    #[test]
    fn streamed_moments_equal_full_moments() {
        let rows = random_rows(103, 6, 9);
        let n = 103;
        let uniform = Rows {
            weights: vec![1.0 / n as f64; n],
            ..rows.clone()
        };
        let full = Moments::from_rows(&uniform, Par::Seq);
        let mut acc = MomentsAccumulator::new(6);
        let mut lo = 0;
        for chunk in [1usize, 40, 7, 55] {
            let hi = lo + chunk;
            acc.add(
                rows.phi.as_ref().subrows(lo, chunk),
                rows.next_phi.as_ref().subrows(lo, chunk),
                &rows.reward[lo..hi],
                Par::Seq,
            );
            lo = hi;
        }
        assert_eq!(acc.rows(), 103);
        let got = acc.finish();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-14 * (1.0 + b.abs()) * n as f64;
        for i in 0..6 {
            assert!(
                close(got.mu[i], full.mu[i])
                    && close(got.mu_next[i], full.mu_next[i])
                    && close(got.b[i], full.b[i])
            );
            for j in 0..6 {
                assert!(
                    close(got.c[(i, j)], full.c[(i, j)]) && close(got.x[(i, j)], full.x[(i, j)])
                );
            }
        }
        assert!(close(got.rbar, full.rbar));
    }

    #[test]
    fn validation_names_field() {
        let mut rows = random_rows(4, 2, 1);
        rows.weights[0] += 0.1;
        let e = Problem::from_rows("x", 0.9, rows, vec![0.0; 2]).unwrap_err();
        assert!(e.to_string().contains("\"weights\""), "{e}");
        let rows = random_rows(4, 2, 1);
        let e = Problem::from_rows("x", 1.5, rows, vec![0.0; 2]).unwrap_err();
        assert!(
            e.to_string().contains("gamma") && e.to_string().contains("1.5"),
            "{e}"
        );
    }

    #[test]
    fn problem_file_roundtrip() {
        let rows = random_rows(6, 3, 2);
        let p = Problem::from_rows("rt", 0.95, rows, vec![1.0, 2.0, 3.0]).unwrap();
        let json = serde_json::to_string(&p.to_json()).unwrap();
        let q: ProblemFile = serde_json::from_str(&json).unwrap();
        let q = q.into_problem().unwrap();
        assert_eq!(q.moments.c, p.moments.c);
        // A moments-only problem round-trips too.
        let b = Problem::from_moments(
            "m",
            0.9,
            p.moments.clone(),
            p.eval_phi.clone(),
            p.theta0.clone(),
        )
        .unwrap();
        let json = serde_json::to_string(&b.to_json()).unwrap();
        let c = serde_json::from_str::<ProblemFile>(&json)
            .unwrap()
            .into_problem()
            .unwrap();
        assert_eq!(c.moments.x, p.moments.x);
        assert!(c.rows.is_none());
    }
}
