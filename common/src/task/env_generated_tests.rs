//! Environment tests on generated houses (a shortest-path follower). Speed: `actor bench env`.

use super::env::Env;
use super::env_tests::{config, follow};
use super::*;

#[test]
fn shortest_path_follower_succeeds_in_generated_houses() {
    let eps = sample_episodes(
        20_000..20_010,
        12,
        9,
        &SamplerConfig::default(),
        crate::scene::generate,
        |_| {},
    )
    .unwrap();
    for ep in &eps {
        let mut env = Env::for_seed(ep.house_seed().unwrap(), config());
        let (last, _) = follow(&mut env, ep);
        assert!(last.info.success, "episode {ep:?}: {:?}", last.info);
        assert!(
            last.info.spl.unwrap() >= 0.95,
            "episode {ep:?}: {:?}",
            last.info
        );
    }
}

/// The shortest-path follower on the committed test split (`cargo test --release -p
/// sscnav-common oracle_on_test_split -- --ignored --nocapture`): prints success rate and SPL.
#[test]
#[ignore]
fn oracle_on_test_split() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/episodes/test.json");
    let file = EpisodeFile::load(&path).unwrap();
    let (mut successes, mut spl_sum, mut steps) = (0usize, 0.0f64, 0u64);
    let mut envs: std::collections::HashMap<u64, Env> = std::collections::HashMap::new();
    for ep in &file.episodes {
        let seed = ep.house_seed().unwrap();
        let env = envs
            .entry(seed)
            .or_insert_with(|| Env::for_seed(seed, config()));
        let (last, _) = follow(env, ep);
        successes += usize::from(last.info.success);
        spl_sum += f64::from(last.info.spl.unwrap());
        steps += u64::from(last.info.steps);
        if !last.info.success {
            println!("failed: {ep:?} {:?}", last.info);
        }
    }
    let n = file.episodes.len() as f64;
    println!(
        "oracle follower on {} test episodes: success {:.3}, SPL {:.3}, mean steps {:.1}",
        file.episodes.len(),
        successes as f64 / n,
        spl_sum / n,
        steps as f64 / n
    );
}
