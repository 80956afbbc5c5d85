//! Training of the completion network (stage 1) and of the confidence network with the
//! completion frozen (stage 2), as the paper's III-A:
//! - completion: per-pixel cross-entropy on cells unobserved in the input and observed in
//!   the ground truth;
//! - confidence: target 1 where the completion's arg-max is the true class, MSE on the same
//!   cells.
//!
//! A run directory holds `checkpoint.safetensors` (weights, Adam moments, step; written
//! atomically every `checkpoint_every` steps and at the end), `metrics.jsonl`, `curve.png`
//! and `weights.safetensors` (the completion + confidence pair, the file the server loads).
//! Running the same command again resumes from the checkpoint; batches are a function of
//! (seed, step), so a resumed run draws what the uninterrupted run would have drawn.

pub mod batch;
pub mod curve;
#[cfg(test)]
mod tests;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use sscnav_common::completion::{CompletionConfig, CompletionNets};
use sscnav_common::dataset::Dataset;
use sscnav_common::mapping::MapConfig;
use sscnav_common::nets::adam::{Adam, AdamConfig};
use sscnav_common::nets::checkpoint;
use sscnav_common::nets::loss::pixel_cross_entropy;
use sscnav_common::nets::{ConvBackend, Preset};

use batch::{Batch, load_batch, step_pairs, validation_pairs};

/// Which network a run trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// The completion network.
    Completion,
    /// The confidence network (completion frozen).
    Confidence,
}

impl Stage {
    fn name(self) -> &'static str {
        match self {
            Stage::Completion => "completion",
            Stage::Confidence => "confidence",
        }
    }

    fn var_prefix(self) -> &'static str {
        match self {
            Stage::Completion => "completion.",
            Stage::Confidence => "confidence.",
        }
    }
}

/// Options of one training run.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// Network being trained.
    pub stage: Stage,
    /// Training dataset directory (`actor datagen`).
    pub data: PathBuf,
    /// Held-out dataset for the validation curve.
    pub val: Option<PathBuf>,
    /// Run directory.
    pub out: PathBuf,
    /// Starting weights (required for the confidence stage: the trained completion pair).
    pub init: Option<PathBuf>,
    /// Network widths and map size.
    pub preset: Preset,
    /// Kernels.
    pub backend: ConvBackend,
    /// Total optimiser steps.
    pub steps: u64,
    /// Maps per step.
    pub batch: usize,
    /// Peak learning rate (linear warm-up over 100 steps, cosine decay to 5 %).
    pub lr: f64,
    /// Seed of batch sampling and initialisation.
    pub seed: u64,
    /// Steps between validation passes (and curve updates).
    pub eval_every: u64,
    /// Steps between checkpoints.
    pub checkpoint_every: u64,
    /// Validation maps per pass.
    pub val_samples: usize,
    /// Stop (with a checkpoint) after this many steps of this invocation, to continue later
    /// with the same command; `None` = run to `steps`.
    pub stop_after: Option<u64>,
    /// Weight the completion loss per class by inverse square-root frequency (counted on the
    /// loss cells of the first samples of the training data), so rare categories count.
    pub class_weights: bool,
    /// What a newly trained confidence network reads (confidence stage; the completion stage
    /// keeps the init file's).
    pub confidence_input: sscnav_common::completion::ConfidenceInput,
}

/// Samples whose loss cells the class frequencies are counted on.
const WEIGHT_SAMPLES: usize = 2000;

/// Class weights `w_c ∝ (f_c + 1e-4)^(-1/2)`, normalised so the frequency-weighted mean
/// is 1 and capped at 50, from the loss cells of the first [`WEIGHT_SAMPLES`] samples.
pub fn class_weights(ds: &Dataset) -> anyhow::Result<Vec<f64>> {
    let mut counts = vec![0u64; sscnav_common::labels::NUM_CHANNELS];
    for i in 0..WEIGHT_SAMPLES.min(ds.len()) {
        let s = ds.get(i)?;
        for input in &s.inputs {
            for (g, m) in s.gt.iter().zip(batch::loss_mask(input, &s.gt)) {
                if m {
                    counts[usize::from(*g)] += 1;
                }
            }
        }
    }
    let total = counts.iter().sum::<u64>().max(1) as f64;
    let f: Vec<f64> = counts.iter().map(|&c| c as f64 / total).collect();
    let raw: Vec<f64> = f.iter().map(|&x| (x + 1e-4).powf(-0.5)).collect();
    let mean: f64 = f
        .iter()
        .zip(&raw)
        .map(|(a, b)| a * b)
        .sum::<f64>()
        .max(1e-12);
    Ok(raw.iter().map(|w| (w / mean).min(50.0)).collect())
}

