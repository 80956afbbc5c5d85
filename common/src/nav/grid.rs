//! [`NavGrid`]: which floor cells the agent's centre may occupy.
//!
//! Cells are [`CELL_SIZE`](super::CELL_SIZE) squares over the house footprint plus a margin.
//! A cell is navigable iff its centre lies on some floor (a room rectangle or a floor part)
//! and is farther than the agent radius from the footprint of every obstacle, an obstacle
//! being any box part whose vertical range overlaps the agent's body
//! ([`BODY_Y_MIN`](super::BODY_Y_MIN)..[`BODY_Y_MAX`](super::BODY_Y_MAX)). Rotated boxes are
//! handled exactly: each obstacle is rasterised over its inflated bounding rectangle with
//! [`OrientedBox::footprint_distance`] at the cell centres.
//!
//! Connectivity is 4-neighbour: a diagonal step counts only when one of the two cells it
//! passes between is navigable too ([`NavGrid::can_step`]), so the agent never squeezes
//! through the corner between two obstacles.

use super::{BODY_Y_MAX, BODY_Y_MIN, CELL_SIZE, GRID_MARGIN};
use crate::geom::OrientedBox;
use crate::labels::Category;
use crate::scene::House;
use nalgebra::Vector2;
use std::collections::VecDeque;

/// Component label of a non-navigable cell.
const NO_COMPONENT: u32 = u32::MAX;

/// Navigability grid of one house.
#[derive(Debug, Clone, PartialEq)]
pub struct NavGrid {
    origin: [f32; 2],
    cell: f32,
    nx: usize,
    nz: usize,
    agent_radius: f32,
    navigable: Vec<bool>,
    sight_blocked: Vec<bool>,
    component: Vec<u32>,
    component_sizes: Vec<usize>,
}

/// Whether a box part blocks the agent's body (its vertical range overlaps the body's).
pub fn is_obstacle(part: &OrientedBox) -> bool {
    let (y0, y1) = part.y_range();
    y0 < BODY_Y_MAX && y1 > BODY_Y_MIN
}

/// A box footprint with its rotation precomputed: [`Footprint::distance`] computes exactly
/// [`OrientedBox::footprint_distance`] without a `sin`/`cos` per call.
struct Footprint {
    cx: f32,
    cz: f32,
    c: f32,
    s: f32,
    hx: f32,
    hz: f32,
}

impl Footprint {
    fn new(b: &OrientedBox) -> Self {
        Footprint {
            cx: b.center[0],
            cz: b.center[2],
            c: b.yaw.cos(),
            s: b.yaw.sin(),
            hx: b.half[0],
            hz: b.half[2],
        }
    }

    fn distance(&self, x: f32, z: f32) -> f32 {
        let (dx, dz) = (x - self.cx, z - self.cz);
        let lx = self.c * dx - self.s * dz;
        let lz = self.s * dx + self.c * dz;
        let ex = (lx.abs() - self.hx).max(0.0);
        let ez = (lz.abs() - self.hz).max(0.0);
        (ex * ex + ez * ez).sqrt()
    }
}

/// Lowest bottom of a part that blocks the view ([`is_sight_blocker`]), metres.
pub const SIGHT_BLOCKER_BELOW: f32 = 1.0;
/// Height a part that blocks the view must rise above (the camera height), metres.
pub const SIGHT_BLOCKER_ABOVE: f32 = 1.25;

/// Whether a box part blocks the view across the floor plane: it rises from below
/// [`SIGHT_BLOCKER_BELOW`] to above the camera height [`SIGHT_BLOCKER_ABOVE`] (walls, door
/// leaves, windows, tall cabinets), so nothing behind it is seen from close by.
pub fn is_sight_blocker(part: &OrientedBox) -> bool {
    let (y0, y1) = part.y_range();
    y0 < SIGHT_BLOCKER_BELOW && y1 > SIGHT_BLOCKER_ABOVE
}

