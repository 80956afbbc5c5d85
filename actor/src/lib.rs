//! The `actor` process: steps simulated houses. In this crate also live the tools a researcher
//! uses on the world itself: house statistics and export, episode files, pictures, benchmarks.
//!
//! `main.rs` only parses the command line and calls [`run`], which tests call too.

pub mod agents;
pub mod cli;
pub mod eval;
pub mod training;

pub use cli::{Cli, Command};

/// Run the actor CLI.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    sscnav_common::threads::init_logging();
    if !matches!(cli.command, Command::Run(_)) {
        sscnav_common::threads::set_compute_threads(cli.threads);
    }
    cli::dispatch(cli.command, cli.threads)
}
