//! The frontier agent's persistent allocentric map: a square grid of the floor plane centred
//! on the episode's start, filled from every observation's point cloud.
//!
//! A cell is *unknown* until a point lands in it; *obstacle* once a non-floor point between
//! [`BODY_Y_MIN`] and [`BODY_Y_MAX`] above the floor lands in it (the agent's body would hit
//! it); *free* when it has floor points (or points below the body) and no obstacle point, or
//! when the agent stood on it. A cell is a *target* cell once a point of the goal category
//! lands in it. Counters of obstacles and targets within a radius are kept incrementally, so
//! inflation and goal regions cost nothing per step.

use crate::agents::Percept;
use sscnav_common::labels::Category;
use sscnav_common::mapping::{MapConfig, PixelLabels, PointCloud, Projector};
use sscnav_common::nav::{BODY_Y_MAX, BODY_Y_MIN};

/// What the map knows about a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    /// Nothing seen.
    Unknown,
    /// Floor, nothing in the way.
    Free,
    /// Something the body would hit.
    Obstacle,
}

/// The allocentric map.
#[derive(Debug, Clone)]
pub struct GlobalMap {
    n: usize,
    cell_m: f32,
    origin: [f32; 2],
    floor_y: f32,
    floor_hits: Vec<u16>,
    obstacle_hits: Vec<u16>,
    visited: Vec<bool>,
    target: Vec<bool>,
    /// Highest category seen per cell (for pictures), `u8::MAX` = none.
    label: Vec<u8>,
    top: Vec<f32>,
    near_obstacle: Vec<u16>,
    near_target: Vec<u16>,
    inflate_cells: i64,
    goal_cells: i64,
    goal: Category,
}

impl GlobalMap {
    /// A map of `n × n` cells of `cell_m` metres centred on `(x, z)`, for the goal `goal`:
    /// obstacles inflate by `inflate_m`, target cells make goal regions of `goal_radius_m`.
    pub fn new(
        center: [f32; 2],
        floor_y: f32,
        n: usize,
        cell_m: f32,
        inflate_m: f32,
        goal_radius_m: f32,
        goal: Category,
    ) -> GlobalMap {
        let half = 0.5 * n as f32 * cell_m;
        GlobalMap {
            n,
            cell_m,
            origin: [center[0] - half, center[1] - half],
            floor_y,
            floor_hits: vec![0; n * n],
            obstacle_hits: vec![0; n * n],
            visited: vec![false; n * n],
            target: vec![false; n * n],
            label: vec![u8::MAX; n * n],
            top: vec![f32::NEG_INFINITY; n * n],
            near_obstacle: vec![0; n * n],
            near_target: vec![0; n * n],
            inflate_cells: (inflate_m / cell_m).ceil() as i64,
            goal_cells: (goal_radius_m / cell_m).floor() as i64,
            goal,
        }
    }

    /// Add one observation: its points projected by `projector` (through `cloud`, a reused
    /// buffer) with the percept's labels, and the agent's own footprint (`visited_radius_m`)
    /// marked free. A frame that cannot be projected is logged and skipped.
    pub fn integrate(
        &mut self,
        projector: &Projector,
        cloud: &mut PointCloud,
        percept: &Percept<'_>,
        visited_radius_m: f32,
    ) {
        let pose = percept.obs.pose;
        let labels = PixelLabels::Categories(percept.labels);
        let cfg = MapConfig::default_preset();
        match projector.project(&pose, &percept.obs.depth, labels, &cfg, cloud) {
            Ok(()) => {
                for i in 0..cloud.len() {
                    if let Some((p, c)) = cloud.point(i) {
                        self.add_point(p, c);
                    }
                }
            }
            Err(e) => tracing::warn!("observation not mapped: {e}"),
        }
        self.mark_visited(pose.position[0], pose.position[2], visited_radius_m);
    }

    /// Cells per side.
    pub fn n(&self) -> usize {
        self.n
    }
    /// Cell side, metres.
    pub fn cell_m(&self) -> f32 {
        self.cell_m
    }
    /// Number of cells.
    pub fn len(&self) -> usize {
        self.n * self.n
    }
    /// Whether the map has no cells.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Cell index of a world floor point, `None` outside the map.
    pub fn index_of(&self, x: f32, z: f32) -> Option<usize> {
        let u = (x - self.origin[0]) / self.cell_m;
        let v = (z - self.origin[1]) / self.cell_m;
        let n = self.n as f32;
        (u >= 0.0 && v >= 0.0 && u < n && v < n).then(|| v as usize * self.n + u as usize)
    }

    /// `(ix, iz)` of a cell index.
    pub fn coords(&self, i: usize) -> (usize, usize) {
        (i % self.n, i / self.n)
    }

    /// World `(x, z)` of a cell centre.
    pub fn center_of(&self, i: usize) -> [f32; 2] {
        let (ix, iz) = self.coords(i);
        [
            self.origin[0] + (ix as f32 + 0.5) * self.cell_m,
            self.origin[1] + (iz as f32 + 0.5) * self.cell_m,
        ]
    }

