//! Fused per-pixel cross-entropy: log-softmax over the channel axis, pick of the target
//! class and mean, in one pass over the logits; its backward (`softmax − one-hot`, scaled)
//! in one more. candle's composition (`log_softmax` + `gather` + `mean`) makes several full
//! passes over the `b × c × h × w` logits forward and backward.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, DType, Layout, Result, Shape, Tensor};

use rayon::prelude::*;

use super::conv_op::{Elem, contiguous_slice, dispatch};

/// Target value of a pixel the loss ignores: `u32::MAX` in u32 targets, any negative value
/// in i64 targets. The mean is over the pixels not ignored (0 when all are).
pub const IGNORE_INDEX: u32 = u32::MAX;

/// Class indices of `target` as `usize` (`usize::MAX` = ignored), each checked against
/// `classes`.
fn class_indices(s: &CpuStorage, l: &Layout, classes: usize) -> Result<Vec<usize>> {
    let idx: Vec<usize> = match s.dtype() {
        DType::U32 => contiguous_slice::<u32>("nets-pixel-ce", s, l)?
            .iter()
            .map(|&v| {
                if v == IGNORE_INDEX {
                    usize::MAX
                } else {
                    v as usize
                }
            })
            .collect(),
        DType::I64 => contiguous_slice::<i64>("nets-pixel-ce", s, l)?
            .iter()
            .map(|&t| if t < 0 { usize::MAX } else { t as usize })
            .collect(),
        dt => candle_core::bail!("nets-pixel-ce: target must be u32 or i64, got {dt:?}"),
    };
    if let Some(&bad) = idx.iter().find(|&&t| t >= classes && t != usize::MAX) {
        candle_core::bail!("nets-pixel-ce: class index {bad} out of range (0..{classes})");
    }
    Ok(idx)
}

/// Element types of the fused loss: the convolution's, with their own `exp`.
pub(crate) trait CeElem: Elem {
    /// `e^self` at this type's precision.
    fn exp_(self) -> Self;
}

impl CeElem for f32 {
    #[inline(always)]
    fn exp_(self) -> Self {
        exp_f32(self)
    }
}

/// `e^x` for f32 without a libm call, so the loops over pixels vectorise: `x = n·ln 2 + r`,
/// `|r| ≤ ln 2 / 2`, `e^r` by a degree-6 polynomial (Taylor, relative error < 2·10⁻⁷ on that
/// interval), times `2^n` through the exponent bits. Inputs are clamped to `[−87, 88]`
/// (results below `e^−87` ≈ 1.6·10⁻³⁸ become that value; the loss only takes `e^(x − max) ≤ 1`).
#[inline(always)]
pub(crate) fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split in two so that n · LN2_HI is exact for |n| < 2⁹.
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5 · 2²³: adding and subtracting it rounds to the nearest integer.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E + ROUND) - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
    p * scale
}

