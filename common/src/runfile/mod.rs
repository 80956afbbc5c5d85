//! The run file: one TOML file describes a whole distributed run (preset, variant, actor
//! count, houses, budgets, seeds). `launch` reads it and every process it spawns reads the
//! same file, so there is one source of truth. An unknown key, a missing section or an
//! impossible value is an error naming the file, the key and what was expected.
//!
//! ```toml
//! [run]
//! name = "sscnav-default"   # service names and run directory name
//! seed = 0                  # every random choice of the run flows from it
//! preset = "default"        # default (64² maps, [16,32,64,64]) | paper (128², [32,64,128,128])
//! variant = "sscnav"        # sscnav | cf | f | bc | sa
//! segmentation = "gt"       # gt (G+) | estimated (needs segmentation_weights)
//! # segmentation_weights = "weights/segmentation-default.safetensors"
//!
//! [houses]
//! size = "default"          # default (8 rooms) | large (Matterport3D scale, its own splits)
//! train = "0..200"          # house seeds of training episodes (within the size's train split)
//! eval_episodes = "data/episodes/test.json"
//!
//! [actors]
//! count = 2
//! threads = 1
//! camera_width = 160
//! camera_height = 120
//! max_episode_steps = 500
//! epsilon_start = 1.0
//! epsilon_end = 0.05
//! epsilon_decay_steps = 20000
//! weights_poll_steps = 10   # how often an actor looks for new broadcast weights
//!
//! [learner]
//! threads = 1
//! replay_capacity = 4000
//! batch_size = 16
//! gamma = 0.99
//! learning_rate = 0.0001
//! target_update = 500       # updates between target-network copies
//! publish_every = 20        # updates between weight broadcasts
//! warmup_transitions = 500
//! checkpoint_every = 250    # updates between checkpoints
//! total_updates = 20000     # the run's budget
//! updates_per_transition = 0.25
//! # n_step = 1              # steps of the return before bootstrapping (1: the paper's)
//!
//! [completion]
//! weights = "weights/completion-default.safetensors"
//! threads = 1
//! max_batch = 8
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::nets::Preset;

mod learning;

/// Errors reading a run file.
#[derive(Debug, thiserror::Error)]
pub enum RunFileError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The run file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Not valid TOML, an unknown key, a missing key or a value of the wrong type (toml's
    /// message names the key and the line).
    #[error("{path}: {detail}")]
    Parse {
        /// The run file.
        path: PathBuf,
        /// What is wrong, with line and column.
        detail: String,
    },
    /// A value outside what the run can use.
    #[error("{path}: {key} = {found}: expected {expected}")]
    Invalid {
        /// The run file.
        path: PathBuf,
        /// `section.key`.
        key: String,
        /// The value found.
        found: String,
        /// What would be accepted.
        expected: String,
    },
}

/// The navigation variants of the paper's Table I.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// Completion + learned confidence + spatial action map.
    Sscnav,
    /// -CF: no completion, no confidence (the observed map itself).
    Cf,
    /// -F: completion without confidence.
    F,
    /// /BC: completion with binary confidence (1 observed, 0 unobserved).
    Bc,
    /// /SA: as SSCNav with 8 sparse actions instead of the spatial action map.
    Sa,
}

impl Variant {
    /// Name as in the paper's table.
    pub fn paper_name(self) -> &'static str {
        match self {
            Variant::Sscnav => "SSCNav",
            Variant::Cf => "SSCNav-CF",
            Variant::F => "SSCNav-F",
            Variant::Bc => "SSCNav/BC",
            Variant::Sa => "SSCNav/SA",
        }
    }
}

/// `[run]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Run name: service names (`sscnav/<name>/…`) and the run directory's default name.
    pub name: String,
    /// Seed of every random choice of the run.
    pub seed: u64,
    /// Network and map preset.
    pub preset: Preset,
    /// Navigation variant.
    pub variant: Variant,
    /// Per-pixel semantics of the agents' maps and stop checker: `"gt"` (ground truth, the
    /// paper's G+) or `"estimated"` (the segmentation network of `segmentation_weights`).
    pub segmentation: crate::segmentation::Segmentation,
    /// `estimated`: the segmentation network (relative paths as for the other files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segmentation_weights: Option<PathBuf>,
}

/// `[houses]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HousesSection {
    /// Size preset of the training houses (`"default"` or `"large"`).
    pub size: crate::scene::HouseSize,
    /// House seeds of training episodes, `"a..b"`, inside the size's train split
    /// (`0..10000` default, `30000..40000` large).
    pub train: String,
    /// Held-out episode file for `launch eval` (relative paths: to the run file's directory,
    /// then the working directory).
    pub eval_episodes: PathBuf,
}

