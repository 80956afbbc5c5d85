//! The agent-centric semantic top-down map of the paper (III-A): point clouds from depth
//! frames, the last few frames aggregated in the current pose, and the ground-truth map of the
//! same window from the house geometry.
//!
//! # The window
//! A map is a square of [`MapConfig::size_m`] metres (6 m) split into
//! [`MapConfig::cells`]² cells, centred on the agent and aligned with its heading: the agent
//! stands at the centre, row 0 is the far edge ahead of it, column 0 the far edge to its left.
//! With half size `a = size_m / 2` and cell size `s = size_m / cells`, cell `(row, col)`
//! covers the agent-frame coordinates (see [`Pose::world_to_agent`](crate::geom::Pose::world_to_agent))
//!
//! - forward ∈ `[a − (row + 1)·s, a − row·s)`,
//! - right ∈ `[−a + col·s, −a + (col + 1)·s)`,
//!
//! that is `col = ⌊(right + a) / s⌋` and `row = cells − 1 − ⌊(forward + a) / s⌋`; points
//! outside `[−a, a)` on either axis are outside the map. [`AgentWindow`] does this arithmetic.
//!
//! # What is projected
//! A point is projected if its category [`is_projected`](crate::labels::Category::is_projected)
//! (not ceiling, not misc) and its height `y` satisfies
//! `floor − FLOOR_TOLERANCE_M ≤ y ≤ floor + max_height`, where `floor` is the agent's standing
//! floor `pose.position[1]`. The paper removes points "lower than the floor"; the tolerance
//! keeps the floor itself (rendered at `y ≈ floor` up to rounding) so floors are projected as
//! `floor`. Pixels without depth (0 = no hit) or without a label are skipped. In every cell the
//! highest point wins; the map keeps its label and its height above the floor.
//!
//! # Ground truth
//! [`ground_truth_map`] labels each cell with the highest box part covering its **centre**
//! (the agreed definition, for pictures). Observed maps bin surface points, so a wall face
//! lands in the cell next to the wall's centre line: against the centre rule they agree on
//! about 86–94 % of observed cells at 64², the difference being one-cell aliasing at every
//! edge. [`CellRule::Overlap`] (a part counts in every cell its footprint overlaps) is what an
//! all-seeing agent would project; observed maps agree with it on 98–100 % of their cells, so
//! checks (and completion targets, if taken from geometry) should use it.
//!
//! # Speed
//! [`aggregate_reference`] is the definition, point by point. What agents use,
//! [`EgoMapper::map_into`] (and [`aggregate`]), gives the same map to the bit in a fraction of
//! the time: every point gets one `u64` key when its frame is pushed (height, then frame and
//! pixel order for ties, then label), so "highest wins" becomes an order-free integer `max`;
//! chunks of points carry bounding boxes that let whole chunks skip the per-point window tests
//! or be skipped; the cell index pass is vectorised and the scatter runs in four interleaved
//! streams with 16-bit indices (no bounds checks) up to 255² cells. Projection is a row-wise
//! vectorised pass with per-column / per-row ray coefficients precomputed. The loops are
//! compiled for AVX-512, AVX2 and the baseline and chosen at run time (`simd`); all give the
//! same bits. No allocation once warm. `actor bench map` measures it beside rendering.
//!
//! # Modules
//! - [`cloud`]: [`PointCloud`] from a depth frame and per-pixel labels;
//! - [`ego`]: [`EgoMapper`], the last `history` frames re-projected into the current pose;
//!   [`aggregate`] and [`aggregate_reference`];
//! - `binning` (private): the fast path of [`aggregate`]; `simd` (private): run-time choice
//!   of compiled code;
//! - [`ground_truth`]: [`ground_truth_map`] from the house boxes;
//! - [`mod@bench`]: the mapping benchmark behind `actor bench map`.

pub mod bench;
mod binning;
pub mod cloud;
pub mod ego;
pub mod ground_truth;
pub(crate) mod simd;
mod topdown;

pub use cloud::{PixelLabels, PointCloud, Projector};
pub use ego::{EgoMapper, aggregate, aggregate_reference};
pub use ground_truth::{CellRule, ground_truth_map, ground_truth_map_with};
pub use topdown::TopDownMap;

use crate::geom::{self, Pose};

/// Points lower than the standing floor by more than this (metres) are dropped; points between
/// `floor − FLOOR_TOLERANCE_M` and the floor are kept, so the floor itself is projected.
pub const FLOOR_TOLERANCE_M: f32 = 0.05;

/// Largest supported [`MapConfig::cells`] (cell indices must stay exact in f32 arithmetic).
pub const MAX_CELLS: usize = 2048;

/// Errors of map making: bad configurations and buffers that do not match the camera.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MappingError {
    /// A [`MapConfig`] field is out of range.
    #[error("map config field `{field}` is {found}, expected {expected}")]
    Config {
        /// Field name.
        field: &'static str,
        /// Value found.
        found: String,
        /// What was expected.
        expected: &'static str,
    },
    /// A per-pixel buffer does not have one value per camera pixel.
    #[error("`{field}` has {found} values, expected {expected} (one per pixel of the camera)")]
    BufferSize {
        /// Buffer name (`depth`, `labels`, `instance`).
        field: &'static str,
        /// Camera width × height.
        expected: usize,
        /// Length found.
        found: usize,
    },
}

