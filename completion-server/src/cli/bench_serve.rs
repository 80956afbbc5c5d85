//! `completion-server bench-serve`: requests/s and latency percentiles of a served
//! completion for 1, 2 and 4 concurrent client processes, at max-batch 1 and 8 side by side.
//!
//! The parent writes an untrained checkpoint (weights do not change the timing) to a temp
//! directory, spawns `serve` (this binary) once per max-batch value (all up front, idle
//! while not measured, so a row's columns are measured back to back), and for each client
//! count spawns that many `request --json` processes that start their measured requests at
//! the same wall-clock time. Throughput is all measured requests over the span from the
//! first client's start to the last client's end, summed over the rounds.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use sscnav_common::completion::{CompletionConfig, CompletionNets};
use sscnav_common::ipc::completion_client::CompletionClient;
use sscnav_common::ipc::{RunPrefix, remove_run_files};
use sscnav_common::nets::{ConvBackend, Preset};

use super::request::sample_observed_map;

/// Options of `bench-serve`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Network widths and map size.
    #[arg(long, default_value = "default")]
    pub preset: Preset,
    /// Convolution kernels of the server.
    #[arg(long, default_value = "fast")]
    pub backend: ConvBackend,
    /// Concurrent client counts (one row each).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    pub clients: Vec<usize>,
    /// Server max-batch values (one column group each).
    #[arg(long, value_delimiter = ',', default_value = "1,8")]
    pub max_batches: Vec<usize>,
    /// Measured requests per client (split over the rounds).
    #[arg(long, default_value_t = 60)]
    pub requests: usize,
    /// Rounds: each round measures every max-batch value once per client count, in turn, so
    /// the machine's load drift spreads over the columns alike.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// Unmeasured requests per client first.
    #[arg(long, default_value_t = 3)]
    pub warmup: usize,
    /// Compute threads of the server.
    #[arg(long, default_value_t = 1)]
    pub server_threads: usize,
    /// Write each server's debug log (one line per batch: size, ms, backlog) to
    /// `DIR/server-mb<B>.log`.
    #[arg(long)]
    pub server_log_dir: Option<PathBuf>,
}

/// One table cell group: throughput and latency percentiles.
#[derive(Debug, Clone, Copy)]
struct Row {
    rps: f64,
    p50: f64,
    p90: f64,
    p99: f64,
}

/// Removes the temp directory and the run's iceoryx2 files when dropped.
#[derive(Debug)]
struct CleanUp {
    dir: PathBuf,
    prefix: RunPrefix,
    children: Vec<Child>,
}

impl Drop for CleanUp {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
        let _ = remove_run_files(&self.prefix);
    }
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[k] as f64 / 1e3
}

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

/// Ask `child` to stop with SIGTERM and wait up to 20 s (then SIGKILL).
pub fn terminate(child: &mut Child) -> Result<std::process::ExitStatus> {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Some(s) = child.try_wait()? {
            return Ok(s);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            bail!("server {} ignored SIGTERM for 20 s", child.id());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn exe() -> Result<PathBuf> {
    std::env::current_exe().context("locating this binary")
}

fn preset_name(p: Preset) -> &'static str {
    match p {
        Preset::Default => "default",
        Preset::Paper => "paper",
    }
}

fn backend_name(b: ConvBackend) -> &'static str {
    match b {
        ConvBackend::Fast => "fast",
        ConvBackend::Candle => "candle",
    }
}

fn spawn_server(
    args: &Args,
    prefix: &RunPrefix,
    run: &str,
    weights: &Path,
    mb: usize,
) -> Result<Child> {
    let mut cmd = Command::new(exe()?);
    cmd.args(["--threads", &args.server_threads.to_string(), "serve"])
        .args(["--prefix", prefix.as_str(), "--run", run])
        .arg("--weights")
        .arg(weights)
        .args(["--preset", preset_name(args.preset)])
        .args(["--backend", backend_name(args.backend)])
        .args(["--max-batch", &mb.to_string()])
        .env("NO_COLOR", "1")
        .stdout(Stdio::null());
    match &args.server_log_dir {
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let path = dir.join(format!("server-mb{mb}.log"));
            let log = std::fs::File::create(&path)
                .with_context(|| format!("creating {}", path.display()))?;
            cmd.env("RUST_LOG", "debug").stderr(Stdio::from(log));
        }
        None => {
            cmd.env("RUST_LOG", "warn");
        }
    }
    cmd.spawn().context("spawning the server")
}

/// Latencies (µs) of measured requests and the wall time they spanned (ms).
#[derive(Debug, Clone, Default)]
struct Sample {
    latencies: Vec<u64>,
    span_ms: u64,
}

impl Sample {
    fn row(&self) -> Row {
        let mut all = self.latencies.clone();
        all.sort_unstable();
        Row {
            rps: all.len() as f64 / (self.span_ms.max(1) as f64 / 1e3),
            p50: percentile(&all, 0.5),
            p90: percentile(&all, 0.9),
            p99: percentile(&all, 0.99),
        }
    }
}

