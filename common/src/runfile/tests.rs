//! Run-file parsing and validation.

use super::*;

/// The example of the module docs.
pub(crate) const EXAMPLE: &str = r#"
[run]
name = "sscnav-default"
seed = 0
preset = "default"
variant = "sscnav"
segmentation = "gt"

[houses]
size = "default"
train = "0..200"
eval_episodes = "data/episodes/test.json"

[actors]
count = 2
threads = 1
camera_width = 160
camera_height = 120
max_episode_steps = 500
epsilon_start = 1.0
epsilon_end = 0.05
epsilon_decay_steps = 20000
weights_poll_steps = 10

[learner]
threads = 1
replay_capacity = 4000
batch_size = 16
gamma = 0.99
learning_rate = 0.0001
target_update = 500
publish_every = 20
warmup_transitions = 500
checkpoint_every = 250
total_updates = 20000
updates_per_transition = 0.25

[completion]
weights = "weights/completion-default.safetensors"
threads = 1
max_batch = 8
"#;

fn p() -> &'static Path {
    Path::new("run.toml")
}

#[test]
fn the_documented_example_parses_and_round_trips() {
    let rf = RunFile::parse(EXAMPLE, p()).unwrap();
    assert_eq!(rf.actors.count, 2);
    assert_eq!(rf.run.variant, Variant::Sscnav);
    assert_eq!(rf.train_seeds(), 0..200);
    assert_eq!(rf.map_cells(), 64);
    assert_eq!(RunFile::parse(&rf.to_toml(), p()).unwrap(), rf);
    // n_step: 1 when absent and then not written; another value round-trips.
    assert_eq!(rf.learner.n_step, 1);
    assert!(!rf.to_toml().contains("n_step"));
    let three = RunFile::parse(
        &EXAMPLE.replace(
            "updates_per_transition = 0.25",
            "updates_per_transition = 0.25\nn_step = 3",
        ),
        p(),
    )
    .unwrap();
    assert_eq!(three.learner.n_step, 3);
    assert_eq!(RunFile::parse(&three.to_toml(), p()).unwrap(), three);
}

#[test]
fn an_unknown_key_is_named() {
    let text = EXAMPLE.replace("count = 2", "count = 2\nnum_actors = 3");
    let err = RunFile::parse(&text, p()).unwrap_err().to_string();
    assert!(
        err.contains("run.toml") && err.contains("num_actors"),
        "{err}"
    );
}

