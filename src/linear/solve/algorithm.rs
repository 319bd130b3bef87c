//! Expected updates beyond TD(0): off-policy TD(λ), emphatic TD(λ), TDC, GTD2 and TD(0)
//! with a target network, on the same map as TD(0) (ln V̄ after T updates, the visible
//! growth rate, the floor and the verdict). docs/method.md gives each formula and its
//! reference.
//!
//! Notation: d the rows' weights (D = diag d), Φ and Φ' the rows' features and expected
//! next features, m = α μ + β μ' the recentering, Φ̃ = Φ − 1mᵀ, Φ̃' = Φ' − 1mᵀ, and from
//! the moments Ĉ = Φ̃ᵀDΦ̃, X̂ = Φ̃ᵀDΦ̃', Â = γX̂ − Ĉ, b̂ = Φ̃ᵀDr ([`Moments::recentered`]'s
//! Â and b̂). ℓ2 (`--l2 λ₂`) adds −λ₂θ to the θ-step of every algorithm (never to w).
//!
//! Each algorithm's expected update is an affine map on a state z:
//!
//! ```text
//! z ← (I + K) z + u,     V(e) = (φₑ − m)ᵀθ,     V̄ = Σₑ wₑ |V(e)|
//! ```
//!
//! * `td-lambda`, `etd`: z = θ, K = η(Φ̃ᵀ W Z (γΦ̃' − Φ̃) − λ₂I), u = ηΦ̃ᵀ W Z r with
//!   Z = (I − γλP)⁻¹ and W = D (TD(λ)) or W = diag f, f = (I − P_λᵀ)⁻¹ d,
//!   P_λ = I − Z(I − γP) (emphatic, interest 1). They need P, the target policy's
//!   transitions over the rows: MDP problems only.
//! * `tdc`: z = (θ, w), θ' = θ + η(Âθ + b̂ − γX̂ᵀw − λ₂θ), w' = w + η_w(Âθ + b̂ − Ĉw).
//! * `gtd2`: z = (θ, w), θ' = θ + η((Ĉ − γX̂ᵀ)w − λ₂θ), w' as TDC's. w₀ = 0.
//! * `target` (Polyak τ): z = (θ, θ̄), θ' = θ + η(γX̂θ̄ − Ĉθ + b̂ − λ₂θ),
//!   θ̄' = (1 − τ)θ̄ + τθ', θ̄₀ = θ₀. With a hard copy every K updates (`--target-period`)
//!   the map of one period is on θ alone (θ̄ = θ where a period starts): with
//!   G = [[B, ηγX̂, ηb̂], [0, I, 0], [0, 0, 1]], B = I − η(Ĉ + λ₂I), the K-step power
//!   Gᴷ = [[G₁₁, G₁₂, g₁₃], …] gives θ ← (G₁₁ + G₁₂)θ + g₁₃; the T mod K updates left
//!   are Gʳ applied once.
//!
//! θ_T comes from the augmented matrix [[I + K, u], [0, 1]] raised to the number of map
//! applications by repeated squaring with every product rescaled and its log-scale kept
//! (so a diverging pixel gives a finite ln V̄), or from the literal loop of the formula
//! ([`Method::Iterate`], the reference the tests hold the power to). The growth rate is
//! max ln|1 + λ| / (updates per map) over the eigenvalues λ of K whose eigenvectors the
//! predictions see (‖Hv‖ > [`VISIBLE_TOL`]·‖H‖_F‖v‖, H = [Φ̃ₑ, 0]) and that lie above
//! the zero band (ZERO_TOL·max(1, ‖K/η‖_F) in units of η, as TD(0)'s rule): the same
//! rule as TD(0)'s, on the larger state. These paths are dense (the state has k or 2k
//! dimensions): exact for any problem, but without TD(0)'s rank-n, lane and spectral
//! speed-ups.
use faer::Mat;
use serde::{Deserialize, Serialize};

use super::arith::norm;
use super::rate::{ln_growth, DroppedFeatures, Measured, Rule, LN_ZERO};
use super::rate::{visible_rate, VISIBLE_TOL, ZERO_TOL};
use super::{Method, PixelResult, SolveSettings};
use crate::linear::Problem;

/// The expected update solved at each pixel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// Semi-gradient TD(0): the solver's own path, bit for bit as before.
    #[default]
    Td0,
    /// Off-policy TD(λ) with per-decision importance sampling, expected.
    TdLambda,
    /// Emphatic TD(λ), interest 1 (Sutton, Mahmood & White 2016).
    Etd,
    /// TD with gradient correction (Sutton et al. 2009).
    Tdc,
    /// GTD2 (Sutton et al. 2009).
    Gtd2,
    /// TD(0) bootstrapping from a target network (Polyak τ or a hard copy every K).
    Target,
}

impl Algorithm {
    pub const ALL: [Algorithm; 6] = [
        Algorithm::Td0,
        Algorithm::TdLambda,
        Algorithm::Etd,
        Algorithm::Tdc,
        Algorithm::Gtd2,
        Algorithm::Target,
    ];

    /// The name as `--algorithm` spells it (and summary.json records it).
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Td0 => "td0",
            Algorithm::TdLambda => "td-lambda",
            Algorithm::Etd => "etd",
            Algorithm::Tdc => "tdc",
            Algorithm::Gtd2 => "gtd2",
            Algorithm::Target => "target",
        }
    }

    /// The algorithm named `s` (as [`Algorithm::name`]).
    pub fn parse(s: &str) -> Option<Algorithm> {
        Self::ALL.into_iter().find(|a| a.name() == s)
    }

    /// Whether it needs the target policy's transitions over the rows.
    pub fn needs_transitions(self) -> bool {
        matches!(self, Algorithm::TdLambda | Algorithm::Etd)
    }

    /// How a figure names it.
    pub fn title(self) -> &'static str {
        match self {
            Algorithm::Td0 => "expected TD(0)",
            Algorithm::TdLambda => "expected off-policy TD(λ)",
            Algorithm::Etd => "expected emphatic TD(λ)",
            Algorithm::Tdc => "expected TDC",
            Algorithm::Gtd2 => "expected GTD2",
            Algorithm::Target => "expected TD(0) with a target network",
        }
    }
}

/// The Polyak rate of `target` when `--tau` is not given: Table 1's τ = 0.005.
pub const DEFAULT_TAU: f64 = 0.005;
/// η_w of TDC and GTD2 when `--eta-w` is not given, as a multiple of η: the ratio of
/// Sutton & Barto's Fig. 11.6 (α = 0.005, β = 0.05).
pub const DEFAULT_ETA_W_RATIO: f64 = 10.0;

