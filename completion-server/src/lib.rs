//! The `completion-server` process: serves map completion and confidence to the actors
//! over iceoryx2 (`serve`), and the tools around its networks, such as `bench-nets` and
//! `bench-serve`.
//!
//! `main.rs` only parses the command line and calls [`run`], which tests call too.
//!
//! | module | what is inside |
//! |---|---|
//! | [`cli`] | command line, one file per subcommand |
//! | [`netbench`] | timing of the reference networks (stock candle vs fast path) |
//! | [`serve`] | the serving core: batching requests, answering, waking clients, the WaitSet loop |

pub mod cli;
pub mod netbench;
pub mod serve;

pub use cli::{Cli, Command};

/// Run the completion-server CLI.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    sscnav_common::threads::init_logging();
    let _threads = sscnav_common::threads::set_compute_threads(cli.threads);
    cli::dispatch(cli.command)
}
