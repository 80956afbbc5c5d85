//! Behaviour of the mapping: exact cells of an analytic wall, height band, non-projected
//! categories, 5-frame aggregation against the ground truth, the cell formula.

use super::*;
use crate::geom::OrientedBox;
use crate::labels::{Category, NUM_CHANNELS, UNKNOWN_CHANNEL};
use crate::render::{Camera, Frame, Rasterizer, test_scene};
use crate::scene::House;
use proptest::prelude::*;

/// Cell of an agent-frame point by the documented formula, in f64; `None` outside.
fn formula_cell(cfg: &MapConfig, right: f64, forward: f64) -> Option<(usize, usize)> {
    let a = cfg.size_m as f64 / 2.0;
    let s = cfg.size_m as f64 / cfg.cells as f64;
    let n = cfg.cells as i64;
    let col = ((right + a) / s).floor() as i64;
    let row = n - 1 - ((forward + a) / s).floor() as i64;
    ((0..n).contains(&row) && (0..n).contains(&col)).then_some((row as usize, col as usize))
}

/// Agent-frame `(right, forward)` of a world point, in f64.
fn agent_f64(pose: &Pose, x: f32, z: f32) -> (f64, f64) {
    let h = pose.heading as f64;
    let (dx, dz) = (
        x as f64 - pose.position[0] as f64,
        z as f64 - pose.position[2] as f64,
    );
    (dx * h.cos() - dz * h.sin(), -dx * h.sin() - dz * h.cos())
}

/// Depth, labels and exact hit points of an analytic frame.
type AnalyticFrame = (Vec<f32>, Vec<Option<Category>>, Vec<Option<[f64; 3]>>);

/// A depth frame of the infinite floor `y = 0` and an infinite wall facing the agent at
/// `dist` metres ahead of it (perpendicular to its heading), computed ray by ray in f64.
/// Returns the frame's depth and labels and the exact hit points.
fn analytic_wall(camera: &Camera, pose: &Pose, dist: f64) -> AnalyticFrame {
    let view = camera.view(pose);
    let h = pose.heading as f64;
    let fwd = [-h.sin(), -h.cos()];
    let eye = view.eye.map(|v| v as f64);
    let n = camera.width * camera.height;
    let (mut depth, mut labels, mut hits) = (vec![0.0; n], vec![None; n], vec![None; n]);
    for row in 0..camera.height {
        for col in 0..camera.width {
            let d = view.pixel_ray(col, row).map(|v| v as f64);
            let along = d[0] * fwd[0] + d[2] * fwd[1];
            let t_wall = if along > 0.0 {
                dist / along
            } else {
                f64::INFINITY
            };
            let t_floor = if d[1] < 0.0 {
                -eye[1] / d[1]
            } else {
                f64::INFINITY
            };
            let (t, cat) = if t_wall < t_floor {
                (t_wall, Category::Wall)
            } else {
                (t_floor, Category::Floor)
            };
            if t.is_finite() && t < 50.0 {
                let i = row * camera.width + col;
                depth[i] = t as f32;
                labels[i] = Some(cat);
                hits[i] = Some([eye[0] + t * d[0], eye[1] + t * d[1], eye[2] + t * d[2]]);
            }
        }
    }
    (depth, labels, hits)
}

