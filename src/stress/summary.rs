//! Per-point statistics of a sweep, `summary.json`, and the table printed on stdout.
//!
//! For each family and point: how many MDPs converge / diverge / are marginal, the
//! fraction diverging with a 95 % Wilson score interval, and against the baseline
//! (0, 0): how often the point *stabilizes* an MDP that diverges unnormalized (the
//! baseline diverges, the point converges) and how often it *destabilizes* one that
//! converges unnormalized (the baseline converges, the point diverges).
use serde::{Deserialize, Serialize};

use super::{families::Family, sweep::SweepConfig};
use crate::linear::{solve::verdict_of, Verdict};

/// z for a two-sided 95 % interval.
const Z95: f64 = 1.959963984540054;

/// The Wilson score interval for `x` successes in `n` trials (95 %); [0, 1] when n = 0.
pub fn wilson95(x: u64, n: u64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (x, n) = (x as f64, n as f64);
    let p = x / n;
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointStats {
    pub name: String,
    pub alpha: f64,
    pub beta: f64,
    pub converging: u64,
    pub diverging: u64,
    pub marginal: u64,
    pub fraction_diverging: f64,
    /// 95 % Wilson interval of the diverging fraction.
    pub ci95: [f64; 2],
    /// Baseline (0, 0) diverges, this point converges.
    pub stabilizes: u64,
    /// Baseline (0, 0) converges, this point diverges.
    pub destabilizes: u64,
    /// stabilizes / (MDPs diverging at the baseline); null when there are none.
    pub stabilized_fraction: Option<f64>,
    /// destabilizes / (MDPs converging at the baseline); null when there are none.
    pub destabilized_fraction: Option<f64>,
    /// Growth rate per update: min, median, max over the MDPs (null when none).
    pub rate_min: Option<f64>,
    pub rate_median: Option<f64>,
    pub rate_max: Option<f64>,
    /// The distribution of λ* over the MDPs (only with `--lambda-star`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda_star: Option<LambdaStats>,
}

/// λ* of a point over a family's MDPs: how many need no ℓ2 (λ* = 0), some (finite
/// λ* > 0), none suffices (+∞) or are undetermined (NaN: nothing visible moves), and
/// nearest-rank quantiles over the determined ones, +∞ written as null.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LambdaStats {
    pub zero: u64,
    pub positive: u64,
    pub infinite: u64,
    pub undetermined: u64,
    pub q50: Option<f64>,
    pub q90: Option<f64>,
    pub q95: Option<f64>,
    pub q99: Option<f64>,
    pub max: Option<f64>,
}

