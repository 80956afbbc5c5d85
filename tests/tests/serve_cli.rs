//! `completion-server serve` as the distributed run uses it: the real binary, clients in
//! threads and processes, over iceoryx2 with a per-test run prefix.
//!
//! Every test writes an untrained checkpoint (`CompletionNets::init` + `save`) to its temp
//! dir, spawns the server with `--threads 1`, removes its temp dir and the run's iceoryx2
//! files at the end, and has a watchdog that SIGKILLs what it spawned after 120 s (so a hang
//! fails the test instead of blocking it).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sscnav_common::completion::{CompletionConfig, CompletionNets};
use sscnav_common::ipc::completion_client::CompletionClient;
use sscnav_common::ipc::completion_service::open_completion_service;
use sscnav_common::ipc::node::run_files;
use sscnav_common::ipc::server_to_actor::CompletionStatus;
use sscnav_common::ipc::{RunPrefix, create_node, remove_run_files};
use sscnav_common::nets::{ConvBackend, Preset};
use sscnav_tests::{bin_path, temp_dir};

const CELLS: usize = 64;
const RUN: &str = "serve-test";
const WATCHDOG: Duration = Duration::from_secs(120);

/// SIGKILLs every registered process once `WATCHDOG` has passed, unless dropped first.
struct Watchdog {
    pids: Arc<Mutex<Vec<u32>>>,
    fired: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
}

impl Watchdog {
    fn start() -> Watchdog {
        let w = Watchdog {
            pids: Arc::default(),
            fired: Arc::default(),
            done: Arc::default(),
        };
        let (pids, fired, done) = (w.pids.clone(), w.fired.clone(), w.done.clone());
        std::thread::spawn(move || {
            let t0 = Instant::now();
            while !done.load(Ordering::SeqCst) {
                if t0.elapsed() > WATCHDOG {
                    fired.store(true, Ordering::SeqCst);
                    for pid in pids.lock().unwrap().iter() {
                        signal(*pid, "KILL");
                    }
                    return;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        });
        w
    }

    fn watch(&self, child: &Child) {
        self.pids.lock().unwrap().push(child.id());
    }

    fn check(&self) {
        assert!(
            !self.fired.load(Ordering::SeqCst),
            "watchdog: the test ran past {WATCHDOG:?} and its processes were killed"
        );
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.done.store(true, Ordering::SeqCst);
    }
}

fn signal(pid: u32, sig: &str) {
    let _ = Command::new("kill")
        .args([&format!("-{sig}"), &pid.to_string()])
        .status();
}

/// One test's run: prefix, temp dir with the checkpoint, the reference networks, and the
/// processes it spawned (killed, with every file removed, on drop).
struct Run {
    prefix: RunPrefix,
    dir: PathBuf,
    weights: PathBuf,
    nets: CompletionNets,
    watchdog: Watchdog,
    children: Vec<Child>,
    servers: usize,
}

impl Run {
    fn new(name: &str) -> Run {
        let dir = temp_dir(name).unwrap();
        let cfg = CompletionConfig {
            preset: Preset::Default,
            cells: CELLS,
            backend: ConvBackend::Fast,
        };
        let (nets, varmap) = CompletionNets::init(&cfg).unwrap();
        let weights = dir.join("untrained.safetensors");
        nets.save(&varmap, &weights, &BTreeMap::new()).unwrap();
        // The reference is what the server loads.
        let (nets, _) = CompletionNets::load(&cfg, &weights).unwrap();
        Run {
            prefix: RunPrefix::unique(name),
            dir,
            weights,
            nets,
            watchdog: Watchdog::start(),
            children: Vec::new(),
            servers: 0,
        }
    }

    /// Spawn `completion-server serve` (stderr to a log file in the temp dir); returns its
    /// index in `children`.
    fn spawn_server(&mut self, max_batch: usize) -> usize {
        self.servers += 1;
        let log =
            std::fs::File::create(self.dir.join(format!("server-{}.log", self.servers))).unwrap();
        let child = Command::new(bin_path("completion-server").unwrap())
            .args(["--threads", "1", "serve", "--prefix", self.prefix.as_str()])
            .args(["--run", RUN, "--preset", "default"])
            .arg("--weights")
            .arg(&self.weights)
            .args(["--max-batch", &max_batch.to_string()])
            .env("RUST_LOG", "debug")
            .env("NO_COLOR", "1")
            .stdout(Stdio::null())
            .stderr(Stdio::from(log))
            .spawn()
            .unwrap();
        self.watchdog.watch(&child);
        self.children.push(child);
        self.children.len() - 1
    }

    fn server_log(&self, n: usize) -> String {
        std::fs::read_to_string(self.dir.join(format!("server-{n}.log"))).unwrap_or_default()
    }

    /// A client connected once a server answers.
    fn client(&self, timeout: Duration) -> CompletionClient {
        let mut c = CompletionClient::connect(&self.prefix, RUN, CELLS, timeout).unwrap();
        c.wait_for_server(Duration::from_secs(90))
            .unwrap_or_else(|e| panic!("no server: {e}\n{}", self.server_log(self.servers)));
        c
    }

    /// Map `seed`: blocks of labels 0..=39 and unknown (40), a pattern per seed.
    fn map(seed: u64) -> Vec<u8> {
        (0..CELLS * CELLS)
            .map(|i| {
                let (r, c) = ((i / CELLS) as u64 / 4, (i % CELLS) as u64 / 4);
                let h = (r * 31 + c * 17 + seed * 101) % 61;
                if h >= 40 { 40 } else { h as u8 }
            })
            .collect()
    }

    /// The server's answer to `map` must be the in-process completion, to 1e-5.
    fn check_answer(&self, map: &[u8], probs: &[f32], confidence: &[f32]) {
        let want = self.nets.complete(map, 1).unwrap();
        assert_eq!(probs.len(), want.probs.len());
        assert_eq!(confidence.len(), want.confidence.len());
        let worst = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0f32, f32::max)
        };
        assert!(worst(probs, &want.probs) <= 1e-5, "softmax differs");
        assert!(
            worst(confidence, &want.confidence) <= 1e-5,
            "confidence differs"
        );
    }

