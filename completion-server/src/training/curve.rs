//! `curve.png` of a training run: train and validation loss (and quality) against steps,
//! redrawn from `metrics.jsonl` after every validation pass.

use std::path::Path;

use anyhow::Context;
use sscnav_common::viz::plot::{PALETTE, Series, line_chart};

use super::MetricsLine;

/// Read `metrics.jsonl` and write the learning curves to `png`.
pub fn plot_metrics(metrics: &Path, png: &Path, stage: &str) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(metrics)
        .with_context(|| format!("reading {}", metrics.display()))?;
    let lines: Vec<MetricsLine> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let series = |split: &str, f: fn(&MetricsLine) -> f64, color| Series {
        name: split.to_string(),
        points: lines
            .iter()
            .filter(|m| m.split == split)
            .map(|m| (m.step as f64, f(m)))
            .collect(),
        color,
    };
    let quality = if stage == "completion" {
        "masked-cell accuracy"
    } else {
        "mean |confidence - correct|"
    };
    let loss = line_chart(
        &[
            series("train", |m| m.loss, PALETTE[0]),
            series("val", |m| m.loss, PALETTE[1]),
        ],
        &format!("{stage}: loss"),
        "step",
        520,
        300,
    );
    let q = line_chart(
        &[
            series("train", |m| m.quality, PALETTE[0]),
            series("val", |m| m.quality, PALETTE[1]),
        ],
        &format!("{stage}: {quality}"),
        "step",
        520,
        300,
    );
    let mut img = image::RgbImage::new(1040, 300);
    image::imageops::replace(&mut img, &loss, 0, 0);
    image::imageops::replace(&mut img, &q, 520, 0);
    sscnav_common::viz::save_png(&img, png)?;
    Ok(())
}
