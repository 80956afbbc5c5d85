//! The reference networks: a ResNet-style U-Net at full input resolution, as the
//! completion ("completion": 42 → 41 channels) and Q ("Q": completion + confidence + goal
//! → 1 channel) networks use it.
//!
//! ```text
//! x (c_in, H) ─ 7×7/2 conv+BN+ReLU ─ s1 (w0, H/2) ─ max-pool 2×2 ─ res(w0) ─ d1 (H/4)
//!   ─ res/2 (w1) ─ d2 (H/8) ─ res/2 (w2) ─ d3 (H/16) ─ res/2 (w3) ─ d4 (H/32)
//! d4 ─ up+[d3] (w2) ─ up+[d2] (w1) ─ up+[d1] (w0) ─ up+[s1] (w0) ─ up+[x] (w0) ─ 1×1 conv+bias
//! ```

use candle_core::{Module, ModuleT, Result, Tensor};
use candle_nn::VarBuilder;

use super::layers::{
    Conv, ConvBackend, ConvBnRelu, ConvConfig, NormMode, ResBlock, UpBlock, max_pool,
};
use super::sparse_input::NetInput;

/// Network width presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Sized for a 2-core CPU: widths [16, 32, 64, 64].
    #[default]
    Default,
    /// Closer to the paper's networks: widths [32, 64, 128, 128] (1.15 M parameters).
    Paper,
}

impl Preset {
    /// Map cells per side of a run with this preset: 64 (default), 128 (paper).
    pub fn map_cells(self) -> usize {
        match self {
            Preset::Default => 64,
            Preset::Paper => 128,
        }
    }

    /// Encoder widths of the four residual stages.
    pub fn widths(self) -> [usize; 4] {
        match self {
            Preset::Default => [16, 32, 64, 64],
            Preset::Paper => [32, 64, 128, 128],
        }
    }
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "default" => Ok(Preset::Default),
            "paper" => Ok(Preset::Paper),
            other => Err(format!(
                "unknown preset {other:?} (expected default or paper)"
            )),
        }
    }
}

/// Input channels of the completion network: 41 map channels + 1 extra (observed mask).
pub const COMPLETION_IN_CHANNELS: usize = 42;
/// Output channels of the completion network: one logit per map channel.
pub const COMPLETION_OUT_CHANNELS: usize = crate::labels::NUM_CHANNELS;
/// Input channels of the Q network beyond the paper's: each cell's agent-frame right and
/// forward offsets and its distance from the agent (3), and the target's own completion
/// channel (1) (see [`crate::dqn::state`]).
pub const Q_EXTRA_CHANNELS: usize = 4;
/// Input channels of the Q network: completion softmax (41) + confidence (1) + goal one-hot
/// tiled (41) + agent geometry (3) + target map (1) = 87 (see [`crate::dqn::state`]).
pub const Q_IN_CHANNELS: usize = 2 * crate::labels::NUM_CHANNELS + 1 + Q_EXTRA_CHANNELS;

/// Configuration of a [`ResUNet`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ResUNetConfig {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels (per pixel, at the input resolution).
    pub out_channels: usize,
    /// Encoder widths of the four residual stages.
    pub widths: [usize; 4],
    /// Kernels to run on.
    pub backend: ConvBackend,
}

impl ResUNetConfig {
    /// The completion network: 42 → 41 channels.
    pub fn completion(preset: Preset, backend: ConvBackend) -> Self {
        ResUNetConfig {
            in_channels: COMPLETION_IN_CHANNELS,
            out_channels: COMPLETION_OUT_CHANNELS,
            widths: preset.widths(),
            backend,
        }
    }

    /// The Q network: [`Q_IN_CHANNELS`] → 1 channel (Q value of each pixel action).
    pub fn q(preset: Preset, backend: ConvBackend) -> Self {
        ResUNetConfig {
            in_channels: Q_IN_CHANNELS,
            out_channels: 1,
            widths: preset.widths(),
            backend,
        }
    }

    /// Input sizes must be multiples of this (five halvings).
    pub const SIZE_MULTIPLE: usize = 32;
}

/// ResNet-style U-Net; see the module docs for the layer plan.
#[derive(Debug, Clone)]
pub struct ResUNet {
    stem: ConvBnRelu,
    down: [ResBlock; 4],
    up: [UpBlock; 5],
    head: Conv,
    cfg: ResUNetConfig,
}

