//! Generation of completion training data: random exploration of training houses, samples
//! along the trajectory, shard encoding and the resumable writer.
//!
//! Shard `k` is a pure function of the [`DatagenConfig`] and `k` (its random stream is seeded
//! from `(seed, k)`), so regenerating a missing shard gives identical bytes.

use super::{
    DatasetError, FORMAT_VERSION, Fnv1a64, INPUTS_PER_SAMPLE, MANIFEST_NAME, Manifest, SHARD_MAGIC,
    ShardEntry, ShardHeader, describe_map, shard_file_name,
};
use crate::geom::Pose;
use crate::labels::Category;
use crate::mapping::{MapConfig, PixelLabels, PointCloud, Projector, TopDownMap, ego::aggregate};
use crate::nav::{AGENT_RADIUS, NavGrid, STEP_SIZE, move_forward};
use crate::render::{Camera, Frame, Rasterizer};
use crate::scene::{House, HouseId, HouseSize};
pub use crate::segmentation::SegWeights;
pub use crate::segmentation::Segmentation;
use crate::segmentation::WeightsMismatch;
use crate::task::Split;
use crate::task::sampling::in_valid_room;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Per-pixel labels of rendered frames (the ground truth of a dataset; an `estimated`
/// dataset's inputs are labelled by the network, [`SegWeights::load`]).
pub trait LabelSource {
    /// Labels of one frame.
    fn labels<'a>(&'a mut self, frame: &'a Frame) -> PixelLabels<'a>;
}

/// Ground-truth labels: instance ids through the house's instance → category table.
#[derive(Debug, Clone)]
pub struct GtLabels {
    table: Vec<Option<Category>>,
}

impl GtLabels {
    /// Labels of a house.
    pub fn new(house: &House) -> GtLabels {
        GtLabels {
            table: house.instance_categories(),
        }
    }
}

impl LabelSource for GtLabels {
    fn labels<'a>(&'a mut self, frame: &'a Frame) -> PixelLabels<'a> {
        PixelLabels::Instances {
            ids: &frame.instance,
            table: &self.table,
        }
    }
}

/// Everything a dataset depends on (stored in every shard header and in the manifest).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DatagenConfig {
    /// Preset name the map came from (`default` or `paper`).
    pub preset: String,
    /// Map configuration.
    pub map: MapConfig,
    /// Camera width in pixels.
    pub camera_width: usize,
    /// Camera height in pixels.
    pub camera_height: usize,
    /// Split whose houses are explored (`train`, `val`, `test`).
    pub split: String,
    /// Size preset of the houses (absent in manifests of default-size houses).
    #[serde(default, skip_serializing_if = "HouseSize::is_default")]
    pub house_size: HouseSize,
    /// Seed of every random choice.
    pub seed: u64,
    /// Total samples.
    pub samples: usize,
    /// Samples per shard (the last shard may hold fewer).
    pub shard_size: usize,
    /// Forward moves of one exploration episode (views = moves + 1).
    pub steps_per_episode: usize,
    /// Samples taken along one episode's trajectory.
    pub samples_per_episode: usize,
    /// Label source of the input maps (the completion's ground truth always has true labels).
    pub segmentation: Segmentation,
    /// `estimated`: the segmentation network that labels the input maps (absent for `gt`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segmentation_weights: Option<SegWeights>,
}

impl DatagenConfig {
    /// The default generation set-up for a map preset (`default` → 64², `paper` → 128²),
    /// 160 × 120 camera, train split, seed 0.
    pub fn new(preset: &str, samples: usize, shard_size: usize) -> Result<Self, DatasetError> {
        let map = match preset {
            "default" => MapConfig::default_preset(),
            "paper" => MapConfig::paper(),
            other => {
                return Err(DatasetError::Config(format!(
                    "preset '{other}' (expected default or paper)"
                )));
            }
        };
        Ok(DatagenConfig {
            preset: preset.to_string(),
            map,
            camera_width: 160,
            camera_height: 120,
            split: Split::Train.name().to_string(),
            house_size: HouseSize::Default,
            seed: 0,
            samples,
            shard_size,
            steps_per_episode: 40,
            samples_per_episode: 8,
            segmentation: Segmentation::Gt,
            segmentation_weights: None,
        })
    }