/// Softmax over the channels of `batch` images of `c × hw` logits (channel-major), each pixel
/// on its own: `e^(x − max) / Σ e^(x − max)` with [`exp_f32`], loops over pixels so they
/// vectorise (one pass for the maximum, one for the exponentials and sums, one to divide).
/// Compiled for AVX-512, AVX2 and the baseline, the best the CPU has chosen when called (the
/// same operations in the same order, so the same result).
pub fn softmax_channels(logits: &[f32], batch: usize, c: usize, hw: usize) -> Vec<f32> {
    let mut out = vec![0f32; batch * c * hw];
    let logits = &logits[..batch * c * hw];
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512dq")]
    fn avx512(logits: &[f32], out: &mut [f32], batch: usize, c: usize, hw: usize) {
        softmax_into(logits, out, batch, c, hw);
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn avx2(logits: &[f32], out: &mut [f32], batch: usize, c: usize, hw: usize) {
        softmax_into(logits, out, batch, c, hw);
    }
    crate::mapping::simd::dispatch!(
        avx512(logits, &mut out, batch, c, hw),
        avx2(logits, &mut out, batch, c, hw),
        softmax_into(logits, &mut out, batch, c, hw)
    );
    out
}

/// The loops of [`softmax_channels`] (inlined into each compiled version).
#[inline(always)]
fn softmax_into(logits: &[f32], out: &mut [f32], batch: usize, c: usize, hw: usize) {
    let mut m = vec![0f32; hw];
    let mut sum = vec![0f32; hw];
    for b in 0..batch {
        let x = &logits[b * c * hw..(b + 1) * c * hw];
        let o = &mut out[b * c * hw..(b + 1) * c * hw];
        m.copy_from_slice(&x[..hw]);
        for ch in 1..c {
            for (a, &v) in m.iter_mut().zip(&x[ch * hw..(ch + 1) * hw]) {
                // A select rather than a branch, so the loop vectorises (as `channel_max`).
                *a = if v > *a { v } else { *a };
            }
        }
        sum.fill(0.0);
        for ch in 0..c {
            let (xs, os) = (&x[ch * hw..(ch + 1) * hw], &mut o[ch * hw..(ch + 1) * hw]);
            for (((e, &v), &mx), s) in os.iter_mut().zip(xs).zip(&m).zip(sum.iter_mut()) {
                *e = exp_f32(v - mx);
                *s += *e;
            }
        }
        for s in &mut sum {
            *s = 1.0 / *s;
        }
        for ch in 0..c {
            for (e, &r) in o[ch * hw..(ch + 1) * hw].iter_mut().zip(&sum) {
                *e *= r;
            }
        }
    }
}

impl CeElem for f64 {
    fn exp_(self) -> Self {
        self.exp()
    }
}

/// Per-pixel maximum over the channels of one image's logits (`c × hw`).
fn channel_max<T: Elem>(x: &[T], c: usize, hw: usize) -> Vec<T> {
    let mut m = x[..hw].to_vec();
    for ch in 1..c {
        for (a, &v) in m.iter_mut().zip(&x[ch * hw..(ch + 1) * hw]) {
            // A select rather than a branch, so the loop vectorises (NaNs propagate from `v`
            // only where `a` is not larger, as before).
            *a = if v > *a { v } else { *a };
        }
    }
    m
}

/// Per-pixel maximum and `Σ exp(x − max)` of one image's logits (`c × hw`).
fn max_and_sum<T: CeElem>(x: &[T], c: usize, hw: usize) -> (Vec<T>, Vec<T>) {
    let m = channel_max(x, c, hw);
    let mut s = vec![T::from_f64(0.0); hw];
    for ch in 0..c {
        for ((a, &v), &mx) in s.iter_mut().zip(&x[ch * hw..(ch + 1) * hw]).zip(&m) {
            *a += (v - mx).exp_();
        }
    }
    (m, s)
}

/// Checked shapes: (b, c, h·w) of `logits` (b, c, h, w) and `target` (b, h, w).
fn dims(logits: &[usize], target: &[usize]) -> Result<(usize, usize, usize)> {
    match (logits, target) {
        (&[b, c, h, w], &[tb, th, tw]) if (tb, th, tw) == (b, h, w) && c > 0 => Ok((b, c, h * w)),
        _ => candle_core::bail!(
            "pixel_cross_entropy: need logits (b, c, h, w), c > 0, and target (b, h, w), got {logits:?} and {target:?}"
        ),
    }
}

/// Weight of every pixel: its class's weight (1 without class weights), 0 when ignored.
fn pixel_weights(t: &[usize], class_weights: Option<&[f64]>) -> Vec<f64> {
    t.iter()
        .map(|&v| match (v, class_weights) {
            (usize::MAX, _) => 0.0,
            (v, Some(w)) => w.get(v).copied().unwrap_or(1.0),
            (_, None) => 1.0,
        })
        .collect()
}

/// Whether the per-image loops run in parallel (several images and compute threads).
fn parallel(b: usize) -> bool {
    b > 1 && super::conv_op::compute_threads() > 1
}

fn ce_forward<T: CeElem>(x: &[T], t: &[usize], pw: &[f64], b: usize, c: usize, hw: usize) -> T {
    let wsum: f64 = pw.iter().sum();
    let image = |img: usize| -> f64 {
        let xi = &x[img * c * hw..(img + 1) * c * hw];
        let ti = &t[img * hw..(img + 1) * hw];
        let (m, s) = max_and_sum(xi, c, hw);
        let mut total = 0.0f64;
        for p in 0..hw {
            if ti[p] != usize::MAX {
                let nll = s[p].to_f64().ln() + m[p].to_f64() - xi[ti[p] * hw + p].to_f64();
                total += pw[img * hw + p] * nll;
            }
        }
        total
    };
    // Per-image sums added in image order either way, so the result has the same bits.
    let per_image: Vec<f64> = if parallel(b) {
        (0..b).into_par_iter().map(image).collect()
    } else {
        (0..b).map(image).collect()
    };
    let total: f64 = per_image.iter().sum();
    T::from_f64(if wsum > 0.0 { total / wsum } else { 0.0 })
}

fn ce_grad<T: CeElem>(x: &[T], t: &[usize], pw: &[f64], b: usize, c: usize, hw: usize) -> Vec<T> {
    let wsum: f64 = pw.iter().sum();
    let inv_w = if wsum > 0.0 { 1.0 / wsum } else { 0.0 };
    let mut d = vec![T::from_f64(0.0); x.len()];
    let image = |(img, di): (usize, &mut [T])| {
        let xi = &x[img * c * hw..(img + 1) * c * hw];
        let ti = &t[img * hw..(img + 1) * hw];
        let wi = &pw[img * hw..(img + 1) * hw];
        let m = channel_max(xi, c, hw);
        // exp(x − max) into d while summing, then scale by 1 / (count · Σ).
        let mut s = vec![T::from_f64(0.0); hw];
        for ch in 0..c {
            let (dr, xr) = (&mut di[ch * hw..(ch + 1) * hw], &xi[ch * hw..(ch + 1) * hw]);
            for (((o, &v), &mx), acc) in dr.iter_mut().zip(xr).zip(&m).zip(s.iter_mut()) {
                let e = (v - mx).exp_();
                *o = e;
                *acc += e;
            }
        }
        let inv: Vec<T> = s
            .iter()
            .zip(wi)
            .map(|(&v, &w)| T::from_f64(w * inv_w / v.to_f64()))
            .collect();
        for ch in 0..c {
            for (v, &f) in di[ch * hw..(ch + 1) * hw].iter_mut().zip(&inv) {
                *v *= f;
            }
        }
        for p in 0..hw {
            if ti[p] != usize::MAX {
                let v = &mut di[ti[p] * hw + p];
                *v = T::from_f64(v.to_f64() - wi[p] * inv_w);
            }
        }
    };
    if c * hw > 0 {
        if parallel(b) {
            d.par_chunks_mut(c * hw).enumerate().for_each(image);
        } else {
            d.chunks_mut(c * hw).enumerate().for_each(image);
        }
    }
    d
}

/// `(logits, target) -> mean cross-entropy` (a scalar), optionally class-weighted.
struct PixelCeOp {
    class_weights: Option<Vec<f64>>,
}

impl CustomOp2 for PixelCeOp {
    fn name(&self) -> &'static str {
        "nets-pixel-ce"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (b, c, hw) = dims(l1.dims(), l2.dims())?;
        let t = class_indices(s2, l2, c)?;
        let pw = pixel_weights(&t, self.class_weights.as_deref());
        type K = fn(&CpuStorage, &Layout, &[usize], &[f64], [usize; 3]) -> Result<CpuStorage>;
        fn f<T: CeElem>() -> K {
            |s, l, t, pw, [b, c, hw]| {
                let x = contiguous_slice::<T>("nets-pixel-ce", s, l)?;
                Ok(T::to_cpu_storage_owned(vec![ce_forward(
                    x, t, pw, b, c, hw,
                )]))
            }
        }
        let k = dispatch!(s1.dtype(), self.name(), f);
        Ok((k(s1, l1, &t, &pw, [b, c, hw])?, Shape::from(())))
    }

    fn bwd(
        &self,
        logits: &Tensor,
        target: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let op = PixelCeGradOp {
            class_weights: self.class_weights.clone(),
        };
        let d = logits.apply_op2_no_bwd(target, &op)?;
        Ok((Some(d.broadcast_mul(grad)?), None))
    }
}

