//! Direct f32 convolution for layers with few output channels (the 7×7/2 stems and the
//! full-resolution up blocks: 16 output channels, reductions of 144 … 4263): no column matrix.
//!
//! im2col + gemm does only `2·c_out` FLOP per column element for such layers, so writing the
//! `K × N` column matrix and the gemm's packing of it dominate. Here the input of one image is
//! copied once into *planes*: for stride `s`, plane `(c, py, px)` holds the zero-padded input's
//! pixels `(s·u + py, s·v + px)` on a `hq × wq` grid. A stride-`s` convolution is then a sum
//! over taps `(c, ky, kx)` of one plane shifted by `(⌊ky/s⌋, ⌊kx/s⌋)`, and the outputs are
//! computed on a *wide* grid `m = y·wq + x` (the columns `x ≥ w_out` are computed and dropped):
//! every tap of every tile of outputs is one contiguous read of a plane.
//!
//! - forward: a register tile of `C` output channels × `M` consecutive wide outputs
//!   accumulates `Σ_taps w[o, tap] · plane[off(tap) + m]` (broadcast weight, FMA);
//! - weight gradient: `dW[o, tap] = Σ_m dy_wide[o, m] · plane[off(tap) + m]`, a tile of
//!   `CO` channels × `TB` taps of vector dot products (`dy_wide` is zero on dropped columns);
//! - input gradient (stride 1, `padding < k`): the forward with the flipped, transposed kernel
//!   and padding `k − 1 − p` applied to `dy`.
//!
//! Kernels: AVX-512 (`C × M` = 8 × 32 forward, 4 × 4 taps weight gradient), AVX2 + FMA
//! (4 × 24, 4 × 3) and plain Rust for other CPUs, chosen at run time like the mapping loops
//! (`crate::mapping::simd`). Sums run in another order than the gemm path, so results agree with
//! it to rounding, not bit for bit (`op_tests` compares them).

use candle_core::Result;
use rayon::prelude::*;
use std::cell::Cell;

use super::im2col::ConvGeom;
use crate::mapping::simd::{self, Level};

thread_local! {
    /// Whether the direct path may be used on this thread ([`without_direct`]).
    static ENABLED: Cell<bool> = const { Cell::new(true) };
}

/// Run `f` with the direct path switched off on this thread (the im2col + gemm path instead),
/// to compare the two.
pub fn without_direct<R>(f: impl FnOnce() -> R) -> R {
    /// Restores the previous setting, also on unwind.
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            ENABLED.set(self.0);
        }
    }
    let _restore = Restore(ENABLED.replace(false));
    f()
}

/// The kernel set this CPU runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kernel {
    Avx512,
    Avx2,
    Scalar,
}

impl Kernel {
    fn detect() -> Kernel {
        match simd::level() {
            Level::Avx512 => Kernel::Avx512,
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 if std::arch::is_x86_feature_detected!("fma") => Kernel::Avx2,
            _ => Kernel::Scalar,
        }
    }

    /// Output channels and wide outputs of one forward register tile.
    fn fwd_tile(self) -> (usize, usize) {
        match self {
            Kernel::Avx512 => (8, 32),
            Kernel::Avx2 => (4, 24),
            Kernel::Scalar => (4, 8),
        }
    }

    /// Channels and taps of one weight-gradient register tile.
    fn wgrad_tile(self) -> (usize, usize) {
        match self {
            Kernel::Avx512 => (4, 4),
            Kernel::Avx2 => (4, 3),
            Kernel::Scalar => (4, 2),
        }
    }
}

/// Whether the forward and weight gradient of `g` take the direct path.
pub(crate) fn applies(g: &ConvGeom) -> bool {
    ENABLED.get() && g.c_out < super::conv_op::FEW_CHANNELS && !g.is_pointwise()
}

/// Whether the input gradient of `g` takes the direct path (stride 1, a square kernel and
/// padding below its size: then it is a forward convolution of `dy` with padding `k − 1 − p`
/// on both axes).
pub(crate) fn applies_to_input_grad(g: &ConvGeom) -> bool {
    applies(g) && g.stride == 1 && g.kh == g.kw && g.padding < g.kh
}

/// The planes and wide grid of one layer.
#[derive(Debug, Clone)]
struct Planes {
    s: usize,
    hq: usize,
    wq: usize,
    ho: usize,
    wo: usize,
    /// Wide outputs computed per channel, a multiple of every tile width used.
    mpad: usize,
    /// Elements per plane (room for the largest shifted read of the last tile).
    stride: usize,
    /// Tap offsets into the planes, in the weight's order `(c, ky, kx)`.
    taps: kernels::Taps,
}

