//! The confidence-aware scene-completion module: the completion network (observed map →
//! 41-channel logits) and the confidence network (observed map + completion softmax → one
//! sigmoid per cell), their input encoding, and loading / saving the pair.
//!
//! Shared by the completion server (training, evaluation, serving) and by single-process
//! tools that run the models in-process.
//!
//! Inputs and outputs, per map of `cells × cells` (row-major, agent at the centre facing up):
//! - observed map: one byte per cell, a map channel 0..39 or [`UNKNOWN_CHANNEL`] (40);
//! - completion network input (42 ch): the one-hot of the 41 channels + an observed mask;
//! - completion: softmax over the 41 channels (f32, channel-major `41 × cells²`), the
//!   representation the Q-network's state takes (the paper feeds the softmax);
//! - confidence network input (83 ch): the 42 input channels + the completion softmax;
//! - confidence: `sigmoid`, one f32 per cell, trained towards "the completion's arg-max is
//!   the true class".

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{DType, Device, Result, Tensor};
use candle_nn::{VarBuilder, VarMap};

use crate::labels::{NUM_CHANNELS, UNKNOWN_CHANNEL};
use crate::nets::checkpoint::{self, CheckpointError};
use crate::nets::{
    ConvBackend, InputPath, NetInput, NormMode, Preset, ResUNet, ResUNetConfig, SparseInput,
};

/// Input channels of the confidence network: the completion input + the completion softmax.
pub const CONFIDENCE_IN_CHANNELS: usize = crate::nets::unet::COMPLETION_IN_CHANNELS + NUM_CHANNELS;

/// Input channels of the completion network.
const COMPLETION_IN: usize = crate::nets::unet::COMPLETION_IN_CHANNELS;

/// `format` metadata value of a completion checkpoint.
pub const CHECKPOINT_FORMAT: &str = "sscnav-completion-v1";

/// What the confidence network reads beside the completion network's input (metadata key
/// `confidence_input` of a checkpoint; files without it are [`ConfidenceInput::Softmax`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ConfidenceInput {
    /// The completion's full softmax (41 dense channels), as the paper.
    #[default]
    Softmax,
    /// The completion's softmax kept as its top 4 classes a cell (the others 0), as the Q
    /// network's state keeps it: every input channel sparse, so the exact sparse input layers
    /// do all of the confidence network's input work.
    Top4,
}

impl ConfidenceInput {
    /// The metadata value.
    pub fn name(self) -> &'static str {
        match self {
            ConfidenceInput::Softmax => "softmax",
            ConfidenceInput::Top4 => "top4",
        }
    }
}

impl std::str::FromStr for ConfidenceInput {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "softmax" => Ok(ConfidenceInput::Softmax),
            "top4" => Ok(ConfidenceInput::Top4),
            other => Err(format!(
                "unknown confidence input {other:?} (expected softmax or top4)"
            )),
        }
    }
}

/// Metadata key of the confidence input.
pub const CONFIDENCE_INPUT_KEY: &str = "confidence_input";

/// Shape of the completion module.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CompletionConfig {
    /// Network widths.
    pub preset: Preset,
    /// Map cells per side (a multiple of 32).
    pub cells: usize,
    /// Kernels to run on.
    pub backend: ConvBackend,
}

impl CompletionConfig {
    /// The completion network's U-Net configuration.
    pub fn completion_net(&self) -> ResUNetConfig {
        ResUNetConfig::completion(self.preset, self.backend)
    }

    /// The confidence network's: the same structure, [`CONFIDENCE_IN_CHANNELS`] → 1.
    pub fn confidence_net(&self) -> ResUNetConfig {
        ResUNetConfig {
            in_channels: CONFIDENCE_IN_CHANNELS,
            out_channels: 1,
            ..self.completion_net()
        }
    }

    /// Metadata identifying checkpoints of this configuration.
    pub fn metadata(&self) -> BTreeMap<String, String> {
        let preset = match self.preset {
            Preset::Default => "default",
            Preset::Paper => "paper",
        };
        BTreeMap::from([
            ("format".to_string(), CHECKPOINT_FORMAT.to_string()),
            ("preset".to_string(), preset.to_string()),
            ("cells".to_string(), self.cells.to_string()),
        ])
    }
}

