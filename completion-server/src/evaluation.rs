//! Evaluation of the completion module on held-out houses (the paper's IV-A):
//! - per-class IoU on cells unobserved in the input and observed in the ground truth, and
//!   the mean over classes with a non-empty union (the paper's convention), for the
//!   completion next to two baselines: "no completion" (the input as is: unobserved cells
//!   stay unknown, so it scores 0 and only anchors the table) and a nearest-neighbour fill
//!   (every unobserved cell takes the label of the nearest observed cell);
//! - confidence quality: expected calibration error (10 equal-width bins) and AUROC of
//!   confidence vs "the completed label is right", next to the binary seen / unseen
//!   confidence of /BC, over all ground-truth-observed cells and over unobserved ones;
//! - a picture like the paper's Fig. 4 for fixed samples: input, completion, ground truth,
//!   confidence, error map (white observed, red wrong, green right).

use std::path::PathBuf;

use anyhow::Context;
use image::{Rgb, RgbImage};
use sscnav_common::completion::{CompletionConfig, CompletionNets};
use sscnav_common::dataset::{Dataset, INPUTS_PER_SAMPLE};
use sscnav_common::labels::{Category, NUM_CATEGORIES, TARGETS, UNKNOWN_CHANNEL};
use sscnav_common::mapping::TopDownMap;
use sscnav_common::viz::panels::{Panel, compose_row};

/// Nearest-neighbour fill: each unknown cell takes the label of the nearest known cell
/// (Euclidean, by two-pass propagation of nearest-seed coordinates); all unknown stays so.
pub fn nearest_fill(input: &[u8], cells: usize) -> Vec<u8> {
    let unknown = UNKNOWN_CHANNEL as u8;
    let n = cells;
    let mut seed: Vec<Option<(i32, i32)>> = (0..n * n)
        .map(|i| (input[i] != unknown).then_some(((i / n) as i32, (i % n) as i32)))
        .collect();
    let d2 = |s: Option<(i32, i32)>, r: i32, c: i32| {
        s.map_or(i64::MAX, |(a, b)| {
            i64::from((a - r).pow(2) + (b - c).pow(2))
        })
    };
    let relax = |seed: &mut Vec<Option<(i32, i32)>>, r: usize, c: usize, nbrs: &[(i32, i32)]| {
        let (ri, ci) = (r as i32, c as i32);
        let mut best = seed[r * n + c];
        let mut bd = d2(best, ri, ci);
        for &(dr, dc) in nbrs {
            let (rr, cc) = (ri + dr, ci + dc);
            if rr < 0 || cc < 0 || rr >= n as i32 || cc >= n as i32 {
                continue;
            }
            let s = seed[rr as usize * n + cc as usize];
            let d = d2(s, ri, ci);
            if d < bd {
                bd = d;
                best = s;
            }
        }
        seed[r * n + c] = best;
    };
    let fwd = [(-1, -1), (-1, 0), (-1, 1), (0, -1)];
    let bwd = [(1, 1), (1, 0), (1, -1), (0, 1)];
    for _ in 0..2 {
        for r in 0..n {
            for c in 0..n {
                relax(&mut seed, r, c, &fwd);
            }
            for c in (0..n).rev() {
                relax(&mut seed, r, c, &[(0, 1)]);
            }
        }
        for r in (0..n).rev() {
            for c in (0..n).rev() {
                relax(&mut seed, r, c, &bwd);
            }
            for c in 0..n {
                relax(&mut seed, r, c, &[(0, -1)]);
            }
        }
    }
    seed.iter()
        .map(|s| s.map_or(unknown, |(r, c)| input[r as usize * n + c as usize]))
        .collect()
}

/// Intersections and unions per class (0..40) over the evaluated cells.
#[derive(Debug, Clone)]
pub struct IouCounts {
    inter: Vec<u64>,
    union: Vec<u64>,
}

impl Default for IouCounts {
    fn default() -> Self {
        IouCounts {
            inter: vec![0; NUM_CATEGORIES],
            union: vec![0; NUM_CATEGORIES],
        }
    }
}

impl IouCounts {
    /// Add the cells where `mask` is set.
    pub fn add(&mut self, pred: &[u8], gt: &[u8], mask: &[bool]) {
        for ((&p, &g), &m) in pred.iter().zip(gt).zip(mask) {
            if m {
                self.add_cell(p, g);
            }
        }
    }

