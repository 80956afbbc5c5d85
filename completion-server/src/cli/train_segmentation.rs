//! `completion-server train-segmentation`: the RGB-D segmentation network on frames of the
//! training houses (see [`crate::segmentation`]; resumable).

use std::path::PathBuf;

use clap::Args as ClapArgs;
use sscnav_common::nets::ConvBackend;
use sscnav_common::scene::HouseSize;

use crate::segmentation::{SegTrainOptions, train};

/// Options of `train-segmentation`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Run directory (checkpoint, metrics.jsonl, curve.png, weights.safetensors); an existing
    /// checkpoint there is resumed.
    #[arg(long)]
    pub out: PathBuf,
    /// Frame width (the agent camera's).
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// Frame height.
    #[arg(long, default_value_t = 120)]
    pub height: usize,
    /// Houses: default or large.
    #[arg(long, default_value = "default")]
    pub house_size: HouseSize,
    /// Kernels: fast or candle.
    #[arg(long, default_value = "fast")]
    pub backend: ConvBackend,
    /// Optimiser steps.
    #[arg(long, default_value_t = 6000)]
    pub steps: u64,
    /// Frames per step.
    #[arg(long, default_value_t = 8, value_parser = sscnav_common::values::positive_usize)]
    pub batch: usize,
    /// Peak learning rate (warm-up, then cosine decay).
    #[arg(long, default_value_t = 2e-3, value_parser = sscnav_common::values::positive_f64)]
    pub lr: f64,
    /// Seed of initialisation and frames.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Steps between validation passes.
    #[arg(long, default_value_t = 250)]
    pub eval_every: u64,
    /// Steps between checkpoints.
    #[arg(long, default_value_t = 100)]
    pub checkpoint_every: u64,
    /// Validation frames (of the validation houses) per pass.
    #[arg(long, default_value_t = 128, value_parser = sscnav_common::values::positive_usize)]
    pub val_frames: usize,
    /// Stop after this many steps (checkpoint written); the same command continues.
    #[arg(long)]
    pub stop_after: Option<u64>,
    /// Weight the loss per class by inverse frequency to the power --class-weight-power.
    #[arg(long)]
    pub class_weights: bool,
    /// Exponent of the class weights (0.5: inverse square root).
    #[arg(long, default_value_t = 0.5, value_parser = sscnav_common::values::non_negative_f64)]
    pub class_weight_power: f64,
}

/// Train.
pub fn run(a: Args) -> anyhow::Result<()> {
    let path = train(&SegTrainOptions {
        out: a.out,
        width: a.width,
        height: a.height,
        house_size: a.house_size,
        backend: a.backend,
        steps: a.steps,
        batch: a.batch,
        lr: a.lr,
        seed: a.seed,
        eval_every: a.eval_every,
        checkpoint_every: a.checkpoint_every,
        val_frames: a.val_frames,
        stop_after: a.stop_after,
        class_weights: a.class_weights,
        class_weight_power: a.class_weight_power,
    })?;
    println!("{}", path.display());
    Ok(())
}
