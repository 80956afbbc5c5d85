//! Transport probe for `launch bench`: the latency of one message of a given size between
//! two processes over iceoryx2, the way the run's streams move data (slice payload written
//! in place, copied out by the receiver, an event to wake it, the receiver waiting on its
//! listener and draining it after every wake-up).
//!
//! The probe lives in its own prefix (a tool's private services, never a run's): the
//! measuring process sends `ping`, the echo process (`launch bench-probe`) copies it out and
//! sends it back on `pong`. One-way latency is half the round trip.

use std::time::{Duration, Instant};

use anyhow::Context;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use sscnav_common::ipc::{RunPrefix, create_node};

type Pub = iceoryx2::port::publisher::Publisher<ipc::Service, [u8], ()>;
type Sub = iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], ()>;
type Listener = iceoryx2::port::listener::Listener<ipc::Service>;
type Notifier = iceoryx2::port::notifier::Notifier<ipc::Service>;

/// One side's ports: a publisher + notifier out, a subscriber + listener in.
struct Ports {
    // Field order is drop order: ports before the node.
    out: Pub,
    wake_out: Notifier,
    input: Sub,
    wake_in: Listener,
    _node: Node<ipc::Service>,
}

fn ports(prefix: &RunPrefix, out: &str, input: &str, bytes: usize) -> anyhow::Result<Ports> {
    let node = create_node(prefix, &format!("probe-{out}"))?;
    let stream = |name: &str| -> anyhow::Result<_> {
        let n = ServiceName::new(&format!("probe/{name}"))
            .map_err(|e| anyhow::anyhow!("service name: {e:?}"))?;
        node.service_builder(&n)
            .publish_subscribe::<[u8]>()
            .max_publishers(1)
            .max_subscribers(1)
            .subscriber_max_buffer_size(4)
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("probe service {name}: {e:?}"))
    };
    let event = |name: &str| -> anyhow::Result<_> {
        let n = ServiceName::new(&format!("probe/{name}/wake"))
            .map_err(|e| anyhow::anyhow!("service name: {e:?}"))?;
        node.service_builder(&n)
            .event()
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("probe event {name}: {e:?}"))
    };
    let (so, si, eo, ei) = (stream(out)?, stream(input)?, event(out)?, event(input)?);
    let out_port = so
        .publisher_builder()
        .initial_max_slice_len(bytes.max(1))
        .create()
        .map_err(|e| anyhow::anyhow!("probe publisher: {e:?}"))?;
    let input_port = si
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("probe subscriber: {e:?}"))?;
    let wake_out = eo
        .notifier_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("probe notifier: {e:?}"))?;
    let wake_in = ei
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("probe listener: {e:?}"))?;
    Ok(Ports {
        out: out_port,
        wake_out,
        input: input_port,
        wake_in,
        _node: node,
    })
}

impl Ports {
    fn send(&self, data: &[u8]) -> anyhow::Result<()> {
        let sample = self
            .out
            .loan_slice_uninit(data.len())
            .map_err(|e| anyhow::anyhow!("loan: {e:?}"))?;
        sample
            .write_from_slice(data)
            .send()
            .map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
        self.wake_out
            .notify()
            .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
        Ok(())
    }

    /// Wait (at most `timeout`) for a message and return a copy of it.
    fn receive(&self, timeout: Duration) -> anyhow::Result<Option<Vec<u8>>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self
                .input
                .receive()
                .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
            {
                return Ok(Some(s.payload().to_vec()));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.wake_in
                .timed_wait(|_| {}, left.min(Duration::from_millis(50)))
                .map_err(|e| anyhow::anyhow!("wait: {e:?}"))?;
            // Lost wake-ups are possible under load: drain, then look again.
            let _ = self.wake_in.try_wait(|_| {});
        }
    }
}

/// The echo side: send every `ping` back as `pong` until a one-byte message or SIGINT/SIGTERM.
pub fn echo(prefix: &RunPrefix, bytes: usize) -> anyhow::Result<()> {
    let p = ports(prefix, "pong", "ping", bytes)?;
    p.input
        .update_connections()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    loop {
        if crate::signals::termination_requested() {
            return Ok(());
        }
        if let Some(msg) = p.receive(Duration::from_millis(200))? {
            if msg.len() == 1 {
                return Ok(());
            }
            p.send(&msg)?;
        }
    }
}

/// One-way latency percentiles of `count` messages of `bytes` (half of each round trip).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latency {
    /// Message size.
    pub bytes: usize,
    /// Median one-way latency, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Messages measured.
    pub count: usize,
}

/// Measure against an echo process (spawned by the caller in `prefix`).
pub fn measure(prefix: &RunPrefix, bytes: usize, count: usize) -> anyhow::Result<Latency> {
    let p = ports(prefix, "ping", "pong", bytes)?;
    let mut data = vec![0u8; bytes.max(16)];
    let start = Instant::now();
    // Handshake: repeat until the echo answers (it may still be starting).
    loop {
        p.input
            .update_connections()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        p.send(&data)?;
        if p.receive(Duration::from_millis(200))?.is_some() {
            break;
        }
        if start.elapsed() > Duration::from_secs(30) {
            anyhow::bail!("the probe's echo process did not answer within 30 s");
        }
    }
    while p.receive(Duration::from_millis(50))?.is_some() {}
    let mut rtts = Vec::with_capacity(count);
    for i in 0..count as u64 {
        data[..8].copy_from_slice(&i.to_le_bytes());
        let t = Instant::now();
        p.send(&data)?;
        loop {
            let msg = p
                .receive(Duration::from_secs(5))?
                .with_context(|| format!("probe message {i} was not echoed within 5 s"))?;
            if msg.len() >= 8 && msg[..8] == i.to_le_bytes() {
                break;
            }
        }
        rtts.push(t.elapsed().as_secs_f64() * 1e6 / 2.0);
    }
    // A one-byte message ends the echo.
    p.send(&[0])?;
    rtts.sort_by(f64::total_cmp);
    let q = |f: f64| rtts[((rtts.len() - 1) as f64 * f).round() as usize];
    Ok(Latency {
        bytes,
        p50_us: q(0.5),
        p99_us: q(0.99),
        count,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_probe_times_round_trips_against_an_echo() {
        let prefix = RunPrefix::unique("probe");
        let p2 = prefix.clone();
        let echo = std::thread::spawn(move || echo(&p2, 40_000));
        let l = measure(&prefix, 40_000, 20).unwrap();
        echo.join().unwrap().unwrap();
        assert_eq!((l.bytes, l.count), (40_000, 20));
        assert!(l.p50_us > 0.0 && l.p99_us >= l.p50_us, "{l:?}");
        sscnav_common::ipc::remove_run_files(&prefix).unwrap();
        assert!(
            sscnav_common::ipc::node::run_files(&prefix)
                .unwrap()
                .is_empty()
        );
    }
}
