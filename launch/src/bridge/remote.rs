//! An actor host's bridge: a Zenoh client of the head's router. The local actors'
//! transitions, episode results and heartbeats go to the head; the head's weights (the
//! latest one at start, then every broadcast) and the learner's heartbeats are published
//! into this host's iceoryx2 services as if a local learner had sent them.

use std::time::{Duration, Instant};

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use sscnav_common::ipc::actor_to_learner::{
    episode_results_service, transitions_service, wake_service,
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
    Auth, Beat, BridgeConfig, CONNECT_TIMEOUT, Counts, LINK_LOST_AFTER, client_config,
    forward_fixed, key, should_stop, zenoh_publisher, zenoh_subscriber,
};

type WeightsPublisher = iceoryx2::port::publisher::Publisher<ipc::Service, [u8], WeightsHeader>;

fn publish_weights(p: &WeightsPublisher, bytes: &[u8]) -> anyhow::Result<bool> {
    let (h, blob) = match wire::decode::<WeightsHeader>(bytes) {
        Ok(x) => x,
        Err(e) => {
            tracing::warn!("refused weights from the head: {e}");
            return Ok(false);
        }
    };
    if h.blob_len as usize != blob.len() {
        tracing::warn!(
            "refused weights from the head: blob_len {} but {} bytes came",
            h.blob_len,
            blob.len()
        );
        return Ok(false);
    }
    let mut sample = p
        .loan_slice_uninit(blob.len())
        .map_err(|e| IpcError::iceoryx("loaning a weights sample", e))?;
    *sample.user_header_mut() = h;
    sample
        .write_from_slice(blob)
        .send()
        .map_err(|e| IpcError::iceoryx("sending weights", e))?;
    // Late joiners get the history sample only after the publisher looks for them.
    p.update_connections()
        .map_err(|e| IpcError::iceoryx("updating weights connections", e))?;
    Ok(true)
}

