//! Launch's own view of the run's shared memory: one iceoryx2 node in the run's prefix, used
//! to see whether a child's service exists yet (readiness) and to clean up after crashed
//! children (a SIGKILLed process leaves its node and ports behind until someone removes
//! them; with back-pressure a dead subscriber can even block a publisher).
//!
//! It also subscribes to the run's heartbeats ([`crate::heartbeats`]).
//!
//! Launch never waits on this node, so iceoryx2 does not take over its SIGINT / SIGTERM
//! (see [`crate::signals`]).

use iceoryx2::node::NodeView;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use sscnav_common::ipc::heartbeat::{Heartbeat, HeartbeatService, heartbeats_service};
use sscnav_common::ipc::services::Channel;
use sscnav_common::ipc::{RunPrefix, create_node};

use crate::heartbeats::HeartbeatBook;

/// Launch's node in the run's prefix.
#[derive(Debug)]
pub struct IpcWatch {
    // Field order is drop order: ports before the service before the node.
    heartbeats: Subscriber<ipc::Service, Heartbeat, ()>,
    _heartbeat_service: HeartbeatService,
    node: Node<ipc::Service>,
    config: Config,
    run: String,
}

impl IpcWatch {
    /// Create launch's node `launch` in `prefix` for run `run` (the run file's `run.name`),
    /// cleaning up any dead nodes a previous, crashed run left in the prefix.
    pub fn new(prefix: &RunPrefix, run: &str) -> anyhow::Result<IpcWatch> {
        let config = prefix.config()?;
        let node = create_node(prefix, "launch")?;
        // Before opening anything: a crashed earlier run's dead nodes may still hold ports.
        let _ = node.try_cleanup_dead_nodes();
        let service = heartbeats_service(&node, run)?;
        let heartbeats = service
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("subscribing to the heartbeats of run {run}: {e:?}"))?;
        let w = IpcWatch {
            heartbeats,
            _heartbeat_service: service,
            node,
            config,
            run: run.to_string(),
        };
        let (cleaned, failed) = w.cleanup_dead_nodes();
        if cleaned + failed > 0 {
            tracing::info!(
                "removed {cleaned} dead nodes of an earlier run in prefix {prefix} ({failed} failed)"
            );
        }
        Ok(w)
    }

    /// Whether the run's `channel` exists with `pattern` (false on listing errors).
    pub fn exists(&self, channel: Channel, pattern: MessagingPattern) -> bool {
        let Ok(name) = ServiceName::new(&channel.service_name(&self.run)) else {
            return false;
        };
        matches!(
            <ipc::Service as Service>::does_exist(&name, &self.config, pattern),
            Ok(true)
        )
    }

    /// Whether the completion server's request-response service is up.
    pub fn completion_ready(&self) -> bool {
        self.exists(Channel::Completion, MessagingPattern::RequestResponse)
    }

    /// Remove the resources of dead nodes of the prefix: `(cleaned, failed)`.
    pub fn cleanup_dead_nodes(&self) -> (u64, u64) {
        let s = self.node.try_cleanup_dead_nodes();
        (s.cleanups, s.failed_cleanups)
    }

    /// Names of the prefix's nodes that are alive (for diagnostics).
    pub fn alive_nodes(&self) -> Vec<String> {
        let mut out = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Alive(view) = &state
                && let Some(details) = view.details()
            {
                out.push(details.name().to_string());
            }
            CallbackProgression::Continue
        });
        out
    }

    /// Take every heartbeat that arrived into `book`; returns how many.
    pub fn receive_heartbeats(&self, book: &mut HeartbeatBook) -> usize {
        let mut n = 0;
        while let Ok(Some(sample)) = self.heartbeats.receive() {
            book.record(*sample.payload());
            n += 1;
        }
        n
    }
}
