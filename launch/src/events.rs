//! `launch.jsonl`: one JSON object per line for everything launch does to its children, so
//! a run's history (spawns, exits with code or signal, restarts, shut-down) can be read back
//! by tools and by `launch status`.
//!
//! Every line has `t` (seconds since the Unix epoch), `event` and, for process events,
//! `process`; the rest depends on the event:
//!
//! | event | fields |
//! |---|---|
//! | `launch` | `run`, `prefix`, `run_dir`, `launches` |
//! | `spawn` | `process`, `pid`, `spawn` (index over the run's lifetime), `args` |
//! | `ready` | `process`, `after_s` (the completion server's service exists) |
//! | `alive` | `process`, `pid`, `after_s`, `updates`, `env_steps`, `episodes`, `transitions` (its first running heartbeat) |
//! | `exit` | `process`, `pid`, `code` or `signal`, `uptime_s`, `expected` |
//! | `restart` | `process`, `in_s` (back-off), `crashes_last_minute` |
//! | `cleanup` | `dead_nodes`, `failed` |
//! | `shutdown` | `reason` (`finished`, `interrupted`, `error`) |
//! | `stopped` | `reason`, `removed_files` |

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::{Map, Value, json};

/// Seconds since the Unix epoch.
pub fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Appends events to `launch.jsonl`.
#[derive(Debug)]
pub struct EventLog {
    file: File,
    path: PathBuf,
}

impl EventLog {
    /// Open `path` for appending (created if missing).
    pub fn open(path: &Path) -> anyhow::Result<EventLog> {
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("opening {}", path.display()))?;
        Ok(EventLog {
            file,
            path: path.to_path_buf(),
        })
    }

    /// Append `event` with `fields` (an object) and the current time.
    pub fn write(&mut self, event: &str, fields: Value) {
        let mut obj = Map::new();
        obj.insert("t".into(), json!(unix_now()));
        obj.insert("event".into(), json!(event));
        if let Value::Object(m) = fields {
            obj.extend(m);
        }
        let line = Value::Object(obj).to_string();
        if let Err(e) = writeln!(self.file, "{line}") {
            tracing::warn!("cannot append to {}: {e}", self.path.display());
        }
    }
}

/// Read every event of `path` (lines that are not JSON objects are skipped).
pub fn read_events(path: &Path) -> anyhow::Result<Vec<Map<String, Value>>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(text
        .lines()
        .filter_map(|l| match serde_json::from_str::<Value>(l) {
            Ok(Value::Object(m)) => Some(m),
            _ => None,
        })
        .collect())
}
