//! The (α, β) grid, solved pixel by pixel in parallel with rayon.
//!
//! Pixels are independent and solved with faer at `Par::Seq`, so the result is the
//! same for any thread count: each pixel's value depends only on (problem, α, β).
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::Serialize;

use super::{
    solve::{PixelResult, Prepared, SolveSettings, Verdict},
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
