//! Exact fast convolutions of the networks' *input* layers (the 7×7/2 stem and the input half
//! of the last up block), for inputs that are sparse per pixel, constant per sample or the
//! same for every sample.
//!
//! The networks' inputs are mostly zeros: the completion network reads a one-hot map and an
//! observed mask (≤ 2 non-zeros a cell of 42 channels), the Q network a top-4 completion, a
//! confidence and a target map (≤ 6 of 87), a tiled goal one-hot (one channel, constant over
//! the map) and three geometry channels that are the same for every state. A convolution is
//! linear in its input, so it splits exactly into:
//!
//! - **per-pixel entries** `(channel, value)`: a gather of weight columns, `Σ_taps Σ_entries
//!   value · W[:, channel, tap]` per output pixel (4 × 49 × 16 multiply-adds instead of
//!   87 × 49 × 16 for a 7×7 layer with 16 outputs);
//! - **constant channels** `(channel, value)` of a sample: `value · Σ_{taps inside the
//!   image} W[:, channel, tap]`, a bias map that zero padding makes position-dependent near
//!   the border, read from 2-D prefix sums of the kernel;
//! - **shared planes** (every sample's): their convolution, computed once per batch.
//!
//! The input needs no gradient, so the backward is the weight gradient alone: the same gather
//! with the roles of weight and output swapped (entries), rectangle sums of `dy` (constants),
//! and the shared planes' weight gradient against `Σ_batch dy`. None of this changes the
//! function: [`SparseInput::to_dense`] gives the dense tensor whose ordinary convolution the
//! op equals (to rounding; `sparse_tests` checks values and weight gradients).
//!
//! Output channels are processed in blocks of [`LANES`] (the weight is repacked tap-major,
//! `wt[(tap · c_in + c) · opad + o]`, padded to a multiple of the block), the same Rust
//! compiled for AVX-512 + FMA, AVX2 + FMA, AVX2 and the baseline and chosen at run time
//! ([`crate::mapping::simd`]; the FMA versions round once per multiply-add, so levels agree
//! to rounding). f32 only.

use std::sync::Arc;

use super::conv_op::contiguous_slice;
use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, DType, Device, Layout, Result, Shape, Tensor};

#[cfg(target_arch = "x86_64")]
mod gather_avx512;
mod kernels;

pub use kernels::SparseCache;
use kernels::{Geo, forward, weight_grad};

/// Output channels per block of the kernels (one AVX-512 register).
pub const LANES: usize = 16;

/// Which input path the networks take: the structured ([`SparseInput`]) layers or the dense
/// reference (the expanded input through the ordinary convolution).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InputPath {
    /// Exact sparse / constant / shared input layers.
    #[default]
    Sparse,
    /// The dense expansion through the ordinary convolution (the reference).
    Dense,
}

/// A batch of network inputs `(b, channels, h, w)` held as per-pixel entries, per-sample
/// constant channels and planes shared by every sample (see the [module docs](self)); the
/// value of a channel at a pixel is the sum of everything that names it there.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseInput {
    batch: usize,
    channels: usize,
    h: usize,
    w: usize,
    /// Entry slots per pixel.
    k: usize,
    /// Entries in use per pixel, `batch · h · w`.
    counts: Vec<u8>,
    /// Entry channels, `batch · h · w · k`, each below `channels` (every constructor checks
    /// it: the AVX-512 gather indexes the weight with them unchecked). Slots at and after a
    /// pixel's count hold channel 0 and value 0 (the gather reads all `k` slots).
    chans: Vec<u16>,
    /// Entry values, `batch · h · w · k`.
    vals: Vec<f32>,
    /// Constant channels of each sample.
    constants: Vec<Vec<(u16, f32)>>,
    /// Planes every sample has, as a one-sample input of entries.
    shared: Option<Arc<SparseInput>>,
}

impl SparseInput {
    /// An all-zero input of `batch` samples, `channels` channels, `h × w` pixels, room for
    /// `k` entries a pixel.
    pub fn new(batch: usize, channels: usize, h: usize, w: usize, k: usize) -> Result<Self> {
        if channels == 0 || channels > usize::from(u16::MAX) || k == 0 || k > 255 {
            candle_core::bail!(
                "SparseInput: channels must be in 1..65536 and entries a pixel in 1..256, got {channels} and {k}"
            );
        }
        let n = batch * h * w;
        Ok(SparseInput {
            batch,
            channels,
            h,
            w,
            k,
            counts: vec![0; n],
            chans: vec![0; n * k],
            vals: vec![0.0; n * k],
            constants: vec![Vec::new(); batch],
            shared: None,
        })
    }

