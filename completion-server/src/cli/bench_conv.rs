//! `completion-server bench-conv`: one convolution layer, forward and backward, stock
//! candle vs the fast path, in GFLOP/s (to see which layer shapes limit a network).

use std::time::Instant;

use anyhow::Result;
use candle_core::{DType, Device, Tensor, Var};
use sscnav_common::nets::conv2d;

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
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Run `bench-conv`.
pub fn run(a: Args) -> Result<()> {
    let dev = Device::Cpu;
    let p = a.kernel / 2;
    let x = Var::from_tensor(&Tensor::randn(
        0f32,
        1.0,
        (a.batch, a.c_in, a.size, a.size),
        &dev,
    )?)?;
    let w = Var::from_tensor(&Tensor::randn(
        0f32,
        0.1,
        (a.c_out, a.c_in, a.kernel, a.kernel),
        &dev,
    )?)?;
    let ho = (a.size + 2 * p - a.kernel) / a.stride + 1;
    let flop = 2.0 * (a.batch * a.c_out * a.c_in * a.kernel * a.kernel * ho * ho) as f64;
    let backends: &[&str] = if a.candle {
        &["fast", "candle"]
    } else {
        &["fast"]
    };
    println!(
        "| backend | forward ms | GFLOP/s | backward ms | GFLOP/s (dW + dx) |\n|---|---|---|---|---|"
    );
    for &b in backends {
        let (mut f, mut bw) = (Vec::new(), Vec::new());
        for _ in 0..a.iters + 1 {
            let t = Instant::now();
            let y = if b == "fast" {
                conv2d(x.as_tensor(), w.as_tensor(), None, a.stride, p)?
            } else {
                x.as_tensor().conv2d(w.as_tensor(), p, a.stride, 1, 1)?
            };
            f.push(t.elapsed().as_secs_f64());
            let loss = y.sum_all()?;
            let t = Instant::now();
            let g = loss.backward()?;
            g.get(x.as_tensor())
                .map(|t| t.to_dtype(DType::F32))
                .transpose()?;
            bw.push(t.elapsed().as_secs_f64());
        }
        let (f, bw) = (median(f[1..].to_vec()), median(bw[1..].to_vec()));
        println!(
            "| {b} | {:.2} | {:.1} | {:.2} | {:.1} |",
            f * 1e3,
            flop / f / 1e9,
            bw * 1e3,
            2.0 * flop / bw / 1e9
        );
    }
    Ok(())
}
