//! Demonstration files: a planner's decisions recorded as transitions in the Q network's own
//! state and action format (`actor demos`), read by the learner into a buffer of their own
//! ([`crate::runfile::DemonstrationsSection`]).
//!
//! A directory holds `manifest.json` (what made it: the run's variant, map cells, γ, `K`,
//! the planner, the seed, episodes per shard — a resumed or reused directory must match) and
//! shards `shard-NNNNN.bin`, each the decisions of a fixed range of episodes:
//!
//! | bytes | contents |
//! |---|---|
//! | 8 | magic `SSCNDEM1` |
//! | 8 | first episode (u64 LE) |
//! | 8 | episodes (u64 LE) |
//! | 8 | records (u64 LE) |
//! | per record | the [`TransitionHeader`]'s documented bytes ([`crate::ipc::wire`], 72), then its state (`payload_len` bytes) |
//! | 8 | FNV-1a 64 of every byte before it (LE) |
//!
//! Shards are written whole to a temporary file and renamed, so a listed shard is complete; a
//! shard whose checksum, length or layout does not hold is refused with its path.

use std::path::{Path, PathBuf};

use crate::dataset::fnv1a64;
use crate::ipc::actor_to_learner::TransitionHeader;
use crate::ipc::wire::{self, WireLayout};

/// Magic of a shard.
pub const SHARD_MAGIC: &[u8; 8] = b"SSCNDEM1";

/// Errors of demonstration files.
#[derive(Debug, thiserror::Error)]
pub enum DemosError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A shard or manifest is not what it must be.
    #[error("{path}: {detail}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
}

/// One recorded transition.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoRecord {
    /// The header as on the wire.
    pub header: TransitionHeader,
    /// The compact state.
    pub state: Vec<u8>,
}

/// The name of shard `index`.
pub fn shard_path(dir: &Path, index: u64) -> PathBuf {
    dir.join(format!("shard-{index:05}.bin"))
}

/// The bytes of a shard of `episodes` episodes from `first_episode`.
pub fn encode_shard(first_episode: u64, episodes: u64, records: &[DemoRecord]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(SHARD_MAGIC);
    out.extend_from_slice(&first_episode.to_le_bytes());
    out.extend_from_slice(&episodes.to_le_bytes());
    out.extend_from_slice(&(records.len() as u64).to_le_bytes());
    for r in records {
        out.extend_from_slice(&wire::encode(&r.header, &r.state));
    }
    let sum = fnv1a64(&out);
    out.extend_from_slice(&sum.to_le_bytes());
    out
}

/// A decoded shard: its first episode, episode count and records.
#[derive(Debug, Clone, PartialEq)]
pub struct Shard {
    /// First episode.
    pub first_episode: u64,
    /// Episodes in it.
    pub episodes: u64,
    /// Its transitions, in order.
    pub records: Vec<DemoRecord>,
}

/// Decode shard bytes (`path` names it in errors).
pub fn decode_shard(bytes: &[u8], path: &Path) -> Result<Shard, DemosError> {
    let bad = |detail: String| DemosError::Corrupt {
        path: path.to_path_buf(),
        detail,
    };
    if bytes.len() < 40 || &bytes[..8] != SHARD_MAGIC {
        return Err(bad(format!(
            "not a demonstration shard (expected magic {:?} and at least 40 bytes, found {} bytes)",
            String::from_utf8_lossy(SHARD_MAGIC),
            bytes.len()
        )));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 8);
    let want = u64::from_le_bytes(tail.try_into().unwrap_or_default());
    let got = fnv1a64(body);
    if want != got {
        return Err(bad(format!(
            "checksum {got:016x}, the shard says {want:016x} (truncated or damaged)"
        )));
    }
    let u = |at: usize| u64::from_le_bytes(body[at..at + 8].try_into().unwrap_or_default());
    let (first_episode, episodes, n) = (u(8), u(16), u(24));
    let mut at = 32;
    let mut records = Vec::with_capacity(n.min(1 << 20) as usize);
    for k in 0..n {
        let (h, rest) = wire::decode::<TransitionHeader>(&body[at..])
            .map_err(|e| bad(format!("record {k}: {e}")))?;
        let len = h.payload_len as usize;
        if rest.len() < len {
            return Err(bad(format!(
                "record {k}: state of {len} bytes, {} left",
                rest.len()
            )));
        }
        records.push(DemoRecord {
            header: h,
            state: rest[..len].to_vec(),
        });
        at += TransitionHeader::LEN + len;
    }
    if at != body.len() {
        return Err(bad(format!(
            "{} bytes after the {n} records",
            body.len() - at
        )));
    }
    Ok(Shard {
        first_episode,
        episodes,
        records,
    })
}

/// Read and decode one shard file.
pub fn read_shard(path: &Path) -> Result<Shard, DemosError> {
    let bytes = std::fs::read(path).map_err(|source| DemosError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    decode_shard(&bytes, path)
}

/// The shard files of a directory, in order.
pub fn list_shards(dir: &Path) -> Result<Vec<PathBuf>, DemosError> {
    let rd = std::fs::read_dir(dir).map_err(|source| DemosError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut out: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("shard-") && n.ends_with(".bin"))
        })
        .collect();
    out.sort();
    Ok(out)
}

