//! Issue #39: one directory is one setting with each episode counted once, or a refusal.
//! Each test here failed before the directory lock, the episode-id check and the conflict
//! check existed (a second writer ran, a duplicate id and a conflicting line were accepted).

use super::results::{EpisodeResult, ResultsWriter, StopReason, load_results};
use super::*;
use proptest::prelude::*;
use std::sync::Barrier;

const TEST_FILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/episodes/test.json");

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sscnav-integrity-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn config(agent: &str, n: usize, out: PathBuf) -> EvalConfig {
    EvalConfig {
        agent: agent.into(),
        episodes: PathBuf::from(TEST_FILE),
        out,
        limit: Some(n),
        seed: 0,
        width: 40,
        height: 30,
        max_steps: 60,
        jobs: 1,
        progress: false,
        identity: String::new(),
        semantics: Default::default(),
    }
}

/// Two evaluations of one directory at once (case 4 of the issue): the second is refused
/// with the first's pid while the first runs, whatever its step limit, and the first ends
/// with each episode once.
#[test]
fn a_second_writer_is_refused_with_the_holders_pid() {
    let out = dir("two-writers");
    let (started, attempted) = (Barrier::new(2), Barrier::new(2));
    let first = config("random", 2, out.clone());
    std::thread::scope(|s| {
        let a = s.spawn(|| {
            evaluate_with(&first, &|| {
                // The directory is locked by now: let the second writer try.
                started.wait();
                attempted.wait();
                Ok(crate::agents::make_agent("random")?)
            })
        });
        started.wait();
        // Every attempt is made before the first writer may go on (asserting only after it
        // is released, so a failure is reported rather than left waiting).
        let attempts: Vec<String> = [60, 30]
            .into_iter()
            .map(|max_steps| {
                let mut second = config("random", 2, out.clone());
                second.max_steps = max_steps;
                match evaluate(&second) {
                    Ok(_) => "accepted".to_string(),
                    Err(e) => e.to_string(),
                }
            })
            .collect();
        attempted.wait();
        for err in attempts {
            assert!(
                err.contains("in use by another evaluation")
                    && err.contains(&format!("pid {}", std::process::id())),
                "{err}"
            );
        }
        let summary = a.join().unwrap().unwrap();
        assert_eq!(summary.results.len(), 2);
    });
    let text = std::fs::read_to_string(out.join("results.jsonl")).unwrap();
    assert_eq!(text.lines().count(), 2, "{text}");
    std::fs::remove_dir_all(&out).ok();
}

/// A results line that repeats an earlier one exactly is dropped; one that disagrees with it
/// is refused naming both lines (it used to be resolved "last wins", silently).
#[test]
fn a_conflicting_results_line_is_refused_and_an_identical_one_counted_once() {
    let out = dir("conflict");
    let cfg = config("random", 2, out.clone());
    evaluate(&cfg).unwrap();
    let path = out.join("results.jsonl");
    let text = std::fs::read_to_string(&path).unwrap();
    let first = text.lines().next().unwrap().to_string();
    std::fs::write(&path, format!("{text}{first}\n")).unwrap();
    let again = evaluate(&cfg).unwrap();
    assert_eq!((again.resumed, again.results.len()), (2, 2));
    let mut other: EpisodeResult = serde_json::from_str(&first).unwrap();
    other.success = !other.success;
    other.steps += 1;
    let line = serde_json::to_string(&other).unwrap();
    std::fs::write(&path, format!("{text}{line}\n")).unwrap();
    let err = evaluate(&cfg).unwrap_err().to_string();
    assert!(
        err.contains("line 3")
            && err.contains("line 1")
            && err.contains(&format!("'{}'", other.episode_id)),
        "{err}"
    );
    std::fs::remove_dir_all(&out).ok();
}

/// An episode file with a repeated id (case 2) is refused before anything runs.
#[test]
fn an_episode_file_with_a_repeated_id_is_refused_before_any_episode() {
    let root = dir("dup-id");
    std::fs::create_dir_all(&root).unwrap();
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(TEST_FILE).unwrap()).unwrap();
    let eps = v["episodes"].as_array_mut().unwrap();
    eps.truncate(4);
    eps[2]["episode_id"] = eps[0]["episode_id"].clone();
    let file = root.join("dup.json");
    std::fs::write(&file, v.to_string()).unwrap();
    let mut cfg = config("random", 4, root.join("out"));
    cfg.episodes = file.clone();
    let err = evaluate(&cfg).unwrap_err().to_string();
    assert!(
        err.contains(&file.display().to_string())
            && err.contains("episodes[2]")
            && err.contains("episodes[0]"),
        "{err}"
    );
    assert!(!cfg.out.join("results.jsonl").exists());
    std::fs::remove_dir_all(&root).ok();
}

