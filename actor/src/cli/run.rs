//! `actor run`: the acting process of a distributed run (see [`crate::training`]).

use std::path::PathBuf;

use crate::training::{ActorRunOptions, CompletionMode, run as run_actor};

/// Arguments of `actor run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run file (TOML).
    #[arg(long)]
    pub run_file: PathBuf,
    /// The run directory (the actor writes under `<run-dir>/actor-<id>/`).
    #[arg(long)]
    pub run_dir: PathBuf,
    /// The run's iceoryx2 isolation prefix.
    #[arg(long)]
    pub prefix: String,
    /// This actor's id (0-based, below actors.count; any id unique across the run's hosts
    /// when the run file has a `[hosts]` section).
    #[arg(long)]
    pub actor_id: u32,
    /// Where completions come from.
    #[arg(long, value_enum, default_value_t = CompletionMode::Local)]
    pub completion: CompletionMode,
}

/// Run `actor run` (threads were set by the caller from `--threads` or the run file).
pub fn run(args: Args, threads: Option<usize>) -> anyhow::Result<()> {
    let rf = sscnav_common::runfile::RunFile::load(&args.run_file)?;
    let n = sscnav_common::threads::set_compute_threads(Some(threads.unwrap_or(rf.actors.threads)));
    if rf.hosts.is_none() && args.actor_id as usize >= rf.actors.count {
        anyhow::bail!(
            "--actor-id {} but the run file has actors.count = {}",
            args.actor_id,
            rf.actors.count
        );
    }
    tracing::info!("actor {}: {} compute thread(s)", args.actor_id, n);
    let summary = run_actor(&ActorRunOptions {
        run_file: rf,
        run_file_path: args.run_file,
        run_dir: args.run_dir,
        prefix: sscnav_common::ipc::RunPrefix::new(&args.prefix)?,
        actor_id: args.actor_id,
        completion: args.completion,
    })?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}
