//! `launch bench-bridge`: transitions through the bridge between hosts at the real message
//! size, beside the same-host path. One process publishes real compact states (from `actor
//! bench run --save-states`) as transitions into one iceoryx2 prefix, as an actor does, and
//! a thread of it receives them from another prefix, as the learner does; between the two
//! prefixes run the two real bridges (`launch bridge`, head and actor side) over Zenoh on
//! 127.0.0.1. Rows: the same-host path (one prefix, no bridge), the bridge over TCP, the
//! bridge with Zenoh's link compression, the bridge over mutual TLS (the cost of encryption). Per row: latency p50 / p99 of paced messages (200/s), then
//! messages/s and MB/s flat out with the loss, and the loopback bytes per message (what
//! compression buys on the wire), beside the LZ4 ratio of the states themselves.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use iceoryx2::port::update_connections::UpdateConnections;
use sscnav_common::dqn::state::{TOP_K, state_len};
use sscnav_common::ipc::actor_to_learner::{
    TRANSITION_LAYOUT_VERSION, TransitionHeader, transitions_service, wake_service,
};
use sscnav_common::ipc::services::Channel;
use sscnav_common::ipc::{RunPrefix, create_node, remove_run_files};

use crate::child::binary;

/// Arguments of `launch bench-bridge`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Compact states to send (`actor bench run --save-states FILE`; default: made now from
    /// 3 test episodes with the committed completion weights).
    #[arg(long)]
    pub states: Option<PathBuf>,
    /// Map cells of the states (64: default preset).
    #[arg(long, default_value_t = 64, value_parser = sscnav_common::values::positive_usize)]
    pub cells: usize,
    /// Seconds of flat-out sending per row.
    #[arg(long, default_value_t = 5.0, value_parser = sscnav_common::values::positive_f64)]
    pub seconds: f64,
    /// Paced messages per row for the latency.
    #[arg(long, default_value_t = 1000, value_parser = sscnav_common::values::positive_usize)]
    pub latency_messages: usize,
    /// Directory of the actor binary (default: launch's own).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Also write the table to FILE.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Most messages one row sends (the send-time table's size).
const MAX_MESSAGES: usize = 1 << 21;

struct Row {
    path: &'static str,
    sent_per_s: f64,
    received_per_s: f64,
    mb_per_s: f64,
    lost_pct: f64,
    p50_ms: f64,
    p99_ms: f64,
    wire_bytes: Option<f64>,
}

/// Bytes sent on the loopback interface so far (`/proc/net/dev`).
fn loopback_tx_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/net/dev").ok()?;
    let line = text.lines().find(|l| l.trim_start().starts_with("lo:"))?;
    let fields: Vec<&str> = line.split(':').nth(1)?.split_whitespace().collect();
    fields.get(8)?.parse().ok()
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// The receiving side: a thread with its own node on `prefix`, recording (seq, latency).
fn receiver(
    prefix: RunPrefix,
    run: String,
    sent_ns: Arc<Vec<AtomicU64>>,
    t0: Instant,
    stop: Arc<AtomicBool>,
    received: Arc<AtomicU64>,
) -> std::thread::JoinHandle<anyhow::Result<Vec<(u64, f64)>>> {
    std::thread::spawn(move || {
        let node = create_node(&prefix, "bench-receiver")?;
        let sub = transitions_service(&node, &run)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("creating the bench subscriber: {e:?}"))?;
        let mut out = Vec::new();
        let mut last_update = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            let mut any = false;
            while let Some(s) = sub
                .receive()
                .map_err(|e| anyhow::anyhow!("receiving: {e:?}"))?
            {
                let now = t0.elapsed().as_nanos() as u64;
                let seq = s.user_header().seq;
                let sent = sent_ns
                    .get(seq as usize)
                    .map_or(0, |a| a.load(Ordering::Acquire));
                out.push((seq, (now.saturating_sub(sent)) as f64 * 1e-6));
                received.fetch_add(1, Ordering::Relaxed);
                any = true;
            }
            if last_update.elapsed() > Duration::from_millis(200) {
                let _ = sub.update_connections();
                last_update = Instant::now();
            }
            if !any {
                std::thread::sleep(Duration::from_micros(50));
            }
        }
        Ok(out)
    })
}

