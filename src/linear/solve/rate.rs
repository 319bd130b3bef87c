//! The rule that turns what a path measured of a pixel into its result: which
//! eigenvalues set the growth rate, the verdict, and the floor under which ln V̄ is
//! rounding noise. The scalar and the lane paths both call these functions, so that a
//! change to the rule is made here once.
//!
//! **Rate.** The asymptotic ln-growth per update is max ln|1 + ηλ| over the eigenvalues
//! λ of K whose eigenvectors predictions can see. Eigenvalue-1 directions of I + ηK
//! (|λ| ≤ [`ZERO_TOL`]·s, s = max(1, ‖K‖_F)) hold their component fixed and do not
//! count; if no visible eigenvalue counts, nothing visible moves and the rate is 0.
//!
//! **Verdict.** converges if rate < −tol, diverges if rate > tol (or NaN), marginal
//! otherwise.
//!
//! **Floor.** Rounding in θ (size ‖θ‖) accumulates like a random walk over T updates,
//! so below ln(ε √T ‖θ‖ max‖φₑ − m‖) ln V̄ is noise.
use serde::{Deserialize, Serialize};

/// Relative size of ‖Hv‖ under which an eigenvector counts as invisible to predictions.
pub const VISIBLE_TOL: f64 = 1e-8;
/// |λ| ≤ ZERO_TOL·max(1, ‖K‖_F) counts as an eigenvalue-1 direction of I + ηK.
pub const ZERO_TOL: f64 = 1e-11;
/// Eigenvalues with ZERO_TOL·s < |λ| ≤ AMBIGUOUS·s (s = max(1, ‖K‖_F)) may be a zero
/// that rounding moved (a defective zero eigenvalue is computed as ≈ √ε s): for them the
/// eigenvalue-only shortcut is not trusted and eigenvectors decide visibility.
pub const AMBIGUOUS: f64 = 3e-8;
/// ln V̄ of an exactly-zero prediction: ln of the smallest positive normal double.
pub const LN_ZERO: f64 = -708.3964185322641;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    Converges,
    Diverges,
    Marginal,
}

/// What one (α, β) pixel gives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelResult {
    /// ln V̄ after T updates (finite for `power`; may be +inf for `iterate`).
    pub ln_vbar: f64,
    /// Asymptotic ln-growth per update of the prediction-visible spectrum.
    pub rate: f64,
    /// ln ρ(I + ηÂ), all directions counted (for comparison with `rate`).
    pub raw_rate: f64,
    /// ln V̄ below this is floating-point noise.
    pub floor: f64,
    pub verdict: Verdict,
}

/// λ*: the smallest λ ≥ 0 for which the update θ ← θ + η(Âθ + b̂ − λθ) converges by
/// the verdict's rule, exactly, from the eigenvalues μ = a + ib of Â that the rule
/// counts (visible, |μ| above the zero band). Â − λI has eigenvalues μ − λ, so each
/// needs ln|1 + η(μ − λ)| < −tol, i.e. with R = e^(−2 tol) − η²b² and x = 1 + η(a − λ),
/// x² < R: infeasible if R ≤ 0, else λ in the open interval
///
/// ```text
/// ( a + (1 − √R)/η ,  a + (1 + √R)/η ),    1 − √R = (−expm1(−2 tol) + η²b²)/(1 + √R)
/// ```
///
/// (the second form avoids cancelling 1 against √R ≈ 1). λ* is the infimum of the
/// intersection with [0, ∞): 0 when λ = 0 already converges, +∞ when the intersection
/// is empty (no λ stabilizes: an oscillating mode with |ηb| ≥ 1, or a mode that ℓ2
/// pushes past −2/η before another is stable), NaN when no eigenvalue counts (nothing
/// visible moves; the rate is 0 for every λ the rule can tell). At λ* itself the pixel
/// is marginal; it converges for λ in (λ*, upper end).
pub fn lambda_star(values: &[(f64, f64)], eta: f64, tol: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
    let shrink = -(-2.0 * tol).exp_m1();
    for &(a, b) in values {
        if a.is_nan() || b.is_nan() {
            return f64::NAN;
        }
        let eb2 = (eta * b) * (eta * b);
        let r = (-2.0 * tol).exp() - eb2;
        if r <= 0.0 {
            return f64::INFINITY;
        }
        let s = r.sqrt();
        lo = lo.max(a + (shrink + eb2) / (1.0 + s) / eta);
        hi = hi.min(a + (1.0 + s) / eta);
    }
    if lo < hi {
        lo
    } else {
        f64::INFINITY
    }
}

/// converges if rate < −tol, diverges if rate > tol (or NaN), marginal otherwise.
pub fn verdict_of(rate: f64, tol: f64) -> Verdict {
    if rate.is_nan() || rate > tol {
        Verdict::Diverges
    } else if rate < -tol {
        Verdict::Converges
    } else {
        Verdict::Marginal
    }
}

/// The thresholds (zero, ambiguous) for a K of Frobenius norm `k_norm`:
/// ([`ZERO_TOL`]·s, [`AMBIGUOUS`]·s) with s = max(1, ‖K‖_F).
#[inline]
pub(super) fn zero_band(k_norm: f64) -> (f64, f64) {
    let scale = k_norm.max(1.0);
    (ZERO_TOL * scale, AMBIGUOUS * scale)
}

