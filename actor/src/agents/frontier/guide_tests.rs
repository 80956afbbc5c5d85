use super::*;
use crate::agents::frontier::plan;
use proptest::prelude::*;
use sscnav_common::completion::CompleterError;
use sscnav_common::geom::Pose;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

const CELLS: usize = 64;
const PRIOR: f32 = 0.02;

/// A completer that predicts the goal with probability `ahead` in the half of the window in
/// front of the agent and `behind` in the other half, confidence `conf` everywhere; counts
/// its calls; fails if `fail`.
struct Fixed {
    goal: Category,
    ahead: f32,
    behind: f32,
    conf: f32,
    calls: Arc<AtomicUsize>,
    fail: bool,
}

impl Completer for Fixed {
    fn cells(&self) -> usize {
        CELLS
    }
    fn complete_maps(
        &mut self,
        labels: &[u8],
        batch: usize,
    ) -> Result<CompletionOutput, CompleterError> {
        assert_eq!(labels.len(), CELLS * CELLS * batch);
        self.calls.fetch_add(1, Ordering::SeqCst);
        if self.fail {
            return Err(CompleterError::Ipc(
                sscnav_common::ipc::IpcError::BadMessage {
                    service: "test".into(),
                    detail: "the test completer fails".into(),
                },
            ));
        }
        let n = CELLS * CELLS;
        let mut probs = vec![0.0; NUM_CHANNELS * n];
        for i in 0..n {
            let ahead = i / CELLS < CELLS / 2;
            probs[self.goal.channel() * n + i] = if ahead { self.ahead } else { self.behind };
        }
        Ok(CompletionOutput {
            batch,
            cells: CELLS,
            probs,
            confidence: vec![self.conf; n],
        })
    }
}

fn fixed(fail: bool) -> (Box<dyn Completer>, Arc<AtomicUsize>) {
    let calls = Arc::new(AtomicUsize::new(0));
    let c = Fixed {
        goal: Category::Bed,
        ahead: 0.8,
        behind: 0.1,
        conf: 0.25,
        calls: calls.clone(),
        fail,
    };
    (Box::new(c), calls)
}

fn config() -> GuideConfig {
    GuideConfig {
        prior: PRIOR,
        ..GuideConfig::default()
    }
}

fn guide(kind: Guidance, completer: Option<Box<dyn Completer>>) -> Guide {
    let mut g = Guide::new(kind, config(), MapConfig::default_preset(), completer).unwrap();
    g.reset(Category::Bed, &Camera::habitat(8, 6));
    g
}

/// A 12 m map of 0.1 m cells around the origin: free floor in `[-1, 1]²`, unknown elsewhere.
fn room_map() -> GlobalMap {
    let mut m = GlobalMap::new([0.0, 0.0], 0.0, 120, 0.1, 0.0, 0.8, Category::Bed);
    for iz in -9..=9 {
        for ix in -9..=9 {
            m.add_point(
                [ix as f32 * 0.1 + 0.05, 0.0, iz as f32 * 0.1 + 0.05],
                Category::Floor,
            );
        }
    }
    m
}

fn observation(pose: Pose) -> Observation {
    Observation {
        width: 8,
        height: 6,
        rgb: Vec::new(),
        depth: vec![0.0; 48],
        semantic: vec![0; 48],
        pose,
        object_goal: Category::Bed,
        step: 0,
    }
}

fn at(map: &GlobalMap, x: f32, z: f32) -> usize {
    map.index_of(x, z).unwrap()
}

