//! `actor demo`: the README's main job. The shipped SSCNav agent
//! (`weights/sscnav-default.safetensors`, greedy double-DQN policy over the spatial action
//! map with the shipped completion + confidence) on the test episodes, the baselines beside
//! it on the same episodes, their Table I rows side by side, and one episode's figures (the
//! path top-down and a GIF with the observed map, completion, confidence and Q values).
//!
//! Writes `OUT/<agent>/` (each agent's `actor eval` directory: `results.jsonl`, resumable,
//! `table.md`, `table.csv`), `OUT/table.md` (the rows side by side) and
//! `OUT/episode-<id>/` (`path.png`, `episode.gif`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Parser;

use crate::eval::table::Table;

/// Arguments of `actor demo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The SSCNav agent's Q weights.
    #[arg(long, default_value = "weights/sscnav-default.safetensors")]
    pub weights: PathBuf,
    /// Its run file (preset, variant, completion weights, camera, step limit).
    #[arg(long, default_value = "weights/sscnav-default.toml")]
    pub run_file: PathBuf,
    /// Episode file (JSON).
    #[arg(long, default_value = "data/episodes/test.json")]
    pub episodes: PathBuf,
    /// Output directory.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    /// Test-time ε of the SSCNav agent (a uniformly random action with this probability,
    /// seeded per episode: the DQN papers' evaluation ε, chosen on validation houses, where it
    /// beat the greedy policy at every snapshot tried); 0 is the greedy policy the paper
    /// evaluates.
    #[arg(long, default_value_t = 0.05, value_parser = sscnav_common::values::unit_f64)]
    pub epsilon: f64,
    /// Baselines beside it, comma-separated (none: empty).
    #[arg(long, value_delimiter = ',', default_value = "frontier")]
    pub beside: Vec<String>,
    /// The episode whose figures are drawn (id); default: the first episode of the file
    /// the SSCNav agent succeeds in, else the first.
    #[arg(long)]
    pub figure_episode: Option<String>,
    /// Only the first N episodes (a quick look).
    #[arg(long, value_parser = sscnav_common::values::positive_usize)]
    pub limit: Option<usize>,
    /// Step limit (default: the run file's).
    #[arg(long)]
    pub max_steps: Option<u32>,
    /// Worker threads of each evaluation (one house each at a time).
    #[arg(long, default_value_t = 2, value_parser = sscnav_common::values::positive_usize)]
    pub jobs: usize,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// The row name of the shipped agent.
const SSCNAV: &str = "sscnav";

/// Parse the arguments of another subcommand (its defaults included).
fn parse<T: clap::Args>(name: &str, argv: &[String]) -> anyhow::Result<T> {
    #[derive(Parser)]
    struct Wrap<T: clap::Args> {
        #[command(flatten)]
        inner: T,
    }
    let argv = std::iter::once(name.to_string()).chain(argv.iter().cloned());
    Ok(Wrap::<T>::try_parse_from(argv)
        .with_context(|| format!("arguments of {name}"))?
        .inner)
}

fn path_arg(p: &Path) -> String {
    p.display().to_string()
}