/// A parameter of a pixel: any two of them may be a grid's axes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Param {
    Alpha,
    Beta,
    Eta,
    Gamma,
    TraceDecay,
    L2,
    Tau,
    EtaW,
}

impl Param {
    /// In the order a grid takes its axes: the first range is the columns (x), the
    /// second the rows (y).
    pub const ALL: [Param; 8] = [
        Param::Alpha,
        Param::Beta,
        Param::Eta,
        Param::Gamma,
        Param::TraceDecay,
        Param::L2,
        Param::Tau,
        Param::EtaW,
    ];

    /// summary.json's name.
    pub fn name(self) -> &'static str {
        match self {
            Param::Alpha => "alpha",
            Param::Beta => "beta",
            Param::Eta => "eta",
            Param::Gamma => "gamma",
            Param::TraceDecay => "trace_decay",
            Param::L2 => "l2",
            Param::Tau => "tau",
            Param::EtaW => "eta_w",
        }
    }

    /// The CLI's flag.
    pub fn flag(self) -> &'static str {
        match self {
            Param::Alpha => "--alpha",
            Param::Beta => "--beta",
            Param::Eta => "--eta",
            Param::Gamma => "--gamma",
            Param::TraceDecay => "--trace-decay",
            Param::L2 => "--l2",
            Param::Tau => "--tau",
            Param::EtaW => "--eta-w",
        }
    }

    /// A figure's axis label.
    pub fn label(self) -> &'static str {
        match self {
            Param::Alpha => "α  (weight of E[φ(s, a)], the replay batch)",
            Param::Beta => "β  (weight of E[φ(s', π(s'))], the policy batch)",
            Param::Eta => "η  (step size)",
            Param::Gamma => "γ  (discount)",
            Param::TraceDecay => "λ  (trace decay)",
            Param::L2 => "ℓ2 λ",
            Param::Tau => "τ  (target-network Polyak rate)",
            Param::EtaW => "η_w  (step size of w)",
        }
    }
}

/// Every parameter of one pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelParams {
    pub alpha: f64,
    pub beta: f64,
    pub eta: f64,
    pub gamma: f64,
    pub l2: f64,
    pub algorithm: AlgorithmSettings,
}

impl PixelParams {
    /// The value of `p` (an algorithm parameter at its default when not given).
    pub fn get(&self, p: Param) -> f64 {
        match p {
            Param::Alpha => self.alpha,
            Param::Beta => self.beta,
            Param::Eta => self.eta,
            Param::Gamma => self.gamma,
            Param::L2 => self.l2,
            Param::TraceDecay => self.algorithm.lambda(),
            Param::Tau => self.algorithm.tau_value(),
            Param::EtaW => self.algorithm.eta_w_at(self.eta),
        }
    }

    /// These parameters with `p` set to `v`.
    pub fn with(mut self, p: Param, v: f64) -> PixelParams {
        match p {
            Param::Alpha => self.alpha = v,
            Param::Beta => self.beta = v,
            Param::Eta => self.eta = v,
            Param::Gamma => self.gamma = v,
            Param::L2 => self.l2 = v,
            Param::TraceDecay => self.algorithm.trace_decay = Some(v),
            Param::Tau => self.algorithm.tau = Some(v),
            Param::EtaW => self.algorithm.eta_w = Some(v),
        }
        self
    }
}

/// The algorithm and its own parameters (None: the default, and not recorded). As JSON
/// (a stress run's summary.json): `{"name": …, "trace_decay": …, …}`, the parameters
/// given only.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlgorithmSettings {
    #[serde(rename = "name")]
    pub algorithm: Algorithm,
    /// λ of TD(λ) and ETD(λ) (`--trace-decay`, default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace_decay: Option<f64>,
    /// The second step size of TDC and GTD2 (`--eta-w`, default 10 η).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta_w: Option<f64>,
    /// The target network's Polyak rate (`--tau`, default [`DEFAULT_TAU`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau: Option<f64>,
    /// A hard copy θ̄ ← θ every K updates instead of Polyak averaging (`--target-period`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_period: Option<u64>,
}

impl AlgorithmSettings {
    pub fn new(algorithm: Algorithm) -> Self {
        AlgorithmSettings {
            algorithm,
            ..Self::default()
        }
    }

    pub fn is_td0(&self) -> bool {
        self.algorithm == Algorithm::Td0
    }

    /// λ of TD(λ) / ETD(λ).
    pub fn lambda(&self) -> f64 {
        self.trace_decay.unwrap_or(0.0)
    }

    /// η_w at the step size η.
    pub fn eta_w_at(&self, eta: f64) -> f64 {
        self.eta_w.unwrap_or(DEFAULT_ETA_W_RATIO * eta)
    }

    pub fn tau_value(&self) -> f64 {
        self.tau.unwrap_or(DEFAULT_TAU)
    }

    /// Each parameter in range and given only to an algorithm that uses it; the error
    /// names the flag and the value.
    pub fn validate(&self) -> Result<(), String> {
        let a = self.algorithm;
        let unused = |flag: &str, users: &str| {
            format!(
                "{flag}: used only by --algorithm {users}, not by --algorithm {}",
                a.name()
            )
        };
        if let Some(l) = self.trace_decay {
            if !matches!(a, Algorithm::TdLambda | Algorithm::Etd) {
                return Err(unused("--trace-decay", "td-lambda and etd"));
            }
            if !(0.0..=1.0).contains(&l) {
                return Err(format!("--trace-decay: value {l} is outside [0, 1]"));
            }
        }
        if let Some(w) = self.eta_w {
            if !matches!(a, Algorithm::Tdc | Algorithm::Gtd2) {
                return Err(unused("--eta-w", "tdc and gtd2"));
            }
            if !(w.is_finite() && w > 0.0) {
                return Err(format!(
                    "--eta-w: value {w} is invalid, expected a finite step size > 0"
                ));
            }
        }
        if let Some(t) = self.tau {
            if a != Algorithm::Target {
                return Err(unused("--tau", "target"));
            }
            if !(t > 0.0 && t <= 1.0) {
                return Err(format!("--tau: value {t} is outside (0, 1]"));
            }
        }
        if let Some(k) = self.target_period {
            if a != Algorithm::Target {
                return Err(unused("--target-period", "target"));
            }
            if k == 0 {
                return Err("--target-period: value 0 is invalid, expected K ≥ 1 updates".into());
            }
            if self.tau.is_some() {
                return Err(format!(
                    "--target-period {k}: a hard copy every K updates replaces Polyak averaging, so --tau cannot be given with it"
                ));
            }
        }
        Ok(())
    }

