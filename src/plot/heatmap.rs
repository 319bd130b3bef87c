//! The phase-diagram heatmap: ln V̄ over (α, β), as in the paper's Figure 6.
//!
//! α on x, β on y, a colour bar labelled ln V̄, the line α + β = 1 dashed, a red cross
//! at (0, 0) (no normalization), markers at CrossNorm (½, ½) and CrossRenorm
//! (0.99, 0.01), the converge/diverge boundary (growth rate = 0) in white, and pixels
//! below the floating-point floor drawn in grey rather than coloured as structure.
use std::path::Path;

use anyhow::Result;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::{draw_err, init_font, viridis};
use crate::linear::{GridResult, Verdict};

/// What the figure shows besides the grid itself.
pub struct HeatmapLabels<'a> {
    pub title: &'a str,
    pub subtitle: &'a str,
    /// Values above this take the top colour (the colour bar says "≥"); None: the maximum.
    pub vmax: Option<f64>,
    /// Pixels to hatch (row-major like the grid): where the update is a contraction.
    pub hatch: Option<&'a [bool]>,
    /// The (x, y) axis labels of a grid over parameters other than (α, β): then the
    /// α + β = 1 line and the named (α, β) points are not drawn. None: α and β.
    pub axes: Option<(&'a str, &'a str)>,
}

const BELOW_FLOOR: RGBColor = RGBColor(200, 200, 200);

/// Colour range [lo, hi] of ln V̄: from the floor (or the smallest value) to the largest
/// finite value, so the floor never takes colour.
pub fn colour_range(grid: &GridResult, vmax: Option<f64>) -> (f64, f64) {
    colour_range_of(
        grid.pixels.iter().map(|p| (p.ln_vbar, p.floor)),
        grid.floor(),
        vmax,
    )
}

/// [`colour_range`] of the pixels' `(ln V̄, floor)` and the grid's `floor` (the Python
/// `PhaseDiagram.colour_range` calls it on its arrays): pixels below their floor and
/// non-finite values take no part; a finite `vmax` caps the top.
pub fn colour_range_of(
    pixels: impl Iterator<Item = (f64, f64)>,
    floor: f64,
    vmax: Option<f64>,
) -> (f64, f64) {
    // Below its floor is noise; a NaN floor excludes nothing.
    let vals = pixels
        .filter(|(v, f)| v.is_finite() && (f.is_nan() || v >= f))
        .map(|(v, _)| v);
    let (mut lo, mut hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() {
        // Nothing to colour: a unit range at the floor, or at 0 without a finite floor.
        let base = if floor.is_finite() { floor } else { 0.0 };
        (lo, hi) = (base, base + 1.0);
    }
    if floor.is_finite() {
        lo = lo.max(floor);
    }
    if let Some(v) = vmax.filter(|v| v.is_finite()) {
        hi = hi.min(v);
    }
    if (hi - lo).is_nan() || hi - lo < 1e-9 {
        hi = lo + 1.0;
    }
    (lo, hi)
}

/// Pixels are cells centred on the grid's values: half a cell along each axis, and the
/// chart's ranges.
#[derive(Clone, Copy)]
struct Cells {
    ha: f64,
    hb: f64,
    xa: f64,
    xb: f64,
    ya: f64,
    yb: f64,
}

impl Cells {
    fn of(alpha: &[f64], beta: &[f64]) -> Cells {
        let half = |v: &[f64]| {
            if v.len() > 1 {
                (v[1] - v[0]) / 2.0
            } else {
                0.5
            }
        };
        let (ha, hb) = (half(alpha), half(beta));
        Cells {
            ha,
            hb,
            xa: alpha[0] - ha,
            xb: alpha[alpha.len() - 1] + ha,
            ya: beta[0] - hb,
            yb: beta[beta.len() - 1] + hb,
        }
    }
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The page every (α, β) map shares: white, the title and subtitle on top; returns
/// the areas of the map and of its colour bar.
fn page<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    subtitle: &str,
) -> Result<(DrawingArea<DB, Shift>, DrawingArea<DB, Shift>)>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(draw_err)?;
    let (header, body) = root.split_vertically(62);
    overlined_text(&header, title, (20, 8), 21, &BLACK)?;
    overlined_text(&header, subtitle, (20, 36), 14, &RGBColor(77, 77, 77))?;
    let (w, _h) = body.dim_in_pixel();
    Ok(body.split_horizontally(w as i32 - 130))
}

