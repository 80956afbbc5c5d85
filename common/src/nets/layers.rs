//! The layer set the completion, confidence and Q networks are built from, each with a
//! [`ConvBackend`] switch between stock candle ops and the fast custom ops of this module.
//!
//! Both backends create the same variables under the same names (`weight`, `bias`,
//! `running_mean`, `running_var`, as `candle_nn` does), so a checkpoint trained with one
//! loads into the other.

use candle_core::{DType, Module, ModuleT, Result, Tensor, Var};
use candle_nn::{Init, VarBuilder};

use super::sparse_input::{NetInput, SparseCache, sparse_conv2d};
use super::{BnStats, batch_norm, conv2d, max_pool2x2, pool_op, upsample_nearest2x};

/// Which kernels the layers run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConvBackend {
    /// candle 0.11's own ops (slow convolutions; max-pool through reshape + max so its
    /// gradient is right).
    Candle,
    /// The im2col + gemm convolution and fused custom ops of [`crate::nets`].
    #[default]
    Fast,
}

impl std::str::FromStr for ConvBackend {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "candle" => Ok(ConvBackend::Candle),
            "fast" => Ok(ConvBackend::Fast),
            other => Err(format!(
                "unknown conv backend {other:?} (expected candle or fast)"
            )),
        }
    }
}

/// How the batch-norm layers normalise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NormMode {
    /// Training: statistics of the whole batch, running averages updated.
    Batch,
    /// Inference: the running statistics.
    Running,
    /// Each sample by its own per-channel statistics over its spatial positions (what a batch
    /// of one gives in training mode, run for the whole batch at once); running averages
    /// untouched. The Q network's mode (see [`crate::dqn::qnet`]).
    PerSample,
}

impl NormMode {
    /// `Batch` when `train`, `Running` otherwise (candle's `ModuleT` flag).
    pub fn from_train(train: bool) -> Self {
        if train {
            NormMode::Batch
        } else {
            NormMode::Running
        }
    }
}

/// Shape of one convolution layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvConfig {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Square kernel size.
    pub kernel: usize,
    /// Stride (both axes).
    pub stride: usize,
    /// Zero padding (both axes).
    pub padding: usize,
    /// With a per-channel bias.
    pub bias: bool,
}

impl ConvConfig {
    /// A `kernel × kernel` convolution with "same" padding (`kernel / 2`), no bias.
    pub fn same(in_channels: usize, out_channels: usize, kernel: usize, stride: usize) -> Self {
        ConvConfig {
            in_channels,
            out_channels,
            kernel,
            stride,
            padding: kernel / 2,
            bias: false,
        }
    }
}

/// 2-D convolution layer (NCHW).
#[derive(Debug, Clone)]
pub struct Conv {
    weight: Tensor,
    bias: Option<Tensor>,
    cfg: ConvConfig,
    backend: ConvBackend,
    /// What the sparse input path keeps between calls with the same weight.
    sparse_cache: SparseCache,
}

impl Conv {
    /// Variables `weight` (o, c, k, k) (Kaiming-normal init, as `candle_nn::conv2d`) and,
    /// with `cfg.bias`, `bias` (o) (uniform ±1/√fan_in).
    pub fn new(cfg: &ConvConfig, backend: ConvBackend, vb: VarBuilder) -> Result<Self> {
        let shape = (cfg.out_channels, cfg.in_channels, cfg.kernel, cfg.kernel);
        let weight = vb.get_with_hints(shape, "weight", candle_nn::init::DEFAULT_KAIMING_NORMAL)?;
        let bias = if cfg.bias {
            let bound = 1.0 / ((cfg.in_channels * cfg.kernel * cfg.kernel) as f64).sqrt();
            Some(vb.get_with_hints(
                cfg.out_channels,
                "bias",
                Init::Uniform {
                    lo: -bound,
                    up: bound,
                },
            )?)
        } else {
            None
        };
        Ok(Conv {
            weight,
            bias,
            cfg: *cfg,
            backend,
            sparse_cache: SparseCache::default(),
        })
    }

    /// The layer's shape.
    pub fn config(&self) -> &ConvConfig {
        &self.cfg
    }

