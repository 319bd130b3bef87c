//! The fixed-size power kernel: B^T z by repeated squaring with log-scaling, for small B.
//!
//! A pixel's augmented matrix is (r+1) × (r+1) with r ≈ 7–16 for tabular problems, so
//! it is padded with zeros to a compile-time size N (a block diag(B, 0) squares to
//! diag(B², 0)) and held in stack arrays the compiler unrolls and vectorizes. On
//! x86-64 the same code is compiled again for AVX2 and for AVX-512 and chosen at run
//! time. No fused multiply-add is used and every build sums
//! in the same order, so all builds round identically and a result never depends on
//! the CPU's features (tested).

use super::super::arith::pow2_scale;

/// Largest |x| over a slice, with independent lanes so it vectorizes.
#[inline(always)]
fn max_abs(x: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 4];
    let chunks = x.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..4 {
            lanes[l] = lanes[l].max(c[l].abs());
        }
    }
    rest.iter().fold(
        lanes[0].max(lanes[1]).max(lanes[2].max(lanes[3])),
        |a, v| a.max(v.abs()),
    )
}

/// z ← B̂ z rescaled by a power of two, with z's exponent updated:
/// B^(2^j) z = 2^(b_exp + z_exp) · B̂ ẑ.
#[inline(always)]
fn apply<const N: usize>(b: &[[f64; N]; N], b_exp: i64, z: &mut [f64; N], z_exp: &mut i64) {
    let mut nz = [0.0f64; N];
    for i in 0..N {
        let mut acc = 0.0;
        for j in 0..N {
            acc += b[i][j] * z[j];
        }
        nz[i] = acc;
    }
    let (inv, e) = pow2_scale(max_abs(&nz));
    nz.iter_mut().for_each(|v| *v *= inv);
    *z_exp += b_exp + e;
    *z = nz;
}

/// B^iters z padded to N × N, as (ẑ, ln-scale) with B^iters z = e^scale · ẑ.
/// z = 2^z_exp · ẑ, B = 2^b_exp · B̂: scales are kept as exact powers of two.
#[inline(always)]
fn power_impl<const N: usize>(b_in: &[f64], n: usize, z_in: &[f64], iters: u64) -> ([f64; N], f64) {
    // The exponents are integers: 2^i64 covers any T (ln 2 · 2^63 is far beyond need).
    let mut b = [[0.0f64; N]; N];
    for i in 0..n {
        b[i][..n].copy_from_slice(&b_in[i * n..(i + 1) * n]);
    }
    let mut z = [0.0f64; N];
    z[..n].copy_from_slice(z_in);
    let (mut b_exp, mut z_exp) = (0i64, 0i64);
    let mut t = iters;
    loop {
        if t & 1 == 1 {
            apply(&b, b_exp, &mut z, &mut z_exp);
        }
        t >>= 1;
        if t == 0 {
            break;
        }
        b_exp = 2 * b_exp + square_rescaled(&mut b);
    }
    (z, z_exp as f64 * std::f64::consts::LN_2)
}

/// The squaring step: B̂ ← B̂² / 2^e, products summed over k from 0.0.
#[inline(always)]
fn square_rescaled<const N: usize>(b: &mut [[f64; N]; N]) -> i64 {
    let mut sq = [[0.0f64; N]; N];
    for (sq_row, b_row) in sq.iter_mut().zip(b.iter()) {
        for (bik, b_k) in b_row.iter().zip(b.iter()) {
            for (s, bkj) in sq_row.iter_mut().zip(b_k) {
                *s += bik * bkj;
            }
        }
    }
    let (inv, e) = pow2_scale(max_abs(sq.as_flattened()));
    sq.iter_mut().flatten().for_each(|v| *v *= inv);
    *b = sq;
    e
}

/// The input of one power: (B, n, z, T).
type PowerInput<'a> = (&'a [f64], usize, &'a [f64], u64);

/// [`power_impl`] compiled for the best instruction set this CPU has (the same bits
/// from every build: no fused multiply-add).
fn power_n<const N: usize>(input: PowerInput, out: &mut [f64]) -> f64 {
    let run = |(b, n, z, iters): PowerInput| power_impl::<N>(b, n, z, iters);
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn avx2<const N: usize>((b, n, z, iters): PowerInput) -> ([f64; N], f64) {
            power_impl::<N>(b, n, z, iters)
        }
        #[target_feature(enable = "avx512f")]
        fn avx512<const N: usize>((b, n, z, iters): PowerInput) -> ([f64; N], f64) {
            power_impl::<N>(b, n, z, iters)
        }
        let (zz, s) = if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            unsafe { avx512::<N>(input) }
        } else if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { avx2::<N>(input) }
        } else {
            run(input)
        };
        out.copy_from_slice(&zz[..input.1]);
        s
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let (zz, s) = run(input);
        out.copy_from_slice(&zz[..input.1]);
        s
    }
}

/// B^iters z for a row-major n × n `b` with n ≤ [`MAX_FIXED`]: writes the rescaled
/// vector to `out` and returns its log-scale (B^iters z = e^scale · out).
pub(super) fn power(b: &[f64], n: usize, z: &[f64], iters: u64, out: &mut [f64]) -> f64 {
    assert!(
        n <= MAX_FIXED && b.len() == n * n && z.len() == n && out.len() == n,
        "fixed::power: bad sizes"
    );
    match n {
        0..=4 => power_n::<4>((b, n, z, iters), out),
        5..=8 => power_n::<8>((b, n, z, iters), out),
        9..=12 => power_n::<12>((b, n, z, iters), out),
        13..=16 => power_n::<16>((b, n, z, iters), out),
        17..=24 => power_n::<24>((b, n, z, iters), out),
        _ => power_n::<32>((b, n, z, iters), out),
    }
}

/// Largest matrix the fixed-size kernel takes.
pub(super) const MAX_FIXED: usize = 32;

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Every build of the kernel gives the same bits as the portable code.
    #[test]
    fn simd_kernels_match_portable_bit_for_bit() {
        // Without AVX-512 this compares the AVX2 build (or the baseline) instead.
        crate::linear::solve::simd::avx512_kernels_testable(
            "simd_kernels_match_portable_bit_for_bit",
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for case in 0..240 {
            // n ≤ 8 takes the 8 × 8 kernels, up to 24 the padded N = 12, 16, 24 builds.
            let n = if case < 160 {
                1 + case % 8
            } else {
                9 + case % 16
            };
            let scale = [1e-3, 0.3, 2.0][case % 3];
            let b: Vec<f64> = (0..n * n)
                .map(|i| {
                    f64::from(u8::from(i % (n + 1) == 0)) + scale * rng.random_range(-1.0..1.0)
                })
                .collect();
            let z: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            for iters in [0u64, 1, 2, 3, 50, 777, 50_000, 1 << 40] {
                let (want, ws) = power_impl::<32>(&b, n, &z, iters);
                let mut got = vec![0.0; n];
                let gs = power(&b, n, &z, iters, &mut got);
                assert_eq!(gs.to_bits(), ws.to_bits(), "n={n} T={iters}");
                for i in 0..n {
                    assert_eq!(got[i].to_bits(), want[i].to_bits(), "n={n} T={iters} i={i}");
                }
            }
        }
    }
}
