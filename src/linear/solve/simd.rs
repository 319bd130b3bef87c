//! The lane type of the batched path: one f64 per pixel of a batch of [`LANES`], and
//! the same lanes held in AVX-512 registers ([`avx512::LaneRegs`]) for the hand-written
//! kernels. Lane-wise forms of the shared arithmetic (`arith`) round exactly like it.
use super::arith::{pow2_scale, sum_init};

/// Pixels per batch: two AVX-512 registers of f64.
pub(super) const LANES: usize = 16;
/// One value per lane, aligned to a cache line so that a 512-bit load never splits
/// two lines (unaligned lane matrices made the loads of the squaring split loads:
/// the whole solve ran about 10 % slower).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub(super) struct LaneVec(pub(super) [f64; LANES]);
impl std::ops::Deref for LaneVec {
    type Target = [f64; LANES];
    #[inline(always)]
    fn deref(&self) -> &[f64; LANES] {
        &self.0
    }
}
impl std::ops::DerefMut for LaneVec {
    #[inline(always)]
    fn deref_mut(&mut self) -> &mut [f64; LANES] {
        &mut self.0
    }
}
/// Every lane 0.
pub(super) const ZERO: LaneVec = LaneVec([0.0; LANES]);
/// Every lane 1.
pub(super) const ONE: LaneVec = LaneVec([1.0; LANES]);

/// Lane-wise `arith::dot` of length `len` with products `prod(f, l)`: four
/// interleaved partial sums, then the tail.
#[inline(always)]
pub(super) fn dot_by(len: usize, prod: impl Fn(usize, usize) -> f64) -> LaneVec {
    let body = len - len % 4;
    let mut tail = [sum_init(); LANES];
    for f in body..len {
        for (l, t) in tail.iter_mut().enumerate() {
            *t += prod(f, l);
        }
    }
    let mut p = [ZERO; 4];
    for c in (0..body).step_by(4) {
        for (i, pi) in p.iter_mut().enumerate() {
            for (l, v) in pi.iter_mut().enumerate() {
                *v += prod(c + i, l);
            }
        }
    }
    let mut out = ZERO;
    for l in 0..LANES {
        out[l] = ((p[0][l] + p[1][l]) + (p[2][l] + p[3][l])) + tail[l];
    }
    out
}

/// Lane-wise `arith::dot` of two lane vectors.
#[inline(always)]
pub(super) fn dot(a: &[LaneVec], b: &[LaneVec]) -> LaneVec {
    dot_by(a.len(), |f, l| a[f][l] * b[f][l])
}

/// Lane-wise `arith::dot` of a lane vector with a vector shared by all lanes.
#[inline(always)]
pub(super) fn dot_shared(a: &[LaneVec], b: &[f64]) -> LaneVec {
    dot_by(a.len(), |f, l| a[f][l] * b[f])
}

/// Per-lane largest |entry| (NaNs ignored, like `f64::max`).
#[inline(always)]
pub(super) fn max_abs_lanes<const C: usize>(rows: &[[LaneVec; C]]) -> LaneVec {
    let mut mx = ZERO;
    for row in rows {
        for v in row {
            for l in 0..LANES {
                // = f64::max here (mx is never NaN), in a form that vectorizes.
                let a = v[l].abs();
                mx[l] = if a > mx[l] { a } else { mx[l] };
            }
        }
    }
    mx
}

/// Per lane, the exact power-of-two rescaling of [`pow2_scale`]: (factor, exponent).
#[inline(always)]
pub(super) fn scales(mx: &LaneVec) -> (LaneVec, [i64; LANES]) {
    let mut inv = ONE;
    let mut e = [0i64; LANES];
    for l in 0..LANES {
        (inv[l], e[l]) = pow2_scale(mx[l]);
    }
    (inv, e)
}

/// Lane vectors as AVX-512 registers: [`LANES`] / 8 of them, so that independent
/// chains of the latency-bound steps (the QR's reflectors) run side by side.
#[cfg(target_arch = "x86_64")]
pub(super) mod avx512 {
    use super::{LaneVec, LANES};
    use std::arch::x86_64::*;
    /// Registers per lane vector.
    pub const REGS: usize = LANES / 8;
    /// A lane mask: bit l for lane l.
    pub type LaneMask = u16;
    const _: () = assert!(LANES == 8 * REGS && LANES <= LaneMask::BITS as usize);

    /// The lanes of one LaneVec in registers. Every method is an intrinsic per register,
    /// usable only inlined into code compiled for AVX-512F and FMA.
    #[derive(Clone, Copy)]
    pub struct LaneRegs(pub [__m512d; REGS]);

