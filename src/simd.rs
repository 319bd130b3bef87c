//! Helpers below every numeric module: a matrix column as a slice ([`col`]) and the
//! widest SIMD the CPU has for a closure ([`widest_simd`]). A leaf: used by the
//! network layers (`nn`) and the linear solver (`linear::solve`), using neither.

use faer::MatRef;

/// Column `j` of `m` as a contiguous slice.
#[track_caller]
pub(crate) fn col<T>(m: MatRef<'_, T>, j: usize) -> &[T] {
    m.col(j)
        .try_as_col_major()
        .expect("nn layers need inputs with unit row stride (a Mat or a sub-view of one)")
        .as_slice()
}

/// Runs `f` compiled for AVX-512 (else AVX2) where the CPU has it, else as built.
///
/// For the element-wise passes of the layers, optimizers and solver (the binary is built for
/// baseline x86-64, whose SSE2 processes 4 floats at once). Each element's arithmetic is
/// the same scalar sequence whatever the width (IEEE add, multiply, divide and square
/// root are exact to the lane, Rust never fuses a multiply and an add, and the
/// reductions fix their order with explicit partial sums), so the result is
/// bit-identical to the plain build; only the number of lanes per instruction changes.
/// `f` should be an `#[inline(always)]` closure so that its body is compiled inside
/// the feature-enabled function.
#[inline(always)]
pub(crate) fn widest_simd<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f")]
        unsafe fn wide<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        #[target_feature(enable = "avx2")]
        unsafe fn medium<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has the instructions the function was compiled for.
            return unsafe { wide(f) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: as above.
            return unsafe { medium(f) };
        }
    }
    f()
}
