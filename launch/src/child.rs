//! One child process: what to run (binary, arguments, environment, log file), spawning it
//! with its output appended to its log, signalling it, and describing how it ended.

use std::fs::OpenOptions;
use std::io::Write;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};

use anyhow::Context;
use iceoryx2_bb_posix::process::{Process, ProcessId};
use iceoryx2_bb_posix::signal::Signal;

/// The role of a child in the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// The completion server (started first).
    Server,
    /// The learner (its clean exit ends the run).
    Learner,
    /// Actor `k`.
    Actor(usize),
    /// The bridge between hosts (`launch bridge`): on the head with `--listen`, on every
    /// actor host.
    Bridge,
    /// The validation evaluator (`launch validate --watch`), with a `[validation]` section.
    Validator,
}

impl Role {
    /// Process name: `completion-server`, `learner`, `actor-<k>` (log file and event name).
    pub fn name(self) -> String {
        match self {
            Role::Server => "completion-server".into(),
            Role::Learner => "learner".into(),
            Role::Actor(k) => format!("actor-{k}"),
            Role::Bridge => "bridge".into(),
            Role::Validator => "validator".into(),
        }
    }

    /// The heartbeat kind this role sends.
    pub fn kind(self) -> sscnav_common::ipc::heartbeat::ProcessKind {
        use sscnav_common::ipc::heartbeat::ProcessKind;
        match self {
            Role::Server => ProcessKind::CompletionServer,
            Role::Learner => ProcessKind::Learner,
            Role::Actor(_) => ProcessKind::Actor,
            Role::Bridge => ProcessKind::Bridge,
            Role::Validator => ProcessKind::Tool,
        }
    }
}

/// What to run for one child.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcSpec {
    /// Role in the run.
    pub role: Role,
    /// Executable.
    pub program: PathBuf,
    /// Arguments.
    pub args: Vec<String>,
    /// Extra environment.
    pub env: Vec<(String, String)>,
    /// Log file (stdout and stderr, appended).
    pub log: PathBuf,
}

impl ProcSpec {
    /// The command line as one string (for events and messages).
    pub fn command_line(&self) -> String {
        let mut s = self.program.display().to_string();
        for a in &self.args {
            s.push(' ');
            s.push_str(a);
        }
        s
    }

    /// Spawn it with `spawn_index` (0 for the first start) in `SSCNAV_SPAWN_INDEX`.
    pub fn spawn(&self, spawn_index: u64) -> anyhow::Result<Child> {
        let mut log = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .with_context(|| format!("opening log {}", self.log.display()))?;
        writeln!(
            log,
            "==== launch: spawn {spawn_index} of {} at {:.3} ====\n$ {}",
            self.role.name(),
            crate::events::unix_now(),
            self.command_line()
        )
        .with_context(|| format!("writing {}", self.log.display()))?;
        let err = log.try_clone()?;
        let mut cmd = Command::new(&self.program);
        cmd.args(&self.args)
            .stdin(Stdio::null())
            .stdout(Stdio::from(log))
            .stderr(Stdio::from(err))
            .env("SSCNAV_SPAWN_INDEX", spawn_index.to_string())
            // A child whose parent is no longer this process stops by itself (launch was
            // SIGKILLed): see `sscnav_common::ipc::supervisor_gone`.
            .env(
                sscnav_common::ipc::SUPERVISOR_PID_ENV,
                std::process::id().to_string(),
            );
        for (k, v) in &self.env {
            cmd.env(k, v);
        }
        cmd.spawn()
            .with_context(|| format!("spawning {}", self.command_line()))
    }
}

/// Send `signal` to a child that has not been reaped yet (so its pid is still its own).
pub fn send_signal(child: &Child, signal: Signal) {
    let pid = ProcessId::new(child.id() as i32);
    if let Err(e) = Process::from_pid(pid).send_signal(signal) {
        tracing::debug!("signal {signal:?} to pid {}: {e:?}", child.id());
    }
}

/// How a child ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// It exited with this code.
    Code(i32),
    /// A signal ended it.
    Signal(i32),
}

impl Exit {
    /// From the status `wait` returned.
    pub fn from_status(s: ExitStatus) -> Exit {
        match (s.code(), s.signal()) {
            (Some(c), _) => Exit::Code(c),
            (None, Some(sig)) => Exit::Signal(sig),
            (None, None) => Exit::Code(-1),
        }
    }

    /// Exit code 0.
    pub fn is_success(self) -> bool {
        self == Exit::Code(0)
    }

    /// Exit code [`sscnav_common::exit::CONFIG_ERROR`]: the child refused its configuration
    /// and would refuse it again on every restart.
    pub fn is_config_error(self) -> bool {
        self == Exit::Code(i32::from(sscnav_common::exit::CONFIG_ERROR))
    }

    /// `{"code": c}` or `{"signal": s, "signal_name": "SIGKILL"}`.
    pub fn json(self) -> serde_json::Value {
        match self {
            Exit::Code(c) => serde_json::json!({ "code": c }),
            Exit::Signal(s) => serde_json::json!({ "signal": s, "signal_name": signal_name(s) }),
        }
    }
}

