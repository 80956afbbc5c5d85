//! The heartbeats launch has received ([`Heartbeat`], one a second from every process):
//! the latest per process, and the run's totals derived from them. A process is its
//! (pid, kind, id): heartbeats from other hosts (through the bridge) may reuse a local pid,
//! never a local actor id.
//!
//! Actors' env steps, episodes and successes count across restarts, so the newest heartbeat
//! of each actor id gives them; transitions published count per process, so they add up
//! over every process an actor id has had.

use std::collections::BTreeMap;

use serde::Serialize;
use sscnav_common::ipc::heartbeat::{Heartbeat, ProcessKind};

/// The latest heartbeat of every process seen.
#[derive(Debug, Clone, Default)]
pub struct HeartbeatBook {
    by_pid: BTreeMap<(u32, u8, u32), Heartbeat>,
}

/// Totals over the run's processes.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Totals {
    /// Actor ids seen.
    pub actors: usize,
    /// Env steps over all actors (across restarts).
    pub env_steps: u64,
    /// Episodes over all actors.
    pub episodes: u64,
    /// Successful episodes.
    pub successes: u64,
    /// Transitions published, summed over every actor process.
    pub published: u64,
    /// Sum of the latest env-step rates of the running actors.
    pub steps_per_s: f64,
    /// Learner: updates (latest learner heartbeat).
    pub updates: u64,
    /// Learner: updates per second.
    pub updates_per_s: f64,
    /// Learner: transitions received.
    pub received: u64,
    /// Learner: transitions lost (sequence gaps).
    pub lost: u64,
    /// Learner: replay buffer size.
    pub replay_size: u64,
    /// Learner: mean loss since its previous heartbeat (`None` before the first update).
    pub loss: Option<f64>,
    /// Completion server: requests answered (latest server heartbeat).
    pub requests: u64,
}

/// A process's latest heartbeat, for `processes.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProcessReport {
    /// Process id.
    pub pid: u32,
    /// `actor`, `learner`, `completion-server`, `launch`, `tool`.
    pub kind: &'static str,
    /// Actor id.
    pub id: u32,
    /// 1 starting, 2 running, 3 stopping.
    pub state: u8,
    /// Heartbeat counter.
    pub seq: u64,
    /// Env steps (actor).
    pub env_steps: u64,
    /// Episodes (actor).
    pub episodes: u64,
    /// Transitions published (actor) or received (learner).
    pub transitions: u64,
    /// Updates (learner) or the update counter of the actor's weights.
    pub updates: u64,
    /// Requests answered (server).
    pub requests: u64,
    /// Lost transitions (learner).
    pub lost: u64,
    /// Per-second rate of the kind's main counter.
    pub rate: f32,
}

fn kind_name(code: u8) -> &'static str {
    match ProcessKind::from_code(code) {
        Some(ProcessKind::Actor) => "actor",
        Some(ProcessKind::Learner) => "learner",
        Some(ProcessKind::CompletionServer) => "completion-server",
        Some(ProcessKind::Launch) => "launch",
        Some(ProcessKind::Tool) => "tool",
        Some(ProcessKind::Bridge) => "bridge",
        None => "unknown",
    }
}

impl HeartbeatBook {
    /// Keep `hb` if it is the newest of its process (heartbeats of another layout version
    /// are ignored).
    pub fn record(&mut self, hb: Heartbeat) {
        if hb.layout_version != sscnav_common::ipc::heartbeat::HEARTBEAT_LAYOUT_VERSION {
            return;
        }
        let k = (hb.pid, hb.kind, hb.id);
        match self.by_pid.get(&k) {
            Some(old) if old.seq > hb.seq => {}
            _ => {
                self.by_pid.insert(k, hb);
            }
        }
    }

    /// Whether any heartbeat of `kind` arrived.
    pub fn has(&self, kind: ProcessKind) -> bool {
        self.by_pid.values().any(|h| h.kind == kind as u8)
    }

    /// The latest heartbeat of process `pid` sent as `kind`.
    pub fn of(&self, pid: u32, kind: ProcessKind) -> Option<&Heartbeat> {
        self.by_pid
            .values()
            .filter(|h| h.pid == pid && h.kind == kind as u8)
            .max_by_key(|h| h.unix_ms)
    }

    /// The update count of the newest learner heartbeat if it is the learner's last one
    /// (state stopping): how an actor host, whose learner runs on the head, sees the run end.
    pub fn learner_stopped_at(&self) -> Option<u64> {
        let l = self
            .by_pid
            .values()
            .filter(|h| h.kind == ProcessKind::Learner as u8)
            .max_by_key(|h| (h.unix_ms, h.updates))?;
        (l.state == sscnav_common::ipc::heartbeat::STATE_STOPPING).then_some(l.updates)
    }