/// `[actors]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorsSection {
    /// Actor processes.
    pub count: usize,
    /// Compute threads per actor.
    pub threads: usize,
    /// Camera width in pixels.
    pub camera_width: usize,
    /// Camera height in pixels.
    pub camera_height: usize,
    /// Step limit per episode (the paper: 500).
    pub max_episode_steps: u32,
    /// ε at the start of training.
    pub epsilon_start: f64,
    /// ε after the decay.
    pub epsilon_end: f64,
    /// Env steps (over all actors) of the linear decay; decisions with waypoint actions
    /// (ε is drawn once per decision).
    pub epsilon_decay_steps: u64,
    /// Steps between looks for new broadcast weights.
    pub weights_poll_steps: u32,
    /// What a chosen pixel of the spatial action map does: `"step"` (the paper's: turn toward
    /// it and move ≤ 0.25 m, one decision per env step; the default, not written when so) or
    /// `"waypoint"` (the pixel is a goal the planner walks to over the agent's own map for up
    /// to `waypoint_steps` steps, one decision per waypoint: a semi-MDP).
    #[serde(default, skip_serializing_if = "ActionMode::is_step")]
    pub action_mode: ActionMode,
    /// `action_mode = "waypoint"`: most env steps of one decision (`K`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub waypoint_steps: Option<u32>,
    /// `action_mode = "waypoint"`: where a chosen pixel sends the agent: `"free"` (the
    /// reachable known-free cell nearest to it; the default, not written when so) or
    /// `"frontier"` (the reachable frontier cell or target approach cell nearest to it, goals
    /// the agent got stuck on given up; see `docs/waypoints.md`).
    #[serde(default, skip_serializing_if = "WaypointGoal::is_free")]
    pub waypoint_goal: WaypointGoal,
}

/// Where a waypoint decision's pixel sends the agent (`actors.waypoint_goal`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WaypointGoal {
    /// The reachable known-free cell nearest to the pixel.
    #[default]
    Free,
    /// The reachable frontier cell (free, next to unknown) or cell next to a seen target
    /// nearest to the pixel; regions of goals the agent got stuck on are given up.
    Frontier,
}

impl WaypointGoal {
    /// Whether it is the default (`"free"`).
    pub fn is_free(&self) -> bool {
        *self == WaypointGoal::Free
    }
}

/// What a chosen action pixel does (`actors.action_mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionMode {
    /// The paper's: turn toward the pixel and move one step of at most 0.25 m.
    #[default]
    Step,
    /// The pixel is a goal; the planner walks there for up to `waypoint_steps` steps.
    Waypoint,
}

impl ActionMode {
    /// Whether it is the paper's one-step mode.
    pub fn is_step(&self) -> bool {
        *self == ActionMode::Step
    }
}

/// Default `K` of waypoint decisions when a caller needs one without a run file.
pub const DEFAULT_WAYPOINT_STEPS: u32 = 10;

/// `[demonstrations]` (optional): learning from a planner's recorded decisions (DQfD, Hester
/// et al. 2018): `pretrain_updates` updates on the demonstrations alone, then the online phase
/// with a share of every batch drawn from them (their own buffer, never evicted). Demonstration
/// samples get the TD loss (× `td_weight`) and a large-margin loss on the demonstrated action
/// (× `margin_weight`): `max_a [Q(s, a) + l(a_E, a)] − Q(s, a_E)` with
/// `l = margin · min(1, ‖a − a_E‖ / margin_radius)` (pixel distance on the action map; 0/1 for
/// sparse actions). `td_weight = 0` with `pretrain_updates = learner.total_updates` is
/// behaviour cloning alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemonstrationsSection {
    /// Directory of `actor demos` shards (relative: as the other files).
    pub dir: PathBuf,
    /// Updates on the demonstrations alone before the first weights are broadcast.
    pub pretrain_updates: u64,
    /// Margin `m` of the large-margin loss.
    pub margin: f64,
    /// Pixels over which the margin grows from 0 to `m` (≥ 1).
    pub margin_radius: f64,
    /// Weight of the large-margin loss.
    pub margin_weight: f64,
    /// Weight of the TD loss (0: behaviour cloning, no TD).
    pub td_weight: f64,
    /// Share of each online batch drawn from the demonstrations at the end of pretraining...
    pub share_start: f64,
    /// ...decaying linearly to this...
    pub share_end: f64,
    /// ...over this many online updates.
    pub share_decay_updates: u64,
}

