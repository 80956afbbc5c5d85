//! 2-D convolution as candle custom ops: im2col + gemm forward, and a backward of its own
//! (weight gradient = dy · im2col(x)ᵀ, input gradient = col2im(Wᵀ · dy)).
//!
//! Images are processed in chunks: a chunk of `g` images shares one column matrix
//! `K × g·N`, so small feature maps still give the gemm a wide right-hand side. With more
//! chunks than threads the chunks run in parallel (one single-threaded gemm each); otherwise
//! the chunks run in turn and each gemm gets all the threads.

use candle_core::backend::BackendStorage;
use candle_core::{
    CpuStorage, CustomOp2, CustomOp3, DType, Layout, Result, Shape, Tensor, WithDType,
};
use rayon::prelude::*;
use std::cell::RefCell;
use std::thread::LocalKey;

use super::direct_conv;
use super::gemm::{Mat, matmul};
use super::im2col::{ConvGeom, Phased, col2im, col2im_rows, im2col, im2col_rows};

/// Aim for at least this many columns (images × output pixels) in one gemm.
const TARGET_COLS: usize = 2048;

/// Output columns per gemm call in the forward product.
const FWD_TILE: usize = 256;

/// Layers with fewer output channels than this take the row-tiled path (see
/// [`tiled_rows`]): their gemm does only 2·c_out FLOP per column element, so a column
/// matrix larger than the cache makes them memory-bound.
pub(crate) const FEW_CHANNELS: usize = 32;

/// Elements of one column tile of the row-tiled path (1 MiB of f32: stays in L2).
const TILE_ELEMS: usize = 1 << 18;

/// Output rows per column tile of the row-tiled path, or `None` where the whole-chunk
/// column matrix is used (many output channels, or a pointwise convolution).
fn tiled_rows(g: &ConvGeom) -> Option<usize> {
    if g.c_out >= FEW_CHANNELS || g.is_pointwise() {
        return None;
    }
    Some((TILE_ELEMS / (g.k() * g.w_out()).max(1)).clamp(1, g.h_out().max(1)))
}

/// Run `f(image, out_image, gemm_threads)` over the images of `out` (`len` elements each):
/// in parallel with single-threaded gemms when there are at least as many images as
/// threads, otherwise in turn with all threads per gemm.
fn for_images<T: Elem, F>(out: &mut [T], len: usize, threads: usize, f: F) -> Result<()>
where
    F: Fn(usize, &mut [T], usize) -> Result<()> + Sync + Send,
{
    let images = out.len() / len.max(1);
    if threads > 1 && images >= threads {
        out.par_chunks_mut(len)
            .enumerate()
            .try_for_each(|(b, o)| f(b, o, 1))
    } else {
        out.chunks_mut(len)
            .enumerate()
            .try_for_each(|(b, o)| f(b, o, threads))
    }
}

/// Call `f(r0, r1, cols)` for each tile of `rows` output rows of image `xb`, `cols` holding
/// that tile's column matrix (`K × (r1 - r0)·w_out`, row-major).
fn for_row_tiles<T: Elem>(
    g: &ConvGeom,
    xb: &[T],
    rows: usize,
    mut f: impl FnMut(usize, usize, &[T]) -> Result<()>,
) -> Result<()> {
    let (k, wo, ho) = (g.k(), g.w_out(), g.h_out());
    let src = Phased::new(g, xb);
    with_scratch(0, k * rows * wo, |buf: &mut [T]| {
        let mut r0 = 0;
        while r0 < ho {
            let r1 = (r0 + rows).min(ho);
            let t = (r1 - r0) * wo;
            im2col_rows(g, &src, buf, t, 0, r0, r1);
            f(r0, r1, &buf[..k * t])?;
            r0 = r1;
        }
        Ok(())
    })
}

