//! Figures (plotters): phase-diagram heatmaps, band charts (learning curves, the
//! fixed-buffer study) and shared drawing helpers.
//!
//! Text is drawn with the bundled DejaVu Sans (assets/fonts), so figures look the
//! same on every machine and no system font library is needed.

pub mod bands;
pub mod curves;
pub mod fixed_buffer;
pub mod heatmap;
pub mod stress;

use std::sync::Once;

use plotters::style::RGBColor;

static FONT: Once = Once::new();

/// Register the bundled font under "sans-serif" (idempotent).
pub fn init_font() {
    FONT.call_once(|| {
        plotters::style::register_font(
            "sans-serif",
            plotters::style::FontStyle::Normal,
            include_bytes!("../../assets/fonts/DejaVuSans.ttf"),
        )
        .map_err(|_| ())
        .expect("the bundled font is a valid TTF");
    });
}

/// Categorical colours for lines and bars (matplotlib's tab10, first eight).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Viridis, sampled at 9 points and interpolated linearly; `t` in [0, 1].
pub fn viridis(t: f64) -> RGBColor {
    const V: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) } * (V.len() - 1) as f64;
    let i = (t.floor() as usize).min(V.len() - 2);
    let f = t - i as f64;
    let lerp = |a: u8, b: u8| (a as f64 + f * (b as f64 - a as f64)).round() as u8;
    RGBColor(
        lerp(V[i].0, V[i + 1].0),
        lerp(V[i].1, V[i + 1].1),
        lerp(V[i].2, V[i + 1].2),
    )
}

/// Map a plotters drawing error (generic over the backend) to anyhow.
pub fn draw_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing failed: {e:?}")
}

/// Encode an RGB buffer as PNG bytes (so figures can be written atomically).
pub fn encode_png(rgb: &[u8], w: u32, h: u32) -> anyhow::Result<Vec<u8>> {
    let mut out = std::io::Cursor::new(Vec::new());
    use image::ImageEncoder;
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(rgb, w, h, image::ColorType::Rgb8)
        .map_err(|e| anyhow::anyhow!("PNG encoding failed: {e}"))?;
    Ok(out.into_inner())
}
