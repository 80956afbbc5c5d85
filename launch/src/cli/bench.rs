//! `launch bench`: the distributed system's throughput on this machine. For each actor
//! count, a fixed-length `launch train` run of the smoke run file (its own prefix and
//! temporary run directory): after a warm-up, env steps/s, learner updates/s and
//! transitions/s are measured from the processes' heartbeats (launch's `progress.jsonl` and
//! `processes.json`). During each measurement a transport probe ([`crate::probe`]) times
//! one-way latencies of the run's message sizes (completion request and response,
//! transition, weights broadcast) between two processes under the run's load; the
//! processes' messages carry no send time stamps, so this is the transport's share, not
//! the queueing inside a busy learner. The IPC share of a step is the probe's transport
//! time per env step (the transition, plus the completion request and response when the
//! actors are served) over the measured time per step.
//! Prints markdown tables.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use iceoryx2_bb_posix::process::{Process, ProcessId};
use iceoryx2_bb_posix::signal::Signal;
use sscnav_common::runfile::RunFile;

use crate::cli::train::ActorCompletion;
use crate::probe::Latency;
use crate::progress::{Sample, read_samples};
use crate::rundir::{absolute, resolved_run_file, write_atomic};

/// Arguments of `launch bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Base run file (its actor count and budget are replaced).
    #[arg(long, default_value = "configs/smoke.toml")]
    pub run_file: PathBuf,
    /// Actor counts to measure.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub actors: Vec<usize>,
    /// Seconds measured per actor count.
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// Seconds of warm-up after every actor has stepped and the learner has updated.
    #[arg(long, default_value_t = 10.0)]
    pub warmup: f64,
    /// Longest wait for a run to get going.
    #[arg(long, default_value_t = 600.0)]
    pub start_timeout: f64,
    /// Directory of the binaries (default: launch's own).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Keep the temporary run directories (their logs and JSONL files).
    #[arg(long)]
    pub keep: bool,
    /// Also write the table to this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Where actors get completions (as `launch train --actor-completion`).
    #[arg(long, value_enum, default_value_t = ActorCompletion::Served)]
    pub actor_completion: ActorCompletion,
}

/// One measured row.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Actor processes.
    pub actors: usize,
    /// Measured seconds.
    pub seconds: f64,
    /// Env steps per second, all actors.
    pub steps_per_s: f64,
    /// Learner updates per second.
    pub updates_per_s: f64,
    /// Transitions the learner received per second.
    pub received_per_s: f64,
    /// Transitions lost during the measurement.
    pub lost: u64,
    /// Probe latencies measured under this row's load.
    pub latencies: Vec<(String, Latency)>,
    /// Whether actors asked the completion server (its request and response are then part
    /// of every step's IPC).
    pub served: bool,
}

impl Row {
    /// Transport time per env step (one-way p50 of the transition, plus the completion
    /// request and response when served) over the time one actor spends per step.
    pub fn ipc_share(&self) -> Option<f64> {
        let get = |k: &str| {
            self.latencies
                .iter()
                .find(|(n, _)| n == k)
                .map(|(_, l)| l.p50_us)
        };
        let mut per_step_us = get(TRANSITION)?;
        if self.served {
            per_step_us += get(REQUEST)? + get(RESPONSE)?;
        }
        let step_us = 1e6 * self.actors as f64 / self.steps_per_s;
        (self.steps_per_s > 0.0).then(|| per_step_us / step_us)
    }
}

const REQUEST: &str = "completion request";
const RESPONSE: &str = "completion response";
const TRANSITION: &str = "transition";
const WEIGHTS: &str = "weights broadcast";

/// Messages per probe size.
const PROBE_MESSAGES: usize = 200;

/// The run's message sizes in bytes: `(name, bytes)`; the weights size comes from the
/// learner's latest broadcast when one arrives.
fn message_sizes(rf: &RunFile, weights: Option<usize>) -> Vec<(String, usize)> {
    use sscnav_common::ipc::actor_to_learner::TransitionHeader;
    use sscnav_common::ipc::actor_to_server::CompletionRequestHeader;
    use sscnav_common::ipc::server_to_actor::{CompletionResponseHeader, response_len};
    let cells = rf.map_cells();
    let mut v = vec![
        (
            REQUEST.to_string(),
            size_of::<CompletionRequestHeader>() + cells * cells,
        ),
        (
            RESPONSE.to_string(),
            size_of::<CompletionResponseHeader>() + 4 * response_len(cells),
        ),
        (
            TRANSITION.to_string(),
            size_of::<TransitionHeader>()
                + sscnav_common::dqn::state::state_len(cells, sscnav_common::dqn::state::TOP_K),
        ),
    ];
    if let Some(w) = weights {
        v.push((WEIGHTS.to_string(), w));
    }
    v
}

