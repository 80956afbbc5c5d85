//! The run's curves as PNG files in `plots/`: env steps/s over time, the moving success
//! rate over episodes, and the learner's loss over updates (from its `metrics.jsonl`, else
//! from launch's samples).

use std::path::PathBuf;

use sscnav_common::viz::plot::LinePlot;
use sscnav_common::viz::save_png;

use crate::progress::{JsonlTail, num, read_samples};
use crate::rundir::RunDir;

/// Width of the written plots.
pub const WIDTH: u32 = 640;
/// Height of the written plots.
pub const HEIGHT: u32 = 360;

/// Write `steps_per_s.png`, `success_rate.png` and `loss.png` into `dir/plots/`; returns
/// the files written.
pub fn write_plots(dir: &RunDir) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir.plots_dir())?;
    let samples = read_samples(&dir.progress());
    // progress.jsonl accumulates over launches: plot against wall-clock minutes since the
    // first sample, so resumed launches continue the curve.
    let t0 = samples.first().map(|s| s.unix_s).unwrap_or(0.0);
    let steps: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.steps_per_s > 0.0 || s.env_steps > 0)
        .map(|s| ((s.unix_s - t0) / 60.0, s.steps_per_s))
        .collect();
    let success: Vec<(f64, f64)> = samples
        .iter()
        .filter_map(|s| Some((s.episodes as f64, s.success_rate?)))
        .collect();
    let mut loss: Vec<(f64, f64)> = JsonlTail::new(dir.learner_metrics())
        .read_new()
        .iter()
        .filter_map(|m| Some((num(m, &["updates", "update", "step"])?, num(m, &["loss"])?)))
        .collect();
    if loss.is_empty() {
        loss = samples
            .iter()
            .filter_map(|s| Some((s.updates as f64, s.loss?)))
            .collect();
    }
    let plots = [
        (
            "steps_per_s.png",
            LinePlot::new("ENV STEPS/S (ALL ACTORS)", "minutes", "steps/s")
                .with_series("steps/s", steps),
        ),
        (
            "success_rate.png",
            LinePlot::new(
                "SUCCESS RATE (LAST 100 EPISODES)",
                "episodes",
                "success rate",
            )
            .with_series("training (epsilon-greedy)", success),
        ),
        (
            "loss.png",
            LinePlot::new("LEARNER LOSS", "updates", "loss").with_series("loss", loss),
        ),
    ];
    let mut written = Vec::new();
    for (file, plot) in plots {
        let path = dir.plots_dir().join(file);
        save_png(&plot.render(WIDTH, HEIGHT), &path)?;
        written.push(path);
    }
    Ok(written)
}
