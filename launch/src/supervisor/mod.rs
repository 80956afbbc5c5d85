//! Supervision of a run's children: start the completion server and wait until its service
//! exists, then the learner and the actors; restart whatever crashes (with back-off and a
//! limit on restarts per minute); end the run when the learner exits 0 (its budget is
//! done), when launch is asked to stop, or when a child refuses its configuration (exit
//! code [`sscnav_common::exit::CONFIG_ERROR`]: never restarted, its message reported once);
//! shut everything down (SIGTERM, then SIGKILL after a grace period); clean up dead nodes
//! and the run's shared-memory files.
//!
//! Every decision is an event in `launch.jsonl` ([`crate::events`]).

use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::PathBuf;
use std::process::Child;
use std::time::{Duration, Instant};

use anyhow::Context;
use iceoryx2_bb_posix::signal::Signal;
use serde_json::json;
use sscnav_common::ipc::RunPrefix;
use sscnav_common::ipc::heartbeat::ProcessKind;

use crate::child::{Exit, ProcSpec, Role, last_error_line, log_tail, send_signal};
use crate::events::EventLog;
use crate::heartbeats::HeartbeatBook;
use crate::ipc_watch::IpcWatch;
use crate::progress::{Progress, Sample, status_line};
use crate::rundir::{LaunchState, RunDir};

/// Restart and shut-down policy.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    /// Crashes of one process within a minute beyond which the run fails.
    pub max_restarts_per_minute: usize,
    /// First restart delay; doubled per consecutive crash.
    pub backoff_initial: Duration,
    /// Longest restart delay.
    pub backoff_max: Duration,
    /// A process that ran this long before crashing restarts with the initial delay.
    pub stable_after: Duration,
    /// Time between SIGTERM and SIGKILL at shut-down.
    pub grace: Duration,
    /// Longest wait for the completion server's service at start.
    pub ready_timeout: Duration,
    /// Supervision cycle.
    pub tick: Duration,
    /// Time between progress samples.
    pub sample_every: Duration,
    /// The learner's `total_updates`: a learner that exits 0 has finished the run only when
    /// its last heartbeat reached it (`None`: any clean exit of the learner finishes).
    pub learner_budget: Option<u64>,
}

impl Default for Policy {
    fn default() -> Policy {
        Policy {
            max_restarts_per_minute: 5,
            backoff_initial: Duration::from_millis(500),
            backoff_max: Duration::from_secs(10),
            stable_after: Duration::from_secs(30),
            grace: Duration::from_secs(10),
            ready_timeout: Duration::from_secs(120),
            tick: Duration::from_millis(100),
            sample_every: Duration::from_secs(2),
            learner_budget: None,
        }
    }
}

/// A heartbeat from another host counts as running while it is younger than this.
const REMOTE_FRESH_MS: u64 = 3_000;

/// How a supervised run ended (errors are `Err`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The learner reached its budget and exited 0.
    Finished,
    /// SIGINT / SIGTERM to launch.
    Interrupted,
}

#[derive(Debug)]
enum State {
    Running { child: Child, since: Instant },
    Pending { at: Instant },
    Stopped,
}

#[derive(Debug)]
struct Slot {
    spec: ProcSpec,
    state: State,
    crashes: VecDeque<Instant>,
    backoff_level: u32,
}

/// The supervisor of one run.
#[derive(Debug)]
pub struct Supervisor {
    slots: Vec<Slot>,
    events: EventLog,
    state: LaunchState,
    state_path: PathBuf,
    policy: Policy,
    ipc: Option<IpcWatch>,
    prefix: RunPrefix,
    progress: Progress,
    progress_file: File,
    bar: indicatif::ProgressBar,
    restarts: u64,
    last_sample: Option<Sample>,
    book: HeartbeatBook,
    processes_path: PathBuf,
    alive_seen: std::collections::HashSet<u32>,
    /// Every pid this launch spawned (a heartbeat from any other came through the bridge).
    spawned_pids: std::collections::HashSet<u32>,
    last_logged: f64,
    /// The learner checkpoint's (transitions received, lost) when this launch began.
    accounting_base: (u64, u64),
    /// The last unexpected exit of a child and its log's last lines: the context of an
    /// error of launch's own (a full disk shows first where a child writes).
    last_failure: Option<String>,
}

