//! The RGB-D segmentation network, in the spirit of ACNet (Hu et al., 2019, the network the
//! paper segments Matterport frames with): two encoders, one for colour and one for the
//! depth geometry, whose features are re-weighted per channel by an attention module and
//! summed into the colour branch at every resolution; a U-Net decoder with skip connections
//! from the fused features to one logit per mpcat40 category and pixel.
//!
//! ```text
//! rgb (3) ─ 3×3/2 ─ r0 ┐                      geo (3) ─ 3×3/2 ─ g0 ─ res/2 ─ g1 ─ res/2 ─ g2
//!                      f0 = A(r0) + A(g0) ─ res/2 ─ r1; f1 = A(r1) + A(g1) ─ res/2 ─ r2;
//!                      f2 = A(r2) + A(g2) ─ res/2 ─ r3 (1/16) ─ res ─ r4
//! r4 ─ up+[f2] ─ up+[f1] ─ up+[f0] ─ up+[rgb, geo] ─ 1×1 → 40 logits (full resolution)
//! ```
//! `A(x) = x · σ(W · mean_hw(x) + b)` is ACNet's attention complementary module (channel
//! attention from the global average). The frame is zero-padded to a multiple of 16 on each
//! axis (160 × 120 → 160 × 128, centred) and the logits are cropped back.
//!
//! # Input
//! - `rgb`: sRGB / 255 − 0.5, per channel;
//! - `geo`: the pixel's z-depth / 3 m, its **height above the floor** / 3 m (from the depth
//!   and the camera's pitch and height: `h = height_m + z · ray_y(row)`, exact for the
//!   agent's camera) and 1 where there is depth (0 where nothing was hit, whose other two
//!   channels are 0 too). Depth alone makes the network learn the camera geometry to tell a
//!   floor from a wall; the height channel hands it over (the "H" of Gupta et al.'s HHA
//!   encoding of depth).

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{DType, Device, Module, Result, Tensor};
use candle_nn::{VarBuilder, VarMap};

use super::SEG_CLASSES;
use super::head::{HeadRow, head_row_best};
use crate::nets::checkpoint::{self, CheckpointError};
use crate::nets::layers::{Conv, ConvBackend, ConvBnRelu, ConvConfig, NormMode, ResBlock, UpBlock};
use crate::render::{Camera, Frame};

/// `format` metadata of a segmentation checkpoint.
pub const CHECKPOINT_FORMAT: &str = "sscnav-segmentation-v1";

/// Prefix of the network's variables (`seg.rgb_stem.conv.weight`, …): a training checkpoint
/// holds them beside the optimiser's state.
pub const VAR_PREFIX: &str = "seg";

/// Padded frame sides are multiples of this (four halvings).
pub const SIZE_MULTIPLE: usize = 16;

/// Depth and height are divided by this (metres).
const GEO_SCALE_M: f32 = 3.0;

/// Configuration of a [`SegNet`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SegConfig {
    /// Frame width in pixels.
    pub width: usize,
    /// Frame height in pixels.
    pub height: usize,
    /// Encoder widths at 1/2, 1/4, 1/8 and 1/16 resolution.
    pub widths: [usize; 4],
    /// Channels of the full-resolution up block (the head's input).
    pub top_width: usize,
    /// Kernels.
    pub backend: ConvBackend,
}

impl SegConfig {
    /// The network sized for the CPU: widths [16, 32, 64, 96], 8 channels at full
    /// resolution (`completion-server bench-segmentation`: 13.4 → 11.5 ms a frame against 16,
    /// the decoder's full-resolution block being the costliest stage).
    pub fn new(width: usize, height: usize, backend: ConvBackend) -> SegConfig {
        SegConfig {
            width,
            height,
            widths: [16, 32, 64, 96],
            top_width: 8,
            backend,
        }
    }

    /// Padded `(height, width)`.
    pub fn padded(&self) -> (usize, usize) {
        (
            self.height.div_ceil(SIZE_MULTIPLE) * SIZE_MULTIPLE,
            self.width.div_ceil(SIZE_MULTIPLE) * SIZE_MULTIPLE,
        )
    }

    /// `(top, left)` offset of the frame inside the padded image.
    pub fn offset(&self) -> (usize, usize) {
        let (ph, pw) = self.padded();
        ((ph - self.height) / 2, (pw - self.width) / 2)
    }

