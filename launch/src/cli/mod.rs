//! Command line of `launch`: one file per subcommand.

pub mod actors;
pub mod bench;
pub mod bench_bridge;
pub mod bench_probe;
pub mod bridge;
pub mod certs;
pub mod eval;
pub mod export_run;
pub mod report;
pub mod report_dirs;
pub mod status;
pub mod train;
pub mod validate;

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
    /// The actor-host part of a run across hosts: a bridge to the head (`launch train
    /// --listen`) and this host's actors.
    Actors(actors::Args),
    /// Issue an actor host its TLS certificate of a run's own authority (for `launch actors
    /// --connect tls/… --certs DIR`).
    Certs(certs::Args),
    /// Greedy evaluation of a run's Q-network on held-out episodes (Table I format).
    Eval(eval::Args),
    /// Evaluate a run's learner snapshots on its validation episodes (the validation curve
    /// and the chosen snapshot; `[validation]` in the run file).
    Validate(validate::Args),
    /// The Table I comparison of trained runs (each's validation-chosen snapshot) beside the
    /// baselines on held-out episodes, with bootstrap intervals, and every run's curve.
    Report(report::Args),
    /// Copy a trained run's record (relative run file, validation curve, the chosen
    /// snapshot, metrics, plots) into a small directory that can be committed and reported.
    ExportRun(export_run::Args),
    /// Print a run's progress from its run directory.
    Status(status::Args),
    /// Benchmark the distributed system with the learner training: env steps/s, learner
    /// updates/s, sampled and received transitions/s for 1, 2, 4 actors, served and local
    /// completions (markdown table).
    Bench(bench::Args),
    /// Benchmark the bridge between hosts: latency p50 / p99 and messages/s, MB/s of
    /// transitions through two real bridges over Zenoh on 127.0.0.1, beside the same-host
    /// path, with and without link compression, and over mutual TLS (markdown table).
    BenchBridge(bench_bridge::Args),
    /// The echo side of the bench's transport probe (spawned by `launch bench`).
    #[command(hide = true)]
    BenchProbe(bench_probe::Args),
    /// Forward a run's services between this host and Zenoh (spawned by `launch train
    /// --listen` on the head and by `launch actors` on actor hosts).
    #[command(hide = true)]
    Bridge(bridge::Args),
}

/// Run the process.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    sscnav_common::threads::init_logging();
    let _threads = sscnav_common::threads::set_compute_threads(cli.threads);
    match cli.command {
        Command::Train(a) => train::run(a),
        Command::Actors(a) => actors::run(a),
        Command::Certs(a) => certs::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Status(a) => status::run(a),
        Command::Report(a) => report::run(a),
        Command::Validate(a) => validate::run(a),
        Command::ExportRun(a) => export_run::run(a),
        Command::Bench(a) => bench::run(a),
        Command::BenchBridge(a) => bench_bridge::run(a),
        Command::BenchProbe(a) => bench_probe::run(a),
        Command::Bridge(a) => bridge::run(a),
    }
}
