//! `launch train` with the real binaries (completion server, learner, actors): every actor
//! count delivers transitions and the learner trains; SIGKILL of an actor, of the learner
//! and of the completion server is survived; Ctrl-C stops everything cleanly, leaves no
//! shared-memory files and the run resumes with the same command; a bad run file is
//! refused naming the key.
//!
//! Each test has its own iceoryx2 prefix (`--prefix`), one compute thread per process, a
//! tiny run file (configs/smoke.toml with changed budgets) in its own temp directory, and a
//! watchdog that kills the whole process tree after a generous limit (no test asserts a
//! maximum time).

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Duration;

use serde_json::Value;
use sscnav_common::completion::{CompletionConfig, CompletionNets};
use sscnav_common::ipc::RunPrefix;
use sscnav_common::nets::{ConvBackend, Preset};
use sscnav_tests::{Watchdog, bin_path, jsonl, kill, temp_dir};

/// The watchdog's limit: far above a healthy run's length on a loaded 2-core machine.
const WATCHDOG: Duration = Duration::from_secs(1200);
const SMOKE: &str = include_str!("../../configs/smoke.toml");

/// One `launch train` run in a temp directory.
struct Run {
    root: PathBuf,
    run_file: PathBuf,
    run_dir: PathBuf,
    prefix: RunPrefix,
    launch: Option<Child>,
    watchdog: Option<Watchdog>,
    output: PathBuf,
}

fn set(text: &mut String, key_line: &str, new_line: &str) {
    assert!(
        text.contains(key_line),
        "smoke.toml has no line {key_line:?}"
    );
    *text = text.replacen(key_line, new_line, 1);
}

impl Run {
    /// A smoke run named `name` with `actors` actors and an update budget.
    fn new(name: &str, actors: usize, total_updates: u64) -> Run {
        let root = temp_dir(&format!("launch-{name}")).unwrap();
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
        set(&mut text, "count = 2", &format!("count = {actors}"));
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
        let run_file = root.join("run.toml");
        std::fs::write(&run_file, text).unwrap();
        Run {
            run_dir: root.join("run"),
            output: root.join("launch-output.txt"),
            run_file,
            root,
            prefix: RunPrefix::unique(name),
            launch: None,
            watchdog: None,
        }
    }

