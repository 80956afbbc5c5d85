//! Behaviour of the renderers: analytic depths, rasterizer = ray caster, clipping, culling,
//! colour determinism.

use super::test_scene;
use super::*;
use crate::geom::{OrientedBox, Pose};
use crate::labels::Category;
use crate::scene::House;
use proptest::prelude::*;

/// A house of loose boxes (one object per box), no rooms.
fn boxes_house(boxes: &[(Category, OrientedBox)]) -> House {
    test_scene::loose_boxes(boxes, 100.0)
}

fn level_camera(width: usize, height: usize) -> Camera {
    Camera {
        pitch_deg: 0.0,
        ..Camera::habitat(width, height)
    }
}

/// Render with both renderers.
fn both(house: &House, cam: &Camera, pose: &Pose, rgb: bool) -> (Frame, Frame) {
    let mut a = Frame::new(cam);
    let mut b = Frame::new(cam);
    Rasterizer::new(house).render(cam, pose, &mut a, rgb);
    RayCaster::new(house).render(cam, pose, &mut b, rgb);
    (a, b)
}

/// Pixels whose ids differ or whose depths differ by more than `tol` metres.
fn edge_pixels(a: &Frame, b: &Frame, tol: f32) -> usize {
    (0..a.len())
        .filter(|&i| a.instance[i] != b.instance[i] || (a.depth[i] - b.depth[i]).abs() > tol)
        .count()
}

/// `(pixels whose ids differ, largest depth difference where ids agree)`.
fn compare(a: &Frame, b: &Frame) -> (usize, f32) {
    let mut wrong = 0;
    let mut worst = 0.0f32;
    for i in 0..a.len() {
        if a.instance[i] != b.instance[i] {
            wrong += 1;
        } else {
            worst = worst.max((a.depth[i] - b.depth[i]).abs());
        }
    }
    (wrong, worst)
}

#[test]
fn wall_ahead_reads_its_distance_on_every_pixel() {
    // Fronto-parallel wall: the z-depth (not the ray length) is the distance on every pixel.
    for (heading, dist) in [(0.0f32, 3.0f32), (0.7, 2.2), (-2.5, 0.8)] {
        let f = crate::geom::forward(heading);
        let c = [f.x * (dist + 0.25), 1.25, f.z * (dist + 0.25)];
        let wall = OrientedBox {
            center: c,
            half: [50.0, 50.0, 0.25],
            yaw: heading,
        };
        let house = boxes_house(&[(Category::Wall, wall)]);
        let cam = level_camera(33, 21);
        let pose = Pose::new(0.0, 0.0, heading);
        let (a, b) = both(&house, &cam, &pose, false);
        for f in [&a, &b] {
            assert!(f.instance.iter().all(|&i| i == 1));
            for &d in &f.depth {
                assert!((d - dist).abs() < 1e-4, "depth {d}, expected {dist}");
            }
        }
    }
}

#[test]
fn floor_depth_matches_the_analytic_plane() {
    let floor = OrientedBox::from_min_max([-200.0, -0.1, -200.0], [200.0, 0.0, 200.0]);
    let house = boxes_house(&[(Category::Floor, floor)]);
    for (w, h) in [(129usize, 129usize), (160, 120)] {
        let cam = Camera::habitat(w, h);
        let pose = Pose::new(0.3, -0.2, 0.4);
        let (a, b) = both(&house, &cam, &pose, false);
        let focal = cam.focal_px();
        let (sp, cp) = cam.pitch_deg.to_radians().sin_cos();
        let mut checked = 0;
        for row in 0..h {
            // The ray through this row has the vertical component sin p + b cos p per unit of
            // z-depth (independent of the column), so the floor is at z = -1.25 / that.
            let b_row = -(row as f32 + 0.5 - h as f32 * 0.5) / focal;
            let dy = sp + b_row * cp;
            if dy > -0.05 {
                continue;
            }
            let expected = -cam.height_m / dy;
            for col in [0, w / 3, w / 2, w - 1] {
                for f in [&a, &b] {
                    let d = f.depth[row * w + col];
                    assert!(
                        (d - expected).abs() < 1e-4,
                        "row {row} col {col}: {d} vs {expected}"
                    );
                    assert_eq!(f.instance[row * w + col], 1);
                }
                checked += 1;
            }
        }
        assert!(checked > 100);
        if w % 2 == 1 && h % 2 == 1 {
            // Centre pixel: along the optical axis, 1.25 / sin 30° away.
            let d = a.depth[(h / 2) * w + w / 2];
            assert!((d - 2.5).abs() < 1e-4, "centre depth {d}");
        }
    }
}

