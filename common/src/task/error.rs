//! [`TaskError`]: everything that can go wrong with episodes and the environment.

use std::path::PathBuf;

/// Errors of episode files, episode validation, sampling and the environment.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// An episode file could not be read or written.
    #[error("episode file {path}: {action} failed: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// "read", "write" or "rename".
        action: &'static str,
        /// Cause.
        source: std::io::Error,
    },
    /// An episode file is not valid JSON of the expected shape.
    #[error("episode file {source_name}: {message}")]
    Parse {
        /// File name (or a description of the string parsed).
        source_name: String,
        /// What is wrong, with the field path (`episodes[3].start_position`) and line/column.
        message: String,
    },
    /// Two episodes of one file share an `episode_id`.
    #[error(
        "episode file {source_name}: episodes[{second}] has episode_id '{episode_id}', as episodes[{first}] has: episode ids must be unique in a file"
    )]
    DuplicateEpisodeId {
        /// File name.
        source_name: String,
        /// The repeated id.
        episode_id: String,
        /// Position (0-based) of its first episode.
        first: usize,
        /// Position of the second.
        second: usize,
    },
    /// `object_category` is not an mpcat40 name or not an ObjectNav target.
    #[error(
        "episode '{episode_id}': field object_category: '{found}' is not an ObjectNav target (expected one of bed, counter, shower, sink, sofa, table, toilet)"
    )]
    UnknownCategory {
        /// Episode.
        episode_id: String,
        /// Value found.
        found: String,
    },
    /// `scene_id` is not of a generated-house form (`proc_<seed>`, `proc_large_<seed>`).
    #[error(
        "episode '{episode_id}': field scene_id: '{found}' is not a generated house id (expected 'proc_<seed>' or 'proc_large_<seed>')"
    )]
    UnknownScene {
        /// Episode.
        episode_id: String,
        /// Value found.
        found: String,
    },
    /// `scene_id` names another house than the one given.
    #[error(
        "episode '{episode_id}': field scene_id: '{found}' does not match the house '{expected}'"
    )]
    SceneMismatch {
        /// Episode.
        episode_id: String,
        /// Scene id of the house.
        expected: String,
        /// Value found.
        found: String,
    },
    /// The house has no instance of the episode's category.
    #[error("episode '{episode_id}': house {scene_id} has no instance of '{category}'")]
    CategoryAbsent {
        /// Episode.
        episode_id: String,
        /// House.
        scene_id: String,
        /// Category.
        category: String,
    },
    /// A numeric field is out of its domain (not finite, not a unit quaternion …).
    #[error("episode '{episode_id}': field {field}: {message}")]
    BadField {
        /// Episode.
        episode_id: String,
        /// Field path.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The start position is not navigable.
    #[error(
        "episode '{episode_id}': field start_position: ({x:.3}, {z:.3}) is not navigable in house {scene_id}"
    )]
    StartNotNavigable {
        /// Episode.
        episode_id: String,
        /// House.
        scene_id: String,
        /// Start `x`.
        x: f32,
        /// Start `z`.
        z: f32,
    },
    /// No instance of the target category can be reached from the start.
    #[error(
        "episode '{episode_id}': no '{category}' can be reached from the start in house {scene_id}"
    )]
    Unreachable {
        /// Episode.
        episode_id: String,
        /// House.
        scene_id: String,
        /// Category.
        category: String,
    },
    /// The sampler could not produce the requested episodes.
    #[error("episode sampling: {0}")]
    Sampling(String),
    /// The environment was stepped without a running episode.
    #[error("environment: {0}")]
    Env(String),
}