#[test]
fn analytic_wall_lands_in_exactly_the_right_cells() {
    let camera = Camera::habitat(160, 120);
    let cfg = MapConfig::default_preset();
    for pose in [Pose::new(0.0, 0.0, 0.0), Pose::new(3.2, -1.7, 0.7)] {
        let dist = 2.0;
        let (depth, labels, hits) = analytic_wall(&camera, &pose, dist);
        let mut mapper = EgoMapper::new(cfg, &camera).unwrap();
        mapper
            .push(&pose, &depth, PixelLabels::Categories(&labels))
            .unwrap();
        let map = mapper.map(&pose);
        // Expected map from the exact hit points and the documented rule.
        let mut expected = TopDownMap::unknown(cfg.cells);
        for (hit, label) in hits.iter().zip(&labels) {
            let (Some(p), Some(cat)) = (hit, label) else {
                continue;
            };
            if p[1] > cfg.max_height as f64 {
                continue;
            }
            let (r, f) = agent_f64(&pose, p[0] as f32, p[2] as f32);
            if let Some((row, col)) = formula_cell(&cfg, r, f) {
                let i = row * cfg.cells + col;
                if p[1] as f32 > expected.heights[i] {
                    expected.heights[i] = p[1] as f32;
                    expected.labels[i] = *cat as u8;
                }
            }
        }
        assert_eq!(map.labels, expected.labels, "pose {pose:?}");
        // The wall is one row: forward 2.0 → row = 63 − ⌊5 / 0.09375⌋ = 10.
        let wall = map.cells_of(Category::Wall);
        assert!(wall.len() > 20, "wall cells {}", wall.len());
        assert!(wall.iter().all(|&(r, _)| r == 10), "{wall:?}");
        // Floor only in front of the wall, nothing seen beyond it.
        assert!(
            map.cells_of(Category::Floor)
                .iter()
                .all(|&(r, _)| r > 10 && r < cfg.cells)
        );
        assert!((0..10 * cfg.cells).all(|i| map.labels[i] as usize == UNKNOWN_CHANNEL));
        // Heights: every wall cell holds a kept wall point; the wall straight ahead is seen
        // up to near the top of the band (the top image row sees it at about 1.49 m).
        for &(r, c) in &wall {
            let h = map.height(r, c).unwrap();
            assert!((0.0..=cfg.max_height).contains(&h), "wall height {h}");
        }
        let ahead = map.height(10, cfg.cells / 2).unwrap();
        assert!(ahead > 1.4 && ahead <= cfg.max_height, "{ahead}");
    }
}

#[test]
fn height_band_and_highest_point() {
    let cfg = MapConfig::default_preset();
    let pose = Pose::new(0.0, 0.0, 0.0);
    let win = AgentWindow::new(&pose, &cfg);
    // Five points in five different cells ahead of the agent, at various heights.
    let heights = [1.54f32, 1.56, -0.06, -0.04, 0.0];
    let mut cloud = PointCloud::new();
    for (k, &y) in heights.iter().enumerate() {
        let x = -1.0 + 0.5 * k as f32;
        assert!(cloud.push([x, y, -1.0], Category::Chair));
    }
    // Highest wins: a table top above a chair seat in the same cell.
    assert!(cloud.push([1.52, 0.45, 1.02], Category::Chair));
    assert!(cloud.push([1.53, 0.75, 1.03], Category::Table));
    assert!(cloud.push([1.54, 0.30, 1.01], Category::Floor));
    let mut map = TopDownMap::unknown(1);
    aggregate([&cloud], &pose, &cfg, &mut map);
    for (k, &y) in heights.iter().enumerate() {
        let x = -1.0 + 0.5 * k as f32;
        let (r, c) = win.cell_of_world(x, -1.0).unwrap();
        let kept = (-FLOOR_TOLERANCE_M..=cfg.max_height).contains(&y);
        assert_eq!(map.label(r, c).is_some(), kept, "height {y}");
        if kept {
            assert!((map.height(r, c).unwrap() - y).abs() < 1e-6);
        }
    }
    let (r, c) = win.cell_of_world(1.53, 1.02).unwrap();
    assert_eq!(map.label(r, c), Some(Category::Table));
    assert_eq!(map.observed_cells(), 4);
    // A floor at 1 m (standing on a raised floor): the band follows the pose.
    let raised = Pose {
        position: [0.0, 1.0, 0.0],
        heading: 0.0,
    };
    aggregate([&cloud], &raised, &cfg, &mut map);
    for (x, h) in [(-1.0f32, 0.54f32), (-0.5, 0.56)] {
        let (r, c) = win.cell_of_world(x, -1.0).unwrap();
        assert!((map.height(r, c).unwrap() - h).abs() < 1e-5);
    }
    assert_eq!(map.observed_cells(), 2);
}