#[test]
fn box_behind_the_camera_is_not_drawn() {
    let behind = OrientedBox::on_floor(0.0, 2.0, 1.0, 1.0, 0.0, 2.0, 0.3);
    let house = boxes_house(&[(Category::Cabinet, behind)]);
    for cam in [Camera::habitat(64, 48), level_camera(64, 48)] {
        let (a, b) = both(&house, &cam, &Pose::new(0.0, 0.0, 0.0), true);
        for f in [&a, &b] {
            assert!(f.instance.iter().all(|&i| i == 0));
            assert!(f.depth.iter().all(|&d| d == 0.0));
            assert!(f.rgb.iter().all(|&c| c == 0));
        }
    }
    // The same box in front is drawn.
    let (a, _) = both(
        &house,
        &level_camera(64, 48),
        &Pose::new(0.0, 0.0, std::f32::consts::PI),
        false,
    );
    assert!(a.instance.iter().filter(|&&i| i == 1).count() > 100);
}

#[test]
fn bvh_traversal_equals_brute_force() {
    use rand::{Rng, SeedableRng};
    let house = test_scene::stress(3, 600);
    let rc = RayCaster::new(&house);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut hits = 0;
    for _ in 0..4000 {
        let o = [
            rng.random_range(-1.0..16.0f32),
            rng.random_range(-0.5..3.0f32),
            rng.random_range(-1.0..16.0f32),
        ];
        let d = [
            rng.random_range(-1.0..1.0f32),
            rng.random_range(-1.0..1.0f32),
            rng.random_range(-1.0..1.0f32),
        ];
        let a = rc.trace(o, d);
        assert_eq!(a, rc.trace_brute(o, d));
        hits += a.is_some() as usize;
    }
    assert!(hits > 2000);
}

#[test]
fn near_plane_clipping_close_to_walls_and_corners() {
    let house = test_scene::room();
    let cam = Camera::habitat(80, 60);
    let level = level_camera(80, 60);
    // Eyes a few millimetres to centimetres from the north wall (z = 0), looking along it or
    // obliquely at it, and next to the rotated cabinet's corners.
    let mut poses = Vec::new();
    for (k, gap) in [0.002f32, 0.009, 0.011, 0.03].into_iter().enumerate() {
        for heading in [0.0f32, 0.8, 1.5, -1.2, 2.9] {
            poses.push(Pose::new(2.0 + 0.3 * k as f32, gap, heading));
        }
    }
    let cab = house
        .objects
        .iter()
        .find(|o| o.category == Category::Cabinet)
        .unwrap()
        .parts[0];
    for (i, c) in cab.footprint().iter().enumerate() {
        let out = nalgebra::Vector2::new(c.x - cab.center[0], c.y - cab.center[2]).normalize();
        for gap in [0.004f32, 0.012, 0.05] {
            let p = c + out * gap;
            for dh in [-0.6f32, 0.0, 0.6] {
                let h = crate::geom::heading_towards(
                    p,
                    nalgebra::Vector2::new(cab.center[0], cab.center[2]),
                );
                poses.push(Pose::new(p.x, p.y, h + dh + 0.1 * i as f32));
            }
        }
    }
    let ra = Rasterizer::new(&house);
    let rc = RayCaster::new(&house);
    let mut fa = Frame::new(&cam);
    let mut fb = Frame::new(&cam);
    let mut near_pixels = 0;
    for pose in &poses {
        for camera in [&cam, &level] {
            ra.render(camera, pose, &mut fa, false);
            rc.render(camera, pose, &mut fb, false);
            let (wrong, worst) = compare(&fa, &fb);
            assert!(wrong <= 2, "{wrong} pixels differ at {pose:?}");
            assert!(worst < 1e-3, "depth differs by {worst} at {pose:?}");
            // (Holes are legitimate here: a wall closer than NEAR straight ahead is clipped.)
            near_pixels += fa.depth.iter().filter(|&&d| d < 0.1).count();
        }
    }
    // The views really do cut surfaces with the near plane.
    assert!(near_pixels > 1000, "{near_pixels}");
}