/// Forward of the row-tiled path: per image, per tile of output rows, im2col the tile into
/// a cache-sized buffer and multiply it straight into the output.
fn conv_forward_tiled<T: Elem>(
    g: &ConvGeom,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    rows: usize,
    threads: usize,
) -> Result<Vec<T>> {
    let (k, n, ol, il, wo, co) = (g.k(), g.n(), g.out_len(), g.in_len(), g.w_out(), g.c_out);
    let mut out = vec![T::from_f64(0.0); g.batch * ol];
    if out.is_empty() {
        return Ok(out);
    }
    for_images(&mut out, ol, threads, |b, ob, gt| {
        for_row_tiles(g, &x[b * il..(b + 1) * il], rows, |r0, r1, cols| {
            let t = (r1 - r0) * wo;
            let dst = &mut ob[r0 * wo..];
            if let Some(bv) = bias {
                for (o, &v) in bv.iter().enumerate() {
                    dst[o * n..o * n + t].fill(v);
                }
            }
            let dm = Mat {
                rows: co,
                cols: t,
                rs: n,
                cs: 1,
            };
            let wm = Mat::row_major(co, k);
            matmul(
                dst,
                dm,
                w,
                wm,
                cols,
                Mat::row_major(k, t),
                bias.is_some(),
                gt,
            )
        })
    })?;
    Ok(out)
}

/// Input gradient of the row-tiled path: per image, per tile of output rows,
/// `dcols_tile = Wᵀ · dy_tile` into a cache-sized buffer, then col2im of the tile.
fn conv_input_grad_tiled<T: Elem>(
    g: &ConvGeom,
    dy: &[T],
    w: &[T],
    rows: usize,
    threads: usize,
) -> Result<Vec<T>> {
    let (k, n, ol, il, wo, ho, co) = (
        g.k(),
        g.n(),
        g.out_len(),
        g.in_len(),
        g.w_out(),
        g.h_out(),
        g.c_out,
    );
    let mut dx = vec![T::from_f64(0.0); g.batch * il];
    if dx.is_empty() {
        return Ok(dx);
    }
    let wt = Mat::transposed_of_row_major(co, k);
    for_images(&mut dx, il, threads, |b, dxb, gt| {
        let dyb = &dy[b * ol..(b + 1) * ol];
        with_scratch(2, k * rows * wo, |buf: &mut [T]| {
            let mut r0 = 0;
            while r0 < ho {
                let r1 = (r0 + rows).min(ho);
                let t = (r1 - r0) * wo;
                let gm = Mat {
                    rows: co,
                    cols: t,
                    rs: n,
                    cs: 1,
                };
                let dcols = &mut buf[..k * t];
                matmul(
                    dcols,
                    Mat::row_major(k, t),
                    w,
                    wt,
                    &dyb[r0 * wo..],
                    gm,
                    false,
                    gt,
                )?;
                col2im_rows(g, dcols, t, 0, r0, r1, dxb);
                r0 = r1;
            }
            Ok(())
        })
    })?;
    Ok(dx)
}

/// Weight gradient of the row-tiled path: `dW += dy_tile · cols_tileᵀ` tile by tile.
fn conv_weight_grad_tiled<T: Elem>(
    g: &ConvGeom,
    x: &[T],
    dy: &[T],
    with_bias: bool,
    rows: usize,
    threads: usize,
) -> Result<Vec<T>> {
    let (k, n, ol, il, wo, co) = (g.k(), g.n(), g.out_len(), g.in_len(), g.w_out(), g.c_out);
    let len = co * k + if with_bias { co } else { 0 };
    let zero = T::from_f64(0.0);
    let step = |mut acc: Vec<T>, b: usize, gt: usize| -> Result<Vec<T>> {
        let dyb = &dy[b * ol..(b + 1) * ol];
        let (dw, db) = acc.split_at_mut(co * k);
        for_row_tiles(g, &x[b * il..(b + 1) * il], rows, |r0, r1, cols| {
            let t = (r1 - r0) * wo;
            let gm = Mat {
                rows: co,
                cols: t,
                rs: n,
                cs: 1,
            };
            let colst = Mat::transposed_of_row_major(k, t);
            matmul(
                dw,
                Mat::row_major(co, k),
                &dyb[r0 * wo..],
                gm,
                cols,
                colst,
                true,
                gt,
            )
        })?;
        if with_bias {
            for (s, row) in db.iter_mut().zip(dyb.chunks(n)) {
                *s += row.iter().fold(zero, |a, &v| a + v);
            }
        }
        Ok(acc)
    };
    if threads > 1 && g.batch >= threads {
        (0..g.batch)
            .into_par_iter()
            .try_fold(|| vec![zero; len], |acc, b| step(acc, b, 1))
            .try_reduce(
                || vec![zero; len],
                |mut a, b| {
                    a.iter_mut().zip(&b).for_each(|(x, &y)| *x += y);
                    Ok(a)
                },
            )
    } else {
        (0..g.batch).try_fold(vec![zero; len], |acc, b| step(acc, b, threads))
    }
}