    #[inline(always)]
    fn half(m: LaneMask, h: usize) -> __mmask8 {
        (m >> (8 * h)) as __mmask8
    }

    // SAFETY (every method): callers are compiled for AVX-512F and FMA (see the
    // type), and a LaneVec holds LANES f64 aligned to 64 bytes.
    impl LaneRegs {
        #[inline(always)]
        pub fn ld(v: &LaneVec) -> LaneRegs {
            LaneRegs(std::array::from_fn(|h| unsafe {
                _mm512_load_pd(v.0.as_ptr().add(8 * h))
            }))
        }
        #[inline(always)]
        pub fn st(self, v: &mut LaneVec) {
            for h in 0..REGS {
                unsafe { _mm512_store_pd(v.0.as_mut_ptr().add(8 * h), self.0[h]) };
            }
        }
        #[inline(always)]
        pub fn splat(x: f64) -> LaneRegs {
            LaneRegs([unsafe { _mm512_set1_pd(x) }; REGS])
        }
        #[inline(always)]
        fn zip(self, o: LaneRegs, f: impl Fn(__m512d, __m512d) -> __m512d) -> LaneRegs {
            LaneRegs(std::array::from_fn(|h| f(self.0[h], o.0[h])))
        }
        #[inline(always)]
        fn map(self, f: impl Fn(__m512d) -> __m512d) -> LaneRegs {
            LaneRegs(self.0.map(f))
        }
        #[inline(always)]
        pub fn add(self, o: LaneRegs) -> LaneRegs {
            self.zip(o, |a, b| unsafe { _mm512_add_pd(a, b) })
        }
        #[inline(always)]
        pub fn sub(self, o: LaneRegs) -> LaneRegs {
            self.zip(o, |a, b| unsafe { _mm512_sub_pd(a, b) })
        }
        #[inline(always)]
        pub fn mul(self, o: LaneRegs) -> LaneRegs {
            self.zip(o, |a, b| unsafe { _mm512_mul_pd(a, b) })
        }
        #[inline(always)]
        pub fn div(self, o: LaneRegs) -> LaneRegs {
            self.zip(o, |a, b| unsafe { _mm512_div_pd(a, b) })
        }
        /// max(self, o) per lane: o where either is NaN.
        #[inline(always)]
        pub fn max(self, o: LaneRegs) -> LaneRegs {
            self.zip(o, |a, b| unsafe { _mm512_max_pd(a, b) })
        }
        /// self · b + c, rounded once.
        #[inline(always)]
        pub fn fmadd(self, b: LaneRegs, c: LaneRegs) -> LaneRegs {
            LaneRegs(std::array::from_fn(|h| unsafe {
                _mm512_fmadd_pd(self.0[h], b.0[h], c.0[h])
            }))
        }
        #[inline(always)]
        pub fn sqrt(self) -> LaneRegs {
            self.map(|a| unsafe { _mm512_sqrt_pd(a) })
        }
        #[inline(always)]
        pub fn abs(self) -> LaneRegs {
            self.map(|a| unsafe { _mm512_abs_pd(a) })
        }
        /// −self (the sign bit flipped).
        #[inline(always)]
        pub fn neg(self) -> LaneRegs {
            self.map(|a| unsafe {
                _mm512_castsi512_pd(_mm512_xor_si512(
                    _mm512_castpd_si512(a),
                    _mm512_set1_epi64(i64::MIN),
                ))
            })
        }
        /// |self| with the sign of `sign` (self's sign bit must be clear).
        #[inline(always)]
        pub fn with_sign_of(self, sign: LaneRegs) -> LaneRegs {
            self.zip(sign, |a, s| unsafe {
                _mm512_castsi512_pd(_mm512_or_si512(
                    _mm512_castpd_si512(a),
                    _mm512_and_si512(_mm512_castpd_si512(s), _mm512_set1_epi64(i64::MIN)),
                ))
            })
        }
        /// Lane l from `b` where bit l of m is set, else from `a`.
        #[inline(always)]
        pub fn blend(m: LaneMask, a: LaneRegs, b: LaneRegs) -> LaneRegs {
            LaneRegs(std::array::from_fn(|h| unsafe {
                _mm512_mask_blend_pd(half(m, h), a.0[h], b.0[h])
            }))
        }
        /// The lanes where self ≠ 0 (NaN included, like `!=`).
        #[inline(always)]
        pub fn nonzero(self) -> LaneMask {
            (0..REGS).fold(0, |m, h| {
                let z = unsafe { _mm512_setzero_pd() };
                m | LaneMask::from(unsafe { _mm512_cmp_pd_mask::<_CMP_NEQ_UQ>(self.0[h], z) })
                    << (8 * h)
            })
        }
    }
}

