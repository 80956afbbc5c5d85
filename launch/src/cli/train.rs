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
use sscnav_common::exit::ConfigError;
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
    /// Snapshots evaluated at once (each a 1-thread `actor eval`) once the learner has
    /// finished and the validator beside it had not reached them all; during training the
    /// validator evaluates one at a time.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub validation_jobs: u32,
    /// Where actors get completions: `local` (their own copy of the networks) or `served`
    /// (the completion server); passed to every actor as `--completion`.
    #[arg(long, value_enum, default_value_t = ActorCompletion::Served)]
    pub actor_completion: ActorCompletion,
    /// Accept actors of other hosts (`launch actors`) on this Zenoh endpoint (default: the
    /// run file's `hosts.head`, if it has a `[hosts]` section). Starts a bridge. `tls/HOST:PORT`:
    /// mutual TLS with the run's own certificate authority (`<run dir>/tls/`; each actor host
    /// gets its certificate from `launch certs`). `tcp/HOST:PORT`: clear text with the run's
    /// user / password (`<run dir>/bridge-credentials`), for a trusted network only.
    #[arg(long)]
    pub listen: Option<String>,
    /// With a `tls/` endpoint: another name (DNS name or IP address) the head's certificate
    /// carries, as actor hosts connect to it (needed when the head listens on 0.0.0.0;
    /// repeatable). The endpoint's host, this machine's host name, localhost and 127.0.0.1
    /// are always carried.
    #[arg(long = "tls-name")]
    pub tls_names: Vec<String>,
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

/// The completion server of a run (on the head; on an actor host with served completions).
pub fn server_spec(
    rf: &RunFile,
    dir: &RunDir,
    prefix: &RunPrefix,
    bin_dir: Option<&Path>,
) -> anyhow::Result<ProcSpec> {
    let s = |x: &dyn std::fmt::Display| x.to_string();
    let preset = match rf.run.preset {
        sscnav_common::nets::Preset::Default => "default",
        sscnav_common::nets::Preset::Paper => "paper",
    };
    Ok(ProcSpec {
        role: Role::Server,
        program: binary(bin_dir, "completion-server")?,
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
        env: vec![(
            "RAYON_NUM_THREADS".to_string(),
            rf.completion.threads.to_string(),
        )],
        log: dir.log(&Role::Server.name()),
    })
}

/// Where an actor runs: on the head (ids 0..actors.count) or on an actor host (`launch
/// actors`: ids from actors.count on).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActorPlace {
    /// One of the head's `actors.count` actors.
    Head,
    /// An actor of an actor host (`actor run --actor-host`).
    ActorHost,
}

/// Actor `id` of a run: `actor run` with the run's config copy, directory and prefix.
#[allow(clippy::too_many_arguments)]
pub fn actor_spec(
    rf: &RunFile,
    program: &Path,
    config: &Path,
    dir: &RunDir,
    prefix: &RunPrefix,
    id: usize,
    completion: ActorCompletion,
    place: ActorPlace,
) -> anyhow::Result<ProcSpec> {
    let mut args: Vec<String> = [
        "run",
        "--run-file",
        &config.display().to_string(),
        "--run-dir",
        &absolute(dir.root())?.display().to_string(),
        "--prefix",
        prefix.as_str(),
        "--actor-id",
        &id.to_string(),
        "--completion",
        completion.as_str(),
        "--threads",
        &rf.actors.threads.to_string(),
    ]
    .map(String::from)
    .to_vec();
    if place == ActorPlace::ActorHost {
        args.push("--actor-host".into());
    }
    Ok(ProcSpec {
        role: Role::Actor(id),
        program: program.to_path_buf(),
        args,
        env: vec![(
            "RAYON_NUM_THREADS".to_string(),
            rf.actors.threads.to_string(),
        )],
        log: dir.log(&Role::Actor(id).name()),
    })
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
    let (learner, actor) = (binary(bin_dir, "learner")?, binary(bin_dir, "actor")?);
    let s = |x: &dyn std::fmt::Display| x.to_string();
    let cfg = s(&config.display());
    let run_dir = s(&absolute(dir.root())?.display());
    let threads_env = |n: usize| vec![("RAYON_NUM_THREADS".to_string(), n.to_string())];
    let mut specs = vec![
        server_spec(rf, dir, prefix, bin_dir)?,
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
        specs.push(actor_spec(
            rf,
            &actor,
            config,
            dir,
            prefix,
            k,
            completion,
            ActorPlace::Head,
        )?);
    }
    Ok(specs)
}

