//! Logit adjustment of a trained completion network for the class-mean IoU (`completion-server
//! tune-prior`).
//!
//! The completion is trained with per-pixel cross-entropy, so its arg-max favours frequent
//! classes (floor, wall) on uncertain cells: rare classes are almost never predicted and score
//! an IoU near 0, which the mean over classes counts as much as the floor. Subtracting
//! `τ · ln π_c` from the logits, `π_c` the frequency of class `c` among the cells the loss sees,
//! is the logit adjustment of Menon et al. (ICLR 2021, "Long-tail learning via logit
//! adjustment"): `τ = 1` turns the arg-max of `p(c | x)` into the arg-max of `p(x | c)` (the
//! balanced-error rule), `τ = 0` leaves the network as is.
//!
//! The adjustment is a constant per class, so it is folded into the bias of the completion's
//! 1 × 1 head: the adjusted file is an ordinary completion checkpoint that every consumer (the
//! confidence network's training, the server, the Q network's state) reads as is. Per class,
//! `adj_c = −τ · (ln π_c − ln π_max)` (≥ 0: the most frequent class keeps its bias); classes the
//! tuning data never shows (ceiling, misc, and "unknown" — never a target) get `adj_c = 0`, and
//! `π_c` is floored at [`MIN_PRIOR`] so a class seen a handful of times is not pushed
//! everywhere.
//!
//! `τ` is chosen on **training houses** (a dataset of the training split) as the one of the
//! candidates with the highest class-mean IoU on unobserved-but-ground-truth-observed cells;
//! the held-out evaluation (`eval` on validation or test houses) never sees the choice.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use candle_core::{Device, Tensor};
use sscnav_common::completion::{CompletionConfig, CompletionNets, encode_observed};
use sscnav_common::dataset::{Dataset, INPUTS_PER_SAMPLE};
use sscnav_common::labels::{NUM_CATEGORIES, NUM_CHANNELS, TARGETS, UNKNOWN_CHANNEL};
use sscnav_common::nets::{Preset, checkpoint};

use crate::class_bias::{TuningCells, refine};
use crate::evaluation::{IouCounts, nearest_fill};
use crate::training::batch::loss_mask;

/// Smallest class frequency the adjustment uses (a rarer class is treated as this frequent).
pub const MIN_PRIOR: f64 = 1e-4;

/// Name of the completion head's bias in a checkpoint.
pub const HEAD_BIAS: &str = "completion.head.bias";

/// Options of `tune-prior`.
#[derive(Debug, Clone)]
pub struct TuneOptions {
    /// Trained completion (+ confidence) weights.
    pub weights: PathBuf,
    /// A dataset of training houses.
    pub data: PathBuf,
    /// Network preset.
    pub preset: Preset,
    /// Samples used (spread evenly over the dataset), each with its 4 inputs.
    pub samples: usize,
    /// Candidate values of τ.
    pub taus: Vec<f64>,
    /// Maps per inference batch.
    pub batch: usize,
    /// Where to write the adjusted weights (the best τ), if anywhere.
    pub out: Option<PathBuf>,
    /// Rounds of per-class refinement after the τ sweep (0: none; [`crate::class_bias`]).
    pub per_class_rounds: usize,
    /// Keep every `cell_stride`-th loss cell for the refinement (memory: 41 f32 per cell).
    pub cell_stride: usize,
}

/// One row of the sweep.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TauRow {
    /// τ.
    pub tau: f64,
    /// Mean IoU over classes (the evaluation's convention).
    pub mean_iou: f64,
    /// Mean IoU over the 7 targets.
    pub target_iou: f64,
    /// Nearest-neighbour fill on the same cells and class set: mean, targets.
    pub nearest_fill: [f64; 2],
}

/// Result of a sweep.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TuneReport {
    /// Class frequencies among the evaluated cells, channels 0..41.
    pub prior: Vec<f64>,
    /// Per candidate τ.
    pub rows: Vec<TauRow>,
    /// The chosen τ (highest mean IoU).
    pub best_tau: f64,
    /// The per-class refinement from the best τ, when asked for.
    pub per_class: Option<PerClass>,
}

/// The per-class refinement's result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PerClass {
    /// Cells it was tuned on.
    pub cells: usize,
    /// The ascent: final per-channel adjustment, objective per round, moves per round.
    pub refinement: crate::class_bias::Refinement,
    /// Class-mean IoU and target-mean IoU of the refined adjustment on all tuning maps.
    pub mean_iou: f64,
    /// Mean IoU over the 7 targets.
    pub target_iou: f64,
}