/// The contiguous slice a layout covers, or an error naming the op.
pub(crate) fn contiguous_slice<'a, T: WithDType>(
    op: &str,
    s: &'a CpuStorage,
    l: &Layout,
) -> Result<&'a [T]> {
    let data = s.as_slice::<T>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!(
            "{op}: input must be contiguous, got strides {:?}",
            l.stride()
        ),
    }
}

/// The compute threads of this process, as candle counts them.
pub(crate) fn compute_threads() -> usize {
    candle_core::utils::get_num_threads().max(1)
}

/// How the batch is cut into gemm chunks.
#[derive(Debug, Clone, Copy)]
struct Plan {
    /// Images per chunk (the last chunk may have fewer).
    per: usize,
    /// Number of chunks.
    chunks: usize,
    /// Run chunks in parallel (single-threaded gemms) rather than in turn.
    parallel: bool,
    /// Threads each gemm may use.
    gemm_threads: usize,
}

fn plan(g: &ConvGeom, threads: usize) -> Plan {
    let per = TARGET_COLS.div_ceil(g.n().max(1)).clamp(1, g.batch.max(1));
    let chunks = g.batch.div_ceil(per);
    let parallel = threads > 1 && chunks >= threads;
    Plan {
        per,
        chunks,
        parallel,
        gemm_threads: if parallel { 1 } else { threads },
    }
}

/// Run `f(chunk_index, chunk, gemm_threads)` over `data` cut into `chunk_len` pieces.
fn for_chunks<T: Elem, F>(data: &mut [T], chunk_len: usize, p: Plan, f: F) -> Result<()>
where
    F: Fn(usize, &mut [T], usize) -> Result<()> + Sync + Send,
{
    if p.parallel {
        data.par_chunks_mut(chunk_len)
            .enumerate()
            .try_for_each(|(i, c)| f(i, c, p.gemm_threads))
    } else {
        data.chunks_mut(chunk_len)
            .enumerate()
            .try_for_each(|(i, c)| f(i, c, p.gemm_threads))
    }
}

/// Element types of the fast convolution, each with per-thread scratch buffers.
pub(crate) trait Elem: WithDType {
    /// This thread's scratch buffers (column matrix, gradient rows, temporary product).
    fn scratch() -> &'static LocalKey<[RefCell<Vec<Self>>; 3]>;

    /// The direct path's forward where it applies to this type and geometry
    /// ([`direct_conv`]), else `None`.
    fn direct_forward(
        _g: &ConvGeom,
        _x: &[Self],
        _w: &[Self],
        _bias: Option<&[Self]>,
        _threads: usize,
    ) -> Option<Result<Vec<Self>>> {
        None
    }

    /// The direct path's input gradient where it applies, else `None`.
    fn direct_input_grad(
        _g: &ConvGeom,
        _dy: &[Self],
        _w: &[Self],
        _threads: usize,
    ) -> Option<Result<Vec<Self>>> {
        None
    }

    /// The direct path's weight (+ bias) gradient where it applies, else `None`.
    fn direct_weight_grad(
        _g: &ConvGeom,
        _x: &[Self],
        _dy: &[Self],
        _with_bias: bool,
        _threads: usize,
    ) -> Option<Result<Vec<Self>>> {
        None
    }
}

thread_local! {
    static SCRATCH_F32: [RefCell<Vec<f32>>; 3] = const { [RefCell::new(Vec::new()), RefCell::new(Vec::new()), RefCell::new(Vec::new())] };
    static SCRATCH_F64: [RefCell<Vec<f64>>; 3] = const { [RefCell::new(Vec::new()), RefCell::new(Vec::new()), RefCell::new(Vec::new())] };
}

