//! `actor eval`: run an agent on every episode of a file; per-episode results
//! (`results.jsonl`, resumable) and the Table I summary (`table.md`, `table.csv`).

use crate::eval::{EvalConfig, evaluate};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `actor eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Agent: random, frontier or oracle.
    #[arg(long)]
    pub agent: String,
    /// Episode file (JSON).
    #[arg(long)]
    pub episodes: PathBuf,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Only the first N episodes.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Run seed (the agents' random choices).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Camera width (default preset 160).
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// Camera height (default preset 120).
    #[arg(long, default_value_t = 120)]
    pub height: usize,
    /// Step limit.
    #[arg(long, default_value_t = sscnav_common::task::MAX_STEPS)]
    pub max_steps: u32,
    /// Worker threads (one house each at a time).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Run `actor eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let start = Instant::now();
    let cfg = EvalConfig {
        agent: args.agent,
        episodes: args.episodes,
        out: args.out,
        limit: args.limit,
        seed: args.seed,
        width: args.width,
        height: args.height,
        max_steps: args.max_steps,
        jobs: args.jobs,
        progress: !args.quiet,
    };
    let summary = evaluate(&cfg)?;
    println!("{}", summary.table.markdown());
    println!(
        "{} episodes ({} resumed from {}), {:.1} s; results in {}",
        summary.results.len(),
        summary.resumed,
        cfg.out.join("results.jsonl").display(),
        start.elapsed().as_secs_f64(),
        cfg.out.display()
    );
    Ok(())
}
