//! The run directory: where every file of a run lives, the run's iceoryx2 prefix, the
//! config snapshot and launch's own resumable state.
//!
//! ```text
//! runs/<run.name>/
//!   config.toml            the run file as the run uses it (paths made absolute)
//!   launch.jsonl           launch's events: spawn, exit (code / signal), restart, shutdown
//!   launch-state.json      launches so far and spawns per process (restart counters)
//!   launch.pid             pid of the launch that owns the directory while it runs
//!   progress.jsonl         launch's progress samples (steps/s, episodes, success, loss)
//!   processes.json         the latest heartbeat of every process (every sample, and at the end)
//!   logs/<process>.log     stdout + stderr of each child, appended across restarts
//!   learner/               the learner's checkpoint.safetensors and metrics.jsonl
//!   actor-<k>/             actor k's episodes.jsonl
//!   plots/*.png            curves written when the run stops
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};
use sscnav_common::ipc::RunPrefix;
use sscnav_common::runfile::RunFile;

/// Paths of one run directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The run directory at `root` (nothing is created).
    pub fn new(root: impl Into<PathBuf>) -> RunDir {
        RunDir { root: root.into() }
    }

    /// `runs/<run.name>` unless `explicit` is given.
    pub fn for_run(rf: &RunFile, explicit: Option<&Path>) -> RunDir {
        match explicit {
            Some(p) => RunDir::new(p),
            None => RunDir::new(Path::new("runs").join(&rf.run.name)),
        }
    }

    /// Create the directory and its `logs/` and `plots/` folders.
    pub fn create(&self) -> anyhow::Result<()> {
        for d in [self.root.clone(), self.logs_dir(), self.plots_dir()] {
            std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
        }
        Ok(())
    }

    /// The directory itself.
    pub fn root(&self) -> &Path {
        &self.root
    }
    /// `config.toml`.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }
    /// `launch.jsonl`.
    pub fn events(&self) -> PathBuf {
        self.root.join("launch.jsonl")
    }
    /// `launch-state.json`.
    pub fn state(&self) -> PathBuf {
        self.root.join("launch-state.json")
    }
    /// `launch.pid`.
    pub fn pid_file(&self) -> PathBuf {
        self.root.join("launch.pid")
    }
    /// `progress.jsonl`.
    pub fn progress(&self) -> PathBuf {
        self.root.join("progress.jsonl")
    }
    /// `processes.json`: the latest heartbeat of every process launch saw.
    pub fn processes(&self) -> PathBuf {
        self.root.join("processes.json")
    }
    /// `logs/`.
    pub fn logs_dir(&self) -> PathBuf {
        self.root.join("logs")
    }
    /// `tls/`: the run's certificate authority and the head's certificate (a run across
    /// hosts over `tls/`; see [`crate::bridge::tls`]).
    pub fn tls(&self) -> PathBuf {
        self.root.join("tls")
    }

    /// `bridge-credentials`: the run's Zenoh user / password (a run across hosts).
    pub fn credentials(&self) -> PathBuf {
        self.root.join("bridge-credentials")
    }
    /// `logs/<process>.log`.
    pub fn log(&self, process: &str) -> PathBuf {
        self.logs_dir().join(format!("{process}.log"))
    }
    /// `plots/`.
    pub fn plots_dir(&self) -> PathBuf {
        self.root.join("plots")
    }
    /// `learner/checkpoint.safetensors`.
    pub fn learner_checkpoint(&self) -> PathBuf {
        self.root.join("learner").join("checkpoint.safetensors")
    }
    /// `learner/metrics.jsonl`.
    pub fn learner_metrics(&self) -> PathBuf {
        self.root.join("learner").join("metrics.jsonl")
    }
    /// `actor-<k>/episodes.jsonl`.
    pub fn actor_episodes(&self, k: usize) -> PathBuf {
        self.root.join(format!("actor-{k}")).join("episodes.jsonl")
    }
}

/// FNV-1a, 64 bit: a hash that stays the same across Rust versions and machines (the
/// default prefix must be the same at every launch of one run directory).
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The default iceoryx2 prefix of a run: `<run.name>-<8 hex digits of the run directory's
/// absolute path>`, so two run directories of one run file never share shared memory and
/// the same directory always gets the same prefix (a resumed run cleans up after a crashed one).
pub fn default_prefix(run_name: &str, run_dir: &Path) -> anyhow::Result<RunPrefix> {
    let abs = absolute(run_dir)?;
    let h = fnv1a(abs.as_os_str().as_encoded_bytes());
    let s = format!("{run_name}-{:08x}", (h >> 32) as u32 ^ h as u32);
    RunPrefix::new(&s).with_context(|| format!("prefix derived from run name {run_name:?}"))
}