#[test]
fn ceiling_and_misc_are_not_projected() {
    let camera = Camera::habitat(40, 30);
    let cfg = MapConfig::default_preset();
    let pose = Pose::new(0.0, 0.0, 0.0);
    let (depth, mut labels, _) = analytic_wall(&camera, &pose, 1.5);
    let mut cloud = PointCloud::new();
    let proj = Projector::new(&camera);
    proj.project(
        &pose,
        &depth,
        PixelLabels::Categories(&labels),
        &cfg,
        &mut cloud,
    )
    .unwrap();
    let all = cloud.len();
    assert!(all > 0);
    // Relabel the wall half as ceiling, the floor half as misc: nothing is left.
    for l in labels.iter_mut() {
        *l = match l {
            Some(Category::Wall) => Some(Category::Ceiling),
            Some(_) => Some(Category::Misc),
            None => None,
        };
    }
    proj.project(
        &pose,
        &depth,
        PixelLabels::Categories(&labels),
        &cfg,
        &mut cloud,
    )
    .unwrap();
    assert_eq!(cloud.len(), 0);
    let channels: Vec<u8> = labels
        .iter()
        .map(|l| l.map_or(UNKNOWN_CHANNEL as u8, |c| c as u8))
        .collect();
    proj.project(
        &pose,
        &depth,
        PixelLabels::Channels(&channels),
        &cfg,
        &mut cloud,
    )
    .unwrap();
    assert_eq!(cloud.len(), 0);
    assert!(!cloud.push([0.0, 0.5, -1.0], Category::Ceiling));
    assert!(!cloud.push([0.0, 0.5, -1.0], Category::Misc));
    // Unlabelled pixels and no-hit pixels are skipped too.
    let none = vec![None; labels.len()];
    proj.project(
        &pose,
        &depth,
        PixelLabels::Categories(&none),
        &cfg,
        &mut cloud,
    )
    .unwrap();
    assert_eq!(cloud.len(), 0);
    // Wrong sizes are typed errors.
    let err = proj
        .project(
            &pose,
            &depth[1..],
            PixelLabels::Categories(&none),
            &cfg,
            &mut cloud,
        )
        .unwrap_err();
    assert!(matches!(
        err,
        MappingError::BufferSize {
            field: "depth",
            expected: 1200,
            found: 1199
        }
    ));
}

/// A straight path of `k` poses 0.25 m apart in the room test house, ending at `end`.
fn path(end: Pose, k: usize, turn_deg: f32) -> Vec<Pose> {
    let mut poses = vec![end];
    let mut p = end;
    for _ in 1..k {
        let h = p.heading - turn_deg.to_radians();
        let f = crate::geom::forward(p.heading);
        p = Pose::new(p.position[0] - 0.25 * f.x, p.position[2] - 0.25 * f.z, h);
        poses.push(p);
    }
    poses.reverse();
    poses
}

#[test]
fn five_rendered_frames_agree_with_ground_truth() {
    let house = test_scene::room();
    let table = house.instance_categories();
    let raster = Rasterizer::new(&house);
    let camera = Camera::habitat(160, 120);
    for cfg in [MapConfig::default_preset(), MapConfig::paper()] {
        // Trajectories of 5 poses, all clear of the furniture, ending at random free poses.
        let paths: Vec<Vec<Pose>> = test_scene::random_poses(&house, 40, 0.3, 7)
            .into_iter()
            .map(|end| path(end, 5, 12.0))
            .filter(|ps| {
                ps.iter()
                    .all(|p| test_scene::is_clear(&house, p.position[0], p.position[2], 0.15))
            })
            .take(4)
            .collect();
        assert_eq!(paths.len(), 4);
        for poses in paths {
            let end = *poses.last().unwrap();
            let mut mapper = EgoMapper::new(cfg, &camera).unwrap();
            let mut frame = Frame::new(&camera);
            for p in &poses {
                raster.render(&camera, p, &mut frame, false);
                mapper.push_frame(p, &frame, &table).unwrap();
            }
            assert_eq!(mapper.len(), 5);
            let map = mapper.map(&end);
            // Checked against the all-seeing projection (parts counted in every cell they
            // overlap): the observed map must agree on ≥ 95 % of the cells it observed.
            let gt = ground_truth_map_with(&house, &end, &cfg, CellRule::Overlap);
            let (agree, both) = map.agreement(&gt);
            assert!(
                both > cfg.cells * cfg.cells / 20,
                "only {both} cells observed"
            );
            // Every observed cell lies inside the house.
            assert_eq!(both, map.observed_cells());
            assert!(
                agree >= 0.95,
                "agreement {agree:.4} over {both} cells at {end:?}, {} cells",
                cfg.cells
            );
            // The centre-sampled map differs from observations by one-cell aliasing at every
            // edge (a wall face lands in the cell next to the wall's centre line), but no more.
            let (centre, _) = map.agreement(&ground_truth_map(&house, &end, &cfg));
            assert!(centre >= 0.8, "centre-sampled agreement {centre:.4}");
        }
    }
}

