//! Training of the RGB-D segmentation network ([`sscnav_common::segmentation`]) on frames of
//! the training houses, and its evaluation on held-out houses ([`eval`]).
//!
//! The run directory follows the completion's conventions: `checkpoint.safetensors`
//! (network, Adam moments, step; written atomically every `checkpoint_every` steps and at the
//! end), `metrics.jsonl` (train lines: mean loss and pixel accuracy of the interval; val lines:
//! loss, pixel accuracy and mean IoU on the fixed validation frames), `curve.png` and
//! `weights.safetensors` (the network alone, what `eval-segmentation` and the actors load).
//! Running the same command again resumes from the checkpoint. Frames are a function of
//! (seed, index) ([`FrameSource`]): step `s` trains on training frames `s·batch ..
//! (s+1)·batch`, so a resumed run sees what the uninterrupted run would have seen; the
//! validation frames are frames `0..val_frames` of the validation houses (seed + 1).
//!
//! Loss: per-pixel cross-entropy over the labelled pixels, optionally weighted per class by
//! inverse square-root frequency (counted on the first training frames) so that small objects
//! count.

pub mod eval;
#[cfg(test)]
mod tests;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use sscnav_common::nets::ConvBackend;
use sscnav_common::nets::adam::{Adam, AdamConfig};
use sscnav_common::nets::ce_op::{IGNORE_INDEX, pixel_cross_entropy_weighted};
use sscnav_common::nets::checkpoint;
use sscnav_common::nets::layers::NormMode;
use sscnav_common::scene::HouseSize;
use sscnav_common::segmentation::{
    Confusion, FrameSource, IGNORE_LABEL, LabeledFrame, SEG_CLASSES, SegConfig, SegNet, encode,
    net::argmax_classes,
};
use sscnav_common::task::Split;

use crate::training::{lr_at, truncate_metrics};

/// Training frames the class frequencies are counted on.
const WEIGHT_FRAMES: u64 = 256;

/// `format` metadata of a training checkpoint.
pub const TRAIN_FORMAT: &str = "sscnav-segmentation-train-v1";

/// Options of one training run.
#[derive(Debug, Clone)]
pub struct SegTrainOptions {
    /// Run directory.
    pub out: PathBuf,
    /// Frame width (the agent camera's).
    pub width: usize,
    /// Frame height.
    pub height: usize,
    /// Houses the frames come from.
    pub house_size: HouseSize,
    /// Kernels.
    pub backend: ConvBackend,
    /// Total optimiser steps.
    pub steps: u64,
    /// Frames per step.
    pub batch: usize,
    /// Peak learning rate (linear warm-up, cosine decay to 5 %).
    pub lr: f64,
    /// Seed of frames and initialisation.
    pub seed: u64,
    /// Steps between validation passes.
    pub eval_every: u64,
    /// Steps between checkpoints.
    pub checkpoint_every: u64,
    /// Validation frames per pass.
    pub val_frames: usize,
    /// Stop (with a checkpoint) after this many steps of this invocation.
    pub stop_after: Option<u64>,
    /// Weight the loss per class by inverse square-root frequency.
    pub class_weights: bool,
    /// Exponent `p` of the class weights `w_c ∝ (f_c + 1e-4)^(-p)` (0.5: inverse square
    /// root; smaller weighs rare classes less, trading their recall for precision).
    pub class_weight_power: f64,
}

impl SegTrainOptions {
    fn net_config(&self) -> SegConfig {
        SegConfig::new(self.width, self.height, self.backend)
    }

    fn train_frames(&self) -> FrameSource {
        FrameSource::new(
            Split::Train,
            self.house_size,
            self.seed,
            self.width,
            self.height,
        )
    }

    fn meta(&self, step: u64) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("format".into(), TRAIN_FORMAT.into()),
            ("width".into(), self.width.to_string()),
            ("height".into(), self.height.to_string()),
            ("house_size".into(), format!("{:?}", self.house_size)),
            ("seed".into(), self.seed.to_string()),
            ("batch".into(), self.batch.to_string()),
            ("steps".into(), self.steps.to_string()),
            ("step".into(), step.to_string()),
            ("class_weights".into(), self.class_weights.to_string()),
            (
                "class_weight_power".into(),
                self.class_weight_power.to_string(),
            ),
        ])
    }
}