impl TuneReport {
    /// The adjustment the written weights carry: the refined one when there is one, else
    /// the best τ's.
    pub fn final_adjustment(&self) -> Vec<f32> {
        self.per_class.as_ref().map_or_else(
            || adjustment(&self.prior, self.best_tau),
            |p| p.refinement.adjustment.clone(),
        )
    }
}

/// The per-channel logit adjustment of `prior` (module docs).
pub fn adjustment(prior: &[f64], tau: f64) -> Vec<f32> {
    let seen = |c: usize| c < UNKNOWN_CHANNEL && prior[c] > 0.0;
    let max = (0..prior.len())
        .filter(|&c| seen(c))
        .map(|c| prior[c])
        .fold(MIN_PRIOR, f64::max);
    (0..prior.len())
        .map(|c| {
            if seen(c) {
                (-tau * (prior[c].max(MIN_PRIOR).ln() - max.ln())) as f32
            } else {
                0.0
            }
        })
        .collect()
}

/// Arg-max over channels of `logits + adj` for every cell of one map (`41 × n`, channel-major).
fn adjusted_argmax(logits: &[f32], adj: &[f32], n: usize) -> Vec<u8> {
    (0..n)
        .map(|i| {
            let mut best = (0usize, f32::NEG_INFINITY);
            for (c, &a) in adj.iter().enumerate() {
                let v = logits[c * n + i] + a;
                if v > best.1 {
                    best = (c, v);
                }
            }
            best.0 as u8
        })
        .collect()
}

/// Sweep τ on `opts.data` and, with `opts.out`, write the weights adjusted with the best one.
pub fn tune(opts: &TuneOptions) -> anyhow::Result<TuneReport> {
    if opts.taus.is_empty() {
        anyhow::bail!("tune-prior: --taus is empty (expected at least one value of τ)");
    }
    if let Some(t) = opts.taus.iter().find(|t| !t.is_finite()) {
        anyhow::bail!("tune-prior: τ = {t} (expected a finite number)");
    }
    let map = crate::training::map_config(opts.preset);
    let ds = Dataset::open_expecting(&opts.data, &map)
        .with_context(|| format!("opening {}", opts.data.display()))?;
    if ds.config().split != "train" {
        anyhow::bail!(
            "tune-prior: {} holds {:?} houses (expected a dataset of the training split: τ must not be chosen on held-out houses)",
            opts.data.display(),
            ds.config().split
        );
    }
    let cells = ds.cells();
    let n = cells * cells;
    let cfg = CompletionConfig {
        preset: opts.preset,
        cells,
        backend: sscnav_common::nets::ConvBackend::Fast,
    };
    let (nets, _) = CompletionNets::load(&cfg, &opts.weights)?;
    if opts.out.is_some() {
        refuse_adjusted(&checkpoint::read(&opts.weights)?, &opts.weights)?;
    }
    let count = opts.samples.clamp(1, ds.len());
    let picks: Vec<usize> = (0..count).map(|j| j * ds.len() / count).collect();
    let pairs: Vec<(usize, usize)> = picks
        .iter()
        .flat_map(|&i| (0..INPUTS_PER_SAMPLE).map(move |k| (i, k)))
        .collect();

    // Pass 1: class frequencies on the loss cells.
    let mut freq = vec![0u64; NUM_CHANNELS];
    for &i in &picks {
        let s = ds.get(i)?;
        for inp in &s.inputs {
            for (m, &g) in loss_mask(inp, &s.gt).iter().zip(&s.gt) {
                if *m {
                    freq[usize::from(g)] += 1;
                }
            }
        }
    }
    let total = freq.iter().sum::<u64>().max(1) as f64;
    let prior: Vec<f64> = freq.iter().map(|&f| f as f64 / total).collect();
    let adjs: Vec<Vec<f32>> = opts.taus.iter().map(|&t| adjustment(&prior, t)).collect();

    // Pass 2: the network once per map, every τ from the same logits.
    let mut counts = vec![IouCounts::default(); opts.taus.len()];
    let mut fill = IouCounts::default();
    let mut cells_kept = TuningCells::default();
    let (keep, stride) = (opts.per_class_rounds > 0, opts.cell_stride.max(1));
    let mut seen_cells = 0usize;
    let bar = indicatif::ProgressBar::new(pairs.len() as u64);
    for_each_map(&nets, &ds, &pairs, opts.batch, |inp, gt, lg| {
        let mask = loss_mask(inp, gt);
        for (c, adj) in counts.iter_mut().zip(&adjs) {
            c.add(&adjusted_argmax(lg, adj, n), gt, &mask);
        }
        let filled = nearest_fill(inp, cells);
        fill.add(&filled, gt, &mask);
        if keep {
            for i in (0..n).filter(|&i| mask[i]) {
                if seen_cells.is_multiple_of(stride) {
                    cells_kept.push((0..NUM_CHANNELS).map(|c| lg[c * n + i]), gt[i], filled[i]);
                }
                seen_cells += 1;
            }
        }
        bar.inc(1);
    })?;
    bar.finish_and_clear();

    // The evaluation's convention: each τ is averaged over the classes with a non-empty
    // union in its own prediction or the nearest fill's.
    let classes: Vec<usize> = (0..NUM_CATEGORIES).collect();
    let targets: Vec<usize> = TARGETS.iter().map(|t| t.channel()).collect();
    let rows: Vec<TauRow> = opts
        .taus
        .iter()
        .zip(&counts)
        .map(|(&tau, c)| {
            let reference = c.union_with(&fill);
            TauRow {
                tau,
                mean_iou: c.mean_over(&classes, &reference),
                target_iou: c.mean_over(&targets, &reference),
                nearest_fill: [
                    fill.mean_over(&classes, &reference),
                    fill.mean_over(&targets, &reference),
                ],
            }
        })
        .collect();
    let best = rows
        .iter()
        .max_by(|a, b| a.mean_iou.total_cmp(&b.mean_iou))
        .map_or(0.0, |r| r.tau);
    let per_class = if keep {
        let start = adjustment(&prior, best);
        let seen: Vec<usize> = (0..NUM_CATEGORIES).filter(|&c| prior[c] > 0.0).collect();
        let refinement = refine(&cells_kept, &start, &seen, opts.per_class_rounds, 0.5);
        // Scored on every loss cell of the tuning maps, as the τ rows are.
        let c = score(&nets, &ds, &pairs, opts.batch, &refinement.adjustment)?;
        let reference = c.union_with(&fill);
        Some(PerClass {
            cells: cells_kept.len(),
            mean_iou: c.mean_over(&classes, &reference),
            target_iou: c.mean_over(&targets, &reference),
            refinement,
        })
    } else {
        None
    };
    let report = TuneReport {
        prior,
        rows,
        best_tau: best,
        per_class,
    };
    if let Some(out) = &opts.out {
        write_adjusted(&opts.weights, out, &report, &opts.data)?;
    }
    Ok(report)
}

