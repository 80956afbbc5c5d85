//! `actor run`: the acting process of a distributed run.
//!
//! One actor steps its own training episodes — house seeds from the run file's
//! `houses.train`, sampled as the paper's III-B, episode `n` of actor `K` from the seed
//! `run.seed ⊕ (K << 40) ⊕ n` (deterministic; the counter continues across restarts from
//! `episodes.jsonl`) — through the evaluation runner ([`crate::eval::runner::run_episode`]:
//! the same `Env`, stop checker and success rule as evaluation) with the [`DqnAgent`] in
//! ε-greedy mode. Every decision becomes a transition on the wire:
//!
//! - `(s_t, a_t, r_t)` is published when the next action is chosen (`r_t` is then known);
//! - when the stop checker ends the episode after `a_t`, the stop step's reward is added to
//!   `r_t` and the transition is terminal; at the step limit the last transition is terminal
//!   and truncated.
//!
//! Before its first episode the actor waits for the learner's first weights broadcast (the
//! handshake that makes the learner's subscriber exist before any transition matters); later
//! weights are polled every `actors.weights_poll_steps` steps without waiting. On a
//! termination request (SIGINT / SIGTERM) it stops within a step, drops the unfinished
//! episode, writes `actor-K/exit.json` and returns.

pub mod ports;
pub mod recorder;

#[cfg(test)]
mod tests;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::{Deserialize, Serialize};
use sscnav_common::dqn::schedule::EpsilonSchedule;
use sscnav_common::ipc::actor_to_learner::{
    EPISODE_RESULT_LAYOUT_VERSION, EpisodeResultMsg, NO_WEIGHTS,
};
use sscnav_common::ipc::heartbeat::{
    Heartbeat, ProcessKind, STATE_RUNNING, STATE_STARTING, STATE_STOPPING,
};
use sscnav_common::ipc::{RunPrefix, variant_code};
use sscnav_common::runfile::RunFile;
use sscnav_common::task::{Env, EnvConfig, SamplerConfig, sample_episodes};

use crate::agents::dqn::{self, Decision, DqnAgent, Exploration};
use crate::eval::results::StopReason;
use crate::eval::runner::run_episode;
use crate::eval::semantics::SemanticsSpec;
use crate::eval::stop_rule::StopRule;
use ports::{ActorPorts, IpcWeights, TransitionMeta};
use recorder::EpisodeRecorder;

/// Where an actor gets completions from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CompletionMode {
    /// The completion + confidence networks in this process (`completion.weights`).
    Local,
    /// The completion server of the run (`completion-server serve`), waited for when down.
    Served,
}

/// What `actor run` needs.
#[derive(Debug, Clone)]
pub struct ActorRunOptions {
    /// The parsed run file.
    pub run_file: RunFile,
    /// Its path (relative paths inside resolve against its directory).
    pub run_file_path: PathBuf,
    /// Run directory (`actor-K/` goes there).
    pub run_dir: PathBuf,
    /// iceoryx2 isolation prefix.
    pub prefix: RunPrefix,
    /// Actor id.
    pub actor_id: u32,
    /// Completion source.
    pub completion: CompletionMode,
}

/// Counters of an actor (also `exit.json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ActorSummary {
    /// Episodes finished in total (across restarts).
    pub episodes: u64,
    /// Env steps in total.
    pub env_steps: u64,
    /// Successful episodes in total.
    pub successes: u64,
    /// Transitions published by this process.
    pub published: u64,
    /// Why it stopped.
    pub reason: String,
}

/// One line of `actor-K/episodes.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLine {
    /// The actor's episode counter.
    pub episode: u64,
    /// Episode id (`a<K>-<n>`).
    pub episode_id: String,
    /// House seed.
    pub house_seed: u64,
    /// Target category.
    pub category: String,
    /// Success.
    pub success: bool,
    /// SPL.
    pub spl: f32,
    /// Actions taken.
    pub steps: u32,
    /// Metres walked.
    pub path_length: f32,
    /// Collisions.
    pub collisions: u32,
    /// Shortest path at the start.
    pub geodesic_distance: f32,
    /// Sum of rewards.
    pub episode_return: f32,
    /// ε at the end.
    pub epsilon: f32,
    /// Weights in use at the end (`null` before any).
    pub weights_updates: Option<u64>,
    /// Why it ended.
    pub stop_reason: StopReason,
    /// The actor's env steps in total after it.
    pub env_steps: u64,
    /// Wall clock, ms since the Unix epoch.
    pub unix_ms: u64,
}

