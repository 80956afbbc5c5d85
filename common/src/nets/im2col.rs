//! im2col / col2im for NCHW images and the geometry of a 2-D convolution.
//!
//! Column matrix of one image: `K = c_in·kh·kw` rows (row `(c·kh + i)·kw + j` holds input
//! channel `c` shifted by kernel tap `(i, j)`), `N = h_out·w_out` columns. Several images can
//! share one column matrix side by side (image `t` in columns `t·N .. (t+1)·N`), so the
//! convolution of a chunk of images is one `W (c_out × K) · cols (K × g·N)` product.

use candle_core::{Result, WithDType};

/// Shapes of one 2-D convolution (square stride and padding, no dilation, no groups).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeom {
    /// Batch size.
    pub batch: usize,
    /// Input channels.
    pub c_in: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel height.
    pub kh: usize,
    /// Kernel width.
    pub kw: usize,
    /// Stride (both axes).
    pub stride: usize,
    /// Zero padding (both axes).
    pub padding: usize,
}

impl ConvGeom {
    /// Check the numbers and build the geometry; `x_dims` = (b, c, h, w), `w_dims` = (o, c, kh, kw).
    pub fn new(x_dims: &[usize], w_dims: &[usize], stride: usize, padding: usize) -> Result<Self> {
        let (&[batch, c_in, h, w], &[c_out, wc, kh, kw]) = (x_dims, w_dims) else {
            candle_core::bail!(
                "nets::conv2d: input must be (b,c,h,w) and weight (o,c,kh,kw), got {x_dims:?} and {w_dims:?}"
            );
        };
        if wc != c_in {
            candle_core::bail!("nets::conv2d: weight has {wc} input channels, input has {c_in}");
        }
        if stride == 0 {
            candle_core::bail!("nets::conv2d: stride must be at least 1");
        }
        if h + 2 * padding < kh || w + 2 * padding < kw {
            candle_core::bail!(
                "nets::conv2d: kernel {kh}×{kw} larger than padded input {}×{}",
                h + 2 * padding,
                w + 2 * padding
            );
        }
        Ok(ConvGeom {
            batch,
            c_in,
            h,
            w,
            c_out,
            kh,
            kw,
            stride,
            padding,
        })
    }

    /// Output height.
    pub fn h_out(&self) -> usize {
        (self.h + 2 * self.padding - self.kh) / self.stride + 1
    }

    /// Output width.
    pub fn w_out(&self) -> usize {
        (self.w + 2 * self.padding - self.kw) / self.stride + 1
    }

    /// Rows of the column matrix (`c_in·kh·kw`), also the row length of the flat weight.
    pub fn k(&self) -> usize {
        self.c_in * self.kh * self.kw
    }

    /// Output pixels per image (`h_out·w_out`).
    pub fn n(&self) -> usize {
        self.h_out() * self.w_out()
    }

    /// Elements of one input image.
    pub fn in_len(&self) -> usize {
        self.c_in * self.h * self.w
    }

    /// Elements of one output image.
    pub fn out_len(&self) -> usize {
        self.c_out * self.n()
    }

    /// A 1×1 stride-1 unpadded convolution: the input image already is its column matrix.
    pub fn is_pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.stride == 1 && self.padding == 0
    }

    /// Output columns `[lo, hi)` whose tap at kernel column `j` reads inside `0..w`.
    fn valid_cols(&self, j: usize) -> (usize, usize) {
        valid_range(self.w, self.w_out(), self.stride, self.padding, j)
    }

    /// Output rows `[lo, hi)` whose tap at kernel row `i` reads inside `0..h`.
    fn valid_rows(&self, i: usize) -> (usize, usize) {
        valid_range(self.h, self.h_out(), self.stride, self.padding, i)
    }
}

/// Outputs `o` in `[lo, hi)` with `0 <= o·s + t - p < len`.
fn valid_range(len: usize, out: usize, s: usize, p: usize, t: usize) -> (usize, usize) {
    let lo = if t >= p { 0 } else { (p - t).div_ceil(s) };
    let hi = if len + p > t {
        ((len + p - t - 1) / s + 1).min(out)
    } else {
        0
    };
    (lo.min(hi), hi)
}

/// Write the column matrix of one image `x` (c_in·h·w) into `cols`, whose rows are `ld` long,
/// starting at column `col0`.
pub(crate) fn im2col<T: WithDType>(g: &ConvGeom, x: &[T], cols: &mut [T], ld: usize, col0: usize) {
    let src = Phased::new(g, x);
    im2col_rows(g, &src, cols, ld, col0, 0, g.h_out());
}

/// One image's input, laid out for contiguous im2col copies: strided convolutions read
/// every s-th input column, so each input row is split into its s column phases first.
pub(crate) struct Phased<'a, T: Clone> {
    data: std::borrow::Cow<'a, [T]>,
    /// Elements per (phased) input row.
    row_len: usize,
    /// Elements per phase within a row (0 for stride 1: one phase).
    phase_len: usize,
}

