//! The validation curve of a run (model selection on validation houses only): the learner
//! keeps a snapshot of its online Q network every `validation.every_updates` updates
//! (`learner/snapshots/q-<updates>.safetensors`, with a line in `learner/snapshots.jsonl`);
//! each snapshot is evaluated greedily on the first `validation.count` episodes of
//! `validation.episodes` at `validation.max_steps` steps (`actor eval --agent dqn`, one
//! directory per snapshot under `validation/`, resumable), one line per snapshot in
//! `validation/curve.jsonl` (updates, transitions, success, SPL), the curve as
//! `plots/validation.png`, and the chosen snapshot (highest SPL, then success, then the
//! earlier) in `validation/best.json`.
//!
//! During `launch train` a supervised child (`launch validate RUNFILE --watch`) evaluates
//! snapshots as they appear; when the run finishes, launch evaluates what is left before it
//! returns; `launch validate RUNFILE` does the same for a stopped run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context;
use serde::{Deserialize, Serialize};
use sscnav_common::runfile::RunFile;
use sscnav_common::viz::plot::LinePlot;
use sscnav_common::viz::save_png;

use crate::child::binary;
use crate::progress::{JsonlTail, num};
use crate::rundir::{RunDir, write_atomic};

/// One evaluated snapshot (a line of `validation/curve.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Learner updates of the snapshot.
    pub updates: u64,
    /// Transitions the learner had received (≈ env steps of all actors).
    pub transitions: u64,
    /// Episodes evaluated.
    pub episodes: u64,
    /// Success rate.
    pub success: f64,
    /// Mean SPL.
    pub spl: f64,
    /// The snapshot file.
    pub snapshot: PathBuf,
}

/// `learner/snapshots/`.
pub fn snapshots_dir(dir: &RunDir) -> PathBuf {
    dir.root().join("learner").join("snapshots")
}

/// The snapshot file of `updates`.
pub fn snapshot_path(dir: &RunDir, updates: u64) -> PathBuf {
    snapshots_dir(dir).join(format!("q-{updates:08}.safetensors"))
}

/// `validation/`.
pub fn validation_dir(dir: &RunDir) -> PathBuf {
    dir.root().join("validation")
}

/// The snapshots the learner wrote: updates → (file, transitions), from
/// `learner/snapshots.jsonl` (a line is written after its file, so every listed file exists).
pub fn snapshots(dir: &RunDir) -> BTreeMap<u64, (PathBuf, u64)> {
    let mut out = BTreeMap::new();
    for v in JsonlTail::new(dir.root().join("learner").join("snapshots.jsonl")).read_new() {
        let (Some(u), Some(t)) = (num(&v, &["updates"]), num(&v, &["transitions"])) else {
            continue;
        };
        let path = snapshot_path(dir, u as u64);
        if path.is_file() {
            out.insert(u as u64, (path, t as u64));
        }
    }
    out
}

/// The curve so far, by updates.
pub fn curve(dir: &RunDir) -> BTreeMap<u64, CurvePoint> {
    JsonlTail::new(validation_dir(dir).join("curve.jsonl"))
        .read_new()
        .into_iter()
        .filter_map(|v| serde_json::from_value::<CurvePoint>(v).ok())
        .map(|p| (p.updates, p))
        .collect()
}

/// The chosen point: highest SPL, then success, then fewer updates.
pub fn best(points: &BTreeMap<u64, CurvePoint>) -> Option<&CurvePoint> {
    points.values().max_by(|a, b| {
        a.spl
            .total_cmp(&b.spl)
            .then(a.success.total_cmp(&b.success))
            .then(b.updates.cmp(&a.updates))
    })
}

/// Success and SPL means of an `actor eval` results file.
fn summarize(results: &Path) -> anyhow::Result<(u64, f64, f64)> {
    let rows = JsonlTail::new(results.to_path_buf()).read_new();
    anyhow::ensure!(
        !rows.is_empty(),
        "{}: no episode results",
        results.display()
    );
    let n = rows.len() as f64;
    let mut s = 0.0;
    let mut spl = 0.0;
    for (i, r) in rows.iter().enumerate() {
        s += num(r, &["success"])
            .with_context(|| format!("{} line {}: no field success", results.display(), i + 1))?;
        spl += num(r, &["spl"])
            .with_context(|| format!("{} line {}: no field spl", results.display(), i + 1))?;
    }
    Ok((rows.len() as u64, s / n, spl / n))
}