    /// summary.json's `algorithm` object: the name and every parameter in effect.
    pub fn summary(&self, eta: f64) -> serde_json::Value {
        let mut v = serde_json::json!({ "name": self.algorithm.name() });
        match self.algorithm {
            Algorithm::TdLambda | Algorithm::Etd => v["trace_decay"] = self.lambda().into(),
            Algorithm::Tdc | Algorithm::Gtd2 => v["eta_w"] = self.eta_w_at(eta).into(),
            Algorithm::Target => match self.target_period {
                Some(k) => v["target_period"] = k.into(),
                None => v["tau"] = self.tau_value().into(),
            },
            Algorithm::Td0 => {}
        }
        v
    }

    /// The settings a summary.json's `algorithm` object records (TD(0) where it is
    /// absent); the error names the field.
    pub fn from_summary(v: Option<&serde_json::Value>) -> Result<AlgorithmSettings, String> {
        let Some(v) = v.filter(|v| !v.is_null()) else {
            return Ok(AlgorithmSettings::default());
        };
        let name = v["name"].as_str().unwrap_or_default();
        let algorithm = Algorithm::parse(name).ok_or_else(|| {
            format!("field `algorithm.name` is {}, expected one of td0, td-lambda, etd, tdc, gtd2, target", v["name"])
        })?;
        let num = |key: &str| -> Result<Option<f64>, String> {
            match v.get(key) {
                // A list: the parameter is an axis of the grid (summary.json's `axes`).
                None => Ok(None),
                Some(x) if x.is_array() => Ok(None),
                Some(x) => x
                    .as_f64()
                    .map(Some)
                    .ok_or_else(|| format!("field `algorithm.{key}` is {x}, expected a number")),
            }
        };
        let s = AlgorithmSettings {
            algorithm,
            trace_decay: num("trace_decay")?,
            eta_w: num("eta_w")?,
            tau: num("tau")?,
            target_period: match v.get("target_period") {
                None => None,
                Some(x) => Some(x.as_u64().ok_or_else(|| {
                    format!("field `algorithm.target_period` is {x}, expected a positive integer")
                })?),
            },
        };
        s.validate()
            .map_err(|e| format!("field `algorithm`: {e}"))?;
        Ok(s)
    }

    /// The flags that give these settings (" --algorithm tdc --eta-w 0.01"; "" for TD(0)).
    pub fn flags(&self) -> String {
        if self.is_td0() {
            return String::new();
        }
        let mut f = format!(" --algorithm {}", self.algorithm.name());
        for (flag, v) in [
            ("--trace-decay", self.trace_decay),
            ("--eta-w", self.eta_w),
            ("--tau", self.tau),
        ] {
            if let Some(v) = v {
                f += &format!(" {flag} {v}");
            }
        }
        if let Some(k) = self.target_period {
            f += &format!(" --target-period {k}");
        }
        f
    }

    /// The parameters as a figure's subtitle shows them ("" for none).
    pub fn label(&self, eta: f64) -> String {
        match self.algorithm {
            Algorithm::TdLambda | Algorithm::Etd => format!("λ = {}", self.lambda()),
            Algorithm::Tdc | Algorithm::Gtd2 => format!("η_w = {}", self.eta_w_at(eta)),
            Algorithm::Target => match self.target_period {
                Some(k) => format!("hard copy every {k} updates"),
                None => format!("τ = {}", self.tau_value()),
            },
            Algorithm::Td0 => String::new(),
        }
    }
}

/// What an algorithm needs of a problem, computed once for all pixels.
#[derive(Clone, Debug)]
pub struct AlgorithmProblem {
    settings: AlgorithmSettings,
    l2: f64,
    /// TD(λ) / ETD: W Z = W (I − γλP)⁻¹ (n × n) over the rows.
    wz: Option<Mat<f64>>,
    /// The problem has rows and transitions P with PΦ = Φ′ (the lane path's reduced
    /// maps need them; TDC, GTD2 and `target` themselves need only moments).
    transitions_valid: bool,
    /// P has full rank (σ_min > 10⁻⁸ σ_max): TDC then has no invisible modes (lane path).
    transitions_full_rank: bool,
}

/// Largest |PΦ − Φ'| accepted, relative to max(1, max|Φ'|), before P is refused as not
/// the problem's transitions (a transform changed the features but not P).
const TRANSITION_TOL: f64 = 1e-9;

impl AlgorithmProblem {
    /// Prepare `problem` for `settings` with the ℓ2 coefficient `l2` (the problem itself
    /// without ℓ2). The error names the problem and the algorithm.
    pub fn new(
        problem: &Problem,
        settings: AlgorithmSettings,
        l2: f64,
    ) -> Result<AlgorithmProblem, String> {
        settings.validate()?;
        let algo = settings.algorithm;
        let wz = if algo.needs_transitions() {
            let none = || {
                format!(
                    "--algorithm {} needs the target policy's transitions over the rows (an MDP: baird, random-baird, an MDP file); problem {} has none",
                    algo.name(),
                    problem.name
                )
            };
            let (Some(rows), Some(p)) = (&problem.rows, &problem.transition) else {
                return Err(none());
            };
            check_transition(problem, p)?;
            Some(
                trace_weights(
                    p,
                    &rows.weights,
                    problem.gamma,
                    settings.lambda(),
                    algo == Algorithm::Etd,
                )
                .map_err(|why| {
                    format!(
                        "--algorithm {}: problem {}: {why}",
                        algo.name(),
                        problem.name
                    )
                })?,
            )
        } else {
            None
        };
        let transitions_valid = match (&problem.rows, &problem.transition) {
            (Some(_), Some(p)) => check_transition(problem, p).is_ok(),
            _ => false,
        };
        let transitions_full_rank = transitions_valid
            && problem.transition.as_ref().is_some_and(|p| {
                p.singular_values().is_ok_and(|s| {
                    let (hi, lo) = s
                        .iter()
                        .fold((0.0f64, f64::INFINITY), |(h, l), v| (h.max(*v), l.min(*v)));
                    lo > 1e-8 * hi
                })
            });
        Ok(AlgorithmProblem {
            settings,
            l2,
            wz,
            transitions_valid,
            transitions_full_rank,
        })
    }

    pub fn settings(&self) -> &AlgorithmSettings {
        &self.settings
    }

    /// The ℓ2 coefficient of the θ-step.
    pub fn l2(&self) -> f64 {
        self.l2
    }

    /// Whether the problem has rows and valid transitions (PΦ = Φ′).
    pub(super) fn transitions_valid(&self) -> bool {
        self.transitions_valid
    }

    /// Whether the valid transitions P have full rank.
    pub(super) fn transitions_full_rank(&self) -> bool {
        self.transitions_full_rank
    }

