//! The serving core of `completion-server serve`: receive completion requests from every
//! client, batch them, run the networks once per batch, answer each request and wake exactly
//! its client.
//!
//! [`Server::serve_once`] handles what is queued without waiting (every request moves to a
//! first-come first-served backlog, at most `max_batch` of it per network call); [`Server::run`] is the process loop: it waits on a WaitSet (the server wake-up
//! listener plus a modest timeout), drains the listener with `try_wait` after every return
//! (lost wake-ups, see `shared/notes/iceoryx2.md`), serves until the queue is empty, and
//! returns on SIGINT / SIGTERM (iceoryx2's termination request).
//!
//! A bad request (version, map size, label) is answered with an error status and never
//! stops the server; a client that died with a request in flight only costs an undelivered
//! answer; dead nodes are cleaned up every few seconds.

mod answer;

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use sscnav_common::completion::CompletionNets;
use sscnav_common::ipc::actor_to_server::CompletionRequestHeader;
use sscnav_common::ipc::completion_service::{
    CompletionServerPort, CompletionService, WakeService, open_completion_service,
    open_wake_service,
};
use sscnav_common::ipc::heartbeat::{
    Heartbeat, HeartbeatService, ProcessKind, STATE_RUNNING, STATE_STOPPING, heartbeats_service,
};
use sscnav_common::ipc::server_to_actor::{CompletionStatus, response_len};
use sscnav_common::ipc::services::Channel;
use sscnav_common::ipc::{IpcError, RunPrefix, create_node};
use tracing::{debug, info, warn};

pub use answer::check_request;

/// How often dead nodes (crashed clients or servers) are cleaned up.
const CLEANUP_EVERY: Duration = Duration::from_secs(2);

/// Time between heartbeats.
const HEARTBEAT_EVERY: Duration = Duration::from_secs(1);

/// Why [`Server::run`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// A termination request (SIGINT / SIGTERM) seen before a wait began.
    Terminated,
    /// A signal interrupted the wait (SIGINT or SIGTERM arriving while waiting).
    Interrupted,
    /// The supervisor that started the server died ([`sscnav_common::ipc::supervisor_gone`]).
    SupervisorGone,
}

/// Counters since the server started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServeStats {
    /// Requests received (answered, refused or undeliverable).
    pub requests: u64,
    /// Requests answered with the completion (sent: a client killed with SIGKILL is only
    /// noticed once its node is cleaned up, so an answer to it may count here).
    pub answered: u64,
    /// Requests answered with an error status.
    pub refused: u64,
    /// Answers not delivered (client known to be gone, loan or send failed).
    pub undelivered: u64,
    /// Batches run through the networks.
    pub batches: u64,
}

/// Everything but the wake-up listener (so the loop can borrow the listener for its WaitSet
/// while serving).
#[derive(Debug)]
struct Core {
    server: CompletionServerPort,
    client_wake: Notifier<ipc::Service>,
    nets: CompletionNets,
    cells: usize,
    max_batch: usize,
    maps: Vec<u8>,
    backlog: VecDeque<(answer::Request, CompletionRequestHeader)>,
    stats: ServeStats,
    service: String,
    _completion: CompletionService,
    _client_wake_service: WakeService,
}

/// A completion server of one run.
#[derive(Debug)]
pub struct Server {
    // Ports before the node: fields drop in order.
    core: Core,
    wake: Listener<ipc::Service>,
    _wake_service: WakeService,
    beat: Beat,
    node: Node<ipc::Service>,
}

/// The heartbeat publisher (its own struct so the loop can beat while the WaitSet borrows
/// the listener).
#[derive(Debug)]
struct Beat {
    publisher: Publisher<ipc::Service, Heartbeat, ()>,
    _service: HeartbeatService,
    seq: u64,
}

impl Beat {
    fn send(&mut self, answered: u64, state: u8, rate: f32) -> Result<(), IpcError> {
        let mut hb = Heartbeat::new(ProcessKind::CompletionServer, 0, self.seq, state);
        self.seq += 1;
        hb.requests = answered;
        hb.rate = rate;
        self.publisher
            .send_copy(hb)
            .map(|_| ())
            .map_err(|e| IpcError::iceoryx("sending a heartbeat", e))?;
        self.publisher
            .update_connections()
            .map_err(|e| IpcError::iceoryx("updating heartbeat connections", e))
    }
}

