//! The learner's loop.
//!
//! 1. Load the run file's configuration; resume from `<run-dir>/learner/checkpoint.safetensors`
//!    when it exists (networks, Adam, update and transition counters, the sampling
//!    generator's position; the replay buffer is refilled from the actors).
//! 2. Publish the current weights (late joiners get them from the history).
//! 3. Loop: when no update is due, wait in a WaitSet on the transitions wake event with a
//!    100 ms timeout; after every return (timeouts included) drain the listener with
//!    `try_wait` and the subscriber with `receive` (copying each transition into the replay
//!    buffer). An update is due when the replay buffer holds `warmup_transitions` and the
//!    credit — `updates_per_transition` per transition received since then — reaches 1.
//!    Every `publish_every` updates: weights out and a `metrics.jsonl` line; every
//!    `checkpoint_every`: an atomic checkpoint; every `target_update`: the target copy (inside
//!    the trainer); about once a second: a heartbeat.
//! 4. Stop at `total_updates` or on a termination request (SIGINT / SIGTERM, which iceoryx2
//!    owns after the first wait); on a request, keep receiving until no transition came for
//!    0.5 s (at most 3 s: actors hit by the same signal publish the step they were in), write
//!    the checkpoint, and return.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use sscnav_common::dqn::qnet::QConfig;
use sscnav_common::dqn::replay::ReplayBuffer;
use sscnav_common::dqn::train::{DqnConfig, DqnTrainer};
use sscnav_common::ipc::RunPrefix;
use sscnav_common::ipc::heartbeat::{
    Heartbeat, ProcessKind, STATE_RUNNING, STATE_STARTING, STATE_STOPPING,
};
use sscnav_common::nets::ConvBackend;
use sscnav_common::runfile::RunFile;

use crate::demos::DemoSet;
use crate::metrics::{MetricsLine, MetricsWriter, Window};
use crate::ports::LearnerPorts;

/// What the learner needs to run.
#[derive(Debug, Clone)]
pub struct LearnerOptions {
    /// The parsed run file.
    pub run_file: RunFile,
    /// Where it was read from (relative paths in it resolve against its directory).
    pub run_file_path: PathBuf,
    /// Run directory.
    pub run_dir: PathBuf,
    /// iceoryx2 isolation prefix.
    pub prefix: RunPrefix,
    /// Compute threads in use.
    pub threads: usize,
}

/// How a learner run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnerSummary {
    /// Updates done in total.
    pub updates: u64,
    /// Transitions received in total.
    pub transitions: u64,
    /// Transitions lost (sequence gaps, messages a killed predecessor had not kept).
    pub lost: u64,
    /// Why it stopped.
    pub reason: String,
}

/// Wait timeout when no update is due.
const WAIT: Duration = Duration::from_millis(100);
/// Stopping on a signal: the final drain ends once nothing arrived for this long...
const STOP_QUIET: Duration = Duration::from_millis(500);
/// ...or after this long in all.
const STOP_DRAIN_MAX: Duration = Duration::from_secs(3);
/// Heartbeat period.
const HEARTBEAT: Duration = Duration::from_secs(1);

fn meta_u64(meta: &BTreeMap<String, String>, key: &str) -> u64 {
    meta.get(key).and_then(|s| s.parse().ok()).unwrap_or(0)
}

