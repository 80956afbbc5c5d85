//! Actor → learner: transitions (every env step of every actor) and finished episodes'
//! results (actors → learner and launch).
//!
//! # Transitions
//! Service [`Channel::Transitions`]: publish-subscribe of a byte slice with a
//! [`TransitionHeader`] user header. The slice is the compact state `s_t` the action was chosen
//! from ([`crate::dqn::state`]: top-k completion labels, their u8 probabilities, u8 confidence;
//! `(2·k + 1) · cells²` bytes). A message carries `(s_t, a_t, r_t, flags)`; the next state
//! `s_{t+1}` is the state of the same actor's next message (sequence number + 1, same episode),
//! so each state crosses the wire and sits in the replay buffer once. After publishing, an
//! actor notifies [`Channel::TransitionsWake`].
//!
//! # Episode results
//! Service [`Channel::EpisodeResults`]: publish-subscribe of a fixed [`EpisodeResultMsg`].
//!
//! Byte offsets of every field are in `docs/ipc-learner.md`; the tests below pin them.

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::node::IpcError;
use super::services::{self, Channel};

/// Layout version carried in [`TransitionHeader::layout_version`] (also in the type name).
pub const TRANSITION_LAYOUT_VERSION: u32 = 1;
/// Layout version carried in [`EpisodeResultMsg::layout_version`].
pub const EPISODE_RESULT_LAYOUT_VERSION: u32 = 1;

/// [`TransitionHeader::flags`]: this action ended the episode (the next message of the actor
/// starts another episode).
pub const FLAG_DONE: u8 = 1;
/// [`TransitionHeader::flags`]: no bootstrap from a next state (stop, or the step limit: a
/// time-out is treated as terminal).
pub const FLAG_TERMINAL: u8 = 2;
/// [`TransitionHeader::flags`]: the episode ended at the step limit.
pub const FLAG_TRUNCATED: u8 = 4;
/// [`TransitionHeader::flags`]: the action was the ε-branch's random choice.
pub const FLAG_RANDOM_ACTION: u8 = 8;

/// [`TransitionHeader::weights_updates`] / [`EpisodeResultMsg::weights_updates`] when the
/// actor had no broadcast weights yet (actions uniformly random).
pub const NO_WEIGHTS: u64 = u64::MAX;

/// User header of one transition message (72 bytes). The payload is the compact state.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("sscnav-transition-v1")]
#[repr(C)]
pub struct TransitionHeader {
    /// [`TRANSITION_LAYOUT_VERSION`].
    pub layout_version: u32,
    /// Actor id (`--actor-id`).
    pub actor_id: u32,
    /// Message counter of this actor process, from 0 (a gap = lost messages; a restart
    /// starts again at 0).
    pub seq: u64,
    /// The actor's episode counter (continues across restarts).
    pub episode: u64,
    /// House seed of the episode.
    pub house_seed: u64,
    /// Update counter of the weights that chose the action ([`NO_WEIGHTS`] if none).
    pub weights_updates: u64,
    /// Index `t` of the state in its episode (0 = the first observation).
    pub step: u32,
    /// The action: a pixel `row · cells + col` of the spatial action map, or the sparse
    /// action 0..8 (/SA).
    pub action: u32,
    /// Reward `r_t` (the stop step's reward is folded into the transition that led to it).
    pub reward: f32,
    /// ε the action was chosen with.
    pub epsilon: f32,
    /// Map cells per side.
    pub cells: u16,
    /// Target category's map channel (0..40).
    pub goal: u8,
    /// `k` of the compact state.
    pub top_k: u8,
    /// [`FLAG_DONE`] | [`FLAG_TERMINAL`] | [`FLAG_TRUNCATED`] | [`FLAG_RANDOM_ACTION`].
    pub flags: u8,
    /// Variant code ([`super::variant_code`]).
    pub variant: u8,
    /// Zero.
    pub reserved: [u8; 2],
    /// Payload bytes (`(2·top_k + 1) · cells²`).
    pub payload_len: u32,
    /// Env steps the action spanned: 1 for the paper's one-step actions, `k` for a waypoint
    /// decision that walked `k` steps (its reward is then the discounted sum of theirs and the
    /// target bootstraps with `γ^k`, a semi-MDP). 0 is read as 1 (senders that predate it).
    pub env_steps: u32,
}