    /// Samples.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Channels of the dense input it stands for.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// `(h, w)`.
    pub fn size(&self) -> (usize, usize) {
        (self.h, self.w)
    }

    fn check_channel(&self, channel: usize) -> Result<()> {
        if channel >= self.channels {
            candle_core::bail!(
                "SparseInput: channel {channel} outside 0..{}",
                self.channels
            );
        }
        Ok(())
    }

    /// Add `value` to `channel` at pixel `pixel` (row-major) of sample `b`. A zero value is
    /// not stored. Errors: sample, pixel or channel out of range, or the pixel's `k` slots full.
    #[inline]
    pub fn push(&mut self, b: usize, pixel: usize, channel: usize, value: f32) -> Result<()> {
        let n = self.h * self.w;
        if b >= self.batch || pixel >= n {
            candle_core::bail!(
                "SparseInput: sample {b} pixel {pixel} outside {} × {n}",
                self.batch
            );
        }
        self.check_channel(channel)?;
        if value == 0.0 {
            return Ok(());
        }
        let p = b * n + pixel;
        let c = usize::from(self.counts[p]);
        if c == self.k {
            candle_core::bail!(
                "SparseInput: sample {b} pixel {pixel} already holds {} entries",
                self.k
            );
        }
        self.chans[p * self.k + c] = channel as u16;
        self.vals[p * self.k + c] = value;
        self.counts[p] += 1;
        Ok(())
    }

    /// [`Self::push`] of one entry at every pixel of sample `b`: channel `base + chans[i]`
    /// with value `values[i]` at pixel `i` (zeros not stored), the sample, lengths and
    /// channels checked once for the plane. Errors as `push`'s (a full pixel names itself).
    pub fn push_plane(
        &mut self,
        b: usize,
        base: usize,
        chans: &[u8],
        values: &[f32],
    ) -> Result<()> {
        let n = self.h * self.w;
        if b >= self.batch || chans.len() != n || values.len() != n {
            candle_core::bail!(
                "SparseInput: a plane of {} channels and {} values for sample {b} of {} × {n} pixels",
                chans.len(),
                values.len(),
                self.batch
            );
        }
        if let Some(&top) = chans.iter().max() {
            self.check_channel(base + usize::from(top))?;
        }
        let k = self.k;
        let counts = &mut self.counts[b * n..(b + 1) * n];
        let slots_c = &mut self.chans[b * n * k..(b + 1) * n * k];
        let slots_v = &mut self.vals[b * n * k..(b + 1) * n * k];
        for (i, ((&c, &v), cnt)) in chans.iter().zip(values).zip(counts.iter_mut()).enumerate() {
            if v == 0.0 {
                continue;
            }
            let at = usize::from(*cnt);
            if at == k {
                candle_core::bail!("SparseInput: sample {b} pixel {i} already holds {k} entries");
            }
            slots_c[i * k + at] = (base + usize::from(c)) as u16;
            slots_v[i * k + at] = v;
            *cnt += 1;
        }
        Ok(())
    }

    /// Channel `channel` of sample `b` is `value` everywhere (added to whatever else names it).
    pub fn push_constant(&mut self, b: usize, channel: usize, value: f32) -> Result<()> {
        if b >= self.batch {
            candle_core::bail!("SparseInput: sample {b} outside {}", self.batch);
        }
        self.check_channel(channel)?;
        if value != 0.0 {
            self.constants[b].push((channel as u16, value));
        }
        Ok(())
    }

    /// Planes every sample has: `(channel, h · w values)` each (replaces earlier ones).
    pub fn set_shared(&mut self, planes: &[(usize, &[f32])]) -> Result<()> {
        let n = self.h * self.w;
        let mut s = SparseInput::new(1, self.channels, self.h, self.w, planes.len().max(1))?;
        for &(c, plane) in planes {
            if plane.len() != n {
                candle_core::bail!(
                    "SparseInput: shared plane of channel {c} has {} values (expected {n})",
                    plane.len()
                );
            }
            for (i, &v) in plane.iter().enumerate() {
                s.push(0, i, c, v)?;
            }
        }
        self.shared = Some(Arc::new(s));
        Ok(())
    }

    /// The shared planes, if any (one sample of entries).
    pub fn shared_planes(&self) -> Option<Arc<SparseInput>> {
        self.shared.clone()
    }