/// Frames of a source, `count` from `first` ([`FrameSource::frames`]).
pub fn make_frames(
    src: &FrameSource,
    first: u64,
    count: usize,
) -> anyhow::Result<Vec<LabeledFrame>> {
    src.frames(first, count)
        .with_context(|| format!("rendering frames {first}..{}", first + count as u64))
}

/// Class weights `w_c ∝ (f_c + 1e-4)^(-power)` from the labelled pixels of `frames`,
/// normalised so that the frequency-weighted mean is 1, capped at 50.
pub fn class_weights(frames: &[LabeledFrame], power: f64) -> Vec<f64> {
    let mut counts = vec![0u64; SEG_CLASSES];
    for f in frames {
        for &l in &f.labels {
            if usize::from(l) < SEG_CLASSES {
                counts[usize::from(l)] += 1;
            }
        }
    }
    let total = counts.iter().sum::<u64>().max(1) as f64;
    let freq: Vec<f64> = counts.iter().map(|&c| c as f64 / total).collect();
    let raw: Vec<f64> = freq.iter().map(|&f| (f + 1e-4).powf(-power)).collect();
    let mean = freq
        .iter()
        .zip(&raw)
        .map(|(f, r)| f * r)
        .sum::<f64>()
        .max(1e-12);
    raw.iter().map(|r| (r / mean).min(50.0)).collect()
}

/// Target tensor (b, h, w) u32 of frames' labels, unlabelled pixels ignored by the loss.
pub fn targets(frames: &[&LabeledFrame], width: usize, height: usize) -> anyhow::Result<Tensor> {
    let t: Vec<u32> = frames
        .iter()
        .flat_map(|f| {
            f.labels.iter().map(|&l| {
                if l == IGNORE_LABEL {
                    IGNORE_INDEX
                } else {
                    u32::from(l)
                }
            })
        })
        .collect();
    Ok(Tensor::from_vec(
        t,
        (frames.len(), height, width),
        &Device::Cpu,
    )?)
}

/// Loss and arg-max labels of a batch.
fn batch_loss(
    net: &SegNet,
    src: &FrameSource,
    frames: &[&LabeledFrame],
    mode: NormMode,
    weights: Option<&[f64]>,
) -> anyhow::Result<(Tensor, Vec<Vec<u8>>)> {
    let cfg = net.config();
    let imgs: Vec<_> = frames.iter().map(|f| &f.frame).collect();
    let x = encode(cfg, &src.camera, &imgs)?;
    let logits = net.logits(&x, mode)?;
    let loss =
        pixel_cross_entropy_weighted(&logits, &targets(frames, cfg.width, cfg.height)?, weights)?;
    let pred = argmax_classes(&logits.detach())?;
    Ok((loss, pred))
}

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SegMetricsLine {
    /// Optimiser steps done.
    pub step: u64,
    /// `"train"` (mean over the interval) or `"val"`.
    pub split: String,
    /// Cross-entropy.
    pub loss: f64,
    /// Fraction of labelled pixels right.
    pub pixel_accuracy: f64,
    /// Mean IoU over the classes that occur (val lines only).
    pub mean_iou: Option<f64>,
    /// Learning rate at this step.
    pub lr: f64,
    /// Seconds since this process started.
    pub wall_s: f64,
}

/// Loss, pixel accuracy and mean IoU of the network on `frames` (inference mode).
pub fn validate(
    net: &SegNet,
    src: &FrameSource,
    frames: &[LabeledFrame],
    batch: usize,
) -> anyhow::Result<(f64, Confusion)> {
    let (mut loss, mut n) = (0.0, 0usize);
    let mut conf = Confusion::new();
    for chunk in frames.chunks(batch.max(1)) {
        let refs: Vec<&LabeledFrame> = chunk.iter().collect();
        let (l, pred) = sscnav_common::threads::on_compute_pool(|| {
            batch_loss(net, src, &refs, NormMode::Running, None)
        })?;
        let labelled: usize = chunk
            .iter()
            .map(|f| f.labels.iter().filter(|&&l| l != IGNORE_LABEL).count())
            .sum();
        loss += f64::from(l.to_scalar::<f32>()?) * labelled as f64;
        n += labelled;
        for (f, p) in chunk.iter().zip(&pred) {
            conf.add(&f.labels, p).map_err(anyhow::Error::msg)?;
        }
    }
    Ok((loss / n.max(1) as f64, conf))
}