/// Draw `text` at `pos` (its top left), drawing each letter followed by a combining
/// macron (U+0304, the V̄ of ln V̄) or circumflex (U+0302, the b̂ of b̂) as the letter with
/// a bar or a hat drawn over it. The font has no precomposed V̄ or b̂, and draws a
/// combining mark beside the letter with no advance ("ln V̄after"): so the text is drawn
/// in pieces and each mark is a line (or two) over its letter, as wide as the letter.
pub fn overlined_text<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    (x, y): (i32, i32),
    size: u32,
    colour: &RGBColor,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    const MACRON: char = '\u{304}';
    const CIRCUMFLEX: char = '\u{302}';
    let font = ("sans-serif", size).into_font().color(colour);
    // Width of `s` as drawn, trailing spaces included (measured through a visible end).
    let width = |s: &str| -> Result<i32> {
        if s.is_empty() {
            return Ok(0);
        }
        let with = area
            .estimate_text_size(&format!("{s}|"), &font)
            .map_err(draw_err)?
            .0 as i32;
        let bar = area.estimate_text_size("|", &font).map_err(draw_err)?.0 as i32;
        Ok(with - bar)
    };
    let chars: Vec<char> = text.chars().collect();
    let mut x = x;
    let mut piece = String::new();
    let mut i = 0;
    let stroke = colour.stroke_width((size / 12).max(1));
    while i < chars.len() {
        let mark = chars
            .get(i + 1)
            .copied()
            .filter(|c| *c == MACRON || *c == CIRCUMFLEX);
        let Some(mark) = mark else {
            piece.push(chars[i]);
            i += 1;
            continue;
        };
        if !piece.is_empty() {
            area.draw(&Text::new(piece.clone(), (x, y), font.clone()))
                .map_err(draw_err)?;
            x += width(&piece)?;
            piece.clear();
        }
        let letter = chars[i].to_string();
        area.draw(&Text::new(letter.clone(), (x, y), font.clone()))
            .map_err(draw_err)?;
        let w = width(&letter)?;
        // plotters puts a text's cap height about 0.1 em above `y` (measured on the PNG:
        // a size-21 V spans y − 2 to y + 10); the mark goes 2–3 px above a capital, and
        // as low over a lower-case letter's ascender.
        let top = y - (size as f64 * 0.22).round() as i32;
        if mark == MACRON {
            area.draw(&PathElement::new(
                vec![(x + 1, top), (x + w - 1, top)],
                stroke,
            ))
            .map_err(draw_err)?;
        } else {
            let (mid, h) = (x + w / 2, (size as i32 / 6).max(2));
            area.draw(&PathElement::new(
                vec![(mid - h, top), (mid, top - h), (mid + h, top)],
                stroke,
            ))
            .map_err(draw_err)?;
        }
        x += w;
        i += 2;
    }
    if !piece.is_empty() {
        area.draw(&Text::new(piece, (x, y), font))
            .map_err(draw_err)?;
    }
    Ok(())
}

/// The (α, β) chart over the cells, its axes labelled.
fn map_chart<'a, DB: DrawingBackend>(
    main: &'a DrawingArea<DB, Shift>,
    cells: Cells,
    axes: Option<(&str, &str)>,
) -> Result<Chart<'a, DB>>
where
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(main)
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(58)
        .build_cartesian_2d(cells.xa..cells.xb, cells.ya..cells.yb)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(axes.map_or("α  (weight of E[φ(s, a)], the replay batch)", |a| a.0))
        .y_desc(
            axes.map_or("β  (weight of E[φ(s', π(s'))], the policy batch)", |a| {
                a.1
            }),
        )
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(draw_err)?;
    Ok(chart)
}

