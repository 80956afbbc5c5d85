//! `completion-server bench-nets`: stock candle vs fast path on the reference networks.
//!
//! candle fixes its thread count once per process, so the parent runs every thread count
//! in a child process of this binary (`RAYON_NUM_THREADS=<n> … bench-nets --child`), which
//! prints its timings as JSON lines; the parent prints the markdown table.

use std::io::Write;
use std::path::PathBuf;
use std::process::Command;

use anyhow::{Context, Result, bail};
use sscnav_common::nets::{ConvBackend, Preset};

use crate::netbench::{Net, Spec, Timing, markdown_table, measure};

/// Options of `bench-nets`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Networks to time.
    #[arg(long, value_delimiter = ',', default_value = "completion,q")]
    pub nets: Vec<Net>,
    /// Input sizes (height = width, multiples of 32).
    #[arg(long, value_delimiter = ',', default_value = "64,128")]
    pub sizes: Vec<usize>,
    /// Batch sizes: 1 is timed as inference, larger as a training step.
    #[arg(long, value_delimiter = ',', default_value = "1,8,32")]
    pub batches: Vec<usize>,
    /// Thread counts (one child process each).
    #[arg(long = "thread-counts", value_delimiter = ',', default_value = "1,2")]
    pub thread_counts: Vec<usize>,
    /// Backends to time.
    #[arg(long, value_delimiter = ',', default_value = "candle,fast")]
    pub backends: Vec<ConvBackend>,
    /// Network widths.
    #[arg(long, default_value = "default")]
    pub preset: Preset,
    /// Untimed iterations per row and backend.
    #[arg(long, default_value_t = 1)]
    pub warmup: usize,
    /// Timed iterations per row and backend (the table shows the median).
    #[arg(long, default_value_t = 5)]
    pub iters: usize,
    /// Timings (JSON lines) to add to the table: `bench/pytorch_nets.py --json` output for
    /// the PyTorch column, or `--json` output of an earlier run. Repeatable.
    #[arg(long)]
    pub pytorch: Vec<PathBuf>,
    /// Time nothing: only print the table of the `--pytorch` files.
    #[arg(long)]
    pub table_only: bool,
    /// Also write every timing here as JSON lines.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Run the timed steps on the calling thread instead of a worker of the compute pool
    /// (how every step ran before the processes moved their compute into the pool; compare
    /// with 2 threads).
    #[arg(long)]
    pub caller_thread: bool,
    /// Internal: time in this process and print JSON lines.
    #[arg(long, hide = true)]
    pub child: bool,
}

/// Run `bench-nets`.
pub fn run(args: Args) -> Result<()> {
    for &s in &args.sizes {
        if s == 0 || s % 32 != 0 {
            bail!("--sizes: {s} is not a positive multiple of 32");
        }
    }
    if args.iters == 0 {
        bail!("--iters must be at least 1");
    }
    if args.child {
        return run_child(&args);
    }
    let mut timings = Vec::new();
    let counts: &[usize] = if args.table_only {
        &[]
    } else {
        &args.thread_counts
    };
    for &t in counts {
        timings.extend(spawn_child(&args, t)?);
    }
    for p in &args.pytorch {
        timings.extend(read_jsonl(p)?);
    }
    if let Some(p) = &args.json {
        let mut f =
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?;
        for t in timings.iter().filter(|t| t.backend != "pytorch") {
            writeln!(f, "{}", serde_json::to_string(t)?)?;
        }
    }
    println!(
        "preset {:?}, warm-up {}, median of {} iterations (steps of all backends interleaved)\n",
        args.preset, args.warmup, args.iters
    );
    print!("{}", markdown_table(&timings));
    Ok(())
}

fn run_child(args: &Args) -> Result<()> {
    let threads = candle_core::utils::get_num_threads();
    let out = std::io::stdout();
    for &net in &args.nets {
        for &size in &args.sizes {
            for &batch in &args.batches {
                let spec = Spec {
                    net,
                    preset: args.preset,
                    size,
                    batch,
                    warmup: args.warmup,
                    iters: args.iters,
                    caller_thread: args.caller_thread,
                };
                tracing::info!("timing {net} {size}² batch {batch} on {threads} thread(s)");
                for t in measure(&spec, &args.backends, threads)? {
                    let mut o = out.lock();
                    writeln!(o, "{}", serde_json::to_string(&t)?)?;
                    o.flush()?;
                }
            }
        }
    }
    Ok(())
}

fn spawn_child(args: &Args, threads: usize) -> Result<Vec<Timing>> {
    let exe = std::env::current_exe().context("locating this executable")?;
    let list = |v: &[usize]| v.iter().map(usize::to_string).collect::<Vec<_>>().join(",");
    let nets = args
        .nets
        .iter()
        .map(Net::to_string)
        .collect::<Vec<_>>()
        .join(",");
    let backends = args
        .backends
        .iter()
        .map(|b| match b {
            ConvBackend::Candle => "candle",
            ConvBackend::Fast => "fast",
        })
        .collect::<Vec<_>>()
        .join(",");
    let preset = match args.preset {
        Preset::Default => "default",
        Preset::Paper => "paper",
    };
    let output = Command::new(exe)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .args(["--threads", &threads.to_string(), "bench-nets", "--child"])
        .args([
            "--nets",
            &nets,
            "--sizes",
            &list(&args.sizes),
            "--batches",
            &list(&args.batches),
        ])
        .args(["--backends", &backends, "--preset", preset])
        .args([
            "--warmup",
            &args.warmup.to_string(),
            "--iters",
            &args.iters.to_string(),
        ])
        .args(args.caller_thread.then_some("--caller-thread"))
        .stderr(std::process::Stdio::inherit())
        .output()
        .context("running the bench-nets child process")?;
    if !output.status.success() {
        bail!(
            "bench-nets child with {threads} thread(s) failed: {}",
            output.status
        );
    }
    parse_jsonl(&String::from_utf8_lossy(&output.stdout), "child output")
}

fn parse_jsonl(text: &str, what: &str) -> Result<Vec<Timing>> {
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l).with_context(|| format!("{what}, line {}: {l}", i + 1))
        })
        .collect()
}

fn read_jsonl(p: &PathBuf) -> Result<Vec<Timing>> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    parse_jsonl(&text, &p.display().to_string())
}
