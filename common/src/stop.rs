//! The paper's stop checker (III-B): from the agent's standpoint the camera is turned in place
//! to 4 headings (0°, 90°, 180°, 270° added to the current heading, that order); the checker
//! says *stop* if in at least one of those views more than a threshold of pixels show the
//! target category within 1 m of the agent.
//!
//! - **Distance**: a pixel counts if its unprojected point (z-depth along its pixel ray) lies
//!   within [`STOP_RADIUS_M`] of the agent's position **on the floor plane** (horizontal
//!   Euclidean distance `√(Δx² + Δz²)`), the same plane the task's 1 m proximity rule is
//!   measured on. Pixels with no depth do not count.
//! - **Threshold**: the paper's 5000 pixels of a 480×640 frame, scaled by image area:
//!   `5000 · (w·h) / (480·640)` ([`scaled_threshold`]); a view passes when its count is
//!   strictly greater.
//! - **Semantics**: any [`PixelLabeler`]: ground truth from the instance ids
//!   ([`GroundTruthLabeler`]) now, a segmentation network later, or a closure.

use crate::geom::Pose;
use crate::labels::Category;
use crate::mapping::Projector;
use crate::nav::look_around;
use crate::render::{Camera, Frame, Rasterizer, RayCaster};

/// The paper's pixel threshold at its frame size.
pub const PAPER_THRESHOLD_PX: f32 = 5000.0;
/// The paper's frame width.
pub const PAPER_WIDTH: usize = 640;
/// The paper's frame height.
pub const PAPER_HEIGHT: usize = 480;
/// Distance (metres, floor plane) within which target pixels count.
pub const STOP_RADIUS_M: f32 = 1.0;
/// Number of in-place views.
pub const VIEWS: usize = 4;

/// The paper's threshold scaled to a `width × height` frame:
/// `5000 · (w·h) / (480·640)` pixels.
pub fn scaled_threshold(width: usize, height: usize) -> f32 {
    PAPER_THRESHOLD_PX * (width * height) as f32 / (PAPER_WIDTH * PAPER_HEIGHT) as f32
}

/// Errors of the stop checker.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StopError {
    /// A per-pixel buffer (depth or labels) does not have one value per camera pixel.
    #[error("stop checker: `{field}` has {found} values, expected {expected} (one per pixel)")]
    BufferSize {
        /// `depth` or `labels`.
        field: &'static str,
        /// Camera width × height.
        expected: usize,
        /// Length found.
        found: usize,
    },
    /// A rule parameter is out of range.
    #[error("stop checker: `{field}` is {found}, expected a positive finite number")]
    Rule {
        /// `threshold` or `radius_m`.
        field: &'static str,
        /// Value found.
        found: f32,
    },
}

/// Something that renders a first-person frame (both renderers do).
pub trait ViewRenderer {
    /// Render depth and instance ids (and colour when `rgb`) of `camera` at `pose`.
    fn render_view(&self, camera: &Camera, pose: &Pose, frame: &mut Frame, rgb: bool);
}

impl ViewRenderer for Rasterizer {
    fn render_view(&self, camera: &Camera, pose: &Pose, frame: &mut Frame, rgb: bool) {
        self.render(camera, pose, frame, rgb);
    }
}

impl ViewRenderer for RayCaster {
    fn render_view(&self, camera: &Camera, pose: &Pose, frame: &mut Frame, rgb: bool) {
        self.render(camera, pose, frame, rgb);
    }
}

/// Per-pixel semantics of a rendered frame.
pub trait PixelLabeler {
    /// Whether the labeler needs the colour buffer (a segmentation network does).
    fn needs_rgb(&self) -> bool {
        false
    }
    /// Write one label per pixel of `frame` into `out` (cleared first by the callee).
    fn label(&mut self, frame: &Frame, out: &mut Vec<Option<Category>>);
}

/// Ground-truth semantics: instance ids through the house's instance → category table.
#[derive(Debug, Clone, Copy)]
pub struct GroundTruthLabeler<'a> {
    /// Instance → category ([`House::instance_categories`](crate::scene::House::instance_categories)).
    pub table: &'a [Option<Category>],
}

impl PixelLabeler for GroundTruthLabeler<'_> {
    fn label(&mut self, frame: &Frame, out: &mut Vec<Option<Category>>) {
        out.clear();
        out.extend(
            frame
                .instance
                .iter()
                .map(|&id| self.table.get(id as usize).copied().flatten()),
        );
    }
}

/// Any closure from a frame to per-pixel labels is a labeler (no colour requested).
impl<F: FnMut(&Frame) -> Vec<Option<Category>>> PixelLabeler for F {
    fn label(&mut self, frame: &Frame, out: &mut Vec<Option<Category>>) {
        *out = self(frame);
    }
}

