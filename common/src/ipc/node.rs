//! Per-run isolation and node set-up.
//!
//! Every process of a run builds its iceoryx2 node from the run's [`RunPrefix`]: the prefix
//! goes into iceoryx2's `global.prefix`, so two runs (or two parallel tests) on one machine
//! never see each other's services, and [`remove_run_files`] can delete exactly one run's
//! files from `/dev/shm` and the iceoryx2 root directory when the run ends.

use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

/// Errors of the IPC layer.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A run prefix with characters or a length iceoryx2 file names cannot take.
    #[error(
        "invalid run prefix {found:?}: expected 1–{max} characters from [A-Za-z0-9_-]",
        max = RunPrefix::MAX_LEN
    )]
    InvalidPrefix {
        /// The prefix given.
        found: String,
    },
    /// iceoryx2 refused an operation (creating a node or service, opening a port, …).
    #[error("iceoryx2: {what}: {detail}")]
    Iceoryx {
        /// What was being done.
        what: String,
        /// iceoryx2's error, formatted.
        detail: String,
    },
    /// A message whose layout version, size or contents is not what this build expects.
    #[error("bad message on {service}: {detail}")]
    BadMessage {
        /// Service it arrived on.
        service: String,
        /// What is wrong (expected vs found).
        detail: String,
    },
    /// No completion server answered in time, or the server went away with the request
    /// (crashed, restarting, shutting down): the caller may retry, the client re-opens its
    /// ports on the next call.
    #[error("completion server not answering on {service}: {detail}")]
    ServerNotAnswering {
        /// Service the request went to.
        service: String,
        /// What happened (no server, timeout, disconnected).
        detail: String,
    },
    /// The server answered, but refused the request (bad version, map size, label).
    #[error("completion server refused the request on {service}: status {status}: {detail}")]
    Refused {
        /// Service the request went to.
        service: String,
        /// The status code of the response (see `server_to_actor::CompletionStatus`).
        status: u32,
        /// The server's error text.
        detail: String,
    },
    /// A termination request (SIGINT / SIGTERM) arrived while waiting.
    #[error("termination request (SIGINT / SIGTERM) while {during}")]
    Terminated {
        /// What the process was waiting for.
        during: String,
    },
    /// File-system error while cleaning up a run's files.
    #[error("{path}: {source}")]
    Io {
        /// File or directory.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

impl IpcError {
    /// Whether retrying later may succeed (the peer is missing or restarting), as opposed to
    /// a request that will be refused again.
    pub fn is_retryable(&self) -> bool {
        matches!(self, IpcError::ServerNotAnswering { .. })
    }

    /// Wrap an iceoryx2 error `e` raised while doing `what`.
    pub fn iceoryx(what: impl Into<String>, e: impl std::fmt::Debug) -> IpcError {
        IpcError::Iceoryx {
            what: what.into(),
            detail: format!("{e:?}"),
        }
    }
}

/// The isolation prefix of one run: 1–[`RunPrefix::MAX_LEN`] characters from `[A-Za-z0-9_-]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunPrefix(String);

impl RunPrefix {
    /// Longest prefix accepted (iceoryx2 file names are bounded; the prefix is repeated in
    /// every file name of the run).
    pub const MAX_LEN: usize = 40;

    /// Validate `s` as a run prefix.
    pub fn new(s: &str) -> Result<RunPrefix, IpcError> {
        let ok = !s.is_empty()
            && s.len() <= Self::MAX_LEN
            && s.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if ok {
            Ok(RunPrefix(s.to_string()))
        } else {
            Err(IpcError::InvalidPrefix {
                found: s.to_string(),
            })
        }
    }

    /// A prefix unique to this process and `name` (tests: each test its own prefix).
    pub fn unique(name: &str) -> RunPrefix {
        let clean: String = name
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .take(16)
            .collect();
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0);
        RunPrefix(format!("t{clean}-{}-{nanos:x}", std::process::id()))
    }

    /// The prefix as given.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The string iceoryx2 puts in front of every file of the run: `sscnav_<prefix>_`.
    pub fn file_prefix(&self) -> String {
        format!("sscnav_{}_", self.0)
    }

    /// The iceoryx2 configuration of the run (defaults with the run's file prefix).
    pub fn config(&self) -> Result<Config, IpcError> {
        let mut cfg = Config::default();
        cfg.global.prefix = FileName::new(self.file_prefix().as_bytes())
            .map_err(|e| IpcError::iceoryx(format!("file prefix of run {:?}", self.0), e))?;
        Ok(cfg)
    }
}

impl std::fmt::Display for RunPrefix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for RunPrefix {
    type Err = IpcError;
    fn from_str(s: &str) -> Result<Self, IpcError> {
        RunPrefix::new(s)
    }
}

/// Create an inter-process node named `name` in the run `prefix`.
///
/// `SignalHandlingMode::HandleTerminationRequests` (iceoryx2's default) is kept: once the
/// process waits on a node or WaitSet, SIGINT / SIGTERM become termination requests that
/// the process's loop must honour (`node.wait()` returns an error).
pub fn create_node(prefix: &RunPrefix, name: &str) -> Result<Node<ipc::Service>, IpcError> {
    let cfg = prefix.config()?;
    let node_name =
        NodeName::new(name).map_err(|e| IpcError::iceoryx(format!("node name {name:?}"), e))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&cfg)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::iceoryx(format!("creating node {name:?} in run {prefix}"), e))
}