fn plot(metrics: &Path, png: &Path) -> anyhow::Result<()> {
    use sscnav_common::viz::plot::LinePlot;
    let text = std::fs::read_to_string(metrics)?;
    let lines: Vec<SegMetricsLine> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let pts = |split: &str, f: fn(&SegMetricsLine) -> Option<f64>| -> Vec<(f64, f64)> {
        lines
            .iter()
            .filter(|m| m.split == split)
            .filter_map(|m| f(m).map(|v| (m.step as f64, v)))
            .collect()
    };
    let loss = LinePlot::new("segmentation: loss", "step", "cross-entropy")
        .with_series("train", pts("train", |m| Some(m.loss)))
        .with_series("val", pts("val", |m| Some(m.loss)))
        .render(520, 300);
    let q = LinePlot::new("segmentation: quality", "step", "fraction")
        .with_series("train pixel acc.", pts("train", |m| Some(m.pixel_accuracy)))
        .with_series("val pixel acc.", pts("val", |m| Some(m.pixel_accuracy)))
        .with_series("val mIoU", pts("val", |m| m.mean_iou))
        .render(520, 300);
    let mut img = image::RgbImage::new(1040, 300);
    image::imageops::replace(&mut img, &loss, 0, 0);
    image::imageops::replace(&mut img, &q, 520, 0);
    sscnav_common::viz::save_png(&img, png)?;
    Ok(())
}

