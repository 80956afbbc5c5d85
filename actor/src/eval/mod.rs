//! Evaluation: every episode of a file with one agent, through the same [`Env`], stop checker
//! and success rule; per-episode results as JSON lines and a Table I summary.
//!
//! | file | what is inside |
//! |---|---|
//! | [`runner`] | [`run_episode`](runner::run_episode): one episode, any [`Agent`](crate::agents::Agent) |
//! | [`stop_rule`] | the stop checker the runner calls every step |
//! | [`semantics`] | ground-truth or estimated (network) labels for the percept and the checker |
//! | [`results`] | [`EpisodeResult`](results::EpisodeResult), the resumable JSON-lines file |
//! | [`table`] | success / SPL per category and on average, markdown and CSV |
//!
//! | [`lock`] | one writer per output directory (`flock` on it, the holder's pid in refusals) |
//!
//! [`evaluate`] checks the whole episode file first (category, house id, and every episode
//! against its house), skips episodes already in `results.jsonl`, runs the rest house by house
//! (`jobs` worker threads, one house each at a time) and writes `table.md` / `table.csv`
//! atomically at the end.

pub mod bootstrap;
pub mod lock;
pub mod results;
pub mod runner;
pub mod semantics;
pub mod stop_rule;
pub mod table;

use crate::agents::{AgentError, make_agent};
use indicatif::{ProgressBar, ProgressStyle};
use results::{EpisodeResult, ResultsError, ResultsWriter, load_results, write_atomic};
use sscnav_common::scene::HouseId;
use sscnav_common::task::{Env, EnvConfig, Episode, EpisodeFile, TaskError};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use table::Table;

/// Settings of an evaluation run.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalConfig {
    /// Agent name (see [`crate::agents::AGENT_NAMES`]).
    pub agent: String,
    /// Episode file.
    pub episodes: PathBuf,
    /// Output directory (`results.jsonl`, `table.md`, `table.csv`).
    pub out: PathBuf,
    /// Only the first `limit` episodes of the file.
    pub limit: Option<usize>,
    /// Run seed.
    pub seed: u64,
    /// Camera width.
    pub width: usize,
    /// Camera height.
    pub height: usize,
    /// Step limit.
    pub max_steps: u32,
    /// Worker threads (each runs one house at a time).
    pub jobs: usize,
    /// Show a progress bar.
    pub progress: bool,
    /// Per-pixel semantics of the agent and the stop checker (ground truth or estimated).
    pub semantics: semantics::SemanticsSpec,
    /// What else decides the results (the DQN agent: its weights and run file, by content);
    /// recorded in `eval.json` with the settings above, so a resumed run never mixes in
    /// results of another evaluation.
    pub identity: String,
}

/// FNV-1a 64 of some bytes, as 16 hex digits (a content fingerprint for `eval.json`).
pub fn fingerprint(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Everything but the episode limit that decides an evaluation's results; stored as
/// `eval.json` in the output directory and compared when a run resumes there.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct EvalIdentity {
    agent: String,
    episodes_fingerprint: String,
    seed: u64,
    width: usize,
    height: usize,
    max_steps: u32,
    identity: String,
}

impl EvalIdentity {
    fn of(cfg: &EvalConfig) -> Result<Self, EvalError> {
        let bytes = std::fs::read(&cfg.episodes).map_err(|e| {
            EvalError::Config(format!("episode file {}: {e}", cfg.episodes.display()))
        })?;
        let seg = cfg
            .semantics
            .identity()
            .map_err(|e| EvalError::Config(format!("{e:#}")))?;
        let identity = [cfg.identity.as_str(), seg.as_str()]
            .into_iter()
            .filter(|s| !s.is_empty())
            .collect::<Vec<_>>()
            .join("+");
        Ok(EvalIdentity {
            agent: cfg.agent.clone(),
            episodes_fingerprint: fingerprint(&bytes),
            seed: cfg.seed,
            width: cfg.width,
            height: cfg.height,
            max_steps: cfg.max_steps,
            identity,
        })
    }