/// Directories where iceoryx2 keeps files: shared memory and the configured root path.
fn run_file_dirs(cfg: &Config) -> Vec<PathBuf> {
    let root = String::from_utf8_lossy(cfg.global.root_path().as_bytes()).into_owned();
    vec![PathBuf::from("/dev/shm"), PathBuf::from(root)]
}

/// Files of run `prefix` left in `/dev/shm` and under the iceoryx2 root directory (for
/// checks that a shut-down was clean).
pub fn run_files(prefix: &RunPrefix) -> Result<Vec<PathBuf>, IpcError> {
    let cfg = prefix.config()?;
    let want = prefix.file_prefix();
    let mut found = Vec::new();
    for dir in run_file_dirs(&cfg) {
        collect_prefixed(&dir, &want, &mut found)?;
    }
    found.sort();
    Ok(found)
}

fn collect_prefixed(dir: &Path, want: &str, out: &mut Vec<PathBuf>) -> Result<(), IpcError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(IpcError::Io {
                path: dir.to_path_buf(),
                source,
            });
        }
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        if name.to_string_lossy().starts_with(want) {
            out.push(path);
        } else if entry.file_type().map(|t| t.is_dir()).unwrap_or(false) {
            collect_prefixed(&path, want, out)?;
        }
    }
    Ok(())
}

/// Delete every file of run `prefix` (after all its processes ended, or after a crash):
/// returns how many entries were removed.
pub fn remove_run_files(prefix: &RunPrefix) -> Result<usize, IpcError> {
    let files = run_files(prefix)?;
    for path in &files {
        let res = if path.is_dir() {
            std::fs::remove_dir_all(path)
        } else {
            std::fs::remove_file(path)
        };
        match res {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(IpcError::Io {
                    path: path.clone(),
                    source,
                });
            }
        }
    }
    Ok(files.len())
}

/// [`remove_run_files`] when no live node of run `prefix` is left (dead ones are cleaned
/// up first): what a process that used the prefix on its own (a standalone server, a refused
/// launch) does on its way out, after dropping its node. Returns how many files were
/// removed (0 while another process of the run is alive).
pub fn remove_run_files_if_unused(prefix: &RunPrefix) -> Result<usize, IpcError> {
    let cfg = prefix.config()?;
    let mut alive = 0usize;
    let listed = Node::<ipc::Service>::list(&cfg, |state| {
        match state {
            NodeState::Alive(_) => alive += 1,
            NodeState::Dead(view) => {
                let _ = view.try_remove_stale_resources();
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => alive += 1,
        }
        CallbackProgression::Continue
    });
    if listed.is_err() || alive > 0 {
        return Ok(0);
    }
    remove_run_files(prefix)
}

/// Environment variable through which `launch` tells each child its own pid.
pub const SUPERVISOR_PID_ENV: &str = "SSCNAV_SUPERVISOR_PID";

/// Whether the process was started by a supervisor (`SSCNAV_SUPERVISOR_PID` set) that is no
/// longer its parent: the supervisor died without stopping it (SIGKILL), so the child was
/// re-parented. The process loops treat this as a termination request, so a killed
/// `launch` leaves no orphaned actors, learner or server behind. Without the variable (a
/// process started by hand) it is always false.
pub fn supervisor_gone() -> bool {
    static SUPERVISOR: std::sync::OnceLock<Option<u32>> = std::sync::OnceLock::new();
    let sup = SUPERVISOR.get_or_init(|| {
        std::env::var(SUPERVISOR_PID_ENV)
            .ok()
            .and_then(|v| v.trim().parse::<u32>().ok())
    });
    sup.is_some_and(|pid| std::os::unix::process::parent_id() != pid)
}

/// For a process started by a supervisor (`SSCNAV_SUPERVISOR_PID` set): ask the kernel to
/// SIGKILL it the moment its parent ends (`PR_SET_PDEATHSIG`), so it never outlives a killed
/// supervisor (an evaluation whose report died would go on writing beside the rerun's).
/// Returns whether the supervisor is gone already (it died before the request took effect:
/// the caller should exit). Without the variable nothing is asked and it returns false.
pub fn die_with_supervisor() -> bool {
    if std::env::var_os(SUPERVISOR_PID_ENV).is_none() {
        return false;
    }
    if let Err(e) =
        rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::KILL))
    {
        tracing::warn!("cannot ask to die with the supervisor (prctl PR_SET_PDEATHSIG): {e}");
    }
    supervisor_gone()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_are_validated() {
        assert!(RunPrefix::new("run-1_a").is_ok());
        for bad in ["", "a/b", "a b", "ü", &"x".repeat(41)] {
            let err = RunPrefix::new(bad).unwrap_err().to_string();
            assert!(err.contains("invalid run prefix"), "{err}");
        }
        let u = RunPrefix::unique("my test!");
        assert!(RunPrefix::new(u.as_str()).is_ok(), "{u}");
    }

    #[test]
    fn a_node_leaves_files_only_under_its_prefix_and_they_can_be_removed() {
        let prefix = RunPrefix::unique("node");
        {
            let node = create_node(&prefix, "probe").unwrap();
            let name = ServiceName::new("sscnav/probe/x").unwrap();
            let _svc = node
                .service_builder(&name)
                .event()
                .open_or_create()
                .unwrap();
            assert!(!run_files(&prefix).unwrap().is_empty());
        }
        remove_run_files(&prefix).unwrap();
        assert_eq!(run_files(&prefix).unwrap(), Vec::<PathBuf>::new());
    }
}