/// What a bridge child needs.
#[derive(Debug)]
pub struct BridgeSpec<'a> {
    /// Head or actor host.
    pub side: crate::bridge::Side,
    /// `run.name`.
    pub run: &'a str,
    /// This host's prefix.
    pub prefix: &'a RunPrefix,
    /// The head's endpoint.
    pub endpoint: &'a str,
    /// The credentials file or the directory of certificates (absolute).
    pub auth: &'a crate::bridge::Auth,
    /// Zenoh link compression.
    pub compression: bool,
    /// Heartbeat id.
    pub id: u32,
    /// The run directory (its log).
    pub dir: &'a RunDir,
}

/// The bridge child: `launch bridge …` of this very executable.
pub fn bridge_spec(b: &BridgeSpec<'_>) -> anyhow::Result<ProcSpec> {
    let side = match b.side {
        crate::bridge::Side::Head => "head",
        crate::bridge::Side::Actors => "actors",
    };
    let mut args: Vec<String> = [
        "bridge",
        "--side",
        side,
        "--run",
        b.run,
        "--prefix",
        b.prefix.as_str(),
        "--endpoint",
        b.endpoint,
        match b.auth {
            crate::bridge::Auth::Password(_) => "--credentials",
            crate::bridge::Auth::Certificates(_) => "--certs",
        },
        &b.auth.path().display().to_string(),
        "--id",
        &b.id.to_string(),
        "--threads",
        "1",
    ]
    .map(String::from)
    .to_vec();
    if b.compression {
        args.push("--compression".into());
    }
    Ok(ProcSpec {
        role: Role::Bridge,
        program: std::env::current_exe().context("locating the launch executable")?,
        args,
        env: vec![
            ("RAYON_NUM_THREADS".to_string(), "1".to_string()),
            (
                "ZENOH_RUNTIME".to_string(),
                crate::bridge::ZENOH_RUNTIME.to_string(),
            ),
        ],
        log: b.dir.log(&Role::Bridge.name()),
    })
}

/// A run with `[demonstrations]` needs their shards before any process starts (the learner
/// would only fail, and be restarted, without them).
fn demonstrations_exist(run_file: &Path, dir: &Path) -> anyhow::Result<()> {
    let shards = sscnav_common::dqn::demos::list_shards(dir).map_err(|e| {
        anyhow::anyhow!(
            "{}: demonstrations.dir: {e} (record them with `actor demos --run-file {} …`)",
            run_file.display(),
            run_file.display()
        )
    })?;
    if shards.is_empty() {
        anyhow::bail!(
            "{}: demonstrations.dir = {}: no shard-*.bin (record them with `actor demos --run-file {} …`)",
            run_file.display(),
            dir.display(),
            run_file.display()
        );
    }
    Ok(())
}

