//! `actor eval` and `actor episode-view` as a user runs them.

use sscnav_tests::{run_bin, temp_dir};
use std::path::Path;

const TEST_FILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/episodes/test.json");

fn actor(args: &[&str]) -> std::process::Output {
    run_bin("actor", args).expect("spawn actor")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn eval_writes_results_and_tables() {
    let dir = temp_dir("eval-oracle").unwrap();
    let out = dir.join("run");
    let o = actor(&[
        "eval",
        "--agent",
        "oracle",
        "--episodes",
        TEST_FILE,
        "--out",
        s(&out),
        "--limit",
        "3",
        "--width",
        "80",
        "--height",
        "60",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("| oracle |"), "{stdout}");
    let lines = std::fs::read_to_string(out.join("results.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), 3);
    for l in lines.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        for key in [
            "episode_id",
            "scene_id",
            "category",
            "success",
            "spl",
            "steps",
            "path_length",
            "collisions",
            "geodesic_distance",
            "stop_reason",
        ] {
            assert!(v.get(key).is_some(), "{key} missing in {l}");
        }
        assert_eq!(v["success"], true);
    }
    let csv = std::fs::read_to_string(out.join("table.csv")).unwrap();
    assert!(
        csv.starts_with(
            "model,category,episodes,success,spl,success_lo,success_hi,spl_lo,spl_hi\n"
        )
    );
    assert!(out.join("table.md").is_file());
}

#[test]
fn eval_refuses_an_episode_in_an_unknown_house_naming_file_and_episode() {
    let dir = temp_dir("eval-bad").unwrap();
    let text = std::fs::read_to_string(TEST_FILE).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let eps = v["episodes"].as_array_mut().unwrap();
    eps.truncate(2);
    eps[1]["scene_id"] = "mansion_3".into();
    let file = dir.join("bad.json");
    std::fs::write(&file, v.to_string()).unwrap();
    let o = actor(&[
        "eval",
        "--agent",
        "frontier",
        "--episodes",
        s(&file),
        "--out",
        s(&dir.join("run")),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(s(&file)) && err.contains("mansion_3"), "{err}");
    assert!(err.contains(&format!("id '{}'", eps_id(&v))), "{err}");
    let o = actor(&[
        "eval",
        "--agent",
        "teleporter",
        "--episodes",
        TEST_FILE,
        "--out",
        s(&dir),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("teleporter"));
}

fn eps_id(v: &serde_json::Value) -> String {
    v["episodes"][1]["episode_id"].as_str().unwrap().to_string()
}

#[test]
fn episode_view_draws_the_path_and_an_animation() {
    let dir = temp_dir("episode-view").unwrap();
    let o = actor(&[
        "episode-view",
        "--agent",
        "oracle",
        "--episodes",
        TEST_FILE,
        "--index",
        "0",
        "--out",
        s(&dir),
        "--width",
        "80",
        "--height",
        "60",
        "--panel-height",
        "90",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let png = image::open(dir.join("path.png")).unwrap().to_rgb8();
    let has = |c: [u8; 3]| png.pixels().any(|p| p.0 == c);
    assert!(has([230, 0, 0]) && has([0, 80, 255]) && has([255, 220, 0]));
    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    assert_eq!(result["success"], true);
    let steps = result["steps"].as_u64().unwrap() as usize;
    use image::AnimationDecoder;
    let gif = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
        std::fs::File::open(dir.join("episode.gif")).unwrap(),
    ))
    .unwrap();
    // One frame per observation: the start and one after each step.
    assert_eq!(gif.into_frames().count(), steps + 1);
}

const WEIGHTS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../weights/completion-default.safetensors"
);

#[test]
fn eval_runs_the_completion_guided_agents_and_records_what_decides_their_results() {
    let dir = temp_dir("eval-guided").unwrap();
    for agent in ["frontier-confidence", "frontier-binary"] {
        let out = dir.join(agent);
        // The binary agent runs no completion: `--completion` would be refused as unused.
        let completion: &[&str] = if agent == "frontier-binary" {
            &[]
        } else {
            &["--completion", WEIGHTS]
        };
        let o = actor(
            &[
                &[
                    "eval",
                    "--agent",
                    agent,
                    "--episodes",
                    TEST_FILE,
                    "--out",
                    s(&out),
                    "--limit",
                    "2",
                    "--width",
                    "80",
                    "--height",
                    "60",
                    "--quiet",
                ][..],
                completion,
            ]
            .concat(),
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(stdout.contains(&format!("| {agent} |")), "{stdout}");
        let lines = std::fs::read_to_string(out.join("results.jsonl")).unwrap();
        assert_eq!(lines.lines().count(), 2);
        let ident = std::fs::read_to_string(out.join("eval.json")).unwrap();
        assert!(ident.contains("weight="), "{ident}");
        // The networks' contents decide the confidence agent's results; the binary agent
        // trusts no prediction and runs none.
        assert_eq!(
            ident.contains("nets="),
            agent == "frontier-confidence",
            "{ident}"
        );
    }
    // Other scoring parameters are another evaluation: refused in the same directory.
    let o = actor(&[
        "eval",
        "--agent",
        "frontier-binary",
        "--guide-weight",
        "3",
        "--episodes",
        TEST_FILE,
        "--out",
        s(&dir.join("frontier-binary")),
        "--limit",
        "2",
        "--width",
        "80",
        "--height",
        "60",
        "--quiet",
    ]);
    assert!(!o.status.success());
}

#[test]
fn a_guided_agent_without_its_networks_is_refused_naming_the_file() {
    let dir = temp_dir("eval-guided-missing").unwrap();
    let missing = dir.join("no-such-weights.safetensors");
    let o = actor(&[
        "eval",
        "--agent",
        "frontier-completion",
        "--completion",
        s(&missing),
        "--episodes",
        TEST_FILE,
        "--out",
        s(&dir.join("out")),
        "--limit",
        "1",
        "--quiet",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no-such-weights.safetensors"), "{err}");
}

#[test]
fn episode_view_shows_the_guided_agents_belief_completion_and_confidence() {
    let dir = temp_dir("episode-view-guided").unwrap();
    let mut widths = Vec::new();
    for agent in ["frontier", "frontier-confidence"] {
        let out = dir.join(agent);
        // The completion is the guided agent's only (the plain one refuses the option).
        let completion: &[&str] = if agent == "frontier" {
            &[]
        } else {
            &["--completion", WEIGHTS]
        };
        let o = actor(
            &[
                &["episode-view", "--agent", agent],
                completion,
                &[
                    "--episodes",
                    TEST_FILE,
                    "--index",
                    "0",
                    "--out",
                    s(&out),
                    "--width",
                    "80",
                    "--height",
                    "60",
                    "--max-steps",
                    "12",
                    "--every",
                    "6",
                    "--frames-png",
                    "--panel-height",
                    "60",
                ],
            ]
            .concat(),
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let last = std::fs::read_dir(out.join("frames"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .max()
            .unwrap();
        widths.push(image::open(last).unwrap().width());
    }
    // Four more panels: target belief, completion, confidence, the goal's probability.
    assert!(widths[1] > widths[0] + 3 * 60, "{widths:?}");
}

/// `--segmentation estimated` as a user runs it: `actor eval` with the network's labels
/// prints the stop checker's false-stop rate, `actor episode-view` adds the network's
/// labels as a panel (a wider frame than with ground truth), and a missing weights file is
/// refused naming it.
#[test]
fn estimated_semantics_run_from_the_command_line() {
    use sscnav_common::segmentation::{SegConfig, SegNet};
    let dir = temp_dir("estimated-cli").unwrap();
    let w = dir.join("seg.safetensors");
    let (net, vm) = SegNet::init_seeded(&SegConfig::new(80, 60, Default::default()), 1).unwrap();
    net.save(&vm, &w, &Default::default()).unwrap();
    let eval = |weights: &Path, out: &str| {
        actor(&[
            "eval",
            "--agent",
            "frontier",
            "--episodes",
            TEST_FILE,
            "--out",
            s(&dir.join(out)),
            "--limit",
            "1",
            "--width",
            "80",
            "--height",
            "60",
            "--max-steps",
            "30",
            "--segmentation",
            "estimated",
            "--segmentation-weights",
            s(weights),
            "--quiet",
        ])
    };
    let o = eval(&w, "eval");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("false-stop rate"), "{stdout}");
    let o = eval(&dir.join("missing.safetensors"), "eval-missing");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing.safetensors"));
    let width = |seg: &str| {
        let out = dir.join(format!("view-{seg}"));
        let o = actor(&[
            "episode-view",
            "--agent",
            "random",
            "--episodes",
            TEST_FILE,
            "--index",
            "0",
            "--out",
            s(&out),
            "--width",
            "80",
            "--height",
            "60",
            "--max-steps",
            "3",
            "--panel-height",
            "60",
            "--segmentation",
            seg,
            "--segmentation-weights",
            s(&w),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        image::open(out.join("path.png")).unwrap();
        use image::AnimationDecoder;
        let gif = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
            std::fs::File::open(out.join("episode.gif")).unwrap(),
        ))
        .unwrap();
        let first = gif.into_frames().next().unwrap().unwrap();
        first.buffer().width()
    };
    assert!(width("estimated") > width("gt"));
}
