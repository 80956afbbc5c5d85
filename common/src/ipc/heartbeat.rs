//! Every process → launch: liveness and progress.
//!
//! Service [`Channel::Heartbeats`]: publish-subscribe of a fixed [`Heartbeat`] (112 bytes),
//! one publisher per process, about once a second. A counter that does not apply to a
//! process kind is 0.

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::node::IpcError;
use super::services::{self, Channel};

/// Layout version carried in [`Heartbeat::layout_version`] (also in the type name).
pub const HEARTBEAT_LAYOUT_VERSION: u32 = 1;

/// Which kind of process sent a heartbeat ([`Heartbeat::kind`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ProcessKind {
    /// An `actor run` process.
    Actor = 1,
    /// The learner.
    Learner = 2,
    /// The completion server.
    CompletionServer = 3,
    /// The launcher.
    Launch = 4,
    /// A tool (benchmark, test probe).
    Tool = 5,
    /// A bridge between hosts (`launch bridge`): `transitions` counts the messages it
    /// forwarded, `rate` their rate.
    Bridge = 6,
}

impl ProcessKind {
    /// The kind of a [`Heartbeat::kind`] byte.
    pub fn from_code(code: u8) -> Option<ProcessKind> {
        Some(match code {
            1 => ProcessKind::Actor,
            2 => ProcessKind::Learner,
            3 => ProcessKind::CompletionServer,
            4 => ProcessKind::Launch,
            5 => ProcessKind::Tool,
            6 => ProcessKind::Bridge,
            _ => return None,
        })
    }
}

/// [`Heartbeat::state`]: starting (loading weights, opening services).
pub const STATE_STARTING: u8 = 1;
/// [`Heartbeat::state`]: working.
pub const STATE_RUNNING: u8 = 2;
/// [`Heartbeat::state`]: shutting down (the last heartbeat of a clean exit).
pub const STATE_STOPPING: u8 = 3;

/// One heartbeat (112 bytes).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("sscnav-heartbeat-v1")]
#[repr(C)]
pub struct Heartbeat {
    /// [`HEARTBEAT_LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`ProcessKind`] as a byte.
    pub kind: u8,
    /// [`STATE_STARTING`], [`STATE_RUNNING`] or [`STATE_STOPPING`].
    pub state: u8,
    /// Zero.
    pub reserved: [u8; 2],
    /// Actor id (0 for the other kinds).
    pub id: u32,
    /// Process id.
    pub pid: u32,
    /// Heartbeat counter of this process, from 0.
    pub seq: u64,
    /// Wall clock, milliseconds since the Unix epoch.
    pub unix_ms: u64,
    /// Actor: env steps taken (in total, across restarts).
    pub env_steps: u64,
    /// Actor: episodes finished (in total, across restarts).
    pub episodes: u64,
    /// Actor: successful episodes among them.
    pub successes: u64,
    /// Actor: transitions published by this process; learner: transitions received.
    pub transitions: u64,
    /// Learner: updates done; actor: update counter of the weights it acts with.
    pub updates: u64,
    /// Completion server: requests answered.
    pub requests: u64,
    /// Learner: transitions lost (gaps in an actor's sequence numbers).
    pub lost: u64,
    /// Learner: transitions in the replay buffer.
    pub replay_size: u64,
    /// Learner: mean loss since the previous heartbeat.
    pub loss: f32,
    /// Learner: mean Q(s, a) of the sampled transitions since the previous heartbeat.
    pub mean_q: f32,
    /// Actor: current ε.
    pub epsilon: f32,
    /// Per second since the previous heartbeat: actor env steps, learner updates,
    /// completion-server requests.
    pub rate: f32,
}

/// Port factory of the heartbeat stream.
pub type HeartbeatService = PortFactory<ipc::Service, Heartbeat, ()>;

/// Open (or create) the heartbeat stream of run `run` with the shared limits.
pub fn heartbeats_service(
    node: &Node<ipc::Service>,
    run: &str,
) -> Result<HeartbeatService, IpcError> {
    let s = Channel::Heartbeats.service_name(run);
    let name =
        ServiceName::new(&s).map_err(|e| IpcError::iceoryx(format!("service name {s:?}"), e))?;
    node.service_builder(&name)
        .publish_subscribe::<Heartbeat>()
        .max_publishers(services::HEARTBEATS_MAX_PUBLISHERS)
        .max_subscribers(services::HEARTBEATS_MAX_SUBSCRIBERS)
        .max_nodes(services::MAX_NODES)
        .subscriber_max_buffer_size(services::HEARTBEATS_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(format!("opening {name}"), e))
}

/// Milliseconds since the Unix epoch (0 if the clock is before it): the time stamp of
/// heartbeats and of the processes' JSONL lines.
pub fn unix_ms_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

impl Heartbeat {
    /// A heartbeat of `kind` / `id` from this process, stamped now, counters zero.
    pub fn new(kind: ProcessKind, id: u32, seq: u64, state: u8) -> Heartbeat {
        let unix_ms = unix_ms_now();
        Heartbeat {
            layout_version: HEARTBEAT_LAYOUT_VERSION,
            kind: kind as u8,
            state,
            id,
            pid: std::process::id(),
            seq,
            unix_ms,
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    #[test]
    fn layout_has_the_documented_offsets() {
        assert_eq!(size_of::<Heartbeat>(), 112);
        assert_eq!(offset_of!(Heartbeat, kind), 4);
        assert_eq!(offset_of!(Heartbeat, id), 8);
        assert_eq!(offset_of!(Heartbeat, seq), 16);
        assert_eq!(offset_of!(Heartbeat, env_steps), 32);
        assert_eq!(offset_of!(Heartbeat, replay_size), 88);
        assert_eq!(offset_of!(Heartbeat, loss), 96);
        assert_eq!(offset_of!(Heartbeat, rate), 108);
        for k in [
            ProcessKind::Actor,
            ProcessKind::Learner,
            ProcessKind::CompletionServer,
            ProcessKind::Launch,
            ProcessKind::Tool,
            ProcessKind::Bridge,
        ] {
            assert_eq!(ProcessKind::from_code(k as u8), Some(k));
        }
        assert_eq!(ProcessKind::from_code(0), None);
    }
}
