//! The oracle: walks the environment's shortest path ([`Env::shortest_path`], line-of-sight
//! smoothed) to the success region of the closest target instance and stops on arrival. It
//! reads the world, so it is [`Access::Privileged`]: the ceiling every other agent is
//! measured against.

use super::{Access, Agent, EpisodeStart, Percept};
use sscnav_common::task::{Action, Env};

/// Shortest-path follower.
#[derive(Debug, Default)]
pub struct OracleAgent {
    /// Position at the previous `act`, to notice a move that made no progress.
    last: Option<nalgebra::Vector2<f32>>,
}

impl OracleAgent {
    /// The oracle.
    pub fn new() -> OracleAgent {
        OracleAgent::default()
    }
}

impl Agent for OracleAgent {
    fn name(&self) -> &'static str {
        "oracle"
    }

    fn access(&self) -> Access {
        Access::Privileged
    }

    fn reset(&mut self, _start: &EpisodeStart) {
        self.last = None;
    }

    fn act(&mut self, _percept: &Percept<'_>, env: Option<&mut Env>) -> Action {
        let Some(env) = env else {
            // Without the world the oracle knows nothing; stopping is the honest answer.
            tracing::warn!("oracle called without privileged access: stopping");
            return Action::Stop;
        };
        let Some(path) = env.shortest_path() else {
            return Action::Stop;
        };
        // The path runs from the current position to the centre of a success-region cell; a
        // move covers min(0.25 m, distance), so the agent lands on that centre exactly.
        let (here, end) = (path[0], path[path.len() - 1]);
        let remaining = (end - here).norm();
        let stalled = self.last.is_some_and(|l| (l - here).norm() < 1e-4);
        self.last = Some(here);
        if path.len() < 2 || remaining < 1e-3 || (stalled && remaining < 0.05) {
            return Action::Stop;
        }
        Action::MoveToward {
            x: path[1].x,
            z: path[1].y,
        }
    }
}