/// Encode `batch` observed maps (`batch · cells²` bytes) as the completion network's input
/// (batch, 42, cells, cells): one-hot of the 41 channels, then 1 where observed. A byte above
/// [`UNKNOWN_CHANNEL`] is an error.
pub fn encode_observed(
    labels: &[u8],
    batch: usize,
    cells: usize,
    device: &Device,
) -> Result<Tensor> {
    let x = encode_observed_sparse(labels, batch, cells, COMPLETION_IN)?;
    Tensor::from_vec(x.to_dense(), (batch, COMPLETION_IN, cells, cells), device)
}

/// [`encode_observed`] as a [`SparseInput`] for the exact input layers: per cell the label's
/// channel (value 1) and, where observed, the mask channel 41 (value 1); `channels` channels
/// in all (42 for the completion network, [`CONFIDENCE_IN_CHANNELS`] for the confidence
/// network, whose further channels come as a dense block).
pub fn encode_observed_sparse(
    labels: &[u8],
    batch: usize,
    cells: usize,
    channels: usize,
) -> Result<SparseInput> {
    let n = cells * cells;
    if labels.len() != batch * n {
        candle_core::bail!(
            "encode_observed: {} bytes for {batch} maps of {cells}×{cells} (expected {})",
            labels.len(),
            batch * n
        );
    }
    let mut x = SparseInput::new(batch, channels, cells, cells, 2)?;
    let ones = vec![1f32; n];
    let zeros = vec![0u8; n];
    let mut mask = vec![0f32; n];
    for b in 0..batch {
        let map = &labels[b * n..(b + 1) * n];
        if let Some(i) = map.iter().position(|&l| usize::from(l) > UNKNOWN_CHANNEL) {
            candle_core::bail!(
                "encode_observed: map {b} cell {i} has label {} (expected 0..=40)",
                map[i]
            );
        }
        x.push_plane(b, 0, map, &ones)?;
        for (m, &l) in mask.iter_mut().zip(map) {
            *m = if usize::from(l) == UNKNOWN_CHANNEL {
                0.0
            } else {
                1.0
            };
        }
        x.push_plane(b, NUM_CHANNELS, &zeros, &mask)?;
    }
    Ok(x)
}

/// Output of [`CompletionNets::complete`] for a batch.
#[derive(Debug, Clone)]
pub struct CompletionOutput {
    /// Maps in the batch.
    pub batch: usize,
    /// Cells per side.
    pub cells: usize,
    /// Completion softmax, `batch × 41 × cells²` (channel-major per map).
    pub probs: Vec<f32>,
    /// Confidence, `batch × cells²`, in [0, 1].
    pub confidence: Vec<f32>,
}

impl CompletionOutput {
    /// Arg-max class of every cell, `batch × cells²`.
    pub fn labels(&self) -> Vec<u8> {
        let n = self.cells * self.cells;
        let mut out = vec![0u8; self.batch * n];
        for b in 0..self.batch {
            let p = &self.probs[b * NUM_CHANNELS * n..(b + 1) * NUM_CHANNELS * n];
            for i in 0..n {
                let mut best = (0usize, f32::NEG_INFINITY);
                for c in 0..NUM_CHANNELS {
                    if p[c * n + i] > best.1 {
                        best = (c, p[c * n + i]);
                    }
                }
                out[b * n + i] = best.0 as u8;
            }
        }
        out
    }
}

/// The completion and confidence networks, variables `completion.*` and `confidence.*`.
#[derive(Debug, Clone)]
pub struct CompletionNets {
    /// Completion network (42 → 41 logits).
    pub completion: ResUNet,
    /// Confidence network (83 → 1 logit).
    pub confidence: ResUNet,
    cfg: CompletionConfig,
    input_path: InputPath,
    confidence_input: ConfidenceInput,
}

impl CompletionNets {
    /// Build both networks under `vb.pp("completion")` and `vb.pp("confidence")`.
    pub fn new(cfg: &CompletionConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.cells == 0 || !cfg.cells.is_multiple_of(ResUNetConfig::SIZE_MULTIPLE) {
            candle_core::bail!(
                "CompletionConfig: cells must be a positive multiple of {}, got {}",
                ResUNetConfig::SIZE_MULTIPLE,
                cfg.cells
            );
        }
        Ok(CompletionNets {
            completion: ResUNet::new(&cfg.completion_net(), vb.pp("completion"))?,
            confidence: ResUNet::new(&cfg.confidence_net(), vb.pp("confidence"))?,
            cfg: *cfg,
            input_path: InputPath::default(),
            confidence_input: ConfidenceInput::default(),
        })
    }

