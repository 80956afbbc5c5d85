//! Issue #39, "results that cannot lie", as a user meets it: the five paths that gave wrong or
//! lost numbers with exit code 0 (each a regression test that failed before), and a scripted
//! probe table of bad input to every command named there, each now refused before any work
//! with a message that names the problem.

use sscnav_tests::{bin_path, kill, run_bin, temp_dir};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
const TEST_FILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/episodes/test.json");

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A copy of the committed record `docs/table1/<name>` at the same depth under `root`, with
/// `data/` and `weights/` linked, so its relative paths (and so its run file's content) are
/// the record's own.
fn record_copy(root: &Path, name: &str) -> PathBuf {
    let dst = root.join("docs/table1").join(name);
    std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
    for d in ["data", "weights"] {
        let link = root.join(d);
        if !link.exists() {
            std::os::unix::fs::symlink(Path::new(ROOT).join(d), link).unwrap();
        }
    }
    let st = Command::new("cp")
        .arg("-r")
        .arg(Path::new(ROOT).join("docs/table1").join(name))
        .arg(&dst)
        .status()
        .unwrap();
    assert!(st.success());
    dst
}

/// An episode file of the first `n` test episodes, `edit` applied.
fn episodes(
    dir: &Path,
    name: &str,
    n: usize,
    edit: impl Fn(&mut Vec<serde_json::Value>),
) -> PathBuf {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(TEST_FILE).unwrap()).unwrap();
    let eps = v["episodes"].as_array_mut().unwrap();
    eps.truncate(n);
    edit(eps);
    let p = dir.join(name);
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

/// Case 2: an episode file with a repeated id used to run (exit 0), one result dropped and
/// another counted twice.
#[test]
fn a_repeated_episode_id_is_refused_before_any_episode() {
    let dir = temp_dir("integrity-dup-id").unwrap();
    let file = episodes(&dir, "dup.json", 4, |e| e[2]["episode_id"] = "0".into());
    let out = dir.join("out");
    let o = run_bin(
        "actor",
        &[
            "eval",
            "--agent",
            "random",
            "--episodes",
            s(&file),
            "--out",
            s(&out),
            "--width",
            "40",
            "--height",
            "30",
            "--max-steps",
            "20",
            "--quiet",
        ],
    )
    .unwrap();
    let e = stderr(&o);
    assert!(
        !o.status.success()
            && e.contains("episodes[2]")
            && e.contains("episodes[0]")
            && e.contains("'0'"),
        "{e}"
    );
    assert!(!out.join("results.jsonl").exists());
}

/// Case 4: two evaluations of one directory at once used to write every episode twice (and
/// two step limits could both pass under one eval.json); the second is now refused with the
/// first's pid, and a conflicting duplicate line is refused instead of "last wins".
#[test]
fn a_second_writer_is_refused_naming_the_first() {
    let dir = temp_dir("integrity-two-writers").unwrap();
    let out = dir.join("out");
    let common = [
        "eval",
        "--agent",
        "random",
        "--episodes",
        TEST_FILE,
        "--out",
        s(&out),
        "--width",
        "40",
        "--height",
        "30",
        "--quiet",
    ];
    let mut first = Command::new(bin_path("actor").unwrap())
        .args(common)
        .args(["--max-steps", "500"])
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while !out.join("results.jsonl").exists() && t.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(50));
    }
    for steps in ["500", "100"] {
        let o = run_bin("actor", &[&common[..], &["--max-steps", steps]].concat()).unwrap();
        let e = stderr(&o);
        assert!(
            !o.status.success()
                && e.contains("in use by another evaluation")
                && e.contains(&format!("pid {}", first.id())),
            "{e}"
        );
    }
    kill(&first.id().to_string(), "KILL");
    first.wait().unwrap();
    // Killed mid-run: the same command resumes (the kernel released the lock), each episode
    // once. A conflicting line for one episode is refused naming both lines.
    let resume = [&common[..], &["--max-steps", "500", "--limit", "1"]].concat();
    let o = run_bin("actor", &resume).unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let path = out.join("results.jsonl");
    let lines = std::fs::read_to_string(&path).unwrap();
    let ids: Vec<String> = lines
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["episode_id"].to_string())
        .collect();
    let mut unique = ids.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), ids.len(), "{lines}");
    let mut r: serde_json::Value = serde_json::from_str(lines.lines().next().unwrap()).unwrap();
    r["steps"] = (r["steps"].as_u64().unwrap() + 1).into();
    std::fs::write(&path, format!("{lines}{r}\n")).unwrap();
    let o = run_bin("actor", &resume).unwrap();
    let e = stderr(&o);
    assert!(
        !o.status.success() && e.contains("line 1") && e.contains("other results"),
        "{e}"
    );
}