    /// Start `launch train` (its own process group, so the watchdog can kill the tree).
    fn start(&mut self) {
        let out = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.output)
            .unwrap();
        let child = Command::new(bin_path("launch").unwrap())
            .args(["train", self.run_file.to_str().unwrap(), "--run-dir"])
            .arg(&self.run_dir)
            .args([
                "--prefix",
                self.prefix.as_str(),
                "--quiet",
                "--sample-s",
                "0.5",
            ])
            .env("RAYON_NUM_THREADS", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::from(out.try_clone().unwrap()))
            .stderr(Stdio::from(out))
            .process_group(0)
            .spawn()
            .unwrap();
        self.watchdog = Some(Watchdog::arm(child.id(), WATCHDOG));
        self.launch = Some(child);
    }

    /// `launch train` in the foreground (quiet, 1 thread), for runs refused before they
    /// start: its output.
    fn train_once(&self) -> std::process::Output {
        Command::new(bin_path("launch").unwrap())
            .args(["train", self.run_file.to_str().unwrap(), "--run-dir"])
            .arg(&self.run_dir)
            .args(["--prefix", self.prefix.as_str(), "--quiet"])
            .env("RAYON_NUM_THREADS", "1")
            .output()
            .unwrap()
    }

    fn launch_output(&self) -> String {
        let text = std::fs::read_to_string(&self.output).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(40)..].join("\n")
    }

    fn fired(&self) -> bool {
        self.watchdog.as_ref().is_some_and(Watchdog::fired)
    }

    /// Poll until `cond` holds; fails if launch exits first (or the watchdog fires).
    fn wait_until(&mut self, what: &str, mut cond: impl FnMut(&Run) -> bool) {
        loop {
            if cond(self) {
                return;
            }
            if let Some(status) = self.launch.as_mut().unwrap().try_wait().unwrap() {
                panic!(
                    "launch exited ({status}) before {what}{}; its output:\n{}",
                    if self.fired() { " (watchdog)" } else { "" },
                    self.launch_output()
                );
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    fn sigint(&self) {
        kill(&self.launch.as_ref().unwrap().id().to_string(), "INT");
    }

    fn wait_exit(&mut self) -> ExitStatus {
        let status = self.launch.as_mut().unwrap().wait().unwrap();
        assert!(
            !self.fired(),
            "watchdog fired; output:\n{}",
            self.launch_output()
        );
        self.watchdog = None;
        self.launch = None;
        status
    }

    fn events(&self) -> Vec<Value> {
        jsonl(&self.run_dir.join("launch.jsonl"))
    }

    fn events_of(&self, event: &str, process: &str) -> Vec<Value> {
        self.events()
            .into_iter()
            .filter(|e| e["event"] == event && e["process"] == process)
            .collect()
    }

    fn pid_of(&self, process: &str) -> Option<u32> {
        self.events_of("spawn", process)
            .last()
            .and_then(|e| e["pid"].as_u64())
            .map(|p| p as u32)
    }

    /// The latest heartbeat of every process (launch's processes.json).
    fn processes(&self) -> Vec<Value> {
        std::fs::read_to_string(self.run_dir.join("processes.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<Vec<Value>>(&t).ok())
            .unwrap_or_default()
    }

    fn of_kind(&self, kind: &str) -> Vec<Value> {
        self.processes()
            .into_iter()
            .filter(|p| p["kind"] == kind)
            .collect()
    }

    /// The learner's update counter (its newest heartbeat).
    /// The update count stored in the learner's checkpoint (metadata `updates`).
    fn checkpoint_updates(&self) -> u64 {
        let path = self.run_dir.join("learner").join("checkpoint.safetensors");
        let ckpt = sscnav_common::nets::checkpoint::read(&path).unwrap();
        ckpt.metadata["updates"].parse().unwrap()
    }

    fn updates(&self) -> u64 {
        self.of_kind("learner")
            .iter()
            .filter_map(|p| p["updates"].as_u64())
            .max()
            .unwrap_or(0)
    }

    /// Env steps of actor `k` (newest heartbeat; counts across restarts).
    fn actor_steps(&self, k: u64) -> u64 {
        self.of_kind("actor")
            .iter()
            .filter(|p| p["id"] == k)
            .filter_map(|p| p["env_steps"].as_u64())
            .max()
            .unwrap_or(0)
    }

    /// SIGKILL the learner once it has checkpointed (update ≥ 12), then wait until its
    /// restarted copy is alive and the checkpoint holds at least `then_updates` updates.
    /// SIGKILL the learner once it has a checkpoint, wait for its restart to be alive with a
    /// checkpoint of at least `then_updates`; returns the killed pid.
    fn kill_learner_after_its_checkpoint(&mut self, then_updates: u64) -> u32 {
        let checkpoint = self.run_dir.join("learner").join("checkpoint.safetensors");
        self.wait_until("a learner checkpoint", |r| {
            checkpoint.is_file() && r.updates() >= 12
        });
        let victim = self.pid_of("learner").unwrap();
        kill(&victim.to_string(), "KILL");
        self.wait_until("the restarted learner alive past the checkpoint", |r| {
            r.events_of("alive", "learner")
                .iter()
                .any(|e| e["pid"].as_u64() != Some(u64::from(victim)))
                && r.checkpoint_updates() >= then_updates
        });
        victim
    }

    fn assert_clean(&self) {
        let left = sscnav_common::ipc::node::run_files(&self.prefix).unwrap();
        assert!(
            left.is_empty(),
            "files of the run's prefix remain: {left:?}"
        );
        assert!(!self.run_dir.join("launch.pid").exists());
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        if let Some(mut child) = self.launch.take() {
            kill(&format!("-{}", child.id()), "KILL");
            let _ = child.wait();
        }
        self.watchdog = None;
        let _ = sscnav_common::ipc::remove_run_files(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

fn pid_alive(pid: u32) -> bool {
    // A zombie is not running: read the state letter of /proc/<pid>/stat.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            s.rsplit(')')
                .next()
                .map(|r| r.trim_start().starts_with('Z'))
        })
        .is_some_and(|zombie| !zombie)
}

/// Every actor delivers transitions and the learner updates; stopped with Ctrl-C (actors
/// first, then the learner), the learner has received exactly what the actors published.
fn actors_deliver_and_every_transition_is_counted(actors: usize) {
    let name = format!("deliver{actors}");
    let mut run = Run::new(&name, actors, 1_000_000);
    run.start();
    run.wait_until("every actor published and the learner updated", |r| {
        let published: Vec<u64> = (0..actors as u64)
            .map(|k| {
                r.of_kind("actor")
                    .iter()
                    .filter(|p| p["id"] == k)
                    .filter_map(|p| p["transitions"].as_u64())
                    .sum()
            })
            .collect();
        published.iter().all(|&n| n > 0) && r.updates() >= 3
    });
    run.sigint();
    let status = run.wait_exit();
    assert!(status.success(), "{status}\n{}", run.launch_output());
    let actors_hb = run.of_kind("actor");
    let published: u64 = actors_hb
        .iter()
        .map(|p| p["transitions"].as_u64().unwrap())
        .sum();
    let learner = run.of_kind("learner");
    assert_eq!(learner.len(), 1, "{learner:?}");
    let (received, lost) = (
        learner[0]["transitions"].as_u64().unwrap(),
        learner[0]["lost"].as_u64().unwrap(),
    );
    assert!(received > 0);
    assert_eq!(lost, 0, "transitions lost: {learner:?}");
    assert_eq!(
        received, published,
        "actors {actors_hb:?}, learner {learner:?}"
    );
    for k in 0..actors as u64 {
        assert!(
            actors_hb.iter().any(|p| p["id"] == k),
            "actor {k} sent no heartbeat"
        );
    }
    run.assert_clean();
}

#[test]
fn one_actor_delivers_every_transition_and_the_learner_updates() {
    actors_deliver_and_every_transition_is_counted(1);
}

#[test]
fn two_actors_deliver_every_transition_and_the_learner_updates() {
    actors_deliver_and_every_transition_is_counted(2);
}

#[test]
fn four_actors_deliver_every_transition_and_the_learner_updates() {
    actors_deliver_and_every_transition_is_counted(4);
}

#[test]
fn a_killed_actor_is_restarted_and_the_learner_keeps_training() {
    let mut run = Run::new("killactor", 2, 1_000_000);
    run.start();
    run.wait_until("the learner updating", |r| r.updates() >= 2);
    let victim = run.pid_of("actor-0").unwrap();
    kill(&victim.to_string(), "KILL");
    run.wait_until("actor-0 restarted and alive", |r| {
        r.events_of("alive", "actor-0")
            .iter()
            .any(|e| e["pid"].as_u64() != Some(u64::from(victim)))
    });
    let exit = &run.events_of("exit", "actor-0")[0];
    assert_eq!(exit["signal_name"], "SIGKILL");
    assert_eq!(exit["expected"], false);
    assert!(!run.events_of("restart", "actor-0").is_empty());
    let before = run.updates();
    let steps = run.actor_steps(0);
    run.wait_until("the learner updating after the restart", |r| {
        r.updates() >= before + 3 && r.actor_steps(0) > steps
    });
    run.sigint();
    assert!(run.wait_exit().success(), "{}", run.launch_output());
    run.assert_clean();
}

#[test]
fn a_killed_learner_resumes_from_its_checkpoint_and_finishes_the_budget() {
    // checkpoint_every = 10 in the smoke file. The budget leaves the learner well over the
    // progress file's 2 s of lag between the first checkpoint and its end (a learner at ~7
    // updates/s finished a budget of 24 before the test saw 12).
    let budget = 100;
    let mut run = Run::new("killlearner", 1, budget);
    run.start();
    run.kill_learner_after_its_checkpoint(0);
    let alive = run.events_of("alive", "learner").last().cloned().unwrap();
    let resumed_at = alive["updates"].as_u64().unwrap();
    assert!(
        resumed_at >= 10,
        "the restarted learner starts from update {resumed_at}, not from its checkpoint"
    );
    // It trains on to its budget and its clean exit ends the run.
    let status = run.wait_exit();
    assert!(status.success(), "{status}\n{}", run.launch_output());
    let exits = run.events_of("exit", "learner");
    assert_eq!(exits.first().unwrap()["signal_name"], "SIGKILL");
    assert_eq!(exits.last().unwrap()["code"], 0);
    assert!(run.updates() >= budget);
    let stopped: Vec<Value> = run
        .events()
        .into_iter()
        .filter(|e| e["event"] == "stopped")
        .collect();
    assert_eq!(stopped[0]["reason"], "finished");
    run.assert_clean();
}

/// SIGKILL of the learner mid-run, then a SIGINT to the whole process group (a terminal's
/// Ctrl-C): every transition the actors published is received or counted lost (the resumed
/// learner counts what it missed), the run ends as interrupted with no restart, every child
/// exits by itself, and the completion server's heartbeats reach `progress.jsonl`.
#[test]
fn a_killed_learner_loses_nothing_uncounted_and_a_group_sigint_ends_the_run() {
    let mut run = Run::new("grouplost", 1, 1_000_000);
    run.start();
    let victim = run.kill_learner_after_its_checkpoint(20);
    // The restarted learner learns of its gap from the first message it receives (a
    // checkpoint taken before the kill can already hold 20 updates, so it may not have
    // received one yet); until then, what was published meanwhile is honestly unaccounted.
    run.wait_until("the restarted learner counting what it missed", |r| {
        r.of_kind("learner")
            .iter()
            .any(|p| p["pid"].as_u64() != Some(u64::from(victim)) && p["lost"].as_u64() > Some(0))
    });
    let restarts_before = run
        .events()
        .iter()
        .filter(|e| e["event"] == "restart")
        .count();
    let pgid = run.launch.as_ref().unwrap().id();
    kill(&format!("-{pgid}"), "INT");
    let status = run.wait_exit();
    assert_eq!(status.code(), Some(0), "{}", run.launch_output());
    let events = run.events();
    let restarts = events.iter().filter(|e| e["event"] == "restart").count();
    assert_eq!(
        restarts,
        restarts_before,
        "a restart after the group SIGINT: {}",
        run.launch_output()
    );
    let stopped = events.iter().find(|e| e["event"] == "stopped").unwrap();
    assert_eq!(stopped["reason"], "interrupted", "{stopped}");
    let acc = &stopped["transitions"];
    assert_eq!(acc["unaccounted"], 0, "{acc}");
    assert!(
        acc["lost"].as_u64().unwrap() > 0,
        "the learner's kill lost nothing? {acc}"
    );
    assert!(acc["published"].as_u64().unwrap() > 0, "{acc}");
    for p in ["completion-server", "learner", "actor-0"] {
        let last = run.events_of("exit", p).last().cloned().unwrap();
        assert_eq!(last["expected"], true, "{p}: {last}");
        assert_eq!(last["code"], 0, "{p} did not exit by itself: {last}");
    }
    assert!(
        !run.launch_output().contains("did not stop within"),
        "{}",
        run.launch_output()
    );
    let progress = jsonl(&run.run_dir.join("progress.jsonl"));
    assert!(
        progress
            .iter()
            .any(|p| p["completion_requests"].as_u64().unwrap_or(0) > 0),
        "no completion-server heartbeat reached progress.jsonl"
    );
    run.assert_clean();
}

#[test]
fn a_killed_completion_server_is_restarted_and_the_actors_continue() {
    let mut run = Run::new("killserver", 1, 1_000_000);
    run.start();
    run.wait_until("the actor stepping", |r| r.actor_steps(0) >= 5);
    let victim = run.pid_of("completion-server").unwrap();
    kill(&victim.to_string(), "KILL");
    run.wait_until("the completion server respawned", |r| {
        r.events_of("spawn", "completion-server").len() >= 2
    });
    let steps = run.actor_steps(0);
    run.wait_until("the actor stepping with the new server", |r| {
        r.actor_steps(0) >= steps + 10
    });
    assert_eq!(
        run.events_of("spawn", "actor-0").len(),
        1,
        "the actor was not restarted"
    );
    run.sigint();
    assert!(run.wait_exit().success(), "{}", run.launch_output());
    run.assert_clean();
}

#[test]
fn ctrl_c_stops_every_child_cleanly_and_the_run_resumes_with_the_same_command() {
    let mut run = Run::new("ctrlc", 2, 1_000_000);
    run.start();
    // checkpoint_every = 10 in the smoke file: stop after the first checkpoint.
    run.wait_until("the learner's first checkpoint", |r| r.updates() >= 12);
    let pids: Vec<u32> = ["completion-server", "learner", "actor-0", "actor-1"]
        .iter()
        .map(|p| run.pid_of(p).unwrap())
        .collect();
    run.sigint();
    let status = run.wait_exit();
    assert_eq!(status.code(), Some(0), "{}", run.launch_output());
    for p in ["completion-server", "learner", "actor-0", "actor-1"] {
        let exits = run.events_of("exit", p);
        assert_eq!(exits.len(), 1, "{p}: {exits:?}");
        assert_eq!(exits[0]["expected"], true, "{p}: {exits:?}");
    }
    for pid in pids {
        assert!(!pid_alive(pid), "child {pid} still runs");
    }
    run.assert_clean();
    // The learner checkpoints at shut-down, after its last heartbeat: the checkpoint has the
    // count it resumes from.
    let updates_before = run.checkpoint_updates();
    assert!(
        updates_before >= run.updates(),
        "checkpoint behind the heartbeats"
    );
    // The same command again: the learner resumes from its checkpoint.
    run.start();
    run.wait_until("the resumed learner updating", |r| {
        r.events_of("alive", "learner").len() >= 2 && r.updates() > updates_before
    });
    let resumed = run.events_of("alive", "learner")[1]["updates"]
        .as_u64()
        .unwrap();
    // Its first heartbeat after resuming: from the checkpoint (not 0), plus at most the
    // updates it did before that heartbeat went out.
    assert!(
        resumed >= updates_before.max(10),
        "resumed at update {resumed}; the checkpoint had {updates_before}"
    );
    run.sigint();
    assert!(run.wait_exit().success(), "{}", run.launch_output());
    run.assert_clean();
    let launches = run
        .events()
        .into_iter()
        .filter(|e| e["event"] == "launch")
        .count();
    assert_eq!(launches, 2);
}

/// SIGKILL of launch itself: its children notice they lost their supervisor and stop (no
/// orphans keep the prefix busy), and the same command then resumes the run.
#[test]
fn a_sigkilled_launch_leaves_no_children_and_the_run_resumes() {
    let mut run = Run::new("killlaunch", 1, 1_000_000);
    run.start();
    run.wait_until("the learner's first checkpoint", |r| r.updates() >= 12);
    let pids: Vec<u32> = ["completion-server", "learner", "actor-0"]
        .iter()
        .map(|p| run.pid_of(p).unwrap())
        .collect();
    let launch_pid = run.launch.as_ref().unwrap().id();
    kill(&launch_pid.to_string(), "KILL");
    let status = run.wait_exit();
    assert_eq!(status.code(), None, "launch must have died by SIGKILL");
    // Only the watchdog bounds this wait: every child must go away by itself (they are
    // still in launch's process group, which the watchdog would kill).
    let watchdog = Watchdog::arm(launch_pid, WATCHDOG);
    while pids.iter().any(|&p| pid_alive(p)) {
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(!watchdog.fired());
    drop(watchdog);
    let updates_before = run.checkpoint_updates();
    // The same command: the stale launch.pid and launch's dead node do not block it.
    run.start();
    run.wait_until("the resumed learner's next checkpoint", |r| {
        r.checkpoint_updates() > updates_before
    });
    run.sigint();
    assert!(run.wait_exit().success(), "{}", run.launch_output());
    run.assert_clean();
}

#[test]
fn a_run_file_with_an_unknown_key_or_an_impossible_value_is_refused_naming_the_key() {
    let run = Run::new("badfile", 1, 10);
    let good = std::fs::read_to_string(&run.run_file).unwrap();
    for (from, to, key) in [
        (
            "max_batch = 4",
            "max_batch = 4\nbatch_limit = 9",
            "batch_limit",
        ),
        ("count = 1", "count = 0", "actors.count"),
        ("gamma = 0.99", "gamma = 1.5", "learner.gamma"),
        (
            "train = \"0..4\"",
            "train = \"20000..20010\"",
            "houses.train",
        ),
    ] {
        assert!(good.contains(from), "{from}");
        std::fs::write(&run.run_file, good.replacen(from, to, 1)).unwrap();
        let out = run.train_once();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{to}: accepted");
        // A configuration error: exit code 78 (sscnav_common::exit), never restarted.
        assert_eq!(out.status.code(), Some(78), "{to}: {err}");
        assert!(err.contains(key) && err.contains("run.toml"), "{to}: {err}");
        assert!(!run.run_dir.exists(), "{to}: a run directory was created");
    }
    run.assert_clean();
    // A missing evaluation episode file stops `launch train` before anything starts.
    let missing = good.replacen("episodes/test.json", "episodes/nope.json", 1);
    assert_ne!(missing, good);
    std::fs::write(&run.run_file, missing).unwrap();
    let out = run.train_once();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("houses.eval_episodes") && err.contains("nope.json"),
        "{err}"
    );
    assert!(!run.run_dir.exists());
    // A corrupt launch-state.json is refused naming it, and leaves no shared-memory files.
    std::fs::write(&run.run_file, &good).unwrap();
    std::fs::create_dir_all(&run.run_dir).unwrap();
    std::fs::write(run.run_dir.join("launch-state.json"), "{\"launches\": ").unwrap();
    let out = run.train_once();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("launch-state.json"), "{err}");
    run.assert_clean();
}

#[test]
fn a_prefix_in_use_or_a_changed_run_file_is_refused_before_anything_starts() {
    let run = Run::new("refuse", 1, 10);
    {
        // Another live process has a node in the prefix.
        let _other = sscnav_common::ipc::create_node(&run.prefix, "other").unwrap();
        let out = run.train_once();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(err.contains("in use by live nodes"), "{err}");
        assert!(!run.run_dir.join("config.toml").exists());
        assert!(
            !run.run_dir.join("launch.jsonl").exists(),
            "no child was started"
        );
    }
    sscnav_common::ipc::remove_run_files(&run.prefix).unwrap();
    // The run directory was started with another budget.
    let text = std::fs::read_to_string(&run.run_file).unwrap();
    std::fs::write(
        run.run_dir.join("config.toml"),
        text.replacen("total_updates = 10", "total_updates = 99", 1),
    )
    .unwrap();
    let out = run.train_once();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("learner.total_updates"), "{err}");
    assert!(
        !run.run_dir.join("launch.jsonl").exists(),
        "no child was started"
    );
    run.assert_clean();
}

#[test]
fn status_reads_a_run_directory_and_eval_needs_a_checkpoint() {
    let run = Run::new("status", 2, 10);
    std::fs::create_dir_all(&run.run_dir).unwrap();
    std::fs::copy(&run.run_file, run.run_dir.join("config.toml")).unwrap();
    std::fs::write(
        run.run_dir.join("launch.jsonl"),
        concat!(
            "{\"t\":1,\"event\":\"launch\",\"run\":\"status\"}\n",
            "{\"t\":2,\"event\":\"spawn\",\"process\":\"actor-0\",\"pid\":5,\"spawn\":0}\n",
            "{\"t\":3,\"event\":\"exit\",\"process\":\"actor-0\",\"pid\":5,\"signal\":9,\"signal_name\":\"SIGKILL\"}\n",
            "{\"t\":4,\"event\":\"spawn\",\"process\":\"actor-0\",\"pid\":6,\"spawn\":1}\n",
        ),
    )
    .unwrap();
    std::fs::write(
        run.run_dir.join("progress.jsonl"),
        "{\"t_s\":1.0,\"unix_s\":5.0,\"env_steps\":100,\"steps_per_s\":12.5,\"episodes\":4,\"successes\":1,\"success_rate\":0.25,\"updates\":5,\"updates_per_s\":1.0,\"loss\":0.5,\"transitions_received\":90,\"restarts\":1}\n",
    )
    .unwrap();
    let out = sscnav_tests::run_bin("launch", &["status", run.run_dir.to_str().unwrap()]).unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("not running"), "{text}");
    assert!(
        text.contains("12.5 steps/s") && text.contains("25.0%"),
        "{text}"
    );
    assert!(text.contains("50 %"), "5 of 10 updates: {text}");
    assert!(
        text.contains("actor-0") && text.contains("SIGKILL"),
        "{text}"
    );
    let out = sscnav_tests::run_bin(
        "launch",
        &[
            "eval",
            run.run_file.to_str().unwrap(),
            "--run-dir",
            run.run_dir.to_str().unwrap(),
            "--episodes",
            concat!(env!("CARGO_MANIFEST_DIR"), "/../data/episodes/test.json"),
        ],
    )
    .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("checkpoint.safetensors") && err.contains("not found"),
        "{err}"
    );
}

#[test]
fn a_run_with_a_validation_section_writes_its_curve_and_chooses_a_snapshot() {
    let mut run = Run::new("valcurve", 1, 40);
    let val = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/episodes/val.json");
    let mut text = std::fs::read_to_string(&run.run_file).unwrap();
    text.push_str(&format!(
        "\n[validation]\nepisodes = {:?}\nevery_updates = 10\ncount = 2\nmax_steps = 8\n",
        val.display().to_string()
    ));
    std::fs::write(&run.run_file, text).unwrap();
    run.start();
    let status = run.wait_exit();
    assert!(status.success(), "{status}\n{}", run.launch_output());
    // A snapshot every 10 updates, each evaluated on 2 validation episodes (the last ones by
    // launch itself after the learner finished).
    let curve = jsonl(&run.run_dir.join("validation").join("curve.jsonl"));
    let updates: Vec<u64> = curve
        .iter()
        .map(|p| p["updates"].as_u64().unwrap())
        .collect();
    assert_eq!(updates, vec![10, 20, 30, 40], "{curve:?}");
    for p in &curve {
        assert_eq!(p["episodes"], 2, "{p}");
        let (s, spl) = (p["success"].as_f64().unwrap(), p["spl"].as_f64().unwrap());
        assert!(
            (0.0..=1.0).contains(&s) && (0.0..=s.max(1e-9)).contains(&spl),
            "{p}"
        );
        assert!(Path::new(p["snapshot"].as_str().unwrap()).is_file(), "{p}");
    }
    let best: Value = serde_json::from_str(
        &std::fs::read_to_string(run.run_dir.join("validation").join("best.json")).unwrap(),
    )
    .unwrap();
    let top = curve
        .iter()
        .map(|p| p["spl"].as_f64().unwrap())
        .fold(f64::MIN, f64::max);
    assert_eq!(best["spl"].as_f64().unwrap(), top, "{best}");
    assert!(run.run_dir.join("plots").join("validation.png").is_file());
    // Nothing is left to evaluate: the catch-up command finds the curve complete.
    let out = Command::new(bin_path("launch").unwrap())
        .args(["validate", run.run_file.to_str().unwrap(), "--run-dir"])
        .arg(&run.run_dir)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("0 snapshot(s) evaluated now, 4 on the curve"),
        "{stdout}"
    );
    // Evaluated again from nothing, two snapshots at a time, the curve is the same point for
    // point (greedy evaluations of the same snapshots on the same episodes).
    let vdir = run.run_dir.join("validation");
    for e in std::fs::read_dir(&vdir).unwrap() {
        let p = e.unwrap().path();
        if p.file_name().unwrap().to_string_lossy().starts_with('u') {
            std::fs::remove_dir_all(&p).unwrap();
        }
    }
    std::fs::remove_file(vdir.join("curve.jsonl")).unwrap();
    let out = Command::new(bin_path("launch").unwrap())
        .args(["validate", run.run_file.to_str().unwrap(), "--jobs", "2"])
        .arg("--run-dir")
        .arg(&run.run_dir)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("4 snapshot(s) evaluated now, 4 on the curve"),
        "{stdout}"
    );
    let by_updates = |c: &[Value]| -> std::collections::BTreeMap<u64, Value> {
        c.iter()
            .map(|p| (p["updates"].as_u64().unwrap(), p.clone()))
            .collect()
    };
    assert_eq!(
        by_updates(&jsonl(&vdir.join("curve.jsonl"))),
        by_updates(&curve)
    );
    // The report evaluates the chosen snapshot on held-out episodes beside a baseline.
    let report = run.root.join("report");
    let test_eps = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/episodes/test.json");
    let launch = |args: &[&std::ffi::OsStr]| {
        let out = Command::new(bin_path("launch").unwrap())
            .args(args)
            .env("RAYON_NUM_THREADS", "1")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    launch(&[
        "report".as_ref(),
        run.run_dir.as_os_str(),
        "--out".as_ref(),
        report.as_os_str(),
        "--episodes".as_ref(),
        test_eps.as_os_str(),
        "--baselines".as_ref(),
        "random".as_ref(),
        "--limit".as_ref(),
        "3".as_ref(),
    ]);
    let table = std::fs::read_to_string(report.join("table-test.md")).unwrap();
    let row = |name: &str| {
        table
            .lines()
            .find(|l| l.starts_with(&format!("| {name} |")))
            .unwrap_or_else(|| panic!("no row {name} in {table}"))
            .to_string()
    };
    assert!(row("SSCNav").starts_with("| SSCNav | 7 |"), "{table}");
    assert!(
        row("random").contains(" [") && table.contains("first 3 episodes only"),
        "{table}"
    );
    let best_updates = best["updates"].as_u64().unwrap();
    let key = sscnav_tests::episodes_key(&test_eps).unwrap();
    // A limited report evaluates the trained row under its --out, never in the run's own
    // directory (whose tables it would rewrite with a short table).
    let tail = format!("-{key}-u{best_updates}");
    assert!(
        sscnav_tests::dirs_named(&run.run_dir, "test-test", "").is_empty(),
        "a limited report wrote into the run directory"
    );
    let limited = sscnav_tests::dirs_named(&report.join("runs"), "test-test", &tail);
    assert_eq!(limited.len(), 1, "{limited:?}");
    let evaluated = limited[0].join("results.jsonl");
    assert_eq!(jsonl(&evaluated).len(), 3);
    assert!(report.join("curves.png").is_file());
    // The committed record of the run: with the run directory's snapshots gone, the report
    // on the record alone evaluates the same snapshot to the same episodes.
    let record = run.root.join("record");
    launch(&[
        "export-run".as_ref(),
        run.run_dir.as_os_str(),
        "--out".as_ref(),
        record.as_os_str(),
    ]);
    let config = std::fs::read_to_string(record.join("config.toml")).unwrap();
    assert!(
        !config.contains(run.root.to_str().unwrap()) && config.contains("weights = \"../"),
        "{config}"
    );
    std::fs::rename(
        run.run_dir.join("learner").join("snapshots"),
        run.root.join("moved-snapshots"),
    )
    .unwrap();
    let report2 = run.root.join("report2");
    // The record's report without baselines, on the first 3 test episodes, plus `extra`.
    let record_report = |extra: &[&str]| {
        let mut args: Vec<&std::ffi::OsStr> = vec![
            "report".as_ref(),
            record.as_os_str(),
            "--out".as_ref(),
            report2.as_os_str(),
            "--episodes".as_ref(),
            test_eps.as_os_str(),
            "--baselines".as_ref(),
            "".as_ref(),
            "--limit".as_ref(),
            "3".as_ref(),
        ];
        args.extend(extra.iter().map(std::ffi::OsStr::new));
        launch(&args);
    };
    record_report(&[]);
    let outcome = |p: &Path| -> Vec<(bool, f64)> {
        jsonl(p)
            .iter()
            .map(|r| (r["success"].as_bool().unwrap(), r["spl"].as_f64().unwrap()))
            .collect()
    };
    let again = sscnav_tests::dirs_named(&report2.join("runs"), "test-test", &tail);
    assert_eq!(again.len(), 1, "{again:?}");
    let again = again[0].join("results.jsonl");
    assert_eq!(outcome(&again), outcome(&evaluated));
    // With a test-time ε the trained row is evaluated again into a directory and table of
    // its own, named for it; the greedy ones stay as they were.
    record_report(&["--test-epsilon", "0.5"]);
    let eps_table = std::fs::read_to_string(report2.join("table-test-eps0.5.md")).unwrap();
    assert!(
        eps_table.contains("| SSCNav (test ε 0.5) | 7 |") && eps_table.contains("ε = 0.5"),
        "{eps_table}"
    );
    let eps_results = sscnav_tests::dirs_named(
        &report2.join("runs"),
        "test-test",
        &format!("{tail}-eps0.5"),
    );
    assert_eq!(eps_results.len(), 1, "{eps_results:?}");
    assert_eq!(jsonl(&eps_results[0].join("results.jsonl")).len(), 3);
    assert!(sscnav_tests::dirs_named(&record, "test-test", "").is_empty());
    assert_eq!(outcome(&again), outcome(&evaluated));
    assert!(report2.join("table-test.md").is_file());
    // A report stopped with SIGTERM while it evaluates (all 700 test episodes: far from done)
    // ends that evaluation with it, instead of leaving it running on its own beside the one
    // a rerun would start, and says how to go on.
    let stopped = Command::new(bin_path("launch").unwrap())
        .args(["report".as_ref(), record.as_os_str(), "--out".as_ref()])
        .arg(run.root.join("report-stopped"))
        .arg("--episodes")
        .arg(&test_eps)
        .args(["--baselines", "", "--test-epsilon", "0.25"])
        .env("RAYON_NUM_THREADS", "1")
        .process_group(0)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pgid = stopped.id();
    let watchdog = Watchdog::arm(pgid, Duration::from_secs(300));
    let children = |pid: u32| -> Vec<u32> {
        std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
            .unwrap_or_default()
            .split_whitespace()
            .filter_map(|p| p.parse().ok())
            .collect()
    };
    let eval_pid = loop {
        if let Some(&c) = children(stopped.id()).first() {
            break c;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    kill(&stopped.id().to_string(), "TERM");
    let out = stopped.wait_with_output().unwrap();
    drop(watchdog);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("resume with the same command"),
        "{stderr}"
    );
    let outlived = Path::new(&format!("/proc/{eval_pid}")).exists();
    kill(&format!("-{pgid}"), "KILL");
    assert!(
        !outlived,
        "the report's evaluation (pid {eval_pid}) outlived it"
    );
    run.assert_clean();
}

/// A run with estimated semantics: the actor segments its frames with the run's network
/// (a missing network stops the run before any step, naming the file), the run trains and
/// chooses a snapshot, and the report puts it and the baseline with the same network in rows
/// of their own.
#[test]
fn a_run_with_estimated_semantics_trains_and_reports_its_own_rows() {
    use sscnav_common::segmentation::{SegConfig, SegNet};
    let mut run = Run::new("estseg", 1, 20);
    let seg = run.root.join("seg.safetensors");
    let val = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/episodes/val.json");
    let mut text = std::fs::read_to_string(&run.run_file).unwrap();
    set(
        &mut text,
        "segmentation = \"gt\"",
        &format!(
            "segmentation = \"estimated\"\nsegmentation_weights = {:?}",
            seg.display().to_string()
        ),
    );
    text.push_str(&format!(
        "\n[validation]\nepisodes = {:?}\nevery_updates = 10\ncount = 2\nmax_steps = 8\n",
        val.display().to_string()
    ));
    std::fs::write(&run.run_file, text).unwrap();
    let out = Command::new(bin_path("actor").unwrap())
        .args(["run", "--run-file", run.run_file.to_str().unwrap()])
        .args([
            "--run-dir",
            run.run_dir.to_str().unwrap(),
            "--prefix",
            "estseg-missing",
        ])
        .args(["--actor-id", "0"])
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("seg.safetensors"),
        "{err}"
    );
    // `launch train` refuses it before it spawns or writes anything (the actors used to crash
    // on it restart after restart): a missing network, then one made for another camera.
    for camera in [None, Some((80, 60))] {
        if let Some((w, h)) = camera {
            let (net, vm) =
                SegNet::init_seeded(&SegConfig::new(w, h, ConvBackend::Fast), 2).unwrap();
            net.save(&vm, &seg, &BTreeMap::new()).unwrap();
        }
        let o = run.train_once();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success()
                && err.contains("run.segmentation_weights")
                && err.contains("seg.safetensors")
                && err.contains("64x48 camera"),
            "{camera:?}: {err}"
        );
        assert!(!run.run_dir.join("config.toml").exists(), "{camera:?}");
        eprintln!("refused ({camera:?}): {err}");
    }
    let (net, vm) = SegNet::init_seeded(&SegConfig::new(64, 48, ConvBackend::Fast), 2).unwrap();
    net.save(&vm, &seg, &BTreeMap::new()).unwrap();
    run.start();
    let status = run.wait_exit();
    assert!(status.success(), "{status}\n{}", run.launch_output());
    let curve = jsonl(&run.run_dir.join("validation").join("curve.jsonl"));
    assert_eq!(curve.len(), 2, "{curve:?}");
    let report = run.root.join("report");
    let test_eps = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/episodes/test.json");
    // From the repository root, where the guided agent's default completion weights are.
    let report_with = |extra: &[&str]| {
        Command::new(bin_path("launch").unwrap())
            .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .args(["report", run.run_dir.to_str().unwrap(), "--out"])
            .arg(&report)
            .arg("--episodes")
            .arg(&test_eps)
            .args(["--baselines", "random,frontier-confidence", "--limit", "2"])
            .args(extra)
            .env("RAYON_NUM_THREADS", "1")
            .output()
            .unwrap()
    };
    let out = report_with(&[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = std::fs::read_to_string(report.join("table-test.md")).unwrap();
    for row in [
        "| SSCNav (estimated seg.) | 7 |",
        "| random |",
        "| random (estimated seg.) |",
        "| frontier-confidence |",
        "| frontier-confidence (estimated seg.) |",
    ] {
        assert!(table.contains(row), "no {row} in {table}");
    }
    // The guided baseline with the network is guided by the run's completion weights (its
    // `*_seg` networks), the ground-truth one by the shipped G+ weights.
    let nets = |dir: &str| {
        let e: Value = serde_json::from_str(
            &std::fs::read_to_string(report.join("baselines").join(dir).join("eval.json")).unwrap(),
        )
        .unwrap();
        let id = e["identity"].as_str().unwrap().to_string();
        id.split_whitespace()
            .find_map(|w| w.strip_prefix("nets=").map(str::to_string))
            .unwrap_or_else(|| panic!("no nets= in {id}"))
    };
    let key = sscnav_tests::episodes_key(&test_eps).unwrap();
    assert_ne!(
        nets(&format!("frontier-confidence-test-{key}")),
        nets(&format!("frontier-confidence-test-{key}-estimated"))
    );
    let eval_json = report
        .join("baselines")
        .join(format!("random-test-{key}-estimated"))
        .join("eval.json");
    let recorded = std::fs::read_to_string(&eval_json).unwrap();
    assert!(recorded.contains("segmentation=estimated"), "{recorded}");
    // `--estimated-baselines` chooses which baselines run with the network too (the others
    // keep their ground-truth row only), and must name baselines of the report.
    let out = report_with(&["--estimated-baselines", "frontier-confidence"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = std::fs::read_to_string(report.join("table-test.md")).unwrap();
    assert!(table.contains("| random |"), "{table}");
    assert!(!table.contains("| random (estimated seg.) |"), "{table}");
    assert!(
        table.contains("| frontier-confidence (estimated seg.) |"),
        "{table}"
    );
    let out = report_with(&["--estimated-baselines", "frontier"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("'frontier' is not one of --baselines"),
        "{err}"
    );
    run.assert_clean();
}
