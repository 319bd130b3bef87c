//! Per pixel, on a problem already transformed ([`super::transform`]): the smallest
//! stabilizing ℓ2 λ* (through the solver) and whether the update is a Euclidean
//! contraction of the visible error. Above the solver ([`super::solve`]).

use faer::{Accum, Mat, Par};
use rayon::prelude::*;

use super::problem::Problem;
use super::solve::{Prepared, SolveSettings};

/// Relative size (to tr Gₑ) below which an eigenvalue of the evaluation Gram matrix
/// is taken as a direction predictions do not see: ‖Hv‖ ≤ 10⁻⁵‖H‖_F‖v‖, far above the
/// rounding of Gₑ's eigenvalues (≈ ε tr Gₑ) and far below real structure.
pub const VISIBLE_RANK_TOL: f64 = 1e-10;

/// The largest eigenvalue of the symmetric part S = (Â + Âᵀ)/2 restricted to the
/// visible subspace span{φₑ − m} (the range of the evaluation Gram matrix
/// Gₑ = Σ (φₑ − m)(φₑ − m)ᵀ / nₑ, eigenvalues above [`VISIBLE_RANK_TOL`]·tr Gₑ),
/// for the recentering (α, β) of a problem (ℓ2 included, as C + λI). Negative: the
/// expected update is a contraction of the visible error in the Euclidean norm for
/// small η (‖(I + ηÂ)e‖² = ‖e‖² + 2η eᵀSe + O(η²)), the sufficient condition of PQN.
/// −∞ when nothing is visible.
pub fn visible_symmetric_max(problem: &Problem, alpha: f64, beta: f64) -> f64 {
    let m = problem.moments.mixture(alpha, beta);
    let (a, _) = problem.moments.recentered(problem.gamma, &m);
    let k = problem.k();
    let ne = problem.eval_phi.nrows();
    let centred = Mat::from_fn(ne, k, |e, j| problem.eval_phi[(e, j)] - m[j]);
    let mut g = Mat::zeros(k, k);
    faer::linalg::matmul::matmul(
        g.as_mut(),
        Accum::Replace,
        centred.transpose(),
        centred.as_ref(),
        1.0 / ne as f64,
        Par::Seq,
    );
    let Ok(evd) = g.self_adjoint_eigen(faer::Side::Lower) else {
        return f64::NAN;
    };
    let trace: f64 = (0..k).map(|i| g[(i, i)]).sum();
    let keep: Vec<usize> = (0..k)
        .filter(|&c| evd.S()[c] > VISIBLE_RANK_TOL * trace)
        .collect();
    if keep.is_empty() {
        return f64::NEG_INFINITY;
    }
    let q = Mat::from_fn(k, keep.len(), |i, c| evd.U()[(i, keep[c])]);
    let s = Mat::from_fn(k, k, |i, j| 0.5 * (a[(i, j)] + a[(j, i)]));
    let qsq = q.transpose() * &s * &q;
    let sym = Mat::from_fn(qsq.nrows(), qsq.ncols(), |i, j| {
        0.5 * (qsq[(i, j)] + qsq[(j, i)])
    });
    match sym.self_adjoint_eigenvalues(faer::Side::Lower) {
        Ok(v) => v.into_iter().fold(f64::NEG_INFINITY, f64::max),
        Err(_) => f64::NAN,
    }
}

/// Whether the update is a contraction on the visible subspace: η·λ_max(QᵀSQ) below
/// −`tol` (the verdict's tolerance per update; the squared error norm then shrinks
/// by about 2ηλ_max per update).
pub fn is_contraction(problem: &Problem, alpha: f64, beta: f64, eta: f64, tol: f64) -> bool {
    eta * visible_symmetric_max(problem, alpha, beta) < -tol
}

/// λ* of every pixel (row-major: β rows, α columns), in parallel over pixels; each
/// value depends only on (problem, α, β). `prepared` is the problem without ℓ2.
pub fn lambda_star_grid(
    alpha: &[f64],
    beta: &[f64],
    prepared: &Prepared,
    settings: &SolveSettings,
) -> Vec<f64> {
    let na = alpha.len();
    (0..alpha.len() * beta.len())
        .into_par_iter()
        .map(|i| prepared.lambda_star(alpha[i % na], beta[i / na], settings))
        .collect()
}

/// [`is_contraction`] of every pixel (row-major), in parallel over pixels.
pub fn contraction_grid(
    alpha: &[f64],
    beta: &[f64],
    problem: &Problem,
    settings: &SolveSettings,
) -> Vec<bool> {
    let na = alpha.len();
    (0..alpha.len() * beta.len())
        .into_par_iter()
        .map(|i| {
            is_contraction(
                problem,
                alpha[i % na],
                beta[i / na],
                settings.eta,
                settings.marginal_tol,
            )
        })
        .collect()
}