/// The legend box of a map's labelled series, upper right.
fn legend<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(draw_err)?;
    Ok(())
}

/// The viridis colour bar of [lo, hi], labelled `desc` (above the bar, read
/// horizontally, V̄ drawn by [`overlined_text`]) and, when values above `hi` take the
/// top colour, `note` under the label (e.g. "top: ≥ 30.0").
fn colour_bar<DB: DrawingBackend>(
    bar: &DrawingArea<DB, Shift>,
    (lo, hi): (f64, f64),
    desc: &str,
    note: Option<&str>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    overlined_text(bar, desc, (14, 8), 16, &BLACK)?;
    if let Some(note) = note {
        bar.draw(&Text::new(
            note.to_string(),
            (14, 28),
            ("sans-serif", 12).into_font().color(&BLACK.mix(0.7)),
        ))
        .map_err(draw_err)?;
    }
    let mut cb = ChartBuilder::on(bar)
        .margin_top(50)
        .margin_bottom(60)
        .margin_right(10)
        .y_label_area_size(60)
        .right_y_label_area_size(0)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(draw_err)?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(draw_err)?;
    let steps = 256;
    cb.draw_series((0..steps).map(|i| {
        let (a, b) = (
            lo + (hi - lo) * i as f64 / steps as f64,
            lo + (hi - lo) * (i + 1) as f64 / steps as f64,
        );
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            viridis((i as f64 + 0.5) / steps as f64).filled(),
        )
    }))
    .map_err(draw_err)?;
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    grid: &GridResult,
    labels: &HeatmapLabels,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (main, bar) = page(&root, labels.title, labels.subtitle)?;
    let cells = Cells::of(&grid.alpha, &grid.beta);
    let mut chart = map_chart(&main, cells, labels.axes)?;
    let Cells {
        ha,
        hb,
        xa,
        xb,
        ya,
        yb,
    } = cells;
    let (na, nb) = (grid.alpha.len(), grid.beta.len());
    let (lo, hi) = colour_range(grid, labels.vmax);
    chart
        .draw_series(
            (0..nb)
                .flat_map(|ib| (0..na).map(move |ia| (ia, ib)))
                .map(|(ia, ib)| {
                    let p = grid.at(ia, ib);
                    let colour = if p.ln_vbar < p.floor {
                        BELOW_FLOOR
                    } else {
                        viridis((p.ln_vbar - lo) / (hi - lo))
                    };
                    let (a, b) = (grid.alpha[ia], grid.beta[ib]);
                    Rectangle::new([(a - ha, b - hb), (a + ha, b + hb)], colour.filled())
                }),
        )
        .map_err(draw_err)?;
    // Converge/diverge boundary: pixels whose verdict differs from a right or upper neighbour.
    let diverges = |ia: usize, ib: usize| grid.at(ia, ib).verdict == Verdict::Diverges;
    let mut edges = Vec::new();
    for ib in 0..nb {
        for ia in 0..na {
            if ia + 1 < na && diverges(ia, ib) != diverges(ia + 1, ib) {
                let x = grid.alpha[ia] + ha;
                edges.push([(x, grid.beta[ib] - hb), (x, grid.beta[ib] + hb)]);
            }
            if ib + 1 < nb && diverges(ia, ib) != diverges(ia, ib + 1) {
                let y = grid.beta[ib] + hb;
                edges.push([(grid.alpha[ia] - ha, y), (grid.alpha[ia] + ha, y)]);
            }
        }
    }
    chart
        .draw_series(
            edges
                .into_iter()
                .map(|e| PathElement::new(e.to_vec(), WHITE.stroke_width(2))),
        )
        .map_err(draw_err)?
        .label("growth rate = 0 (converge | diverge)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], WHITE.stroke_width(2)));
    if let Some(hatch) = labels.hatch {
        // Diagonal strokes through the hatched pixels, on every `step`-th diagonal
        // ia − ib, so that neighbouring pixels join into continuous stripes.
        let step = (na.max(nb) / 40).max(3) as isize;
        let strokes: Vec<[(f64, f64); 2]> = (0..nb)
            .flat_map(|ib| (0..na).map(move |ia| (ia, ib)))
            .filter(|&(ia, ib)| {
                hatch[ib * na + ia] && (ia as isize - ib as isize).rem_euclid(step) == 0
            })
            .map(|(ia, ib)| {
                let (a, b) = (grid.alpha[ia], grid.beta[ib]);
                [(a - ha, b - hb), (a + ha, b + hb)]
            })
            .collect();
        chart
            .draw_series(
                strokes
                    .into_iter()
                    .map(|e| PathElement::new(e.to_vec(), BLACK.mix(0.75).stroke_width(1))),
            )
            .map_err(draw_err)?
            .label("contraction: (Â + Âᵀ)/2 − λI < 0 on the visible subspace")
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y + 5), (x + 10, y - 5)], BLACK.stroke_width(1))
            });
    }
    // α + β = 1, dashed (only where the axes are α and β).
    let ab = labels.axes.is_none();
    let lo_x = xa.max(1.0 - yb);
    let hi_x = xb.min(1.0 - ya);
    if ab && lo_x < hi_x {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(lo_x, 1.0 - lo_x), (hi_x, 1.0 - hi_x)],
                6,
                8,
                BLACK.mix(0.8).stroke_width(1),
            ))
            .map_err(draw_err)?
            .label("α + β = 1")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1)));
    }
    let inside = |a: f64, b: f64| ab && a >= xa && a <= xb && b >= ya && b <= yb;
    use crate::linear::points::{CROSSNORM, CROSSRENORM, NONE};
    if inside(NONE.alpha, NONE.beta) {
        chart
            .draw_series(std::iter::once(Cross::new(
                (NONE.alpha, NONE.beta),
                9,
                RED.stroke_width(3),
            )))
            .map_err(draw_err)?
            .label("(0, 0): no normalization")
            .legend(|(x, y)| Cross::new((x + 10, y), 6, RED.stroke_width(3)));
    }
    if inside(CROSSNORM.alpha, CROSSNORM.beta) {
        chart
            .draw_series(std::iter::once(Circle::new(
                (CROSSNORM.alpha, CROSSNORM.beta),
                6,
                WHITE.stroke_width(2),
            )))
            .map_err(draw_err)?
            .label("(½, ½): CrossNorm")
            .legend(|(x, y)| Circle::new((x + 10, y), 5, WHITE.stroke_width(2)));
    }
    if inside(CROSSRENORM.alpha, CROSSRENORM.beta) {
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                (CROSSRENORM.alpha, CROSSRENORM.beta),
                7,
                MAGENTA.filled(),
            )))
            .map_err(draw_err)?
            .label("(0.99, 0.01): CrossRenorm")
            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 5, MAGENTA.filled()));
    }
    if grid.below_floor() > 0 {
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())
            .map_err(draw_err)?
            .label(format!("below the float64 floor ({:.1})", grid.floor()))
            .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], BELOW_FLOOR.filled()));
    }
    legend(&mut chart)?;
    let saturated = grid.pixels.iter().any(|p| p.ln_vbar > hi);
    let note = saturated.then(|| format!("top colour: ≥ {hi:.1}"));
    colour_bar(&bar, (lo, hi), "ln V̄", note.as_deref())?;
    root.present().map_err(draw_err)?;
    Ok(())
}