/// One snapshot's evaluation under way.
struct Running {
    updates: u64,
    transitions: u64,
    snapshot: PathBuf,
    out: PathBuf,
    child: std::process::Child,
}

/// The evaluations under way; whatever is still running when this is dropped (asked to
/// stop, or an error) is killed and reaped, so no evaluation outlives its validator.
#[derive(Default)]
struct Evaluations(Vec<Running>);

impl Drop for Evaluations {
    fn drop(&mut self) {
        for r in &mut self.0 {
            // Already gone is fine; the wait reaps it either way.
            let _ = r.child.kill();
            let _ = r.child.wait();
        }
    }
}

/// Evaluate every snapshot not on the curve yet (oldest first), up to `jobs` at once (each
/// its own 1-thread `actor eval`), appending each to the curve as it finishes and rewriting
/// the plot and `best.json`; stops early when `stop()` says so (the evaluations under way are
/// ended, their episodes so far kept in their `results.jsonl` for the next validator to
/// resume). Returns how many were evaluated.
pub fn evaluate_pending(
    rf: &RunFile,
    config: &Path,
    dir: &RunDir,
    bin_dir: Option<&Path>,
    jobs: usize,
    stop: &dyn Fn() -> bool,
) -> anyhow::Result<usize> {
    let Some(v) = &rf.validation else {
        return Ok(0);
    };
    anyhow::ensure!(jobs >= 1, "validation jobs: expected at least 1, found 0");
    let vdir = validation_dir(dir);
    std::fs::create_dir_all(&vdir).with_context(|| format!("creating {}", vdir.display()))?;
    let done = curve(dir);
    let actor = binary(bin_dir, "actor")?;
    let mut pending: std::collections::VecDeque<(u64, PathBuf, u64)> = snapshots(dir)
        .into_iter()
        .filter(|(u, _)| !done.contains_key(u))
        .map(|(u, (path, t))| (u, path, t))
        .collect();
    let mut running = Evaluations::default();
    let mut n = 0;
    while !stop() {
        while running.0.len() < jobs {
            let Some((updates, snapshot, transitions)) = pending.pop_front() else {
                break;
            };
            let snapshot = crate::rundir::absolute(&snapshot)?;
            let out = vdir.join(format!("u{updates:08}"));
            let child = Command::new(&actor)
                .args(["eval", "--agent", "dqn", "--quiet", "--run-file"])
                .arg(config)
                .arg("--weights")
                .arg(&snapshot)
                .arg("--episodes")
                .arg(&v.episodes)
                .args(["--limit", &v.count.to_string()])
                .args(["--max-steps", &v.max_steps.to_string()])
                .arg("--out")
                .arg(&out)
                .args(["--threads", "1"])
                .env("RAYON_NUM_THREADS", "1")
                // It dies with this process (see `sscnav_common::ipc::die_with_supervisor`).
                .env(
                    sscnav_common::ipc::SUPERVISOR_PID_ENV,
                    std::process::id().to_string(),
                )
                .stdout(std::process::Stdio::null())
                .spawn()
                .with_context(|| format!("running {}", actor.display()))?;
            running.0.push(Running {
                updates,
                transitions,
                snapshot,
                out,
                child,
            });
        }
        if running.0.is_empty() {
            break;
        }
        let mut i = 0;
        while i < running.0.len() {
            let Some(status) = running.0[i]
                .child
                .try_wait()
                .context("waiting for the evaluation")?
            else {
                i += 1;
                continue;
            };
            let r = running.0.remove(i);
            anyhow::ensure!(
                status.success(),
                "validation of {} failed ({status})",
                r.snapshot.display()
            );
            let (episodes, success, spl) = summarize(&r.out.join("results.jsonl"))?;
            let updates = r.updates;
            let point = CurvePoint {
                updates,
                transitions: r.transitions,
                episodes,
                success,
                spl,
                snapshot: r.snapshot,
            };
            tracing::info!(
                "validation at {updates} updates: success {success:.3}, SPL {spl:.3} ({episodes} episodes)"
            );
            append_line(&vdir.join("curve.jsonl"), &serde_json::to_string(&point)?)?;
            n += 1;
            write_outputs(dir)?;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    // Asked to stop: `running` ends what is still under way as it drops.
    Ok(n)
}

/// Wait for `child`, polling `stop()`: when it says stop, kill the child, reap it and return
/// `None` (so a stopped validator never leaves an evaluation running on its own).
pub(crate) fn wait_unless_stopped(
    child: &mut std::process::Child,
    stop: &dyn Fn() -> bool,
) -> anyhow::Result<Option<std::process::ExitStatus>> {
    loop {
        if let Some(status) = child.try_wait().context("waiting for the evaluation")? {
            return Ok((!stop()).then_some(status));
        }
        if stop() {
            // Already gone is fine; the wait reaps it either way.
            let _ = child.kill();
            child.wait().context("reaping the stopped evaluation")?;
            return Ok(None);
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

fn append_line(path: &Path, line: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening {}", path.display()))?;
    writeln!(f, "{line}").with_context(|| format!("writing {}", path.display()))
}

/// `plots/validation.png` and `validation/best.json` from the curve.
pub fn write_outputs(dir: &RunDir) -> anyhow::Result<()> {
    let points = curve(dir);
    let Some(b) = best(&points) else {
        return Ok(());
    };
    write_atomic(
        &validation_dir(dir).join("best.json"),
        &serde_json::to_string_pretty(b)?,
    )?;
    let series = |f: &dyn Fn(&CurvePoint) -> f64| -> Vec<(f64, f64)> {
        points.values().map(|p| (p.updates as f64, f(p))).collect()
    };
    let plot = LinePlot::new("VALIDATION (GREEDY)", "updates", "success / SPL")
        .with_series("success", series(&|p| p.success))
        .with_series("SPL", series(&|p| p.spl));
    std::fs::create_dir_all(dir.plots_dir())?;
    save_png(
        &plot.render(crate::plots::WIDTH, crate::plots::HEIGHT),
        &dir.plots_dir().join("validation.png"),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(updates: u64, success: f64, spl: f64) -> CurvePoint {
        CurvePoint {
            updates,
            transitions: 10 * updates,
            episodes: 100,
            success,
            spl,
            snapshot: PathBuf::from(format!("q-{updates}")),
        }
    }

    #[test]
    fn a_stopped_validator_ends_its_evaluation_instead_of_leaving_it_running() {
        use std::sync::atomic::{AtomicBool, Ordering};
        // A finished child is its status while nobody asks to stop.
        let mut done = Command::new("true").spawn().unwrap();
        let status = wait_unless_stopped(&mut done, &|| false).unwrap();
        assert!(status.is_some_and(|s| s.success()));
        // A long one is killed and reaped as soon as stop() says so.
        let mut long = Command::new("sleep").arg("600").spawn().unwrap();
        let pid = long.id();
        let asked = AtomicBool::new(false);
        let polls = std::sync::atomic::AtomicUsize::new(0);
        let stop = || {
            if polls.fetch_add(1, Ordering::SeqCst) == 3 {
                asked.store(true, Ordering::SeqCst);
            }
            asked.load(Ordering::SeqCst)
        };
        assert!(wait_unless_stopped(&mut long, &stop).unwrap().is_none());
        let status = long.try_wait().unwrap().expect("reaped");
        assert!(!status.success(), "killed, not finished");
        // No process of that id is left (reaped, not a zombie).
        assert!(!Path::new(&format!("/proc/{pid}")).exists());
    }

    #[test]
    fn a_stopped_validator_with_two_jobs_ends_both_evaluations_and_appends_nothing() {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let root = std::env::temp_dir().join(format!("launch-val-jobs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let dir = RunDir::new(root.join("run"));
        std::fs::create_dir_all(snapshots_dir(&dir)).unwrap();
        let mut listed = String::new();
        for u in [10, 20, 30] {
            std::fs::write(snapshot_path(&dir, u), b"x").unwrap();
            listed.push_str(&format!("{{\"updates\":{u},\"transitions\":{}}}\n", 5 * u));
        }
        std::fs::write(root.join("run/learner/snapshots.jsonl"), listed).unwrap();
        // A stand-in `actor` that notes its pid and runs until it is killed.
        let bin = root.join("bin");
        std::fs::create_dir_all(&bin).unwrap();
        let pids = root.join("pids");
        let actor = bin.join("actor");
        std::fs::write(
            &actor,
            format!("#!/bin/sh\necho $$ >> {}\nexec sleep 600\n", pids.display()),
        )
        .unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&actor, std::fs::Permissions::from_mode(0o755)).unwrap();
        let mut text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/default.toml"
        ))
        .unwrap();
        text.push_str("\n[validation]\nepisodes = \"val.json\"\nevery_updates = 10\ncount = 2\nmax_steps = 8\n");
        let rf = RunFile::parse(&text, &root.join("run.toml")).unwrap();
        // Stop once both evaluations have written their pid.
        let polls = AtomicUsize::new(0);
        let stop = || {
            polls.fetch_add(1, Ordering::SeqCst);
            std::fs::read_to_string(&pids).is_ok_and(|t| t.lines().count() >= 2)
                || polls.load(Ordering::SeqCst) > 600
        };
        let n = evaluate_pending(&rf, &root.join("run.toml"), &dir, Some(&bin), 2, &stop).unwrap();
        assert_eq!(n, 0);
        let started: Vec<u32> = std::fs::read_to_string(&pids)
            .unwrap()
            .lines()
            .map(|l| l.parse().unwrap())
            .collect();
        assert_eq!(started.len(), 2, "two at once, the third not started");
        for pid in started {
            assert!(
                !Path::new(&format!("/proc/{pid}")).exists(),
                "{pid} left running"
            );
        }
        assert!(curve(&dir).is_empty());
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn the_best_snapshot_has_the_highest_spl_then_success_then_fewer_updates() {
        let mut c = BTreeMap::new();
        for p in [
            point(100, 0.3, 0.10),
            point(200, 0.4, 0.20),
            point(300, 0.5, 0.20),
            point(400, 0.5, 0.20),
            point(500, 0.6, 0.15),
        ] {
            c.insert(p.updates, p);
        }
        assert_eq!(best(&c).unwrap().updates, 300);
        assert!(best(&BTreeMap::new()).is_none());
    }

    #[test]
    fn only_listed_snapshots_whose_file_exists_count_and_the_curve_reads_back() {
        let root = std::env::temp_dir().join(format!("launch-val-{}", std::process::id()));
        let dir = RunDir::new(&root);
        std::fs::create_dir_all(snapshots_dir(&dir)).unwrap();
        std::fs::write(snapshot_path(&dir, 10), b"x").unwrap();
        std::fs::write(
            root.join("learner").join("snapshots.jsonl"),
            "{\"updates\":10,\"transitions\":55}\n{\"updates\":20,\"transitions\":99}\n",
        )
        .unwrap();
        let s = snapshots(&dir);
        assert_eq!(s.len(), 1, "the file of 20 is missing: {s:?}");
        assert_eq!(s[&10].1, 55);
        std::fs::create_dir_all(validation_dir(&dir)).unwrap();
        let p = point(10, 0.5, 0.25);
        append_line(
            &validation_dir(&dir).join("curve.jsonl"),
            &serde_json::to_string(&p).unwrap(),
        )
        .unwrap();
        assert_eq!(curve(&dir)[&10], p);
        write_outputs(&dir).unwrap();
        assert!(dir.plots_dir().join("validation.png").is_file());
        let b: CurvePoint = serde_json::from_str(
            &std::fs::read_to_string(validation_dir(&dir).join("best.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(b, p);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