    /// One pixel: ln V̄ after `settings.iters` updates, rate, floor, verdict.
    pub fn solve(
        &self,
        problem: &Problem,
        alpha: f64,
        beta: f64,
        settings: &SolveSettings,
    ) -> PixelResult {
        self.solve_params(
            problem,
            &self.params(problem, alpha, beta, settings.eta),
            settings,
        )
    }

    /// The parameters of pixel (α, β) at step size η: the problem's γ, this ℓ2 and
    /// these settings.
    pub fn params(&self, problem: &Problem, alpha: f64, beta: f64, eta: f64) -> PixelParams {
        PixelParams {
            alpha,
            beta,
            eta,
            gamma: problem.gamma,
            l2: self.l2,
            algorithm: self.settings,
        }
    }

    /// One pixel with every parameter given (`settings.eta` is replaced by `params.eta`):
    /// what a grid over any two parameters solves. `params.algorithm` must be this
    /// problem's algorithm; its λ and γ may differ from the prepared ones (then the trace
    /// weights are made for this pixel).
    pub fn solve_params(
        &self,
        problem: &Problem,
        params: &PixelParams,
        settings: &SolveSettings,
    ) -> PixelResult {
        let m = problem.moments.mixture(params.alpha, params.beta);
        let wz = self.trace_for(problem, params);
        let sys = self.system(problem, &m, params, wz.as_deref());
        let (ln_vbar, ln_z) = match settings.method {
            Method::Power => sys.power(settings.iters),
            Method::Iterate => {
                let z = self.iterate_params(problem, &m, params, wz.as_deref(), settings.iters);
                let vbar = sys.vbar(&z);
                let ln_vbar = if !vbar.is_finite() {
                    f64::INFINITY
                } else if vbar > 0.0 {
                    vbar.ln()
                } else {
                    LN_ZERO
                };
                (ln_vbar, norm(&z).ln())
            }
        };
        let rates = sys.rates(params.eta);
        let rule = Rule::new(
            norm(&sys.z0),
            &DroppedFeatures::default(),
            settings.iters,
            settings.marginal_tol,
        );
        rule.result(Measured {
            ln_vbar,
            ln_theta: ln_z,
            rates,
            max_phi: sys.max_phi,
        })
    }

    /// The growth rate alone (no T-step solve): (rate, raw rate, verdict) at (α, β) with
    /// step size η, as [`crate::linear::growth_rate`] for TD(0) — what stress sweeps call.
    pub fn growth_rate(
        &self,
        problem: &Problem,
        alpha: f64,
        beta: f64,
        settings: &SolveSettings,
    ) -> (f64, f64, super::Verdict) {
        let params = self.params(problem, alpha, beta, settings.eta);
        let m = problem.moments.mixture(alpha, beta);
        let wz = self.trace_for(problem, &params);
        let (rate, raw) = self
            .system(problem, &m, &params, wz.as_deref())
            .rates(params.eta);
        (rate, raw, super::verdict_of(rate, settings.marginal_tol))
    }

    /// (rate, raw rate) of one pixel with every parameter given, from the dense map's
    /// eigenvalues and eigenvectors (the reference the lane path falls back to).
    pub(super) fn rates_params(&self, problem: &Problem, params: &PixelParams) -> (f64, f64) {
        let m = problem.moments.mixture(params.alpha, params.beta);
        let wz = self.trace_for(problem, params);
        self.system(problem, &m, params, wz.as_deref())
            .rates(params.eta)
    }

