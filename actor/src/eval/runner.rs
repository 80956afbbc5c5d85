//! One episode, any agent: reset, then every step the stop checker from the current pose and,
//! unless it says stop, the agent's action; the same [`Env`], checker and success rule for
//! every agent.

use super::results::{EpisodeResult, StopReason};
use super::stop_rule::{StopRule, StopVerdict};
use crate::agents::{Access, Agent, EpisodeStart, Percept};
use sscnav_common::labels::Category;
use sscnav_common::task::{Action, Env, Episode, Observation, StepInfo, TaskError};

/// What the runner shows an observer at every step (the episode viewer records it).
#[derive(Debug)]
pub struct StepRecord<'a> {
    /// Observation the agent acts on (the last one of a finished episode is the final one).
    pub obs: &'a Observation,
    /// Per-pixel labels given to the agent.
    pub labels: &'a [Option<Category>],
    /// The stop checker's verdict at this pose.
    pub verdict: StopVerdict,
    /// Action taken from this observation (`None` after the episode ended).
    pub action: Option<Action>,
    /// Side information of the step that led here (`None` at the start).
    pub info: Option<&'a StepInfo>,
}

/// Seed of an episode's random choices: the run seed mixed with the episode id (FNV-1a), so
/// results do not depend on which episodes run before.
pub fn episode_seed(run_seed: u64, episode_id: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ run_seed.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    for b in episode_id.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Ground-truth labels of an observation's instance ids.
pub fn ground_truth_labels(
    obs: &Observation,
    table: &[Option<Category>],
    out: &mut Vec<Option<Category>>,
) {
    out.clear();
    out.extend(
        obs.semantic
            .iter()
            .map(|&id| table.get(id as usize).copied().flatten()),
    );
}

/// Run one episode to its end. `env` must be the episode's house; `stop` that house's stop
/// rule, whose semantics label the agent's frames too. `observer` sees every step.
pub fn run_episode(
    env: &mut Env,
    stop: &mut StopRule,
    agent: &mut dyn Agent,
    episode: &Episode,
    run_seed: u64,
    observer: &mut dyn FnMut(&StepRecord<'_>, &dyn Agent),
) -> Result<EpisodeResult, TaskError> {
    let category = episode.category()?;
    let mut obs = env.reset(episode)?;
    agent.reset(&EpisodeStart {
        episode_id: episode.episode_id.clone(),
        goal: category,
        camera: env.config().camera,
        seed: episode_seed(run_seed, &episode.episode_id),
    });
    let privileged = agent.access() == Access::Privileged;
    let mut labels = Vec::new();
    let mut last_info: Option<StepInfo> = None;
    let failed = |e: &dyn std::fmt::Display| {
        TaskError::Env(format!("episode '{}': {e}", episode.episode_id))
    };
    loop {
        stop.label(&obs, &mut labels).map_err(|e| failed(&e))?;
        let verdict = stop
            .check_observed(env, &obs, &labels, category)
            .map_err(|e| failed(&e))?;
        let (action, reason) = if verdict.stop {
            (Action::Stop, StopReason::StopChecker)
        } else {
            let percept = Percept {
                obs: &obs,
                labels: &labels,
            };
            let a = agent.act(&percept, if privileged { Some(&mut *env) } else { None });
            (a, StopReason::Agent)
        };
        observer(
            &StepRecord {
                obs: &obs,
                labels: &labels,
                verdict,
                action: Some(action),
                info: last_info.as_ref(),
            },
            agent,
        );
        let step = env.step(action)?;
        if step.done {
            let reason = if action == Action::Stop {
                reason
            } else {
                StopReason::StepLimit
            };
            stop.label(&step.observation, &mut labels)
                .map_err(|e| failed(&e))?;
            observer(
                &StepRecord {
                    obs: &step.observation,
                    labels: &labels,
                    verdict,
                    action: None,
                    info: Some(&step.info),
                },
                agent,
            );
            let m = step.info.metrics.as_ref().ok_or_else(|| {
                TaskError::Env(format!(
                    "episode '{}' ended without metrics",
                    episode.episode_id
                ))
            })?;
            return Ok(EpisodeResult {
                episode_id: episode.episode_id.clone(),
                scene_id: episode.scene_id.clone(),
                category: category.name().to_string(),
                agent: agent.name().to_string(),
                success: m.success,
                spl: m.spl,
                steps: m.steps,
                path_length: m.path_length,
                collisions: m.collisions,
                geodesic_distance: m.shortest_path_length,
                final_distance_to_goal: m.final_distance_to_goal,
                stop_reason: reason,
            });
        }
        obs = step.observation;
        last_info = Some(step.info);
    }
}
