//! `launch train RUNFILE`: run (or resume) a training run.
//!
//! Order: the run file is read and validated (an unknown key or impossible value stops here,
//! naming the key); the run directory is created and locked; `config.toml` is written (a
//! resumed run must use the same values unless `--allow-config-change`); the completion
//! server starts and launch waits for its service; then the learner and the actors. The
//! learner exiting 0 ends the run; Ctrl-C stops it (exit code 0, resumable with the same
//! command).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use serde_json::json;
use sscnav_common::ipc::RunPrefix;
use sscnav_common::runfile::RunFile;

use crate::child::{ProcSpec, Role, binary};
use crate::events::EventLog;
use crate::ipc_watch::IpcWatch;
use crate::rundir::{
    DirLock, LaunchState, RunDir, absolute, default_prefix, differing_keys, resolved_run_file,
    write_atomic,
};
use crate::supervisor::{Outcome, Policy, Supervisor};

/// Arguments of `launch train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run file (TOML; see configs/default.toml).
    pub run_file: PathBuf,
    /// Run directory (default: runs/<run.name>).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// iceoryx2 prefix of the run (default: <run.name>-<hash of the run directory>); every
    /// child gets the same one.
    #[arg(long)]
    pub prefix: Option<String>,
    /// Directory of the actor, learner and completion-server binaries (default: launch's own).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Accept a run file that differs from the run directory's config.toml (resume with
    /// changed values, e.g. a larger budget).
    #[arg(long)]
    pub allow_config_change: bool,
    /// Crashes of one process within a minute beyond which the run fails.
    #[arg(long, default_value_t = 5)]
    pub max_restarts_per_minute: usize,
    /// Seconds between SIGTERM and SIGKILL when stopping children.
    #[arg(long, default_value_t = 10.0)]
    pub grace_s: f64,
    /// Longest wait in seconds for the completion server's service at start.
    #[arg(long, default_value_t = 120.0)]
    pub ready_timeout_s: f64,
    /// Seconds between progress samples.
    #[arg(long, default_value_t = 2.0)]
    pub sample_s: f64,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
    /// Do not write PNG plots when the run stops.
    #[arg(long)]
    pub no_plots: bool,
    /// Where actors get completions: `local` (their own copy of the networks) or `served`
    /// (the completion server); passed to every actor as `--completion`.
    #[arg(long, value_enum, default_value_t = ActorCompletion::Served)]
    pub actor_completion: ActorCompletion,
}

/// Where actors get completions (`actor run --completion`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ActorCompletion {
    /// Each actor runs the completion networks itself.
    Local,
    /// Actors ask the completion server.
    Served,
}

impl ActorCompletion {
    /// The value of `actor run --completion`.
    pub fn as_str(self) -> &'static str {
        match self {
            ActorCompletion::Local => "local",
            ActorCompletion::Served => "served",
        }
    }
}

/// The children of a run, in start order: completion server, learner, actors.
pub fn child_specs(
    rf: &RunFile,
    config: &Path,
    dir: &RunDir,
    prefix: &RunPrefix,
    bin_dir: Option<&Path>,
    completion: ActorCompletion,
) -> anyhow::Result<Vec<ProcSpec>> {
    let (server, learner, actor) = (
        binary(bin_dir, "completion-server")?,
        binary(bin_dir, "learner")?,
        binary(bin_dir, "actor")?,
    );
    let s = |x: &dyn std::fmt::Display| x.to_string();
    let cfg = s(&config.display());
    let run_dir = s(&absolute(dir.root())?.display());
    let threads_env = |n: usize| vec![("RAYON_NUM_THREADS".to_string(), n.to_string())];
    let preset = match rf.run.preset {
        sscnav_common::nets::Preset::Default => "default",
        sscnav_common::nets::Preset::Paper => "paper",
    };
    let mut specs = vec![
        ProcSpec {
            role: Role::Server,
            program: server,
            args: [
                "serve",
                "--prefix",
                prefix.as_str(),
                "--run",
                &rf.run.name,
                "--weights",
                &s(&rf.completion.weights.display()),
                "--preset",
                preset,
                "--threads",
                &s(&rf.completion.threads),
                "--max-batch",
                &s(&rf.completion.max_batch),
            ]
            .map(String::from)
            .to_vec(),
            env: threads_env(rf.completion.threads),
            log: dir.log(&Role::Server.name()),
        },
        ProcSpec {
            role: Role::Learner,
            program: learner,
            args: [
                "--run-file",
                &cfg,
                "--run-dir",
                &run_dir,
                "--prefix",
                prefix.as_str(),
                "--threads",
                &s(&rf.learner.threads),
            ]
            .map(String::from)
            .to_vec(),
            env: threads_env(rf.learner.threads),
            log: dir.log(&Role::Learner.name()),
        },
    ];
    for k in 0..rf.actors.count {
        specs.push(ProcSpec {
            role: Role::Actor(k),
            program: actor.clone(),
            args: [
                "run",
                "--run-file",
                &cfg,
                "--run-dir",
                &run_dir,
                "--prefix",
                prefix.as_str(),
                "--actor-id",
                &s(&k),
                "--completion",
                completion.as_str(),
                "--threads",
                &s(&rf.actors.threads),
            ]
            .map(String::from)
            .to_vec(),
            env: threads_env(rf.actors.threads),
            log: dir.log(&Role::Actor(k).name()),
        });
    }
    Ok(specs)
}

