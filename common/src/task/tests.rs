//! Tests of episode sampling, episode files and validation on the hand-made sample house.

use super::*;
use crate::labels::Category;
use crate::nav::testing::sample_house;
use crate::nav::{AGENT_RADIUS, NavGrid, SUCCESS_DISTANCE};
use crate::scene::House;
use nalgebra::Vector2;

fn house(seed: u64) -> House {
    sample_house(seed).0
}

/// Independent geodesic field by repeated relaxation sweeps (Bellman-Ford) over 8
/// neighbours without corner cutting, from sources with initial costs.
fn relax_field(grid: &NavGrid, sources: &[(usize, f32)]) -> Vec<f32> {
    let (nx, nz) = (grid.nx() as i64, grid.nz() as i64);
    let mut d = vec![f32::INFINITY; grid.len()];
    for &(s, c) in sources {
        d[s] = d[s].min(c);
    }
    let free = |x: i64, z: i64| {
        x >= 0 && z >= 0 && x < nx && z < nz && grid.is_navigable_index((z * nx + x) as usize)
    };
    loop {
        let mut changed = false;
        for z in 0..nz {
            for x in 0..nx {
                if !free(x, z) {
                    continue;
                }
                let i = (z * nx + x) as usize;
                for dz in -1..=1i64 {
                    for dx in -1..=1i64 {
                        if (dx, dz) == (0, 0) || !free(x + dx, z + dz) {
                            continue;
                        }
                        if dx != 0 && dz != 0 && !(free(x + dx, z) && free(x, z + dz)) {
                            continue;
                        }
                        let step =
                            grid.cell_size() * if dx != 0 && dz != 0 { 2f32.sqrt() } else { 1.0 };
                        let nd = d[((z + dz) * nx + x + dx) as usize] + step;
                        if nd < d[i] - 1e-6 {
                            d[i] = nd;
                            changed = true;
                        }
                    }
                }
            }
        }
        if !changed {
            return d;
        }
    }
}

/// Centre and radius of an object recomputed from its part footprints.
fn center_radius(house: &House, id: u32) -> (Vector2<f32>, f32) {
    let corners: Vec<Vector2<f32>> = house
        .object(id)
        .unwrap()
        .parts
        .iter()
        .flat_map(|p| p.footprint())
        .collect();
    let (mut lo, mut hi) = (Vector2::repeat(f32::MAX), Vector2::repeat(f32::MIN));
    for c in &corners {
        lo = lo.inf(c);
        hi = hi.sup(c);
    }
    let c = (lo + hi) / 2.0;
    (
        c,
        corners.iter().map(|p| (p - c).norm()).fold(0.0, f32::max),
    )
}

fn footprint_distance(house: &House, id: u32, p: Vector2<f32>) -> f32 {
    house
        .object(id)
        .unwrap()
        .parts
        .iter()
        .map(|b| b.footprint_distance(p.x, p.y))
        .fold(f32::INFINITY, f32::min)
}

#[test]
fn sampled_episodes_satisfy_the_distance_rules() {
    let config = SamplerConfig::default();
    let eps = sample_episodes(0..3, 40, 11, &config, house, |_| {}).unwrap();
    assert_eq!(eps.len(), 40);
    let h = house(0);
    let grid = NavGrid::build(&h, AGENT_RADIUS);
    let mut seen = std::collections::BTreeSet::new();
    for cat in [
        Category::Bed,
        Category::Table,
        Category::Sofa,
        Category::Toilet,
    ] {
        let ids: Vec<u32> = h.instances_of(cat).map(|o| o.instance_id).collect();
        // Independent success-region field.
        let goals: Vec<(usize, f32)> = (0..grid.len())
            .filter(|&i| grid.is_navigable_index(i))
            .filter(|&i| {
                ids.iter()
                    .any(|&id| footprint_distance(&h, id, grid.center_of(i)) <= SUCCESS_DISTANCE)
            })
            .map(|i| (i, 0.0))
            .collect();
        let success = relax_field(&grid, &goals);
        for ep in eps.iter().filter(|e| e.object_category == cat.name()) {
            seen.insert(cat);
            let p = Vector2::new(ep.start_position[0], ep.start_position[2]);
            let cell = grid.index_of(p.x, p.y).unwrap();
            assert!(grid.is_navigable_xz(p.x, p.y));
            assert!(h.room_at(p.x, p.y).unwrap().kind.is_valid_start());
            assert!((0..3).contains(&ep.house_seed().unwrap()));
            for &id in &ids {
                let (c, r) = center_radius(&h, id);
                assert!(
                    (p - c).norm() > r + SUCCESS_DISTANCE,
                    "episode {} too close to {id}",
                    ep.episode_id
                );
                assert!(footprint_distance(&h, id, p) > SUCCESS_DISTANCE);
            }
            // The smoothed best path is at most the 8-neighbour distance and at least that
            // over the 8-neighbour metric's worst over-estimate (cos 22.5° ≈ 0.924), minus a
            // cell for discretisation.
            let l = ep.info.geodesic_distance;
            let d8 = success[cell];
            assert!(l <= d8 + 1e-3, "episode {}: {l} vs {d8}", ep.episode_id);
            assert!(
                l >= d8 * 0.92 - 0.05,
                "episode {}: {l} vs {d8}",
                ep.episode_id
            );
            assert!(l.is_finite() && l > 0.0);
            assert!(ids.contains(&ep.info.closest_goal_object_id));
            let (c, _) = center_radius(&h, ep.info.closest_goal_object_id);
            assert!((ep.info.euclidean_distance - (p - c).norm()).abs() < 1e-4);
            let heading = ep.start_pose().heading;
            assert!((-std::f32::consts::PI..=std::f32::consts::PI).contains(&heading));
        }
    }
    // Only categories the house contains; the toilet only from inside its walled-off bathroom.
    assert!(
        eps.iter()
            .all(|e| ["bed", "table", "sofa", "toilet"].contains(&e.object_category.as_str()))
    );
    for e in eps.iter().filter(|e| e.object_category == "toilet") {
        assert!(
            e.start_position[0] > 5.0 && e.start_position[2] > 4.0,
            "{e:?}"
        );
    }
    assert!(seen.len() >= 3, "{seen:?}");
}

