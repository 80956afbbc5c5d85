//! Nearest ×2 up-sampling followed by a 3×3 convolution (padding 1), computed without the
//! up-sampled image: the U-Net decoder's "up" half.
//!
//! Output pixel `(2y + py, 2x + px)` of `conv3×3(up2(u))` reads up-sampled rows
//! `2y + py − 1 … 2y + py + 1`, which are input rows `y − 1, y` (phase `py = 0`) or `y, y + 1`
//! (`py = 1`); the same for columns. So each of the four output phases is a 2×2 convolution
//! of `u` itself with kernel taps summed where two up-sampled rows (columns) come from one
//! input row (column):
//!
//! | phase | tap 0 (row / column offset) | tap 1 |
//! |---|---|---|
//! | 0 | `k0` (−1) | `k1 + k2` (0) |
//! | 1 | `k0 + k1` (0) | `k2` (+1) |
//!
//! The four phase kernels are stacked into one `(4·o, c, 2, 2)` weight ([`phase_kernels`],
//! linear in the 3×3 weight, with its transpose as backward), one convolution with padding 1
//! gives every phase on an `(h + 1) × (w + 1)` grid, and [`phase_shuffle`] interleaves the
//! windows `py.., px..` of each phase into the `2h × 2w` output (backward: the reverse
//! gather). 16 instead of 36 multiply-adds per input pixel, channel and output channel; the
//! same function (sums in another order: equal to rounding, `upconv` tests).

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, DType, Layout, Result, Shape, Tensor};

use super::conv_op::contiguous_slice;
use super::conv2d;

/// The 3×3 taps that make tap `a` (0 or 1) of phase `p` (0 or 1) along one axis.
const TAPS: [[&[usize]; 2]; 2] = [[&[0], &[1, 2]], [&[0, 1], &[2]]];

/// `conv2d(upsample_nearest2x(u), w, bias, stride 1, padding 1)` for `u` (b, c, h, w) and `w`
/// (o, c, 3, 3), with gradients for `u`, `w` and `bias`.
pub fn upsample_conv3x3(u: &Tensor, w: &Tensor, bias: Option<&Tensor>) -> Result<Tensor> {
    upsample_conv3x3_cached(u, w, bias, None)
}

/// [`upsample_conv3x3`] keeping the phase kernels in `cache` for as long as `w`'s values do
/// not change (a layer calls it with its own cache; gradients are unchanged).
pub fn upsample_conv3x3_cached(
    u: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    cache: Option<&PhaseCache>,
) -> Result<Tensor> {
    let (o, c, kh, kw) = w.dims4()?;
    if (kh, kw) != (3, 3) || u.dim(1)? != c {
        candle_core::bail!(
            "upsample_conv3x3: weight {:?} for an input {:?} (expected (o, {}, 3, 3))",
            w.dims(),
            u.dims(),
            u.dim(1)?
        );
    }
    let wall = w.contiguous()?.apply_op1(PhaseKernels {
        cache: cache.cloned(),
    })?;
    let phases = conv2d(u, &wall, None, 1, 1)?;
    let y = phases.apply_op1(PhaseShuffle { o })?;
    match bias {
        Some(b) => y.broadcast_add(&b.reshape((1, (), 1, 1))?),
        None => Ok(y),
    }
}

/// The stacked phase kernels `(4·o, c, 2, 2)` of a 3×3 weight `(o, c, 3, 3)`: row block
/// `(2·py + px)·o` holds phase `(py, px)`.
pub fn phase_kernels(w: &Tensor) -> Result<Tensor> {
    w.contiguous()?.apply_op1(PhaseKernels { cache: None })
}

/// What a layer keeps between calls: the 3×3 weight its phase kernels were built from and
/// those kernels. Checked against the weight's values on every call, so a changed weight (a
/// training step, new weights from the learner) is never served stale kernels.
#[derive(Debug, Clone, Default)]
pub struct PhaseCache(std::sync::Arc<std::sync::Mutex<Option<PhaseEntry>>>);