    /// Write `out/eval.json`, or check the one there: a different agent, episode file,
    /// seed, camera, step limit or identity is refused, naming the field.
    fn record_or_check(&self, out: &Path) -> Result<(), EvalError> {
        let path = out.join("eval.json");
        let results = out.join("results.jsonl");
        if !path.exists() {
            if results.exists()
                && std::fs::metadata(&results)
                    .map(|m| m.len() > 0)
                    .unwrap_or(false)
            {
                return Err(EvalError::Config(format!(
                    "{} holds results but no eval.json says which evaluation they belong to: use another --out",
                    results.display()
                )));
            }
            let text = serde_json::to_string_pretty(self)
                .map_err(|e| EvalError::Config(format!("eval.json: {e}")))?;
            return Ok(write_atomic(&path, &text)?);
        }
        let text = std::fs::read_to_string(&path)
            .map_err(|e| EvalError::Config(format!("{}: {e}", path.display())))?;
        let old: EvalIdentity = serde_json::from_str(&text)
            .map_err(|e| EvalError::Config(format!("{}: {e}", path.display())))?;
        let fields = [
            ("agent", old.agent.clone(), self.agent.clone()),
            (
                "episodes_fingerprint (the episode file's content)",
                old.episodes_fingerprint.clone(),
                self.episodes_fingerprint.clone(),
            ),
            ("seed", old.seed.to_string(), self.seed.to_string()),
            ("width", old.width.to_string(), self.width.to_string()),
            ("height", old.height.to_string(), self.height.to_string()),
            (
                "max_steps",
                old.max_steps.to_string(),
                self.max_steps.to_string(),
            ),
            ("identity", old.identity.clone(), self.identity.clone()),
        ];
        for (name, was, now) in fields {
            if was != now {
                return Err(EvalError::Config(format!(
                    "{} holds results of another evaluation: {name} was '{was}', this run has '{now}': use another --out",
                    path.display()
                )));
            }
        }
        Ok(())
    }
}

