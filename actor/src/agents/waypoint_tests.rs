//! The waypoint executor on real houses: a planner's decisions through it reproduce the
//! planner's own moves, and its transitions account for every step and reward.

use super::*;
use crate::agents::dqn::{Decision, DqnAgent, Exploration};
use crate::agents::frontier::FrontierAgent;
use crate::eval::runner::{StepRecord, run_episode};
use crate::eval::stop_rule::StopRule;
use crate::training::recorder::EpisodeRecorder;
use sscnav_common::dqn::qnet::{QConfig, QNet};
use sscnav_common::nets::{ConvBackend, Preset};
use sscnav_common::runfile::Variant;
use sscnav_common::task::{Env, EnvConfig, EpisodeFile};

const TEST_FILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/episodes/test.json");

/// A -CF agent (no completion networks needed) walking waypoints chosen by `frontier`.
fn demo_agent(k: u32) -> (DqnAgent, std::sync::mpsc::Receiver<Decision>) {
    let q = QConfig {
        preset: Preset::Default,
        variant: Variant::Cf,
        cells: 64,
        backend: ConvBackend::Fast,
    };
    let (tx, rx) = std::sync::mpsc::channel();
    let agent = DqnAgent::new(
        QNet::new(&q, 0).unwrap(),
        MapConfig::default_preset(),
        None,
        Exploration::Greedy,
    )
    .unwrap()
    .with_waypoints(WaypointConfig::with_max_steps(k))
    .unwrap()
    .with_demonstrator(FrontierAgent::new(FrontierConfig::default()))
    .unwrap()
    .with_decisions(tx);
    (agent, rx)
}

#[test]
fn a_planner_through_the_executor_moves_as_it_would_and_every_step_is_in_a_transition() {
    let file = EpisodeFile::load(std::path::Path::new(TEST_FILE)).unwrap();
    let mut cfg = EnvConfig::new(80, 60);
    cfg.max_steps = 500;
    let (mut agent, rx) = demo_agent(10);
    let (mut compared, mut agreed, mut successes, mut own_successes) = (0, 0, 0, 0);
    for ep in file.episodes.iter().take(4) {
        let mut env = Env::for_house(ep.house_id().unwrap(), cfg.clone());
        let mut stop = StopRule::new(&env);
        // γ = 1: the transitions' rewards must add up to the episode's return (less the
        // opening scan's steps, which belong to no decision).
        let mut rec = EpisodeRecorder::new(1.0, true);
        let (mut closed, mut scan_reward) = (Vec::new(), 0f32);
        let mut obs = |r: &StepRecord<'_>, _: &dyn crate::agents::Agent| {
            // Records 1..=3 report the rewards of the scan's three turns.
            if r.action.is_some() && (1..=3).contains(&r.obs.step) {
                scan_reward += r.info.map_or(0.0, |i| i.reward_terms.total());
            }
            let (_, c) = rec.observe(r, &rx).unwrap();
            closed.extend(c);
        };
        let before = agent.agreement().unwrap();
        let res = run_episode(&mut env, &mut stop, &mut agent, ep, 0, &mut obs).unwrap();
        let after = agent.agreement().unwrap();
        compared += after.steps - before.steps;
        agreed += after.agreed - before.agreed;
        successes += usize::from(res.success);
        assert!(
            !closed.is_empty(),
            "episode {} made no decision",
            ep.episode_id
        );
        let spanned: u32 = closed.iter().map(|c| c.env_steps).sum();
        assert!(closed.iter().all(|c| (1..=10).contains(&c.env_steps)));
        // Every move after the 3-turn opening scan belongs to exactly one decision (the
        // stop checker's stop, when it ends the episode, is a step but no move).
        let stop = u32::from(res.stop_reason != crate::eval::results::StopReason::StepLimit);
        assert_eq!(spanned + 3 + stop, res.steps, "episode {}", ep.episode_id);
        let total: f32 = closed.iter().map(|c| c.reward).sum();
        assert!(
            (total + scan_reward - rec.episode_return()).abs() < 1e-3,
            "transition rewards {total} + scan {scan_reward} vs return {}",
            rec.episode_return()
        );
        // The planner on its own, for comparison.
        let mut own = FrontierAgent::new(FrontierConfig::default());
        let mut env = Env::for_house(ep.house_id().unwrap(), cfg.clone());
        let mut stop = StopRule::new(&env);
        let r = run_episode(&mut env, &mut stop, &mut own, ep, 0, &mut |_, _| {}).unwrap();
        own_successes += usize::from(r.success);
    }
    let rate = agreed as f64 / compared as f64;
    // 0.63 on these four episodes at 80 × 60 (0.80 over 1,500 training episodes at 160 × 120
    // with the executor of the recorded demonstrations, which turned in place for a pixel
    // beside the agent where this one walks).
    assert!(rate >= 0.6, "agreement {agreed}/{compared}");
    assert!(
        successes + 1 >= own_successes,
        "through the executor {successes}/4, on its own {own_successes}/4"
    );
}

