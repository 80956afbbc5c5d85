//! A client of the completion server: a [`Completer`] that sends observed maps over
//! iceoryx2 and waits, event-driven, for the softmax and confidence.
//!
//! Each map goes out as one request; a batch is pipelined
//! [`COMPLETION_MAX_ACTIVE_REQUESTS_PER_CLIENT`] requests at a time so the server can batch
//! them with other clients' requests. After sending, the client notifies the server's wake-up
//! listener and waits on its own listener (which the server notifies by id) in short slices,
//! so a lost wake-up costs at most one slice.
//!
//! A server that is missing, crashed, restarting or shutting down gives
//! [`IpcError::ServerNotAnswering`] (retryable); the client then cleans up dead nodes and
//! re-opens its ports on the next call, so an actor survives a restarted server by retrying.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::response::Response;

use super::actor_to_server::{COMPLETION_LAYOUT_VERSION, CompletionRequestHeader};
use super::completion_service::{
    CompletionClientPort, CompletionService, WakeService, open_completion_service,
    open_wake_service,
};
use super::server_to_actor::{CompletionResponseHeader, CompletionStatus, response_len};
use super::services::{COMPLETION_MAX_ACTIVE_REQUESTS_PER_CLIENT, COMPLETION_MAX_CELLS, Channel};
use super::{IpcError, RunPrefix, create_node};
use crate::completion::{Completer, CompleterError, CompletionOutput};
use crate::labels::NUM_CHANNELS;

/// Longest single wait on the client's listener before it looks at its responses again
/// (bounds the cost of a lost wake-up).
pub const WAKE_SLICE: Duration = Duration::from_millis(20);

type Pending =
    PendingResponse<ipc::Service, [u8], CompletionRequestHeader, [f32], CompletionResponseHeader>;
type Answer = Response<ipc::Service, [f32], CompletionResponseHeader>;

/// The ports of one connection (dropped and re-opened by [`CompletionClient::reconnect`]).
#[derive(Debug)]
struct Ports {
    client: CompletionClientPort,
    server_wake: Notifier<ipc::Service>,
    client_wake: Listener<ipc::Service>,
    listener_id: [u64; 2],
    completion: CompletionService,
    _server_wake_service: WakeService,
    _client_wake_service: WakeService,
}

/// A connection to run `run`'s completion server.
#[derive(Debug)]
pub struct CompletionClient {
    // Ports before the node: fields drop in order.
    ports: Option<Ports>,
    node: Node<ipc::Service>,
    run: String,
    service: String,
    cells: usize,
    timeout: Duration,
    client: u32,
    seq: u64,
    stop: Arc<AtomicBool>,
}

impl CompletionClient {
    /// Open the completion services of run `run` (under `prefix`) for maps of `cells × cells`;
    /// each answer is awaited at most `timeout`. Connecting needs no running server: requests
    /// made while none runs fail with [`IpcError::ServerNotAnswering`].
    pub fn connect(
        prefix: &RunPrefix,
        run: &str,
        cells: usize,
        timeout: Duration,
    ) -> Result<CompletionClient, IpcError> {
        if cells == 0 || cells > COMPLETION_MAX_CELLS {
            return Err(IpcError::BadMessage {
                service: Channel::Completion.service_name(run),
                detail: format!("cells {cells}: expected 1..={COMPLETION_MAX_CELLS}"),
            });
        }
        let node_name = format!("completion-client-{}", std::process::id());
        let node = create_node(prefix, &node_name)?;
        let mut c = CompletionClient {
            ports: None,
            node,
            run: run.to_string(),
            service: Channel::Completion.service_name(run),
            cells,
            timeout,
            client: 0,
            seq: 0,
            stop: Arc::new(AtomicBool::new(false)),
        };
        c.reconnect()?;
        Ok(c)
    }

