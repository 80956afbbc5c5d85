//! The agent's recent observations aggregated into one agent-centric map.

use super::binning::{self, CloudIndex, Source};
use super::cloud::{PixelLabels, PointCloud, Projector};
use super::{AgentWindow, FLOOR_TOLERANCE_M, MapConfig, MappingError, TopDownMap};
use crate::geom::Pose;
use crate::labels::Category;
use crate::render::{Camera, Frame};
use std::collections::VecDeque;

/// Project world-space point clouds into the map window of `pose` (`out` is reset first):
/// the result of [`aggregate_reference`] (the definition) to the bit, fast.
///
/// Clouds are taken oldest first. Up to 16 clouds of up to 2²⁰ points each take the fast path
/// (see [`binning`](super::binning)); more fall back to the reference.
pub fn aggregate<'a>(
    clouds: impl IntoIterator<Item = &'a PointCloud>,
    pose: &Pose,
    cfg: &MapConfig,
    out: &mut TopDownMap,
) {
    let mut list: [Source<'a>; binning::MAX_CLOUDS] =
        [(&binning::EMPTY_CLOUD, None); binning::MAX_CLOUDS];
    let mut k = 0;
    let mut rest = clouds.into_iter();
    while let Some(c) = rest.next() {
        if k == list.len() {
            // More than the fast path takes: the reference, over everything.
            let all = list.iter().map(|(c, _)| *c).chain([c]).chain(rest);
            return aggregate_reference(all, pose, cfg, out);
        }
        list[k] = (c, None);
        k += 1;
    }
    aggregate_sources(&list[..k], pose, cfg, out);
}

/// [`aggregate`] of clouds with their indexes.
pub(crate) fn aggregate_sources(
    clouds: &[Source<'_>],
    pose: &Pose,
    cfg: &MapConfig,
    out: &mut TopDownMap,
) {
    if cfg.cells == 0 {
        out.reset(0);
        return;
    }
    if !binning::supports(clouds) {
        return aggregate_reference(clouds.iter().map(|(c, _)| *c), pose, cfg, out);
    }
    let win = AgentWindow::new(pose, cfg);
    binning::aggregate_fast(clouds, &win, cfg, out);
}

/// The definition of the observation map, point by point: every point of every cloud (oldest
/// first) whose height `y` lies in `[floor − FLOOR_TOLERANCE_M, floor + cfg.max_height]`
/// (floor = `pose.position[1]`) and whose cell [`AgentWindow::cell_of_world`] gives is a
/// candidate for that cell; a candidate replaces the cell's point if it is strictly higher
/// (`y` greater), so on equal heights the first one in cloud order stays. Each cell keeps its
/// point's label and height above the floor (`y − floor`). `out` is reset first.
///
/// [`aggregate`] computes the same map (the only possible difference is the sign of a zero
/// height, as `-0.0 == 0.0`) much faster; this one is kept as the reference it is tested
/// against.
pub fn aggregate_reference<'a>(
    clouds: impl IntoIterator<Item = &'a PointCloud>,
    pose: &Pose,
    cfg: &MapConfig,
    out: &mut TopDownMap,
) {
    let n = cfg.cells;
    out.reset(n);
    if n == 0 {
        return;
    }
    let win = AgentWindow::new(pose, cfg);
    let lo = win.floor - FLOOR_TOLERANCE_M;
    let hi = win.floor + cfg.max_height;
    let mut best = vec![f32::NEG_INFINITY; n * n];
    for cloud in clouds {
        for i in 0..cloud.len() {
            let (x, y, z) = (cloud.x[i], cloud.y[i], cloud.z[i]);
            if !(y >= lo && y <= hi) {
                continue;
            }
            if let Some((row, col)) = win.cell_of_world(x, z) {
                let k = row * n + col;
                if y > best[k] {
                    best[k] = y;
                    out.heights[k] = y - win.floor;
                    out.labels[k] = cloud.channel[i];
                }
            }
        }
    }
}

/// The paper's observation map: the point clouds of the last [`MapConfig::history`] frames
/// (world coordinates, so each is re-projected into whatever pose the map is asked for).
///
/// Each frame is projected once, when it is pushed, and indexed for the fast path of
/// [`aggregate`] then; a map re-bins the held points into the asked pose. Steady state
/// allocates nothing: the oldest frame's buffers are reused for the newest.
#[derive(Debug, Clone)]
pub struct EgoMapper {
    cfg: MapConfig,
    projector: Projector,
    /// Oldest first.
    history: VecDeque<Held>,
    /// Sequence number of the next frame's index (increasing, oldest first; the held frames
    /// are renumbered from 0 when they run out).
    next_seq: usize,
}

/// One held frame: its pose, its cloud and the cloud's index.
#[derive(Debug, Clone)]
struct Held {
    pose: Pose,
    cloud: PointCloud,
    index: CloudIndex,
}

impl Default for Held {
    fn default() -> Self {
        Held {
            pose: Pose::new(0.0, 0.0, 0.0),
            cloud: PointCloud::new(),
            index: CloudIndex::default(),
        }
    }
}

impl EgoMapper {
    /// A mapper for frames of `camera` (errors on an invalid configuration).
    pub fn new(cfg: MapConfig, camera: &Camera) -> Result<EgoMapper, MappingError> {
        cfg.validate()?;
        Ok(EgoMapper {
            cfg,
            projector: Projector::new(camera),
            history: VecDeque::with_capacity(cfg.history + 1),
            next_seq: 0,
        })
    }

    /// The map configuration.
    pub fn config(&self) -> &MapConfig {
        &self.cfg
    }

    /// The unprojection of the camera.
    pub fn projector(&self) -> &Projector {
        &self.projector
    }

    /// Number of frames held (at most `history`).
    pub fn len(&self) -> usize {
        self.history.len()
    }

    /// Whether no frame is held.
    pub fn is_empty(&self) -> bool {
        self.history.is_empty()
    }

    /// Forget every frame (start of an episode).
    pub fn clear(&mut self) {
        self.history.clear();
        self.next_seq = 0;
    }

    /// The clouds held, oldest first, with the poses they were seen from.
    pub fn clouds(&self) -> impl Iterator<Item = (&Pose, &PointCloud)> {
        self.history.iter().map(|h| (&h.pose, &h.cloud))
    }

    /// A frame to fill: the oldest one's buffers once the history is full.
    fn take_slot(&mut self) -> Held {
        if self.history.len() >= self.cfg.history {
            self.history.pop_front().unwrap_or_default()
        } else {
            Held::default()
        }
    }

    /// Hold a filled frame (indexing it).
    fn hold(&mut self, pose: &Pose, mut held: Held) {
        held.pose = *pose;
        if self.next_seq >= binning::MAX_CLOUDS {
            for (seq, h) in self.history.iter_mut().enumerate() {
                h.index.renumber(seq);
            }
            self.next_seq = self.history.len();
        }
        held.index.build(&held.cloud, self.next_seq);
        self.next_seq += 1;
        self.history.push_back(held);
    }

    /// Add one observation seen from `pose`: a z-depth frame and its per-pixel labels
    /// (ground truth or estimated). The oldest frame is dropped once `history` are held.
    pub fn push(
        &mut self,
        pose: &Pose,
        depth: &[f32],
        labels: PixelLabels<'_>,
    ) -> Result<(), MappingError> {
        self.projector.check_len("depth", depth.len())?;
        self.projector.check_len("labels", labels.len())?;
        let mut held = self.take_slot();
        self.projector
            .project(pose, depth, labels, &self.cfg, &mut held.cloud)?;
        self.hold(pose, held);
        Ok(())
    }

    /// [`push`](Self::push) of a rendered frame with ground-truth labels from the house's
    /// instance → category table.
    pub fn push_frame(
        &mut self,
        pose: &Pose,
        frame: &Frame,
        table: &[Option<Category>],
    ) -> Result<(), MappingError> {
        let labels = PixelLabels::Instances {
            ids: &frame.instance,
            table,
        };
        self.push(pose, &frame.depth, labels)
    }

    /// Add a ready-made world-space cloud seen from `pose` (synthetic points, other sensors).
    pub fn push_cloud(&mut self, pose: &Pose, cloud: PointCloud) {
        let mut held = self.take_slot();
        held.cloud = cloud;
        self.hold(pose, held);
    }

    /// The map of the held frames in the window of `pose` (normally the latest pose).
    pub fn map(&self, pose: &Pose) -> TopDownMap {
        let mut out = TopDownMap::unknown(self.cfg.cells);
        self.map_into(pose, &mut out);
        out
    }

    /// [`map`](Self::map) into a reused map.
    pub fn map_into(&self, pose: &Pose, out: &mut TopDownMap) {
        let mut list: [Source<'_>; binning::MAX_CLOUDS] =
            [(&binning::EMPTY_CLOUD, None); binning::MAX_CLOUDS];
        if self.history.len() > list.len() {
            let clouds = self.history.iter().map(|h| &h.cloud);
            return aggregate_reference(clouds, pose, &self.cfg, out);
        }
        for (slot, h) in list.iter_mut().zip(&self.history) {
            *slot = (&h.cloud, Some(&h.index));
        }
        aggregate_sources(&list[..self.history.len()], pose, &self.cfg, out);
    }

    /// The map of the held frames by [`aggregate_reference`] (the definition).
    pub fn map_reference(&self, pose: &Pose) -> TopDownMap {
        let mut out = TopDownMap::unknown(self.cfg.cells);
        aggregate_reference(
            self.history.iter().map(|h| &h.cloud),
            pose,
            &self.cfg,
            &mut out,
        );
        out
    }
}
