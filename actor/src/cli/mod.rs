//! Command line of the `actor` binary, one file per subcommand.

use clap::{Parser, Subcommand};

pub mod bench;
pub mod bench_agents;
pub mod bench_run;
pub mod bench_world;
pub mod datagen;
pub mod demo;
pub mod demos;
pub mod episode_view;
pub mod episodes;
pub mod eval;
pub mod guide_args;
pub mod houses;
pub mod run;
pub mod view;

/// sscnav-rs actor: houses, episodes, pictures and (later) the acting process.
#[derive(Debug, Parser)]
#[command(name = "actor", version, about)]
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
    /// Generate, inspect and export procedural houses.
    Houses(houses::Args),
    /// Sample ObjectNav episode files (the paper's sampler).
    Episodes(episodes::Args),
    /// Pictures of a house: top-down map and a first-person colour / depth / semantic view.
    View(view::Args),
    /// Scene-completion training data: shards of ground-truth maps and partial inputs.
    Datagen(datagen::Args),
    /// The README's main job: the shipped SSCNav agent on the test episodes beside the
    /// baselines (Table I rows side by side) and one episode's figures.
    Demo(demo::Args),
    /// Demonstrations: a planner's decisions through waypoint actions, recorded as
    /// transitions for a run's `[demonstrations]`.
    Demos(demos::Args),
    /// Performance benchmarks (markdown tables).
    Bench(bench::Args),
    /// Evaluate an agent on an episode file (results per episode, Table I summary).
    Eval(eval::Args),
    /// Pictures of one episode: the path top-down (PNG) and an animated GIF of the views.
    EpisodeView(episode_view::Args),
    /// The acting process of a distributed run: episodes, maps, completion, ε-greedy Q
    /// policy; publishes transitions and episode results, polls the learner's weights.
    Run(run::Args),
}

/// Run one subcommand (`threads` is the `--threads` flag, for commands whose default comes
/// from elsewhere, such as `run` from the run file).
pub fn dispatch(command: Command, threads: Option<usize>) -> anyhow::Result<()> {
    match command {
        Command::Run(args) => run::run(args, threads),
        Command::Houses(args) => houses::run(args),
        Command::Episodes(args) => episodes::run(args),
        Command::View(args) => view::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Demo(args) => demo::run(args),
        Command::Demos(args) => demos::run(args),
        Command::EpisodeView(args) => episode_view::run(args),
        Command::Datagen(args) => datagen::run(args),
    }
}