    /// Check every field.
    pub fn validate(&self) -> Result<(), DatasetError> {
        let bad = |m: String| Err(DatasetError::Config(m));
        self.map
            .validate()
            .map_err(|e| DatasetError::Config(e.to_string()))?;
        if self.map.history < 2 {
            return bad(format!(
                "map history {} (need ≥ 2 views to remove 1 and keep 1)",
                self.map.history
            ));
        }
        if self.camera_width == 0 || self.camera_height == 0 {
            return bad("camera size must be positive".into());
        }
        if self.split.parse::<Split>().is_err() {
            return bad(format!(
                "split '{}' (expected train, val or test)",
                self.split
            ));
        }
        if self.samples == 0 || self.shard_size == 0 {
            return bad("samples and shard size must be positive".into());
        }
        if self.steps_per_episode + 1 < self.map.history {
            return bad(format!(
                "{} steps per episode give fewer views than the map history {}",
                self.steps_per_episode, self.map.history
            ));
        }
        let weights = self.segmentation_weights.as_ref().map(|w| w.path.as_path());
        match self.segmentation.check_weights(weights) {
            Err(WeightsMismatch::Missing) => {
                return bad("segmentation 'estimated' needs the network's weights".into());
            }
            Err(WeightsMismatch::Unused(w)) => {
                return bad(format!(
                    "segmentation 'gt' with segmentation weights {} (only 'estimated' uses them)",
                    w.display()
                ));
            }
            Ok(()) => {}
        }
        if self.samples_per_episode == 0
            || self.samples_per_episode > self.steps_per_episode + 2 - self.map.history
        {
            return bad(format!(
                "samples per episode {} (expected 1..={})",
                self.samples_per_episode,
                self.steps_per_episode + 2 - self.map.history
            ));
        }
        Ok(())
    }

    /// Number of shards.
    pub fn shards(&self) -> usize {
        self.samples.div_ceil(self.shard_size)
    }

    /// `(first sample, samples)` of shard `k`.
    pub fn shard_range(&self, k: usize) -> (usize, usize) {
        let first = k * self.shard_size;
        (
            first,
            self.shard_size.min(self.samples.saturating_sub(first)),
        )
    }

    fn split(&self) -> Split {
        self.split.parse().unwrap_or(Split::Train)
    }
}

/// Random stream of shard `k`.
fn shard_rng(seed: u64, k: usize) -> ChaCha8Rng {
    let mix = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (k as u64)
            .wrapping_add(1)
            .wrapping_mul(0xd1b5_4a32_d192_ed03);
    ChaCha8Rng::seed_from_u64(mix)
}

/// A random start: a navigable cell in a valid start room (any navigable cell if none is).
fn random_start(house: &House, grid: &NavGrid, rng: &mut ChaCha8Rng) -> Option<Pose> {
    let cells = grid.navigable_cells();
    let valid: Vec<usize> = cells
        .iter()
        .copied()
        .filter(|&c| in_valid_room(house, grid, c))
        .collect();
    let pool = if valid.is_empty() { &cells } else { &valid };
    let &cell = pool.get(rng.random_range(0..pool.len().max(1)))?;
    let p = grid.center_of(cell);
    Some(Pose {
        position: [p.x, 0.0, p.y],
        heading: rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
    })
}

/// Random exploration: forward moves of [`STEP_SIZE`]; a new random heading with probability
/// 0.3 per step and after every collision (collisions slide, see [`move_forward`]).
fn random_walk(grid: &NavGrid, start: Pose, steps: usize, rng: &mut ChaCha8Rng) -> Vec<Pose> {
    let mut poses = Vec::with_capacity(steps + 1);
    poses.push(start);
    let mut pose = start;
    let pi = std::f32::consts::PI;
    for _ in 0..steps {
        if rng.random_bool(0.3) {
            pose.heading = rng.random_range(-pi..pi);
        }
        let out = move_forward(grid, &pose, STEP_SIZE);
        pose = out.pose;
        if out.collided || out.moved < 0.5 * STEP_SIZE {
            pose.heading = rng.random_range(-pi..pi);
        }
        poses.push(pose);
    }
    poses
}