/// Which kernels a lane-path function is compiled with (its `KERNEL` parameter): the
/// portable code, the AVX2 + FMA kernels, or the AVX-512F + FMA kernels. All three do
/// the same operations in the same order and give the same bits.
pub(super) const PORTABLE: u8 = 0;
pub(super) const AVX2: u8 = 1;
pub(super) const AVX512: u8 = 2;

/// The kernel the lane paths run on this CPU (what `bench phase` reports): `avx512`,
/// `avx2` or `portable`.
pub fn kernel_name() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        let fma = std::is_x86_feature_detected!("fma");
        if fma && std::is_x86_feature_detected!("avx512f") {
            return "avx512";
        }
        if fma && std::is_x86_feature_detected!("avx2") {
            return "avx2";
        }
    }
    "portable"
}

/// Lane vectors four at a time in AVX2 registers: with sixteen 256-bit registers, the
/// kernels work on one group of four lanes at a time (an output row's accumulators, or
/// a bulge-chase step's reflector and three rows, fit in registers), group after group.
#[cfg(target_arch = "x86_64")]
pub(super) mod avx2 {
    use super::{LaneVec, LANES};
    use std::arch::x86_64::*;
    /// Lanes per register.
    pub const WIDTH: usize = 4;
    /// Register groups per lane vector.
    pub const GROUPS: usize = LANES / WIDTH;

    /// Lanes 4g..4g + 4 of a LaneVec. Every method is an intrinsic, usable only inlined
    /// into code compiled for AVX2 and FMA.
    #[derive(Clone, Copy)]
    pub struct Quad(pub __m256d);
    /// A lane mask in a register (all bits of a lane set or clear).
    #[derive(Clone, Copy)]
    pub struct Mask(pub __m256d);

