//! The forward gather of [`super::kernels`] written with AVX-512 intrinsics for the layers the
//! networks have (16 or 32 output channels: one or two registers a pixel).
//!
//! The portable kernel walks each pixel's entries up to its count, so the loop's trip count
//! changes from pixel to pixel (observed and unobserved cells differ) and its branch is
//! mispredicted wherever they mix; its slices are bounds-checked on every entry. This one
//! walks every one of the pixel's `k` slots: the slots after the count hold channel 0 and value
//! 0 ([`SparseInput`]'s invariant), which add exact zeros, so the trip count is the same for
//! every pixel. Output groups whose taps all lie inside the image skip the per-tap border
//! checks, and the accumulators of a group (8 pixels × 1 register, or 4 × 2) stay in
//! registers. The sums are the portable kernel's, in the same order, plus zeros. Interior
//! groups of the networks' two input-layer shapes (7×7 stride 2, 3×3 stride 1) are walked
//! input pixel by input pixel instead (`interior_group`): each pixel's entries are loaded once
//! for the 2–4 outputs of the group that read it, with every accumulator's terms still in
//! the same order.

use std::arch::x86_64::*;

use super::SparseInput;
use super::kernels::Geo;

/// Whether [`fwd_rows`] serves a layer of `opad` padded output channels on this CPU (and
/// under [`crate::mapping::simd::capped`]).
pub(super) fn serves(opad: usize) -> bool {
    use crate::mapping::simd::{Level, level};
    (opad == 16 || opad == 32)
        && level() == Level::Avx512
        && std::arch::is_x86_feature_detected!("fma")
}

/// The portable `fwd_rows` contract: accumulate the entries' contribution into pixel-major
/// `out` (`rows × wo × opad`) for output rows `rows` of sample `b`. Only where [`serves`]
/// says so (the caller checks).
pub(super) fn fwd_rows(
    g: &Geo,
    inp: &SparseInput,
    b: usize,
    rows: std::ops::Range<usize>,
    wt: &[f32],
    out: &mut [f32],
) {
    assert!(serves(g.opad), "gather_avx512: not for this layer or CPU");
    let n = g.h * g.w;
    let k = inp.k;
    // What the unchecked reads below rely on, checked once a call.
    assert!(
        b < inp.batch && rows.end <= g.ho,
        "gather_avx512: rows outside the layer"
    );
    assert!(
        out.len() >= rows.len() * g.wo * g.opad,
        "gather_avx512: output too short"
    );
    assert_eq!(
        wt.len(),
        g.kh * g.kw * g.c_in * g.opad,
        "gather_avx512: weight size"
    );
    let (chans, vals) = (
        &inp.chans[b * n * k..(b + 1) * n * k],
        &inp.vals[b * n * k..(b + 1) * n * k],
    );
    // Every slot's channel is below the input's channel count, which `Geo::new` checked equals
    // the weight's `c_in` ([`SparseInput`]'s invariant, kept by every constructor): not
    // rescanned here, on every layer of every step.
    debug_assert!(
        chans.iter().all(|&c| usize::from(c) < g.c_in),
        "gather_avx512: an entry's channel outside the weight"
    );
    #[allow(unsafe_code)]
    // SAFETY: `serves` checked AVX-512 (F, BW, VL, DQ) and FMA at run time; the asserts above
    // bound every index the kernel forms (pixels of sample `b` inside the image, slots below
    // `k`, taps below `kh · kw`, output pixels of `rows`), and `SparseInput`'s invariant
    // bounds the channels below `c_in`.
    unsafe {
        if g.opad == 16 {
            rows_kernel::<1, 8>(g, k, chans, vals, rows, wt, out);
        } else {
            rows_kernel::<2, 4>(g, k, chans, vals, rows, wt, out);
        }
    }
}

