//! `launch bench`: the distributed system's throughput on this machine, with the learner
//! training at the same time. One row per (completion mode × actor count): a `launch train`
//! run of the bench run file (default `configs/bench.toml`: realistic actors, a learner that
//! trains continuously once warm) with that many actors and `--actor-completion` mode, in
//! its own prefix and temporary run directory. Once every actor has stepped and the learner
//! has updated, and after a further warm-up, env steps/s (all actors), learner updates/s,
//! sampled transitions/s (updates/s × `learner.batch_size`: what the learner trains on) and
//! transitions received/s are measured from the processes' heartbeats (launch's
//! `progress.jsonl` and `processes.json`).
//!
//! During each measurement a transport probe ([`crate::probe`]) times one-way latencies of
//! the run's message sizes (completion request and response, transition, weights broadcast)
//! between two processes under the run's load; the processes' messages carry no send time
//! stamps, so this is the transport's share, not the queueing inside a busy learner. The IPC
//! share of a step is the probe's transport time per env step (the transition, plus the
//! completion request and response when the actors are served) over the measured time per
//! step. Prints markdown tables.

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
use crate::rundir::{ScratchDir, resolved_run_file, write_atomic};

/// Arguments of `launch bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Base run file (its actor count, budget and run name are replaced per row).
    #[arg(long, default_value = "configs/bench.toml")]
    pub run_file: PathBuf,
    /// Actor counts to measure (per completion mode).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    pub actors: Vec<usize>,
    /// Seconds measured per row.
    #[arg(long, default_value_t = 60.0, value_parser = sscnav_common::values::positive_f64)]
    pub seconds: f64,
    /// Seconds of warm-up after every actor has stepped and the learner has updated.
    #[arg(long, default_value_t = 10.0, value_parser = sscnav_common::values::non_negative_f64)]
    pub warmup: f64,
    /// Longest wait for a run to get going.
    #[arg(long, default_value_t = 600.0, value_parser = sscnav_common::values::positive_f64)]
    pub start_timeout: f64,
    /// Directory of the binaries (default: launch's own).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Keep the temporary run directories (their logs and JSONL files).
    #[arg(long)]
    pub keep: bool,
    /// Also write the tables to this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Where actors get completions (as `launch train --actor-completion`), a comma list:
    /// every mode is measured at every actor count, in this order.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "served,local"
    )]
    pub actor_completion: Vec<ActorCompletion>,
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
    /// Where the actors got completions; served: the completion request and response are
    /// part of every step's IPC.
    pub completion: ActorCompletion,
    /// The learner's batch size (`learner.batch_size`).
    pub batch_size: usize,
}

impl Row {
    /// Transitions the learner samples per second: updates/s × batch size.
    pub fn sampled_per_s(&self) -> f64 {
        self.updates_per_s * self.batch_size as f64
    }

    /// `actors` and the completion mode, e.g. `2 served`: the row's name.
    pub fn label(&self) -> String {
        format!("{} {}", self.actors, self.completion.as_str())
    }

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
        if self.completion == ActorCompletion::Served {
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

/// Measure one row: `actors` actors getting completions from `completion`.
fn measure(
    args: &Args,
    base: &RunFile,
    actors: usize,
    completion: ActorCompletion,
    scratch: &Path,
) -> anyhow::Result<Row> {
    let mode = completion.as_str();
    let tag = format!("{}{actors}", &mode[..1]);
    let mut rf = base.clone();
    rf.actors.count = actors;
    rf.learner.total_updates = u64::MAX / 4;
    rf.run.name = format!("bench-{mode}{actors}");
    let dir = scratch.join(format!("{mode}-{actors}"));
    std::fs::create_dir_all(&dir)?;
    let run_file = dir.join("run.toml");
    write_atomic(&run_file, &rf.to_toml())?;
    let run_dir = dir.join("run");
    let prefix = format!("bench{tag}-{}", std::process::id());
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
            "--actor-completion",
            mode,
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
                    "launch train with {actors} {mode} actors exited ({status}); see {}",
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
                    "{actors} {mode} actors did not all step (and the learner update) within {:.0} s; see {}",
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
            match probe(bytes, &format!("{tag}x{k}")) {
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
            completion,
            batch_size: rf.learner.batch_size,
        })
    })();
    interrupt(&child);
    let status = child.wait()?;
    if result.is_ok() && !status.success() {
        tracing::warn!("launch train with {actors} {mode} actors stopped with {status}");
    }
    result
}