#[test]
fn impossible_values_are_refused_naming_the_key() {
    for (from, to, key) in [
        ("count = 2", "count = 17", "actors.count"),
        ("gamma = 0.99", "gamma = 1.5", "learner.gamma"),
        (
            "train = \"0..200\"",
            "train = \"20000..20100\"",
            "houses.train",
        ),
        ("batch_size = 16", "batch_size = 5000", "learner.batch_size"),
        (
            "epsilon_end = 0.05",
            "epsilon_end = 2.0",
            "actors.epsilon_end",
        ),
        ("name = \"sscnav-default\"", "name = \"a b\"", "run.name"),
        (
            "updates_per_transition = 0.25",
            "updates_per_transition = 0.25\nn_step = 0",
            "learner.n_step",
        ),
        (
            "updates_per_transition = 0.25",
            "updates_per_transition = 0.25\nn_step = 33",
            "learner.n_step",
        ),
    ] {
        let err = RunFile::parse(&EXAMPLE.replace(from, to), p())
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{to}: {err}");
    }
    let err = RunFile::parse(
        &EXAMPLE.replace("variant = \"sscnav\"", "variant = \"xyz\""),
        p(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("variant") && err.contains("xyz"), "{err}");
}

#[test]
fn estimated_segmentation_needs_its_weights_and_only_it_takes_them() {
    use crate::segmentation::Segmentation;
    let est = |extra: &str| {
        EXAMPLE.replace(
            "segmentation = \"gt\"",
            &format!("segmentation = \"estimated\"{extra}"),
        )
    };
    let err = RunFile::parse(&est(""), p()).unwrap_err().to_string();
    assert!(err.contains("run.segmentation_weights"), "{err}");
    let rf = RunFile::parse(&est("\nsegmentation_weights = \"w/seg.safetensors\""), p()).unwrap();
    assert_eq!(rf.run.segmentation, Segmentation::Estimated);
    assert_eq!(
        rf.run.segmentation_weights.as_deref(),
        Some(Path::new("w/seg.safetensors"))
    );
    assert_eq!(RunFile::parse(&rf.to_toml(), p()).unwrap(), rf);
    let gt_with = EXAMPLE.replace(
        "segmentation = \"gt\"",
        "segmentation = \"gt\"\nsegmentation_weights = \"w.safetensors\"",
    );
    let err = RunFile::parse(&gt_with, p()).unwrap_err().to_string();
    assert!(
        err.contains("run.segmentation_weights") && err.contains("w.safetensors"),
        "{err}"
    );
    let err = RunFile::parse(
        &EXAMPLE.replace("segmentation = \"gt\"", "segmentation = \"rednet\""),
        p(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("rednet") && err.contains("estimated"), "{err}");
}

#[test]
fn a_hosts_section_names_the_head_and_lets_the_head_run_no_actor() {
    let hosts = format!("{EXAMPLE}\n[hosts]\nhead = \"tcp/10.0.0.5:7447\"\ncompression = true\n");
    let rf = RunFile::parse(&hosts, p()).unwrap();
    assert_eq!(
        rf.hosts,
        Some(HostsSection {
            head: "tcp/10.0.0.5:7447".into(),
            compression: true
        })
    );
    assert_eq!(RunFile::parse(&rf.to_toml(), p()).unwrap(), rf);
    // Every actor on other hosts: the run file allows it with or without [hosts] (with the
    // endpoint on the command line, `launch train --listen` checks that it listens).
    RunFile::parse(&hosts.replace("count = 2", "count = 0"), p()).unwrap();
    RunFile::parse(&EXAMPLE.replace("count = 2", "count = 0"), p()).unwrap();
    // `compression` is optional, off by default (docs/multihost.md).
    let plain = format!("{EXAMPLE}\n[hosts]\nhead = \"tcp/10.0.0.5:7447\"\n");
    let rf = RunFile::parse(&plain, p()).unwrap();
    assert_eq!(
        rf.hosts,
        Some(HostsSection {
            head: "tcp/10.0.0.5:7447".into(),
            compression: false
        })
    );
    assert_eq!(RunFile::parse(&rf.to_toml(), p()).unwrap(), rf);
    // `head` is not optional.
    let err = RunFile::parse(&format!("{EXAMPLE}\n[hosts]\ncompression = true\n"), p())
        .unwrap_err()
        .to_string();
    assert!(err.contains("head"), "{err}");
    for (bad, says) in [
        ("udp/10.0.0.5:7447", "only the TLS and TCP transports"),
        ("tcp/10.0.0.5", "no port"),
        ("tcp/10.0.0.5:70000", "not 0..65535"),
    ] {
        let err = RunFile::parse(&hosts.replace("tcp/10.0.0.5:7447", bad), p())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("hosts.head") && err.contains(says),
            "{bad}: {err}"
        );
    }
    let err = RunFile::parse(&format!("{hosts}port = 1\n"), p())
        .unwrap_err()
        .to_string();
    assert!(err.contains("port"), "{err}");
}

#[test]
fn a_validation_section_is_checked_and_round_trips() {
    let v = format!(
        "{EXAMPLE}\n[validation]\nepisodes = \"data/episodes/val.json\"\nevery_updates = 500\ncount = 100\nmax_steps = 150\n"
    );
    let rf = RunFile::parse(&v, p()).unwrap();
    assert_eq!(rf.validation.as_ref().unwrap().every_updates, 500);
    assert_eq!(RunFile::parse(&rf.to_toml(), p()).unwrap(), rf);
    for (from, to, key) in [
        (
            "every_updates = 500",
            "every_updates = 0",
            "validation.every_updates",
        ),
        ("count = 100", "count = 0", "validation.count"),
        ("max_steps = 150", "max_steps = 0", "validation.max_steps"),
    ] {
        let err = RunFile::parse(&v.replace(from, to), p())
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{to}: {err}");
    }
}

#[test]
fn the_table1_run_files_differ_only_in_name_seed_and_variant() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/table1");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert_eq!(
        files.len(),
        9,
        "3 seeds of SSCNav and -CF, 1 of -F, /BC, /SA"
    );
    let mut first: Option<RunFile> = None;
    let mut variants = std::collections::BTreeMap::new();
    for f in &files {
        let mut rf = RunFile::load(f).unwrap();
        assert!(rf.validation.is_some(), "{}", f.display());
        *variants.entry(rf.run.variant.paper_name()).or_insert(0) += 1;
        rf.run.name.clear();
        rf.run.seed = 0;
        rf.run.variant = Variant::Sscnav;
        match &first {
            None => first = Some(rf),
            Some(a) => assert_eq!(&rf, a, "{} differs in more", f.display()),
        }
    }
    assert_eq!(variants["SSCNav"], 3);
    assert_eq!(variants["SSCNav-CF"], 3);
}

