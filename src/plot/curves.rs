//! Learning curves as in the paper's Figures 1–4: runs grouped by (preset, env); per
//! group the mean evaluation return across seeds with a band of ± half a standard
//! deviation, both smoothed by a uniform moving average; one figure per env.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::chart::SeriesLabelPosition;

use super::bands::{write_band_chart, Band, BandChart};
use super::PALETTE;

/// One run directory's evaluations.
#[derive(Clone, Debug)]
pub struct Run {
    pub dir: PathBuf,
    pub preset: String,
    pub env: String,
    pub seed: u64,
    /// (step, mean return).
    pub evals: Vec<(usize, f64)>,
}

/// Reads `config.json` and `evaluations.csv` of a run directory (the latter with
/// [`crate::rl::evaluations::read`], which checks it).
pub fn read_run(dir: &Path) -> Result<Run> {
    let cfg_path = dir.join("config.json");
    let text = std::fs::read_to_string(&cfg_path).with_context(|| {
        format!(
            "{}: cannot read (is it a run directory?)",
            cfg_path.display()
        )
    })?;
    let cfg: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", cfg_path.display()))?;
    let field = |v: &serde_json::Value, name: &str| {
        v.as_str()
            .map(str::to_owned)
            .with_context(|| format!("{}: missing `{name}`", cfg_path.display()))
    };
    let preset = field(&cfg["config"]["preset"], "config.preset")?;
    let env = field(&cfg["env"], "env")?;
    let seed = cfg["seed"]
        .as_u64()
        .with_context(|| format!("{}: missing `seed`", cfg_path.display()))?;
    // The one reader of evaluations.csv: columns by name, finite returns, increasing
    // steps from 0.
    let evals = crate::rl::evaluations::read(&dir.join(crate::rl::evaluations::FILE))?;
    Ok(Run {
        dir: dir.to_path_buf(),
        preset,
        env,
        seed,
        evals,
    })
}

/// A (preset, env) group: steps, mean and std across seeds at each step.
#[derive(Clone, Debug)]
pub struct Curve {
    pub preset: String,
    pub seeds: usize,
    pub steps: Vec<f64>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

/// Uniform moving average over a centred window of `window` points (shrunk at the ends).
pub fn smooth(v: &[f64], window: usize) -> Vec<f64> {
    let h = window / 2;
    (0..v.len())
        .map(|i| {
            let (lo, hi) = (i.saturating_sub(h), (i + h + 1).min(v.len()));
            v[lo..hi].iter().sum::<f64>() / (hi - lo) as f64
        })
        .collect()
}

/// Groups runs by env, then preset; curves are cut to the steps every seed reached.
pub fn curves(runs: &[Run], window: usize) -> BTreeMap<String, Vec<Curve>> {
    let mut groups: BTreeMap<(String, String), Vec<&Run>> = BTreeMap::new();
    for r in runs {
        groups
            .entry((r.env.clone(), r.preset.clone()))
            .or_default()
            .push(r);
    }
    let mut out: BTreeMap<String, Vec<Curve>> = BTreeMap::new();
    for ((env, preset), rs) in groups {
        let len = rs.iter().map(|r| r.evals.len()).min().unwrap_or(0);
        let steps: Vec<f64> = rs[0].evals[..len].iter().map(|e| e.0 as f64).collect();
        let (mut mean, mut std) = (Vec::with_capacity(len), Vec::with_capacity(len));
        for i in 0..len {
            let v: Vec<f64> = rs.iter().map(|r| r.evals[i].1).collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            mean.push(m);
            std.push((v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt());
        }
        out.entry(env).or_default().push(Curve {
            preset,
            seeds: rs.len(),
            steps,
            mean: smooth(&mean, window),
            std: smooth(&std, window),
        });
    }
    out
}

/// A step-axis tick label: "0.4M" when the axis reaches a million steps, "40k" from
/// ten thousand, the plain count below; 0 as "0".
pub fn x_tick(x: f64, x_max: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x_max >= 1e6 {
        format!("{:.1}M", x / 1e6)
    } else if x_max >= 1e4 {
        format!("{:.0}k", x / 1e3)
    } else {
        format!("{x:.0}")
    }
}

/// Writes `curves-{env}.png` and `.svg` into `out` for every env; returns the paths.
pub fn write_curves(out: &Path, runs: &[Run], window: usize) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for (env, cs) in curves(runs, window) {
        let stem = format!(
            "curves-{}",
            env.replace(|c: char| !c.is_ascii_alphanumeric() && c != '-', "_")
        );
        let x_max = cs
            .iter()
            .flat_map(|c| c.steps.last())
            .fold(1.0f64, |a, &b| a.max(b));
        // Millions for the paper's 1M-step runs, thousands for the reduced ones (at 10⁵
        // steps "{:.1}M" printed 0.0M and 0.1M for every tick).
        let x_label = |x: &f64| x_tick(*x, x_max);
        let bands: Vec<Band> = cs
            .iter()
            .enumerate()
            .map(|(k, c)| Band {
                label: format!(
                    "{} ({} seed{})",
                    c.preset,
                    c.seeds,
                    if c.seeds == 1 { "" } else { "s" }
                ),
                colour: PALETTE[k % PALETTE.len()],
                points: c
                    .steps
                    .iter()
                    .zip(c.mean.iter().zip(&c.std))
                    .map(|(&x, (m, s))| (x, *m, m - 0.5 * s, m + 0.5 * s))
                    .collect(),
            })
            .collect();
        // Returns in whole numbers ("1600", not "1600.0") once the bands span more than
        // ten: the ticks are then at least one apart.
        let (lo, hi) = bands
            .iter()
            .flat_map(|b| &b.points)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p.2), b.max(p.3))
            });
        let y_label = |y: &f64| y_tick(*y, hi - lo);
        let spec = BandChart {
            title: &env,
            title_size: 20,
            x_desc: "environment steps",
            y_desc: "average return",
            y_label_area: 64,
            x_max,
            x_label: &x_label,
            y_label: Some(&y_label),
            min_pad: 1.0,
            legend: SeriesLabelPosition::LowerRight,
        };
        written.extend(write_band_chart(out, &stem, (800, 560), &spec, &bands)?);
    }
    Ok(written)
}

