//! Opt-in timing of a full-form pixel's phases (`crossnorm bench lowrank --phases`): where
//! the time of the spectral path goes, and how often each fallback is taken.
//!
//! Off by default: then each timed phase costs one relaxed atomic load. When on, every
//! phase adds its wall time and one call to process-wide totals (summed over threads),
//! and the counters count events. Timing never changes a result.
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

/// A timed part of one pixel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Building K = Â and H = Φₑ − 1mᵀ (`System::new`).
    System,
    /// Roots at a lattice anchor, from cold starts (once per anchor).
    Anchor,
    /// The pixel's roots: Ehrlich–Aberth from the anchor's roots.
    Roots,
    /// Weierstrass discs and their components.
    Certificate,
    /// Eigenvectors and θ_T in closed form (with the span and cancellation checks).
    Expansion,
    /// ln V̄ from θ_T.
    Value,
    /// θ_T by the dense power (where the expansion was refused, or off the path).
    Power,
    /// The evaluation Gram matrix and its Cholesky bound (`visibility`).
    Visibility,
    /// The rates from the certified spectrum (candidates' eigenvectors included).
    SpectrumRates,
    /// The low-rank path's leading roots and contour (where the spectrum did not decide).
    LeadingRates,
    /// Dense eigenvalues (and eigenvectors) of K: the full path's rates.
    FullRates,
}

/// A counted event.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Count {
    /// Aberth updates of one root (warm pixel solves and anchors alike).
    RootUpdates,
    /// Expansions refused by the T = 0 span check.
    SpanRefused,
    /// Expansions refused because two roots were closer than the cluster gap.
    ClusterRefused,
    /// Expansions refused by the cancellation × condition number check.
    CancelRefused,
    /// Candidates' eigenvectors formed for the visibility test.
    CandidatesTried,
    /// Pixels whose evaluation Gram matrix showed every direction (no eigenvectors needed).
    EigenvaluesSuffice,
}

const PHASES: [(Phase, &str); 11] = [
    (Phase::System, "K and H"),
    (Phase::Anchor, "anchor roots (cold)"),
    (Phase::Roots, "roots (warm Aberth)"),
    (Phase::Certificate, "certificate"),
    (Phase::Expansion, "expansion (θ_T)"),
    (Phase::Value, "ln V̄"),
    (Phase::Power, "dense power"),
    (Phase::Visibility, "visibility (Gram, Cholesky)"),
    (Phase::SpectrumRates, "rates from the spectrum"),
    (Phase::LeadingRates, "low-rank rates"),
    (Phase::FullRates, "dense-eigenvalue rates"),
];
const COUNTS: [(Count, &str); 6] = [
    (Count::RootUpdates, "root updates"),
    (Count::SpanRefused, "expansions refused by the span check"),
    (
        Count::ClusterRefused,
        "expansions refused for a root cluster",
    ),
    (Count::CancelRefused, "expansions refused for cancellation"),
    (Count::CandidatesTried, "candidate eigenvectors tried"),
    (
        Count::EigenvaluesSuffice,
        "pixels where eigenvalues sufficed",
    ),
];

static ON: AtomicBool = AtomicBool::new(false);
static NANOS: [AtomicU64; PHASES.len()] = [const { AtomicU64::new(0) }; PHASES.len()];
static CALLS: [AtomicU64; PHASES.len()] = [const { AtomicU64::new(0) }; PHASES.len()];
static EVENTS: [AtomicU64; COUNTS.len()] = [const { AtomicU64::new(0) }; COUNTS.len()];

/// Zero the totals and switch timing on or off.
pub fn enable(on: bool) {
    NANOS
        .iter()
        .chain(&CALLS)
        .chain(&EVENTS)
        .for_each(|a| a.store(0, Ordering::Relaxed));
    ON.store(on, Ordering::Relaxed);
}

/// Run `f`, adding its time to `phase` when timing is on.
#[inline(always)]
pub(crate) fn time<R>(phase: Phase, f: impl FnOnce() -> R) -> R {
    if !ON.load(Ordering::Relaxed) {
        return f();
    }
    let t = Some(Instant::now());
    let out = f();
    add(phase, t);
    out
}

/// The start of a phase whose code is too long for a closure ([`add`] ends it), or
/// None when timing is off.
#[inline(always)]
pub(crate) fn start() -> Option<Instant> {
    ON.load(Ordering::Relaxed).then(Instant::now)
}

/// End a phase begun by [`start`].
#[inline(always)]
pub(crate) fn add(phase: Phase, started: Option<Instant>) {
    if let Some(t) = started {
        let i = phase as usize;
        NANOS[i].fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
        CALLS[i].fetch_add(1, Ordering::Relaxed);
    }
}

/// Add `n` to the counter when timing is on.
#[inline(always)]
pub(crate) fn count(c: Count, n: u64) {
    if ON.load(Ordering::Relaxed) {
        EVENTS[c as usize].fetch_add(n, Ordering::Relaxed);
    }
}

/// One phase's totals since [`enable`].
#[derive(Clone, Debug)]
pub struct PhaseTotal {
    pub phase: Phase,
    pub name: &'static str,
    pub calls: u64,
    pub seconds: f64,
}

/// Every phase's totals and every counter since [`enable`], in a fixed order.
pub fn totals() -> (Vec<PhaseTotal>, Vec<(Count, &'static str, u64)>) {
    let phases = PHASES
        .iter()
        .enumerate()
        .map(|(i, &(phase, name))| PhaseTotal {
            phase,
            name,
            calls: CALLS[i].load(Ordering::Relaxed),
            seconds: NANOS[i].load(Ordering::Relaxed) as f64 * 1e-9,
        })
        .collect();
    let counts = COUNTS
        .iter()
        .enumerate()
        .map(|(i, &(c, name))| (c, name, EVENTS[i].load(Ordering::Relaxed)))
        .collect();
    (phases, counts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_follow_the_enums() {
        for (i, &(p, _)) in PHASES.iter().enumerate() {
            assert_eq!(p as usize, i);
        }
        for (i, &(c, _)) in COUNTS.iter().enumerate() {
            assert_eq!(c as usize, i);
        }
    }
}
