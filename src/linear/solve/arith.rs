//! Arithmetic whose rounding both paths must reproduce: the lane path computes every
//! pixel's K, H and rescalings with these same operations in the same order, so that
//! its rates are those of the scalar path bit for bit.

/// Σ aᵢbᵢ in four interleaved partial sums (so it vectorizes; a fixed order, so every
/// CPU gives the same bits).
#[inline]
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut l = [0.0f64; 4];
    for (x, y) in ca.zip(cb) {
        for i in 0..4 {
            l[i] += x[i] * y[i];
        }
    }
    ((l[0] + l[1]) + (l[2] + l[3])) + tail
}

/// ‖x‖₂ = √(Σ xᵢ²), summed in order.
pub(super) fn norm(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// The value of an empty `f64` sum: `Iterator::sum` folds from it, so lane sums that
/// start from it round exactly like the scalar path's `.sum()`.
#[inline(always)]
pub(super) fn sum_init() -> f64 {
    std::iter::empty::<f64>().sum()
}

/// The power of two nearest below 1/mx, as (2^-e, e): scaling by it is exact, so the
/// rescaling adds no rounding, and the log-scale is an integer count of factors 2.
/// e is clamped to ±1000; where mx is 0, infinite or NaN there is nothing to scale
/// by, and it is (1, 0). Written without branches (unsigned biased exponents, 23 and
/// 2023 being the biased ±1000), so that a loop of it over lanes vectorizes.
#[inline(always)]
pub(super) fn pow2_scale(mx: f64) -> (f64, i64) {
    let biased = (mx.to_bits() >> 52) & 0x7ff; // mx = 1.f · 2^(biased − 1023) (normal)
    let ok = mx > 0.0 && biased != 0x7ff;
    let b = biased.clamp(23, 2023);
    let inv = f64::from_bits((2046 - b) << 52);
    if ok {
        (inv, b as i64 - 1023)
    } else {
        (1.0, 0)
    }
}
