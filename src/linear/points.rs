//! The recentering points (α, β) the paper names, defined once for every command that
//! reports them (phase-diagram's summary, stress sweeps, figure markers).
//!
//! m = α μ + β μ' recenters features by a mix of the current (μ) and next-state (μ')
//! feature means: (0, 0) is no normalization, (½, ½) CrossNorm, (0.99, 0.01) the
//! CrossRenorm setting of the paper's experiments, (1, 0) and (0, 1) recentering by
//! one of the two means alone.

/// A named recentering point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NamedPoint {
    /// The name summaries use: the paper's name where it has one, `α:β` otherwise.
    pub name: &'static str,
    pub alpha: f64,
    pub beta: f64,
}

impl NamedPoint {
    const fn new(name: &'static str, alpha: f64, beta: f64) -> NamedPoint {
        NamedPoint { name, alpha, beta }
    }
}

/// (0, 0): no normalization, the baseline every other point is compared with.
pub const NONE: NamedPoint = NamedPoint::new("none", 0.0, 0.0);
/// (½, ½): CrossNorm.
pub const CROSSNORM: NamedPoint = NamedPoint::new("crossnorm", 0.5, 0.5);
/// (0.99, 0.01): CrossRenorm's recentering.
pub const CROSSRENORM: NamedPoint = NamedPoint::new("crossrenorm", 0.99, 0.01);
/// (1, 0): the current-state mean alone (batch normalization's recentering).
pub const CURRENT_MEAN: NamedPoint = NamedPoint::new("1:0", 1.0, 0.0);
/// (0, 1): the next-state mean alone.
pub const NEXT_MEAN: NamedPoint = NamedPoint::new("0:1", 0.0, 1.0);

/// Every named point, in the order summaries list them.
pub const PAPER_POINTS: [NamedPoint; 5] = [NONE, CROSSNORM, CROSSRENORM, CURRENT_MEAN, NEXT_MEAN];

/// The name of (α, β): a named point's name, `α:β` otherwise.
pub fn point_name(alpha: f64, beta: f64) -> String {
    PAPER_POINTS
        .iter()
        .find(|p| p.alpha == alpha && p.beta == beta)
        .map_or_else(|| format!("{alpha}:{beta}"), |p| p.name.to_string())
}

/// The named points as a `--points` list: `0:0,0.5:0.5,0.99:0.01,1:0,0:1`.
pub fn points_arg() -> String {
    PAPER_POINTS
        .iter()
        .map(|p| format!("{}:{}", p.alpha, p.beta))
        .collect::<Vec<_>>()
        .join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_list() {
        assert_eq!(points_arg(), "0:0,0.5:0.5,0.99:0.01,1:0,0:1");
        // Points without a paper name are named as they are written.
        for p in [CURRENT_MEAN, NEXT_MEAN] {
            assert_eq!(p.name, format!("{}:{}", p.alpha, p.beta));
        }
        assert_eq!(point_name(0.5, 0.5), "crossnorm");
        assert_eq!(point_name(0.25, -1.5), "0.25:-1.5");
    }
}