impl NavGrid {
    /// Navigability grid of a house for an agent of radius `agent_radius` metres.
    pub fn build(house: &House, agent_radius: f32) -> NavGrid {
        let fp = house.footprint;
        let origin = [fp.min[0] - GRID_MARGIN, fp.min[1] - GRID_MARGIN];
        let nx = (((fp.width().max(0.0) + 2.0 * GRID_MARGIN) / CELL_SIZE).ceil() as usize).max(1);
        let nz = (((fp.depth().max(0.0) + 2.0 * GRID_MARGIN) / CELL_SIZE).ceil() as usize).max(1);
        let mut g = NavGrid {
            origin,
            cell: CELL_SIZE,
            nx,
            nz,
            agent_radius,
            navigable: vec![false; nx * nz],
            sight_blocked: vec![false; nx * nz],
            component: Vec::new(),
            component_sizes: Vec::new(),
        };
        // Floor: room rectangles and floor parts.
        for room in &house.rooms {
            let r = room.rect;
            let (x0, x1, z0, z1) = g.cell_span(r.min[0], r.max[0], r.min[1], r.max[1]);
            for iz in z0..z1 {
                for ix in x0..x1 {
                    let c = g.cell_center(ix, iz);
                    if r.contains(c.x, c.y) {
                        g.navigable[iz * nx + ix] = true;
                    }
                }
            }
        }
        for obj in house
            .objects
            .iter()
            .filter(|o| o.category == Category::Floor)
        {
            for part in &obj.parts {
                let fp = Footprint::new(part);
                let r = part.footprint_rect();
                let (x0, x1, z0, z1) = g.cell_span(r.min[0], r.max[0], r.min[1], r.max[1]);
                for iz in z0..z1 {
                    for ix in x0..x1 {
                        let c = g.cell_center(ix, iz);
                        if fp.distance(c.x, c.y) == 0.0 {
                            g.navigable[iz * nx + ix] = true;
                        }
                    }
                }
            }
        }
        // View blockers, inflated by half a cell diagonal so thin walls stay closed.
        let half_diag = 0.5 * CELL_SIZE * std::f32::consts::SQRT_2;
        for part in house.objects.iter().flat_map(|o| &o.parts) {
            if !is_sight_blocker(part) {
                continue;
            }
            let fp = Footprint::new(part);
            let r = part.footprint_rect();
            let a = half_diag;
            let (x0, x1, z0, z1) =
                g.cell_span(r.min[0] - a, r.max[0] + a, r.min[1] - a, r.max[1] + a);
            for iz in z0..z1 {
                for ix in x0..x1 {
                    let c = g.cell_center(ix, iz);
                    if fp.distance(c.x, c.y) <= a {
                        g.sight_blocked[iz * nx + ix] = true;
                    }
                }
            }
        }
        // Obstacles, inflated by the agent radius.
        for part in house.objects.iter().flat_map(|o| &o.parts) {
            if !is_obstacle(part) {
                continue;
            }
            let fp = Footprint::new(part);
            let r = part.footprint_rect();
            let a = agent_radius;
            let (x0, x1, z0, z1) =
                g.cell_span(r.min[0] - a, r.max[0] + a, r.min[1] - a, r.max[1] + a);
            for iz in z0..z1 {
                for ix in x0..x1 {
                    let i = iz * nx + ix;
                    if g.navigable[i] {
                        let c = g.cell_center(ix, iz);
                        if fp.distance(c.x, c.y) <= a {
                            g.navigable[i] = false;
                        }
                    }
                }
            }
        }
        g.label_components();
        g
    }

    /// Grid from an explicit mask (row-major, `z` rows of `x` cells), for tests and tools.
    ///
    /// Returns `None` when `mask.len() != nx * nz` or a size is zero.
    pub fn from_mask(
        origin: [f32; 2],
        cell: f32,
        nx: usize,
        nz: usize,
        mask: Vec<bool>,
        agent_radius: f32,
    ) -> Option<NavGrid> {
        if nx == 0 || nz == 0 || mask.len() != nx * nz || cell <= 0.0 || !cell.is_finite() {
            return None;
        }
        let mut g = NavGrid {
            origin,
            cell,
            nx,
            nz,
            agent_radius,
            sight_blocked: vec![false; mask.len()],
            navigable: mask,
            component: Vec::new(),
            component_sizes: Vec::new(),
        };
        g.label_components();
        Some(g)
    }

    /// Half-open cell index ranges `(x0, x1, z0, z1)` covering a world rectangle, clipped.
    fn cell_span(
        &self,
        xmin: f32,
        xmax: f32,
        zmin: f32,
        zmax: f32,
    ) -> (usize, usize, usize, usize) {
        let fx0 = ((xmin - self.origin[0]) / self.cell).floor().max(0.0) as usize;
        let fx1 = (((xmax - self.origin[0]) / self.cell).ceil().max(0.0) as usize).min(self.nx);
        let fz0 = ((zmin - self.origin[1]) / self.cell).floor().max(0.0) as usize;
        let fz1 = (((zmax - self.origin[1]) / self.cell).ceil().max(0.0) as usize).min(self.nz);
        (fx0.min(fx1), fx1, fz0.min(fz1), fz1)
    }

    fn label_components(&mut self) {
        let n = self.nx * self.nz;
        self.component = vec![NO_COMPONENT; n];
        self.component_sizes.clear();
        let mut queue = VecDeque::new();
        for start in 0..n {
            if !self.navigable[start] || self.component[start] != NO_COMPONENT {
                continue;
            }
            let label = self.component_sizes.len() as u32;
            let mut size = 0;
            self.component[start] = label;
            queue.push_back(start);
            while let Some(i) = queue.pop_front() {
                size += 1;
                for j in self.neighbours4(i) {
                    if self.navigable[j] && self.component[j] == NO_COMPONENT {
                        self.component[j] = label;
                        queue.push_back(j);
                    }
                }
            }
            self.component_sizes.push(size);
        }
    }