/// Every transition the actors of one launch published, accounted for at the end: received
/// by the learner or counted lost by it (both as increases over the checkpoint this launch
/// resumed from), or published after the learner had stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Accounting {
    /// Published by the actor processes of this launch (their last heartbeats).
    pub published: u64,
    /// Received by the learner during this launch (kept in its final checkpoint).
    pub received: u64,
    /// Counted lost by the learner during this launch (sequence gaps, learner restarts).
    pub lost: u64,
    /// `published − received − lost`: positive when actors published after the learner
    /// stopped (a finished budget) or while no learner ran (its crash ended the run),
    /// negative when a SIGKILLed actor's last heartbeat lagged what it had sent.
    pub unaccounted: i64,
}

impl Supervisor {
    /// A supervisor for `specs` (the server first, then the learner, then actors) writing
    /// into `dir`.
    pub fn new(
        dir: &RunDir,
        specs: Vec<ProcSpec>,
        prefix: RunPrefix,
        ipc: IpcWatch,
        state: LaunchState,
        policy: Policy,
        quiet: bool,
    ) -> anyhow::Result<Supervisor> {
        let actors: Vec<usize> = specs
            .iter()
            .filter_map(|s| match s.role {
                Role::Actor(k) => Some(k),
                _ => None,
            })
            .collect();
        let progress_file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(dir.progress())
            .with_context(|| format!("opening {}", dir.progress().display()))?;
        let bar = if quiet {
            indicatif::ProgressBar::hidden()
        } else {
            let b = indicatif::ProgressBar::new_spinner();
            if let Ok(style) =
                indicatif::ProgressStyle::with_template("{spinner} [{elapsed}] {msg}")
            {
                b.set_style(style);
            }
            b.enable_steady_tick(Duration::from_millis(250));
            b
        };
        Ok(Supervisor {
            slots: specs
                .into_iter()
                .map(|spec| Slot {
                    spec,
                    state: State::Stopped,
                    crashes: VecDeque::new(),
                    backoff_level: 0,
                })
                .collect(),
            events: EventLog::open(&dir.events())?,
            state,
            state_path: dir.state(),
            policy,
            ipc: Some(ipc),
            prefix,
            progress: Progress::new(dir, &actors),
            progress_file,
            bar,
            restarts: 0,
            last_sample: None,
            book: HeartbeatBook::default(),
            processes_path: dir.processes(),
            alive_seen: Default::default(),
            spawned_pids: Default::default(),
            last_logged: 0.0,
            accounting_base: checkpoint_counts(&dir.learner_checkpoint()),
            last_failure: None,
        })
    }

    /// Run to the end: start, supervise, shut down, clean up. Every path out (finished,
    /// interrupted, error) stops all children and removes the run's shared-memory files.
    pub fn run(mut self) -> anyhow::Result<Outcome> {
        let result = self.start().and_then(|()| self.supervise());
        let reason = match &result {
            Ok(Outcome::Finished) => "finished",
            Ok(Outcome::Interrupted) => "interrupted",
            Err(_) => "error",
        };
        self.shutdown(reason);
        self.sample();
        self.bar.finish_and_clear();
        let removed = self.clean_up();
        let acc = self.accounting();
        self.events.write(
            "stopped",
            json!({ "reason": reason, "removed_files": removed, "transitions": acc }),
        );
        if let Some(s) = &self.last_sample {
            tracing::info!("{}", status_line(s));
        }
        if !self.slots.iter().any(|s| s.spec.role == Role::Learner) {
            tracing::info!(
                "this host's actors published {} transitions (the head's learner accounts for them)",
                acc.published
            );
            return result;
        }
        tracing::info!(
            "transitions of this launch: {} published = {} received + {} lost{}",
            acc.published,
            acc.received,
            acc.lost,
            match acc.unaccounted {
                0 => String::new(),
                u if u > 0 => format!(
                    " + {u} not received (published after the learner stopped or while none ran)"
                ),
                u => format!(" − {} (heartbeats of killed actors lag)", -u),
            }
        );
        result
    }

