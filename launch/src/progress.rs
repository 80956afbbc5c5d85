//! Progress of a run: from the heartbeats when processes send them ([`Totals`]), else
//! from the files the children write (actors' `episodes.jsonl`, one line per finished
//! episode; the learner's `metrics.jsonl`), read incrementally. Launch turns them into
//! samples (`progress.jsonl`) and a one-line status (env steps/s, episodes, success rate,
//! updates, loss).
//!
//! Field names are read tolerantly (the first of several accepted names that is present),
//! so launch keeps working if a child adds fields.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::heartbeats::Totals;
use crate::rundir::RunDir;

/// Reads the complete lines appended to a JSONL file since the last call.
#[derive(Debug)]
pub struct JsonlTail {
    path: PathBuf,
    offset: u64,
    partial: Vec<u8>,
}

impl JsonlTail {
    /// Tail `path` from its beginning (it need not exist yet).
    pub fn new(path: PathBuf) -> JsonlTail {
        JsonlTail {
            path,
            offset: 0,
            partial: Vec::new(),
        }
    }

    /// New complete lines parsed as JSON (unparsable lines are skipped). A file that shrank
    /// (rewritten) is read again from its start.
    pub fn read_new(&mut self) -> Vec<Value> {
        let Ok(mut f) = File::open(&self.path) else {
            return Vec::new();
        };
        let len = f.metadata().map(|m| m.len()).unwrap_or(0);
        if len < self.offset {
            self.offset = 0;
            self.partial.clear();
        }
        if len == self.offset || f.seek(SeekFrom::Start(self.offset)).is_err() {
            return Vec::new();
        }
        let mut buf = Vec::new();
        if f.read_to_end(&mut buf).is_err() {
            return Vec::new();
        }
        self.offset += buf.len() as u64;
        self.partial.extend_from_slice(&buf);
        let Some(last_nl) = self.partial.iter().rposition(|&b| b == b'\n') else {
            return Vec::new();
        };
        let complete: Vec<u8> = self.partial.drain(..=last_nl).collect();
        String::from_utf8_lossy(&complete)
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    }
}

/// The first numeric field of `v` among `names`.
pub fn num(v: &Value, names: &[&str]) -> Option<f64> {
    names.iter().find_map(|n| match v.get(*n)? {
        Value::Number(x) => x.as_f64(),
        Value::Bool(b) => Some(f64::from(u8::from(*b))),
        _ => None,
    })
}

/// One progress sample (a line of `progress.jsonl`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Seconds since this launch started.
    pub t_s: f64,
    /// Seconds since the Unix epoch.
    pub unix_s: f64,
    /// Env steps of finished episodes, all actors, since the run began.
    pub env_steps: u64,
    /// Env steps per second since the previous sample.
    pub steps_per_s: f64,
    /// Finished episodes since the run began.
    pub episodes: u64,
    /// Successful ones.
    pub successes: u64,
    /// Success rate of the last [`SUCCESS_WINDOW`] episodes.
    pub success_rate: Option<f64>,
    /// Learner updates (its latest metrics line).
    pub updates: u64,
    /// Learner updates per second since the previous sample.
    pub updates_per_s: f64,
    /// Latest learner loss.
    pub loss: Option<f64>,
    /// Transitions the learner says it received.
    pub transitions_received: u64,
    /// Transitions the actors published (heartbeats; summed over every actor process).
    #[serde(default)]
    pub transitions_published: u64,
    /// Transitions the learner counted as lost (heartbeats).
    #[serde(default)]
    pub transitions_lost: u64,
    /// Requests the completion server answered (heartbeats).
    #[serde(default)]
    pub completion_requests: u64,
    /// Whether the counters came from heartbeats (else from the JSONL files).
    #[serde(default)]
    pub from_heartbeats: bool,
    /// Restarts of children during this launch.
    pub restarts: u64,
}

/// Episodes in the moving success rate.
pub const SUCCESS_WINDOW: usize = 100;

/// Incremental reader of a run's progress.
#[derive(Debug)]
pub struct Progress {
    actors: Vec<JsonlTail>,
    learner: JsonlTail,
    recent: VecDeque<bool>,
    last: Sample,
    start: std::time::Instant,
    /// Cumulative counters.
    pub episodes: u64,
    /// Successful episodes.
    pub successes: u64,
    /// Env steps of finished episodes.
    pub env_steps: u64,
    /// Latest learner fields.
    pub updates: u64,
    /// Latest learner loss.
    pub loss: Option<f64>,
    /// Latest learner received-transitions count.
    pub received: u64,
}

impl Progress {
    /// Read the files of `dir` for the actors `actor_ids` (everything already there counts).
    pub fn new(dir: &RunDir, actor_ids: &[usize]) -> Progress {
        Progress {
            actors: actor_ids
                .iter()
                .map(|&k| JsonlTail::new(dir.actor_episodes(k)))
                .collect(),
            learner: JsonlTail::new(dir.learner_metrics()),
            recent: VecDeque::new(),
            last: Sample::default(),
            start: std::time::Instant::now(),
            episodes: 0,
            successes: 0,
            env_steps: 0,
            updates: 0,
            loss: None,
            received: 0,
        }
    }