    /// Fresh variables (seeded by candle's global RNG: use for tests and training starts).
    pub fn init(cfg: &CompletionConfig) -> Result<(Self, VarMap)> {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let nets = CompletionNets::new(cfg, vb)?;
        Ok((nets, varmap))
    }

    /// Fresh variables drawn from `seed` ([`crate::nets::init::reinit_seeded`]): the same seed
    /// gives the same networks.
    pub fn init_seeded(cfg: &CompletionConfig, seed: u64) -> Result<(Self, VarMap)> {
        let (nets, varmap) = Self::init(cfg)?;
        crate::nets::init::reinit_seeded(&varmap, seed)?;
        Ok((nets, varmap))
    }

    /// Load both networks from a checkpoint written by [`save`](Self::save) (or the training
    /// command), checking its format, preset, map size and every tensor's shape.
    pub fn load(
        cfg: &CompletionConfig,
        path: &Path,
    ) -> std::result::Result<(Self, VarMap), CheckpointError> {
        let (mut nets, varmap) = Self::init(cfg).map_err(|e| CheckpointError::Candle {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        let ckpt = checkpoint::read(path)?;
        ckpt.expect_format(path, &[CHECKPOINT_FORMAT])?;
        for (k, v) in cfg.metadata() {
            ckpt.expect_meta(path, &k, &v)?;
        }
        if let Some(v) = ckpt.metadata.get(CONFIDENCE_INPUT_KEY) {
            nets.confidence_input = v.parse().map_err(|_| CheckpointError::Metadata {
                path: path.to_path_buf(),
                key: CONFIDENCE_INPUT_KEY.to_string(),
                expected: "softmax or top4".into(),
                found: Some(v.clone()),
            })?;
        }
        checkpoint::load_into(&varmap, &ckpt, path, "completion.")?;
        checkpoint::load_into(&varmap, &ckpt, path, "confidence.")?;
        Ok((nets, varmap))
    }

    /// Write both networks' variables to `path` atomically, with this configuration's
    /// metadata plus `extra`.
    pub fn save(
        &self,
        varmap: &VarMap,
        path: &Path,
        extra: &BTreeMap<String, String>,
    ) -> std::result::Result<(), CheckpointError> {
        let all = checkpoint::varmap_tensors(varmap);
        let tensors: BTreeMap<String, Tensor> = all
            .into_iter()
            .filter(|(k, _)| k.starts_with("completion.") || k.starts_with("confidence."))
            .collect();
        let mut meta = self.cfg.metadata();
        meta.insert(
            CONFIDENCE_INPUT_KEY.to_string(),
            self.confidence_input.name().to_string(),
        );
        meta.extend(extra.clone());
        checkpoint::save(path, &tensors, &meta)
    }

    /// The configuration.
    pub fn config(&self) -> &CompletionConfig {
        &self.cfg
    }

    /// What the confidence network reads (from the checkpoint's metadata, or set before
    /// training a new confidence network).
    pub fn confidence_input(&self) -> ConfidenceInput {
        self.confidence_input
    }

    /// Set what the confidence network reads (a new network to train; loaded weights carry
    /// theirs).
    pub fn set_confidence_input(&mut self, input: ConfidenceInput) {
        self.confidence_input = input;
    }

    /// Which input path [`Self::complete`] takes: the exact sparse input layers (default) or
    /// the dense reference.
    pub fn set_input_path(&mut self, path: InputPath) {
        self.input_path = path;
    }

    /// Completion logits (b, 41, H, W) of an encoded input (b, 42, H, W).
    pub fn completion_logits(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        candle_core::ModuleT::forward_t(&self.completion, x, train)
    }

    /// Confidence logits (b, 1, H, W) from the encoded input and the completion softmax (the
    /// softmax kept as its top 4 classes when the network reads [`ConfidenceInput::Top4`]; that
    /// input runs on the exact sparse input layers).
    pub fn confidence_logits(&self, x: &Tensor, probs: &Tensor, train: bool) -> Result<Tensor> {
        match self.confidence_input {
            ConfidenceInput::Softmax => {
                let inp = Tensor::cat(&[x, probs], 1)?;
                candle_core::ModuleT::forward_t(&self.confidence, &inp, train)
            }
            ConfidenceInput::Top4 => {
                let (b, _, h, w) = probs.dims4()?;
                let xs = x.flatten_all()?.to_vec1::<f32>()?;
                let base = SparseInput::from_dense(&xs, b, COMPLETION_IN, h, w, 2)?;
                let p = probs.flatten_all()?.to_vec1::<f32>()?;
                self.confidence_top4(&base, &p, NormMode::from_train(train))
            }
        }
    }

    /// The [`ConfidenceInput::Top4`] network on the completion input `base` (42 channels,
    /// entries) and the completion softmax `probs` (`batch · 41 · n`): each cell's top 4
    /// classes become entries of channels 42.., on this network's input path.
    fn confidence_top4(&self, base: &SparseInput, probs: &[f32], mode: NormMode) -> Result<Tensor> {
        use crate::dqn::state::{TOP_K, top_k_channels};
        let (batch, (h, w)) = (base.batch(), base.size());
        let n = h * w;
        let mut sp = base.widen(CONFIDENCE_IN_CHANNELS, 2 + TOP_K)?;
        for bi in 0..batch {
            let (l, v) = top_k_channels(
                &probs[bi * NUM_CHANNELS * n..(bi + 1) * NUM_CHANNELS * n],
                n,
            );
            for j in 0..TOP_K {
                sp.push_plane(bi, COMPLETION_IN, &l[j], &v[j])?;
            }
        }
        let inp = match self.input_path {
            InputPath::Sparse => NetInput::Structured {
                sparse: std::sync::Arc::new(sp),
                dense: None,
            },
            InputPath::Dense => NetInput::Dense(sp.to_tensor()?),
        };
        self.confidence.forward_input(&inp, mode)
    }

    /// Inference on `batch` observed maps (`batch · cells²` bytes): completion softmax and
    /// confidence, with observed cells kept as observed: their completion is the one-hot of
    /// the observed label and their confidence 1 (both networks are trained on unobserved
    /// cells only, as in the paper, so their raw outputs on observed cells mean nothing).
    pub fn complete(&self, labels: &[u8], batch: usize) -> Result<CompletionOutput> {
        crate::threads::on_compute_pool(|| self.complete_here(labels, batch, true))
    }

    /// [`Self::complete`] without running the confidence network: the same `probs`, and
    /// `confidence` NaN on every unobserved cell (1 on observed ones).
    pub fn complete_without_confidence(
        &self,
        labels: &[u8],
        batch: usize,
    ) -> Result<CompletionOutput> {
        crate::threads::on_compute_pool(|| self.complete_here(labels, batch, false))
    }

    /// [`Self::complete`] on the calling thread (the confidence network only if
    /// `with_confidence`).
    fn complete_here(
        &self,
        labels: &[u8],
        batch: usize,
        with_confidence: bool,
    ) -> Result<CompletionOutput> {
        let cells = self.cfg.cells;
        let skipped = || Tensor::full(f32::NAN, (batch, 1, cells, cells), &Device::Cpu);
        let (probs, conf) = match self.input_path {
            InputPath::Dense => {
                let x = encode_observed(labels, batch, cells, &Device::Cpu)?;
                let logits = self.completion_logits(&x, false)?;
                let probs = candle_nn::ops::softmax(&logits, 1)?;
                let conf = if with_confidence {
                    self.confidence_logits(&x, &probs, false)?
                } else {
                    skipped()?
                };
                (probs.flatten_all()?.to_vec1::<f32>()?, conf)
            }
            InputPath::Sparse => {
                let x = encode_observed_sparse(labels, batch, cells, COMPLETION_IN)?;
                let x = std::sync::Arc::new(x);
                let input = NetInput::Structured {
                    sparse: x.clone(),
                    dense: None,
                };
                let logits = self.completion.forward_input(&input, NormMode::Running)?;
                let (_, c, h, w) = logits.dims4()?;
                // The softmax reads the logits where they lie (no copy of the 41 maps).
                let probs = {
                    let (storage, layout) = logits.storage_and_layout();
                    let candle_core::Storage::Cpu(cpu) = &*storage else {
                        candle_core::bail!("completion: logits not on the CPU");
                    };
                    let flat = crate::nets::conv_op::contiguous_slice::<f32>(
                        "completion logits",
                        cpu,
                        layout,
                    )?;
                    crate::nets::ce_op::softmax_channels(flat, batch, c, h * w)
                };
                let conf = match self.confidence_input {
                    _ if !with_confidence => skipped()?,
                    ConfidenceInput::Softmax => {
                        let dense =
                            Tensor::from_vec(probs.clone(), (batch, c, h, w), &Device::Cpu)?;
                        let xc = NetInput::Structured {
                            sparse: std::sync::Arc::new(
                                (*x).clone().with_channels(CONFIDENCE_IN_CHANNELS)?,
                            ),
                            dense: Some((COMPLETION_IN, dense)),
                        };
                        self.confidence.forward_input(&xc, NormMode::Running)?
                    }
                    ConfidenceInput::Top4 => self.confidence_top4(&x, &probs, NormMode::Running)?,
                };
                (probs, conf)
            }
        };
        let mut out = CompletionOutput {
            batch,
            cells,
            probs,
            confidence: candle_nn::ops::sigmoid(&conf)?
                .flatten_all()?
                .to_vec1::<f32>()?,
        };
        keep_observed(&mut out, labels);
        Ok(out)
    }
}

/// Overwrite the observed cells of `out` with the observation: one-hot completion,
/// confidence 1. Compiled for AVX-512, AVX2 and the baseline (selects, so it vectorises; the
/// same result at every level).
pub fn keep_observed(out: &mut CompletionOutput, labels: &[u8]) {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512dq")]
    fn avx512(out: &mut CompletionOutput, labels: &[u8]) {
        keep_observed_loops(out, labels);
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn avx2(out: &mut CompletionOutput, labels: &[u8]) {
        keep_observed_loops(out, labels);
    }
    crate::mapping::simd::dispatch!(
        avx512(out, labels),
        avx2(out, labels),
        keep_observed_loops(out, labels)
    );
}

/// The loops of [`keep_observed`] (inlined into each compiled version).
#[inline(always)]
fn keep_observed_loops(out: &mut CompletionOutput, labels: &[u8]) {
    let n = out.cells * out.cells;
    for b in 0..out.batch {
        let p = &mut out.probs[b * NUM_CHANNELS * n..(b + 1) * NUM_CHANNELS * n];
        let l = &labels[b * n..(b + 1) * n];
        for c in 0..NUM_CHANNELS {
            for (v, &li) in p[c * n..(c + 1) * n].iter_mut().zip(l) {
                let hot = if usize::from(li) == c { 1.0 } else { 0.0 };
                *v = if li < UNKNOWN_CHANNEL as u8 { hot } else { *v };
            }
        }
        for (cf, &li) in out.confidence[b * n..(b + 1) * n].iter_mut().zip(l) {
            *cf = if li < UNKNOWN_CHANNEL as u8 { 1.0 } else { *cf };
        }
    }
}

/// Errors of a [`Completer`].
#[derive(Debug, thiserror::Error)]
pub enum CompleterError {
    /// The model failed (bad input size, candle error).
    #[error("completion model: {0}")]
    Model(#[from] candle_core::Error),
    /// The transport to a completion server failed, or the server answered with an error.
    #[error(transparent)]
    Ipc(#[from] crate::ipc::IpcError),
}

/// Anything that completes observed maps: the networks in-process ([`CompletionNets`]) or a
/// client of the completion server, behind the same interface so single-actor tools and
/// distributed actors share one code path.
pub trait Completer {
    /// Cells per side of the maps it takes.
    fn cells(&self) -> usize;
    /// Complete `batch` observed maps (`batch · cells²` bytes).
    fn complete_maps(
        &mut self,
        labels: &[u8],
        batch: usize,
    ) -> std::result::Result<CompletionOutput, CompleterError>;
    /// [`Self::complete_maps`] for a caller that reads only the completion: an implementation
    /// that can skip the confidence network does (its `confidence` is then NaN on unobserved
    /// cells); by default the full answer.
    fn complete_maps_without_confidence(
        &mut self,
        labels: &[u8],
        batch: usize,
    ) -> std::result::Result<CompletionOutput, CompleterError> {
        self.complete_maps(labels, batch)
    }
}

impl Completer for CompletionNets {
    fn cells(&self) -> usize {
        self.cfg.cells
    }

    fn complete_maps(
        &mut self,
        labels: &[u8],
        batch: usize,
    ) -> std::result::Result<CompletionOutput, CompleterError> {
        Ok(self.complete(labels, batch)?)
    }

    fn complete_maps_without_confidence(
        &mut self,
        labels: &[u8],
        batch: usize,
    ) -> std::result::Result<CompletionOutput, CompleterError> {
        Ok(self.complete_without_confidence(labels, batch)?)
    }
}

/// Arg-max over the channel axis of (b, c, h, w) logits or probabilities → (b, h, w) u32.
pub fn argmax_channels(t: &Tensor) -> Result<Tensor> {
    t.argmax_keepdim(1)?.squeeze(1)?.to_dtype(DType::U32)
}

#[cfg(test)]
#[path = "completion_tests.rs"]
mod tests;
