//! The supervisor with stand-in children (`/bin/sh` scripts): restarts, the end of a run,
//! the restart limit, a configuration error (never restarted), SIGKILL after the grace
//! period, and clean-up of the run's files.

use super::*;
use crate::events::read_events;
use serde_json::{Map, Value};

fn sh(role: Role, dir: &RunDir, script: &str) -> ProcSpec {
    ProcSpec {
        role,
        program: PathBuf::from("/bin/sh"),
        args: vec!["-c".into(), script.into()],
        env: vec![],
        log: dir.log(&role.name()),
    }
}

fn fast_policy() -> Policy {
    Policy {
        max_restarts_per_minute: 100,
        backoff_initial: Duration::from_millis(20),
        backoff_max: Duration::from_millis(100),
        grace: Duration::from_secs(5),
        tick: Duration::from_millis(20),
        sample_every: Duration::from_millis(200),
        ..Policy::default()
    }
}

struct Fixture {
    dir: RunDir,
    prefix: RunPrefix,
}

impl Fixture {
    fn new(name: &str) -> Fixture {
        let root = std::env::temp_dir().join(format!("launch-sup-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let dir = RunDir::new(root);
        dir.create().unwrap();
        Fixture {
            dir,
            prefix: RunPrefix::unique(name),
        }
    }

    fn run(&self, specs: Vec<ProcSpec>, policy: Policy) -> anyhow::Result<Outcome> {
        let ipc = IpcWatch::new(&self.prefix, "suptest").unwrap();
        Supervisor::new(
            &self.dir,
            specs,
            self.prefix.clone(),
            ipc,
            LaunchState::default(),
            policy,
            true,
        )
        .unwrap()
        .run()
    }

    fn events(&self, event: &str, process: &str) -> Vec<Map<String, Value>> {
        read_events(&self.dir.events())
            .unwrap()
            .into_iter()
            .filter(|e| e["event"] == event && e["process"] == process)
            .collect()
    }
}

impl Drop for Fixture {
    fn drop(&mut self) {
        let _ = sscnav_common::ipc::remove_run_files(&self.prefix);
        let _ = std::fs::remove_dir_all(self.dir.root());
    }
}

#[test]
fn a_crashing_actor_is_restarted_and_the_learner_finishing_ends_the_run() {
    let f = Fixture::new("restart");
    let specs = vec![
        sh(Role::Learner, &f.dir, "sleep 1.5; exit 0"),
        sh(Role::Actor(0), &f.dir, "echo acting; sleep 0.2; exit 3"),
        sh(Role::Actor(1), &f.dir, "sleep 30"),
    ];
    assert_eq!(f.run(specs, fast_policy()).unwrap(), Outcome::Finished);
    let exits = f.events("exit", "actor-0");
    assert!(exits.len() >= 2, "{exits:?}");
    assert!(
        exits
            .iter()
            .any(|e| e["code"] == 3 && e["expected"] == false)
    );
    assert!(f.events("restart", "actor-0").len() >= 2);
    assert!(f.events("spawn", "actor-0").len() >= 3);
    // The healthy actor was stopped by SIGTERM at the end, as expected.
    let a1 = f.events("exit", "actor-1");
    assert_eq!(a1.len(), 1, "{a1:?}");
    assert_eq!(a1[0]["signal_name"], "SIGTERM");
    assert_eq!(a1[0]["expected"], true);
    assert_eq!(f.events("exit", "learner")[0]["code"], 0);
    // Every spawn of actor-0 appended to one log.
    let log = std::fs::read_to_string(f.dir.log("actor-0")).unwrap();
    assert!(log.matches("acting").count() >= 3, "{log}");
    // Launch's node is gone and the run's files with it.
    assert_eq!(
        sscnav_common::ipc::node::run_files(&f.prefix).unwrap(),
        Vec::<PathBuf>::new()
    );
    let state = LaunchState::load(&f.dir.state()).unwrap();
    assert!(state.spawns["actor-0"] >= 3 && state.spawns["learner"] == 1);
}

#[test]
fn a_process_crashing_too_often_fails_the_run_naming_it_and_stops_the_others() {
    let f = Fixture::new("limit");
    let specs = vec![
        sh(Role::Learner, &f.dir, "sleep 30"),
        sh(Role::Actor(0), &f.dir, "echo broken config >&2; exit 2"),
    ];
    let policy = Policy {
        max_restarts_per_minute: 2,
        ..fast_policy()
    };
    let err = f.run(specs, policy).unwrap_err().to_string();
    assert!(err.contains("actor-0 crashed 3 times"), "{err}");
    assert!(err.contains("broken config"), "{err}");
    assert_eq!(f.events("exit", "learner")[0]["signal_name"], "SIGTERM");
    let stopped: Vec<_> = read_events(&f.dir.events())
        .unwrap()
        .into_iter()
        .filter(|e| e["event"] == "stopped")
        .collect();
    assert_eq!(stopped[0]["reason"], "error");
}

#[test]
fn a_child_refusing_its_configuration_ends_the_run_at_once_with_its_message() {
    let f = Fixture::new("config");
    let specs = vec![
        sh(Role::Learner, &f.dir, "sleep 30"),
        sh(
            Role::Actor(0),
            &f.dir,
            "id=9; echo \"Error: run.toml: --actor-id $id is nobody\" >&2; exit 78",
        ),
    ];
    // A limit the crash loop would take many restarts to reach.
    let policy = Policy {
        max_restarts_per_minute: 50,
        ..fast_policy()
    };
    let err = f.run(specs, policy).unwrap_err();
    assert!(sscnav_common::exit::is_config_error(&*err), "{err:#}");
    assert_eq!(sscnav_common::exit::code_for(&*err), 78);
    let text = format!("{err:#}");
    assert!(
        text.contains("actor-0 refused its configuration")
            && text.contains("--actor-id 9 is nobody")
            && text.contains("not restarted"),
        "{text}"
    );
    assert!(
        text.starts_with("actor-0 refused its configuration: run.toml: --actor-id 9 is nobody"),
        "{text}"
    );
    assert_eq!(f.events("spawn", "actor-0").len(), 1, "never restarted");
    assert!(f.events("restart", "actor-0").is_empty());
    assert_eq!(f.events("refused", "actor-0").len(), 1);
    assert_eq!(f.events("exit", "learner")[0]["signal_name"], "SIGTERM");
}

#[test]
fn a_child_ignoring_sigterm_is_killed_after_the_grace_period() {
    let f = Fixture::new("grace");
    let specs = vec![
        sh(Role::Learner, &f.dir, "sleep 0.5; exit 0"),
        sh(Role::Actor(0), &f.dir, "trap '' TERM; exec sleep 30"),
    ];
    let policy = Policy {
        grace: Duration::from_millis(300),
        ..fast_policy()
    };
    assert_eq!(f.run(specs, policy).unwrap(), Outcome::Finished);
    assert_eq!(f.events("exit", "actor-0")[0]["signal_name"], "SIGKILL");
}

#[test]
fn a_crashed_learner_is_restarted_too() {
    let f = Fixture::new("learner");
    // The learner "resumes": it crashes on its first run and finishes on its second.
    let marker = f.dir.root().join("started-once");
    let script = format!(
        "if [ -e {m} ]; then exit 0; else touch {m}; kill -9 $$; fi",
        m = marker.display()
    );
    let specs = vec![
        sh(Role::Learner, &f.dir, &script),
        sh(Role::Actor(0), &f.dir, "sleep 30"),
    ];
    assert_eq!(f.run(specs, fast_policy()).unwrap(), Outcome::Finished);
    let exits = f.events("exit", "learner");
    assert_eq!(exits[0]["signal_name"], "SIGKILL");
    assert_eq!(exits[1]["code"], 0);
    assert_eq!(f.events("spawn", "actor-0").len(), 1);
}

#[test]
fn shut_down_stops_actors_before_the_learner_before_the_server() {
    let f = Fixture::new("order");
    let order = f.dir.root().join("order");
    let waiter = |who: &str| {
        format!(
            "trap 'echo {who} >> {o}; exit 0' TERM; while true; do sleep 0.05; done",
            o = order.display()
        )
    };
    let specs = vec![
        sh(Role::Learner, &f.dir, &waiter("learner")),
        sh(Role::Actor(0), &f.dir, &waiter("actor")),
        // Crashes at once: the run fails after the limit and is shut down.
        sh(Role::Actor(1), &f.dir, "exit 1"),
    ];
    let policy = Policy {
        max_restarts_per_minute: 1,
        ..fast_policy()
    };
    assert!(f.run(specs, policy).is_err());
    assert_eq!(std::fs::read_to_string(&order).unwrap(), "actor\nlearner\n");
}