impl Elem for f32 {
    fn scratch() -> &'static LocalKey<[RefCell<Vec<f32>>; 3]> {
        &SCRATCH_F32
    }

    fn direct_forward(
        g: &ConvGeom,
        x: &[f32],
        w: &[f32],
        bias: Option<&[f32]>,
        threads: usize,
    ) -> Option<Result<Vec<f32>>> {
        direct_conv::applies(g).then(|| direct_conv::forward(g, x, w, bias, threads))
    }

    fn direct_input_grad(
        g: &ConvGeom,
        dy: &[f32],
        w: &[f32],
        threads: usize,
    ) -> Option<Result<Vec<f32>>> {
        direct_conv::applies_to_input_grad(g).then(|| direct_conv::input_grad(g, dy, w, threads))
    }

    fn direct_weight_grad(
        g: &ConvGeom,
        x: &[f32],
        dy: &[f32],
        with_bias: bool,
        threads: usize,
    ) -> Option<Result<Vec<f32>>> {
        direct_conv::applies(g).then(|| direct_conv::weight_grad(g, x, dy, with_bias, threads))
    }
}

impl Elem for f64 {
    fn scratch() -> &'static LocalKey<[RefCell<Vec<f64>>; 3]> {
        &SCRATCH_F64
    }
}

/// Run `f` on `len` elements of this thread's scratch buffer `slot` (contents arbitrary;
/// kept between calls so large column matrices are not re-faulted in every layer). A
/// buffer already in use (re-entrant call) is replaced by a fresh one.
fn with_scratch<T: Elem, R>(slot: usize, len: usize, f: impl FnOnce(&mut [T]) -> R) -> R {
    T::scratch().with(|s| match s[slot].try_borrow_mut() {
        Ok(mut v) => {
            if v.len() < len {
                v.resize(len, T::from_f64(0.0));
            }
            f(&mut v[..len])
        }
        Err(_) => f(&mut vec![T::from_f64(0.0); len]),
    })
}

/// Run `f` on the column matrix (`K × cnt·N`) of images `b0 .. b0+cnt` (the input itself
/// for one image of a pointwise convolution).
fn with_columns<T: Elem, R>(
    g: &ConvGeom,
    x: &[T],
    b0: usize,
    cnt: usize,
    f: impl FnOnce(&[T]) -> R,
) -> R {
    let (il, n) = (g.in_len(), g.n());
    if cnt == 1 && g.is_pointwise() {
        return f(&x[b0 * il..(b0 + 1) * il]);
    }
    let ld = cnt * n;
    with_scratch(0, g.k() * ld, |buf| {
        for t in 0..cnt {
            im2col(g, &x[(b0 + t) * il..(b0 + t + 1) * il], buf, ld, t * n);
        }
        f(buf)
    })
}

/// Run `f` on `dy` of images `b0 .. b0+cnt` as one `c_out × cnt·N` matrix.
fn with_grad_rows<T: Elem, R>(
    g: &ConvGeom,
    dy: &[T],
    b0: usize,
    cnt: usize,
    f: impl FnOnce(&[T]) -> R,
) -> R {
    let (ol, n) = (g.out_len(), g.n());
    if cnt == 1 {
        return f(&dy[b0 * ol..(b0 + 1) * ol]);
    }
    let ld = cnt * n;
    with_scratch(1, g.c_out * ld, |buf| {
        for t in 0..cnt {
            for o in 0..g.c_out {
                buf[o * ld + t * n..o * ld + (t + 1) * n]
                    .copy_from_slice(&dy[(b0 + t) * ol + o * n..(b0 + t) * ol + (o + 1) * n]);
            }
        }
        f(buf)
    })
}

