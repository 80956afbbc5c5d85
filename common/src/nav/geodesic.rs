//! Geodesic distances on a [`NavGrid`]: [`DistanceField`]s to goal cells, shortest paths, and
//! the goal regions of object instances ([`InstanceGoal`]).
//!
//! Fields are exact 8-neighbour Dijkstra distances (edge cost one cell, diagonal √2 cells; a
//! diagonal edge needs both cells beside it navigable), so they slightly over-estimate the
//! true shortest path (by at most ~8 %, at 22.5° to the axes). Unreachable cells hold
//! `+∞`.

use super::{SUCCESS_DISTANCE, grid::NavGrid};
use crate::geom::OrientedBox;
use crate::labels::Category;
use crate::scene::Object;
use nalgebra::Vector2;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Geodesic distance (metres) from every grid cell to a set of sources.
#[derive(Debug, Clone, PartialEq)]
pub struct DistanceField {
    origin: [f32; 2],
    cell: f32,
    nx: usize,
    nz: usize,
    dist: Vec<f32>,
}

/// The offsets `(dx, dz)` of the 8 neighbours; the first 4 are the edge neighbours.
const NEIGHBOURS: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

/// Total order on non-negative finite floats via their bit patterns.
fn key(d: f32) -> u32 {
    d.to_bits()
}

impl DistanceField {
    /// Field of geodesic distances to the nearest of `goals` (row-major cell indices; cells
    /// that are not navigable are ignored).
    pub fn from_goals(grid: &NavGrid, goals: &[usize]) -> DistanceField {
        let sources: Vec<(usize, f32)> = goals.iter().map(|&g| (g, 0.0)).collect();
        Self::from_sources(grid, &sources)
    }

    /// Field of `min over sources s of (initial cost of s + geodesic distance to s)`.
    ///
    /// Sources that are not navigable, or whose cost is negative or not finite, are ignored.
    pub fn from_sources(grid: &NavGrid, sources: &[(usize, f32)]) -> DistanceField {
        let (nx, nz) = (grid.nx(), grid.nz());
        let cell = grid.cell_size();
        let diag = cell * std::f32::consts::SQRT_2;
        // Work on a copy padded by one blocked cell on every side: no bounds checks inside.
        let w = nx + 2;
        let mut free = vec![false; w * (nz + 2)];
        for iz in 0..nz {
            for ix in 0..nx {
                free[(iz + 1) * w + ix + 1] = grid.is_navigable_index(iz * nx + ix);
            }
        }
        let pad = |i: usize| (i / nx + 1) * w + i % nx + 1;
        let mut dist = vec![f32::INFINITY; free.len()];
        // Heap entries pack (distance bits, padded index) into one u64: distances are
        // non-negative floats, whose bit patterns order like the values.
        let mut heap = BinaryHeap::new();
        for &(s, c) in sources {
            if s < nx * nz && grid.is_navigable_index(s) && c >= 0.0 && c.is_finite() {
                let p = pad(s);
                if c < dist[p] {
                    dist[p] = c;
                    heap.push(Reverse((u64::from(key(c)) << 32) | p as u64));
                }
            }
        }
        let edges = [1isize, -1, w as isize, -(w as isize)];
        while let Some(Reverse(entry)) = heap.pop() {
            let i = (entry & 0xffff_ffff) as usize;
            let d = f32::from_bits((entry >> 32) as u32);
            if d > dist[i] {
                continue;
            }
            let mut relax = |j: usize, step: f32, dist: &mut Vec<f32>| {
                let nd = d + step;
                if nd < dist[j] {
                    dist[j] = nd;
                    heap.push(Reverse((u64::from(key(nd)) << 32) | j as u64));
                }
            };
            for e in edges {
                let j = i.wrapping_add_signed(e);
                if free[j] {
                    relax(j, cell, &mut dist);
                }
            }
            // Diagonals: both cells beside the edge must be free.
            for (ex, ez) in [
                (1isize, w as isize),
                (1, -(w as isize)),
                (-1, w as isize),
                (-1, -(w as isize)),
            ] {
                let (a, b) = (i.wrapping_add_signed(ex), i.wrapping_add_signed(ez));
                let j = i.wrapping_add_signed(ex + ez);
                if free[j] && free[a] && free[b] {
                    relax(j, diag, &mut dist);
                }
            }
        }
        let mut out = vec![f32::INFINITY; nx * nz];
        for iz in 0..nz {
            out[iz * nx..(iz + 1) * nx]
                .copy_from_slice(&dist[(iz + 1) * w + 1..(iz + 1) * w + 1 + nx]);
        }
        DistanceField {
            origin: grid.origin(),
            cell,
            nx,
            nz,
            dist: out,
        }
    }

