//! The stop checker as the runner calls it: every step, from the agent's current pose, with
//! ground-truth semantics — [`sscnav_common::stop::StopChecker`] (the paper's rule, III-B: 4
//! in-place views, stop if one has more than `5000 · (w·h) / (480·640)` target pixels within
//! 1 m of the agent on the floor plane).
//!
//! A distance gate makes the check cheap without changing any decision: with ground-truth
//! labels every target pixel is a point on a target instance, whose floor-plane position lies
//! inside that instance's footprint, so no target pixel can be within
//! [`STOP_RADIUS_M`](sscnav_common::stop::STOP_RADIUS_M) of an agent farther than that from every target footprint; the four
//! renders are skipped there. (A learned labeler will need the gate off.)

use sscnav_common::geom::Pose;
use sscnav_common::labels::Category;
use sscnav_common::nav::InstanceGoal;
use sscnav_common::render::Rasterizer;
use sscnav_common::stop::{GroundTruthLabeler, StopChecker, StopError};
use sscnav_common::task::Env;
use sscnav_common::task::metrics::distance_to_instances;
use std::collections::HashMap;

/// What the stop checker decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopVerdict {
    /// Whether to stop.
    pub stop: bool,
    /// Target pixels within the radius in the best view (0 when the gate skipped the views).
    pub pixels: usize,
    /// The threshold (a view passes with strictly more pixels).
    pub threshold: f32,
}

/// The stop checker of one house: its renderer, label table and target instances.
#[derive(Debug)]
pub struct StopRule {
    checker: StopChecker,
    raster: Rasterizer,
    table: Vec<Option<Category>>,
    instances: HashMap<Category, Vec<InstanceGoal>>,
}

impl StopRule {
    /// The paper's rule for the environment's house and camera.
    pub fn new(env: &Env) -> StopRule {
        StopRule {
            checker: StopChecker::new(&env.config().camera),
            raster: Rasterizer::new(env.house()),
            table: env.house().instance_categories(),
            instances: HashMap::new(),
        }
    }

    /// The pixel threshold.
    pub fn threshold(&self) -> f32 {
        self.checker.threshold()
    }

    /// Check at `pose` for `target`.
    pub fn check(
        &mut self,
        env: &Env,
        pose: &Pose,
        target: Category,
    ) -> Result<StopVerdict, StopError> {
        let instances = self
            .instances
            .entry(target)
            .or_insert_with(|| InstanceGoal::of_category(env.house(), target));
        let threshold = self.checker.threshold();
        if distance_to_instances(instances, pose.xz()) > self.checker.radius_m() {
            return Ok(StopVerdict {
                stop: false,
                pixels: 0,
                threshold,
            });
        }
        let d = self.checker.check(
            &self.raster,
            pose,
            target,
            &mut GroundTruthLabeler { table: &self.table },
        )?;
        Ok(StopVerdict {
            stop: d.stop,
            pixels: d.pixels,
            threshold,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sscnav_common::task::{EnvConfig, EpisodeFile};

    /// The gate never hides a stop: on poses near and far from targets, the gated rule agrees
    /// with the checker run everywhere.
    #[test]
    fn the_distance_gate_changes_no_decision() {
        let file = EpisodeFile::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../data/episodes/test.json"
        )))
        .unwrap();
        let ep = &file.episodes[0];
        let mut env = Env::for_seed(ep.house_seed().unwrap(), EnvConfig::new(80, 60));
        env.reset(ep).unwrap();
        let cat = ep.category().unwrap();
        let path = env.shortest_path().unwrap();
        let mut rule = StopRule::new(&env);
        let mut ungated = StopChecker::new(&env.config().camera);
        let table = env.house().instance_categories();
        let raster = Rasterizer::new(env.house());
        // Poses along the shortest path, then on from its end toward the closest target.
        let mut points: Vec<nalgebra::Vector2<f32>> = path
            .windows(2)
            .flat_map(|w| (0..8).map(move |k| w[0] + (w[1] - w[0]) * (k as f32 / 8.0)))
            .collect();
        let end = path[path.len() - 1];
        let goal = InstanceGoal::of_category(env.house(), cat)
            .into_iter()
            .min_by(|a, b| {
                a.footprint_distance(end.x, end.y)
                    .total_cmp(&b.footprint_distance(end.x, end.y))
            })
            .unwrap();
        let dir = (goal.center - end).normalize();
        points.extend(
            (0..20)
                .map(|k| end + dir * (0.05 * k as f32))
                .take_while(|p| env.grid().is_navigable_xz(p.x, p.y)),
        );
        let (mut stops, mut skipped) = (0, 0);
        for p in points {
            for h in 0..4 {
                let pose = Pose::new(p.x, p.y, h as f32 * 1.3);
                let v = rule.check(&env, &pose, cat).unwrap();
                let d = ungated
                    .check(
                        &raster,
                        &pose,
                        cat,
                        &mut GroundTruthLabeler { table: &table },
                    )
                    .unwrap();
                assert_eq!(v.stop, d.stop, "at {pose:?}");
                stops += usize::from(d.stop);
                skipped += usize::from(v.pixels == 0 && d.pixels > 0);
            }
        }
        assert!(stops > 0, "the path ends next to a target");
        assert_eq!(skipped, 0);
    }
}
