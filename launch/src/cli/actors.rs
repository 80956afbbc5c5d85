//! `launch actors RUNFILE --connect tls/HOST:PORT --certs DIR --first-id K` (or `tcp/…` with
//! `--credentials FILE`): the actor-host role of a run across hosts. Starts a bridge
//! connected to the head (`launch train --listen` there) and `--count` actors, each with this
//! host's iceoryx2 prefix; supervises them as `launch train` does (restarts, back-off,
//! clean-up; a configuration error ends it at once); ends when the head's learner finishes
//! its budget, or on Ctrl-C.
//!
//! Completions never cross hosts: one answer is the 41-channel softmax of a map (41 × 64² ×
//! 4 bytes = 672 KB at the default preset, 2.7 MB at the paper's), ~18× the transition it
//! leads to, so an actor host completes its own maps, in each actor (`--actor-completion
//! local`, the default) or in a completion server of its own (`served`), with the run
//! file's weights.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use serde_json::json;
use sscnav_common::exit::ConfigError;
use sscnav_common::ipc::RunPrefix;
use sscnav_common::ipc::services::MAX_ACTORS;
use sscnav_common::runfile::RunFile;

use crate::child::binary;
use crate::cli::train::{
    ActorCompletion, ActorPlace, BridgeSpec, actor_spec, bridge_spec, server_spec,
};
use crate::events::EventLog;
use crate::ipc_watch::IpcWatch;
use crate::rundir::{
    DirLock, LaunchState, RunDir, absolute, default_prefix, resolved_run_file, write_atomic,
};
use crate::supervisor::{Outcome, Policy, Supervisor};

/// Arguments of `launch actors`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run file (the head's: the same houses, camera, variant and budget).
    pub run_file: PathBuf,
    /// The head's endpoint, `tls/HOST:PORT` or `tcp/HOST:PORT` (default: the run file's
    /// `hosts.head`).
    #[arg(long)]
    pub connect: Option<String>,
    /// `tcp/`: the run's credentials file, copied from the head's
    /// `<run dir>/bridge-credentials`.
    #[arg(long)]
    pub credentials: Option<PathBuf>,
    /// `tls/`: this host's certificates, issued on the head by `launch certs RUN_DIR --host
    /// NAME --out DIR` and copied here.
    #[arg(long)]
    pub certs: Option<PathBuf>,
    /// Actors on this host (default: the run file's `actors.count`).
    #[arg(long)]
    pub count: Option<usize>,
    /// Id of this host's first actor; ids must not repeat across the run's hosts (the head's
    /// actors are 0..actors.count, so this is at least actors.count).
    #[arg(long)]
    pub first_id: u32,
    /// Run directory on this host (default: runs/<run.name>-actors-<first id>).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// iceoryx2 prefix on this host (default: from the run name and the run directory).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Directory of the actor binary (default: launch's own).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Crashes of one process within a minute beyond which this host's part fails.
    #[arg(long, default_value_t = 5)]
    pub max_restarts_per_minute: usize,
    /// Seconds between SIGTERM and SIGKILL when stopping children.
    #[arg(long, default_value_t = 10.0)]
    pub grace_s: f64,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
    /// Where this host's actors get completions: `local` (each runs the networks) or
    /// `served` (a completion server on this host).
    #[arg(long, value_enum, default_value_t = ActorCompletion::Local)]
    pub actor_completion: ActorCompletion,
}