    /// SIGTERM (or SIGINT) server `i` and wait for it.
    fn stop(&mut self, i: usize, sig: &str) -> ExitStatus {
        signal(self.children[i].id(), sig);
        let status = self.children[i].wait().unwrap();
        self.watchdog.check();
        status
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
        let _ = remove_run_files(&self.prefix);
    }
}

#[test]
fn concurrent_clients_each_get_their_own_answer() {
    let mut run = Run::new("serve-concurrent");
    let server = run.spawn_server(4);
    let run_ref = &run;
    // Per client: (map, softmax, confidence) of each request.
    type Answers = Vec<(Vec<u8>, Vec<f32>, Vec<f32>)>;
    let results: Vec<Answers> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..4u64)
            .map(|c| {
                s.spawn(move || {
                    let mut client = run_ref.client(Duration::from_secs(30));
                    (0..3)
                        .map(|i| {
                            let map = Run::map(10 * c + i);
                            let out = client.request(&map, 1).unwrap();
                            (map, out.probs, out.confidence)
                        })
                        .collect()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for per_client in &results {
        for (map, probs, conf) in per_client {
            run.check_answer(map, probs, conf);
        }
    }
    assert_ne!(
        results[0][0].1, results[1][0].1,
        "different maps, different answers"
    );
    let status = run.stop(server, "TERM");
    assert!(status.success(), "{status}\n{}", run.server_log(1));
}

/// Requests the server completed so far, from its debug log ("batch served batch=N").
fn served(log: &str) -> usize {
    log.lines()
        .filter(|l| l.contains("batch served"))
        .filter_map(|l| l.split(" batch=").nth(1))
        .filter_map(|r| r.split_whitespace().next()?.parse::<usize>().ok())
        .sum()
}

#[test]
fn a_killed_client_does_not_take_the_server_down() {
    let mut run = Run::new("serve-killed");
    let server = run.spawn_server(4);
    // Kill client processes until one died with a request the server received but had not
    // answered: a victim that printed n answers had n + 1 answered (its start-up probe too),
    // so one more request served in its round was in flight when it died. Killed a few
    // milliseconds after its first answer (longer each round), when it is most likely
    // waiting for the next. At most 8 tries.
    let mut in_flight = false;
    for round in 0..8 {
        let before = served(&run.server_log(1));
        // A client process sending back-to-back requests, killed right after an answer (so
        // its next request is on its way or being computed).
        let mut victim = Command::new(bin_path("completion-server").unwrap())
            .args(["--threads", "1", "request", "--prefix", run.prefix.as_str()])
            .args([
                "--run",
                RUN,
                "--count",
                "100000",
                "--seed",
                &round.to_string(),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        run.watchdog.watch(&victim);
        let mut lines = BufReader::new(victim.stdout.take().unwrap()).lines();
        let first = lines.next().expect("the client printed nothing").unwrap();
        assert!(first.starts_with("answered 0"), "{first}");
        std::thread::sleep(Duration::from_millis(3 + 5 * round));
        victim.kill().unwrap();
        victim.wait().unwrap();
        run.watchdog.check();
        // Every answer the victim printed before it died (stdout is line-buffered).
        let printed = 1 + lines
            .map_while(Result::ok)
            .filter(|l| l.starts_with("answered"))
            .count();
        // Give the server time to finish the batch it may be computing.
        std::thread::sleep(Duration::from_millis(500));
        if served(&run.server_log(1)) - before > printed + 1 {
            in_flight = true;
            break;
        }
    }
    assert!(
        in_flight,
        "no client died with a request in flight:\n{}",
        run.server_log(1)
    );
    // The server still answers others correctly.
    let mut client = run.client(Duration::from_secs(30));
    for seed in [3, 4] {
        let map = Run::map(seed);
        let out = client.request(&map, 1).unwrap();
        run.check_answer(&map, &out.probs, &out.confidence);
    }
    assert!(
        run.children[server].try_wait().unwrap().is_none(),
        "the server exited:\n{}",
        run.server_log(1)
    );
    drop(client);
    let status = run.stop(server, "TERM");
    assert!(status.success(), "{status}\n{}", run.server_log(1));
}

#[test]
fn bad_requests_are_refused_and_the_server_lives() {
    let mut run = Run::new("serve-bad");
    let server = run.spawn_server(4);
    let mut client = run.client(Duration::from_secs(30));
    {
        let node = create_node(&run.prefix, "raw-client").unwrap();
        let service = open_completion_service(&node, RUN).unwrap();
        let raw = service
            .client_builder()
            .initial_max_slice_len(2 * CELLS * CELLS)
            .create()
            .unwrap();
        let good = Run::map(1);
        let mut label41 = good.clone();
        label41[4000] = 41;
        let cases: [(u32, u32, Vec<u8>, CompletionStatus, &str); 4] = [
            (
                9,
                64,
                good.clone(),
                CompletionStatus::BadVersion,
                "version 9",
            ),
            (
                1,
                32,
                vec![40; 32 * 32],
                CompletionStatus::WrongCells,
                "cells 32",
            ),
            (
                1,
                64,
                good[..4000].to_vec(),
                CompletionStatus::WrongSize,
                "4000 map bytes",
            ),
            (
                1,
                64,
                label41,
                CompletionStatus::BadLabel,
                "label 41 at cell 4000",
            ),
        ];
        for (seq, (version, cells, map, status, text)) in cases.into_iter().enumerate() {
            let mut req = raw.loan_slice_uninit(map.len()).unwrap();
            let h = req.user_header_mut();
            h.version = version;
            h.cells = cells;
            h.seq = seq as u64;
            let pending = req.write_from_slice(&map).send().unwrap();
            assert_eq!(pending.number_of_server_connections(), 1);
            let deadline = Instant::now() + Duration::from_secs(60);
            let resp = loop {
                if let Some(r) = pending.receive().unwrap() {
                    break r;
                }
                assert!(Instant::now() < deadline, "no answer to bad request {seq}");
                std::thread::sleep(Duration::from_millis(5));
            };
            let h = resp.user_header();
            assert_eq!(h.status, status as u32, "{}", h.error_text());
            assert_eq!((h.seq, h.cells), (seq as u64, 64));
            assert!(h.error_text().contains(text), "{}", h.error_text());
            assert!(resp.payload().is_empty());
        }
    }
    // Through the client: a label out of range is a refusal, not a retryable error.
    let mut bad = Run::map(2);
    bad[0] = 200;
    let err = client.request(&bad, 1).unwrap_err();
    assert!(!err.is_retryable(), "{err}");
    assert!(err.to_string().contains("label 200 at cell 0"), "{err}");
    // And the server still serves.
    let map = Run::map(2);
    let out = client.request(&map, 1).unwrap();
    run.check_answer(&map, &out.probs, &out.confidence);
    drop(client);
    let status = run.stop(server, "TERM");
    assert!(status.success(), "{status}\n{}", run.server_log(1));
    assert!(
        run.server_log(1).contains("refused=5"),
        "{}",
        run.server_log(1)
    );
}

#[test]
fn sigterm_and_sigint_stop_the_server_with_exit_code_0() {
    let mut run = Run::new("serve-signals");
    for (n, sig) in [(1, "TERM"), (2, "INT")] {
        let server = run.spawn_server(2);
        let mut client = run.client(Duration::from_secs(30));
        let map = Run::map(n);
        let out = client.request(&map, 1).unwrap();
        run.check_answer(&map, &out.probs, &out.confidence);
        let status = run.stop(server, sig);
        assert_eq!(
            status.code(),
            Some(0),
            "SIG{sig}: {status}\n{}",
            run.server_log(n as usize)
        );
        assert!(
            run.server_log(n as usize)
                .contains("completion server stopped")
        );
        // The client notices the server is gone and says so, retryably.
        let err = client.request(&map, 1).unwrap_err();
        assert!(err.is_retryable(), "{err}");
    }
    // With every process gone, the run's files can all be removed.
    run.children.clear();
    remove_run_files(&run.prefix).unwrap();
    assert!(run_files(&run.prefix).unwrap().is_empty());
}

#[test]
fn a_standalone_server_stopped_with_sigint_leaves_no_files_of_its_prefix() {
    let mut run = Run::new("serve-alone");
    let server = run.spawn_server(1);
    let t0 = Instant::now();
    while !run.server_log(1).contains("serving completions") {
        assert!(t0.elapsed() < WATCHDOG, "{}", run.server_log(1));
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(!run_files(&run.prefix).unwrap().is_empty());
    let status = run.stop(server, "INT");
    assert_eq!(status.code(), Some(0), "{}", run.server_log(1));
    let left = run_files(&run.prefix).unwrap();
    assert!(
        left.is_empty(),
        "left behind: {left:?}\n{}",
        run.server_log(1)
    );
}

#[test]
fn a_client_waits_for_a_restarted_server() {
    let mut run = Run::new("serve-restart");
    let first = run.spawn_server(2);
    let mut client = run.client(Duration::from_secs(5));
    let map = Run::map(7);
    client.request(&map, 1).unwrap();
    run.children[first].kill().unwrap();
    run.children[first].wait().unwrap();
    // The crashed server cannot answer: a retryable error (after the timeout at worst).
    let err = client.request(&map, 1).unwrap_err();
    assert!(err.is_retryable(), "{err}");
    run.spawn_server(2);
    let deadline = Instant::now() + Duration::from_secs(90);
    let out = loop {
        match client.request(&map, 1) {
            Ok(out) => break out,
            Err(e) if e.is_retryable() && Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(100));
            }
            Err(e) => panic!("{e}\n{}", run.server_log(2)),
        }
    };
    run.check_answer(&map, &out.probs, &out.confidence);
    drop(client);
    let status = run.stop(1, "TERM");
    assert!(status.success(), "{status}\n{}", run.server_log(2));
}

#[test]
fn guided_agents_walk_the_same_episodes_with_served_and_in_process_completions() {
    let mut run = Run::new("serve-guided");
    run.spawn_server(1);
    drop(run.client(Duration::from_secs(10)));
    let episodes = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/episodes/test.json");
    let eval = |out: &str, served: bool| -> String {
        let out = run.dir.join(out);
        let mut cmd = Command::new(bin_path("actor").unwrap());
        cmd.args([
            "eval",
            "--agent",
            "frontier-confidence",
            "--episodes",
            episodes,
        ])
        .arg("--out")
        .arg(&out)
        .args(["--limit", "2", "--width", "80", "--height", "60", "--quiet"])
        .args(["--max-steps", "60"]);
        if served {
            cmd.args(["--served-by", RUN, "--prefix", run.prefix.as_str()]);
        } else {
            cmd.arg("--completion").arg(&run.weights);
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read_to_string(out.join("results.jsonl")).unwrap()
    };
    let local = eval("local", false);
    let served = eval("served", true);
    run.watchdog.check();
    assert_eq!(local.lines().count(), 2);
    assert_eq!(local, served);
}
