//! Variants of the features and of the update beyond mean recentering, as problem
//! transforms: the deep CrossNorm layer's division by the joint standard deviation,
//! per-row LayerNorm, and ℓ2 regularization. Below the solver ([`super::solve`] uses
//! [`with_l2`]); what is computed per pixel with the solver (the smallest stabilizing
//! ℓ2, the contraction verdict) is in [`super::analysis`], above it.
//!
//! Each variant is a transformation of the [`Problem`] made once, before the grid, so
//! the solver never knows about it (docs/method.md has the derivations):
//!
//! * **layernorm** (`--feature-norm layernorm`, applied first): every feature vector
//!   becomes (x − mean)/sqrt(var + eps) over its k components (population variance,
//!   no affine). A bias feature — a column equal to the same nonzero constant on every
//!   feature vector — is left out of the statistics and kept as it is. For an MDP
//!   (Baird, random-baird, MDP files, stress families) the MDP's own feature vectors
//!   φ(s) (or φ(s, a)) are normalized before the reduction, so φ′ = E[LN φ(S′, A′)]
//!   as a LayerNorm critic sees it; for a problem file with rows, φᵢ and φ′ᵢ are
//!   (the same when each row's successor features are one vector). A moments-only
//!   problem cannot be normalized afterwards.
//! * **joint-std** (`--scale joint-std`): per feature j,
//!   σⱼ² = ½ Σ dᵢ φᵢⱼ² + ½ Σ dᵢ φ′ᵢⱼ² − m̄ⱼ², m̄ = ½(μ + μ′) — the variance of the joint
//!   off-/on-policy batch about its ½–½ mean (the paper's Algorithm 1, line 4, in
//!   expectation), and D = diag(1/sqrt(σ² + eps)). σ does not depend on (α, β), so
//!   D scales the features once: φ → Dφ, φ′ → Dφ′, hence m → Dm, Â → D Â D, b̂ → D b̂,
//!   V = θᵀD(φ − m).
//! * **ℓ2** (`--l2 λ`): θ ← θ + η(Âθ + b̂ − λθ), i.e. Â → Â − λI. Writing C + λI for
//!   C in the moments gives exactly that (Â contains −C), so a problem with ℓ2 is a
//!   moments problem; a tabular one keeps its rows as evaluation rows and weights.
use std::borrow::Cow;

use faer::{Accum, Mat, Par};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::mdp::MdpFile;
use super::problem::{Moments, Problem, ProblemError, Rows};

/// How the recentered features are scaled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Scale {
    /// Recentering only (the paper's linear analysis).
    #[default]
    None,
    /// Divide each feature by the standard deviation of the joint batch.
    JointStd,
}

/// A per-row normalization applied to the features before anything else.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum FeatureNorm {
    #[default]
    None,
    /// Mean 0, variance 1 across each row's components (no affine).
    Layernorm,
}

impl Scale {
    pub fn name(self) -> &'static str {
        match self {
            Scale::None => "none",
            Scale::JointStd => "joint-std",
        }
    }
}

impl FeatureNorm {
    pub fn name(self) -> &'static str {
        match self {
            FeatureNorm::None => "none",
            FeatureNorm::Layernorm => "layernorm",
        }
    }
}

/// The variant of a run: recorded in summary.json (all four fields, and only when it
/// is not the default), so that a run can be redone from problem.json and summary.json.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Variant {
    pub scale: Scale,
    pub feature_norm: FeatureNorm,
    /// eps of joint-std and layernorm (1e-5, as PyTorch's BatchNorm and LayerNorm).
    pub norm_eps: f64,
    /// λ of the ℓ2 term −λθ.
    pub l2: f64,
}

pub const DEFAULT_EPS: f64 = 1e-5;

impl Default for Variant {
    fn default() -> Self {
        Variant {
            scale: Scale::None,
            feature_norm: FeatureNorm::None,
            norm_eps: DEFAULT_EPS,
            l2: 0.0,
        }
    }
}

/// Why a variant cannot be applied to a problem.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum VariantError {
    #[error("--feature-norm layernorm needs rows, but this is a moments-only problem (a buffer's moments); layer-normalize while streaming instead: `crossnorm features --feature-norm layernorm`, then run with --feature-norm none")]
    NeedsRows,
    #[error("--scale joint-std: field \"moments.next_sq\" is missing (written before the on-policy second moment was recorded); rerun `crossnorm features` to get it")]
    MissingNextSq,
    #[error(transparent)]
    Problem(#[from] ProblemError),
}