/// Map configuration of a preset (the dataset must match it).
pub fn map_config(preset: Preset) -> MapConfig {
    match preset {
        Preset::Default => MapConfig::default_preset(),
        Preset::Paper => MapConfig::paper(),
    }
}

fn preset_name(p: Preset) -> &'static str {
    match p {
        Preset::Default => "default",
        Preset::Paper => "paper",
    }
}

/// Learning rate at `step`: linear warm-up over 100 steps, then cosine to 5 % of `lr`.
pub fn lr_at(lr: f64, step: u64, total: u64) -> f64 {
    let warm = 100u64.min(total / 10).max(1);
    if step < warm {
        return lr * (step + 1) as f64 / warm as f64;
    }
    let t = (step - warm) as f64 / (total.saturating_sub(warm)).max(1) as f64;
    lr * (0.05 + 0.95 * 0.5 * (1.0 + (std::f64::consts::PI * t.min(1.0)).cos()))
}

/// Losses and a quality number of a batch.
struct StepLoss {
    loss: Tensor,
    /// Completion: accuracy of the arg-max on masked cells; confidence: mean |c − correct|.
    quality: f64,
    masked: usize,
}

fn completion_loss(
    nets: &CompletionNets,
    b: &Batch,
    train: bool,
    weights: Option<&[f64]>,
) -> anyhow::Result<StepLoss> {
    let logits = nets.completion_logits(&b.x, train)?;
    let target = b.completion_target()?;
    let loss = match weights {
        Some(w) => {
            sscnav_common::nets::ce_op::pixel_cross_entropy_weighted(&logits, &target, Some(w))?
        }
        None => pixel_cross_entropy(&logits, &target)?,
    };
    let pred = sscnav_common::completion::argmax_channels(&logits.detach())?
        .flatten_all()?
        .to_vec1::<u32>()?;
    let (mut right, mut n) = (0usize, 0usize);
    for ((&p, &g), &m) in pred.iter().zip(&b.gt).zip(&b.mask) {
        if m {
            n += 1;
            right += usize::from(p == u32::from(g));
        }
    }
    Ok(StepLoss {
        loss,
        quality: right as f64 / n.max(1) as f64,
        masked: n,
    })
}

fn confidence_loss(nets: &CompletionNets, b: &Batch, train: bool) -> anyhow::Result<StepLoss> {
    // The completion is frozen: inference mode, no gradient.
    let logits = nets.completion_logits(&b.x, false)?.detach();
    let probs = candle_nn::ops::softmax(&logits, 1)?;
    let pred = sscnav_common::completion::argmax_channels(&logits)?
        .flatten_all()?
        .to_vec1::<u32>()?;
    let correct: Vec<f32> = pred
        .iter()
        .zip(&b.gt)
        .map(|(&p, &g)| f32::from(u8::from(p == u32::from(g))))
        .collect();
    let correct = Tensor::from_vec(correct, (b.size, 1, b.cells, b.cells), &Device::Cpu)?;
    let conf = candle_nn::ops::sigmoid(&nets.confidence_logits(&b.x, &probs, train)?)?;
    let mask = b.mask_tensor()?;
    let n = b.mask.iter().filter(|&&m| m).count();
    let sq = (&conf - &correct)?.sqr()?.mul(&mask)?;
    let loss = (sq.sum_all()? / (n.max(1) as f64))?;
    let abs = (&conf - &correct)?
        .abs()?
        .mul(&mask)?
        .sum_all()?
        .to_scalar::<f32>()?;
    Ok(StepLoss {
        loss,
        quality: f64::from(abs) / n.max(1) as f64,
        masked: n,
    })
}

fn step_loss(
    stage: Stage,
    nets: &CompletionNets,
    b: &Batch,
    train: bool,
    weights: Option<&[f64]>,
) -> anyhow::Result<StepLoss> {
    match stage {
        Stage::Completion => completion_loss(nets, b, train, weights),
        Stage::Confidence => confidence_loss(nets, b, train),
    }
}

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct MetricsLine {
    /// Optimiser steps done.
    pub step: u64,
    /// `"train"` (mean over the last interval) or `"val"`.
    pub split: String,
    /// Loss (cross-entropy or MSE).
    pub loss: f64,
    /// Completion: masked-cell accuracy; confidence: mean absolute error.
    pub quality: f64,
    /// Learning rate at this step.
    pub lr: f64,
    /// Seconds since this process started.
    pub wall_s: f64,
}

