//! Batch-to-matrix helpers: rows of a replay batch as a matrix, and the column and row
//! concatenations of the critic inputs cat(s, a) and [off; on]. The `*_into` forms
//! write into a caller-owned matrix, reallocating only when the shape changes.

use super::{copy_of, reshape, Float};
use faer::{Mat, MatRef};

/// An owned copy of `x` (faer's `to_owned` copies element by element, far slower).
pub fn copy<T: Float>(x: MatRef<'_, T>) -> Mat<T> {
    copy_of(x)
}

/// Row-major `n × width` data as a matrix.
pub fn rows_to_mat<T: Float>(data: &[T], n: usize, width: usize) -> Mat<T> {
    let mut out = Mat::new();
    rows_into(data, n, width, &mut out);
    out
}

/// Row-major `n × width` data into `out` (column-major).
pub fn rows_into<T: Float>(data: &[T], n: usize, width: usize, out: &mut Mat<T>) {
    assert_eq!(
        data.len(),
        n * width,
        "rows_into: {n} × {width} rows expected"
    );
    reshape(out, n, width);
    for j in 0..width {
        for (i, o) in out.col_as_slice_mut(j).iter_mut().enumerate() {
            *o = data[i * width + j];
        }
    }
}

/// `[a | b]`: the columns of `a` then those of `b` (e.g. cat(s, a)).
pub fn hcat<T: Float>(a: MatRef<'_, T>, b: MatRef<'_, T>) -> Mat<T> {
    let mut out = Mat::new();
    hcat_into(a, b, &mut out);
    out
}

/// [`hcat`] into `out`.
pub fn hcat_into<T: Float>(a: MatRef<'_, T>, b: MatRef<'_, T>, out: &mut Mat<T>) {
    assert_eq!(a.nrows(), b.nrows(), "hcat: row counts differ");
    reshape(out, a.nrows(), a.ncols() + b.ncols());
    out.as_mut().subcols_mut(0, a.ncols()).copy_from(a);
    out.as_mut().subcols_mut(a.ncols(), b.ncols()).copy_from(b);
}

/// `[a; b]`: the rows of `a` then those of `b` (the concatenated batch [off; on]).
pub fn vcat<T: Float>(a: MatRef<'_, T>, b: MatRef<'_, T>) -> Mat<T> {
    let mut out = Mat::new();
    vcat_into(a, b, &mut out);
    out
}

/// [`vcat`] into `out`.
pub fn vcat_into<T: Float>(a: MatRef<'_, T>, b: MatRef<'_, T>, out: &mut Mat<T>) {
    assert_eq!(a.ncols(), b.ncols(), "vcat: column counts differ");
    reshape(out, a.nrows() + b.nrows(), a.ncols());
    out.as_mut().subrows_mut(0, a.nrows()).copy_from(a);
    out.as_mut().subrows_mut(a.nrows(), b.nrows()).copy_from(b);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn concatenations_and_rows() {
        let a = rows_to_mat(&[1.0f32, 2.0, 3.0, 4.0], 2, 2);
        assert_eq!(a, faer::mat![[1.0f32, 2.0], [3.0, 4.0]]);
        let b = faer::mat![[5.0f32], [6.0]];
        assert_eq!(
            hcat(a.as_ref(), b.as_ref()),
            faer::mat![[1.0f32, 2.0, 5.0], [3.0, 4.0, 6.0]]
        );
        let mut out = Mat::new();
        vcat_into(a.as_ref(), a.as_ref(), &mut out);
        assert_eq!(out.shape(), (4, 2));
        assert_eq!(out[(3, 1)], 4.0);
    }
}
