//! `launch validate RUNFILE [--run-dir D] [--watch] [--jobs N]`: evaluate the run's learner snapshots
//! on its validation episodes (the run file's `[validation]`), append them to the curve and
//! choose the best (see [`crate::validation`]). `--watch` keeps looking for new snapshots
//! until SIGINT / SIGTERM (how `launch train` runs it beside the learner).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use sscnav_common::runfile::RunFile;

use crate::rundir::{RunDir, absolute, resolved_run_file};

/// Arguments of `launch validate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run file (with a `[validation]` section).
    pub run_file: PathBuf,
    /// Run directory (default: runs/<run.name>).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Keep watching for new snapshots until stopped.
    #[arg(long)]
    pub watch: bool,
    /// Directory of the actor binary (default: launch's own).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Snapshots evaluated at once, each by its own 1-thread `actor eval` (a stopped run
    /// with several pending snapshots: one per core).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub jobs: u32,
}

/// Run `launch validate`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let rf = resolved_run_file(&RunFile::load(&args.run_file)?, &args.run_file)?;
    let Some(v) = &rf.validation else {
        anyhow::bail!(
            "{}: no [validation] section (episodes, every_updates, count, max_steps)",
            args.run_file.display()
        );
    };
    if !v.episodes.is_file() {
        anyhow::bail!(
            "{}: validation.episodes = {}: no such file",
            args.run_file.display(),
            v.episodes.display()
        );
    }
    let dir = RunDir::for_run(&rf, args.run_dir.as_deref());
    let vdir = crate::validation::validation_dir(&dir);
    std::fs::create_dir_all(&vdir).with_context(|| format!("creating {}", vdir.display()))?;
    // The evaluator reads the run file as resolved here (absolute paths).
    let config = absolute(&vdir.join("config.toml"))?;
    crate::rundir::write_atomic(&config, &rf.to_toml())?;
    crate::signals::install();
    let stop = || crate::signals::termination_requested() || sscnav_common::ipc::supervisor_gone();
    loop {
        let n = crate::validation::evaluate_pending(
            &rf,
            &config,
            &dir,
            args.bin_dir.as_deref(),
            args.jobs as usize,
            &stop,
        )?;
        if !args.watch {
            let points = crate::validation::curve(&dir);
            match crate::validation::best(&points) {
                Some(b) => println!(
                    "{} snapshot(s) evaluated now, {} on the curve; best: {} updates, success {:.3}, SPL {:.3} ({})",
                    n,
                    points.len(),
                    b.updates,
                    b.success,
                    b.spl,
                    b.snapshot.display()
                ),
                None => println!("no snapshot to evaluate yet in {}", dir.root().display()),
            }
            return Ok(());
        }
        if stop() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_secs(2));
    }
}