/// Cases 1, 3 and 5 on a copy of a committed record (700 results of the SSCNav seed-101 run).
#[test]
fn a_report_counts_what_it_says_once_and_never_rewrites_a_record() {
    let dir = temp_dir("integrity-report").unwrap();
    let rec = record_copy(&dir, "sscnav-s1");
    let table = rec.join("test-test-u7500/table.md");
    let before = std::fs::read_to_string(&table).unwrap();
    let launch = |args: &[&str]| -> Output {
        Command::new(bin_path("launch").unwrap())
            .current_dir(&dir)
            .args(args)
            .env("RAYON_NUM_THREADS", "1")
            .output()
            .unwrap()
    };
    // Case 3: the same run twice, by path or as a copy (same row, same seed), is refused.
    // A copy at the same depth, so its relative paths resolve as the record's.
    let copy2 = dir.join("docs/table1/sscnav-copy");
    let st = Command::new("cp")
        .arg("-r")
        .arg(&rec)
        .arg(&copy2)
        .status()
        .unwrap();
    assert!(st.success());
    for (a, b) in [
        ("docs/table1/sscnav-s1", "docs/table1/sscnav-s1"),
        ("docs/table1/sscnav-s1", "docs/table1/../table1/sscnav-s1"),
        ("docs/table1/sscnav-s1", "docs/table1/sscnav-copy"),
    ] {
        let o = launch(&[
            "report",
            a,
            b,
            "--out",
            "r",
            "--episodes",
            "data/episodes/test.json",
            "--baselines",
            "",
        ]);
        let e = stderr(&o);
        assert!(
            !o.status.success() && (e.contains("given twice") || e.contains("both seed 101")),
            "{a} {b}: {e}"
        );
    }
    // Case 1: `--limit 1` counts 1 episode in the trained row too, and leaves the record's
    // own table as it was.
    let o = launch(&[
        "report",
        "docs/table1/sscnav-s1",
        "--out",
        "r",
        "--episodes",
        "data/episodes/test.json",
        "--baselines",
        "",
        "--limit",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(&table).unwrap(),
        before,
        "the record's table was rewritten"
    );
    let md = std::fs::read_to_string(dir.join("r/table-test.md")).unwrap();
    assert!(
        md.starts_with("# Table I on data/episodes/test.json (first 1 episodes only)"),
        "{md}"
    );
    let runs = sscnav_tests::dirs_named(&dir.join("r/runs"), "test-test", "-u7500");
    assert_eq!(runs.len(), 1, "{runs:?}");
    let line = std::fs::read_to_string(runs[0].join("results.jsonl")).unwrap();
    let r: serde_json::Value = serde_json::from_str(line.lines().next().unwrap()).unwrap();
    let row = md
        .lines()
        .find(|l| l.starts_with("| SSCNav | 101 |"))
        .unwrap_or_else(|| panic!("{md}"));
    let avg = row
        .trim_end_matches('|')
        .rsplit('|')
        .next()
        .unwrap()
        .trim()
        .to_string();
    let want = format!(
        "{:.3}/{:.3}",
        f64::from(u8::from(r["success"].as_bool().unwrap())),
        r["spl"].as_f64().unwrap()
    );
    assert!(
        avg.starts_with(&want),
        "Avg {avg}, its one episode {want}: {md}"
    );
    // Case 5: a SIGKILLed report takes its evaluation with it.
    let mut rep = Command::new(bin_path("launch").unwrap())
        .current_dir(&dir)
        .args([
            "report",
            "docs/table1/sscnav-copy",
            "--out",
            "r2",
            "--episodes",
            "data/episodes/val.json",
            "--baselines",
            "",
        ])
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let children = |pid: u32| -> Vec<u32> {
        std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
            .unwrap_or_default()
            .split_whitespace()
            .filter_map(|p| p.parse().ok())
            .collect()
    };
    let t = Instant::now();
    let eval_pid = loop {
        if let Some(&c) = children(rep.id()).first() {
            break c;
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "no evaluation started"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    // Let it get going (past its start-up checks), then kill the report alone.
    std::thread::sleep(Duration::from_millis(500));
    kill(&rep.id().to_string(), "KILL");
    rep.wait().unwrap();
    let t = Instant::now();
    while Path::new(&format!("/proc/{eval_pid}")).exists() && t.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let outlived = Path::new(&format!("/proc/{eval_pid}")).exists();
    kill(&eval_pid.to_string(), "KILL");
    assert!(
        !outlived,
        "the evaluation (pid {eval_pid}) outlived its SIGKILLed report"
    );
}

/// The probe table: (what, program, arguments, words the refusal must contain). Each is
/// refused with a failing exit status, in seconds, before any episode, process or file.
const PROBES: &[(&str, &str, &[&str], &[&str])] = &[
    (
        "guide weight inf",
        "actor",
        &[
            "eval",
            "--agent",
            "frontier-confidence",
            "--guide-weight",
            "inf",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["--guide-weight", "finite"],
    ),
    (
        "guide weight NaN",
        "actor",
        &[
            "eval",
            "--agent",
            "frontier-confidence",
            "--guide-weight",
            "NaN",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["--guide-weight", "finite"],
    ),
    (
        "guide go NaN",
        "actor",
        &[
            "eval",
            "--agent",
            "frontier-confidence",
            "--guide-go",
            "NaN",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["--guide-go", "finite"],
    ),
    (
        "guide option, unguided agent",
        "actor",
        &[
            "eval",
            "--agent",
            "frontier",
            "--guide-weight",
            "3",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["--guide-weight", "not used by --agent frontier"],
    ),
    (
        "completion, binary agent",
        "actor",
        &[
            "eval",
            "--agent",
            "frontier-binary",
            "--completion",
            "x.safetensors",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["--completion", "not used"],
    ),
    (
        "weights, non-dqn agent",
        "actor",
        &[
            "eval",
            "--agent",
            "random",
            "--weights",
            "x.safetensors",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["--weights is for --agent dqn"],
    ),
    (
        "segmentation weights without estimated",
        "actor",
        &[
            "eval",
            "--agent",
            "random",
            "--segmentation-weights",
            "x.safetensors",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["--segmentation-weights", "estimated"],
    ),
    (
        "unknown agent",
        "actor",
        &[
            "eval",
            "--agent",
            "bogus",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &[
            "unknown agent 'bogus'",
            "random, frontier, oracle, frontier-completion, frontier-confidence, frontier-binary, dqn",
        ],
    ),
    (
        "jobs 0",
        "actor",
        &[
            "eval",
            "--agent",
            "random",
            "--jobs",
            "0",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["--jobs", "1 or more"],
    ),
    (
        "epsilon NaN",
        "actor",
        &[
            "eval",
            "--agent",
            "dqn",
            "--epsilon=NaN",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["--epsilon", "finite"],
    ),
    (
        "demo figure episode out of range",
        "actor",
        &["demo", "--figure-episode", "99999", "--out", "@/o"],
        &["--figure-episode 99999", "no such episode"],
    ),
    (
        "demo beside bogus",
        "actor",
        &["demo", "--beside", "bogus", "--out", "@/o"],
        &["--beside bogus", "unknown agent 'bogus'"],
    ),
    (
        "train-segmentation lr -1",
        "completion-server",
        &["train-segmentation", "--lr=-1", "--out", "@/o"],
        &["--lr", "more than 0"],
    ),
    (
        "class weight power NaN",
        "completion-server",
        &[
            "train-segmentation",
            "--class-weight-power",
            "NaN",
            "--out",
            "@/o",
        ],
        &["--class-weight-power", "finite"],
    ),
    (
        "eval-segmentation frames 0",
        "completion-server",
        &[
            "eval-segmentation",
            "--frames",
            "0",
            "--weights",
            "weights/segmentation-default.safetensors",
            "--out",
            "@/o",
        ],
        &["--frames", "1 or more"],
    ),
    (
        "bench-bridge cells 0",
        "launch",
        &["bench-bridge", "--cells", "0"],
        &["--cells", "1 or more"],
    ),
    (
        "bench-bridge latency messages 0",
        "launch",
        &["bench-bridge", "--latency-messages", "0"],
        &["--latency-messages", "1 or more"],
    ),
    (
        "bench warmup -1",
        "launch",
        &["bench", "--warmup=-1"],
        &["--warmup", "0 or more"],
    ),
    (
        "report limit 0",
        "launch",
        &[
            "report",
            "docs/table1/sscnav-s1",
            "--out",
            "@/o",
            "--limit",
            "0",
        ],
        &["--limit"],
    ),
    (
        "report a missing episode file",
        "launch",
        &[
            "report",
            "docs/table1/sscnav-s1",
            "--out",
            "@/o",
            "--baselines",
            "",
            "--episodes",
            "data/episodes/test.json,/missing.json",
        ],
        &["/missing.json"],
    ),
    (
        "report one episode file twice",
        "launch",
        &[
            "report",
            "docs/table1/sscnav-s1",
            "--out",
            "@/o",
            "--baselines",
            "",
            "--episodes",
            "data/episodes/test.json,data/../data/episodes/test.json",
        ],
        &["one episode file"],
    ),
    (
        "report test epsilon NaN",
        "launch",
        &[
            "report",
            "docs/table1/sscnav-s1",
            "--out",
            "@/o",
            "--test-epsilon",
            "NaN",
        ],
        &["--test-epsilon", "finite"],
    ),
    (
        "episode-view guide option for the plain frontier agent",
        "actor",
        &[
            "episode-view",
            "--agent",
            "frontier",
            "--guide-weight",
            "2",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["--guide-weight", "frontier"],
    ),
    (
        "episode-view weights for a planner",
        "actor",
        &[
            "episode-view",
            "--agent",
            "frontier-confidence",
            "--weights",
            "w.safetensors",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["--weights", "--agent dqn"],
    ),
    (
        "episode-view unknown agent",
        "actor",
        &[
            "episode-view",
            "--agent",
            "bogus",
            "--episodes",
            TEST_FILE,
            "--out",
            "@/o",
        ],
        &["bogus", "frontier-confidence", "oracle"],
    ),
];

#[test]
fn the_probe_table_is_refused_up_front_naming_the_problem() {
    let dir = temp_dir("integrity-probes").unwrap();
    let scratch = dir.join("scratch");
    std::fs::create_dir_all(&scratch).unwrap();
    let mut failures = Vec::new();
    for (what, program, args, words) in PROBES {
        let args: Vec<String> = args.iter().map(|a| a.replace('@', s(&scratch))).collect();
        let t = Instant::now();
        let o = Command::new(bin_path(program).unwrap())
            .current_dir(ROOT)
            .args(&args)
            .env("RAYON_NUM_THREADS", "1")
            .output()
            .unwrap();
        let e = stderr(&o);
        let ok =
            !o.status.success() && words.iter().all(|w| e.contains(w)) && !e.contains("panicked");
        if !ok {
            failures.push(format!(
                "{what}: {program} {}: exit {}: {e}",
                args.join(" "),
                o.status
            ));
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "{what} took {:?}",
            t.elapsed()
        );
    }
    // Nothing was written by any refused command.
    let left: Vec<_> = std::fs::read_dir(&scratch)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
    assert!(left.is_empty(), "refused commands left {left:?}");
}

/// `actor episodes --out DIR` (a directory) used to leave `<name>.json.tmp` beside it.
#[test]
fn a_failed_episode_file_write_leaves_no_temporary_file() {
    let dir = temp_dir("integrity-episodes-tmp").unwrap();
    let target = dir.join("eps.json");
    std::fs::create_dir_all(target.join("x")).unwrap();
    let o = run_bin(
        "actor",
        &[
            "episodes",
            "--split",
            "test",
            "--count",
            "1",
            "--out",
            s(&target),
        ],
    )
    .unwrap();
    assert!(!o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("eps.json"), "{}", stderr(&o));
    assert!(!dir.join("eps.json.tmp").exists());
}

#[test]
fn a_failed_served_evaluation_leaves_no_shared_memory_file() {
    let dir = temp_dir("integrity-served-litter").unwrap();
    let file = episodes(&dir, "one.json", 1, |_| {});
    let prefix = format!("litter-{}", std::process::id());
    let o = run_bin(
        "actor",
        &[
            "eval",
            "--agent",
            "frontier-confidence",
            "--served-by",
            "nobody",
            "--prefix",
            &prefix,
            "--episodes",
            s(&file),
            "--out",
            s(&dir.join("out")),
            "--width",
            "40",
            "--height",
            "30",
            "--max-steps",
            "20",
            "--quiet",
        ],
    )
    .unwrap();
    let e = stderr(&o);
    assert!(
        !o.status.success() && e.contains("completion server"),
        "{e}"
    );
    let p = sscnav_common::ipc::RunPrefix::new(&prefix).unwrap();
    let left = sscnav_common::ipc::node::run_files(&p).unwrap();
    assert!(left.is_empty(), "files of prefix {prefix} left: {left:?}");
}