/// The least raw rate: 0 when the system has directions that neither K nor the
/// predictions see (eigenvalue 1 of I + ηK: the rank-n form, dropped features),
/// −∞ otherwise.
#[inline]
pub(super) fn raw_rate_floor(has_hidden_ones: bool) -> f64 {
    if has_hidden_ones {
        0.0
    } else {
        f64::NEG_INFINITY
    }
}

/// ln|1 + ηλ| = ½ ln1p(2η Re λ + η²|λ|²): accurate although ηλ ≪ 1.
#[inline]
pub(super) fn ln_growth(eta: f64, re: f64, im: f64) -> f64 {
    0.5 * (2.0 * eta * re + eta * eta * (re * re + im * im)).ln_1p()
}

/// The rate from the largest ln-growth over counted visible eigenvalues (−∞ when
/// none counts): then nothing visible moves, predictions stay where θ₀ put them, and
/// the rate is 0.
#[inline]
pub(super) fn visible_rate(max_ln_growth: f64) -> f64 {
    if max_ln_growth == f64::NEG_INFINITY {
        0.0
    } else {
        max_ln_growth
    }
}

/// The rate when every eigenvector with λ ≠ 0 is visible (eigenvalues alone decide):
/// (rate, raw, clear) from the eigenvalues of K, where rate is [`visible_rate`] of the
/// largest ln|1 + ηλ| over |λ| > `zero`, raw the largest over all of them and
/// `raw_floor`, and clear is false when some |λ| lies in (`zero`, `ambiguous`] (then
/// eigenvectors must decide). ln|1 + ηλ| = ½ ln1p(x) with x = 2η Re λ + η²|λ|² (as
/// [`ln_growth`]) increases with x, so the maxima are taken over x and one logarithm
/// is taken per maximum, and |λ| is compared through |λ|².
pub(super) fn eigenvalue_rates(
    values: &[(f64, f64)],
    eta: f64,
    (zero, ambiguous): (f64, f64),
    raw_floor: f64,
) -> (f64, f64, bool) {
    let (z2, a2) = (zero * zero, ambiguous * ambiguous);
    let (mut best, mut raw_x, mut clear) = (f64::NEG_INFINITY, f64::NEG_INFINITY, true);
    for &(re, im) in values {
        let m2 = re * re + im * im;
        let x = 2.0 * eta * re + eta * eta * m2;
        raw_x = raw_x.max(x);
        if m2 > z2 {
            clear &= m2 > a2;
            best = best.max(x);
        }
    }
    let ln = |x: f64| {
        if x == f64::NEG_INFINITY {
            f64::NEG_INFINITY
        } else {
            0.5 * x.ln_1p()
        }
    };
    (visible_rate(ln(best)), raw_floor.max(ln(raw_x)), clear)
}

/// What a prepared problem keeps of the features it dropped as inert.
#[derive(Clone, Copy, Debug, Default)]
pub struct DroppedFeatures {
    pub count: usize,
    /// ‖θ₀‖² over the dropped features (they stay at θ₀ and count in ‖θ‖ for the floor).
    pub theta0_sq: f64,
}

/// ½ ln(e^(2a) + s): the log-norm of a vector of log-norm a extended by entries of
/// squared norm s.
fn ln_norm_with(a: f64, s: f64) -> f64 {
    if s <= 0.0 {
        return a;
    }
    let (x, y) = (2.0 * a, s.ln());
    let (hi, lo) = if x > y { (x, y) } else { (y, x) };
    0.5 * (hi + (lo - hi).exp().ln_1p())
}

/// What a path measures of one pixel, before the rule.
#[derive(Clone, Copy, Debug)]
pub(super) struct Measured {
    pub ln_vbar: f64,
    /// ln‖θ_T‖ over the features kept.
    pub ln_theta: f64,
    /// (rate, raw rate).
    pub rates: (f64, f64),
    /// max over evaluation rows of ‖φₑ − m‖.
    pub max_phi: f64,
}

/// The floor's parts that depend only on the problem and the settings, and the
/// verdict's tolerance: a pixel's result from what was measured of it.
#[derive(Clone, Copy, Debug)]
pub(super) struct Rule {
    /// ln‖θ₀‖, dropped features included.
    ln_theta0: f64,
    /// ln ε + ½ ln T.
    base: f64,
    dropped_sq: f64,
    marginal_tol: f64,
}

impl Rule {
    pub(super) fn new(
        theta0_norm: f64,
        dropped: &DroppedFeatures,
        iters: u64,
        marginal_tol: f64,
    ) -> Rule {
        Rule {
            ln_theta0: ln_norm_with(theta0_norm.ln(), dropped.theta0_sq),
            base: f64::EPSILON.ln() + 0.5 * (iters.max(1) as f64).ln(),
            dropped_sq: dropped.theta0_sq,
            marginal_tol,
        }
    }

    /// The floor ln ε + ½ ln T + ln‖θ‖ + ln max‖φₑ − m‖ (‖θ‖ at least ‖θ₀‖, dropped
    /// features included) and the verdict of the rate.
    pub(super) fn result(&self, m: Measured) -> PixelResult {
        let ln_theta = ln_norm_with(m.ln_theta, self.dropped_sq).max(self.ln_theta0);
        let floor = if ln_theta.is_finite() {
            self.base + ln_theta + m.max_phi.max(f64::MIN_POSITIVE).ln()
        } else {
            f64::INFINITY
        };
        let (rate, raw_rate) = m.rates;
        PixelResult {
            ln_vbar: m.ln_vbar,
            rate,
            raw_rate,
            floor,
            verdict: verdict_of(rate, self.marginal_tol),
        }
    }
}
