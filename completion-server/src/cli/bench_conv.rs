//! `completion-server bench-conv`: one convolution layer, forward and backward, stock
//! candle vs the fast path (and, with `--im2col`, the fast path's im2col + gemm kernels where it
//! takes the direct convolution), in GFLOP/s (to see which layer shapes limit a network).

use std::time::Instant;

use anyhow::Result;
use candle_core::{DType, Device, Tensor, Var};
use sscnav_common::nets::conv2d;
use sscnav_common::nets::direct_conv::without_direct;

/// Options of `bench-conv`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Batch size.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Input channels.
    #[arg(long, default_value_t = 32)]
    pub c_in: usize,
    /// Output channels.
    #[arg(long, default_value_t = 32)]
    pub c_out: usize,
    /// Input height = width.
    #[arg(long, default_value_t = 64)]
    pub size: usize,
    /// Kernel size.
    #[arg(long, default_value_t = 3)]
    pub kernel: usize,
    /// Stride.
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    /// Timed iterations (median reported).
    #[arg(long, default_value_t = 5)]
    pub iters: usize,
    /// Also time stock candle.
    #[arg(long)]
    pub candle: bool,
    /// Also time the fast path's im2col + gemm kernels where it would take the direct
    /// convolution (layers with fewer than 32 output channels).
    #[arg(long)]
    pub im2col: bool,
    /// Time the weight gradient only (an input that needs no gradient, like a network's
    /// first layer).
    #[arg(long)]
    pub no_input_grad: bool,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Run `bench-conv`.
pub fn run(a: Args) -> Result<()> {
    let dev = Device::Cpu;
    let p = a.kernel / 2;
    let x = Tensor::randn(0f32, 1.0, (a.batch, a.c_in, a.size, a.size), &dev)?;
    let xv = Var::from_tensor(&x)?;
    let x = if a.no_input_grad {
        x
    } else {
        xv.as_tensor().clone()
    };
    let w = Var::from_tensor(&Tensor::randn(
        0f32,
        0.1,
        (a.c_out, a.c_in, a.kernel, a.kernel),
        &dev,
    )?)?;
    let ho = (a.size + 2 * p - a.kernel) / a.stride + 1;
    let flop = 2.0 * (a.batch * a.c_out * a.c_in * a.kernel * a.kernel * ho * ho) as f64;
    let mut backends = vec!["fast"];
    if a.im2col {
        backends.push("im2col");
    }
    if a.candle {
        backends.push("candle");
    }
    let grads = if a.no_input_grad { "dW" } else { "dW + dx" };
    let bw_flop = if a.no_input_grad { flop } else { 2.0 * flop };
    println!(
        "| backend | forward ms | GFLOP/s | backward ms | GFLOP/s ({grads}) |\n|---|---|---|---|---|"
    );
    for &b in &backends {
        let (mut f, mut bw) = (Vec::new(), Vec::new());
        for _ in 0..a.iters + 1 {
            let step = || -> Result<(f64, f64)> {
                let t = Instant::now();
                let y = if b == "candle" {
                    x.conv2d(w.as_tensor(), p, a.stride, 1, 1)?
                } else {
                    conv2d(&x, w.as_tensor(), None, a.stride, p)?
                };
                let tf = t.elapsed().as_secs_f64();
                let loss = y.sum_all()?;
                let t = Instant::now();
                let g = loss.backward()?;
                g.get(w.as_tensor())
                    .map(|t| t.to_dtype(DType::F32))
                    .transpose()?;
                Ok((tf, t.elapsed().as_secs_f64()))
            };
            let (tf, tb) = if b == "im2col" {
                without_direct(step)?
            } else {
                step()?
            };
            f.push(tf);
            bw.push(tb);
        }
        let (f, bw) = (median(f[1..].to_vec()), median(bw[1..].to_vec()));
        println!(
            "| {b} | {:.2} | {:.1} | {:.2} | {:.1} |",
            f * 1e3,
            flop / f / 1e9,
            bw * 1e3,
            bw_flop / bw / 1e9
        );
    }
    Ok(())
}
