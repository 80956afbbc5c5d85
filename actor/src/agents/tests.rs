use super::frontier::map::{CellState, GlobalMap};
use super::frontier::plan;
use super::*;
use sscnav_common::geom::Pose;
use sscnav_common::mapping::{MapConfig, PixelLabels, PointCloud, Projector};
use sscnav_common::render::{Frame, Rasterizer, test_scene};

fn observation(pose: Pose, w: usize, h: usize) -> Observation {
    Observation {
        width: w,
        height: h,
        rgb: Vec::new(),
        depth: vec![0.0; w * h],
        semantic: vec![0; w * h],
        pose,
        object_goal: Category::Bed,
        step: 0,
    }
}

fn start(seed: u64, camera: Camera) -> EpisodeStart {
    EpisodeStart {
        episode_id: "t".into(),
        goal: Category::Bed,
        camera,
        seed,
    }
}

#[test]
fn factory_knows_the_three_agents_and_refuses_others() {
    for name in AGENT_NAMES {
        assert_eq!(make_agent(name).unwrap().name(), name);
    }
    assert_eq!(make_agent("oracle").unwrap().access(), Access::Privileged);
    assert_eq!(make_agent("random").unwrap().access(), Access::Observations);
    assert_eq!(
        make_agent("frontier").unwrap().access(),
        Access::Observations
    );
    let err = make_agent("psychic").err().unwrap().to_string();
    assert!(err.contains("psychic") && err.contains("frontier"), "{err}");
}

fn random_targets(seed: u64, pose: Pose) -> Vec<(f32, f32)> {
    let mut a = random::RandomAgent::new();
    a.reset(&start(seed, Camera::habitat(4, 3)));
    let obs = observation(pose, 4, 3);
    let labels = vec![None; 12];
    (0..200)
        .map(|_| {
            match a.act(
                &Percept {
                    obs: &obs,
                    labels: &labels,
                },
                None,
            ) {
                Action::MoveToward { x, z } => (x, z),
                other => panic!("random agent gave {other:?}"),
            }
        })
        .collect()
}

#[test]
fn random_agent_picks_seeded_points_of_the_window_around_it() {
    let pose = Pose::new(2.0, -1.0, 0.7);
    let pts = random_targets(5, pose);
    assert_eq!(pts, random_targets(5, pose));
    assert_ne!(pts, random_targets(6, pose));
    let (mut ahead, mut behind) = (0, 0);
    for &(x, z) in &pts {
        let (r, f) = pose.world_to_agent(nalgebra::Vector2::new(x, z));
        assert!(r.abs() <= 3.0 + 1e-4 && f.abs() <= 3.0 + 1e-4, "({r}, {f})");
        if f > 0.0 { ahead += 1 } else { behind += 1 }
    }
    // Uniform over the window: both halves are used.
    assert!(ahead > 60 && behind > 60, "{ahead} ahead, {behind} behind");
}

#[test]
fn oracle_without_the_world_stops() {
    let mut o = oracle::OracleAgent::new();
    o.reset(&start(0, Camera::habitat(4, 3)));
    let obs = observation(Pose::new(0.0, 0.0, 0.0), 4, 3);
    assert_eq!(
        o.act(
            &Percept {
                obs: &obs,
                labels: &[None; 12]
            },
            None
        ),
        Action::Stop
    );
}

/// Render the test room from a pose and project it into a fresh map.
fn mapped_room(pose: Pose) -> GlobalMap {
    let house = test_scene::room();
    let table = house.instance_categories();
    let cam = Camera::habitat(80, 60);
    let mut frame = Frame::new(&cam);
    Rasterizer::new(&house).render(&cam, &pose, &mut frame, false);
    let labels = frame.categories(&table);
    let mut map = GlobalMap::new([3.0, 2.5], 0.0, 100, 0.1, 0.18, 0.8, Category::Bed);
    let mut cloud = PointCloud::new();
    let cfg = MapConfig::default_preset();
    Projector::new(&cam)
        .project(
            &pose,
            &frame.depth,
            PixelLabels::Categories(&labels),
            &cfg,
            &mut cloud,
        )
        .unwrap();
    for i in 0..cloud.len() {
        let (p, c) = cloud.point(i).unwrap();
        map.add_point(p, c);
    }
    map
}

#[test]
fn the_map_sees_floor_bed_and_walls_where_they_are() {
    // Looking at +z (heading π) from the middle of the room: the bed lies at
    // x ∈ [0.3, 1.9], z ∈ [2.9, 4.9]; the south wall at z = 5.
    let map = mapped_room(Pose::new(1.6, 1.4, std::f32::consts::PI));
    let idx = |x: f32, z: f32| map.index_of(x, z).unwrap();
    assert_eq!(map.state(idx(1.6, 2.3)), CellState::Free);
    assert_eq!(map.state(idx(1.1, 3.2)), CellState::Obstacle);
    assert!(map.is_target(idx(1.1, 3.2)));
    assert!(map.near_target(idx(1.1, 2.6)));
    assert!(!map.near_target(idx(1.6, 1.5)));
    // Behind the agent nothing is known.
    assert_eq!(map.state(idx(1.6, 0.5)), CellState::Unknown);
    assert!(map.target_cells().all(|i| {
        let [x, z] = map.center_of(i);
        (0.2..=2.0).contains(&x) && (2.8..=5.0).contains(&z)
    }));
}