    // SAFETY (every method): callers are compiled for AVX2 and FMA, and a LaneVec
    // holds LANES f64 aligned to 64 bytes (so 4g lanes on are 32-byte aligned).
    impl Quad {
        #[inline(always)]
        pub fn ld(v: &LaneVec, g: usize) -> Quad {
            debug_assert!(g < GROUPS);
            Quad(unsafe { _mm256_load_pd(v.0.as_ptr().add(WIDTH * g)) })
        }
        #[inline(always)]
        pub fn st(self, v: &mut LaneVec, g: usize) {
            debug_assert!(g < GROUPS);
            unsafe { _mm256_store_pd(v.0.as_mut_ptr().add(WIDTH * g), self.0) }
        }
        #[inline(always)]
        pub fn splat(x: f64) -> Quad {
            Quad(unsafe { _mm256_set1_pd(x) })
        }
        #[inline(always)]
        pub fn add(self, o: Quad) -> Quad {
            Quad(unsafe { _mm256_add_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn sub(self, o: Quad) -> Quad {
            Quad(unsafe { _mm256_sub_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn mul(self, o: Quad) -> Quad {
            Quad(unsafe { _mm256_mul_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn div(self, o: Quad) -> Quad {
            Quad(unsafe { _mm256_div_pd(self.0, o.0) })
        }
        /// max(self, o) per lane: o where either is NaN (as `_mm512_max_pd`).
        #[inline(always)]
        pub fn max(self, o: Quad) -> Quad {
            Quad(unsafe { _mm256_max_pd(self.0, o.0) })
        }
        /// self · b + c, rounded once.
        #[inline(always)]
        pub fn fmadd(self, b: Quad, c: Quad) -> Quad {
            Quad(unsafe { _mm256_fmadd_pd(self.0, b.0, c.0) })
        }
        #[inline(always)]
        pub fn sqrt(self) -> Quad {
            Quad(unsafe { _mm256_sqrt_pd(self.0) })
        }
        #[inline(always)]
        pub fn abs(self) -> Quad {
            Quad(unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) })
        }
        /// −self (the sign bit flipped).
        #[inline(always)]
        pub fn neg(self) -> Quad {
            Quad(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
        }
        /// |self| with the sign of `sign` (self's sign bit must be clear).
        #[inline(always)]
        pub fn with_sign_of(self, sign: Quad) -> Quad {
            Quad(unsafe { _mm256_or_pd(self.0, _mm256_and_pd(sign.0, _mm256_set1_pd(-0.0))) })
        }
        /// Lane from `b` where `m` is set, else from `a`.
        #[inline(always)]
        pub fn blend(m: Mask, a: Quad, b: Quad) -> Quad {
            Quad(unsafe { _mm256_blendv_pd(a.0, b.0, m.0) })
        }
        /// The lanes where self ≠ 0 (NaN included, like `!=`).
        #[inline(always)]
        pub fn nonzero(self) -> Mask {
            Mask(unsafe { _mm256_cmp_pd::<_CMP_NEQ_UQ>(self.0, _mm256_setzero_pd()) })
        }
    }

    impl Mask {
        /// Lanes 4g..4g + 4 of a bit mask (bit l for lane l).
        #[inline(always)]
        pub fn of(bits: super::avx512::LaneMask, g: usize) -> Mask {
            let b = i64::from((bits >> (WIDTH * g)) & 0xf);
            unsafe {
                let sel = _mm256_set_epi64x(8, 4, 2, 1);
                let v = _mm256_and_si256(_mm256_set1_epi64x(b), sel);
                Mask(_mm256_castsi256_pd(_mm256_cmpeq_epi64(v, sel)))
            }
        }
        #[inline(always)]
        pub fn and(self, o: Mask) -> Mask {
            Mask(unsafe { _mm256_and_pd(self.0, o.0) })
        }
        /// Whether any lane is set.
        #[inline(always)]
        pub fn any(self) -> bool {
            unsafe { _mm256_movemask_pd(self.0) != 0 }
        }
    }
}

/// The lanes where `f` holds, as bits (bit l for lane l).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) fn lane_bits(f: impl Fn(usize) -> bool) -> avx512::LaneMask {
    (0..LANES).fold(0, |m, l| m | (avx512::LaneMask::from(f(l)) << l))
}

/// Whether a test can compare the AVX2 kernels with the portable code on this CPU
/// (AVX2 and FMA detected); as [`avx512_kernels_testable`], a skip fails where the
/// comparison was required (`CROSSNORM_REQUIRE_SIMD_TESTS=1`, or `CI` on a CPU whose
/// /proc/cpuinfo lists avx2).
#[cfg(test)]
pub(super) fn avx2_kernels_testable(test: &str) -> bool {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        return true;
    }
    let env_set = |name: &str| std::env::var_os(name).is_some_and(|v| !v.is_empty());
    let cpuinfo_lists = std::fs::read_to_string("/proc/cpuinfo")
        .is_ok_and(|s| s.split_whitespace().any(|w| w == "avx2"));
    let required = std::env::var("CROSSNORM_REQUIRE_SIMD_TESTS").is_ok_and(|v| v == "1")
        || (env_set("CI") && cpuinfo_lists);
    assert!(
        !required,
        "{test}: the AVX2 kernels were required to be tested (CROSSNORM_REQUIRE_SIMD_TESTS=1, \
         or CI on a CPU listing avx2) but AVX2/FMA is not usable here"
    );
    eprintln!("{test}: SKIPPED the AVX2 comparison: this CPU has no AVX2/FMA");
    false
}

/// Whether a test can compare the AVX-512 kernels with the portable code on this CPU
/// (AVX-512F and FMA detected). Where it cannot, the skip is reported on stderr, and
/// the test fails if the comparison was required: `CROSSNORM_REQUIRE_SIMD_TESTS=1`
/// (scripts/test.sh sets it when /proc/cpuinfo lists avx512f), or `CI` set on a CPU
/// whose /proc/cpuinfo lists avx512f. Without this a CPU lacking the feature would
/// compare the portable code with itself and pass silently.
#[cfg(test)]
pub(super) fn avx512_kernels_testable(test: &str) -> bool {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma") {
        return true;
    }
    let env_set = |name: &str| std::env::var_os(name).is_some_and(|v| !v.is_empty());
    let cpuinfo_lists = std::fs::read_to_string("/proc/cpuinfo")
        .is_ok_and(|s| s.split_whitespace().any(|w| w == "avx512f"));
    let required = std::env::var("CROSSNORM_REQUIRE_SIMD_TESTS").is_ok_and(|v| v == "1")
        || (env_set("CI") && cpuinfo_lists);
    assert!(
        !required,
        "{test}: the AVX-512 kernels were required to be tested (CROSSNORM_REQUIRE_SIMD_TESTS=1, \
         or CI on a CPU listing avx512f) but AVX-512F/FMA is not usable here"
    );
    eprintln!("{test}: SKIPPED the AVX-512 comparison: this CPU has no AVX-512F/FMA");
    false
}