    /// The transitions of this launch, from the last heartbeats.
    pub fn accounting(&self) -> Accounting {
        let t = self.book.totals(&|_| false);
        let (base_received, base_lost) = self.accounting_base;
        let (received, lost) = if self.book.has(ProcessKind::Learner) {
            (
                t.received.saturating_sub(base_received),
                t.lost.saturating_sub(base_lost),
            )
        } else {
            (0, 0)
        };
        Accounting {
            published: t.published,
            received,
            lost,
            unaccounted: t.published as i64 - received as i64 - lost as i64,
        }
    }

    fn ipc(&self) -> &IpcWatch {
        self.ipc.as_ref().expect("the node lives until clean-up")
    }

    fn spawn(&mut self, i: usize) -> anyhow::Result<()> {
        let name = self.slots[i].spec.role.name();
        let index = self.state.next_spawn(&name);
        if let Err(e) = self.state.save(&self.state_path) {
            return Err(match &self.last_failure {
                Some(f) => e.context(format!(
                    "launch could not record the restart; before that, {f}"
                )),
                None => e,
            });
        }
        let child = self.slots[i].spec.spawn(index)?;
        self.events.write(
            "spawn",
            json!({ "process": name, "pid": child.id(), "spawn": index,
                    "args": self.slots[i].spec.args }),
        );
        tracing::info!("started {name} (pid {}, spawn {index})", child.id());
        self.spawned_pids.insert(child.id());
        self.slots[i].state = State::Running {
            child,
            since: Instant::now(),
        };
        Ok(())
    }

    fn start(&mut self) -> anyhow::Result<()> {
        let server = self.slots.iter().position(|s| s.spec.role == Role::Server);
        if let Some(i) = server {
            self.spawn(i)?;
            self.wait_ready(i)?;
            if crate::signals::termination_requested() {
                return Ok(());
            }
        }
        for i in 0..self.slots.len() {
            if Some(i) != server {
                self.spawn(i)?;
            }
        }
        Ok(())
    }

    /// Wait until the completion server's request-response service exists.
    fn wait_ready(&mut self, i: usize) -> anyhow::Result<()> {
        let start = Instant::now();
        let name = self.slots[i].spec.role.name();
        loop {
            if self.ipc().completion_ready() {
                let after = start.elapsed().as_secs_f64();
                self.events
                    .write("ready", json!({ "process": name, "after_s": after }));
                tracing::info!("{name} is serving after {after:.1} s");
                return Ok(());
            }
            if crate::signals::termination_requested() {
                return Ok(());
            }
            if let State::Running { child, .. } = &mut self.slots[i].state
                && let Some(status) = child.try_wait()?
            {
                let exit = Exit::from_status(status);
                self.record_exit(i, exit, false);
                self.slots[i].state = State::Stopped;
                let message = format!(
                    "{name} {exit} before serving; last lines of {}:\n{}",
                    self.slots[i].spec.log.display(),
                    log_tail(&self.slots[i].spec.log, 15)
                );
                if exit.is_config_error() {
                    return Err(sscnav_common::exit::ConfigError(message).into());
                }
                anyhow::bail!(message);
            }
            if start.elapsed() > self.policy.ready_timeout {
                anyhow::bail!(
                    "{name} did not create its service within {:.0} s (see {})",
                    self.policy.ready_timeout.as_secs_f64(),
                    self.slots[i].spec.log.display()
                );
            }
            std::thread::sleep(self.policy.tick);
        }
    }

    fn record_exit(&mut self, i: usize, exit: Exit, expected: bool) {
        let slot = &self.slots[i];
        let (pid, uptime) = match &slot.state {
            State::Running { child, since } => (child.id(), since.elapsed().as_secs_f64()),
            _ => (0, 0.0),
        };
        let mut fields = json!({ "process": slot.spec.role.name(), "pid": pid,
                                 "uptime_s": uptime, "expected": expected });
        if let (Some(f), serde_json::Value::Object(e)) = (fields.as_object_mut(), exit.json()) {
            f.extend(e);
        }
        self.events.write("exit", fields);
        if expected {
            tracing::info!("{} {exit}", slot.spec.role.name());
        } else {
            tracing::warn!("{} {exit} after {uptime:.1} s", slot.spec.role.name());
            self.last_failure = Some(format!(
                "{} {exit}; last lines of {}:\n{}",
                slot.spec.role.name(),
                slot.spec.log.display(),
                log_tail(&slot.spec.log, 5)
            ));
        }
    }