/// Train; returns the path of `weights.safetensors` (or of the checkpoint when stopped early).
pub fn train(opts: &SegTrainOptions) -> anyhow::Result<PathBuf> {
    if opts.batch == 0 || opts.steps == 0 || opts.eval_every == 0 || opts.checkpoint_every == 0 {
        bail!("--batch, --steps, --eval-every and --checkpoint-every must be at least 1");
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let ckpt_path = opts.out.join("checkpoint.safetensors");
    let metrics_path = opts.out.join("metrics.jsonl");
    let weights_path = opts.out.join("weights.safetensors");
    let cfg = opts.net_config();
    let (net, varmap) = SegNet::init_seeded(&cfg, opts.seed)?;
    let adam_cfg = AdamConfig {
        lr: opts.lr,
        weight_decay: 1e-4,
        ..Default::default()
    };
    let prefix = format!("{}.", sscnav_common::segmentation::net::VAR_PREFIX);
    let mut adam = Adam::new(&varmap, &prefix, adam_cfg)?;
    let src = opts.train_frames();
    let weights = if opts.class_weights {
        let frames = make_frames(&src, u64::MAX / 2, WEIGHT_FRAMES as usize)?;
        let w = class_weights(&frames, opts.class_weight_power);
        tracing::info!(
            "class weights: {}",
            w.iter()
                .map(|v| format!("{v:.2}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
        Some(w)
    } else {
        None
    };
    let mut start = 0u64;
    if ckpt_path.exists() {
        let ck = checkpoint::read(&ckpt_path)?;
        for (k, v) in opts.meta(0) {
            if k != "step" && k != "steps" {
                ck.expect_meta(&ckpt_path, &k, &v)?;
            }
        }
        checkpoint::load_into(&varmap, &ck, &ckpt_path, &prefix)?;
        adam.load_state(&ck, &ckpt_path)?;
        start = ck
            .metadata
            .get("step")
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        truncate_metrics(&metrics_path, start)?;
        tracing::info!("resuming segmentation training from step {start}");
    }
    let val_src = FrameSource::new(
        Split::Val,
        opts.house_size,
        opts.seed.wrapping_add(1),
        opts.width,
        opts.height,
    );
    let val_frames = make_frames(&val_src, 0, opts.val_frames)?;
    let save = |adam: &Adam, step: u64| -> anyhow::Result<()> {
        let mut tensors = checkpoint::varmap_tensors(&varmap);
        let (st, mut m) = adam.state();
        tensors.extend(st);
        m.extend(opts.meta(step));
        checkpoint::save(&ckpt_path, &tensors, &m)?;
        Ok(())
    };
    let mut metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .with_context(|| format!("opening {}", metrics_path.display()))?;
    let t0 = Instant::now();
    let bar = indicatif::ProgressBar::new(opts.steps);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} {msg} (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_prefix("segmentation");
    bar.set_position(start);
    let (mut acc_loss, mut acc_right, mut acc_px, mut acc_n) = (0.0f64, 0u64, 0u64, 0usize);
    let end = opts
        .stop_after
        .map_or(opts.steps, |n| (start + n).min(opts.steps));
    for step in start..end {
        let lr = lr_at(opts.lr, step, opts.steps);
        adam.cfg.lr = lr;
        let frames = make_frames(&src, step * opts.batch as u64, opts.batch)?;
        let refs: Vec<&LabeledFrame> = frames.iter().collect();
        let (loss, pred) = sscnav_common::threads::on_compute_pool(|| -> anyhow::Result<_> {
            let (loss, pred) = batch_loss(&net, &src, &refs, NormMode::Batch, weights.as_deref())?;
            adam.backward_step(&loss)?;
            Ok((loss, pred))
        })?;
        let lv = f64::from(loss.to_scalar::<f32>()?);
        if !lv.is_finite() {
            bail!("loss became {lv} at step {step}; lower --lr");
        }
        for (f, p) in frames.iter().zip(&pred) {
            for (&t, &q) in f.labels.iter().zip(p) {
                if t != IGNORE_LABEL {
                    acc_px += 1;
                    acc_right += u64::from(t == q);
                }
            }
        }
        acc_loss += lv;
        acc_n += 1;
        let done = step + 1;
        bar.set_position(done);
        if done.is_multiple_of(opts.eval_every) || done == opts.steps {
            let train_line = SegMetricsLine {
                step: done,
                split: "train".into(),
                loss: acc_loss / acc_n.max(1) as f64,
                pixel_accuracy: acc_right as f64 / acc_px.max(1) as f64,
                mean_iou: None,
                lr,
                wall_s: t0.elapsed().as_secs_f64(),
            };
            writeln!(metrics, "{}", serde_json::to_string(&train_line)?)?;
            (acc_loss, acc_right, acc_px, acc_n) = (0.0, 0, 0, 0);
            if !val_frames.is_empty() {
                let (vloss, conf) = validate(&net, &val_src, &val_frames, opts.batch)?;
                let line = SegMetricsLine {
                    split: "val".into(),
                    loss: vloss,
                    pixel_accuracy: conf.pixel_accuracy().unwrap_or(0.0),
                    mean_iou: conf.mean_iou(),
                    ..train_line.clone()
                };
                writeln!(metrics, "{}", serde_json::to_string(&line)?)?;
                bar.set_message(format!(
                    "loss {:.3} val mIoU {:.3}",
                    train_line.loss,
                    line.mean_iou.unwrap_or(0.0)
                ));
                tracing::info!(
                    "step {done}: val loss {vloss:.4}, pixel accuracy {:.4}, mIoU {:.4}",
                    line.pixel_accuracy,
                    line.mean_iou.unwrap_or(0.0)
                );
            }
            metrics.flush()?;
            plot(&metrics_path, &opts.out.join("curve.png"))?;
        }
        if done.is_multiple_of(opts.checkpoint_every) || done == opts.steps || done == end {
            save(&adam, done)?;
        }
    }
    bar.finish();
    if end < opts.steps {
        tracing::info!(
            "stopped at step {end} of {}; run the same command to continue",
            opts.steps
        );
        return Ok(ckpt_path);
    }
    let extra = BTreeMap::from([
        ("steps".to_string(), opts.steps.to_string()),
        ("seed".to_string(), opts.seed.to_string()),
        ("house_size".to_string(), format!("{:?}", opts.house_size)),
    ]);
    net.save(&varmap, &weights_path, &extra)?;
    tracing::info!("wrote {}", weights_path.display());
    Ok(weights_path)
}

/// Loads `weights.safetensors` of a training run (or any saved network) for frames of
/// `width × height`.
pub fn load_net(
    path: &Path,
    width: usize,
    height: usize,
    backend: ConvBackend,
) -> anyhow::Result<(SegNet, VarMap)> {
    SegNet::load(&SegConfig::new(width, height, backend), path)
        .with_context(|| format!("loading the segmentation network {}", path.display()))
}