/// Run the learner until the budget is spent or a termination request arrives.
pub fn run(opts: &LearnerOptions) -> anyhow::Result<LearnerSummary> {
    let rf = &opts.run_file;
    let l = &rf.learner;
    let dir = opts.run_dir.join("learner");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let ckpt_path = dir.join("checkpoint.safetensors");
    let qcfg = QConfig {
        preset: rf.run.preset,
        variant: rf.run.variant,
        cells: rf.map_cells(),
        backend: ConvBackend::Fast,
    };
    let dcfg = DqnConfig {
        gamma: l.gamma,
        learning_rate: l.learning_rate,
        target_update: l.target_update,
    };
    let mut trainer = DqnTrainer::new(&qcfg, dcfg, rf.run.seed)?;
    let mut replay = ReplayBuffer::new(l.replay_capacity, qcfg.cells, rf.run.seed)?;
    let mut transitions = 0u64;
    let mut rejected = 0u64;
    let stale = sscnav_common::nets::checkpoint::remove_stale_temps(&ckpt_path);
    if stale > 0 {
        tracing::info!("removed {stale} temp file(s) of an interrupted checkpoint write");
    }
    if ckpt_path.exists() {
        let meta = trainer
            .load(&ckpt_path)
            .with_context(|| "resuming from the learner checkpoint".to_string())?;
        transitions = meta_u64(&meta, "transitions");
        rejected = meta_u64(&meta, "rejected");
        if let Some(pos) = meta.get("replay_rng_word_pos").and_then(|s| s.parse().ok()) {
            replay.set_rng_word_pos(pos);
        }
        let next_seqs: BTreeMap<u32, u64> = match meta.get("actor_next_seqs") {
            Some(text) => serde_json::from_str(text).with_context(|| {
                format!(
                    "{}: metadata actor_next_seqs is not a map of actor id to sequence number",
                    ckpt_path.display()
                )
            })?,
            None => BTreeMap::new(),
        };
        replay.resume_accounting(meta_u64(&meta, "lost"), &next_seqs);
        tracing::info!(
            "resumed from {} at {} updates, {} transitions ({} lost)",
            ckpt_path.display(),
            trainer.updates(),
            transitions,
            replay.lost()
        );
    }
    tracing::info!(
        "learner: {} {} {}², replay {} ({:.0} MB when full), batch {}, {}-step targets, {} thread(s)",
        sscnav_common::dqn::qnet::preset_name(qcfg.preset),
        rf.run.variant.paper_name(),
        qcfg.cells,
        l.replay_capacity,
        replay.full_bytes() as f64 / 1e6,
        l.batch_size,
        l.n_step,
        opts.threads
    );
    let blob = trainer.online().to_blob(trainer.updates())?;
    let ports = LearnerPorts::open(&opts.prefix, &rf.run.name, blob.len())?;
    let mut hb_seq = 0u64;
    let mut beat = |ports: &LearnerPorts,
                    state: u8,
                    trainer: &DqnTrainer,
                    replay: &ReplayBuffer,
                    transitions: u64,
                    win: &Window,
                    rate: f32|
     -> anyhow::Result<()> {
        let mut hb = Heartbeat::new(ProcessKind::Learner, 0, hb_seq, state);
        hb_seq += 1;
        let (loss, q, _) = win.means();
        hb.transitions = transitions;
        hb.updates = trainer.updates();
        hb.lost = replay.lost();
        hb.replay_size = replay.len() as u64;
        hb.loss = loss;
        hb.mean_q = q;
        hb.rate = rate;
        ports.heartbeat(hb)?;
        Ok(())
    };
    beat(
        &ports,
        STATE_STARTING,
        &trainer,
        &replay,
        transitions,
        &Window::default(),
        0.0,
    )?;
    let mut demo_set = match &rf.demonstrations {
        Some(d) => Some(DemoSet::load(rf, &opts.run_file_path, d, qcfg.cells)?),
        None => None,
    };
    let pretraining = demo_set
        .as_ref()
        .is_some_and(|d| trainer.updates() < d.pretrain_updates());
    if !pretraining {
        ports.publish_weights(&qcfg, &blob, trainer.updates(), transitions)?;
    }
    let mut metrics = MetricsWriter::open(&dir.join("metrics.jsonl"))?;

    let save = |trainer: &DqnTrainer, replay: &ReplayBuffer, transitions: u64, rejected: u64| {
        let next_seqs = serde_json::to_string(&replay.next_seqs())
            .with_context(|| "encoding the actors' sequence numbers".to_string())?;
        let extra = BTreeMap::from([
            ("transitions".to_string(), transitions.to_string()),
            ("lost".to_string(), replay.lost().to_string()),
            ("rejected".to_string(), rejected.to_string()),
            ("actor_next_seqs".to_string(), next_seqs),
            (
                "replay_rng_word_pos".to_string(),
                replay.rng_word_pos().to_string(),
            ),
            ("run_seed".to_string(), rf.run.seed.to_string()),
        ]);
        trainer
            .save(&ckpt_path, &extra)
            .with_context(|| "writing the learner checkpoint".to_string())
    };

    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("creating the learner's WaitSet: {e:?}"))?;
    let _guard = waitset
        .attach_notification(&ports.wake)
        .map_err(|e| anyhow::anyhow!("attaching the transitions wake listener: {e:?}"))?;

    let start = Instant::now();
    let mut pretrain_stop = None;
    if let Some(ds) = demo_set.as_mut()
        && pretraining
    {
        pretrain_stop = pretrain(
            &Pretrain {
                rf,
                ports: &ports,
                dir: &dir,
                start,
            },
            ds,
            &mut trainer,
            &mut metrics,
            &mut |trainer: &DqnTrainer, state: u8, win: &Window, rate: f32| {
                beat(&ports, state, trainer, &replay, transitions, win, rate)
            },
            &mut |trainer: &DqnTrainer| save(trainer, &replay, transitions, rejected),
        )?;
        if pretrain_stop.is_none() {
            let blob = trainer.online().to_blob(trainer.updates())?;
            ports.publish_weights(&qcfg, &blob, trainer.updates(), transitions)?;
        }
    }
    let mut credit = 0f64;
    let mut window = Window::default();
    let mut hb_window = Window::default();
    let mut window_start = Instant::now();
    let mut last_beat = Instant::now();
    let mut hb_updates = trainer.updates();
    let reason;
    let mut stopping = false;
    loop {
        if let Some(r) = pretrain_stop.take() {
            reason = r;
            stopping = true;
            break;
        }
        if trainer.updates() >= l.total_updates {
            reason = format!("total_updates {} reached", l.total_updates);
            break;
        }
        let due = replay.len() >= l.warmup_transitions && credit >= 1.0;
        let terminate = if due {
            ports.node.wait(Duration::ZERO).is_err()
        } else {
            match waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, WAIT)
            {
                Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => true,
                Ok(_) => false,
                Err(e) => anyhow::bail!("learner WaitSet: {e:?}"),
            }
        };
        if terminate {
            reason = "termination request".to_string();
            stopping = true;
            break;
        }
        if sscnav_common::ipc::supervisor_gone() {
            reason = "the supervisor (launch) died".to_string();
            stopping = true;
            break;
        }
        drain(
            &ports,
            &mut replay,
            &mut Counts {
                transitions: &mut transitions,
                rejected: &mut rejected,
                credit: &mut credit,
            },
            l,
        )?;
        if replay.len() >= l.warmup_transitions && credit >= 1.0 {
            credit -= 1.0;
            let gamma = l.gamma as f32;
            let n_demo = demo_set
                .as_ref()
                .map_or(0, |d| d.share_of(trainer.updates(), l.batch_size));
            let demo_idx = match demo_set.as_mut() {
                Some(ds) if n_demo > 0 => ds
                    .replay
                    .sample(n_demo)
                    .ok_or_else(|| anyhow::anyhow!("fewer demonstrations than {n_demo} samples"))?,
                _ => Vec::new(),
            };
            let mut batch = Vec::with_capacity(l.batch_size);
            if let Some(ds) = demo_set.as_ref() {
                batch.extend(
                    demo_idx
                        .iter()
                        .map(|&i| ds.replay.get_n(i, l.n_step, gamma)),
                );
            }
            let idx = replay
                .sample(l.batch_size - n_demo)
                .ok_or_else(|| anyhow::anyhow!("replay buffer smaller than a batch"))?;
            batch.extend(idx.iter().map(|&i| replay.get_n(i, l.n_step, gamma)));
            let stats = match &demo_set {
                Some(ds) => trainer.update_mixed(&batch, n_demo, &ds.loss)?,
                None => trainer.update(&batch)?,
            };
            window.add(&stats);
            hb_window.add(&stats);
            let u = trainer.updates();
            if u.is_multiple_of(l.publish_every) {
                let blob = trainer.online().to_blob(u)?;
                ports.publish_weights(&qcfg, &blob, u, transitions)?;
                let mut line = metrics_line(
                    u,
                    transitions,
                    rejected,
                    &replay,
                    &window,
                    window_start,
                    start,
                );
                line.margin = demo_set.as_ref().map(|_| window.mean_margin());
                metrics.write(&line)?;
                window = Window::default();
                window_start = Instant::now();
            }
            if u.is_multiple_of(l.checkpoint_every) {
                save(&trainer, &replay, transitions, rejected)?;
            }
            if let Some(v) = &rf.validation
                && u.is_multiple_of(v.every_updates)
            {
                write_snapshot(&dir, &trainer.online().to_blob(u)?, u, transitions)?;
            }
        }
        if last_beat.elapsed() >= HEARTBEAT {
            let dt = last_beat.elapsed().as_secs_f32();
            let rate = (trainer.updates() - hb_updates) as f32 / dt;
            beat(
                &ports,
                STATE_RUNNING,
                &trainer,
                &replay,
                transitions,
                &hb_window,
                rate,
            )?;
            ports
                .weights
                .update_connections()
                .map_err(|e| anyhow::anyhow!("updating weights connections: {e:?}"))?;
            hb_window = Window::default();
            hb_updates = trainer.updates();
            last_beat = Instant::now();
        }
    }
    // What arrived since the last drain still counts. Stopping on a signal, the actors may
    // have had the same one (a terminal's Ctrl-C reaches the whole process group): each may
    // still publish the step it was in, so keep receiving until nothing came for
    // `STOP_QUIET` (at most `STOP_DRAIN_MAX`), or those transitions would be neither received
    // nor counted lost.
    let drain_start = Instant::now();
    let mut quiet_since = Instant::now();
    loop {
        let before = transitions;
        drain(
            &ports,
            &mut replay,
            &mut Counts {
                transitions: &mut transitions,
                rejected: &mut rejected,
                credit: &mut credit,
            },
            l,
        )?;
        if transitions != before {
            quiet_since = Instant::now();
        }
        if !stopping
            || quiet_since.elapsed() >= STOP_QUIET
            || drain_start.elapsed() >= STOP_DRAIN_MAX
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // A last line for the updates since the previous one (none: no line, rather than a
    // window with no loss and 0 updates/s).
    if window.n > 0 {
        metrics.write(&metrics_line(
            trainer.updates(),
            transitions,
            rejected,
            &replay,
            &window,
            window_start,
            start,
        ))?;
    }
    save(&trainer, &replay, transitions, rejected)?;
    let blob = trainer.online().to_blob(trainer.updates())?;
    ports.publish_weights(&qcfg, &blob, trainer.updates(), transitions)?;
    beat(
        &ports,
        STATE_STOPPING,
        &trainer,
        &replay,
        transitions,
        &hb_window,
        0.0,
    )?;
    tracing::info!(
        "learner stopping ({reason}): checkpoint {} at {} updates",
        ckpt_path.display(),
        trainer.updates()
    );
    Ok(LearnerSummary {
        updates: trainer.updates(),
        transitions,
        lost: replay.lost(),
        reason,
    })
}