impl Server {
    /// Open run `run`'s completion services under `prefix` and serve `nets` (its map size is
    /// the one requests must have), at most `max_batch` maps per network call.
    pub fn open(
        prefix: &RunPrefix,
        run: &str,
        nets: CompletionNets,
        max_batch: usize,
    ) -> Result<Server, IpcError> {
        let node = create_node(prefix, &format!("completion-server-{}", std::process::id()))?;
        let _ = node.try_cleanup_dead_nodes();
        let cells = nets.config().cells;
        let service = Channel::Completion.service_name(run);
        // Listener first: once the server port exists, clients notify it.
        let wake_service = open_wake_service(&node, Channel::CompletionServerWake, run)?;
        let wake = wake_service
            .listener_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("server wake-up listener", e))?;
        let client_wake_service = open_wake_service(&node, Channel::CompletionClientWake, run)?;
        let client_wake = client_wake_service
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("client wake-up notifier", e))?;
        let heartbeat_service = heartbeats_service(&node, run)?;
        let heartbeats = heartbeat_service
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("creating the heartbeat publisher", e))?;
        let completion = open_completion_service(&node, run)?;
        let server = completion
            .server_builder()
            .initial_max_slice_len(response_len(cells))
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_responses_per_request(1)
            .create()
            .map_err(|e| IpcError::iceoryx(format!("server port on {service}"), e))?;
        Ok(Server {
            core: Core {
                server,
                client_wake,
                nets,
                cells,
                max_batch: max_batch.max(1),
                maps: Vec::new(),
                backlog: VecDeque::new(),
                stats: ServeStats::default(),
                service,
                _completion: completion,
                _client_wake_service: client_wake_service,
            },
            wake,
            _wake_service: wake_service,
            beat: Beat {
                publisher: heartbeats,
                _service: heartbeat_service,
                seq: 0,
            },
            node,
        })
    }

    /// Map cells per side this server takes.
    pub fn cells(&self) -> usize {
        self.core.cells
    }

    /// Counters since start.
    pub fn stats(&self) -> ServeStats {
        self.core.stats
    }

    /// Handle what is queued now without waiting: refuse every bad request, answer the
    /// oldest `max_batch` good ones (the rest wait in a first-come first-served backlog);
    /// returns how many requests were handled (answered or refused).
    pub fn serve_once(&mut self) -> usize {
        drain(&self.wake);
        self.core.serve_batch()
    }

    /// Publish a heartbeat: `requests` = requests answered so far, `rate` = requests per
    /// second since the previous one.
    pub fn heartbeat(&mut self, state: u8, rate: f32) -> Result<(), IpcError> {
        self.beat.send(self.core.stats.answered, state, rate)
    }

    /// Serve until SIGINT / SIGTERM; `wait_timeout` bounds each wait (a lost wake-up costs
    /// at most that). A heartbeat goes out about once a second (at least every
    /// `wait_timeout`), a last one with the stopping state on the way out.
    pub fn run(&mut self, wait_timeout: Duration) -> Result<StopReason, IpcError> {
        let reason = self.serve_loop(wait_timeout)?;
        self.heartbeat(STATE_STOPPING, 0.0)?;
        Ok(reason)
    }

    fn serve_loop(&mut self, wait_timeout: Duration) -> Result<StopReason, IpcError> {
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| IpcError::iceoryx("creating the WaitSet", e))?;
        let _guard = waitset
            .attach_notification(&self.wake)
            .map_err(|e| IpcError::iceoryx("attaching the wake-up listener", e))?;
        let mut last_cleanup = Instant::now();
        self.beat
            .send(self.core.stats.answered, STATE_RUNNING, 0.0)?;
        let mut last_beat = (Instant::now(), self.core.stats.answered);
        info!(
            service = %self.core.service,
            cells = self.core.cells,
            max_batch = self.core.max_batch,
            "serving completions"
        );
        loop {
            // Serve until a call finds nothing to do: queue and backlog are empty.
            while self.core.serve_batch() > 0 {}
            let res = waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, wait_timeout)
                .map_err(|e| IpcError::iceoryx("waiting on the WaitSet", e))?;
            drain(&self.wake);
            match res {
                WaitSetRunResult::TerminationRequest => return Ok(StopReason::Terminated),
                WaitSetRunResult::Interrupt => return Ok(StopReason::Interrupted),
                WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => {}
            }
            if sscnav_common::ipc::supervisor_gone() {
                return Ok(StopReason::SupervisorGone);
            }
            if last_beat.0.elapsed() >= HEARTBEAT_EVERY {
                let answered = self.core.stats.answered;
                let rate = (answered - last_beat.1) as f32 / last_beat.0.elapsed().as_secs_f32();
                self.beat.send(answered, STATE_RUNNING, rate)?;
                last_beat = (Instant::now(), answered);
            }
            if last_cleanup.elapsed() >= CLEANUP_EVERY {
                let c = self.node.try_cleanup_dead_nodes();
                if c.cleanups > 0 || c.failed_cleanups > 0 {
                    info!(
                        cleaned = c.cleanups,
                        failed = c.failed_cleanups,
                        "cleaned up dead nodes"
                    );
                }
                last_cleanup = Instant::now();
            }
        }
    }
}

