//! Helpers for the workspace-level tests: locate the real binaries of the other crates.
//!
//! Cargo only sets `CARGO_BIN_EXE_<name>` for binaries of a test's own package, so the
//! tests here find `actor`, `learner`, `completion-server` and `launch` next to the test
//! executable's target directory. The README's test command builds them first.

use std::path::PathBuf;
use std::process::{Command, Output};

/// Path of a workspace binary (`"actor"`, `"launch"` …) in the same target directory as
/// the running test, or an error that says how to build it.
pub fn bin_path(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    // target/<profile>/deps/<test-exe>
    let profile_dir = exe.parent().and_then(|deps| deps.parent()).ok_or_else(|| {
        anyhow::anyhow!("cannot locate the target directory from {}", exe.display())
    })?;
    let path = profile_dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if path.is_file() {
        Ok(path)
    } else {
        anyhow::bail!(
            "binary '{name}' not found at {}; build the workspace binaries first (`cargo build --workspace --bins`)",
            path.display()
        )
    }
}

/// The key `launch report` names an episode file's evaluation directories by
/// (`<agent>-<stem>-<key>`, `test-<stem>-<key>-u<updates>`): the first 8 hex digits of the
/// FNV-1a 64 fingerprint of its bytes (`actor::eval::fingerprint`).
pub fn episodes_key(path: &std::path::Path) -> anyhow::Result<String> {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in &std::fs::read(path)? {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    Ok(format!("{h:016x}")[..8].to_string())
}

/// The directories under `root` (any depth) whose name starts with `head` and ends with
/// `tail`, sorted.
pub fn dirs_named(root: &std::path::Path, head: &str, tail: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with(head) && name.ends_with(tail) {
                    out.push(p.clone());
                }
                stack.push(p);
            }
        }
    }
    out.sort();
    out
}

/// A fresh temporary directory under the target directory, unique per test name.
pub fn temp_dir(test: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let base = exe
        .parent()
        .and_then(|d| d.parent())
        .map(|p| p.join("test-tmp"))
        .ok_or_else(|| anyhow::anyhow!("cannot locate the target directory"))?;
    let dir = base.join(format!("{test}-{}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// Run a workspace binary with `args` and one compute thread, and collect its output.
pub fn run_bin(name: &str, args: &[&str]) -> anyhow::Result<Output> {
    Ok(Command::new(bin_path(name)?)
        .args(args)
        .env("RAYON_NUM_THREADS", "1")
        .output()?)
}

/// `kill -SIGNAL -- TARGET` (a pid, or `-PGID` for a process group); errors are ignored
/// (the target may be gone already).
pub fn kill(target: &str, signal: &str) {
    let _ = Command::new("kill")
        .args([&format!("-{signal}"), "--", target])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status();
}

/// Kills process group `pgid` (a launch and every child) if not disarmed (dropped) in time:
/// a test's guard against a hang, never a limit on how long a healthy run may take.
#[derive(Debug)]
pub struct Watchdog {
    stop: Option<std::sync::mpsc::Sender<()>>,
    fired: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Watchdog {
    /// Arm a watchdog on process group `pgid`.
    pub fn arm(pgid: u32, limit: std::time::Duration) -> Watchdog {
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        let fired = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let f = fired.clone();
        let thread = std::thread::spawn(move || {
            if let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = rx.recv_timeout(limit) {
                f.store(true, std::sync::atomic::Ordering::SeqCst);
                kill(&format!("-{pgid}"), "KILL");
            }
        });
        Watchdog {
            stop: Some(tx),
            fired,
            thread: Some(thread),
        }
    }

    /// Whether it fired.
    pub fn fired(&self) -> bool {
        self.fired.load(std::sync::atomic::Ordering::SeqCst)
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The JSON lines of a file (missing file: none; unparsable lines skipped).
pub fn jsonl(path: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}