/// What the stop checker decided, with its evidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopDecision {
    /// Whether at least one view has more than `threshold` target pixels within the radius.
    pub stop: bool,
    /// Index (0..4) of the view with the most such pixels (the first on ties).
    pub best_view: usize,
    /// Heading of that view (radians, wrapped to (−π, π]).
    pub best_heading: f32,
    /// Target pixels within the radius in the best view.
    pub pixels: usize,
    /// The counts of the 4 views (0°, 90°, 180°, 270° added to the heading).
    pub view_pixels: [usize; VIEWS],
    /// The threshold used.
    pub threshold: f32,
}

/// The stop checker for one camera, with its scratch buffers (no allocation per check once
/// warm).
#[derive(Debug, Clone)]
pub struct StopChecker {
    projector: Projector,
    threshold: f32,
    radius_m: f32,
    frame: Frame,
    labels: Vec<Option<Category>>,
}

impl StopChecker {
    /// The paper's rule for frames of `camera`: [`STOP_RADIUS_M`] and the area-scaled threshold.
    pub fn new(camera: &Camera) -> StopChecker {
        StopChecker {
            projector: Projector::new(camera),
            threshold: scaled_threshold(camera.width, camera.height),
            radius_m: STOP_RADIUS_M,
            frame: Frame::new(camera),
            labels: Vec::new(),
        }
    }