/// Longest n-step return a run file may ask for.
pub const MAX_N_STEP: u32 = 32;

/// `[learner]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerSection {
    /// Compute threads of the learner.
    pub threads: usize,
    /// Transitions the replay buffer keeps.
    pub replay_capacity: usize,
    /// Transitions per update.
    pub batch_size: usize,
    /// Discount γ.
    pub gamma: f64,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Updates between copies of the online network into the target network.
    pub target_update: u64,
    /// Updates between weight broadcasts.
    pub publish_every: u64,
    /// Transitions in the buffer before the first update.
    pub warmup_transitions: usize,
    /// Updates between checkpoints.
    pub checkpoint_every: u64,
    /// Updates of the whole run (the budget; the run ends there).
    pub total_updates: u64,
    /// Updates per received transition (the replay ratio).
    pub updates_per_transition: f64,
    /// Steps of the return before the target bootstraps (`r_t + … + γ^{n−1} r_{t+n−1} +
    /// γ^n Q(s_{t+n})`, [`crate::dqn::replay::ReplayBuffer::get_n`]): 1, the paper's one-step
    /// double DQN, when absent (and then not written, so older run files stay as they are).
    #[serde(default = "one_step", skip_serializing_if = "is_one_step")]
    pub n_step: u32,
}

fn one_step() -> u32 {
    1
}

#[allow(clippy::trivially_copy_pass_by_ref)]
fn is_one_step(n: &u32) -> bool {
    *n == 1
}

/// `[completion]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompletionSection {
    /// Completion + confidence checkpoint (relative: to the run file's directory, then the
    /// working directory).
    pub weights: PathBuf,
    /// Compute threads of the completion server.
    pub threads: usize,
    /// Most requests answered in one batch.
    pub max_batch: usize,
}

/// `[hosts]` (optional): a run whose actors may run on other hosts, bridged by Zenoh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostsSection {
    /// The head host's endpoint, `tls/HOST:PORT` (mutual TLS) or `tcp/HOST:PORT` (clear
    /// text, a trusted network): where `launch train` listens and where `launch actors`
    /// connects (each can override it on its command line).
    pub head: String,
    /// Zenoh link compression on the bridge (applies when both ends enable it); optional,
    /// default `false` (it pays only on a link slower than the bridge's CPU, see
    /// docs/multihost.md).
    #[serde(default)]
    pub compression: bool,
}

/// `[validation]` (optional): the validation curve of a run — a snapshot of the learner's
/// online Q network every `every_updates` updates, each evaluated greedily on the first
/// `count` episodes of `episodes` (validation houses) at `max_steps` steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationSection {
    /// The fixed validation episode file (relative: as `houses.eval_episodes`).
    pub episodes: PathBuf,
    /// Updates between snapshots.
    pub every_updates: u64,
    /// Episodes per evaluation (the file's first ones).
    pub count: usize,
    /// Step limit of the greedy evaluation.
    pub max_steps: u32,
}

/// Why `endpoint` is neither `tls/HOST:PORT` nor `tcp/HOST:PORT` (`None` when it is one).
pub fn endpoint_problem(endpoint: &str) -> Option<String> {
    let Some((transport, addr)) = endpoint
        .strip_prefix("tcp/")
        .map(|a| ("tcp", a))
        .or_else(|| endpoint.strip_prefix("tls/").map(|a| ("tls", a)))
    else {
        return Some(
            "expected tls/HOST:PORT or tcp/HOST:PORT (only the TLS and TCP transports are built in)"
                .into(),
        );
    };
    let Some((host, port)) = addr.rsplit_once(':') else {
        return Some(format!("expected {transport}/HOST:PORT, found no port"));
    };
    if host.is_empty() {
        return Some(format!("expected {transport}/HOST:PORT, found no host"));
    }
    if port.parse::<u16>().is_err() {
        return Some(format!("port {port:?} is not 0..65535"));
    }
    None
}

/// A parsed and validated run file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunFile {
    /// `[run]`.
    pub run: RunSection,
    /// `[houses]`.
    pub houses: HousesSection,
    /// `[actors]`.
    pub actors: ActorsSection,
    /// `[learner]`.
    pub learner: LearnerSection,
    /// `[completion]`.
    pub completion: CompletionSection,
    /// `[hosts]`: absent for a run on one host.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hosts: Option<HostsSection>,
    /// `[validation]`: absent for a run without a validation curve.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation: Option<ValidationSection>,
    /// `[demonstrations]`: absent for a run that learns from its own experience only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub demonstrations: Option<DemonstrationsSection>,
}