impl Variant {
    /// Recentering only, no ℓ2: what every run did before the variants existed.
    pub fn is_default(&self) -> bool {
        self.scale == Scale::None && self.feature_norm == FeatureNorm::None && self.l2 == 0.0
    }

    fn normalizes(&self) -> bool {
        self.scale != Scale::None || self.feature_norm != FeatureNorm::None
    }

    /// Check the flags; the message names the flag and the value.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.l2.is_finite() && self.l2 >= 0.0) {
            return Err(format!(
                "--l2: value {} is invalid, expected a finite λ ≥ 0",
                self.l2
            ));
        }
        if !self.norm_eps.is_finite() {
            return Err(format!(
                "--norm-eps: value {} is not finite, expected a finite eps > 0",
                self.norm_eps
            ));
        }
        if self.normalizes() && self.norm_eps <= 0.0 {
            return Err(format!(
                "--norm-eps: value {} is invalid with --scale {} --feature-norm {}, expected eps > 0 (a constant feature has σ = 0)",
                self.norm_eps,
                self.scale.name(),
                self.feature_norm.name()
            ));
        }
        Ok(())
    }

    /// A short label for figures ("joint-std, λ = 0.001"); empty for the default.
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        if self.feature_norm != FeatureNorm::None {
            parts.push(self.feature_norm.name().to_string());
        }
        if self.scale != Scale::None {
            parts.push(self.scale.name().to_string());
        }
        if self.normalizes() && self.norm_eps != DEFAULT_EPS {
            parts.push(format!("eps = {}", self.norm_eps));
        }
        if self.l2 != 0.0 {
            parts.push(format!("λ = {}", self.l2));
        }
        parts.join(", ")
    }

    /// The command-line flags that select this variant (" --scale joint-std --l2 0.001");
    /// empty for the default. Only flags that differ from their defaults are written.
    pub fn flags(&self) -> String {
        let mut f = String::new();
        if self.scale != Scale::None {
            f += &format!(" --scale {}", self.scale.name());
        }
        if self.feature_norm != FeatureNorm::None {
            f += &format!(" --feature-norm {}", self.feature_norm.name());
        }
        if self.norm_eps != DEFAULT_EPS {
            f += &format!(" --norm-eps {}", self.norm_eps);
        }
        if self.l2 != 0.0 {
            f += &format!(" --l2 {}", self.l2);
        }
        f
    }

    /// The feature transformations of a reduced problem (layernorm of its rows, then
    /// joint-std), without ℓ2: the problem λ* is computed on. Borrowed when there is
    /// nothing to do.
    pub fn features<'a>(&self, problem: &'a Problem) -> Result<Cow<'a, Problem>, VariantError> {
        let mut p = Cow::Borrowed(problem);
        if self.feature_norm == FeatureNorm::Layernorm {
            p = Cow::Owned(layer_normalized(&p, self.norm_eps)?);
        }
        self.scaled(p)
    }

    /// The feature transformations of an MDP: layernorm of its feature vectors before
    /// the reduction, then joint-std of the reduced problem.
    pub fn features_mdp(&self, mdp: &MdpFile) -> Result<Problem, VariantError> {
        let problem = if self.feature_norm == FeatureNorm::Layernorm {
            layer_normalized_mdp(mdp, self.norm_eps).to_problem()?
        } else {
            mdp.to_problem()?
        };
        Ok(self.scaled(Cow::Owned(problem))?.into_owned())
    }

    /// joint-std alone (on features already layer-normalized, if asked).
    pub fn scaled<'a>(&self, p: Cow<'a, Problem>) -> Result<Cow<'a, Problem>, VariantError> {
        if self.scale == Scale::JointStd {
            return Ok(Cow::Owned(joint_std_scaled(&p, self.norm_eps)?));
        }
        Ok(p)
    }

    /// ℓ2 on a problem whose features are transformed already ([`with_l2`]).
    pub fn regularized<'a>(&self, p: Cow<'a, Problem>) -> Cow<'a, Problem> {
        if self.l2 == 0.0 {
            return p;
        }
        Cow::Owned(with_l2(&p, self.l2))
    }

    /// Every transformation of a reduced problem, ℓ2 last (it changes C, which
    /// joint-std reads).
    pub fn apply<'a>(&self, problem: &'a Problem) -> Result<Cow<'a, Problem>, VariantError> {
        Ok(self.regularized(self.features(problem)?))
    }
}