/// Draw `heatmap.png` and `heatmap.svg` (each written to a temporary name, then renamed).
pub fn write_heatmaps(dir: &Path, grid: &GridResult, labels: &HeatmapLabels) -> Result<()> {
    // plotters' key-point search never ends on a non-finite or absurd range: refuse one
    // rather than hang (colour_range keeps it finite for any grid; this is the guard).
    let (lo, hi) = colour_range(grid, labels.vmax);
    if !(lo.is_finite() && hi.is_finite() && lo.abs() < 1e12 && hi.abs() < 1e12 && hi > lo) {
        anyhow::bail!(
            "{}: colour range [{lo}, {hi}] of ln V̄ cannot be drawn, expected finite values below 1e12",
            dir.join("heatmap.png").display()
        );
    }
    init_font();
    let (w, h) = (900u32, 760u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        draw(root, grid, labels)?;
    }
    crate::io::write_atomic(
        &dir.join("heatmap.png"),
        &crate::plot::encode_png(&rgb, w, h)?,
    )?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        draw(root, grid, labels)?;
    }
    crate::io::write_atomic(&dir.join("heatmap.svg"), svg.as_bytes())?;
    Ok(())
}

/// Colour of a λ* pixel: 0 (stable without ℓ2) white, +∞ (no λ stabilizes) black, NaN
/// (undetermined) grey, otherwise viridis of log₁₀ λ* over [lo, hi].
fn lambda_colour(v: f64, lo: f64, hi: f64) -> RGBColor {
    if v.is_nan() {
        BELOW_FLOOR
    } else if v == 0.0 {
        WHITE
    } else if v.is_infinite() {
        BLACK
    } else {
        viridis((v.log10() - lo) / (hi - lo))
    }
}