/// The samples of shard `k` (house seed, gt, 4 inputs), as [`encode_shard`] stores them.
pub fn shard_samples(cfg: &DatagenConfig, k: usize) -> Result<Vec<super::Sample>, DatasetError> {
    cfg.validate()?;
    let (_, count) = cfg.shard_range(k);
    let mut rng = shard_rng(cfg.seed, k);
    let seeds = cfg.split().seeds_for(cfg.house_size);
    let camera = Camera::habitat(cfg.camera_width, cfg.camera_height);
    let projector = Projector::new(&camera);
    let mut frame = Frame::new(&camera);
    let h = cfg.map.history;
    let mut out = Vec::with_capacity(count);
    let mut map = TopDownMap::unknown(cfg.map.cells);
    let net = match &cfg.segmentation_weights {
        Some(w) if cfg.segmentation == Segmentation::Estimated => Some(
            w.load(&camera)
                .map_err(|e| DatasetError::Config(e.to_string()))?,
        ),
        _ => None,
    };
    while out.len() < count {
        let house_seed = rng.random_range(seeds.clone());
        let house = HouseId::new(cfg.house_size, house_seed).generate();
        let grid = NavGrid::build(&house, AGENT_RADIUS);
        let Some(start) = random_start(&house, &grid, &mut rng) else {
            tracing::warn!(house_seed, "house without navigable cells, skipped");
            continue;
        };
        let poses = random_walk(&grid, start, cfg.steps_per_episode, &mut rng);
        let raster = Rasterizer::new(&house);
        let mut truth = GtLabels::new(&house);
        let mut clouds = Vec::with_capacity(poses.len());
        let mut estimated_clouds = Vec::with_capacity(poses.len());
        for pose in &poses {
            raster.render(&camera, pose, &mut frame, net.is_some());
            let project = |labels: PixelLabels<'_>| -> Result<PointCloud, DatasetError> {
                let mut cloud = PointCloud::new();
                projector
                    .project(pose, &frame.depth, labels, &cfg.map, &mut cloud)
                    .map_err(|e| DatasetError::Config(e.to_string()))?;
                Ok(cloud)
            };
            clouds.push(project(truth.labels(&frame))?);
            if let Some(net) = &net {
                let ch = net
                    .channels(&frame)
                    .map_err(|e| DatasetError::Config(e.to_string()))?;
                estimated_clouds.push(project(PixelLabels::Channels(&ch))?);
            }
        }
        // Input maps from the estimated labels when there are some, the truth from true ones.
        let inputs_from = if net.is_some() {
            &estimated_clouds
        } else {
            &clouds
        };
        // Sample times: distinct, each with a full history of recent views.
        let mut times: Vec<usize> = (h - 1..poses.len()).collect();
        times.shuffle(&mut rng);
        times.truncate(cfg.samples_per_episode.min(count - out.len()));
        times.sort_unstable();
        for t in times {
            aggregate(clouds.iter(), &poses[t], &cfg.map, &mut map);
            let gt = map.labels.clone();
            let inputs = std::array::from_fn(|_| {
                let mut recent: Vec<usize> = (t + 1 - h..=t).collect();
                let remove = rng.random_range(1..=(h - 1).min(4));
                recent.shuffle(&mut rng);
                recent.truncate(h - remove);
                recent.sort_unstable();
                aggregate(
                    recent.iter().map(|&i| &inputs_from[i]),
                    &poses[t],
                    &cfg.map,
                    &mut map,
                );
                map.labels.clone()
            });
            out.push(super::Sample {
                cells: cfg.map.cells,
                gt,
                inputs,
                house_seed,
            });
        }
    }
    Ok(out)
}

/// The bytes of shard `k` (layout in `docs/dataset-format.md`).
pub fn encode_shard(cfg: &DatagenConfig, k: usize) -> Result<Vec<u8>, DatasetError> {
    let samples = shard_samples(cfg, k)?;
    let (first, count) = cfg.shard_range(k);
    let header = ShardHeader {
        format_version: FORMAT_VERSION,
        shard: k,
        first_sample: first,
        samples: count,
        cells: cfg.map.cells,
        config: cfg.clone(),
        house_seeds: samples.iter().map(|s| s.house_seed).collect(),
    };
    let json = serde_json::to_vec(&header).map_err(|e| DatasetError::Config(e.to_string()))?;
    let n2 = cfg.map.cells * cfg.map.cells;
    let mut bytes = Vec::with_capacity(16 + json.len() + count * n2 * 5 + 8);
    bytes.extend_from_slice(&SHARD_MAGIC);
    bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    bytes.extend_from_slice(&(json.len() as u32).to_le_bytes());
    bytes.extend_from_slice(&json);
    for s in &samples {
        bytes.extend_from_slice(&s.gt);
        for m in &s.inputs {
            bytes.extend_from_slice(m);
        }
    }
    let mut h = Fnv1a64::new();
    h.update(&bytes);
    bytes.extend_from_slice(&h.finish().to_le_bytes());
    Ok(bytes)
}

/// A shard file's parts after verification.
pub(crate) struct VerifiedShard {
    pub header: ShardHeader,
    pub data_offset: usize,
    pub checksum: u64,
}

