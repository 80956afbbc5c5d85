//! `completion-server request`: a client of a running server, for smoke tests and the
//! `bench-serve` clients. Sends seeded observed maps one at a time, prints one line per
//! answer (or, with `--json`, a summary line with every latency).

use std::io::Write;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sscnav_common::ipc::RunPrefix;
use sscnav_common::ipc::completion_client::CompletionClient;
use sscnav_common::labels::{NUM_CHANNELS, UNKNOWN_CHANNEL};
use sscnav_common::nets::Preset;

/// Options of `request`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The run's iceoryx2 isolation prefix.
    #[arg(long)]
    pub prefix: RunPrefix,
    /// The run's name.
    #[arg(long)]
    pub run: String,
    /// Map size of the server's preset: default (64²) or paper (128²).
    #[arg(long, default_value = "default")]
    pub preset: Preset,
    /// Measured requests.
    #[arg(long, default_value_t = 10)]
    pub count: usize,
    /// Unmeasured requests first.
    #[arg(long, default_value_t = 0)]
    pub warmup: usize,
    /// Seed of the maps (map i uses seed + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The number put in the requests' `client` field.
    #[arg(long, default_value_t = 0)]
    pub client: u32,
    /// Longest wait for one answer (ms).
    #[arg(long, default_value_t = 30_000)]
    pub timeout_ms: u64,
    /// Longest wait for a server to appear (ms).
    #[arg(long, default_value_t = 60_000)]
    pub wait_server_ms: u64,
    /// Start the measured requests at this Unix time in ms (several clients at once).
    #[arg(long)]
    pub start_at_ms: Option<u64>,
    /// No line per answer.
    #[arg(long)]
    pub quiet: bool,
    /// Print a JSON summary line: client, latencies (µs), start and end (Unix ms).
    #[arg(long)]
    pub json: bool,
}

/// A seeded observed map: 8 × 8-cell blocks of one random label each, about half unknown.
pub fn sample_observed_map(seed: u64, cells: usize) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let blocks = cells.div_ceil(8);
    let labels: Vec<u8> = (0..blocks * blocks)
        .map(|_| {
            if rng.random_bool(0.5) {
                UNKNOWN_CHANNEL as u8
            } else {
                rng.random_range(0..(NUM_CHANNELS - 1) as u8)
            }
        })
        .collect();
    (0..cells * cells)
        .map(|i| labels[(i / cells / 8) * blocks + (i % cells) / 8])
        .collect()
}

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

/// Run `request`.
pub fn run(args: Args) -> Result<()> {
    let cells = args.preset.map_cells();
    let mut client = CompletionClient::connect(
        &args.prefix,
        &args.run,
        cells,
        Duration::from_millis(args.timeout_ms),
    )?
    .with_client_number(args.client);
    client
        .wait_for_server(Duration::from_millis(args.wait_server_ms))
        .context("waiting for the completion server")?;
    for i in 0..args.warmup {
        client.request(&sample_observed_map(args.seed + i as u64, cells), 1)?;
    }
    if let Some(t) = args.start_at_ms {
        let now = unix_ms();
        if t > now {
            std::thread::sleep(Duration::from_millis(t - now));
        }
    }
    let start = unix_ms();
    let mut latencies = Vec::with_capacity(args.count);
    let mut stdout = std::io::stdout();
    for i in 0..args.count {
        let map = sample_observed_map(args.seed + (args.warmup + i) as u64, cells);
        let t0 = Instant::now();
        let out = client.request(&map, 1)?;
        let us = t0.elapsed().as_micros() as u64;
        latencies.push(us);
        if !args.quiet {
            let mean_conf = out.confidence.iter().sum::<f32>() / out.confidence.len() as f32;
            writeln!(
                stdout,
                "answered {i} in {:.2} ms (mean confidence {mean_conf:.4})",
                us as f64 / 1e3
            )?;
            stdout.flush()?;
        }
    }
    let end = unix_ms();
    if args.json {
        let line = serde_json::json!({
            "client": args.client,
            "latencies_us": latencies,
            "start_unix_ms": start,
            "end_unix_ms": end,
        });
        writeln!(stdout, "{line}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_maps_are_seeded_and_valid() {
        let a = sample_observed_map(3, 64);
        assert_eq!(a, sample_observed_map(3, 64));
        assert_ne!(a, sample_observed_map(4, 64));
        assert_eq!(a.len(), 4096);
        assert!(a.iter().all(|&l| usize::from(l) <= UNKNOWN_CHANNEL));
        let unknown = a
            .iter()
            .filter(|&&l| usize::from(l) == UNKNOWN_CHANNEL)
            .count();
        assert!(unknown > 1000 && unknown < 3100, "{unknown}");
    }
}