#[test]
fn geodesic_rule_uses_the_center_field() {
    // The recomputed geodesic-to-centre of every start exceeds r + D_succ and is ≥ Euclidean.
    let h = house(0);
    let grid = NavGrid::build(&h, AGENT_RADIUS);
    let eps = sample_episodes(0..1, 10, 3, &SamplerConfig::default(), house, |_| {}).unwrap();
    for ep in &eps {
        let cat = ep.category().unwrap();
        for inst in crate::nav::InstanceGoal::of_category(&h, cat) {
            let f = crate::nav::DistanceField::to_instance_center(&grid, &inst);
            let p = Vector2::new(ep.start_position[0], ep.start_position[2]);
            let d = f.at_index(grid.index_of(p.x, p.y).unwrap());
            assert!(d > inst.radius + SUCCESS_DISTANCE);
            assert!(d >= (p - inst.center).norm() - 1e-4);
        }
    }
}

#[test]
fn sampling_is_deterministic_from_the_seed() {
    let c = SamplerConfig::default();
    let a = sample_episodes(0..5, 12, 42, &c, house, |_| {}).unwrap();
    let b = sample_episodes(0..5, 12, 42, &c, house, |_| {}).unwrap();
    let d = sample_episodes(0..5, 12, 43, &c, house, |_| {}).unwrap();
    assert_eq!(a, b);
    assert_ne!(a, d);
    // A tiny cache gives the same episodes.
    let small = SamplerConfig {
        cache_entries: 1,
        ..c
    };
    assert_eq!(
        sample_episodes(0..5, 12, 42, &small, house, |_| {}).unwrap(),
        a
    );
}

#[test]
fn sampling_gives_up_on_houses_without_legal_starts() {
    // A 1.6 m bathroom around a toilet: every point is within r + 1 m of its centre.
    let mut b =
        crate::nav::testing::HouseBuilder::new(0, crate::geom::Rect::new([0.0, 0.0], [1.6, 1.6]));
    b.room(
        crate::scene::RoomKind::Bathroom,
        crate::geom::Rect::new([0.0, 0.0], [1.6, 1.6]),
    );
    b.object(
        Category::Toilet,
        Some(0),
        [0.8, 0.8],
        [0.6, 0.4],
        [0.0, 0.45],
        0.0,
    );
    let tiny = b.build();
    let r = sample_episodes(
        0..2,
        3,
        1,
        &SamplerConfig::default(),
        |_| tiny.clone(),
        |_| {},
    );
    assert!(matches!(r, Err(TaskError::Sampling(_))), "{r:?}");
    assert!(sample_episodes(5..5, 1, 1, &SamplerConfig::default(), house, |_| {}).is_err());
}

fn one_episode() -> Episode {
    sample_episodes(0..1, 1, 5, &SamplerConfig::default(), house, |_| {})
        .unwrap()
        .remove(0)
}

#[test]
fn episode_files_round_trip() {
    let file = EpisodeFile {
        episodes: vec![one_episode()],
    };
    let dir = std::env::temp_dir().join(format!("sscnav-episodes-{}", std::process::id()));
    let path = dir.join("eps.json");
    file.save(&path).unwrap();
    assert_eq!(EpisodeFile::load(&path).unwrap(), file);
    std::fs::remove_dir_all(&dir).unwrap();
    let missing = EpisodeFile::load(&dir.join("nope.json"))
        .unwrap_err()
        .to_string();
    assert!(
        missing.contains("nope.json") && missing.contains("read"),
        "{missing}"
    );
}

