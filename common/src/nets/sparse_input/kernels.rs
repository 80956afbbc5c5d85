//! The kernels of [`super`]: the layer geometry, the weight repacking, the gather and its
//! weight gradient (compiled for each SIMD level), the constant channels' bias maps and
//! rectangle sums, the per-layer cache, and the forward and weight gradient of a batch.

use std::sync::Arc;

use rayon::prelude::*;

use candle_core::Result;

use super::{LANES, SparseInput};
use crate::mapping::simd;
use crate::nets::conv_op::compute_threads;

/// Geometry of one layer.
#[derive(Debug, Clone, Copy)]
pub(super) struct Geo {
    pub(super) c_in: usize,
    pub(super) h: usize,
    pub(super) w: usize,
    pub(super) c_out: usize,
    /// `c_out` rounded up to [`LANES`].
    pub(super) opad: usize,
    pub(super) kh: usize,
    pub(super) kw: usize,
    pub(super) s: usize,
    pub(super) p: usize,
    pub(super) ho: usize,
    pub(super) wo: usize,
}

impl Geo {
    pub(super) fn new(inp: &SparseInput, wdims: &[usize], s: usize, p: usize) -> Result<Geo> {
        let &[c_out, c_in, kh, kw] = wdims else {
            candle_core::bail!("sparse conv: weight must be (o, c, kh, kw), got {wdims:?}");
        };
        if c_in != inp.channels {
            candle_core::bail!(
                "sparse conv: weight has {c_in} input channels, the input {}",
                inp.channels
            );
        }
        if s == 0 || inp.h + 2 * p < kh || inp.w + 2 * p < kw || c_out == 0 {
            candle_core::bail!(
                "sparse conv: kernel {kh}×{kw} stride {s} padding {p} on a {}×{} input",
                inp.h,
                inp.w
            );
        }
        Ok(Geo {
            c_in,
            h: inp.h,
            w: inp.w,
            c_out,
            opad: c_out.div_ceil(LANES) * LANES,
            kh,
            kw,
            s,
            p,
            ho: (inp.h + 2 * p - kh) / s + 1,
            wo: (inp.w + 2 * p - kw) / s + 1,
        })
    }

    /// Taps `k` whose input `o · s + k − p` lies in `0..len`.
    #[inline(always)]
    pub(super) fn taps(&self, o: usize, k: usize, len: usize) -> (usize, usize) {
        let base = o * self.s;
        let lo = self.p.saturating_sub(base);
        let hi = (len + self.p).saturating_sub(base).min(k);
        (lo, hi.max(lo))
    }

    fn ntaps(&self) -> usize {
        self.kh * self.kw
    }
}

/// 16 floats aligned to 64 bytes: one cache line.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
struct Line([f32; 16]);

/// Floats in whole 64-byte cache lines. The repacked weight, the pixel-major forward output
/// (`out_t`), the pixel-major output gradient (`dy_t`) and the weight-gradient accumulators live
/// in these, so that each of their rows (a multiple of 16 floats) starts a line and a 16-float
/// vector load or store never straddles two lines (a `Vec<f32>` is only 16-byte aligned, and
/// then three of four rows' accesses do).
#[derive(Debug, Clone)]
pub(super) struct Lines {
    lines: Vec<Line>,
    len: usize,
}

impl Lines {
    /// `len` zeros.
    fn zeroed(len: usize) -> Lines {
        Lines {
            lines: vec![Line([0.0; 16]); len.div_ceil(16)],
            len,
        }
    }
}

impl std::ops::Deref for Lines {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        #[allow(unsafe_code)]
        // SAFETY: `Line` is `repr(C)` around `[f32; 16]` (64 bytes, no padding), so the lines
        // are `16 · lines.len() ≥ len` contiguous initialised floats.
        unsafe {
            std::slice::from_raw_parts(self.lines.as_ptr().cast::<f32>(), self.len)
        }
    }
}