#[test]
fn a_goal_in_free_space_is_walked_to_and_a_goal_at_the_agent_moves_it() {
    let file = EpisodeFile::load(std::path::Path::new(TEST_FILE)).unwrap();
    let ep = &file.episodes[0];
    let mut env = Env::for_house(ep.house_id().unwrap(), EnvConfig::new(80, 60));
    let mut stop = StopRule::new(&env);
    let mut labels = Vec::new();
    let mut obs = env.reset(ep).unwrap();
    let mut ex = WaypointExecutor::new(WaypointConfig::with_max_steps(20));
    ex.reset(&EpisodeStart {
        episode_id: "t".into(),
        goal: ep.category().unwrap(),
        camera: env.config().camera,
        seed: 0,
    });
    // The opening scan: three turns, then a map all around.
    for _ in 0..3 {
        stop.label(&obs, &mut labels).unwrap();
        ex.observe(&Percept {
            obs: &obs,
            labels: &labels,
        });
        let a = ex.scan_action(&obs.pose).unwrap();
        obs = env.step(a).unwrap().observation;
    }
    stop.label(&obs, &mut labels).unwrap();
    ex.observe(&Percept {
        obs: &obs,
        labels: &labels,
    });
    assert!(ex.scan_action(&obs.pose).is_none());
    // A few steps ahead first: the floor under the camera's blind spot joins the floor seen
    // ahead (before, only the footprint around the start is known to be reachable).
    for _ in 0..4 {
        let p = obs.pose.agent_to_world(0.0, 1.0);
        obs = env
            .step(Action::MoveToward { x: p.x, z: p.y })
            .unwrap()
            .observation;
        stop.label(&obs, &mut labels).unwrap();
        ex.observe(&Percept {
            obs: &obs,
            labels: &labels,
        });
    }
    // A reachable known-free cell 0.5–1.5 m away (straight line, the farthest), as a goal:
    // reached within K steps.
    let map = ex.map().unwrap();
    let here = map
        .index_of(obs.pose.position[0], obs.pose.position[2])
        .unwrap();
    let field = CostField::from_start(map, here, f32::INFINITY);
    let at0 = [obs.pose.position[0], obs.pose.position[2]];
    let d = |i: usize| {
        let c = map.center_of(i);
        (c[0] - at0[0]).hypot(c[1] - at0[1])
    };
    let goal = field
        .reached()
        .iter()
        .copied()
        .filter(|&i| !map.inflated(i) && (0.5..=1.5).contains(&d(i)))
        .max_by(|&a, &b| d(a).total_cmp(&d(b)))
        .expect("free floor 0.5-1.5 m away after walking ahead");
    let point = map.center_of(goal);
    ex.set_goal(point, &obs.pose);
    let steps = walk(&mut ex, &mut env, &mut stop, &mut obs, &mut labels);
    let at = [obs.pose.position[0], obs.pose.position[2]];
    assert_eq!(
        ex.last_end(),
        Some(WaypointEnd::Reached),
        "after {steps} steps"
    );
    assert!((at[0] - point[0]).hypot(at[1] - point[1]) <= 0.3 + 1e-3);
    // A goal at the agent's own position: it walks to the nearest other place (the decision
    // moves the agent), never stays put.
    ex.set_goal(at, &obs.pose);
    let start = at;
    let steps = walk(&mut ex, &mut env, &mut stop, &mut obs, &mut labels);
    let now = [obs.pose.position[0], obs.pose.position[2]];
    assert!(
        steps >= 1 && (now[0] - start[0]).hypot(now[1] - start[1]) > 0.1,
        "{steps} steps"
    );
}

/// Walk the active decision to its end (at most 20 steps), observing every step; the steps.
fn walk(
    ex: &mut WaypointExecutor,
    env: &mut Env,
    stop: &mut StopRule,
    obs: &mut sscnav_common::task::Observation,
    labels: &mut Vec<Option<Category>>,
) -> u32 {
    let mut steps = 0;
    while let Some(a) = ex.next_action(&obs.pose) {
        *obs = env.step(a).unwrap().observation;
        stop.label(obs, labels).unwrap();
        ex.observe(&Percept { obs, labels });
        steps += 1;
        assert!(steps <= 20);
    }
    steps
}