    fn supervise(&mut self) -> anyhow::Result<Outcome> {
        let mut next_sample = Instant::now();
        loop {
            if crate::signals::termination_requested() {
                tracing::info!("termination requested: stopping the run");
                return Ok(Outcome::Interrupted);
            }
            self.receive_heartbeats();
            for i in 0..self.slots.len() {
                if let Some(outcome) = self.check(i)? {
                    return Ok(outcome);
                }
            }
            if self.remote_learner_finished() {
                tracing::info!("the head's learner finished its budget: ending this host's part");
                return Ok(Outcome::Finished);
            }
            if Instant::now() >= next_sample {
                self.sample();
                next_sample = Instant::now() + self.policy.sample_every;
            }
            std::thread::sleep(self.policy.tick);
        }
    }

    /// Reap slot `i` if it exited, restart it when due.
    fn check(&mut self, i: usize) -> anyhow::Result<Option<Outcome>> {
        let now = Instant::now();
        let role = self.slots[i].spec.role;
        let mut pid = 0;
        let exited = match &mut self.slots[i].state {
            State::Running { child, since } => {
                pid = child.id();
                child
                    .try_wait()
                    .with_context(|| format!("waiting for {}", role.name()))?
                    .map(|s| (Exit::from_status(s), since.elapsed()))
            }
            State::Pending { at } if now >= *at => {
                if crate::signals::termination_requested() {
                    return Ok(Some(Outcome::Interrupted));
                }
                self.spawn(i)?;
                return Ok(None);
            }
            _ => None,
        };
        let Some((exit, uptime)) = exited else {
            return Ok(None);
        };
        if crate::signals::termination_requested() {
            // A terminal's Ctrl-C reaches the children too: an exit now is part of stopping.
            self.record_exit(i, exit, true);
            self.slots[i].state = State::Stopped;
            return Ok(Some(Outcome::Interrupted));
        }
        if role == Role::Learner && exit.is_success() && self.learner_done(pid) {
            self.record_exit(i, exit, true);
            self.slots[i].state = State::Stopped;
            tracing::info!("the learner finished its budget: ending the run");
            return Ok(Some(Outcome::Finished));
        }
        self.record_exit(i, exit, false);
        if exit.is_config_error() {
            // The child refused what it was given (run file, arguments, files): every
            // restart would refuse it again, so the run stops here, saying why once.
            self.slots[i].state = State::Stopped;
            let slot = &self.slots[i];
            self.events.write(
                "refused",
                json!({ "process": role.name(), "pid": pid, "code": sscnav_common::exit::CONFIG_ERROR }),
            );
            return Err(sscnav_common::exit::ConfigError(format!(
                "{} refused its configuration: {} (exit code {}: a restart would fail the same way, so it is not restarted); last lines of {}:\n{}",
                role.name(),
                last_error_line(&slot.spec.log).unwrap_or_else(|| "see its log".into()),
                sscnav_common::exit::CONFIG_ERROR,
                slot.spec.log.display(),
                log_tail(&slot.spec.log, 15)
            ))
            .into());
        }
        // A crashed process leaves its node and ports behind: remove them before anyone
        // (its restarted copy included) blocks on them.
        let (cleaned, failed) = self.ipc().cleanup_dead_nodes();
        if cleaned + failed > 0 {
            self.events.write(
                "cleanup",
                json!({ "dead_nodes": cleaned, "failed": failed }),
            );
        }
        let slot = &mut self.slots[i];
        slot.crashes.push_back(now);
        while slot
            .crashes
            .front()
            .is_some_and(|t| now.duration_since(*t) > Duration::from_secs(60))
        {
            slot.crashes.pop_front();
        }
        let name = role.name();
        if slot.crashes.len() > self.policy.max_restarts_per_minute {
            slot.state = State::Stopped;
            anyhow::bail!(
                "{name} crashed {} times within a minute (limit {}; last: {exit}); last lines of {}:\n{}",
                slot.crashes.len(),
                self.policy.max_restarts_per_minute,
                slot.spec.log.display(),
                log_tail(&slot.spec.log, 15)
            );
        }
        if uptime >= self.policy.stable_after {
            slot.backoff_level = 0;
        }
        let delay = self
            .policy
            .backoff_initial
            .saturating_mul(1u32 << slot.backoff_level.min(16))
            .min(self.policy.backoff_max);
        slot.backoff_level += 1;
        // Exit code 0 from anything but the learner means someone asked it to stop
        // (SIGTERM / SIGINT): when that someone is stopping the whole run (a terminal's
        // Ctrl-C, `timeout`), launch's own signal may arrive a moment later; wait for it.
        let delay = if exit.is_success() {
            delay.max(Duration::from_secs(2))
        } else {
            delay
        };
        slot.state = State::Pending { at: now + delay };
        self.restarts += 1;
        let crashes = slot.crashes.len();
        self.events.write(
            "restart",
            json!({ "process": name, "in_s": delay.as_secs_f64(), "crashes_last_minute": crashes }),
        );
        tracing::warn!("restarting {name} in {:.1} s", delay.as_secs_f64());
        Ok(None)
    }