/// Bytes of the run's latest weights broadcast (header + blob), waiting up to `wait`.
fn weights_message_bytes(prefix: &str, run: &str, wait: Duration) -> Option<usize> {
    use sscnav_common::ipc::learner_to_actor::{WeightsHeader, weights_service};
    let prefix = sscnav_common::ipc::RunPrefix::new(prefix).ok()?;
    let node = sscnav_common::ipc::create_node(&prefix, "bench").ok()?;
    let service = weights_service(&node, run).ok()?;
    let sub = service.subscriber_builder().create().ok()?;
    let start = Instant::now();
    while start.elapsed() < wait {
        if let Ok(Some(sample)) = sub.receive() {
            return Some(size_of::<WeightsHeader>() + sample.payload().len());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    None
}

/// One-way latency of `bytes` against a freshly spawned echo process.
fn probe(bytes: usize, tag: &str) -> anyhow::Result<Latency> {
    let prefix = sscnav_common::ipc::RunPrefix::new(&format!("probe{tag}-{}", std::process::id()))?;
    let mut echo = Command::new(std::env::current_exe()?)
        .args(["bench-probe", "--prefix", prefix.as_str(), "--bytes"])
        .arg(bytes.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .context("spawning the probe's echo process")?;
    let result = crate::probe::measure(&prefix, bytes, PROBE_MESSAGES);
    if result.is_err() {
        let _ = echo.kill();
    }
    let _ = echo.wait();
    let _ = sscnav_common::ipc::remove_run_files(&prefix);
    result
}

fn interrupt(child: &Child) {
    let _ = Process::from_pid(ProcessId::new(child.id() as i32)).send_signal(Signal::Interrupt);
}

fn last_sample(dir: &Path) -> Option<Sample> {
    read_samples(&dir.join("progress.jsonl")).pop()
}

/// Whether `processes.json` shows `actors` distinct actor ids with env steps.
fn all_actors_stepping(run_dir: &Path, actors: usize) -> bool {
    let Ok(text) = std::fs::read_to_string(run_dir.join("processes.json")) else {
        return false;
    };
    let Ok(list) = serde_json::from_str::<Vec<serde_json::Value>>(&text) else {
        return false;
    };
    let ids: std::collections::BTreeSet<u64> = list
        .iter()
        .filter(|p| p["kind"] == "actor" && p["env_steps"].as_u64().unwrap_or(0) > 0)
        .filter_map(|p| p["id"].as_u64())
        .collect();
    ids.len() >= actors
}

/// Measure one actor count.
fn measure(args: &Args, base: &RunFile, actors: usize, scratch: &Path) -> anyhow::Result<Row> {
    let mut rf = base.clone();
    rf.actors.count = actors;
    rf.learner.total_updates = u64::MAX / 4;
    rf.run.name = format!("bench{actors}");
    let dir = scratch.join(format!("actors-{actors}"));
    std::fs::create_dir_all(&dir)?;
    let run_file = dir.join("run.toml");
    write_atomic(&run_file, &rf.to_toml())?;
    let run_dir = dir.join("run");
    let prefix = format!("bench{actors}-{}", std::process::id());
    let launch = std::env::current_exe().context("locating launch")?;
    let log = std::fs::File::create(dir.join("launch.log"))?;
    let mut cmd = Command::new(launch);
    cmd.arg("train")
        .arg(&run_file)
        .arg("--run-dir")
        .arg(&run_dir)
        .args([
            "--prefix",
            &prefix,
            "--quiet",
            "--no-plots",
            "--sample-s",
            "1",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::from(log.try_clone()?))
        .stderr(Stdio::from(log));
    if let Some(b) = &args.bin_dir {
        cmd.arg("--bin-dir").arg(b);
    }
    let mut child = cmd.spawn().context("spawning launch train")?;
    let result = (|| -> anyhow::Result<Row> {
        let start = Instant::now();
        loop {
            if let Some(status) = child.try_wait()? {
                anyhow::bail!(
                    "launch train with {actors} actors exited ({status}); see {}",
                    dir.display()
                );
            }
            if let Some(s) = last_sample(&run_dir)
                && s.from_heartbeats
                && s.updates > 0
                && all_actors_stepping(&run_dir, actors)
            {
                break;
            }
            if start.elapsed().as_secs_f64() > args.start_timeout {
                anyhow::bail!(
                    "{actors} actors did not all step within {:.0} s; see {}",
                    args.start_timeout,
                    dir.display()
                );
            }
            std::thread::sleep(Duration::from_millis(500));
        }
        std::thread::sleep(Duration::try_from_secs_f64(args.warmup)?);
        let a = last_sample(&run_dir).context("no progress sample")?;
        let window = Instant::now();
        // The transport probe runs inside the measured window, under the run's load.
        let weights = weights_message_bytes(&prefix, &rf.run.name, Duration::from_secs(10));
        let mut latencies = Vec::new();
        for (k, (name, bytes)) in message_sizes(&rf, weights).into_iter().enumerate() {
            match probe(bytes, &format!("{actors}x{k}")) {
                Ok(l) => latencies.push((name, l)),
                Err(e) => tracing::warn!("probe of {name} ({bytes} B): {e:#}"),
            }
        }
        let rest = Duration::try_from_secs_f64(args.seconds)?.saturating_sub(window.elapsed());
        std::thread::sleep(rest);
        let b = last_sample(&run_dir).context("no progress sample")?;
        let dt = (b.unix_s - a.unix_s).max(1e-6);
        Ok(Row {
            actors,
            seconds: dt,
            steps_per_s: b.env_steps.saturating_sub(a.env_steps) as f64 / dt,
            updates_per_s: b.updates.saturating_sub(a.updates) as f64 / dt,
            received_per_s: b
                .transitions_received
                .saturating_sub(a.transitions_received) as f64
                / dt,
            lost: b.transitions_lost.saturating_sub(a.transitions_lost),
            latencies,
            served: args.actor_completion == ActorCompletion::Served,
        })
    })();
    interrupt(&child);
    let status = child.wait()?;
    if result.is_ok() && !status.success() {
        tracing::warn!("launch train with {actors} actors stopped with {status}");
    }
    result
}

/// The markdown tables of `rows`: throughput per actor count, then probe latencies.
pub fn table(rows: &[Row]) -> String {
    let base = rows.first().map(|r| r.steps_per_s).unwrap_or(0.0);
    let mut t = String::from(
        "| actors | env steps/s | per actor | vs 1st row | learner updates/s | transitions received/s | lost | IPC share of a step | measured s |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        t.push_str(&format!(
            "| {} | {:.1} | {:.2} | {:.2}× | {:.2} | {:.1} | {} | {} | {:.0} |\n",
            r.actors,
            r.steps_per_s,
            r.steps_per_s / r.actors as f64,
            if base > 0.0 {
                r.steps_per_s / base
            } else {
                0.0
            },
            r.updates_per_s,
            r.received_per_s,
            r.lost,
            r.ipc_share()
                .map(|x| format!("{:.3} %", 100.0 * x))
                .unwrap_or_else(|| "-".into()),
            r.seconds
        ));
    }
    t.push_str(
        "\nTransport probe, one-way latency between two processes under each row's load (µs, p50 / p99):\n\n| actors |",
    );
    let names: Vec<String> = rows
        .iter()
        .flat_map(|r| {
            r.latencies
                .iter()
                .map(|(n, l)| format!("{n} ({} B)", l.bytes))
        })
        .fold(Vec::new(), |mut v, n| {
            if !v.contains(&n) {
                v.push(n);
            }
            v
        });
    for n in &names {
        t.push_str(&format!(" {n} |"));
    }
    t.push_str("\n|---|");
    t.push_str(&"---|".repeat(names.len()));
    t.push('\n');
    for r in rows {
        t.push_str(&format!("| {} |", r.actors));
        for n in &names {
            let cell = r
                .latencies
                .iter()
                .find(|(name, l)| &format!("{name} ({} B)", l.bytes) == n)
                .map(|(_, l)| format!(" {:.0} / {:.0} |", l.p50_us, l.p99_us))
                .unwrap_or_else(|| " - |".into());
            t.push_str(&cell);
        }
        t.push('\n');
    }
    t
}

/// Run `launch bench`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let base = resolved_run_file(&RunFile::load(&args.run_file)?, &args.run_file)?;
    if !base.completion.weights.is_file() {
        anyhow::bail!(
            "{}: completion.weights = {}: no such file",
            args.run_file.display(),
            base.completion.weights.display()
        );
    }
    let scratch = absolute(
        &std::env::temp_dir().join(format!("sscnav-launch-bench-{}", std::process::id())),
    )?;
    let mut rows = Vec::new();
    let mut failure = None;
    for &n in &args.actors {
        tracing::info!("measuring {n} actors ({:.0} s + warm-up)", args.seconds);
        match measure(&args, &base, n, &scratch) {
            Ok(r) => {
                tracing::info!("{n} actors: {:.1} env steps/s", r.steps_per_s);
                rows.push(r);
            }
            Err(e) => {
                failure = Some(e);
                break;
            }
        }
    }
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(0);
    let text = format!(
        "`launch bench` on {cores} cores, run file {} ({}×{} camera, preset {:?}, completions {}), {:.0} s measured per row after {:.0} s warm-up:\n\n{}",
        args.run_file.display(),
        base.actors.camera_width,
        base.actors.camera_height,
        base.run.preset,
        args.actor_completion.as_str(),
        args.seconds,
        args.warmup,
        table(&rows)
    );
    println!("{text}");
    if let Some(out) = &args.out {
        std::fs::write(out, &text).with_context(|| format!("writing {}", out.display()))?;
    }
    if args.keep {
        println!("run directories kept in {}", scratch.display());
    } else {
        let _ = std::fs::remove_dir_all(&scratch);
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