impl std::ops::DerefMut for Lines {
    fn deref_mut(&mut self) -> &mut [f32] {
        #[allow(unsafe_code)]
        // SAFETY: as in `deref`, borrowed mutably through `self`.
        unsafe {
            std::slice::from_raw_parts_mut(self.lines.as_mut_ptr().cast::<f32>(), self.len)
        }
    }
}

/// `w` (o, c, kh, kw) → `wt[(tap · c_in + c) · opad + o]` (padded lanes 0).
fn repack(g: &Geo, w: &[f32]) -> Lines {
    let t = g.ntaps();
    let mut wt = Lines::zeroed(t * g.c_in * g.opad);
    for o in 0..g.c_out {
        for c in 0..g.c_in {
            for tap in 0..t {
                wt[(tap * g.c_in + c) * g.opad + o] = w[(o * g.c_in + c) * t + tap];
            }
        }
    }
    wt
}

/// `wt` layout → (o, c, kh, kw).
fn unpack(g: &Geo, wt: &[f32]) -> Vec<f32> {
    let t = g.ntaps();
    let mut w = vec![0f32; g.c_out * g.c_in * t];
    for o in 0..g.c_out {
        for c in 0..g.c_in {
            for tap in 0..t {
                w[(o * g.c_in + c) * t + tap] = wt[(tap * g.c_in + c) * g.opad + o];
            }
        }
    }
    w
}

/// Accumulate the entries' contribution into pixel-major `out` (`rows × wo × opad`) for
/// output rows `rows` of sample `b`: the gather kernel.
#[inline(always)]
fn fwd_rows<M: Madd>(
    g: &Geo,
    inp: &SparseInput,
    b: usize,
    rows: std::ops::Range<usize>,
    wt: &[f32],
    out: &mut [f32],
) {
    let n = g.h * g.w;
    let k = inp.k;
    let opad = g.opad;
    for (r, y) in rows.enumerate() {
        let (ky0, ky1) = g.taps(y, g.kh, g.h);
        // GROUP outputs of a row at a time, each with its own accumulators: the chains of
        // multiply-adds are independent, so they overlap instead of waiting on one another.
        for x0 in (0..g.wo).step_by(GROUP) {
            let gn = GROUP.min(g.wo - x0);
            // The taps valid for any output of the group (each output checks its own).
            let (kx0, _) = g.taps(x0 + gn - 1, g.kw, g.w);
            let (_, kx1) = g.taps(x0, g.kw, g.w);
            for ob in (0..opad).step_by(LANES) {
                let mut acc = [[0f32; LANES]; GROUP];
                for ky in ky0..ky1 {
                    let iy = y * g.s + ky - g.p;
                    let row_base = b * n + iy * g.w;
                    for kx in kx0..kx1 {
                        let tap_base = (ky * g.kw + kx) * g.c_in;
                        for (t, acc_t) in acc.iter_mut().enumerate() {
                            let ixp = (x0 + t) * g.s + kx;
                            if t >= gn || ixp < g.p || ixp - g.p >= g.w {
                                continue;
                            }
                            let ip = row_base + ixp - g.p;
                            let e0 = ip * k;
                            let cnt = usize::from(inp.counts[ip]);
                            let chans = &inp.chans[e0..e0 + cnt];
                            let vals = &inp.vals[e0..e0 + cnt];
                            for (&c, &v) in chans.iter().zip(vals) {
                                let off = (tap_base + usize::from(c)) * opad + ob;
                                let wrow: &[f32; LANES] =
                                    wt[off..off + LANES].try_into().expect("LANES floats");
                                for l in 0..LANES {
                                    acc_t[l] = M::madd(v, wrow[l], acc_t[l]);
                                }
                            }
                        }
                    }
                }
                for (t, acc_t) in acc.iter().enumerate().take(gn) {
                    let px = r * g.wo + x0 + t;
                    for (o, a) in out[px * opad + ob..px * opad + ob + LANES]
                        .iter_mut()
                        .zip(acc_t)
                    {
                        *o += a;
                    }
                }
            }
        }
    }
}

/// Output pixels of a row the gather computes together.
const GROUP: usize = 4;

