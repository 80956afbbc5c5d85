//! Agent motion on a [`NavGrid`]: the spatial action (turn toward a floor point, move forward
//! at most [`STEP_SIZE`]), the 8 sparse actions of the /SA ablation, and the stop checker's
//! look-around.
//!
//! A forward move is checked in sub-steps of [`SUB_STEP`]: a sub-step whose end is not
//! reachable ([`NavGrid::can_step`]) is replaced by its larger axis component, then its
//! smaller one (sliding along the obstacle); if neither is free the move stops there. The
//! agent therefore never leaves navigable space when it starts inside it.

use super::grid::NavGrid;
use super::{STEP_SIZE, SUB_STEP};
use crate::geom::{Pose, forward, heading_towards, wrap_angle};
use nalgebra::Vector2;
use std::f32::consts::{FRAC_PI_2, FRAC_PI_4};

/// Result of one move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveOutcome {
    /// Pose after the move (heading = the direction the agent turned to).
    pub pose: Pose,
    /// Floor-plane distance between the start and end positions, metres.
    pub moved: f32,
    /// Whether an obstacle stopped or deflected the move.
    pub collided: bool,
}

fn free(grid: &NavGrid, a: Vector2<f32>, b: Vector2<f32>) -> bool {
    match (grid.index_of(a.x, a.y), grid.index_of(b.x, b.y)) {
        (Some(i), Some(j)) => grid.can_step(i, j),
        _ => false,
    }
}

/// Move forward along the pose's heading by `distance` metres, with sliding collisions.
pub fn move_forward(grid: &NavGrid, pose: &Pose, distance: f32) -> MoveOutcome {
    let f = forward(pose.heading);
    let dir = Vector2::new(f.x, f.z);
    let start = pose.xz();
    let mut pos = start;
    let mut remaining = distance.max(0.0);
    let mut collided = false;
    while remaining > 1e-6 {
        let ds = remaining.min(SUB_STEP);
        remaining -= ds;
        let delta = dir * ds;
        let cand = pos + delta;
        if free(grid, pos, cand) {
            pos = cand;
            continue;
        }
        collided = true;
        let sx = pos + Vector2::new(delta.x, 0.0);
        let sz = pos + Vector2::new(0.0, delta.y);
        let order = if delta.x.abs() >= delta.y.abs() {
            [sx, sz]
        } else {
            [sz, sx]
        };
        match order.into_iter().find(|&c| c != pos && free(grid, pos, c)) {
            Some(c) => pos = c,
            None => break,
        }
    }
    let mut out = *pose;
    out.position[0] = pos.x;
    out.position[2] = pos.y;
    MoveOutcome {
        pose: out,
        moved: (pos - start).norm(),
        collided,
    }
}

/// The spatial action: turn toward the world floor point `target`, then move forward
/// `min(STEP_SIZE, distance to target)`. A target at the agent's own position is a no-op.
pub fn move_toward(grid: &NavGrid, pose: &Pose, target: Vector2<f32>) -> MoveOutcome {
    let d = (target - pose.xz()).norm();
    if d.is_nan() || d <= 1e-6 {
        return MoveOutcome {
            pose: *pose,
            moved: 0.0,
            collided: false,
        };
    }
    let mut turned = *pose;
    turned.heading = heading_towards(pose.xz(), target);
    move_forward(grid, &turned, d.min(STEP_SIZE))
}

/// Heading after sparse action `k` (`k mod 8`): a right turn by `k · 45°` (a right turn lowers
/// the heading).
pub fn sparse_heading(heading: f32, k: u8) -> f32 {
    wrap_angle(heading - f32::from(k % 8) * FRAC_PI_4)
}

/// Sparse action `k` of the /SA ablation: turn right `k · 45°`, then move forward
/// [`STEP_SIZE`].
pub fn move_sparse(grid: &NavGrid, pose: &Pose, k: u8) -> MoveOutcome {
    let mut turned = *pose;
    turned.heading = sparse_heading(pose.heading, k);
    move_forward(grid, &turned, STEP_SIZE)
}

/// The 4 in-place camera rotations of the stop checker: the pose itself, then turned left
/// by 90°, 180° and 270°.
pub fn look_around(pose: &Pose) -> [Pose; 4] {
    std::array::from_fn(|i| Pose {
        position: pose.position,
        heading: wrap_angle(pose.heading + i as f32 * FRAC_PI_2),
    })
}