#[test]
fn rgb_is_deterministic_and_varies_per_instance() {
    let house = test_scene::room();
    let cam = Camera::habitat(128, 96);
    let pose = Pose::new(1.6, 2.3, -1.9);
    let mut a = Frame::new(&cam);
    let mut b = Frame::new(&cam);
    Rasterizer::new(&house).render(&cam, &pose, &mut a, true);
    Rasterizer::new(&house).render(&cam, &pose, &mut b, true);
    assert_eq!(a, b);
    assert_eq!(a.rgb.len(), 3 * cam.width * cam.height);
    let chairs: Vec<u32> = house
        .instances_of(Category::Chair)
        .map(|o| o.instance_id)
        .collect();
    assert_eq!(chairs.len(), 2);
    let mean = |id: u32| {
        let mut s = [0.0f64; 3];
        let mut n = 0usize;
        for i in 0..a.len() {
            if a.instance[i] == id {
                for (acc, &c) in s.iter_mut().zip(&a.rgb[3 * i..3 * i + 3]) {
                    *acc += c as f64;
                }
                n += 1;
            }
        }
        assert!(n > 30, "instance {id} covers {n} pixels");
        s.map(|v| v / n as f64)
    };
    let (m0, m1) = (mean(chairs[0]), mean(chairs[1]));
    let diff: f64 = (0..3).map(|k| (m0[k] - m1[k]).abs()).sum();
    assert!(diff > 10.0, "chairs look alike: {m0:?} vs {m1:?}");
    // Ray caster colours agree with the rasterizer's (same hit points up to rounding).
    let mut c = Frame::new(&cam);
    RayCaster::new(&house).render(&cam, &pose, &mut c, true);
    let off = (0..a.len())
        .filter(|&i| (0..3).any(|k| a.rgb[3 * i + k].abs_diff(c.rgb[3 * i + k]) > 3))
        .count();
    assert!(off * 200 < a.len(), "{off} pixels differ in colour");
    // Colour is not rendered unless asked for, and the frame is reusable.
    Rasterizer::new(&house).render(&cam, &pose, &mut a, false);
    assert!(a.rgb.is_empty());
    assert_eq!(a.instance, b.instance);
}

#[test]
fn frame_adapts_to_the_camera_and_maps_categories() {
    let house = test_scene::room();
    let small = Camera::habitat(20, 10);
    let big = Camera::habitat(40, 30);
    let mut f = Frame::new(&small);
    let ra = Rasterizer::new(&house);
    let pose = Pose::new(3.0, 2.5, 0.3);
    ra.render(&big, &pose, &mut f, false);
    assert_eq!(
        (f.width, f.height, f.depth.len(), f.instance.len()),
        (40, 30, 1200, 1200)
    );
    let table = house.instance_categories();
    let cats = f.categories(&table);
    assert!(cats.iter().all(|c| c.is_some()));
    // Looking down from inside the room, the bottom row sees the floor.
    assert_eq!(f.category_at(&table, 20, 29), Some(Category::Floor));
}

fn assert_agree(house: &House, ra: &Rasterizer, rc: &RayCaster, cam: &Camera, pose: &Pose) {
    let mut a = Frame::new(cam);
    let mut b = Frame::new(cam);
    ra.render(cam, pose, &mut a, false);
    rc.render(cam, pose, &mut b, false);
    // Allowed: at most 0.1 % of pixels that differ, in id or by more than 1 mm of depth:
    // pixel centres within rounding of an edge. That is a silhouette (another id) or a crease
    // of one box where a fronto-parallel face meets one seen at a grazing angle (same id,
    // centimetres apart: cluttered house, x 6.344, z 1.705, heading −1.259, camera 1.44 m,
    // pitch −27.6°, pixel (14, 10): 0.499 m on the front face, 0.565 m on the side face).
    let edge = edge_pixels(&a, &b, 1e-3);
    assert!(
        edge * 1000 <= a.len(),
        "{edge} of {} pixels differ (id, or depth by > 1 mm) at {pose:?} {cam:?}",
        a.len()
    );
    assert!(a.instance.iter().any(|&i| i != 0));
    let _ = house;
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn rasterizer_equals_ray_caster_in_the_room(
        x in 0.02f32..5.98, z in 0.02f32..4.98, heading in -3.2f32..3.2,
        height in 0.05f32..2.5, pitch in -85.0f32..60.0, hfov in 40.0f32..120.0,
    ) {
        let house = test_scene::room();
        let cam = Camera { width: 64, height: 48, hfov_deg: hfov, height_m: height, pitch_deg: pitch };
        assert_agree(&house, &Rasterizer::new(&house), &RayCaster::new(&house), &cam, &Pose::new(x, z, heading));
    }

    #[test]
    fn rasterizer_equals_ray_caster_in_a_cluttered_house(
        x in 0.05f32..14.95, z in 0.05f32..14.95, heading in -3.2f32..3.2,
        height in 0.1f32..2.5, pitch in -60.0f32..30.0,
    ) {
        let house = test_scene::stress(11, 500);
        let cam = Camera { height_m: height, pitch_deg: pitch, ..Camera::habitat(64, 64) };
        assert_agree(&house, &Rasterizer::new(&house), &RayCaster::new(&house), &cam, &Pose::new(x, z, heading));
    }
}

