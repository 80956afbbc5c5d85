//! Training data for scene completion (paper III-A "Training", Fig. 3): pairs of a
//! ground-truth agent-centric map (every view of a random exploration aggregated in the
//! sample's window) and 4 partial inputs (the sample's last [`MapConfig::history`] views with
//! 1–4 of them removed).
//!
//! The on-disk format (shards with a JSON header and an FNV-1a 64 checksum, plus a
//! `manifest.json`) is specified in `docs/dataset-format.md`; this module implements it:
//!
//! - [`generate`](mod@generate): the exploration, the samples, shard encoding and the
//!   resumable, atomic writer behind `actor datagen`;
//! - [`reader`]: [`Dataset::open`] with full verification, random access to [`Sample`]s.
//!
//! Masks are not stored: the loss mask of a sample is `gt != UNKNOWN_CHANNEL` and an input's
//! unobserved cells are `input == UNKNOWN_CHANNEL` (see [`Sample::loss_mask`]).

pub mod generate;
pub mod reader;

pub use generate::{
    DatagenConfig, LabelSource, SegWeights, Segmentation, ShardEvent, encode_shard, shard_samples,
    write_dataset,
};
pub use reader::Dataset;

use crate::labels::UNKNOWN_CHANNEL;
use crate::mapping::MapConfig;
use std::path::PathBuf;

/// Version of the shard and manifest format written by this code.
pub const FORMAT_VERSION: u32 = 1;

/// First 8 bytes of every shard file.
pub const SHARD_MAGIC: [u8; 8] = *b"SSCNVDS\0";

/// Number of partial inputs per sample.
pub const INPUTS_PER_SAMPLE: usize = 4;

/// Name of the manifest file inside a dataset directory.
pub const MANIFEST_NAME: &str = "manifest.json";

/// File name of shard `k` (`shard-00000.bin`).
pub fn shard_file_name(k: usize) -> String {
    format!("shard-{k:05}.bin")
}

/// FNV-1a 64-bit hash (offset basis `0xcbf29ce484222325`, prime `0x100000001b3`).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h = Fnv1a64::new();
    h.update(bytes);
    h.finish()
}

/// Incremental FNV-1a 64-bit hash.
#[derive(Debug, Clone, Copy)]
pub struct Fnv1a64(u64);

impl Default for Fnv1a64 {
    fn default() -> Self {
        Fnv1a64::new()
    }
}

impl Fnv1a64 {
    /// The empty hash (the offset basis).
    pub fn new() -> Fnv1a64 {
        Fnv1a64(0xcbf2_9ce4_8422_2325)
    }

    /// Hash more bytes.
    pub fn update(&mut self, bytes: &[u8]) {
        let mut h = self.0;
        for &b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        self.0 = h;
    }

    /// The hash so far.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// One training sample: map labels, row-major `cells × cells`, one byte per cell (channel
/// 0..40 a category, [`UNKNOWN_CHANNEL`] = 40 unobserved).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sample {
    /// Cells per side.
    pub cells: usize,
    /// Ground truth: every view of the exploration aggregated in the sample's window.
    pub gt: Vec<u8>,
    /// The 4 partial inputs: the sample's recent views with 1–4 removed.
    pub inputs: [Vec<u8>; INPUTS_PER_SAMPLE],
    /// House seed the sample was taken in.
    pub house_seed: u64,
}

impl Sample {
    /// The loss mask: cells observed in the ground truth.
    pub fn loss_mask(&self) -> Vec<bool> {
        self.gt
            .iter()
            .map(|&l| usize::from(l) != UNKNOWN_CHANNEL)
            .collect()
    }

    /// Cells of input `k` left unobserved (`None` for `k ≥ 4`).
    pub fn unobserved(&self, k: usize) -> Option<Vec<bool>> {
        self.inputs.get(k).map(|m| {
            m.iter()
                .map(|&l| usize::from(l) == UNKNOWN_CHANNEL)
                .collect()
        })
    }
}

/// Header of one shard (JSON inside the binary file, see `docs/dataset-format.md`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShardHeader {
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// Shard index.
    pub shard: usize,
    /// Global index of the shard's first sample.
    pub first_sample: usize,
    /// Samples in this shard.
    pub samples: usize,
    /// Cells per map side (H = W).
    pub cells: usize,
    /// Generation configuration (map preset, camera, split, seed, …).
    pub config: DatagenConfig,
    /// House seed of every sample, in order.
    pub house_seeds: Vec<u64>,
}

/// One shard in the manifest.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ShardEntry {
    /// File name inside the dataset directory.
    pub file: String,
    /// Global index of the first sample.
    pub first_sample: usize,
    /// Samples in the shard.
    pub samples: usize,
    /// File size in bytes.
    pub bytes: u64,
    /// FNV-1a 64 of the whole file but its last 8 bytes, as 16 lower-case hex digits.
    pub fnv1a64: String,
}

/// `manifest.json` of a dataset directory.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// Generation configuration.
    pub config: DatagenConfig,
    /// Shards written so far, in index order.
    pub shards: Vec<ShardEntry>,
    /// Samples in all shards listed.
    pub total_samples: usize,
    /// Whether every shard of `config` is listed.
    pub complete: bool,
}

/// Errors reading, verifying or writing a dataset; each names the file concerned.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// An I/O error.
    #[error("{path}: {source}")]
    Io {
        /// File or directory.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A file whose structure or contents are not what was expected.
    #[error("{path}: {what}: expected {expected}, found {found}")]
    Mismatch {
        /// File.
        path: PathBuf,
        /// What was checked (magic, version, checksum, size, preset, …).
        what: &'static str,
        /// Expected value.
        expected: String,
        /// Value found.
        found: String,
    },
    /// A JSON header or manifest that does not parse.
    #[error("{path}: bad JSON: {source}")]
    Json {
        /// File.
        path: PathBuf,
        /// Cause.
        source: serde_json::Error,
    },
    /// A bad generation configuration.
    #[error("bad datagen configuration: {0}")]
    Config(String),
    /// A sample index past the end.
    /// A stored map holds a byte that is no map channel (corrupt shard).
    #[error(
        "{path}: sample {sample} (dataset index {index}), {map}: label {label} at cell {cell} (expected 0..=40)"
    )]
    BadLabel {
        /// The shard file.
        path: std::path::PathBuf,
        /// Sample index within the shard.
        sample: usize,
        /// Sample index within the dataset.
        index: usize,
        /// Which map: `ground truth` or `input k`.
        map: String,
        /// Cell index (row-major).
        cell: usize,
        /// The byte found.
        label: u8,
    },
    #[error("sample {index} out of range (dataset has {len})")]
    OutOfRange {
        /// Index asked for.
        index: usize,
        /// Samples in the dataset.
        len: usize,
    },
}

impl DatasetError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> DatasetError {
        DatasetError::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn mismatch(
        path: impl Into<PathBuf>,
        what: &'static str,
        expected: impl ToString,
        found: impl ToString,
    ) -> DatasetError {
        DatasetError::Mismatch {
            path: path.into(),
            what,
            expected: expected.to_string(),
            found: found.to_string(),
        }
    }
}

/// A map configuration as it is compared between files (`cells`, metres, frames).
pub(crate) fn describe_map(m: &MapConfig) -> String {
    format!(
        "{}x{} cells, {} m, {} m high, {} frames",
        m.cells, m.cells, m.size_m, m.max_height, m.history
    )
}

#[cfg(test)]
mod tests;