/// A [`PhaseCache`]'s entry: the 3×3 weight's values and its phase kernels.
type PhaseEntry = (Vec<f32>, Vec<f32>);

struct PhaseKernels {
    cache: Option<PhaseCache>,
}

impl CustomOp1 for PhaseKernels {
    fn name(&self) -> &'static str {
        "nets-phase-kernels"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let &[o, c, 3, 3] = l.dims() else {
            candle_core::bail!(
                "{}: weight must be (o, c, 3, 3), got {:?}",
                self.name(),
                l.dims()
            );
        };
        if s.dtype() != DType::F32 {
            candle_core::bail!("{}: f32 only", self.name());
        }
        let w = contiguous_slice::<f32>(self.name(), s, l)?;
        let shape = Shape::from((4 * o, c, 2, 2));
        let Some(cache) = &self.cache else {
            return Ok((CpuStorage::F32(phase_kernel_values(w, o, c)), shape));
        };
        let mut slot = cache.0.lock().unwrap_or_else(|p| p.into_inner());
        if !slot.as_ref().is_some_and(|(cw, _)| cw.as_slice() == w) {
            *slot = Some((w.to_vec(), phase_kernel_values(w, o, c)));
        }
        let out = slot.as_ref().map(|(_, k)| k.clone()).unwrap_or_default();
        Ok((CpuStorage::F32(out), shape))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let (o, c, _, _) = arg.dims4()?;
        Ok(Some(
            grad.contiguous()?
                .apply_op1_no_bwd(&PhaseKernelsGrad { o, c })?,
        ))
    }
}

/// The values of [`phase_kernels`] of a contiguous `(o, c, 3, 3)` weight.
fn phase_kernel_values(w: &[f32], o: usize, c: usize) -> Vec<f32> {
    let mut out = vec![0f32; 4 * o * c * 4];
    for (py, rows) in TAPS.iter().enumerate() {
        for (px, cols) in TAPS.iter().enumerate() {
            let ph = 2 * py + px;
            for oc in 0..o * c {
                let src = &w[oc * 9..oc * 9 + 9];
                let dst = &mut out[(ph * o * c + oc) * 4..(ph * o * c + oc) * 4 + 4];
                for a in 0..2 {
                    for b in 0..2 {
                        let mut sum = 0f32;
                        for &ky in rows[a] {
                            for &kx in cols[b] {
                                sum += src[ky * 3 + kx];
                            }
                        }
                        dst[a * 2 + b] = sum;
                    }
                }
            }
        }
    }
    out
}

/// `d wall (4o, c, 2, 2) -> d w (o, c, 3, 3)`: each 3×3 tap collects the phase taps it is
/// summed into.
struct PhaseKernelsGrad {
    o: usize,
    c: usize,
}

impl CustomOp1 for PhaseKernelsGrad {
    fn name(&self) -> &'static str {
        "nets-phase-kernels-grad"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (o, c) = (self.o, self.c);
        if l.dims() != [4 * o, c, 2, 2] || s.dtype() != DType::F32 {
            candle_core::bail!("{}: gradient {:?} does not match", self.name(), l.dims());
        }
        let g = contiguous_slice::<f32>(self.name(), s, l)?;
        let mut out = vec![0f32; o * c * 9];
        for (py, rows) in TAPS.iter().enumerate() {
            for (px, cols) in TAPS.iter().enumerate() {
                let ph = 2 * py + px;
                for oc in 0..o * c {
                    let src = &g[(ph * o * c + oc) * 4..(ph * o * c + oc) * 4 + 4];
                    let dst = &mut out[oc * 9..oc * 9 + 9];
                    for a in 0..2 {
                        for b in 0..2 {
                            for &ky in rows[a] {
                                for &kx in cols[b] {
                                    dst[ky * 3 + kx] += src[a * 2 + b];
                                }
                            }
                        }
                    }
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((o, c, 3, 3))))
    }
}

