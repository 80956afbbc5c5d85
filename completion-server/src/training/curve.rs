//! `curve.png` of a training run: train and validation loss (and quality) against steps,
//! redrawn from `metrics.jsonl` after every validation pass.

use std::path::Path;

use anyhow::Context;
use sscnav_common::viz::plot::LinePlot;

use super::MetricsLine;

/// Read `metrics.jsonl` and write the learning curves to `png`.
pub fn plot_metrics(metrics: &Path, png: &Path, stage: &str) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(metrics)
        .with_context(|| format!("reading {}", metrics.display()))?;
    let lines: Vec<MetricsLine> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let points = |split: &str, f: fn(&MetricsLine) -> f64| -> Vec<(f64, f64)> {
        lines
            .iter()
            .filter(|m| m.split == split)
            .map(|m| (m.step as f64, f(m)))
            .collect()
    };
    let quality = if stage == "completion" {
        "masked-cell accuracy"
    } else {
        "mean |confidence - correct|"
    };
    let loss = LinePlot::new(&format!("{stage}: loss"), "step", "loss")
        .with_series("train", points("train", |m| m.loss))
        .with_series("val", points("val", |m| m.loss))
        .render(520, 300);
    let q = LinePlot::new(&format!("{stage}: {quality}"), "step", quality)
        .with_series("train", points("train", |m| m.quality))
        .with_series("val", points("val", |m| m.quality))
        .render(520, 300);
    let mut img = image::RgbImage::new(1040, 300);
    image::imageops::replace(&mut img, &loss, 0, 0);
    image::imageops::replace(&mut img, &q, 520, 0);
    sscnav_common::viz::save_png(&img, png)?;
    Ok(())
}
