//! The head host's bridge: a Zenoh router on the run's endpoint. What the actor hosts send
//! (transitions, episode results, actors' heartbeats) is published into this host's
//! iceoryx2 services as if a local actor had sent it; the learner's weights and heartbeats
//! go out to every actor host, and the latest weights answer a late joiner's query.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use sscnav_common::ipc::actor_to_learner::{
    EpisodeResultMsg, TransitionHeader, episode_results_service, transitions_service, wake_service,
};
use sscnav_common::ipc::heartbeat::{
    Heartbeat, ProcessKind, STATE_RUNNING, STATE_STOPPING, heartbeats_service,
};
use sscnav_common::ipc::learner_to_actor::{WeightsHeader, weights_service};
use sscnav_common::ipc::services::Channel;
use sscnav_common::ipc::wire;
use sscnav_common::ipc::{IpcError, create_node};
use zenoh::Wait;

use zenoh::qos::CongestionControl;

use super::{
    Beat, BridgeConfig, Counts, DRAIN_AT_MOST, forward_fixed, head_config, key, refuse,
    should_stop, zenoh_publisher, zenoh_subscriber,
};

/// Run the head's bridge until asked to stop.
pub fn run_head(cfg: &BridgeConfig) -> anyhow::Result<()> {
    let zcfg = head_config(cfg)?;
    let session = zenoh::open(zcfg)
        .wait()
        .map_err(|e| anyhow::anyhow!("bridge: listening on {}: {e}", cfg.endpoint))?;
    tracing::info!(
        "bridge (head) listening on {} for run {} (prefix {})",
        cfg.endpoint,
        cfg.run,
        cfg.prefix
    );
    let run = cfg.run.as_str();
    let node = create_node(&cfg.prefix, "bridge-head")?;
    let transitions = transitions_service(&node, run)?
        .publisher_builder()
        .initial_max_slice_len(1 << 12)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
        .map_err(|e| IpcError::iceoryx("creating the bridge's transitions publisher", e))?;
    let wake = wake_service(&node, run, Channel::TransitionsWake)?
        .notifier_builder()
        .create()
        .map_err(|e| IpcError::iceoryx("creating the bridge's wake notifier", e))?;
    let results = episode_results_service(&node, run)?
        .publisher_builder()
        .create()
        .map_err(|e| IpcError::iceoryx("creating the bridge's episode-result publisher", e))?;
    let hb_service = heartbeats_service(&node, run)?;
    let hb_out = hb_service
        .publisher_builder()
        .create()
        .map_err(|e| IpcError::iceoryx("creating the bridge's heartbeat publisher", e))?;
    let hb_in = hb_service
        .subscriber_builder()
        .create()
        .map_err(|e| IpcError::iceoryx("creating the bridge's heartbeat subscriber", e))?;
    let weights = weights_service(&node, run)?
        .subscriber_builder()
        .create()
        .map_err(|e| IpcError::iceoryx("creating the bridge's weights subscriber", e))?;

    let zerr = |what: &str, e: zenoh::Error| anyhow::anyhow!("bridge: {what}: {e}");
    let z_transitions = zenoh_subscriber(&session, key(run, Channel::Transitions, None))?;
    let z_results = zenoh_subscriber(&session, key(run, Channel::EpisodeResults, None))?;
    let z_heartbeats = zenoh_subscriber(&session, key(run, Channel::Heartbeats, Some("to-head")))?;
    let z_weights = zenoh_publisher(
        &session,
        key(run, Channel::Weights, None),
        CongestionControl::Block,
    )?;
    let z_learner = zenoh_publisher(
        &session,
        key(run, Channel::Heartbeats, Some("to-actors")),
        CongestionControl::Drop,
    )?;
    let latest: Arc<Mutex<Option<Vec<u8>>>> = Arc::new(Mutex::new(None));
    let latest_key = key(run, Channel::Weights, Some("latest"));
    let _queryable = {
        let latest = Arc::clone(&latest);
        let reply_key = latest_key.clone();
        session
            .declare_queryable(latest_key.clone())
            .callback(move |q| {
                let blob = latest.lock().ok().and_then(|l| l.clone());
                if let Some(b) = blob
                    && let Err(e) = q.reply(reply_key.clone(), b).wait()
                {
                    tracing::warn!("answering a weights query: {e}");
                }
            })
            .wait()
            .map_err(|e| zerr(&format!("declaring {latest_key}"), e))?
    };

    let mut c = Counts::default();
    let mut beat = Beat::new(cfg.id);
    let t_name = Channel::Transitions.service_name(run);
    while !should_stop(&node) {
        // Transitions: wait a little for the first, then take what is queued.
        let mut got = 0usize;
        let mut next = z_transitions
            .recv_timeout(Duration::from_millis(5))
            .map_err(|e| zerr("the transitions subscription closed", e))?;
        while let Some(s) = next {
            let bytes = s.payload().to_bytes();
            match wire::decode::<TransitionHeader>(&bytes)
                .map_err(anyhow::Error::from)
                .and_then(|(h, p)| {
                    h.check(p.len(), &t_name)
                        .map(|()| (h, p))
                        .map_err(Into::into)
                }) {
                Ok((h, p)) => {
                    let mut sample = transitions
                        .loan_slice_uninit(p.len())
                        .map_err(|e| IpcError::iceoryx("loaning a transition", e))?;
                    *sample.user_header_mut() = h;
                    sample
                        .write_from_slice(p)
                        .send()
                        .map_err(|e| IpcError::iceoryx("sending a transition", e))?;
                    c.transitions += 1;
                    got += 1;
                }
                Err(e) => refuse(&mut c, &e),
            }
            if got >= DRAIN_AT_MOST {
                break;
            }
            next = z_transitions
                .try_recv()
                .map_err(|e| zerr("the transitions subscription closed", e))?;
        }
        if got > 0 {
            wake.notify()
                .map_err(|e| IpcError::iceoryx("waking the learner", e))?;
        }
        forward_fixed::<EpisodeResultMsg>(&z_results, &results, &mut c)?;
        forward_fixed::<Heartbeat>(&z_heartbeats, &hb_out, &mut c)?;
        while let Some(s) = hb_in
            .receive()
            .map_err(|e| IpcError::iceoryx("receiving heartbeats", e))?
        {
            if s.kind == ProcessKind::Learner as u8 {
                z_learner
                    .put(wire::encode(&*s, &[]))
                    .wait()
                    .map_err(|e| zerr("forwarding a learner heartbeat", e))?;
                c.other += 1;
            }
        }
        // Only the newest weights matter: forward the last of what waits.
        let mut newest: Option<Vec<u8>> = None;
        while let Some(s) = weights
            .receive()
            .map_err(|e| IpcError::iceoryx("receiving weights", e))?
        {
            let h: WeightsHeader = *s.user_header();
            newest = Some(wire::encode(&h, s.payload()));
        }
        if let Some(bytes) = newest {
            if let Ok(mut l) = latest.lock() {
                *l = Some(bytes.clone());
            }
            z_weights
                .put(bytes)
                .wait()
                .map_err(|e| zerr("forwarding weights", e))?;
            c.other += 1;
        }
        if beat.due() {
            hb_out
                .send_copy(beat.next(&c, STATE_RUNNING))
                .map_err(|e| IpcError::iceoryx("sending a heartbeat", e))?;
            // Find restarted learners, launches and the like.
            let _ = transitions.update_connections();
            let _ = results.update_connections();
            let _ = hb_out.update_connections();
            let _ = hb_in.update_connections();
            let _ = weights.update_connections();
        }
    }
    let _ = hb_out.send_copy(beat.next(&c, STATE_STOPPING));
    tracing::info!(
        "bridge (head) stopping: {} transitions and {} other messages forwarded, {} refused",
        c.transitions,
        c.other,
        c.refused
    );
    let _ = session.close().wait();
    Ok(())
}