/// `(logits, target) -> d mean-CE / d logits` (no backward of its own).
struct PixelCeGradOp {
    class_weights: Option<Vec<f64>>,
}

impl CustomOp2 for PixelCeGradOp {
    fn name(&self) -> &'static str {
        "nets-pixel-ce-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (b, c, hw) = dims(l1.dims(), l2.dims())?;
        let t = class_indices(s2, l2, c)?;
        let pw = pixel_weights(&t, self.class_weights.as_deref());
        type K = fn(&CpuStorage, &Layout, &[usize], &[f64], [usize; 3]) -> Result<CpuStorage>;
        fn f<T: CeElem>() -> K {
            |s, l, t, pw, [b, c, hw]| {
                let x = contiguous_slice::<T>("nets-pixel-ce-grad", s, l)?;
                Ok(T::to_cpu_storage_owned(ce_grad(x, t, pw, b, c, hw)))
            }
        }
        let k = dispatch!(s1.dtype(), self.name(), f);
        Ok((k(s1, l1, &t, &pw, [b, c, hw])?, Shape::from(l1.dims())))
    }
}

/// Mean per-pixel cross-entropy of `logits` (b, c, h, w) against class indices `target`
/// (b, h, w, u32 or i64), fused into one custom op with its own backward (CPU, f32/f64).
pub fn pixel_cross_entropy_fused(logits: &Tensor, target: &Tensor) -> Result<Tensor> {
    pixel_cross_entropy_weighted(logits, target, None)
}

