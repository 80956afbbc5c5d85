//! Command line of the `completion-server` binary, one file per subcommand.

use clap::{Parser, Subcommand};

pub mod bench_conv;
pub mod bench_nets;
pub mod bench_segmentation;
pub mod bench_serve;
pub mod eval;
pub mod eval_segmentation;
pub mod request;
pub mod serve;
pub mod train;
pub mod train_segmentation;
pub mod tune_prior;

/// sscnav-rs completion server: map completion / confidence networks and their tools.
#[derive(Debug, Parser)]
#[command(name = "completion-server", version, about)]
pub struct Cli {
    /// Compute threads for this process (sets RAYON_NUM_THREADS before any numeric work;
    /// default: RAYON_NUM_THREADS if set, else 1).
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Time the completion and Q networks: stock candle vs the fast path (markdown table).
    BenchNets(bench_nets::Args),
    /// Time one convolution layer, forward and backward (GFLOP/s).
    BenchConv(bench_conv::Args),
    /// Time the segmentation network: inference per frame and a training step, fast vs candle.
    BenchSegmentation(bench_segmentation::Args),
    /// Train the completion network (stage 1; resumable).
    TrainCompletion(train::Args),
    /// Train the confidence network with the completion frozen (stage 2; resumable).
    TrainConfidence(train::Args),
    /// Train the RGB-D segmentation network on frames of the training houses (resumable).
    TrainSegmentation(train_segmentation::Args),
    /// Evaluate the segmentation network on held-out houses (IoU per class, mIoU, time).
    EvalSegmentation(eval_segmentation::Args),
    /// Choose the logit adjustment τ on training houses; write the adjusted weights.
    TunePrior(tune_prior::Args),
    /// Evaluate completion (IoU vs baselines) and confidence (ECE, AUROC vs binary).
    Eval(eval::Args),
    /// Serve completions of one run over iceoryx2 until SIGINT / SIGTERM.
    Serve(serve::Args),
    /// Send seeded maps to a running server (smoke test, bench client).
    Request(request::Args),
    /// Requests/s and latency percentiles of a served completion, 1/2/4 clients, max-batch 1 vs 8.
    BenchServe(bench_serve::Args),
}

/// Run one subcommand.
pub fn dispatch(command: Command) -> anyhow::Result<()> {
    match command {
        Command::BenchNets(args) => bench_nets::run(args),
        Command::BenchConv(args) => bench_conv::run(args),
        Command::BenchSegmentation(args) => bench_segmentation::run(args),
        Command::TrainCompletion(args) => train::run(crate::training::Stage::Completion, args),
        Command::TrainConfidence(args) => train::run(crate::training::Stage::Confidence, args),
        Command::TrainSegmentation(args) => train_segmentation::run(args),
        Command::EvalSegmentation(args) => eval_segmentation::run(args),
        Command::TunePrior(args) => tune_prior::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Request(args) => request::run(args),
        Command::BenchServe(args) => bench_serve::run(args),
    }
}
