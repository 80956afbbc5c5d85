//! `completion-server serve`: answer completion requests of one run over iceoryx2.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use sscnav_common::completion::{CompletionConfig, CompletionNets};
use sscnav_common::ipc::RunPrefix;
use sscnav_common::nets::{ConvBackend, Preset};
use tracing::info;

use crate::serve::Server;

/// Options of `serve`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The run's iceoryx2 isolation prefix (every process of the run uses the same).
    #[arg(long)]
    pub prefix: RunPrefix,
    /// The run's name (service names are `sscnav/<run>/completion…`).
    #[arg(long)]
    pub run: String,
    /// Completion + confidence checkpoint (safetensors, written by training or `CompletionNets::save`).
    #[arg(long)]
    pub weights: PathBuf,
    /// Network widths and map size: default (64² maps) or paper (128²).
    #[arg(long, default_value = "default")]
    pub preset: Preset,
    /// Most maps per network call (requests queued by all clients are batched up to this).
    #[arg(long, default_value_t = 8)]
    pub max_batch: usize,
    /// Convolution kernels.
    #[arg(long, default_value = "fast")]
    pub backend: ConvBackend,
    /// Longest wait for a wake-up before the queue is looked at anyway (ms).
    #[arg(long, default_value_t = 100)]
    pub wait_timeout_ms: u64,
}

/// Run `serve` until SIGINT / SIGTERM.
pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(args.max_batch >= 1, "--max-batch must be at least 1");
    let cfg = CompletionConfig {
        preset: args.preset,
        cells: args.preset.map_cells(),
        backend: args.backend,
    };
    let (nets, _varmap) = CompletionNets::load(&cfg, &args.weights).with_context(|| {
        format!(
            "loading the completion checkpoint {}",
            args.weights.display()
        )
    })?;
    let mut server = Server::open(&args.prefix, &args.run, nets, args.max_batch)
        .with_context(|| format!("opening the completion services of run {:?}", args.run))?;
    let served = server.run(Duration::from_millis(args.wait_timeout_ms.max(1)));
    let s = server.stats();
    // The last process of the prefix (a standalone server) removes its files; under launch
    // the others are still there and launch removes them at the end.
    drop(server);
    match sscnav_common::ipc::node::remove_run_files_if_unused(&args.prefix) {
        Ok(0) => {}
        Ok(n) => info!(
            files = n,
            "removed the prefix's files (no other process uses it)"
        ),
        Err(e) => tracing::warn!("removing the files of prefix {}: {e}", args.prefix),
    }
    let reason = served?;
    info!(
        ?reason,
        requests = s.requests,
        answered = s.answered,
        refused = s.refused,
        undelivered = s.undelivered,
        batches = s.batches,
        "completion server stopped"
    );
    Ok(())
}