fn draw_lambda<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    (alpha, beta, values): (&[f64], &[f64], &[f64]),
    title: &str,
    subtitle: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let logs = values
        .iter()
        .filter(|v| v.is_finite() && **v > 0.0)
        .map(|v| v.log10());
    let (mut lo, mut hi) = logs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() {
        (lo, hi) = (-6.0, 0.0);
    }
    if hi - lo < 1e-9 {
        (lo, hi) = (lo - 0.5, hi + 0.5);
    }
    let (main, bar) = page(&root, title, subtitle)?;
    let c = Cells::of(alpha, beta);
    let mut chart = map_chart(&main, c, None)?;
    let na = alpha.len();
    chart
        .draw_series(
            (0..beta.len())
                .flat_map(|ib| (0..na).map(move |ia| (ia, ib)))
                .map(|(ia, ib)| {
                    let (a, b) = (alpha[ia], beta[ib]);
                    Rectangle::new(
                        [(a - c.ha, b - c.hb), (a + c.ha, b + c.hb)],
                        lambda_colour(values[ib * na + ia], lo, hi).filled(),
                    )
                }),
        )
        .map_err(draw_err)?;
    for (label, colour) in [
        ("λ* = 0: converges without ℓ2", WHITE),
        ("λ* = ∞: no λ makes it converge", BLACK),
        ("undetermined (nothing visible moves)", BELOW_FLOOR),
    ] {
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())
            .map_err(draw_err)?
            .label(label)
            .legend(move |(x, y)| {
                // White on the white legend box needs an outline to be seen.
                let style = if colour == WHITE {
                    BLACK.stroke_width(1)
                } else {
                    colour.filled()
                };
                Rectangle::new([(x, y - 6), (x + 20, y + 6)], style)
            });
    }
    legend(&mut chart)?;
    colour_bar(&bar, (lo, hi), "log₁₀ λ*", None)?;
    root.present().map_err(draw_err)?;
    Ok(())
}

/// Draw the λ* map (`values` row-major, β rows, α columns) as a PNG at `path`.
pub fn write_lambda_star(
    path: &Path,
    alpha: &[f64],
    beta: &[f64],
    values: &[f64],
    title: &str,
    subtitle: &str,
) -> Result<()> {
    init_font();
    let (w, h) = (900u32, 760u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        draw_lambda(root, (alpha, beta, values), title, subtitle)?;
    }
    crate::io::write_atomic(path, &crate::plot::encode_png(&rgb, w, h)?)
}