struct Bridges(Vec<Child>);

impl Drop for Bridges {
    fn drop(&mut self) {
        for c in &mut self.0 {
            crate::child::send_signal(c, iceoryx2_bb_posix::signal::Signal::Terminate);
        }
        for c in &mut self.0 {
            let _ = c.wait();
        }
    }
}

fn spawn_bridge(
    side: &str,
    run: &str,
    prefix: &RunPrefix,
    endpoint: &str,
    auth: &crate::bridge::Auth,
    compression: bool,
    log: &std::path::Path,
) -> anyhow::Result<Child> {
    let mut cmd = Command::new(std::env::current_exe()?);
    cmd.args([
        "bridge",
        "--side",
        side,
        "--run",
        run,
        "--prefix",
        prefix.as_str(),
    ])
    .args(["--endpoint", endpoint])
    .arg(match auth {
        crate::bridge::Auth::Password(_) => "--credentials",
        crate::bridge::Auth::Certificates(_) => "--certs",
    })
    .arg(auth.path())
    .env("RAYON_NUM_THREADS", "1")
    .env("ZENOH_RUNTIME", crate::bridge::ZENOH_RUNTIME)
    .stdin(Stdio::null())
    .stdout(Stdio::from(std::fs::File::create(log)?))
    .stderr(Stdio::from(
        std::fs::File::options().append(true).open(log)?,
    ));
    if compression {
        cmd.arg("--compression");
    }
    cmd.spawn()
        .with_context(|| format!("spawning the {side} bridge"))
}