/// The columns of an MDP's feature vectors that are bias features: the same nonzero
/// constant in every φ(s) (or φ(s, a)).
fn mdp_bias_columns(vectors: &[&Vec<f64>]) -> Vec<bool> {
    let k = vectors.first().map_or(0, |v| v.len());
    (0..k)
        .map(|j| {
            let c = vectors[0][j];
            c != 0.0 && vectors.iter().all(|v| v[j] == c)
        })
        .collect()
}

/// The MDP with every feature vector layer-normalized ([`layer_norm_in_place`]), bias
/// columns kept; everything else as it was.
pub fn layer_normalized_mdp(mdp: &MdpFile, eps: f64) -> MdpFile {
    let mut out = mdp.clone();
    if let Some(f) = &mut out.state_features {
        let bias = mdp_bias_columns(&f.iter().collect::<Vec<_>>());
        f.iter_mut()
            .for_each(|v| layer_norm_in_place(v, &bias, eps));
    }
    if let Some(f) = &mut out.state_action_features {
        let bias = mdp_bias_columns(&f.iter().flatten().collect::<Vec<_>>());
        f.iter_mut()
            .flatten()
            .for_each(|v| layer_norm_in_place(v, &bias, eps));
    }
    out
}

/// The columns that are bias features: the same nonzero constant on every row of φ and φ′.
pub fn bias_columns(rows: &Rows) -> Vec<bool> {
    let (n, k) = (rows.phi.nrows(), rows.phi.ncols());
    (0..k)
        .map(|j| {
            let c = rows.phi[(0, j)];
            c != 0.0 && (0..n).all(|i| rows.phi[(i, j)] == c && rows.next_phi[(i, j)] == c)
        })
        .collect()
}

/// LayerNorm of one feature vector in place: the components j with `bias[j]` false
/// become (xⱼ − mean)/sqrt(var + eps), mean and (population) variance over those
/// components; bias components are kept.
pub fn layer_norm_in_place(x: &mut [f64], bias: &[bool], eps: f64) {
    let count = bias.iter().filter(|b| !**b).count();
    if count == 0 {
        return;
    }
    let free = || x.iter().zip(bias).filter(|(_, b)| !**b).map(|(v, _)| *v);
    let mean = free().sum::<f64>() / count as f64;
    let var = free().map(|v| (v - mean) * (v - mean)).sum::<f64>() / count as f64;
    let inv = 1.0 / (var + eps).sqrt();
    for (v, b) in x.iter_mut().zip(bias) {
        if !*b {
            *v = (*v - mean) * inv;
        }
    }
}

/// Every row of φ and φ′ layer-normalized ([`layer_norm_in_place`]), bias columns
/// ([`bias_columns`]) kept. A row's φ′ᵢ is its expected next feature vector, so this
/// normalizes E[φ(S′, A′)]: equal to the MDP's E[LN φ(S′, A′)]
/// ([`layer_normalized_mdp`]) when each row's successor features are one vector
/// (Baird and random-baird, whose target policy goes to one state; a buffer's rows).
pub fn layer_normalized(problem: &Problem, eps: f64) -> Result<Problem, VariantError> {
    let Some(rows) = &problem.rows else {
        return Err(VariantError::NeedsRows);
    };
    let bias = bias_columns(rows);
    let norm = |m: &Mat<f64>| {
        let (n, k) = (m.nrows(), m.ncols());
        let mut out = m.clone();
        let mut row = vec![0.0; k];
        for i in 0..n {
            (0..k).for_each(|j| row[j] = m[(i, j)]);
            layer_norm_in_place(&mut row, &bias, eps);
            (0..k).for_each(|j| out[(i, j)] = row[j]);
        }
        out
    };
    let normalized = Rows {
        weights: rows.weights.clone(),
        phi: norm(&rows.phi),
        next_phi: norm(&rows.next_phi),
        reward: rows.reward.clone(),
    };
    Ok(Problem::from_rows(
        problem.name.clone(),
        problem.gamma,
        normalized,
        problem.theta0.clone(),
    )?)
}