impl LambdaStats {
    pub fn of(values: impl Iterator<Item = f64>) -> LambdaStats {
        let all: Vec<f64> = values.collect();
        let mut known: Vec<f64> = all.iter().copied().filter(|v| !v.is_nan()).collect();
        known.sort_by(|a, b| a.partial_cmp(b).expect("NaN filtered"));
        let q = |p: f64| -> Option<f64> {
            if known.is_empty() {
                return None;
            }
            let rank = ((p * known.len() as f64).ceil() as usize).clamp(1, known.len());
            Some(known[rank - 1]).filter(|v| v.is_finite())
        };
        LambdaStats {
            zero: known.iter().filter(|v| **v == 0.0).count() as u64,
            positive: known.iter().filter(|v| v.is_finite() && **v > 0.0).count() as u64,
            infinite: known.iter().filter(|v| v.is_infinite()).count() as u64,
            undetermined: (all.len() - known.len()) as u64,
            q50: q(0.5),
            q90: q(0.9),
            q95: q(0.95),
            q99: q(0.99),
            max: q(1.0),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FamilyStats {
    pub family: Family,
    /// The first MDP index covered and one past the last.
    pub index_range: [u64; 2],
    pub mdps: u64,
    pub points: Vec<PointStats>,
    /// MDPs diverging at one or more normalized points (every point but (0, 0)).
    pub counterexamples: u64,
}

/// Statistics of `rates` (row-major MDP × point) of MDPs `lo..lo + rows`.
pub fn family_stats(config: &SweepConfig, family: Family, lo: u64, rates: &[f64]) -> FamilyStats {
    family_stats_with(config, family, lo, rates, None)
}

/// [`family_stats`], with the λ* distribution per point when `lambdas` (the same
/// layout as `rates`) is given.
pub fn family_stats_with(
    config: &SweepConfig,
    family: Family,
    lo: u64,
    rates: &[f64],
    lambdas: Option<&[f64]>,
) -> FamilyStats {
    let np = config.points.len();
    assert_eq!(
        rates.len() % np,
        0,
        "family_stats: rates are not MDPs × points"
    );
    let rows = rates.len() / np;
    let verdict = |r: usize, p: usize| verdict_of(rates[r * np + p], config.marginal_tol);
    let base = config
        .points
        .iter()
        .position(|p| p.is_none())
        .expect("(0, 0) is always a point");
    let base_div = (0..rows)
        .filter(|&r| verdict(r, base) == Verdict::Diverges)
        .count() as u64;
    let base_conv = (0..rows)
        .filter(|&r| verdict(r, base) == Verdict::Converges)
        .count() as u64;
    let points = config
        .points
        .iter()
        .enumerate()
        .map(|(p, point)| {
            let count = |v: Verdict| (0..rows).filter(|&r| verdict(r, p) == v).count() as u64;
            let diverging = count(Verdict::Diverges);
            let stabilizes = (0..rows)
                .filter(|&r| {
                    verdict(r, base) == Verdict::Diverges && verdict(r, p) == Verdict::Converges
                })
                .count() as u64;
            let destabilizes = (0..rows)
                .filter(|&r| {
                    verdict(r, base) == Verdict::Converges && verdict(r, p) == Verdict::Diverges
                })
                .count() as u64;
            let mut col: Vec<f64> = (0..rows)
                .map(|r| rates[r * np + p])
                .filter(|v| !v.is_nan())
                .collect();
            col.sort_by(|a, b| a.partial_cmp(b).expect("NaN filtered"));
            let frac = |x: u64, of: u64| {
                if of == 0 {
                    None
                } else {
                    Some(x as f64 / of as f64)
                }
            };
            PointStats {
                name: point.name.clone(),
                alpha: point.alpha,
                beta: point.beta,
                converging: count(Verdict::Converges),
                diverging,
                marginal: count(Verdict::Marginal),
                fraction_diverging: if rows == 0 {
                    0.0
                } else {
                    diverging as f64 / rows as f64
                },
                ci95: wilson95(diverging, rows as u64),
                stabilizes,
                destabilizes,
                stabilized_fraction: frac(stabilizes, base_div),
                destabilized_fraction: frac(destabilizes, base_conv),
                rate_min: col.first().copied(),
                rate_median: col.get(col.len() / 2).copied(),
                rate_max: col.last().copied(),
                lambda_star: lambdas.map(|l| LambdaStats::of((0..rows).map(|r| l[r * np + p]))),
            }
        })
        .collect();
    let counterexamples = (0..rows)
        .filter(|&r| (0..np).any(|p| p != base && verdict(r, p) == Verdict::Diverges))
        .count() as u64;
    FamilyStats {
        family,
        index_range: [lo, lo + rows as u64],
        mdps: rows as u64,
        points,
        counterexamples,
    }
}

/// Wall-clock facts of a run (the only part of a summary that differs between runs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    pub seconds: f64,
    pub mdps_per_second: f64,
    pub threads: usize,
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// "crossnorm-stress": what wrote this file.
    pub kind: String,
    pub config: SweepConfig,
    /// `I/N` for a shard, null for a whole run or a merge.
    pub shard: Option<String>,
    /// Index range of MDPs this output is responsible for (per family).
    pub index_range: [u64; 2],
    /// MDPs evaluated so far, over all families (less than planned while running or
    /// after an interruption).
    pub mdps_covered: u64,
    pub mdps_planned: u64,
    /// True once every planned MDP is in.
    pub complete: bool,
    pub families: Vec<FamilyStats>,
    /// Counterexample files written under counterexamples/.
    pub counterexamples_saved: u64,
    /// With `--sampled`: per family, the sampled runs against the exact recentering.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sampled: Option<Vec<SampledFamilyStats>>,
    pub timing: Timing,
    pub crossnorm_version: String,
}

/// `--sampled` of one family: per point, how the estimated recentering fares on the MDPs
/// the exact recentering stabilizes (under sampling, on the same minibatches).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampledFamilyStats {
    pub family: Family,
    pub mdps: u64,
    pub points: Vec<SampledPointStats>,
}

/// An MDP "diverges" under sampling when most of its seeds do (θ overflows, or ln V̄
/// grows by more than the threshold within T).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampledPointStats {
    pub name: String,
    pub alpha: f64,
    pub beta: f64,
    /// MDPs whose expected update converges at the point (rate < 0).
    pub expected_converging: u64,
    /// MDPs that most seeds of the exact recentering keep stable.
    pub exact_stable: u64,
    /// Of those, MDPs that most seeds of the estimated recentering break.
    pub broken: u64,
    /// broken / exact_stable, with its 95 % Wilson interval (null when none is stable).
    pub broken_fraction: Option<f64>,
    pub broken_ci95: [f64; 2],
    /// MDPs the exact recentering does not keep stable but the estimate does.
    pub rescued: u64,
    /// Mean over the MDPs of the fraction of seeds diverging, exact and estimated.
    pub mean_exact_divergence: f64,
    pub mean_estimated_divergence: f64,
}

