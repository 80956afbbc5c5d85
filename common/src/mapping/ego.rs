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
    let outside = (n * n) as u32;
    let lastf = (n - 1) as f32;
    const CHUNK: usize = 256;
    let mut idx = [0u32; CHUNK];
    for cloud in clouds {
        let len = cloud.len();
        let mut start = 0;
        while start < len {
            let end = (start + CHUNK).min(len);
            let (xs, ys, zs) = (
                &cloud.x[start..end],
                &cloud.y[start..end],
                &cloud.z[start..end],
            );
            let chs = &cloud.channel[start..end];
            // Pass 1, vectorised: the cell of every point (`outside` when it is not kept),
            // with float-only floor and index arithmetic (f32 → int casts do not vectorise on
            // baseline x86-64).
            for (((slot, &x), &y), &z) in idx.iter_mut().zip(xs).zip(ys).zip(zs) {
                let (dx, dz) = (x - ox, z - oz);
                let u = dx * ru + dz * rv + off;
                let v = dx * fu + dz * fv + off;
                let inside = (u >= 0.0) & (u < nf) & (v >= 0.0) & (v < nf) & (y >= lo) & (y <= hi);
                let col = floor_small(u.max(0.0).min(lastf));
                let row = lastf - floor_small(v.max(0.0).min(lastf));
                let i = small_to_u32(row * nf + col);
                *slot = if inside { i } else { outside };
            }
            // Pass 2: highest point per cell, branch-free (which point wins is data-dependent);
            // `outside` indexes past the map and is skipped.
            for ((&i, &y), &ch) in idx[..end - start].iter().zip(ys).zip(chs) {
                let h = y - win.floor;
                if let (Some(hc), Some(lc)) =
                    (heights.get_mut(i as usize), labels.get_mut(i as usize))
                {
                    let (old_h, old_l) = (*hc, *lc);
                    let better = h > old_h;
                    *hc = if better { h } else { old_h };
                    *lc = if better { ch } else { old_l };
                }
            }
            start = end;
        }
    }
}

/// 2²³: adding and subtracting it rounds an f32 in `[0, 2²²)` to an integer.
const ROUND: f32 = 8_388_608.0;

/// `⌊x⌋` for `x ∈ [0, 2²²)`, in float arithmetic only (vectorises).
#[inline(always)]
fn floor_small(x: f32) -> f32 {
    let r = (x + ROUND) - ROUND;
    if r > x { r - 1.0 } else { r }
}

/// An integral f32 in `[0, 2²²)` as `u32`, through its bits (vectorises, unlike `as`).
#[inline(always)]
fn small_to_u32(x: f32) -> u32 {
    (x + ROUND).to_bits() - ROUND.to_bits()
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