    /// Field to the success region of some instances: the union of their
    /// [`InstanceGoal::success_cells`].
    pub fn to_success_region(grid: &NavGrid, instances: &[InstanceGoal]) -> DistanceField {
        let mut goals: Vec<usize> = instances
            .iter()
            .flat_map(|inst| inst.success_cells(grid))
            .collect();
        goals.sort_unstable();
        goals.dedup();
        Self::from_goals(grid, &goals)
    }

    /// Geodesic distance to the centre of an instance, as the episode sampler's legality rule
    /// uses it: `min over boundary cells b of (geodesic distance to b + |b − centre|)`, the
    /// boundary cells being the navigable cells nearest to the instance's footprint (within two
    /// cells of the closest navigable footprint distance found within
    /// `radius + SUCCESS_DISTANCE + 1 m` of the centre). By the triangle inequality this is
    /// never below the Euclidean distance to the centre. `+∞` everywhere if no navigable cell
    /// is near the instance.
    pub fn to_instance_center(grid: &NavGrid, inst: &InstanceGoal) -> DistanceField {
        let search = inst.radius + SUCCESS_DISTANCE + 1.0;
        let near: Vec<(usize, f32)> = inst
            .cells_within(grid, search)
            .into_iter()
            .map(|i| {
                let c = grid.center_of(i);
                (i, inst.footprint_distance(c.x, c.y))
            })
            .collect();
        let dmin = near.iter().map(|&(_, d)| d).fold(f32::INFINITY, f32::min);
        let band = dmin + 2.0 * grid.cell_size();
        let sources: Vec<(usize, f32)> = near
            .into_iter()
            .filter(|&(_, d)| d <= band)
            .map(|(i, _)| (i, (grid.center_of(i) - inst.center).norm()))
            .collect();
        Self::from_sources(grid, &sources)
    }

    /// Distance at a cell (row-major index), `+∞` out of range or unreachable.
    pub fn at_index(&self, i: usize) -> f32 {
        self.dist.get(i).copied().unwrap_or(f32::INFINITY)
    }

    /// Raw distances, row-major (`z` rows of `x` cells).
    pub fn values(&self) -> &[f32] {
        &self.dist
    }

    fn index_of(&self, x: f32, z: f32) -> Option<(i64, i64)> {
        let fx = (x - self.origin[0]) / self.cell;
        let fz = (z - self.origin[1]) / self.cell;
        if !(fx >= 0.0 && fz >= 0.0) {
            return None;
        }
        let (ix, iz) = (fx as i64, fz as i64);
        (ix < self.nx as i64 && iz < self.nz as i64).then_some((ix, iz))
    }

    fn get(&self, ix: i64, iz: i64) -> f32 {
        if ix < 0 || iz < 0 || ix >= self.nx as i64 || iz >= self.nz as i64 {
            f32::INFINITY
        } else {
            self.dist[iz as usize * self.nx + ix as usize]
        }
    }

    fn center(&self, ix: i64, iz: i64) -> Vector2<f32> {
        Vector2::new(
            self.origin[0] + (ix as f32 + 0.5) * self.cell,
            self.origin[1] + (iz as f32 + 0.5) * self.cell,
        )
    }

    /// Geodesic distance at a world floor point: bilinear between the 4 surrounding cell
    /// centres when all are reachable, otherwise the best of `field + straight distance` over
    /// the reachable cells of the 3×3 block around the point; `+∞` if none is reachable.
    pub fn distance_at(&self, x: f32, z: f32) -> f32 {
        let Some((cx, cz)) = self.index_of(x, z) else {
            return f32::INFINITY;
        };
        let fx = (x - self.origin[0]) / self.cell - 0.5;
        let fz = (z - self.origin[1]) / self.cell - 0.5;
        let (x0, z0) = (fx.floor() as i64, fz.floor() as i64);
        let (tx, tz) = (fx - x0 as f32, fz - z0 as f32);
        let v = [
            self.get(x0, z0),
            self.get(x0 + 1, z0),
            self.get(x0, z0 + 1),
            self.get(x0 + 1, z0 + 1),
        ];
        if v.iter().all(|d| d.is_finite()) {
            return (1.0 - tz) * ((1.0 - tx) * v[0] + tx * v[1])
                + tz * ((1.0 - tx) * v[2] + tx * v[3]);
        }
        let p = Vector2::new(x, z);
        let mut best = f32::INFINITY;
        for dz in -1..=1 {
            for dx in -1..=1 {
                let d = self.get(cx + dx, cz + dz);
                if d.is_finite() {
                    best = best.min(d + (self.center(cx + dx, cz + dz) - p).norm());
                }
            }
        }
        best
    }