/// Counters the drain updates.
struct Counts<'a> {
    transitions: &'a mut u64,
    rejected: &'a mut u64,
    credit: &'a mut f64,
}

/// A snapshot of the online network for the validation curve: the weights blob as
/// `snapshots/q-<updates>.safetensors` (atomic), then its line in `snapshots.jsonl` (so a
/// listed snapshot's file is complete).
fn write_snapshot(
    dir: &std::path::Path,
    blob: &[u8],
    updates: u64,
    transitions: u64,
) -> anyhow::Result<()> {
    use std::io::Write;
    let snaps = dir.join("snapshots");
    std::fs::create_dir_all(&snaps).with_context(|| format!("creating {}", snaps.display()))?;
    let path = snaps.join(format!("q-{updates:08}.safetensors"));
    sscnav_common::nets::checkpoint::write_atomic(&path, blob)
        .with_context(|| format!("writing {}", path.display()))?;
    let list = dir.join("snapshots.jsonl");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&list)
        .with_context(|| format!("opening {}", list.display()))?;
    writeln!(
        f,
        "{}",
        serde_json::json!({ "updates": updates, "transitions": transitions,
                            "unix_ms": sscnav_common::ipc::heartbeat::unix_ms_now() })
    )
    .with_context(|| format!("writing {}", list.display()))
}