#[test]
fn belief_of_unknown_cells_follows_each_guidance_rule() {
    let map = room_map();
    // Heading 0 faces -z: "ahead" is z < 0.
    let obs = observation(Pose::new(0.0, 0.0, 0.0));
    let labels = vec![None; 48];
    let (ahead, behind) = (at(&map, 0.05, -2.0), at(&map, 0.05, 2.0));
    let (outside, known) = (at(&map, 4.5, 0.05), at(&map, 0.05, 0.05));
    let cases = [
        (Guidance::Completion, 0.8, 0.1),
        (
            Guidance::Confidence,
            0.25 * 0.8 + 0.75 * PRIOR,
            0.25 * 0.1 + 0.75 * PRIOR,
        ),
        (Guidance::Binary, PRIOR, PRIOR),
    ];
    for (kind, want_ahead, want_behind) in cases {
        let (c, calls) = fixed(false);
        let mut g = guide(kind, Some(c));
        g.observe(&obs, &labels, &map);
        assert!(g.take_error().is_none());
        assert!(
            (g.belief(ahead) - want_ahead).abs() < 1e-6,
            "{kind:?} ahead"
        );
        assert!(
            (g.belief(behind) - want_behind).abs() < 1e-6,
            "{kind:?} behind"
        );
        assert_eq!(g.belief(outside), PRIOR, "{kind:?}: outside the window");
        assert_eq!(
            g.belief(known),
            PRIOR,
            "{kind:?}: a known cell is not predicted"
        );
        let want_calls = usize::from(kind.needs_completion());
        assert_eq!(calls.load(Ordering::SeqCst), want_calls, "{kind:?}");
    }
}

#[test]
fn completions_run_every_n_steps() {
    let map = room_map();
    let (c, calls) = fixed(false);
    let cfg = GuideConfig {
        every: 3,
        ..config()
    };
    let mut g = Guide::new(
        Guidance::Confidence,
        cfg,
        MapConfig::default_preset(),
        Some(c),
    )
    .unwrap();
    g.reset(Category::Bed, &Camera::habitat(8, 6));
    let labels = vec![None; 48];
    for _ in 0..7 {
        g.observe(&observation(Pose::new(0.0, 0.0, 0.0)), &labels, &map);
    }
    // Steps 1 (the first always completes), 4 and 7.
    assert_eq!(calls.load(Ordering::SeqCst), 3);
}

#[test]
fn a_failing_completer_is_an_error_and_missing_networks_are_refused() {
    let map = room_map();
    let (c, _) = fixed(true);
    let mut g = guide(Guidance::Confidence, Some(c));
    g.observe(&observation(Pose::new(0.0, 0.0, 0.0)), &[None; 48], &map);
    assert!(g.has_error());
    let e = format!("{:#}", g.take_error().unwrap());
    assert!(e.contains("the test completer fails"), "{e}");
    let e = Guide::new(
        Guidance::Completion,
        config(),
        MapConfig::default_preset(),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("frontier-completion") && e.contains("completion"),
        "{e}"
    );
    let bad = GuideConfig {
        every: 0,
        ..config()
    };
    let e = Guide::new(Guidance::Binary, bad, MapConfig::default_preset(), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("every 0"), "{e}");
}

#[test]
fn the_frontier_next_to_the_believed_target_wins_over_an_equally_near_one() {
    let map = room_map();
    let here = at(&map, 0.05, 0.05);
    let field = CostField::from_start(&map, here, f32::INFINITY);
    let blocked = vec![false; map.len()];
    let mut g = guide(Guidance::Completion, fixed(false).0.into());
    g.cfg.go_belief = 2.0;
    g.belief = vec![PRIOR; map.len()];
    // Belief east of the room (x > 1 m).
    for i in 0..map.len() {
        if map.center_of(i)[0] > 1.0 && map.state(i) == CellState::Unknown {
            g.belief[i] = 0.3;
        }
    }
    let c = g.choose(&map, &field, &blocked, 0.5, None).unwrap();
    let goal = map.center_of(*c.plan.cells.last().unwrap());
    assert!(goal[0] > 0.8, "chose {goal:?}");
    assert!(c.toward.is_none());
    // The same belief to the west: the choice follows it.
    for i in 0..map.len() {
        let x = map.center_of(i)[0];
        if map.state(i) == CellState::Unknown {
            g.belief[i] = if x < -1.0 { 0.3 } else { PRIOR };
        }
    }
    let c = g.choose(&map, &field, &blocked, 0.5, None).unwrap();
    let west = map.center_of(*c.plan.cells.last().unwrap());
    assert!(west[0] < -0.8, "chose {west:?}");
    // A committed frontier is kept against a better one by less than `switch_m`...
    let g_east = at(&map, 0.95, 0.05);
    g.cfg.switch_m = 1e6;
    let c = g.choose(&map, &field, &blocked, 0.5, Some(g_east)).unwrap();
    assert_eq!(c.plan.cells.last(), Some(&g_east));
    // ...and given up for one better by more.
    g.cfg.switch_m = 0.0;
    let c = g.choose(&map, &field, &blocked, 0.5, Some(g_east)).unwrap();
    assert_ne!(c.plan.cells.last(), Some(&g_east));
}