    /// Shared planes built once and kept (e.g. the Q network's geometry, the same for every
    /// batch): an input of one sample with this input's channels and size. Layers that keep a
    /// [`SparseCache`] reuse their convolution for as long as the weights do not change.
    pub fn set_shared_planes(&mut self, shared: Arc<SparseInput>) -> Result<()> {
        if shared.batch != 1
            || shared.channels != self.channels
            || (shared.h, shared.w) != (self.h, self.w)
            || !shared.constants[0].is_empty()
            || shared.shared.is_some()
        {
            candle_core::bail!(
                "SparseInput: shared planes must be one sample of {} channels, {}×{}, entries only",
                self.channels,
                self.h,
                self.w
            );
        }
        self.shared = Some(shared);
        Ok(())
    }

    /// The same input with `channels` channels (more than every channel it names), e.g. to
    /// feed a network whose further channels come from elsewhere.
    pub fn with_channels(mut self, channels: usize) -> Result<Self> {
        let mut used: Option<usize> = None;
        for (p, &cnt) in self.counts.iter().enumerate() {
            for &c in &self.chans[p * self.k..p * self.k + usize::from(cnt)] {
                used = used.max(Some(usize::from(c)));
            }
        }
        for &(c, _) in self.constants.iter().flatten() {
            used = used.max(Some(usize::from(c)));
        }
        if used.is_some_and(|u| u >= channels) || channels > usize::from(u16::MAX) {
            candle_core::bail!("SparseInput: {channels} channels do not hold channel {used:?}");
        }
        self.channels = channels;
        if let Some(s) = self.shared.take() {
            self.shared = Some(Arc::new((*s).clone().with_channels(channels)?));
        }
        Ok(self)
    }

    /// The same input with `channels` channels and room for `k` entries a pixel (at least as
    /// many as any pixel holds), so that further entries can be pushed.
    pub fn widen(&self, channels: usize, k: usize) -> Result<Self> {
        let max = self.counts.iter().copied().max().map_or(0, usize::from);
        if k < max {
            candle_core::bail!("SparseInput: {k} entries a pixel, a pixel holds {max}");
        }
        let mut out = self.clone().with_channels(channels)?;
        let n = self.counts.len();
        out.k = k;
        out.chans = vec![0; n * k];
        out.vals = vec![0.0; n * k];
        for p in 0..n {
            let c = usize::from(self.counts[p]);
            out.chans[p * k..p * k + c].copy_from_slice(&self.chans[p * self.k..p * self.k + c]);
            out.vals[p * k..p * k + c].copy_from_slice(&self.vals[p * self.k..p * self.k + c]);
        }
        Ok(out)
    }

    /// The non-zeros of a dense input `(batch, channels, h, w)` (channel-major) as entries,
    /// at most `k` a pixel (an error names the first pixel with more).
    pub fn from_dense(
        x: &[f32],
        batch: usize,
        channels: usize,
        h: usize,
        w: usize,
        k: usize,
    ) -> Result<Self> {
        let n = h * w;
        if x.len() != batch * channels * n {
            candle_core::bail!(
                "SparseInput::from_dense: {} values for ({batch}, {channels}, {h}, {w})",
                x.len()
            );
        }
        let mut out = SparseInput::new(batch, channels, h, w, k)?;
        for b in 0..batch {
            for c in 0..channels {
                let plane = &x[(b * channels + c) * n..(b * channels + c + 1) * n];
                for (i, &v) in plane.iter().enumerate() {
                    if v != 0.0 {
                        out.push(b, i, c, v)?;
                    }
                }
            }
        }
        Ok(out)
    }

    /// The dense input `(b, channels, h, w)` it stands for, channel-major per sample.
    pub fn to_dense(&self) -> Vec<f32> {
        let n = self.h * self.w;
        let per = self.channels * n;
        let mut out = vec![0f32; self.batch * per];
        for b in 0..self.batch {
            let o = &mut out[b * per..(b + 1) * per];
            self.add_entries_into(b, o);
            if let Some(s) = &self.shared {
                s.add_entries_into(0, o);
            }
            for &(c, v) in &self.constants[b] {
                for x in &mut o[usize::from(c) * n..(usize::from(c) + 1) * n] {
                    *x += v;
                }
            }
        }
        out
    }

    fn add_entries_into(&self, b: usize, o: &mut [f32]) {
        let n = self.h * self.w;
        for i in 0..n {
            let p = b * n + i;
            for j in 0..usize::from(self.counts[p]) {
                o[usize::from(self.chans[p * self.k + j]) * n + i] += self.vals[p * self.k + j];
            }
        }
    }

    /// [`Self::to_dense`] as a tensor on the CPU.
    pub fn to_tensor(&self) -> Result<Tensor> {
        Tensor::from_vec(
            self.to_dense(),
            (self.batch, self.channels, self.h, self.w),
            &Device::Cpu,
        )
    }
}