/// Run `launch train`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let rf = RunFile::load(&args.run_file)?;
    let rf = resolved_run_file(&rf, &args.run_file)?;
    if !rf.completion.weights.is_file() {
        anyhow::bail!(
            "{}: completion.weights = {}: no such file (train the completion networks first, or point the key at a checkpoint)",
            args.run_file.display(),
            rf.completion.weights.display()
        );
    }
    if !rf.houses.eval_episodes.is_file() {
        anyhow::bail!(
            "{}: houses.eval_episodes = {}: no such file (sample one with `actor episodes sample`, or point the key at an episode file)",
            args.run_file.display(),
            rf.houses.eval_episodes.display()
        );
    }
    let dir = RunDir::for_run(&rf, args.run_dir.as_deref());
    dir.create()?;
    let _lock = DirLock::acquire(&dir)?;
    let stale: usize = [dir.config(), dir.state(), dir.processes()]
        .iter()
        .map(|p| sscnav_common::nets::checkpoint::remove_stale_temps(p))
        .sum();
    if stale > 0 {
        tracing::info!("removed {stale} temp file(s) of an interrupted write");
    }
    if dir.config().exists() {
        let old = RunFile::load(&dir.config())?;
        let diff = differing_keys(&old, &rf);
        if !diff.is_empty() && !args.allow_config_change {
            anyhow::bail!(
                "{} was started with a different run file: {} differ from {} (resume with the same values, pass --allow-config-change, or use another --run-dir)",
                dir.root().display(),
                diff.join(", "),
                dir.config().display()
            );
        }
    }
    let config = absolute(&dir.config())?;
    let prefix = match &args.prefix {
        Some(p) => RunPrefix::new(p)?,
        None => default_prefix(&rf.run.name, dir.root())?,
    };
    let specs = child_specs(
        &rf,
        &config,
        &dir,
        &prefix,
        args.bin_dir.as_deref(),
        args.actor_completion,
    )?;

    // Read (and so check) the state before anything of the run's IPC exists.
    let mut state = LaunchState::load(&dir.state())?;
    crate::signals::install();
    let ipc = IpcWatch::new(&prefix, &rf.run.name)?;
    let alive = ipc.alive_nodes();
    if alive.len() > 1 {
        anyhow::bail!(
            "iceoryx2 prefix {prefix} is in use by live nodes {alive:?} (another run, or children of a killed launch?): stop them or pass another --prefix"
        );
    }
    // From here on a refusal removes the files launch's own node created.
    let ipc = RefusalCleanup {
        ipc: Some(ipc),
        prefix: &prefix,
    };
    // Nothing is written into the run directory before every check passed.
    write_atomic(&dir.config(), &rf.to_toml())?;
    state.launches += 1;
    state.save(&dir.state())?;
    EventLog::open(&dir.events())?.write(
        "launch",
        json!({ "run": rf.run.name, "prefix": prefix.as_str(),
                "run_dir": absolute(dir.root())?, "launches": state.launches,
                "actors": rf.actors.count }),
    );
    tracing::info!(
        "run {} in {} (prefix {prefix}, launch #{}): completion server, learner, {} actors",
        rf.run.name,
        dir.root().display(),
        state.launches,
        rf.actors.count
    );
    let secs = |s: f64, what: &str| -> anyhow::Result<Duration> {
        Duration::try_from_secs_f64(s).with_context(|| format!("--{what} {s}"))
    };
    let policy = Policy {
        max_restarts_per_minute: args.max_restarts_per_minute,
        grace: secs(args.grace_s, "grace-s")?,
        ready_timeout: secs(args.ready_timeout_s, "ready-timeout-s")?,
        sample_every: secs(args.sample_s, "sample-s")?,
        learner_budget: Some(rf.learner.total_updates),
        ..Policy::default()
    };
    let ipc = ipc.disarm();
    let outcome = Supervisor::new(&dir, specs, prefix, ipc, state, policy, args.quiet)?.run();
    if !args.no_plots {
        match crate::plots::write_plots(&dir) {
            Ok(files) => tracing::info!("{} plots in {}", files.len(), dir.plots_dir().display()),
            Err(e) => tracing::warn!("plots: {e:#}"),
        }
    }
    match outcome? {
        Outcome::Finished => println!(
            "run {} finished: {} (learner checkpoint {})",
            rf.run.name,
            dir.root().display(),
            dir.learner_checkpoint().display()
        ),
        Outcome::Interrupted => println!(
            "run {} stopped; resume with the same command (run directory {})",
            rf.run.name,
            dir.root().display()
        ),
    }
    Ok(())
}

/// Launch's node between its creation and the supervisor: dropped on a refusal, and then
/// the prefix's files removed when no other node uses them (iceoryx2 leaves its
/// `…global_mgmt` segment behind when the last node goes).
struct RefusalCleanup<'a> {
    ipc: Option<IpcWatch>,
    prefix: &'a RunPrefix,
}

impl RefusalCleanup<'_> {
    fn disarm(mut self) -> IpcWatch {
        self.ipc.take().expect("armed until disarmed")
    }
}

impl Drop for RefusalCleanup<'_> {
    fn drop(&mut self) {
        if let Some(ipc) = self.ipc.take() {
            drop(ipc);
            if let Err(e) = sscnav_common::ipc::node::remove_run_files_if_unused(self.prefix) {
                tracing::warn!("removing the files of prefix {}: {e}", self.prefix);
            }
        }
    }
}
