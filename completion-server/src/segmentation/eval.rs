//! `eval-segmentation`: the trained network on frames of held-out houses — per-class IoU, mean
//! IoU over the classes that occur, IoU of the 7 targets, pixel accuracy — its inference
//! time per frame, and a picture of RGB, depth, prediction and ground truth.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use sscnav_common::labels::{Category, TARGETS};
use sscnav_common::nets::ConvBackend;
use sscnav_common::scene::HouseSize;
use sscnav_common::segmentation::{Confusion, FrameSource};
use sscnav_common::task::Split;
use sscnav_common::viz::{self, panels::Panel};

use super::{load_net, make_frames};

/// Options of an evaluation.
#[derive(Debug, Clone)]
pub struct SegEvalOptions {
    /// The network (`weights.safetensors` of `train-segmentation`).
    pub weights: PathBuf,
    /// Split whose houses are rendered (test by default).
    pub split: Split,
    /// House size.
    pub house_size: HouseSize,
    /// Frames scored.
    pub frames: usize,
    /// Seed of the frames.
    pub seed: u64,
    /// Frame width.
    pub width: usize,
    /// Frame height.
    pub height: usize,
    /// Kernels.
    pub backend: ConvBackend,
    /// Output directory (eval.json, table.md, frames.png).
    pub out: PathBuf,
    /// Frames shown in frames.png.
    pub pictures: usize,
}

/// IoU of one class.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClassScore {
    /// mpcat40 name.
    pub category: String,
    /// Labelled pixels of the class in the frames.
    pub pixels: u64,
    /// Intersection over union.
    pub iou: f64,
    /// Share of the pixels predicted as the class that are the class (0 when none is).
    #[serde(default)]
    pub precision: f64,
    /// Share of the class's pixels predicted as it.
    #[serde(default)]
    pub recall: f64,
}

/// What `eval.json` holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SegEvalReport {
    /// Weights evaluated.
    pub weights: String,
    /// Split of the houses.
    pub split: String,
    /// Frames scored.
    pub frames: usize,
    /// Seed of the frames.
    pub seed: u64,
    /// Frame size.
    pub width: usize,
    /// Frame size.
    pub height: usize,
    /// Mean IoU over the classes that occur.
    pub mean_iou: f64,
    /// Mean IoU over the 7 targets (those that occur).
    pub target_mean_iou: f64,
    /// Fraction of labelled pixels right.
    pub pixel_accuracy: f64,
    /// Every class that occurs, by pixels (descending).
    pub classes: Vec<ClassScore>,
    /// The targets, in the paper's order.
    pub targets: Vec<ClassScore>,
    /// Median inference time per frame (ms, batch 1, this process's threads).
    pub ms_per_frame_median: f64,
    /// Compute threads.
    pub threads: usize,
}

fn score(conf: &Confusion, c: Category) -> Option<ClassScore> {
    let k = c as usize;
    conf.iou(k).map(|iou| ClassScore {
        category: c.name().to_string(),
        pixels: conf.truth_pixels(k),
        iou,
        precision: conf.precision(k).unwrap_or(0.0),
        recall: conf.recall(k).unwrap_or(0.0),
    })
}

/// Markdown table of a report.
pub fn table(r: &SegEvalReport) -> String {
    let mut s = format!(
        "# Segmentation on {} frames of {} houses ({}×{}, seed {})\n\n\
         mIoU **{:.3}** over {} classes that occur, targets' mIoU **{:.3}**, pixel accuracy {:.3}; \
         inference {:.2} ms / frame (median, batch 1, {} thread(s)).\n\n\
         | category | pixels | IoU | precision | recall |\n|---|---:|---:|---:|---:|\n",
        r.frames,
        r.split,
        r.width,
        r.height,
        r.seed,
        r.mean_iou,
        r.classes.len(),
        r.target_mean_iou,
        r.pixel_accuracy,
        r.ms_per_frame_median,
        r.threads
    );
    for c in &r.classes {
        let mark = if TARGETS.iter().any(|t| t.name() == c.category) {
            " (target)"
        } else {
            ""
        };
        s += &format!(
            "| {}{mark} | {} | {:.3} | {:.3} | {:.3} |\n",
            c.category, c.pixels, c.iou, c.precision, c.recall
        );
    }
    s
}