/// Drain the wake listener (lost wake-ups: never rely on one notification per sample) and
/// copy every waiting transition into the replay buffer.
fn drain(
    ports: &LearnerPorts,
    replay: &mut ReplayBuffer,
    c: &mut Counts<'_>,
    l: &sscnav_common::runfile::LearnerSection,
) -> anyhow::Result<()> {
    while let Ok(n) = ports.wake.try_wait(|_| {})
        && n > 0
    {}
    while let Some(sample) = ports
        .transitions
        .receive()
        .map_err(|e| anyhow::anyhow!("receiving transitions: {e:?}"))?
    {
        let h = *sample.user_header();
        let res = h
            .check(sample.payload().len(), &ports.transitions_name)
            .map_err(anyhow::Error::from)
            .and_then(|_| {
                replay
                    .push(&h, sample.payload())
                    .map_err(anyhow::Error::from)
            });
        drop(sample);
        match res {
            Ok(()) => {
                *c.transitions += 1;
                if replay.len() >= l.warmup_transitions {
                    *c.credit += l.updates_per_transition;
                }
            }
            Err(e) => {
                *c.rejected += 1;
                if *c.rejected <= 10 {
                    tracing::warn!("refused a transition from actor {}: {e}", h.actor_id);
                }
            }
        }
    }
    Ok(())
}