/// [`SampledFamilyStats`] of a family's `rates` (MDP × point) and `sampled` fractions
/// (MDP × point × [exact, estimated]).
pub fn sampled_stats(
    config: &SweepConfig,
    family: Family,
    rates: &[f64],
    sampled: &[f64],
) -> SampledFamilyStats {
    let np = config.points.len();
    let mdps = sampled.len() / (2 * np);
    let points = config
        .points
        .iter()
        .enumerate()
        .map(|(p, pt)| {
            let at = |i: usize, j: usize| sampled[(i * np + p) * 2 + j];
            let (mut exact_stable, mut broken, mut rescued, mut expected) = (0, 0, 0, 0);
            let (mut se, mut sx) = (0.0, 0.0);
            for i in 0..mdps {
                let (e, x) = (at(i, 0), at(i, 1));
                se += e;
                sx += x;
                if rates.get(i * np + p).is_some_and(|r| *r < 0.0) {
                    expected += 1;
                }
                match (e > 0.5, x > 0.5) {
                    (false, true) => {
                        exact_stable += 1;
                        broken += 1;
                    }
                    (false, false) => exact_stable += 1,
                    (true, false) => rescued += 1,
                    (true, true) => {}
                }
            }
            SampledPointStats {
                name: pt.name.clone(),
                alpha: pt.alpha,
                beta: pt.beta,
                expected_converging: expected,
                exact_stable,
                broken,
                broken_fraction: (exact_stable > 0).then(|| broken as f64 / exact_stable as f64),
                broken_ci95: wilson95(broken, exact_stable),
                rescued,
                mean_exact_divergence: if mdps > 0 { se / mdps as f64 } else { 0.0 },
                mean_estimated_divergence: if mdps > 0 { sx / mdps as f64 } else { 0.0 },
            }
        })
        .collect();
    SampledFamilyStats {
        family,
        mdps: mdps as u64,
        points,
    }
}

pub const KIND: &str = "crossnorm-stress";