    /// Whether learner process `pid` reached the budget (its last heartbeat says so). A
    /// learner that exited 0 short of it was asked to stop (SIGTERM / SIGINT to it alone, or
    /// the first sign of a Ctrl-C to the whole group): that is not the end of the run.
    fn learner_done(&mut self, pid: u32) -> bool {
        self.receive_heartbeats();
        let Some(budget) = self.policy.learner_budget else {
            return true;
        };
        let updates = self
            .book
            .of(pid, ProcessKind::Learner)
            .map_or(0, |h| h.updates);
        if updates < budget {
            tracing::info!("the learner stopped at {updates} of {budget} updates");
        }
        updates >= budget
    }

    /// On an actor host (no learner of its own): whether the head's learner sent its last
    /// heartbeat at the budget.
    fn remote_learner_finished(&self) -> bool {
        if self.slots.iter().any(|s| s.spec.role == Role::Learner) {
            return false;
        }
        let Some(budget) = self.policy.learner_budget else {
            return false;
        };
        self.book.learner_stopped_at().is_some_and(|u| u >= budget)
    }

    fn running_pids(&self) -> Vec<u32> {
        self.slots
            .iter()
            .filter_map(|s| match &s.state {
                State::Running { child, .. } => Some(child.id()),
                _ => None,
            })
            .collect()
    }

    /// Take the heartbeats that arrived; the first "running" heartbeat of each spawned
    /// process becomes an `alive` event with the counters it starts from (a resumed learner
    /// shows its checkpoint's update count there).
    fn receive_heartbeats(&mut self) {
        let Some(ipc) = &self.ipc else {
            return;
        };
        if ipc.receive_heartbeats(&mut self.book) == 0 {
            return;
        }
        for slot in &self.slots {
            let State::Running { child, since } = &slot.state else {
                continue;
            };
            let pid = child.id();
            if self.alive_seen.contains(&pid) {
                continue;
            }
            let Some(h) = self.book.of(pid, slot.spec.role.kind()) else {
                continue;
            };
            if h.state != sscnav_common::ipc::heartbeat::STATE_RUNNING {
                continue;
            }
            self.alive_seen.insert(pid);
            self.events.write(
                "alive",
                json!({ "process": slot.spec.role.name(), "pid": pid,
                        "after_s": since.elapsed().as_secs_f64(),
                        "updates": h.updates, "env_steps": h.env_steps,
                        "episodes": h.episodes, "transitions": h.transitions }),
            );
        }
    }

    /// `processes.json`: the latest heartbeat of every process this launch saw (rewritten at
    /// every sample and when the run stops).
    fn write_processes(&self) {
        let reports = self.book.reports();
        if reports.is_empty() {
            return;
        }
        let text = serde_json::to_string_pretty(&reports).unwrap_or_default();
        if let Err(e) = crate::rundir::write_atomic(&self.processes_path, &text) {
            tracing::warn!("{e:#}");
        }
    }

