//! Service names and capacity constants of every iceoryx2 service, in one place.
//!
//! The creator of an iceoryx2 service fixes its limits and an opener asking for more fails,
//! so every process builds its ports from these constants. Names are relative to a run:
//! isolation between runs comes from the [`super::RunPrefix`] in the node's config, and
//! the names below add the run's name so `iox2 service list` shows whose a service is.

/// Most actor processes one run supports (publishers on the transition stream, clients of
/// the completion server, subscribers of the weights broadcast).
pub const MAX_ACTORS: usize = 16;

/// Nodes a run may open: actors (plus one restarted copy each while the dead one is cleaned
/// up), learner, completion server, launch, and tools such as benchmarks.
pub const MAX_NODES: usize = 2 * MAX_ACTORS + 8;

/// Largest map (cells per side) a completion request may carry: the paper preset's 128.
pub const COMPLETION_MAX_CELLS: usize = 128;

/// Clients the completion service admits: every actor, plus room for tools (benchmarks,
/// `completion-server request`) and for a restarted actor while its dead predecessor is
/// cleaned up (clients clean up dead nodes before they open a port).
pub const COMPLETION_MAX_CLIENTS: usize = MAX_ACTORS + 8;

/// Completion servers on one service: one serving, plus one restarted while the dead one
/// awaits clean-up.
pub const COMPLETION_MAX_SERVERS: usize = 2;

/// Requests one client may have in flight: a client pipelines a batch of maps this many at
/// a time so the server can batch them. The server's response segment is pre-sized from
/// clients × 2 · this × (buffer + borrowed + loaned) responses, so keep it small.
pub const COMPLETION_MAX_ACTIVE_REQUESTS_PER_CLIENT: usize = 2;

/// Responses a pending request buffers (the server sends exactly one per request).
pub const COMPLETION_RESPONSE_BUFFER: usize = 1;

/// The services of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Request-response: completion requests (actor → completion server) and their answers.
    Completion,
    /// Event: actors wake the completion server after sending a request.
    CompletionServerWake,
    /// Event: the completion server wakes one actor after answering (it notifies only the
    /// listener whose id came in the request header).
    CompletionClientWake,
    /// Publish-subscribe: transitions, every actor → learner.
    Transitions,
    /// Event: actors wake the learner after publishing transitions.
    TransitionsWake,
    /// Publish-subscribe (history 1): Q-network weights, learner → every actor.
    Weights,
    /// Event: the learner wakes actors after publishing new weights.
    WeightsWake,
    /// Publish-subscribe: finished episodes' results, actors → learner and launch.
    EpisodeResults,
    /// Publish-subscribe: liveness and progress, every process → launch.
    Heartbeats,
}

impl Channel {
    /// Every channel, for listings and clean-up.
    pub const ALL: [Channel; 9] = [
        Channel::Completion,
        Channel::CompletionServerWake,
        Channel::CompletionClientWake,
        Channel::Transitions,
        Channel::TransitionsWake,
        Channel::Weights,
        Channel::WeightsWake,
        Channel::EpisodeResults,
        Channel::Heartbeats,
    ];

    /// The channel's name within a run.
    pub fn suffix(self) -> &'static str {
        match self {
            Channel::Completion => "completion",
            Channel::CompletionServerWake => "completion/server-wake",
            Channel::CompletionClientWake => "completion/client-wake",
            Channel::Transitions => "transitions",
            Channel::TransitionsWake => "transitions/wake",
            Channel::Weights => "weights",
            Channel::WeightsWake => "weights/wake",
            Channel::EpisodeResults => "episode-results",
            Channel::Heartbeats => "heartbeats",
        }
    }

    /// Full service name for run `run`: `sscnav/<run>/<channel>`.
    pub fn service_name(self, run: &str) -> String {
        format!("sscnav/{run}/{}", self.suffix())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_are_distinct_and_carry_the_run() {
        let names: std::collections::HashSet<String> =
            Channel::ALL.iter().map(|c| c.service_name("r1")).collect();
        assert_eq!(names.len(), Channel::ALL.len());
        assert!(names.iter().all(|n| n.starts_with("sscnav/r1/")));
        assert_ne!(
            Channel::Weights.service_name("a"),
            Channel::Weights.service_name("b")
        );
    }
}
