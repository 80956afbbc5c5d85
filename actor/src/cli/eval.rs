//! `actor eval`: run an agent on every episode of a file; per-episode results
//! (`results.jsonl`, resumable) and the Table I summary (`table.md`, `table.csv`).

use super::guide_args::GuideArgs;
use crate::agents::dqn::DqnSpec;
use crate::eval::semantics::SemanticsSpec;
use crate::eval::{EvalConfig, EvalError, EvalSummary, evaluate, evaluate_with};
use sscnav_common::segmentation::Segmentation;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `actor eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Agent: random, frontier, oracle, frontier-completion, frontier-confidence,
    /// frontier-binary (completion-guided frontiers: the --completion / --served-by and
    /// --guide-* options), or dqn (needs --weights and --run-file).
    #[arg(long)]
    pub agent: String,
    /// Options of the completion-guided agents.
    #[command(flatten)]
    pub guide: GuideArgs,
    /// dqn: Q weights (a learner checkpoint or a Q weights file).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// dqn: the run file (preset, variant, completion weights; also the default camera size
    /// and step limit).
    #[arg(long)]
    pub run_file: Option<PathBuf>,
    /// dqn: test-time ε (a uniformly random action with this probability, seeded per
    /// episode); 0, the default, is the greedy policy.
    #[arg(long, default_value_t = 0.0, value_parser = sscnav_common::values::unit_f64)]
    pub epsilon: f64,
    /// Episode file (JSON).
    #[arg(long)]
    pub episodes: PathBuf,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Only the first N episodes.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Run seed (the agents' random choices).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Camera width (default: the run file's, else 160).
    #[arg(long)]
    pub width: Option<usize>,
    /// Camera height (default: the run file's, else 120).
    #[arg(long)]
    pub height: Option<usize>,
    /// Step limit (default: the run file's, else 500).
    #[arg(long)]
    pub max_steps: Option<u32>,
    /// Per-pixel semantics of the agent and the stop checker: gt (ground truth, G+) or
    /// estimated (the segmentation network of --segmentation-weights). Default: the run
    /// file's `run.segmentation`, else gt.
    #[arg(long)]
    pub segmentation: Option<Segmentation>,
    /// The segmentation network for `estimated` (default: the run file's
    /// `run.segmentation_weights`, else weights/segmentation-default.safetensors).
    #[arg(long)]
    pub segmentation_weights: Option<PathBuf>,
    /// Worker threads (one house each at a time).
    #[arg(long, default_value_t = 1, value_parser = sscnav_common::values::positive_usize)]
    pub jobs: usize,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The segmentation network `estimated` uses when nothing else names one.
pub const DEFAULT_SEGMENTATION_WEIGHTS: &str = "weights/segmentation-default.safetensors";

/// The DQN agent's results depend on its weights and run file (their contents'
/// fingerprints), the guided agents' on their parameters and networks; empty for the other
/// agents.
fn dqn_identity(args: &Args) -> anyhow::Result<String> {
    if let Some(kind) = GuideArgs::guidance(&args.agent) {
        return args.guide.identity(kind);
    }
    if args.agent != "dqn" {
        return Ok(String::new());
    }
    let mut parts = Vec::new();
    for path in [&args.weights, &args.run_file].into_iter().flatten() {
        let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        parts.push(crate::eval::fingerprint(&bytes));
    }
    if args.epsilon > 0.0 {
        parts.push(format!("epsilon={}", args.epsilon));
    }
    Ok(parts.join("+"))
}

/// Run `actor eval`: evaluate, then print the table and the stop checker's record.
pub fn run(args: Args) -> anyhow::Result<()> {
    let start = Instant::now();
    // Started by a report (or another supervisor): die with it, never write on alone.
    if sscnav_common::ipc::die_with_supervisor() {
        anyhow::bail!("the process that started this evaluation has ended: not starting");
    }
    let guide = args.guide.clone();
    let evaluated = evaluate_args(args);
    // Every node of this process is dropped by now (the agents lived in `evaluate_args`).
    guide.clean_up_served();
    let (summary, out) = evaluated?;
    println!("{}", summary.table.markdown());
    let (stops, false_stops) = crate::eval::results::false_stops(&summary.results);
    println!(
        "stop checker: ended {stops} episodes, {false_stops} of them short of success (false-stop rate {:.3})",
        false_stops as f64 / stops.max(1) as f64
    );
    println!(
        "{} episodes ({} resumed from {}), {:.1} s; results in {}",
        summary.results.len(),
        summary.resumed,
        out.join("results.jsonl").display(),
        start.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

/// The semantics an evaluation runs with: the flags where given, else the run file's
/// (`run.segmentation`, `run.segmentation_weights` resolved against the file), else ground
/// truth and [`DEFAULT_SEGMENTATION_WEIGHTS`].
pub fn semantics_of(
    kind: Option<Segmentation>,
    weights: Option<PathBuf>,
    run_file: Option<(&sscnav_common::runfile::RunFile, &std::path::Path)>,
) -> SemanticsSpec {
    SemanticsSpec::new(
        kind.or(run_file.map(|(r, _)| r.run.segmentation))
            .unwrap_or_default(),
        weights
            .or(run_file.and_then(|(r, path)| {
                r.run
                    .segmentation_weights
                    .as_ref()
                    .map(|w| r.resolve(path, w))
            }))
            .unwrap_or_else(|| PathBuf::from(DEFAULT_SEGMENTATION_WEIGHTS)),
    )
}

/// Refuse an agent name that is none of [`crate::agents::EVAL_AGENTS`] (naming every valid
/// one), the options of `dqn_only` that were given (`(flag, given)`) when the agent is not
/// `dqn`, and guide options the agent does not use.
pub fn check_agent_options(
    agent: &str,
    guide: &GuideArgs,
    dqn_only: &[(&str, bool)],
) -> anyhow::Result<()> {
    if !crate::agents::EVAL_AGENTS.contains(&agent) {
        anyhow::bail!(
            "unknown agent '{agent}', expected one of: {}",
            crate::agents::EVAL_AGENTS.join(", ")
        );
    }
    if agent != "dqn"
        && let Some((name, _)) = dqn_only.iter().find(|(_, given)| *given)
    {
        anyhow::bail!("{name} is for --agent dqn (not {agent}): leave it out");
    }
    guide.check_used_by(agent)
}

/// Refuse what `actor eval` would not use or could not run, before anything is read: an
/// unknown agent (naming every valid one), options the agent does not use, a segmentation
/// network without estimated semantics.
pub fn check_args(args: &Args) -> anyhow::Result<()> {
    check_agent_options(
        &args.agent,
        &args.guide,
        &[
            ("--epsilon", args.epsilon != 0.0),
            ("--weights", args.weights.is_some()),
        ],
    )?;
    if args.segmentation_weights.is_some() && args.segmentation != Some(Segmentation::Estimated) {
        let from_run_file = match (&args.segmentation, &args.run_file) {
            (None, Some(p)) => sscnav_common::runfile::RunFile::load(p)
                .map(|r| r.run.segmentation == Segmentation::Estimated)
                .unwrap_or(false),
            _ => false,
        };
        if !from_run_file {
            anyhow::bail!(
                "--segmentation-weights is used only with --segmentation estimated (or a run file with run.segmentation = \"estimated\"): leave it out, or add --segmentation estimated"
            );
        }
    }
    Ok(())
}

/// Evaluate as `actor eval` does (results written to `args.out`, resumable), printing
/// nothing; returns the summary and the output directory.
pub fn evaluate_args(args: Args) -> anyhow::Result<(EvalSummary, PathBuf)> {
    check_args(&args)?;
    let rf = match &args.run_file {
        Some(p) => Some(sscnav_common::runfile::RunFile::load(p)?),
        None => None,
    };
    let a = rf.as_ref().map(|r| &r.actors);
    let identity = dqn_identity(&args)?;
    let semantics = semantics_of(
        args.segmentation,
        args.segmentation_weights.clone(),
        rf.as_ref().zip(args.run_file.as_deref()),
    );
    let cfg = EvalConfig {
        agent: args.agent,
        episodes: args.episodes,
        out: args.out,
        limit: args.limit,
        seed: args.seed,
        width: args.width.or(a.map(|a| a.camera_width)).unwrap_or(160),
        height: args.height.or(a.map(|a| a.camera_height)).unwrap_or(120),
        max_steps: args
            .max_steps
            .or(a.map(|a| a.max_episode_steps))
            .unwrap_or(sscnav_common::task::MAX_STEPS),
        jobs: args.jobs,
        progress: !args.quiet,
        identity,
        semantics,
    };
    let summary = if let Some(kind) = GuideArgs::guidance(&cfg.agent) {
        // Fail before any episode runs if the networks do not load.
        args.guide.agent(kind)?;
        let guide = &args.guide;
        evaluate_with(&cfg, &|| {
            guide
                .agent(kind)
                .map(|a| Box::new(a) as Box<dyn crate::agents::Agent>)
                .map_err(|e| EvalError::Config(format!("{e:#}")))
        })?
    } else if cfg.agent == "dqn" {
        let (Some(run_file), Some(weights), Some(rf)) = (args.run_file, args.weights, rf) else {
            anyhow::bail!("--agent dqn needs --weights FILE and --run-file FILE");
        };
        let spec = DqnSpec {
            run_file: rf,
            run_file_path: run_file,
            weights,
        };
        // Fail before any episode runs if the weights or completion do not load.
        let epsilon = args.epsilon;
        spec.evaluation_agent(epsilon)?;
        evaluate_with(&cfg, &|| {
            spec.evaluation_agent(epsilon)
                .map(|a| Box::new(a) as Box<dyn crate::agents::Agent>)
                .map_err(|e| EvalError::Config(format!("{e:#}")))
        })?
    } else {
        evaluate(&cfg)?
    };
    Ok((summary, cfg.out))
}