#[test]
fn plans_go_around_obstacles_and_reach_frontiers() {
    let mut map = GlobalMap::new([0.0, 0.0], 0.0, 40, 0.1, 0.1, 0.5, Category::Bed);
    // A known floor strip z ∈ [-1, 1], x ∈ [-1.5, 1.5] with a wall across x = 0 except near
    // z = 0.8.
    for iz in -10..10 {
        for ix in -15..15 {
            let (x, z) = (ix as f32 * 0.1 + 0.05, iz as f32 * 0.1 + 0.05);
            let wall = ix == 0 && z < 0.5;
            map.add_point(
                [x, if wall { 0.5 } else { 0.0 }, z],
                if wall {
                    Category::Wall
                } else {
                    Category::Floor
                },
            );
        }
    }
    let from = map.index_of(-1.0, -0.5).unwrap();
    let to = map.index_of(1.0, -0.5).unwrap();
    let p = plan::plan(&map, from, |i, _| i == to).expect("a way round the wall");
    assert!(p.cells.iter().all(|&i| map.state(i) == CellState::Free));
    assert!(
        p.cells.iter().any(|&i| map.center_of(i)[1] > 0.5),
        "goes through the gap"
    );
    assert!(p.cost > 2.0);
    // The nearest frontier is on the strip's edge, next to unknown cells.
    let f = plan::plan(&map, from, |i, _| map.is_frontier(i)).unwrap();
    let last = *f.cells.last().unwrap();
    assert!(
        map.neighbours4(last)
            .any(|j| map.state(j) == CellState::Unknown)
    );
    // An enclosed goal is unreachable.
    assert!(plan::plan(&map, from, |i, _| i == map.index_of(1.9, 1.9).unwrap()).is_none());
}

/// The agent's action at `pose` in the test room, seen by an 80×60 camera with true labels.
fn act_in_room(
    agent: &mut dyn Agent,
    raster: &Rasterizer,
    table: &[Option<Category>],
    pose: Pose,
) -> Action {
    let cam = Camera::habitat(80, 60);
    let mut frame = Frame::new(&cam);
    raster.render(&cam, &pose, &mut frame, false);
    let mut obs = observation(pose, 80, 60);
    obs.depth = frame.depth.clone();
    obs.semantic = frame.instance.clone();
    let labels = frame.categories(table);
    agent.act(
        &Percept {
            obs: &obs,
            labels: &labels,
        },
        None,
    )
}

#[test]
fn frontier_agent_turns_round_first_then_walks() {
    let house = test_scene::room();
    let table = house.instance_categories();
    let cam = Camera::habitat(80, 60);
    let raster = Rasterizer::new(&house);
    let mut agent = frontier::FrontierAgent::new(frontier::FrontierConfig::default());
    agent.reset(&EpisodeStart {
        goal: Category::Toilet,
        ..start(1, cam)
    });
    let mut pose = Pose::new(3.0, 1.2, 0.0);
    for k in 0..5 {
        let a = act_in_room(&mut agent, &raster, &table, pose);
        let Action::MoveToward { x, z } = a else {
            panic!("step {k}: {a:?}");
        };
        let d = (nalgebra::Vector2::new(x, z) - pose.xz()).norm();
        if k < 3 {
            // Quarter turns in place.
            assert_eq!(agent.mode(), frontier::Mode::Scan);
            assert!(d < 0.02, "step {k}: {d}");
            pose.heading =
                sscnav_common::geom::heading_towards(pose.xz(), nalgebra::Vector2::new(x, z));
        } else {
            assert_ne!(agent.mode(), frontier::Mode::Scan, "step {k}");
            assert!(d > 0.05, "step {k}: walks ({d} m)");
        }
    }
    assert!(!agent.debug_images().is_empty());
}

/// A target that the episode does not end at (a false sighting, or one the stop checker
/// cannot confirm) is given up even when every step toward it slides the agent back off its
/// cell: the agent here cycles through three poses next to the bed, as seen with estimated
/// semantics, and must leave the approach within a few cycles.
#[test]
fn frontier_agent_gives_up_a_target_it_circles_without_the_episode_ending() {
    let house = test_scene::room();
    let table = house.instance_categories();
    let cam = Camera::habitat(80, 60);
    let raster = Rasterizer::new(&house);
    let cfg = frontier::FrontierConfig::default();
    let mut agent = frontier::FrontierAgent::new(cfg);
    agent.reset(&start(1, cam));
    let pi = std::f32::consts::PI;
    // The bed lies at z ≥ 2.9 (goal radius 0.8): the first and third poses are next to it,
    // the second 0.9 m from it.
    let cycle = [
        Pose::new(1.1, 2.3, pi),
        Pose::new(1.1, 2.0, pi),
        Pose::new(1.2, 2.15, pi),
    ];
    let mut modes = Vec::new();
    for k in 0..3 + 3 * 8 {
        act_in_room(&mut agent, &raster, &table, cycle[k % 3]);
        modes.push(agent.mode());
    }
    let after_scan = &modes[3..];
    assert_eq!(after_scan[0], frontier::Mode::Approach, "{modes:?}");
    let left = after_scan
        .iter()
        .position(|&m| m != frontier::Mode::Approach)
        .unwrap_or_else(|| panic!("never gave the bed up: {modes:?}"));
    assert!(
        left <= cfg.approach_steps as usize + 1,
        "gave it up after {left} steps next to it: {modes:?}"
    );
}
