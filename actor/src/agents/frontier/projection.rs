//! Depth + labels + pose → world points: the one place the frontier agent unprojects pixels.
//!
//! It applies the rules of `common::mapping` (pixels with positive finite depth and a
//! projected label; heights between the standing floor − 5 cm and the floor + 1.55 m) through
//! [`View::unproject`], so the agent's map update does not depend on how the points are made.

use sscnav_common::geom::Pose;
use sscnav_common::labels::Category;
use sscnav_common::render::Camera;

/// Points lower than the standing floor by more than this (metres) are dropped.
pub const FLOOR_TOLERANCE_M: f32 = 0.05;
/// Highest point kept, metres above the standing floor (the paper's 1.55 m).
pub const MAX_HEIGHT_M: f32 = 1.55;

/// Call `f(world_point, category)` for every pixel with depth and a projected label whose
/// height is in `[floor − FLOOR_TOLERANCE_M, floor + MAX_HEIGHT_M]`. `depth` and `labels`
/// are row-major with one value per camera pixel (shorter buffers project their prefix).
pub fn for_each_point(
    camera: &Camera,
    pose: &Pose,
    depth: &[f32],
    labels: &[Option<Category>],
    mut f: impl FnMut([f32; 3], Category),
) {
    let view = camera.view(pose);
    let (lo, hi) = (
        pose.position[1] - FLOOR_TOLERANCE_M,
        pose.position[1] + MAX_HEIGHT_M,
    );
    let w = camera.width.max(1);
    for (i, (&d, &label)) in depth.iter().zip(labels).enumerate() {
        let Some(c) = label.filter(|c| c.is_projected()) else {
            continue;
        };
        if !(d > 0.0 && d.is_finite()) {
            continue;
        }
        let p = view.unproject(i % w, i / w, d);
        if p[1] >= lo && p[1] <= hi {
            f(p, c);
        }
    }
}