#[test]
fn the_learner_trials_differ_from_their_base_run_only_in_what_they_try() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/table1");
    // trial file, base run file, what the trial changes (everything else must agree).
    type Change = fn(&mut RunFile, &RunFile);
    let trials: [(&str, &str, Change); 2] = [
        ("sscnav-replay50k.toml", "sscnav-s1.toml", |t, b| {
            t.learner.replay_capacity = b.learner.replay_capacity;
        }),
        ("cf-nstep3.toml", "cf-s1.toml", |t, b| {
            assert_eq!(t.learner.n_step, 3);
            t.learner.n_step = b.learner.n_step;
        }),
    ];
    let mut found: Vec<String> = std::fs::read_dir(dir.join("trials"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    found.sort();
    let mut named: Vec<String> = trials.iter().map(|t| t.0.to_string()).collect();
    named.sort();
    assert_eq!(found, named, "every trial file is checked here");
    for (trial, base, undo) in trials {
        let mut t = RunFile::load(&dir.join("trials").join(trial)).unwrap();
        let b = RunFile::load(&dir.join(base)).unwrap();
        undo(&mut t, &b);
        assert!(t.run.name.starts_with("trial-"), "{trial}");
        t.run.name = b.run.name.clone();
        // A trial's budget may be shorter.
        assert!(
            t.learner.total_updates <= b.learner.total_updates,
            "{trial}"
        );
        t.learner.total_updates = b.learner.total_updates;
        // Paths are written relative to the file (one directory deeper).
        t.houses.eval_episodes = b.houses.eval_episodes.clone();
        t.completion.weights = b.completion.weights.clone();
        if let (Some(tv), Some(bv)) = (&mut t.validation, &b.validation) {
            tv.episodes = bv.episodes.clone();
        }
        assert_eq!(t, b, "{trial} differs from {base} in more");
    }
}

#[test]
fn the_estimated_table1_run_files_differ_from_their_g_plus_twins_only_in_semantics() {
    use crate::segmentation::Segmentation;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/table1");
    let dir = root.join("estimated");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let f = e.unwrap().path();
        if f.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        n += 1;
        let twin = root.join(f.file_name().unwrap());
        let (mut est, mut gt) = (RunFile::load(&f).unwrap(), RunFile::load(&twin).unwrap());
        assert_eq!(
            est.run.segmentation,
            Segmentation::Estimated,
            "{}",
            f.display()
        );
        assert_eq!(gt.run.segmentation, Segmentation::Gt, "{}", twin.display());
        // The files they name exist and are the ones of the twin where they should be.
        let file = |rf: &RunFile, at: &Path, p: &Path| {
            std::fs::canonicalize(rf.resolve(at, p))
                .unwrap_or_else(|e| panic!("{} names {}: {e}", at.display(), p.display()))
        };
        let seg = est.run.segmentation_weights.clone().unwrap();
        assert!(file(&est, &f, &seg).ends_with("weights/segmentation-default.safetensors"));
        assert!(
            file(&est, &f, &est.completion.weights).ends_with("weights/completion-seg.safetensors")
        );
        for (a, b) in [
            (
                est.houses.eval_episodes.clone(),
                gt.houses.eval_episodes.clone(),
            ),
            (
                est.validation.as_ref().unwrap().episodes.clone(),
                gt.validation.as_ref().unwrap().episodes.clone(),
            ),
        ] {
            assert_eq!(file(&est, &f, &a), file(&gt, &twin, &b), "{}", f.display());
        }
        assert_eq!((est.actors.count, gt.actors.count), (2, 1));
        // Everything else is identical.
        for rf in [&mut est, &mut gt] {
            rf.run.name.clear();
            rf.run.segmentation = Segmentation::Gt;
            rf.run.segmentation_weights = None;
            rf.completion.weights = PathBuf::new();
            rf.houses.eval_episodes = PathBuf::new();
            rf.validation.as_mut().unwrap().episodes = PathBuf::new();
            rf.actors.count = 0;
        }
        assert_eq!(
            est,
            gt,
            "{} differs from {} in more",
            f.display(),
            twin.display()
        );
    }
    assert_eq!(n, 2, "SSCNav and -CF with estimated semantics");
}