impl Planes {
    fn new(g: &ConvGeom, multiple: usize) -> Planes {
        let s = g.stride;
        let (ho, wo) = (g.h_out(), g.w_out());
        let (hq, wq) = (ho + (g.kh - 1) / s, wo + (g.kw - 1) / s);
        let mpad = (ho * wq).div_ceil(multiple) * multiple;
        let mut taps = Vec::with_capacity(g.k());
        for c in 0..g.c_in {
            for ky in 0..g.kh {
                for kx in 0..g.kw {
                    let plane = (c * s + ky % s) * s + kx % s;
                    taps.push((plane, (ky / s) * wq + kx / s));
                }
            }
        }
        let max_shift = ((g.kh - 1) / s) * wq + (g.kw - 1) / s;
        let stride = mpad + max_shift;
        let taps = kernels::Taps::new(taps.iter().map(|&(p, d)| p * stride + d).collect());
        Planes {
            s,
            hq,
            wq,
            ho,
            wo,
            mpad,
            stride,
            taps,
        }
    }

    /// The planes of one image `x` (`c_in × h × w`): zero where they read padding.
    fn of_image(&self, g: &ConvGeom, x: &[f32]) -> Vec<f32> {
        let mut buf = vec![0.0f32; g.c_in * self.s * self.s * self.stride];
        let (s, p, h, w) = (self.s, g.padding, g.h, g.w);
        for c in 0..g.c_in {
            let xc = &x[c * h * w..(c + 1) * h * w];
            for py in 0..s {
                for px in 0..s {
                    let plane = &mut buf[((c * s + py) * s + px) * self.stride..][..self.stride];
                    // Columns v with 0 <= s·v + px − p < w.
                    let v0 = p.saturating_sub(px).div_ceil(s);
                    let v1 = if w + p > px {
                        ((w + p - px - 1) / s + 1).min(self.wq)
                    } else {
                        0
                    };
                    if v0 >= v1 {
                        continue;
                    }
                    for u in 0..self.hq {
                        let Some(row) = (s * u + py).checked_sub(p).filter(|&r| r < h) else {
                            continue;
                        };
                        let src = &xc[row * w + s * v0 + px - p..];
                        let dst = &mut plane[u * self.wq + v0..u * self.wq + v1];
                        if s == 1 {
                            dst.copy_from_slice(&src[..v1 - v0]);
                        } else {
                            for (d, &v) in dst.iter_mut().zip(src.iter().step_by(s)) {
                                *d = v;
                            }
                        }
                    }
                }
            }
        }
        buf
    }
}

/// Weights `c_out × K` repacked per block of `c` channels as `[block][tap][c]`, zero for the
/// channels past `c_out`.
fn pack_weights(w: &[f32], c_out: usize, k: usize, c: usize) -> Vec<f32> {
    let blocks = c_out.div_ceil(c);
    let mut p = vec![0.0; blocks * k * c];
    for o in 0..c_out {
        let (b, j) = (o / c, o % c);
        for (t, &v) in w[o * k..(o + 1) * k].iter().enumerate() {
            p[(b * k + t) * c + j] = v;
        }
    }
    p
}

/// Forward of the direct path: `y = W ⋆ x (+ bias)`, NCHW, f32.
pub(crate) fn forward(
    g: &ConvGeom,
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    threads: usize,
) -> Result<Vec<f32>> {
    let kern = Kernel::detect();
    let (c, m) = kern.fwd_tile();
    let pl = Planes::new(g, m);
    let (k, n, ol, il) = (g.k(), g.n(), g.out_len(), g.in_len());
    let mut out = vec![0.0f32; g.batch * ol];
    if out.is_empty() {
        return Ok(out);
    }
    let wp = pack_weights(w, g.c_out, k, c);
    let blocks = g.c_out.div_ceil(c);
    let image = |b: usize, ob: &mut [f32], par: bool| {
        let planes = pl.of_image(g, &x[b * il..(b + 1) * il]);
        let block = |blk: usize, dst: &mut [f32]| {
            forward_block(
                kern,
                &pl,
                &planes,
                &wp[blk * k * c..(blk + 1) * k * c],
                bias.map(|bv| &bv[blk * c..]),
                dst,
                n,
            );
        };
        if par {
            ob.par_chunks_mut(c * n)
                .enumerate()
                .for_each(|(blk, dst)| block(blk, dst));
        } else {
            for (blk, dst) in ob.chunks_mut(c * n).enumerate().take(blocks) {
                block(blk, dst);
            }
        }
    };
    if threads > 1 && g.batch >= threads {
        out.par_chunks_mut(ol)
            .enumerate()
            .for_each(|(b, ob)| image(b, ob, false));
    } else {
        let par = threads > 1 && blocks > 1;
        for (b, ob) in out.chunks_mut(ol).enumerate() {
            image(b, ob, par);
        }
    }
    Ok(out)
}

