//! Reading a dataset directory: [`Dataset::open`] verifies the manifest and every shard,
//! then [`Dataset::get`] reads single samples from the shard files.

use super::generate::{read_manifest, verify_shard};
use super::{
    DatagenConfig, DatasetError, INPUTS_PER_SAMPLE, MANIFEST_NAME, Manifest, Sample, describe_map,
    shard_file_name,
};
use crate::mapping::MapConfig;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// One verified shard, open for reading.
#[derive(Debug)]
struct OpenShard {
    path: PathBuf,
    file: File,
    data_offset: u64,
    first_sample: usize,
    house_seeds: Vec<u64>,
}

/// A verified, complete dataset directory.
#[derive(Debug)]
pub struct Dataset {
    dir: PathBuf,
    manifest: Manifest,
    shards: Vec<OpenShard>,
}

impl Dataset {
    /// Open and verify `dir`: the manifest (format version, complete), and every shard it
    /// lists (magic, version, FNV-1a 64 checksum, size, header = the manifest's config,
    /// sample ranges, the manifest's checksum). Errors name the file and what was expected
    /// vs found.
    pub fn open(dir: &Path) -> Result<Dataset, DatasetError> {
        let mpath = dir.join(MANIFEST_NAME);
        let manifest = read_manifest(&mpath)?;
        let cfg = &manifest.config;
        if !manifest.complete || manifest.shards.len() != cfg.shards() {
            return Err(DatasetError::mismatch(
                &mpath,
                "shards listed (generation unfinished? rerun `actor datagen`)",
                cfg.shards(),
                manifest.shards.len(),
            ));
        }
        let mut shards = Vec::with_capacity(manifest.shards.len());
        for (k, entry) in manifest.shards.iter().enumerate() {
            if entry.file != shard_file_name(k) {
                return Err(DatasetError::mismatch(
                    &mpath,
                    "shard file name",
                    shard_file_name(k),
                    &entry.file,
                ));
            }
            let path = dir.join(&entry.file);
            let bytes = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
            // The size first: a checksum read from a cut-off tail says nothing.
            if bytes.len() as u64 != entry.bytes {
                return Err(DatasetError::mismatch(
                    &path,
                    "file size listed in the manifest (truncated or overwritten?)",
                    format!("{} bytes", entry.bytes),
                    format!("{} bytes", bytes.len()),
                ));
            }
            let v = verify_shard(&path, &bytes, cfg, k)?;
            let sum = format!("{:016x}", v.checksum);
            if sum != entry.fnv1a64 || bytes.len() as u64 != entry.bytes {
                return Err(DatasetError::mismatch(
                    &path,
                    "checksum / size listed in the manifest",
                    format!("{} / {}", entry.fnv1a64, entry.bytes),
                    format!("{sum} / {}", bytes.len()),
                ));
            }
            let file = File::open(&path).map_err(|e| DatasetError::io(&path, e))?;
            shards.push(OpenShard {
                path,
                file,
                data_offset: v.data_offset as u64,
                first_sample: v.header.first_sample,
                house_seeds: v.header.house_seeds,
            });
        }
        Ok(Dataset {
            dir: dir.to_path_buf(),
            manifest,
            shards,
        })
    }

    /// [`open`](Self::open), refusing a dataset made with another map configuration.
    pub fn open_expecting(dir: &Path, map: &MapConfig) -> Result<Dataset, DatasetError> {
        let d = Dataset::open(dir)?;
        if d.manifest.config.map != *map {
            return Err(DatasetError::mismatch(
                dir.join(MANIFEST_NAME),
                "map preset",
                describe_map(map),
                format!(
                    "{} ({})",
                    d.manifest.config.preset,
                    describe_map(&d.manifest.config.map)
                ),
            ));
        }
        Ok(d)
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The generation configuration.
    pub fn config(&self) -> &DatagenConfig {
        &self.manifest.config
    }

    /// Cells per map side.
    pub fn cells(&self) -> usize {
        self.manifest.config.map.cells
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.manifest.total_samples
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Sample `i` (read from its shard file).
    pub fn get(&self, i: usize) -> Result<Sample, DatasetError> {
        let len = self.len();
        let k = i / self.manifest.config.shard_size.max(1);
        let Some(shard) = self.shards.get(k).filter(|_| i < len) else {
            return Err(DatasetError::OutOfRange { index: i, len });
        };
        let j = i - shard.first_sample;
        let n2 = self.cells() * self.cells();
        let mut buf = vec![0u8; n2 * (1 + INPUTS_PER_SAMPLE)];
        let off = shard.data_offset + (j * buf.len()) as u64;
        shard
            .file
            .read_exact_at(&mut buf, off)
            .map_err(|e| DatasetError::io(&shard.path, e))?;
        for (m, map) in buf.chunks_exact(n2).enumerate() {
            if let Some((cell, &label)) = map
                .iter()
                .enumerate()
                .find(|(_, v)| usize::from(**v) > crate::labels::UNKNOWN_CHANNEL)
            {
                return Err(DatasetError::BadLabel {
                    path: shard.path.clone(),
                    sample: j,
                    index: i,
                    map: if m == 0 {
                        "ground truth".into()
                    } else {
                        format!("input {}", m - 1)
                    },
                    cell,
                    label,
                });
            }
        }
        let mut parts = buf.chunks_exact(n2).map(<[u8]>::to_vec);
        let gt = parts.next().unwrap_or_default();
        let inputs = std::array::from_fn(|_| parts.next().unwrap_or_default());
        Ok(Sample {
            cells: self.cells(),
            gt,
            inputs,
            house_seed: shard.house_seeds.get(j).copied().unwrap_or_default(),
        })
    }
}