/// A scratch directory of one command (`launch bench`, `bench-bridge`) under the system's
/// temporary directory, removed when dropped — on every way out, errors included — unless
/// [`keep`](Self::keep) was called.
#[derive(Debug)]
pub struct ScratchDir {
    path: PathBuf,
    keep: bool,
}

impl ScratchDir {
    /// `<temp>/<name>-<pid>` (not created; the command makes what it needs in it).
    pub fn new(name: &str) -> anyhow::Result<ScratchDir> {
        let path = absolute(&std::env::temp_dir().join(format!("{name}-{}", std::process::id())))?;
        Ok(ScratchDir { path, keep: false })
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Keep it when dropped (its logs are wanted); returns the path.
    pub fn keep(&mut self) -> &Path {
        self.keep = true;
        &self.path
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// `p` made absolute against the working directory (no symlink resolution; the directory
/// need not exist).
pub fn absolute(p: &Path) -> anyhow::Result<PathBuf> {
    if p.is_absolute() {
        return Ok(p.to_path_buf());
    }
    Ok(std::env::current_dir()
        .context("reading the working directory")?
        .join(p))
}

/// The run file as the run uses it: its relative paths resolved against the run file's
/// directory (then the working directory) and made absolute, so `config.toml` is
/// self-contained and every child reads the same values.
pub fn resolved_run_file(rf: &RunFile, run_file: &Path) -> anyhow::Result<RunFile> {
    let mut out = rf.clone();
    out.completion.weights = absolute(&rf.resolve(run_file, &rf.completion.weights))?;
    out.houses.eval_episodes = absolute(&rf.resolve(run_file, &rf.houses.eval_episodes))?;
    if let Some(v) = out.validation.as_mut() {
        v.episodes = absolute(&rf.resolve(run_file, &v.episodes))?;
    }
    if let Some(w) = &rf.run.segmentation_weights {
        out.run.segmentation_weights = Some(absolute(&rf.resolve(run_file, w))?);
    }
    if let Some(d) = out.demonstrations.as_mut() {
        d.dir = absolute(&rf.resolve(run_file, &d.dir))?;
    }
    Ok(out)
}

/// Keys (`section.key`) whose values differ between two run files.
pub fn differing_keys(a: &RunFile, b: &RunFile) -> Vec<String> {
    fn flat(rf: &RunFile) -> BTreeMap<String, String> {
        let mut out = BTreeMap::new();
        if let Ok(toml::Value::Table(t)) = toml::Value::try_from(rf) {
            for (section, v) in t {
                if let toml::Value::Table(inner) = v {
                    for (k, v) in inner {
                        out.insert(format!("{section}.{k}"), v.to_string());
                    }
                }
            }
        }
        out
    }
    let (fa, fb) = (flat(a), flat(b));
    let mut keys: Vec<String> = fa
        .keys()
        .chain(fb.keys())
        .filter(|k| fa.get(*k) != fb.get(*k))
        .cloned()
        .collect();
    keys.sort();
    keys.dedup();
    keys
}

/// Write `text` to `path` atomically (temporary file + rename).
pub fn write_atomic(path: &Path, text: &str) -> anyhow::Result<()> {
    // A temp file beside it (`<name>.<pid>.tmp`, removed when the write fails: a full disk
    // leaves nothing behind) and a rename.
    sscnav_common::nets::checkpoint::write_atomic(path, text.as_bytes())?;
    Ok(())
}

/// Launch's resumable state (`launch-state.json`): counters that make a restarted or resumed
/// run distinguishable and reproducible.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LaunchState {
    /// `launch train` invocations on this run directory (this one included).
    pub launches: u64,
    /// Spawns so far per process name (`"actor-2"` → 3 after two restarts).
    pub spawns: BTreeMap<String, u64>,
}

impl LaunchState {
    /// Read `path`, or the empty state if it does not exist.
    pub fn load(path: &Path) -> anyhow::Result<LaunchState> {
        match std::fs::read_to_string(path) {
            Ok(text) => serde_json::from_str(&text)
                .with_context(|| format!("{}: not a launch state file", path.display())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(LaunchState::default()),
            Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
        }
    }

    /// Write it atomically.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        write_atomic(path, &serde_json::to_string_pretty(self)?)
    }

    /// Count one more spawn of `process` and return its spawn index (0 for the first).
    pub fn next_spawn(&mut self, process: &str) -> u64 {
        let n = self.spawns.entry(process.to_string()).or_insert(0);
        *n += 1;
        *n - 1
    }
}

/// Whether a process with this pid is alive and is a `launch` (its command name), read from
/// `/proc` (Linux).
pub fn launch_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .map(|c| c.trim() == "launch")
        .unwrap_or(false)
}

/// Ownership of a run directory by one `launch` (`launch.pid`), released on drop.
#[derive(Debug)]
pub struct DirLock {
    path: PathBuf,
}

impl DirLock {
    /// Take the run directory, refusing if another live `launch` holds it.
    pub fn acquire(dir: &RunDir) -> anyhow::Result<DirLock> {
        let path = dir.pid_file();
        if let Ok(text) = std::fs::read_to_string(&path)
            && let Ok(pid) = text.trim().parse::<u32>()
            && pid != std::process::id()
            && launch_alive(pid)
        {
            anyhow::bail!(
                "run directory {} is in use by launch (pid {pid}); stop it first or pass another --run-dir",
                dir.root().display()
            );
        }
        std::fs::write(&path, format!("{}\n", std::process::id()))
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(DirLock { path })
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scratch_directory_goes_on_every_way_out_unless_kept() {
        let made = |name: &str| -> anyhow::Result<PathBuf> {
            let s = ScratchDir::new(name)?;
            std::fs::create_dir_all(s.path().join("run"))?;
            std::fs::write(s.path().join("run/log"), "x")?;
            let p = s.path().to_path_buf();
            anyhow::bail!("failed after writing into {}", p.display())
        };
        let err = made("sscnav-scratch-test").unwrap_err().to_string();
        let path = PathBuf::from(err.rsplit(' ').next().unwrap());
        assert!(!path.exists(), "{} left behind", path.display());
        let mut kept = ScratchDir::new("sscnav-scratch-kept").unwrap();
        std::fs::create_dir_all(kept.path()).unwrap();
        let p = kept.keep().to_path_buf();
        drop(kept);
        assert!(p.is_dir());
        std::fs::remove_dir_all(p).unwrap();
    }

    #[test]
    fn default_prefixes_are_stable_valid_and_differ_by_directory() {
        let a = default_prefix("sscnav-default", Path::new("/x/runs/a")).unwrap();
        let a2 = default_prefix("sscnav-default", Path::new("/x/runs/a")).unwrap();
        let b = default_prefix("sscnav-default", Path::new("/x/runs/b")).unwrap();
        assert_eq!(a, a2);
        assert_ne!(a, b);
        assert!(a.as_str().starts_with("sscnav-default-"));
        let longest = default_prefix(&"n".repeat(24), Path::new("/r")).unwrap();
        assert!(longest.as_str().len() <= RunPrefix::MAX_LEN);
    }

    #[test]
    fn spawn_counters_count_per_process() {
        let mut s = LaunchState::default();
        assert_eq!(s.next_spawn("actor-0"), 0);
        assert_eq!(s.next_spawn("actor-0"), 1);
        assert_eq!(s.next_spawn("learner"), 0);
        assert_eq!(s.spawns["actor-0"], 2);
    }
}

#[cfg(test)]
mod config_file_tests {
    use super::*;

    #[test]
    fn the_example_run_files_parse_and_resolve_to_absolute_paths() {
        for (name, text) in [
            ("default.toml", include_str!("../../configs/default.toml")),
            ("bench.toml", include_str!("../../configs/bench.toml")),
            ("smoke.toml", include_str!("../../configs/smoke.toml")),
            ("learn.toml", include_str!("../../configs/learn.toml")),
            ("learn-sa.toml", include_str!("../../configs/learn-sa.toml")),
        ] {
            let path = Path::new("configs").join(name);
            let rf = RunFile::parse(text, &path).unwrap();
            let r = resolved_run_file(&rf, &path).unwrap();
            assert!(r.completion.weights.is_absolute() && r.houses.eval_episodes.is_absolute());
            assert!(differing_keys(&rf, &rf).is_empty());
            assert_eq!(
                differing_keys(&rf, &r),
                vec!["completion.weights", "houses.eval_episodes"]
            );
        }
    }
}
