//! `actor demo`, the README's main job, and the shipped SSCNav weights it runs.

use sscnav_tests::{run_bin, temp_dir};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The shipped agent's files and the validation episodes the tests run it on.
struct Shipped {
    weights: PathBuf,
    run_file: PathBuf,
    episodes: PathBuf,
}

impl Shipped {
    fn new() -> Shipped {
        let r = root();
        Shipped {
            weights: r.join("weights/sscnav-default.safetensors"),
            run_file: r.join("weights/sscnav-default.toml"),
            episodes: r.join("data/episodes/val.json"),
        }
    }
}

#[test]
fn demo_puts_the_shipped_agent_beside_frontier_and_draws_one_episode() {
    let dir = temp_dir("demo").unwrap();
    let out = dir.join("demo");
    let Shipped {
        weights,
        run_file,
        episodes,
    } = Shipped::new();
    let args = [
        "demo",
        "--weights",
        s(&weights),
        "--run-file",
        s(&run_file),
        "--episodes",
        s(&episodes),
        "--out",
        s(&out),
        "--limit",
        "2",
        "--max-steps",
        "12",
        "--jobs",
        "1",
        "--epsilon",
        "0.3",
        "--quiet",
    ];
    let o = run_bin("actor", &args).unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    let rows: Vec<&str> = table.lines().filter(|l| l.starts_with("| ")).collect();
    assert_eq!(rows.len(), 3, "{table}");
    assert!(
        rows[1].starts_with("| sscnav (test ε 0.3) |") && rows[1].ends_with("| 2 |"),
        "{table}"
    );
    assert!(
        rows[2].starts_with("| frontier |") && rows[2].ends_with("| 2 |"),
        "{table}"
    );
    for agent in ["sscnav", "frontier"] {
        let res = std::fs::read_to_string(out.join(agent).join("results.jsonl")).unwrap();
        assert_eq!(res.lines().count(), 2, "{agent}: {res}");
        // The step limit reached the evaluation.
        for l in res.lines() {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            assert!(v["steps"].as_u64().unwrap() <= 12, "{l}");
        }
    }
    let figures: Vec<PathBuf> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("episode-")
        })
        .collect();
    assert_eq!(figures.len(), 1, "{figures:?}");
    for f in ["path.png", "episode.gif"] {
        assert!(figures[0].join(f).metadata().unwrap().len() > 1000, "{f}");
    }
    // The figures replay the evaluated episode: same seeded ε draws, same outcome.
    let drawn: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(figures[0].join("result.json")).unwrap())
            .unwrap();
    let evaluated: serde_json::Value = std::fs::read_to_string(out.join("sscnav/results.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|v| v["episode_id"] == drawn["episode_id"])
        .unwrap();
    assert_eq!(drawn, evaluated);
    // Rerunning resumes every evaluation instead of redoing it.
    let o = run_bin("actor", &args).unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        table,
        std::fs::read_to_string(out.join("table.md")).unwrap()
    );

    // A missing weights file is named.
    let mut bad = args.to_vec();
    bad[2] = "/nonexistent/q.safetensors";
    let o = run_bin("actor", &bad).unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("/nonexistent/q.safetensors"),
        "{err}"
    );
}

/// `"key": value` of a small JSON file, as text.
fn field(json: &str, key: &str) -> String {
    let v: serde_json::Value = serde_json::from_str(json).unwrap();
    v[key].to_string().trim_matches('"').to_string()
}

#[test]
fn the_shipped_weights_are_the_snapshot_validation_chose_among_the_sscnav_runs() {
    let r = root();
    let shipped = std::fs::read(r.join("weights/sscnav-default.safetensors")).unwrap();
    let mut best: Option<(f64, PathBuf)> = None;
    for e in std::fs::read_dir(r.join("docs/table1")).unwrap() {
        let d = e.unwrap().path();
        let name = d.file_name().unwrap().to_str().unwrap().to_string();
        if !name.starts_with("sscnav-s") {
            continue;
        }
        let json = std::fs::read_to_string(d.join("validation/best.json")).unwrap();
        let spl: f64 = field(&json, "spl").parse().unwrap();
        if best.as_ref().is_none_or(|(b, _)| spl > *b) {
            best = Some((spl, d.join(field(&json, "snapshot"))));
        }
    }
    let (spl, snapshot) = best.expect("no SSCNav run records under docs/table1");
    assert!(
        std::fs::read(&snapshot).unwrap() == shipped,
        "weights/sscnav-default.safetensors is not {} (validation SPL {spl}); rerun weights/training/sscnav-default/ship.sh",
        snapshot.display()
    );
    // Its run file is that run's record with the paths moved to weights/.
    let run_file = std::fs::read_to_string(r.join("weights/sscnav-default.toml")).unwrap();
    let record =
        std::fs::read_to_string(snapshot.parent().unwrap().join("../../config.toml")).unwrap();
    let body = |t: &str| -> Vec<String> {
        t.lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| l.replace("\"../../../", "\"../"))
            .collect()
    };
    assert_eq!(body(&run_file), body(&record));
}

#[test]
fn a_test_time_epsilon_is_seeded_per_episode_and_kept_apart_from_greedy_results() {
    let dir = temp_dir("dqn-epsilon").unwrap();
    let Shipped {
        weights,
        run_file,
        episodes,
    } = Shipped::new();
    let eval = |eps: &str, out: &Path| {
        let eps = format!("--epsilon={eps}");
        run_bin(
            "actor",
            &[
                "eval",
                "--agent",
                "dqn",
                "--weights",
                s(&weights),
                "--run-file",
                s(&run_file),
                "--episodes",
                s(&episodes),
                "--limit",
                "2",
                "--max-steps",
                "15",
                &eps,
                "--out",
                s(out),
                "--quiet",
            ],
        )
        .unwrap()
    };
    let results = |out: &Path| std::fs::read_to_string(out.join("results.jsonl")).unwrap();
    let (a, b, greedy, random) = (
        dir.join("a"),
        dir.join("b"),
        dir.join("greedy"),
        dir.join("random"),
    );
    for (eps, out) in [("0.5", &a), ("0.5", &b), ("0", &greedy), ("1", &random)] {
        let o = eval(eps, out);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(
        results(&a),
        results(&b),
        "same episodes, same seeds, same run"
    );
    assert_ne!(
        results(&greedy),
        results(&random),
        "every action random vs none"
    );
    // Results of another ε are not resumed into a directory of greedy ones.
    let o = eval("0.5", &greedy);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    for bad in [("1.5", "epsilon"), ("-0.1", "epsilon")] {
        let o = eval(bad.0, &dir.join("bad"));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(bad.1),
            "{}: {err}",
            bad.0
        );
    }
    // Only the DQN agent takes it.
    let o = run_bin(
        "actor",
        &[
            "eval",
            "--agent",
            "frontier",
            "--episodes",
            s(&episodes),
            "--limit",
            "1",
            "--epsilon",
            "0.1",
            "--out",
            s(&dir.join("frontier")),
            "--quiet",
        ],
    )
    .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--epsilon"), "{err}");
}