/// Errors of an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Unknown agent.
    #[error(transparent)]
    Agent(#[from] AgentError),
    /// The episode file cannot be read.
    #[error(transparent)]
    File(TaskError),
    /// An episode is bad (unknown category or house, start off the floor …).
    #[error("episode file {file}: episode #{index} (id '{episode_id}'): {source}")]
    Episode {
        /// The episode file.
        file: String,
        /// Position in the file.
        index: usize,
        /// Its id.
        episode_id: String,
        /// What is wrong.
        #[source]
        source: Box<TaskError>,
    },
    /// Results file trouble.
    #[error(transparent)]
    Results(#[from] ResultsError),
    /// Output directory trouble.
    #[error("output directory {path}: {source}")]
    Out {
        /// The directory.
        path: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Bad settings.
    #[error("{0}")]
    Config(String),
}

/// What [`evaluate`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalSummary {
    /// Results of every selected episode, in file order.
    pub results: Vec<EpisodeResult>,
    /// The table.
    pub table: Table,
    /// Episodes skipped because they were already in `results.jsonl`.
    pub resumed: usize,
}

/// Load an episode file and check every selected episode (category, house id, and the
/// episode against its generated house), naming the file and the episode in errors.
pub fn load_and_check(
    path: &Path,
    limit: Option<usize>,
    config: &EnvConfig,
) -> Result<Vec<Episode>, EvalError> {
    let file = EpisodeFile::load(path).map_err(EvalError::File)?;
    let mut eps = file.episodes;
    if let Some(n) = limit {
        eps.truncate(n);
    }
    let name = path.display().to_string();
    let bad = |index: usize, ep: &Episode, source: TaskError| EvalError::Episode {
        file: name.clone(),
        index,
        episode_id: ep.episode_id.clone(),
        source: Box::new(source),
    };
    let mut by_scene: HashMap<HouseId, Vec<usize>> = HashMap::new();
    for (i, ep) in eps.iter().enumerate() {
        ep.category().map_err(|e| bad(i, ep, e))?;
        let seed = ep.house_id().ok_or_else(|| {
            bad(
                i,
                ep,
                TaskError::UnknownScene {
                    episode_id: ep.episode_id.clone(),
                    found: ep.scene_id.clone(),
                },
            )
        })?;
        by_scene.entry(seed).or_default().push(i);
    }
    // Full validation against the houses (cheap: no rendering) before any episode runs.
    let mut cfg = config.clone();
    cfg.camera.width = 1;
    cfg.camera.height = 1;
    cfg.render_rgb = false;
    let mut seeds: Vec<HouseId> = by_scene.keys().copied().collect();
    seeds.sort_unstable();
    for seed in seeds {
        let mut env = Env::for_house(seed, cfg.clone());
        for &i in &by_scene[&seed] {
            env.reset(&eps[i]).map_err(|e| bad(i, &eps[i], e))?;
        }
    }
    Ok(eps)
}

/// Builds one agent per worker thread.
pub type AgentFactory<'a> =
    dyn Fn() -> Result<Box<dyn crate::agents::Agent>, EvalError> + Sync + 'a;

/// Run an evaluation (see the [module documentation](self)) of a named agent
/// ([`make_agent`]).
pub fn evaluate(cfg: &EvalConfig) -> Result<EvalSummary, EvalError> {
    make_agent(&cfg.agent)?;
    evaluate_with(cfg, &|| Ok(make_agent(&cfg.agent)?))
}

/// [`evaluate`] with agents from `factory` (agents that need more than a name, such as the
/// DQN agent with its weights); `cfg.agent` names them in the results.
pub fn evaluate_with(
    cfg: &EvalConfig,
    factory: &AgentFactory<'_>,
) -> Result<EvalSummary, EvalError> {
    evaluate_frames(cfg, factory, false)
}

/// [`evaluate_with`], the agents' frames rendered in colour too when `colour` (an agent that
/// reads colour, such as a Python policy given the environments' observations). Colour
/// changes no result: the environment, the stop checker and ground-truth semantics read
/// depth and instance ids only (estimated semantics render colour whatever `colour` says).
pub fn evaluate_frames(
    cfg: &EvalConfig,
    factory: &AgentFactory<'_>,
    colour: bool,
) -> Result<EvalSummary, EvalError> {
    if cfg.width == 0 || cfg.height == 0 {
        return Err(EvalError::Config(format!(
            "camera size {}x{} must be positive",
            cfg.width, cfg.height
        )));
    }
    let mut env_cfg = EnvConfig::new(cfg.width, cfg.height);
    env_cfg.max_steps = cfg.max_steps;
    env_cfg.render_rgb = colour || cfg.semantics.needs_rgb();
    let episodes = load_and_check(&cfg.episodes, cfg.limit, &env_cfg)?;
    let semantics = cfg
        .semantics
        .load(&env_cfg.camera)
        .map_err(|e| EvalError::Config(format!("{e:#}")))?;
    let semantics = &semantics;
    let OutDir {
        lock: _lock,
        mut done,
        results_path,
    } = OutDir::open(&cfg.out, &EvalIdentity::of(cfg)?, &cfg.agent)?;
    let resumed = episodes
        .iter()
        .filter(|e| done.contains_key(&e.episode_id))
        .count();
    // Remaining episodes grouped by house, houses in order of first appearance.
    let mut houses: Vec<(HouseId, Vec<&Episode>)> = Vec::new();
    for ep in episodes
        .iter()
        .filter(|e| !done.contains_key(&e.episode_id))
    {
        // The loader checked every id; one that is not a house id would still be refused by
        // `reset` (the scene id would not match the house's).
        let seed = ep.house_id().unwrap_or(HouseId::default_size(u64::MAX));
        match houses.iter_mut().find(|(s, _)| *s == seed) {
            Some((_, v)) => v.push(ep),
            None => houses.push((seed, vec![ep])),
        }
    }
    let bar = if cfg.progress {
        ProgressBar::new(episodes.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} {msg} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_position(resumed as u64);
    let shared = Mutex::new(Shared {
        writer: ResultsWriter::open(&results_path)?,
        new: Vec::new(),
        totals: done
            .values()
            .filter(|r| episodes.iter().any(|e| e.episode_id == r.episode_id))
            .fold((0usize, 0usize, 0.0f64), |(n, s, p), r| {
                (n + 1, s + usize::from(r.success), p + f64::from(r.spl))
            }),
    });
    let workers = cfg.jobs.max(1).min(houses.len());
    let next = Mutex::new(houses.into_iter());
    let env_cfg = &env_cfg;
    let failure: Mutex<Option<EvalError>> = Mutex::new(None);
    std::thread::scope(|scope| {
        // No more workers than houses to run: each loads its networks before taking work.
        for _ in 0..workers {
            scope.spawn(|| {
                let work = || -> Result<(), EvalError> {
                    let mut agent = factory()?;
                    loop {
                        if failure.lock().map(|f| f.is_some()).unwrap_or(true) {
                            return Ok(());
                        }
                        let Some((seed, eps)) = next.lock().ok().and_then(|mut it| it.next())
                        else {
                            return Ok(());
                        };
                        let mut env = Env::for_house(seed, env_cfg.clone());
                        let mut stop = stop_rule::StopRule::with_semantics(&env, semantics);
                        for ep in eps {
                            let r = runner::run_episode(
                                &mut env,
                                &mut stop,
                                agent.as_mut(),
                                ep,
                                cfg.seed,
                                &mut |_, _| {},
                            )
                            .map_err(|source| EvalError::Episode {
                                file: cfg.episodes.display().to_string(),
                                index: episodes
                                    .iter()
                                    .position(|e| e.episode_id == ep.episode_id)
                                    .unwrap_or(0),
                                episode_id: ep.episode_id.clone(),
                                source: Box::new(source),
                            })?;
                            if let Some(e) = agent.take_error() {
                                return Err(EvalError::Config(format!(
                                    "agent '{}' failed in episode '{}': {e:#}",
                                    cfg.agent, ep.episode_id
                                )));
                            }
                            let mut sh = shared
                                .lock()
                                .map_err(|_| EvalError::Config("results lock poisoned".into()))?;
                            sh.writer.write(&r)?;
                            sh.totals.0 += 1;
                            sh.totals.1 += usize::from(r.success);
                            sh.totals.2 += f64::from(r.spl);
                            let (n, s, p) = sh.totals;
                            bar.set_message(format!(
                                "SR {:.3} SPL {:.3}",
                                s as f64 / n as f64,
                                p / n as f64
                            ));
                            bar.inc(1);
                            sh.new.push(r);
                        }
                    }
                };
                if let Err(e) = work()
                    && let Ok(mut f) = failure.lock()
                {
                    f.get_or_insert(e);
                }
            });
        }
    });
    bar.finish();
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e);
    }
    let sh = shared
        .into_inner()
        .map_err(|_| EvalError::Config("results lock poisoned".into()))?;
    for r in sh.new {
        done.insert(r.episode_id.clone(), r);
    }
    let results: Vec<EpisodeResult> = episodes
        .iter()
        .filter_map(|e| done.get(&e.episode_id).cloned())
        .collect();
    let table = Table::new(&cfg.agent, &results);
    write_atomic(&cfg.out.join("table.md"), &table.markdown())?;
    write_atomic(&cfg.out.join("table.csv"), &table.csv())?;
    Ok(EvalSummary {
        results,
        table,
        resumed,
    })
}