    /// Add every cell.
    pub fn add_all(&mut self, pred: &[u8], gt: &[u8]) {
        for (&p, &g) in pred.iter().zip(gt) {
            self.add_cell(p, g);
        }
    }

    /// Add one cell predicted `p` with ground truth `g`.
    fn add_cell(&mut self, p: u8, g: u8) {
        let (p, g) = (usize::from(p), usize::from(g));
        if p == g && p < NUM_CATEGORIES {
            self.inter[p] += 1;
            self.union[p] += 1;
        } else {
            if p < NUM_CATEGORIES {
                self.union[p] += 1;
            }
            if g < NUM_CATEGORIES {
                self.union[g] += 1;
            }
        }
    }

    /// IoU of class `c`, `None` when its union is empty.
    pub fn iou(&self, c: usize) -> Option<f64> {
        (self.union[c] > 0).then(|| self.inter[c] as f64 / self.union[c] as f64)
    }

    /// Per class, the larger of the two unions: the reference class set of a comparison
    /// between two methods (a class counts when either method's union is non-empty).
    pub fn union_with(&self, other: &IouCounts) -> IouCounts {
        IouCounts {
            inter: vec![0; NUM_CATEGORIES],
            union: self
                .union
                .iter()
                .zip(&other.union)
                .map(|(&a, &b)| a.max(b))
                .collect(),
        }
    }

    /// Mean IoU over `classes` whose union (in `reference`, so every method is averaged
    /// over the same classes) is non-empty.
    pub fn mean_over(&self, classes: &[usize], reference: &IouCounts) -> f64 {
        let v: Vec<f64> = classes
            .iter()
            .filter(|&&c| reference.union[c] > 0)
            .map(|&c| self.inter[c] as f64 / self.union[c].max(1) as f64)
            .collect();
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    }
}

/// Expected calibration error with `bins` equal-width bins of `conf`.
pub fn ece(conf: &[f32], correct: &[bool], bins: usize) -> f64 {
    let mut sum_c = vec![0.0f64; bins];
    let mut sum_a = vec![0.0f64; bins];
    let mut cnt = vec![0usize; bins];
    for (&c, &ok) in conf.iter().zip(correct) {
        let b = ((c.clamp(0.0, 1.0) * bins as f32) as usize).min(bins - 1);
        sum_c[b] += f64::from(c);
        sum_a[b] += f64::from(u8::from(ok));
        cnt[b] += 1;
    }
    let n = conf.len().max(1) as f64;
    (0..bins)
        .filter(|&b| cnt[b] > 0)
        .map(|b| (sum_c[b] - sum_a[b]).abs() / n)
        .sum()
}

/// Area under the ROC curve of `score` for separating `positive` cells (Mann–Whitney with
/// ties counted half); 0.5 when one class is empty.
pub fn auroc(score: &[f32], positive: &[bool]) -> f64 {
    let mut idx: Vec<usize> = (0..score.len()).collect();
    idx.sort_by(|&a, &b| score[a].total_cmp(&score[b]));
    let (mut rank_sum, mut i) = (0.0f64, 0usize);
    let n_pos = positive.iter().filter(|&&p| p).count();
    let n_neg = positive.len() - n_pos;
    if n_pos == 0 || n_neg == 0 {
        return 0.5;
    }
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && score[idx[j + 1]] == score[idx[i]] {
            j += 1;
        }
        let avg_rank = (i + j) as f64 / 2.0 + 1.0;
        rank_sum += avg_rank * idx[i..=j].iter().filter(|&&k| positive[k]).count() as f64;
        i = j + 1;
    }
    (rank_sum - (n_pos * (n_pos + 1)) as f64 / 2.0) / (n_pos as f64 * n_neg as f64)
}

/// Options of `completion-server eval`.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// The completion + confidence pair.
    pub weights: PathBuf,
    /// Held-out dataset.
    pub data: PathBuf,
    /// Output directory (eval.md, eval.json, fig4.png).
    pub out: PathBuf,
    /// Network preset.
    pub preset: sscnav_common::nets::Preset,
    /// Samples evaluated (all 4 inputs of each), the first ones of the dataset; `None` =
    /// every sample. More than the dataset holds is refused.
    pub samples: Option<usize>,
    /// Maps per inference batch.
    pub batch: usize,
    /// Samples shown in the Fig. 4 picture.
    pub figure_samples: usize,
}

