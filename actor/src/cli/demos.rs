//! `actor demos`: a planner plays training episodes through the waypoint executor and every
//! decision is recorded as a transition in the Q network's own state and action format
//! ([`sscnav_common::dqn::demos`]), for the learner's `[demonstrations]`.
//!
//! ```text
//! actor demos --run-file configs/waypoint/sscnav-demo-s1.toml --agent frontier-confidence \
//!     --episodes 1000 --out runs/demos/sscnav
//! ```
//!
//! The run file fixes what a transition is: the variant's state (completion and confidence
//! from its `completion.weights`), the map size, γ (rewards are discounted within a decision),
//! `actors.waypoint_steps` (`K`), the camera, the step limit and the training houses
//! (`houses.train`: demonstrations come from training houses only). A decision is the window
//! pixel of the planner's current goal — the goal itself when it lies inside the agent-centred
//! 6 m window, else the last cell of its planned path inside the window — and the waypoint
//! executor walks there as it would for the Q network's choice; how often its moves agree
//! with the planner's own is reported (`agreement`).
//!
//! Episode `n` is sampled from `run.seed` and `n` alone, so shard `i` (episodes
//! `i·S .. (i+1)·S`) has the same bytes however the work is split; rerunning the same command
//! keeps every verified shard and makes the missing ones.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use sscnav_common::dqn::demos::{self, DemoRecord};
use sscnav_common::dqn::qnet::QNet;
use sscnav_common::dqn::state::TOP_K;
use sscnav_common::ipc::actor_to_learner::{TRANSITION_LAYOUT_VERSION, TransitionHeader};
use sscnav_common::runfile::RunFile;
use sscnav_common::task::{Env, SamplerConfig, sample_episodes};

use super::guide_args::GuideArgs;
use crate::agents::dqn::{self, Decision, DqnAgent, Exploration};
use crate::agents::frontier::{FrontierAgent, FrontierConfig};
use crate::eval::runner::run_episode;
use crate::eval::stop_rule::StopRule;
use crate::training::recorder::EpisodeRecorder;

/// Arguments of `actor demos`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run file the demonstrations are for (variant, maps, γ, K, camera, houses).
    #[arg(long)]
    pub run_file: PathBuf,
    /// The planner: frontier, frontier-completion, frontier-confidence or frontier-binary.
    #[arg(long, default_value = "frontier-confidence")]
    pub agent: String,
    /// The completion-guided planners' options.
    #[command(flatten)]
    pub guide: GuideArgs,
    /// Episodes in all.
    #[arg(long)]
    pub episodes: u64,
    /// Output directory (manifest.json, shard-NNNNN.bin, shard-NNNNN.json, summary.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Episodes per shard.
    #[arg(long, default_value_t = 25)]
    pub shard_episodes: u64,
    /// Shards made at a time (one thread each, with its own networks).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
}

/// Seed salt of demonstration episodes (disjoint from the training actors' episodes).
const DEMO_SEED_SALT: u64 = 0xD3 << 48;
/// Actor ids of demonstration transitions: this base plus the shard index.
pub const DEMO_ACTOR_BASE: u32 = 1 << 20;

/// What made a directory of demonstrations (a resumed one must match).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Manifest {
    format: String,
    variant: String,
    cells: usize,
    gamma: f64,
    waypoint_steps: u32,
    /// `actors.waypoint_goal` (absent in directories made before the key existed: "free").
    #[serde(default)]
    waypoint_goal: sscnav_common::runfile::WaypointGoal,
    camera: [usize; 2],
    max_steps: u32,
    houses: String,
    house_size: String,
    run_seed: u64,
    planner: String,
    shard_episodes: u64,
    segmentation: String,
    completion: String,
}

/// Counters of one shard (`shard-NNNNN.json`) or of all (`summary.json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DemoStats {
    /// Episodes.
    pub episodes: u64,
    /// Successful episodes.
    pub successes: u64,
    /// Σ SPL.
    pub spl_sum: f64,
    /// Transitions (decisions) recorded.
    pub decisions: u64,
    /// Env steps.
    pub env_steps: u64,
    /// Steps where the executor's move and the planner's own were compared.
    pub compared_steps: u64,
    /// Of those, steps where they agreed (heading within 30°).
    pub agreed_steps: u64,
}

