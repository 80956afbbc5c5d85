//! Convolutional networks on candle, with a fast CPU path.
//!
//! candle 0.11's own CPU convolution kernels reach ~10 GFLOP/s and its input gradient is a
//! direct-loop transposed convolution; this module adds custom ops (im2col/col2im + gemm
//! convolution, 2×2 max-pool, nearest ×2 up-sampling, fused batch norm, fused add + ReLU,
//! per-pixel cross-entropy) with their own backward, so models stay ordinary candle modules
//! and autograd keeps working.
//!
//! | module | what is inside |
//! |---|---|
//! | [`conv_op`] | conv2d forward / input-gradient / weight-gradient custom ops |
//! | [`layers`] | conv, batch norm, residual block, up block with a [`ConvBackend`] switch |
//! | [`unet`] | the reference ResNet U-Net (completion and Q networks), width presets |
//! | [`loss`] | per-pixel cross-entropy, Q value of a pixel action |
//! | [`im2col`] | convolution geometry, im2col and col2im |
//! | [`norm_op`] | fused batch norm (+ ReLU) custom op |
//! | [`pool_op`] | 2×2 max-pool, nearest ×2 up-sampling, ReLU, add + ReLU custom ops |

pub mod conv_op;
mod gemm;
pub mod im2col;
pub mod layers;
pub mod loss;
pub mod norm_op;
pub mod pool_op;
pub mod unet;

#[cfg(test)]
mod layer_tests;
#[cfg(test)]
mod op_tests;

pub use conv_op::conv2d;
pub use im2col::ConvGeom;
pub use layers::{BatchNorm, Conv, ConvBackend, ConvBnRelu, ConvConfig, ResBlock, UpBlock};
pub use norm_op::{BnStats, batch_norm};
pub use pool_op::{add_relu, max_pool2x2, relu, upsample_nearest2x};
pub use unet::{Preset, ResUNet, ResUNetConfig};
