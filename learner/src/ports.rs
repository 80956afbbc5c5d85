//! The learner's iceoryx2 ports: transitions in (with their wake event), weights and
//! heartbeats out. Limits come from `common::ipc::services`.

use iceoryx2::port::listener::Listener;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use sscnav_common::dqn::qnet::QConfig;
use sscnav_common::ipc::actor_to_learner::{TransitionHeader, transitions_service, wake_service};
use sscnav_common::ipc::heartbeat::{Heartbeat, heartbeats_service};
use sscnav_common::ipc::learner_to_actor::{
    WEIGHTS_LAYOUT_VERSION, WeightsHeader, weights_service,
};
use sscnav_common::ipc::services::Channel;
use sscnav_common::ipc::{IpcError, RunPrefix, create_node, preset_code, variant_code};

/// The learner's node and ports.
#[derive(Debug)]
pub struct LearnerPorts {
    /// The node (termination requests arrive through it).
    pub node: Node<ipc::Service>,
    /// Transitions from every actor.
    pub transitions: Subscriber<ipc::Service, [u8], TransitionHeader>,
    /// Actors' wake-ups after they publish.
    pub wake: Listener<ipc::Service>,
    /// The weights broadcast.
    pub weights: Publisher<ipc::Service, [u8], WeightsHeader>,
    /// Heartbeats to launch.
    pub heartbeats: Publisher<ipc::Service, Heartbeat, ()>,
    /// Service name of the transitions (for error messages).
    pub transitions_name: String,
}

impl LearnerPorts {
    /// Open every service of run `run` in `prefix`; `blob_len` sizes the weights publisher.
    pub fn open(prefix: &RunPrefix, run: &str, blob_len: usize) -> Result<LearnerPorts, IpcError> {
        let node = create_node(prefix, "learner")?;
        let tsvc = transitions_service(&node, run)?;
        let transitions = tsvc
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("creating the transitions subscriber", e))?;
        transitions
            .update_connections()
            .map_err(|e| IpcError::iceoryx("connecting the transitions subscriber", e))?;
        let wake = wake_service(&node, run, Channel::TransitionsWake)?
            .listener_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("creating the transitions wake listener", e))?;
        let weights = weights_service(&node, run)?
            .publisher_builder()
            .initial_max_slice_len(blob_len + 4096)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| IpcError::iceoryx("creating the weights publisher", e))?;
        let heartbeats = heartbeats_service(&node, run)?
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("creating the heartbeat publisher", e))?;
        Ok(LearnerPorts {
            node,
            transitions,
            wake,
            weights,
            heartbeats,
            transitions_name: Channel::Transitions.service_name(run),
        })
    }

    /// Publish a weights blob of configuration `cfg`.
    pub fn publish_weights(
        &self,
        cfg: &QConfig,
        blob: &[u8],
        updates: u64,
        transitions: u64,
    ) -> Result<(), IpcError> {
        let mut sample = self
            .weights
            .loan_slice_uninit(blob.len())
            .map_err(|e| IpcError::iceoryx("loaning a weights sample", e))?;
        *sample.user_header_mut() = WeightsHeader {
            layout_version: WEIGHTS_LAYOUT_VERSION,
            preset: preset_code(cfg.preset),
            variant: variant_code(cfg.variant),
            cells: cfg.cells as u16,
            updates,
            transitions,
            blob_len: blob.len() as u64,
        };
        sample
            .write_from_slice(blob)
            .send()
            .map_err(|e| IpcError::iceoryx("sending weights", e))?;
        // Late joiners get the history sample only after the publisher looks for them.
        self.weights
            .update_connections()
            .map_err(|e| IpcError::iceoryx("updating weights connections", e))?;
        Ok(())
    }

    /// Send one heartbeat.
    pub fn heartbeat(&self, hb: Heartbeat) -> Result<(), IpcError> {
        self.heartbeats
            .send_copy(hb)
            .map(|_| ())
            .map_err(|e| IpcError::iceoryx("sending a heartbeat", e))
    }
}