    /// Shortest path from a world point to the field's sources by steepest descent over the
    /// 8 neighbours: `from`, then the centres of the cells visited, ending at a source cell.
    /// `None` if `from` is outside the grid or unreachable.
    pub fn shortest_path(&self, grid: &NavGrid, from: Vector2<f32>) -> Option<Vec<Vector2<f32>>> {
        let mut i = grid.index_of(from.x, from.y)?;
        if !self.at_index(i).is_finite() {
            return None;
        }
        let mut path = vec![from, grid.center_of(i)];
        loop {
            let (ix, iz) = grid.coords(i);
            let mut best = (self.at_index(i), i);
            for (n, &(dx, dz)) in NEIGHBOURS.iter().enumerate() {
                let (jx, jz) = (ix as i64 + dx, iz as i64 + dz);
                if jx < 0 || jz < 0 || jx >= grid.nx() as i64 || jz >= grid.nz() as i64 {
                    continue;
                }
                let j = grid.index(jx as usize, jz as usize);
                if n >= 4 {
                    let a = grid.index(jx as usize, iz);
                    let b = grid.index(ix, jz as usize);
                    if !grid.is_navigable_index(a) || !grid.is_navigable_index(b) {
                        continue;
                    }
                }
                let d = self.at_index(j);
                if d < best.0 {
                    best = (d, j);
                }
            }
            if best.1 == i {
                break;
            }
            i = best.1;
            path.push(grid.center_of(i));
        }
        Some(path)
    }

    /// [`shortest_path`](Self::shortest_path) shortened by line of sight ("string pulling"):
    /// from each kept point, the path jumps to the last of the following points reachable in
    /// a straight walkable line ([`straight_line_walkable`]). Its length approximates the
    /// any-angle geodesic distance, which the 8-neighbour field over-estimates by up to ~8 %.
    pub fn smoothed_path(&self, grid: &NavGrid, from: Vector2<f32>) -> Option<Vec<Vector2<f32>>> {
        let raw = self.shortest_path(grid, from)?;
        let mut out = vec![raw[0]];
        let mut i = 0;
        while i + 1 < raw.len() {
            let mut j = i + 1;
            while j + 1 < raw.len() && straight_line_walkable(grid, raw[i], raw[j + 1]) {
                j += 1;
            }
            out.push(raw[j]);
            i = j;
        }
        Some(out)
    }
}

/// One object instance as a navigation goal: its footprint, centre and radius.
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceGoal {
    /// Instance id in the house.
    pub instance_id: u32,
    /// Category of the instance.
    pub category: Category,
    /// Parts of the instance (their footprints make the instance's footprint).
    pub parts: Vec<OrientedBox>,
    /// Centre `(x, z)`: the centre of the bounding rectangle of all part footprints.
    pub center: Vector2<f32>,
    /// Radius: the largest distance from the centre to a footprint corner of a part.
    pub radius: f32,
}

impl InstanceGoal {
    /// Goal of an object (`None` if the object has no parts).
    pub fn from_object(obj: &Object) -> Option<InstanceGoal> {
        let corners: Vec<Vector2<f32>> = obj.parts.iter().flat_map(|p| p.footprint()).collect();
        if corners.is_empty() {
            return None;
        }
        let (mut lo, mut hi) = (corners[0], corners[0]);
        for c in &corners {
            lo = lo.inf(c);
            hi = hi.sup(c);
        }
        let center = (lo + hi) * 0.5;
        let radius = corners
            .iter()
            .map(|c| (c - center).norm())
            .fold(0.0, f32::max);
        Some(InstanceGoal {
            instance_id: obj.instance_id,
            category: obj.category,
            parts: obj.parts.clone(),
            center,
            radius,
        })
    }

