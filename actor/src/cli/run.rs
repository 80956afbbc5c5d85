//! `actor run`: the acting process of a distributed run (see [`crate::training`]).

use std::path::PathBuf;

use sscnav_common::exit::ConfigError;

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
    /// This actor's id: on the head 0..actors.count; on an actor host (`--actor-host`) an id
    /// from actors.count on, unique across the run's hosts.
    #[arg(long)]
    pub actor_id: u32,
    /// This actor runs on an actor host (`launch actors` passes it): its id lies outside the
    /// head's 0..actors.count.
    #[arg(long)]
    pub actor_host: bool,
    /// Where completions come from.
    #[arg(long, value_enum, default_value_t = CompletionMode::Local)]
    pub completion: CompletionMode,
}

/// Run `actor run` (threads were set by the caller from `--threads` or the run file).
pub fn run(args: Args, threads: Option<usize>) -> anyhow::Result<()> {
    let rf = sscnav_common::runfile::RunFile::load(&args.run_file)?;
    let n = sscnav_common::threads::set_compute_threads(Some(threads.unwrap_or(rf.actors.threads)));
    if let Some(problem) = id_problem(args.actor_id, args.actor_host, rf.actors.count) {
        return Err(ConfigError(format!(
            "--actor-id {}: {problem} ({})",
            args.actor_id,
            args.run_file.display()
        ))
        .into());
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

/// Why actor `id` has no place in a run whose head runs `count` actors (`None`: it has one).
/// The head's actors are 0..count; an actor host's (`actor_host`) are the ids from count on,
/// so that no id is used twice across the run's hosts.
pub fn id_problem(id: u32, actor_host: bool, count: usize) -> Option<String> {
    match (actor_host, (id as usize) < count) {
        (false, false) => Some(format!(
            "id {id} but actors.count = {count}: the head's actors are 0..{count} (an actor of another host is started by `launch actors`, with --actor-host)"
        )),
        (true, true) => Some(format!(
            "id {id} on an actor host is one of the head's actors 0..{count} (actors.count = {count}): an actor host's ids start at {count} or higher"
        )),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::id_problem;

    #[test]
    fn head_actors_are_below_the_count_and_actor_host_actors_above_it() {
        assert_eq!(id_problem(0, false, 2), None);
        assert_eq!(id_problem(1, false, 2), None);
        let e = id_problem(2, false, 2).unwrap();
        assert!(e.contains("id 2") && e.contains("actors.count = 2"), "{e}");
        // The command-line way: every actor on other hosts (actors.count = 0 on the head).
        assert_eq!(id_problem(100, true, 0), None);
        assert_eq!(id_problem(2, true, 2), None);
        assert_eq!(id_problem(0, true, 0), None);
        let e = id_problem(1, true, 2).unwrap();
        assert!(e.contains("id 1") && e.contains("start at 2"), "{e}");
        assert!(id_problem(0, false, 0).is_some());
    }
}