#[test]
fn rasterizer_equals_ray_caster_in_the_3000_box_house() {
    // The benchmark house: occlusion culling and clipping at full clutter.
    let house = test_scene::stress(0, 3000);
    let poses = test_scene::random_poses(&house, 8, 0.25, 5);
    assert_eq!(poses.len(), 8);
    let (ra, rc) = (Rasterizer::new(&house), RayCaster::new(&house));
    for pose in &poses {
        assert_agree(&house, &ra, &rc, &Camera::habitat(96, 72), pose);
    }
}

#[test]
fn odd_inputs_do_not_panic() {
    let house = test_scene::room();
    let (ra, rc) = (Rasterizer::new(&house), RayCaster::new(&house));
    let cams = [
        Camera::habitat(0, 0),
        Camera::habitat(1, 1),
        Camera::habitat(7, 300),
        Camera {
            hfov_deg: 179.9,
            ..Camera::habitat(16, 16)
        },
        Camera {
            hfov_deg: 0.01,
            ..Camera::habitat(16, 16)
        },
        Camera {
            pitch_deg: 90.0,
            ..Camera::habitat(16, 16)
        },
        Camera {
            pitch_deg: -90.0,
            height_m: 1e6,
            ..Camera::habitat(16, 16)
        },
    ];
    let poses = [
        Pose::new(f32::NAN, 1.0, 0.0),
        Pose::new(1.0, 1.0, f32::INFINITY),
        Pose::new(1e9, -1e9, 1.0),
        Pose::new(-20.0, 3.0, 0.5),
        Pose::new(3.0, 2.5, 0.0),
    ];
    let mut f = Frame::default();
    for cam in &cams {
        for pose in &poses {
            for rgb in [false, true] {
                ra.render(cam, pose, &mut f, rgb);
                assert_eq!(f.depth.len(), cam.width * cam.height);
                rc.render(cam, pose, &mut f, rgb);
                assert_eq!(f.instance.len(), cam.width * cam.height);
            }
        }
    }
    // An empty house renders nothing.
    let empty = boxes_house(&[]);
    let cam = Camera::habitat(8, 8);
    let (a, b) = both(&empty, &cam, &Pose::new(0.0, 0.0, 0.0), true);
    assert!(a.instance.iter().chain(&b.instance).all(|&i| i == 0));
}

#[test]
fn rasterizer_equals_ray_caster_in_generated_houses() {
    for seed in 0..6u64 {
        let house = crate::scene::generate(seed);
        let poses = test_scene::random_poses(&house, 4, 0.25, seed);
        assert_eq!(poses.len(), 4, "house {seed} has free floor");
        let (ra, rc) = (Rasterizer::new(&house), RayCaster::new(&house));
        for pose in &poses {
            assert_agree(&house, &ra, &rc, &Camera::habitat(96, 72), pose);
        }
    }
}

#[test]
fn the_run_wise_colour_pass_gives_the_bytes_of_shading_pixel_by_pixel() {
    // The materials of 8 generated houses (floors of planks and tiles, painted walls, the
    // furniture's woods, fabrics, ceramics …), at the agent's camera and a level one.
    let mut checked = 0usize;
    for seed in 0..8u64 {
        let house = crate::scene::generate(seed);
        let ra = Rasterizer::new(&house);
        for pose in test_scene::random_poses(&house, 6, 0.25, 100 + seed) {
            for cam in [Camera::habitat(160, 120), level_camera(97, 61)] {
                let mut run_wise = Frame::new(&cam);
                let mut per_pixel = Frame::new(&cam);
                ra.render(&cam, &pose, &mut run_wise, true);
                ra.render_colour_per_pixel(&cam, &pose, &mut per_pixel);
                assert_eq!(run_wise.instance, per_pixel.instance);
                if let Some(i) =
                    (0..run_wise.rgb.len()).find(|&i| run_wise.rgb[i] != per_pixel.rgb[i])
                {
                    panic!(
                        "house {seed} at {pose:?}: byte {i} is {} run-wise, {} pixel by pixel",
                        run_wise.rgb[i], per_pixel.rgb[i]
                    );
                }
                checked += run_wise.instance.iter().filter(|&&id| id != 0).count();
            }
        }
    }
    assert!(checked > 500_000, "{checked} coloured pixels");
}