#[test]
fn a_confidently_predicted_target_is_headed_for_by_the_nearest_way() {
    let map = room_map();
    let here = at(&map, 0.05, 0.05);
    let field = CostField::from_start(&map, here, f32::INFINITY);
    let blocked = vec![false; map.len()];
    for kind in [Guidance::Confidence, Guidance::Binary] {
        let mut g = guide(kind, fixed(false).0.into());
        g.belief = vec![PRIOR; map.len()];
        let target = at(&map, -1.55, 0.65);
        g.belief[target] = 0.9;
        let c = g.choose(&map, &field, &blocked, 0.5, None).unwrap();
        if kind == Guidance::Binary {
            // Binary confidence trusts no prediction.
            assert!(c.toward.is_none());
            continue;
        }
        assert_eq!(c.toward, Some(target));
        let f = map.center_of(*c.plan.cells.last().unwrap());
        // A frontier on the west edge, near the target's level.
        assert!(f[0] < -0.8 && (f[1] - 0.65).abs() < 0.4, "chose {f:?}");
    }
}

/// A random map of `n × n` cells: free floor with obstacle cells at density `walls`.
fn random_map(n: usize, walls: &[bool]) -> GlobalMap {
    let mut m = GlobalMap::new([0.0, 0.0], 0.0, n, 0.1, 0.1, 0.8, Category::Bed);
    let half = 0.05 * n as f32;
    for (i, &w) in walls.iter().enumerate() {
        let (x, z) = (i % n, i / n);
        let p = [
            x as f32 * 0.1 + 0.05 - half,
            0.0,
            z as f32 * 0.1 + 0.05 - half,
        ];
        if w {
            m.add_point([p[0], 0.5, p[2]], Category::Wall);
        } else if (x + 3 * z) % 11 != 0 {
            m.add_point(p, Category::Floor);
        }
    }
    m
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// The cost field agrees with single-goal planning on every cell, and its paths are
    /// chains of neighbouring passable cells from the start.
    #[test]
    fn cost_field_agrees_with_planning(walls in proptest::collection::vec(proptest::bool::weighted(0.15), 24 * 24), s in 0usize..576) {
        let map = random_map(24, &walls);
        let field = CostField::from_start(&map, s, f32::INFINITY);
        for g in 0..map.len() {
            let p = plan::plan(&map, s, |i, _| i == g);
            match p {
                None => prop_assert!(!field.cost(g).is_finite()),
                Some(p) => {
                    prop_assert!((p.cost - field.cost(g)).abs() < 1e-5, "cell {}: {} vs {}", g, p.cost, field.cost(g));
                    let q = field.path_to(g).unwrap();
                    prop_assert_eq!(q.cells[0], s);
                    prop_assert_eq!(*q.cells.last().unwrap(), g);
                    for w in q.cells.windows(2) {
                        let (a, b) = (map.coords(w[0]), map.coords(w[1]));
                        prop_assert!(a.0.abs_diff(b.0) <= 1 && a.1.abs_diff(b.1) <= 1);
                        prop_assert_eq!(map.state(w[1]), CellState::Free);
                    }
                }
            }
        }
        let reached = field.reached();
        prop_assert!(reached.windows(2).all(|w| field.cost(w[0]) <= field.cost(w[1])));
    }
}