/// One row: send over `from` → receive on `to` (the same prefix: the same-host path).
fn measure(
    path: &'static str,
    from: &RunPrefix,
    to: &RunPrefix,
    run: &str,
    states: &[(u8, &[u8])],
    cells: usize,
    args: &Args,
) -> anyhow::Result<Row> {
    let sent_ns: Arc<Vec<AtomicU64>> =
        Arc::new((0..MAX_MESSAGES).map(|_| AtomicU64::new(0)).collect());
    let t0 = Instant::now();
    let stop = Arc::new(AtomicBool::new(false));
    let received = Arc::new(AtomicU64::new(0));
    let rx = receiver(
        to.clone(),
        run.to_string(),
        Arc::clone(&sent_ns),
        t0,
        Arc::clone(&stop),
        Arc::clone(&received),
    );
    let node = create_node(from, "bench-sender")?;
    let publisher = transitions_service(&node, run)?
        .publisher_builder()
        .initial_max_slice_len(states[0].1.len())
        .create()
        .map_err(|e| anyhow::anyhow!("creating the bench publisher: {e:?}"))?;
    let wake = wake_service(&node, run, Channel::TransitionsWake)?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("creating the bench notifier: {e:?}"))?;
    let mut seq = 0u64;
    let send = |seq: u64| -> anyhow::Result<()> {
        let (goal, bytes) = states[seq as usize % states.len()];
        let mut sample = publisher
            .loan_slice_uninit(bytes.len())
            .map_err(|e| anyhow::anyhow!("loaning: {e:?}"))?;
        *sample.user_header_mut() = TransitionHeader {
            layout_version: TRANSITION_LAYOUT_VERSION,
            actor_id: 0,
            seq,
            cells: cells as u16,
            goal,
            top_k: TOP_K as u8,
            payload_len: bytes.len() as u32,
            ..Default::default()
        };
        if let Some(a) = sent_ns.get(seq as usize) {
            a.store(t0.elapsed().as_nanos() as u64, Ordering::Release);
        }
        sample
            .write_from_slice(bytes)
            .send()
            .map_err(|e| anyhow::anyhow!("sending: {e:?}"))?;
        let _ = wake.notify();
        Ok(())
    };
    // Connected: probes until one arrives (the bridges need their links first).
    let ready = Instant::now();
    while received.load(Ordering::Relaxed) == 0 {
        anyhow::ensure!(
            ready.elapsed() < Duration::from_secs(30),
            "{path}: no message arrived within 30 s"
        );
        let _ = publisher.update_connections();
        send(seq)?;
        seq += 1;
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let first_paced = seq;
    for _ in 0..args.latency_messages {
        send(seq)?;
        seq += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(500));
    let first_flat = seq;
    let lo0 = loopback_tx_bytes();
    let got0 = received.load(Ordering::Relaxed);
    let t = Instant::now();
    while t.elapsed().as_secs_f64() < args.seconds && (seq as usize) < MAX_MESSAGES {
        send(seq)?;
        seq += 1;
    }
    let send_s = t.elapsed().as_secs_f64();
    let sent = seq - first_flat;
    // Whatever is still in flight arrives within this.
    std::thread::sleep(Duration::from_millis(1000));
    let got = received.load(Ordering::Relaxed) - got0;
    let lo1 = loopback_tx_bytes();
    stop.store(true, Ordering::Relaxed);
    let seen = rx
        .join()
        .map_err(|_| anyhow::anyhow!("the receiver panicked"))??;
    let mut lat: Vec<f64> = seen
        .iter()
        .filter(|(s, _)| (first_paced..first_flat).contains(s))
        .map(|&(_, l)| l)
        .collect();
    lat.sort_by(f64::total_cmp);
    let msg_bytes = (72 + states[0].1.len()) as f64;
    let wire = match (lo0, lo1, from == to) {
        (Some(a), Some(b), false) if got > 0 => Some(b.saturating_sub(a) as f64 / got as f64),
        _ => None,
    };
    Ok(Row {
        path,
        sent_per_s: sent as f64 / send_s,
        received_per_s: got as f64 / send_s,
        mb_per_s: got as f64 * msg_bytes / send_s / 1e6,
        lost_pct: 100.0 * (sent.saturating_sub(got)) as f64 / sent.max(1) as f64,
        p50_ms: percentile(&lat, 0.5),
        p99_ms: percentile(&lat, 0.99),
        wire_bytes: wire,
    })
}