    /// The weight (o, c, k, k).
    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// The bias (o), if the layer has one.
    pub fn bias(&self) -> Option<&Tensor> {
        self.bias.as_ref()
    }

    /// The layer on a network input: a structured input takes the exact sparse path
    /// ([`conv_input`]) on the fast backend; the stock backend convolves its dense expansion.
    pub fn forward_input(&self, x: &NetInput) -> Result<Tensor> {
        match (x, self.backend) {
            (NetInput::Dense(t), _) => self.forward(t),
            (_, ConvBackend::Candle) => self.forward(&x.to_dense()?),
            (_, ConvBackend::Fast) => conv_input(
                x,
                &self.weight,
                self.bias.as_ref(),
                self.cfg.stride,
                self.cfg.padding,
                Some(&self.sparse_cache),
            ),
        }
    }
}

/// Fast convolution of a network input with `w` (o, c, k, k) (+ `bias`): the dense
/// convolution for a dense input; for a structured one the sparse op
/// ([`sparse_conv2d`]) plus the ordinary convolution of its dense block with the matching
/// slice of the weight. Gradients reach the weight and bias (a structured input needs none).
/// `cache`: the layer's [`SparseCache`], if it keeps one.
pub fn conv_input(
    x: &NetInput,
    w: &Tensor,
    bias: Option<&Tensor>,
    stride: usize,
    padding: usize,
    cache: Option<&SparseCache>,
) -> Result<Tensor> {
    match x {
        NetInput::Dense(t) => conv2d(t, w, bias, stride, padding),
        NetInput::Structured { sparse, dense } => {
            let mut y = sparse_conv2d(sparse, w, stride, padding, cache)?;
            if let Some((start, d)) = dense {
                let wd = w.narrow(1, *start, d.dim(1)?)?.contiguous()?;
                y = (y + conv2d(d, &wd, None, stride, padding)?)?;
            }
            match bias {
                Some(b) => y.broadcast_add(&b.reshape((1, (), 1, 1))?),
                None => Ok(y),
            }
        }
    }
}

impl Module for Conv {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match self.backend {
            ConvBackend::Fast => conv2d(
                x,
                &self.weight,
                self.bias.as_ref(),
                self.cfg.stride,
                self.cfg.padding,
            ),
            ConvBackend::Candle => {
                let y = x.conv2d(&self.weight, self.cfg.padding, self.cfg.stride, 1, 1)?;
                match &self.bias {
                    Some(b) => y.broadcast_add(&b.reshape((1, (), 1, 1))?),
                    None => Ok(y),
                }
            }
        }
    }
}

/// Spatial batch normalisation with running statistics (momentum 0.1, eps 1e-5, as
/// PyTorch), optionally fused with the ReLU after it.
#[derive(Debug, Clone)]
pub struct BatchNorm {
    weight: Tensor,
    bias: Tensor,
    running_mean: Var,
    running_var: Var,
    backend: ConvBackend,
}

/// Batch-norm epsilon.
const BN_EPS: f64 = 1e-5;
/// Batch-norm running-average momentum.
const BN_MOMENTUM: f64 = 0.1;

impl BatchNorm {
    /// Variables `weight` (1), `bias` (0), `running_mean` (0), `running_var` (1), each (c).
    pub fn new(channels: usize, backend: ConvBackend, vb: VarBuilder) -> Result<Self> {
        let weight = vb.get_with_hints(channels, "weight", Init::Const(1.0))?;
        let bias = vb.get_with_hints(channels, "bias", Init::Const(0.0))?;
        let running_mean =
            Var::from_tensor(&vb.get_with_hints(channels, "running_mean", Init::Const(0.0))?)?;
        let running_var =
            Var::from_tensor(&vb.get_with_hints(channels, "running_var", Init::Const(1.0))?)?;
        Ok(BatchNorm {
            weight,
            bias,
            running_mean,
            running_var,
            backend,
        })
    }

    /// Normalise `x` (b, c, h, w): batch statistics (and a running-average update) when
    /// `train`, running statistics otherwise; then ReLU when `relu`.
    pub fn forward_t(&self, x: &Tensor, train: bool, relu: bool) -> Result<Tensor> {
        self.forward_mode(x, NormMode::from_train(train), relu)
    }