/// Run `actor demo`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let start = Instant::now();
    for (what, p) in [("weights", &args.weights), ("run file", &args.run_file)] {
        anyhow::ensure!(
            p.is_file(),
            "{}: no such file (the shipped SSCNav {what}; run from the repository root)",
            p.display()
        );
    }
    let mut common = vec![
        "--episodes".to_string(),
        path_arg(&args.episodes),
        "--jobs".into(),
        args.jobs.to_string(),
        // Camera and step limit: the run file's, for the baselines too.
        "--run-file".into(),
        path_arg(&args.run_file),
    ];
    if let Some(n) = args.limit {
        common.extend(["--limit".into(), n.to_string()]);
    }
    if let Some(n) = args.max_steps {
        common.extend(["--max-steps".into(), n.to_string()]);
    }
    if args.quiet {
        common.push("--quiet".into());
    }
    let agents: Vec<String> = std::iter::once(SSCNAV.to_string())
        .chain(args.beside.iter().filter(|b| !b.is_empty()).cloned())
        .collect();
    // Every option checked before the first episode: each evaluation's arguments, the
    // figure's episode among those evaluated.
    let mut evals = Vec::new();
    for agent in &agents {
        let out = args.out.join(agent);
        let mut argv = common.clone();
        argv.extend(["--out".into(), path_arg(&out), "--agent".into()]);
        if agent == SSCNAV {
            argv.extend([
                "dqn".into(),
                "--weights".into(),
                path_arg(&args.weights),
                format!("--epsilon={}", args.epsilon),
            ]);
        } else {
            if agent == "dqn" {
                anyhow::bail!("--beside {agent}: the trained agent is the demo's own row");
            }
            argv.push(agent.clone());
        }
        let eval_args: super::eval::Args = parse("eval", &argv)?;
        super::eval::check_args(&eval_args).with_context(|| {
            if agent == SSCNAV {
                "the SSCNav row".to_string()
            } else {
                format!("--beside {agent}")
            }
        })?;
        evals.push((agent, eval_args));
    }
    if let Some(id) = &args.figure_episode {
        let file = sscnav_common::task::EpisodeFile::load(&args.episodes)?;
        let n = args.limit.unwrap_or(usize::MAX).min(file.episodes.len());
        anyhow::ensure!(
            file.episodes[..n].iter().any(|e| &e.episode_id == id),
            "--figure-episode {id}: no such episode among the {n} evaluated of {}",
            args.episodes.display()
        );
    }
    let mut tables = Vec::new();
    let mut sscnav_results = Vec::new();
    for (agent, eval_args) in evals {
        tracing::info!("evaluating {agent} on {}", args.episodes.display());
        let (summary, _) =
            super::eval::evaluate_args(eval_args).with_context(|| format!("evaluating {agent}"))?;
        let mut table = summary.table;
        table.model = if agent == SSCNAV && args.epsilon > 0.0 {
            format!("{agent} (test ε {})", args.epsilon)
        } else {
            agent.clone()
        };
        if agent == SSCNAV {
            sscnav_results = summary.results;
        }
        tables.push(table);
    }
    let side = Table::side_by_side(&tables);
    let md = format!(
        "# The shipped SSCNav agent on {}{}\n\nWeights {} (run file {}), {}; success / SPL, \
         Avg over episodes with its bootstrap 95 % interval.\n\n{side}",
        sscnav_common::paths::shown(&args.episodes),
        args.limit
            .map_or(String::new(), |n| format!(" (first {n} episodes)")),
        sscnav_common::paths::shown(&args.weights),
        sscnav_common::paths::shown(&args.run_file),
        if args.epsilon > 0.0 {
            format!(
                "ε-greedy at test (ε = {}, seeded per episode)",
                args.epsilon
            )
        } else {
            "greedy".to_string()
        },
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let table_path = args.out.join("table.md");
    crate::eval::results::write_atomic(&table_path, &md)
        .with_context(|| format!("writing {}", table_path.display()))?;

    let figure = match &args.figure_episode {
        Some(id) => id.clone(),
        None => sscnav_results
            .iter()
            .find(|r| r.success)
            .or(sscnav_results.first())
            .map(|r| r.episode_id.clone())
            .context("no episodes were evaluated")?,
    };
    let fig_dir = args.out.join(format!("episode-{figure}"));
    let rf = sscnav_common::runfile::RunFile::load(&args.run_file)?;
    let mut argv = vec![
        "--agent".to_string(),
        "dqn".into(),
        "--weights".into(),
        path_arg(&args.weights),
        "--run-file".into(),
        path_arg(&args.run_file),
        "--episodes".into(),
        path_arg(&args.episodes),
        "--episode-id".into(),
        figure.clone(),
        "--out".into(),
        path_arg(&fig_dir),
        "--width".into(),
        rf.actors.camera_width.to_string(),
        "--height".into(),
        rf.actors.camera_height.to_string(),
        "--max-steps".into(),
        args.max_steps
            .unwrap_or(rf.actors.max_episode_steps)
            .to_string(),
        "--every".into(),
        "2".into(),
        format!("--epsilon={}", args.epsilon),
    ];
    // The semantics `actor eval` took from the run file (episode-view's default is gt).
    let semantics = super::eval::semantics_of(None, None, Some((&rf, args.run_file.as_path())));
    if let Some(w) = &semantics.weights {
        argv.extend([
            "--segmentation".into(),
            "estimated".into(),
            "--segmentation-weights".into(),
            path_arg(w),
        ]);
    }
    tracing::info!("drawing episode {figure}");
    super::episode_view::run(parse("episode-view", &argv)?)
        .with_context(|| format!("figures of episode {figure}"))?;

    println!("{side}");
    println!(
        "{} s; table in {}, each agent's results under {}/<agent>/, episode {figure}'s path \
         and GIF in {}",
        start.elapsed().as_secs_f64().round(),
        table_path.display(),
        args.out.display(),
        fig_dir.display()
    );
    Ok(())
}
