//! ObjectNav episodes in the shape of Habitat / SSCNav episode JSON (`data/val.json`):
//!
//! ```json
//! {"episodes": [{"episode_id": "0", "scene_id": "proc_20000",
//!   "start_position": [1.2, 0.0, 3.4], "start_rotation": [0.0, 0.38, 0.0, 0.92],
//!   "object_category": "bed",
//!   "info": {"geodesic_distance": 6.1, "euclidean_distance": 4.2, "closest_goal_object_id": 17}}]}
//! ```
//!
//! Loading errors name the file, the field path and the line/column; [`validate_episode`]
//! checks an episode against its house.

use super::error::TaskError;
use crate::geom::{Pose, quaternion_to_heading};
use crate::labels::Category;
use crate::nav::NavGrid;
use crate::scene::{House, HouseId, seed_from_scene_id};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Extra information of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeInfo {
    /// Best path length: geodesic distance (m) from the start to the success region of the
    /// closest target instance — what a shortest-path follower walks.
    pub geodesic_distance: f32,
    /// Euclidean distance (m, floor plane) from the start to the centre of that instance.
    pub euclidean_distance: f32,
    /// Instance id of that instance.
    pub closest_goal_object_id: u32,
}

/// One episode: a house, a start pose and a target category.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Episode id, unique in its file.
    pub episode_id: String,
    /// House (`"proc_<seed>"`).
    pub scene_id: String,
    /// Start position `[x, y, z]` (m, `y` = floor height).
    pub start_position: [f32; 3],
    /// Start rotation, Habitat quaternion `[x, y, z, w]` about `+y`
    /// ([`crate::geom::heading_to_quaternion`]).
    pub start_rotation: [f32; 4],
    /// Target category, an mpcat40 name (one of the 7 targets).
    pub object_category: String,
    /// Best path length and closest goal.
    pub info: EpisodeInfo,
}

impl Episode {
    /// Start pose (position and heading of the rotation).
    pub fn start_pose(&self) -> Pose {
        Pose {
            position: self.start_position,
            heading: quaternion_to_heading(self.start_rotation),
        }
    }

    /// House seed of a default-size scene id (`proc_<seed>`), `None` for any other id
    /// (a large house's id included: use [`Episode::house_id`]).
    pub fn house_seed(&self) -> Option<u64> {
        seed_from_scene_id(&self.scene_id)
    }

    /// The generated house of the scene id (either size), `None` if it is not one.
    pub fn house_id(&self) -> Option<HouseId> {
        HouseId::from_scene_id(&self.scene_id)
    }

    /// Target category, checked to be one of the 7 targets.
    pub fn category(&self) -> Result<Category, TaskError> {
        match self.object_category.parse::<Category>() {
            Ok(c) if c.is_target() => Ok(c),
            _ => Err(TaskError::UnknownCategory {
                episode_id: self.episode_id.clone(),
                found: self.object_category.clone(),
            }),
        }
    }
}

/// A file of episodes.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EpisodeFile {
    /// The episodes.
    pub episodes: Vec<Episode>,
}

fn check<T: DeserializeOwned>(v: &serde_json::Value, key: &str, path: &str) -> Result<(), String> {
    match v.get(key) {
        None => Err(format!("{path}.{key}: missing field")),
        Some(x) => T::deserialize(x)
            .map(|_| ())
            .map_err(|e| format!("{path}.{key}: {e}")),
    }
}

/// Find the first field that does not deserialize (for an error message naming it).
fn locate_error(v: &serde_json::Value) -> Option<String> {
    let Some(eps) = v.get("episodes") else {
        return Some("episodes: missing field (expected {\"episodes\": [...]})".into());
    };
    let Some(arr) = eps.as_array() else {
        return Some("episodes: expected an array".into());
    };
    for (i, e) in arr.iter().enumerate() {
        let p = format!("episodes[{i}]");
        if !e.is_object() {
            return Some(format!("{p}: expected an object"));
        }
        let r = check::<String>(e, "episode_id", &p)
            .and_then(|_| check::<String>(e, "scene_id", &p))
            .and_then(|_| check::<[f32; 3]>(e, "start_position", &p))
            .and_then(|_| check::<[f32; 4]>(e, "start_rotation", &p))
            .and_then(|_| check::<String>(e, "object_category", &p))
            .and_then(|_| match e.get("info") {
                None => Err(format!("{p}.info: missing field")),
                Some(info) => {
                    let q = format!("{p}.info");
                    check::<f32>(info, "geodesic_distance", &q)
                        .and_then(|_| check::<f32>(info, "euclidean_distance", &q))
                        .and_then(|_| check::<u32>(info, "closest_goal_object_id", &q))
                }
            });
        if let Err(m) = r {
            return Some(m);
        }
    }
    None
}

impl EpisodeFile {
    /// Parse episode JSON; `source_name` names the input in errors (a path, `"<stdin>"`).
    pub fn from_json_str(s: &str, source_name: &str) -> Result<EpisodeFile, TaskError> {
        let parse_err = |message: String| TaskError::Parse {
            source_name: source_name.to_string(),
            message,
        };
        match serde_json::from_str::<EpisodeFile>(s) {
            Ok(f) => {
                f.check_unique_ids(source_name)?;
                Ok(f)
            }
            Err(e) => {
                let at = format!("line {} column {}", e.line(), e.column());
                let message = match serde_json::from_str::<serde_json::Value>(s) {
                    Err(syntax) => format!("malformed JSON: {syntax}"),
                    Ok(v) => match locate_error(&v) {
                        Some(m) => format!("{m} (near {at})"),
                        None => e.to_string(),
                    },
                };
                Err(parse_err(message))
            }
        }
    }