/// `(b, 4o, h+1, w+1)` phases → `(b, o, 2h, 2w)`: output `(2y + py, 2x + px)` of channel `k`
/// is phase `(py, px)`'s channel `k` at `(y + py, x + px)`.
pub fn phase_shuffle(phases: &Tensor, o: usize) -> Result<Tensor> {
    phases.apply_op1(PhaseShuffle { o })
}

struct PhaseShuffle {
    o: usize,
}

/// `(b, h, w)` of the output's input grid, checked against the phases' shape.
fn shuffle_dims(dims: &[usize], o: usize, name: &str) -> Result<(usize, usize, usize)> {
    let &[b, c4, h1, w1] = dims else {
        candle_core::bail!("{name}: phases must be (b, 4o, h+1, w+1), got {dims:?}");
    };
    if c4 != 4 * o || h1 < 2 || w1 < 2 {
        candle_core::bail!("{name}: phases {dims:?} for {o} output channels");
    }
    Ok((b, h1 - 1, w1 - 1))
}

impl CustomOp1 for PhaseShuffle {
    fn name(&self) -> &'static str {
        "nets-phase-shuffle"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let o = self.o;
        let (b, h, w) = shuffle_dims(l.dims(), o, self.name())?;
        if s.dtype() != DType::F32 {
            candle_core::bail!("{}: f32 only", self.name());
        }
        let p = contiguous_slice::<f32>(self.name(), s, l)?;
        let (h1, w1, w2) = (h + 1, w + 1, 2 * w);
        let mut out = vec![0f32; b * o * 4 * h * w];
        for bi in 0..b {
            for k in 0..o {
                let dst = &mut out[(bi * o + k) * 4 * h * w..(bi * o + k + 1) * 4 * h * w];
                for py in 0..2 {
                    let (ph0, ph1) = (2 * py, 2 * py + 1);
                    let p0 = &p[((bi * 4 + ph0) * o + k) * h1 * w1..][..h1 * w1];
                    let p1 = &p[((bi * 4 + ph1) * o + k) * h1 * w1..][..h1 * w1];
                    for y in 0..h {
                        let row = &mut dst[(2 * y + py) * w2..(2 * y + py + 1) * w2];
                        let r0 = &p0[(y + py) * w1..(y + py) * w1 + w];
                        let r1 = &p1[(y + py) * w1 + 1..(y + py) * w1 + 1 + w];
                        for (x, pair) in row.chunks_exact_mut(2).enumerate() {
                            pair[0] = r0[x];
                            pair[1] = r1[x];
                        }
                    }
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((b, o, 2 * h, 2 * w))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let (b, h, w) = shuffle_dims(arg.dims(), self.o, self.name())?;
        let op = PhaseShuffleGrad { o: self.o, b, h, w };
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&op)?))
    }
}

/// The reverse gather of [`PhaseShuffle`] (phase cells no output reads get 0).
struct PhaseShuffleGrad {
    o: usize,
    b: usize,
    h: usize,
    w: usize,
}