    /// Goals of all instances of a category in a house, in instance order.
    pub fn of_category(house: &crate::scene::House, category: Category) -> Vec<InstanceGoal> {
        house
            .instances_of(category)
            .filter_map(InstanceGoal::from_object)
            .collect()
    }

    /// Floor-plane distance from `(x, z)` to the instance's footprint (closest part, 0 inside).
    pub fn footprint_distance(&self, x: f32, z: f32) -> f32 {
        self.parts
            .iter()
            .map(|p| p.footprint_distance(x, z))
            .fold(f32::INFINITY, f32::min)
    }

    /// The instance's success region: navigable cells whose centre is within
    /// [`SUCCESS_DISTANCE`] of a part's footprint *and* has a floor-plane line of sight
    /// ([`NavGrid::line_of_sight`]) to the closest point of that footprint. Without the
    /// sight rule cells behind a wall (1 m from a shower on its other side) would be goals the
    /// visibility rule of success can never accept.
    pub fn success_cells(&self, grid: &NavGrid) -> Vec<usize> {
        let skip = grid.cell_size() * 1.5;
        self.cells_within(grid, SUCCESS_DISTANCE)
            .into_iter()
            .filter(|&i| {
                let c = grid.center_of(i);
                self.parts.iter().any(|p| {
                    p.footprint_distance(c.x, c.y) <= SUCCESS_DISTANCE
                        && grid.line_of_sight(c, closest_footprint_point(p, c), skip)
                })
            })
            .collect()
    }

    /// Navigable cells whose centre is within `d` metres of the footprint, ascending.
    pub fn cells_within(&self, grid: &NavGrid, d: f32) -> Vec<usize> {
        let mut out = Vec::new();
        for part in &self.parts {
            let r = part.footprint_rect();
            let o = grid.origin();
            let c = grid.cell_size();
            let x0 = ((r.min[0] - d - o[0]) / c).floor().max(0.0) as usize;
            let z0 = ((r.min[1] - d - o[1]) / c).floor().max(0.0) as usize;
            let x1 = (((r.max[0] + d - o[0]) / c).ceil().max(0.0) as usize).min(grid.nx());
            let z1 = (((r.max[1] + d - o[1]) / c).ceil().max(0.0) as usize).min(grid.nz());
            for iz in z0..z1 {
                for ix in x0..x1 {
                    let i = grid.index(ix, iz);
                    if grid.is_navigable_index(i) {
                        let p = grid.cell_center(ix, iz);
                        if part.footprint_distance(p.x, p.y) <= d {
                            out.push(i);
                        }
                    }
                }
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }
}

/// Closest point of a box's footprint to the floor point `p` (`p` itself inside).
pub fn closest_footprint_point(b: &OrientedBox, p: Vector2<f32>) -> Vector2<f32> {
    let (c, s) = (b.yaw.cos(), b.yaw.sin());
    let (dx, dz) = (p.x - b.center[0], p.y - b.center[2]);
    // World -> local (inverse of local x -> (c, -s), local z -> (s, c)).
    let lx = (c * dx - s * dz).clamp(-b.half[0], b.half[0]);
    let lz = (s * dx + c * dz).clamp(-b.half[2], b.half[2]);
    Vector2::new(b.center[0] + c * lx + s * lz, b.center[2] - s * lx + c * lz)
}

/// Whether the agent can walk the straight segment `a → b`: sampled every
/// [`SUB_STEP`](super::SUB_STEP), each move between consecutive samples passes
/// [`NavGrid::can_step`] (the motion model's own test).
pub fn straight_line_walkable(grid: &NavGrid, a: Vector2<f32>, b: Vector2<f32>) -> bool {
    let len = (b - a).norm();
    let n = (len / super::SUB_STEP).ceil().max(1.0) as usize;
    let Some(mut prev) = grid.index_of(a.x, a.y) else {
        return false;
    };
    for k in 1..=n {
        let p = a + (b - a) * (k as f32 / n as f32);
        match grid.index_of(p.x, p.y) {
            Some(c) if grid.can_step(prev, c) => prev = c,
            _ => return false,
        }
    }
    true
}

/// Length of a polyline.
pub fn path_length(path: &[Vector2<f32>]) -> f32 {
    path.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}