#[test]
fn object_seen_only_in_an_old_frame_stays_in_place() {
    let house = test_scene::room();
    let table = house.instance_categories();
    let raster = Rasterizer::new(&house);
    let camera = Camera::habitat(160, 120);
    let cfg = MapConfig::default_preset();
    // First look at the toilet (x 2.9, z 0.3, against the z = 0 wall), then walk away from it
    // while turning round: the toilet is only in the first frame.
    let headings = [0.0f32, 100.0, 150.0, 180.0, -160.0];
    let poses: Vec<Pose> = headings
        .iter()
        .enumerate()
        .map(|(k, h)| Pose::new(2.5 - 0.1 * k as f32, 1.4 + 0.25 * k as f32, h.to_radians()))
        .collect();
    assert!(
        poses
            .iter()
            .all(|p| test_scene::is_clear(&house, p.position[0], p.position[2], 0.15))
    );
    let end = *poses.last().unwrap();
    let mut mapper = EgoMapper::new(cfg, &camera).unwrap();
    let mut frame = Frame::new(&camera);
    let mut latest_only = EgoMapper::new(MapConfig { history: 4, ..cfg }, &camera).unwrap();
    for (k, p) in poses.iter().enumerate() {
        raster.render(&camera, p, &mut frame, false);
        let toilet_seen = frame
            .categories(&table)
            .iter()
            .filter(|c| **c == Some(Category::Toilet))
            .count();
        assert_eq!(
            toilet_seen > 0,
            k == 0,
            "toilet pixels in frame {k}: {toilet_seen}"
        );
        mapper.push_frame(p, &frame, &table).unwrap();
        latest_only.push_frame(p, &frame, &table).unwrap();
    }
    // With 4 frames of history the first one is gone, and so is the toilet.
    assert!(latest_only.map(&end).cells_of(Category::Toilet).is_empty());
    let map = mapper.map(&end);
    let gt = ground_truth_map(&house, &end, &cfg);
    let seen = map.cells_of(Category::Toilet);
    let truth = gt.cells_of(Category::Toilet);
    assert!(seen.len() >= 8, "toilet cells {}", seen.len());
    let near_truth = |&(r, c): &(usize, usize)| {
        truth
            .iter()
            .any(|&(tr, tc)| tr.abs_diff(r) <= 1 && tc.abs_diff(c) <= 1)
    };
    assert!(seen.iter().all(near_truth), "{seen:?} vs {truth:?}");
    let exact = seen.iter().filter(|c| truth.contains(c)).count();
    assert!(
        exact * 10 >= seen.len() * 7,
        "{exact} of {} exact",
        seen.len()
    );
    // The toilet is behind the agent now (it faces about +z): lower half of the map.
    assert!(seen.iter().all(|&(r, _)| r >= cfg.cells / 2));
}

/// A house of loose boxes (one object per box), no rooms.
fn boxes_house(boxes: &[(Category, OrientedBox)]) -> House {
    test_scene::loose_boxes(boxes, 10.0)
}