/// Results of an evaluation.
#[derive(Debug, Clone, serde::Serialize)]
pub struct EvalReport {
    /// Maps evaluated.
    pub maps: usize,
    /// Cells evaluated (unobserved in the input, observed in the ground truth).
    pub cells: u64,
    /// Per class: (name, completion IoU, nearest-fill IoU, no-completion IoU), classes with a
    /// non-empty union.
    pub per_class: Vec<(String, f64, f64, f64)>,
    /// Mean IoU over those classes: completion, nearest fill, no completion.
    pub mean_iou: [f64; 3],
    /// Mean IoU over the 7 targets (present ones): completion, nearest fill, no completion.
    pub target_iou: [f64; 3],
    /// (name, cells, ECE, AUROC) of each confidence and cell set.
    pub confidence: Vec<(String, usize, f64, f64)>,
}

/// Run the evaluation and write `eval.md`, `eval.json` and `fig4.png` under `opts.out`.
pub fn evaluate(opts: &EvalOptions) -> anyhow::Result<EvalReport> {
    let map = crate::training::map_config(opts.preset);
    let ds = Dataset::open_expecting(&opts.data, &map)
        .with_context(|| format!("opening {}", opts.data.display()))?;
    let cells = ds.cells();
    let cfg = CompletionConfig {
        preset: opts.preset,
        cells,
        backend: sscnav_common::nets::ConvBackend::Fast,
    };
    let (nets, _) = CompletionNets::load(&cfg, &opts.weights)?;
    let n = cells * cells;
    let unknown = UNKNOWN_CHANNEL as u8;
    let (mut comp, mut fill, mut none) = (
        IouCounts::default(),
        IouCounts::default(),
        IouCounts::default(),
    );
    let (mut c_all, mut ok_all, mut b_all) = (Vec::new(), Vec::new(), Vec::new());
    let (mut c_un, mut ok_un) = (Vec::new(), Vec::new());
    let samples = match opts.samples {
        Some(k) if k > ds.len() => anyhow::bail!(
            "--samples {k}: the dataset {} holds only {} samples",
            opts.data.display(),
            ds.len()
        ),
        Some(k) => k,
        None => ds.len(),
    };
    tracing::info!(
        "evaluating {samples} of {} samples ({} maps)",
        ds.len(),
        samples * INPUTS_PER_SAMPLE
    );
    let pairs: Vec<(usize, usize)> = (0..samples)
        .flat_map(|i| (0..INPUTS_PER_SAMPLE).map(move |k| (i, k)))
        .collect();
    let bar = indicatif::ProgressBar::new(pairs.len() as u64);
    let mut figure = Vec::new();
    let mut total_cells = 0u64;
    for chunk in pairs.chunks(opts.batch.max(1)) {
        let (inputs, gts) = crate::training::batch::gather(&ds, chunk)?;
        let out = nets.complete(&inputs, chunk.len())?;
        let pred = out.labels();
        for (j, &(i, k)) in chunk.iter().enumerate() {
            let (inp, gt) = (&inputs[j * n..(j + 1) * n], &gts[j * n..(j + 1) * n]);
            let (p, conf) = (
                &pred[j * n..(j + 1) * n],
                &out.confidence[j * n..(j + 1) * n],
            );
            let mask = crate::training::batch::loss_mask(inp, gt);
            total_cells += mask.iter().filter(|&&m| m).count() as u64;
            comp.add(p, gt, &mask);
            fill.add(&nearest_fill(inp, cells), gt, &mask);
            none.add(inp, gt, &mask);
            for c in 0..n {
                if gt[c] == unknown {
                    continue;
                }
                let right = p[c] == gt[c];
                c_all.push(conf[c]);
                ok_all.push(right);
                b_all.push(if inp[c] == unknown { 0.0 } else { 1.0 });
                if inp[c] == unknown {
                    c_un.push(conf[c]);
                    ok_un.push(right);
                }
            }
            if k == 0 && figure.len() < opts.figure_samples && i % 7 == 0 {
                figure.push(figure_row(inp, p, gt, conf, cells, (&ds.config().split, i)));
            }
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    let classes: Vec<usize> = (0..NUM_CATEGORIES).collect();
    let targets: Vec<usize> = TARGETS.iter().map(|t| t.channel()).collect();
    let mut per_class = Vec::new();
    for &c in &classes {
        if comp.iou(c).is_some() || fill.iou(c).is_some() {
            let name = Category::from_channel(c)
                .map_or("?", Category::name)
                .to_string();
            per_class.push((
                name,
                comp.iou(c).unwrap_or(0.0),
                fill.iou(c).unwrap_or(0.0),
                none.iou(c).unwrap_or(0.0),
            ));
        }
    }
    // Every method is averaged over the classes present in the ground truth of the cells.
    let reference = comp.union_with(&fill);
    let mean = |x: &IouCounts, cl: &[usize]| x.mean_over(cl, &reference);
    let unobserved_b = vec![0.0f32; c_un.len()];
    let report = EvalReport {
        maps: pairs.len(),
        cells: total_cells,
        per_class,
        mean_iou: [
            mean(&comp, &classes),
            mean(&fill, &classes),
            mean(&none, &classes),
        ],
        target_iou: [
            mean(&comp, &targets),
            mean(&fill, &targets),
            mean(&none, &targets),
        ],
        confidence: vec![
            (
                "learned, all observed-in-GT cells".into(),
                c_all.len(),
                ece(&c_all, &ok_all, 10),
                auroc(&c_all, &ok_all),
            ),
            (
                "binary (/BC), all observed-in-GT cells".into(),
                b_all.len(),
                ece(&b_all, &ok_all, 10),
                auroc(&b_all, &ok_all),
            ),
            (
                "learned, unobserved cells".into(),
                c_un.len(),
                ece(&c_un, &ok_un, 10),
                auroc(&c_un, &ok_un),
            ),
            (
                "binary (/BC), unobserved cells".into(),
                c_un.len(),
                ece(&unobserved_b, &ok_un, 10),
                auroc(&unobserved_b, &ok_un),
            ),
        ],
    };
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let md = markdown(&report, opts);
    sscnav_common::nets::checkpoint::write_atomic(&opts.out.join("eval.md"), md.as_bytes())?;
    sscnav_common::nets::checkpoint::write_atomic(
        &opts.out.join("eval.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    if !figure.is_empty() {
        let h: u32 = figure.iter().map(|r: &RgbImage| r.height()).sum();
        let w = figure.iter().map(|r| r.width()).max().unwrap_or(1);
        let mut img = RgbImage::from_pixel(w, h, Rgb([24, 24, 24]));
        let mut y = 0;
        for r in &figure {
            image::imageops::replace(&mut img, r, 0, i64::from(y));
            y += r.height();
        }
        sscnav_common::viz::save_png(&img, &opts.out.join("fig4.png"))?;
    }
    print!("{md}");
    Ok(report)
}

fn label_image(labels: &[u8], cells: usize) -> RgbImage {
    TopDownMap {
        cells,
        labels: labels.to_vec(),
        heights: vec![0.0; cells * cells],
    }
    .to_image(3)
}

fn figure_row(
    inp: &[u8],
    pred: &[u8],
    gt: &[u8],
    conf: &[f32],
    cells: usize,
    (split, sample): (&str, usize),
) -> RgbImage {
    let unknown = UNKNOWN_CHANNEL as u8;
    let px = 3u32;
    let side = cells as u32 * px;
    let mut conf_img = RgbImage::new(side, side);
    let mut err_img = RgbImage::new(side, side);
    for i in 0..cells * cells {
        let c = if gt[i] == unknown && inp[i] == unknown {
            [40, 40, 40]
        } else {
            sscnav_common::viz::turbo(conf[i])
        };
        let e = if inp[i] != unknown {
            [255, 255, 255]
        } else if gt[i] == unknown {
            [0, 0, 0]
        } else if pred[i] == gt[i] {
            [0, 200, 0]
        } else {
            [220, 0, 0]
        };
        let (r, col) = ((i / cells) as u32, (i % cells) as u32);
        for y in r * px..(r + 1) * px {
            for x in col * px..(col + 1) * px {
                conf_img.put_pixel(x, y, Rgb(c));
                err_img.put_pixel(x, y, Rgb(e));
            }
        }
    }
    let panels = [
        Panel::new("input", label_image(inp, cells)),
        Panel::new("completion", label_image(pred, cells)),
        Panel::new("ground truth", label_image(gt, cells)),
        Panel::new("confidence", conf_img),
        Panel::new("error", err_img),
    ];
    compose_row(
        &panels,
        side,
        &[format!("{split} sample {sample}, input 0")],
    )
}

fn markdown(r: &EvalReport, opts: &EvalOptions) -> String {
    let mut s = format!(
        "## Scene completion on held-out houses\n\nweights `{}`, data `{}`, {} maps, {} evaluated cells (unobserved in the input, observed in the ground truth)\n\n| class | completion IoU | nearest-neighbour fill IoU | no completion IoU |\n|---|---:|---:|---:|\n",
        sscnav_common::paths::shown(&opts.weights),
        sscnav_common::paths::shown(&opts.data),
        r.maps,
        r.cells
    );
    for (name, a, b, c) in &r.per_class {
        s += &format!("| {name} | {a:.3} | {b:.3} | {c:.3} |\n");
    }
    s += &format!(
        "| **mean** | **{:.3}** | **{:.3}** | **{:.3}** |\n",
        r.mean_iou[0], r.mean_iou[1], r.mean_iou[2]
    );
    s += &format!(
        "| **mean of the 7 targets** | **{:.3}** | **{:.3}** | **{:.3}** |\n",
        r.target_iou[0], r.target_iou[1], r.target_iou[2]
    );
    let ratio = |a: f64, b: f64| {
        if b > 0.0 {
            format!("{:.2}×", a / b)
        } else {
            "n/a".into()
        }
    };
    s += &format!(
        "\ncompletion / nearest fill: mean {}, targets {}\n\n## Confidence\n\n| confidence | cells | ECE | AUROC |\n|---|---:|---:|---:|\n",
        ratio(r.mean_iou[0], r.mean_iou[1]),
        ratio(r.target_iou[0], r.target_iou[1])
    );
    for (name, n, e, a) in &r.confidence {
        s += &format!("| {name} | {n} | {e:.4} | {a:.4} |\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_fill_takes_the_closest_observed_label() {
        let u = UNKNOWN_CHANNEL as u8;
        let mut m = vec![u; 8 * 8];
        m[0] = 1; // top-left
        m[63] = 2; // bottom-right
        let f = nearest_fill(&m, 8);
        assert_eq!(f[1], 1);
        assert_eq!(f[8 * 2 + 1], 1);
        assert_eq!(f[62], 2);
        assert_eq!(f[8 * 6 + 7], 2);
        assert!(f.iter().all(|&l| l == 1 || l == 2));
        assert_eq!(nearest_fill(&[u; 16], 4), vec![u; 16]);
    }

    #[test]
    fn iou_counts_and_mean() {
        let mut c = IouCounts::default();
        // class 1: pred {0,1}, gt {0,2} → I=1, U=3 ; class 3 only in gt.
        c.add(&[1, 1, 0, 0], &[1, 0, 1, 3], &[true, true, true, true]);
        assert!((c.iou(1).unwrap() - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(c.iou(3), Some(0.0));
        assert_eq!(c.iou(5), None);
        let mut masked = IouCounts::default();
        masked.add(&[1, 1], &[1, 1], &[false, false]);
        assert_eq!(masked.iou(1), None);
    }

    #[test]
    fn calibration_and_ranking_metrics() {
        // Perfectly calibrated bins: confidence 0.25 right 1 in 4, 0.75 right 3 in 4.
        let conf = [0.25f32, 0.25, 0.25, 0.25, 0.75, 0.75, 0.75, 0.75];
        let ok = [true, false, false, false, true, true, true, false];
        assert!(ece(&conf, &ok, 10) < 1e-9);
        // Over-confident: 1.0 but right half the time → ECE 0.5.
        assert!((ece(&[1.0, 1.0], &[true, false], 10) - 0.5).abs() < 1e-9);
        assert!((auroc(&[0.1, 0.2, 0.8, 0.9], &[false, false, true, true]) - 1.0).abs() < 1e-12);
        assert!((auroc(&[0.9, 0.8, 0.2, 0.1], &[false, false, true, true])).abs() < 1e-12);
        assert!((auroc(&[0.5; 4], &[false, true, false, true]) - 0.5).abs() < 1e-12);
    }
}
