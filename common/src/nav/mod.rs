//! Navigation geometry: where the agent may stand, how far it is from a goal, how it moves.
//!
//! | file | what is inside |
//! |---|---|
//! | [`grid`] | [`NavGrid`]: 5 cm navigability grid of a house, components, world ↔ cell |
//! | [`geodesic`] | [`DistanceField`]: geodesic distances to goal cells, shortest paths, goal regions |
//! | [`motion`] | spatial and sparse actions with sliding collisions, the stop checker's look-around |
//! | [`testing`] | small hand-made houses for tests (rooms, walls with doors, furniture, an island room) |
//!
//! The agent is a vertical cylinder of radius [`AGENT_RADIUS`] whose body spans
//! [`BODY_Y_MIN`]..[`BODY_Y_MAX`]: boxes entirely below (floors, rugs) or above (lamps,
//! ceilings) do not block it.

pub mod geodesic;
pub mod grid;
pub mod motion;
pub mod testing;

pub use geodesic::{DistanceField, InstanceGoal};
pub use grid::NavGrid;
pub use motion::{MoveOutcome, look_around, move_forward, move_sparse, move_toward};

/// Agent radius in metres (Habitat's ObjectNav agent).
pub const AGENT_RADIUS: f32 = 0.18;
/// Side of a navigability cell in metres.
pub const CELL_SIZE: f32 = 0.05;
/// Success distance in metres: how close (floor plane, to the footprint) the agent must stop.
pub const SUCCESS_DISTANCE: f32 = 1.0;
/// Longest forward move of one action, in metres.
pub const STEP_SIZE: f32 = 0.25;
/// Lowest height of the agent's body; boxes entirely below do not block.
pub const BODY_Y_MIN: f32 = 0.1;
/// Highest height of the agent's body; boxes entirely above do not block.
pub const BODY_Y_MAX: f32 = 1.5;
/// Length of one collision-checking sub-step of a forward move, in metres.
pub const SUB_STEP: f32 = 0.01;
/// Free margin around the house footprint covered by the grid, in metres.
pub const GRID_MARGIN: f32 = 0.25;

#[cfg(test)]
mod house_tests;
#[cfg(test)]
mod tests;