/// Parse `"a..b"` (a < b) as a half-open seed range.
pub fn parse_seed_range(s: &str) -> Option<std::ops::Range<u64>> {
    let (a, b) = s.trim().split_once("..")?;
    let (a, b): (u64, u64) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
    (a < b).then_some(a..b)
}

impl RunFile {
    /// Read, parse and validate `path`.
    pub fn load(path: &Path) -> Result<RunFile, RunFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| RunFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        RunFile::parse(&text, path)
    }

    /// Parse and validate TOML `text` (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<RunFile, RunFileError> {
        let rf: RunFile = toml::from_str(text).map_err(|e| RunFileError::Parse {
            path: path.to_path_buf(),
            detail: e.to_string().trim_end().to_string(),
        })?;
        rf.validate(path)?;
        Ok(rf)
    }

    /// The run file as TOML (the run directory's config copy).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// House seeds of training episodes.
    pub fn train_seeds(&self) -> std::ops::Range<u64> {
        parse_seed_range(&self.houses.train).unwrap_or(0..1)
    }

    /// The training house of a seed (of the run's house size).
    pub fn train_house(&self, seed: u64) -> crate::scene::HouseId {
        crate::scene::HouseId::new(self.houses.size, seed)
    }

    /// Map cells per side of the run's preset.
    pub fn map_cells(&self) -> usize {
        match self.run.preset {
            Preset::Default => 64,
            Preset::Paper => 128,
        }
    }

    /// Resolve a path of the run file: absolute as is; relative to the run file's directory
    /// if it exists there, else relative to the working directory.
    pub fn resolve(&self, run_file: &Path, p: &Path) -> PathBuf {
        if p.is_absolute() {
            return p.to_path_buf();
        }
        if let Some(dir) = run_file.parent() {
            let cand = dir.join(p);
            if cand.exists() {
                return cand;
            }
        }
        p.to_path_buf()
    }

    fn validate(&self, path: &Path) -> Result<(), RunFileError> {
        let bad = |key: &str, found: String, expected: &str| {
            Err(RunFileError::Invalid {
                path: path.to_path_buf(),
                key: key.to_string(),
                found,
                expected: expected.to_string(),
            })
        };
        if crate::ipc::RunPrefix::new(&self.run.name).is_err() || self.run.name.len() > 24 {
            return bad(
                "run.name",
                format!("{:?}", self.run.name),
                "1–24 characters from [A-Za-z0-9_-]",
            );
        }
        use crate::segmentation::WeightsMismatch;
        match self
            .run
            .segmentation
            .check_weights(self.run.segmentation_weights.as_deref())
        {
            Err(WeightsMismatch::Missing) => {
                return bad(
                    "run.segmentation_weights",
                    "nothing".into(),
                    "the segmentation network's weights file (run.segmentation = \"estimated\")",
                );
            }
            Err(WeightsMismatch::Unused(w)) => {
                return bad(
                    "run.segmentation_weights",
                    format!("{:?}", w.display().to_string()),
                    "no weights with run.segmentation = \"gt\" (only \"estimated\" uses them)",
                );
            }
            Ok(()) => {}
        }
        let split = crate::task::Split::Train.seeds_for(self.houses.size);
        match parse_seed_range(&self.houses.train) {
            Some(r) if split.contains(&r.start) && r.end <= split.end => {}
            _ => {
                return bad(
                    "houses.train",
                    format!("{:?}", self.houses.train),
                    &format!(
                        "a seed range \"a..b\" (a < b) inside the {} houses' train split {}..{}",
                        self.houses.size, split.start, split.end
                    ),
                );
            }
        }
        let a = &self.actors;
        // 0: every actor on other hosts; `launch train` refuses it unless it listens for them
        // (`--listen` or `[hosts]`), which a run file alone cannot tell.
        if a.count > crate::ipc::services::MAX_ACTORS {
            return bad(
                "actors.count",
                a.count.to_string(),
                &format!(
                    "0..={} (0: every actor on other hosts)",
                    crate::ipc::services::MAX_ACTORS
                ),
            );
        }
        for (key, v) in [
            ("actors.threads", a.threads),
            ("learner.threads", self.learner.threads),
            ("completion.threads", self.completion.threads),
        ] {
            if v == 0 || v > 64 {
                return bad(key, v.to_string(), "1..=64");
            }
        }
        if a.camera_width < 8
            || a.camera_height < 8
            || a.camera_width > 4096
            || a.camera_height > 4096
        {
            return bad(
                "actors.camera_width/camera_height",
                format!("{}×{}", a.camera_width, a.camera_height),
                "8..=4096 pixels each",
            );
        }
        if a.max_episode_steps == 0 {
            return bad(
                "actors.max_episode_steps",
                "0".into(),
                "at least 1 (the paper: 500)",
            );
        }
        for (key, v) in [
            ("actors.epsilon_start", a.epsilon_start),
            ("actors.epsilon_end", a.epsilon_end),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(key, v.to_string(), "a probability in [0, 1]");
            }
        }
        if a.weights_poll_steps == 0 {
            return bad("actors.weights_poll_steps", "0".into(), "at least 1");
        }
        match (a.action_mode, a.waypoint_steps) {
            (ActionMode::Step, Some(k)) => {
                return bad(
                    "actors.waypoint_steps",
                    k.to_string(),
                    "nothing with actors.action_mode = \"step\" (only \"waypoint\" uses it)",
                );
            }
            (ActionMode::Waypoint, None) => {
                return bad(
                    "actors.waypoint_steps",
                    "nothing".into(),
                    "1..=500 env steps per decision (actors.action_mode = \"waypoint\")",
                );
            }
            (ActionMode::Waypoint, Some(k)) if !(1..=500).contains(&k) => {
                return bad("actors.waypoint_steps", k.to_string(), "1..=500");
            }
            (ActionMode::Step, _) if !a.waypoint_goal.is_free() => {
                return bad(
                    "actors.waypoint_goal",
                    "\"frontier\"".into(),
                    "nothing with actors.action_mode = \"step\" (only \"waypoint\" uses it)",
                );
            }
            (ActionMode::Waypoint, _) if self.run.variant == Variant::Sa => {
                return bad(
                    "actors.action_mode",
                    "\"waypoint\"".into(),
                    "\"step\" for variant sa (its 8 sparse actions are no map pixels)",
                );
            }
            _ => {}
        }
        let l = &self.learner;
        if l.batch_size == 0 || l.batch_size > l.replay_capacity {
            return bad(
                "learner.batch_size",
                l.batch_size.to_string(),
                &format!("1..=replay_capacity ({})", l.replay_capacity),
            );
        }
        if l.replay_capacity < 2 || l.replay_capacity > 1_000_000 {
            return bad(
                "learner.replay_capacity",
                l.replay_capacity.to_string(),
                "2..=1000000",
            );
        }
        if !(l.gamma > 0.0 && l.gamma < 1.0) {
            return bad("learner.gamma", l.gamma.to_string(), "in (0, 1)");
        }
        if !(l.learning_rate > 0.0 && l.learning_rate < 1.0) {
            return bad(
                "learner.learning_rate",
                l.learning_rate.to_string(),
                "in (0, 1)",
            );
        }
        for (key, v) in [
            ("learner.target_update", l.target_update),
            ("learner.publish_every", l.publish_every),
            ("learner.checkpoint_every", l.checkpoint_every),
            ("learner.total_updates", l.total_updates),
        ] {
            if v == 0 {
                return bad(key, "0".into(), "at least 1");
            }
        }
        if l.warmup_transitions < l.batch_size || l.warmup_transitions > l.replay_capacity {
            return bad(
                "learner.warmup_transitions",
                l.warmup_transitions.to_string(),
                &format!(
                    "batch_size..=replay_capacity ({}..={})",
                    l.batch_size, l.replay_capacity
                ),
            );
        }
        if !(1..=MAX_N_STEP).contains(&l.n_step) {
            return bad(
                "learner.n_step",
                l.n_step.to_string(),
                &format!("1..={MAX_N_STEP}"),
            );
        }
        if !(l.updates_per_transition > 0.0 && l.updates_per_transition <= 64.0) {
            return bad(
                "learner.updates_per_transition",
                l.updates_per_transition.to_string(),
                "in (0, 64]",
            );
        }
        if self.completion.max_batch == 0 || self.completion.max_batch > 64 {
            return bad(
                "completion.max_batch",
                self.completion.max_batch.to_string(),
                "1..=64",
            );
        }
        if let Some(h) = &self.hosts
            && let Some(problem) = endpoint_problem(&h.head)
        {
            return bad("hosts.head", format!("{:?}", h.head), &problem);
        }
        if let Some(d) = &self.demonstrations {
            self.validate_demonstrations(d, path)?;
        }
        if let Some(v) = &self.validation {
            if v.every_updates == 0 {
                return bad("validation.every_updates", "0".into(), "≥ 1");
            }
            if v.count == 0 {
                return bad("validation.count", "0".into(), "≥ 1");
            }
            if v.max_steps == 0 || v.max_steps > 10_000 {
                return bad("validation.max_steps", v.max_steps.to_string(), "1..=10000");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