/// Run the evaluation; writes `eval.json`, `table.md` and `frames.png` into `out`.
pub fn evaluate(o: &SegEvalOptions) -> anyhow::Result<SegEvalReport> {
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let (net, _vm) = load_net(&o.weights, o.width, o.height, o.backend)?;
    let src = FrameSource::new(o.split, o.house_size, o.seed, o.width, o.height);
    let mut conf = Confusion::new();
    let mut times = Vec::with_capacity(o.frames);
    let mut rows = Vec::new();
    let bar = indicatif::ProgressBar::new(o.frames as u64);
    const CHUNK: usize = 32;
    for first in (0..o.frames).step_by(CHUNK) {
        let n = CHUNK.min(o.frames - first);
        let frames = make_frames(&src, first as u64, n)?;
        for (k, f) in frames.iter().enumerate() {
            let t = Instant::now();
            let pred = net.predict(&src.camera, &[&f.frame])?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
            let pred = pred.into_iter().next().unwrap_or_default();
            conf.add(&f.labels, &pred).map_err(anyhow::Error::msg)?;
            if first + k < o.pictures {
                rows.push(picture(f, &pred)?);
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    times.sort_by(f64::total_cmp);
    let mut classes: Vec<ClassScore> = Category::ALL
        .iter()
        .filter_map(|&c| score(&conf, c))
        .collect();
    classes.sort_by_key(|c| std::cmp::Reverse(c.pixels));
    let targets: Vec<ClassScore> = TARGETS.iter().filter_map(|&c| score(&conf, c)).collect();
    let mean = |v: &[ClassScore]| v.iter().map(|c| c.iou).sum::<f64>() / v.len().max(1) as f64;
    let report = SegEvalReport {
        weights: sscnav_common::paths::shown(&o.weights),
        split: o.split.name().to_string(),
        frames: o.frames,
        seed: o.seed,
        width: o.width,
        height: o.height,
        mean_iou: conf.mean_iou().unwrap_or(0.0),
        target_mean_iou: mean(&targets),
        pixel_accuracy: conf.pixel_accuracy().unwrap_or(0.0),
        classes,
        targets,
        ms_per_frame_median: times.get(times.len() / 2).copied().unwrap_or(0.0),
        threads: candle_core::utils::get_num_threads(),
    };
    let write = |name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        let p = o.out.join(name);
        sscnav_common::nets::checkpoint::write_atomic(&p, bytes)
            .with_context(|| format!("writing {}", p.display()))
    };
    write(
        "eval.json",
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    write("table.md", table(&report).as_bytes())?;
    if !rows.is_empty() {
        save_column(&rows, &o.out.join("frames.png"))?;
    }
    Ok(report)
}

/// One row: RGB, depth, prediction, ground truth.
fn picture(
    f: &sscnav_common::segmentation::LabeledFrame,
    pred: &[u8],
) -> anyhow::Result<image::RgbImage> {
    let (w, h) = (f.frame.width, f.frame.height);
    let panels = [
        Panel::new("RGB", viz::frame_rgb(&f.frame)?),
        Panel::new("depth", viz::depth_image(&f.frame, 6.0)?),
        Panel::new("prediction", viz::channel_image(w, h, pred)?),
        Panel::new("ground truth", viz::channel_image(w, h, &f.labels)?),
    ];
    Ok(viz::panels::compose_row(&panels, h as u32 * 2, &[]))
}

fn save_column(rows: &[image::RgbImage], path: &Path) -> anyhow::Result<()> {
    let w = rows.iter().map(|r| r.width()).max().unwrap_or(1);
    let h: u32 = rows.iter().map(|r| r.height()).sum();
    let mut img = image::RgbImage::new(w, h.max(1));
    let mut y = 0;
    for r in rows {
        image::imageops::replace(&mut img, r, 0, i64::from(y));
        y += r.height();
    }
    viz::save_png(&img, path)?;
    Ok(())
}
