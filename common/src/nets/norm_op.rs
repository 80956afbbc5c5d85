//! Spatial batch normalisation (optionally followed by ReLU) as one candle custom op with a
//! two-pass backward of its own.
//!
//! Training mode normalises with the batch statistics (biased variance, as PyTorch and
//! candle do) and hands them back so the caller can update its running averages; eval
//! mode normalises with given statistics.

use std::sync::{Arc, Mutex};

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp3, DType, Layout, Result, Shape, Tensor, WithDType};
use rayon::prelude::*;

use super::conv_op::{compute_threads, contiguous_slice, dispatch};

/// Per-channel statistics of one batch-norm call.
#[derive(Debug, Clone, PartialEq)]
pub struct BnStats {
    /// Mean per channel.
    pub mean: Vec<f64>,
    /// Biased variance per channel.
    pub var: Vec<f64>,
    /// Elements per channel (b·h·w) the statistics were taken over.
    pub count: usize,
}

/// Below this many elements the kernels stay on one thread.
const PAR_MIN: usize = 1 << 15;

/// `(planes = b·c, c, h·w)` of a rank ≥ 2 NC… layout.
fn dims(l: &Layout) -> Result<(usize, usize, usize)> {
    match l.dims() {
        [b, c, rest @ ..] => Ok((b * c, *c, rest.iter().product())),
        d => candle_core::bail!("nets-batch-norm: input must be (b, c, …), got {d:?}"),
    }
}

/// Per-channel mean and biased variance (two passes, f64 accumulation).
/// `Σ f(x)` over a plane in f64, in 8 independent partial sums (so the additions pipeline and
/// vectorise instead of waiting on one running sum), added at the end.
#[inline]
fn lane_sum<T: WithDType>(pl: &[T], f: impl Fn(f64) -> f64) -> f64 {
    let mut acc = [0f64; 8];
    let chunks = pl.chunks_exact(8);
    let rest: f64 = chunks.remainder().iter().map(|v| f(v.to_f64())).sum();
    for ch in chunks {
        for (a, v) in acc.iter_mut().zip(ch) {
            *a += f(v.to_f64());
        }
    }
    acc.iter().sum::<f64>() + rest
}

fn channel_stats<T: WithDType>(x: &[T], c: usize, hw: usize, par: bool) -> BnStats {
    let planes = x.len() / hw.max(1);
    let count = planes / c.max(1) * hw;
    let one = |ch: usize| -> (f64, f64) {
        let chan = (ch..planes).step_by(c).map(|p| &x[p * hw..(p + 1) * hw]);
        let sum: f64 = chan.clone().map(|pl| lane_sum(pl, |v| v)).sum();
        let mean = sum / count.max(1) as f64;
        let ss: f64 = chan
            .map(|pl| lane_sum(pl, |v| (v - mean) * (v - mean)))
            .sum();
        (mean, ss / count.max(1) as f64)
    };
    let mv: Vec<(f64, f64)> = if par {
        (0..c).into_par_iter().map(one).collect()
    } else {
        (0..c).map(one).collect()
    };
    BnStats {
        mean: mv.iter().map(|m| m.0).collect(),
        var: mv.iter().map(|m| m.1).collect(),
        count,
    }
}

/// The batch-norm forward op. `stats`: `None` = training (batch statistics, stored into
/// `out_stats`); `Some` = eval with these statistics.
struct BatchNormOp {
    eps: f64,
    relu: bool,
    stats: Option<BnStats>,
    out_stats: Arc<Mutex<Option<BnStats>>>,
}

impl BatchNormOp {
    fn forward<T: WithDType>(
        &self,
        x: &[T],
        gamma: &[T],
        beta: &[T],
        c: usize,
        hw: usize,
    ) -> Result<Vec<T>> {
        if gamma.len() != c || beta.len() != c {
            candle_core::bail!(
                "nets-batch-norm: {c} channels but weight {} and bias {}",
                gamma.len(),
                beta.len()
            );
        }
        let par = compute_threads() > 1 && x.len() >= PAR_MIN;
        let st = match &self.stats {
            Some(s) => s.clone(),
            None => channel_stats(x, c, hw, par),
        };
        let scale: Vec<T> = (0..c)
            .map(|ch| T::from_f64(gamma[ch].to_f64() / (st.var[ch] + self.eps).sqrt()))
            .collect();
        let shift: Vec<T> = (0..c)
            .map(|ch| T::from_f64(beta[ch].to_f64() - st.mean[ch] * scale[ch].to_f64()))
            .collect();
        let zero = T::from_f64(0.0);
        let relu = self.relu;
        let mut y = vec![zero; x.len()];
        let plane = |(p, (yp, xp)): (usize, (&mut [T], &[T]))| {
            let (a, b) = (scale[p % c], shift[p % c]);
            for (o, &v) in yp.iter_mut().zip(xp) {
                let t = v * a + b;
                *o = if relu && t < zero { zero } else { t };
            }
        };
        if hw > 0 {
            if par {
                y.par_chunks_mut(hw)
                    .zip(x.par_chunks(hw))
                    .enumerate()
                    .for_each(plane);
            } else {
                y.chunks_mut(hw)
                    .zip(x.chunks(hw))
                    .enumerate()
                    .for_each(plane);
            }
        }
        if self.stats.is_none() {
            *self.out_stats.lock().map_err(|_| {
                candle_core::Error::Msg("nets-batch-norm: stats lock poisoned".into())
            })? = Some(st);
        }
        Ok(y)
    }
}