    /// W Z for `params`: the prepared one when its γ and λ are the prepared ones.
    pub(super) fn trace_for<'s>(
        &'s self,
        problem: &Problem,
        params: &PixelParams,
    ) -> Option<std::borrow::Cow<'s, Mat<f64>>> {
        let algo = params.algorithm.algorithm;
        if !algo.needs_transitions() {
            return None;
        }
        let same =
            params.gamma == problem.gamma && params.algorithm.lambda() == self.settings.lambda();
        match (&self.wz, same) {
            (Some(wz), true) => Some(std::borrow::Cow::Borrowed(wz)),
            _ => {
                let rows = problem.rows.as_ref().expect("checked in new");
                let p = problem.transition.as_ref().expect("checked in new");
                // A singular I − γλP gives non-finite weights: a non-finite pixel.
                let wz = trace_weights(
                    p,
                    &rows.weights,
                    params.gamma,
                    params.algorithm.lambda(),
                    algo == Algorithm::Etd,
                )
                .unwrap_or_else(|_| Mat::from_fn(p.nrows(), p.ncols(), |_, _| f64::NAN));
                Some(std::borrow::Cow::Owned(wz))
            }
        }
    }

    /// The map of one pixel at recentering `m` with `params`.
    fn system(
        &self,
        problem: &Problem,
        m: &[f64],
        params: &PixelParams,
        wz: Option<&Mat<f64>>,
    ) -> System {
        let k = problem.k();
        let s = &params.algorithm;
        let (eta, gamma, l2) = (params.eta, params.gamma, params.l2);
        let (a, b) = problem.moments.recentered(gamma, m);
        let (c, x) = recentered_cx(problem, m);
        let eye = |i: usize, j: usize| if i == j { 1.0 } else { 0.0 };
        let theta0 = problem.theta0.clone();
        let (dim, kmat, u, z0, per, rem) = match s.algorithm {
            Algorithm::Td0 => (
                k,
                Mat::from_fn(k, k, |i, j| eta * (a[(i, j)] - l2 * eye(i, j))),
                b.iter().map(|v| eta * v).collect(),
                theta0,
                1,
                None,
            ),
            Algorithm::TdLambda | Algorithm::Etd => {
                let rows = problem.rows.as_ref().expect("checked in new");
                let wz = wz.expect("made for the pixel");
                let n = rows.phi.nrows();
                let phi_t = Mat::from_fn(n, k, |i, j| rows.phi[(i, j)] - m[j]);
                let g = Mat::from_fn(n, k, |i, j| {
                    gamma * (rows.next_phi[(i, j)] - m[j]) - phi_t[(i, j)]
                });
                // Φ̃ᵀ(WZ): k × n, then times G (n × k) and times r.
                let left = phi_t.as_ref().transpose() * wz.as_ref();
                let kk = left.as_ref() * g.as_ref();
                let r = Mat::from_fn(n, 1, |i, _| rows.reward[i]);
                let ur = left.as_ref() * r.as_ref();
                (
                    k,
                    Mat::from_fn(k, k, |i, j| eta * (kk[(i, j)] - l2 * eye(i, j))),
                    (0..k).map(|i| eta * ur[(i, 0)]).collect(),
                    theta0,
                    1,
                    None,
                )
            }
            Algorithm::Tdc | Algorithm::Gtd2 => {
                let ew = s.eta_w_at(eta);
                let tdc = s.algorithm == Algorithm::Tdc;
                let kmat = Mat::from_fn(2 * k, 2 * k, |i, j| match (i < k, j < k) {
                    (true, true) => {
                        let own = if tdc { a[(i, j)] } else { 0.0 };
                        eta * (own - l2 * eye(i, j))
                    }
                    (true, false) => {
                        let (i, j) = (i, j - k);
                        if tdc {
                            -eta * gamma * x[(j, i)]
                        } else {
                            eta * (c[(i, j)] - gamma * x[(j, i)])
                        }
                    }
                    (false, true) => ew * a[(i - k, j)],
                    (false, false) => -ew * c[(i - k, j - k)],
                });
                let u = (0..2 * k)
                    .map(|i| {
                        if i < k {
                            if tdc {
                                eta * b[i]
                            } else {
                                0.0
                            }
                        } else {
                            ew * b[i - k]
                        }
                    })
                    .collect();
                let z0 = theta0
                    .iter()
                    .copied()
                    .chain(std::iter::repeat_n(0.0, k))
                    .collect();
                (2 * k, kmat, u, z0, 1, None)
            }
            Algorithm::Target => {
                // B = I − η(Ĉ + λ₂I); the bootstrap part ηγX̂; the reward part ηb̂.
                let bm = Mat::from_fn(k, k, |i, j| eye(i, j) - eta * (c[(i, j)] + l2 * eye(i, j)));
                match s.target_period {
                    None => {
                        let tau = s.tau_value();
                        let kmat = Mat::from_fn(2 * k, 2 * k, |i, j| {
                            let (ti, tj) = (i < k, j < k);
                            let (ii, jj) = (i % k, j % k);
                            // θ' = Bθ + ηγX̂θ̄ + ηb̂; θ̄' = τθ' + (1 − τ)θ̄; minus I.
                            let theta_row = if tj {
                                bm[(ii, jj)]
                            } else {
                                eta * gamma * x[(ii, jj)]
                            };
                            if ti {
                                theta_row - eye(i, j)
                            } else if tj {
                                tau * theta_row
                            } else {
                                tau * theta_row + (1.0 - tau) * eye(ii, jj) - eye(ii, jj)
                            }
                        });
                        let u = (0..2 * k)
                            .map(|i| {
                                let v = eta * b[i % k];
                                if i < k {
                                    v
                                } else {
                                    tau * v
                                }
                            })
                            .collect();
                        let z0 = theta0.iter().chain(theta0.iter()).copied().collect();
                        (2 * k, kmat, u, z0, 1, None)
                    }
                    Some(period) => {
                        // G on (θ, θ̄, 1), its K-th and r-th powers.
                        let n = 2 * k + 1;
                        let g = Mat::from_fn(n, n, |i, j| {
                            if i < k {
                                if j < k {
                                    bm[(i, j)]
                                } else if j < 2 * k {
                                    eta * gamma * x[(i, j - k)]
                                } else {
                                    eta * b[i]
                                }
                            } else {
                                eye(i, j)
                            }
                        });
                        let block = |gp: &Mat<f64>| -> (Mat<f64>, Vec<f64>) {
                            (
                                Mat::from_fn(k, k, |i, j| gp[(i, j)] + gp[(i, j + k)]),
                                (0..k).map(|i| gp[(i, 2 * k)]).collect(),
                            )
                        };
                        let (mk, uk) = block(&mat_pow(&g, period));
                        let kmat = Mat::from_fn(k, k, |i, j| mk[(i, j)] - eye(i, j));
                        (k, kmat, uk, theta0, period, Some(g))
                    }
                }
            }
        };
        let ne = problem.eval_phi.nrows();
        let h = Mat::from_fn(ne, dim, |e, j| {
            if j < k {
                problem.eval_phi[(e, j)] - m[j]
            } else {
                0.0
            }
        });
        let max_phi = (0..ne)
            .map(|e| (0..k).map(|j| h[(e, j)] * h[(e, j)]).sum::<f64>().sqrt())
            .fold(0.0f64, f64::max);
        System {
            k,
            dim,
            kmat,
            u,
            z0,
            per,
            rem_step: rem,
            h,
            weights: problem.eval_weights.clone(),
            max_phi,
        }
    }

    /// The literal loop of the algorithm's formula over T updates from its start; the
    /// returned state is θ_T (followed by w or θ̄ where the algorithm has them).
    pub fn iterate(&self, problem: &Problem, m: &[f64], eta: f64, iters: u64) -> Vec<f64> {
        let params = self.params(problem, 0.0, 0.0, eta);
        let wz = self.trace_for(problem, &params);
        self.iterate_params(problem, m, &params, wz.as_deref(), iters)
    }

    fn iterate_params(
        &self,
        problem: &Problem,
        m: &[f64],
        params: &PixelParams,
        wz: Option<&Mat<f64>>,
        iters: u64,
    ) -> Vec<f64> {
        let k = problem.k();
        let s = &params.algorithm;
        let (eta, gamma, l2) = (params.eta, params.gamma, params.l2);
        let (a, b) = problem.moments.recentered(gamma, m);
        let (c, x) = recentered_cx(problem, m);
        let mut theta = problem.theta0.clone();
        let mv = |mat: &Mat<f64>, v: &[f64], i: usize| -> f64 {
            (0..v.len()).map(|j| mat[(i, j)] * v[j]).sum()
        };
        let mtv = |mat: &Mat<f64>, v: &[f64], i: usize| -> f64 {
            (0..v.len()).map(|j| mat[(j, i)] * v[j]).sum()
        };
        match s.algorithm {
            Algorithm::Td0 => {
                for _ in 0..iters {
                    let next: Vec<f64> = (0..k)
                        .map(|i| theta[i] + eta * (mv(&a, &theta, i) + b[i] - l2 * theta[i]))
                        .collect();
                    theta = next;
                }
                theta
            }
            Algorithm::TdLambda | Algorithm::Etd => {
                // δ over the rows, y = W Z δ, θ += η(Φ̃ᵀy − λ₂θ).
                let rows = problem.rows.as_ref().expect("checked in new");
                let wz = wz.expect("made for the pixel");
                let n = rows.phi.nrows();
                let phi_t = Mat::from_fn(n, k, |i, j| rows.phi[(i, j)] - m[j]);
                let next_t = Mat::from_fn(n, k, |i, j| rows.next_phi[(i, j)] - m[j]);
                for _ in 0..iters {
                    let delta: Vec<f64> = (0..n)
                        .map(|i| {
                            rows.reward[i] + gamma * mv(&next_t, &theta, i) - mv(&phi_t, &theta, i)
                        })
                        .collect();
                    let y: Vec<f64> = (0..n).map(|i| mv(wz, &delta, i)).collect();
                    let next: Vec<f64> = (0..k)
                        .map(|j| theta[j] + eta * (mtv(&phi_t, &y, j) - l2 * theta[j]))
                        .collect();
                    theta = next;
                }
                theta
            }
            Algorithm::Tdc | Algorithm::Gtd2 => {
                let ew = s.eta_w_at(eta);
                let mut w = vec![0.0; k];
                for _ in 0..iters {
                    // Φ̃ᵀDδ = Âθ + b̂; Φ̃ᵀDΦ̃w = Ĉw; Φ̃'ᵀDΦ̃w = X̂ᵀw.
                    let td: Vec<f64> = (0..k).map(|i| mv(&a, &theta, i) + b[i]).collect();
                    let cw: Vec<f64> = (0..k).map(|i| mv(&c, &w, i)).collect();
                    let xtw: Vec<f64> = (0..k).map(|i| mtv(&x, &w, i)).collect();
                    let next: Vec<f64> = (0..k)
                        .map(|i| {
                            let step = if s.algorithm == Algorithm::Tdc {
                                td[i] - gamma * xtw[i]
                            } else {
                                cw[i] - gamma * xtw[i]
                            };
                            theta[i] + eta * (step - l2 * theta[i])
                        })
                        .collect();
                    let next_w: Vec<f64> = (0..k).map(|i| w[i] + ew * (td[i] - cw[i])).collect();
                    theta = next;
                    w = next_w;
                }
                theta.extend(w);
                theta
            }
            Algorithm::Target => {
                let mut target = theta.clone();
                let tau = s.tau_value();
                for t in 0..iters {
                    let next: Vec<f64> = (0..k)
                        .map(|i| {
                            theta[i]
                                + eta
                                    * (gamma * mv(&x, &target, i) - mv(&c, &theta, i) + b[i]
                                        - l2 * theta[i])
                        })
                        .collect();
                    theta = next;
                    match s.target_period {
                        Some(period) => {
                            if (t + 1) % period == 0 {
                                target = theta.clone();
                            }
                        }
                        None => {
                            for i in 0..k {
                                target[i] = (1.0 - tau) * target[i] + tau * theta[i];
                            }
                        }
                    }
                }
                if s.target_period.is_none() {
                    theta.extend(target);
                }
                theta
            }
        }
    }
}

