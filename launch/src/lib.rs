//! The `launch` process. Its subcommands arrive with the distributed actor-learner issue; today
//! the binary only answers `--help` and `--version`.

use clap::Parser;

/// Command line of `launch`.
#[derive(Debug, Parser)]
#[command(name = "launch", version, about, arg_required_else_help = true)]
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
