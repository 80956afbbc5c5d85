//! `completion-server eval`: IoU of the completion vs nearest-neighbour fill and no
//! completion, ECE / AUROC of the confidence vs binary confidence, and the Fig. 4 picture
//! (see [`crate::evaluation`]).

use std::path::PathBuf;

use clap::Args as ClapArgs;
use sscnav_common::nets::Preset;

use crate::evaluation::{EvalOptions, evaluate};

/// Options of `eval`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Completion + confidence weights (train-confidence's weights.safetensors).
    #[arg(long)]
    pub weights: PathBuf,
    /// Held-out dataset (`actor datagen --split val` or `--split test`).
    #[arg(long)]
    pub data: PathBuf,
    /// Output directory: eval.md, eval.json, fig4.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Network preset of the weights.
    #[arg(long, default_value = "default")]
    pub preset: Preset,
    /// Samples evaluated (each with its 4 inputs), the dataset's first ones; default every
    /// sample. More than the dataset holds is an error.
    #[arg(long)]
    pub samples: Option<usize>,
    /// Maps per inference batch.
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    /// Rows of the Fig. 4 picture.
    #[arg(long, default_value_t = 5)]
    pub figure_samples: usize,
}

/// Run `eval`.
pub fn run(a: Args) -> anyhow::Result<()> {
    evaluate(&EvalOptions {
        weights: a.weights,
        data: a.data,
        out: a.out,
        preset: a.preset,
        samples: a.samples,
        batch: a.batch,
        figure_samples: a.figure_samples,
    })?;
    Ok(())
}
