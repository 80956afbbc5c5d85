//! `launch eval RUNFILE`: greedy evaluation of a run's Q-network on held-out episodes,
//! through the actor's evaluation runner (`actor eval --agent dqn`): the same `Env`, stop
//! checker and success rule as the baselines, results in `results.jsonl` (resumable) and
//! the paper's Table I format in `table.md` / `table.csv`.

use std::path::PathBuf;
use std::process::Command;

use anyhow::Context;
use sscnav_common::runfile::RunFile;

use crate::child::binary;
use crate::rundir::{RunDir, absolute, resolved_run_file};

/// Arguments of `launch eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run file of the trained run.
    pub run_file: PathBuf,
    /// Held-out episode file (default: the run file's houses.eval_episodes).
    #[arg(long)]
    pub episodes: Option<PathBuf>,
    /// Q-network weights (default: the run directory's learner checkpoint).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Output directory (default: <run dir>/eval-<episode file name>-u<updates of the
    /// weights> for a learner checkpoint, else eval-<episode file name>-<weights file name>;
    /// a rerun on the same weights resumes there).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run directory of the trained run (default: runs/<run.name>).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Only the first N episodes.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Compute threads of the evaluating actor.
    #[arg(long, default_value_t = 1)]
    pub eval_threads: usize,
    /// Directory of the actor binary (default: launch's own).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

/// `u<updates>` of a learner checkpoint (its metadata), else the weights file's stem: the
/// default output directory differs per weights, so evaluating a later checkpoint never
/// meets the earlier one's results (the actor would refuse to mix them).
fn weights_tag(weights: &std::path::Path) -> anyhow::Result<String> {
    let ck = sscnav_common::nets::checkpoint::read(weights)?;
    Ok(match ck.metadata.get("updates") {
        Some(u)
            if ck.metadata.get("format").map(String::as_str)
                == Some(sscnav_common::dqn::train::CHECKPOINT_FORMAT) =>
        {
            format!("u{u}")
        }
        _ => weights
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "weights".into()),
    })
}

/// Run `launch eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let rf = resolved_run_file(&RunFile::load(&args.run_file)?, &args.run_file)?;
    let dir = RunDir::for_run(&rf, args.run_dir.as_deref());
    let episodes = match &args.episodes {
        Some(e) => absolute(e)?,
        None => rf.houses.eval_episodes.clone(),
    };
    if !episodes.is_file() {
        anyhow::bail!("episode file {} not found", episodes.display());
    }
    let weights = match &args.weights {
        Some(w) => absolute(w)?,
        None => absolute(&dir.learner_checkpoint())?,
    };
    if !weights.is_file() {
        anyhow::bail!(
            "weights {} not found (train first with `launch train {}`, or pass --weights)",
            weights.display(),
            args.run_file.display()
        );
    }
    let stem = episodes
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "episodes".into());
    let out = match &args.out {
        Some(o) => o.clone(),
        None => dir
            .root()
            .join(format!("eval-{stem}-{}", weights_tag(&weights)?)),
    };
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    // The actor reads the run file as launch resolved it (absolute paths).
    let config = out.join("config.toml");
    crate::rundir::write_atomic(&config, &rf.to_toml())?;
    let actor = binary(args.bin_dir.as_deref(), "actor")?;
    let mut cmd = Command::new(&actor);
    cmd.arg("eval")
        .args(["--agent", "dqn", "--run-file"])
        .arg(&config)
        .arg("--weights")
        .arg(&weights)
        .arg("--episodes")
        .arg(&episodes)
        .arg("--out")
        .arg(&out)
        .args(["--threads", &args.eval_threads.to_string()])
        .env("RAYON_NUM_THREADS", args.eval_threads.to_string())
        // It dies with launch (see `sscnav_common::ipc::die_with_supervisor`).
        .env(
            sscnav_common::ipc::SUPERVISOR_PID_ENV,
            std::process::id().to_string(),
        );
    if let Some(n) = args.limit {
        cmd.args(["--limit", &n.to_string()]);
    }
    tracing::info!("{cmd:?}");
    let status = cmd
        .status()
        .with_context(|| format!("running {}", actor.display()))?;
    if !status.success() {
        anyhow::bail!("actor eval failed ({status})");
    }
    // The actor printed the table; say where it is and which variant it was.
    println!(
        "{} ({}) on {}: {}",
        rf.run.variant.paper_name(),
        weights.display(),
        episodes.display(),
        out.join("table.md").display()
    );
    Ok(())
}