impl DemoStats {
    fn add(&mut self, o: &DemoStats) {
        self.episodes += o.episodes;
        self.successes += o.successes;
        self.spl_sum += o.spl_sum;
        self.decisions += o.decisions;
        self.env_steps += o.env_steps;
        self.compared_steps += o.compared_steps;
        self.agreed_steps += o.agreed_steps;
    }
}

/// Run `actor demos`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let recorded = record(&args);
    args.guide.clean_up_served();
    let stats = recorded?;
    let n = stats.episodes.max(1) as f64;
    println!(
        "| planner | episodes | success | SPL | decisions | env steps / decision | agreement |"
    );
    println!("|---|---|---|---|---|---|---|");
    println!(
        "| {} through waypoints | {} | {:.3} | {:.3} | {} | {:.2} | {:.3} |",
        args.agent,
        stats.episodes,
        stats.successes as f64 / n,
        stats.spl_sum / n,
        stats.decisions,
        stats.env_steps as f64 / stats.decisions.max(1) as f64,
        stats.agreed_steps as f64 / stats.compared_steps.max(1) as f64
    );
    Ok(())
}

/// Make (or complete) the directory; the totals over every shard.
pub fn record(args: &Args) -> anyhow::Result<DemoStats> {
    let rf = RunFile::load(&args.run_file)?;
    let Some(k) = rf.waypoint_steps() else {
        anyhow::bail!(
            "{}: actors.action_mode is \"step\"; demonstrations are recorded through waypoint actions (set actors.action_mode = \"waypoint\" and actors.waypoint_steps)",
            args.run_file.display()
        );
    };
    let Some(kind) = GuideArgs::guidance(&args.agent)
        .map(Some)
        .or_else(|| (args.agent == "frontier").then_some(None))
    else {
        anyhow::bail!(
            "--agent {}: expected one of frontier, frontier-completion, frontier-confidence, frontier-binary (the planners that walk the executor's map)",
            args.agent
        );
    };
    if args.episodes == 0 || args.shard_episodes == 0 {
        anyhow::bail!("--episodes and --shard-episodes must be at least 1");
    }
    if args.jobs == 0 {
        anyhow::bail!("--jobs must be at least 1");
    }
    let planner_id = match kind {
        Some(g) => args.guide.identity(g)?,
        None => "frontier".to_string(),
    };
    let completion_path = rf.resolve(&args.run_file, &rf.completion.weights);
    let completion = if sscnav_common::dqn::state::needs_completion(rf.run.variant) {
        let bytes = std::fs::read(&completion_path).with_context(|| {
            format!(
                "{}: completion.weights = {}",
                args.run_file.display(),
                completion_path.display()
            )
        })?;
        crate::eval::fingerprint(&bytes)
    } else {
        String::new()
    };
    let manifest = Manifest {
        format: "sscnav-demos-v1".into(),
        variant: rf.run.variant.paper_name().into(),
        cells: rf.map_cells(),
        gamma: rf.learner.gamma,
        waypoint_steps: k,
        waypoint_goal: rf.actors.waypoint_goal,
        camera: [rf.actors.camera_width, rf.actors.camera_height],
        max_steps: rf.actors.max_episode_steps,
        houses: rf.houses.train.clone(),
        house_size: rf.houses.size.to_string(),
        run_seed: rf.run.seed,
        planner: planner_id,
        shard_episodes: args.shard_episodes,
        segmentation: format!("{:?}", rf.run.segmentation),
        completion,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    check_manifest(&args.out.join("manifest.json"), &manifest)?;
    // Everything that can fail before work: the planner's and the agent's networks.
    make_agent(&rf, &args.run_file, args, kind)?;

    let shards = args.episodes.div_ceil(args.shard_episodes);
    let todo: Vec<u64> = (0..shards)
        .filter(|&i| shard_done(&args.out, i).is_none())
        .collect();
    let bar = ProgressBar::new(args.episodes);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} episodes {elapsed_precise} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position((shards - todo.len() as u64) * args.shard_episodes);
    let next = AtomicU64::new(0);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..args.jobs.min(todo.len().max(1)) {
            scope.spawn(|| {
                let run = || -> anyhow::Result<()> {
                    let mut agent = None;
                    loop {
                        let j = next.fetch_add(1, Ordering::Relaxed) as usize;
                        let Some(&i) = todo.get(j) else {
                            return Ok(());
                        };
                        if first_error.lock().is_ok_and(|e| e.is_some()) {
                            return Ok(());
                        }
                        let (a, rx) = match agent.take() {
                            Some(x) => x,
                            None => make_agent(&rf, &args.run_file, args, kind)?,
                        };
                        let a = record_shard(&rf, args, i, a, &rx, &bar)?;
                        agent = Some((a, rx));
                    }
                };
                let res = run();
                if let Err(e) = res
                    && let Ok(mut slot) = first_error.lock()
                    && slot.is_none()
                {
                    *slot = Some(e);
                }
            });
        }
    });
    bar.finish_and_clear();
    if let Some(e) = first_error.into_inner().ok().flatten() {
        return Err(e);
    }
    let mut total = DemoStats::default();
    for i in 0..shards {
        let s =
            shard_done(&args.out, i).with_context(|| format!("shard {i} missing after the run"))?;
        total.add(&s);
    }
    let text = serde_json::to_string_pretty(&total)?;
    sscnav_common::nets::checkpoint::write_atomic(&args.out.join("summary.json"), text.as_bytes())?;
    Ok(total)
}