/// Forward: `y = W ⋆ x (+ bias)`, NCHW.
pub(crate) fn conv_forward<T: Elem>(
    g: &ConvGeom,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    threads: usize,
) -> Result<Vec<T>> {
    if let Some(r) = T::direct_forward(g, x, w, bias, threads) {
        return r;
    }
    if let Some(rows) = tiled_rows(g) {
        return conv_forward_tiled(g, x, w, bias, rows, threads);
    }
    let (k, n, ol) = (g.k(), g.n(), g.out_len());
    let p = plan(g, threads);
    let mut out = vec![T::from_f64(0.0); g.batch * ol];
    if out.is_empty() {
        return Ok(out);
    }
    let (wm, co) = (Mat::row_major(g.c_out, k), g.c_out);
    let product = |dst: &mut [T], cols: &[T], ld: usize, gt: usize| -> Result<()> {
        if let Some(b) = bias {
            for (row, &bv) in dst.chunks_mut(ld).zip(b) {
                row.fill(bv);
            }
        }
        // Column tiles. With few output channels the gemm crate reads `cols` unpacked, one
        // short run from each of K rows; a tile width that is not a multiple of the SIMD
        // width makes it pack the tile instead (measured ~1.7× faster for 16 channels).
        let tile = if co < 32 { FWD_TILE - 1 } else { FWD_TILE };
        let mut n0 = 0;
        while n0 < ld {
            let t = tile.min(ld - n0);
            let dm = Mat {
                rows: co,
                cols: t,
                rs: ld,
                cs: 1,
            };
            let cm = Mat {
                rows: k,
                cols: t,
                rs: ld,
                cs: 1,
            };
            matmul(
                &mut dst[n0..],
                dm,
                w,
                wm,
                &cols[n0..],
                cm,
                bias.is_some(),
                gt,
            )?;
            n0 += t;
        }
        Ok(())
    };
    for_chunks(&mut out, p.per * ol, p, |ci, out_c, gt| {
        let (b0, cnt) = (ci * p.per, out_c.len() / ol);
        let ld = cnt * n;
        with_columns(g, x, b0, cnt, |cols| {
            if cnt == 1 {
                return product(out_c, cols, ld, gt);
            }
            with_scratch(2, co * ld, |tmp| {
                product(tmp, cols, ld, gt)?;
                for t in 0..cnt {
                    for o in 0..co {
                        out_c[t * ol + o * n..t * ol + (o + 1) * n]
                            .copy_from_slice(&tmp[o * ld + t * n..o * ld + (t + 1) * n]);
                    }
                }
                Ok(())
            })
        })
    })?;
    Ok(out)
}

/// Input gradient: `dx = col2im(Wᵀ · dy)`.
pub(crate) fn conv_input_grad<T: Elem>(
    g: &ConvGeom,
    dy: &[T],
    w: &[T],
    threads: usize,
) -> Result<Vec<T>> {
    if let Some(r) = T::direct_input_grad(g, dy, w, threads) {
        return r;
    }
    if let Some(rows) = tiled_rows(g) {
        return conv_input_grad_tiled(g, dy, w, rows, threads);
    }
    let (k, n, il) = (g.k(), g.n(), g.in_len());
    let p = plan(g, threads);
    let mut dx = vec![T::from_f64(0.0); g.batch * il];
    if dx.is_empty() {
        return Ok(dx);
    }
    let wt = Mat::transposed_of_row_major(g.c_out, k);
    for_chunks(&mut dx, p.per * il, p, |ci, dx_c, gt| {
        let (b0, cnt) = (ci * p.per, dx_c.len() / il);
        let ld = cnt * n;
        with_grad_rows(g, dy, b0, cnt, |dyc| {
            let gm = Mat::row_major(g.c_out, ld);
            if cnt == 1 && g.is_pointwise() {
                return matmul(dx_c, Mat::row_major(k, ld), w, wt, dyc, gm, false, gt);
            }
            with_scratch(2, k * ld, |dcols| {
                matmul(dcols, Mat::row_major(k, ld), w, wt, dyc, gm, false, gt)?;
                for (t, img) in dx_c.chunks_mut(il).enumerate() {
                    col2im(g, dcols, ld, t * n, img);
                }
                Ok(())
            })
        })
    })?;
    Ok(dx)
}