/// Run `launch train`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let rf = RunFile::load(&args.run_file)?;
    let rf = resolved_run_file(&rf, &args.run_file)?;
    let listen = args
        .listen
        .clone()
        .or_else(|| rf.hosts.as_ref().map(|h| h.head.clone()));
    if rf.actors.count == 0 && listen.is_none() {
        return Err(ConfigError(format!(
            "{}: actors.count = 0: expected 1..={} for a run on one host (0 only when every actor runs on other hosts: pass --listen tls/HOST:PORT (or tcp/) or give the run file a [hosts] section)",
            args.run_file.display(),
            sscnav_common::ipc::services::MAX_ACTORS
        ))
        .into());
    }
    if !rf.completion.weights.is_file() {
        anyhow::bail!(
            "{}: completion.weights = {}: no such file (train the completion networks first, or point the key at a checkpoint)",
            args.run_file.display(),
            rf.completion.weights.display()
        );
    }
    // Estimated semantics: the segmentation network must exist and fit the actors' camera
    // before anything is spawned (the actors would crash on it, restart after restart).
    if rf.run.segmentation == sscnav_common::segmentation::Segmentation::Estimated {
        let Some(w) = &rf.run.segmentation_weights else {
            anyhow::bail!(
                "{}: run.segmentation = \"estimated\" needs run.segmentation_weights (the segmentation network, e.g. weights/segmentation-default.safetensors)",
                args.run_file.display()
            );
        };
        let camera =
            sscnav_common::task::EnvConfig::new(rf.actors.camera_width, rf.actors.camera_height)
                .camera;
        actor::eval::semantics::SemanticsSpec::new(rf.run.segmentation, w.clone())
            .load(&camera)
            .with_context(|| {
                format!(
                    "{}: run.segmentation_weights = {} (for the actors' {}x{} camera)",
                    args.run_file.display(),
                    w.display(),
                    rf.actors.camera_width,
                    rf.actors.camera_height
                )
            })?;
    }
    if !rf.houses.eval_episodes.is_file() {
        anyhow::bail!(
            "{}: houses.eval_episodes = {}: no such file (sample one with `actor episodes --split val --count N --out FILE`, or point the key at an episode file)",
            args.run_file.display(),
            rf.houses.eval_episodes.display()
        );
    }
    if let Some(d) = &rf.demonstrations {
        demonstrations_exist(&args.run_file, &d.dir)?;
        sscnav_common::dqn::demos::check_manifest(&d.dir, &rf)
            .map_err(|e| anyhow::anyhow!("{}: demonstrations.dir: {e}", args.run_file.display()))?;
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
    let mut specs = child_specs(
        &rf,
        &config,
        &dir,
        &prefix,
        args.bin_dir.as_deref(),
        args.actor_completion,
    )?;
    if let Some(endpoint) = &listen {
        crate::bridge::check_endpoint(endpoint)
            .with_context(|| "--listen (or the run file's hosts.head)".to_string())?;
        let auth = if crate::bridge::tls::is_tls(endpoint) {
            let tls = absolute(&dir.tls())?;
            let names = crate::bridge::tls::head_names(endpoint, &args.tls_names);
            crate::bridge::tls::prepare_head(&tls, &rf.run.name, &names)?;
            tracing::info!(
                "accepting actor hosts on {endpoint} (mutual TLS; the head's certificate names {}): issue each its certificates with `launch certs {} --host NAME --out DIR`, copy DIR to it and run `launch actors {} --connect {endpoint} --certs DIR --first-id K`",
                names.join(", "),
                dir.root().display(),
                args.run_file.display()
            );
            crate::bridge::Auth::Certificates(tls)
        } else {
            if !args.tls_names.is_empty() {
                return Err(ConfigError(format!(
                    "--tls-name is for a tls/ endpoint; {endpoint} is tcp/"
                ))
                .into());
            }
            let credentials = absolute(&dir.credentials())?;
            crate::bridge::credentials::make_if_missing(&credentials, &rf.run.name)?;
            tracing::warn!(
                "{endpoint}: the bridge's traffic (transitions, weights) crosses in clear text, with a user / password only: use tls/ on any network you do not trust"
            );
            tracing::info!(
                "accepting actor hosts on {endpoint}: copy {} to each and run `launch actors {} --connect {endpoint} --credentials FILE --first-id K`",
                credentials.display(),
                args.run_file.display()
            );
            crate::bridge::Auth::Password(credentials)
        };
        specs.push(bridge_spec(&BridgeSpec {
            side: crate::bridge::Side::Head,
            run: &rf.run.name,
            prefix: &prefix,
            endpoint,
            auth: &auth,
            compression: rf.hosts.as_ref().is_some_and(|h| h.compression),
            id: 0,
            dir: &dir,
        })?);
    } else if !args.tls_names.is_empty() {
        return Err(ConfigError("--tls-name without a tls/ endpoint to listen on".into()).into());
    }

    if let Some(v) = &rf.validation {
        if !v.episodes.is_file() {
            anyhow::bail!(
                "{}: validation.episodes = {}: no such file",
                args.run_file.display(),
                v.episodes.display()
            );
        }
        let mut a = vec![
            "validate".to_string(),
            config.display().to_string(),
            "--run-dir".into(),
            absolute(dir.root())?.display().to_string(),
            "--watch".into(),
            "--threads".into(),
            "1".into(),
        ];
        if let Some(b) = &args.bin_dir {
            a.extend(["--bin-dir".into(), absolute(b)?.display().to_string()]);
        }
        specs.push(ProcSpec {
            role: Role::Validator,
            program: std::env::current_exe().context("locating the launch executable")?,
            args: a,
            env: vec![("RAYON_NUM_THREADS".to_string(), "1".to_string())],
            log: dir.log(&Role::Validator.name()),
        });
    }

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
    let outcome = outcome?;
    if outcome == Outcome::Finished && rf.validation.is_some() {
        // The snapshots the watching evaluator had not reached yet.
        let n = crate::validation::evaluate_pending(
            &rf,
            &config,
            &dir,
            args.bin_dir.as_deref(),
            args.validation_jobs as usize,
            &crate::signals::termination_requested,
        )?;
        if let Some(b) = crate::validation::best(&crate::validation::curve(&dir)) {
            tracing::info!(
                "validation: {n} more snapshot(s) evaluated; best at {} updates: success {:.3}, SPL {:.3} ({})",
                b.updates,
                b.success,
                b.spl,
                b.snapshot.display()
            );
        }
    }
    match outcome {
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