/// Run the completion on the inputs of `pairs`, `batch` maps at a time, and call
/// `f(input, ground truth, logits)` for each map (logits `41 × n`, channel-major).
fn for_each_map(
    nets: &CompletionNets,
    ds: &Dataset,
    pairs: &[(usize, usize)],
    batch: usize,
    mut f: impl FnMut(&[u8], &[u8], &[f32]),
) -> anyhow::Result<()> {
    let cells = ds.cells();
    let n = cells * cells;
    for chunk in pairs.chunks(batch.max(1)) {
        let (inputs, gts) = crate::training::batch::gather(ds, chunk)?;
        let x = encode_observed(&inputs, chunk.len(), cells, &Device::Cpu)?;
        let logits = nets
            .completion_logits(&x, false)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        for j in 0..chunk.len() {
            f(
                &inputs[j * n..(j + 1) * n],
                &gts[j * n..(j + 1) * n],
                &logits[j * NUM_CHANNELS * n..(j + 1) * NUM_CHANNELS * n],
            );
        }
    }
    Ok(())
}

/// IoU counts of the network with `adj` added to its logits on the loss cells of `pairs`.
fn score(
    nets: &CompletionNets,
    ds: &Dataset,
    pairs: &[(usize, usize)],
    batch: usize,
    adj: &[f32],
) -> anyhow::Result<IouCounts> {
    let n = ds.cells() * ds.cells();
    let mut counts = IouCounts::default();
    for_each_map(nets, ds, pairs, batch, |inp, gt, lg| {
        counts.add(&adjusted_argmax(lg, adj, n), gt, &loss_mask(inp, gt));
    })?;
    Ok(counts)
}

/// An error when `ck` (read from `path`) is already logit-adjusted: adjusting twice would
/// stack two priors.
fn refuse_adjusted(ck: &checkpoint::Checkpoint, path: &Path) -> anyhow::Result<()> {
    if let Some(t) = ck.metadata.get("logit_adjustment_tau") {
        anyhow::bail!(
            "tune-prior: {} is already logit-adjusted (metadata logit_adjustment_tau = {t}); start from the unadjusted weights",
            path.display()
        );
    }
    Ok(())
}

