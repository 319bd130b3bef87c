//! Band charts: one line per series with a shaded band around it, as PNG and SVG. Shared
//! by the learning curves ([`super::curves`]: mean ± half a standard deviation) and the
//! fixed-buffer study ([`super::fixed_buffer`]: mean with a min–max band).
use std::path::{Path, PathBuf};

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::{draw_err, init_font};

/// One series of a band chart.
pub struct Band {
    /// Legend entry.
    pub label: String,
    pub colour: RGBColor,
    /// (x, line, band low, band high), in drawing order.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// What differs between band charts: titles, axes and legend placement.
pub struct BandChart<'a> {
    pub title: &'a str,
    pub title_size: u32,
    pub x_desc: &'a str,
    pub y_desc: &'a str,
    /// Width of the y tick-label area, in pixels.
    pub y_label_area: u32,
    /// The x axis spans `0..x_max`.
    pub x_max: f64,
    pub x_label: &'a dyn Fn(&f64) -> String,
    /// The y tick labels, or plotters' default format.
    pub y_label: Option<&'a dyn Fn(&f64) -> String>,
    /// The y axis spans the bands with a margin of 5 % of their range above and below,
    /// but at least `min_pad`.
    pub min_pad: f64,
    pub legend: SeriesLabelPosition,
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    spec: &BandChart,
    bands: &[Band],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(draw_err)?;
    let pts = || bands.iter().flat_map(|b| b.points.iter());
    let lo = pts().map(|p| p.2).fold(f64::INFINITY, f64::min);
    let hi = pts().map(|p| p.3).fold(f64::NEG_INFINITY, f64::max);
    let pad = ((hi - lo) * 0.05).max(spec.min_pad);
    let mut chart = ChartBuilder::on(&root)
        .caption(spec.title, ("sans-serif", spec.title_size))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(spec.y_label_area)
        .build_cartesian_2d(0.0..spec.x_max, (lo - pad)..(hi + pad))
        .map_err(draw_err)?;
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(spec.x_desc)
        .y_desc(spec.y_desc)
        .x_label_formatter(spec.x_label)
        .label_style(("sans-serif", 13));
    if let Some(y_label) = spec.y_label {
        mesh.y_label_formatter(y_label);
    }
    mesh.draw().map_err(draw_err)?;
    for band in bands {
        let colour = band.colour;
        let rows = &band.points;
        let outline: Vec<(f64, f64)> = rows
            .iter()
            .map(|p| (p.0, p.3))
            .chain(rows.iter().rev().map(|p| (p.0, p.2)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(
                outline,
                colour.mix(0.2).filled(),
            )))
            .map_err(draw_err)?;
        chart
            .draw_series(LineSeries::new(
                rows.iter().map(|p| (p.0, p.1)),
                colour.stroke_width(2),
            ))
            .map_err(draw_err)?
            .label(band.label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(spec.legend.clone())
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(draw_err)?;
    root.present().map_err(draw_err)?;
    Ok(())
}

/// Draws the chart at `size` pixels and writes `{stem}.png` and `{stem}.svg` into `out`;
/// returns the two paths.
pub fn write_band_chart(
    out: &Path,
    stem: &str,
    size: (u32, u32),
    spec: &BandChart,
    bands: &[Band],
) -> Result<[PathBuf; 2]> {
    init_font();
    let (w, h) = size;
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    draw(
        BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area(),
        spec,
        bands,
    )?;
    let png = out.join(format!("{stem}.png"));
    crate::io::write_atomic(&png, &super::encode_png(&rgb, w, h)?)?;
    let mut svg = String::new();
    draw(
        SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area(),
        spec,
        bands,
    )?;
    let svg_path = out.join(format!("{stem}.svg"));
    crate::io::write_atomic(&svg_path, svg.as_bytes())?;
    Ok([png, svg_path])
}
