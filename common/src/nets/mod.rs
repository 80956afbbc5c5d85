//! Convolutional networks on candle, with a fast CPU path.
//!
//! candle 0.11's own CPU convolution kernels reach ~10 GFLOP/s and its input gradient is a
//! direct-loop transposed convolution; this module adds custom ops (im2col/col2im + gemm
//! convolution, and for f32 layers with fewer than 32 output channels a direct SIMD
//! convolution without a column matrix ([`direct_conv`]); 2×2 max-pool with a correct
//! gradient, nearest ×2 up-sampling, fused batch norm (+ ReLU), fused add + ReLU) with their
//! own backward, so models stay ordinary candle modules and autograd keeps working. f32 and
//! f64, CPU only.
//!
//! Threads: the ops use candle's thread count (`RAYON_NUM_THREADS`, read once; see
//! [`crate::threads::set_compute_threads`]) on the global rayon pool: with at least as many
//! gemm chunks as threads the chunks run in parallel with single-threaded gemms, otherwise
//! each gemm gets `gemm::Parallelism::Rayon(threads)`; never more threads than that count.
//! Each thread keeps its largest column matrix as a scratch buffer between calls. Callers with
//! more than one thread run a whole forward / backward on a pool worker
//! ([`crate::threads::on_compute_pool`]), so the parallel loops inside don't hand every piece
//! of work from an outside thread to the pool and back.
//!
//! | module | what is inside |
//! |---|---|
//! | [`conv_op`] | conv2d forward / input-gradient / weight-gradient custom ops |
//! | [`direct_conv`] | direct f32 convolution (no column matrix) for layers with few output channels |
//! | [`layers`] | conv, batch norm, residual block, up block with a [`ConvBackend`] switch |
//! | [`unet`] | the reference ResNet U-Net (completion and Q networks), width presets |
//! | [`loss`] | per-pixel cross-entropy, Q value of a pixel action |
//! | [`ce_op`] | fused per-pixel cross-entropy custom op (forward + backward) |
//! | [`init`] | seeded (deterministic) re-initialisation of a VarMap's convolutions |
//! | [`adam`] | Adam / AdamW with checkpointable moments |
//! | [`checkpoint`] | atomic safetensors checkpoints with metadata, shape-checked loading |
//! | [`im2col`] | convolution geometry, im2col and col2im |
//! | [`norm_op`] | fused batch norm (+ ReLU) custom op |
//! | [`sparse_input`] | exact input layers over sparse / constant / shared inputs ([`NetInput`]) |
//! | [`upconv`] | nearest ×2 up-sampling + 3×3 convolution as four 2×2 phase convolutions |
//! | [`pool_op`] | 2×2 max-pool, nearest ×2 up-sampling, ReLU, add + ReLU custom ops |

pub mod adam;
pub mod ce_op;
pub mod checkpoint;
pub mod conv_op;
pub mod direct_conv;
mod gemm;
pub mod im2col;
pub mod init;
pub mod layers;
pub mod loss;
pub mod norm_op;
pub mod pool_op;
pub mod sparse_input;
pub mod unet;
pub mod upconv;

#[cfg(test)]
mod layer_tests;
#[cfg(test)]
mod op_tests;
#[cfg(test)]
mod sparse_tests;

pub use conv_op::conv2d;
pub use im2col::ConvGeom;
pub use layers::{
    BatchNorm, Conv, ConvBackend, ConvBnRelu, ConvConfig, NormMode, ResBlock, UpBlock,
};
pub use norm_op::{BnStats, batch_norm};
pub use pool_op::{add_relu, max_pool2x2, relu, upsample_nearest2x};
pub use sparse_input::{InputPath, NetInput, SparseCache, SparseInput, sparse_conv2d};
pub use unet::{Preset, ResUNet, ResUNetConfig};
