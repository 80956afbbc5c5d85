//! `completion-server train-completion` and `train-confidence`: the two training stages
//! (see [`crate::training`]).

use std::path::PathBuf;

use clap::Args as ClapArgs;
use sscnav_common::nets::{ConvBackend, Preset};

use crate::training::{Stage, TrainOptions, train};

/// Options shared by both training stages.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Training dataset directory (`actor datagen --split train`).
    #[arg(long)]
    pub data: PathBuf,
    /// Held-out dataset for the validation curve (`actor datagen --split val`).
    #[arg(long)]
    pub val: Option<PathBuf>,
    /// Run directory (checkpoint, metrics.jsonl, curve.png, weights.safetensors); an existing
    /// checkpoint there is resumed.
    #[arg(long)]
    pub out: PathBuf,
    /// Starting weights: for train-confidence, the trained completion pair
    /// (train-completion's weights.safetensors).
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Network and map preset: default or paper.
    #[arg(long, default_value = "default")]
    pub preset: Preset,
    /// Kernels: fast or candle.
    #[arg(long, default_value = "fast")]
    pub backend: ConvBackend,
    /// Optimiser steps.
    #[arg(long, default_value_t = 3000)]
    pub steps: u64,
    /// Maps per step.
    #[arg(long, default_value_t = 32, value_parser = sscnav_common::values::positive_usize)]
    pub batch: usize,
    /// Peak learning rate (warm-up, then cosine decay).
    #[arg(long, default_value_t = 2e-3, value_parser = sscnav_common::values::positive_f64)]
    pub lr: f64,
    /// Seed of initialisation and batch sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Steps between validation passes.
    #[arg(long, default_value_t = 100)]
    pub eval_every: u64,
    /// Steps between checkpoints.
    #[arg(long, default_value_t = 100)]
    pub checkpoint_every: u64,
    /// Validation maps per pass.
    #[arg(long, default_value_t = 256)]
    pub val_samples: usize,
    /// Stop after this many steps (checkpoint written); the same command continues.
    #[arg(long)]
    pub stop_after: Option<u64>,
    /// Weight the completion loss per class by inverse square-root frequency.
    #[arg(long)]
    pub class_weights: bool,
    /// What a new confidence network reads beside the completion input: the completion's
    /// full softmax (the paper) or its top 4 classes a cell (`top4`: every input channel
    /// sparse, so it runs on the exact sparse input layers). Saved in the weights' metadata.
    #[arg(long, default_value = "softmax")]
    pub confidence_input: sscnav_common::completion::ConfidenceInput,
}

/// Run one stage.
pub fn run(stage: Stage, a: Args) -> anyhow::Result<()> {
    let opts = TrainOptions {
        stage,
        data: a.data,
        val: a.val,
        out: a.out,
        init: a.init,
        preset: a.preset,
        backend: a.backend,
        steps: a.steps,
        batch: a.batch,
        lr: a.lr,
        seed: a.seed,
        eval_every: a.eval_every,
        checkpoint_every: a.checkpoint_every,
        val_samples: a.val_samples,
        stop_after: a.stop_after,
        class_weights: a.class_weights,
        confidence_input: a.confidence_input,
    };
    let path = train(&opts)?;
    println!("{}", path.display());
    Ok(())
}