/// The metrics line of the window that began at `window_start` (the process began at `start`).
fn metrics_line(
    updates: u64,
    transitions: u64,
    rejected: u64,
    replay: &ReplayBuffer,
    window: &Window,
    window_start: Instant,
    start: Instant,
) -> MetricsLine {
    let (loss, mean_q, mean_target) = window.means();
    let dt = window_start.elapsed().as_secs_f64().max(1e-9);
    MetricsLine {
        updates,
        transitions,
        lost: replay.lost(),
        rejected,
        loss,
        mean_q,
        mean_target,
        replay_size: replay.len() as u64,
        updates_per_s: (window.n as f64 / dt) as f32,
        wall_s: start.elapsed().as_secs_f64(),
        unix_ms: sscnav_common::ipc::heartbeat::unix_ms_now(),
        margin: None,
        pretraining: false,
    }
}

/// What the pretraining phase reads.
struct Pretrain<'a> {
    rf: &'a RunFile,
    ports: &'a LearnerPorts,
    dir: &'a std::path::Path,
    start: Instant,
}

/// The pretraining phase (see [`crate::demos`]): updates on the demonstrations alone up to
/// `pretrain_updates`, with metric lines, checkpoints, validation snapshots and heartbeats
/// as in the online phase, but no weights broadcast. Returns why it stopped early (a
/// termination request, the supervisor gone), `None` when it finished.
fn pretrain(
    p: &Pretrain<'_>,
    ds: &mut DemoSet,
    trainer: &mut DqnTrainer,
    metrics: &mut MetricsWriter,
    beat: &mut dyn FnMut(&DqnTrainer, u8, &Window, f32) -> anyhow::Result<()>,
    save: &mut dyn FnMut(&DqnTrainer) -> anyhow::Result<()>,
) -> anyhow::Result<Option<String>> {
    let l = &p.rf.learner;
    let gamma = l.gamma as f32;
    tracing::info!(
        "pretraining on {} demonstrations: updates {}..{}",
        ds.transitions,
        trainer.updates(),
        ds.pretrain_updates()
    );
    let (mut window, mut hb_window) = (Window::default(), Window::default());
    let mut window_start = Instant::now();
    let mut last_beat = Instant::now();
    let mut hb_updates = trainer.updates();
    while trainer.updates() < ds.pretrain_updates() {
        if p.ports.node.wait(Duration::ZERO).is_err() {
            save(trainer)?;
            return Ok(Some("termination request".into()));
        }
        if sscnav_common::ipc::supervisor_gone() {
            save(trainer)?;
            return Ok(Some("the supervisor (launch) died".into()));
        }
        let idx = ds
            .replay
            .sample(l.batch_size)
            .ok_or_else(|| anyhow::anyhow!("fewer demonstrations than a batch"))?;
        let batch: Vec<_> = idx
            .iter()
            .map(|&i| ds.replay.get_n(i, l.n_step, gamma))
            .collect();
        let stats = trainer.update_mixed(&batch, batch.len(), &ds.loss)?;
        window.add(&stats);
        hb_window.add(&stats);
        let u = trainer.updates();
        if u.is_multiple_of(l.publish_every) {
            let (loss, mean_q, mean_target) = window.means();
            let dt = window_start.elapsed().as_secs_f64().max(1e-9);
            metrics.write(&MetricsLine {
                updates: u,
                transitions: 0,
                lost: 0,
                rejected: 0,
                loss,
                mean_q,
                mean_target,
                replay_size: ds.replay.len() as u64,
                updates_per_s: (window.n as f64 / dt) as f32,
                wall_s: p.start.elapsed().as_secs_f64(),
                unix_ms: sscnav_common::ipc::heartbeat::unix_ms_now(),
                margin: Some(window.mean_margin()),
                pretraining: true,
            })?;
            window = Window::default();
            window_start = Instant::now();
        }
        if u.is_multiple_of(l.checkpoint_every) {
            save(trainer)?;
        }
        if let Some(v) = &p.rf.validation
            && u.is_multiple_of(v.every_updates)
        {
            write_snapshot(p.dir, &trainer.online().to_blob(u)?, u, 0)?;
        }
        if last_beat.elapsed() >= HEARTBEAT {
            let rate = (u - hb_updates) as f32 / last_beat.elapsed().as_secs_f32();
            beat(trainer, STATE_STARTING, &hb_window, rate)?;
            hb_window = Window::default();
            hb_updates = u;
            last_beat = Instant::now();
        }
    }
    save(trainer)?;
    Ok(None)
}