    /// The metadata a checkpoint of this configuration carries (and a loader checks).
    pub fn metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("format".into(), CHECKPOINT_FORMAT.into()),
            ("width".into(), self.width.to_string()),
            ("height".into(), self.height.to_string()),
            (
                "widths".into(),
                self.widths
                    .iter()
                    .map(usize::to_string)
                    .collect::<Vec<_>>()
                    .join(","),
            ),
            ("top_width".into(), self.top_width.to_string()),
            ("classes".into(), SEG_CLASSES.to_string()),
        ])
    }
}

/// The network's input tensors for a batch of frames.
#[derive(Debug, Clone)]
pub struct SegInput {
    /// (b, 3, H', W') normalised colour, zero-padded.
    pub rgb: Tensor,
    /// (b, 3, H', W') depth, height above floor, valid (see the module docs).
    pub geo: Tensor,
}

/// Per-row `y` component of the camera's pixel rays (scaled to unit z-depth): the height of
/// a pixel's point above the eye is `z · ray_y[row]` (independent of heading and column).
fn ray_heights(camera: &Camera) -> Vec<f32> {
    let view = camera.view(&crate::geom::Pose {
        position: [0.0, 0.0, 0.0],
        heading: 0.0,
    });
    (0..camera.height)
        .map(|r| view.pixel_ray(0, r)[1])
        .collect()
}

/// An RGB-D image the network can read: a rendered [`Frame`] or an agent's
/// [`Observation`](crate::task::Observation) (both with colour).
pub trait RgbdImage {
    /// Width and height in pixels.
    fn size(&self) -> (usize, usize);
    /// Z-depth per pixel (metres, 0 = no hit).
    fn depth(&self) -> &[f32];
    /// sRGB, 3 bytes per pixel (empty when colour was not rendered).
    fn rgb(&self) -> &[u8];
}

impl RgbdImage for Frame {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
    fn depth(&self) -> &[f32] {
        &self.depth
    }
    fn rgb(&self) -> &[u8] {
        &self.rgb
    }
}

impl RgbdImage for crate::task::Observation {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
    fn depth(&self) -> &[f32] {
        &self.depth
    }
    fn rgb(&self) -> &[u8] {
        &self.rgb
    }
}

/// Encode frames (each with colour) into the network's input for `cfg`; `camera` is the one
/// that rendered them (its size must be `cfg`'s).
pub fn encode<F: RgbdImage>(cfg: &SegConfig, camera: &Camera, frames: &[&F]) -> Result<SegInput> {
    let (w, h) = (cfg.width, cfg.height);
    if camera.width != w || camera.height != h {
        candle_core::bail!(
            "segmentation input: camera is {}×{}, the network takes {w}×{h}",
            camera.width,
            camera.height
        );
    }
    let (ph, pw) = cfg.padded();
    let (top, left) = cfg.offset();
    let plane = ph * pw;
    let rays = ray_heights(camera);
    let mut rgb = vec![0f32; frames.len() * 3 * plane];
    let mut geo = vec![0f32; frames.len() * 3 * plane];
    for (b, f) in frames.iter().enumerate() {
        let n = w * h;
        let ((fw, fh), depth, colour) = (f.size(), f.depth(), f.rgb());
        if fw != w || fh != h || depth.len() != n || colour.len() != 3 * n {
            candle_core::bail!(
                "segmentation input: frame {b} is {fw}×{fh} with {} depth and {} colour values, expected {w}×{h} with {n} and {}",
                depth.len(),
                colour.len(),
                3 * n
            );
        }
        let (rs, gs) = (
            &mut rgb[b * 3 * plane..(b + 1) * 3 * plane],
            &mut geo[b * 3 * plane..(b + 1) * 3 * plane],
        );
        for (r, &ray_y) in rays.iter().enumerate() {
            for c in 0..w {
                let i = r * w + c;
                let o = (r + top) * pw + c + left;
                for k in 0..3 {
                    rs[k * plane + o] = f32::from(colour[3 * i + k]) / 255.0 - 0.5;
                }
                let z = depth[i];
                if z > 0.0 {
                    gs[o] = z / GEO_SCALE_M;
                    gs[plane + o] = (camera.height_m + z * ray_y) / GEO_SCALE_M;
                    gs[2 * plane + o] = 1.0;
                }
            }
        }
    }
    let shape = (frames.len(), 3, ph, pw);
    Ok(SegInput {
        rgb: Tensor::from_vec(rgb, shape, &Device::Cpu)?,
        geo: Tensor::from_vec(geo, shape, &Device::Cpu)?,
    })
}

