//! The stress-sweep figure: divergence fraction per point and family (bars with 95 %
//! Wilson intervals), and histograms of the growth rate per point.
use std::path::Path;

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::{draw_err, init_font};
use crate::stress::{families::Family, summary::Summary};

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    summary: &Summary,
    rates: &[(Family, Vec<f64>)],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(draw_err)?;
    let c = &summary.config;
    let (header, body) = root.split_vertically(56);
    header
        .draw(&Text::new(
            format!(
                "crossnorm stress — {} MDPs per family{}: n = {}, A = {}, k = {} ({:?} features, {})",
                summary.families.first().map_or(0, |f| f.mdps),
                if summary.complete { "" } else { " (partial)" },
                c.mdp.states,
                c.mdp.actions,
                c.mdp.features,
                c.mdp.feature_kind,
                c.mdp.feature_dist.name()
            ),
            (16, 8),
            ("sans-serif", 19).into_font().color(&BLACK),
        ))
        .map_err(draw_err)?;
    header
        .draw(&Text::new(
            format!("expected TD(0) with features recentered by m = α E[φ] + β E[φ'];  γ = {}, η = {}, seed {}", c.mdp.gamma, c.eta, c.seed),
            (16, 32),
            ("sans-serif", 13).into_font().color(&BLACK.mix(0.7)),
        ))
        .map_err(draw_err)?;
    let (left, right) = body.split_horizontally((body.dim_in_pixel().0 as f64 * 0.55) as u32);

    // --- Bars: fraction diverging per point, one bar per family. ---
    let np = c.points.len();
    let nf = summary.families.len().max(1);
    let ymax = summary
        .families
        .iter()
        .flat_map(|f| f.points.iter().map(|p| p.ci95[1]))
        .fold(0.0f64, f64::max)
        .max(0.01)
        * 1.1;
    let names: Vec<String> = c.points.iter().map(|p| p.name.clone()).collect();
    let mut chart = ChartBuilder::on(&left)
        .margin(12)
        .x_label_area_size(60)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5f64..np as f64 - 0.5, 0.0f64..ymax)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(np.min(12))
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
                names[i as usize].clone()
            } else {
                String::new()
            }
        })
        .y_label_formatter(&|y| format!("{:.0}%", 100.0 * y))
        .y_desc("MDPs diverging (growth rate > 0), 95% CI")
        .x_desc("recentering point (α:β)")
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 14))
        .draw()
        .map_err(draw_err)?;
    let width = 0.8 / nf as f64;
    for (fi, fam) in summary.families.iter().enumerate() {
        let colour = super::PALETTE[fi % super::PALETTE.len()];
        let x0 = |p: usize| p as f64 - 0.4 + width * fi as f64;
        chart
            .draw_series(fam.points.iter().enumerate().map(|(p, s)| {
                Rectangle::new(
                    [(x0(p), 0.0), (x0(p) + width * 0.9, s.fraction_diverging)],
                    colour.filled(),
                )
            }))
            .map_err(draw_err)?
            .label(fam.family.name())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.filled()));
        chart
            .draw_series(fam.points.iter().enumerate().map(|(p, s)| {
                let xm = x0(p) + width * 0.45;
                PathElement::new(
                    vec![(xm, s.ci95[0]), (xm, s.ci95[1])],
                    BLACK.stroke_width(1),
                )
            }))
            .map_err(draw_err)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .draw()
        .map_err(draw_err)?;

    // --- Histograms of rate/η (≈ the largest Re λ of the visible spectrum), per point,
    // on a symmetric log axis x = asinh(rate / (η·10⁻⁴)): rates span many decades on
    // both sides of 0. ---
    let eta = c.eta;
    const LIN: f64 = 1e-4;
    let fwd = |v: f64| (v / (eta * LIN)).asinh();
    let back = |x: f64| x.sinh() * LIN;
    let mut all: Vec<f64> = rates
        .iter()
        .flat_map(|(_, r)| r.iter().copied())
        .filter(|v| v.is_finite())
        .map(fwd)
        .collect();
    all.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    let (lo, hi) = if all.is_empty() {
        (-1.0, 1.0)
    } else {
        let q = |f: f64| all[((all.len() - 1) as f64 * f) as usize];
        let (a, b) = (q(0.005), q(0.995));
        let span = (b - a).max(1e-9);
        (a - 0.05 * span, b + 0.05 * span)
    };
    let bins = 60usize;
    let bw = (hi - lo) / bins as f64;
    let hists: Vec<Vec<f64>> = (0..np)
        .map(|p| {
            let mut h = vec![0.0; bins];
            let mut total = 0.0;
            for (_, r) in rates {
                for row in r.chunks(np) {
                    let v = fwd(row[p]);
                    if v.is_finite() {
                        total += 1.0;
                        let b = ((v - lo) / bw).floor();
                        if b >= 0.0 && (b as usize) < bins {
                            h[b as usize] += 1.0;
                        }
                    }
                }
            }
            h.iter()
                .map(|x| if total > 0.0 { x / total } else { 0.0 })
                .collect()
        })
        .collect();
    let hmax = hists
        .iter()
        .flatten()
        .fold(0.0f64, |a, &b| a.max(b))
        .max(1e-6)
        * 1.1;
    let mut hc = ChartBuilder::on(&right)
        .margin(12)
        .x_label_area_size(60)
        .y_label_area_size(56)
        .build_cartesian_2d(lo..hi, 0.0..hmax)
        .map_err(draw_err)?;
    hc.configure_mesh()
        .x_label_formatter(&|x| {
            let v = back(*x);
            if v.abs() < 1e-12 {
                "0".into()
            } else {
                format!("{v:.0e}")
            }
        })
        .x_desc(
            "growth rate / η  (max Re λ of the visible spectrum; > 0 diverges; symmetric log axis)",
        )
        .y_desc("fraction of MDPs (all families)")
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 14))
        .draw()
        .map_err(draw_err)?;
    if lo < 0.0 && hi > 0.0 {
        hc.draw_series(std::iter::once(PathElement::new(
            vec![(0.0, 0.0), (0.0, hmax)],
            BLACK.mix(0.6).stroke_width(1),
        )))
        .map_err(draw_err)?;
    }
    for (p, h) in hists.iter().enumerate() {
        let colour = super::PALETTE[p % super::PALETTE.len()];
        let pts: Vec<(f64, f64)> = (0..bins)
            .flat_map(|b| [(lo + bw * b as f64, h[b]), (lo + bw * (b + 1) as f64, h[b])])
            .collect();
        hc.draw_series(LineSeries::new(pts, colour.stroke_width(2)))
            .map_err(draw_err)?
            .label(c.points[p].name.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
    }
    hc.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .draw()
        .map_err(draw_err)?;
    root.present().map_err(draw_err)?;
    Ok(())
}

/// Draw the figure as PNG, written atomically to `path`.
pub fn write_figure(path: &Path, summary: &Summary, rates: &[(Family, Vec<f64>)]) -> Result<()> {
    init_font();
    let (w, h) = (1300u32, 600u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        draw(root, summary, rates)?;
    }
    crate::io::write_atomic(path, &crate::plot::encode_png(&rgb, w, h)?)
}