/// Run an actor host's bridge until asked to stop or until the head is lost.
pub fn run_remote(cfg: &BridgeConfig) -> anyhow::Result<()> {
    let zcfg = client_config(cfg)?;
    let t0 = Instant::now();
    let session = zenoh::open(zcfg).wait().map_err(|e| match &cfg.auth {
        Auth::Password(file) => anyhow::anyhow!(
            "bridge: could not connect to the head at {} within {:.0} s (is `launch train --listen` running there, and are the credentials in {} the run's?): {e}",
            cfg.endpoint,
            CONNECT_TIMEOUT.as_secs_f64(),
            file.display()
        ),
        Auth::Certificates(dir) => {
            // Zenoh only logs why a TLS link failed: one handshake of our own names it. A
            // refused certificate is refused at every retry: a configuration error.
            let files = super::tls::HostFiles::in_dir(dir);
            let d = super::tls::diagnose(&cfg.endpoint, &files);
            let message = format!(
                "bridge: could not connect to the head at {} within {:.0} s with the certificates in {}: {} ({e})",
                cfg.endpoint,
                CONNECT_TIMEOUT.as_secs_f64(),
                dir.display(),
                d.as_ref().map_or(
                    "the TLS handshake succeeds now (was the head starting?)",
                    |d| d.reason.as_str()
                )
            );
            if d.is_some_and(|d| d.certificate_refused) {
                sscnav_common::exit::ConfigError(message).into()
            } else {
                anyhow::anyhow!(message)
            }
        }
    })?;
    tracing::info!(
        "bridge (actor host) connected to {} in {:.0} ms for run {} (prefix {})",
        cfg.endpoint,
        t0.elapsed().as_secs_f64() * 1e3,
        cfg.run,
        cfg.prefix
    );
    let run = cfg.run.as_str();
    let node = create_node(&cfg.prefix, "bridge-actors")?;
    let transitions = transitions_service(&node, run)?
        .subscriber_builder()
        .create()
        .map_err(|e| IpcError::iceoryx("creating the bridge's transitions subscriber", e))?;
    let wake = wake_service(&node, run, Channel::TransitionsWake)?
        .listener_builder()
        .create()
        .map_err(|e| IpcError::iceoryx("creating the bridge's wake listener", e))?;
    let results = episode_results_service(&node, run)?
        .subscriber_builder()
        .create()
        .map_err(|e| IpcError::iceoryx("creating the bridge's episode-result subscriber", e))?;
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
        .publisher_builder()
        .initial_max_slice_len(1 << 20)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
        .map_err(|e| IpcError::iceoryx("creating the bridge's weights publisher", e))?;

    let zerr = |what: &str, e: zenoh::Error| anyhow::anyhow!("bridge: {what}: {e}");
    let publisher = |k: String| zenoh_publisher(&session, k, CongestionControl::Drop);
    let z_transitions = publisher(key(run, Channel::Transitions, None))?;
    let z_results = publisher(key(run, Channel::EpisodeResults, None))?;
    let z_heartbeats = publisher(key(run, Channel::Heartbeats, Some("to-head")))?;
    let z_weights = zenoh_subscriber(&session, key(run, Channel::Weights, None))?;
    let z_learner = zenoh_subscriber(&session, key(run, Channel::Heartbeats, Some("to-actors")))?;

    // A late joiner asks for the latest weights (none yet is fine: the broadcast follows).
    let mut have_weights = false;
    let replies = session
        .get(key(run, Channel::Weights, Some("latest")))
        .timeout(Duration::from_secs(2))
        .wait()
        .map_err(|e| zerr("asking for the latest weights", e))?;
    while let Ok(reply) = replies.recv() {
        if let Ok(s) = reply.result() {
            have_weights |= publish_weights(&weights, &s.payload().to_bytes())?;
        }
    }
    if have_weights {
        tracing::info!("received the head's latest weights");
    }

    let mut c = Counts::default();
    let mut beat = Beat::new(cfg.id);
    let mut head_seen = Instant::now();
    let mut outcome = Ok(());
    while !should_stop(&node) {
        // Wake-ups may be lost or merged: never rely on one per sample.
        let _ = wake.timed_wait(|_| {}, Duration::from_millis(5));
        while let Some(s) = transitions
            .receive()
            .map_err(|e| IpcError::iceoryx("receiving transitions", e))?
        {
            z_transitions
                .put(wire::encode(s.user_header(), s.payload()))
                .wait()
                .map_err(|e| zerr("forwarding a transition", e))?;
            c.transitions += 1;
        }
        while let Some(s) = results
            .receive()
            .map_err(|e| IpcError::iceoryx("receiving episode results", e))?
        {
            z_results
                .put(wire::encode(&*s, &[]))
                .wait()
                .map_err(|e| zerr("forwarding an episode result", e))?;
            c.other += 1;
        }
        while let Some(s) = hb_in
            .receive()
            .map_err(|e| IpcError::iceoryx("receiving heartbeats", e))?
        {
            // Actors' heartbeats go to the head; the learner's came from it.
            if s.kind == ProcessKind::Actor as u8 {
                z_heartbeats
                    .put(wire::encode(&*s, &[]))
                    .wait()
                    .map_err(|e| zerr("forwarding a heartbeat", e))?;
                c.other += 1;
            }
        }
        let mut newest = None;
        while let Ok(Some(s)) = z_weights.try_recv() {
            newest = Some(s);
        }
        if let Some(s) = newest {
            have_weights |= publish_weights(&weights, &s.payload().to_bytes())?;
            c.other += 1;
        }
        forward_fixed::<Heartbeat>(&z_learner, &hb_out, &mut c)?;
        if beat.due() {
            let connected = session.info().routers_zid().wait().next().is_some();
            if connected {
                head_seen = Instant::now();
            } else if head_seen.elapsed() >= LINK_LOST_AFTER {
                outcome = Err(anyhow::anyhow!(
                    "bridge: lost the head at {} for {:.0} s (its launch restarts this bridge, which connects again)",
                    cfg.endpoint,
                    LINK_LOST_AFTER.as_secs_f64()
                ));
                break;
            }
            let mut hb = beat.next(&c, STATE_RUNNING);
            hb.updates = u64::from(have_weights);
            hb_out
                .send_copy(hb)
                .map_err(|e| IpcError::iceoryx("sending a heartbeat", e))?;
            let _ = z_heartbeats.put(wire::encode(&hb, &[])).wait();
            let _ = transitions.update_connections();
            let _ = results.update_connections();
            let _ = hb_out.update_connections();
            let _ = hb_in.update_connections();
            let _ = weights.update_connections();
        }
    }
    let _ = hb_out.send_copy(beat.next(&c, STATE_STOPPING));
    tracing::info!(
        "bridge (actor host) stopping: {} transitions and {} other messages forwarded, {} refused",
        c.transitions,
        c.other,
        c.refused
    );
    let _ = session.close().wait();
    outcome
}