/// Accumulate the entries' weight gradient of output rows `rows` of sample `b` into `dwt`
/// (the `wt` layout), from pixel-major `dy` of those rows (`rows × wo × opad`).
#[inline(always)]
fn wgrad_rows<M: Madd>(
    g: &Geo,
    inp: &SparseInput,
    b: usize,
    rows: std::ops::Range<usize>,
    dy: &[f32],
    dwt: &mut [f32],
) {
    let n = g.h * g.w;
    let k = inp.k;
    let opad = g.opad;
    for (r, y) in rows.enumerate() {
        let (ky0, ky1) = g.taps(y, g.kh, g.h);
        for x in 0..g.wo {
            let (kx0, kx1) = g.taps(x, g.kw, g.w);
            let d_px = &dy[(r * g.wo + x) * opad..(r * g.wo + x + 1) * opad];
            for ky in ky0..ky1 {
                let iy = y * g.s + ky - g.p;
                for kx in kx0..kx1 {
                    let ix = x * g.s + kx - g.p;
                    let ip = b * n + iy * g.w + ix;
                    let cnt = usize::from(inp.counts[ip]);
                    let tap_base = (ky * g.kw + kx) * g.c_in;
                    let e0 = ip * k;
                    for e in e0..e0 + cnt {
                        let c = usize::from(inp.chans[e]);
                        let v = inp.vals[e];
                        let off = (tap_base + c) * opad;
                        let drow = &mut dwt[off..off + opad];
                        for (dw, &d) in drow.iter_mut().zip(d_px) {
                            *dw = M::madd(v, d, *dw);
                        }
                    }
                }
            }
        }
    }
}

/// `a · b + c`, fused (one rounding, the FMA instruction) or not.
trait Madd {
    fn madd(a: f32, b: f32, c: f32) -> f32;
}

/// `f32::mul_add`: used only in functions compiled with `fma` (else it is a libm call).
struct Fused;

impl Madd for Fused {
    #[inline(always)]
    fn madd(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }
}

/// A multiply and an add.
struct Plain;

