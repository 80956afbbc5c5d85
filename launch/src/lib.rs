//! The `launch` process.

use clap::Parser;

/// Command line of `launch`.
#[derive(Debug, Parser)]
#[command(name = "launch", version, about)]
pub struct Cli {
    /// Compute threads for this process.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

/// Run the process.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    sscnav_common::threads::init_logging();
    sscnav_common::threads::set_compute_threads(cli.threads);
    Ok(())
}
