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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::Sample;

    #[test]
    fn plots_are_written_from_the_samples_and_the_learner_metrics() {
        let root = std::env::temp_dir().join(format!("launch-plots-{}", std::process::id()));
        let dir = RunDir::new(&root);
        dir.create().unwrap();
        let mut lines = String::new();
        for k in 0..30u64 {
            let s = Sample {
                unix_s: 1000.0 + 2.0 * k as f64,
                env_steps: 50 * k,
                steps_per_s: 25.0 + (k % 5) as f64,
                episodes: k,
                success_rate: (k > 0).then_some(0.1 + 0.01 * k as f64),
                updates: 10 * k,
                ..Sample::default()
            };
            lines.push_str(&serde_json::to_string(&s).unwrap());
            lines.push('\n');
        }
        std::fs::write(dir.progress(), lines).unwrap();
        std::fs::create_dir_all(dir.learner_metrics().parent().unwrap()).unwrap();
        let metrics: String = (1..50)
            .map(|u| format!("{{\"updates\":{u},\"loss\":{}}}\n", 1.0 / u as f64))
            .collect();
        std::fs::write(dir.learner_metrics(), metrics).unwrap();
        let files = write_plots(&dir).unwrap();
        assert_eq!(files.len(), 3);
        for f in &files {
            let img = image::open(f).unwrap().to_rgb8();
            assert_eq!(img.dimensions(), (WIDTH, HEIGHT));
            // Something besides background, axes and text: the series' colour.
            let blue = sscnav_common::viz::plot::SERIES_COLORS[0];
            assert!(
                img.pixels().filter(|p| p.0 == blue).count() > 50,
                "{}",
                f.display()
            );
        }
        if std::env::var_os("KEEP_PLOTS").is_none() {
            std::fs::remove_dir_all(&root).unwrap();
        }
    }
}
