//! Timing of the reference networks ([`ResUNet`] as completion and Q network): stock candle
//! vs the fast path in the same process, steps interleaved, medians reported.
//!
//! Batch 1 is timed as inference (eval forward); larger batches as one training step
//! (forward, loss, backward, AdamW).

use std::time::Instant;

use anyhow::{Context, Result};
use candle_core::{DType, Device, ModuleT, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sscnav_common::nets::loss::{
    pixel_cross_entropy, pixel_cross_entropy_reference, pixel_q_values,
};
use sscnav_common::nets::{ConvBackend, Preset, ResUNet, ResUNetConfig};

/// Which reference network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Net {
    /// 42 → 41 channels, per-pixel cross-entropy.
    Completion,
    /// 87 → 1 channel, squared TD-style error on one pixel action per sample.
    Q,
}

impl std::str::FromStr for Net {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "completion" => Ok(Net::Completion),
            "q" | "Q" => Ok(Net::Q),
            o => Err(format!("unknown net {o:?} (expected completion or q)")),
        }
    }
}

impl std::fmt::Display for Net {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Net::Completion => "completion",
            Net::Q => "q",
        })
    }
}

/// One timed configuration of one backend.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Timing {
    /// Network.
    pub net: Net,
    /// Input height = width.
    pub size: usize,
    /// Batch size.
    pub batch: usize,
    /// Compute threads of the process that timed it.
    pub threads: usize,
    /// "infer" or "train".
    pub step: String,
    /// "candle", "fast" or "pytorch".
    pub backend: String,
    /// Median over the timed iterations, milliseconds.
    pub median_ms: f64,
    /// Every timed iteration, milliseconds.
    pub samples_ms: Vec<f64>,
}

/// What to time in one process.
#[derive(Debug, Clone)]
pub struct Spec {
    /// Network.
    pub net: Net,
    /// Width preset.
    pub preset: Preset,
    /// Input height = width (multiple of 32).
    pub size: usize,
    /// Batch size (1 = inference, more = training step).
    pub batch: usize,
    /// Untimed iterations first.
    pub warmup: usize,
    /// Timed iterations.
    pub iters: usize,
    /// Run each step on the calling thread rather than on a worker of the compute pool
    /// ([`sscnav_common::threads::on_compute_pool`], what the processes do): to measure what
    /// running inside the pool gains with several threads.
    pub caller_thread: bool,
}

/// The step kind a batch size is timed as.
pub fn step_kind(batch: usize) -> &'static str {
    if batch == 1 { "infer" } else { "train" }
}

struct Runner {
    model: ResUNet,
    opt: Option<AdamW>,
    net: Net,
    backend: ConvBackend,
}

impl Runner {
    fn new(spec: &Spec, backend: ConvBackend) -> Result<Runner> {
        let cfg = match spec.net {
            Net::Completion => ResUNetConfig::completion(spec.preset, backend),
            Net::Q => ResUNetConfig::q(spec.preset, backend),
        };
        let vm = VarMap::new();
        let model = ResUNet::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
        let opt = if spec.batch > 1 {
            Some(AdamW::new(vm.all_vars(), ParamsAdamW::default())?)
        } else {
            None
        };
        Ok(Runner {
            model,
            opt,
            net: spec.net,
            backend,
        })
    }

    fn step(&mut self, data: &Data) -> Result<()> {
        match &mut self.opt {
            None => {
                let y = self.model.forward(&data.x)?;
                // Touch the result so nothing is left lazy.
                y.sum_all()?.to_scalar::<f32>()?;
            }
            Some(opt) => {
                let y = self.model.forward_t(&data.x, true)?;
                let loss = match self.net {
                    // Stock candle: the loss from stock ops too.
                    Net::Completion if self.backend == ConvBackend::Candle => {
                        pixel_cross_entropy_reference(&y, &data.labels)?
                    }
                    Net::Completion => pixel_cross_entropy(&y, &data.labels)?,
                    Net::Q => (pixel_q_values(&y, &data.actions)? - &data.q_target)?
                        .sqr()?
                        .mean_all()?,
                };
                opt.backward_step(&loss)?;
            }
        }
        Ok(())
    }
}

struct Data {
    x: Tensor,
    labels: Tensor,
    actions: Tensor,
    q_target: Tensor,
}

