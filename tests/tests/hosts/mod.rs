//! What the tests of runs across hosts share: a run file derived from configs/smoke.toml,
//! one `launch` process per "host" (its own run directory, iceoryx2 prefix, process group,
//! watchdog, and optionally its own network namespace), and readers of what it wrote.

#![allow(dead_code)] // each test binary uses a part

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Duration;

use serde_json::Value;
use sscnav_common::completion::{CompletionConfig, CompletionNets};
use sscnav_common::ipc::RunPrefix;
use sscnav_common::nets::{ConvBackend, Preset};
use sscnav_tests::{Watchdog, bin_path, jsonl, kill};

/// The longest a launch of a test may run before its watchdog kills its process group.
pub const WATCHDOG: Duration = Duration::from_secs(1200);
/// The CI-sized run file every test's run file is derived from.
pub const SMOKE: &str = include_str!("../../../configs/smoke.toml");

/// Replace the line `key_line` of a run file's text (it must be there).
pub fn set(text: &mut String, key_line: &str, new_line: &str) {
    assert!(
        text.contains(key_line),
        "smoke.toml has no line {key_line:?}"
    );
    *text = text.replacen(key_line, new_line, 1);
}

/// A free TCP port on 127.0.0.1 (bound once, then released for the head to take).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A `[hosts]` section naming the head on 127.0.0.1:`port` (compression left at its default).
pub fn hosts_section(port: u16) -> String {
    format!("\n[hosts]\nhead = \"tcp/127.0.0.1:{port}\"\n")
}

