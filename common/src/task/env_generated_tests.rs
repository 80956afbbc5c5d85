//! Environment tests on generated houses (a shortest-path follower) and the Env benchmark.

use super::env::{Action, Env, EnvConfig};
use super::env_tests::{config, follow};
use super::*;

/// Env steps per second on generated houses at 120×160 (`cargo test --release -p
/// sscnav-common env_generated_tests::bench -- --ignored --nocapture`). Prints, asserts nothing.
#[test]
#[ignore]
fn bench_env_steps() {
    for rgb in [false, true] {
        let seeds = 20_000..20_005;
        let eps = sample_episodes(
            seeds,
            10,
            1,
            &SamplerConfig::default(),
            crate::scene::generate,
            |_| {},
        )
        .unwrap();
        let mut cfg = EnvConfig::new(160, 120);
        cfg.render_rgb = rgb;
        let mut steps = 0u32;
        let mut time = 0.0;
        let mut rng_k = 0u8;
        for ep in &eps {
            let mut env = Env::for_seed(ep.house_seed().unwrap(), cfg.clone());
            env.reset(ep).unwrap();
            let t = std::time::Instant::now();
            for _ in 0..200 {
                rng_k = rng_k.wrapping_mul(5).wrapping_add(3);
                if env.step(Action::Sparse(rng_k % 8)).unwrap().done {
                    break;
                }
                steps += 1;
            }
            time += t.elapsed().as_secs_f64();
        }
        println!(
            "Env (rgb {rgb}): {steps} steps in {time:.2} s = {:.0} steps/s at 120x160",
            f64::from(steps) / time
        );
    }
}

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