impl CustomOp1 for PhaseShuffleGrad {
    fn name(&self) -> &'static str {
        "nets-phase-shuffle-grad"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (o, b, h, w) = (self.o, self.b, self.h, self.w);
        if l.dims() != [b, o, 2 * h, 2 * w] || s.dtype() != DType::F32 {
            candle_core::bail!("{}: gradient {:?} does not match", self.name(), l.dims());
        }
        let g = contiguous_slice::<f32>(self.name(), s, l)?;
        let (h1, w1, w2) = (h + 1, w + 1, 2 * w);
        let mut out = vec![0f32; b * 4 * o * h1 * w1];
        for bi in 0..b {
            for k in 0..o {
                let src = &g[(bi * o + k) * 4 * h * w..(bi * o + k + 1) * 4 * h * w];
                for py in 0..2 {
                    for px in 0..2 {
                        let ph = 2 * py + px;
                        let dst = &mut out[((bi * 4 + ph) * o + k) * h1 * w1..][..h1 * w1];
                        for y in 0..h {
                            let row = &src[(2 * y + py) * w2..(2 * y + py + 1) * w2];
                            let d = &mut dst[(y + py) * w1 + px..(y + py) * w1 + px + w];
                            for (x, v) in d.iter_mut().enumerate() {
                                *v = row[2 * x + px];
                            }
                        }
                    }
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((b, 4 * o, h1, w1))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rand_tensor(dims: &[usize], seed: u64) -> Tensor {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n: usize = dims.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        Tensor::from_vec(v, dims, &Device::Cpu).unwrap()
    }

    fn diff(a: &Tensor, b: &Tensor) -> f32 {
        let a: Vec<f32> = a.flatten_all().unwrap().to_vec1().unwrap();
        let b: Vec<f32> = b.flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    /// Output and gradients (u, w, bias) of `Σ f · r`.
    fn run(
        f: &dyn Fn(&Tensor, &Tensor, &Tensor) -> Tensor,
        dims: (usize, usize, usize, usize, usize),
        seed: u64,
    ) -> [Tensor; 4] {
        let (b, c, h, w, o) = dims;
        let u = Var::from_tensor(&rand_tensor(&[b, c, h, w], seed)).unwrap();
        let wt = Var::from_tensor(&rand_tensor(&[o, c, 3, 3], seed ^ 1)).unwrap();
        let bias = Var::from_tensor(&rand_tensor(&[o], seed ^ 2)).unwrap();
        let y = f(u.as_tensor(), wt.as_tensor(), bias.as_tensor());
        let r = rand_tensor(y.dims(), seed ^ 3);
        let g = (&y * r).unwrap().sum_all().unwrap().backward().unwrap();
        [
            y,
            g.get(u.as_tensor()).unwrap().clone(),
            g.get(wt.as_tensor()).unwrap().clone(),
            g.get(bias.as_tensor()).unwrap().clone(),
        ]
    }

    /// A layer's cache serves its phase kernels while the weight stays, and rebuilds them
    /// when the weight's values change (a training step): values and gradients equal the
    /// uncached op's after each change.
    #[test]
    fn the_phase_cache_follows_the_weight() {
        let cache = PhaseCache::default();
        let dims = (2, 5, 4, 6, 7);
        for seed in [20, 20, 21, 20] {
            let cached = run(
                &|u, w, b| upsample_conv3x3_cached(u, w, Some(b), Some(&cache)).unwrap(),
                dims,
                seed,
            );
            let plain = run(
                &|u, w, b| upsample_conv3x3(u, w, Some(b)).unwrap(),
                dims,
                seed,
            );
            for (k, (a, r)) in cached.iter().zip(&plain).enumerate() {
                assert_eq!(diff(a, r), 0.0, "seed {seed}, output {k}");
            }
        }
    }

    #[test]
    fn equals_upsampling_then_convolving_values_and_gradients() {
        for (i, dims) in [
            (2, 16, 32, 32, 16),
            (1, 3, 1, 1, 2),
            (3, 5, 4, 7, 33),
            (1, 64, 4, 4, 64),
        ]
        .into_iter()
        .enumerate()
        {
            let seed = 10 + i as u64;
            let fast = run(
                &|u, w, b| upsample_conv3x3(u, w, Some(b)).unwrap(),
                dims,
                seed,
            );
            let reference = run(
                &|u, w, b| {
                    let up = super::super::upsample_nearest2x(u).unwrap();
                    super::super::conv2d(&up, w, Some(b), 1, 1).unwrap()
                },
                dims,
                seed,
            );
            for (k, (a, r)) in fast.iter().zip(&reference).enumerate() {
                let scale = r
                    .abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
                    .max(1.0);
                let d = diff(a, r);
                assert!(
                    d <= 1e-5 * scale * 8.0,
                    "{dims:?} output {k}: differs by {d}"
                );
            }
        }
        let e = upsample_conv3x3(
            &rand_tensor(&[1, 2, 4, 4], 0),
            &rand_tensor(&[3, 2, 5, 5], 0),
            None,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("expected (o, 2, 3, 3)"), "{e}");
    }
}
