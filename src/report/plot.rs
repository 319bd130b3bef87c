//! The interval plot of a report (rliable's style): one panel per env, and one for the
//! normalized aggregate when there is a reference; per preset the IQM of the final
//! return as a dot on its bootstrap interval.
use std::path::{Path, PathBuf};

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::Report;
use crate::plot::{draw_err, init_font, PALETTE};

/// One panel: a title and (preset, iqm, low, high) rows, top to bottom.
struct Panel {
    title: String,
    x_desc: &'static str,
    rows: Vec<(String, f64, f64, f64)>,
}

fn panels(report: &Report) -> Vec<Panel> {
    let mut envs: Vec<&str> = report.rows.iter().map(|r| r.env.as_str()).collect();
    envs.dedup();
    let mut out: Vec<Panel> = envs
        .iter()
        .map(|env| Panel {
            title: (*env).to_owned(),
            x_desc: "IQM final return",
            rows: report
                .rows
                .iter()
                .filter(|r| r.env == *env && r.metric == "final")
                .map(|r| (r.preset.clone(), r.iqm, r.iqm_low, r.iqm_high))
                .collect(),
        })
        .collect();
    if let Some(reference) = &report.options.reference {
        out.push(Panel {
            title: format!("all envs / {reference}"),
            x_desc: "IQM normalized final return",
            rows: report
                .normalized
                .iter()
                .filter(|n| n.metric == "final")
                .map(|n| (n.preset.clone(), n.iqm, n.iqm_low, n.iqm_high))
                .collect(),
        });
    }
    out
}

/// Colour of a preset: by its position among every preset of the report, so that a
/// preset has one colour in every panel.
fn colour(names: &[String], preset: &str) -> RGBColor {
    let i = names.iter().position(|n| n == preset).unwrap_or(0);
    PALETTE[i % PALETTE.len()]
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, report: &Report) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(draw_err)?;
    let panels = panels(report);
    let mut names: Vec<String> = Vec::new();
    for p in &panels {
        for r in &p.rows {
            if !names.contains(&r.0) {
                names.push(r.0.clone());
            }
        }
    }
    let areas = root.split_evenly((1, panels.len().max(1)));
    for (k, (panel, area)) in panels.iter().zip(areas).enumerate() {
        let n = panel.rows.len();
        let lo = panel.rows.iter().map(|r| r.2).fold(f64::INFINITY, f64::min);
        let hi = panel
            .rows
            .iter()
            .map(|r| r.3)
            .fold(f64::NEG_INFINITY, f64::max);
        let pad = ((hi - lo) * 0.08).max(1e-6 * hi.abs().max(1.0));
        let labels: Vec<String> = panel.rows.iter().map(|r| r.0.clone()).collect();
        let mut chart = ChartBuilder::on(&area)
            .caption(&panel.title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(40)
            // Preset names only on the first panel; the rows line up across panels
            // when every env has the same presets.
            .y_label_area_size(if k == 0 { 170 } else { 10 })
            .build_cartesian_2d((lo - pad)..(hi + pad), -0.5..(n as f64 - 0.5))
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(n.max(1))
            .y_label_formatter(&|y: &f64| {
                let i = y.round();
                if k == 0 && (y - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
                    // Top to bottom: row 0 at the top.
                    labels[labels.len() - 1 - i as usize].clone()
                } else {
                    String::new()
                }
            })
            .x_desc(panel.x_desc)
            .x_labels(5)
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(draw_err)?;
        for (i, (preset, iqm, low, high)) in panel.rows.iter().enumerate() {
            let y = (n - 1 - i) as f64;
            let c = colour(&names, preset);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(*low, y - 0.3), (*high, y + 0.3)],
                    c.mix(0.35).filled(),
                )))
                .map_err(draw_err)?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(*iqm, y - 0.3), (*iqm, y + 0.3)],
                    BLACK.stroke_width(2),
                )))
                .map_err(draw_err)?;
        }
    }
    root.present().map_err(draw_err)?;
    Ok(())
}

/// Writes `intervals.png` and `intervals.svg` into `out`; returns the two paths.
pub fn write_intervals(out: &Path, report: &Report) -> Result<[PathBuf; 2]> {
    init_font();
    let k = panels(report).len().max(1) as u32;
    let rows = report
        .rows
        .iter()
        .map(|r| &r.preset)
        .collect::<std::collections::BTreeSet<_>>()
        .len() as u32;
    let (w, h) = (170 + 300 * k, 110 + 34 * rows.max(2));
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    draw(
        BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area(),
        report,
    )?;
    let png = out.join("intervals.png");
    crate::io::write_atomic(&png, &crate::plot::encode_png(&rgb, w, h)?)?;
    let mut svg = String::new();
    draw(
        SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area(),
        report,
    )?;
    let svg_path = out.join("intervals.svg");
    crate::io::write_atomic(&svg_path, svg.as_bytes())?;
    Ok([png, svg_path])
}
