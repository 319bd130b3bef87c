//! The (α, β) grid, solved pixel by pixel in parallel with rayon.
//!
//! Pixels are independent and solved with faer at `Par::Seq`, so the result is the
//! same for any thread count: each pixel's value depends only on (problem, α, β).
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::Serialize;

use super::{
    solve::{algorithm::Param, PixelResult, Prepared, SolveSettings, Verdict},
    Problem,
};

/// An inclusive, evenly spaced range `LO:HI:COUNT`, like `numpy.linspace`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub count: usize,
}

impl Axis {
    /// Parse `LO:HI:COUNT`; `name` (e.g. "--alpha") goes into the error.
    pub fn parse(name: &str, s: &str) -> Result<Axis, String> {
        let parts: Vec<&str> = s.split(':').collect();
        let bad = |why: &str| {
            format!(
                "{name} {s:?}: {why}, expected LO:HI:COUNT with LO < HI and COUNT ≥ 2 (or LO:LO:1)"
            )
        };
        if parts.len() != 3 {
            return Err(bad("not three fields"));
        }
        let lo: f64 = parts[0]
            .trim()
            .parse()
            .map_err(|_| bad("LO is not a number"))?;
        let hi: f64 = parts[1]
            .trim()
            .parse()
            .map_err(|_| bad("HI is not a number"))?;
        let count: usize = parts[2]
            .trim()
            .parse()
            .map_err(|_| bad("COUNT is not a positive integer"))?;
        if !lo.is_finite() || !hi.is_finite() {
            return Err(bad("bounds are not finite"));
        }
        if count == 0 {
            return Err(bad("the range is empty"));
        }
        if count > crate::limits::MAX_AXIS_POINTS {
            return Err(format!(
                "{name} {s:?}: COUNT {count} exceeds the limit of {} points per axis (docs/cli.md, Limits)",
                crate::limits::MAX_AXIS_POINTS
            ));
        }
        if count == 1 && lo != hi {
            return Err(bad("COUNT 1 needs LO = HI"));
        }
        if count > 1 && lo >= hi {
            return Err(bad("the range is empty or reversed"));
        }
        Ok(Axis { lo, hi, count })
    }

    pub fn values(&self) -> Vec<f64> {
        if self.count == 1 {
            return vec![self.lo];
        }
        let step = (self.hi - self.lo) / (self.count - 1) as f64;
        (0..self.count)
            .map(|i| {
                if i + 1 == self.count {
                    self.hi
                } else {
                    self.lo + step * i as f64
                }
            })
            .collect()
    }
}

/// The axes of a grid over two parameters other than (α, β) (`phase-diagram --tau
/// log:… --eta log:…`): x the columns, y the rows, each with its values and whether it
/// was given on a log scale (the heatmap then draws log₁₀ of the values).
#[derive(Clone, Debug, PartialEq)]
pub struct ParamAxes {
    pub x: Param,
    pub x_values: Vec<f64>,
    pub x_log: bool,
    pub y: Param,
    pub y_values: Vec<f64>,
    pub y_log: bool,
}

impl ParamAxes {
    /// Whether `p` is one of the two axes.
    pub fn has(&self, p: Param) -> bool {
        self.x == p || self.y == p
    }

    /// summary.json's `axes`: `[{name, values, log}, {…}]`, columns first.
    pub fn summary(&self) -> serde_json::Value {
        serde_json::json!([
            {"name": self.x.name(), "values": self.x_values, "log": self.x_log},
            {"name": self.y.name(), "values": self.y_values, "log": self.y_log},
        ])
    }

    /// The axes a summary.json's `axes` records (None where it is absent); the error
    /// names the field.
    pub fn from_summary(v: Option<&serde_json::Value>) -> Result<Option<ParamAxes>, String> {
        let Some(v) = v.filter(|v| !v.is_null()) else {
            return Ok(None);
        };
        let one = |i: usize| -> Result<(Param, Vec<f64>, bool), String> {
            let a = &v[i];
            let name = a["name"].as_str().unwrap_or_default();
            let p = Param::ALL
                .into_iter()
                .find(|p| p.name() == name)
                .ok_or_else(|| {
                    format!(
                        "field `axes[{i}].name` is {}, expected a parameter name",
                        a["name"]
                    )
                })?;
            let values: Vec<f64> = a["values"]
                .as_array()
                .map(|xs| xs.iter().filter_map(|x| x.as_f64()).collect())
                .unwrap_or_default();
            if values.is_empty() {
                return Err(format!(
                    "field `axes[{i}].values` is {}, expected a list of numbers",
                    a["values"]
                ));
            }
            Ok((p, values, a["log"].as_bool().unwrap_or(false)))
        };
        let ((x, x_values, x_log), (y, y_values, y_log)) = (one(0)?, one(1)?);
        Ok(Some(ParamAxes {
            x,
            x_values,
            x_log,
            y,
            y_values,
            y_log,
        }))
    }

    /// (x, y) as the heatmap draws them: log₁₀ of a log axis.
    pub fn plotted(&self, x: &[f64], y: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let f = |v: &[f64], log: bool| -> Vec<f64> {
            v.iter().map(|x| if log { x.log10() } else { *x }).collect()
        };
        (f(x, self.x_log), f(y, self.y_log))
    }

    /// The heatmap's axis labels.
    pub fn labels(&self) -> (String, String) {
        let l = |p: Param, log: bool| {
            if log {
                format!("log₁₀ {}", p.label())
            } else {
                p.label().to_string()
            }
        };
        (l(self.x, self.x_log), l(self.y, self.y_log))
    }
}