/// Size and contents of the agent-centric map.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MapConfig {
    /// Cells per side (the map is `cells × cells`).
    pub cells: usize,
    /// Side of the square window in metres (the paper: 6 m).
    pub size_m: f32,
    /// Highest point kept, in metres above the standing floor (the paper: 1.55 m).
    pub max_height: f32,
    /// Number of most recent frames aggregated (the paper: 5).
    pub history: usize,
}

impl Default for MapConfig {
    fn default() -> Self {
        MapConfig::default_preset()
    }
}

impl MapConfig {
    /// The default run's map: 64 × 64 cells over 6 m, 1.55 m, 5 frames.
    pub fn default_preset() -> MapConfig {
        MapConfig {
            cells: 64,
            size_m: 6.0,
            max_height: 1.55,
            history: 5,
        }
    }

    /// The paper's map: 128 × 128 cells over 6 m, 1.55 m, 5 frames.
    pub fn paper() -> MapConfig {
        MapConfig {
            cells: 128,
            ..MapConfig::default_preset()
        }
    }

    /// Side of one cell in metres.
    pub fn cell_m(&self) -> f32 {
        self.size_m / self.cells as f32
    }

    /// Check that every field is in range.
    pub fn validate(&self) -> Result<(), MappingError> {
        let bad = |field, found: String, expected| {
            Err(MappingError::Config {
                field,
                found,
                expected,
            })
        };
        if self.cells == 0 || self.cells > MAX_CELLS {
            return bad("cells", self.cells.to_string(), "1..=2048");
        }
        if !(self.size_m.is_finite() && self.size_m > 0.0) {
            return bad(
                "size_m",
                self.size_m.to_string(),
                "a positive number of metres",
            );
        }
        if !(self.max_height.is_finite() && self.max_height > 0.0) {
            return bad(
                "max_height",
                self.max_height.to_string(),
                "a positive number of metres",
            );
        }
        if self.history == 0 {
            return bad("history", self.history.to_string(), "at least 1 frame");
        }
        Ok(())
    }
}

/// The map window of one agent pose: world → agent-frame → cell arithmetic (see the
/// [module documentation](self) for the exact cell bounds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentWindow {
    /// Agent position on the floor plane `(x, z)`.
    pub origin: [f32; 2],
    /// Agent's right direction on the floor plane `(x, z)`.
    pub right: [f32; 2],
    /// Agent's forward direction on the floor plane `(x, z)`.
    pub forward: [f32; 2],
    /// Standing floor height `y`.
    pub floor: f32,
    /// Half the window side in metres.
    pub half: f32,
    /// Cell side in metres.
    pub cell: f32,
    /// Cells per side.
    pub cells: usize,
}

impl AgentWindow {
    /// Window of `cfg` around a pose.
    pub fn new(pose: &Pose, cfg: &MapConfig) -> AgentWindow {
        let f = geom::forward(pose.heading);
        let r = geom::right(pose.heading);
        AgentWindow {
            origin: [pose.position[0], pose.position[2]],
            right: [r.x, r.z],
            forward: [f.x, f.z],
            floor: pose.position[1],
            half: 0.5 * cfg.size_m,
            cell: cfg.cell_m(),
            cells: cfg.cells,
        }
    }

    /// Agent-frame `(right, forward)` metres of a world floor point `(x, z)`.
    #[inline]
    pub fn to_agent(&self, x: f32, z: f32) -> (f32, f32) {
        let dx = x - self.origin[0];
        let dz = z - self.origin[1];
        (
            dx * self.right[0] + dz * self.right[1],
            dx * self.forward[0] + dz * self.forward[1],
        )
    }

    /// Cell `(row, col)` of an agent-frame point, `None` outside the window.
    ///
    /// In f32: `u = (right + half) · (1 / cell)`, `v = (forward + half) · (1 / cell)`,
    /// inside iff both lie in `[0, cells)`, then `col = ⌊u⌋`, `row = cells − 1 − ⌊v⌋`. The
    /// aggregation kernels evaluate exactly these operations, so they agree with it to the bit.
    #[inline]
    pub fn cell_of_agent(&self, right: f32, forward: f32) -> Option<(usize, usize)> {
        let n = self.cells as f32;
        let inv = 1.0 / self.cell;
        let u = (right + self.half) * inv;
        let v = (forward + self.half) * inv;
        // `!(a && b)` form so NaN lands outside.
        if !(u >= 0.0 && u < n && v >= 0.0 && v < n) {
            return None;
        }
        let col = (u as usize).min(self.cells - 1);
        let row = self.cells - 1 - (v as usize).min(self.cells - 1);
        Some((row, col))
    }

    /// Cell `(row, col)` of a world floor point `(x, z)`, `None` outside the window.
    #[inline]
    pub fn cell_of_world(&self, x: f32, z: f32) -> Option<(usize, usize)> {
        let (r, f) = self.to_agent(x, z);
        self.cell_of_agent(r, f)
    }

    /// Agent-frame `(right, forward)` of the centre of a cell.
    pub fn cell_center_agent(&self, row: usize, col: usize) -> (f32, f32) {
        (
            -self.half + (col as f32 + 0.5) * self.cell,
            self.half - (row as f32 + 0.5) * self.cell,
        )
    }

    /// World floor point `(x, z)` of the centre of a cell.
    pub fn cell_center_world(&self, row: usize, col: usize) -> [f32; 2] {
        let (r, f) = self.cell_center_agent(row, col);
        [
            self.origin[0] + r * self.right[0] + f * self.forward[0],
            self.origin[1] + r * self.right[1] + f * self.forward[1],
        ]
    }
}

#[cfg(test)]
mod tests;