#[test]
fn large_houses_train_on_their_own_split() {
    use crate::scene::{HouseId, HouseSize};
    let large = EXAMPLE.replace("size = \"default\"", "size = \"large\"");
    // A default-size range is not in the large houses' train split.
    let err = RunFile::parse(&large, p()).unwrap_err().to_string();
    assert!(
        err.contains("houses.train") && err.contains("30000..40000"),
        "{err}"
    );
    let rf = RunFile::parse(&large.replace("\"0..200\"", "\"30000..30500\""), p()).unwrap();
    assert_eq!(rf.train_seeds(), 30_000..30_500);
    assert_eq!(
        rf.train_house(30_007),
        HouseId::new(HouseSize::Large, 30_007)
    );
    // The key is required like every other, and its value checked.
    let err = RunFile::parse(&EXAMPLE.replace("size = \"default\"\n", ""), p())
        .unwrap_err()
        .to_string();
    assert!(err.contains("size"), "{err}");
    let err = RunFile::parse(
        &EXAMPLE.replace("size = \"default\"", "size = \"huge\""),
        p(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("huge"), "{err}");
}

#[test]
fn waypoint_actions_and_demonstrations_are_checked_and_round_trip() {
    // The one-step mode is the default and is not written.
    let rf = RunFile::parse(EXAMPLE, p()).unwrap();
    assert_eq!(rf.actors.action_mode, ActionMode::Step);
    assert_eq!(rf.waypoint_steps(), None);
    assert!(!rf.to_toml().contains("action_mode") && !rf.to_toml().contains("demonstrations"));
    let wp = EXAMPLE.replace(
        "weights_poll_steps = 10",
        "weights_poll_steps = 10\naction_mode = \"waypoint\"\nwaypoint_steps = 8",
    );
    let demos = "\n[demonstrations]\ndir = \"d\"\npretrain_updates = 100\nmargin = 0.8\nmargin_radius = 3.0\nmargin_weight = 1.0\ntd_weight = 1.0\nshare_start = 0.5\nshare_end = 0.1\nshare_decay_updates = 1000\n";
    let both = format!("{wp}{demos}");
    let rf = RunFile::parse(&both, p()).unwrap();
    assert_eq!(rf.waypoint_steps(), Some(8));
    assert_eq!(rf.demonstrations.as_ref().unwrap().pretrain_updates, 100);
    assert_eq!(RunFile::parse(&rf.to_toml(), p()).unwrap(), rf);
    // Free-cell goals are the default and are not written; frontier goals round-trip.
    assert_eq!(rf.actors.waypoint_goal, WaypointGoal::Free);
    assert!(!rf.to_toml().contains("waypoint_goal"));
    let fr = RunFile::parse(
        &both.replace(
            "waypoint_steps = 8",
            "waypoint_steps = 8\nwaypoint_goal = \"frontier\"",
        ),
        p(),
    )
    .unwrap();
    assert_eq!(fr.actors.waypoint_goal, WaypointGoal::Frontier);
    assert_eq!(RunFile::parse(&fr.to_toml(), p()).unwrap(), fr);
    for (text, key) in [
        (
            EXAMPLE.replace(
                "weights_poll_steps = 10",
                "weights_poll_steps = 10\nwaypoint_steps = 8",
            ),
            "actors.waypoint_steps",
        ),
        (
            EXAMPLE.replace(
                "weights_poll_steps = 10",
                "weights_poll_steps = 10\nwaypoint_goal = \"frontier\"",
            ),
            "actors.waypoint_goal",
        ),
        (
            wp.replace(
                "waypoint_steps = 8",
                "waypoint_steps = 8\nwaypoint_goal = \"nearest\"",
            ),
            "waypoint_goal",
        ),
        (
            EXAMPLE.replace(
                "weights_poll_steps = 10",
                "weights_poll_steps = 10\naction_mode = \"waypoint\"",
            ),
            "actors.waypoint_steps",
        ),
        (
            wp.replace("waypoint_steps = 8", "waypoint_steps = 0"),
            "actors.waypoint_steps",
        ),
        (
            wp.replace("variant = \"sscnav\"", "variant = \"sa\""),
            "actors.action_mode",
        ),
        (
            both.replace("pretrain_updates = 100", "pretrain_updates = 99999"),
            "demonstrations.pretrain_updates",
        ),
        (
            both.replace("share_end = 0.1", "share_end = 1.5"),
            "demonstrations.share_end",
        ),
        (
            both.replace("margin = 0.8", "margin = nan"),
            "demonstrations.margin",
        ),
        (
            both.replace("margin_radius = 3.0", "margin_radius = 0.5"),
            "demonstrations.margin_radius",
        ),
        // Behaviour cloning alone has no online phase.
        (
            both.replace("td_weight = 1.0", "td_weight = 0.0"),
            "demonstrations.td_weight",
        ),
    ] {
        let err = RunFile::parse(&text, p()).unwrap_err().to_string();
        assert!(err.contains(key), "{key}: {err}");
    }
}

#[test]
fn the_waypoint_run_files_differ_from_the_dqfd_run_only_in_what_they_ablate() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/waypoint");
    let load = |n: &str| RunFile::load(&dir.join(n)).unwrap();
    let main = load("sscnav-dqfd-s1.toml");
    assert_eq!(main.waypoint_steps(), Some(10));
    assert!(main.validation.is_some() && main.demonstrations.is_some());
    // -CF: the variant and its own demonstrations.
    let mut cf = load("cf-dqfd-s1.toml");
    assert_eq!(cf.run.variant, Variant::Cf);
    cf.run.variant = Variant::Sscnav;
    cf.run.name = main.run.name.clone();
    cf.demonstrations.as_mut().unwrap().dir = main.demonstrations.as_ref().unwrap().dir.clone();
    assert_eq!(cf, main);
    // Behaviour cloning: no TD loss, every update on the demonstrations.
    let mut bc = load("sscnav-bc-s1.toml");
    let d = bc.demonstrations.as_mut().unwrap();
    assert_eq!(
        (d.td_weight, d.pretrain_updates),
        (0.0, bc.learner.total_updates)
    );
    d.td_weight = 1.0;
    d.pretrain_updates = main.demonstrations.as_ref().unwrap().pretrain_updates;
    bc.learner.total_updates = main.learner.total_updates;
    bc.run.name = main.run.name.clone();
    assert_eq!(bc, main);
    // Waypoints without demonstrations: the paper's exploration from ε = 1.
    let mut wp = load("sscnav-wp-s1.toml");
    assert!(wp.demonstrations.is_none());
    wp.demonstrations = main.demonstrations.clone();
    wp.actors.epsilon_start = main.actors.epsilon_start;
    wp.actors.epsilon_end = main.actors.epsilon_end;
    wp.run.name = main.run.name.clone();
    assert_eq!(wp, main);
}