    /// Normalise `x` (b, c, h, w) as `mode` says; then ReLU when `relu`.
    pub fn forward_mode(&self, x: &Tensor, mode: NormMode, relu: bool) -> Result<Tensor> {
        if mode == NormMode::PerSample {
            return self.forward_per_sample(x, relu);
        }
        let train = mode == NormMode::Batch;
        match self.backend {
            ConvBackend::Candle => {
                let bn = candle_nn::BatchNorm::new(
                    self.weight.dim(0)?,
                    self.running_mean.as_tensor().clone(),
                    self.running_var.as_tensor().clone(),
                    self.weight.clone(),
                    self.bias.clone(),
                    BN_EPS,
                )?;
                let y = bn.forward_t(x, train)?;
                if relu { y.relu() } else { Ok(y) }
            }
            ConvBackend::Fast => {
                let fixed = if train {
                    None
                } else {
                    let f = |v: &Var| -> Result<Vec<f64>> {
                        v.as_tensor().to_dtype(DType::F64)?.to_vec1()
                    };
                    Some(BnStats {
                        mean: f(&self.running_mean)?,
                        var: f(&self.running_var)?,
                        count: 0,
                    })
                };
                let (y, st) = batch_norm(x, &self.weight, &self.bias, fixed, BN_EPS, relu)?;
                if train {
                    self.update_running(&st)?;
                }
                Ok(y)
            }
        }
    }

    /// Per-sample statistics: the batch seen as one sample of `b · c` channels, with the
    /// per-channel weight and bias repeated for each sample (their gradients sum over the
    /// batch through the repeat).
    fn forward_per_sample(&self, x: &Tensor, relu: bool) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        match self.backend {
            ConvBackend::Fast => {
                let xs = x.reshape((1, b * c, h, w))?;
                let g = self.weight.repeat(b)?;
                let beta = self.bias.repeat(b)?;
                let (y, _) = batch_norm(&xs, &g, &beta, None, BN_EPS, relu)?;
                y.reshape((b, c, h, w))
            }
            ConvBackend::Candle => {
                let mean = x.mean_keepdim(3)?.mean_keepdim(2)?;
                let d = x.broadcast_sub(&mean)?;
                let var = d.sqr()?.mean_keepdim(3)?.mean_keepdim(2)?;
                let y = d.broadcast_div(&(var + BN_EPS)?.sqrt()?)?;
                let y = y
                    .broadcast_mul(&self.weight.reshape((1, c, 1, 1))?)?
                    .broadcast_add(&self.bias.reshape((1, c, 1, 1))?)?;
                if relu { y.relu() } else { Ok(y) }
            }
        }
    }

    fn update_running(&self, st: &BnStats) -> Result<()> {
        let n = st.count as f64;
        let unbias = if n > 1.0 { n / (n - 1.0) } else { 1.0 };
        let dt = self.running_mean.dtype();
        let dev = self.running_mean.device();
        let mean = Tensor::new(st.mean.as_slice(), dev)?.to_dtype(dt)?;
        let var = (Tensor::new(st.var.as_slice(), dev)? * unbias)?.to_dtype(dt)?;
        let m = BN_MOMENTUM;
        self.running_mean
            .set(&((self.running_mean.as_tensor() * (1.0 - m))? + (mean * m)?)?)?;
        self.running_var
            .set(&((self.running_var.as_tensor() * (1.0 - m))? + (var * m)?)?)?;
        Ok(())
    }
}

/// `relu(a + b)` on either backend.
pub fn add_relu(a: &Tensor, b: &Tensor, backend: ConvBackend) -> Result<Tensor> {
    match backend {
        ConvBackend::Fast => pool_op::add_relu(a, b),
        ConvBackend::Candle => (a + b)?.relu(),
    }
}