/// One block of output channels of one image: every tile of the wide grid, then its valid
/// columns into `dst` (`cnt × n`, `cnt ≤ c` channels of the output) plus the block's `bias`.
fn forward_block(
    kern: Kernel,
    pl: &Planes,
    planes: &[f32],
    wb: &[f32],
    bias: Option<&[f32]>,
    dst: &mut [f32],
    n: usize,
) {
    let (c, m) = kern.fwd_tile();
    let cnt = dst.len() / n;
    let mut tile = [0.0f32; 8 * 32];
    let mut wide = vec![0.0f32; cnt * pl.mpad];
    for m0 in (0..pl.mpad).step_by(m) {
        kernels::fwd_tile(kern, planes, &pl.taps, wb, m0, &mut tile[..c * m]);
        for j in 0..cnt {
            wide[j * pl.mpad + m0..][..m].copy_from_slice(&tile[j * m..(j + 1) * m]);
        }
    }
    for j in 0..cnt {
        let b = bias.map_or(0.0, |bv| bv[j]);
        for y in 0..pl.ho {
            let src = &wide[j * pl.mpad + y * pl.wq..][..pl.wo];
            for (d, &v) in dst[j * n + y * pl.wo..][..pl.wo].iter_mut().zip(src) {
                *d = v + b;
            }
        }
    }
}

/// Wide outputs per chunk of the weight gradient (a multiple of 32): one block's 4 rows of
/// `dy` (32 KiB) stay in L1 across all taps (measured 5–15 % faster than whole rows on the
/// 3×3 up-block shape, `bench-conv --no-input-grad`).
const WGRAD_CHUNK: usize = 2048;

/// Weight gradient of the direct path: `dW` (`c_out × K`, flat), then the bias gradient
/// (`c_out` sums of `dy`) when `with_bias`.
pub(crate) fn weight_grad(
    g: &ConvGeom,
    x: &[f32],
    dy: &[f32],
    with_bias: bool,
    threads: usize,
) -> Result<Vec<f32>> {
    let kern = Kernel::detect();
    let (co_t, tb) = kern.wgrad_tile();
    // A wide grid of whole 32-float runs: whole vectors for every kernel (16 and 8 lanes).
    let pl = Planes::new(g, 32);
    let (k, n, ol, il, co) = (g.k(), g.n(), g.out_len(), g.in_len(), g.c_out);
    let rows = co.div_ceil(co_t) * co_t;
    let len = co * k + if with_bias { co } else { 0 };
    // Taps padded to a whole number of tiles with offset 0 (computed and dropped).
    let mut taps = pl.taps.offsets().to_vec();
    taps.resize(k.div_ceil(tb) * tb, 0);
    let step = |mut acc: Vec<f32>, b: usize| -> Vec<f32> {
        let planes = pl.of_image(g, &x[b * il..(b + 1) * il]);
        let dyb = &dy[b * ol..(b + 1) * ol];
        let mut wide = vec![0.0f32; rows * pl.mpad];
        for o in 0..co {
            for y in 0..pl.ho {
                wide[o * pl.mpad + y * pl.wq..][..pl.wo]
                    .copy_from_slice(&dyb[o * n + y * pl.wo..][..pl.wo]);
            }
        }
        // Chunks of the wide grid, so one block's rows of dy stay in L1 across all taps.
        let mut out = [0.0f32; 16];
        for o0 in (0..rows).step_by(co_t) {
            let dyr = &wide[o0 * pl.mpad..(o0 + co_t) * pl.mpad];
            for i0 in (0..pl.mpad).step_by(WGRAD_CHUNK) {
                let i1 = (i0 + WGRAD_CHUNK).min(pl.mpad);
                for t0 in (0..taps.len()).step_by(tb) {
                    kernels::wgrad_tile(
                        kern,
                        &planes,
                        &taps[t0..t0 + tb],
                        dyr,
                        pl.mpad,
                        i0..i1,
                        &mut out[..co_t * tb],
                    );
                    for j in 0..co_t.min(co.saturating_sub(o0)) {
                        for t in 0..tb.min(k - t0) {
                            acc[(o0 + j) * k + t0 + t] += out[j * tb + t];
                        }
                    }
                }
            }
        }
        if with_bias {
            for (o, row) in dyb.chunks(n).enumerate() {
                acc[co * k + o] += row.iter().sum::<f32>();
            }
        }
        acc
    };
    let dw = if threads > 1 && g.batch >= threads {
        (0..g.batch)
            .into_par_iter()
            .fold(|| vec![0.0; len], step)
            .reduce(
                || vec![0.0; len],
                |mut a, b| {
                    a.iter_mut().zip(&b).for_each(|(x, &y)| *x += y);
                    a
                },
            )
    } else {
        (0..g.batch).fold(vec![0.0; len], step)
    };
    Ok(dw)
}