/// Run `clients` request processes (`count` measured requests each) against run `run` and
/// collect their latencies.
fn measure(
    args: &Args,
    prefix: &RunPrefix,
    run: &str,
    clients: usize,
    count: usize,
) -> Result<Sample> {
    let start_at = unix_ms() + 1500 + 300 * clients as u64;
    let mut procs = Vec::new();
    for c in 0..clients {
        let child = Command::new(exe()?)
            .args(["--threads", "1", "request"])
            .args(["--prefix", prefix.as_str(), "--run", run])
            .args(["--preset", preset_name(args.preset)])
            .args(["--count", &count.to_string()])
            .args(["--warmup", &args.warmup.to_string()])
            .args(["--seed", &(1000 * c as u64).to_string()])
            .args(["--client", &c.to_string()])
            .args(["--start-at-ms", &start_at.to_string()])
            .args(["--quiet", "--json"])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .spawn()
            .context("spawning a client")?;
        procs.push(child);
    }
    let mut all = Vec::new();
    let (mut first, mut last) = (u64::MAX, 0u64);
    for p in procs {
        let out = p.wait_with_output()?;
        if !out.status.success() {
            bail!("a bench client failed: {}", out.status);
        }
        let text = String::from_utf8_lossy(&out.stdout);
        let line = text
            .lines()
            .last()
            .context("a bench client printed nothing")?;
        let v: serde_json::Value = serde_json::from_str(line)
            .with_context(|| format!("parsing a client's summary {line:?}"))?;
        let lat = v["latencies_us"].as_array().context("latencies_us")?;
        all.extend(lat.iter().filter_map(|x| x.as_u64()));
        first = first.min(v["start_unix_ms"].as_u64().context("start_unix_ms")?);
        last = last.max(v["end_unix_ms"].as_u64().context("end_unix_ms")?);
    }
    Ok(Sample {
        latencies: all,
        span_ms: last.saturating_sub(first),
    })
}

/// Run `bench-serve` and print the markdown table.
pub fn run(args: Args) -> Result<()> {
    if args.clients.is_empty()
        || args.max_batches.is_empty()
        || args.requests == 0
        || args.rounds == 0
    {
        bail!("--clients, --max-batches, --requests and --rounds must not be empty / zero");
    }
    let cells = args.preset.map_cells();
    let prefix = RunPrefix::unique("benchserve");
    let dir = std::env::temp_dir().join(format!("sscnav-bench-serve-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut guard = CleanUp {
        dir: dir.clone(),
        prefix: prefix.clone(),
        children: Vec::new(),
    };
    let cfg = CompletionConfig {
        preset: args.preset,
        cells,
        backend: args.backend,
    };
    let weights = dir.join("untrained.safetensors");
    let (nets, varmap) = CompletionNets::init(&cfg)?;
    nets.save(&varmap, &weights, &BTreeMap::new())?;

    // The compute bound: in-process inference, this process's thread count.
    let mut compute = Vec::new();
    for b in [1usize, 4] {
        let maps: Vec<u8> = (0..b)
            .flat_map(|i| sample_observed_map(i as u64, cells))
            .collect();
        nets.complete(&maps, b)?;
        let t0 = Instant::now();
        let reps = 3;
        for _ in 0..reps {
            nets.complete(&maps, b)?;
        }
        compute.push((b, t0.elapsed().as_secs_f64() * 1e3 / (reps * b) as f64));
    }

    // One server per max-batch value, all started first and idle while another is measured,
    // so the columns of a row are measured back to back (the machine's load drifts).
    for &mb in &args.max_batches {
        let run = format!("bench-mb{mb}");
        guard
            .children
            .push(spawn_server(&args, &prefix, &run, &weights, mb)?);
        let mut probe = CompletionClient::connect(&prefix, &run, cells, Duration::from_secs(60))?;
        probe.wait_for_server(Duration::from_secs(120))?;
    }
    let per_round = args.requests.div_ceil(args.rounds);
    let mut samples: BTreeMap<(usize, usize), Sample> = BTreeMap::new();
    for &c in &args.clients {
        for round in 0..args.rounds {
            for &mb in &args.max_batches {
                let s = measure(&args, &prefix, &format!("bench-mb{mb}"), c, per_round)?;
                let row = s.row();
                eprintln!(
                    "round {round}, max-batch {mb}, {c} client(s): {:.1} req/s, p50 {:.2} ms",
                    row.rps, row.p50
                );
                let acc = samples.entry((c, mb)).or_default();
                acc.latencies.extend(s.latencies);
                acc.span_ms += s.span_ms;
            }
        }
    }
    let table: BTreeMap<(usize, usize), Row> = samples.iter().map(|(k, s)| (*k, s.row())).collect();
    for mut server in std::mem::take(&mut guard.children) {
        let status = terminate(&mut server)?;
        if !status.success() {
            bail!("a server exited with {status} on SIGTERM");
        }
    }

    println!(
        "completion server, preset {}, {cells}² maps, backend {}, server threads {}, {} measured requests per client in {} rounds\n",
        preset_name(args.preset),
        backend_name(args.backend),
        args.server_threads,
        per_round * args.rounds,
        args.rounds
    );
    let mut head = String::from("| clients |");
    let mut rule = String::from("|---|");
    for mb in &args.max_batches {
        head.push_str(&format!(
            " max-batch {mb}: req/s | p50 ms | p90 ms | p99 ms |"
        ));
        rule.push_str("---|---|---|---|");
    }
    println!("{head}\n{rule}");
    for &c in &args.clients {
        let mut line = format!("| {c} |");
        for &mb in &args.max_batches {
            let r = table[&(c, mb)];
            line.push_str(&format!(
                " {:.1} | {:.2} | {:.2} | {:.2} |",
                r.rps, r.p50, r.p90, r.p99
            ));
        }
        println!("{line}");
    }
    println!();
    for (b, ms) in compute {
        println!("in-process `complete`, batch {b}: {ms:.2} ms per map");
    }
    drop(guard);
    Ok(())
}