/// Verify the bytes of a shard file against the configuration and its index.
pub(crate) fn verify_shard(
    path: &Path,
    bytes: &[u8],
    cfg: &DatagenConfig,
    k: usize,
) -> Result<VerifiedShard, DatasetError> {
    let mm = |what, e: String, f: String| DatasetError::mismatch(path, what, e, f);
    if bytes.len() < 24 {
        return Err(mm(
            "file size",
            "at least 24 bytes".into(),
            bytes.len().to_string(),
        ));
    }
    if bytes[..8] != SHARD_MAGIC {
        return Err(mm(
            "magic",
            format!("{SHARD_MAGIC:?}"),
            format!("{:?}", &bytes[..8]),
        ));
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != FORMAT_VERSION {
        return Err(mm(
            "format version",
            FORMAT_VERSION.to_string(),
            version.to_string(),
        ));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 8);
    let stored = u64::from_le_bytes(tail.try_into().unwrap_or([0; 8]));
    let actual = super::fnv1a64(body);
    if stored != actual {
        return Err(mm(
            "checksum (FNV-1a 64; truncated or corrupt file)",
            format!("{stored:016x} (stored)"),
            format!("{actual:016x} (computed)"),
        ));
    }
    let hlen = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize;
    let data_offset = 16 + hlen;
    let Some(json) = body.get(16..data_offset) else {
        return Err(mm(
            "header length",
            format!("≤ {}", body.len() - 16),
            hlen.to_string(),
        ));
    };
    let header: ShardHeader =
        serde_json::from_slice(json).map_err(|source| DatasetError::Json {
            path: path.to_path_buf(),
            source,
        })?;
    if header.config.map != cfg.map || header.config.preset != cfg.preset {
        return Err(mm(
            "map preset",
            format!("{} ({})", cfg.preset, describe_map(&cfg.map)),
            format!(
                "{} ({})",
                header.config.preset,
                describe_map(&header.config.map)
            ),
        ));
    }
    if header.config != *cfg {
        return Err(mm(
            "generation config",
            serde_json::to_string(cfg).unwrap_or_default(),
            serde_json::to_string(&header.config).unwrap_or_default(),
        ));
    }
    let (first, count) = cfg.shard_range(k);
    if (header.shard, header.first_sample, header.samples) != (k, first, count) {
        return Err(mm(
            "shard index / first sample / samples",
            format!("{k} / {first} / {count}"),
            format!(
                "{} / {} / {}",
                header.shard, header.first_sample, header.samples
            ),
        ));
    }
    if header.cells != cfg.map.cells || header.house_seeds.len() != count {
        return Err(mm(
            "cells / house seeds",
            format!("{} / {count}", cfg.map.cells),
            format!("{} / {}", header.cells, header.house_seeds.len()),
        ));
    }
    let want = count * cfg.map.cells * cfg.map.cells * (1 + INPUTS_PER_SAMPLE);
    if body.len() - data_offset != want {
        return Err(mm(
            "payload bytes",
            want.to_string(),
            (body.len() - data_offset).to_string(),
        ));
    }
    Ok(VerifiedShard {
        header,
        data_offset,
        checksum: actual,
    })
}

/// Write `bytes` to `path` atomically (a temporary file in the same directory, then rename).
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(|e| DatasetError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| DatasetError::io(path, e))
}

/// Read and parse a manifest.
pub(crate) fn read_manifest(path: &Path) -> Result<Manifest, DatasetError> {
    let text = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    let m: Manifest = serde_json::from_slice(&text).map_err(|source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    if m.format_version != FORMAT_VERSION {
        return Err(DatasetError::mismatch(
            path,
            "format version",
            FORMAT_VERSION,
            m.format_version,
        ));
    }
    Ok(m)
}

/// What happened to one shard during [`write_dataset`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ShardEvent {
    /// The shard file was present and verified: kept.
    Kept {
        /// Shard index.
        shard: usize,
        /// Samples in it.
        samples: usize,
    },
    /// The shard was generated (`replaced`: a bad file was there).
    Written {
        /// Shard index.
        shard: usize,
        /// Samples in it.
        samples: usize,
        /// Whether an invalid file was replaced.
        replaced: bool,
    },
}

