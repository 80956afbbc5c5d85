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
/// Publishers of the transition and episode-result streams: every actor, plus one restarted
/// copy each while the dead one is cleaned up.
pub const MAX_ACTOR_PUBLISHERS: usize = 2 * MAX_ACTORS;

/// Subscribers of the transition stream (the learner, a restarted learner, a tool).
pub const TRANSITIONS_MAX_SUBSCRIBERS: usize = 3;

/// Transitions buffered per actor → learner connection before the oldest is overwritten
/// (safe overflow: an actor never blocks on a slow or dead learner; the learner counts a
/// gap in an actor's sequence numbers as lost transitions).
pub const TRANSITIONS_BUFFER: usize = 256;

/// Samples the learner may hold at once from the transition stream (it copies each into the
/// replay buffer and releases it at once).
pub const TRANSITIONS_MAX_BORROWED: usize = 2;

/// Publishers of the weights broadcast (the learner and a restarted copy).
pub const WEIGHTS_MAX_PUBLISHERS: usize = 2;

/// Subscribers of the weights broadcast: every actor (and its restarted copy), evaluators, tools.
pub const WEIGHTS_MAX_SUBSCRIBERS: usize = 2 * MAX_ACTORS + 4;

/// Weights messages buffered per subscriber (the newest overwrites the older: an actor only
/// ever wants the latest).
pub const WEIGHTS_BUFFER: usize = 2;

/// Weights messages a late joiner receives on connecting (the latest).
pub const WEIGHTS_HISTORY: usize = 1;

/// Subscribers of the episode-result stream (launch, the learner, a tool, restarts).
pub const EPISODE_RESULTS_MAX_SUBSCRIBERS: usize = 4;

/// Episode results buffered per actor connection.
pub const EPISODE_RESULTS_BUFFER: usize = 64;

/// Publishers of heartbeats: every node of a run.
pub const HEARTBEATS_MAX_PUBLISHERS: usize = MAX_NODES;

/// Subscribers of heartbeats (launch, a restarted launch, tools).
pub const HEARTBEATS_MAX_SUBSCRIBERS: usize = 4;

/// Heartbeats buffered per process connection (the newest overwrites the oldest).
pub const HEARTBEATS_BUFFER: usize = 8;

/// Notifiers of a wake event opened by actors (every actor and its restarted copy, tools).
pub const WAKE_MAX_NOTIFIERS: usize = 2 * MAX_ACTORS + 4;

/// Listeners of a wake event (the process being woken and a restarted copy, a tool).
pub const WAKE_MAX_LISTENERS: usize = 3;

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
    /// Publish-subscribe: finished episodes' results, actors → observers (no process of the
    /// run needs them: launch reads the actors' `episodes.jsonl`; tools and foreign clients
    /// such as `docs/clients/python_client.py` subscribe).
    EpisodeResults,
    /// Publish-subscribe: liveness and progress, every process → launch.
    Heartbeats,
}

impl Channel {
    /// Every channel, for listings and clean-up.
    pub const ALL: [Channel; 8] = [
        Channel::Completion,
        Channel::CompletionServerWake,
        Channel::CompletionClientWake,
        Channel::Transitions,
        Channel::TransitionsWake,
        Channel::Weights,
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
