//! Per-episode results and their JSON-lines file (one object per line, flushed per line, so
//! an interrupted run resumes where it stopped).

use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The runner's stop checker said stop.
    StopChecker,
    /// The agent chose to stop.
    Agent,
    /// The step limit was reached.
    StepLimit,
}

/// Results of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Episode id.
    pub episode_id: String,
    /// House.
    pub scene_id: String,
    /// Target category name.
    pub category: String,
    /// Agent name.
    pub agent: String,
    /// Success (stop, proximity, visibility).
    pub success: bool,
    /// SPL.
    pub spl: f32,
    /// Actions taken, the final stop included.
    pub steps: u32,
    /// Floor-plane length walked, metres.
    pub path_length: f32,
    /// Steps with a collision.
    pub collisions: u32,
    /// Best path length of the episode, metres.
    pub geodesic_distance: f32,
    /// Geodesic distance to the closest target's success region at the end, metres.
    pub final_distance_to_goal: f32,
    /// Why the episode ended.
    pub stop_reason: StopReason,
}

/// Episodes the stop checker ended, and how many of them short of success (a false stop:
/// the checker saw the target within 1 m where the episode's success rule did not agree).
pub fn false_stops(results: &[EpisodeResult]) -> (usize, usize) {
    results
        .iter()
        .filter(|r| r.stop_reason == StopReason::StopChecker)
        .fold((0, 0), |(n, f), r| (n + 1, f + usize::from(!r.success)))
}

/// Errors reading or writing results.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    /// File input/output.
    #[error("results file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A line that is not a result.
    #[error("results file {path}, line {line}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Two lines for one episode that disagree: which one counts cannot be told.
    #[error(
        "results file {path}: line {line} has episode '{episode_id}' with other results than line {first_line}: two evaluations wrote into one directory; move the file away and evaluate again"
    )]
    Conflict {
        /// The file.
        path: String,
        /// The episode.
        episode_id: String,
        /// 1-based line of its first result.
        first_line: usize,
        /// 1-based line of the disagreeing one.
        line: usize,
    },
    /// Another process writes into the directory.
    #[error(transparent)]
    Lock(#[from] super::lock::LockError),
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> ResultsError + '_ {
    move |source| ResultsError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Results already in a JSON-lines file, by episode id (empty if the file does not exist).
/// A last line without its newline (a run killed mid-write) is ignored and cut off the file;
/// any other bad line is an error. A second line for an episode is dropped with a warning
/// when it repeats the first exactly, and refused ([`ResultsError::Conflict`]) when it does
/// not: each episode counts once, and never by a "last wins" guess.
pub fn load_results(path: &Path) -> Result<HashMap<String, EpisodeResult>, ResultsError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(HashMap::new()),
        Err(e) => return Err(io(path)(e)),
    };
    let mut out: HashMap<String, EpisodeResult> = HashMap::new();
    let mut first_line: HashMap<String, usize> = HashMap::new();
    let mut repeated = 0usize;
    let complete = text.rfind('\n').map_or(0, |i| i + 1);
    for (k, line) in text[..complete].lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let r: EpisodeResult = serde_json::from_str(line).map_err(|e| ResultsError::Parse {
            path: path.display().to_string(),
            line: k + 1,
            message: e.to_string(),
        })?;
        match out.get(&r.episode_id) {
            Some(old) if *old == r => repeated += 1,
            Some(_) => {
                return Err(ResultsError::Conflict {
                    path: path.display().to_string(),
                    first_line: first_line.get(&r.episode_id).copied().unwrap_or(0),
                    episode_id: r.episode_id,
                    line: k + 1,
                });
            }
            None => {
                first_line.insert(r.episode_id.clone(), k + 1);
                out.insert(r.episode_id.clone(), r);
            }
        }
    }
    if repeated > 0 {
        tracing::warn!(
            "{}: {repeated} line(s) repeat an earlier result of the same episode exactly; each episode is counted once",
            path.display()
        );
    }
    if complete < text.len() {
        tracing::warn!("{}: dropping an unfinished last line", path.display());
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(io(path))?;
        f.set_len(complete as u64).map_err(io(path))?;
    }
    Ok(out)
}

/// Appends results to a JSON-lines file, one flushed line each.
#[derive(Debug)]
pub struct ResultsWriter {
    path: std::path::PathBuf,
    file: std::fs::File,
}

impl ResultsWriter {
    /// Open (create or append).
    pub fn open(path: &Path) -> Result<ResultsWriter, ResultsError> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(io(path))?;
        Ok(ResultsWriter {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Append one result and flush it.
    pub fn write(&mut self, r: &EpisodeResult) -> Result<(), ResultsError> {
        let mut line = serde_json::to_string(r).map_err(|e| ResultsError::Parse {
            path: self.path.display().to_string(),
            line: 0,
            message: e.to_string(),
        })?;
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.flush())
            .map_err(io(&self.path))
    }
}

/// Write a file atomically: a temporary file next to it, then a rename.
pub fn write_atomic(path: &Path, contents: &str) -> Result<(), ResultsError> {
    let tmp = path.with_extension("tmp");
    let done = std::fs::write(&tmp, contents)
        .map_err(io(&tmp))
        .and_then(|()| std::fs::rename(&tmp, path).map_err(io(path)));
    if done.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    done
}
