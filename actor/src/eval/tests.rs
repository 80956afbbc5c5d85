use super::results::{EpisodeResult, StopReason, load_results};
use super::runner::episode_seed;
use super::table::{Score, Table};
use super::*;

const TEST_FILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/episodes/test.json");

/// Output directories of this test process, removed at exit of each test by [`Cleanup`].
fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sscnav-eval-{name}-{}", std::process::id()));
    if d.exists() {
        std::fs::remove_dir_all(&d).unwrap();
    }
    d
}

/// Removes the directories named `sscnav-eval-<name>-<pid>` of the given names on drop.
struct Cleanup(Vec<String>);

impl Drop for Cleanup {
    fn drop(&mut self) {
        for n in &self.0 {
            let d = std::env::temp_dir().join(format!("sscnav-eval-{n}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

/// Small, cheap settings: 80 × 60 camera, the first `n` episodes of the committed test file.
fn config(agent: &str, n: usize, out: PathBuf) -> EvalConfig {
    EvalConfig {
        agent: agent.into(),
        episodes: PathBuf::from(TEST_FILE),
        out,
        limit: Some(n),
        seed: 0,
        width: 80,
        height: 60,
        max_steps: 500,
        jobs: 1,
        progress: false,
        identity: String::new(),
        semantics: Default::default(),
    }
}

fn successes(s: &EvalSummary) -> usize {
    s.results.iter().filter(|r| r.success).count()
}

#[test]
fn oracle_succeeds_with_spl_near_one() {
    let _cleanup = Cleanup(vec!["oracle".into()]);
    let out = out_dir("oracle");
    let s = evaluate(&config("oracle", 6, out.clone())).unwrap();
    assert_eq!(s.results.len(), 6);
    assert_eq!(successes(&s), 6, "{:?}", s.results);
    let mean = s.results.iter().map(|r| r.spl as f64).sum::<f64>() / 6.0;
    assert!(mean >= 0.95, "oracle SPL {mean}");
    assert!(
        s.results
            .iter()
            .all(|r| r.agent == "oracle" && r.stop_reason != StopReason::StepLimit)
    );
    assert!(out.join("table.md").is_file() && out.join("table.csv").is_file());
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn frontier_beats_random_and_random_rarely_succeeds() {
    let _cleanup = Cleanup(vec!["random".into(), "frontier".into()]);
    let (ro, fo) = (out_dir("random"), out_dir("frontier"));
    let random = evaluate(&config("random", 10, ro.clone())).unwrap();
    let frontier = evaluate(&config("frontier", 10, fo.clone())).unwrap();
    let (r, f) = (successes(&random), successes(&frontier));
    assert!(r <= 3, "random succeeded {r}/10");
    assert!(f >= r + 3, "frontier {f}/10 vs random {r}/10");
    assert!(frontier.table.avg_episodes.spl > random.table.avg_episodes.spl + 0.1);
    // Random fails by running out of steps.
    assert!(
        random
            .results
            .iter()
            .filter(|x| !x.success)
            .all(|x| x.steps == 500 && x.stop_reason == StopReason::StepLimit)
    );
    std::fs::remove_dir_all(&ro).ok();
    std::fs::remove_dir_all(&fo).ok();
}

#[test]
fn runs_resume_from_the_results_file_and_agree_with_a_fresh_run() {
    let _cleanup = Cleanup(vec!["resume".into(), "fresh".into()]);
    let out = out_dir("resume");
    let first = evaluate(&config("frontier", 2, out.clone())).unwrap();
    assert_eq!((first.resumed, first.results.len()), (0, 2));
    // A killed run leaves half a line: it is dropped, the episode rerun.
    let path = out.join("results.jsonl");
    let mut text = std::fs::read_to_string(&path).unwrap();
    text.push_str("{\"episode_id\":\"2\",\"sce");
    std::fs::write(&path, text).unwrap();
    let second = evaluate(&config("frontier", 3, out.clone())).unwrap();
    assert_eq!((second.resumed, second.results.len()), (2, 3));
    assert_eq!(load_results(&path).unwrap().len(), 3);
    let fresh = evaluate(&config("frontier", 3, out_dir("fresh"))).unwrap();
    assert_eq!(second.results, fresh.results);
    // Another agent's results directory is refused.
    let err = evaluate(&config("random", 3, out.clone()))
        .unwrap_err()
        .to_string();
    assert!(err.contains("frontier") && err.contains("random"), "{err}");
    // So is the same agent under another step limit, camera or identity.
    let mut other = config("frontier", 3, out.clone());
    other.max_steps = 150;
    let err = evaluate(&other).unwrap_err().to_string();
    assert!(
        err.contains("max_steps was '500', this run has '150'"),
        "{err}"
    );
    let mut other = config("frontier", 3, out.clone());
    other.identity = "weights-b".into();
    let err = evaluate(&other).unwrap_err().to_string();
    assert!(err.contains("identity"), "{err}");
    // Results without the eval.json that says whose they are are refused too.
    std::fs::remove_file(out.join("eval.json")).unwrap();
    let err = evaluate(&config("frontier", 3, out.clone()))
        .unwrap_err()
        .to_string();
    assert!(err.contains("no eval.json"), "{err}");
    std::fs::remove_dir_all(&out).ok();
}

fn bad_file(name: &str, edit: impl Fn(&mut serde_json::Value)) -> PathBuf {
    let text = std::fs::read_to_string(TEST_FILE).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let eps = v["episodes"].as_array_mut().unwrap();
    eps.truncate(3);
    edit(&mut eps[1]);
    let dir = out_dir(name);
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("episodes.json");
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

#[test]
fn unknown_houses_and_categories_are_refused_naming_file_and_episode() {
    let _cleanup = Cleanup(vec![
        "scene".into(),
        "scene-out".into(),
        "category".into(),
        "category-out".into(),
        "nontarget".into(),
        "nontarget-out".into(),
        "missing".into(),
    ]);
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: [(&str, Edit, &str); 3] = [
        (
            "scene",
            Box::new(|e| e["scene_id"] = "castle_7".into()),
            "castle_7",
        ),
        (
            "category",
            Box::new(|e| e["object_category"] = "piano".into()),
            "piano",
        ),
        // A real category, but not a target.
        (
            "nontarget",
            Box::new(|e| e["object_category"] = "wall".into()),
            "wall",
        ),
    ];
    for (name, edit, word) in cases {
        let file = bad_file(name, edit);
        let mut cfg = config("random", 10, out_dir(&format!("{name}-out")));
        cfg.episodes = file.clone();
        let err = evaluate(&cfg).unwrap_err().to_string();
        assert!(err.contains(&file.display().to_string()), "{err}");
        assert!(err.contains("id '1'") && err.contains(word), "{err}");
        // Nothing ran.
        assert!(!cfg.out.join("results.jsonl").exists());
    }
    let mut cfg = config("oracle", 1, out_dir("missing"));
    cfg.episodes = PathBuf::from("/nonexistent/episodes.json");
    assert!(
        evaluate(&cfg)
            .unwrap_err()
            .to_string()
            .contains("/nonexistent/episodes.json")
    );
}

fn result(category: &str, success: bool, spl: f32) -> EpisodeResult {
    EpisodeResult {
        episode_id: format!("{category}-{success}-{spl}"),
        scene_id: "proc_1".into(),
        category: category.into(),
        agent: "x".into(),
        success,
        spl,
        steps: 1,
        path_length: 1.0,
        collisions: 0,
        geodesic_distance: 1.0,
        final_distance_to_goal: 0.0,
        stop_reason: StopReason::StopChecker,
    }
}

#[test]
fn table_averages_over_episodes_and_over_categories() {
    let rs = vec![
        result("table", true, 0.5),
        result("table", true, 1.0),
        result("table", false, 0.0),
        result("bed", false, 0.0),
    ];
    let t = Table::new("x", &rs);
    let bed = t.categories.iter().find(|(n, _)| n == "bed").unwrap().1;
    let table = t.categories.iter().find(|(n, _)| n == "table").unwrap().1;
    assert_eq!((bed.episodes, bed.success), (1, 0.0));
    assert!((table.success - 2.0 / 3.0).abs() < 1e-9 && (table.spl - 0.5).abs() < 1e-9);
    assert_eq!(t.avg_episodes.episodes, 4);
    assert!((t.avg_episodes.success - 0.5).abs() < 1e-9);
    assert!((t.avg_episodes.spl - 0.375).abs() < 1e-9);
    assert!((t.avg_categories.success - 1.0 / 3.0).abs() < 1e-9);
    let md = t.markdown();
    assert!(md.contains("| Bed | Counter | Shower | Sink | Sofa | Table | Toilet | Avg |"));
    assert!(
        md.contains("| x | 0.000/0.000 | – | – | – | – | 0.667/0.500 | – | 0.500/0.375 |"),
        "{md}"
    );
    let csv = t.csv();
    assert!(csv.contains("x,avg_episodes,4,0.5000,0.3750,"), "{csv}");
    // No episodes: no score (it used to read 0.0000).
    assert!(csv.contains("x,counter,0,,,,,,\n"), "{csv}");
    // Intervals: the one-episode bed is exact; Avg's holds its mean.
    assert!(
        md.contains("| 95 % interval | [0.000, 0.000]/[0.000, 0.000] | – |"),
        "{md}"
    );
    let (s, p) = t.avg_episodes.interval.unwrap();
    assert!(s.lo <= 0.5 && 0.5 <= s.hi && p.lo <= 0.375 && 0.375 <= p.hi);
    assert!(t.avg_categories.interval.is_none());
    assert_eq!(csv.lines().count(), 1 + 7 + 2);
    assert_eq!(Score::of(&[]), Score::default());
}

#[test]
fn side_by_side_puts_each_agent_on_its_own_row_of_the_same_columns() {
    let a = Table::new(
        "sscnav",
        &[result("table", true, 0.5), result("bed", false, 0.0)],
    );
    let b = Table::new(
        "frontier",
        &[result("table", true, 1.0), result("bed", true, 0.5)],
    );
    let md = Table::side_by_side(&[a, b]);
    let lines: Vec<&str> = md.lines().collect();
    assert_eq!(lines.len(), 4, "{md}");
    assert!(
        lines[0].starts_with("| Model | Bed | Counter |")
            && lines[0].ends_with("| Avg | Avg 95 % interval | episodes |"),
        "{md}"
    );
    assert_eq!(lines[1].matches("---|").count(), 1 + 7 + 3, "{md}");
    assert!(lines[2].starts_with("| sscnav | 0.000/0.000 | – |"), "{md}");
    assert!(
        lines[2].ends_with("| 0.500/0.250 | [0.000, 1.000]/[0.000, 0.500] | 2 |"),
        "{md}"
    );
    assert!(
        lines[3].starts_with("| frontier | 1.000/0.500 |") && lines[3].contains("| 1.000/0.750 |"),
        "{md}"
    );
    for l in &lines {
        assert_eq!(
            l.matches('|').count(),
            lines[0].matches('|').count(),
            "{md}"
        );
    }
}

#[test]
fn false_stops_are_checker_stops_short_of_success() {
    let mut rs = vec![
        result("table", true, 0.5),
        result("table", false, 0.0),
        result("bed", false, 0.0),
        result("bed", false, 0.0),
    ];
    rs[3].stop_reason = StopReason::StepLimit;
    assert_eq!(super::results::false_stops(&rs), (3, 2));
    assert_eq!(super::results::false_stops(&[]), (0, 0));
}

#[test]
fn episode_seeds_depend_on_run_seed_and_id() {
    assert_eq!(episode_seed(1, "a"), episode_seed(1, "a"));
    assert_ne!(episode_seed(1, "a"), episode_seed(1, "b"));
    assert_ne!(episode_seed(1, "a"), episode_seed(2, "a"));
}

/// A completer that always fails.
struct Broken;

impl sscnav_common::completion::Completer for Broken {
    fn cells(&self) -> usize {
        64
    }
    fn complete_maps(
        &mut self,
        _labels: &[u8],
        _batch: usize,
    ) -> Result<
        sscnav_common::completion::CompletionOutput,
        sscnav_common::completion::CompleterError,
    > {
        Err(sscnav_common::completion::CompleterError::Ipc(
            sscnav_common::ipc::IpcError::BadMessage {
                service: "test".into(),
                detail: "broken on purpose".into(),
            },
        ))
    }
}

#[test]
fn an_agent_that_fails_ends_the_evaluation_naming_the_episode() {
    use crate::agents::frontier::guide::{Guidance, Guide, GuideConfig};
    use crate::agents::frontier::{FrontierAgent, FrontierConfig};
    let _cleanup = Cleanup(vec!["broken".into()]);
    let out = out_dir("broken");
    let cfg = config("frontier-confidence", 2, out.clone());
    let err = evaluate_with(&cfg, &|| {
        let guide = Guide::new(
            Guidance::Confidence,
            GuideConfig::default(),
            sscnav_common::mapping::MapConfig::default_preset(),
            Some(Box::new(Broken)),
        )
        .map_err(|e| EvalError::Config(e.to_string()))?;
        Ok(Box::new(FrontierAgent::guided(
            FrontierConfig::default(),
            guide,
        )))
    })
    .unwrap_err()
    .to_string();
    let file = EpisodeFile::load(Path::new(TEST_FILE)).unwrap();
    let first = &file.episodes[0].episode_id;
    assert!(
        err.contains("broken on purpose") && err.contains(first.as_str()),
        "{err}"
    );
    // Nothing was recorded as if the episode had ended normally.
    let done = load_results(&out.join("results.jsonl")).unwrap();
    assert!(done.is_empty(), "{done:?}");
}
