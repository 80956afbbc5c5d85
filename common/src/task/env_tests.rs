//! Tests of the environment: a shortest-path follower, failures, reward terms, limits.

use super::env::{Action, Env, EnvConfig, StepResult};
use super::*;
use crate::labels::Category;
use crate::nav::STEP_SIZE;
use crate::nav::testing::sample_house;
use crate::scene::House;
use nalgebra::Vector2;

fn house(seed: u64) -> House {
    sample_house(seed).0
}

pub(super) fn config() -> EnvConfig {
    let mut c = EnvConfig::new(80, 60);
    c.render_rgb = false;
    c
}

/// Follow the shortest path with spatial actions until standing on a goal cell's centre (the
/// end of the path), then stop.
pub(super) fn follow(env: &mut Env, ep: &Episode) -> (StepResult, Vec<StepResult>) {
    env.reset(ep).unwrap();
    let mut steps = Vec::new();
    loop {
        let pose = env.pose().unwrap();
        let path = env.shortest_path().unwrap();
        let action = if path.len() <= 2 && (path[path.len() - 1] - pose.xz()).norm() < 1e-3 {
            Action::Stop
        } else {
            // The first corner of the smoothed path: the move goes min(0.25 m, distance).
            let t = path[1];
            Action::MoveToward { x: t.x, z: t.y }
        };
        let r = env.step(action).unwrap();
        if r.done {
            return (r, steps);
        }
        steps.push(r);
    }
}

#[test]
fn shortest_path_follower_succeeds_with_spl_near_one() {
    let eps = sample_episodes(0..2, 8, 21, &SamplerConfig::default(), house, |_| {}).unwrap();
    for ep in &eps {
        let mut env = Env::new(&house(ep.house_seed().unwrap()), config());
        let (last, steps) = follow(&mut env, ep);
        let spl = last.info.spl.unwrap();
        assert!(last.info.success, "episode {ep:?}: {:?}", last.info);
        assert!(
            spl >= 0.95,
            "episode {}: spl {spl}, {:?}",
            ep.episode_id,
            last.info
        );
        assert_eq!(last.info.reward_terms.success, 10.0);
        // Every step on the way: life penalty, a positive delta-distance, no success bonus.
        for s in &steps {
            assert_eq!(s.info.reward_terms.life, -0.01);
            assert_eq!(s.info.reward_terms.success, 0.0);
            assert!(s.info.reward_terms.delta_distance > 0.0, "{:?}", s.info);
            assert_eq!(s.observation.semantic.len(), 80 * 60);
        }
        let m = last.info.metrics.as_ref().unwrap();
        assert!(m.success && m.steps == steps.len() as u32 + 1);
        assert!((m.shortest_path_length - ep.info.geodesic_distance).abs() < 1e-6);
    }
}

#[test]
fn stopping_far_away_fails_with_zero_spl() {
    let ep = sample_episodes(0..1, 1, 4, &SamplerConfig::default(), house, |_| {})
        .unwrap()
        .remove(0);
    let mut env = Env::new(&house(0), config());
    let obs = env.reset(&ep).unwrap();
    assert_eq!(obs.object_goal, ep.category().unwrap());
    let r = env.step(Action::Stop).unwrap();
    assert!(r.done && !r.info.success);
    assert_eq!(r.info.spl, Some(0.0));
    assert_eq!(r.info.reward_terms.success, 0.0);
    assert_eq!(r.info.reward_terms.short_step, 0.0);
    assert!((r.reward + 0.01).abs() < 1e-6);
    // The episode is over.
    assert!(matches!(env.step(Action::Stop), Err(TaskError::Env(_))));
}

fn wall_episode() -> Episode {
    // Bedroom, 0.3 m from the south wall, facing it (heading 0 faces -z).
    let mut ep = Episode {
        episode_id: "wall".into(),
        scene_id: crate::scene::scene_id(0),
        start_position: [7.0, 0.0, 0.3],
        start_rotation: crate::geom::heading_to_quaternion(0.0),
        object_category: "bed".into(),
        info: EpisodeInfo {
            geodesic_distance: 0.0,
            euclidean_distance: 0.0,
            closest_goal_object_id: 0,
        },
    };
    set_true_distance(&mut Env::new(&house(0), config()), &mut ep);
    ep
}

/// A hand-made episode's `info.geodesic_distance` as the environment computes it.
fn set_true_distance(env: &mut Env, ep: &mut Episode) {
    let p = Vector2::new(ep.start_position[0], ep.start_position[2]);
    let cat = ep.category().unwrap();
    ep.info.geodesic_distance = env.geodesic_distance(cat, p).unwrap();
}

