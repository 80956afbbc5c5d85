//! `completion-server tune-prior`: choose the logit adjustment τ of a trained completion on
//! training houses and write the adjusted weights (see [`crate::prior`]).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args as ClapArgs;
use sscnav_common::nets::Preset;

use crate::prior::{TuneOptions, markdown, tune};

/// Options of `tune-prior`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Trained completion + confidence weights (not yet adjusted).
    #[arg(long)]
    pub weights: PathBuf,
    /// A dataset of the training split (`actor datagen --split train`): τ is never chosen on
    /// held-out houses.
    #[arg(long)]
    pub data: PathBuf,
    /// Network preset of the weights.
    #[arg(long, default_value = "default")]
    pub preset: Preset,
    /// Samples used, spread evenly over the dataset (each with its 4 inputs).
    #[arg(long, default_value_t = 500)]
    pub samples: usize,
    /// Candidate values of τ, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0,0.25,0.5,0.75,1")]
    pub taus: Vec<f64>,
    /// Maps per inference batch.
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    /// Directory for tune.md / tune.json, and (with --write) adjusted.safetensors.
    #[arg(long)]
    pub out: PathBuf,
    /// Write the weights adjusted with the best τ (refined per class, with
    /// --per-class-rounds) to OUT/adjusted.safetensors.
    #[arg(long)]
    pub write: bool,
    /// After the τ sweep, refine the adjustment class by class by coordinate ascent on the
    /// class-mean IoU, in this many rounds of halving step (0.5, 0.25, …); 0: τ only.
    #[arg(long, default_value_t = 0)]
    pub per_class_rounds: usize,
    /// Refinement memory: keep every N-th loss cell (41 f32 each) of the tuning maps.
    #[arg(long, default_value_t = 2)]
    pub cell_stride: usize,
}

/// Run `tune-prior`.
pub fn run(a: Args) -> anyhow::Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let report = tune(&TuneOptions {
        weights: a.weights.clone(),
        data: a.data.clone(),
        preset: a.preset,
        samples: a.samples,
        taus: a.taus.clone(),
        batch: a.batch,
        out: a.write.then(|| a.out.join("adjusted.safetensors")),
        per_class_rounds: a.per_class_rounds,
        cell_stride: a.cell_stride,
    })?;
    let md = format!(
        "## Logit adjustment on training houses\n\nweights `{}`, data `{}`, {} samples × 4 inputs\n\n{}",
        sscnav_common::paths::shown(&a.weights),
        sscnav_common::paths::shown(&a.data),
        a.samples,
        markdown(&report)
    );
    sscnav_common::nets::checkpoint::write_atomic(&a.out.join("tune.md"), md.as_bytes())?;
    sscnav_common::nets::checkpoint::write_atomic(
        &a.out.join("tune.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    println!("{md}");
    Ok(())
}
