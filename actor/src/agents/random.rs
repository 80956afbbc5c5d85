//! The random agent: every step a uniformly random pixel of the spatial action map, i.e. a
//! random agent-frame point of the 6 m × 6 m window centred on the agent, turned into a world
//! point and sent as [`Action::MoveToward`].

use super::{Agent, EpisodeStart, Percept};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sscnav_common::task::{Action, Env};

/// Side of the spatial action map's window, metres (the paper's 6 m map).
pub const WINDOW_M: f32 = 6.0;

/// Uniformly random spatial actions, seeded per episode.
#[derive(Debug)]
pub struct RandomAgent {
    rng: ChaCha8Rng,
}

impl RandomAgent {
    /// A random agent (reseeded at every [`Agent::reset`]).
    pub fn new() -> RandomAgent {
        RandomAgent {
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }
}

impl Default for RandomAgent {
    fn default() -> Self {
        RandomAgent::new()
    }
}

impl Agent for RandomAgent {
    fn name(&self) -> &'static str {
        "random"
    }

    fn reset(&mut self, start: &EpisodeStart) {
        self.rng = ChaCha8Rng::seed_from_u64(start.seed);
    }

    fn act(&mut self, percept: &Percept<'_>, _env: Option<&mut Env>) -> Action {
        let h = 0.5 * WINDOW_M;
        let right = self.rng.random_range(-h..h);
        let forward = self.rng.random_range(-h..h);
        let p = percept.obs.pose.agent_to_world(right, forward);
        Action::MoveToward { x: p.x, z: p.y }
    }
}
