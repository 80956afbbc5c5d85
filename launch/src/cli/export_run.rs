//! `launch export-run RUN_DIR --out DIR`: the part of a trained run worth committing, as a
//! small run directory that `launch report` and `actor eval --agent dqn` read from any
//! checkout: `config.toml` (the run file with its paths made relative to `DIR`), the
//! validation curve and its chosen snapshot (`validation/curve.jsonl`, `validation/best.json`,
//! snapshot paths relative to `DIR`, and that one snapshot's weights under
//! `learner/snapshots/`), the learner's `metrics.jsonl` and `snapshots.jsonl`, the per-snapshot
//! validation tables and the run's plots. Not the checkpoint, the other snapshots or the
//! logs: a run directory is a few hundred MB, its record a few MB.

use std::path::{Component, Path, PathBuf};

use anyhow::Context;
use sscnav_common::runfile::RunFile;

use crate::rundir::{RunDir, write_atomic};
use crate::validation::{CurvePoint, best, curve, validation_dir};

/// Arguments of `launch export-run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A run directory with a validation curve.
    pub run_dir: PathBuf,
    /// Where the record goes (created; files in it are replaced).
    #[arg(long)]
    pub out: PathBuf,
}

/// `target` relative to the directory `base` (both absolute, symlinks resolved).
pub fn relative_to(base: &Path, target: &Path) -> PathBuf {
    let b: Vec<Component> = base.components().collect();
    let t: Vec<Component> = target.components().collect();
    let common = b.iter().zip(&t).take_while(|(x, y)| x == y).count();
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &t[common..] {
        out.push(c);
    }
    out
}

/// `path` (a key of the run file) relative to `base`, or an error naming the key.
fn rel_key(base: &Path, key: &str, path: &Path) -> anyhow::Result<PathBuf> {
    let abs = path
        .canonicalize()
        .with_context(|| format!("config.toml: {key} = {}: no such file", path.display()))?;
    Ok(relative_to(base, &abs))
}

fn copy(from: &Path, to: &Path) -> anyhow::Result<()> {
    if let Some(p) = to.parent() {
        std::fs::create_dir_all(p).with_context(|| format!("creating {}", p.display()))?;
    }
    let bytes = std::fs::read(from).with_context(|| format!("reading {}", from.display()))?;
    sscnav_common::nets::checkpoint::write_atomic(to, &bytes)
        .with_context(|| format!("writing {}", to.display()))
}

/// Run `launch export-run`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let src = RunDir::new(&args.run_dir);
    let rf = RunFile::load(&src.config()).with_context(|| {
        format!(
            "{}: not a run directory (no readable config.toml)",
            args.run_dir.display()
        )
    })?;
    let points = curve(&src);
    let chosen = best(&points)
        .with_context(|| {
            format!(
                "{}: no validation curve yet (`launch validate` evaluates the snapshots)",
                args.run_dir.display()
            )
        })?
        .clone();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let out_abs = args
        .out
        .canonicalize()
        .with_context(|| format!("resolving {}", args.out.display()))?;
    let dst = RunDir::new(&args.out);

    let mut rf_out = rf.clone();
    rf_out.completion.weights = rel_key(&out_abs, "completion.weights", &rf.completion.weights)?;
    rf_out.houses.eval_episodes =
        rel_key(&out_abs, "houses.eval_episodes", &rf.houses.eval_episodes)?;
    if let Some(v) = rf_out.validation.as_mut() {
        v.episodes = rel_key(&out_abs, "validation.episodes", &v.episodes)?;
    }
    if let Some(w) = &rf.run.segmentation_weights {
        rf_out.run.segmentation_weights = Some(rel_key(&out_abs, "run.segmentation_weights", w)?);
    }
    if let Some(d) = rf_out.demonstrations.as_mut() {
        // The shards are not committed (hundreds of MB); the record names where they were,
        // relative, as `actor demos --out` made them.
        d.dir = relative_to(&out_abs, &d.dir);
    }
    let header = format!(
        "# The record of run {} (`launch export-run`): paths relative to this directory.\n",
        rf.run.name
    );
    write_atomic(&dst.config(), &(header + &rf_out.to_toml()))?;

    // The chosen snapshot's weights, and every curve point's snapshot named relative to DIR.
    let snapshot_name = |p: &CurvePoint| -> anyhow::Result<PathBuf> {
        let name = p
            .snapshot
            .file_name()
            .with_context(|| format!("validation point {}: no snapshot file", p.updates))?;
        Ok(Path::new("learner").join("snapshots").join(name))
    };
    let rel = snapshot_name(&chosen)?;
    copy(&chosen.snapshot, &out_abs.join(&rel))?;
    let mut curve_text = String::new();
    for p in points.values() {
        let q = CurvePoint {
            snapshot: snapshot_name(p)?,
            ..p.clone()
        };
        curve_text += &serde_json::to_string(&q)?;
        curve_text.push('\n');
    }
    let vdir = validation_dir(&dst);
    write_atomic(&vdir.join("curve.jsonl"), &curve_text)?;
    let best_out = CurvePoint {
        snapshot: rel,
        ..chosen.clone()
    };
    write_atomic(
        &vdir.join("best.json"),
        &serde_json::to_string_pretty(&best_out)?,
    )?;
    for p in points.values() {
        let table = validation_dir(&src)
            .join(format!("u{:08}", p.updates))
            .join("table.md");
        if table.is_file() {
            copy(
                &table,
                &vdir.join(format!("u{:08}", p.updates)).join("table.md"),
            )?;
        }
    }
    for name in ["metrics.jsonl", "snapshots.jsonl"] {
        let f = src.root().join("learner").join(name);
        if f.is_file() {
            copy(&f, &dst.root().join("learner").join(name))?;
        }
    }
    if let Ok(entries) = std::fs::read_dir(src.plots_dir()) {
        for e in entries.flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "png") {
                copy(&p, &dst.plots_dir().join(e.file_name()))?;
            }
        }
    }
    tracing::info!(
        "exported {} into {}: snapshot at {} updates (validation success {:.3}, SPL {:.3}), {} curve points",
        args.run_dir.display(),
        args.out.display(),
        chosen.updates,
        chosen.success,
        chosen.spl,
        points.len()
    );
    Ok(())
}

/// The snapshot file of a validation point: as written, or relative to the run directory
/// (an exported record).
pub fn snapshot_file(dir: &RunDir, p: &CurvePoint) -> PathBuf {
    if p.snapshot.is_absolute() {
        p.snapshot.clone()
    } else {
        dir.root().join(&p.snapshot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_climb_to_the_common_ancestor() {
        let r = relative_to(Path::new("/a/b/c"), Path::new("/a/x/y.txt"));
        assert_eq!(r, PathBuf::from("../../x/y.txt"));
        assert_eq!(
            relative_to(Path::new("/a"), Path::new("/a/b")),
            PathBuf::from("b")
        );
        assert_eq!(
            relative_to(Path::new("/a/b"), Path::new("/a/b")),
            PathBuf::new()
        );
    }
}