impl CustomOp3 for BatchNormOp {
    fn name(&self) -> &'static str {
        "nets-batch-norm"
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
        let (_, c, hw) = dims(l1)?;
        type K = fn(&BatchNormOp, [(&CpuStorage, &Layout); 3], usize, usize) -> Result<CpuStorage>;
        fn f<T: WithDType>() -> K {
            |op, [(s1, l1), (s2, l2), (s3, l3)], c, hw| {
                let x = contiguous_slice::<T>("nets-batch-norm", s1, l1)?;
                let g = contiguous_slice::<T>("nets-batch-norm", s2, l2)?;
                let b = contiguous_slice::<T>("nets-batch-norm", s3, l3)?;
                Ok(T::to_cpu_storage_owned(op.forward(x, g, b, c, hw)?))
            }
        }
        let k = dispatch!(s1.dtype(), self.name(), f);
        Ok((
            k(self, [(s1, l1), (s2, l2), (s3, l3)], c, hw)?,
            l1.shape().clone(),
        ))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        _beta: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let stats = match &self.stats {
            Some(s) => s.clone(),
            None => self
                .out_stats
                .lock()
                .map_err(|_| {
                    candle_core::Error::Msg("nets-batch-norm: stats lock poisoned".into())
                })?
                .clone()
                .ok_or_else(|| {
                    candle_core::Error::Msg("nets-batch-norm: backward before forward".into())
                })?,
        };
        let gamma_v: Vec<f64> = gamma.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
        let op = BatchNormGradOp {
            eps: self.eps,
            relu: self.relu,
            train: self.stats.is_none(),
            stats,
            gamma: gamma_v,
        };
        let packed = x.apply_op3_no_bwd(&grad.contiguous()?, res, &op)?;
        let (n, c) = (x.elem_count(), gamma.elem_count());
        let dx = packed.narrow(0, 0, n)?.reshape(x.shape())?;
        let dg = packed.narrow(0, n, c)?;
        let db = packed.narrow(0, n + c, c)?;
        Ok((x.track_op().then_some(dx), Some(dg), Some(db)))
    }
}

/// `(x, dy, y) -> [dx, dgamma, dbeta]` flat (the forward's gamma comes as a field).
struct BatchNormGradOp {
    eps: f64,
    relu: bool,
    train: bool,
    stats: BnStats,
    gamma: Vec<f64>,
}