/// An output directory opened for one evaluation: locked for it (one writer; the kernel
/// releases the lock on any death), its setting recorded in `eval.json` or checked against
/// the one there (under the lock, before any result is written), its results read.
#[derive(Debug)]
struct OutDir {
    lock: lock::DirLock,
    done: HashMap<String, EpisodeResult>,
    results_path: PathBuf,
}

impl OutDir {
    fn open(out: &Path, identity: &EvalIdentity, agent: &str) -> Result<OutDir, EvalError> {
        std::fs::create_dir_all(out).map_err(|source| EvalError::Out {
            path: out.display().to_string(),
            source,
        })?;
        let lock = lock::DirLock::acquire(out).map_err(ResultsError::from)?;
        identity.record_or_check(out)?;
        let results_path = out.join("results.jsonl");
        let done = load_results(&results_path)?;
        if let Some(other) = done.values().find(|r| r.agent != agent) {
            return Err(EvalError::Config(format!(
                "{} holds results of agent '{}', not '{}': use another --out",
                results_path.display(),
                other.agent,
                agent
            )));
        }
        Ok(OutDir {
            lock,
            done,
            results_path,
        })
    }
}

#[derive(Debug)]
struct Shared {
    writer: ResultsWriter,
    new: Vec<EpisodeResult>,
    totals: (usize, usize, f64),
}

#[cfg(test)]
mod integrity_tests;
#[cfg(test)]
mod tests;
