//! The ground-truth top-down map of a window, straight from the house boxes.

use super::{AgentWindow, FLOOR_TOLERANCE_M, MapConfig, TopDownMap};
use crate::geom::Pose;
use crate::scene::House;

/// Which cells a box part counts in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellRule {
    /// Cells whose centre the part's footprint covers (borders included).
    Centre,
    /// Cells whose square the part's footprint overlaps with positive area: the map an
    /// all-seeing agent would project (a visible point of every part that touches a cell can
    /// land in it), used to check observed maps.
    Overlap,
}

/// The ground-truth map of the window of `pose`: for every cell, the category of the highest
/// box part that covers the cell centre ([`CellRule::Centre`]; see [`ground_truth_map_with`]
/// for the rules).
pub fn ground_truth_map(house: &House, pose: &Pose, cfg: &MapConfig) -> TopDownMap {
    ground_truth_map_with(house, pose, cfg, CellRule::Centre)
}

/// The map an all-seeing agent would build at `pose`: for every cell, the category of the
/// highest box part that counts in the cell under `rule`.
///
/// Parts of categories that are not projected (ceiling, misc), parts entirely above
/// `floor + cfg.max_height` or entirely below `floor − FLOOR_TOLERANCE_M` are ignored; a part
/// crossing `floor + max_height` counts with its top clipped there (so on equal clipped
/// heights, the first part in house order wins). Cells no part covers (outside the house) are
/// unknown. Heights are the clipped tops above the floor (`floor = pose.position[1]`).
pub fn ground_truth_map_with(
    house: &House,
    pose: &Pose,
    cfg: &MapConfig,
    rule: CellRule,
) -> TopDownMap {
    let mut out = TopDownMap::unknown(cfg.cells);
    let n = cfg.cells;
    if n == 0 {
        return out;
    }
    let win = AgentWindow::new(pose, cfg);
    let lo = win.floor - FLOOR_TOLERANCE_M;
    let hi = win.floor + cfg.max_height;
    // Any point of a part's footprint farther than this from the agent is outside the window.
    let reach = win.half * std::f32::consts::SQRT_2;
    // Agent frame → cell units: u = (right + half) / cell, v = (forward + half) / cell.
    let to_uv = |x: f32, z: f32| {
        let (r, f) = win.to_agent(x, z);
        ((r + win.half) / win.cell, (f + win.half) / win.cell)
    };
    let nf = n as f32;
    for obj in house.objects.iter().filter(|o| o.category.is_projected()) {
        let channel = obj.category as u8;
        for part in &obj.parts {
            let (y0, y1) = part.y_range();
            if !(y0 <= hi && y1 >= lo && part.half.iter().all(|h| *h >= 0.0)) {
                continue;
            }
            let dx = part.center[0] - win.origin[0];
            let dz = part.center[2] - win.origin[1];
            let radius = part.half[0].hypot(part.half[2]);
            // (A NaN centre fails the test and is skipped too.)
            if dx.hypot(dz).partial_cmp(&(reach + radius)) != Some(std::cmp::Ordering::Less) {
                continue;
            }
            let top = y1.min(hi) - win.floor;
            // Bounds of the footprint in cell units.
            let (mut umin, mut umax, mut vmin, mut vmax) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
            for c in part.footprint() {
                let (u, v) = to_uv(c.x, c.y);
                umin = umin.min(u);
                umax = umax.max(u);
                vmin = vmin.min(v);
                vmax = vmax.max(v);
            }
            if umax < 0.0 || vmax < 0.0 || umin >= nf || vmin >= nf {
                continue;
            }
            // Candidate cells: `u` index `col`, `v` index `vi` (row = n − 1 − vi).
            let range = |lo: f32, hi: f32| -> Option<(usize, usize)> {
                let (a, b) = match rule {
                    // Centres at index + 0.5.
                    CellRule::Centre => ((lo - 0.5).ceil(), (hi - 0.5).floor()),
                    CellRule::Overlap => (lo.floor(), hi.ceil() - 1.0),
                };
                let (a, b) = (a.max(0.0), b.min(nf - 1.0));
                (a <= b).then_some((a as usize, b as usize))
            };
            let (Some((col0, col1)), Some((v0, v1))) = (range(umin, umax), range(vmin, vmax))
            else {
                continue;
            };
            let (s, c) = part.yaw.sin_cos();
            // Box axes and centre in cell units (for the overlap test).
            let (cu, cv) = to_uv(part.center[0], part.center[2]);
            let axis = |wx: f32, wz: f32| {
                let (r, f) = (
                    wx * win.right[0] + wz * win.right[1],
                    wx * win.forward[0] + wz * win.forward[1],
                );
                (r, f)
            };
            let axes = [
                (axis(c, -s), part.half[0] / win.cell),
                (axis(s, c), part.half[2] / win.cell),
            ];
            const EPS: f32 = 1e-4;
            for vi in v0..=v1 {
                let row = n - 1 - vi;
                for col in col0..=col1 {
                    let counts = match rule {
                        CellRule::Centre => {
                            let [x, z] = win.cell_center_world(row, col);
                            let (ex, ez) = (x - part.center[0], z - part.center[2]);
                            // World → box-local (inverse of the yaw rotation).
                            let lx = c * ex - s * ez;
                            let lz = s * ex + c * ez;
                            lx.abs() <= part.half[0] && lz.abs() <= part.half[2]
                        }
                        CellRule::Overlap => {
                            // Separating axes: the cell's (u, v) are covered by the candidate
                            // range up to EPS; test the box's two axes.
                            let (mu, mv) = (col as f32 + 0.5, vi as f32 + 0.5);
                            umax > col as f32 + EPS
                                && umin < col as f32 + 1.0 - EPS
                                && vmax > vi as f32 + EPS
                                && vmin < vi as f32 + 1.0 - EPS
                                && axes.iter().all(|&((au, av), h)| {
                                    let d = ((mu - cu) * au + (mv - cv) * av).abs();
                                    d < h + 0.5 * (au.abs() + av.abs()) - EPS
                                })
                        }
                    };
                    if counts {
                        let i = row * n + col;
                        if top > out.heights[i] {
                            out.heights[i] = top;
                            out.labels[i] = channel;
                        }
                    }
                }
            }
        }
    }
    out
}
