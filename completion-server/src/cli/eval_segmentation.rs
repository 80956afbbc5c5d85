//! `completion-server eval-segmentation`: per-class IoU, mIoU, pixel accuracy and inference
//! time of a trained segmentation network on held-out houses, and a picture.

use std::path::PathBuf;

use clap::Args as ClapArgs;
use sscnav_common::nets::ConvBackend;
use sscnav_common::scene::HouseSize;
use sscnav_common::task::Split;

use crate::segmentation::eval::{SegEvalOptions, evaluate, table};

/// Options of `eval-segmentation`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// The network (`weights.safetensors` of `train-segmentation`).
    #[arg(long)]
    pub weights: PathBuf,
    /// Output directory (eval.json, table.md, frames.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Houses: train, val or test.
    #[arg(long, default_value = "test")]
    pub split: Split,
    /// Houses: default or large.
    #[arg(long, default_value = "default")]
    pub house_size: HouseSize,
    /// Frames scored.
    #[arg(long, default_value_t = 500, value_parser = sscnav_common::values::positive_usize)]
    pub frames: usize,
    /// Seed of the frames.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Frame width.
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// Frame height.
    #[arg(long, default_value_t = 120)]
    pub height: usize,
    /// Kernels: fast or candle.
    #[arg(long, default_value = "fast")]
    pub backend: ConvBackend,
    /// Frames shown in frames.png.
    #[arg(long, default_value_t = 6)]
    pub pictures: usize,
}

/// Evaluate and print the table.
pub fn run(a: Args) -> anyhow::Result<()> {
    let report = evaluate(&SegEvalOptions {
        weights: a.weights,
        split: a.split,
        house_size: a.house_size,
        frames: a.frames,
        seed: a.seed,
        width: a.width,
        height: a.height,
        backend: a.backend,
        out: a.out,
        pictures: a.pictures,
    })?;
    print!("{}", table(&report));
    Ok(())
}