    /// Read what was appended since the last poll.
    pub fn poll(&mut self) {
        for tail in &mut self.actors {
            for ep in tail.read_new() {
                self.episodes += 1;
                let success = num(&ep, &["success", "succeeded"]).unwrap_or(0.0) > 0.5;
                self.successes += u64::from(success);
                self.env_steps += num(&ep, &["steps", "env_steps", "length"]).unwrap_or(0.0) as u64;
                self.recent.push_back(success);
                if self.recent.len() > SUCCESS_WINDOW {
                    self.recent.pop_front();
                }
            }
        }
        for m in self.learner.read_new() {
            if let Some(u) = num(&m, &["updates", "update", "step"]) {
                self.updates = u as u64;
            }
            if let Some(l) = num(&m, &["loss"]) {
                self.loss = Some(l);
            }
            if let Some(r) = num(
                &m,
                &[
                    "transitions_received",
                    "received",
                    "transitions",
                    "received_transitions",
                ],
            ) {
                self.received = r as u64;
            }
        }
    }

    /// A sample now (rates over the time since the previous sample): counters from the
    /// heartbeat `totals` where processes sent them, else from the files.
    pub fn sample(&mut self, restarts: u64, totals: Option<&Totals>) -> Sample {
        let t = self.start.elapsed().as_secs_f64();
        let dt = (t - self.last.t_s).max(1e-6);
        let first = self.last.unix_s == 0.0;
        let rate = |now: u64, before: u64| {
            if first {
                0.0
            } else {
                now.saturating_sub(before) as f64 / dt
            }
        };
        let file_rate = (!self.recent.is_empty())
            .then(|| self.recent.iter().filter(|&&b| b).count() as f64 / self.recent.len() as f64);
        let mut s = Sample {
            t_s: t,
            unix_s: crate::events::unix_now(),
            env_steps: self.env_steps,
            episodes: self.episodes,
            successes: self.successes,
            success_rate: file_rate,
            updates: self.updates,
            loss: self.loss,
            transitions_received: self.received,
            restarts,
            ..Sample::default()
        };
        if let Some(h) = totals {
            s.from_heartbeats = true;
            if h.actors > 0 {
                s.env_steps = h.env_steps;
                s.episodes = h.episodes;
                s.successes = h.successes;
                if file_rate.is_none() && h.episodes > 0 {
                    s.success_rate = Some(h.successes as f64 / h.episodes as f64);
                }
            }
            if h.updates > 0 || h.received > 0 {
                s.updates = h.updates;
                s.loss = h.loss.or(self.loss);
                s.transitions_received = h.received;
            }
            s.transitions_published = h.published;
            s.transitions_lost = h.lost;
            s.completion_requests = h.requests;
        }
        s.steps_per_s = rate(s.env_steps, self.last.env_steps);
        s.updates_per_s = rate(s.updates, self.last.updates);
        self.last = s.clone();
        s
    }
}

/// The status line of a sample.
pub fn status_line(s: &Sample) -> String {
    format!(
        "{:.1} steps/s | {} episodes | success {} | {} updates | loss {} | {} restarts",
        s.steps_per_s,
        s.episodes,
        s.success_rate
            .map(|r| format!("{:.1}%", 100.0 * r))
            .unwrap_or_else(|| "-".into()),
        s.updates,
        s.loss
            .map(|l| format!("{l:.4}"))
            .unwrap_or_else(|| "-".into()),
        s.restarts
    )
}

/// Every sample of a `progress.jsonl`.
pub fn read_samples(path: &Path) -> Vec<Sample> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn a_tail_returns_only_complete_new_lines() {
        let dir = std::env::temp_dir().join(format!("launch-tail-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("x.jsonl");
        let mut tail = JsonlTail::new(path.clone());
        assert!(tail.read_new().is_empty());
        let mut f = File::create(&path).unwrap();
        write!(f, "{{\"a\":1}}\n{{\"a\":").unwrap();
        f.flush().unwrap();
        let got = tail.read_new();
        assert_eq!(got.len(), 1);
        assert_eq!(got[0]["a"], 1);
        writeln!(f, "2}}").unwrap();
        f.flush().unwrap();
        let got = tail.read_new();
        assert_eq!(got.len(), 1);
        assert_eq!(got[0]["a"], 2);
        assert!(tail.read_new().is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn progress_counts_episodes_and_follows_the_learner() {
        let root = std::env::temp_dir().join(format!("launch-progress-{}", std::process::id()));
        let dir = RunDir::new(&root);
        for k in 0..2 {
            let p = dir.actor_episodes(k);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(
                &p,
                format!(
                    "{{\"success\":true,\"steps\":10}}\n{{\"success\":{},\"steps\":5}}\n",
                    k == 0
                ),
            )
            .unwrap();
        }
        std::fs::create_dir_all(dir.learner_metrics().parent().unwrap()).unwrap();
        std::fs::write(
            dir.learner_metrics(),
            "{\"updates\":5,\"loss\":0.5}\n{\"updates\":9,\"loss\":0.25,\"received\":30}\n",
        )
        .unwrap();
        let mut p = Progress::new(&dir, &[0, 1]);
        p.poll();
        let s = p.sample(1, None);
        assert_eq!((s.episodes, s.successes, s.env_steps), (4, 3, 30));
        assert_eq!(s.success_rate, Some(0.75));
        assert_eq!(
            (s.updates, s.loss, s.transitions_received),
            (9, Some(0.25), 30)
        );
        assert!(status_line(&s).contains("75.0%"));
        std::fs::remove_dir_all(&root).unwrap();
    }
}