    /// State of a cell.
    pub fn state(&self, i: usize) -> CellState {
        if self.obstacle_hits[i] > 0 {
            CellState::Obstacle
        } else if self.floor_hits[i] > 0 || self.visited[i] {
            CellState::Free
        } else {
            CellState::Unknown
        }
    }

    /// Whether an obstacle lies within the inflation radius of the cell.
    pub fn inflated(&self, i: usize) -> bool {
        self.near_obstacle[i] > 0
    }

    /// Whether a target cell lies within the goal radius of the cell.
    pub fn near_target(&self, i: usize) -> bool {
        self.near_target[i] > 0
    }

    /// Whether a point of the goal category landed in the cell.
    pub fn is_target(&self, i: usize) -> bool {
        self.target[i]
    }

    /// Indices of all target cells.
    pub fn target_cells(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.len()).filter(|&i| self.target[i])
    }

    /// Highest category seen in a cell.
    pub fn label(&self, i: usize) -> Option<Category> {
        Category::from_channel(self.label[i] as usize)
    }

    /// 4-neighbours of a cell inside the map.
    pub fn neighbours4(&self, i: usize) -> impl Iterator<Item = usize> + use<> {
        let (n, (ix, iz)) = (self.n, self.coords(i));
        [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)]
            .into_iter()
            .filter_map(move |(dx, dz)| {
                let (jx, jz) = (ix as i64 + dx, iz as i64 + dz);
                (jx >= 0 && jz >= 0 && jx < n as i64 && jz < n as i64)
                    .then(|| jz as usize * n + jx as usize)
            })
    }

    /// Set `mask[j]` for every cell `j` whose centre lies within `radius_m` metres of the
    /// centre of cell `i` (a region given up by the frontier agent or the waypoint executor);
    /// a mask of another length is left alone.
    pub fn mark_within(&self, i: usize, radius_m: f32, mask: &mut [bool]) {
        if i >= self.len() || mask.len() != self.len() {
            return;
        }
        let c = self.center_of(i);
        let r = (radius_m / self.cell_m).ceil() as i64;
        self.for_disk(i, r, |j| {
            let p = self.center_of(j);
            if (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) <= radius_m * radius_m {
                mask[j] = true;
            }
        });
    }

    fn for_disk(&self, i: usize, r: i64, mut f: impl FnMut(usize)) {
        let (ix, iz) = self.coords(i);
        for dz in -r..=r {
            for dx in -r..=r {
                if dx * dx + dz * dz > r * r {
                    continue;
                }
                let (jx, jz) = (ix as i64 + dx, iz as i64 + dz);
                if jx >= 0 && jz >= 0 && jx < self.n as i64 && jz < self.n as i64 {
                    f(jz as usize * self.n + jx as usize);
                }
            }
        }
    }

    fn add_obstacle(&mut self, i: usize) {
        if self.obstacle_hits[i] == 0 {
            let mut cells = Vec::new();
            self.for_disk(i, self.inflate_cells, |j| cells.push(j));
            for j in cells {
                self.near_obstacle[j] = self.near_obstacle[j].saturating_add(1);
            }
        }
        self.obstacle_hits[i] = self.obstacle_hits[i].saturating_add(1);
    }

    fn add_target(&mut self, i: usize) {
        if !self.target[i] {
            self.target[i] = true;
            let mut cells = Vec::new();
            self.for_disk(i, self.goal_cells, |j| cells.push(j));
            for j in cells {
                self.near_target[j] = self.near_target[j].saturating_add(1);
            }
        }
    }

    /// Add one world point of a category.
    pub fn add_point(&mut self, p: [f32; 3], category: Category) {
        let Some(i) = self.index_of(p[0], p[2]) else {
            return;
        };
        let h = p[1] - self.floor_y;
        if h > self.top[i] {
            self.top[i] = h;
            self.label[i] = category as u8;
        }
        if category == self.goal {
            self.add_target(i);
        }
        let blocks = category != Category::Floor && (BODY_Y_MIN..=BODY_Y_MAX).contains(&h);
        if blocks {
            self.add_obstacle(i);
        } else {
            self.floor_hits[i] = self.floor_hits[i].saturating_add(1);
        }
    }

    /// Mark the cells within `radius_m` of where the agent stands as free of the unknown.
    pub fn mark_visited(&mut self, x: f32, z: f32, radius_m: f32) {
        let Some(i) = self.index_of(x, z) else {
            return;
        };
        let r = (radius_m / self.cell_m).floor() as i64;
        let mut cells = Vec::new();
        self.for_disk(i, r, |j| cells.push(j));
        for j in cells {
            self.visited[j] = true;
        }
    }

    /// Whether a free cell borders an unknown cell.
    pub fn is_frontier(&self, i: usize) -> bool {
        self.state(i) == CellState::Free
            && self
                .neighbours4(i)
                .any(|j| self.state(j) == CellState::Unknown)
    }
}