fn resume_counters(path: &Path) -> anyhow::Result<ActorSummary> {
    let mut s = ActorSummary::default();
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(s);
    };
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let l: EpisodeLine = serde_json::from_str(line)
            .with_context(|| format!("{} line {}", path.display(), i + 1))?;
        s.episodes = s.episodes.max(l.episode + 1);
        s.env_steps = s.env_steps.max(l.env_steps);
        s.successes += u64::from(l.success);
    }
    Ok(s)
}

/// The environment settings of a run's actors (camera, step limit) and the run's semantics
/// (its segmentation network loaded for that camera: a missing or mismatched one is named
/// here, before any work).
pub fn actor_world(
    rf: &RunFile,
    run_file_path: &Path,
) -> anyhow::Result<(EnvConfig, crate::eval::semantics::Semantics)> {
    let a = &rf.actors;
    let mut env_cfg = EnvConfig::new(a.camera_width, a.camera_height);
    env_cfg.max_steps = a.max_episode_steps;
    let semantics = SemanticsSpec::new(
        rf.run.segmentation,
        rf.run
            .segmentation_weights
            .as_ref()
            .map(|w| rf.resolve(run_file_path, w))
            .unwrap_or_default(),
    )
    .load(&env_cfg.camera)
    .map_err(|e| {
        sscnav_common::exit::ConfigError(format!("loading the run's segmentation: {e:#}"))
    })?;
    env_cfg.render_rgb = semantics.needs_rgb();
    Ok((env_cfg, semantics))
}

/// Seed of episode `n` of actor `k`.
pub fn episode_sampler_seed(run_seed: u64, actor: u32, n: u64) -> u64 {
    run_seed ^ (u64::from(actor) << 40) ^ n
}

