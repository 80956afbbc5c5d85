//! The one safe door to the `gemm` crate (the matrix multiply candle itself uses).
//!
//! `gemm::gemm` takes raw pointers and strides; [`matmul`] takes slices, checks that every
//! element the strides can reach lies inside its slice, and only then calls it. This is the
//! only `unsafe` in [`crate::nets`] besides the SIMD kernels of [`super::direct_conv`], which
//! check their bounds the same way before each register tile.

use candle_core::{Result, WithDType};

/// A dense matrix view: `rows × cols`, element `(r, c)` at `r * rs + c * cs` of a slice.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Mat {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// Row stride (elements).
    pub rs: usize,
    /// Column stride (elements).
    pub cs: usize,
}

impl Mat {
    /// A row-major `rows × cols` matrix.
    pub(crate) fn row_major(rows: usize, cols: usize) -> Mat {
        Mat {
            rows,
            cols,
            rs: cols,
            cs: 1,
        }
    }

    /// The transpose of a row-major `rows × cols` matrix, seen as `cols × rows`.
    pub(crate) fn transposed_of_row_major(rows: usize, cols: usize) -> Mat {
        Mat {
            rows: cols,
            cols: rows,
            rs: 1,
            cs: cols,
        }
    }

    /// Number of slice elements this view needs (one past the largest index).
    fn extent(&self) -> usize {
        if self.rows == 0 || self.cols == 0 {
            0
        } else {
            (self.rows - 1) * self.rs + (self.cols - 1) * self.cs + 1
        }
    }
}

/// How many threads one `gemm` call may use (its own split, on the current rayon pool).
pub(crate) fn parallelism(threads: usize) -> gemm::Parallelism {
    if threads > 1 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    }
}

/// `dst = lhs · rhs` (or `dst += lhs · rhs` when `accumulate`), for f32 or f64.
///
/// Errors (instead of undefined behaviour) when the shapes disagree or a view reaches past
/// the end of its slice.
#[allow(clippy::too_many_arguments)] // three (slice, view) pairs + mode + threads
pub(crate) fn matmul<T: WithDType>(
    dst: &mut [T],
    d: Mat,
    lhs: &[T],
    l: Mat,
    rhs: &[T],
    r: Mat,
    accumulate: bool,
    threads: usize,
) -> Result<()> {
    match T::DTYPE {
        candle_core::DType::F32 | candle_core::DType::F64 => {}
        dt => candle_core::bail!("nets::gemm: unsupported dtype {dt:?} (f32 or f64 only)"),
    }
    if l.rows != d.rows || r.cols != d.cols || l.cols != r.rows {
        candle_core::bail!(
            "nets::gemm: shapes disagree: dst {}×{}, lhs {}×{}, rhs {}×{}",
            d.rows,
            d.cols,
            l.rows,
            l.cols,
            r.rows,
            r.cols
        );
    }
    for (name, view, len) in [
        ("dst", d, dst.len()),
        ("lhs", l, lhs.len()),
        ("rhs", r, rhs.len()),
    ] {
        if view.extent() > len {
            candle_core::bail!(
                "nets::gemm: {name} view {}×{} (strides {},{}) needs {} elements, slice has {len}",
                view.rows,
                view.cols,
                view.rs,
                view.cs,
                view.extent()
            );
        }
    }
    if d.rows == 0 || d.cols == 0 {
        return Ok(());
    }
    if l.cols == 0 {
        if !accumulate {
            dst.iter_mut().for_each(|v| *v = T::from_f64(0.0));
        }
        return Ok(());
    }
    let (alpha, beta) = (
        T::from_f64(if accumulate { 1.0 } else { 0.0 }),
        T::from_f64(1.0),
    );
    #[allow(unsafe_code)]
    // SAFETY: every index the three views can reach was checked against its slice above;
    // `dst` is a unique borrow, so it aliases neither input; T is f32 or f64 (checked).
    unsafe {
        gemm::gemm(
            d.rows,
            d.cols,
            l.cols,
            dst.as_mut_ptr(),
            d.cs as isize,
            d.rs as isize,
            accumulate,
            lhs.as_ptr(),
            l.cs as isize,
            l.rs as isize,
            rhs.as_ptr(),
            r.cs as isize,
            r.rs as isize,
            alpha,
            beta,
            false,
            false,
            false,
            parallelism(threads),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f64], b: &[f64], m: usize, k: usize, n: usize) -> Vec<f64> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum();
            }
        }
        c
    }

    #[test]
    fn matmul_matches_naive_with_transposed_views_and_accumulation() {
        let (m, k, n) = (5, 7, 3);
        let a: Vec<f64> = (0..m * k).map(|i| (i as f64 * 0.37).sin()).collect();
        let b: Vec<f64> = (0..k * n).map(|i| (i as f64 * 0.91).cos()).collect();
        let want = naive(&a, &b, m, k, n);
        let mut c = vec![0.0; m * n];
        matmul(
            &mut c,
            Mat::row_major(m, n),
            &a,
            Mat::row_major(m, k),
            &b,
            Mat::row_major(k, n),
            false,
            1,
        )
        .unwrap();
        for (x, y) in c.iter().zip(&want) {
            assert!((x - y).abs() < 1e-12);
        }
        // bᵀ stored row-major (n × k), read through a transposed view; accumulate onto c.
        let bt: Vec<f64> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
        matmul(
            &mut c,
            Mat::row_major(m, n),
            &a,
            Mat::row_major(m, k),
            &bt,
            Mat::transposed_of_row_major(n, k),
            true,
            2,
        )
        .unwrap();
        for (x, y) in c.iter().zip(&want) {
            assert!((x - 2.0 * y).abs() < 1e-12);
        }
    }

    #[test]
    fn matmul_rejects_views_past_the_slice() {
        let a = vec![0f32; 6];
        let b = vec![0f32; 5];
        let mut c = vec![0f32; 6];
        let err = matmul(
            &mut c,
            Mat::row_major(2, 3),
            &a,
            Mat::row_major(2, 3),
            &b,
            Mat::row_major(3, 3),
            false,
            1,
        );
        assert!(err.is_err());
        let err = matmul(
            &mut c,
            Mat::row_major(2, 3),
            &a,
            Mat::row_major(2, 2),
            &b,
            Mat::row_major(3, 3),
            false,
            1,
        );
        assert!(err.is_err());
    }
}