/// ACNet's channel attention: `x · σ(W · mean_hw(x) + b)`.
#[derive(Debug, Clone)]
struct Attention {
    fc: Conv,
}

impl Attention {
    fn new(c: usize, backend: ConvBackend, vb: VarBuilder) -> Result<Self> {
        let cfg = ConvConfig {
            in_channels: c,
            out_channels: c,
            kernel: 1,
            stride: 1,
            padding: 0,
            bias: true,
        };
        Ok(Attention {
            fc: Conv::new(&cfg, backend, vb.pp("fc"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let m = x.mean_keepdim(3)?.mean_keepdim(2)?;
        let s = candle_nn::ops::sigmoid(&self.fc.forward(&m)?)?;
        x.broadcast_mul(&s)
    }
}

/// The segmentation network (module docs).
#[derive(Debug, Clone)]
pub struct SegNet {
    rgb_stem: ConvBnRelu,
    geo_stem: ConvBnRelu,
    rgb_down: [ResBlock; 4],
    geo_down: [ResBlock; 2],
    att_rgb: [Attention; 3],
    att_geo: [Attention; 3],
    up: [UpBlock; 4],
    head: Conv,
    cfg: SegConfig,
}

impl SegNet {
    /// Variables (under `vb`) `rgb_stem.*`, `geo_stem.*`, `rgb_down{0..3}.*`, `geo_down{0,1}.*`,
    /// `att_rgb{0..2}.*`, `att_geo{0..2}.*`, `up{0..3}.*`, `head.*`.
    pub fn new(cfg: &SegConfig, vb: VarBuilder) -> Result<Self> {
        let [w0, w1, w2, w3] = cfg.widths;
        let b = cfg.backend;
        let top = cfg.top_width;
        if cfg.width == 0 || cfg.height == 0 || cfg.widths.contains(&0) || top == 0 {
            candle_core::bail!("SegConfig: sizes and widths must be positive, got {cfg:?}");
        }
        let att = |c, name: &str| Attention::new(c, b, vb.pp(name));
        Ok(SegNet {
            rgb_stem: ConvBnRelu::new(&ConvConfig::same(3, w0, 3, 2), b, vb.pp("rgb_stem"))?,
            geo_stem: ConvBnRelu::new(&ConvConfig::same(3, w0, 3, 2), b, vb.pp("geo_stem"))?,
            rgb_down: [
                ResBlock::new(w0, w1, 2, b, vb.pp("rgb_down0"))?,
                ResBlock::new(w1, w2, 2, b, vb.pp("rgb_down1"))?,
                ResBlock::new(w2, w3, 2, b, vb.pp("rgb_down2"))?,
                ResBlock::new(w3, w3, 1, b, vb.pp("rgb_down3"))?,
            ],
            geo_down: [
                ResBlock::new(w0, w1, 2, b, vb.pp("geo_down0"))?,
                ResBlock::new(w1, w2, 2, b, vb.pp("geo_down1"))?,
            ],
            att_rgb: [
                att(w0, "att_rgb0")?,
                att(w1, "att_rgb1")?,
                att(w2, "att_rgb2")?,
            ],
            att_geo: [
                att(w0, "att_geo0")?,
                att(w1, "att_geo1")?,
                att(w2, "att_geo2")?,
            ],
            up: [
                UpBlock::new(w3, w2, w2, b, vb.pp("up0"))?,
                UpBlock::new(w2, w1, w1, b, vb.pp("up1"))?,
                UpBlock::new(w1, w0, w0, b, vb.pp("up2"))?,
                UpBlock::new(w0, 6, top, b, vb.pp("up3"))?,
            ],
            head: Conv::new(
                &ConvConfig {
                    in_channels: top,
                    out_channels: SEG_CLASSES,
                    kernel: 1,
                    stride: 1,
                    padding: 0,
                    bias: true,
                },
                b,
                vb.pp("head"),
            )?,
            cfg: *cfg,
        })
    }

    /// Fresh variables under [`VAR_PREFIX`] drawn from `seed` (the same seed gives the same
    /// network).
    pub fn init_seeded(cfg: &SegConfig, seed: u64) -> Result<(SegNet, VarMap)> {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let net = SegNet::new(cfg, vb.pp(VAR_PREFIX))?;
        crate::nets::init::reinit_seeded(&varmap, seed)?;
        Ok((net, varmap))
    }

    /// The configuration.
    pub fn config(&self) -> &SegConfig {
        &self.cfg
    }

    /// Logits (b, [`SEG_CLASSES`], height, width) of an encoded batch, batch norms in `mode`.
    pub fn logits(&self, x: &SegInput, mode: NormMode) -> Result<Tensor> {
        let (top, left) = self.cfg.offset();
        self.head
            .forward(&self.features(x, mode, |_| {})?)?
            .narrow(2, top, self.cfg.height)?
            .narrow(3, left, self.cfg.width)
    }

    /// The head's input (b, top_width, H', W') of an encoded batch (the padded grid), calling
    /// `mark(stage)` after each stage: what `bench-segmentation --stages` times.
    pub fn features(
        &self,
        x: &SegInput,
        mode: NormMode,
        mut mark: impl FnMut(&'static str),
    ) -> Result<Tensor> {
        let (ph, pw) = self.cfg.padded();
        let (_, c, h, w) = x.rgb.dims4()?;
        if (c, h, w) != (3, ph, pw) || x.geo.dims4()? != x.rgb.dims4()? {
            candle_core::bail!(
                "SegNet: inputs must be (b, 3, {ph}, {pw}), got rgb {:?} geo {:?}",
                x.rgb.dims(),
                x.geo.dims()
            );
        }
        let r0 = self.rgb_stem.forward_mode(&x.rgb, mode)?;
        let g0 = self.geo_stem.forward_mode(&x.geo, mode)?;
        let f0 = (self.att_rgb[0].forward(&r0)? + self.att_geo[0].forward(&g0)?)?;
        mark("stems + fusion (1/2)");
        let r1 = self.rgb_down[0].forward_mode(&f0, mode)?;
        let g1 = self.geo_down[0].forward_mode(&g0, mode)?;
        let f1 = (self.att_rgb[1].forward(&r1)? + self.att_geo[1].forward(&g1)?)?;
        mark("encoder + fusion 1/4");
        let r2 = self.rgb_down[1].forward_mode(&f1, mode)?;
        let g2 = self.geo_down[1].forward_mode(&g1, mode)?;
        let f2 = (self.att_rgb[2].forward(&r2)? + self.att_geo[2].forward(&g2)?)?;
        mark("encoder + fusion 1/8");
        let r3 = self.rgb_down[2].forward_mode(&f2, mode)?;
        let r4 = self.rgb_down[3].forward_mode(&r3, mode)?;
        mark("encoder 1/16");
        let u = self.up[0].forward_mode(&r4, &f2, mode)?;
        let u = self.up[1].forward_mode(&u, &f1, mode)?;
        mark("decoder to 1/4");
        let u = self.up[2].forward_mode(&u, &f0, mode)?;
        mark("decoder to 1/2");
        let input = Tensor::cat(&[&x.rgb, &x.geo], 1)?;
        let u = self.up[3].forward_mode(&u, &input, mode)?;
        mark("decoder to full");
        Ok(u)
    }

    /// Arg-max class of every frame pixel from the head's input: the 1×1 head and the arg-max
    /// fused, over the frame's pixels only (not the padding), without the logits tensor.
    /// Equal to [`argmax_classes`] of [`Self::logits`] up to the rounding of the sums.
    pub fn head_argmax(&self, features: &Tensor) -> Result<Vec<Vec<u8>>> {
        let (b, c, ph, pw) = features.dims4()?;
        let w = self.head.weight().flatten_all()?.to_vec1::<f32>()?;
        let bias = match self.head.bias() {
            Some(t) => t.to_vec1::<f32>()?,
            None => vec![0.0; SEG_CLASSES],
        };
        if w.len() != SEG_CLASSES * c || bias.len() != SEG_CLASSES {
            candle_core::bail!(
                "SegNet head: weight has {} values for {c} channels",
                w.len()
            );
        }
        let f = features.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let (top, left) = self.cfg.offset();
        let (h, wd) = (self.cfg.height, self.cfg.width);
        let plane = ph * pw;
        let mut out = Vec::with_capacity(b);
        let mut acc = vec![0f32; wd];
        let mut best = vec![0f32; wd];
        for i in 0..b {
            let fs = &f[i * c * plane..(i + 1) * c * plane];
            let mut labels = vec![0u8; h * wd];
            for r in 0..h {
                let rows = HeadRow {
                    features: fs,
                    plane,
                    first: (r + top) * pw + left,
                    channels: c,
                    weight: &w,
                    bias: &bias,
                };
                head_row_best(
                    &rows,
                    &mut acc,
                    &mut best,
                    &mut labels[r * wd..(r + 1) * wd],
                );
            }
            out.push(labels);
        }
        Ok(out)
    }

    /// Per-pixel labels (map channel `0..40`; [`super::IGNORE_LABEL`] where the frame has no
    /// depth) of frames rendered by `camera`, inference mode.
    pub fn predict<F: RgbdImage>(&self, camera: &Camera, frames: &[&F]) -> Result<Vec<Vec<u8>>> {
        let x = encode(&self.cfg, camera, frames)?;
        let mut out = crate::threads::on_compute_pool(|| {
            self.head_argmax(&self.features(&x, NormMode::Running, |_| {})?)
        })?;
        for (labels, f) in out.iter_mut().zip(frames) {
            for (l, &d) in labels.iter_mut().zip(f.depth()) {
                if d <= 0.0 {
                    *l = super::IGNORE_LABEL;
                }
            }
        }
        Ok(out)
    }

    /// Write the network's variables to `path` atomically with its configuration's metadata
    /// plus `extra`.
    pub fn save(
        &self,
        varmap: &VarMap,
        path: &Path,
        extra: &BTreeMap<String, String>,
    ) -> std::result::Result<(), CheckpointError> {
        let mut meta = self.cfg.metadata();
        meta.extend(extra.clone());
        let tensors = checkpoint::varmap_tensors(varmap)
            .into_iter()
            .filter(|(k, _)| k.starts_with(&format!("{VAR_PREFIX}.")))
            .collect();
        checkpoint::save(path, &tensors, &meta)
    }

    /// Load a network saved by [`save`](Self::save) (or the training command), checking its
    /// format, frame size, widths and every tensor's shape.
    pub fn load(
        cfg: &SegConfig,
        path: &Path,
    ) -> std::result::Result<(SegNet, VarMap), CheckpointError> {
        let candle = |e: candle_core::Error| CheckpointError::Candle {
            path: path.to_path_buf(),
            detail: e.to_string(),
        };
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let net = SegNet::new(cfg, vb.pp(VAR_PREFIX)).map_err(candle)?;
        let ckpt = checkpoint::read(path)?;
        ckpt.expect_format(path, &[CHECKPOINT_FORMAT])?;
        for (k, v) in cfg.metadata() {
            ckpt.expect_meta(path, &k, &v)?;
        }
        checkpoint::load_into(&varmap, &ckpt, path, &format!("{VAR_PREFIX}."))?;
        Ok((net, varmap))
    }
}

/// The arg-max class of every pixel of logits (b, c, h, w), per sample (ties to the lower
/// class). One pass over the contiguous logits, class-major, instead of candle's strided
/// reduction over axis 1 (10 % of an inference in a profile).
pub fn argmax_classes(logits: &Tensor) -> Result<Vec<Vec<u8>>> {
    let (b, c, h, w) = logits.dims4()?;
    if c > usize::from(u8::MAX) {
        candle_core::bail!("argmax_classes: {c} classes do not fit a u8 label");
    }
    let v = logits.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
    let hw = h * w;
    Ok((0..b)
        .map(|i| {
            let s = &v[i * c * hw..(i + 1) * c * hw];
            let mut best: Vec<f32> = s[..hw].to_vec();
            let mut arg = vec![0u8; hw];
            for k in 1..c {
                let row = &s[k * hw..(k + 1) * hw];
                for ((bv, a), &x) in best.iter_mut().zip(arg.iter_mut()).zip(row) {
                    if x > *bv {
                        *bv = x;
                        *a = k as u8;
                    }
                }
            }
            arg
        })
        .collect())
}
