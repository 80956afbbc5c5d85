//! The segmentation network's 1×1 head fused with the arg-max over classes, one frame row at
//! a time ([`SegNet::head_argmax`](super::net::SegNet::head_argmax)).
//!
//! Two kernels compute the same thing bit for bit: every class score is the bias plus the
//! channels' products in channel order, each a fused multiply-add, and the arg-max keeps the
//! lower class on ties.
//! - [`head_row`] goes class by class over the whole row, the scores in a row-long buffer
//!   (compiled for AVX2 + FMA where the CPU has them).
//! - With AVX-512 and 8 or 16 channels, `avx512::row` goes 16 pixels at a time: their channels
//!   stay in registers, 8 classes' scores are summed side by side (independent FMA chains),
//!   and the running maximum and its class are vector registers, so no score is stored.

use super::SEG_CLASSES;

/// One row of frame pixels for the fused head.
pub(super) struct HeadRow<'a> {
    /// One sample's head input, channel-major planes of `plane` values.
    pub features: &'a [f32],
    /// Values per channel plane.
    pub plane: usize,
    /// Index of the row's first frame pixel within a plane.
    pub first: usize,
    /// Input channels.
    pub channels: usize,
    /// Head weight (classes × channels) and bias (classes).
    pub weight: &'a [f32],
    /// Head bias (classes).
    pub bias: &'a [f32],
}

/// Class scores of every pixel of a row, class by class, keeping the arg-max in `arg` (ties
/// to the lower class). `FMA`: fused multiply-adds (compiled with the `fma` feature only).
#[inline(always)]
pub(super) fn head_row<const FMA: bool>(
    r: &HeadRow<'_>,
    acc: &mut [f32],
    best: &mut [f32],
    arg: &mut [u8],
) {
    let n = arg.len();
    for k in 0..SEG_CLASSES {
        acc.fill(r.bias[k]);
        for ch in 0..r.channels {
            let wk = r.weight[k * r.channels + ch];
            let start = ch * r.plane + r.first;
            let src = &r.features[start..start + n];
            for (a, &x) in acc.iter_mut().zip(src) {
                *a = if FMA { x.mul_add(wk, *a) } else { *a + wk * x };
            }
        }
        if k == 0 {
            best.copy_from_slice(acc);
            arg.fill(0);
            continue;
        }
        for ((bv, a), &x) in best.iter_mut().zip(arg.iter_mut()).zip(acc.iter()) {
            if x > *bv {
                *bv = x;
                *a = k as u8;
            }
        }
    }
}

/// The fastest kernel this CPU runs for the row: AVX-512 (8 or 16 channels), else [`head_row`]
/// compiled for AVX2 + FMA where the CPU has them (detected at run time), else for the
/// baseline. `acc` and `best` are scratch of the row's length.
pub(super) fn head_row_best(r: &HeadRow<'_>, acc: &mut [f32], best: &mut [f32], arg: &mut [u8]) {
    #[cfg(target_arch = "x86_64")]
    {
        if avx512::row(r, arg) {
            return;
        }
        head_row_avx2(r, acc, best, arg);
    }
    #[cfg(not(target_arch = "x86_64"))]
    head_row::<false>(r, acc, best, arg);
}

/// [`head_row`] with FMA where the CPU has AVX2 + FMA, else without.
#[cfg(target_arch = "x86_64")]
fn head_row_avx2(r: &HeadRow<'_>, acc: &mut [f32], best: &mut [f32], arg: &mut [u8]) {
    #[target_feature(enable = "avx2,fma")]
    fn avx2_fma(r: &HeadRow<'_>, acc: &mut [f32], best: &mut [f32], arg: &mut [u8]) {
        head_row::<true>(r, acc, best, arg);
    }
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        #[allow(unsafe_code)]
        // SAFETY: avx2 and fma were detected at run time, the one requirement of calling a
        // function compiled with them.
        unsafe {
            avx2_fma(r, acc, best, arg)
        };
        return;
    }
    head_row::<false>(r, acc, best, arg);
}

#[cfg(target_arch = "x86_64")]
pub(super) mod avx512 {
    use std::arch::x86_64::*;