/// Name of a common signal number (Linux numbering).
pub fn signal_name(sig: i32) -> &'static str {
    match sig {
        1 => "SIGHUP",
        2 => "SIGINT",
        3 => "SIGQUIT",
        4 => "SIGILL",
        6 => "SIGABRT",
        7 => "SIGBUS",
        8 => "SIGFPE",
        9 => "SIGKILL",
        11 => "SIGSEGV",
        13 => "SIGPIPE",
        15 => "SIGTERM",
        _ => "signal",
    }
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Exit::Code(c) => write!(f, "exit code {c}"),
            Exit::Signal(s) => write!(f, "killed by signal {s} ({})", signal_name(*s)),
        }
    }
}

/// The last `n` lines a log file got from its latest spawn (for error messages), empty if
/// unreadable.
pub fn log_tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    let from = lines
        .iter()
        .rposition(|l| l.starts_with("==== launch: spawn"))
        .unwrap_or(0);
    let lines = &lines[from..];
    let tail = lines[lines.len().saturating_sub(n)..].join("\n");
    // The spawn header is the marker line and the `$ command` line.
    let logged = lines
        .iter()
        .skip(1)
        .filter(|l| !l.starts_with("$ "))
        .count();
    if logged > 0 {
        return tail;
    }
    // Nothing logged since the spawn: say whether the disk could take a line at all.
    let dir = path.parent().unwrap_or(Path::new("."));
    let probe = dir.join(format!(".launch-probe.{}", std::process::id()));
    let why = match std::fs::write(&probe, b"probe") {
        Ok(()) => "nothing logged since this spawn (it failed before its first line)".to_string(),
        Err(e) => format!(
            "nothing logged since this spawn, and writing into {} fails: {e} (a full disk?)",
            dir.display()
        ),
    };
    let _ = std::fs::remove_file(&probe);
    if tail.is_empty() {
        why
    } else {
        format!("{tail}\n({why})")
    }
}

/// The error a child printed last in its latest spawn's log (the line `Error: …` of a
/// binary's `main`, `error: …` of launch's own), without its `Error: ` prefix: what a
/// message about its exit quotes however long a backtrace follows it.
pub fn last_error_line(path: &Path) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    let lines: Vec<&str> = text.lines().collect();
    let from = lines
        .iter()
        .rposition(|l| l.starts_with("==== launch: spawn"))
        .unwrap_or(0);
    lines[from..].iter().rev().find_map(|l| {
        l.strip_prefix("Error: ")
            .or_else(|| l.strip_prefix("error: "))
            .map(str::to_string)
    })
}

/// Where the child binaries are: `dir` if given, else the directory of this executable
/// (cargo puts every workspace binary of a profile there).
pub fn binary(dir: Option<&Path>, name: &str) -> anyhow::Result<PathBuf> {
    let dir = match dir {
        Some(d) => d.to_path_buf(),
        None => std::env::current_exe()
            .context("locating the launch executable")?
            .parent()
            .map(Path::to_path_buf)
            .context("the launch executable has no directory")?,
    };
    let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if path.is_file() {
        Ok(path)
    } else {
        anyhow::bail!(
            "binary '{name}' not found at {} (build the workspace binaries: `cargo build --release --workspace --bins`, or pass --bin-dir)",
            path.display()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exits_are_described_with_code_or_signal() {
        assert_eq!(Exit::Code(3).to_string(), "exit code 3");
        assert_eq!(Exit::Signal(9).to_string(), "killed by signal 9 (SIGKILL)");
        assert!(Exit::Code(0).is_success() && !Exit::Signal(15).is_success());
        assert!(Exit::Code(78).is_config_error());
        assert!(!Exit::Code(1).is_config_error() && !Exit::Signal(78).is_config_error());
        assert_eq!(Exit::Signal(9).json()["signal_name"], "SIGKILL");
    }

    #[test]
    fn a_spawned_child_logs_into_its_file_with_a_header() {
        let dir = std::env::temp_dir().join(format!("launch-child-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let spec = ProcSpec {
            role: Role::Actor(1),
            program: PathBuf::from("/bin/sh"),
            args: vec!["-c".into(), "echo out; echo err >&2; exit 3".into()],
            env: vec![("RAYON_NUM_THREADS".into(), "1".into())],
            log: dir.join("actor-1.log"),
        };
        for k in 0..2 {
            let status = spec.spawn(k).unwrap().wait().unwrap();
            assert_eq!(Exit::from_status(status), Exit::Code(3));
        }
        let log = std::fs::read_to_string(&spec.log).unwrap();
        assert_eq!(log.matches("out\n").count(), 2, "{log}");
        assert_eq!(log.matches("err\n").count(), 2, "{log}");
        assert!(log.contains("spawn 1 of actor-1"), "{log}");
        assert_eq!(log_tail(&spec.log, 2), "out\nerr");
        // The last error line of the latest spawn, however long a backtrace after it.
        let mut text = std::fs::read_to_string(&spec.log).unwrap();
        text.push_str("Error: run.toml: actors.count = 99\n\nStack backtrace:\n   0: main\n");
        std::fs::write(&spec.log, &text).unwrap();
        assert_eq!(
            last_error_line(&spec.log).as_deref(),
            Some("run.toml: actors.count = 99")
        );
        // A spawn that logged nothing says so instead of an empty tail.
        std::fs::write(
            &spec.log,
            "==== launch: spawn 2 of actor-1 ====\n$ /bin/sh -c x\n",
        )
        .unwrap();
        let tail = log_tail(&spec.log, 5);
        assert!(tail.contains("nothing logged since this spawn"), "{tail}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