impl Madd for Plain {
    #[inline(always)]
    fn madd(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

/// Whether this CPU has FMA (checked with the level the code runs at).
#[cfg(target_arch = "x86_64")]
fn has_fma() -> bool {
    std::arch::is_x86_feature_detected!("fma")
}

/// `$name(args)`: `$body` compiled for AVX-512 + FMA, AVX2 + FMA, AVX2 and the baseline, the
/// best the CPU has (and [`simd::capped`] allows) chosen when called.
macro_rules! compiled_four_times {
    ($name:ident, $body:ident, ($($arg:ident : $ty:ty),*)) => {
        fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma,avx512f,avx512bw,avx512vl,avx512dq")]
            fn avx512($($arg: $ty),*) {
                $body::<Fused>($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            fn avx2_fma($($arg: $ty),*) {
                $body::<Fused>($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2")]
            fn avx2($($arg: $ty),*) {
                $body::<Plain>($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            {
                use simd::Level;
                match (simd::level(), has_fma()) {
                    #[allow(unsafe_code)]
                    // SAFETY: `level` returns `Avx512` only where the CPU has avx2, avx512f,
                    // avx512bw, avx512vl and avx512dq, and `has_fma` detected fma at run time.
                    (Level::Avx512, true) => unsafe { avx512($($arg),*) },
                    #[allow(unsafe_code)]
                    // SAFETY: AVX2 (from `level`) and fma detected at run time.
                    (Level::Avx2, true) => unsafe { avx2_fma($($arg),*) },
                    #[allow(unsafe_code)]
                    // SAFETY: `level` returns `Avx2` or above only where the CPU has AVX2.
                    (Level::Avx512 | Level::Avx2, false) => unsafe { avx2($($arg),*) },
                    (Level::Baseline, _) => $body::<Plain>($($arg),*),
                }
            }
            #[cfg(not(target_arch = "x86_64"))]
            {
                $body::<Plain>($($arg),*)
            }
        }
    };
}

compiled_four_times!(fwd_rows_best, fwd_rows, (g: &Geo, inp: &SparseInput, b: usize, rows: std::ops::Range<usize>, wt: &[f32], out: &mut [f32]));
/// The forward gather on the best kernel for this layer and CPU: the AVX-512 one
/// ([`super::gather_avx512`]) where it serves, else the portable one.
fn fwd_rows_fast(
    g: &Geo,
    inp: &SparseInput,
    b: usize,
    rows: std::ops::Range<usize>,
    wt: &[f32],
    out: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if super::gather_avx512::serves(g.opad) {
        return super::gather_avx512::fwd_rows(g, inp, b, rows, wt, out);
    }
    fwd_rows_best(g, inp, b, rows, wt, out);
}

compiled_four_times!(wgrad_rows_best, wgrad_rows, (g: &Geo, inp: &SparseInput, b: usize, rows: std::ops::Range<usize>, dy: &[f32], dwt: &mut [f32]));

/// Output rows per parallel task (a divisor of `ho`): one task per sample on one thread,
/// else enough tasks for every thread.
fn rows_per_task(g: &Geo, batch: usize, threads: usize) -> usize {
    if threads <= 1 {
        return g.ho;
    }
    let want_tasks = threads * 4;
    let mut r = (g.ho * batch).div_ceil(want_tasks).clamp(1, g.ho);
    while !g.ho.is_multiple_of(r) {
        r -= 1;
    }
    r
}

/// 2-D prefix sums of the kernel of each channel in `chans`: `P[c][(ky · (kw+1) + kx) · opad + o]`
/// = Σ of `wt` over taps `< ky, < kx`.
fn kernel_prefix(g: &Geo, wt: &[f32], c: usize) -> Vec<f32> {
    let (kh1, kw1, opad) = (g.kh + 1, g.kw + 1, g.opad);
    let mut pre = vec![0f32; kh1 * kw1 * opad];
    for ky in 0..g.kh {
        for kx in 0..g.kw {
            let tap = ky * g.kw + kx;
            let src = &wt[(tap * g.c_in + c) * opad..(tap * g.c_in + c + 1) * opad];
            for o in 0..opad {
                pre[((ky + 1) * kw1 + kx + 1) * opad + o] = src[o]
                    + pre[(ky * kw1 + kx + 1) * opad + o]
                    + pre[((ky + 1) * kw1 + kx) * opad + o]
                    - pre[(ky * kw1 + kx) * opad + o];
            }
        }
    }
    pre
}

/// The bias map (pixel-major, `ho · wo · opad`) of a channel that is 1 everywhere.
fn constant_map(g: &Geo, wt: &[f32], c: usize) -> Vec<f32> {
    let pre = kernel_prefix(g, wt, c);
    let (kw1, opad) = (g.kw + 1, g.opad);
    let mut m = vec![0f32; g.ho * g.wo * opad];
    for y in 0..g.ho {
        let (a0, a1) = g.taps(y, g.kh, g.h);
        for x in 0..g.wo {
            let (b0, b1) = g.taps(x, g.kw, g.w);
            let dst = &mut m[(y * g.wo + x) * opad..(y * g.wo + x + 1) * opad];
            for o in 0..opad {
                dst[o] = pre[(a1 * kw1 + b1) * opad + o]
                    - pre[(a0 * kw1 + b1) * opad + o]
                    - pre[(a1 * kw1 + b0) * opad + o]
                    + pre[(a0 * kw1 + b0) * opad + o];
            }
        }
    }
    m
}

/// What a layer keeps between calls with the same weights: the repacked weight, the shared
/// planes' convolution and the constant channels' bias maps. Checked against the weight's
/// values (and the shared planes' identity) on every call, so a changed weight (a training
/// step, new weights from the learner) is never served stale results.
#[derive(Debug, Clone, Default)]
pub struct SparseCache(Arc<std::sync::Mutex<Option<CacheEntry>>>);

#[derive(Debug)]
struct CacheEntry {
    /// The weight (o, c, kh, kw) the entry was built from, and the layer's shape.
    w: Vec<f32>,
    dims: [usize; 6],
    wt: Arc<Lines>,
    shared: Option<(Arc<SparseInput>, Arc<Vec<f32>>)>,
    constants: Vec<(u16, Arc<Vec<f32>>)>,
}

/// The pieces [`forward`] needs that depend on the weight alone (and the shared planes).
struct Prepared {
    wt: Arc<Lines>,
    shared: Option<Arc<Vec<f32>>>,
    constants: Vec<(u16, Arc<Vec<f32>>)>,
}

fn shared_map(g: &Geo, s: &SparseInput, wt: &[f32]) -> Vec<f32> {
    let mut m = vec![0f32; g.ho * g.wo * g.opad];
    fwd_rows_fast(g, s, 0, 0..g.ho, wt, &mut m);
    m
}

fn prepare(g: &Geo, inp: &SparseInput, w: &[f32], cache: Option<&SparseCache>) -> Prepared {
    let dims = [g.c_out, g.c_in, g.kh, g.kw, g.ho, g.wo];
    let mut chans: Vec<u16> = inp.constants.iter().flatten().map(|&(c, _)| c).collect();
    chans.sort_unstable();
    chans.dedup();
    let Some(cache) = cache else {
        let wt = repack(g, w);
        return Prepared {
            shared: inp.shared.as_ref().map(|s| Arc::new(shared_map(g, s, &wt))),
            constants: chans
                .iter()
                .map(|&c| (c, Arc::new(constant_map(g, &wt, usize::from(c)))))
                .collect(),
            wt: Arc::new(wt),
        };
    };
    let mut slot = cache.0.lock().unwrap_or_else(|p| p.into_inner());
    if !slot
        .as_ref()
        .is_some_and(|e| e.dims == dims && e.w.as_slice() == w)
    {
        *slot = Some(CacheEntry {
            w: w.to_vec(),
            dims,
            wt: Arc::new(repack(g, w)),
            shared: None,
            constants: Vec::new(),
        });
    }
    let e = slot.as_mut().expect("filled above");
    let shared = inp.shared.as_ref().map(|s| match &e.shared {
        Some((key, m)) if Arc::ptr_eq(key, s) || **key == **s => m.clone(),
        _ => {
            let m = Arc::new(shared_map(g, s, &e.wt));
            e.shared = Some((s.clone(), m.clone()));
            m
        }
    });
    let constants = chans
        .iter()
        .map(|&c| {
            if let Some((_, m)) = e.constants.iter().find(|(k, _)| *k == c) {
                return (c, m.clone());
            }
            let m = Arc::new(constant_map(g, &e.wt, usize::from(c)));
            e.constants.push((c, m.clone()));
            (c, m)
        })
        .collect();
    Prepared {
        wt: e.wt.clone(),
        shared,
        constants,
    }
}

/// Forward: `(b, c_out, ho, wo)` channel-major.
pub(super) fn forward(
    g: &Geo,
    inp: &SparseInput,
    w: &[f32],
    cache: Option<&SparseCache>,
) -> Vec<f32> {
    let per = g.ho * g.wo * g.opad;
    let prep = prepare(g, inp, w, cache);
    let (wt, shared, const_maps) = (&**prep.wt, prep.shared, prep.constants);
    let threads = compute_threads();
    let r = rows_per_task(g, inp.batch, threads);
    let tasks_per_sample = g.ho / r;
    let chunk = r * g.wo * g.opad;
    let mut out_t = Lines::zeroed(inp.batch * per);
    let task = |t: usize, out: &mut [f32]| {
        let (b, y0) = (t / tasks_per_sample, (t % tasks_per_sample) * r);
        let px0 = y0 * g.wo * g.opad;
        let len = out.len();
        if let Some(m) = &shared {
            out.copy_from_slice(&m[px0..px0 + len]);
        }
        for &(c, v) in &inp.constants[b] {
            let m = &const_maps
                .iter()
                .find(|(k, _)| *k == c)
                .expect("built above")
                .1;
            for (o, &x) in out.iter_mut().zip(&m[px0..px0 + len]) {
                *o += v * x;
            }
        }
        fwd_rows_fast(g, inp, b, y0..y0 + r, wt, out);
    };
    if threads <= 1 {
        out_t
            .chunks_mut(chunk)
            .enumerate()
            .for_each(|(t, o)| task(t, o));
    } else {
        out_t
            .par_chunks_mut(chunk)
            .enumerate()
            .for_each(|(t, o)| task(t, o));
    }
    // Pixel-major → channel-major.
    let npx = g.ho * g.wo;
    let mut out = vec![0f32; inp.batch * g.c_out * npx];
    for b in 0..inp.batch {
        let src = &out_t[b * per..(b + 1) * per];
        let dst = &mut out[b * g.c_out * npx..(b + 1) * g.c_out * npx];
        // In blocks of pixels, each channel's run written contiguously (one store per pixel
        // strided by the plane size would hit the same cache sets for every channel).
        for p0 in (0..npx).step_by(TRANSPOSE_BLOCK) {
            let p1 = (p0 + TRANSPOSE_BLOCK).min(npx);
            for o in 0..g.c_out {
                for (d, px) in dst[o * npx + p0..o * npx + p1].iter_mut().zip(p0..p1) {
                    *d = src[px * g.opad + o];
                }
            }
        }
    }
    out
}

/// Pixels per block of the layout transposes.
const TRANSPOSE_BLOCK: usize = 64;

/// Weight gradient (o, c, kh, kw) from `dy` (b, c_out, ho, wo) channel-major.
pub(super) fn weight_grad(g: &Geo, inp: &SparseInput, dy: &[f32]) -> Vec<f32> {
    let npx = g.ho * g.wo;
    let per = npx * g.opad;
    // Channel-major → pixel-major (padded lanes 0).
    let mut dy_t = Lines::zeroed(inp.batch * per);
    for b in 0..inp.batch {
        let src = &dy[b * g.c_out * npx..(b + 1) * g.c_out * npx];
        let dst = &mut dy_t[b * per..(b + 1) * per];
        for p0 in (0..npx).step_by(TRANSPOSE_BLOCK) {
            let p1 = (p0 + TRANSPOSE_BLOCK).min(npx);
            for o in 0..g.c_out {
                for (&v, px) in src[o * npx + p0..o * npx + p1].iter().zip(p0..p1) {
                    dst[px * g.opad + o] = v;
                }
            }
        }
    }
    let wlen = g.ntaps() * g.c_in * g.opad;
    let threads = compute_threads();
    let r = rows_per_task(g, inp.batch, threads);
    let tasks_per_sample = g.ho / r;
    let chunk = r * g.wo * g.opad;
    let ntasks = inp.batch * tasks_per_sample;
    let run = |tasks: std::ops::Range<usize>| {
        let mut acc = Lines::zeroed(wlen);
        for t in tasks {
            let (b, y0) = (t / tasks_per_sample, (t % tasks_per_sample) * r);
            let d = &dy_t[t * chunk..(t + 1) * chunk];
            wgrad_rows_best(g, inp, b, y0..y0 + r, d, &mut acc);
        }
        acc
    };
    let mut dwt = if threads <= 1 || ntasks < 2 {
        run(0..ntasks)
    } else {
        let parts = threads.min(ntasks);
        (0..parts)
            .into_par_iter()
            .map(|i| run(i * ntasks / parts..(i + 1) * ntasks / parts))
            .reduce_with(|mut a, b| {
                for (x, y) in a.iter_mut().zip(b.iter()) {
                    *x += y;
                }
                a
            })
            .unwrap_or_else(|| Lines::zeroed(wlen))
    };
    // Shared planes: their weight gradient against Σ_b dy.
    let needs_sum = inp.shared.is_some();
    if needs_sum {
        let mut sum = vec![0f32; per];
        for b in 0..inp.batch {
            for (s, &d) in sum.iter_mut().zip(&dy_t[b * per..(b + 1) * per]) {
                *s += d;
            }
        }
        if let Some(s) = &inp.shared {
            wgrad_rows_best(g, s, 0, 0..g.ho, &sum, &mut dwt);
        }
    }
    // Constant channels: Σ_b v_b · (rectangle sums of dy over each tap's valid outputs).
    let mut chans: Vec<u16> = inp.constants.iter().flatten().map(|&(c, _)| c).collect();
    chans.sort_unstable();
    chans.dedup();
    let (wo1, opad) = (g.wo + 1, g.opad);
    for c in chans {
        let mut sum = vec![0f32; per];
        for b in 0..inp.batch {
            for &(cc, v) in &inp.constants[b] {
                if cc == c {
                    for (s, &d) in sum.iter_mut().zip(&dy_t[b * per..(b + 1) * per]) {
                        *s += v * d;
                    }
                }
            }
        }
        // pre[(y · (wo+1) + x) · opad + o] = Σ of sum over rows < y, columns < x.
        let mut pre = vec![0f32; (g.ho + 1) * wo1 * opad];
        for y in 0..g.ho {
            for x in 0..g.wo {
                for o in 0..opad {
                    pre[((y + 1) * wo1 + x + 1) * opad + o] = sum[(y * g.wo + x) * opad + o]
                        + pre[(y * wo1 + x + 1) * opad + o]
                        + pre[((y + 1) * wo1 + x) * opad + o]
                        - pre[(y * wo1 + x) * opad + o];
                }
            }
        }
        for ky in 0..g.kh {
            // Outputs y with 0 ≤ y·s + ky − p < h.
            let (y0, y1) = out_range(ky, g.p, g.s, g.h, g.ho);
            for kx in 0..g.kw {
                let (x0, x1) = out_range(kx, g.p, g.s, g.w, g.wo);
                let dst = (((ky * g.kw + kx) * g.c_in) + usize::from(c)) * opad;
                for o in 0..opad {
                    dwt[dst + o] += pre[(y1 * wo1 + x1) * opad + o]
                        - pre[(y0 * wo1 + x1) * opad + o]
                        - pre[(y1 * wo1 + x0) * opad + o]
                        + pre[(y0 * wo1 + x0) * opad + o];
                }
            }
        }
    }
    unpack(g, &dwt)
}

/// Outputs `y ∈ [lo, hi)` whose input `y · s + k − p` lies in `0..len` (at most `n_out`).
fn out_range(k: usize, p: usize, s: usize, len: usize, n_out: usize) -> (usize, usize) {
    // y · s ≥ p − k  and  y · s ≤ len − 1 + p − k.
    let lo = if p > k { (p - k).div_ceil(s) } else { 0 };
    let top = len - 1 + p;
    let hi = if top >= k {
        ((top - k) / s + 1).min(n_out)
    } else {
        0
    };
    (lo.min(hi), hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every row of a repacked weight starts a cache line, its values are the weight's, and
    /// unpacking gives the weight back.
    #[test]
    fn the_repacked_weight_rows_start_cache_lines() {
        for (c_out, c_in, k) in [(16, 87, 7), (32, 42, 3), (5, 3, 1)] {
            let inp = SparseInput::new(1, c_in, 12, 12, 2).unwrap();
            let g = Geo::new(&inp, &[c_out, c_in, k, k], 1, k / 2).unwrap();
            let w: Vec<f32> = (0..c_out * c_in * k * k)
                .map(|i| i as f32 * 0.5 - 3.0)
                .collect();
            let wt = repack(&g, &w);
            assert_eq!(wt.len(), k * k * c_in * g.opad);
            for row in wt.chunks(g.opad) {
                assert_eq!(row.as_ptr() as usize % 64, 0, "({c_out}, {c_in}, {k})");
            }
            assert_eq!(unpack(&g, &wt), w);
            let mut z = Lines::zeroed(37);
            assert_eq!(z.len(), 37);
            assert!(z.iter().all(|&v| v == 0.0));
            z[36] = 1.0;
            assert_eq!(z.iter().sum::<f32>(), 1.0);
        }
    }
}