/// A corridor 4 m long (x from −2 to 2) between two walls, open at both ends onto unknown
/// space, with a bed seen beyond its middle: frontier cells at the two ends only, approach
/// cells next to the bed.
fn corridor() -> GlobalMap {
    let mut m = GlobalMap::new([0.0, 0.0], 0.0, 80, 0.1, 0.18, 0.8, Category::Bed);
    for ix in -20..20 {
        let x = (ix as f32 + 0.5) * 0.1;
        for iz in -3..3 {
            m.add_point([x, 0.0, (iz as f32 + 0.5) * 0.1], Category::Floor);
        }
        for z in [-0.35, 0.35] {
            m.add_point([x, 1.0, z], Category::Wall);
        }
    }
    m.add_point([0.05, 0.5, 0.45], Category::Bed);
    m
}

#[test]
fn frontier_goals_take_the_frontier_or_target_cell_nearest_to_the_pixel_and_give_up_stuck_ones() {
    let map = corridor();
    let at = [-1.0, 0.05];
    let here = map.index_of(at[0], at[1]).unwrap();
    let x_of = |i: usize| map.center_of(i)[0];
    // A point far to the right, in unknown space: the right end of the corridor (free
    // reasoning would also go there: the nearest free cell).
    let right = WaypointExecutor::nearest_candidate(&map, here, [6.0, 0.0], at, 0.3, &[]).unwrap();
    assert!(
        map.is_frontier(right) && x_of(right) > 1.8,
        "{:?}",
        map.center_of(right)
    );
    // A point behind the wall, up from the corridor near the bed: the cells next to the bed
    // seen there, where the free-cell rule takes the floor under the point (neither a
    // frontier nor next to the bed).
    let up = WaypointExecutor::nearest_candidate(&map, here, [0.9, 3.0], at, 0.3, &[]).unwrap();
    assert!(map.near_target(up), "{:?}", map.center_of(up));
    let free = WaypointExecutor::nearest_reachable(&map, here, [0.9, 3.0], at, 0.3);
    assert!(
        !map.near_target(free) && !map.is_frontier(free) && (x_of(free) - 0.95).abs() < 0.11,
        "{:?}",
        map.center_of(free)
    );
    // Through the executor: a decision on the right end that ends stuck gives up its region;
    // the same pixel then sends the agent to the nearest candidate outside it (the bed's
    // approach cells nearest to the right end), not back to the wall.
    let mut cfg = WaypointConfig::with_max_steps(10);
    cfg.goals = WaypointGoal::Frontier;
    let mut ex = WaypointExecutor::new(cfg);
    ex.blacklist = vec![false; map.len()];
    ex.map = Some(map);
    let pose = Pose::new(at[0], at[1], 0.0);
    ex.set_goal([6.0, 0.0], &pose);
    let first = ex.active.as_ref().unwrap().cell;
    assert_eq!(first, right);
    ex.finish(WaypointEnd::Stuck, first);
    assert!(ex.given_up(first));
    ex.set_goal([6.0, 0.0], &pose);
    let map = ex.map().unwrap();
    let second = ex.active.as_ref().unwrap().cell;
    let (a, b) = (map.center_of(first), map.center_of(second));
    assert!(
        !ex.given_up(second) && map.near_target(second) && (a[0] - b[0]).hypot(a[1] - b[1]) > 0.5,
        "{b:?}"
    );
    // Next to the bed, a pixel on it: the decision steps toward the bed's cell (its approach
    // steps, no stuck check), then ends reached; the third such decision in a row without the
    // episode ending gives the bed's region up.
    let by_bed = Pose::new(0.05, 0.15, 0.0);
    let bed = [0.05, 0.45];
    for visit in 1..=3 {
        ex.set_goal(bed, &by_bed);
        let mut moves = Vec::new();
        while let Some(a) = ex.next_action(&by_bed) {
            moves.push(a);
            assert!(moves.len() <= 10);
        }
        assert_eq!(moves.len() as u32, cfg.map.approach_steps, "visit {visit}");
        assert!(moves.iter().all(|a| matches!(a, Action::MoveToward { x, z }
            if (x - bed[0]).abs() < 0.06 && (z - bed[1]).abs() < 0.06)));
        assert_eq!(ex.last_end(), Some(WaypointEnd::Reached));
        let map = ex.map().unwrap();
        let beside = map.index_of(0.05, 0.25).unwrap();
        assert_eq!(ex.given_up(beside), visit == 3, "visit {visit}");
    }
    // The free-cell rule keeps no memory: a stuck decision gives nothing up.
    let mut ex = WaypointExecutor::new(WaypointConfig::with_max_steps(10));
    ex.blacklist = vec![false; corridor().len()];
    ex.map = Some(corridor());
    ex.finish(WaypointEnd::Stuck, right);
    assert!(!ex.given_up(right));
}