    use super::{HeadRow, SEG_CLASSES};

    /// Whether the CPU runs [`row`]'s kernel.
    pub fn available() -> bool {
        std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("fma")
    }

    /// The row's arg-max classes into `arg` with the AVX-512 kernel; `false` (nothing written)
    /// where the CPU lacks AVX-512, the channel count is not 8 or 16, or a buffer is shorter
    /// than the row needs.
    pub fn row(r: &HeadRow<'_>, arg: &mut [u8]) -> bool {
        let n = arg.len();
        let c = r.channels;
        let fits = (c == 8 || c == 16)
            && r.weight.len() >= SEG_CLASSES * c
            && r.bias.len() >= SEG_CLASSES
            && (c - 1)
                .checked_mul(r.plane)
                .and_then(|v| v.checked_add(r.first + n))
                .is_some_and(|end| end <= r.features.len());
        if !fits || !available() {
            return false;
        }
        #[allow(unsafe_code)]
        // SAFETY: the features were checked above to hold every channel's `n` values from
        // `first`, weight and bias every class's, and the CPU to have the kernel's features.
        unsafe {
            if c == 8 {
                row_c::<8>(r, arg);
            } else {
                row_c::<16>(r, arg);
            }
        }
        true
    }

    /// The kernel for `C` channels (see the module's doc).
    ///
    /// # Safety
    /// The CPU has AVX-512 F/BW/VL and FMA; `r.features` holds `C` planes' `arg.len()` values
    /// from `r.first`; `r.weight` holds `SEG_CLASSES × C` values and `r.bias` `SEG_CLASSES`.
    #[target_feature(enable = "avx2,fma,avx512f,avx512bw,avx512vl")]
    #[allow(unsafe_code)]
    unsafe fn row_c<const C: usize>(r: &HeadRow<'_>, arg: &mut [u8]) {
        let n = arg.len();
        let fp = r.features.as_ptr();
        let wp = r.weight.as_ptr();
        let bp = r.bias.as_ptr();
        for x0 in (0..n).step_by(16) {
            let lanes = (n - x0).min(16);
            let mask: __mmask16 = if lanes == 16 {
                0xffff
            } else {
                (1u16 << lanes) - 1
            };
            let mut f = [_mm512_setzero_ps(); C];
            for (ch, v) in f.iter_mut().enumerate() {
                // SAFETY: inside the channel's row by the caller's contract; masked lanes are
                // not read.
                *v = unsafe { _mm512_maskz_loadu_ps(mask, fp.add(ch * r.plane + r.first + x0)) };
            }
            let mut best = _mm512_setzero_ps();
            let mut best_k = _mm512_setzero_si512();
            let mut k0 = 0;
            while k0 + 8 <= SEG_CLASSES {
                // SAFETY: classes k0..k0 + 8 < SEG_CLASSES, the caller's contract.
                unsafe { classes::<C, 8>(&f, wp, bp, k0, &mut best, &mut best_k) };
                k0 += 8;
            }
            while k0 < SEG_CLASSES {
                // SAFETY: as above, one class.
                unsafe { classes::<C, 1>(&f, wp, bp, k0, &mut best, &mut best_k) };
                k0 += 1;
            }
            let bytes = _mm512_cvtepi32_epi8(best_k);
            // SAFETY: `x0 + lanes ≤ n = arg.len()`; masked bytes are not written.
            unsafe { _mm_mask_storeu_epi8(arg.as_mut_ptr().add(x0).cast(), mask, bytes) };
        }
    }