#[test]
fn ground_truth_rules() {
    let ob = OrientedBox::on_floor;
    let house = boxes_house(&[
        (
            Category::Floor,
            OrientedBox::from_min_max([-2.0, -0.1, -2.0], [2.0, 0.0, 2.0]),
        ),
        // A shelf entirely above 1.55 m: ignored, floor below it.
        (Category::Shelving, ob(-1.0, -1.0, 0.5, 0.5, 1.6, 1.8, 0.0)),
        // A tall cabinet: clipped to 1.55 m.
        (Category::Cabinet, ob(1.0, -1.0, 0.5, 0.5, 0.0, 2.0, 0.0)),
        // A lamp (misc) and a ceiling: not projected.
        (Category::Misc, ob(-1.0, 1.0, 0.5, 0.5, 0.0, 1.0, 0.0)),
        (Category::Ceiling, ob(1.0, 1.0, 0.5, 0.5, 0.5, 0.6, 0.0)),
        // A table over a rug: the higher wins; a rotated sofa.
        (Category::Objects, ob(0.0, 0.0, 0.8, 0.8, 0.0, 0.02, 0.0)),
        (Category::Table, ob(0.0, 0.0, 0.4, 0.4, 0.0, 0.75, 0.0)),
        (Category::Sofa, ob(0.0, -1.5, 1.0, 0.3, 0.0, 0.4, 0.6)),
    ]);
    let cfg = MapConfig::default_preset();
    let pose = Pose::new(0.0, 0.0, 0.3);
    let gt = ground_truth_map(&house, &pose, &cfg);
    let win = AgentWindow::new(&pose, &cfg);
    let at = |x: f32, z: f32| {
        let (r, c) = win.cell_of_world(x, z).unwrap();
        (gt.label(r, c), gt.height(r, c))
    };
    assert_eq!(at(-1.0, -1.0), (Some(Category::Floor), Some(0.0)));
    assert_eq!(at(1.0, -1.0), (Some(Category::Cabinet), Some(1.55)));
    assert_eq!(at(-1.0, 1.0).0, Some(Category::Floor));
    assert_eq!(at(1.0, 1.0).0, Some(Category::Floor));
    assert_eq!(at(0.0, 0.0).0, Some(Category::Table));
    assert_eq!(at(0.3, 0.3).0, Some(Category::Objects));
    assert_eq!(at(0.0, -1.5).0, Some(Category::Sofa));
    // Outside the floor: unknown.
    assert_eq!(at(2.5, 0.0), (None, None));
    // Every cell whose centre lies in the rotated sofa's footprint is sofa (and no other).
    let sofa = house.objects[7].parts[0];
    for row in 0..cfg.cells {
        for col in 0..cfg.cells {
            let [x, z] = win.cell_center_world(row, col);
            let inside = sofa.footprint_distance(x, z) == 0.0;
            assert_eq!(
                gt.label(row, col) == Some(Category::Sofa),
                inside,
                "{row},{col}"
            );
        }
    }
    // Overlap rule: a cell is sofa iff the footprint overlaps its square, checked by dense
    // sampling of the square (a superset of the centre rule's cells).
    let over = ground_truth_map_with(&house, &pose, &cfg, CellRule::Overlap);
    let s = cfg.cell_m();
    let (mut centre_cells, mut overlap_cells) = (0, 0);
    for row in 0..cfg.cells {
        for col in 0..cfg.cells {
            let (r0, f0) = win.cell_center_agent(row, col);
            let sampled = (0..=20).any(|i| {
                (0..=20).any(|j| {
                    let r = r0 + s * (i as f32 / 20.0 - 0.5) * 0.98;
                    let f = f0 + s * (j as f32 / 20.0 - 0.5) * 0.98;
                    let w = pose.agent_to_world(r, f);
                    sofa.footprint_distance(w.x, w.y) == 0.0
                })
            });
            let is_sofa = over.label(row, col) == Some(Category::Sofa);
            if sampled != is_sofa {
                // Only slivers thinner than the sampling margin may disagree.
                let w = pose.agent_to_world(r0, f0);
                let d = sofa.footprint_distance(w.x, w.y);
                assert!(d > 0.4 * s && d < 0.75 * s, "{row},{col}: {d}");
            }
            overlap_cells += is_sofa as usize;
            let centre_sofa = gt.label(row, col) == Some(Category::Sofa);
            centre_cells += centre_sofa as usize;
            assert!(!centre_sofa || is_sofa, "{row},{col}");
        }
    }
    assert!(overlap_cells > centre_cells);
    // The clipped cabinet stays at 1.55 m; overlap never observes fewer cells.
    let (r, c) = win.cell_of_world(1.0, -1.0).unwrap();
    assert_eq!(over.height(r, c), Some(1.55));
    assert!(over.observed_cells() >= gt.observed_cells());
}

#[test]
fn one_hot_is_channel_major() {
    let mut map = TopDownMap::unknown(3);
    map.labels[4] = Category::Bed as u8;
    map.labels[0] = Category::Wall as u8;
    let v = map.to_one_hot();
    assert_eq!(v.len(), NUM_CHANNELS * 9);
    assert_eq!(v[Category::Bed.channel() * 9 + 4], 1.0);
    assert_eq!(v[0], 1.0);
    assert_eq!(v[UNKNOWN_CHANNEL * 9 + 1], 1.0);
    assert_eq!(v[UNKNOWN_CHANNEL * 9 + 4], 0.0);
    for i in 0..9 {
        let s: f32 = (0..NUM_CHANNELS).map(|c| v[c * 9 + i]).sum();
        assert_eq!(s, 1.0);
    }
    let img = map.to_image(4);
    assert_eq!(img.dimensions(), (12, 12));
    assert_eq!(img.get_pixel(0, 0).0, Category::Wall.color());
}