    /// The up to 4 edge neighbours of a cell index.
    pub fn neighbours4(&self, i: usize) -> impl Iterator<Item = usize> + use<> {
        let (ix, iz) = (i % self.nx, i / self.nx);
        let (nx, nz) = (self.nx, self.nz);
        let mut out = [usize::MAX; 4];
        if ix > 0 {
            out[0] = i - 1;
        }
        if ix + 1 < nx {
            out[1] = i + 1;
        }
        if iz > 0 {
            out[2] = i - nx;
        }
        if iz + 1 < nz {
            out[3] = i + nx;
        }
        out.into_iter().filter(|&j| j != usize::MAX)
    }

    /// Number of cells along `x`.
    pub fn nx(&self) -> usize {
        self.nx
    }
    /// Number of cells along `z`.
    pub fn nz(&self) -> usize {
        self.nz
    }
    /// Total number of cells.
    pub fn len(&self) -> usize {
        self.nx * self.nz
    }
    /// Whether the grid has no cells (never true for a built grid).
    pub fn is_empty(&self) -> bool {
        self.navigable.is_empty()
    }
    /// Side of a cell in metres.
    pub fn cell_size(&self) -> f32 {
        self.cell
    }
    /// World `(x, z)` of the minimum corner of cell `(0, 0)`.
    pub fn origin(&self) -> [f32; 2] {
        self.origin
    }
    /// Agent radius the grid was built for.
    pub fn agent_radius(&self) -> f32 {
        self.agent_radius
    }

    /// Row-major index of cell `(ix, iz)` (no bounds check beyond debug assertions).
    pub fn index(&self, ix: usize, iz: usize) -> usize {
        debug_assert!(ix < self.nx && iz < self.nz);
        iz * self.nx + ix
    }
    /// Cell `(ix, iz)` of a row-major index.
    pub fn coords(&self, i: usize) -> (usize, usize) {
        (i % self.nx, i / self.nx)
    }

    /// Cell containing the world point `(x, z)`, `None` outside the grid.
    pub fn cell_of(&self, x: f32, z: f32) -> Option<(usize, usize)> {
        let fx = (x - self.origin[0]) / self.cell;
        let fz = (z - self.origin[1]) / self.cell;
        if !(fx >= 0.0 && fz >= 0.0) {
            return None;
        }
        let (ix, iz) = (fx as usize, fz as usize);
        (ix < self.nx && iz < self.nz).then_some((ix, iz))
    }
    /// Row-major index of the cell containing `(x, z)`, `None` outside the grid.
    pub fn index_of(&self, x: f32, z: f32) -> Option<usize> {
        self.cell_of(x, z).map(|(ix, iz)| self.index(ix, iz))
    }
    /// World `(x, z)` of the centre of cell `(ix, iz)`.
    pub fn cell_center(&self, ix: usize, iz: usize) -> Vector2<f32> {
        Vector2::new(
            self.origin[0] + (ix as f32 + 0.5) * self.cell,
            self.origin[1] + (iz as f32 + 0.5) * self.cell,
        )
    }
    /// World `(x, z)` of the centre of the cell with row-major index `i`.
    pub fn center_of(&self, i: usize) -> Vector2<f32> {
        let (ix, iz) = self.coords(i);
        self.cell_center(ix, iz)
    }

    /// Whether the cell with row-major index `i` is navigable (`false` out of range).
    pub fn is_navigable_index(&self, i: usize) -> bool {
        self.navigable.get(i).copied().unwrap_or(false)
    }
    /// Whether the agent's centre may stand at the world point `(x, z)`.
    pub fn is_navigable_xz(&self, x: f32, z: f32) -> bool {
        self.index_of(x, z).is_some_and(|i| self.navigable[i])
    }
    /// Whether a view-blocking part ([`is_sight_blocker`]) covers the cell with row-major
    /// index `i` (its centre within half a cell diagonal of the part's footprint).
    pub fn is_sight_blocked_index(&self, i: usize) -> bool {
        self.sight_blocked.get(i).copied().unwrap_or(false)
    }

    /// Floor-plane line of sight from `a` to `b`: no view-blocking cell on the segment,
    /// sampled every half cell, ignoring the last `skip_end` metres before `b` (so the target's
    /// own parts do not hide it). Points outside the grid block.
    pub fn line_of_sight(&self, a: Vector2<f32>, b: Vector2<f32>, skip_end: f32) -> bool {
        let d = b - a;
        let len = d.norm();
        let usable = len - skip_end.max(0.0);
        if usable <= 0.0 {
            return true;
        }
        let n = (usable / (0.5 * self.cell)).ceil() as usize;
        (0..=n).all(|k| {
            let p = a + d * ((k as f32 / n.max(1) as f32) * usable / len);
            self.index_of(p.x, p.y)
                .is_some_and(|i| !self.sight_blocked[i])
        })
    }