    /// Set the number this client puts in its requests' `client` field (an actor's index;
    /// the server echoes it and names it in logs). Default 0.
    pub fn with_client_number(mut self, client: u32) -> CompletionClient {
        self.client = client;
        self
    }

    /// Share `flag` as the termination flag: a SIGINT / SIGTERM that this client sees while
    /// it waits sets it (and the wait ends with [`IpcError::Terminated`]); a flag set by its
    /// owner ends the client's waits too. iceoryx2 hands a termination request to the first
    /// node that looks, so a process with several nodes shares one flag among them.
    pub fn with_stop_flag(mut self, flag: Arc<AtomicBool>) -> CompletionClient {
        self.stop = flag;
        self
    }

    /// Whether a termination request arrived (seen by this client or set on its flag).
    pub fn termination_requested(&self) -> bool {
        if self.stop.load(Ordering::Relaxed) {
            return true;
        }
        if self.node.wait(Duration::ZERO).is_err() {
            self.stop.store(true, Ordering::Relaxed);
            return true;
        }
        false
    }

    fn check_termination(&self, during: &str) -> Result<(), IpcError> {
        if self.termination_requested() {
            return Err(IpcError::Terminated {
                during: format!("{during} on {}", self.service),
            });
        }
        Ok(())
    }

    /// The per-answer timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Clean up dead nodes of the run (a crashed server) and re-open every port.
    pub fn reconnect(&mut self) -> Result<(), IpcError> {
        self.ports = None;
        let _ = self.node.try_cleanup_dead_nodes();
        let completion = open_completion_service(&self.node, &self.run)?;
        let client = completion
            .client_builder()
            .initial_max_slice_len(self.cells * self.cells)
            .allocation_strategy(AllocationStrategy::Static)
            .create()
            .map_err(|e| IpcError::iceoryx(format!("client port on {}", self.service), e))?;
        let server_wake_service =
            open_wake_service(&self.node, Channel::CompletionServerWake, &self.run)?;
        let server_wake = server_wake_service
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("server wake-up notifier", e))?;
        let client_wake_service =
            open_wake_service(&self.node, Channel::CompletionClientWake, &self.run)?;
        let client_wake = client_wake_service
            .listener_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("client wake-up listener", e))?;
        let listener_id = CompletionRequestHeader::split_listener_id(client_wake.id().value());
        self.ports = Some(Ports {
            client,
            server_wake,
            client_wake,
            listener_id,
            completion,
            _server_wake_service: server_wake_service,
            _client_wake_service: client_wake_service,
        });
        Ok(())
    }

    /// Whether a completion server port exists on the service (alive, or dead and not yet
    /// cleaned up).
    pub fn server_present(&self) -> bool {
        self.ports
            .as_ref()
            .map(|p| p.completion.dynamic_config().number_of_servers() > 0)
            .unwrap_or(false)
    }

    /// Wait until a completion server answers a probe (an all-unknown map), retrying every
    /// 50 ms for at most `timeout`: start-up ordering for tools and tests.
    pub fn wait_for_server(&mut self, timeout: Duration) -> Result<(), IpcError> {
        let deadline = Instant::now() + timeout;
        let probe = vec![crate::labels::UNKNOWN_CHANNEL as u8; self.cells * self.cells];
        loop {
            self.check_termination("waiting for a completion server")?;
            match self.request(&probe, 1) {
                Ok(_) => return Ok(()),
                Err(e) if e.is_retryable() && Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(50));
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Complete `batch` maps (`batch · cells²` bytes); a retryable error marks the ports for
    /// re-opening on the next call.
    pub fn request(&mut self, labels: &[u8], batch: usize) -> Result<CompletionOutput, IpcError> {
        let n = self.cells * self.cells;
        if labels.len() != batch * n {
            return Err(IpcError::BadMessage {
                service: self.service.clone(),
                detail: format!(
                    "{} bytes for {batch} maps of {c}×{c} (expected {})",
                    labels.len(),
                    batch * n,
                    c = self.cells
                ),
            });
        }
        if self.ports.is_none() {
            self.reconnect()?;
        }
        let res = self.request_on_ports(labels, batch);
        if let Err(e) = &res
            && e.is_retryable()
        {
            self.ports = None;
        }
        res
    }

    fn request_on_ports(
        &mut self,
        labels: &[u8],
        batch: usize,
    ) -> Result<CompletionOutput, IpcError> {
        let n = self.cells * self.cells;
        let mut out = CompletionOutput {
            batch,
            cells: self.cells,
            probs: vec![0.0; batch * NUM_CHANNELS * n],
            confidence: vec![0.0; batch * n],
        };
        let mut start = 0;
        while start < batch {
            let end = (start + COMPLETION_MAX_ACTIVE_REQUESTS_PER_CLIENT).min(batch);
            let mut window = Vec::with_capacity(end - start);
            for b in start..end {
                let seq = self.next_seq();
                window.push((b, seq, self.send(&labels[b * n..(b + 1) * n], seq)?));
            }
            self.wake_server()?;
            self.collect(window, &mut out)?;
            start = end;
        }
        Ok(out)
    }

    fn next_seq(&mut self) -> u64 {
        self.seq += 1;
        self.seq
    }

    fn ports(&self) -> Result<&Ports, IpcError> {
        self.ports
            .as_ref()
            .ok_or_else(|| IpcError::ServerNotAnswering {
                service: self.service.clone(),
                detail: "ports not open".into(),
            })
    }

    fn send(&self, map: &[u8], seq: u64) -> Result<Pending, IpcError> {
        let p = self.ports()?;
        let mut req = p
            .client
            .loan_slice_uninit(map.len())
            .map_err(|e| IpcError::iceoryx(format!("loaning a request on {}", self.service), e))?;
        *req.user_header_mut() = CompletionRequestHeader {
            version: COMPLETION_LAYOUT_VERSION,
            cells: self.cells as u32,
            seq,
            listener_id: p.listener_id,
            client: self.client,
            reserved: 0,
        };
        let pending = req
            .write_from_slice(map)
            .send()
            .map_err(|e| IpcError::iceoryx(format!("sending a request on {}", self.service), e))?;
        if pending.number_of_server_connections() == 0 {
            return Err(IpcError::ServerNotAnswering {
                service: self.service.clone(),
                detail: "no completion server is running".into(),
            });
        }
        Ok(pending)
    }

    fn wake_server(&self) -> Result<(), IpcError> {
        self.ports()?
            .server_wake
            .notify()
            .map(|_| ())
            .map_err(|e| IpcError::iceoryx("notifying the completion server", e))
    }

    fn receive(&self, pending: &Pending) -> Result<Option<Answer>, IpcError> {
        pending
            .receive()
            .map_err(|e| IpcError::iceoryx(format!("receiving a response on {}", self.service), e))
    }

    /// Wait for the answers of `window` ((map index, seq, pending)) and copy them into `out`.
    fn collect(
        &self,
        mut window: Vec<(usize, u64, Pending)>,
        out: &mut CompletionOutput,
    ) -> Result<(), IpcError> {
        let deadline = Instant::now() + self.timeout;
        let ports = self.ports()?;
        loop {
            let mut i = 0;
            while i < window.len() {
                let (b, seq, pending) = &window[i];
                let mut answer = self.receive(pending)?;
                if answer.is_none() && !pending.is_connected() {
                    // The server dropped the request; a response sent just before is still
                    // in the buffer.
                    answer = self.receive(pending)?;
                    if answer.is_none() {
                        return Err(IpcError::ServerNotAnswering {
                            service: self.service.clone(),
                            detail: "the server dropped the request (shut down or restarting)"
                                .into(),
                        });
                    }
                }
                match answer {
                    Some(a) => {
                        self.copy_answer(&a, *b, *seq, out)?;
                        window.swap_remove(i);
                    }
                    None => i += 1,
                }
            }
            if window.is_empty() {
                return Ok(());
            }
            self.check_termination("waiting for a completion")?;
            let now = Instant::now();
            if now >= deadline {
                return Err(IpcError::ServerNotAnswering {
                    service: self.service.clone(),
                    detail: format!("no answer within {:?}", self.timeout),
                });
            }
            match ports
                .client_wake
                .timed_wait(|_| {}, (deadline - now).min(WAKE_SLICE))
            {
                Ok(_) => {}
                // A signal interrupted the wait: the deadline still bounds it.
                Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(IpcError::iceoryx("waiting for a completion", e)),
            }
        }
    }

    fn copy_answer(
        &self,
        a: &Answer,
        b: usize,
        seq: u64,
        out: &mut CompletionOutput,
    ) -> Result<(), IpcError> {
        let h = a.user_header();
        let bad = |detail: String| IpcError::BadMessage {
            service: self.service.clone(),
            detail,
        };
        if h.version != COMPLETION_LAYOUT_VERSION {
            return Err(bad(format!(
                "response layout version {} (expected {COMPLETION_LAYOUT_VERSION})",
                h.version
            )));
        }
        if h.seq != seq {
            return Err(bad(format!("response seq {} (expected {seq})", h.seq)));
        }
        if h.status != CompletionStatus::Ok as u32 {
            return Err(IpcError::Refused {
                service: self.service.clone(),
                status: h.status,
                detail: h.error_text(),
            });
        }
        let n = self.cells * self.cells;
        let p = a.payload();
        if h.cells as usize != self.cells || p.len() != response_len(self.cells) {
            return Err(bad(format!(
                "response for {}×{} maps with {} values (expected {} for {c}×{c})",
                h.cells,
                h.cells,
                p.len(),
                response_len(self.cells),
                c = self.cells
            )));
        }
        let split = NUM_CHANNELS * n;
        out.probs[b * split..(b + 1) * split].copy_from_slice(&p[..split]);
        out.confidence[b * n..(b + 1) * n].copy_from_slice(&p[split..]);
        Ok(())
    }
}

impl Completer for CompletionClient {
    fn cells(&self) -> usize {
        self.cells
    }

    fn complete_maps(
        &mut self,
        labels: &[u8],
        batch: usize,
    ) -> Result<CompletionOutput, CompleterError> {
        Ok(self.request(labels, batch)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::remove_run_files;
    use crate::ipc::server_to_actor::CompletionResponseHeader;

    const CELLS: usize = 32;

    /// Removes the run's files when dropped (declared first, so it drops last).
    struct RunFiles(RunPrefix);

    impl Drop for RunFiles {
        fn drop(&mut self) {
            let _ = remove_run_files(&self.0);
        }
    }

    /// A hand-written server on the wire format: answers request k with every softmax value
    /// = k + the first map byte and confidence = 0.5, or refuses it when its first byte is
    /// 13, waking the requesting listener by id. Stops after `answers` requests.
    fn raw_server(prefix: RunPrefix, answers: usize, ready: std::sync::mpsc::Sender<()>) {
        let node = create_node(&prefix, "raw-server").unwrap();
        let svc = open_completion_service(&node, "r").unwrap();
        let wake_svc = open_wake_service(&node, Channel::CompletionServerWake, "r").unwrap();
        let wake = wake_svc.listener_builder().create().unwrap();
        let cw_svc = open_wake_service(&node, Channel::CompletionClientWake, "r").unwrap();
        let cw = cw_svc.notifier_builder().create().unwrap();
        let server = svc
            .server_builder()
            .initial_max_slice_len(response_len(CELLS))
            .create()
            .unwrap();
        ready.send(()).unwrap();
        let mut done = 0;
        let deadline = Instant::now() + Duration::from_secs(60);
        while done < answers && Instant::now() < deadline {
            wake.timed_wait(|_| {}, Duration::from_millis(10)).unwrap();
            while let Some(req) = server.receive().unwrap() {
                let h = *req.user_header();
                let mut rh = CompletionResponseHeader {
                    cells: CELLS as u32,
                    seq: h.seq,
                    client: h.client,
                    ..Default::default()
                };
                let first = req.payload()[0];
                let len = if first == 13 {
                    rh.set_error(CompletionStatus::BadLabel, "thirteen is unlucky");
                    0
                } else {
                    response_len(CELLS)
                };
                let mut resp = req.loan_slice_uninit(len).unwrap();
                *resp.user_header_mut() = rh;
                let split = NUM_CHANNELS * CELLS * CELLS;
                let v = done as f32 + f32::from(first);
                resp.write_from_fn(|k| if k < split { v } else { 0.5 })
                    .send()
                    .unwrap();
                let id = h.listener_id_u128();
                cw.for_each_listener(|m, d| {
                    if d.listener_id.value() == id {
                        m.notify().unwrap();
                    }
                    CallbackProgression::Continue
                });
                done += 1;
            }
        }
    }

    #[test]
    fn answers_refusals_and_batches_are_decoded() {
        let prefix = RunPrefix::unique("client-raw");
        let _files = RunFiles(prefix.clone());
        let (tx, rx) = std::sync::mpsc::channel();
        let p = prefix.clone();
        let server = std::thread::spawn(move || raw_server(p, 4, tx));
        rx.recv().unwrap();
        let mut c = CompletionClient::connect(&prefix, "r", CELLS, Duration::from_secs(30))
            .unwrap()
            .with_client_number(7);
        let n = CELLS * CELLS;
        let out = c.request(&vec![2u8; n], 1).unwrap();
        assert_eq!((out.batch, out.cells), (1, CELLS));
        assert!(out.probs.iter().all(|&v| v == 2.0));
        assert!(out.confidence.iter().all(|&v| v == 0.5));
        assert!(
            c.server_present(),
            "the raw server still has 3 requests to answer"
        );
        // A batch of two goes out as two pipelined requests; each lands in its slot.
        let mut maps = vec![3u8; 2 * n];
        maps[n..].fill(4);
        let out = c.complete_maps(&maps, 2).unwrap();
        let split = NUM_CHANNELS * n;
        let firsts = (out.probs[0], out.probs[split]);
        assert!(
            firsts == (4.0, 6.0) || firsts == (5.0, 5.0),
            "request k answers k + first byte: {firsts:?}"
        );
        assert_eq!(out.confidence.len(), 2 * n);
        let err = c.request(&vec![13u8; n], 1).unwrap_err();
        match &err {
            IpcError::Refused { status, detail, .. } => {
                assert_eq!(*status, CompletionStatus::BadLabel as u32);
                assert_eq!(detail, "thirteen is unlucky");
            }
            other => panic!("expected a refusal, got {other}"),
        }
        assert!(!err.is_retryable());
        // Wrong input size is the caller's error, caught before sending.
        let err = c.request(&[0u8; 10], 1).unwrap_err().to_string();
        assert!(err.contains("10 bytes for 1 maps"), "{err}");
        server.join().unwrap();
        assert!(!c.server_present());
        // The server is gone: retryable, and the next call re-opens the ports.
        let err = c.request(&vec![2u8; n], 1).unwrap_err();
        assert!(err.is_retryable(), "{err}");
        drop(c);
    }

    #[test]
    fn connect_refuses_impossible_map_sizes() {
        let prefix = RunPrefix::unique("client-cells");
        let _files = RunFiles(prefix.clone());
        for cells in [0, COMPLETION_MAX_CELLS + 1] {
            let err = CompletionClient::connect(&prefix, "r", cells, Duration::from_secs(1))
                .unwrap_err()
                .to_string();
            assert!(err.contains("expected 1..=128"), "{err}");
        }
    }
}