/// [`pixel_cross_entropy_fused`] with a weight per class: `Σ w[t_p]·nll_p / Σ w[t_p]` over
/// the pixels not ignored (`None` = every class weight 1).
pub fn pixel_cross_entropy_weighted(
    logits: &Tensor,
    target: &Tensor,
    class_weights: Option<&[f64]>,
) -> Result<Tensor> {
    let (_, c, _) = dims(logits.dims(), target.dims())?;
    if let Some(w) = class_weights
        && (w.len() != c || w.iter().any(|&v| !(v.is_finite() && v >= 0.0)))
    {
        candle_core::bail!(
            "nets-pixel-ce: need {c} finite non-negative class weights, got {} ({w:?})",
            w.len()
        );
    }
    let op = PixelCeOp {
        class_weights: class_weights.map(<[f64]>::to_vec),
    };
    logits.contiguous()?.apply_op2(&target.contiguous()?, op)
}

#[cfg(test)]
mod tests {
    use super::exp_f32;

    #[test]
    fn the_polynomial_exp_is_within_a_few_ulps_of_libm() {
        for i in -86_990..=87_990 {
            let x = i as f32 * 1e-3;
            let (a, b) = (exp_f32(x), x.exp());
            assert!((a - b).abs() <= 4e-7 * b, "exp({x}) = {a}, libm {b}");
        }
        assert_eq!(exp_f32(0.0), 1.0);
        assert!(exp_f32(-1e9) > 0.0 && exp_f32(-1e9) < 1e-37);
    }
}

#[cfg(test)]
mod softmax_tests {
    use super::softmax_channels;
    use crate::mapping::simd::{Level, capped};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The channel softmax equals the f64 formula per pixel, and every compiled SIMD level
    /// gives the same bits (37 pixels leave a remainder after whole vectors).
    #[test]
    fn the_channel_softmax_equals_the_formula_at_every_simd_level() {
        let (batch, c, hw) = (2, 41, 37);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let x: Vec<f32> = (0..batch * c * hw)
            .map(|_| rng.random_range(-30.0f32..30.0))
            .collect();
        let best = softmax_channels(&x, batch, c, hw);
        for b in 0..batch {
            for i in 0..hw {
                let v = |ch: usize| f64::from(x[(b * c + ch) * hw + i]);
                let m = (0..c).map(v).fold(f64::NEG_INFINITY, f64::max);
                let z: f64 = (0..c).map(|ch| (v(ch) - m).exp()).sum();
                for ch in 0..c {
                    let want = (v(ch) - m).exp() / z;
                    let got = f64::from(best[(b * c + ch) * hw + i]);
                    assert!(
                        (got - want).abs() <= 1e-6,
                        "b {b} pixel {i} ch {ch}: {got} vs {want}"
                    );
                }
            }
        }
        for level in [Level::Avx2, Level::Baseline] {
            assert_eq!(
                capped(level, || softmax_channels(&x, batch, c, hw)),
                best,
                "{level:?}"
            );
        }
    }
}