/// A return tick on an axis spanning `span`: whole numbers above a span of ten.
fn y_tick(y: f64, span: f64) -> String {
    if span > 10.0 {
        format!("{y:.0}")
    } else {
        format!("{y:.1}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn return_ticks_are_whole_on_wide_axes() {
        assert_eq!(y_tick(1600.0, 1800.0), "1600");
        assert_eq!(y_tick(-2.0, 700.0), "-2");
        assert_eq!(y_tick(2.5, 6.0), "2.5");
    }

    #[test]
    fn step_ticks_are_millions_thousands_or_counts() {
        assert_eq!(x_tick(400_000.0, 1e6), "0.4M");
        assert_eq!(x_tick(40_000.0, 1e5), "40k");
        assert_eq!(x_tick(0.0, 1e5), "0");
        assert_eq!(x_tick(2_500.0, 5e3), "2500");
    }

    #[test]
    fn smoothing_is_a_centred_uniform_average() {
        assert_eq!(smooth(&[0.0, 3.0, 6.0, 9.0], 3), [1.5, 3.0, 6.0, 7.5]);
        assert_eq!(smooth(&[1.0, 2.0], 1), [1.0, 2.0]);
    }

    #[test]
    fn groups_by_preset_and_env_with_mean_and_std_across_seeds() {
        let run = |preset: &str, seed, v: &[f64]| Run {
            dir: PathBuf::new(),
            preset: preset.into(),
            env: "E".into(),
            seed,
            evals: v.iter().enumerate().map(|(i, &x)| (i * 10, x)).collect(),
        };
        let runs = [
            run("a", 0, &[0.0, 2.0, 4.0]),
            run("a", 1, &[2.0, 4.0]),
            run("b", 0, &[1.0]),
        ];
        let c = curves(&runs, 1);
        let e = &c["E"];
        assert_eq!(e.len(), 2);
        assert_eq!(e[0].preset, "a");
        assert_eq!(e[0].steps, [0.0, 10.0]);
        assert_eq!(e[0].mean, [1.0, 3.0]);
        assert_eq!(e[0].std, [1.0, 1.0]);
    }
}