    /// Number of navigable cells.
    pub fn navigable_count(&self) -> usize {
        self.component_sizes.iter().sum()
    }
    /// Row-major indices of all navigable cells, ascending.
    pub fn navigable_cells(&self) -> Vec<usize> {
        (0..self.len()).filter(|&i| self.navigable[i]).collect()
    }

    /// Whether the agent may move directly between two cells that are equal or 8-adjacent:
    /// both navigable and, for a diagonal step, at least one of the two cells beside it too.
    pub fn can_step(&self, from: usize, to: usize) -> bool {
        if !self.is_navigable_index(from) || !self.is_navigable_index(to) {
            return false;
        }
        let (ax, az) = self.coords(from);
        let (bx, bz) = self.coords(to);
        let (dx, dz) = (ax.abs_diff(bx), az.abs_diff(bz));
        match (dx, dz) {
            (0, 0) | (1, 0) | (0, 1) => true,
            (1, 1) => self.navigable[self.index(bx, az)] || self.navigable[self.index(ax, bz)],
            _ => false,
        }
    }

    /// Connected component (4-neighbour) of a cell, `None` if it is not navigable.
    pub fn component_of(&self, i: usize) -> Option<u32> {
        self.component
            .get(i)
            .copied()
            .filter(|&c| c != NO_COMPONENT)
    }
    /// Connected component of the cell containing `(x, z)`.
    pub fn component_at(&self, x: f32, z: f32) -> Option<u32> {
        self.index_of(x, z).and_then(|i| self.component_of(i))
    }
    /// Number of connected components.
    pub fn component_count(&self) -> usize {
        self.component_sizes.len()
    }
    /// Number of cells of a component (0 for an unknown label).
    pub fn component_size(&self, c: u32) -> usize {
        self.component_sizes.get(c as usize).copied().unwrap_or(0)
    }
    /// Label of the largest connected component (lowest label on ties), `None` if nothing is
    /// navigable.
    pub fn largest_component(&self) -> Option<u32> {
        let mut best: Option<(usize, u32)> = None;
        for (c, &s) in self.component_sizes.iter().enumerate() {
            if best.is_none_or(|(bs, _)| s > bs) {
                best = Some((s, c as u32));
            }
        }
        best.map(|(_, c)| c)
    }

    /// Centre of the navigable cell nearest to `(x, z)` (restricted to a component if given),
    /// `None` if there is none. Ties go to the lowest index.
    pub fn snap_to_navigable(
        &self,
        x: f32,
        z: f32,
        component: Option<u32>,
    ) -> Option<Vector2<f32>> {
        let p = Vector2::new(x, z);
        let ok = |i: usize| match component {
            Some(c) => self.component[i] == c,
            None => self.navigable[i],
        };
        if let Some(i) = self.index_of(x, z)
            && ok(i)
        {
            return Some(self.center_of(i));
        }
        // Search rings of growing Chebyshev radius around the (clamped) cell; once a hit is
        // found, rings up to √2 × that radius may still hold a closer cell.
        let cx = (((x - self.origin[0]) / self.cell).floor() as i64).clamp(0, self.nx as i64 - 1);
        let cz = (((z - self.origin[1]) / self.cell).floor() as i64).clamp(0, self.nz as i64 - 1);
        let max_r = self.nx.max(self.nz) as i64;
        let mut best: Option<(f32, usize)> = None;
        let mut stop_at = max_r;
        let mut r = 0i64;
        while r <= stop_at {
            for iz in (cz - r)..=(cz + r) {
                if iz < 0 || iz >= self.nz as i64 {
                    continue;
                }
                let edge = iz == cz - r || iz == cz + r;
                let xs: Vec<i64> = if edge {
                    ((cx - r)..=(cx + r)).collect()
                } else {
                    vec![cx - r, cx + r]
                };
                for ix in xs {
                    if ix < 0 || ix >= self.nx as i64 {
                        continue;
                    }
                    let i = self.index(ix as usize, iz as usize);
                    if ok(i) {
                        let d = (self.center_of(i) - p).norm();
                        if best.is_none_or(|(bd, bi)| d < bd || (d == bd && i < bi)) {
                            best = Some((d, i));
                        }
                    }
                }
            }
            if best.is_some() && stop_at == max_r {
                stop_at = ((r as f32) * std::f32::consts::SQRT_2).ceil() as i64 + 1;
            }
            r += 1;
        }
        best.map(|(_, i)| self.center_of(i))
    }
}
