//! What keeps `launch report`'s tables honest: each episode file checked and keyed by its
//! content before any evaluation, each row's evaluation directory named by that key, the
//! rows' results cut to exactly the episodes the table says it counts, and every run counted
//! once.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use actor::eval::fingerprint;
use actor::eval::results::EpisodeResult;
use anyhow::Context;
use sscnav_common::task::EpisodeFile;

/// One episode file of a report, checked up front.
#[derive(Debug, Clone)]
pub struct EpisodeSet {
    /// Its absolute path (what the evaluations are given).
    pub path: PathBuf,
    /// Its name in tables and messages (relative to the working directory where it lies
    /// under it).
    pub shown: String,
    /// Its file stem (the readable part of directory names).
    pub stem: String,
    /// The content fingerprint `actor eval` records in `eval.json`.
    pub fingerprint: String,
    /// Ids of the episodes the table counts (the first `--limit` of the file, else all).
    pub ids: Vec<String>,
}

impl EpisodeSet {
    /// Read and check an episode file (readable, well formed, unique episode ids) and keep
    /// the ids of its first `limit` episodes.
    pub fn load(path: &Path, limit: Option<usize>) -> anyhow::Result<EpisodeSet> {
        let bytes = std::fs::read(path)
            .with_context(|| format!("--episodes: episode file {} not readable", path.display()))?;
        let file = EpisodeFile::from_json_str(&String::from_utf8_lossy(&bytes), &shown(path))
            .context("--episodes")?;
        let mut ids: Vec<String> = file.episodes.into_iter().map(|e| e.episode_id).collect();
        if let Some(n) = limit {
            ids.truncate(n);
        }
        anyhow::ensure!(
            !ids.is_empty(),
            "--episodes: {} has no episodes",
            path.display()
        );
        Ok(EpisodeSet {
            path: crate::rundir::absolute(path)?,
            shown: shown(path),
            stem: path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "episodes".into()),
            fingerprint: fingerprint(&bytes),
            ids,
        })
    }

    /// The evaluation directory `parent/<head>-<stem>-<key><tail>` of this file, the key being
    /// the first 8 digits of its content fingerprint (so two files of one name never share
    /// a directory); a directory of the older name `<head>-<stem><tail>` is kept where its
    /// `eval.json` records this very content.
    pub fn eval_dir(&self, parent: &Path, head: &str, tail: &str) -> PathBuf {
        let legacy = parent.join(format!("{head}-{}{tail}", self.stem));
        let recorded = std::fs::read_to_string(legacy.join("eval.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| {
                v.get("episodes_fingerprint")
                    .and_then(|f| f.as_str())
                    .map(str::to_string)
            });
        if recorded.as_deref() == Some(self.fingerprint.as_str()) {
            return legacy;
        }
        parent.join(format!(
            "{head}-{}-{}{tail}",
            self.stem,
            &self.fingerprint[..8]
        ))
    }

    /// The results of exactly this set's episodes among a directory's (sorted by episode id,
    /// the order the report's bootstrap has always used); an episode without a result is an
    /// error naming the directory.
    pub fn select(
        &self,
        mut all: HashMap<String, EpisodeResult>,
        dir: &Path,
    ) -> anyhow::Result<Vec<EpisodeResult>> {
        let mut rows = Vec::with_capacity(self.ids.len());
        for id in &self.ids {
            let r = all.remove(id).with_context(|| {
                format!(
                    "{}: no result for episode '{id}' of {} after its evaluation",
                    dir.display(),
                    self.shown
                )
            })?;
            rows.push(r);
        }
        rows.sort_by(|a, b| a.episode_id.cmp(&b.episode_id));
        Ok(rows)
    }
}

/// A path as tables and messages name it ([`sscnav_common::paths::shown`]).
pub fn shown(path: &Path) -> String {
    sscnav_common::paths::shown(path)
}

