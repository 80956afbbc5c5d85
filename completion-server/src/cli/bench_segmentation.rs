//! `completion-server bench-segmentation`: the segmentation network's inference per frame
//! (batch 1) and training step, on the fast path and on stock candle (the same network, same
//! weights), for one or more network sizes, as a markdown table.

use std::time::Instant;

use anyhow::{Result, bail};
use sscnav_common::nets::ConvBackend;
use sscnav_common::nets::adam::{Adam, AdamConfig};
use sscnav_common::nets::layers::NormMode;
use sscnav_common::scene::HouseSize;
use sscnav_common::segmentation::{FrameSource, LabeledFrame, SegConfig, SegNet, encode};
use sscnav_common::task::Split;
use sscnav_common::threads::Clock;

use crate::segmentation::{make_frames, targets};

/// Options of `bench-segmentation`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Frame width.
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// Frame height.
    #[arg(long, default_value_t = 120)]
    pub height: usize,
    /// Network sizes to time, `w0,w1,w2,w3/top` each, separated by spaces or `;`
    /// (default: the shipped size 16,32,64,96/8).
    #[arg(long, default_value = "16,32,64,96/8")]
    pub sizes: String,
    /// Backends: fast, candle or both.
    #[arg(long, default_value = "fast,candle")]
    pub backends: String,
    /// Inference frames timed (median reported).
    #[arg(long, default_value_t = 20)]
    pub frames: usize,
    /// Training batch.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Training steps timed (median reported; 0 = none).
    #[arg(long, default_value_t = 3)]
    pub steps: usize,
    /// Also print the inference time of each stage of the network (fast backend, batch 1).
    #[arg(long)]
    pub stages: bool,
    /// Also time inference with this many frames per call (ms per frame, fast backend;
    /// the stop checker's 3 other views would be one such call).
    #[arg(long)]
    pub infer_batch: Option<usize>,
    /// What inference is timed with: `wall` (elapsed time) or `cpu` (this thread's CPU time,
    /// for a machine other processes share; with `--threads 1` the network runs on it).
    #[arg(long, default_value = "wall")]
    pub clock: Clock,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Parse `w0,w1,w2,w3/top`.
pub fn parse_size(s: &str) -> Result<([usize; 4], usize)> {
    let (ws, top) = s
        .split_once('/')
        .ok_or_else(|| anyhow::anyhow!("network size {s:?}: expected w0,w1,w2,w3/top"))?;
    let ws: Vec<usize> = ws
        .split(',')
        .map(|w| w.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("network size {s:?}: {e}"))?;
    let top: usize = top
        .trim()
        .parse()
        .map_err(|e| anyhow::anyhow!("network size {s:?}: top width: {e}"))?;
    let Ok(ws) = <[usize; 4]>::try_from(ws.as_slice()) else {
        bail!(
            "network size {s:?}: expected 4 encoder widths, found {}",
            ws.len()
        );
    };
    Ok((ws, top))
}

/// Run the benchmark and print the table.
pub fn run(a: Args) -> Result<()> {
    let src = FrameSource::new(Split::Test, HouseSize::Default, 0, a.width, a.height);
    let frames = make_frames(&src, 0, a.frames.max(a.batch))?;
    let mut out = format!(
        "# Segmentation network, {}×{} frames, {} thread(s), inference timed in {} time (training steps: wall)\n\n\
         | size (w0,w1,w2,w3/top) | backend | inference ms / frame (batch 1) | training step ms (batch {}) |\n\
         |---|---|---:|---:|\n",
        a.width,
        a.height,
        candle_core::utils::get_num_threads(),
        a.clock.describe(),
        a.batch
    );
    for size in a.sizes.split([';', ' ']).filter(|s| !s.is_empty()) {
        let (widths, top_width) = parse_size(size)?;
        for backend in a.backends.split(',') {
            let backend: ConvBackend = backend.trim().parse().map_err(anyhow::Error::msg)?;
            let cfg = SegConfig {
                widths,
                top_width,
                ..SegConfig::new(a.width, a.height, backend)
            };
            let (inf, step) = time_net(&cfg, &src, &frames, &a)?;
            let step = if a.steps == 0 {
                "–".to_string()
            } else {
                format!("{step:.0}")
            };
            out += &format!("| {size} | {backend:?} | {inf:.2} | {step} |\n");
        }
    }
    if let Some(n) = a.infer_batch {
        out += &batch_table(&a, &src, n)?;
    }
    if a.stages {
        out += &stage_table(&a, &src, &frames)?;
    }
    print!("{out}");
    Ok(())
}