/// Take every pending notification off `listener` (after every WaitSet return: a listener
/// left with events it never collected was seen to stop waking under load).
fn drain(listener: &Listener<ipc::Service>) {
    if let Err(e) = listener.try_wait(|_| {}) {
        debug!("draining the wake-up listener: {e:?}");
    }
}

impl Core {
    /// Move every queued request into the backlog (bad ones are refused on the spot):
    /// iceoryx2 hands out requests connection by connection, always starting with the first
    /// client, so taking only `max_batch` from it would starve later clients; the backlog is
    /// served first-come first-served instead. Returns how many were refused; their
    /// listeners go to `wake`.
    fn drain_queue(&mut self, wake: &mut Vec<u128>) -> usize {
        let mut refused = 0;
        loop {
            let req = match self.server.receive() {
                Ok(Some(r)) => r,
                Ok(None) | Err(iceoryx2::port::ReceiveError::ExceedsMaxBorrows) => break,
                Err(e) => {
                    warn!("receiving requests on {}: {e:?}", self.service);
                    break;
                }
            };
            self.stats.requests += 1;
            let h = *req.user_header();
            match check_request(&h, req.payload(), self.cells) {
                Ok(()) => self.backlog.push_back((req, h)),
                Err((status, text)) => {
                    debug!(client = h.client, seq = h.seq, "refused: {text}");
                    refused += 1;
                    self.stats.refused += 1;
                    wake.push(h.listener_id_u128());
                    if !answer::send_error(&req, &h, self.cells, status, &text) {
                        self.stats.undelivered += 1;
                    }
                }
            }
        }
        refused
    }

    /// Drain the queue, complete the oldest `max_batch` good requests in one network call,
    /// answer them and wake their clients: returns how many requests were handled
    /// (answered or refused).
    fn serve_batch(&mut self) -> usize {
        let t0 = Instant::now();
        let n = self.cells * self.cells;
        let mut wake = Vec::new();
        let refused = self.drain_queue(&mut wake);
        let take = self.backlog.len().min(self.max_batch);
        let batch: Vec<_> = self.backlog.drain(..take).collect();
        self.maps.clear();
        for (req, h) in &batch {
            self.maps.extend_from_slice(req.payload());
            wake.push(h.listener_id_u128());
        }
        if !batch.is_empty() {
            self.stats.batches += 1;
            match self.nets.complete(&self.maps, batch.len()) {
                Ok(out) => {
                    for (i, (req, h)) in batch.iter().enumerate() {
                        if answer::send_completion(req, h, &out, i, n) {
                            self.stats.answered += 1;
                        } else {
                            self.stats.undelivered += 1;
                        }
                    }
                }
                Err(e) => {
                    warn!("completion of a batch of {} failed: {e}", batch.len());
                    let text = format!("model error: {e}");
                    for (req, h) in &batch {
                        self.stats.refused += 1;
                        if !answer::send_error(
                            req,
                            h,
                            self.cells,
                            CompletionStatus::ModelError,
                            &text,
                        ) {
                            self.stats.undelivered += 1;
                        }
                    }
                }
            }
        }
        let handled = batch.len() + refused;
        if handled > 0 {
            answer::wake_clients(&self.client_wake, &wake);
            debug!(
                batch = batch.len(),
                refused,
                backlog = self.backlog.len(),
                ms = t0.elapsed().as_secs_f64() * 1e3,
                answered_total = self.stats.answered,
                "batch served"
            );
        }
        handled
    }
}

#[cfg(test)]
mod tests;
