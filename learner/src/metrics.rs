//! `metrics.jsonl`: one JSON object a line, appended (a resumed learner continues the file).
//!
//! Fields: `updates`, `transitions` (received in total), `lost`, `rejected`, `loss` and
//! `mean_q` / `mean_target` (means over the window), `replay_size`, `updates_per_s` (over the
//! window), `wall_s` (since this process started), `unix_ms`; with demonstrations also `margin`
//! (the mean large-margin loss) and `pretraining` (true while the updates are on
//! demonstrations alone).

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct MetricsLine {
    /// Updates done in total.
    pub updates: u64,
    /// Transitions received in total (across restarts).
    pub transitions: u64,
    /// Transitions lost (sequence gaps, across learner restarts).
    pub lost: u64,
    /// Messages refused (bad layout, another map size).
    pub rejected: u64,
    /// Mean loss over the window.
    pub loss: f32,
    /// Mean Q(s, a) over the window.
    pub mean_q: f32,
    /// Mean double-DQN target over the window.
    pub mean_target: f32,
    /// Sampleable transitions in the replay buffer.
    pub replay_size: u64,
    /// Updates per second over the window.
    pub updates_per_s: f32,
    /// Seconds since this process started.
    pub wall_s: f64,
    /// Wall clock, ms since the Unix epoch.
    pub unix_ms: u64,
    /// Mean large-margin loss of the window's demonstration samples (runs with
    /// `[demonstrations]` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub margin: Option<f32>,
    /// Updates of the window on demonstrations alone (the pretraining phase).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub pretraining: bool,
}

/// Appends lines to `metrics.jsonl`.
#[derive(Debug)]
pub struct MetricsWriter {
    path: PathBuf,
    file: std::fs::File,
}

impl MetricsWriter {
    /// Open (append) `path`.
    pub fn open(path: &Path) -> anyhow::Result<MetricsWriter> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(MetricsWriter {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Append one line and flush it.
    pub fn write(&mut self, line: &MetricsLine) -> anyhow::Result<()> {
        let mut s = serde_json::to_string(line)?;
        s.push('\n');
        self.file
            .write_all(s.as_bytes())
            .and_then(|_| self.file.flush())
            .map_err(|e| anyhow::anyhow!("{}: {e}", self.path.display()))
    }
}

/// Accumulates update statistics between metric lines.
#[derive(Debug, Default, Clone, Copy)]
pub struct Window {
    /// Updates in the window.
    pub n: u64,
    /// Σ loss.
    pub loss: f64,
    /// Σ mean Q.
    pub q: f64,
    /// Σ mean target.
    pub target: f64,
    /// Σ margin loss.
    pub margin: f64,
}

impl Window {
    /// Add one update.
    pub fn add(&mut self, s: &sscnav_common::dqn::train::UpdateStats) {
        self.n += 1;
        self.loss += f64::from(s.loss);
        self.q += f64::from(s.mean_q);
        self.target += f64::from(s.mean_target);
        self.margin += f64::from(s.margin);
    }

    /// Mean margin loss (0 when empty).
    pub fn mean_margin(&self) -> f32 {
        if self.n == 0 {
            0.0
        } else {
            (self.margin / self.n as f64) as f32
        }
    }

    /// Means `(loss, q, target)` (0 when empty).
    pub fn means(&self) -> (f32, f32, f32) {
        if self.n == 0 {
            // The mean of nothing: no loss to show (a heartbeat's NaN reads as "none yet").
            return (f32::NAN, f32::NAN, f32::NAN);
        }
        let n = self.n as f64;
        (
            (self.loss / n) as f32,
            (self.q / n) as f32,
            (self.target / n) as f32,
        )
    }
}