/// Weight gradient `dW = dy · im2col(x)ᵀ` (c_out × K, flat), followed by the bias gradient
/// (c_out sums of dy) when `with_bias`.
pub(crate) fn conv_weight_grad<T: Elem>(
    g: &ConvGeom,
    x: &[T],
    dy: &[T],
    with_bias: bool,
    threads: usize,
) -> Result<Vec<T>> {
    if let Some(r) = T::direct_weight_grad(g, x, dy, with_bias, threads) {
        return r;
    }
    if let Some(rows) = tiled_rows(g) {
        return conv_weight_grad_tiled(g, x, dy, with_bias, rows, threads);
    }
    let (k, n) = (g.k(), g.n());
    let p = plan(g, threads);
    let len = g.c_out * k + if with_bias { g.c_out } else { 0 };
    let zero = T::from_f64(0.0);
    let step = |mut acc: Vec<T>, ci: usize, gt: usize| -> Result<Vec<T>> {
        let b0 = ci * p.per;
        let cnt = p.per.min(g.batch - b0);
        let ld = cnt * n;
        with_columns(g, x, b0, cnt, |cols| {
            with_grad_rows(g, dy, b0, cnt, |dyc| {
                let (dw, db) = acc.split_at_mut(g.c_out * k);
                let colst = Mat::transposed_of_row_major(k, ld);
                matmul(
                    dw,
                    Mat::row_major(g.c_out, k),
                    dyc,
                    Mat::row_major(g.c_out, ld),
                    cols,
                    colst,
                    true,
                    gt,
                )?;
                if with_bias {
                    for (s, row) in db.iter_mut().zip(dyc.chunks(ld)) {
                        *s += row.iter().fold(zero, |a, &v| a + v);
                    }
                }
                Ok::<(), candle_core::Error>(())
            })
        })?;
        Ok(acc)
    };
    if p.parallel {
        (0..p.chunks)
            .into_par_iter()
            .try_fold(|| vec![zero; len], |acc, ci| step(acc, ci, 1))
            .try_reduce(
                || vec![zero; len],
                |mut a, b| {
                    a.iter_mut().zip(&b).for_each(|(x, &y)| *x += y);
                    Ok(a)
                },
            )
    } else {
        (0..p.chunks).try_fold(vec![zero; len], |acc, ci| step(acc, ci, p.gemm_threads))
    }
}

/// Dispatch a kernel over f32 / f64 storages.
macro_rules! dispatch {
    ($dt:expr, $name:expr, $f:ident) => {
        match $dt {
            DType::F32 => $f::<f32>(),
            DType::F64 => $f::<f64>(),
            dt => candle_core::bail!("{}: unsupported dtype {dt:?} (f32 or f64 only)", $name),
        }
    };
}
pub(crate) use dispatch;

/// Convolution forward op; apply with `x.apply_op2(w, op)` or `x.apply_op3(w, bias, op)`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Conv2dOp {
    pub stride: usize,
    pub padding: usize,
}

impl Conv2dOp {
    fn geom(&self, x: &[usize], w: &[usize]) -> Result<ConvGeom> {
        ConvGeom::new(x, w, self.stride, self.padding)
    }

    fn out_shape(g: &ConvGeom) -> Shape {
        Shape::from((g.batch, g.c_out, g.h_out(), g.w_out()))
    }

    fn backward(
        &self,
        x: &Tensor,
        w: &Tensor,
        with_bias: bool,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = self.geom(x.dims(), w.dims())?;
        let grad = grad.contiguous()?;
        let dx = if x.track_op() {
            Some(grad.apply_op2_no_bwd(w, &ConvInputGradOp(g))?)
        } else {
            None
        };
        let flat = x.apply_op2_no_bwd(&grad, &ConvWeightGradOp { g, with_bias })?;
        let nw = g.c_out * g.k();
        let dw = flat.narrow(0, 0, nw)?.reshape(w.shape())?;
        let db = if with_bias {
            Some(flat.narrow(0, nw, g.c_out)?)
        } else {
            None
        };
        Ok((dx, Some(dw), db))
    }
}