impl ResUNet {
    /// Variables `stem.*`, `down{0..3}.*`, `up{0..4}.*`, `head.*`.
    pub fn new(cfg: &ResUNetConfig, vb: VarBuilder) -> Result<Self> {
        let [w0, w1, w2, w3] = cfg.widths;
        let (b, c) = (cfg.backend, cfg.in_channels);
        if c == 0 || cfg.out_channels == 0 || cfg.widths.contains(&0) {
            candle_core::bail!("ResUNetConfig: channel counts must be positive, got {cfg:?}");
        }
        let stem = ConvBnRelu::new(&ConvConfig::same(c, w0, 7, 2), b, vb.pp("stem"))?;
        let down = [
            ResBlock::new(w0, w0, 1, b, vb.pp("down0"))?,
            ResBlock::new(w0, w1, 2, b, vb.pp("down1"))?,
            ResBlock::new(w1, w2, 2, b, vb.pp("down2"))?,
            ResBlock::new(w2, w3, 2, b, vb.pp("down3"))?,
        ];
        let up = [
            UpBlock::new(w3, w2, w2, b, vb.pp("up0"))?,
            UpBlock::new(w2, w1, w1, b, vb.pp("up1"))?,
            UpBlock::new(w1, w0, w0, b, vb.pp("up2"))?,
            UpBlock::new(w0, w0, w0, b, vb.pp("up3"))?,
            UpBlock::new(w0, c, w0, b, vb.pp("up4"))?,
        ];
        let head_cfg = ConvConfig {
            in_channels: w0,
            out_channels: cfg.out_channels,
            kernel: 1,
            stride: 1,
            padding: 0,
            bias: true,
        };
        let head = Conv::new(&head_cfg, b, vb.pp("head"))?;
        Ok(ResUNet {
            stem,
            down,
            up,
            head,
            cfg: *cfg,
        })
    }

    /// The configuration it was built with.
    pub fn config(&self) -> &ResUNetConfig {
        &self.cfg
    }
}

impl ModuleT for ResUNet {
    /// `x` (b, in_channels, H, W), H and W multiples of 32 → (b, out_channels, H, W).
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.forward_mode(x, NormMode::from_train(train))
    }
}

impl ResUNet {
    /// [`ModuleT::forward_t`] with every batch norm in `mode`.
    pub fn forward_mode(&self, x: &Tensor, mode: NormMode) -> Result<Tensor> {
        self.forward_input(&NetInput::Dense(x.clone()), mode)
    }

    /// [`Self::forward_mode`] on a network input: a structured one ([`NetInput::Structured`])
    /// runs the two layers that read the input (stem and the last up block) on the exact
    /// sparse path, the same function as on its dense expansion.
    pub fn forward_input(&self, x: &NetInput, mode: NormMode) -> Result<Tensor> {
        let (_, c, h, w) = x.dims4()?;
        let m = ResUNetConfig::SIZE_MULTIPLE;
        if c != self.cfg.in_channels || h % m != 0 || w % m != 0 || h == 0 || w == 0 {
            candle_core::bail!(
                "ResUNet: input must be (b, {}, H, W) with H, W positive multiples of {m}, got {:?}",
                self.cfg.in_channels,
                x.dims4()?
            );
        }
        let s1 = self.stem.forward_input_mode(x, mode)?;
        let d1 = self.down[0].forward_mode(&max_pool(&s1, self.cfg.backend)?, mode)?;
        let d2 = self.down[1].forward_mode(&d1, mode)?;
        let d3 = self.down[2].forward_mode(&d2, mode)?;
        let d4 = self.down[3].forward_mode(&d3, mode)?;
        let u = self.up[0].forward_mode(&d4, &d3, mode)?;
        let u = self.up[1].forward_mode(&u, &d2, mode)?;
        let u = self.up[2].forward_mode(&u, &d1, mode)?;
        let u = self.up[3].forward_mode(&u, &s1, mode)?;
        let u = self.up[4].forward_input_mode(&u, x, mode)?;
        self.head.forward(&u)
    }
}

impl ResUNet {
    /// Inference: [`ModuleT::forward_t`] with running batch-norm statistics.
    ///
    /// (`ResUNet` implements `ModuleT`, not `Module`: candle's blanket
    /// `impl<M: Module> ModuleT for M` would otherwise ignore the training flag.)
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_t(x, false)
    }
}
