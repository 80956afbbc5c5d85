//! The stop checker as the runner calls it: every step, from the agent's current pose, with
//! ground-truth semantics.
//!
//! Rule (the paper, III-B): turn the camera in place to 4 headings; stop if in at least one
//! view more than `5000 · (w·h) / (480·640)` pixels show the target category within 1 m of the
//! agent. This version counts the target pixels of each look-around view
//! ([`Env::look_around_pixels`], i.e. [`count_category_pixels`](sscnav_common::task::count_category_pixels))
//! and takes the "within 1 m" part as: the agent stands within [`STOP_RADIUS_M`] (floor
//! plane) of the footprint of a target instance.
//!
//! The distance gate is also what makes the check cheap: with ground-truth labels every
//! target pixel is a point on a target instance, whose floor-plane position lies inside that
//! instance's footprint, so no target pixel can be within 1 m of an agent farther than 1 m
//! from every target footprint — the four renders are skipped there without changing any
//! decision.

use sscnav_common::geom::Pose;
use sscnav_common::labels::Category;
use sscnav_common::nav::InstanceGoal;
use sscnav_common::task::Env;
use sscnav_common::task::metrics::distance_to_instances;
use std::collections::HashMap;

/// The paper's pixel threshold at its 480 × 640 frame.
pub const PAPER_THRESHOLD_PX: f32 = 5000.0;
/// Distance (metres, floor plane) within which the target must be.
pub const STOP_RADIUS_M: f32 = 1.0;

/// The paper's threshold scaled to a `width × height` frame.
pub fn scaled_threshold(width: usize, height: usize) -> f32 {
    PAPER_THRESHOLD_PX * (width * height) as f32 / (640.0 * 480.0)
}

/// What the stop checker decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopVerdict {
    /// Whether to stop.
    pub stop: bool,
    /// Target pixels of the best view (0 when the views were not rendered).
    pub pixels: usize,
    /// The threshold (a view passes with strictly more pixels).
    pub threshold: f32,
}

/// The stop checker of one house (target instances cached per category).
#[derive(Debug)]
pub struct StopRule {
    threshold: f32,
    instances: HashMap<Category, Vec<InstanceGoal>>,
}

impl StopRule {
    /// The paper's rule for the environment's camera.
    pub fn new(env: &Env) -> StopRule {
        let cam = &env.config().camera;
        StopRule {
            threshold: scaled_threshold(cam.width, cam.height),
            instances: HashMap::new(),
        }
    }

    /// The pixel threshold.
    pub fn threshold(&self) -> f32 {
        self.threshold
    }

    /// Check at `pose` for `target`.
    pub fn check(&mut self, env: &Env, pose: &Pose, target: Category) -> StopVerdict {
        let instances = self
            .instances
            .entry(target)
            .or_insert_with(|| InstanceGoal::of_category(env.house(), target));
        let mut verdict = StopVerdict {
            stop: false,
            pixels: 0,
            threshold: self.threshold,
        };
        if distance_to_instances(instances, pose.xz()) > STOP_RADIUS_M {
            return verdict;
        }
        verdict.pixels = env
            .look_around_pixels(pose, target)
            .into_iter()
            .max()
            .unwrap_or(0);
        verdict.stop = verdict.pixels as f32 > self.threshold;
        verdict
    }
}