fn meta(opts: &TrainOptions, cells: usize, step: u64) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("format".into(), "sscnav-completion-train-v1".into()),
        ("stage".into(), opts.stage.name().into()),
        ("preset".into(), preset_name(opts.preset).into()),
        ("cells".into(), cells.to_string()),
        ("seed".into(), opts.seed.to_string()),
        ("batch".into(), opts.batch.to_string()),
        ("steps".into(), opts.steps.to_string()),
        ("step".into(), step.to_string()),
        ("class_weights".into(), opts.class_weights.to_string()),
    ])
}

/// Keep only the lines of a `metrics.jsonl` of steps ≤ `step` (after resuming from a
/// checkpoint written at `step`), so the file never holds the same step twice; any JSON line
/// with a `step` field counts (completion and segmentation runs alike). Atomic.
pub(crate) fn truncate_metrics(path: &Path, step: u64) -> anyhow::Result<()> {
    #[derive(serde::Deserialize)]
    struct Step {
        step: u64,
    }
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    let kept: String = text
        .lines()
        .filter(|l| {
            serde_json::from_str::<Step>(l)
                .map(|m| m.step <= step)
                .unwrap_or(false)
        })
        .map(|l| format!("{l}\n"))
        .collect();
    checkpoint::write_atomic(path, kept.as_bytes())?;
    Ok(())
}