/// Result of one finished training episode (80 bytes).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("sscnav-episode-result-v1")]
#[repr(C)]
pub struct EpisodeResultMsg {
    /// [`EPISODE_RESULT_LAYOUT_VERSION`].
    pub layout_version: u32,
    /// Actor id.
    pub actor_id: u32,
    /// The actor's episode counter.
    pub episode: u64,
    /// House seed.
    pub house_seed: u64,
    /// The actor's env steps in total after this episode.
    pub env_steps: u64,
    /// Update counter of the weights in use at the end ([`NO_WEIGHTS`] if none).
    pub weights_updates: u64,
    /// Actions taken.
    pub steps: u32,
    /// Steps with a collision.
    pub collisions: u32,
    /// SPL.
    pub spl: f32,
    /// Path walked, metres.
    pub path_length: f32,
    /// Shortest path at the start, metres.
    pub geodesic_distance: f32,
    /// Geodesic distance to the goal at the end, metres.
    pub final_distance: f32,
    /// Sum of the episode's rewards.
    pub episode_return: f32,
    /// ε at the end.
    pub epsilon: f32,
    /// Target category's map channel.
    pub category: u8,
    /// 1 on success.
    pub success: u8,
    /// 0 stop checker, 1 the agent's own stop, 2 step limit.
    pub stop_reason: u8,
    /// Variant code ([`super::variant_code`]).
    pub variant: u8,
    /// Zero.
    pub reserved: u32,
}

/// Port factory of the transition stream.
pub type TransitionService = PortFactory<ipc::Service, [u8], TransitionHeader>;
/// Port factory of the episode-result stream.
pub type EpisodeResultService = PortFactory<ipc::Service, EpisodeResultMsg, ()>;
/// Port factory of a wake event.
pub type WakeService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

fn service_name(ch: Channel, run: &str) -> Result<ServiceName, IpcError> {
    let s = ch.service_name(run);
    ServiceName::new(&s).map_err(|e| IpcError::iceoryx(format!("service name {s:?}"), e))
}

/// Open (or create) the transition stream of run `run` with the shared limits.
pub fn transitions_service(
    node: &Node<ipc::Service>,
    run: &str,
) -> Result<TransitionService, IpcError> {
    let name = service_name(Channel::Transitions, run)?;
    node.service_builder(&name)
        .publish_subscribe::<[u8]>()
        .user_header::<TransitionHeader>()
        .max_publishers(services::MAX_ACTOR_PUBLISHERS)
        .max_subscribers(services::TRANSITIONS_MAX_SUBSCRIBERS)
        .max_nodes(services::MAX_NODES)
        .subscriber_max_buffer_size(services::TRANSITIONS_BUFFER)
        .subscriber_max_borrowed_samples(services::TRANSITIONS_MAX_BORROWED)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(format!("opening {name}"), e))
}

/// Open (or create) the episode-result stream of run `run`.
pub fn episode_results_service(
    node: &Node<ipc::Service>,
    run: &str,
) -> Result<EpisodeResultService, IpcError> {
    let name = service_name(Channel::EpisodeResults, run)?;
    node.service_builder(&name)
        .publish_subscribe::<EpisodeResultMsg>()
        .max_publishers(services::MAX_ACTOR_PUBLISHERS)
        .max_subscribers(services::EPISODE_RESULTS_MAX_SUBSCRIBERS)
        .max_nodes(services::MAX_NODES)
        .subscriber_max_buffer_size(services::EPISODE_RESULTS_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(format!("opening {name}"), e))
}

/// Open (or create) a wake event (`Channel::TransitionsWake`).
pub fn wake_service(
    node: &Node<ipc::Service>,
    run: &str,
    channel: Channel,
) -> Result<WakeService, IpcError> {
    let name = service_name(channel, run)?;
    node.service_builder(&name)
        .event()
        .max_notifiers(services::WAKE_MAX_NOTIFIERS)
        .max_listeners(services::WAKE_MAX_LISTENERS)
        .max_nodes(services::MAX_NODES)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(format!("opening {name}"), e))
}