/// 2×2 max-pool, stride 2, on either backend (both with a correct gradient).
pub fn max_pool(x: &Tensor, backend: ConvBackend) -> Result<Tensor> {
    match backend {
        ConvBackend::Fast => max_pool2x2(x),
        ConvBackend::Candle => {
            let (b, c, h, w) = x.dims4()?;
            x.narrow(2, 0, h / 2 * 2)?
                .narrow(3, 0, w / 2 * 2)?
                .reshape((b, c, h / 2, 2, w / 2, 2))?
                .max(5)?
                .max(3)
        }
    }
}

/// Nearest-neighbour ×2 up-sampling on either backend (stock: reshape + broadcast).
pub fn upsample2x(x: &Tensor, backend: ConvBackend) -> Result<Tensor> {
    match backend {
        ConvBackend::Fast => upsample_nearest2x(x),
        ConvBackend::Candle => {
            let (b, c, h, w) = x.dims4()?;
            x.reshape((b, c, h, 1, w, 1))?
                .broadcast_as((b, c, h, 2, w, 2))?
                .reshape((b, c, 2 * h, 2 * w))
        }
    }
}

/// Convolution + batch norm + ReLU.
#[derive(Debug, Clone)]
pub struct ConvBnRelu {
    conv: Conv,
    bn: BatchNorm,
}

impl ConvBnRelu {
    /// Variables under `conv.*` and `bn.*`.
    pub fn new(cfg: &ConvConfig, backend: ConvBackend, vb: VarBuilder) -> Result<Self> {
        Ok(ConvBnRelu {
            conv: Conv::new(cfg, backend, vb.pp("conv"))?,
            bn: BatchNorm::new(cfg.out_channels, backend, vb.pp("bn"))?,
        })
    }
}

impl ConvBnRelu {
    /// Convolution, then batch norm in `mode` with the ReLU.
    pub fn forward_mode(&self, x: &Tensor, mode: NormMode) -> Result<Tensor> {
        self.bn.forward_mode(&self.conv.forward(x)?, mode, true)
    }

    /// [`Self::forward_mode`] on a network input ([`Conv::forward_input`]).
    pub fn forward_input_mode(&self, x: &NetInput, mode: NormMode) -> Result<Tensor> {
        self.bn
            .forward_mode(&self.conv.forward_input(x)?, mode, true)
    }
}

impl ModuleT for ConvBnRelu {
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.forward_mode(x, NormMode::from_train(train))
    }
}

/// ResNet basic block: 3×3 conv (stride `s`) + BN + ReLU, 3×3 conv + BN, plus the input
/// (through a 1×1 stride-`s` conv + BN when the shape changes), then ReLU.
#[derive(Debug, Clone)]
pub struct ResBlock {
    conv1: ConvBnRelu,
    conv2: Conv,
    bn2: BatchNorm,
    shortcut: Option<(Conv, BatchNorm)>,
    backend: ConvBackend,
}

impl ResBlock {
    /// Variables under `conv1.*`, `conv2`, `bn2`, and `down.conv`, `down.bn` for a shortcut.
    pub fn new(
        in_c: usize,
        out_c: usize,
        stride: usize,
        backend: ConvBackend,
        vb: VarBuilder,
    ) -> Result<Self> {
        let conv1 = ConvBnRelu::new(
            &ConvConfig::same(in_c, out_c, 3, stride),
            backend,
            vb.pp("conv1"),
        )?;
        let conv2 = Conv::new(
            &ConvConfig::same(out_c, out_c, 3, 1),
            backend,
            vb.pp("conv2"),
        )?;
        let bn2 = BatchNorm::new(out_c, backend, vb.pp("bn2"))?;
        let shortcut = if stride != 1 || in_c != out_c {
            let d = vb.pp("down");
            Some((
                Conv::new(
                    &ConvConfig::same(in_c, out_c, 1, stride),
                    backend,
                    d.pp("conv"),
                )?,
                BatchNorm::new(out_c, backend, d.pp("bn"))?,
            ))
        } else {
            None
        };
        Ok(ResBlock {
            conv1,
            conv2,
            bn2,
            shortcut,
            backend,
        })
    }
}