#[test]
fn bad_episode_files_are_refused_naming_file_and_field() {
    let good = EpisodeFile {
        episodes: vec![one_episode(), one_episode()],
    }
    .to_json_string();
    // Malformed JSON.
    let e = EpisodeFile::from_json_str("{\"episodes\": [", "data/bad.json")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("data/bad.json") && e.contains("malformed JSON") && e.contains("line"),
        "{e}"
    );
    // A wrongly typed field in the second episode.
    let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
    v["episodes"][1]["start_position"] = serde_json::json!([1.0, "x", 2.0]);
    let e = EpisodeFile::from_json_str(&v.to_string(), "f.json")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("f.json") && e.contains("episodes[1].start_position"),
        "{e}"
    );
    // A missing nested field.
    let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
    v["episodes"][0]["info"]
        .as_object_mut()
        .unwrap()
        .remove("geodesic_distance");
    let e = EpisodeFile::from_json_str(&v.to_string(), "g.json")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("episodes[0].info.geodesic_distance") && e.contains("missing"),
        "{e}"
    );
    // No episodes array.
    let e = EpisodeFile::from_json_str("{\"eps\": []}", "h.json")
        .unwrap_err()
        .to_string();
    assert!(e.contains("h.json") && e.contains("episodes"), "{e}");
}

/// Regression (issue #39): a repeated `episode_id` used to load, and an evaluation then
/// dropped one episode and counted the other twice.
#[test]
fn a_repeated_episode_id_is_refused_naming_both_positions() {
    let mut a = one_episode();
    a.episode_id = "0".into();
    let mut b = a.clone();
    b.episode_id = "1".into();
    let mut c = a.clone();
    c.start_position[0] += 0.5;
    let file = EpisodeFile {
        episodes: vec![a, b, c],
    };
    let e = EpisodeFile::from_json_str(&file.to_json_string(), "dup.json")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("dup.json")
            && e.contains("episodes[2]")
            && e.contains("episodes[0]")
            && e.contains("'0'"),
        "{e}"
    );
}

#[test]
fn a_failed_save_leaves_no_temporary_file() {
    let dir = std::env::temp_dir().join(format!("sscnav-episodes-tmp-{}", std::process::id()));
    // The destination is a directory: the rename fails.
    let target = dir.join("eps.json");
    std::fs::create_dir_all(target.join("inside")).unwrap();
    let file = EpisodeFile {
        episodes: vec![one_episode()],
    };
    let e = file.save(&target).unwrap_err().to_string();
    assert!(e.contains("eps.json") && e.contains("rename"), "{e}");
    assert!(!dir.join("eps.json.tmp").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn validation_refuses_bad_episodes() {
    let (h, ids) = sample_house(0);
    let grid = NavGrid::build(&h, AGENT_RADIUS);
    let ep = one_episode();
    let (cat, pose) = validate_episode(&ep, &h, &grid).unwrap();
    assert_eq!(cat.name(), ep.object_category);
    assert_eq!(pose.position, ep.start_position);

    let mut bad = ep.clone();
    bad.object_category = "unicorn".into();
    let e = validate_episode(&bad, &h, &grid).unwrap_err();
    assert!(
        matches!(e, TaskError::UnknownCategory { .. }) && e.to_string().contains("object_category")
    );
    bad.object_category = "wall".into(); // an mpcat40 name, but not a target
    assert!(matches!(
        validate_episode(&bad, &h, &grid),
        Err(TaskError::UnknownCategory { .. })
    ));
    bad.object_category = "shower".into(); // a target the house lacks
    assert!(matches!(
        validate_episode(&bad, &h, &grid),
        Err(TaskError::CategoryAbsent { .. })
    ));

    let mut bad = ep.clone();
    bad.scene_id = "17DRP5sb8fy".into();
    assert!(matches!(
        validate_episode(&bad, &h, &grid),
        Err(TaskError::UnknownScene { .. })
    ));
    bad.scene_id = "proc_99".into();
    let e = validate_episode(&bad, &h, &grid).unwrap_err();
    assert!(matches!(e, TaskError::SceneMismatch { .. }) && e.to_string().contains("scene_id"));

    let mut bad = ep.clone();
    let sofa = h.object(ids.sofa).unwrap().parts[0].center;
    bad.start_position = [sofa[0], 0.0, sofa[2]];
    let e = validate_episode(&bad, &h, &grid).unwrap_err();
    assert!(
        matches!(e, TaskError::StartNotNavigable { .. })
            && e.to_string().contains("start_position"),
        "{e}"
    );

    let mut bad = ep.clone();
    bad.start_rotation = [0.3, 0.0, 0.0, 0.2];
    assert!(matches!(
        validate_episode(&bad, &h, &grid),
        Err(TaskError::BadField {
            field: "start_rotation",
            ..
        })
    ));
    // The agent stands on the floor: a start above or below it is refused.
    for y in [0.6, 5.0, -0.2] {
        let mut bad = ep.clone();
        bad.start_position[1] = y;
        let e = validate_episode(&bad, &h, &grid).unwrap_err().to_string();
        assert!(e.contains("start_position") && e.contains("floor"), "{e}");
    }
    let mut ok = ep.clone();
    ok.start_position[1] = 0.01;
    assert!(validate_episode(&ok, &h, &grid).is_ok());
    let mut bad = ep;
    bad.start_position[0] = f32::NAN;
    assert!(matches!(
        validate_episode(&bad, &h, &grid),
        Err(TaskError::BadField {
            field: "start_position",
            ..
        })
    ));
}