impl TransitionHeader {
    /// Check the header against what this build reads and the payload's length, naming the
    /// service and the field in the error.
    pub fn check(&self, payload_len: usize, service: &str) -> Result<(), IpcError> {
        let bad = |detail: String| {
            Err(IpcError::BadMessage {
                service: service.to_string(),
                detail,
            })
        };
        if self.layout_version != TRANSITION_LAYOUT_VERSION {
            return bad(format!(
                "transition layout_version {} (expected {TRANSITION_LAYOUT_VERSION})",
                self.layout_version
            ));
        }
        let want = crate::dqn::state::state_len(usize::from(self.cells), usize::from(self.top_k));
        if payload_len != want || self.payload_len as usize != payload_len {
            return bad(format!(
                "transition payload of {payload_len} bytes (header says {}; {}×{} cells with top-{} need {want})",
                self.payload_len, self.cells, self.cells, self.top_k
            ));
        }
        if usize::from(self.goal) >= crate::labels::NUM_CHANNELS {
            return bad(format!(
                "transition goal channel {} (expected 0..41)",
                self.goal
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::port::update_connections::UpdateConnections;
    use std::mem::{offset_of, size_of};

    #[test]
    fn layouts_have_the_documented_offsets() {
        assert_eq!(size_of::<TransitionHeader>(), 72);
        assert_eq!(offset_of!(TransitionHeader, seq), 8);
        assert_eq!(offset_of!(TransitionHeader, weights_updates), 32);
        assert_eq!(offset_of!(TransitionHeader, step), 40);
        assert_eq!(offset_of!(TransitionHeader, reward), 48);
        assert_eq!(offset_of!(TransitionHeader, cells), 56);
        assert_eq!(offset_of!(TransitionHeader, goal), 58);
        assert_eq!(offset_of!(TransitionHeader, flags), 60);
        assert_eq!(offset_of!(TransitionHeader, payload_len), 64);
        assert_eq!(offset_of!(TransitionHeader, env_steps), 68);
        assert_eq!(size_of::<EpisodeResultMsg>(), 80);
        assert_eq!(offset_of!(EpisodeResultMsg, steps), 40);
        assert_eq!(offset_of!(EpisodeResultMsg, episode_return), 64);
        assert_eq!(offset_of!(EpisodeResultMsg, category), 72);
        assert_eq!(offset_of!(EpisodeResultMsg, stop_reason), 74);
    }

    #[test]
    fn a_header_of_another_version_or_size_is_refused() {
        let cells = 32u16;
        let len = crate::dqn::state::state_len(32, crate::dqn::state::TOP_K);
        let h = TransitionHeader {
            layout_version: TRANSITION_LAYOUT_VERSION,
            cells,
            top_k: crate::dqn::state::TOP_K as u8,
            payload_len: len as u32,
            goal: 3,
            ..Default::default()
        };
        h.check(len, "t").unwrap();
        let err = TransitionHeader {
            layout_version: 2,
            ..h
        }
        .check(len, "t")
        .unwrap_err()
        .to_string();
        assert!(err.contains("layout_version 2"), "{err}");
        let err = h.check(len - 1, "t").unwrap_err().to_string();
        assert!(err.contains("payload"), "{err}");
        let err = TransitionHeader { goal: 41, ..h }
            .check(len, "t")
            .unwrap_err()
            .to_string();
        assert!(err.contains("goal"), "{err}");
    }

    #[test]
    fn a_transition_and_an_episode_result_cross_between_two_nodes() {
        let prefix = crate::ipc::RunPrefix::unique("a2l");
        {
            let actor = crate::ipc::create_node(&prefix, "actor").unwrap();
            let learner = crate::ipc::create_node(&prefix, "learner").unwrap();
            let len = crate::dqn::state::state_len(32, crate::dqn::state::TOP_K);
            let svc_a = transitions_service(&actor, "r").unwrap();
            let svc_l = transitions_service(&learner, "r").unwrap();
            let publisher = svc_a
                .publisher_builder()
                .initial_max_slice_len(len)
                .create()
                .unwrap();
            let sub = svc_l.subscriber_builder().create().unwrap();
            sub.update_connections().unwrap();
            publisher.update_connections().unwrap();
            let payload: Vec<u8> = (0..len).map(|i| (i % 41) as u8).collect();
            let mut sample = publisher.loan_slice_uninit(len).unwrap();
            *sample.user_header_mut() = TransitionHeader {
                layout_version: TRANSITION_LAYOUT_VERSION,
                actor_id: 3,
                seq: 5,
                cells: 32,
                top_k: crate::dqn::state::TOP_K as u8,
                payload_len: len as u32,
                reward: -0.26,
                flags: FLAG_DONE | FLAG_TERMINAL,
                ..Default::default()
            };
            sample.write_from_slice(&payload).send().unwrap();
            let got = sub.receive().unwrap().unwrap();
            assert_eq!(got.payload(), payload.as_slice());
            assert_eq!(got.user_header().seq, 5);
            assert_eq!(got.user_header().reward, -0.26);
            got.user_header().check(got.payload().len(), "r").unwrap();
            drop(got);

            let results_a = episode_results_service(&actor, "r").unwrap();
            let rp = results_a.publisher_builder().create().unwrap();
            let rs = episode_results_service(&learner, "r")
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap();
            rs.update_connections().unwrap();
            rp.update_connections().unwrap();
            let msg = EpisodeResultMsg {
                layout_version: EPISODE_RESULT_LAYOUT_VERSION,
                episode: 9,
                success: 1,
                spl: 0.5,
                ..Default::default()
            };
            rp.send_copy(msg).unwrap();
            assert_eq!(*rs.receive().unwrap().unwrap().payload(), msg);
        }
        crate::ipc::remove_run_files(&prefix).unwrap();
    }
}