fn data(spec: &Spec, in_c: usize) -> Result<Data> {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.size as u64 * 1000 + spec.batch as u64);
    let (b, s) = (spec.batch, spec.size);
    let x: Vec<f32> = (0..b * in_c * s * s)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let labels: Vec<u32> = (0..b * s * s).map(|_| rng.random_range(0..41)).collect();
    let actions: Vec<u32> = (0..b)
        .map(|_| rng.random_range(0..(s * s) as u32))
        .collect();
    let q: Vec<f32> = (0..b).map(|_| rng.random_range(-1.0..1.0)).collect();
    let dev = Device::Cpu;
    Ok(Data {
        x: Tensor::from_vec(x, (b, in_c, s, s), &dev)?,
        labels: Tensor::from_vec(labels, (b, s, s), &dev)?,
        actions: Tensor::from_vec(actions, b, &dev)?,
        q_target: Tensor::from_vec(q, b, &dev)?,
    })
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// Time `spec` on every backend in `backends`, iterations interleaved (A, B, A, B, …).
pub fn measure(spec: &Spec, backends: &[ConvBackend], threads: usize) -> Result<Vec<Timing>> {
    let mut runners = backends
        .iter()
        .map(|&b| Runner::new(spec, b).map(|r| (b, r, Vec::new())))
        .collect::<Result<Vec<_>>>()?;
    let in_c = match spec.net {
        Net::Completion => sscnav_common::nets::unet::COMPLETION_IN_CHANNELS,
        Net::Q => sscnav_common::nets::unet::Q_IN_CHANNELS,
    };
    let d = data(spec, in_c)?;
    for it in 0..spec.warmup + spec.iters {
        for (b, r, samples) in runners.iter_mut() {
            let t = Instant::now();
            if spec.caller_thread {
                r.step(&d)
            } else {
                sscnav_common::threads::on_compute_pool(|| r.step(&d))
            }
            .with_context(|| format!("{} {:?} step", spec.net, b))?;
            if it >= spec.warmup {
                samples.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    Ok(runners
        .into_iter()
        .map(|(b, _, samples)| Timing {
            net: spec.net,
            size: spec.size,
            batch: spec.batch,
            threads,
            step: step_kind(spec.batch).to_string(),
            backend: match b {
                ConvBackend::Candle => "candle",
                ConvBackend::Fast => "fast",
            }
            .to_string(),
            median_ms: median(&samples),
            samples_ms: samples,
        })
        .collect())
}

/// Key of a table row.
pub type RowKey = (Net, usize, usize, usize);

/// Markdown table: one row per (net, size, batch, threads), one column per backend, and
/// the ratios candle/fast and fast/pytorch where both are present.
pub fn markdown_table(timings: &[Timing]) -> String {
    let mut keys: Vec<RowKey> = timings
        .iter()
        .map(|t| (t.net, t.size, t.batch, t.threads))
        .collect();
    keys.sort_by_key(|k| (k.0 as u8, k.1, k.2, k.3));
    keys.dedup();
    let get = |k: &RowKey, b: &str| {
        timings
            .iter()
            .find(|t| (t.net, t.size, t.batch, t.threads) == *k && t.backend == b)
            .map(|t| t.median_ms)
    };
    let fmt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.1}"));
    let ratio = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) if b > 0.0 => format!("{:.2}×", a / b),
        _ => "–".to_string(),
    };
    let mut out = String::from(
        "| net | size | batch | step | threads | candle ms | fast ms | pytorch ms | candle / fast | fast / pytorch |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for k in &keys {
        let (c, f, p) = (get(k, "candle"), get(k, "fast"), get(k, "pytorch"));
        out.push_str(&format!(
            "| {} | {}² | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            k.0,
            k.1,
            k.2,
            step_kind(k.2),
            k.3,
            fmt(c),
            fmt(f),
            fmt(p),
            ratio(c, f),
            ratio(f, p)
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measure_times_both_backends_and_the_table_has_their_ratio() {
        let spec = Spec {
            net: Net::Q,
            preset: Preset::Default,
            size: 32,
            batch: 2,
            warmup: 0,
            iters: 1,
            caller_thread: false,
        };
        let t = measure(&spec, &[ConvBackend::Candle, ConvBackend::Fast], 1).unwrap();
        assert_eq!(t.len(), 2);
        assert!(
            t.iter()
                .all(|t| t.samples_ms.len() == 1 && t.median_ms > 0.0 && t.step == "train")
        );
        let table = markdown_table(&t);
        assert_eq!(table.lines().count(), 3);
        assert!(table.contains("| q | 32² | 2 | train | 1 |"));
        assert!(table.lines().nth(2).unwrap().contains('×'));
    }

    #[test]
    fn median_of_even_and_odd_counts() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    }
}