    /// Refuse a file in which two episodes share an `episode_id` (results are keyed by it:
    /// one of the two would be dropped and the other counted twice), naming both positions.
    pub fn check_unique_ids(&self, source_name: &str) -> Result<(), TaskError> {
        let mut first: std::collections::HashMap<&str, usize> = std::collections::HashMap::new();
        for (i, ep) in self.episodes.iter().enumerate() {
            if let Some(&j) = first.get(ep.episode_id.as_str()) {
                return Err(TaskError::DuplicateEpisodeId {
                    source_name: source_name.to_string(),
                    episode_id: ep.episode_id.clone(),
                    first: j,
                    second: i,
                });
            }
            first.insert(ep.episode_id.as_str(), i);
        }
        Ok(())
    }

    /// Load an episode file (episode ids unique, see [`EpisodeFile::check_unique_ids`]).
    pub fn load(path: &Path) -> Result<EpisodeFile, TaskError> {
        let s = std::fs::read_to_string(path).map_err(|source| TaskError::Io {
            path: path.to_path_buf(),
            action: "read",
            source,
        })?;
        Self::from_json_str(&s, &path.display().to_string())
    }

    /// JSON text of the file (pretty-printed, one field per line).
    pub fn to_json_string(&self) -> String {
        // Serialising plain structs of strings and finite floats cannot fail; non-finite floats
        // become `null`, which loading then refuses.
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }

    /// Write the file atomically (temporary file in the same folder, then rename).
    pub fn save(&self, path: &Path) -> Result<(), TaskError> {
        let io = |action: &'static str| {
            move |source| TaskError::Io {
                path: path.to_path_buf(),
                action,
                source,
            }
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io("create folder"))?;
        }
        let tmp = path.with_extension("json.tmp");
        // The temporary file never outlives a failed write or rename (a full disk, a
        // directory where the file should go).
        let done = std::fs::write(&tmp, self.to_json_string() + "\n")
            .map_err(io("write"))
            .and_then(|()| std::fs::rename(&tmp, path).map_err(io("rename")));
        if done.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        done
    }
}

/// Height of every generated house's floor (the `y` of a standing agent), metres.
pub const FLOOR_Y: f32 = 0.0;
/// How far `start_position`'s `y` may lie from [`FLOOR_Y`], metres.
pub const FLOOR_TOLERANCE: f32 = 0.05;
/// How far an episode's `info.geodesic_distance` may lie from the shortest path the
/// environment computes itself: [`GEODESIC_TOLERANCE_M`] plus this share of it.
pub const GEODESIC_TOLERANCE_REL: f32 = 0.01;
/// Absolute part of the geodesic-distance tolerance, metres.
pub const GEODESIC_TOLERANCE_M: f32 = 0.05;

/// Check an episode against its house and navigability grid; returns the target category and
/// the start pose.
///
/// Refuses an unknown or non-target category, a scene id that is not `proc_<seed>` or names
/// another house, a category the house lacks, non-finite numbers, a rotation that is not a
/// unit quaternion about `+y`, a start off the floor ([`FLOOR_Y`]) and a non-navigable start. Whether a target instance can be
/// reached from the start needs a distance field: the environment's `reset` checks that.
pub fn validate_episode(
    ep: &Episode,
    house: &House,
    grid: &NavGrid,
) -> Result<(Category, Pose), TaskError> {
    let id = || ep.episode_id.clone();
    let category = ep.category()?;
    if HouseId::from_scene_id(&ep.scene_id).is_none() {
        return Err(TaskError::UnknownScene {
            episode_id: id(),
            found: ep.scene_id.clone(),
        });
    }
    if ep.scene_id != house.scene_id {
        return Err(TaskError::SceneMismatch {
            episode_id: id(),
            expected: house.scene_id.clone(),
            found: ep.scene_id.clone(),
        });
    }
    if house.instances_of(category).next().is_none() {
        return Err(TaskError::CategoryAbsent {
            episode_id: id(),
            scene_id: house.scene_id.clone(),
            category: category.to_string(),
        });
    }
    if !ep.start_position.iter().all(|v| v.is_finite()) {
        return Err(TaskError::BadField {
            episode_id: id(),
            field: "start_position",
            message: format!("{:?} is not finite", ep.start_position),
        });
    }
    let q = ep.start_rotation;
    let norm = q.iter().map(|v| v * v).sum::<f32>().sqrt();
    if !q.iter().all(|v| v.is_finite())
        || (norm - 1.0).abs() > 1e-3
        || q[0].abs() > 1e-3
        || q[2].abs() > 1e-3
    {
        return Err(TaskError::BadField {
            episode_id: id(),
            field: "start_rotation",
            message: format!("{q:?} is not a unit quaternion [x, y, z, w] about +y"),
        });
    }
    for (field, v) in [
        ("info.geodesic_distance", ep.info.geodesic_distance),
        ("info.euclidean_distance", ep.info.euclidean_distance),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(TaskError::BadField {
                episode_id: id(),
                field,
                message: format!("{v} is not a finite non-negative distance"),
            });
        }
    }
    let [x, y, z] = ep.start_position;
    if (y - FLOOR_Y).abs() > FLOOR_TOLERANCE {
        return Err(TaskError::BadField {
            episode_id: id(),
            field: "start_position",
            message: format!(
                "y = {y} is not the floor height of house {} (expected {FLOOR_Y} ± {FLOOR_TOLERANCE} m: \
                 the agent stands on the floor)",
                house.scene_id
            ),
        });
    }
    if !grid.is_navigable_xz(x, z) {
        return Err(TaskError::StartNotNavigable {
            episode_id: id(),
            scene_id: house.scene_id.clone(),
            x,
            z,
        });
    }
    Ok((category, ep.start_pose()))
}
