//! The `completion-server` process.

use clap::Parser;

/// Command line of `completion-server`.
#[derive(Debug, Parser)]
#[command(name = "completion-server", version, about)]
pub struct Cli {
    /// Compute threads for this process (default: RAYON_NUM_THREADS if set, else 1).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Run the process.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    sscnav_common::threads::init_logging();
    let _threads = sscnav_common::threads::set_compute_threads(cli.threads);
    Ok(())
}