/// `LO:HI:COUNT` (as [`Axis`]) or `log:LO:HI:COUNT` (COUNT values evenly spaced in
/// log₁₀, 0 < LO < HI): the values and whether the range is logarithmic. `name` (the
/// flag) goes into the error.
pub fn parse_range(name: &str, s: &str) -> Result<(Vec<f64>, bool), String> {
    match s.strip_prefix("log:") {
        None => Ok((Axis::parse(name, s)?.values(), false)),
        Some(rest) => {
            let a =
                Axis::parse(name, rest).map_err(|e| e.replace("LO:HI:COUNT", "log:LO:HI:COUNT"))?;
            if !(a.lo > 0.0) {
                return Err(format!(
                    "{name} {s:?}: LO {} is not positive, expected log:LO:HI:COUNT with 0 < LO < HI",
                    a.lo
                ));
            }
            let (l0, l1) = (a.lo.log10(), a.hi.log10());
            let values = (0..a.count)
                .map(|i| {
                    if i == 0 {
                        a.lo
                    } else if i + 1 == a.count {
                        a.hi
                    } else {
                        10f64.powf(l0 + (l1 - l0) * i as f64 / (a.count - 1) as f64)
                    }
                })
                .collect();
            Ok((values, true))
        }
    }
}

/// A grid of pixels: rows β ascending, columns α ascending.
#[derive(Clone, Debug)]
pub struct Grid {
    pub alpha: Vec<f64>,
    pub beta: Vec<f64>,
}

/// Per-pixel results in row-major order (β rows, α columns).
#[derive(Clone, Debug)]
pub struct GridResult {
    pub alpha: Vec<f64>,
    pub beta: Vec<f64>,
    pub pixels: Vec<PixelResult>,
    /// Features dropped as inert before solving ([`Problem::inert_features`]).
    pub inert_features: usize,
}

impl GridResult {
    pub fn ln_vbar(&self) -> Vec<f64> {
        self.pixels.iter().map(|p| p.ln_vbar).collect()
    }
    pub fn rate(&self) -> Vec<f64> {
        self.pixels.iter().map(|p| p.rate).collect()
    }
    pub fn count(&self, v: Verdict) -> usize {
        self.pixels.iter().filter(|p| p.verdict == v).count()
    }
    /// The floor of the grid: the largest per-pixel floor among pixels that do not
    /// diverge (a diverging pixel's floor rides ε below its own growing ln V̄ and says
    /// nothing about where decaying values turn into noise). Below it no decaying
    /// pixel's ln V̄ is trusted. Falls back to the smallest floor if every pixel diverges.
    pub fn floor(&self) -> f64 {
        let finite = || self.pixels.iter().filter(|p| p.floor.is_finite());
        let settled = finite()
            .filter(|p| p.verdict != Verdict::Diverges)
            .map(|p| p.floor);
        let f = settled.fold(f64::NEG_INFINITY, f64::max);
        if f.is_finite() {
            f
        } else {
            finite().map(|p| p.floor).fold(f64::INFINITY, f64::min)
        }
    }
    pub fn below_floor(&self) -> usize {
        self.pixels.iter().filter(|p| p.ln_vbar < p.floor).count()
    }
    pub fn at(&self, ia: usize, ib: usize) -> &PixelResult {
        &self.pixels[ib * self.alpha.len() + ia]
    }
}

impl Grid {
    pub fn new(alpha: &Axis, beta: &Axis) -> Grid {
        Grid {
            alpha: alpha.values(),
            beta: beta.values(),
        }
    }

    pub fn len(&self) -> usize {
        self.alpha.len() * self.beta.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Solve every pixel; `progress(done)` is called as pixels finish (from any thread).
    pub fn solve(
        &self,
        problem: &Problem,
        settings: &SolveSettings,
        progress: &(dyn Fn(usize) + Sync),
    ) -> GridResult {
        self.solve_prepared(&Prepared::new(problem), settings, progress)
    }

    /// [`Grid::solve`] for a problem already prepared (so a caller that also solves
    /// single pixels prepares it once).
    pub fn solve_prepared(
        &self,
        prepared: &Prepared,
        settings: &SolveSettings,
        progress: &(dyn Fn(usize) + Sync),
    ) -> GridResult {
        let na = self.alpha.len();
        let done = AtomicUsize::new(0);
        // Work items of 128 pixels (eight SIMD batches of `lanes`): each pixel's result
        // depends only on (problem, α, β), never on the batch or thread it lands in.
        const CHUNK: usize = 8 * crate::linear::solve::BATCH;
        let total = self.len();
        let chunks: Vec<Vec<PixelResult>> = (0..total.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let pts: Vec<(f64, f64)> = (c * CHUNK..((c + 1) * CHUNK).min(total))
                    .map(|idx| (self.alpha[idx % na], self.beta[idx / na]))
                    .collect();
                let r = prepared.solve_many(&pts, settings);
                let before = done.fetch_add(pts.len(), Ordering::Relaxed);
                let d = before + pts.len();
                if d / 64 != before / 64 || d == total {
                    progress(d);
                }
                r
            })
            .collect();
        let pixels = chunks.into_iter().flatten().collect();
        GridResult {
            alpha: self.alpha.clone(),
            beta: self.beta.clone(),
            pixels,
            inert_features: prepared.dropped(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_parse_and_values() {
        let a = Axis::parse("--alpha", "-1:2:4").unwrap();
        assert_eq!(a.values(), vec![-1.0, 0.0, 1.0, 2.0]);
        assert_eq!(
            Axis::parse("--alpha", "0.5:0.5:1").unwrap().values(),
            vec![0.5]
        );
        for bad in [
            "1:0:5", "0:1:0", "0:1", "a:1:3", "0:1:-2", "0:0:3", "0:inf:3",
        ] {
            let e = Axis::parse("--alpha", bad).unwrap_err();
            assert!(e.contains("--alpha") && e.contains(bad), "{e}");
        }
    }
}