fn check_manifest(path: &Path, m: &Manifest) -> anyhow::Result<()> {
    if let Ok(text) = std::fs::read_to_string(path) {
        let old: Manifest = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a demonstrations manifest", path.display()))?;
        if &old != m {
            let (a, b) = (serde_json::to_value(&old)?, serde_json::to_value(m)?);
            let diff: Vec<String> = a
                .as_object()
                .into_iter()
                .flatten()
                .filter(|(k, v)| b.get(k.as_str()) != Some(v))
                .map(|(k, v)| {
                    format!(
                        "{k}: {v} there, {} now",
                        b.get(k.as_str()).unwrap_or(&serde_json::Value::Null)
                    )
                })
                .collect();
            anyhow::bail!(
                "{} was made with other settings ({}); use another --out",
                path.display(),
                diff.join("; ")
            );
        }
        return Ok(());
    }
    let text = serde_json::to_string_pretty(m)?;
    sscnav_common::nets::checkpoint::write_atomic(path, text.as_bytes())?;
    Ok(())
}

/// The stats of shard `i` if its data file verifies and its stats file reads.
fn shard_done(dir: &Path, i: u64) -> Option<DemoStats> {
    let data = demos::shard_path(dir, i);
    demos::read_shard(&data).ok()?;
    let text = std::fs::read_to_string(data.with_extension("json")).ok()?;
    serde_json::from_str(&text).ok()
}

type AgentAndDecisions = (DqnAgent, std::sync::mpsc::Receiver<Decision>);

fn make_agent(
    rf: &RunFile,
    run_file: &Path,
    args: &Args,
    kind: Option<crate::agents::frontier::guide::Guidance>,
) -> anyhow::Result<AgentAndDecisions> {
    let planner = match kind {
        Some(g) => args.guide.agent(g)?,
        None => FrontierAgent::new(FrontierConfig::default()),
    };
    let qcfg = dqn::q_config(rf);
    let qnet = QNet::new(&qcfg, rf.run.seed)?;
    let completer = dqn::local_completer(rf, run_file)?;
    let (tx, rx) = std::sync::mpsc::channel();
    let agent = DqnAgent::new(qnet, dqn::map_config(rf), completer, Exploration::Greedy)?;
    let agent = dqn::with_action_mode(agent, rf)?
        .with_demonstrator(planner)?
        .with_decisions(tx);
    Ok((agent, rx))
}

