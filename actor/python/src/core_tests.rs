//! The core as the Python classes drive it: determinism, the action space, autoreset, the
//! errors of bad calls.

use super::*;

const TEST_FILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/episodes/test.json");

fn settings(episodes: Episodes) -> Settings {
    Settings {
        episodes,
        width: 32,
        height: 24,
        max_steps: 6,
        semantics: SemanticsSpec::gt(),
        egomap: true,
        stop_checker: false,
        categories: Vec::new(),
        actions: ActionSet::Sparse,
    }
}

fn world() -> Arc<World> {
    World::new(settings(Episodes::File(TEST_FILE.into()))).unwrap()
}

fn obs(core: &Core) -> Batch {
    let mut b = Batch::new(core.world(), 1);
    let slot = b.slots().pop().unwrap();
    core.write_obs(slot).unwrap();
    b
}

/// Same seed, same episode and the same observations after the same actions, byte for byte;
/// another seed another episode.
#[test]
fn the_same_seed_gives_the_same_observations() {
    let w = world();
    let run = |seed: u64| {
        let mut c = Core::new(w.clone()).unwrap();
        let info = c.reset(Some(seed), None).unwrap();
        let mut frames = vec![obs(&c)];
        for a in [0, 2, 0, 5] {
            c.step(a).unwrap();
            frames.push(obs(&c));
        }
        (info.episode_id, frames)
    };
    let (id_a, a) = run(7);
    let (id_b, b) = run(7);
    assert_eq!(id_a, id_b);
    assert_eq!(a, b);
    assert!(a[0].rgb.iter().any(|&v| v != 0), "a blank first frame");
    assert!(a[0].semantic.iter().any(|&v| v != UNKNOWN_CHANNEL as u8));
    let ids: std::collections::HashSet<String> = (0..6).map(|s| run(s).0).collect();
    assert!(ids.len() > 1, "six seeds drew one episode: {ids:?}");
}

/// GPS and compass start at zero and follow the moves in the start's frame: forward 0.25 m
/// (action 0) is +0.25 on gps[0] where nothing blocks.
#[test]
fn gps_and_compass_are_relative_to_the_start() {
    let w = world();
    let mut c = Core::new(w).unwrap();
    c.reset(Some(1), Some(0)).unwrap();
    let b = obs(&c);
    assert_eq!((b.gps.clone(), b.compass[0]), (vec![0.0, 0.0], 0.0));
    let s = c.step(0).unwrap();
    let b = obs(&c);
    if s.info.collisions == 0 {
        assert!(
            (b.gps[0] - 0.25).abs() < 1e-3 && b.gps[1].abs() < 1e-3,
            "{:?}",
            b.gps
        );
    }
    c.step(2).unwrap(); // turn right 90°
    let b = obs(&c);
    assert!(
        (b.compass[0] + std::f32::consts::FRAC_PI_2).abs() < 1e-3,
        "{}",
        b.compass[0]
    );
}

/// Stop ends the episode as terminated with an SPL and the agent as the reason; the step
/// limit truncates; a step after the end is refused; autoreset starts the next episode.
#[test]
fn stop_terminates_the_limit_truncates_and_autoreset_restarts() {
    let w = world();
    let mut c = Core::new(w).unwrap();
    c.reset(Some(3), Some(0)).unwrap();
    let s = c.step(STOP).unwrap();
    assert!(s.terminated && !s.truncated);
    assert_eq!(s.info.stop_reason, Some(StopReason::Agent));
    assert!(s.info.spl.is_some());
    let e = c.step(0).unwrap_err().to_string();
    assert!(e.contains("after episode") && e.contains("reset()"), "{e}");
    let (r, reset) = c.step_or_reset(0).unwrap();
    assert!(reset && r.reward == 0.0 && !r.terminated && !r.truncated);
    assert_eq!(r.info.steps, 0);
    let mut last = None;
    for _ in 0..6 {
        last = Some(c.step(0).unwrap());
    }
    let last = last.unwrap();
    assert!(last.truncated && !last.terminated);
    assert_eq!(last.info.stop_reason, Some(StopReason::StepLimit));
}

/// Bad calls and bad settings are refused with messages naming what is wrong.
#[test]
fn bad_calls_and_settings_are_refused_by_name() {
    let w = world();
    let mut c = Core::new(w.clone()).unwrap();
    assert!(c.step(0).unwrap_err().to_string().contains("before reset"));
    c.reset(Some(0), None).unwrap();
    let e = c.step(9).unwrap_err().to_string();
    assert!(e.contains("action 9 out of range"), "{e}");
    let e = c.reset(None, Some(1_000_000)).unwrap_err().to_string();
    assert!(e.contains("index 1000000 out of range"), "{e}");
    c.close();
    assert!(
        c.reset(None, None)
            .unwrap_err()
            .to_string()
            .contains("closed")
    );
    let e = World::new(settings(Episodes::File("no/such/file.json".into()))).unwrap_err();
    assert!(matches!(e, CoreError::File(_)) && e.to_string().contains("no/such/file.json"));
    let e = parse_categories(&["bed".into(), "unicorn".into()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("'unicorn'") && e.contains("toilet"), "{e}");
    let mut s = settings(Episodes::File(TEST_FILE.into()));
    s.width = 0;
    assert!(
        World::new(s)
            .unwrap_err()
            .to_string()
            .contains("camera 0x24")
    );
}

/// A category filter keeps only that category's episodes; a split samples episodes of it.
#[test]
fn categories_filter_file_and_split_episodes() {
    let mut s = settings(Episodes::File(TEST_FILE.into()));
    s.categories = vec![Category::Toilet];
    let w = World::new(s).unwrap();
    assert!(!w.episodes().is_empty());
    assert!(w.episodes().iter().all(|e| e.object_category == "toilet"));
    let mut s = settings(Episodes::Split(Split::Val, HouseSize::Default));
    s.categories = vec![Category::Bed];
    let mut c = Core::new(World::new(s).unwrap()).unwrap();
    let info = c.reset(Some(11), None).unwrap();
    assert_eq!(info.category, "bed");
    assert!(info.episode_id.starts_with("val-"), "{}", info.episode_id);
    assert!(info.scene_id.starts_with("proc_100"), "{}", info.scene_id);
}

/// The spatial action set: the pixel straight ahead moves the agent forward (where nothing
/// blocks), the last index stops, others are refused naming the range.
#[test]
fn spatial_actions_walk_toward_a_map_pixel() {
    let mut s = settings(Episodes::File(TEST_FILE.into()));
    s.actions = ActionSet::Spatial;
    let mut c = Core::new(World::new(s).unwrap()).unwrap();
    c.reset(Some(2), Some(0)).unwrap();
    let ahead = 10 * 64 + 32; // row 10 (2 m ahead), the column right of the centre line
    let step = c.step(ahead).unwrap();
    let b = obs(&c);
    if step.info.collisions == 0 {
        assert!(
            (b.gps[0] - 0.25).abs() < 0.01 && b.gps[1].abs() < 0.02,
            "{:?}",
            b.gps
        );
    }
    let e = c.step(64 * 64 + 1).unwrap_err().to_string();
    assert!(e.contains("0..4097") && e.contains("4096: stop"), "{e}");
    assert!(c.step(64 * 64).unwrap().terminated);
    assert_eq!(ActionSet::parse("spatial").unwrap().len(), 4097);
    assert!(
        ActionSet::parse("teleport")
            .unwrap_err()
            .to_string()
            .contains("'teleport'")
    );
}