impl CustomOp2 for Conv2dOp {
    fn name(&self) -> &'static str {
        "nets-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = self.geom(l1.dims(), l2.dims())?;
        type K = fn(&ConvGeom, [(&CpuStorage, &Layout); 2]) -> Result<CpuStorage>;
        fn f<T: Elem>() -> K {
            |g, [(s1, l1), (s2, l2)]| {
                let x = contiguous_slice::<T>("nets-conv2d", s1, l1)?;
                let w = contiguous_slice::<T>("nets-conv2d", s2, l2)?;
                Ok(T::to_cpu_storage_owned(conv_forward(
                    g,
                    x,
                    w,
                    None,
                    compute_threads(),
                )?))
            }
        }
        let k = dispatch!(s1.dtype(), "nets-conv2d", f);
        Ok((k(&g, [(s1, l1), (s2, l2)])?, Self::out_shape(&g)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (dx, dw, _) = self.backward(x, w, false, grad)?;
        Ok((dx, dw))
    }
}

impl CustomOp3 for Conv2dOp {
    fn name(&self) -> &'static str {
        "nets-conv2d-bias"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = self.geom(l1.dims(), l2.dims())?;
        if l3.dims() != [g.c_out] {
            candle_core::bail!(
                "nets-conv2d-bias: bias must be ({}), got {:?}",
                g.c_out,
                l3.dims()
            );
        }
        type K = fn(&ConvGeom, [(&CpuStorage, &Layout); 3]) -> Result<CpuStorage>;
        fn f<T: Elem>() -> K {
            |g, [(s1, l1), (s2, l2), (s3, l3)]| {
                let x = contiguous_slice::<T>("nets-conv2d-bias", s1, l1)?;
                let w = contiguous_slice::<T>("nets-conv2d-bias", s2, l2)?;
                let b = contiguous_slice::<T>("nets-conv2d-bias", s3, l3)?;
                Ok(T::to_cpu_storage_owned(conv_forward(
                    g,
                    x,
                    w,
                    Some(b),
                    compute_threads(),
                )?))
            }
        }
        let k = dispatch!(s1.dtype(), "nets-conv2d-bias", f);
        Ok((k(&g, [(s1, l1), (s2, l2), (s3, l3)])?, Self::out_shape(&g)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        self.backward(x, w, true, grad)
    }
}

/// `(dy, w) -> dx` (no backward of its own).
struct ConvInputGradOp(ConvGeom);

impl CustomOp2 for ConvInputGradOp {
    fn name(&self) -> &'static str {
        "nets-conv2d-input-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        if l1.dims() != [g.batch, g.c_out, g.h_out(), g.w_out()] {
            candle_core::bail!(
                "{}: gradient shape {:?} does not match the output",
                self.name(),
                l1.dims()
            );
        }
        type K = fn(&ConvGeom, [(&CpuStorage, &Layout); 2]) -> Result<CpuStorage>;
        fn f<T: Elem>() -> K {
            |g, [(s1, l1), (s2, l2)]| {
                let dy = contiguous_slice::<T>("nets-conv2d-input-grad", s1, l1)?;
                let w = contiguous_slice::<T>("nets-conv2d-input-grad", s2, l2)?;
                Ok(T::to_cpu_storage_owned(conv_input_grad(
                    g,
                    dy,
                    w,
                    compute_threads(),
                )?))
            }
        }
        let k = dispatch!(s1.dtype(), self.name(), f);
        Ok((
            k(&g, [(s1, l1), (s2, l2)])?,
            Shape::from((g.batch, g.c_in, g.h, g.w)),
        ))
    }
}

/// `(x, dy) -> [dW, db]` flat (no backward of its own).
struct ConvWeightGradOp {
    g: ConvGeom,
    with_bias: bool,
}

impl CustomOp2 for ConvWeightGradOp {
    fn name(&self) -> &'static str {
        "nets-conv2d-weight-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = self.g;
        if l2.dims() != [g.batch, g.c_out, g.h_out(), g.w_out()] {
            candle_core::bail!(
                "{}: gradient shape {:?} does not match the output",
                self.name(),
                l2.dims()
            );
        }
        type K = fn(&ConvGeom, bool, [(&CpuStorage, &Layout); 2]) -> Result<CpuStorage>;
        fn f<T: Elem>() -> K {
            |g, wb, [(s1, l1), (s2, l2)]| {
                let x = contiguous_slice::<T>("nets-conv2d-weight-grad", s1, l1)?;
                let dy = contiguous_slice::<T>("nets-conv2d-weight-grad", s2, l2)?;
                Ok(T::to_cpu_storage_owned(conv_weight_grad(
                    g,
                    x,
                    dy,
                    wb,
                    compute_threads(),
                )?))
            }
        }
        let k = dispatch!(s1.dtype(), self.name(), f);
        let len = g.c_out * g.k() + if self.with_bias { g.c_out } else { 0 };
        Ok((
            k(&g, self.with_bias, [(s1, l1), (s2, l2)])?,
            Shape::from(len),
        ))
    }
}

/// Fast 2-D convolution: `x` (b, c, h, w), `w` (o, c, kh, kw), optional `bias` (o).
///
/// Same result as `candle_core::Tensor::conv2d` (+ bias), with gradients for all inputs.
pub fn conv2d(
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    stride: usize,
    padding: usize,
) -> Result<Tensor> {
    let (x, w) = (x.contiguous()?, w.contiguous()?);
    let op = Conv2dOp { stride, padding };
    match bias {
        Some(b) => x.apply_op3(&w, &b.contiguous()?, op),
        None => x.apply_op2(&w, op),
    }
}