    /// Totals over all processes; `running` says which processes are alive (their rates
    /// count).
    pub fn totals(&self, running: &dyn Fn(&Heartbeat) -> bool) -> Totals {
        let mut t = Totals::default();
        let mut newest_actor: BTreeMap<u32, &Heartbeat> = BTreeMap::new();
        let mut learner: Option<&Heartbeat> = None;
        let mut server: Option<&Heartbeat> = None;
        for h in self.by_pid.values() {
            match ProcessKind::from_code(h.kind) {
                Some(ProcessKind::Actor) => {
                    t.published += h.transitions;
                    if running(h) {
                        t.steps_per_s += f64::from(h.rate);
                    }
                    let e = newest_actor.entry(h.id).or_insert(h);
                    if (h.env_steps, h.unix_ms) > (e.env_steps, e.unix_ms) {
                        *e = h;
                    }
                }
                Some(ProcessKind::Learner)
                    if learner.is_none_or(|l| (h.updates, h.unix_ms) > (l.updates, l.unix_ms)) =>
                {
                    learner = Some(h);
                }
                Some(ProcessKind::CompletionServer)
                    if server.is_none_or(|s| h.unix_ms > s.unix_ms) =>
                {
                    server = Some(h);
                }
                _ => {}
            }
        }
        t.actors = newest_actor.len();
        for h in newest_actor.values() {
            t.env_steps += h.env_steps;
            t.episodes += h.episodes;
            t.successes += h.successes;
        }
        if let Some(l) = learner {
            t.updates = l.updates;
            t.updates_per_s = if running(l) { f64::from(l.rate) } else { 0.0 };
            t.received = l.transitions;
            t.lost = l.lost;
            t.replay_size = l.replay_size;
            t.loss = (l.updates > 0 && l.loss.is_finite()).then_some(f64::from(l.loss));
        }
        if let Some(s) = server {
            t.requests = s.requests;
        }
        t
    }

    /// Every process's latest heartbeat.
    pub fn reports(&self) -> Vec<ProcessReport> {
        self.by_pid
            .values()
            .map(|h| ProcessReport {
                pid: h.pid,
                kind: kind_name(h.kind),
                id: h.id,
                state: h.state,
                seq: h.seq,
                env_steps: h.env_steps,
                episodes: h.episodes,
                transitions: h.transitions,
                updates: h.updates,
                requests: h.requests,
                lost: h.lost,
                rate: h.rate,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sscnav_common::ipc::heartbeat::STATE_RUNNING;

    fn hb(kind: ProcessKind, id: u32, pid: u32, seq: u64) -> Heartbeat {
        Heartbeat {
            pid,
            unix_ms: 1000 + seq,
            ..Heartbeat::new(kind, id, seq, STATE_RUNNING)
        }
    }

    #[test]
    fn totals_follow_restarted_actors_and_the_newest_learner() {
        let mut book = HeartbeatBook::default();
        // Actor 0's first process published 50 transitions over 100 steps, then died; its
        // restart continues the step count and has published 10 more.
        book.record(Heartbeat {
            env_steps: 100,
            episodes: 4,
            successes: 1,
            transitions: 50,
            rate: 9.0,
            ..hb(ProcessKind::Actor, 0, 11, 5)
        });
        book.record(Heartbeat {
            env_steps: 120,
            episodes: 5,
            successes: 2,
            transitions: 10,
            rate: 7.0,
            ..hb(ProcessKind::Actor, 0, 12, 1)
        });
        book.record(Heartbeat {
            env_steps: 30,
            episodes: 1,
            transitions: 30,
            rate: 5.0,
            ..hb(ProcessKind::Actor, 1, 13, 3)
        });
        // An older heartbeat of pid 13 does not replace the newer one.
        book.record(Heartbeat {
            transitions: 1,
            ..hb(ProcessKind::Actor, 1, 13, 2)
        });
        book.record(Heartbeat {
            updates: 40,
            transitions: 88,
            lost: 2,
            loss: 0.5,
            rate: 3.0,
            ..hb(ProcessKind::Learner, 0, 20, 9)
        });
        let t = book.totals(&|h| h.pid != 11);
        assert_eq!(t.actors, 2);
        assert_eq!((t.env_steps, t.episodes, t.successes), (150, 6, 2));
        assert_eq!(t.published, 90);
        assert_eq!(t.steps_per_s, 12.0);
        assert_eq!((t.updates, t.received, t.lost), (40, 88, 2));
        assert_eq!(t.loss, Some(0.5));
        assert!(book.has(ProcessKind::Learner) && !book.has(ProcessKind::CompletionServer));
        assert_eq!(book.reports().len(), 4);
    }
}