fn record_shard(
    rf: &RunFile,
    args: &Args,
    i: u64,
    mut agent: DqnAgent,
    rx: &std::sync::mpsc::Receiver<Decision>,
    bar: &ProgressBar,
) -> anyhow::Result<DqnAgent> {
    let (env_cfg, semantics) = crate::training::actor_world(rf, &args.run_file)?;
    let first = i * args.shard_episodes;
    let last = ((i + 1) * args.shard_episodes).min(args.episodes);
    let actor_id = DEMO_ACTOR_BASE + i as u32;
    let mut records = Vec::new();
    let mut stats = DemoStats::default();
    let mut seq = 0u64;
    let variant = sscnav_common::ipc::variant_code(rf.run.variant);
    let cells = rf.map_cells();
    for n in first..last {
        let mut eps = sample_episodes(
            rf.train_seeds(),
            1,
            rf.run.seed ^ DEMO_SEED_SALT ^ n,
            &SamplerConfig::default(),
            |seed| rf.train_house(seed).generate(),
            |_| {},
        )?;
        let mut episode = eps.remove(0);
        episode.episode_id = format!("demo-{n}");
        let house_id = episode
            .house_id()
            .ok_or_else(|| anyhow::anyhow!("sampled episode without a house id"))?;
        let mut env = Env::for_house(house_id, env_cfg.clone());
        let mut stop = StopRule::with_semantics(&env, &semantics);
        let before = agent.agreement().unwrap_or_default();
        let mut recorder = EpisodeRecorder::new(rf.learner.gamma as f32, true);
        let mut fail = None;
        let mut closed = Vec::new();
        let mut observer = |rec: &crate::eval::runner::StepRecord<'_>,
                            _: &dyn crate::agents::Agent| {
            if fail.is_some() {
                return;
            }
            match recorder.observe(rec, rx) {
                Ok((_, c)) => closed.extend(c),
                Err(e) => fail = Some(e),
            }
        };
        let result = run_episode(
            &mut env,
            &mut stop,
            &mut agent,
            &episode,
            rf.run.seed,
            &mut observer,
        )?;
        if let Some(e) = fail {
            return Err(e.context(format!("demonstration episode {n}")));
        }
        if let Some(e) = agent.take_error() {
            return Err(e.context(format!("demonstration episode {n}")));
        }
        while rx.try_recv().is_ok() {}
        let after = agent.agreement().unwrap_or_default();
        stats.episodes += 1;
        stats.successes += u64::from(result.success);
        stats.spl_sum += f64::from(result.spl);
        stats.env_steps += u64::from(result.steps);
        stats.compared_steps += after.steps - before.steps;
        stats.agreed_steps += after.agreed - before.agreed;
        for c in closed {
            stats.decisions += 1;
            let bytes = c.decision.state.bytes().to_vec();
            records.push(DemoRecord {
                header: TransitionHeader {
                    layout_version: TRANSITION_LAYOUT_VERSION,
                    actor_id,
                    seq,
                    episode: n,
                    house_seed: house_id.seed,
                    weights_updates: 0,
                    step: c.decision.step,
                    action: c.decision.action,
                    reward: c.reward,
                    epsilon: 0.0,
                    cells: cells as u16,
                    goal: c.decision.state.goal(),
                    top_k: TOP_K as u8,
                    flags: c.flags,
                    variant,
                    reserved: [0; 2],
                    payload_len: bytes.len() as u32,
                    env_steps: c.env_steps,
                },
                state: bytes,
            });
            seq += 1;
        }
        bar.inc(1);
    }
    let path = demos::shard_path(&args.out, i);
    sscnav_common::nets::checkpoint::write_atomic(
        &path,
        &demos::encode_shard(first, last - first, &records),
    )
    .with_context(|| format!("writing {}", path.display()))?;
    let text = serde_json::to_string_pretty(&stats)?;
    sscnav_common::nets::checkpoint::write_atomic(&path.with_extension("json"), text.as_bytes())?;
    Ok(agent)
}