impl<'a, T: WithDType> Phased<'a, T> {
    /// Phase the image `x` (c_in·h·w) of convolution `g` (a borrow for stride 1).
    pub(crate) fn new(g: &ConvGeom, x: &'a [T]) -> Self {
        let s = g.stride;
        if s == 1 {
            return Phased {
                data: std::borrow::Cow::Borrowed(x),
                row_len: g.w,
                phase_len: 0,
            };
        }
        let wp = g.w.div_ceil(s);
        let zero = T::from_f64(0.0);
        let mut v = Vec::with_capacity(g.c_in * g.h * s * wp);
        for row in x.chunks(g.w).take(g.c_in * g.h) {
            if s == 2 {
                // The even columns, then the odd ones (pairs: no strided iterator, so the
                // copy vectorises), each phase padded to `wp` with a zero.
                let pairs = row.chunks_exact(2);
                let last = pairs.remainder().first().copied();
                v.extend(pairs.clone().map(|p| p[0]));
                v.extend(last);
                v.extend(pairs.map(|p| p[1]));
                v.extend(last.map(|_| zero));
            } else {
                for ph in 0..s {
                    let n = row.len().saturating_sub(ph).div_ceil(s);
                    v.extend(row.iter().skip(ph).step_by(s));
                    v.extend(std::iter::repeat_n(zero, wp - n));
                }
            }
        }
        v.resize(g.c_in * g.h * s * wp, zero);
        Phased {
            data: std::borrow::Cow::Owned(v),
            row_len: s * wp,
            phase_len: wp,
        }
    }
}

/// Write the columns of output rows `r0 .. r1` of one (phased) image into `cols` (rows `ld`
/// long; output pixel `(oy, ox)` goes to column `col0 + (oy - r0)·w_out + ox`).
pub(crate) fn im2col_rows<T: WithDType>(
    g: &ConvGeom,
    x: &Phased<'_, T>,
    cols: &mut [T],
    ld: usize,
    col0: usize,
    r0: usize,
    r1: usize,
) {
    let (w_out, s, p) = (g.w_out(), g.stride, g.padding);
    let n = (r1 - r0) * w_out;
    let zero = T::from_f64(0.0);
    let (src_all, row_len) = (&x.data[..], x.row_len);
    for c in 0..g.c_in {
        let plane = &src_all[c * g.h * row_len..(c + 1) * g.h * row_len];
        for i in 0..g.kh {
            let (ylo, yhi) = g.valid_rows(i);
            let lo = ylo.clamp(r0, r1);
            let hi = yhi.clamp(lo, r1);
            for j in 0..g.kw {
                let row = (c * g.kh + i) * g.kw + j;
                let dst = &mut cols[row * ld + col0..row * ld + col0 + n];
                let (xlo, xhi) = g.valid_cols(j);
                dst[..(lo - r0) * w_out].fill(zero);
                dst[(hi - r0) * w_out..].fill(zero);
                // Input column of output column ox: ox·s + q = (ox + base)·s + phase.
                let q = j as isize - p as isize;
                let (phase, base) = (q.rem_euclid(s as isize) as usize, q.div_euclid(s as isize));
                for oy in lo..hi {
                    let src = &plane[(oy * s + i - p) * row_len..][..row_len];
                    let d = &mut dst[(oy - r0) * w_out..(oy - r0 + 1) * w_out];
                    d[..xlo].fill(zero);
                    d[xhi..].fill(zero);
                    if xlo == xhi {
                        continue;
                    }
                    let from = (phase * x.phase_len) as isize + xlo as isize + base;
                    let from = from as usize;
                    d[xlo..xhi].copy_from_slice(&src[from..from + (xhi - xlo)]);
                }
            }
        }
    }
}

/// Add the column matrix `cols` (rows `ld` long, this image from column `col0`) back onto
/// the image `dx` (c_in·h·w): the adjoint of [`im2col`].
pub(crate) fn col2im<T: WithDType>(g: &ConvGeom, cols: &[T], ld: usize, col0: usize, dx: &mut [T]) {
    col2im_rows(g, cols, ld, col0, 0, g.h_out(), dx);
}