/// Ĉ = C − μmᵀ − mμᵀ + mmᵀ and X̂ = X − μmᵀ − mμ'ᵀ + mmᵀ (the parts of
/// [`Moments::recentered`]'s Â = γX̂ − Ĉ).
fn recentered_cx(problem: &Problem, m: &[f64]) -> (Mat<f64>, Mat<f64>) {
    let mo = &problem.moments;
    let k = mo.k();
    let (mu, mun) = (&mo.mu, &mo.mu_next);
    let c = Mat::from_fn(k, k, |i, j| {
        mo.c[(i, j)] - mu[i] * m[j] - m[i] * mu[j] + m[i] * m[j]
    });
    let x = Mat::from_fn(k, k, |i, j| {
        mo.x[(i, j)] - mu[i] * m[j] - m[i] * mun[j] + m[i] * m[j]
    });
    (c, x)
}

/// P is the problem's transitions: square over the rows, non-negative, rows summing to
/// 1, and φ' = PΦ.
fn check_transition(problem: &Problem, p: &Mat<f64>) -> Result<(), String> {
    let rows = problem.rows.as_ref().expect("caller checked");
    let (n, k) = (rows.phi.nrows(), rows.phi.ncols());
    let bad = |why: String| format!("problem {}: transitions: {why}", problem.name);
    if p.nrows() != n || p.ncols() != n {
        return Err(bad(format!(
            "{} × {}, expected {n} × {n} (one row and column per row of the problem)",
            p.nrows(),
            p.ncols()
        )));
    }
    let pphi = p.as_ref() * rows.phi.as_ref();
    let scale = (0..n)
        .flat_map(|i| (0..k).map(move |j| (i, j)))
        .fold(1.0f64, |s, (i, j)| s.max(rows.next_phi[(i, j)].abs()));
    for i in 0..n {
        for j in 0..k {
            let d = (pphi[(i, j)] - rows.next_phi[(i, j)]).abs();
            if !(d <= TRANSITION_TOL * scale) {
                return Err(bad(format!(
                    "row {i}: (PΦ)[{i}][{j}] = {} but φ'[{i}][{j}] = {}: the transitions do not give the problem's next features (a feature transform without an MDP changes Φ but not P)",
                    pphi[(i, j)],
                    rows.next_phi[(i, j)]
                )));
            }
        }
    }
    Ok(())
}

/// W Z with Z = (I − γλP)⁻¹ and W = D, or for ETD W = diag f with f = (I − P_λᵀ)⁻¹ d,
/// P_λ = I − Z(I − γP).
fn trace_weights(
    p: &Mat<f64>,
    d: &[f64],
    gamma: f64,
    lambda: f64,
    emphatic: bool,
) -> Result<Mat<f64>, String> {
    use faer::linalg::solvers::{DenseSolveCore, Solve};
    let n = p.nrows();
    let eye = |i: usize, j: usize| if i == j { 1.0 } else { 0.0 };
    let z = Mat::from_fn(n, n, |i, j| eye(i, j) - gamma * lambda * p[(i, j)])
        .partial_piv_lu()
        .inverse();
    if !all_finite(&z) {
        return Err(format!(
            "I − γλP is singular at γ = {gamma}, λ = {lambda} (γλ = 1 with a closed set of rows)"
        ));
    }
    let w: Vec<f64> = if emphatic {
        // I − P_λ = Z(I − γP); the system is (I − P_λ)ᵀ f = d.
        let i_gp = Mat::from_fn(n, n, |i, j| eye(i, j) - gamma * p[(i, j)]);
        let i_pl = z.as_ref() * i_gp.as_ref();
        let lhs = Mat::from_fn(n, n, |i, j| i_pl[(j, i)]);
        let mut f = Mat::from_fn(n, 1, |i, _| d[i]);
        lhs.partial_piv_lu().solve_in_place(f.as_mut());
        let f: Vec<f64> = (0..n).map(|i| f[(i, 0)]).collect();
        if let Some((i, v)) = f
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v >= -1e-12))
        {
            return Err(format!(
                "the emphatic weighting f = (I − P_λᵀ)⁻¹d has f[{i}] = {v} (I − P_λ is singular: γ = 1?)"
            ));
        }
        f
    } else {
        d.to_vec()
    };
    Ok(Mat::from_fn(n, n, |i, j| w[i] * z[(i, j)]))
}