/// Input gradient of the direct path (stride 1, padding below the kernel size): the forward
/// convolution of `dy` with the kernel flipped and transposed, padding `k − 1 − p`.
pub(crate) fn input_grad(g: &ConvGeom, dy: &[f32], w: &[f32], threads: usize) -> Result<Vec<f32>> {
    let (kh, kw) = (g.kh, g.kw);
    let gt = ConvGeom {
        batch: g.batch,
        c_in: g.c_out,
        h: g.h_out(),
        w: g.w_out(),
        c_out: g.c_in,
        kh,
        kw,
        stride: 1,
        padding: kh - 1 - g.padding,
    };
    if kh != kw || gt.h_out() != g.h || gt.w_out() != g.w {
        candle_core::bail!(
            "nets::direct_conv: input gradient of {kh}×{kw} kernels with padding {} is not a forward convolution",
            g.padding
        );
    }
    let mut wt = vec![0.0f32; w.len()];
    for o in 0..g.c_out {
        for c in 0..g.c_in {
            for ky in 0..kh {
                for kx in 0..kw {
                    wt[((c * g.c_out + o) * kh + kh - 1 - ky) * kw + kw - 1 - kx] =
                        w[((o * g.c_in + c) * kh + ky) * kw + kx];
                }
            }
        }
    }
    forward(&gt, dy, &wt, None, threads)
}

/// The register-tile kernels, one per [`Kernel`].
#[allow(unsafe_code)]
mod kernels {
    use super::Kernel;

    /// Tap offsets with their maximum (fixed at construction, so the bounds check of a tile
    /// is one comparison).
    #[derive(Debug, Clone)]
    pub(super) struct Taps {
        offs: Vec<usize>,
        max: usize,
    }

    impl Taps {
        pub(super) fn new(offs: Vec<usize>) -> Taps {
            let max = offs.iter().copied().max().unwrap_or(0);
            Taps { offs, max }
        }

        pub(super) fn offsets(&self) -> &[usize] {
            &self.offs
        }
    }