/// σⱼ² of the joint batch about its ½–½ mean, from the moments:
/// ½ Cⱼⱼ + ½ E[φ′ⱼ²] − (½(μⱼ + μ′ⱼ))², clamped at 0 against rounding.
pub fn joint_variance(moments: &Moments) -> Result<Vec<f64>, VariantError> {
    let next_sq = moments
        .next_sq
        .as_ref()
        .ok_or(VariantError::MissingNextSq)?;
    Ok((0..moments.k())
        .map(|j| {
            let mean = 0.5 * (moments.mu[j] + moments.mu_next[j]);
            (0.5 * (moments.c[(j, j)] + next_sq[j]) - mean * mean).max(0.0)
        })
        .collect())
}

/// The problem with features Dφ, Dφ′, D = diag(1/sqrt(σ² + eps)) ([`joint_variance`]).
/// Rows are scaled and the moments recomputed from them; a moments problem has its
/// moments scaled (μ → Dμ, C → DCD, X → DXD, b → Db, E[φ′²] → D²E[φ′²]) and its
/// evaluation rows too. θ₀ is kept: θ weighs the normalized features.
pub fn joint_std_scaled(problem: &Problem, eps: f64) -> Result<Problem, VariantError> {
    let d: Vec<f64> = joint_variance(&problem.moments)?
        .into_iter()
        .map(|s| 1.0 / (s + eps).sqrt())
        .collect();
    let cols = |m: &Mat<f64>| Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)] * d[j]);
    if let Some(rows) = &problem.rows {
        let scaled = Rows {
            weights: rows.weights.clone(),
            phi: cols(&rows.phi),
            next_phi: cols(&rows.next_phi),
            reward: rows.reward.clone(),
        };
        // Columns scaled alike keep φ' = PΦ: the transition matrix stays valid.
        let mut p = Problem::from_rows(
            problem.name.clone(),
            problem.gamma,
            scaled,
            problem.theta0.clone(),
        )?;
        p.transition = problem.transition.clone();
        return Ok(p);
    }
    let mo = &problem.moments;
    let k = mo.k();
    let vec = |v: &[f64]| v.iter().zip(&d).map(|(x, s)| x * s).collect::<Vec<f64>>();
    let both = |m: &Mat<f64>| Mat::from_fn(k, k, |i, j| d[i] * m[(i, j)] * d[j]);
    let moments = Moments {
        mu: vec(&mo.mu),
        mu_next: vec(&mo.mu_next),
        c: both(&mo.c),
        x: both(&mo.x),
        b: vec(&mo.b),
        rbar: mo.rbar,
        next_sq: mo
            .next_sq
            .as_ref()
            .map(|sq| sq.iter().zip(&d).map(|(x, s)| x * s * s).collect()),
    };
    let mut p = Problem::from_moments(
        problem.name.clone(),
        problem.gamma,
        moments,
        cols(&problem.eval_phi),
        problem.theta0.clone(),
    )?;
    p.eval_weights = problem.eval_weights.clone();
    Ok(p)
}

/// The problem whose expected update is θ ← θ + η(Âθ + b̂ − λθ): C + λI in place of C.
/// A tabular problem becomes a moments problem (the rank-n form assumes θ moves only
/// inside the span of the rows, which −λθ breaks) evaluated on its rows, with its
/// weights for V̄ and the uniform evaluation Gram matrix for visibility, as a buffer's.
pub fn with_l2(problem: &Problem, lambda: f64) -> Problem {
    let mut p = problem.clone();
    let k = p.k();
    for j in 0..k {
        p.moments.c[(j, j)] += lambda;
    }
    if p.rows.take().is_some() {
        let ne = p.eval_phi.nrows();
        let w = 1.0 / ne as f64;
        let mut c_e = Mat::zeros(k, k);
        let w_phi = Mat::from_fn(ne, k, |i, j| w * p.eval_phi[(i, j)]);
        faer::linalg::matmul::matmul(
            c_e.as_mut(),
            Accum::Replace,
            w_phi.transpose(),
            p.eval_phi.as_ref(),
            1.0,
            Par::Seq,
        );
        let mu_e = (0..k)
            .map(|j| (0..ne).map(|i| w_phi[(i, j)]).sum())
            .collect();
        p.eval_moments = Some((mu_e, c_e));
    }
    p
}
