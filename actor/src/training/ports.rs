//! An actor's iceoryx2 ports: transitions and episode results out (with the learner's wake
//! event), the weights broadcast in, heartbeats out. Limits come from
//! `common::ipc::services`.

use std::path::Path;

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use sscnav_common::dqn::qnet::{QConfig, QNet};
use sscnav_common::dqn::state::{TOP_K, state_len};
use sscnav_common::ipc::actor_to_learner::{
    EpisodeResultMsg, TRANSITION_LAYOUT_VERSION, TransitionHeader, episode_results_service,
    transitions_service, wake_service,
};
use sscnav_common::ipc::heartbeat::{Heartbeat, heartbeats_service};
use sscnav_common::ipc::learner_to_actor::{WeightsHeader, weights_service};
use sscnav_common::ipc::services::Channel;
use sscnav_common::ipc::{IpcError, RunPrefix, create_node, variant_code};

use crate::agents::dqn::{Decision, WeightsSource};

/// The weights-broadcast subscriber of an actor.
pub type WeightsSubscriber = Subscriber<ipc::Service, [u8], WeightsHeader>;

/// The actor's node and publishers (the weights subscriber goes into the agent).
#[derive(Debug)]
pub struct ActorPorts {
    /// The node (termination requests arrive through it).
    pub node: Node<ipc::Service>,
    transitions: Publisher<ipc::Service, [u8], TransitionHeader>,
    wake: Notifier<ipc::Service>,
    results: Publisher<ipc::Service, EpisodeResultMsg, ()>,
    heartbeats: Publisher<ipc::Service, Heartbeat, ()>,
    actor_id: u32,
    cells: usize,
    seq: u64,
}

/// Fields of a transition that are not in the decision.
#[derive(Debug, Clone, Copy)]
pub struct TransitionMeta {
    /// The actor's episode counter.
    pub episode: u64,
    /// House seed.
    pub house_seed: u64,
    /// Reward.
    pub reward: f32,
    /// `FLAG_*` bits.
    pub flags: u8,
    /// Env steps the decision spanned (1 for one-step actions).
    pub env_steps: u32,
    /// Variant of the run.
    pub variant: sscnav_common::runfile::Variant,
}

impl ActorPorts {
    /// Open the services of run `run` for actor `actor_id`; also returns the weights
    /// subscriber for [`IpcWeights`].
    pub fn open(
        prefix: &RunPrefix,
        run: &str,
        actor_id: u32,
        cells: usize,
    ) -> Result<(ActorPorts, WeightsSubscriber), IpcError> {
        let node = create_node(prefix, &format!("actor-{actor_id}"))?;
        let transitions = transitions_service(&node, run)?
            .publisher_builder()
            .initial_max_slice_len(state_len(cells, TOP_K))
            .create()
            .map_err(|e| IpcError::iceoryx("creating the transitions publisher", e))?;
        let wake = wake_service(&node, run, Channel::TransitionsWake)?
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("creating the transitions wake notifier", e))?;
        let results = episode_results_service(&node, run)?
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("creating the episode-result publisher", e))?;
        let heartbeats = heartbeats_service(&node, run)?
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("creating the heartbeat publisher", e))?;
        let weights = weights_service(&node, run)?
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("creating the weights subscriber", e))?;
        weights
            .update_connections()
            .map_err(|e| IpcError::iceoryx("connecting the weights subscriber", e))?;
        Ok((
            ActorPorts {
                node,
                transitions,
                wake,
                results,
                heartbeats,
                actor_id,
                cells,
                seq: 0,
            },
            weights,
        ))
    }

    /// Transitions published by this process.
    pub fn published(&self) -> u64 {
        self.seq
    }

    /// Publish one decision as a transition and wake the learner.
    pub fn publish(&mut self, d: &Decision, m: &TransitionMeta) -> Result<(), IpcError> {
        let bytes = d.state.bytes();
        let mut sample = self
            .transitions
            .loan_slice_uninit(bytes.len())
            .map_err(|e| IpcError::iceoryx("loaning a transition", e))?;
        *sample.user_header_mut() = TransitionHeader {
            layout_version: TRANSITION_LAYOUT_VERSION,
            actor_id: self.actor_id,
            seq: self.seq,
            episode: m.episode,
            house_seed: m.house_seed,
            weights_updates: d.weights_updates,
            step: d.step,
            action: d.action,
            reward: m.reward,
            epsilon: d.epsilon,
            cells: self.cells as u16,
            goal: d.state.goal(),
            top_k: TOP_K as u8,
            flags: m.flags,
            variant: variant_code(m.variant),
            reserved: [0; 2],
            payload_len: bytes.len() as u32,
            env_steps: m.env_steps,
        };
        sample
            .write_from_slice(bytes)
            .send()
            .map_err(|e| IpcError::iceoryx("sending a transition", e))?;
        self.seq += 1;
        self.wake
            .notify()
            .map_err(|e| IpcError::iceoryx("waking the learner", e))?;
        Ok(())
    }

    /// Publish a finished episode's result.
    pub fn publish_result(&self, r: EpisodeResultMsg) -> Result<(), IpcError> {
        self.results
            .send_copy(r)
            .map(|_| ())
            .map_err(|e| IpcError::iceoryx("sending an episode result", e))
    }

    /// Send a heartbeat and look for new subscribers (a restarted learner or launch).
    pub fn heartbeat(&self, hb: Heartbeat) -> Result<(), IpcError> {
        self.heartbeats
            .send_copy(hb)
            .map_err(|e| IpcError::iceoryx("sending a heartbeat", e))?;
        for r in [
            self.transitions.update_connections(),
            self.results.update_connections(),
            self.heartbeats.update_connections(),
        ] {
            r.map_err(|e| IpcError::iceoryx("updating connections", e))?;
        }
        Ok(())
    }
}

/// The weights broadcast as a [`WeightsSource`]: takes the newest message, checks its
/// header and blob against the actor's configuration, loads it.
#[derive(Debug)]
pub struct IpcWeights {
    sub: WeightsSubscriber,
    cfg: QConfig,
    service: String,
    current: Option<u64>,
}

impl IpcWeights {
    /// Wrap the weights subscriber of run `run`.
    pub fn new(
        sub: Subscriber<ipc::Service, [u8], WeightsHeader>,
        cfg: QConfig,
        run: &str,
    ) -> Self {
        IpcWeights {
            sub,
            cfg,
            service: Channel::Weights.service_name(run),
            current: None,
        }
    }
}

impl WeightsSource for IpcWeights {
    fn poll(&mut self, q: &QNet) -> anyhow::Result<Option<(u64, u64)>> {
        // Copy out (a subscriber may borrow one weights sample at a time); keep the newest.
        let mut latest: Option<(WeightsHeader, Vec<u8>)> = None;
        while let Some(sample) = self
            .sub
            .receive()
            .map_err(|e| IpcError::iceoryx(format!("receiving on {}", self.service), e))?
        {
            let h = *sample.user_header();
            if self.current != Some(h.updates) {
                latest = Some((h, sample.payload().to_vec()));
            }
        }
        let Some((h, blob)) = latest else {
            return Ok(None);
        };
        h.check(
            self.cfg.preset,
            self.cfg.variant,
            self.cfg.cells,
            blob.len(),
            &self.service,
        )?;
        q.load_blob(&blob, Path::new(&self.service))?;
        self.current = Some(h.updates);
        Ok(Some((h.updates, h.transitions)))
    }
}