/// `NB` registers of output channels a pixel, `G` output pixels of a row at a time.
#[target_feature(enable = "avx2,fma,avx512f,avx512bw,avx512vl,avx512dq")]
#[allow(unsafe_code)]
unsafe fn rows_kernel<const NB: usize, const G: usize>(
    g: &Geo,
    k: usize,
    chans: &[u16],
    vals: &[f32],
    rows: std::ops::Range<usize>,
    wt: &[f32],
    out: &mut [f32],
) {
    let opad = g.opad;
    let (cp, vp, wp) = (chans.as_ptr(), vals.as_ptr(), wt.as_ptr());
    for (r, y) in rows.enumerate() {
        let (ky0, ky1) = g.taps(y, g.kh, g.h);
        for x0 in (0..g.wo).step_by(G) {
            let gn = G.min(g.wo - x0);
            // Every tap of every output of the group inside the image's columns.
            let interior = gn == G && x0 * g.s >= g.p && (x0 + G - 1) * g.s + g.kw <= g.w + g.p;
            let mut acc = [[_mm512_setzero_ps(); NB]; G];
            // The specialised walk does the interior groups of the shapes it knows; the general
            // walk below does every other group.
            if !(interior
                && unsafe { interior_group::<NB, G>(g, k, cp, vp, wp, y, ky0..ky1, x0, &mut acc) })
            {
                for ky in ky0..ky1 {
                    let iy = y * g.s + ky - g.p;
                    let row = iy * g.w;
                    for kx in 0..g.kw {
                        // SAFETY (all reads below): `ip` is a pixel of the row `iy` of the sample
                        // (inside by `taps` and the column checks), `e < k`, and the weight row
                        // `(tap · c_in + c) · opad + nb · 16 + 16 ≤ wt.len()` since `c < c_in`.
                        let wtap = unsafe { wp.add((ky * g.kw + kx) * g.c_in * opad) };
                        for (t, acc_t) in acc.iter_mut().enumerate() {
                            let ixp = (x0 + t) * g.s + kx;
                            if !interior && (t >= gn || ixp < g.p || ixp - g.p >= g.w) {
                                continue;
                            }
                            let e0 = (row + ixp - g.p) * k;
                            for e in e0..e0 + k {
                                let c = usize::from(unsafe { *cp.add(e) });
                                let v = _mm512_set1_ps(unsafe { *vp.add(e) });
                                let wrow = unsafe { wtap.add(c * opad) };
                                for (nb, a) in acc_t.iter_mut().enumerate() {
                                    *a = _mm512_fmadd_ps(
                                        v,
                                        unsafe { _mm512_loadu_ps(wrow.add(nb * 16)) },
                                        *a,
                                    );
                                }
                            }
                        }
                    }
                }
            }
            for (t, acc_t) in acc.iter().enumerate().take(gn) {
                let px = (r * g.wo + x0 + t) * opad;
                for (nb, a) in acc_t.iter().enumerate() {
                    let o = &mut out[px + nb * 16..px + nb * 16 + 16];
                    // SAFETY: `o` holds 16 floats (a checked slice).
                    unsafe {
                        let cur = _mm512_loadu_ps(o.as_ptr());
                        _mm512_storeu_ps(o.as_mut_ptr(), _mm512_add_ps(cur, *a));
                    }
                }
            }
        }
    }
}

/// An interior group of `G` outputs of the layer shapes the networks have (7×7 stride 2, the
/// stems; 3×3 stride 1, the last up block's input half), walked input pixel by input pixel: a
/// pixel's entries are loaded once and each feeds the 2–4 outputs of the group whose taps read
/// it (the tap offsets are compile-time, so the accumulators stay in registers). Each
/// accumulator adds its terms in the order of the general walk (tap row, tap column, slot), so
/// the sums are the same. Returns `false` (nothing done) for other shapes.
#[target_feature(enable = "avx2,fma,avx512f,avx512bw,avx512vl,avx512dq")]
#[allow(unsafe_code, clippy::too_many_arguments)]
unsafe fn interior_group<const NB: usize, const G: usize>(
    g: &Geo,
    k: usize,
    cp: *const u16,
    vp: *const f32,
    wp: *const f32,
    y: usize,
    kys: std::ops::Range<usize>,
    x0: usize,
    acc: &mut [[__m512; NB]; G],
) -> bool {
    macro_rules! walk {
        ($s:literal, $kw:literal, [$($j:literal)*]) => {{
            let tap_stride = g.c_in * g.opad;
            for ky in kys {
                let row = (y * g.s + ky - g.p) * g.w;
                // SAFETY: the group is interior, so pixel `x0 · s − p + j` of row `iy` is inside
                // the image for every `j` below the span; the caller's other bounds hold.
                let first = (row + x0 * $s - g.p) * k;
                let wky = unsafe { wp.add(ky * $kw * tap_stride) };
                $( unsafe { pixel::<NB, G, $s, $kw, $j>(k, cp, vp, first + $j * k, wky, tap_stride, g.opad, acc) }; )*
            }
            true
        }};
    }
    match (g.s, g.kw, g.kh, G) {
        (2, 7, 7, 8) => walk!(2, 7, [0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20]),
        (2, 7, 7, 4) => walk!(2, 7, [0 1 2 3 4 5 6 7 8 9 10 11 12]),
        (1, 3, 3, 8) => walk!(1, 3, [0 1 2 3 4 5 6 7 8 9]),
        (1, 3, 3, 4) => walk!(1, 3, [0 1 2 3 4 5]),
        _ => false,
    }
}

/// Input pixel `J` of an interior group (its slots from `e0`): every slot against the taps
/// `J − S·t` of the outputs `t` that read it.
#[target_feature(enable = "avx2,fma,avx512f,avx512bw,avx512vl,avx512dq")]
#[allow(unsafe_code, clippy::too_many_arguments)]
#[inline]
unsafe fn pixel<
    const NB: usize,
    const G: usize,
    const S: usize,
    const KW: usize,
    const J: usize,
>(
    k: usize,
    cp: *const u16,
    vp: *const f32,
    e0: usize,
    wky: *const f32,
    tap_stride: usize,
    opad: usize,
    acc: &mut [[__m512; NB]; G],
) {
    for e in e0..e0 + k {
        // SAFETY: the caller's (see `interior_group`).
        let c = usize::from(unsafe { *cp.add(e) });
        let v = _mm512_set1_ps(unsafe { *vp.add(e) });
        let wc = unsafe { wky.add(c * opad) };
        for (t, acc_t) in acc.iter_mut().enumerate() {
            if J >= S * t && J - S * t < KW {
                let wrow = unsafe { wc.add((J - S * t) * tap_stride) };
                for (nb, a) in acc_t.iter_mut().enumerate() {
                    *a = _mm512_fmadd_ps(v, unsafe { _mm512_loadu_ps(wrow.add(nb * 16)) }, *a);
                }
            }
        }
    }
}