    /// Classes `k0..k0 + J` of one 16-pixel vector: their scores side by side (bias, then
    /// each channel's fused multiply-add in channel order), then folded into the running
    /// maximum in class order (strictly greater wins, so ties keep the lower class; class 0
    /// starts the maximum).
    ///
    /// # Safety
    /// As [`row_c`]'s, with `k0 + J ≤ SEG_CLASSES`.
    #[target_feature(enable = "avx2,fma,avx512f,avx512bw,avx512vl")]
    #[inline]
    #[allow(unsafe_code)]
    unsafe fn classes<const C: usize, const J: usize>(
        f: &[__m512; C],
        wp: *const f32,
        bp: *const f32,
        k0: usize,
        best: &mut __m512,
        best_k: &mut __m512i,
    ) {
        let mut acc = [_mm512_setzero_ps(); J];
        for (j, a) in acc.iter_mut().enumerate() {
            // SAFETY: `k0 + j < SEG_CLASSES`.
            *a = _mm512_set1_ps(unsafe { *bp.add(k0 + j) });
        }
        for (ch, &x) in f.iter().enumerate() {
            for (j, a) in acc.iter_mut().enumerate() {
                // SAFETY: `(k0 + j) · C + ch < SEG_CLASSES · C`.
                let w = _mm512_set1_ps(unsafe { *wp.add((k0 + j) * C + ch) });
                *a = _mm512_fmadd_ps(x, w, *a);
            }
        }
        for (j, &a) in acc.iter().enumerate() {
            let k = k0 + j;
            if k == 0 {
                *best = a;
                *best_k = _mm512_setzero_si512();
            } else {
                let m = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(a, *best);
                *best = _mm512_mask_mov_ps(*best, m, a);
                *best_k = _mm512_mask_mov_epi32(*best_k, m, _mm512_set1_epi32(k as i32));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Random features (with exact zeros, repeated values and a NaN) and weights with two
    /// identical classes, so ties and the NaN rule are exercised.
    fn case(seed: u64, c: usize, n: usize, pad: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let plane = n + 2 * pad;
        let mut f: Vec<f32> = (0..c * plane)
            .map(|_| match rng.random_range(0..10) {
                0 => 0.0,
                1 => 0.5,
                _ => rng.random_range(-2.0..2.0),
            })
            .collect();
        f[pad + n / 2] = f32::NAN;
        let mut w: Vec<f32> = (0..SEG_CLASSES * c)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let (a, b) = (3 * c, 17 * c);
        let row_a: Vec<f32> = w[a..a + c].to_vec();
        w[b..b + c].copy_from_slice(&row_a);
        let mut bias: Vec<f32> = (0..SEG_CLASSES)
            .map(|_| rng.random_range(-0.5..0.5))
            .collect();
        bias[17] = bias[3];
        (f, w, bias)
    }

    #[test]
    fn the_avx512_head_gives_the_portable_heads_classes_bit_for_bit() {
        #[cfg(target_arch = "x86_64")]
        {
            if !avx512::available() {
                eprintln!("skipped: this CPU has no AVX-512");
                return;
            }
            for (seed, c, n) in [
                (1, 8, 160),
                (2, 16, 160),
                (3, 8, 37),
                (4, 16, 5),
                (5, 8, 16),
            ] {
                let pad = 3;
                let (f, w, bias) = case(seed, c, n, pad);
                let r = HeadRow {
                    features: &f,
                    plane: n + 2 * pad,
                    first: pad,
                    channels: c,
                    weight: &w,
                    bias: &bias,
                };
                let (mut acc, mut best) = (vec![0.0; n], vec![0.0; n]);
                let mut portable = vec![0u8; n];
                head_row::<true>(&r, &mut acc, &mut best, &mut portable);
                let mut fast = vec![0xffu8; n];
                assert!(avx512::row(&r, &mut fast), "c {c}: the kernel declined");
                assert_eq!(fast, portable, "seed {seed}, {c} channels, {n} pixels");
            }
        }
    }

    #[test]
    fn the_avx512_head_declines_what_it_does_not_cover() {
        #[cfg(target_arch = "x86_64")]
        {
            let (f, w, bias) = case(7, 4, 32, 0);
            let r = HeadRow {
                features: &f,
                plane: 32,
                first: 0,
                channels: 4,
                weight: &w,
                bias: &bias,
            };
            let mut out = vec![0u8; 32];
            assert!(!avx512::row(&r, &mut out), "4 channels are not covered");
            let (f, w, bias) = case(8, 8, 32, 0);
            let short = HeadRow {
                features: &f[..f.len() - 1],
                plane: 32,
                first: 0,
                channels: 8,
                weight: &w,
                bias: &bias,
            };
            assert!(!avx512::row(&short, &mut out), "a short feature buffer");
        }
    }
}