#[test]
fn config_validation() {
    assert!(MapConfig::default_preset().validate().is_ok());
    assert_eq!(MapConfig::paper().cells, 128);
    let bad = MapConfig {
        cells: 0,
        ..MapConfig::default_preset()
    };
    assert!(matches!(
        EgoMapper::new(bad, &Camera::habitat(8, 8)),
        Err(MappingError::Config { field: "cells", .. })
    ));
    let bad = MapConfig {
        size_m: f32::NAN,
        ..MapConfig::default_preset()
    };
    assert!(bad.validate().is_err());
}

#[test]
fn history_keeps_the_last_frames() {
    let camera = Camera::habitat(16, 12);
    let cfg = MapConfig::default_preset();
    let mut mapper = EgoMapper::new(cfg, &camera).unwrap();
    for k in 0..8 {
        let pose = Pose::new(k as f32, 0.0, 0.0);
        let (depth, labels, _) = analytic_wall(&camera, &pose, 1.0);
        mapper
            .push(&pose, &depth, PixelLabels::Categories(&labels))
            .unwrap();
        assert_eq!(mapper.len(), (k + 1).min(5));
    }
    let first: Vec<f32> = mapper.clouds().map(|(p, _)| p.position[0]).collect();
    assert_eq!(first, vec![3.0, 4.0, 5.0, 6.0, 7.0]);
    mapper.clear();
    assert!(mapper.is_empty());
    assert_eq!(mapper.map(&Pose::new(0.0, 0.0, 0.0)).observed_cells(), 0);
}

proptest! {
    #[test]
    fn point_lands_in_documented_cell(
        px in -20.0f32..20.0, pz in -20.0f32..20.0, heading in -3.2f32..3.2,
        right in -3.4f32..3.4, forward in -3.4f32..3.4, y in 0.0f32..1.5,
        cells in prop::sample::select(vec![16usize, 64, 100, 128]),
    ) {
        let cfg = MapConfig { cells, ..MapConfig::default_preset() };
        let pose = Pose::new(px, pz, heading);
        let w = pose.agent_to_world(right, forward);
        // The point's exact agent-frame coordinates, and how far they are from a cell edge.
        let (r, f) = agent_f64(&pose, w.x, w.y);
        let s = cfg.size_m as f64 / cells as f64;
        let edge = |v: f64| {
            let t = (v + 3.0) / s;
            (t - t.round()).abs() * s
        };
        prop_assume!(edge(r) > 1e-4 && edge(f) > 1e-4);
        let expected = formula_cell(&cfg, r, f);
        let mut cloud = PointCloud::new();
        cloud.push([w.x, y, w.y], Category::Bed);
        let mut map = TopDownMap::unknown(1);
        aggregate([&cloud], &pose, &cfg, &mut map);
        let found = map.cells_of(Category::Bed);
        prop_assert_eq!(found.first().copied(), expected);
        prop_assert!(found.len() <= 1);
        prop_assert_eq!(AgentWindow::new(&pose, &cfg).cell_of_world(w.x, w.y), expected);
        // Cell centres map back to their cell.
        if let Some((row, col)) = expected {
            let win = AgentWindow::new(&pose, &cfg);
            let [cx, cz] = win.cell_center_world(row, col);
            prop_assert_eq!(win.cell_of_world(cx, cz), Some((row, col)));
        }
    }
}

/// Every compiled version this CPU can run (see [`simd`]).
fn levels() -> Vec<simd::Level> {
    [
        simd::Level::Baseline,
        simd::Level::Avx2,
        simd::Level::Avx512,
    ]
    .into_iter()
    .filter(|&l| l <= simd::supported())
    .collect()
}

/// Compare two maps cell by cell (labels, and heights as f32 `==`).
fn assert_same_map(a: &TopDownMap, b: &TopDownMap, what: &str) {
    assert_eq!(a.cells, b.cells, "{what}: cells");
    let diff = (0..a.len())
        .filter(|&i| a.labels[i] != b.labels[i] || a.heights[i] != b.heights[i])
        .count();
    assert_eq!(diff, 0, "{what}: {diff} cells differ");
}

