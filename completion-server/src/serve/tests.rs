//! The serving core in-process: the server in the test thread, clients in threads.

use std::time::{Duration, Instant};

use sscnav_common::completion::{CompletionConfig, CompletionNets, CompletionOutput};
use sscnav_common::ipc::completion_client::CompletionClient;
use sscnav_common::ipc::completion_service::open_completion_service;
use sscnav_common::ipc::server_to_actor::CompletionStatus;
use sscnav_common::ipc::{IpcError, RunPrefix, create_node, remove_run_files};
use sscnav_common::nets::{ConvBackend, Preset};

use super::*;
use crate::cli::request::sample_observed_map;

const CELLS: usize = 32;

/// Removes the run's iceoryx2 files when dropped (declare it first: it drops last, also on
/// a failed assertion).
struct RunFiles(RunPrefix);

impl Drop for RunFiles {
    fn drop(&mut self) {
        let _ = remove_run_files(&self.0);
    }
}

fn nets() -> CompletionNets {
    let cfg = CompletionConfig {
        preset: Preset::Default,
        cells: CELLS,
        backend: ConvBackend::Fast,
    };
    CompletionNets::init(&cfg).unwrap().0
}

fn assert_close(a: &[f32], b: &[f32], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let worst = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(worst <= 1e-5, "{what}: max difference {worst}");
}