/// Run `launch actors`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let rf = RunFile::load(&args.run_file)?;
    let rf = resolved_run_file(&rf, &args.run_file)?;
    let endpoint = args
        .connect
        .clone()
        .or_else(|| rf.hosts.as_ref().map(|h| h.head.clone()))
        .with_context(|| {
            format!(
                "no head to connect to: pass --connect tls/HOST:PORT (or tcp/) or give {} a [hosts] section with head",
                args.run_file.display()
            )
        })?;
    crate::bridge::check_endpoint(&endpoint).context("--connect (or the run file's hosts.head)")?;
    let absolute_opt = |p: &Option<PathBuf>| p.as_deref().map(absolute).transpose();
    let auth = crate::bridge::Auth::for_endpoint(
        &endpoint,
        absolute_opt(&args.credentials)?.as_deref(),
        absolute_opt(&args.certs)?.as_deref(),
    )?;
    match &auth {
        crate::bridge::Auth::Password(file) => {
            crate::bridge::credentials::read(file)
                .map_err(|e| ConfigError(format!("--credentials: {e:#}")))?;
            tracing::warn!(
                "{endpoint}: the bridge's traffic (transitions, weights) crosses in clear text, with a user / password only: use tls/ on any network you do not trust"
            );
        }
        crate::bridge::Auth::Certificates(dir) => {
            crate::bridge::tls::HostFiles::in_dir(dir)
                .check_client()
                .map_err(|e| ConfigError(format!("--certs: {e:#}")))?;
        }
    }
    let count = args.count.unwrap_or(rf.actors.count);
    if count == 0 || count > MAX_ACTORS {
        let given = match args.count {
            Some(_) => String::new(),
            None => format!(" (the default, {}'s actors.count)", args.run_file.display()),
        };
        return Err(ConfigError(format!(
            "--count {count}{given}: expected 1..={MAX_ACTORS} actors on one host"
        ))
        .into());
    }
    // The head's actors are 0..actors.count: an id among them would be a second actor with
    // the same id (the learner would see one actor's sequence numbers jump back and forth).
    if let Some(problem) = actor::cli::run::id_problem(args.first_id, true, rf.actors.count) {
        return Err(ConfigError(format!(
            "--first-id {}: {problem} ({})",
            args.first_id,
            args.run_file.display()
        ))
        .into());
    }
    if u32::try_from(count - 1)
        .ok()
        .and_then(|c| args.first_id.checked_add(c))
        .is_none()
    {
        return Err(ConfigError(format!(
            "--first-id {} --count {count}: the last id would pass {}",
            args.first_id,
            u32::MAX
        ))
        .into());
    }
    if !rf.completion.weights.is_file() {
        anyhow::bail!(
            "{}: completion.weights = {}: no such file on this host (the actors run the completion networks themselves)",
            args.run_file.display(),
            rf.completion.weights.display()
        );
    }
    let dir = RunDir::new(args.run_dir.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("{}-actors-{}", rf.run.name, args.first_id))
    }));
    dir.create()?;
    let _lock = DirLock::acquire(&dir)?;
    let prefix = match &args.prefix {
        Some(p) => RunPrefix::new(p)?,
        None => default_prefix(&rf.run.name, dir.root())?,
    };
    let config = absolute(&dir.config())?;
    let actor = binary(args.bin_dir.as_deref(), "actor")?;
    let mut specs = Vec::new();
    if args.actor_completion == ActorCompletion::Served {
        specs.push(server_spec(&rf, &dir, &prefix, args.bin_dir.as_deref())?);
    }
    specs.push(bridge_spec(&BridgeSpec {
        side: crate::bridge::Side::Actors,
        run: &rf.run.name,
        prefix: &prefix,
        endpoint: &endpoint,
        auth: &auth,
        compression: rf.hosts.as_ref().is_some_and(|h| h.compression),
        id: args.first_id,
        dir: &dir,
    })?);
    for k in 0..count {
        let id = args.first_id as usize + k;
        specs.push(actor_spec(
            &rf,
            &actor,
            &config,
            &dir,
            &prefix,
            id,
            args.actor_completion,
            ActorPlace::ActorHost,
        )?);
    }

    let mut state = LaunchState::load(&dir.state())?;
    crate::signals::install();
    let ipc = IpcWatch::new(&prefix, &rf.run.name)?;
    let alive = ipc.alive_nodes();
    if alive.len() > 1 {
        anyhow::bail!(
            "iceoryx2 prefix {prefix} is in use by live nodes {alive:?}: stop them or pass another --prefix"
        );
    }
    write_atomic(&dir.config(), &rf.to_toml())?;
    state.launches += 1;
    state.save(&dir.state())?;
    EventLog::open(&dir.events())?.write(
        "launch",
        json!({ "run": rf.run.name, "role": "actors", "prefix": prefix.as_str(),
                "head": endpoint, "run_dir": absolute(dir.root())?,
                "launches": state.launches, "actors": count, "first_id": args.first_id }),
    );
    tracing::info!(
        "actor host of run {} in {} (prefix {prefix}): bridge to {endpoint}, actors {}..{}",
        rf.run.name,
        dir.root().display(),
        args.first_id,
        args.first_id as usize + count
    );
    let secs = |s: f64, what: &str| -> anyhow::Result<Duration> {
        Duration::try_from_secs_f64(s).with_context(|| format!("--{what} {s}"))
    };
    let policy = Policy {
        max_restarts_per_minute: args.max_restarts_per_minute,
        grace: secs(args.grace_s, "grace-s")?,
        learner_budget: Some(rf.learner.total_updates),
        ..Policy::default()
    };
    let outcome = Supervisor::new(&dir, specs, prefix, ipc, state, policy, args.quiet)?.run()?;
    match outcome {
        Outcome::Finished => println!(
            "run {}: the head's learner finished; this host's part is done ({})",
            rf.run.name,
            dir.root().display()
        ),
        Outcome::Interrupted => println!(
            "run {}: this host's actors stopped; rejoin with the same command ({})",
            rf.run.name,
            dir.root().display()
        ),
    }
    Ok(())
}