fn max_abs(m: &Mat<f64>) -> f64 {
    let mut mx = 0.0f64;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            mx = mx.max(m[(i, j)].abs());
        }
    }
    mx
}

fn all_finite(m: &Mat<f64>) -> bool {
    (0..m.ncols()).all(|j| (0..m.nrows()).all(|i| m[(i, j)].is_finite()))
}

/// M^e for a square M by repeated squaring (no rescaling: used for the K-step map of a
/// hard-copy target network, whose per-step part B = I − η(Ĉ + λ₂I) is a contraction for
/// the step sizes the toolkit is meant for; an overflow gives non-finite entries and a
/// diverging pixel).
fn mat_pow(m: &Mat<f64>, mut e: u64) -> Mat<f64> {
    let n = m.nrows();
    let mut result = Mat::<f64>::identity(n, n);
    let mut base = m.clone();
    while e > 0 {
        if e & 1 == 1 {
            result = result.as_ref() * base.as_ref();
        }
        e >>= 1;
        if e > 0 {
            base = base.as_ref() * base.as_ref();
        }
    }
    result
}

/// One pixel's map z ← (I + K)z + u, applied `per` updates at a time.
struct System {
    k: usize,
    dim: usize,
    kmat: Mat<f64>,
    u: Vec<f64>,
    z0: Vec<f64>,
    /// Updates per application of the map (the target period, else 1).
    per: u64,
    /// The hard-copy target's per-update G on (θ, θ̄, 1), for the T mod K updates left.
    rem_step: Option<Mat<f64>>,
    /// The readout: V = H z (n_eval × dim).
    h: Mat<f64>,
    weights: Vec<f64>,
    max_phi: f64,
}

impl System {
    fn vbar(&self, z: &[f64]) -> f64 {
        (0..self.h.nrows())
            .map(|e| {
                let v: f64 = (0..self.k).map(|j| self.h[(e, j)] * z[j]).sum();
                self.weights[e] * v.abs()
            })
            .sum()
    }

    /// (ln V̄, ln‖z_T‖) after `iters` updates, by rescaled repeated squaring.
    fn power(&self, iters: u64) -> (f64, f64) {
        let (d, n1) = (self.dim, self.dim + 1);
        let mut base = Mat::from_fn(n1, n1, |i, j| {
            if i < d && j < d {
                self.kmat[(i, j)] + if i == j { 1.0 } else { 0.0 }
            } else if i < d {
                self.u[i]
            } else if j == d {
                1.0
            } else {
                0.0
            }
        });
        let mut base_scale = 0.0f64;
        let mut z: Vec<f64> = self
            .z0
            .iter()
            .copied()
            .chain(std::iter::once(1.0))
            .collect();
        let mut z_scale = 0.0f64;
        let rescale = |z: &mut Vec<f64>, scale: &mut f64| {
            let mx = z.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if mx > 0.0 && mx.is_finite() {
                z.iter_mut().for_each(|v| *v /= mx);
                *scale += mx.ln();
            }
        };
        let apply = |m: &Mat<f64>, z: &[f64]| -> Vec<f64> {
            (0..m.nrows())
                .map(|i| (0..m.ncols()).map(|j| m[(i, j)] * z[j]).sum())
                .collect()
        };
        let mut t = iters / self.per;
        while t > 0 {
            if t & 1 == 1 {
                z = apply(&base, &z);
                z_scale += base_scale;
                rescale(&mut z, &mut z_scale);
            }
            t >>= 1;
            if t > 0 {
                base = base.as_ref() * base.as_ref();
                let mx = max_abs(&base);
                base_scale *= 2.0;
                if mx > 0.0 && mx.is_finite() {
                    let inv = 1.0 / mx;
                    base = Mat::from_fn(n1, n1, |i, j| base[(i, j)] * inv);
                    base_scale += mx.ln();
                }
            }
        }
        if let Some(g) = &self.rem_step {
            let r = iters % self.per;
            if r > 0 {
                // (θ, θ̄ = θ, 1) through Gʳ, then θ alone.
                let k = self.k;
                let full: Vec<f64> = (0..2 * k + 1)
                    .map(|i| if i < 2 * k { z[i % k] } else { z[k] })
                    .collect();
                let after = apply(&mat_pow(g, r), &full);
                z = after[..k]
                    .iter()
                    .copied()
                    .chain(std::iter::once(after[2 * k]))
                    .collect();
                rescale(&mut z, &mut z_scale);
            }
        }
        let state = &z[..d];
        let vbar = self.vbar(state);
        let ln_vbar = if vbar > 0.0 && vbar.is_finite() {
            vbar.ln() + z_scale
        } else if vbar.is_finite() {
            LN_ZERO
        } else {
            f64::INFINITY
        };
        (ln_vbar, norm(state).ln() + z_scale)
    }