/// Serve until every handle finished (or 60 s passed), then collect the threads' results.
fn serve_until_done<T>(server: &mut Server, handles: Vec<std::thread::JoinHandle<T>>) -> Vec<T> {
    let deadline = Instant::now() + Duration::from_secs(60);
    while handles.iter().any(|h| !h.is_finished()) {
        assert!(Instant::now() < deadline, "clients did not finish in 60 s");
        if server.serve_once() == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    handles.into_iter().map(|h| h.join().unwrap()).collect()
}

#[test]
fn several_clients_each_get_their_own_answer() {
    let prefix = RunPrefix::unique("serve-many");
    let _files = RunFiles(prefix.clone());
    let nets = nets();
    let reference = nets.clone();
    let mut server = Server::open(&prefix, "r", nets, 4).unwrap();
    let handles: Vec<_> = (0..3u64)
        .map(|c| {
            let prefix = prefix.clone();
            std::thread::spawn(move || {
                let mut client =
                    CompletionClient::connect(&prefix, "r", CELLS, Duration::from_secs(30))
                        .unwrap()
                        .with_client_number(c as u32);
                // Two maps in one call: pipelined as two requests.
                let maps: Vec<u8> = (0..2)
                    .flat_map(|i| sample_observed_map(10 * c + i, CELLS))
                    .collect();
                let out = client.request(&maps, 2).unwrap();
                (maps, out)
            })
        })
        .collect();
    let results = serve_until_done(&mut server, handles);
    for (maps, out) in &results {
        let want = reference.complete(maps, 2).unwrap();
        assert_close(&out.probs, &want.probs, "softmax");
        assert_close(&out.confidence, &want.confidence, "confidence");
    }
    // Different maps, different answers: nobody got someone else's.
    assert_ne!(results[0].1.probs, results[1].1.probs);
    let s = server.stats();
    assert_eq!((s.requests, s.answered, s.refused), (6, 6, 0));
    assert!(s.batches >= 2 && s.batches <= 6, "{s:?}");
    drop(server);
}

#[test]
fn bad_requests_are_answered_with_an_error_and_a_dead_client_costs_nothing() {
    let prefix = RunPrefix::unique("serve-bad");
    let _files = RunFiles(prefix.clone());
    let mut server = Server::open(&prefix, "r", nets(), 8).unwrap();
    let node = create_node(&prefix, "raw-client").unwrap();
    let service = open_completion_service(&node, "r").unwrap();
    let raw = service
        .client_builder()
        .initial_max_slice_len(4 * CELLS * CELLS)
        .create()
        .unwrap();
    let send = |version: u32, cells: u32, map: &[u8], seq: u64| {
        let mut req = raw.loan_slice_uninit(map.len()).unwrap();
        let h = req.user_header_mut();
        h.version = version;
        h.cells = cells;
        h.seq = seq;
        req.write_from_slice(map).send().unwrap()
    };
    let good = sample_observed_map(1, CELLS);
    let mut label41 = good.clone();
    label41[5] = 41;
    let cases = [
        (
            2,
            CELLS as u32,
            good.clone(),
            CompletionStatus::BadVersion,
            "version 2",
        ),
        (
            1,
            64,
            vec![40u8; 64 * 64],
            CompletionStatus::WrongCells,
            "cells 64",
        ),
        (
            1,
            CELLS as u32,
            good[..100].to_vec(),
            CompletionStatus::WrongSize,
            "100 map bytes",
        ),
        (
            1,
            CELLS as u32,
            label41,
            CompletionStatus::BadLabel,
            "label 41 at cell 5",
        ),
    ];
    for (seq, (version, cells, map, status, text)) in cases.into_iter().enumerate() {
        let pending = send(version, cells, &map, seq as u64);
        assert_eq!(server.serve_once(), 1);
        let resp = pending.receive().unwrap().expect("an error answer");
        let h = resp.user_header();
        assert_eq!(h.status, status as u32, "{}", h.error_text());
        assert_eq!(h.seq, seq as u64);
        assert_eq!(h.cells, CELLS as u32);
        assert!(h.error_text().contains(text), "{}", h.error_text());
        assert!(resp.payload().is_empty());
    }
    // A client that went away with its request queued: iceoryx2 drops the request of a
    // disconnected client, the server sees nothing.
    let gone = send(1, CELLS as u32, &good, 99);
    drop(gone);
    drop(raw);
    assert_eq!(server.serve_once(), 0);
    let s = server.stats();
    assert_eq!((s.requests, s.refused, s.answered), (4, 4, 0), "{s:?}");
    // And the server still answers a good request.
    let prefix2 = prefix.clone();
    let h = std::thread::spawn(move || {
        let mut c =
            CompletionClient::connect(&prefix2, "r", CELLS, Duration::from_secs(30)).unwrap();
        c.request(&sample_observed_map(2, CELLS), 1)
            .map(|o: CompletionOutput| o.batch)
    });
    let r = serve_until_done(&mut server, vec![h]);
    assert_eq!(r[0].as_ref().unwrap(), &1);
    drop(service);
    drop(node);
    drop(server);
}

#[test]
fn a_client_without_a_server_gets_a_retryable_error() {
    let prefix = RunPrefix::unique("serve-none");
    let _files = RunFiles(prefix.clone());
    let mut c = CompletionClient::connect(&prefix, "r", CELLS, Duration::from_secs(5)).unwrap();
    let err = c.request(&vec![40u8; CELLS * CELLS], 1).unwrap_err();
    assert!(err.is_retryable(), "{err}");
    assert!(matches!(err, IpcError::ServerNotAnswering { .. }), "{err}");
    assert!(err.to_string().contains("not answering"), "{err}");
    drop(c);
}

#[test]
fn requests_are_served_first_come_first_served_across_clients() {
    let prefix = RunPrefix::unique("serve-fifo");
    let _files = RunFiles(prefix.clone());
    let mut server = Server::open(&prefix, "r", nets(), 1).unwrap();
    let node = create_node(&prefix, "raw-clients").unwrap();
    let service = open_completion_service(&node, "r").unwrap();
    let port = || {
        service
            .client_builder()
            .initial_max_slice_len(CELLS * CELLS)
            .create()
            .unwrap()
    };
    let (a, b) = (port(), port());
    let map = sample_observed_map(3, CELLS);
    let send = |c: &sscnav_common::ipc::completion_service::CompletionClientPort, seq: u64| {
        let mut req = c.loan_slice_uninit(map.len()).unwrap();
        let h = req.user_header_mut();
        h.cells = CELLS as u32;
        h.seq = seq;
        req.write_from_slice(&map).send().unwrap()
    };
    // A is the first connection, which iceoryx2 always reads first.
    let a1 = send(&a, 1);
    let a2 = send(&a, 2);
    let b1 = send(&b, 10);
    assert_eq!(server.serve_once(), 1);
    assert!(a1.receive().unwrap().is_some());
    drop(a1); // frees one of A's two active-request slots
    // A sends again at once; B's older request must still go first after A's second.
    let a3 = send(&a, 3);
    assert_eq!(server.serve_once(), 1);
    assert!(a2.receive().unwrap().is_some());
    assert_eq!(server.serve_once(), 1);
    assert!(b1.receive().unwrap().is_some(), "B starved behind A");
    assert!(a3.receive().unwrap().is_none());
    assert_eq!(server.serve_once(), 1);
    assert!(a3.receive().unwrap().is_some());
    assert_eq!(server.serve_once(), 0);
    drop((a2, a3, b1, a, b));
    drop(service);
    drop(node);
    drop(server);
}