/// The fast path (both kernels) on `clouds`, checked against the reference.
fn check_fast_equals_reference(clouds: &[PointCloud], pose: &Pose, cfg: &MapConfig) {
    let mut reference = TopDownMap::unknown(1);
    aggregate_reference(clouds, pose, cfg, &mut reference);
    let mut fast = TopDownMap::unknown(3);
    aggregate(clouds, pose, cfg, &mut fast);
    assert_same_map(&fast, &reference, "aggregate");
    let mut mapper = EgoMapper::new(*cfg, &Camera::habitat(4, 3)).unwrap();
    for c in clouds {
        mapper.push_cloud(pose, c.clone());
    }
    let held = clouds.len().min(cfg.history);
    let mut kept = TopDownMap::unknown(1);
    aggregate_reference(&clouds[clouds.len() - held..], pose, cfg, &mut kept);
    for level in levels() {
        let m = simd::capped(level, || mapper.map(pose));
        assert_same_map(&m, &kept, &format!("{level:?}"));
    }
    assert_same_map(&mapper.map_reference(pose), &kept, "map_reference");
}

proptest! {
    #[test]
    fn fast_aggregate_equals_the_definition(
        px in -5.0f32..5.0, pz in -5.0f32..5.0, heading in -3.2f32..3.2,
        cells in prop::sample::select(vec![8usize, 64, 128, 255, 256, 300]),
        pts in prop::collection::vec(
            (-40i32..40, -40i32..40, -0.6f32..0.6, -0.6f32..0.6, 0usize..12, 0usize..40),
            1..600,
        ),
        chunky in prop::bool::ANY,
    ) {
        let cfg = MapConfig { cells, ..MapConfig::default_preset() };
        let pose = Pose::new(px, pz, heading);
        let s = cfg.cell_m();
        // Points anywhere in and around the window, many exactly on cell edges (offset ±0.5),
        // heights from a few values (ties between labels), some outside the height band.
        let heights = [-0.2f32, -0.05, -0.0, 0.0, 0.3, 0.3, 0.9, 1.2, 1.55, 1.55, 1.6, 1.8];
        let mut clouds = vec![PointCloud::new(), PointCloud::new(), PointCloud::new()];
        for (k, &(i, j, oi, oj, y, c)) in pts.iter().enumerate() {
            let scale = cells as f32 / 64.0;
            let right = ((i as f32 * scale).floor() + 0.5 + oi.clamp(-0.5, 0.5)) * s;
            let forward = ((j as f32 * scale).floor() + 0.5 + oj.clamp(-0.5, 0.5)) * s;
            let w = pose.agent_to_world(right, forward);
            // Either spread over the clouds or in long runs (chunks wholly in the window).
            let cloud = if chunky { k * 3 / pts.len() } else { k % 3 };
            clouds[cloud].push([w.x, heights[y], w.y], Category::ALL[c]);
        }
        check_fast_equals_reference(&clouds, &pose, &cfg);
    }
}

#[test]
fn fast_aggregate_equals_the_definition_on_rendered_houses() {
    let camera = Camera::habitat(160, 120);
    for seed in [20000u64, 3] {
        let house = crate::scene::generate(seed);
        let table = house.instance_categories();
        let raster = Rasterizer::new(&house);
        let mut frame = Frame::new(&camera);
        for cfg in [MapConfig::default_preset(), MapConfig::paper()] {
            for end in test_scene::random_poses(&house, 3, 0.25, seed) {
                let mut mapper = EgoMapper::new(cfg, &camera).unwrap();
                // One mapper per compiled version, each run with that version only.
                let mut others: Vec<(simd::Level, EgoMapper)> = levels()
                    .into_iter()
                    .map(|l| (l, EgoMapper::new(cfg, &camera).unwrap()))
                    .collect();
                let mut clouds = Vec::new();
                for p in path(end, 7, 10.0) {
                    raster.render(&camera, &p, &mut frame, false);
                    mapper.push_frame(&p, &frame, &table).unwrap();
                    clouds.push(mapper.clouds().last().unwrap().1.clone());
                    for (level, m) in &mut others {
                        simd::capped(*level, || m.push_frame(&p, &frame, &table)).unwrap();
                        // Every compiled version of the projection gives the same points.
                        assert_eq!(m.clouds().last().unwrap().1, clouds.last().unwrap());
                    }
                }
                // The latest pose, and one beside it (other cells, other chunk classes).
                let aside = Pose::new(end.position[0] + 0.37, end.position[2] - 0.21, 1.3);
                for pose in [end, aside] {
                    let reference = mapper.map_reference(&pose);
                    assert!(reference.observed_cells() > cfg.cells * cfg.cells / 20);
                    for (level, other) in &others {
                        let m = simd::capped(*level, || mapper.map(&pose));
                        assert_same_map(&m, &reference, &format!("seed {seed}, {level:?}"));
                        let m = simd::capped(*level, || other.map(&pose));
                        assert_same_map(&m, &reference, &format!("all {level:?}"));
                    }
                    let mut m = TopDownMap::unknown(1);
                    aggregate(&clouds[2..], &pose, &cfg, &mut m);
                    assert_same_map(&m, &reference, "aggregate of the clouds");
                }
            }
        }
    }
}

