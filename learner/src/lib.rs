//! The `learner` process: receives every actor's transitions over iceoryx2 into a replay
//! buffer, runs double-DQN updates ([`sscnav_common::dqn`]), broadcasts the online network's
//! weights, checkpoints atomically and resumes from its checkpoint.
//!
//! `main.rs` only parses the command line and calls [`run`], which tests call too.
//!
//! | file | what is inside |
//! |---|---|
//! | [`train_loop`] | the event-driven loop: drain transitions, update, publish, checkpoint, exit |
//! | [`ports`] | the iceoryx2 ports of the learner |
//! | [`metrics`] | `metrics.jsonl`: one line per window of updates |
//!
//! ```text
//! learner --run-file F --run-dir D --prefix P [--threads N]
//! ```
//! writes `D/learner/checkpoint.safetensors` and `D/learner/metrics.jsonl`, resumes from the
//! checkpoint when it exists, and exits 0 when `learner.total_updates` is reached or on
//! SIGINT / SIGTERM (after writing a checkpoint).

pub mod demos;
pub mod metrics;
pub mod ports;
pub mod train_loop;

use std::path::PathBuf;

use clap::Parser;

/// Command line of `learner`.
#[derive(Debug, Parser)]
#[command(name = "learner", version, about, arg_required_else_help = true)]
pub struct Cli {
    /// The run file (TOML).
    #[arg(long)]
    pub run_file: PathBuf,
    /// The run directory (the learner writes under `<run-dir>/learner/`).
    #[arg(long)]
    pub run_dir: PathBuf,
    /// The run's iceoryx2 isolation prefix (`[A-Za-z0-9_-]`, ≤ 40 characters).
    #[arg(long)]
    pub prefix: String,
    /// Compute threads (default: the run file's `learner.threads`).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Run the process.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    sscnav_common::threads::init_logging();
    let rf = sscnav_common::runfile::RunFile::load(&cli.run_file)?;
    let threads = sscnav_common::threads::set_compute_threads(Some(
        cli.threads.unwrap_or(rf.learner.threads),
    ));
    let prefix = sscnav_common::ipc::RunPrefix::new(&cli.prefix)?;
    let summary = train_loop::run(&train_loop::LearnerOptions {
        run_file: rf,
        run_file_path: cli.run_file.clone(),
        run_dir: cli.run_dir,
        prefix,
        threads,
    })?;
    tracing::info!(
        "learner done: {} updates, {} transitions received ({} lost), {}",
        summary.updates,
        summary.transitions,
        summary.lost,
        summary.reason
    );
    Ok(())
}
