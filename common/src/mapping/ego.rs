//! The agent's recent observations aggregated into one agent-centric map.

use super::cloud::{PixelLabels, PointCloud, Projector};
use super::{AgentWindow, FLOOR_TOLERANCE_M, MapConfig, MappingError, TopDownMap};
use crate::geom::Pose;
use crate::labels::Category;
use crate::render::{Camera, Frame};
use std::collections::VecDeque;

/// Project world-space point clouds into the map window of `pose` (`out` is reset first).
///
/// Every point of every cloud whose height lies in
/// `[floor − FLOOR_TOLERANCE_M, floor + cfg.max_height]` (floor = `pose.position[1]`) and whose
/// floor-plane position falls in the window is binned into its cell
/// (see [`AgentWindow`]); in each cell the highest point wins (on equal heights, the first
/// one in cloud order). Heights are stored relative to the floor.
pub fn aggregate<'a>(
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
    let inv = 1.0 / win.cell;
    // u = (right + half)/cell, v = (forward + half)/cell as affine functions of world (x, z).
    let (ru, rv) = (win.right[0] * inv, win.right[1] * inv);
    let (fu, fv) = (win.forward[0] * inv, win.forward[1] * inv);
    let (ox, oz) = (win.origin[0], win.origin[1]);
    let off = win.half * inv;
    let nf = n as f32;
    let lo = win.floor - FLOOR_TOLERANCE_M;
    let hi = win.floor + cfg.max_height;
    let (labels, heights) = (&mut out.labels[..], &mut out.heights[..]);
    for cloud in clouds {
        let pts = cloud
            .x
            .iter()
            .zip(&cloud.y)
            .zip(&cloud.z)
            .zip(&cloud.channel);
        for (((&x, &y), &z), &ch) in pts {
            let (dx, dz) = (x - ox, z - oz);
            let u = dx * ru + dz * rv + off;
            let v = dx * fu + dz * fv + off;
            if u >= 0.0 && u < nf && v >= 0.0 && v < nf && y >= lo && y <= hi {
                let col = (u as usize).min(n - 1);
                let row = n - 1 - (v as usize).min(n - 1);
                let i = row * n + col;
                let h = y - win.floor;
                if h > heights[i] {
                    heights[i] = h;
                    labels[i] = ch;
                }
            }
        }
    }
}

/// The paper's observation map: the point clouds of the last [`MapConfig::history`] frames
/// (world coordinates, so each is re-projected into whatever pose the map is asked for).
///
/// Steady state allocates nothing: the oldest cloud's buffers are reused for the newest frame.
#[derive(Debug, Clone)]
pub struct EgoMapper {
    cfg: MapConfig,
    projector: Projector,
    /// Oldest first.
    history: VecDeque<(Pose, PointCloud)>,
}

impl EgoMapper {
    /// A mapper for frames of `camera` (errors on an invalid configuration).
    pub fn new(cfg: MapConfig, camera: &Camera) -> Result<EgoMapper, MappingError> {
        cfg.validate()?;
        Ok(EgoMapper {
            cfg,
            projector: Projector::new(camera),
            history: VecDeque::with_capacity(cfg.history + 1),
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
    }

    /// The clouds held, oldest first, with the poses they were seen from.
    pub fn clouds(&self) -> impl Iterator<Item = (&Pose, &PointCloud)> {
        self.history.iter().map(|(p, c)| (p, c))
    }

    /// A cloud to fill: the oldest one's buffers once the history is full.
    fn take_slot(&mut self) -> PointCloud {
        if self.history.len() >= self.cfg.history {
            self.history.pop_front().map(|(_, c)| c).unwrap_or_default()
        } else {
            PointCloud::new()
        }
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
        let mut cloud = self.take_slot();
        self.projector
            .project(pose, depth, labels, &self.cfg, &mut cloud)?;
        self.history.push_back((*pose, cloud));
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
        if self.history.len() >= self.cfg.history {
            self.history.pop_front();
        }
        self.history.push_back((*pose, cloud));
    }

    /// The map of the held frames in the window of `pose` (normally the latest pose).
    pub fn map(&self, pose: &Pose) -> TopDownMap {
        let mut out = TopDownMap::unknown(self.cfg.cells);
        self.map_into(pose, &mut out);
        out
    }

    /// [`map`](Self::map) into a reused map.
    pub fn map_into(&self, pose: &Pose, out: &mut TopDownMap) {
        aggregate(self.history.iter().map(|(_, c)| c), pose, &self.cfg, out);
    }
}