    fn sample(&mut self) {
        self.receive_heartbeats();
        self.progress.poll();
        let pids = self.running_pids();
        let now = sscnav_common::ipc::heartbeat::unix_ms_now();
        // Another host's processes (through the bridge) run while their heartbeats are fresh.
        let spawned = &self.spawned_pids;
        let totals = self.book.totals(&|h| {
            pids.contains(&h.pid)
                || (!spawned.contains(&h.pid) && now.saturating_sub(h.unix_ms) < REMOTE_FRESH_MS)
        });
        let any = self.book.has(ProcessKind::Actor)
            || self.book.has(ProcessKind::Learner)
            || self.book.has(ProcessKind::CompletionServer);
        let s = self.progress.sample(self.restarts, any.then_some(&totals));
        if let Ok(line) = serde_json::to_string(&s) {
            let _ = writeln!(self.progress_file, "{line}");
        }
        self.bar.set_message(status_line(&s));
        if self.bar.is_hidden() && s.t_s - self.last_logged >= 30.0 {
            tracing::info!("{}", status_line(&s));
            self.last_logged = s.t_s;
        }
        self.last_sample = Some(s);
        self.write_processes();
    }

    /// Stop every child in stages: the actors first (nothing new is produced), then the
    /// bridge (it forwarded what they sent), then the
    /// learner (it has received everything the actors sent and can checkpoint), then the
    /// completion server (actors may need it until their last step). Each stage gets
    /// SIGTERM, and SIGKILL for whoever is still alive after the grace period.
    fn shutdown(&mut self, reason: &str) {
        self.events.write("shutdown", json!({ "reason": reason }));
        for slot in &mut self.slots {
            if matches!(slot.state, State::Pending { .. }) {
                slot.state = State::Stopped;
            }
        }
        let stages: [&dyn Fn(Role) -> bool; 4] = [
            &|r| matches!(r, Role::Actor(_) | Role::Validator),
            &|r| r == Role::Bridge,
            &|r| r == Role::Learner,
            &|r| r == Role::Server,
        ];
        for in_stage in stages {
            let members: Vec<usize> = (0..self.slots.len())
                .filter(|&i| in_stage(self.slots[i].spec.role))
                .collect();
            self.stop(&members);
        }
    }

    /// SIGTERM to the running children among `members`, SIGKILL after the grace period;
    /// returns when all of them have been reaped.
    fn stop(&mut self, members: &[usize]) {
        for &i in members {
            if let State::Running { child, .. } = &self.slots[i].state {
                send_signal(child, Signal::Terminate);
            }
        }
        let deadline = Instant::now() + self.policy.grace;
        let mut killed = false;
        loop {
            self.receive_heartbeats();
            let mut running = 0;
            for &i in members {
                let status = match &mut self.slots[i].state {
                    State::Running { child, .. } => match child.try_wait() {
                        Ok(s) => s,
                        Err(e) => {
                            tracing::warn!("waiting for {}: {e}", self.slots[i].spec.role.name());
                            None
                        }
                    },
                    _ => continue,
                };
                match status {
                    Some(s) => {
                        self.record_exit(i, Exit::from_status(s), true);
                        self.slots[i].state = State::Stopped;
                    }
                    None => running += 1,
                }
            }
            if running == 0 {
                return;
            }
            if !killed && Instant::now() >= deadline {
                for &i in members {
                    if let State::Running { child, .. } = &self.slots[i].state {
                        tracing::warn!(
                            "{} did not stop within {:.0} s: SIGKILL",
                            self.slots[i].spec.role.name(),
                            self.policy.grace.as_secs_f64()
                        );
                        send_signal(child, Signal::Kill);
                    }
                }
                killed = true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// After every child exited: dead-node clean-up, launch's node dropped, the run's files
    /// removed. Returns how many files were removed.
    fn clean_up(&mut self) -> usize {
        if let Some(ipc) = self.ipc.take() {
            let (cleaned, failed) = ipc.cleanup_dead_nodes();
            if cleaned + failed > 0 {
                self.events.write(
                    "cleanup",
                    json!({ "dead_nodes": cleaned, "failed": failed }),
                );
            }
        }
        match sscnav_common::ipc::remove_run_files(&self.prefix) {
            Ok(n) => n,
            Err(e) => {
                tracing::warn!("removing the files of prefix {}: {e}", self.prefix);
                0
            }
        }
    }
}

/// (transitions, lost) in a learner checkpoint's metadata; zeros without one.
fn checkpoint_counts(path: &std::path::Path) -> (u64, u64) {
    let Ok(meta) = sscnav_common::nets::checkpoint::read_metadata(path) else {
        return (0, 0);
    };
    let get = |k: &str| meta.get(k).and_then(|v| v.parse().ok()).unwrap_or(0);
    (get("transitions"), get("lost"))
}

#[cfg(test)]
mod tests;
