//! `actor datagen …`: scene-completion training data (paper III-A "Training"): random
//! exploration of a split's houses, ground-truth maps from all views and 4 partial inputs
//! per sample, written as verified shards plus `manifest.json` (docs/dataset-format.md).
//!
//! ```text
//! actor datagen --out data/completion/train --samples 52300 --shard-size 500 --split train --seed 0
//! actor datagen --out data/completion/val --samples 1000 --shard-size 500 --split val --seed 1
//! ```
//!
//! Rerunning the same command resumes: verified shards are kept, missing or bad ones are
//! regenerated with identical bytes.

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use sscnav_common::dataset::{DatagenConfig, SegWeights, Segmentation, ShardEvent, write_dataset};
use sscnav_common::task::Split;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `actor datagen`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output directory (shards and manifest.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Total samples (one ground-truth map and 4 inputs each).
    #[arg(long, default_value_t = 52_300)]
    pub samples: usize,
    /// Samples per shard.
    #[arg(long, default_value_t = 500)]
    pub shard_size: usize,
    /// Split whose houses are explored: train, val or test.
    #[arg(long, default_value = "train")]
    pub split: Split,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// House size preset: `default`, or `large` (Matterport3D-scale; its own splits).
    #[arg(long, default_value = "default")]
    pub house_size: sscnav_common::scene::HouseSize,
    /// Map preset: default (64×64) or paper (128×128).
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// Camera width in pixels.
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// Camera height in pixels.
    #[arg(long, default_value_t = 120)]
    pub height: usize,
    /// Per-pixel labels of the input maps: `gt` (ground truth) or `estimated` (the
    /// segmentation network of --segmentation-weights); the completion's target map always
    /// has true labels.
    #[arg(long, default_value = "gt")]
    pub segmentation: Segmentation,
    /// `estimated`: the segmentation network (`completion-server train-segmentation`'s
    /// weights.safetensors).
    #[arg(long, default_value = "weights/segmentation-default.safetensors")]
    pub segmentation_weights: PathBuf,
    /// Forward moves per exploration episode.
    #[arg(long, default_value_t = 40)]
    pub steps_per_episode: usize,
    /// Samples taken along each episode.
    #[arg(long, default_value_t = 8)]
    pub samples_per_episode: usize,
}

/// Run `actor datagen`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = DatagenConfig::new(&args.preset, args.samples, args.shard_size)?;
    cfg.camera_width = args.width;
    cfg.camera_height = args.height;
    cfg.split = args.split.name().to_string();
    cfg.house_size = args.house_size;
    cfg.seed = args.seed;
    cfg.segmentation = args.segmentation;
    if args.segmentation == Segmentation::Estimated {
        cfg.segmentation_weights = Some(SegWeights::of(&args.segmentation_weights)?);
    }
    cfg.steps_per_episode = args.steps_per_episode;
    cfg.samples_per_episode = args.samples_per_episode;
    cfg.validate()?;
    let bar = ProgressBar::new(cfg.samples as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} samples ({per_sec}, eta {eta}) {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    let (mut kept, mut written, mut made) = (0usize, 0usize, 0usize);
    let manifest = write_dataset(&args.out, &cfg, &mut |e| match e {
        ShardEvent::Kept { samples, .. } => {
            kept += 1;
            bar.inc(samples as u64);
        }
        ShardEvent::Written {
            shard,
            samples,
            replaced,
        } => {
            written += 1;
            made += samples;
            if replaced {
                bar.println(format!("shard {shard}: bad file replaced"));
            }
            bar.inc(samples as u64);
        }
    })
    .with_context(|| format!("writing the dataset in {}", args.out.display()))?;
    bar.finish();
    let secs = start.elapsed().as_secs_f64();
    println!(
        "{}: {} samples in {} shards ({kept} kept, {written} written); {made} samples generated in {secs:.1} s ({:.2} samples/s)",
        args.out.display(),
        manifest.total_samples,
        manifest.shards.len(),
        made as f64 / secs.max(1e-9),
    );
    Ok(())
}