#[test]
fn ties_across_frames_stay_with_the_oldest_frame_through_renumbering() {
    // 40 frames, each one point per cell of a small patch at the same height, labels changing
    // per frame: the oldest held frame must win every cell, however the frames are numbered.
    let cfg = MapConfig::default_preset();
    let pose = Pose::new(1.0, 2.0, 0.4);
    let mut mapper = EgoMapper::new(cfg, &Camera::habitat(4, 3)).unwrap();
    let labels = [
        Category::Bed,
        Category::Sofa,
        Category::Table,
        Category::Toilet,
    ];
    for k in 0..40 {
        let mut cloud = PointCloud::new();
        for i in 0..6 {
            for j in 0..6 {
                let w = pose.agent_to_world(0.1 * i as f32 - 0.3, 0.1 * j as f32);
                cloud.push([w.x, 0.7, w.y], labels[k % 4]);
            }
        }
        mapper.push_cloud(&pose, cloud);
        let reference = mapper.map_reference(&pose);
        let oldest = labels[(k + 1).saturating_sub(5) % 4];
        assert_eq!(reference.cells_of(oldest).len(), 36, "frame {k}");
        for level in levels() {
            let m = simd::capped(level, || mapper.map(&pose));
            assert_same_map(&m, &reference, &format!("frame {k}, {level:?}"));
        }
    }
}

#[test]
fn many_clouds_fall_back_to_the_reference() {
    let cfg = MapConfig::default_preset();
    let pose = Pose::new(0.5, -0.5, 0.3);
    let clouds: Vec<PointCloud> = (0..20)
        .map(|k| {
            let mut c = PointCloud::new();
            let w = pose.agent_to_world(0.01 * k as f32, 0.5);
            // Equal heights: the first cloud must win.
            c.push([w.x, 0.5, w.y], Category::ALL[k % 40]);
            c
        })
        .collect();
    let mut fast = TopDownMap::unknown(1);
    aggregate(&clouds, &pose, &cfg, &mut fast);
    let mut reference = TopDownMap::unknown(1);
    aggregate_reference(&clouds, &pose, &cfg, &mut reference);
    assert_same_map(&fast, &reference, "20 clouds");
    let mut five = TopDownMap::unknown(1);
    aggregate(&clouds[..5], &pose, &cfg, &mut five);
    let cell = AgentWindow::new(&pose, &cfg).cell_of_world(clouds[0].x[0], clouds[0].z[0]);
    let (r, c) = cell.unwrap();
    assert_eq!(five.label(r, c), Some(Category::ALL[0]));
}

#[test]
fn projection_equals_view_unproject() {
    let house = test_scene::room();
    let table = house.instance_categories();
    let raster = Rasterizer::new(&house);
    let camera = Camera::habitat(64, 48);
    let cfg = MapConfig {
        max_height: 10.0,
        ..MapConfig::default_preset()
    };
    let pose = Pose::new(3.0, 2.5, 0.9);
    let mut frame = Frame::new(&camera);
    raster.render(&camera, &pose, &mut frame, false);
    let mut cloud = PointCloud::new();
    Projector::new(&camera)
        .project_frame(&pose, &frame, &table, &cfg, &mut cloud)
        .unwrap();
    // Every pixel with depth and a projected category, in pixel order.
    let view = camera.view(&pose);
    let mut k = 0;
    for row in 0..camera.height {
        for col in 0..camera.width {
            let d = frame.depth[row * camera.width + col];
            let cat = frame.category_at(&table, col, row);
            if d > 0.0 && cat.is_some_and(|c| c.is_projected()) {
                let (p, c) = cloud.point(k).unwrap();
                let q = view.unproject(col, row, d);
                assert!((0..3).all(|i| (p[i] - q[i]).abs() < 1e-4), "{p:?} vs {q:?}");
                assert_eq!(Some(c), cat);
                k += 1;
            }
        }
    }
    assert_eq!(k, cloud.len());
    assert!(k > camera.width * camera.height / 2);
}