impl ResBlock {
    /// The block with its batch norms in `mode`.
    pub fn forward_mode(&self, x: &Tensor, mode: NormMode) -> Result<Tensor> {
        let y = self.conv1.forward_mode(x, mode)?;
        let y = self
            .bn2
            .forward_mode(&self.conv2.forward(&y)?, mode, false)?;
        let skip = match &self.shortcut {
            Some((c, bn)) => bn.forward_mode(&c.forward(x)?, mode, false)?,
            None => x.clone(),
        };
        add_relu(&y, &skip, self.backend)
    }
}

impl ModuleT for ResBlock {
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.forward_mode(x, NormMode::from_train(train))
    }
}

/// U-Net decoder step: nearest ×2 up-sampling, concatenation with the skip connection
/// (channels `[up, skip]`), 3×3 conv + BN + ReLU.
#[derive(Debug, Clone)]
pub struct UpBlock {
    conv: ConvBnRelu,
    backend: ConvBackend,
    phase_cache: super::upconv::PhaseCache,
}

impl UpBlock {
    /// `in_c` channels from below, `skip_c` from the skip connection; variables `conv.*`.
    pub fn new(
        in_c: usize,
        skip_c: usize,
        out_c: usize,
        backend: ConvBackend,
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(UpBlock {
            conv: ConvBnRelu::new(
                &ConvConfig::same(in_c + skip_c, out_c, 3, 1),
                backend,
                vb.pp("conv"),
            )?,
            backend,
            phase_cache: super::upconv::PhaseCache::default(),
        })
    }

    /// Up-sample `x`, join `skip` (twice `x`'s size), convolve.
    ///
    /// The fast backend never builds the concatenation: a convolution of `[up, skip]` is
    /// the sum of the convolutions of `up` and `skip` with the matching halves of the
    /// weight, and the half whose input needs no gradient (the network input at the last
    /// up block) then computes none. Nor does it build the up-sampled image: the up half is
    /// four 2×2 convolutions of `x` itself ([`super::upconv`]).
    pub fn forward_t(&self, x: &Tensor, skip: &Tensor, train: bool) -> Result<Tensor> {
        self.forward_mode(x, skip, NormMode::from_train(train))
    }

    /// [`UpBlock::forward_t`] with the batch norm in `mode`.
    pub fn forward_mode(&self, x: &Tensor, skip: &Tensor, mode: NormMode) -> Result<Tensor> {
        self.forward_input_mode(x, &NetInput::Dense(skip.clone()), mode)
    }

    /// [`Self::forward_mode`] with a network input as the skip connection (the last up block
    /// reads the network's input): a structured one takes the exact sparse path.
    pub fn forward_input_mode(
        &self,
        x: &Tensor,
        skip: &NetInput,
        mode: NormMode,
    ) -> Result<Tensor> {
        match self.backend {
            ConvBackend::Candle => {
                let up = upsample2x(x, self.backend)?;
                let skip = skip.to_dense()?;
                self.conv
                    .forward_mode(&Tensor::cat(&[&up, &skip], 1)?, mode)
            }
            ConvBackend::Fast => {
                let conv = &self.conv.conv;
                let (cu, cs) = (x.dim(1)?, skip.dims4()?.1);
                let w = &conv.weight;
                if w.dim(1)? != cu + cs {
                    candle_core::bail!(
                        "UpBlock: weight has {} input channels, up + skip give {cu} + {cs}",
                        w.dim(1)?
                    );
                }
                let (s, p) = (conv.cfg.stride, conv.cfg.padding);
                let wu = w.narrow(1, 0, cu)?.contiguous()?;
                let ws = w.narrow(1, cu, cs)?.contiguous()?;
                // The up-sampled half without the up-sampled image ([`super::upconv`]).
                let up = if (conv.cfg.kernel, s, p) == (3, 1, 1) && x.dtype() == DType::F32 {
                    super::upconv::upsample_conv3x3_cached(
                        x,
                        &wu,
                        conv.bias.as_ref(),
                        Some(&self.phase_cache),
                    )?
                } else {
                    conv2d(&upsample2x(x, self.backend)?, &wu, conv.bias.as_ref(), s, p)?
                };
                let y = (up + conv_input(skip, &ws, None, s, p, Some(&conv.sparse_cache))?)?;
                self.conv.bn.forward_mode(&y, mode, true)
            }
        }
    }
}