/// A map of `values` (row-major, β rows, α columns) coloured by viridis over `range`
/// (NaN grey), with the cells of `boundary` (true/false per pixel) outlined in white
/// where they change, and `legend` entries (label, colour swatch): the sampled-TD maps.
pub struct ValueMap<'a> {
    pub alpha: &'a [f64],
    pub beta: &'a [f64],
    pub values: &'a [f64],
    pub range: (f64, f64),
    pub title: &'a str,
    pub subtitle: &'a str,
    pub bar_label: &'a str,
    pub boundary: Option<(&'a [bool], &'a str)>,
    pub legend: &'a [(&'a str, f64)],
    /// The axis labels when the axes are not (α, β) (then no α + β = 1 line either).
    pub axes: Option<(&'a str, &'a str)>,
}

fn draw_value_map<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, v: &ValueMap) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (lo, hi) = v.range;
    let colour = |x: f64| {
        if x.is_nan() {
            BELOW_FLOOR
        } else {
            viridis(((x - lo) / (hi - lo)).clamp(0.0, 1.0))
        }
    };
    let (main, bar) = page(&root, v.title, v.subtitle)?;
    let c = Cells::of(v.alpha, v.beta);
    let mut chart = map_chart(&main, c, v.axes)?;
    let (na, nb) = (v.alpha.len(), v.beta.len());
    chart
        .draw_series(
            (0..nb)
                .flat_map(|ib| (0..na).map(move |ia| (ia, ib)))
                .map(|(ia, ib)| {
                    let (a, b) = (v.alpha[ia], v.beta[ib]);
                    Rectangle::new(
                        [(a - c.ha, b - c.hb), (a + c.ha, b + c.hb)],
                        colour(v.values[ib * na + ia]).filled(),
                    )
                }),
        )
        .map_err(draw_err)?;
    if let Some((flags, label)) = v.boundary {
        let at = |ia: usize, ib: usize| flags[ib * na + ia];
        let mut edges = Vec::new();
        for ib in 0..nb {
            for ia in 0..na {
                if ia + 1 < na && at(ia, ib) != at(ia + 1, ib) {
                    let x = v.alpha[ia] + c.ha;
                    edges.push([(x, v.beta[ib] - c.hb), (x, v.beta[ib] + c.hb)]);
                }
                if ib + 1 < nb && at(ia, ib) != at(ia, ib + 1) {
                    let y = v.beta[ib] + c.hb;
                    edges.push([(v.alpha[ia] - c.ha, y), (v.alpha[ia] + c.ha, y)]);
                }
            }
        }
        chart
            .draw_series(
                edges
                    .into_iter()
                    .map(|e| PathElement::new(e.to_vec(), WHITE.stroke_width(2))),
            )
            .map_err(draw_err)?
            .label(label)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], WHITE.stroke_width(2)));
    }
    for &(label, value) in v.legend {
        let col = colour(value);
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())
            .map_err(draw_err)?
            .label(label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], col.filled()));
    }
    // α + β = 1, dashed, where it crosses the grid.
    let lo_x = c.xa.max(1.0 - c.yb);
    let hi_x = c.xb.min(1.0 - c.ya);
    if lo_x < hi_x && v.axes.is_none() {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(lo_x, 1.0 - lo_x), (hi_x, 1.0 - hi_x)],
                6,
                8,
                BLACK.mix(0.8).stroke_width(1),
            ))
            .map_err(draw_err)?;
    }
    legend(&mut chart)?;
    colour_bar(&bar, (lo, hi), v.bar_label, None)?;
    root.present().map_err(draw_err)?;
    Ok(())
}

/// Draw a [`ValueMap`] as a PNG at `path` (written atomically).
pub fn write_value_map(path: &Path, v: &ValueMap) -> Result<()> {
    init_font();
    let (w, h) = (900u32, 760u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        draw_value_map(root, v)?;
    }
    crate::io::write_atomic(path, &crate::plot::encode_png(&rgb, w, h)?)
}
