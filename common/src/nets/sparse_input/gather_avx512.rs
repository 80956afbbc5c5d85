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
//! registers. The sums are the portable kernel's, in the same order, plus zeros.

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