/// The readable table: one line per family and point.
pub fn table(summary: &Summary) -> String {
    let c = &summary.config;
    let mut s = format!(
        "stress: n = {}, A = {}, k = {} ({:?} features, {}), γ = {}, η = {}, seed {}; {} of {} MDPs{}\n",
        c.mdp.states,
        c.mdp.actions,
        c.mdp.features,
        c.mdp.feature_kind,
        c.mdp.feature_dist.name(),
        c.mdp.gamma,
        c.eta,
        c.seed,
        summary.mdps_covered,
        summary.mdps_planned,
        if summary.complete { "" } else { " (PARTIAL)" }
    );
    s.push_str(&format!(
        "{:<15} {:<12} {:>8} {:>9} {:>9} {:>22} {:>16} {:>16}\n",
        "family",
        "point",
        "mdps",
        "diverge",
        "marginal",
        "diverging [95% CI]",
        "stabilizes",
        "destabilizes"
    ));
    let with_lambda = summary
        .families
        .iter()
        .any(|f| f.points.iter().any(|p| p.lambda_star.is_some()));
    if with_lambda {
        s.pop();
        s.push_str(&format!(" {:>32}\n", "λ* q50 / q90 / q99 (n stable)"));
    }
    for f in &summary.families {
        for p in &f.points {
            let lambda = p.lambda_star.as_ref().map(|l| {
                let v = |x: Option<f64>| x.map_or("∞".to_string(), |v| format!("{v:.2e}"));
                format!(
                    " {:>9} / {:>9} / {:>9} ({})",
                    v(l.q50),
                    v(l.q90),
                    v(l.q99),
                    l.zero
                )
            });
            let pct =
                |x: Option<f64>| x.map_or("—".to_string(), |v| format!("{:.2}%", 100.0 * v));
            s.push_str(&format!(
                "{:<15} {:<12} {:>8} {:>9} {:>9} {:>7.3}% [{:.3}, {:.3}]% {:>7} {:>8} {:>7} {:>8}\n",
                f.family.name(),
                p.name,
                f.mdps,
                p.diverging,
                p.marginal,
                100.0 * p.fraction_diverging,
                100.0 * p.ci95[0],
                100.0 * p.ci95[1],
                p.stabilizes,
                pct(p.stabilized_fraction),
                p.destabilizes,
                pct(p.destabilized_fraction),
            ));
            if let Some(l) = lambda {
                s.pop();
                s.push_str(&l);
                s.push('\n');
            }
        }
        s.push_str(&format!(
            "{:<15} {} MDPs diverge at a normalized point\n",
            f.family.name(),
            f.counterexamples
        ));
    }
    if let (Some(fams), Some(sc)) = (&summary.sampled, &c.sampled) {
        s.push_str(&format!(
            "sampled TD: B = {}, {} seeds, T = {}: {} recentering against the exact mean, on the same minibatches\n",
            sc.batch, sc.seeds, sc.iters, sc.recenter
        ));
        s.push_str(&format!(
            "{:<15} {:<12} {:>8} {:>12} {:>12} {:>24} {:>8}\n",
            "family", "point", "mdps", "expected ok", "exact ok", "broken [95% CI]", "rescued"
        ));
        for f in fams {
            for p in &f.points {
                s.push_str(&format!(
                    "{:<15} {:<12} {:>8} {:>12} {:>12} {:>6} ({:.2} – {:.2}%) {:>8}\n",
                    f.family.name(),
                    p.name,
                    f.mdps,
                    p.expected_converging,
                    p.exact_stable,
                    p.broken,
                    100.0 * p.broken_ci95[0],
                    100.0 * p.broken_ci95[1],
                    p.rescued
                ));
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_contains_estimate_and_shrinks() {
        let a = wilson95(10, 100);
        assert!(a[0] < 0.1 && 0.1 < a[1]);
        let b = wilson95(1000, 10_000);
        assert!(b[1] - b[0] < a[1] - a[0]);
        // Known value: 0 of 10 gives [0, 0.2775].
        let z = wilson95(0, 10);
        assert!(z[0] == 0.0 && (z[1] - 0.2775).abs() < 1e-3, "{z:?}");
    }
}