    /// `tile[j·m + i] = Σ_t wb[t·c + j] · planes[taps[t] + m0 + i]` for the kernel's tile
    /// `c × m`. Panics (an internal error) if a read would leave `planes` or `wb`.
    pub(super) fn fwd_tile(
        kern: Kernel,
        planes: &[f32],
        taps: &Taps,
        wb: &[f32],
        m0: usize,
        tile: &mut [f32],
    ) {
        let (c, m) = kern.fwd_tile();
        let (max_tap, taps) = (taps.max, taps.offs.as_slice());
        assert!(
            max_tap + m0 + m <= planes.len() && wb.len() >= taps.len() * c && tile.len() == c * m,
            "direct_conv: forward tile out of bounds"
        );
        match kern {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Kernel::detect` returns Avx512 only where the CPU has AVX-512F, and the
            // assert above bounds every read (`taps[t] + m0 + 32 <= planes.len()`,
            // `t·8 + 8 <= wb.len()`) and the write (`tile.len() == 256`).
            Kernel::Avx512 => unsafe { x86::fwd_avx512(planes, taps, wb, m0, tile) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: Avx2 only where the CPU has AVX2 and FMA; bounds as above (tile 4 × 24).
            Kernel::Avx2 => unsafe { x86::fwd_avx2(planes, taps, wb, m0, tile) },
            _ => fwd_scalar::<4, 8>(planes, taps, wb, m0, tile),
        }
    }

    /// `out[j·tb + t] = Σ_{i ∈ range} dy[j·mpad + i] · planes[taps[t] + i]` for the kernel's
    /// tile of `co` channels × `tb` taps.
    pub(super) fn wgrad_tile(
        kern: Kernel,
        planes: &[f32],
        taps: &[usize],
        dy: &[f32],
        mpad: usize,
        range: std::ops::Range<usize>,
        out: &mut [f32],
    ) {
        let (co, tb) = kern.wgrad_tile();
        let (i0, i1) = (range.start, range.end);
        assert!(
            taps.len() == tb
                && taps.iter().all(|&t| t + i1 <= planes.len())
                && dy.len() == co * mpad
                && i0 <= i1
                && i1 <= mpad
                && i0.is_multiple_of(16)
                && i1.is_multiple_of(16)
                && out.len() == co * tb,
            "direct_conv: weight-gradient tile out of bounds"
        );
        match kern {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: AVX-512F present (detect); every read `taps[t] + i`, `j·mpad + i` with
            // `i0 <= i < i1 <= mpad` is inside the slices by the assert, and `i1 − i0` is a
            // multiple of 16.
            Kernel::Avx512 => unsafe { x86::wgrad_avx512(planes, taps, dy, mpad, i0, i1, out) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: AVX2 + FMA present (detect); bounds as above, a multiple of 8.
            Kernel::Avx2 => unsafe { x86::wgrad_avx2(planes, taps, dy, mpad, i0, i1, out) },
            _ => wgrad_scalar::<4, 2>(planes, taps, dy, mpad, i0..i1, out),
        }
    }

    fn fwd_scalar<const C: usize, const M: usize>(
        planes: &[f32],
        taps: &[usize],
        wb: &[f32],
        m0: usize,
        tile: &mut [f32],
    ) {
        let mut acc = [[0.0f32; M]; C];
        for (t, &off) in taps.iter().enumerate() {
            let xs = &planes[off + m0..off + m0 + M];
            let ws = &wb[t * C..(t + 1) * C];
            for j in 0..C {
                for i in 0..M {
                    acc[j][i] += ws[j] * xs[i];
                }
            }
        }
        for j in 0..C {
            tile[j * M..(j + 1) * M].copy_from_slice(&acc[j]);
        }
    }

    fn wgrad_scalar<const CO: usize, const TB: usize>(
        planes: &[f32],
        taps: &[usize],
        dy: &[f32],
        mpad: usize,
        range: std::ops::Range<usize>,
        out: &mut [f32],
    ) {
        for j in 0..CO {
            for (t, &off) in taps.iter().enumerate().take(TB) {
                out[j * TB + t] = dy[j * mpad + range.start..j * mpad + range.end]
                    .iter()
                    .zip(&planes[off + range.start..off + range.end])
                    .map(|(a, b)| a * b)
                    .sum();
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    mod x86 {
        use std::arch::x86_64::*;

        /// Forward tile 8 channels × 32 wide outputs (16 zmm accumulators).
        ///
        /// # Safety
        /// AVX-512F; `taps[t] + m0 + 32 <= planes.len()`, `wb.len() >= 8·taps.len()`,
        /// `tile.len() == 256`.
        #[target_feature(enable = "avx512f")]
        pub(super) unsafe fn fwd_avx512(
            planes: &[f32],
            taps: &[usize],
            wb: &[f32],
            m0: usize,
            tile: &mut [f32],
        ) {
            let mut acc = [[_mm512_setzero_ps(); 2]; 8];
            let p = planes.as_ptr();
            for (t, &off) in taps.iter().enumerate() {
                // SAFETY: in bounds by the contract.
                let (x0, x1, ws) = unsafe {
                    let a = p.add(off + m0);
                    (
                        _mm512_loadu_ps(a),
                        _mm512_loadu_ps(a.add(16)),
                        wb.as_ptr().add(t * 8),
                    )
                };
                for (j, a) in acc.iter_mut().enumerate() {
                    // SAFETY: `t·8 + j < wb.len()` by the contract.
                    let wj = _mm512_set1_ps(unsafe { *ws.add(j) });
                    a[0] = _mm512_fmadd_ps(wj, x0, a[0]);
                    a[1] = _mm512_fmadd_ps(wj, x1, a[1]);
                }
            }
            for (j, a) in acc.iter().enumerate() {
                // SAFETY: `j·32 + 32 <= 256 = tile.len()`.
                unsafe {
                    _mm512_storeu_ps(tile.as_mut_ptr().add(j * 32), a[0]);
                    _mm512_storeu_ps(tile.as_mut_ptr().add(j * 32 + 16), a[1]);
                }
            }
        }

        /// Forward tile 4 channels × 24 wide outputs (12 ymm accumulators).
        ///
        /// # Safety
        /// AVX2 + FMA; `taps[t] + m0 + 24 <= planes.len()`, `wb.len() >= 4·taps.len()`,
        /// `tile.len() == 96`.
        #[target_feature(enable = "avx2,fma")]
        pub(super) unsafe fn fwd_avx2(
            planes: &[f32],
            taps: &[usize],
            wb: &[f32],
            m0: usize,
            tile: &mut [f32],
        ) {
            let mut acc = [[_mm256_setzero_ps(); 3]; 4];
            let p = planes.as_ptr();
            for (t, &off) in taps.iter().enumerate() {
                // SAFETY: in bounds by the contract.
                let (x0, x1, x2, ws) = unsafe {
                    let a = p.add(off + m0);
                    (
                        _mm256_loadu_ps(a),
                        _mm256_loadu_ps(a.add(8)),
                        _mm256_loadu_ps(a.add(16)),
                        wb.as_ptr().add(t * 4),
                    )
                };
                for (j, a) in acc.iter_mut().enumerate() {
                    // SAFETY: `t·4 + j < wb.len()` by the contract.
                    let wj = _mm256_set1_ps(unsafe { *ws.add(j) });
                    a[0] = _mm256_fmadd_ps(wj, x0, a[0]);
                    a[1] = _mm256_fmadd_ps(wj, x1, a[1]);
                    a[2] = _mm256_fmadd_ps(wj, x2, a[2]);
                }
            }
            for (j, a) in acc.iter().enumerate() {
                // SAFETY: `j·24 + 24 <= 96 = tile.len()`.
                unsafe {
                    for (v, r) in a.iter().enumerate() {
                        _mm256_storeu_ps(tile.as_mut_ptr().add(j * 24 + v * 8), *r);
                    }
                }
            }
        }

        /// Weight-gradient tile 4 channels × 4 taps (16 zmm accumulators) over `i0..i1`.
        ///
        /// # Safety
        /// AVX-512F; `taps.len() == 4`, `taps[t] + i1 <= planes.len()`, `dy.len() == 4·mpad`,
        /// `i0 <= i1 <= mpad`, `i1 − i0` a multiple of 16, `out.len() == 16`.
        #[target_feature(enable = "avx512f")]
        pub(super) unsafe fn wgrad_avx512(
            planes: &[f32],
            taps: &[usize],
            dy: &[f32],
            mpad: usize,
            i0: usize,
            i1: usize,
            out: &mut [f32],
        ) {
            let mut acc = [[_mm512_setzero_ps(); 4]; 4];
            let (p, d) = (planes.as_ptr(), dy.as_ptr());
            let offs = [taps[0], taps[1], taps[2], taps[3]];
            let mut i = i0;
            while i < i1 {
                // SAFETY: `i + 16 <= i1`, so every read is in bounds by the contract.
                let xs = unsafe {
                    [
                        _mm512_loadu_ps(p.add(offs[0] + i)),
                        _mm512_loadu_ps(p.add(offs[1] + i)),
                        _mm512_loadu_ps(p.add(offs[2] + i)),
                        _mm512_loadu_ps(p.add(offs[3] + i)),
                    ]
                };
                for (j, a) in acc.iter_mut().enumerate() {
                    // SAFETY: `j·mpad + i + 16 <= 4·mpad = dy.len()`.
                    let dj = unsafe { _mm512_loadu_ps(d.add(j * mpad + i)) };
                    for (t, x) in xs.iter().enumerate() {
                        a[t] = _mm512_fmadd_ps(dj, *x, a[t]);
                    }
                }
                i += 16;
            }
            for (j, a) in acc.iter().enumerate() {
                for (t, v) in a.iter().enumerate() {
                    out[j * 4 + t] = _mm512_reduce_add_ps(*v);
                }
            }
        }

        /// Weight-gradient tile 4 channels × 3 taps (12 ymm accumulators) over `i0..i1`.
        ///
        /// # Safety
        /// AVX2 + FMA; `taps.len() == 3`, `taps[t] + i1 <= planes.len()`, `dy.len() == 4·mpad`,
        /// `i0 <= i1 <= mpad`, `i1 − i0` a multiple of 8, `out.len() == 12`.
        #[target_feature(enable = "avx2,fma")]
        pub(super) unsafe fn wgrad_avx2(
            planes: &[f32],
            taps: &[usize],
            dy: &[f32],
            mpad: usize,
            i0: usize,
            i1: usize,
            out: &mut [f32],
        ) {
            let mut acc = [[_mm256_setzero_ps(); 3]; 4];
            let (p, d) = (planes.as_ptr(), dy.as_ptr());
            let offs = [taps[0], taps[1], taps[2]];
            let mut i = i0;
            while i < i1 {
                // SAFETY: `i + 8 <= i1`, so every read is in bounds by the contract.
                let xs = unsafe {
                    [
                        _mm256_loadu_ps(p.add(offs[0] + i)),
                        _mm256_loadu_ps(p.add(offs[1] + i)),
                        _mm256_loadu_ps(p.add(offs[2] + i)),
                    ]
                };
                for (j, a) in acc.iter_mut().enumerate() {
                    // SAFETY: `j·mpad + i + 8 <= 4·mpad = dy.len()`.
                    let dj = unsafe { _mm256_loadu_ps(d.add(j * mpad + i)) };
                    for (t, x) in xs.iter().enumerate() {
                        a[t] = _mm256_fmadd_ps(dj, *x, a[t]);
                    }
                }
                i += 8;
            }
            for (j, a) in acc.iter().enumerate() {
                for (t, v) in a.iter().enumerate() {
                    let mut lanes = [0.0f32; 8];
                    // SAFETY: `lanes` holds 8 floats.
                    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), *v) };
                    out[j * 3 + t] = lanes.iter().sum();
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(n: usize, seed: f32) -> Vec<f32> {
        (0..n).map(|i| (i as f32 * 0.37 + seed).sin()).collect()
    }

    #[test]
    fn one_and_two_threads_give_the_same_result_for_one_and_several_images() {
        for batch in [1, 3] {
            let g = ConvGeom {
                batch,
                c_in: 3,
                h: 11,
                w: 10,
                c_out: 12,
                kh: 3,
                kw: 3,
                stride: 1,
                padding: 1,
            };
            let (x, w) = (ramp(g.batch * g.in_len(), 0.1), ramp(g.c_out * g.k(), 0.7));
            let bias = ramp(g.c_out, 1.3);
            let dy = ramp(g.batch * g.out_len(), 2.1);
            let f1 = forward(&g, &x, &w, Some(&bias), 1).unwrap();
            let f2 = forward(&g, &x, &w, Some(&bias), 2).unwrap();
            assert_eq!(f1, f2, "forward, batch {batch}");
            let w1 = weight_grad(&g, &x, &dy, true, 1).unwrap();
            let w2 = weight_grad(&g, &x, &dy, true, 2).unwrap();
            for (a, b) in w1.iter().zip(&w2) {
                assert!((a - b).abs() <= 1e-4 * (1.0 + a.abs()), "{a} vs {b}");
            }
            assert_eq!(
                input_grad(&g, &dy, &w, 1).unwrap(),
                input_grad(&g, &dy, &w, 2).unwrap()
            );
        }
    }

    #[test]
    fn a_single_tap_kernel_copies_the_shifted_input() {
        // A 3×3 kernel that is 1 at (2, 0) and 0 elsewhere, padding 1: y[r, c] = x[r + 1, c − 1].
        let g = ConvGeom {
            batch: 1,
            c_in: 1,
            h: 5,
            w: 6,
            c_out: 1,
            kh: 3,
            kw: 3,
            stride: 1,
            padding: 1,
        };
        let x: Vec<f32> = (0..30).map(|i| i as f32).collect();
        let mut w = vec![0.0f32; 9];
        w[2 * 3] = 1.0;
        let y = forward(&g, &x, &w, None, 1).unwrap();
        for r in 0..5 {
            for c in 0..6 {
                let want = if r + 1 < 5 && c >= 1 {
                    x[(r + 1) * 6 + c - 1]
                } else {
                    0.0
                };
                assert_eq!(y[r * 6 + c], want, "({r}, {c})");
            }
        }
    }
}
