//! The fixed-buffer study figure (paper Fig. 5): ln mean |Q| against gradient updates,
//! one line per critic normalization (mean over seeds) with a min–max band.
use std::path::{Path, PathBuf};

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::{draw_err, init_font};
use crate::rl::fixed_buffer::Variant;

const COLOURS: [RGBColor; 3] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
];

type Series = (Variant, Vec<(usize, f64, f64, f64)>);

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    series: &[Series],
    seeds: u64,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(draw_err)?;
    let pts = || series.iter().flat_map(|(_, r)| r.iter());
    let x_max = pts().map(|p| p.0 as f64).fold(1.0, f64::max);
    let lo = pts().map(|p| p.2).fold(f64::INFINITY, f64::min);
    let hi = pts().map(|p| p.3).fold(f64::NEG_INFINITY, f64::max);
    let pad = ((hi - lo) * 0.05).max(0.5);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("gradient updates")
        .y_desc("ln mean |Q|")
        .x_label_formatter(&|x| {
            if x_max >= 1e4 {
                format!("{:.0}k", x / 1e3)
            } else {
                format!("{x:.0}")
            }
        })
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(draw_err)?;
    for (k, (variant, rows)) in series.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let band: Vec<(f64, f64)> = rows
            .iter()
            .map(|p| (p.0 as f64, p.3))
            .chain(rows.iter().rev().map(|p| (p.0 as f64, p.2)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(
                band,
                colour.mix(0.2).filled(),
            )))
            .map_err(draw_err)?;
        chart
            .draw_series(LineSeries::new(
                rows.iter().map(|p| (p.0 as f64, p.1)),
                colour.stroke_width(2),
            ))
            .map_err(draw_err)?
            .label(format!(
                "{} ({seeds} seed{})",
                variant.name(),
                if seeds == 1 { "" } else { "s" }
            ))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(draw_err)?;
    root.present().map_err(draw_err)?;
    Ok(())
}

/// Writes `{stem}.png` and `{stem}.svg` into `out`; returns the paths.
pub fn write_figure(
    out: &Path,
    stem: &str,
    title: &str,
    series: &[Series],
    seeds: u64,
) -> Result<Vec<PathBuf>> {
    init_font();
    let (w, h) = (800u32, 520u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    draw(
        BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area(),
        title,
        series,
        seeds,
    )?;
    let png = out.join(format!("{stem}.png"));
    crate::io::write_atomic(&png, &crate::plot::encode_png(&rgb, w, h)?)?;
    let mut svg = String::new();
    draw(
        SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area(),
        title,
        series,
        seeds,
    )?;
    let svg_path = out.join(format!("{stem}.svg"));
    crate::io::write_atomic(&svg_path, svg.as_bytes())?;
    Ok(vec![png, svg_path])
}
