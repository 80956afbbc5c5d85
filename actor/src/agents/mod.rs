//! Agents behind one trait, [`Agent`], that the evaluation runner ([`crate::eval`]) drives
//! without knowing which agent it runs.
//!
//! | file | agent |
//! |---|---|
//! | [`random`] | a uniformly random pixel of the 6 m × 6 m spatial action map, seeded |
//! | [`frontier`] | classical frontier exploration on its own allocentric semantic map |
//! | [`oracle`] | shortest path to the closest target, then stop: the ceiling (privileged) |
//! | [`dqn`] | SSCNav: map → completion + confidence → Q network → spatial action (needs weights: [`dqn::DqnSpec`]) |
//! | [`waypoint`] | the executor of waypoint actions: a chosen pixel as a goal the planner walks to |
//!
//! # What an agent may see
//! Every agent gets a [`Percept`]: the [`Observation`] (colour, depth, instance ids, pose,
//! goal) plus one category label per pixel from the run's labeler (ground-truth semantics now,
//! a segmentation network later). Only an agent whose [`Agent::access`] is
//! [`Access::Privileged`] is also handed the [`Env`] itself (house, geodesic goal field,
//! shortest paths); the runner passes `None` to every other agent, so an observation-only
//! agent cannot read the world even by accident.
//!
//! The runner, not the agent, runs the stop checker every step and ends the episode when it
//! says stop; an agent may also return [`Action::Stop`] itself (the oracle does on reaching
//! its goal).

pub mod dqn;
pub mod frontier;
pub mod oracle;
pub mod random;
pub mod waypoint;

use sscnav_common::labels::Category;
use sscnav_common::render::Camera;
use sscnav_common::task::{Action, Env, Observation};

/// What an agent may read besides its percepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Observations only (every agent that could run on a robot).
    Observations,
    /// Also the environment: house, goal distance field, shortest paths (the oracle).
    Privileged,
}

/// Fixed facts of an episode an agent is told at its start.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeStart {
    /// Episode id.
    pub episode_id: String,
    /// Target category.
    pub goal: Category,
    /// The camera of the observations (intrinsics, height, pitch).
    pub camera: Camera,
    /// Seed for this episode's random choices (derived from the run seed and the episode id,
    /// so results do not depend on the order episodes are run in).
    pub seed: u64,
}

/// One step's input of an agent.
#[derive(Debug, Clone, Copy)]
pub struct Percept<'a> {
    /// The observation.
    pub obs: &'a Observation,
    /// Category of each pixel (row-major, `None` = unlabelled), from the run's labeler.
    pub labels: &'a [Option<Category>],
}

/// A navigation agent.
pub trait Agent {
    /// Name, as the factory spells it.
    fn name(&self) -> &'static str;
    /// What the agent may read ([`Access::Observations`] unless it is the oracle).
    fn access(&self) -> Access {
        Access::Observations
    }
    /// Start an episode (called after the environment's reset, before the first `act`).
    fn reset(&mut self, start: &EpisodeStart);
    /// Choose the next action. `env` is `Some` only for [`Access::Privileged`] agents.
    fn act(&mut self, percept: &Percept<'_>, env: Option<&mut Env>) -> Action;
    /// Agent-specific pictures of its state (e.g. the frontier agent's map), for the episode
    /// viewer; none by default.
    fn debug_images(&self) -> Vec<(String, image::RgbImage)> {
        Vec::new()
    }
    /// The error that made the agent end an episode early (it returns `Stop` then, since
    /// `act` cannot fail), taken by whoever runs it; none by default.
    fn take_error(&mut self) -> Option<anyhow::Error> {
        None
    }
}

/// Names the factory knows.
pub const AGENT_NAMES: [&str; 3] = ["random", "frontier", "oracle"];

/// Every agent `actor eval` runs: those of [`AGENT_NAMES`], the completion-guided frontiers
/// and the trained `dqn`.
pub const EVAL_AGENTS: [&str; 7] = [
    "random",
    "frontier",
    "oracle",
    "frontier-completion",
    "frontier-confidence",
    "frontier-binary",
    "dqn",
];

/// Errors of the agent factory.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// No agent of that name.
    #[error("unknown agent '{found}', expected one of: {}", AGENT_NAMES.join(", "))]
    Unknown {
        /// Name given.
        found: String,
    },
}

/// Build an agent by name (one of [`AGENT_NAMES`]).
pub fn make_agent(name: &str) -> Result<Box<dyn Agent>, AgentError> {
    match name {
        "random" => Ok(Box::new(random::RandomAgent::new())),
        "frontier" => Ok(Box::new(frontier::FrontierAgent::new(
            frontier::FrontierConfig::default(),
        ))),
        "oracle" => Ok(Box::new(oracle::OracleAgent::new())),
        _ => Err(AgentError::Unknown {
            found: name.to_string(),
        }),
    }
}

#[cfg(test)]
mod tests;