/// The shared run file: smoke.toml with no actor on the head, `hosts` appended (a `[hosts]`
/// section, or nothing when the endpoint is on the command line) and the given budget.
pub fn run_file(root: &Path, name: &str, hosts: &str, total_updates: u64) -> PathBuf {
    let weights = root.join("completion.safetensors");
    let cfg = CompletionConfig {
        preset: Preset::Default,
        cells: 64,
        backend: ConvBackend::Fast,
    };
    let (nets, varmap) = CompletionNets::init(&cfg).unwrap();
    nets.save(&varmap, &weights, &BTreeMap::new()).unwrap();
    let mut text = SMOKE.to_string();
    set(&mut text, "name = \"smoke\"", &format!("name = \"{name}\""));
    set(&mut text, "count = 2", "count = 0");
    set(
        &mut text,
        "total_updates = 40",
        &format!("total_updates = {total_updates}"),
    );
    set(
        &mut text,
        "weights = \"weights/completion-default.safetensors\"",
        &format!("weights = {:?}", weights.display().to_string()),
    );
    let episodes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/episodes/test.json");
    set(
        &mut text,
        "eval_episodes = \"data/episodes/test.json\"",
        &format!("eval_episodes = {:?}", episodes.display().to_string()),
    );
    text.push_str(hosts);
    let path = root.join("run.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// One launch process (head or actor host) of a test.
pub struct Host {
    /// Its run directory.
    pub run_dir: PathBuf,
    /// Its iceoryx2 prefix.
    pub prefix: RunPrefix,
    child: Option<Child>,
    watchdog: Option<Watchdog>,
    output: PathBuf,
}

impl Host {
    /// Start `launch ARGS… --run-dir DIR --prefix P --quiet` in its own process group.
    pub fn start(root: &Path, name: &str, args: &[&str]) -> Host {
        Host::start_in(None, root, name, args)
    }

    /// [`Host::start`] inside network namespace `netns` (`ip netns exec`, which becomes
    /// `launch` itself: the same pid and process group).
    pub fn start_in(netns: Option<&str>, root: &Path, name: &str, args: &[&str]) -> Host {
        let run_dir = root.join(name);
        let prefix = RunPrefix::unique(name);
        let output = root.join(format!("{name}-output.txt"));
        let out = std::fs::File::create(&output).unwrap();
        let launch = bin_path("launch").unwrap();
        let mut cmd = match netns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns]).arg(&launch);
                c
            }
            None => Command::new(&launch),
        };
        let child = cmd
            .args(args)
            .arg("--run-dir")
            .arg(&run_dir)
            .args(["--prefix", prefix.as_str(), "--quiet"])
            .env("RAYON_NUM_THREADS", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::from(out.try_clone().unwrap()))
            .stderr(Stdio::from(out))
            .process_group(0)
            .spawn()
            .unwrap();
        Host {
            watchdog: Some(Watchdog::arm(child.id(), WATCHDOG)),
            child: Some(child),
            run_dir,
            prefix,
            output,
        }
    }

    /// A host with no process (the other side of a wait on one host).
    pub fn idle(root: &Path) -> Host {
        Host {
            run_dir: root.join("none"),
            prefix: RunPrefix::unique("mhnone"),
            child: None,
            watchdog: None,
            output: root.join("none.txt"),
        }
    }

    /// Wait until the head's bridge listens (its credentials, or over TLS its certificates,
    /// exist for the actor hosts).
    pub fn wait_listening(&mut self, root: &Path) {
        let credentials = self.run_dir.join("bridge-credentials");
        let certificate = self.run_dir.join("tls").join("cert.pem");
        self.wait_until(
            &mut Host::idle(root),
            "the head's bridge listening",
            |h, _| {
                (credentials.is_file() || certificate.is_file())
                    && h.log("bridge").contains("listening on")
            },
        );
    }

    pub fn output(&self) -> String {
        let text = std::fs::read_to_string(&self.output).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(40)..].join("\n")
    }

    pub fn log(&self, process: &str) -> String {
        std::fs::read_to_string(self.run_dir.join("logs").join(format!("{process}.log")))
            .unwrap_or_default()
    }

    pub fn events(&self) -> Vec<Value> {
        jsonl(&self.run_dir.join("launch.jsonl"))
    }

    pub fn spawns_of(&self, process: &str) -> Vec<Value> {
        self.events()
            .into_iter()
            .filter(|e| e["event"] == "spawn" && e["process"] == process)
            .collect()
    }

    pub fn processes(&self) -> Vec<Value> {
        std::fs::read_to_string(self.run_dir.join("processes.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<Vec<Value>>(&t).ok())
            .unwrap_or_default()
    }

    pub fn of_kind(&self, kind: &str) -> Vec<Value> {
        self.processes()
            .into_iter()
            .filter(|p| p["kind"] == kind)
            .collect()
    }

    /// The newest learner heartbeat's field (the highest value seen).
    pub fn learner(&self, field: &str) -> u64 {
        self.of_kind("learner")
            .iter()
            .filter_map(|p| p[field].as_u64())
            .max()
            .unwrap_or(0)
    }

    /// Poll until `cond` holds; panics if this launch (or `other`) exits first.
    pub fn wait_until(
        &mut self,
        other: &mut Host,
        what: &str,
        mut cond: impl FnMut(&Host, &Host) -> bool,
    ) {
        loop {
            if cond(self, other) {
                return;
            }
            for h in [&mut *self, &mut *other] {
                if let Some(c) = h.child.as_mut()
                    && let Some(status) = c.try_wait().unwrap()
                {
                    panic!(
                        "{} exited ({status}) before {what}; its output:\n{}\nbridge log:\n{}",
                        h.run_dir.display(),
                        h.output(),
                        h.log("bridge")
                    );
                }
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// Whether its launch is still running.
    pub fn running(&mut self) -> bool {
        self.child
            .as_mut()
            .is_some_and(|c| c.try_wait().unwrap().is_none())
    }

    /// SIGINT to its launch.
    pub fn sigint(&self) {
        kill(&self.child.as_ref().unwrap().id().to_string(), "INT");
    }

    pub fn wait_exit(&mut self) -> ExitStatus {
        let status = self.child.as_mut().unwrap().wait().unwrap();
        assert!(
            !self.watchdog.as_ref().is_some_and(Watchdog::fired),
            "watchdog fired; output:\n{}",
            self.output()
        );
        self.watchdog = None;
        self.child = None;
        status
    }

    /// The `transitions` accounting of this launch's `stopped` event.
    pub fn accounting(&self) -> Value {
        self.events()
            .into_iter()
            .rev()
            .find(|e| e["event"] == "stopped")
            .map(|e| e["transitions"].clone())
            .unwrap_or(Value::Null)
    }

    pub fn assert_clean(&self) {
        let left = sscnav_common::ipc::node::run_files(&self.prefix).unwrap();
        assert!(
            left.is_empty(),
            "files of prefix {} remain: {left:?}",
            self.prefix
        );
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            kill(&format!("-{}", child.id()), "KILL");
            let _ = child.wait();
        }
        self.watchdog = None;
        let _ = sscnav_common::ipc::remove_run_files(&self.prefix);
    }
}

/// The remote actors' ids as the head sees them (forwarded heartbeats).
pub fn remote_actor_ids(head: &Host) -> Vec<u64> {
    let mut ids: Vec<u64> = head
        .of_kind("actor")
        .iter()
        .filter_map(|p| p["id"].as_u64())
        .collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

/// A copy of run file `rf` as `name` in the same directory, with `from` replaced by `to`.
pub fn variant(rf: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(rf).unwrap();
    assert!(text.contains(from), "{} has no {from:?}", rf.display());
    let path = rf.with_file_name(name);
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    path
}
