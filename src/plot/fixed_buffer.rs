//! The fixed-buffer study figure (paper Fig. 5): ln mean |Q| against gradient updates,
//! one line per critic normalization (mean over seeds) with a min–max band.
use std::path::{Path, PathBuf};

use anyhow::Result;
use plotters::chart::SeriesLabelPosition;
use plotters::style::RGBColor;

use super::bands::{write_band_chart, Band, BandChart};
use crate::rl::fixed_buffer::Variant;

const COLOURS: [RGBColor; 3] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
];

type Series = (Variant, Vec<(usize, f64, f64, f64)>);

/// Writes `{stem}.png` and `{stem}.svg` into `out`; returns the paths.
pub fn write_figure(
    out: &Path,
    stem: &str,
    title: &str,
    series: &[Series],
    seeds: u64,
) -> Result<Vec<PathBuf>> {
    let x_max = series
        .iter()
        .flat_map(|(_, r)| r.iter())
        .map(|p| p.0 as f64)
        .fold(1.0, f64::max);
    let x_label = |x: &f64| {
        if x_max >= 1e4 {
            format!("{:.0}k", x / 1e3)
        } else {
            format!("{x:.0}")
        }
    };
    let spec = BandChart {
        title,
        title_size: 18,
        x_desc: "gradient updates",
        y_desc: "ln mean |Q|",
        y_label_area: 60,
        x_max,
        x_label: &x_label,
        y_label: None,
        min_pad: 0.5,
        legend: SeriesLabelPosition::UpperLeft,
    };
    let bands: Vec<Band> = series
        .iter()
        .enumerate()
        .map(|(k, (variant, rows))| Band {
            label: format!(
                "{} ({seeds} seed{})",
                variant.name(),
                if seeds == 1 { "" } else { "s" }
            ),
            colour: COLOURS[k % COLOURS.len()],
            points: rows
                .iter()
                .map(|&(x, mean, min, max)| (x as f64, mean, min, max))
                .collect(),
        })
        .collect();
    Ok(write_band_chart(out, stem, (800, 520), &spec, &bands)?.to_vec())
}