/// Add the columns of output rows `r0 .. r1` (laid out as [`im2col_rows`] writes them) back
/// onto the image `dx`: the adjoint of [`im2col_rows`] (on the unphased image).
pub(crate) fn col2im_rows<T: WithDType>(
    g: &ConvGeom,
    cols: &[T],
    ld: usize,
    col0: usize,
    r0: usize,
    r1: usize,
    dx: &mut [T],
) {
    let (w_out, s, p) = (g.w_out(), g.stride, g.padding);
    let n = (r1 - r0) * w_out;
    for c in 0..g.c_in {
        let plane = &mut dx[c * g.h * g.w..(c + 1) * g.h * g.w];
        for i in 0..g.kh {
            let (ylo, yhi) = g.valid_rows(i);
            let lo = ylo.clamp(r0, r1);
            let hi = yhi.clamp(lo, r1);
            for j in 0..g.kw {
                let row = (c * g.kh + i) * g.kw + j;
                let src = &cols[row * ld + col0..row * ld + col0 + n];
                let (xlo, xhi) = g.valid_cols(j);
                if xlo == xhi {
                    continue;
                }
                for oy in lo..hi {
                    let d = &mut plane[(oy * s + i - p) * g.w..][..g.w];
                    let srow = &src[(oy - r0) * w_out..(oy - r0 + 1) * w_out];
                    if s == 1 {
                        let d = &mut d[xlo + j - p..xhi + j - p];
                        for (a, &b) in d.iter_mut().zip(&srow[xlo..xhi]) {
                            *a += b;
                        }
                    } else {
                        let to = d[xlo * s + j - p..].iter_mut().step_by(s);
                        for (a, &b) in to.zip(&srow[xlo..xhi]) {
                            *a += b;
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Direct definition of one column-matrix entry.
    fn entry(g: &ConvGeom, x: &[f64], row: usize, col: usize) -> f64 {
        let (c, i, j) = (row / (g.kh * g.kw), row / g.kw % g.kh, row % g.kw);
        let (oy, ox) = (col / g.w_out(), col % g.w_out());
        let iy = (oy * g.stride + i) as isize - g.padding as isize;
        let ix = (ox * g.stride + j) as isize - g.padding as isize;
        if iy < 0 || ix < 0 || iy >= g.h as isize || ix >= g.w as isize {
            0.0
        } else {
            x[(c * g.h + iy as usize) * g.w + ix as usize]
        }
    }

    proptest! {
        #[test]
        fn im2col_matches_definition_and_col2im_is_its_adjoint(
            c in 1usize..4, h in 1usize..9, w in 1usize..9, k in 1usize..6,
            stride in 1usize..4, padding in 0usize..4, ld_extra in 0usize..3, seed in 0u64..1000,
        ) {
            prop_assume!(h + 2 * padding >= k && w + 2 * padding >= k);
            let g = ConvGeom::new(&[1, c, h, w], &[1, c, k, k], stride, padding).unwrap();
            let (kk, n) = (g.k(), g.n());
            let x: Vec<f64> = (0..g.in_len()).map(|i| ((i as u64 * 7919 + seed) % 97) as f64 - 48.0).collect();
            let ld = n + ld_extra;
            let mut cols = vec![f64::NAN; kk * ld];
            im2col(&g, &x, &mut cols, ld, ld_extra);
            for r in 0..kk {
                for col in 0..n {
                    prop_assert_eq!(cols[r * ld + ld_extra + col], entry(&g, &x, r, col));
                }
            }
            // <im2col(x), y> == <x, col2im(y)> for any y.
            let y: Vec<f64> = (0..kk * ld).map(|i| ((i as u64 * 31 + seed) % 13) as f64 - 6.0).collect();
            let mut back = vec![0.0; g.in_len()];
            col2im(&g, &y, ld, ld_extra, &mut back);
            let lhs: f64 = (0..kk).flat_map(|r| (0..n).map(move |col| (r, col)))
                .map(|(r, col)| cols[r * ld + ld_extra + col] * y[r * ld + ld_extra + col]).sum();
            let rhs: f64 = x.iter().zip(&back).map(|(a, b)| a * b).sum();
            prop_assert_eq!(lhs, rhs);
        }

        #[test]
        fn im2col_of_row_ranges_matches_the_whole_matrix(
            c in 1usize..4, h in 1usize..9, w in 1usize..9, k in 1usize..6,
            stride in 1usize..4, padding in 0usize..4, split in 0usize..9, seed in 0u64..1000,
        ) {
            prop_assume!(h + 2 * padding >= k && w + 2 * padding >= k);
            let g = ConvGeom::new(&[1, c, h, w], &[1, c, k, k], stride, padding).unwrap();
            let (kk, n, wo) = (g.k(), g.n(), g.w_out());
            let x: Vec<f64> = (0..g.in_len()).map(|i| ((i as u64 * 7919 + seed) % 97) as f64 - 48.0).collect();
            let mut whole = vec![f64::NAN; kk * n];
            im2col(&g, &x, &mut whole, n, 0);
            let r = split.min(g.h_out());
            let src = Phased::new(&g, &x);
            let (na, nb) = (r * wo, n - r * wo);
            let mut a = vec![f64::NAN; kk * na];
            let mut b = vec![f64::NAN; kk * nb];
            im2col_rows(&g, &src, &mut a, na, 0, 0, r);
            im2col_rows(&g, &src, &mut b, nb, 0, r, g.h_out());
            for row in 0..kk {
                prop_assert_eq!(&whole[row * n..row * n + na], &a[row * na..(row + 1) * na]);
                prop_assert_eq!(&whole[row * n + na..(row + 1) * n], &b[row * nb..(row + 1) * nb]);
            }
            // col2im of the pieces adds up to col2im of the whole matrix.
            let mut back_whole = vec![0.0; g.in_len()];
            col2im(&g, &whole, n, 0, &mut back_whole);
            let mut back = vec![0.0; g.in_len()];
            col2im_rows(&g, &a, na, 0, 0, r, &mut back);
            col2im_rows(&g, &b, nb, 0, r, g.h_out(), &mut back);
            prop_assert_eq!(back, back_whole);
        }
    }
}