/// Copy `weights` to `out` with the head bias shifted by the adjustment of the best τ, and
/// metadata `logit_adjustment_tau`, `logit_adjustment_data` (written atomically).
pub fn write_adjusted(
    weights: &Path,
    out: &Path,
    report: &TuneReport,
    data: &Path,
) -> anyhow::Result<()> {
    let ck = checkpoint::read(weights)?;
    refuse_adjusted(&ck, weights)?;
    let bias = ck.tensors.get(HEAD_BIAS).with_context(|| {
        format!(
            "{}: no tensor {HEAD_BIAS} (expected a completion checkpoint)",
            weights.display()
        )
    })?;
    let adj = report.final_adjustment();
    if bias.dims() != [adj.len()] {
        anyhow::bail!(
            "{}: {HEAD_BIAS} has shape {:?} (expected [{}])",
            weights.display(),
            bias.dims(),
            adj.len()
        );
    }
    let shifted = (bias + Tensor::from_vec(adj, NUM_CHANNELS, bias.device())?)?;
    let mut tensors: BTreeMap<String, Tensor> = ck.tensors.clone().into_iter().collect();
    tensors.insert(HEAD_BIAS.to_string(), shifted);
    let mut meta = ck.metadata.clone();
    meta.insert(
        "logit_adjustment_tau".into(),
        format!("{}", report.best_tau),
    );
    meta.insert("logit_adjustment_data".into(), data.display().to_string());
    if let Some(p) = &report.per_class {
        meta.insert(
            "logit_adjustment_per_class_rounds".into(),
            p.refinement.moves.len().to_string(),
        );
    }
    checkpoint::save(out, &tensors, &meta)?;
    Ok(())
}

/// The sweep as a markdown table.
pub fn markdown(r: &TuneReport) -> String {
    let mut s = String::from(
        "| τ | mean IoU | targets IoU | nearest fill mean | nearest fill targets | mean / fill | targets / fill |\n|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for row in &r.rows {
        s += &format!(
            "| {:.2} | {:.4} | {:.4} | {:.4} | {:.4} | {:.2}× | {:.2}× |\n",
            row.tau,
            row.mean_iou,
            row.target_iou,
            row.nearest_fill[0],
            row.nearest_fill[1],
            row.mean_iou / row.nearest_fill[0].max(1e-12),
            row.target_iou / row.nearest_fill[1].max(1e-12)
        );
    }
    s += &format!("\nbest τ (highest mean IoU): {}\n", r.best_tau);
    if let Some(p) = &r.per_class {
        let fill = r.rows.first().map_or(0.0, |row| row.nearest_fill[0]);
        let fill_t = r.rows.first().map_or(0.0, |row| row.nearest_fill[1]);
        s += &format!(
            "\nper-class refinement from τ = {} on {} cells ({} rounds, moves {:?}; class-mean IoU on those cells {}):\nmean IoU {:.4} ({:.2}× fill), targets {:.4} ({:.2}× fill)\n\nadjustment per channel (added to the head bias):\n{}\n",
            r.best_tau,
            p.cells,
            p.refinement.moves.len(),
            p.refinement.moves,
            p.refinement
                .objective
                .iter()
                .map(|v| format!("{v:.4}"))
                .collect::<Vec<_>>()
                .join(" → "),
            p.mean_iou,
            p.mean_iou / fill.max(1e-12),
            p.target_iou,
            p.target_iou / fill_t.max(1e-12),
            p.refinement
                .adjustment
                .iter()
                .map(|a| format!("{a:.2}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_adjustment_favours_rare_seen_classes_and_leaves_unseen_ones() {
        let mut prior = vec![0.0; NUM_CHANNELS];
        prior[1] = 0.5; // floor: the most frequent, unchanged
        prior[0] = 0.25;
        prior[5] = 1e-7; // seen a handful of times: floored at MIN_PRIOR
        let adj = adjustment(&prior, 1.0);
        assert_eq!(adj[1], 0.0);
        assert!((f64::from(adj[0]) - 2f64.ln()).abs() < 1e-6);
        assert!((f64::from(adj[5]) - (0.5 / MIN_PRIOR).ln()).abs() < 1e-4);
        assert_eq!(adj[7], 0.0, "a class never seen");
        assert_eq!(adj[UNKNOWN_CHANNEL], 0.0);
        assert!(adjustment(&prior, 0.0).iter().all(|&a| a == 0.0));
        // On one cell: logits favour floor by 0.5; τ = 1 flips it to the rarer wall.
        let n = 1;
        let mut logits = vec![-5.0f32; NUM_CHANNELS * n];
        logits[1] = 1.0;
        logits[0] = 0.5;
        logits[5] = -20.0;
        assert_eq!(adjusted_argmax(&logits, &adjustment(&prior, 0.0), n), [1]);
        assert_eq!(adjusted_argmax(&logits, &adj, n), [0]);
    }
}