/// Generate (or complete) the dataset of `cfg` in `dir`: every shard whose file is present
/// and verifies (magic, version, checksum, header = `cfg`, and the manifest's checksum when
/// the manifest lists it) is kept, the others are generated (in parallel on the rayon pool)
/// and written atomically; `manifest.json` is rewritten atomically after every batch.
/// A manifest of another configuration in `dir` is refused.
pub fn write_dataset(
    dir: &Path,
    cfg: &DatagenConfig,
    on_event: &mut dyn FnMut(ShardEvent),
) -> Result<Manifest, DatasetError> {
    cfg.validate()?;
    std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
    let manifest_path = dir.join(MANIFEST_NAME);
    let old = if manifest_path.exists() {
        let m = read_manifest(&manifest_path)?;
        if m.config.map != cfg.map || m.config.preset != cfg.preset {
            return Err(DatasetError::mismatch(
                &manifest_path,
                "map preset",
                format!("{} ({})", cfg.preset, describe_map(&cfg.map)),
                format!("{} ({})", m.config.preset, describe_map(&m.config.map)),
            ));
        }
        if m.config != *cfg {
            return Err(DatasetError::mismatch(
                &manifest_path,
                "generation config (use another --out directory)",
                serde_json::to_string(cfg).unwrap_or_default(),
                serde_json::to_string(&m.config).unwrap_or_default(),
            ));
        }
        Some(m)
    } else {
        None
    };
    let n = cfg.shards();
    let mut entries: Vec<Option<ShardEntry>> = vec![None; n];
    let mut todo: Vec<(usize, bool)> = Vec::new();
    for (k, slot) in entries.iter_mut().enumerate() {
        let path = dir.join(shard_file_name(k));
        if !path.exists() {
            todo.push((k, false));
            continue;
        }
        let listed = old
            .as_ref()
            .and_then(|m| m.shards.iter().find(|e| e.file == shard_file_name(k)));
        match check_existing(&path, cfg, k, listed) {
            Ok(entry) => {
                on_event(ShardEvent::Kept {
                    shard: k,
                    samples: entry.samples,
                });
                *slot = Some(entry);
            }
            Err(e) => {
                tracing::warn!("{e}; regenerating");
                todo.push((k, true));
            }
        }
    }
    let batch = rayon::current_num_threads().max(1);
    for chunk in todo.chunks(batch) {
        let made = chunk
            .par_iter()
            .map(|&(k, replaced)| encode_shard(cfg, k).map(|b| (k, replaced, b)))
            .collect::<Result<Vec<_>, DatasetError>>()?;
        for (k, replaced, bytes) in made {
            let file = shard_file_name(k);
            write_atomic(&dir.join(&file), &bytes)?;
            let (first, samples) = cfg.shard_range(k);
            let body = &bytes[..bytes.len() - 8];
            entries[k] = Some(ShardEntry {
                file,
                first_sample: first,
                samples,
                bytes: bytes.len() as u64,
                fnv1a64: format!("{:016x}", super::fnv1a64(body)),
            });
            on_event(ShardEvent::Written {
                shard: k,
                samples,
                replaced,
            });
        }
        write_manifest(&manifest_path, cfg, &entries)?;
    }
    write_manifest(&manifest_path, cfg, &entries)
}

fn check_existing(
    path: &Path,
    cfg: &DatagenConfig,
    k: usize,
    listed: Option<&ShardEntry>,
) -> Result<ShardEntry, DatasetError> {
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    let v = verify_shard(path, &bytes, cfg, k)?;
    let entry = ShardEntry {
        file: shard_file_name(k),
        first_sample: v.header.first_sample,
        samples: v.header.samples,
        bytes: bytes.len() as u64,
        fnv1a64: format!("{:016x}", v.checksum),
    };
    if let Some(l) = listed
        && *l != entry
    {
        return Err(DatasetError::mismatch(
            path,
            "manifest entry",
            format!("{l:?}"),
            format!("{entry:?}"),
        ));
    }
    Ok(entry)
}

fn write_manifest(
    path: &Path,
    cfg: &DatagenConfig,
    entries: &[Option<ShardEntry>],
) -> Result<Manifest, DatasetError> {
    let shards: Vec<ShardEntry> = entries.iter().flatten().cloned().collect();
    let m = Manifest {
        format_version: FORMAT_VERSION,
        config: cfg.clone(),
        total_samples: shards.iter().map(|s| s.samples).sum(),
        complete: shards.len() == entries.len(),
        shards,
    };
    let mut text =
        serde_json::to_vec_pretty(&m).map_err(|e| DatasetError::Config(e.to_string()))?;
    text.push(b'\n');
    write_atomic(path, &text)?;
    Ok(m)
}

/// Path of a dataset's manifest.
pub fn manifest_path(dir: &Path) -> PathBuf {
    dir.join(MANIFEST_NAME)
}