/// Run the benchmark and print its table.
pub fn run(args: Args) -> anyhow::Result<()> {
    let scratch = crate::rundir::ScratchDir::new("sscnav-bench-bridge")?;
    let tmp = scratch.path().to_path_buf();
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let states_file = match &args.states {
        Some(p) => p.clone(),
        None => {
            let p = tmp.join("states.bin");
            tracing::info!("making real compact states with `actor bench run --save-states`");
            let status = Command::new(binary(args.bin_dir.as_deref(), "actor")?)
                .args([
                    "bench",
                    "run",
                    "--count",
                    "3",
                    "--steps",
                    "40",
                    "--updates",
                    "1",
                    "--save-states",
                ])
                .arg(&p)
                .env("RAYON_NUM_THREADS", "1")
                .stdout(Stdio::null())
                .status()
                .context("running actor bench run")?;
            anyhow::ensure!(
                status.success(),
                "actor bench run --save-states failed ({status})"
            );
            p
        }
    };
    let bytes = std::fs::read(&states_file)
        .with_context(|| format!("reading {}", states_file.display()))?;
    let rec = 1 + state_len(args.cells, TOP_K);
    anyhow::ensure!(
        !bytes.is_empty() && bytes.len() % rec == 0,
        "{}: {} bytes is not a whole number of {}-byte records (goal + state of {} cells)",
        states_file.display(),
        bytes.len(),
        rec,
        args.cells
    );
    let states: Vec<(u8, &[u8])> = bytes.chunks(rec).map(|r| (r[0], &r[1..])).collect();
    let raw: usize = states.iter().map(|s| s.1.len()).sum();
    let lz4: usize = states
        .iter()
        .map(|s| lz4_flex::block::compress(s.1).len())
        .sum();

    let run = "benchbridge";
    let cred = tmp.join("credentials");
    crate::bridge::credentials::make_if_missing(&cred, run)?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let mut rows = Vec::new();
    let same = RunPrefix::unique("bbsame");
    rows.push(measure(
        "same host (iceoryx2)",
        &same,
        &same,
        run,
        &states,
        args.cells,
        &args,
    ));
    let _ = remove_run_files(&same);
    // TLS: the run's authority, the head's certificate for 127.0.0.1, one actor host's.
    let tls_head = tmp.join("tls-head");
    crate::bridge::tls::prepare_head(&tls_head, run, &["127.0.0.1".into()])?;
    let tls_actors = tmp.join("tls-actors");
    crate::bridge::tls::issue_host(&tls_head, "bench", 1, &tls_actors)?;
    let password = crate::bridge::Auth::Password(cred.clone());
    let (head_certs, actor_certs) = (
        crate::bridge::Auth::Certificates(tls_head),
        crate::bridge::Auth::Certificates(tls_actors),
    );
    for (path, transport, compression, (head_auth, actors_auth)) in [
        (
            "bridge (Zenoh, TCP 127.0.0.1)",
            "tcp",
            false,
            (&password, &password),
        ),
        ("bridge + compression", "tcp", true, (&password, &password)),
        (
            "bridge (Zenoh, mutual TLS 127.0.0.1)",
            "tls",
            false,
            (&head_certs, &actor_certs),
        ),
    ] {
        let head = RunPrefix::unique("bbhead");
        let actors = RunPrefix::unique("bbactors");
        let endpoint = format!("{transport}/127.0.0.1:{port}");
        let bridges = Bridges(vec![spawn_bridge(
            "head",
            run,
            &head,
            &endpoint,
            head_auth,
            compression,
            &tmp.join("head.log"),
        )?]);
        std::thread::sleep(Duration::from_millis(800));
        let mut bridges = bridges;
        bridges.0.push(spawn_bridge(
            "actors",
            run,
            &actors,
            &endpoint,
            actors_auth,
            compression,
            &tmp.join("actors.log"),
        )?);
        rows.push(measure(
            path, &actors, &head, run, &states, args.cells, &args,
        ));
        drop(bridges);
        let _ = remove_run_files(&head);
        let _ = remove_run_files(&actors);
    }
    let mut table = format!(
        "# Transitions through the bridge, {} cells (message {} bytes: 72-byte header + compact state), {} real states; LZ4 of the states alone: {:.1} % of their bytes\n\n",
        args.cells,
        72 + states[0].1.len(),
        states.len(),
        100.0 * lz4 as f64 / raw as f64
    );
    table.push_str("| path | latency p50 ms | p99 ms | sent / s | received / s | MB/s received | lost | loopback bytes / message |\n|---|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in rows {
        match r {
            Ok(r) => table.push_str(&format!(
                "| {} | {:.3} | {:.3} | {:.0} | {:.0} | {:.1} | {:.1} % | {} |\n",
                r.path,
                r.p50_ms,
                r.p99_ms,
                r.sent_per_s,
                r.received_per_s,
                r.mb_per_s,
                r.lost_pct,
                r.wire_bytes.map_or("–".into(), |b| format!("{b:.0}"))
            )),
            Err(e) => table.push_str(&format!("| failed: {e:#} |||||||\n")),
        }
    }
    println!("{table}");
    if let Some(p) = &args.out {
        crate::rundir::write_atomic(p, &table)?;
    }
    Ok(())
}
