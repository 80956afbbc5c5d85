//! `launch status RUNDIR`: a run's progress and process history from its files.

use std::collections::BTreeMap;
use std::path::PathBuf;

use crate::events::read_events;
use crate::progress::{read_samples, status_line};
use crate::rundir::{RunDir, launch_alive};

/// Arguments of `launch status`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run directory.
    pub run_dir: PathBuf,
}

/// Run `launch status`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let dir = RunDir::new(&args.run_dir);
    if !dir.config().is_file() {
        anyhow::bail!(
            "{} is not a run directory (no config.toml)",
            dir.root().display()
        );
    }
    let rf = sscnav_common::runfile::RunFile::load(&dir.config())?;
    let owner = std::fs::read_to_string(dir.pid_file())
        .ok()
        .and_then(|t| t.trim().parse::<u32>().ok())
        .filter(|&pid| launch_alive(pid));
    println!(
        "run {} ({} actors, {} updates budget): {}",
        rf.run.name,
        rf.actors.count,
        rf.learner.total_updates,
        match owner {
            Some(pid) => format!("running (launch pid {pid})"),
            None => "not running".into(),
        }
    );
    match read_samples(&dir.progress()).last() {
        Some(s) => println!(
            "latest: {} ({:.0} % of the update budget)",
            status_line(s),
            100.0 * s.updates as f64 / rf.learner.total_updates.max(1) as f64
        ),
        None => println!("no progress samples yet"),
    }
    let events = read_events(&dir.events()).unwrap_or_default();
    let launches = events.iter().filter(|e| e["event"] == "launch").count();
    let mut spawns: BTreeMap<String, (u64, String)> = BTreeMap::new();
    for e in &events {
        let Some(p) = e.get("process").and_then(|p| p.as_str()) else {
            continue;
        };
        let entry = spawns.entry(p.to_string()).or_default();
        match e["event"].as_str() {
            Some("spawn") => entry.0 += 1,
            Some("exit") => {
                entry.1 = match (e.get("code"), e.get("signal_name")) {
                    (Some(c), _) => format!("exit code {c}"),
                    (None, Some(s)) => s.as_str().unwrap_or("signal").to_string(),
                    _ => "exited".into(),
                }
            }
            _ => {}
        }
    }
    println!("{launches} launches; processes (spawns, last exit):");
    for (p, (n, last)) in spawns {
        println!(
            "  {p:<18} {n:>3}  {}",
            if last.is_empty() { "-" } else { &last }
        );
    }
    println!(
        "learner checkpoint: {}",
        if dir.learner_checkpoint().is_file() {
            dir.learner_checkpoint().display().to_string()
        } else {
            "none yet".into()
        }
    );
    Ok(())
}