/// Convolution of `input` with `weight` (o, channels, kh, kw), stride and zero padding on
/// both axes: the same as `conv2d(input.to_tensor(), weight)`, with the weight gradient.
/// `cache` (the layer's) keeps what depends on the weight alone between calls.
pub fn sparse_conv2d(
    input: &Arc<SparseInput>,
    weight: &Tensor,
    stride: usize,
    padding: usize,
    cache: Option<&SparseCache>,
) -> Result<Tensor> {
    weight.contiguous()?.apply_op1(SparseConvOp {
        input: input.clone(),
        stride,
        padding,
        cache: cache.cloned(),
    })
}

/// `weight -> conv(input, weight)`; backward: the weight gradient.
struct SparseConvOp {
    input: Arc<SparseInput>,
    stride: usize,
    padding: usize,
    cache: Option<SparseCache>,
}

impl CustomOp1 for SparseConvOp {
    fn name(&self) -> &'static str {
        "nets-sparse-input-conv"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        if s.dtype() != DType::F32 {
            candle_core::bail!("{}: f32 weights only, got {:?}", self.name(), s.dtype());
        }
        let g = Geo::new(&self.input, l.dims(), self.stride, self.padding)?;
        let w = contiguous_slice::<f32>(self.name(), s, l)?;
        let out = forward(&g, &self.input, w, self.cache.as_ref());
        Ok((
            CpuStorage::F32(out),
            Shape::from((self.input.batch, g.c_out, g.ho, g.wo)),
        ))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let g = Geo::new(&self.input, arg.dims(), self.stride, self.padding)?;
        let op = SparseConvWeightGradOp {
            input: self.input.clone(),
            g,
        };
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&op)?))
    }
}

/// `dy -> dW` (no backward of its own).
struct SparseConvWeightGradOp {
    input: Arc<SparseInput>,
    g: Geo,
}

impl CustomOp1 for SparseConvWeightGradOp {
    fn name(&self) -> &'static str {
        "nets-sparse-input-conv-weight-grad"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.g;
        if l.dims() != [self.input.batch, g.c_out, g.ho, g.wo] || s.dtype() != DType::F32 {
            candle_core::bail!(
                "{}: gradient {:?} {:?} does not match the output",
                self.name(),
                l.dims(),
                s.dtype()
            );
        }
        let dy = contiguous_slice::<f32>(self.name(), s, l)?;
        let dw = weight_grad(&g, &self.input, dy);
        Ok((
            CpuStorage::F32(dw),
            Shape::from((g.c_out, g.c_in, g.kh, g.kw)),
        ))
    }
}

/// A network's input: a dense tensor, or a [`SparseInput`] with, optionally, a block of dense
/// channels `start .. start + d.dim(1)` (the confidence network's completion softmax) that the
/// sparse part leaves at zero.
#[derive(Debug, Clone)]
pub enum NetInput {
    /// `(b, c, h, w)`.
    Dense(Tensor),
    /// Structured channels plus an optional dense block.
    Structured {
        /// Entries, constants, shared planes.
        sparse: Arc<SparseInput>,
        /// `(first channel, (b, len, h, w))`.
        dense: Option<(usize, Tensor)>,
    },
}

impl NetInput {
    /// `(b, c, h, w)` of the input it stands for.
    pub fn dims4(&self) -> Result<(usize, usize, usize, usize)> {
        match self {
            NetInput::Dense(t) => t.dims4(),
            NetInput::Structured { sparse, .. } => {
                Ok((sparse.batch, sparse.channels, sparse.h, sparse.w))
            }
        }
    }

    /// The dense tensor it stands for.
    pub fn to_dense(&self) -> Result<Tensor> {
        match self {
            NetInput::Dense(t) => Ok(t.clone()),
            NetInput::Structured { sparse, dense } => {
                let t = sparse.to_tensor()?;
                match dense {
                    None => Ok(t),
                    Some((start, d)) => {
                        let (c, len) = (sparse.channels, d.dim(1)?);
                        if start + len > c {
                            candle_core::bail!(
                                "NetInput: dense channels {start}..{} outside 0..{c}",
                                start + len
                            );
                        }
                        let mid = (t.narrow(1, *start, len)? + d)?;
                        let mut parts = Vec::new();
                        if *start > 0 {
                            parts.push(t.narrow(1, 0, *start)?);
                        }
                        parts.push(mid);
                        if start + len < c {
                            parts.push(t.narrow(1, start + len, c - start - len)?);
                        }
                        Tensor::cat(&parts, 1)
                    }
                }
            }
        }
    }
}