/// Run the actor until a termination request.
pub fn run(opts: &ActorRunOptions) -> anyhow::Result<ActorSummary> {
    let rf = &opts.run_file;
    let k = opts.actor_id;
    let dir = opts.run_dir.join(format!("actor-{k}"));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let episodes_path = dir.join("episodes.jsonl");
    let mut totals = resume_counters(&episodes_path)?;
    let stop_flag = Arc::new(AtomicBool::new(false));
    // The environment and semantics first: a missing segmentation network is named before
    // the actor waits for anyone.
    let a = &rf.actors;
    let (env_cfg, semantics) = actor_world(rf, &opts.run_file_path)?;
    let completer = match opts.completion {
        CompletionMode::Local => dqn::local_completer(rf, &opts.run_file_path)?,
        CompletionMode::Served => match dqn::served_completer(
            rf,
            &opts.prefix,
            std::time::Duration::from_secs(120),
            stop_flag.clone(),
        ) {
            Err(_) if stop_flag.load(Ordering::Relaxed) => {
                tracing::info!(
                    "actor {k} stopping (termination request before the completion server answered)"
                );
                return Ok(totals);
            }
            other => other?,
        },
    };
    let qcfg = dqn::q_config(rf);
    let qnet = sscnav_common::dqn::qnet::QNet::new(&qcfg, rf.run.seed)?;
    let (mut ports, weights_sub) = ActorPorts::open(&opts.prefix, &rf.run.name, k, qcfg.cells)?;
    let (tx, rx) = std::sync::mpsc::channel::<Decision>();
    let agent = DqnAgent::new(
        qnet,
        dqn::map_config(rf),
        completer,
        Exploration::EpsilonGreedy {
            schedule: EpsilonSchedule {
                start: a.epsilon_start,
                end: a.epsilon_end,
                decay_steps: a.epsilon_decay_steps,
            },
            actors: a.count as u64,
        },
    )?;
    let mut agent = dqn::with_action_mode(agent, rf)?
        .with_weights_source(
            Box::new(IpcWeights::new(weights_sub, qcfg, &rf.run.name)),
            a.weights_poll_steps,
        )
        .with_decisions(tx)
        .with_stop_flag(stop_flag.clone());
    agent.set_own_steps(totals.env_steps);

    let mut hb_seq = 0u64;
    let mut heartbeat = |ports: &ActorPorts,
                         totals: &ActorSummary,
                         state: u8,
                         eps: f32,
                         updates: u64,
                         rate: f32|
     -> anyhow::Result<()> {
        let mut hb = Heartbeat::new(ProcessKind::Actor, k, hb_seq, state);
        hb_seq += 1;
        hb.env_steps = totals.env_steps;
        hb.episodes = totals.episodes;
        hb.successes = totals.successes;
        hb.transitions = ports.published();
        hb.updates = updates;
        hb.epsilon = eps;
        hb.rate = rate;
        ports.heartbeat(hb)?;
        Ok(())
    };

    // Handshake: the learner's first weights.
    let mut last_beat = Instant::now() - Duration::from_secs(10);
    let mut reason = String::new();
    while !agent.poll_weights()? {
        if ports.node.wait(Duration::from_millis(50)).is_err() {
            reason = "termination request before the first weights".into();
            break;
        }
        if sscnav_common::ipc::supervisor_gone() {
            reason = "the supervisor died before the first weights".into();
            break;
        }
        if last_beat.elapsed() >= Duration::from_secs(1) {
            heartbeat(&ports, &totals, STATE_STARTING, 1.0, NO_WEIGHTS, 0.0)?;
            last_beat = Instant::now();
        }
    }
    if reason.is_empty() {
        tracing::info!(
            "actor {k}: weights of update {} arrived; {} episodes done before",
            agent.weights_updates(),
            totals.episodes
        );
    }

    let mut house: Option<(u64, Env, StopRule)> = None;
    let mut results = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&episodes_path)
        .with_context(|| format!("opening {}", episodes_path.display()))?;
    let mut beat_steps = totals.env_steps;
    while reason.is_empty() {
        let n = totals.episodes;
        let mut eps = sample_episodes(
            rf.train_seeds(),
            1,
            episode_sampler_seed(rf.run.seed, k, n),
            &SamplerConfig::default(),
            |seed| rf.train_house(seed).generate(),
            |_| {},
        )?;
        let mut episode = eps.remove(0);
        episode.episode_id = format!("a{k}-{n}");
        let house_id = episode
            .house_id()
            .ok_or_else(|| anyhow::anyhow!("sampled episode without a house id"))?;
        let house_seed = house_id.seed;
        if house.as_ref().map(|h| h.0) != Some(house_seed) {
            let env = Env::for_house(house_id, env_cfg.clone());
            let stop = StopRule::with_semantics(&env, &semantics);
            house = Some((house_seed, env, stop));
        }
        let Some((_, env, stop)) = house.as_mut() else {
            anyhow::bail!("no environment");
        };
        let mut recorder = EpisodeRecorder::new(rf.learner.gamma as f32, agent.walks_waypoints());
        let mut fail: Option<anyhow::Error> = None;
        let variant = rf.run.variant;
        let mut last: Option<Decision> = None;
        let mut observer = |rec: &crate::eval::runner::StepRecord<'_>,
                            _: &dyn crate::agents::Agent| {
            if fail.is_some() || stop_flag.load(Ordering::Relaxed) {
                return;
            }
            let mut step = || -> anyhow::Result<()> {
                let (moved, closed) = recorder.observe(rec, &rx)?;
                totals.env_steps += u64::from(moved);
                for t in closed {
                    let m = TransitionMeta {
                        episode: n,
                        house_seed,
                        reward: t.reward,
                        flags: t.flags,
                        variant,
                        env_steps: t.env_steps,
                    };
                    ports.publish(&t.decision, &m)?;
                    last = Some(t.decision);
                }
                if ports.node.wait(Duration::ZERO).is_err() || sscnav_common::ipc::supervisor_gone()
                {
                    stop_flag.store(true, Ordering::Relaxed);
                }
                if last_beat.elapsed() >= Duration::from_secs(1) {
                    let dt = last_beat.elapsed().as_secs_f32();
                    let (e, u) = last
                        .as_ref()
                        .map(|d| (d.epsilon, d.weights_updates))
                        .unwrap_or((1.0, NO_WEIGHTS));
                    let rate = (totals.env_steps - beat_steps) as f32 / dt;
                    heartbeat(&ports, &totals, STATE_RUNNING, e, u, rate)?;
                    beat_steps = totals.env_steps;
                    last_beat = Instant::now();
                }
                Ok(())
            };
            if let Err(e) = step() {
                fail = Some(e);
            }
        };
        let result = run_episode(env, stop, &mut agent, &episode, rf.run.seed, &mut observer)?;
        if let Some(e) = fail.take() {
            return Err(e);
        }
        // A termination request first: a completion wait it cut short is no error.
        if stop_flag.load(Ordering::Relaxed) {
            reason = "termination request".into();
            break;
        }
        if let Some(e) = agent.take_error() {
            return Err(e.context(format!("actor {k}, episode {}", episode.episode_id)));
        }
        while rx.try_recv().is_ok() {}
        totals.episodes += 1;
        totals.successes += u64::from(result.success);
        let (eps_now, updates) = last
            .as_ref()
            .map(|d| (d.epsilon, d.weights_updates))
            .unwrap_or((agent.epsilon() as f32, agent.weights_updates()));
        let category = episode.category()?;
        ports.publish_result(EpisodeResultMsg {
            layout_version: EPISODE_RESULT_LAYOUT_VERSION,
            actor_id: k,
            episode: n,
            house_seed,
            env_steps: totals.env_steps,
            weights_updates: updates,
            steps: result.steps,
            collisions: result.collisions,
            spl: result.spl,
            path_length: result.path_length,
            geodesic_distance: result.geodesic_distance,
            final_distance: result.final_distance_to_goal,
            episode_return: recorder.episode_return(),
            epsilon: eps_now,
            category: category.channel() as u8,
            success: u8::from(result.success),
            stop_reason: match result.stop_reason {
                StopReason::StopChecker => 0,
                StopReason::Agent => 1,
                StopReason::StepLimit => 2,
            },
            variant: variant_code(rf.run.variant),
            reserved: 0,
        })?;
        let line = EpisodeLine {
            episode: n,
            episode_id: episode.episode_id.clone(),
            house_seed,
            category: result.category.clone(),
            success: result.success,
            spl: result.spl,
            steps: result.steps,
            path_length: result.path_length,
            collisions: result.collisions,
            geodesic_distance: result.geodesic_distance,
            episode_return: recorder.episode_return(),
            epsilon: eps_now,
            weights_updates: (updates != NO_WEIGHTS).then_some(updates),
            stop_reason: result.stop_reason,
            env_steps: totals.env_steps,
            unix_ms: sscnav_common::ipc::heartbeat::unix_ms_now(),
        };
        let mut s = serde_json::to_string(&line)?;
        s.push('\n');
        results
            .write_all(s.as_bytes())
            .and_then(|_| results.flush())
            .with_context(|| format!("writing {}", episodes_path.display()))?;
    }
    totals.published = ports.published();
    totals.reason = reason;
    heartbeat(
        &ports,
        &totals,
        STATE_STOPPING,
        agent.epsilon() as f32,
        agent.weights_updates(),
        0.0,
    )?;
    let exit = serde_json::to_string_pretty(&totals)?;
    sscnav_common::nets::checkpoint::write_atomic(&dir.join("exit.json"), exit.as_bytes())?;
    tracing::info!(
        "actor {k} stopping ({}): {} episodes, {} env steps, {} transitions published",
        totals.reason,
        totals.episodes,
        totals.env_steps,
        totals.published
    );
    Ok(totals)
}
