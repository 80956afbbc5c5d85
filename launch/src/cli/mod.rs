//! Command line of `launch`: one file per subcommand.

pub mod bench;
pub mod bench_probe;
pub mod eval;
pub mod status;
pub mod train;

use clap::{Parser, Subcommand};

/// Command line of `launch`.
#[derive(Debug, Parser)]
#[command(
    name = "launch",
    version,
    about = "Spawns, supervises and reports a distributed sscnav-rs run (completion server, learner, actors).",
    arg_required_else_help = true
)]
pub struct Cli {
    /// Compute threads of launch itself (default: RAYON_NUM_THREADS if set, else 1); the
    /// children get theirs from the run file.
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run (or resume) a training run described by a run file.
    Train(train::Args),
    /// Greedy evaluation of a run's Q-network on held-out episodes (Table I format).
    Eval(eval::Args),
    /// Print a run's progress from its run directory.
    Status(status::Args),
    /// Benchmark the distributed system with the learner training: env steps/s, learner
    /// updates/s, sampled and received transitions/s for 1, 2, 4 actors, served and local
    /// completions (markdown table).
    Bench(bench::Args),
    /// The echo side of the bench's transport probe (spawned by `launch bench`).
    #[command(hide = true)]
    BenchProbe(bench_probe::Args),
}

/// Run the process.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    sscnav_common::threads::init_logging();
    let _threads = sscnav_common::threads::set_compute_threads(cli.threads);
    match cli.command {
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Status(a) => status::run(a),
        Command::Bench(a) => bench::run(a),
        Command::BenchProbe(a) => bench_probe::run(a),
    }
}