/// The markdown tables of `rows`: throughput per row, then probe latencies. "vs 1st" is a
/// row's env steps/s over that of the first row with the same completion mode.
pub fn table(rows: &[Row]) -> String {
    let mut t = String::from(
        "| actors | completions | env steps/s | per actor | vs 1st | learner updates/s | sampled transitions/s | transitions received/s | lost | IPC share of a step | measured s |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let base = rows
            .iter()
            .find(|f| f.completion == r.completion)
            .map_or(0.0, |f| f.steps_per_s);
        t.push_str(&format!(
            "| {} | {} | {:.1} | {:.2} | {:.2}× | {:.3} | {:.1} | {:.1} | {} | {} | {:.0} |\n",
            r.actors,
            r.completion.as_str(),
            r.steps_per_s,
            r.steps_per_s / r.actors as f64,
            if base > 0.0 {
                r.steps_per_s / base
            } else {
                0.0
            },
            r.updates_per_s,
            r.sampled_per_s(),
            r.received_per_s,
            r.lost,
            r.ipc_share()
                .map(|x| format!("{:.3} %", 100.0 * x))
                .unwrap_or_else(|| "-".into()),
            r.seconds
        ));
    }
    t.push_str(
        "\nTransport probe, one-way latency between two processes under each row's load (µs, p50 / p99):\n\n| actors, completions |",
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
        t.push_str(&format!("| {} |", r.label()));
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
    let mut scratch = ScratchDir::new("sscnav-launch-bench")?;
    if args.actors.is_empty() || args.actor_completion.is_empty() {
        anyhow::bail!("--actors and --actor-completion need at least one value each");
    }
    if let Some(&n) = args
        .actors
        .iter()
        .find(|&&n| n == 0 || n > sscnav_common::ipc::services::MAX_ACTORS)
    {
        anyhow::bail!(
            "--actors {n}: expected 1..={}",
            sscnav_common::ipc::services::MAX_ACTORS
        );
    }
    let mut rows = Vec::new();
    let mut failure = None;
    'modes: for &mode in &args.actor_completion {
        for &n in &args.actors {
            tracing::info!(
                "measuring {n} actors, {} completions ({:.0} s + warm-up)",
                mode.as_str(),
                args.seconds
            );
            match measure(&args, &base, n, mode, scratch.path()) {
                Ok(r) => {
                    tracing::info!(
                        "{}: {:.1} env steps/s, {:.3} updates/s",
                        r.label(),
                        r.steps_per_s,
                        r.updates_per_s
                    );
                    rows.push(r);
                }
                Err(e) => {
                    failure = Some(e);
                    break 'modes;
                }
            }
        }
    }
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(0);
    let text = format!(
        "`launch bench` on {cores} cores, run file {} ({}×{} camera, preset {:?}, {}, learner batch {}, actors/learner/server threads {}/{}/{}), learner training throughout; {:.0} s measured per row after {:.0} s warm-up; sampled transitions/s = learner updates/s × batch:\n\n{}",
        args.run_file.display(),
        base.actors.camera_width,
        base.actors.camera_height,
        base.run.preset,
        base.run.variant.paper_name(),
        base.learner.batch_size,
        base.actors.threads,
        base.learner.threads,
        base.completion.threads,
        args.seconds,
        args.warmup,
        table(&rows)
    );
    println!("{text}");
    if args.keep {
        println!("run directories kept in {}", scratch.keep().display());
    } else if failure.is_some() {
        // The failed row's error points at its logs: they stay.
        eprintln!(
            "a row failed: its run directory (logs) is kept in {}",
            scratch.keep().display()
        );
    }
    if let Some(out) = &args.out {
        write_atomic(out, &text)?;
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(actors: usize, completion: ActorCompletion, steps_per_s: f64) -> Row {
        Row {
            actors,
            seconds: 20.0,
            steps_per_s,
            updates_per_s: 0.5,
            received_per_s: steps_per_s,
            lost: 0,
            latencies: vec![(
                TRANSITION.to_string(),
                Latency {
                    bytes: 100,
                    p50_us: 10.0,
                    p99_us: 20.0,
                    count: 200,
                },
            )],
            completion,
            batch_size: 32,
        }
    }

    #[test]
    fn the_table_has_a_row_per_mode_and_count_with_sampled_transitions() {
        let rows = [
            row(1, ActorCompletion::Served, 10.0),
            row(2, ActorCompletion::Served, 15.0),
            row(1, ActorCompletion::Local, 8.0),
            row(2, ActorCompletion::Local, 12.0),
        ];
        assert_eq!(rows[0].sampled_per_s(), 16.0);
        let t = table(&rows);
        assert!(t.contains("| sampled transitions/s |"), "{t}");
        assert!(
            t.contains("| 2 | served | 15.0 | 7.50 | 1.50× | 0.500 | 16.0 |"),
            "{t}"
        );
        // "vs 1st" is relative to the first row of the same completion mode.
        assert!(t.contains("| 2 | local | 12.0 | 6.00 | 1.50× |"), "{t}");
        assert!(t.contains("| 1 local | 10 / 20 |"), "{t}");
        // Served rows count the completion request and response, absent from the probe here.
        assert_eq!(rows[0].ipc_share(), None);
        assert!((rows[2].ipc_share().unwrap() - 10.0 / 125_000.0).abs() < 1e-12);
    }

    #[test]
    fn the_defaults_are_the_bench_run_file_1_2_4_actors_and_both_modes() {
        use clap::Parser;
        #[derive(Debug, clap::Parser)]
        struct Cli {
            #[command(flatten)]
            args: Args,
        }
        let a = Cli::parse_from(["bench"]).args;
        assert_eq!(a.run_file, PathBuf::from("configs/bench.toml"));
        assert_eq!(a.actors, vec![1, 2, 4]);
        assert_eq!(
            a.actor_completion,
            vec![ActorCompletion::Served, ActorCompletion::Local]
        );
        let a = Cli::parse_from(["bench", "--actor-completion", "local", "--actors", "2"]).args;
        assert_eq!(a.actor_completion, vec![ActorCompletion::Local]);
        assert_eq!(a.actors, vec![2]);
    }
}