/// Inference ms per frame at batch 1 and at batch `n`, alternating on the same frames
/// (the shipped size, fast backend).
fn batch_table(a: &Args, src: &FrameSource, n: usize) -> Result<String> {
    if n == 0 {
        bail!("--infer-batch must be at least 1");
    }
    let cfg = SegConfig::new(a.width, a.height, ConvBackend::Fast);
    let (net, _vm) = SegNet::init_seeded(&cfg, 0)?;
    let frames = make_frames(src, 1000, n * a.frames.max(1))?;
    let (mut one, mut many) = (Vec::new(), Vec::new());
    let origin = Instant::now();
    for chunk in frames.chunks(n) {
        let imgs: Vec<_> = chunk.iter().map(|f| &f.frame).collect();
        let t = a.clock.seconds(origin);
        for f in &imgs {
            net.predict(&src.camera, &[*f])?;
        }
        one.push((a.clock.seconds(origin) - t) * 1e3 / n as f64);
        let t = a.clock.seconds(origin);
        net.predict(&src.camera, &imgs)?;
        many.push((a.clock.seconds(origin) - t) * 1e3 / n as f64);
    }
    let (one, many) = (median(one), median(many));
    Ok(format!(
        "\n| inference, fast | ms / frame |\n|---|---:|\n| batch 1 | {one:.2} |\n| batch {n} | {many:.2} ({:.2}× batch 1's time) |\n",
        many / one
    ))
}

/// Median ms of each stage of an inference (first size, fast backend).
fn stage_table(a: &Args, src: &FrameSource, frames: &[LabeledFrame]) -> Result<String> {
    let size = a
        .sizes
        .split([';', ' '])
        .find(|s| !s.is_empty())
        .unwrap_or("16,32,64,96/8");
    let (widths, top_width) = parse_size(size)?;
    let cfg = SegConfig {
        widths,
        top_width,
        ..SegConfig::new(a.width, a.height, ConvBackend::Fast)
    };
    let (net, _vm) = SegNet::init_seeded(&cfg, 0)?;
    let mut stages: Vec<(&'static str, Vec<f64>)> = Vec::new();
    let (clock, origin) = (a.clock, Instant::now());
    for f in frames.iter().take(a.frames) {
        let t0 = clock.seconds(origin);
        let x = encode(&cfg, &src.camera, &[&f.frame])?;
        let mut times = vec![("encode", (clock.seconds(origin) - t0) * 1e3)];
        let mut last = clock.seconds(origin);
        let features = sscnav_common::threads::on_compute_pool(|| {
            net.features(&x, NormMode::Running, |name| {
                let now = clock.seconds(origin);
                times.push((name, (now - last) * 1e3));
                last = now;
            })
        })?;
        let t = clock.seconds(origin);
        net.head_argmax(&features)?;
        times.push(("head + arg-max (fused)", (clock.seconds(origin) - t) * 1e3));
        for (i, (name, ms)) in times.into_iter().enumerate() {
            if stages.len() <= i {
                stages.push((name, Vec::new()));
            }
            stages[i].1.push(ms);
        }
    }
    let mut s = format!("\n| stage ({size}, fast) | median ms |\n|---|---:|\n");
    for (name, v) in stages {
        s += &format!("| {name} | {:.2} |\n", median(v));
    }
    Ok(s)
}

fn time_net(
    cfg: &SegConfig,
    src: &FrameSource,
    frames: &[LabeledFrame],
    a: &Args,
) -> Result<(f64, f64)> {
    let (net, vm) = SegNet::init_seeded(cfg, 0)?;
    let mut inf = Vec::new();
    let origin = Instant::now();
    for f in frames.iter().take(a.frames) {
        let t = a.clock.seconds(origin);
        net.predict(&src.camera, &[&f.frame])?;
        inf.push((a.clock.seconds(origin) - t) * 1e3);
    }
    let mut adam = Adam::new(&vm, "seg.", AdamConfig::default())?;
    let batch: Vec<&LabeledFrame> = frames.iter().take(a.batch).collect();
    let imgs: Vec<_> = batch.iter().map(|f| &f.frame).collect();
    let tgt = targets(&batch, a.width, a.height)?;
    let mut steps = Vec::new();
    for _ in 0..a.steps {
        let t = Instant::now();
        sscnav_common::threads::on_compute_pool(|| -> Result<()> {
            let x = encode(cfg, &src.camera, &imgs)?;
            let logits = net.logits(&x, NormMode::Batch)?;
            let loss =
                sscnav_common::nets::ce_op::pixel_cross_entropy_weighted(&logits, &tgt, None)?;
            adam.backward_step(&loss)?;
            Ok(())
        })?;
        steps.push(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok((median(inf), median(steps)))
}