/// Refuse a run given twice: the same directory (by its canonical path), or two records of
/// one row with the same training seed (a copy of a run, such as `runs/table1/x` beside
/// `docs/table1/x`), which the report would pool as two seeds.
pub fn check_distinct<'a>(
    runs: impl IntoIterator<Item = (&'a Path, String, u64)>,
) -> anyhow::Result<()> {
    let mut by_path: HashMap<PathBuf, &Path> = HashMap::new();
    let mut by_seed: HashMap<(String, u64), &Path> = HashMap::new();
    for (dir, row, seed) in runs {
        let canonical = std::fs::canonicalize(dir)
            .with_context(|| format!("run directory {}", dir.display()))?;
        if let Some(first) = by_path.insert(canonical.clone(), dir) {
            anyhow::bail!(
                "run directory {} is given twice (as {} and {}): each run counts once",
                canonical.display(),
                first.display(),
                dir.display()
            );
        }
        if let Some(first) = by_seed.insert((row.clone(), seed), dir) {
            anyhow::bail!(
                "{} and {} are both seed {seed} of {row}: one run given twice (a copy of a record?); the report pools seeds, so each must be another run",
                first.display(),
                dir.display()
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_given_twice_is_refused_by_path_and_by_seed() {
        let root = std::env::temp_dir().join(format!("report-dirs-{}", std::process::id()));
        for d in ["a", "b", "c"] {
            std::fs::create_dir_all(root.join(d)).unwrap();
        }
        let (a, b, c) = (root.join("a"), root.join("b"), root.join("c"));
        let a2 = root.join("b/../a");
        let e = check_distinct([
            (a.as_path(), "SSCNav".into(), 1),
            (a2.as_path(), "SSCNav".into(), 2),
        ])
        .unwrap_err()
        .to_string();
        assert!(e.contains("given twice"), "{e}");
        let e = check_distinct([
            (a.as_path(), "SSCNav".into(), 1),
            (b.as_path(), "SSCNav".into(), 1),
        ])
        .unwrap_err()
        .to_string();
        assert!(e.contains("both seed 1 of SSCNav"), "{e}");
        check_distinct([
            (a.as_path(), "SSCNav".into(), 1),
            (b.as_path(), "SSCNav".into(), 2),
            (c.as_path(), "SSCNav-CF".into(), 1),
        ])
        .unwrap();
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn directories_are_keyed_by_content_and_a_matching_legacy_one_is_kept() {
        let root = std::env::temp_dir().join(format!("report-keys-{}", std::process::id()));
        let (x, y) = (root.join("x"), root.join("y"));
        std::fs::create_dir_all(&x).unwrap();
        std::fs::create_dir_all(&y).unwrap();
        let src = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/episodes/test.json");
        let text = std::fs::read_to_string(src).unwrap();
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["episodes"].as_array_mut().unwrap().truncate(3);
        std::fs::write(x.join("test.json"), v.to_string()).unwrap();
        v["episodes"].as_array_mut().unwrap().truncate(2);
        std::fs::write(y.join("test.json"), v.to_string()).unwrap();
        let sx = EpisodeSet::load(&x.join("test.json"), None).unwrap();
        let sy = EpisodeSet::load(&y.join("test.json"), Some(1)).unwrap();
        assert_eq!((sx.ids.len(), sy.ids.len()), (3, 1));
        let out = root.join("out");
        let (dx, dy) = (
            sx.eval_dir(&out, "test", "-u5"),
            sy.eval_dir(&out, "test", "-u5"),
        );
        assert_ne!(dx, dy);
        // An older directory `test-test-u5` of x's content is kept for x, not for y.
        let legacy = out.join("test-test-u5");
        std::fs::create_dir_all(&legacy).unwrap();
        std::fs::write(
            legacy.join("eval.json"),
            format!("{{\"episodes_fingerprint\": \"{}\"}}", sx.fingerprint),
        )
        .unwrap();
        assert_eq!(sx.eval_dir(&out, "test", "-u5"), legacy);
        assert_eq!(sy.eval_dir(&out, "test", "-u5"), dy);
        // A missing file is refused by name.
        let e = format!(
            "{:#}",
            EpisodeSet::load(&root.join("missing.json"), None).unwrap_err()
        );
        assert!(e.contains("missing.json"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