    /// A checker with another threshold (pixels) and radius (metres).
    pub fn with_rule(
        camera: &Camera,
        threshold: f32,
        radius_m: f32,
    ) -> Result<StopChecker, StopError> {
        for (field, v) in [("threshold", threshold), ("radius_m", radius_m)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(StopError::Rule { field, found: v });
            }
        }
        Ok(StopChecker {
            threshold,
            radius_m,
            ..StopChecker::new(camera)
        })
    }

    /// The camera the checker renders with.
    pub fn camera(&self) -> &Camera {
        self.projector.camera()
    }

    /// Pixel threshold (a view passes with strictly more pixels).
    pub fn threshold(&self) -> f32 {
        self.threshold
    }

    /// Radius in metres on the floor plane.
    pub fn radius_m(&self) -> f32 {
        self.radius_m
    }

    /// Number of pixels of one view (seen from `view_pose`, whose floor position is the
    /// agent's) labelled `target` whose point lies within the radius of the agent on the floor
    /// plane.
    pub fn count_near(
        &self,
        view_pose: &Pose,
        depth: &[f32],
        labels: &[Option<Category>],
        target: Category,
    ) -> Result<usize, StopError> {
        let expected = self.projector.pixels();
        for (field, found) in [("depth", depth.len()), ("labels", labels.len())] {
            if found != expected {
                return Err(StopError::BufferSize {
                    field,
                    expected,
                    found,
                });
            }
        }
        let (ax, az) = (view_pose.position[0], view_pose.position[2]);
        let r2 = self.radius_m * self.radius_m;
        let mut count = 0usize;
        self.projector.for_each_point(view_pose, depth, |i, p| {
            if labels[i] == Some(target) {
                let (dx, dz) = (p[0] - ax, p[2] - az);
                count += (dx * dx + dz * dz <= r2) as usize;
            }
        });
        Ok(count)
    }

    /// The decision from the 4 views' counts.
    fn decide(&self, poses: &[Pose; VIEWS], view_pixels: [usize; VIEWS]) -> StopDecision {
        let mut best_view = 0;
        for k in 1..VIEWS {
            if view_pixels[k] > view_pixels[best_view] {
                best_view = k;
            }
        }
        let pixels = view_pixels[best_view];
        StopDecision {
            stop: pixels as f32 > self.threshold,
            best_view,
            best_heading: poses[best_view].heading,
            pixels,
            view_pixels,
            threshold: self.threshold,
        }
    }

    /// Run the checker at `pose` for `target`: render the 4 views of
    /// [`look_around`] (0°, 90°, 180°, 270° added to the heading), label them, count.
    pub fn check(
        &mut self,
        renderer: &dyn ViewRenderer,
        pose: &Pose,
        target: Category,
        labeler: &mut dyn PixelLabeler,
    ) -> Result<StopDecision, StopError> {
        self.look(renderer, pose, target, labeler, None, false)
    }

    /// [`check`](Self::check)'s decision with as few labelled views as it takes, for a
    /// labeler that costs (a network): `first`, the depth and labels of the view at `pose`
    /// itself when the caller has them (the agent's own frame, rendered by the same renderer
    /// and camera), stands for view 0 instead of rendering and labelling it again; and the
    /// views after the first one that passes are not rendered (the decision is stop whatever
    /// they show). `stop` is always `check`'s; a view not looked at counts 0.
    ///
    /// (A gate on the pixels within the radius regardless of label would be exact too, but
    /// never fires with the agent's camera: pitched 30° down, every view sees the floor from
    /// 0.53 m on, hundreds of pixels within 1 m.)
    pub fn check_pruned(
        &mut self,
        renderer: &dyn ViewRenderer,
        pose: &Pose,
        target: Category,
        labeler: &mut dyn PixelLabeler,
        first: Option<(&[f32], &[Option<Category>])>,
    ) -> Result<StopDecision, StopError> {
        self.look(renderer, pose, target, labeler, first, true)
    }

    /// The views of a check: `first` for view 0 if given; the others rendered and labelled,
    /// none after a passing one when `until_pass`.
    fn look(
        &mut self,
        renderer: &dyn ViewRenderer,
        pose: &Pose,
        target: Category,
        labeler: &mut dyn PixelLabeler,
        first: Option<(&[f32], &[Option<Category>])>,
        until_pass: bool,
    ) -> Result<StopDecision, StopError> {
        let camera = *self.projector.camera();
        let rgb = labeler.needs_rgb();
        let mut view_pixels = [0usize; VIEWS];
        let poses = look_around(pose);
        if let Some((depth, labels)) = first {
            view_pixels[0] = self.count_near(&poses[0], depth, labels, target)?;
        }
        let mut frame = std::mem::take(&mut self.frame);
        let mut labels = std::mem::take(&mut self.labels);
        let mut result = Ok(());
        for (k, vp) in poses.iter().enumerate().skip(usize::from(first.is_some())) {
            if until_pass && view_pixels.iter().any(|&c| c as f32 > self.threshold) {
                break;
            }
            renderer.render_view(&camera, vp, &mut frame, rgb);
            labeler.label(&frame, &mut labels);
            match self.count_near(vp, &frame.depth, &labels, target) {
                Ok(c) => view_pixels[k] = c,
                Err(e) => {
                    result = Err(e);
                    break;
                }
            }
        }
        self.frame = frame;
        self.labels = labels;
        result?;
        Ok(self.decide(&poses, view_pixels))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::{self, heading_towards};
    use crate::render::test_scene;
    use crate::scene::{self, House};
    use nalgebra::Vector2;
    use std::f32::consts::PI;

    /// Facing +z (the bed of the room test house lies at z ∈ [2.9, 4.9], x ∈ [0.3, 1.9]).
    const FACE_PLUS_Z: f32 = PI;

    fn checker_and_room(w: usize, h: usize) -> (StopChecker, House, Rasterizer) {
        let house = test_scene::room();
        let raster = Rasterizer::new(&house);
        (StopChecker::new(&Camera::habitat(w, h)), house, raster)
    }

    #[test]
    fn threshold_scales_with_image_area() {
        assert_eq!(scaled_threshold(640, 480), 5000.0);
        assert_eq!(scaled_threshold(160, 120), 312.5);
        assert_eq!(scaled_threshold(320, 240), 1250.0);
        assert_eq!(
            scaled_threshold(128, 128),
            5000.0 * 128.0 * 128.0 / 307_200.0
        );
        assert_eq!(
            StopChecker::new(&Camera::habitat(160, 120)).threshold(),
            312.5
        );
        assert!(StopChecker::with_rule(&Camera::habitat(8, 8), 0.0, 1.0).is_err());
        assert!(StopChecker::with_rule(&Camera::habitat(8, 8), 10.0, f32::NAN).is_err());
    }

    #[test]
    fn stops_half_a_metre_from_the_bed() {
        let (mut stop, house, raster) = checker_and_room(160, 120);
        let table = house.instance_categories();
        // 0.5 m in front of the bed's foot (z = 2.9).
        let pose = Pose::new(1.1, 2.4, FACE_PLUS_Z);
        let d = stop
            .check(
                &raster,
                &pose,
                Category::Bed,
                &mut GroundTruthLabeler { table: &table },
            )
            .unwrap();
        assert!(d.stop, "{d:?}");
        assert_eq!(d.best_view, 0);
        assert!(d.pixels as f32 > d.threshold);
        // Facing away, the checker turns round and still finds it (view 2 = +180°).
        let away = Pose::new(1.1, 2.4, 0.0);
        let d = stop
            .check(
                &raster,
                &away,
                Category::Bed,
                &mut GroundTruthLabeler { table: &table },
            )
            .unwrap();
        assert!(d.stop && d.best_view == 2, "{d:?}");
        assert!((geom::wrap_angle(d.best_heading - PI)).abs() < 1e-5);
    }

    #[test]
    fn does_not_stop_for_other_categories_or_far_targets() {
        let (mut stop, house, raster) = checker_and_room(160, 120);
        let table = house.instance_categories();
        let mut gt = GroundTruthLabeler { table: &table };
        let pose = Pose::new(1.1, 2.4, FACE_PLUS_Z);
        // In front of the bed, looking for a sofa (across the room) or a toilet.
        for target in [Category::Sofa, Category::Toilet] {
            let d = stop.check(&raster, &pose, target, &mut gt).unwrap();
            assert!(!d.stop, "{target}: {d:?}");
        }
        // 1.4 m from the bed: plenty of bed pixels, none within 1 m.
        let far = Pose::new(1.1, 1.5, FACE_PLUS_Z);
        let d = stop.check(&raster, &far, Category::Bed, &mut gt).unwrap();
        assert!(!d.stop && d.pixels == 0, "{d:?}");
        let mut frame = Frame::new(stop.camera());
        raster.render(stop.camera(), &far, &mut frame, false);
        let bed_pixels = frame
            .categories(&table)
            .iter()
            .filter(|c| **c == Some(Category::Bed))
            .count();
        assert!(bed_pixels as f32 > 3.0 * stop.threshold(), "{bed_pixels}");
    }

    #[test]
    fn decision_is_the_same_at_two_sizes() {
        let house = test_scene::room();
        let table = house.instance_categories();
        let raster = Rasterizer::new(&house);
        let poses = [
            (Pose::new(1.1, 2.4, FACE_PLUS_Z), true),
            (Pose::new(1.1, 1.5, FACE_PLUS_Z), false),
            // Beside the sofa (x ≥ 4.95), looking at it.
            (Pose::new(4.4, 3.7, -PI / 2.0), true),
        ];
        for (pose, expected) in poses {
            let mut counts = Vec::new();
            for (w, h) in [(160, 120), (320, 240)] {
                let mut stop = StopChecker::new(&Camera::habitat(w, h));
                let target = if pose.position[0] > 4.0 {
                    Category::Sofa
                } else {
                    Category::Bed
                };
                let d = stop
                    .check(
                        &raster,
                        &pose,
                        target,
                        &mut GroundTruthLabeler { table: &table },
                    )
                    .unwrap();
                assert_eq!(d.stop, expected, "{w}×{h} {pose:?}: {d:?}");
                counts.push(d.pixels as f32);
            }
            if expected {
                // Four times the pixels at four times the area (up to edge effects).
                let ratio = counts[1] / counts[0];
                assert!((3.6..4.4).contains(&ratio), "{ratio}");
            }
        }
    }

    #[test]
    fn estimated_labels_plug_in_as_closures() {
        let (mut stop, _house, raster) = checker_and_room(80, 60);
        let pose = Pose::new(3.0, 3.0, 0.3);
        // A labeler that calls everything a toilet sees plenty of "toilet" floor within 1 m.
        let mut all_toilet = |f: &Frame| vec![Some(Category::Toilet); f.len()];
        assert!(
            stop.check(&raster, &pose, Category::Toilet, &mut all_toilet)
                .unwrap()
                .stop
        );
        let mut nothing = |f: &Frame| vec![None; f.len()];
        assert!(
            !stop
                .check(&raster, &pose, Category::Toilet, &mut nothing)
                .unwrap()
                .stop
        );
        // A labeler with the wrong number of labels is an error, not a panic.
        let mut short = |f: &Frame| vec![None; f.len() - 1];
        assert!(matches!(
            stop.check(&raster, &pose, Category::Toilet, &mut short),
            Err(StopError::BufferSize {
                field: "labels",
                ..
            })
        ));
        // The ray caster works as the renderer too.
        let caster = RayCaster::new(&test_scene::room());
        assert!(
            stop.check(&caster, &pose, Category::Toilet, &mut all_toilet)
                .unwrap()
                .stop
        );
    }

    /// A pose `gap` metres in front of one side of the first part of a target instance in a
    /// generated house, in the instance's room, facing it, clear of other objects; searched
    /// over seeds.
    fn near_generated(target: Category, gap: f32) -> (House, Pose) {
        for seed in 0..40 {
            let house = scene::generate(seed);
            let mut found = None;
            'objects: for obj in house.instances_of(target) {
                let b = obj.parts[0];
                let (s, c) = b.yaw.sin_cos();
                let sides = [
                    ((c, -s), b.half[0]),
                    ((-c, s), b.half[0]),
                    ((s, c), b.half[2]),
                    ((-s, -c), b.half[2]),
                ];
                for ((ax, az), h) in sides {
                    let x = b.center[0] + ax * (h + gap);
                    let z = b.center[2] + az * (h + gap);
                    let same_room = house.room_at(x, z).map(|r| r.id) == obj.room;
                    if same_room && test_scene::is_clear(&house, x, z, 0.1) {
                        let heading = heading_towards(
                            Vector2::new(x, z),
                            Vector2::new(b.center[0], b.center[2]),
                        );
                        found = Some(Pose::new(x, z, heading));
                        break 'objects;
                    }
                }
            }
            if let Some(pose) = found {
                return (house, pose);
            }
        }
        panic!("no clear spot beside a {target} in 40 generated houses");
    }

    #[test]
    fn stops_beside_targets_in_generated_houses() {
        for target in [Category::Toilet, Category::Bed] {
            let (house, pose) = near_generated(target, 0.5);
            let table = house.instance_categories();
            let raster = Rasterizer::new(&house);
            let mut stop = StopChecker::new(&Camera::habitat(160, 120));
            let mut gt = GroundTruthLabeler { table: &table };
            let d = stop.check(&raster, &pose, target, &mut gt).unwrap();
            assert!(d.stop, "{target} in {}: {d:?}", house.scene_id);
            // A category absent from the house never stops.
            let absent = Category::GymEquipment;
            assert_eq!(house.instances_of(absent).count(), 0);
            assert!(!stop.check(&raster, &pose, absent, &mut gt).unwrap().stop);
        }
    }

    /// The pruned check decides as the full one: on a grid of poses of a generated house,
    /// for the ground truth, a labeler calling every pixel the target and one labelling by
    /// pixel parity, with and without the agent's own frame standing for view 0; and it
    /// labels fewer views (none after a passing one).
    #[test]
    fn the_pruned_check_decides_as_the_full_check() {
        let (house, near) = near_generated(Category::Bed, 0.5);
        let table = house.instance_categories();
        let raster = Rasterizer::new(&house);
        let camera = Camera::habitat(80, 60);
        let (mut full, mut pruned) = (StopChecker::new(&camera), StopChecker::new(&camera));
        let counted = std::cell::Cell::new(0usize);
        let mut frame = Frame::new(&camera);
        let (mut stops, mut poses) = (0, 0);
        let (mut full_labels, mut pruned_labels) = (0, 0);
        let grid = crate::nav::NavGrid::build(&house, crate::nav::AGENT_RADIUS);
        let (cx, cz) = (near.position[0], near.position[2]);
        for i in -6..=6 {
            for j in -6..=6 {
                let (x, z) = (cx + 0.25 * i as f32, cz + 0.25 * j as f32);
                if !grid.is_navigable_xz(x, z) {
                    continue;
                }
                let pose = Pose::new(x, z, 0.7 * (i + 2 * j) as f32);
                poses += 1;
                for kind in 0..3 {
                    let mut label = |f: &Frame| -> Vec<Option<Category>> {
                        counted.set(counted.get() + 1);
                        match kind {
                            0 => f.categories(&table),
                            1 => vec![Some(Category::Bed); f.len()],
                            _ => (0..f.len())
                                .map(|p| (p % 2 == 0).then_some(Category::Bed))
                                .collect(),
                        }
                    };
                    let d = full
                        .check(&raster, &pose, Category::Bed, &mut label)
                        .unwrap();
                    let before = counted.get();
                    let p = pruned
                        .check_pruned(&raster, &pose, Category::Bed, &mut label, None)
                        .unwrap();
                    pruned_labels += counted.get() - before;
                    full_labels += VIEWS;
                    raster.render(&camera, &pose, &mut frame, false);
                    let own = label(&frame);
                    let q = pruned
                        .check_pruned(
                            &raster,
                            &pose,
                            Category::Bed,
                            &mut label,
                            Some((&frame.depth, &own)),
                        )
                        .unwrap();
                    assert_eq!(
                        (d.stop, p.stop, q.stop),
                        (d.stop, d.stop, d.stop),
                        "{pose:?} {kind}"
                    );
                    assert_eq!(
                        q.view_pixels[0], d.view_pixels[0],
                        "view 0 from the own frame"
                    );
                    stops += usize::from(d.stop);
                }
            }
        }
        assert!(
            poses > 20 && stops > 0 && stops < 3 * poses,
            "{poses} poses, {stops} stops"
        );
        assert!(
            pruned_labels < full_labels,
            "{pruned_labels} views labelled of {full_labels}"
        );
    }
}