/// Train one stage; returns the path of the final `weights.safetensors`.
pub fn train(opts: &TrainOptions) -> anyhow::Result<PathBuf> {
    if opts.batch == 0 || opts.steps == 0 || opts.eval_every == 0 || opts.checkpoint_every == 0 {
        bail!("--batch, --steps, --eval-every and --checkpoint-every must be at least 1");
    }
    let map = map_config(opts.preset);
    let ds = Dataset::open_expecting(&opts.data, &map)
        .with_context(|| format!("opening training data {}", opts.data.display()))?;
    let val = match &opts.val {
        Some(p) => Some(
            Dataset::open_expecting(p, &map)
                .with_context(|| format!("opening validation data {}", p.display()))?,
        ),
        None => None,
    };
    let cells = ds.cells();
    let cfg = CompletionConfig {
        preset: opts.preset,
        cells,
        backend: opts.backend,
    };
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let ckpt_path = opts.out.join("checkpoint.safetensors");
    let metrics_path = opts.out.join("metrics.jsonl");
    let weights_path = opts.out.join("weights.safetensors");

    // Variables: seeded init, then the stage-1 pair for stage 2, then a checkpoint to resume.
    let (mut nets, varmap) = CompletionNets::init_seeded(&cfg, opts.seed)?;
    if opts.stage == Stage::Confidence {
        nets.set_confidence_input(opts.confidence_input);
    }
    if let Some(init) = &opts.init {
        let (init_nets, init_vm) = CompletionNets::load(&cfg, init)?;
        copy_vars(&init_vm, &varmap, "completion.")?;
        if opts.stage == Stage::Completion {
            copy_vars(&init_vm, &varmap, "confidence.")?;
            nets.set_confidence_input(init_nets.confidence_input());
        }
    } else if opts.stage == Stage::Confidence {
        bail!(
            "train-confidence needs --init: the trained completion weights (weights.safetensors of train-completion)"
        );
    }
    let adam_cfg = AdamConfig {
        lr: opts.lr,
        weight_decay: 1e-4,
        ..Default::default()
    };
    let mut adam = Adam::new(&varmap, opts.stage.var_prefix(), adam_cfg)?;
    let weights = if opts.class_weights && opts.stage == Stage::Completion {
        let w = class_weights(&ds)?;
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
        for (k, v) in meta(opts, cells, 0) {
            if k != "step" && k != "steps" {
                ck.expect_meta(&ckpt_path, &k, &v)?;
            }
        }
        checkpoint::load_into(&varmap, &ck, &ckpt_path, "completion.")?;
        checkpoint::load_into(&varmap, &ck, &ckpt_path, "confidence.")?;
        adam.load_state(&ck, &ckpt_path)?;
        start = ck
            .metadata
            .get("step")
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        truncate_metrics(&metrics_path, start)?;
        tracing::info!(
            "resuming {} training from step {start} ({})",
            opts.stage.name(),
            ckpt_path.display()
        );
    }
    let save = |adam: &Adam, step: u64| -> anyhow::Result<()> {
        let mut tensors = checkpoint::varmap_tensors(&varmap);
        let (st, mut m) = adam.state();
        tensors.extend(st);
        m.extend(meta(opts, cells, step));
        checkpoint::save(&ckpt_path, &tensors, &m)?;
        Ok(())
    };

    let mut metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .with_context(|| format!("opening {}", metrics_path.display()))?;
    let val_pairs = val
        .as_ref()
        .map(|v| validation_pairs(v.len(), opts.val_samples));
    let t0 = Instant::now();
    let bar = indicatif::ProgressBar::new(opts.steps);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} {msg} (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_prefix(opts.stage.name());
    bar.set_position(start);
    let (mut acc_loss, mut acc_q, mut acc_n) = (0.0f64, 0.0f64, 0usize);
    let end = opts
        .stop_after
        .map_or(opts.steps, |n| (start + n).min(opts.steps));
    for step in start..end {
        let lr = lr_at(opts.lr, step, opts.steps);
        adam.cfg.lr = lr;
        let b = load_batch(&ds, &step_pairs(opts.seed, step, opts.batch, ds.len()))?;
        let l = sscnav_common::threads::on_compute_pool(|| -> anyhow::Result<_> {
            let l = step_loss(opts.stage, &nets, &b, true, weights.as_deref())?;
            adam.backward_step(&l.loss)?;
            Ok(l)
        })?;
        let lv = f64::from(l.loss.to_scalar::<f32>()?);
        if !lv.is_finite() {
            bail!("loss became {lv} at step {step}; lower --lr");
        }
        acc_loss += lv;
        acc_q += l.quality;
        acc_n += 1;
        let done = step + 1;
        bar.set_position(done);
        if done % opts.eval_every == 0 || done == opts.steps {
            let mut line = MetricsLine {
                step: done,
                split: "train".into(),
                loss: acc_loss / acc_n.max(1) as f64,
                quality: acc_q / acc_n.max(1) as f64,
                lr,
                wall_s: t0.elapsed().as_secs_f64(),
            };
            writeln!(metrics, "{}", serde_json::to_string(&line)?)?;
            bar.set_message(format!("loss {:.4} q {:.3}", line.loss, line.quality));
            (acc_loss, acc_q, acc_n) = (0.0, 0.0, 0);
            if let (Some(v), Some(pairs)) = (&val, &val_pairs) {
                let (loss, quality) =
                    validate(opts.stage, &nets, v, pairs, opts.batch, weights.as_deref())?;
                line.split = "val".into();
                line.loss = loss;
                line.quality = quality;
                writeln!(metrics, "{}", serde_json::to_string(&line)?)?;
                tracing::info!("step {done}: val loss {loss:.4}, quality {quality:.4}");
            }
            metrics.flush()?;
            curve::plot_metrics(
                &metrics_path,
                &opts.out.join("curve.png"),
                opts.stage.name(),
            )?;
        }
        if done % opts.checkpoint_every == 0 || done == opts.steps || done == end {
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
    let mut extra = BTreeMap::from([
        (
            format!("{}_steps", opts.stage.name()),
            opts.steps.to_string(),
        ),
        ("seed".to_string(), opts.seed.to_string()),
    ]);
    if opts.stage == Stage::Confidence {
        extra.insert("confidence_trained".into(), "true".into());
    } else {
        extra.insert("confidence_trained".into(), "false".into());
    }
    nets.save(&varmap, &weights_path, &extra)?;
    tracing::info!("wrote {}", weights_path.display());
    Ok(weights_path)
}

/// Mean loss and quality over the validation pairs (inference mode).
fn validate(
    stage: Stage,
    nets: &CompletionNets,
    ds: &Dataset,
    pairs: &[(usize, usize)],
    batch: usize,
    weights: Option<&[f64]>,
) -> anyhow::Result<(f64, f64)> {
    let (mut loss, mut q, mut n) = (0.0, 0.0, 0usize);
    for chunk in pairs.chunks(batch.max(1)) {
        let b = load_batch(ds, chunk)?;
        let l = step_loss(stage, nets, &b, false, weights)?;
        let w = l.masked.max(1);
        loss += f64::from(l.loss.to_scalar::<f32>()?) * w as f64;
        q += l.quality * w as f64;
        n += w;
    }
    Ok((loss / n.max(1) as f64, q / n.max(1) as f64))
}

fn copy_vars(from: &VarMap, to: &VarMap, prefix: &str) -> anyhow::Result<()> {
    let src = from.data().lock().unwrap_or_else(|p| p.into_inner());
    let dst = to.data().lock().unwrap_or_else(|p| p.into_inner());
    for (k, v) in src.iter().filter(|(k, _)| k.starts_with(prefix)) {
        let d = dst
            .get(k)
            .with_context(|| format!("variable {k} missing"))?;
        d.set(v.as_tensor())?;
    }
    Ok(())
}