const IDS: [&str; 5] = ["a", "b", "c", "d", "e"];

fn identity(setting: u32) -> EvalIdentity {
    EvalIdentity {
        agent: "random".into(),
        episodes_fingerprint: "f".into(),
        seed: 0,
        width: 40,
        height: 30,
        max_steps: 100 + setting,
        identity: String::new(),
    }
}

/// The result a writer of `setting` records for episode `id` (its steps name the setting).
fn outcome(setting: u32, id: &str) -> EpisodeResult {
    EpisodeResult {
        episode_id: id.into(),
        scene_id: "proc_1".into(),
        category: "bed".into(),
        agent: "random".into(),
        success: setting == 1,
        spl: 0.0,
        steps: 100 + setting,
        path_length: 1.0,
        collisions: 0,
        geodesic_distance: 1.0,
        final_distance_to_goal: 1.0,
        stop_reason: StopReason::StepLimit,
    }
}

#[derive(Debug, Clone)]
enum Op {
    /// Writer `w` starts (as `evaluate` does: lock, setting, read the results) with a setting.
    Start(usize, u32),
    /// Writer `w` records its next episode.
    Step(usize),
    /// Writer `w` is killed, mid-line or between lines.
    Kill(usize, bool),
    /// Writer `w` ends normally.
    Finish(usize),
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        (0..2usize, 0..2u32).prop_map(|(w, s)| Op::Start(w, s)),
        (0..2usize).prop_map(Op::Step),
        (0..2usize).prop_map(Op::Step),
        (0..2usize, any::<bool>()).prop_map(|(w, p)| Op::Kill(w, p)),
        (0..2usize).prop_map(Op::Finish),
    ]
}

struct Live {
    _out: OutDir,
    writer: ResultsWriter,
    setting: u32,
    pending: Vec<&'static str>,
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Any interleaving of two writers' starts, results, kills and ends on one directory
    /// leaves one setting and each episode counted exactly once, or refuses.
    #[test]
    fn any_interleaving_of_two_writers_counts_each_episode_once(
        ops in prop::collection::vec(op(), 1..40)
    ) {
        let out = dir("interleave");
        let path = out.join("results.jsonl");
        let mut live: [Option<Live>; 2] = [None, None];
        for op in ops {
            match op {
                Op::Start(w, s) if live[w].is_none() => {
                    match OutDir::open(&out, &identity(s), "random") {
                        Ok(o) => {
                            prop_assert!(live[1 - w].is_none(), "two writers at once");
                            let pending = IDS.iter().copied().filter(|id| !o.done.contains_key(*id)).collect();
                            let writer = ResultsWriter::open(&o.results_path).unwrap();
                            live[w] = Some(Live { _out: o, writer, setting: s, pending });
                        }
                        Err(e) => {
                            let e = e.to_string();
                            prop_assert!(
                                (live[1 - w].is_some() && e.contains("in use"))
                                    || e.contains("holds results of another evaluation"),
                                "{e}"
                            );
                        }
                    }
                }
                Op::Start(..) => {}
                Op::Step(w) => {
                    if let Some(l) = live[w].as_mut() && let Some(id) = l.pending.pop() {
                        l.writer.write(&outcome(l.setting, id)).unwrap();
                    }
                }
                Op::Kill(w, mid_line) => {
                    if live[w].take().is_some() && mid_line {
                        let mut f = std::fs::OpenOptions::new().append(true).create(true).open(&path).unwrap();
                        std::io::Write::write_all(&mut f, b"{\"episode_id\":\"a\",\"sce").unwrap();
                    }
                }
                Op::Finish(w) => {
                    live[w] = None;
                }
            }
        }
        live = [None, None];
        drop(live);
        // A last writer resumes whatever is there to the end, in the recorded setting.
        let setting = match std::fs::read_to_string(out.join("eval.json")) {
            Ok(t) => serde_json::from_str::<EvalIdentity>(&t).unwrap().max_steps - 100,
            Err(_) => 0,
        };
        let o = OutDir::open(&out, &identity(setting), "random").unwrap();
        let mut writer = ResultsWriter::open(&o.results_path).unwrap();
        for id in IDS.iter().filter(|id| !o.done.contains_key(**id)) {
            writer.write(&outcome(setting, id)).unwrap();
        }
        drop((writer, o));
        let done = load_results(&path).unwrap();
        prop_assert_eq!(done.len(), IDS.len());
        prop_assert!(done.values().all(|r| r.steps == 100 + setting), "{done:?}");
        let text = std::fs::read_to_string(&path).unwrap();
        prop_assert_eq!(text.lines().count(), IDS.len(), "{}", text);
        std::fs::remove_dir_all(&out).ok();
    }
}