#[test]
fn the_geodesic_distance_of_an_episode_file_is_checked_not_trusted() {
    let eps = sample_episodes(0..3, 4, 8, &SamplerConfig::default(), house, |_| {}).unwrap();
    for ep in &eps {
        let mut env = Env::new(&house(ep.house_seed().unwrap()), config());
        let mut bad = ep.clone();
        bad.info.geodesic_distance = 100.0;
        let e = env.reset(&bad).unwrap_err().to_string();
        assert!(
            e.contains("info.geodesic_distance") && e.contains(&ep.episode_id) && e.contains("100"),
            "{e}"
        );
        // A walker that reaches the goal is scored against the true distance.
        let (last, _) = follow(&mut env, ep);
        assert!(last.info.spl.unwrap() <= 1.0);
        let m = last.info.metrics.as_ref().unwrap();
        assert!((m.shortest_path_length - ep.info.geodesic_distance).abs() < 1e-4);
    }
}

#[test]
fn walking_into_a_wall_is_penalised() {
    let mut env = Env::new(&house(0), config());
    env.reset(&wall_episode()).unwrap();
    let r = env.step(Action::Sparse(0)).unwrap();
    assert!(r.info.collided && r.info.moved < 0.125, "{:?}", r.info);
    assert_eq!(r.info.reward_terms.short_step, -0.25);
    assert_eq!(r.info.reward_terms.life, -0.01);
    assert_eq!(r.info.collisions, 1);
    // Turning around (4 × 45° right) and walking away is a full, free step.
    let r = env.step(Action::Sparse(4)).unwrap();
    assert!(!r.info.collided && (r.info.moved - STEP_SIZE).abs() < 1e-4);
    assert_eq!(r.info.reward_terms.short_step, 0.0);
}

#[test]
fn the_step_limit_ends_episodes() {
    let mut c = config();
    c.max_steps = 3;
    let mut env = Env::new(&house(0), c);
    assert!(matches!(env.step(Action::Stop), Err(TaskError::Env(_))));
    env.reset(&wall_episode()).unwrap();
    let dones: Vec<bool> = (0..3)
        .map(|_| env.step(Action::Sparse(4)).unwrap().done)
        .collect();
    assert_eq!(dones, [false, false, true]);
    // A new reset starts over.
    env.reset(&wall_episode()).unwrap();
    assert!(!env.step(Action::Sparse(4)).unwrap().done);
}

#[test]
fn reset_refuses_bad_episodes() {
    let mut env = Env::new(&house(0), config());
    let mut ep = wall_episode();
    ep.scene_id = "proc_5".into();
    assert!(matches!(
        env.reset(&ep),
        Err(TaskError::SceneMismatch { .. })
    ));
    // The toilet cannot be reached from the bedroom.
    let mut ep = wall_episode();
    ep.object_category = Category::Toilet.name().into();
    assert!(matches!(env.reset(&ep), Err(TaskError::Unreachable { .. })));
}

/// Two rooms joined by a door; a toilet 0.3 m behind the dividing wall.
fn wall_between_house() -> House {
    use crate::geom::Rect;
    use crate::scene::RoomKind;
    let mut b = crate::nav::testing::HouseBuilder::new(3, Rect::new([0.0, 0.0], [8.0, 4.0]));
    b.room(RoomKind::Bedroom, Rect::new([0.0, 0.0], [4.0, 4.0]));
    let bath = b.room(RoomKind::Bathroom, Rect::new([4.0, 0.0], [8.0, 4.0]));
    b.wall([0.0, 0.0], [8.0, 0.0], None);
    b.wall([8.0, 0.0], [8.0, 4.0], None);
    b.wall([0.0, 4.0], [8.0, 4.0], None);
    b.wall([0.0, 0.0], [0.0, 4.0], None);
    b.wall([4.0, 0.0], [4.0, 4.0], Some((3.0, 3.9)));
    b.object(
        Category::Toilet,
        Some(bath),
        [4.5, 1.0],
        [0.4, 0.7],
        [0.0, 0.45],
        0.0,
    );
    b.build()
}

#[test]
fn stopping_near_a_target_behind_a_wall_is_no_success() {
    let house = wall_between_house();
    let mut env = Env::new(&house, config());
    let mut ep = wall_episode();
    ep.scene_id = house.scene_id.clone();
    ep.object_category = "toilet".into();
    // 0.7 m from the toilet's footprint, but on the other side of the wall.
    ep.start_position = [3.6, 0.0, 1.0];
    set_true_distance(&mut env, &mut ep);
    env.reset(&ep).unwrap();
    let goals = crate::nav::InstanceGoal::of_category(&house, Category::Toilet);
    assert!(super::metrics::within_success_distance(
        &goals,
        Vector2::new(3.6, 1.0)
    ));
    let pose = env.pose().unwrap();
    assert!(!env.target_visible(&pose, Category::Toilet));
    let r = env.step(Action::Stop).unwrap();
    assert!(r.done && !r.info.success && r.info.distance_to_goal > 1.0);
    assert_eq!(r.info.reward_terms.success, 0.0);
    // On the toilet's side the same distance is a success.
    ep.start_position = [5.4, 0.0, 1.0];
    set_true_distance(&mut env, &mut ep);
    env.reset(&ep).unwrap();
    assert!(env.target_visible(&env.pose().unwrap(), Category::Toilet));
    let r = env.step(Action::Stop).unwrap();
    assert!(r.info.success);
    assert_eq!(r.info.reward_terms.success, 10.0);
}
