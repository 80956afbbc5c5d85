//! The stop checker as the runner calls it: every step, from the agent's current pose —
//! [`sscnav_common::stop::StopChecker`] (the paper's rule, III-B: 4 in-place views, stop if
//! one has more than `5000 · (w·h) / (480·640)` target pixels within 1 m of the agent on the
//! floor plane) — with the run's [`Semantics`], which label the agent's own frames too
//! ([`StopRule::label`]), so the map and the checker see the same segmentation.
//!
//! Ground truth: a distance gate makes the check cheap without changing any decision: every
//! target pixel is a point on a target instance, whose floor-plane position lies inside that
//! instance's footprint, so no target pixel can be within
//! [`STOP_RADIUS_M`](sscnav_common::stop::STOP_RADIUS_M) of an agent farther than that from
//! every target footprint; the four renders are skipped there.
//!
//! Estimated: a network can call any pixel the target, so there is no such gate; instead
//! ([`StopChecker::check_pruned`]) view 0 is the agent's own frame, already segmented for
//! its percept ([`StopRule::check_observed`]), and no view is segmented after one passes:
//! at most 3 network calls a step besides the percept's (4 if the checker segmented all its
//! views afresh).

use super::semantics::Semantics;
use sscnav_common::geom::Pose;
use sscnav_common::labels::Category;
use sscnav_common::nav::{InstanceGoal, look_around};
use sscnav_common::render::{Frame, Rasterizer};
use sscnav_common::segmentation::{NetLabeler, SegError};
use sscnav_common::stop::{GroundTruthLabeler, PixelLabeler, StopChecker, StopError};
use sscnav_common::task::metrics::distance_to_instances;
use sscnav_common::task::{Env, Observation};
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

/// Errors of the stop rule: the checker's, or the segmentation network's.
#[derive(Debug, thiserror::Error)]
pub enum StopRuleError {
    /// The checker refused a buffer.
    #[error(transparent)]
    Stop(#[from] StopError),
    /// The segmentation network failed on a frame.
    #[error(transparent)]
    Segmentation(#[from] SegError),
}

/// The network as the checker's labeler, keeping the first error (the checker's labeler
/// trait has no error path).
struct NetViews<'a> {
    net: &'a NetLabeler,
    error: Option<SegError>,
}

impl PixelLabeler for NetViews<'_> {
    fn needs_rgb(&self) -> bool {
        true
    }

    fn label(&mut self, frame: &Frame, out: &mut Vec<Option<Category>>) {
        if let Err(e) = self.net.categories(frame, out) {
            out.clear();
            out.resize(frame.depth.len(), None);
            self.error.get_or_insert(e);
        }
    }
}

/// The stop checker of one house with the run's semantics: its renderer, label table and
/// target instances.
#[derive(Debug)]
pub struct StopRule {
    checker: StopChecker,
    raster: Rasterizer,
    table: Vec<Option<Category>>,
    instances: HashMap<Category, Vec<InstanceGoal>>,
    semantics: Semantics,
}

impl StopRule {
    /// The paper's rule for the environment's house and camera, ground-truth semantics.
    pub fn new(env: &Env) -> StopRule {
        StopRule::with_semantics(env, &Semantics::GroundTruth)
    }

    /// The rule with `semantics` (an `estimated` network must take the camera's frames, and
    /// the environment must render colour).
    pub fn with_semantics(env: &Env, semantics: &Semantics) -> StopRule {
        StopRule {
            checker: StopChecker::new(&env.config().camera),
            raster: Rasterizer::new(env.house()),
            table: env.house().instance_categories(),
            instances: HashMap::new(),
            semantics: semantics.clone(),
        }
    }

    /// The pixel threshold.
    pub fn threshold(&self) -> f32 {
        self.checker.threshold()
    }

    /// The semantics of an observation (the agent's percept), one label per pixel.
    pub fn label(
        &mut self,
        obs: &Observation,
        out: &mut Vec<Option<Category>>,
    ) -> Result<(), SegError> {
        match &self.semantics {
            Semantics::GroundTruth => {
                super::runner::ground_truth_labels(obs, &self.table, out);
                Ok(())
            }
            Semantics::Estimated(net) => net.categories(obs, out),
        }
    }

    /// Check at `pose` for `target`.
    pub fn check(
        &mut self,
        env: &Env,
        pose: &Pose,
        target: Category,
    ) -> Result<StopVerdict, StopRuleError> {
        self.check_with(env, pose, target, None)
    }

    /// Check at the observation's pose, its depth and `labels` ([`label`](Self::label) of
    /// it) standing for the first view (the same frame: same pose, renderer and camera).
    pub fn check_observed(
        &mut self,
        env: &Env,
        obs: &Observation,
        labels: &[Option<Category>],
        target: Category,
    ) -> Result<StopVerdict, StopRuleError> {
        let own = look_around(&obs.pose)[0] == obs.pose;
        let first = own.then_some((obs.depth.as_slice(), labels));
        self.check_with(env, &obs.pose, target, first)
    }

    fn check_with(
        &mut self,
        env: &Env,
        pose: &Pose,
        target: Category,
        first: Option<(&[f32], &[Option<Category>])>,
    ) -> Result<StopVerdict, StopRuleError> {
        let threshold = self.checker.threshold();
        let d = match &self.semantics {
            Semantics::GroundTruth => {
                let instances = self
                    .instances
                    .entry(target)
                    .or_insert_with(|| InstanceGoal::of_category(env.house(), target));
                if distance_to_instances(instances, pose.xz()) > self.checker.radius_m() {
                    return Ok(StopVerdict {
                        stop: false,
                        pixels: 0,
                        threshold,
                    });
                }
                self.checker.check(
                    &self.raster,
                    pose,
                    target,
                    &mut GroundTruthLabeler { table: &self.table },
                )?
            }
            Semantics::Estimated(net) => {
                let mut views = NetViews { net, error: None };
                let d = self
                    .checker
                    .check_pruned(&self.raster, pose, target, &mut views, first)?;
                if let Some(e) = views.error {
                    return Err(e.into());
                }
                d
            }
        };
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