#[test]
fn the_setting_name_tells_runs_of_one_variant_apart() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let name = |f: &str| RunFile::load(&dir.join(f)).unwrap().setting_name();
    assert_eq!(name("table1/sscnav-s1.toml"), "SSCNav");
    assert_eq!(name("table1/cf-s1.toml"), "SSCNav-CF");
    assert_eq!(
        name("waypoint/sscnav-dqfd-s1.toml"),
        "SSCNav + waypoints + demonstrations"
    );
    assert_eq!(
        name("waypoint/cf-dqfd-s1.toml"),
        "SSCNav-CF + waypoints + demonstrations"
    );
    assert_eq!(
        name("waypoint/sscnav-bc-s1.toml"),
        "SSCNav + waypoints (behaviour cloning)"
    );
    assert_eq!(name("waypoint/sscnav-wp-s1.toml"), "SSCNav + waypoints");
    assert_eq!(
        name("frontier-waypoint/sscnav-dqfd-s1.toml"),
        "SSCNav + frontier waypoints + demonstrations"
    );
}

#[test]
fn the_frontier_waypoint_run_differs_from_the_free_one_in_its_goals_k_and_demonstrations() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let load = |n: &str| RunFile::load(&dir.join(n)).unwrap();
    let free = load("waypoint/sscnav-dqfd-s1.toml");
    let mut fr = load("frontier-waypoint/sscnav-dqfd-s1.toml");
    assert_eq!(fr.actors.waypoint_goal, WaypointGoal::Frontier);
    assert_eq!(fr.waypoint_steps(), Some(20));
    fr.actors.waypoint_goal = WaypointGoal::Free;
    fr.actors.waypoint_steps = free.actors.waypoint_steps;
    fr.run.name = free.run.name.clone();
    fr.demonstrations.as_mut().unwrap().dir = free.demonstrations.as_ref().unwrap().dir.clone();
    assert_eq!(fr, free);
}