    /// (rate, raw rate) per update from the eigenvalues of K and the eigenvectors the
    /// predictions see.
    fn rates(&self, eta: f64) -> (f64, f64) {
        if !all_finite(&self.kmat) {
            return (f64::INFINITY, f64::INFINITY);
        }
        let Ok(evd) = self.kmat.eigen() else {
            return (f64::NAN, f64::NAN);
        };
        let (u, s) = (evd.U(), evd.S());
        let per = self.per as f64;
        let eta_eff = eta * per;
        let k_norm = self.kmat.norm_l2() / eta_eff;
        let zero = eta_eff * ZERO_TOL * k_norm.max(1.0);
        let h_norm = self.h.norm_l2();
        let (mut rate, mut raw) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for c in 0..self.dim {
            let lam = s[c];
            let lr = ln_growth(1.0, lam.re, lam.im) / per;
            raw = raw.max(lr);
            if lam.re.hypot(lam.im) <= zero {
                continue;
            }
            let (mut hv, mut v) = (0.0f64, 0.0f64);
            for i in 0..self.dim {
                v += u[(i, c)].re.powi(2) + u[(i, c)].im.powi(2);
            }
            for e in 0..self.h.nrows() {
                let (mut re, mut im) = (0.0, 0.0);
                for j in 0..self.k {
                    re += self.h[(e, j)] * u[(j, c)].re;
                    im += self.h[(e, j)] * u[(j, c)].im;
                }
                hv += re * re + im * im;
            }
            if hv.sqrt() > VISIBLE_TOL * h_norm * v.sqrt() {
                rate = rate.max(lr);
            }
        }
        (visible_rate(rate), raw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::baird;

    fn settings(iters: u64, method: Method) -> SolveSettings {
        SolveSettings {
            iters,
            method,
            ..SolveSettings::default()
        }
    }

    fn solve(p: &Problem, a: AlgorithmSettings, ab: (f64, f64), s: &SolveSettings) -> PixelResult {
        AlgorithmProblem::new(p, a, 0.0)
            .unwrap()
            .solve(p, ab.0, ab.1, s)
    }

    /// Power and the literal loop agree for every algorithm on Baird, at points that
    /// converge and that diverge.
    #[test]
    fn power_matches_the_literal_loop() {
        let p = baird::problem();
        let algos = [
            AlgorithmSettings::new(Algorithm::TdLambda),
            AlgorithmSettings {
                trace_decay: Some(0.8),
                ..AlgorithmSettings::new(Algorithm::TdLambda)
            },
            AlgorithmSettings {
                trace_decay: Some(0.5),
                ..AlgorithmSettings::new(Algorithm::Etd)
            },
            AlgorithmSettings::new(Algorithm::Tdc),
            AlgorithmSettings::new(Algorithm::Gtd2),
            AlgorithmSettings {
                tau: Some(0.1),
                ..AlgorithmSettings::new(Algorithm::Target)
            },
            AlgorithmSettings {
                target_period: Some(7),
                ..AlgorithmSettings::new(Algorithm::Target)
            },
        ];
        for a in algos {
            for ab in [(0.0, 0.0), (0.5, 0.5), (1.0, 0.0), (-0.5, 1.5)] {
                let pw = solve(&p, a, ab, &settings(3001, Method::Power));
                let it = solve(&p, a, ab, &settings(3001, Method::Iterate));
                assert!(
                    (pw.ln_vbar - it.ln_vbar).abs() < 1e-9 * it.ln_vbar.abs().max(1.0),
                    "{a:?} {ab:?}: power {} iterate {}",
                    pw.ln_vbar,
                    it.ln_vbar
                );
                assert_eq!(pw.rate, it.rate);
            }
        }
    }

    /// λ = 0 is TD(0); τ = 1 and a period of 1 are TD(0): same ln V̄ and rate as the
    /// solver's own TD(0) path (to rounding).
    #[test]
    fn special_cases_are_td0() {
        let p = baird::problem();
        let s = settings(20_000, Method::Power);
        for ab in [(0.0, 0.0), (0.5, 0.5), (1.0, 0.0), (0.2, 0.3)] {
            let td0 = super::super::solve_pixel(&p, ab.0, ab.1, &s);
            for a in [
                AlgorithmSettings::new(Algorithm::TdLambda),
                AlgorithmSettings::new(Algorithm::Td0),
                AlgorithmSettings {
                    tau: Some(1.0),
                    ..AlgorithmSettings::new(Algorithm::Target)
                },
                AlgorithmSettings {
                    target_period: Some(1),
                    ..AlgorithmSettings::new(Algorithm::Target)
                },
            ] {
                let r = solve(&p, a, ab, &s);
                // Rounding of size e^floor in V̄ (the floor's meaning) moves ln V̄ by
                // about e^(floor − ln V̄); beyond that the two must agree.
                let noise = 10.0 * (td0.floor - td0.ln_vbar).exp();
                assert!(
                    (r.ln_vbar - td0.ln_vbar).abs() < 1e-8 * td0.ln_vbar.abs().max(1.0) + noise,
                    "{a:?} {ab:?}: {} vs TD(0) {}",
                    r.ln_vbar,
                    td0.ln_vbar
                );
                assert!(
                    (r.rate - td0.rate).abs() < 1e-12,
                    "{a:?} {ab:?}: rate {} vs {}",
                    r.rate,
                    td0.rate
                );
                assert_eq!(r.verdict, td0.verdict, "{a:?} {ab:?}");
            }
        }
    }

    /// Sutton & Barto's Baird results without recentering: TD(0) and off-policy TD(λ)
    /// diverge, TDC and emphatic TD converge (their Figs. 11.2, 11.5, 11.6).
    #[test]
    fn baird_without_recentering() {
        use super::super::Verdict;
        let p = baird::problem();
        let s = settings(50_000, Method::Power);
        let verdict = |a: AlgorithmSettings| solve(&p, a, (0.0, 0.0), &s).verdict;
        assert_eq!(
            verdict(AlgorithmSettings::new(Algorithm::Td0)),
            Verdict::Diverges
        );
        for l in [0.0, 0.5, 0.9] {
            let a = AlgorithmSettings {
                trace_decay: Some(l),
                ..AlgorithmSettings::new(Algorithm::TdLambda)
            };
            assert_eq!(verdict(a), Verdict::Diverges, "TD({l})");
        }
        assert_eq!(
            verdict(AlgorithmSettings::new(Algorithm::Tdc)),
            Verdict::Converges
        );
        assert_eq!(
            verdict(AlgorithmSettings::new(Algorithm::Etd)),
            Verdict::Converges
        );
    }

    #[test]
    fn settings_refuse_unused_and_out_of_range_parameters() {
        let bad = [
            (
                AlgorithmSettings {
                    tau: Some(0.1),
                    ..AlgorithmSettings::new(Algorithm::Tdc)
                },
                "--tau: used only by --algorithm target, not by --algorithm tdc",
            ),
            (
                AlgorithmSettings {
                    trace_decay: Some(1.5),
                    ..AlgorithmSettings::new(Algorithm::Etd)
                },
                "--trace-decay: value 1.5 is outside [0, 1]",
            ),
            (
                AlgorithmSettings {
                    eta_w: Some(f64::NAN),
                    ..AlgorithmSettings::new(Algorithm::Gtd2)
                },
                "--eta-w: value NaN is invalid",
            ),
            (
                AlgorithmSettings {
                    target_period: Some(0),
                    ..AlgorithmSettings::new(Algorithm::Target)
                },
                "--target-period: value 0 is invalid",
            ),
        ];
        for (a, want) in bad {
            let e = a.validate().unwrap_err();
            assert!(e.starts_with(want), "{e}");
        }
    }

    /// TD(λ) on a problem without transitions is refused, naming the problem.
    #[test]
    fn td_lambda_needs_transitions() {
        let mut p = baird::problem();
        p.transition = None;
        let e = AlgorithmProblem::new(&p, AlgorithmSettings::new(Algorithm::TdLambda), 0.0)
            .unwrap_err();
        assert!(e.starts_with("--algorithm td-lambda needs"), "{e}");
        assert!(e.ends_with("problem baird has none"), "{e}");
    }
}