impl BatchNormGradOp {
    fn run<T: WithDType>(&self, x: &[T], dy: &[T], y: &[T], c: usize, hw: usize) -> Vec<T> {
        let gamma = &self.gamma;
        let zero = T::from_f64(0.0);
        let planes = x.len() / hw.max(1);
        let par = compute_threads() > 1 && x.len() >= PAR_MIN;
        let st = &self.stats;
        let invstd: Vec<f64> = st.var.iter().map(|v| 1.0 / (v + self.eps).sqrt()).collect();
        let relu = self.relu;
        // Pass 1: Σ dy and Σ dy·x̂ per channel.
        let sums = |ch: usize| -> (f64, f64) {
            // Eight independent partial sums per quantity, so the loop vectorises.
            let (mut sdy, mut sdyx) = ([0.0f64; 8], [0.0f64; 8]);
            let mean = st.mean[ch];
            let mut add = |l: usize, xv: T, dv: T, yv: T| {
                let d = if relu && yv <= zero { 0.0 } else { dv.to_f64() };
                sdy[l] += d;
                sdyx[l] += d * (xv.to_f64() - mean);
            };
            for p in (ch..planes).step_by(c) {
                let r = p * hw..(p + 1) * hw;
                let (xs, ds, ys) = (&x[r.clone()], &dy[r.clone()], &y[r]);
                let (xc, dc, yc) = (xs.chunks_exact(8), ds.chunks_exact(8), ys.chunks_exact(8));
                let tail = xc.remainder().len();
                for ((xa, da), ya) in xc.zip(dc).zip(yc) {
                    for l in 0..8 {
                        add(l, xa[l], da[l], ya[l]);
                    }
                }
                let t0 = hw - tail;
                for j in t0..hw {
                    add(0, xs[j], ds[j], ys[j]);
                }
            }
            (sdy.iter().sum(), sdyx.iter().sum::<f64>() * invstd[ch])
        };
        let s: Vec<(f64, f64)> = if par {
            (0..c).into_par_iter().map(sums).collect()
        } else {
            (0..c).map(sums).collect()
        };
        // Pass 2: dx = k·dy + a·x + b per channel.
        let m = st.count.max(1) as f64;
        let coef: Vec<(T, T, T)> = (0..c)
            .map(|ch| {
                let k = gamma[ch] * invstd[ch];
                let (sdy, sdyx) = s[ch];
                if self.train {
                    let a = -k * invstd[ch] * sdyx / m;
                    let b = -k * sdy / m - a * st.mean[ch];
                    (T::from_f64(k), T::from_f64(a), T::from_f64(b))
                } else {
                    (T::from_f64(k), zero, zero)
                }
            })
            .collect();
        let mut out = vec![zero; x.len() + 2 * c];
        let (dx, rest) = out.split_at_mut(x.len());
        let plane = |(p, dxp): (usize, &mut [T])| {
            let (k, a, b) = coef[p % c];
            let r = p * hw..(p + 1) * hw;
            for (((o, &xv), &dv), &yv) in dxp
                .iter_mut()
                .zip(&x[r.clone()])
                .zip(&dy[r.clone()])
                .zip(&y[r])
            {
                let d = if relu && yv <= zero { zero } else { dv };
                *o = k * d + a * xv + b;
            }
        };
        if hw > 0 {
            if par {
                dx.par_chunks_mut(hw).enumerate().for_each(plane);
            } else {
                dx.chunks_mut(hw).enumerate().for_each(plane);
            }
        }
        for ch in 0..c {
            rest[ch] = T::from_f64(s[ch].1);
            rest[c + ch] = T::from_f64(s[ch].0);
        }
        out
    }
}

impl CustomOp3 for BatchNormGradOp {
    fn name(&self) -> &'static str {
        "nets-batch-norm-grad"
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
        let (_, c, hw) = dims(l1)?;
        if l2.dims() != l1.dims() || l3.dims() != l1.dims() || self.gamma.len() != c {
            candle_core::bail!(
                "nets-batch-norm-grad: x {:?}, dy {:?}, y {:?}, {} gammas",
                l1.dims(),
                l2.dims(),
                l3.dims(),
                self.gamma.len()
            );
        }
        type K =
            fn(&BatchNormGradOp, [(&CpuStorage, &Layout); 3], usize, usize) -> Result<CpuStorage>;
        fn f<T: WithDType>() -> K {
            |op, [(s1, l1), (s2, l2), (s3, l3)], c, hw| {
                let x = contiguous_slice::<T>("nets-batch-norm-grad", s1, l1)?;
                let dy = contiguous_slice::<T>("nets-batch-norm-grad", s2, l2)?;
                let y = contiguous_slice::<T>("nets-batch-norm-grad", s3, l3)?;
                Ok(T::to_cpu_storage_owned(op.run(x, dy, y, c, hw)))
            }
        }
        let k = dispatch!(s1.dtype(), "nets-batch-norm-grad", f);
        let len = l1.shape().elem_count() + 2 * c;
        Ok((
            k(self, [(s1, l1), (s2, l2), (s3, l3)], c, hw)?,
            Shape::from(len),
        ))
    }
}

/// Batch norm (+ ReLU when `relu`) of `x` (b, c, …) with per-channel `gamma`, `beta`.
///
/// `stats = None`: training mode, normalises with the batch statistics and returns them;
/// `Some(s)`: eval mode with the given statistics (returned unchanged).
pub fn batch_norm(
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    stats: Option<BnStats>,
    eps: f64,
    relu: bool,
) -> Result<(Tensor, BnStats)> {
    let out_stats = Arc::new(Mutex::new(None));
    let op = BatchNormOp {
        eps,
        relu,
        stats: stats.clone(),
        out_stats: out_stats.clone(),
    };
    let y = x
        .contiguous()?
        .apply_op3(&gamma.contiguous()?, &beta.contiguous()?, op)?;
    let st = match stats {
        Some(s) => s,
        None => out_stats
            .lock()
            .map_err(|_| candle_core::Error::Msg("nets-batch-norm: stats lock poisoned".into()))?
            .clone()
            .ok_or_else(|| {
                candle_core::Error::Msg("nets-batch-norm: forward left no statistics".into())
            })?,
    };
    Ok((y, st))
}