/// Check that the demonstrations in `dir` were recorded for run file `rf` (read at `path`):
/// its `manifest.json` must name the run's variant, map cells, γ, `K`, waypoint goals, camera,
/// step limit, training houses and semantics. A mismatch is refused naming the field, the
/// run file's value and the directory's (transitions of another executor or discount would
/// teach the Q network the wrong values in silence).
pub fn check_manifest(dir: &Path, rf: &crate::runfile::RunFile) -> Result<(), DemosError> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path).map_err(|source| DemosError::Io {
        path: path.clone(),
        source,
    })?;
    let m: serde_json::Value = serde_json::from_str(&text).map_err(|e| DemosError::Corrupt {
        path: path.clone(),
        detail: format!("not JSON: {e}"),
    })?;
    let goal = serde_json::to_value(rf.actors.waypoint_goal).unwrap_or_default();
    let expected: [(&str, serde_json::Value, Option<serde_json::Value>); 10] = [
        ("variant", rf.run.variant.paper_name().into(), None),
        ("cells", rf.map_cells().into(), None),
        ("gamma", rf.learner.gamma.into(), None),
        ("waypoint_steps", rf.waypoint_steps().into(), None),
        // Directories recorded before the key existed walked free-cell goals.
        ("waypoint_goal", goal, Some("free".into())),
        (
            "camera",
            serde_json::json!([rf.actors.camera_width, rf.actors.camera_height]),
            None,
        ),
        ("max_steps", rf.actors.max_episode_steps.into(), None),
        ("houses", rf.houses.train.clone().into(), None),
        ("house_size", rf.houses.size.to_string().into(), None),
        (
            "segmentation",
            format!("{:?}", rf.run.segmentation).into(),
            None,
        ),
    ];
    for (key, want, absent) in expected {
        let found = match (m.get(key), absent) {
            (Some(v), _) => v.clone(),
            (None, Some(d)) => d,
            (None, None) => serde_json::Value::Null,
        };
        let same = match (found.as_f64(), want.as_f64()) {
            (Some(a), Some(b)) => a == b,
            _ => found == want,
        };
        if !same {
            return Err(DemosError::Corrupt {
                path,
                detail: format!(
                    "{key} is {found} but the run file has {want}: these demonstrations were recorded for another setting (record them with `actor demos --run-file` of this run)"
                ),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_manifest_of_another_setting_is_refused_naming_the_field() {
        let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let fr =
            crate::runfile::RunFile::load(&configs.join("frontier-waypoint/sscnav-dqfd-s1.toml"))
                .unwrap();
        let free =
            crate::runfile::RunFile::load(&configs.join("waypoint/sscnav-dqfd-s1.toml")).unwrap();
        let dir =
            std::env::temp_dir().join(format!("sscnav-demos-manifest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let manifest = serde_json::json!({
            "format": "sscnav-demos-v1", "variant": "SSCNav", "cells": 64, "gamma": 0.99,
            "waypoint_steps": 20, "waypoint_goal": "frontier", "camera": [160, 120],
            "max_steps": 500, "houses": "0..10000", "house_size": "default", "run_seed": 7,
            "planner": "frontier-confidence", "shard_episodes": 25, "segmentation": "Gt",
            "completion": ""
        });
        let write = |m: &serde_json::Value| {
            std::fs::write(dir.join("manifest.json"), m.to_string()).unwrap();
        };
        let refusal = |rf: &crate::runfile::RunFile| {
            check_manifest(&dir, rf)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        write(&manifest);
        check_manifest(&dir, &fr).unwrap();
        // Another run seed is fine (seeds of one row may share demonstrations); another K,
        // γ or executor is not.
        let e = refusal(&free);
        assert!(
            e.contains("waypoint_steps is 20") && e.contains("10"),
            "{e}"
        );
        let mut m = manifest.clone();
        m["gamma"] = 0.9.into();
        write(&m);
        assert!(refusal(&fr).contains("gamma is 0.9"), "{}", refusal(&fr));
        // A directory from before the key: free-cell goals.
        let mut m = manifest.clone();
        m.as_object_mut().unwrap().remove("waypoint_goal");
        write(&m);
        let e = refusal(&fr);
        assert!(
            e.contains("waypoint_goal is \"free\"") && e.contains("\"frontier\""),
            "{e}"
        );
        std::fs::remove_file(dir.join("manifest.json")).unwrap();
        assert!(refusal(&fr).contains("manifest.json"), "{}", refusal(&fr));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn record(seq: u64, len: usize) -> DemoRecord {
        DemoRecord {
            header: TransitionHeader {
                layout_version: crate::ipc::actor_to_learner::TRANSITION_LAYOUT_VERSION,
                actor_id: 7,
                seq,
                action: 3,
                reward: 0.5,
                env_steps: 4,
                payload_len: len as u32,
                ..Default::default()
            },
            state: (0..len)
                .map(|i| (i as u8).wrapping_add(seq as u8))
                .collect(),
        }
    }

    #[test]
    fn a_shard_round_trips_and_any_damage_is_refused() {
        let recs = vec![record(0, 5), record(1, 5), record(2, 5)];
        let bytes = encode_shard(10, 2, &recs);
        let p = Path::new("s.bin");
        let s = decode_shard(&bytes, p).unwrap();
        assert_eq!((s.first_episode, s.episodes), (10, 2));
        assert_eq!(s.records, recs);
        for cut in [0, 8, 39, bytes.len() - 1] {
            assert!(decode_shard(&bytes[..cut], p).is_err(), "cut at {cut}");
        }
        for i in [0, 9, 40, bytes.len() - 9] {
            let mut b = bytes.clone();
            b[i] ^= 1;
            let e = decode_shard(&b, p).unwrap_err().to_string();
            assert!(e.contains("s.bin"), "{e}");
        }
    }
}
