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
    /// Env steps (over all actors) of the linear decay.
    pub epsilon_decay_steps: u64,
    /// Steps between looks for new broadcast weights.
    pub weights_poll_steps: u32,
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
    /// The head host's endpoint, `tcp/HOST:PORT`: where `launch train` listens and where
    /// `launch actors` connects (each can override it on its command line).
    pub head: String,
    /// Zenoh link compression on the bridge (applies when both ends enable it).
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

/// Why `endpoint` is not `tcp/HOST:PORT` (`None` when it is).
pub fn endpoint_problem(endpoint: &str) -> Option<String> {
    let Some(addr) = endpoint.strip_prefix("tcp/") else {
        return Some("expected tcp/HOST:PORT (only the TCP transport is built in)".into());
    };
    let Some((host, port)) = addr.rsplit_once(':') else {
        return Some("expected tcp/HOST:PORT, found no port".into());
    };
    if host.is_empty() {
        return Some("expected tcp/HOST:PORT, found no host".into());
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
        if (a.count == 0 && self.hosts.is_none()) || a.count > crate::ipc::services::MAX_ACTORS {
            return bad(
                "actors.count",
                a.count.to_string(),
                &format!(
                    "1..={} (0 only with a [hosts] section: every actor on other hosts)",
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
mod tests {
    use super::*;

    /// The example of the module docs.
    pub(crate) const EXAMPLE: &str = r#"
[run]
name = "sscnav-default"
seed = 0
preset = "default"
variant = "sscnav"
segmentation = "gt"

[houses]
size = "default"
train = "0..200"
eval_episodes = "data/episodes/test.json"

[actors]
count = 2
threads = 1
camera_width = 160
camera_height = 120
max_episode_steps = 500
epsilon_start = 1.0
epsilon_end = 0.05
epsilon_decay_steps = 20000
weights_poll_steps = 10

[learner]
threads = 1
replay_capacity = 4000
batch_size = 16
gamma = 0.99
learning_rate = 0.0001
target_update = 500
publish_every = 20
warmup_transitions = 500
checkpoint_every = 250
total_updates = 20000
updates_per_transition = 0.25

[completion]
weights = "weights/completion-default.safetensors"
threads = 1
max_batch = 8
"#;

    fn p() -> &'static Path {
        Path::new("run.toml")
    }

    #[test]
    fn the_documented_example_parses_and_round_trips() {
        let rf = RunFile::parse(EXAMPLE, p()).unwrap();
        assert_eq!(rf.actors.count, 2);
        assert_eq!(rf.run.variant, Variant::Sscnav);
        assert_eq!(rf.train_seeds(), 0..200);
        assert_eq!(rf.map_cells(), 64);
        assert_eq!(RunFile::parse(&rf.to_toml(), p()).unwrap(), rf);
        // n_step: 1 when absent and then not written; another value round-trips.
        assert_eq!(rf.learner.n_step, 1);
        assert!(!rf.to_toml().contains("n_step"));
        let three = RunFile::parse(
            &EXAMPLE.replace(
                "updates_per_transition = 0.25",
                "updates_per_transition = 0.25\nn_step = 3",
            ),
            p(),
        )
        .unwrap();
        assert_eq!(three.learner.n_step, 3);
        assert_eq!(RunFile::parse(&three.to_toml(), p()).unwrap(), three);
    }

    #[test]
    fn an_unknown_key_is_named() {
        let text = EXAMPLE.replace("count = 2", "count = 2\nnum_actors = 3");
        let err = RunFile::parse(&text, p()).unwrap_err().to_string();
        assert!(
            err.contains("run.toml") && err.contains("num_actors"),
            "{err}"
        );
    }

    #[test]
    fn impossible_values_are_refused_naming_the_key() {
        for (from, to, key) in [
            ("count = 2", "count = 0", "actors.count"),
            ("gamma = 0.99", "gamma = 1.5", "learner.gamma"),
            (
                "train = \"0..200\"",
                "train = \"20000..20100\"",
                "houses.train",
            ),
            ("batch_size = 16", "batch_size = 5000", "learner.batch_size"),
            (
                "epsilon_end = 0.05",
                "epsilon_end = 2.0",
                "actors.epsilon_end",
            ),
            ("name = \"sscnav-default\"", "name = \"a b\"", "run.name"),
            (
                "updates_per_transition = 0.25",
                "updates_per_transition = 0.25\nn_step = 0",
                "learner.n_step",
            ),
            (
                "updates_per_transition = 0.25",
                "updates_per_transition = 0.25\nn_step = 33",
                "learner.n_step",
            ),
        ] {
            let err = RunFile::parse(&EXAMPLE.replace(from, to), p())
                .unwrap_err()
                .to_string();
            assert!(err.contains(key), "{to}: {err}");
        }
        let err = RunFile::parse(
            &EXAMPLE.replace("variant = \"sscnav\"", "variant = \"xyz\""),
            p(),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("variant") && err.contains("xyz"), "{err}");
    }

    #[test]
    fn estimated_segmentation_needs_its_weights_and_only_it_takes_them() {
        use crate::segmentation::Segmentation;
        let est = |extra: &str| {
            EXAMPLE.replace(
                "segmentation = \"gt\"",
                &format!("segmentation = \"estimated\"{extra}"),
            )
        };
        let err = RunFile::parse(&est(""), p()).unwrap_err().to_string();
        assert!(err.contains("run.segmentation_weights"), "{err}");
        let rf =
            RunFile::parse(&est("\nsegmentation_weights = \"w/seg.safetensors\""), p()).unwrap();
        assert_eq!(rf.run.segmentation, Segmentation::Estimated);
        assert_eq!(
            rf.run.segmentation_weights.as_deref(),
            Some(Path::new("w/seg.safetensors"))
        );
        assert_eq!(RunFile::parse(&rf.to_toml(), p()).unwrap(), rf);
        let gt_with = EXAMPLE.replace(
            "segmentation = \"gt\"",
            "segmentation = \"gt\"\nsegmentation_weights = \"w.safetensors\"",
        );
        let err = RunFile::parse(&gt_with, p()).unwrap_err().to_string();
        assert!(
            err.contains("run.segmentation_weights") && err.contains("w.safetensors"),
            "{err}"
        );
        let err = RunFile::parse(
            &EXAMPLE.replace("segmentation = \"gt\"", "segmentation = \"rednet\""),
            p(),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("rednet") && err.contains("estimated"), "{err}");
    }

    #[test]
    fn a_hosts_section_names_the_head_and_lets_the_head_run_no_actor() {
        let hosts =
            format!("{EXAMPLE}\n[hosts]\nhead = \"tcp/10.0.0.5:7447\"\ncompression = true\n");
        let rf = RunFile::parse(&hosts, p()).unwrap();
        assert_eq!(
            rf.hosts,
            Some(HostsSection {
                head: "tcp/10.0.0.5:7447".into(),
                compression: true
            })
        );
        assert_eq!(RunFile::parse(&rf.to_toml(), p()).unwrap(), rf);
        // Every actor on other hosts: allowed only with [hosts].
        RunFile::parse(&hosts.replace("count = 2", "count = 0"), p()).unwrap();
        for (bad, says) in [
            ("udp/10.0.0.5:7447", "only the TCP transport"),
            ("tcp/10.0.0.5", "no port"),
            ("tcp/10.0.0.5:70000", "not 0..65535"),
        ] {
            let err = RunFile::parse(&hosts.replace("tcp/10.0.0.5:7447", bad), p())
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("hosts.head") && err.contains(says),
                "{bad}: {err}"
            );
        }
        let err = RunFile::parse(&format!("{hosts}port = 1\n"), p())
            .unwrap_err()
            .to_string();
        assert!(err.contains("port"), "{err}");
    }

    #[test]
    fn a_validation_section_is_checked_and_round_trips() {
        let v = format!(
            "{EXAMPLE}\n[validation]\nepisodes = \"data/episodes/val.json\"\nevery_updates = 500\ncount = 100\nmax_steps = 150\n"
        );
        let rf = RunFile::parse(&v, p()).unwrap();
        assert_eq!(rf.validation.as_ref().unwrap().every_updates, 500);
        assert_eq!(RunFile::parse(&rf.to_toml(), p()).unwrap(), rf);
        for (from, to, key) in [
            (
                "every_updates = 500",
                "every_updates = 0",
                "validation.every_updates",
            ),
            ("count = 100", "count = 0", "validation.count"),
            ("max_steps = 150", "max_steps = 0", "validation.max_steps"),
        ] {
            let err = RunFile::parse(&v.replace(from, to), p())
                .unwrap_err()
                .to_string();
            assert!(err.contains(key), "{to}: {err}");
        }
    }

    #[test]
    fn the_table1_run_files_differ_only_in_name_seed_and_variant() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/table1");
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        files.sort();
        assert_eq!(
            files.len(),
            9,
            "3 seeds of SSCNav and -CF, 1 of -F, /BC, /SA"
        );
        let mut first: Option<RunFile> = None;
        let mut variants = std::collections::BTreeMap::new();
        for f in &files {
            let mut rf = RunFile::load(f).unwrap();
            assert!(rf.validation.is_some(), "{}", f.display());
            *variants.entry(rf.run.variant.paper_name()).or_insert(0) += 1;
            rf.run.name.clear();
            rf.run.seed = 0;
            rf.run.variant = Variant::Sscnav;
            match &first {
                None => first = Some(rf),
                Some(a) => assert_eq!(&rf, a, "{} differs in more", f.display()),
            }
        }
        assert_eq!(variants["SSCNav"], 3);
        assert_eq!(variants["SSCNav-CF"], 3);
    }

    #[test]
    fn the_learner_trials_differ_from_their_base_run_only_in_what_they_try() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/table1");
        // trial file, base run file, what the trial changes (everything else must agree).
        type Change = fn(&mut RunFile, &RunFile);
        let trials: [(&str, &str, Change); 2] = [
            ("sscnav-replay50k.toml", "sscnav-s1.toml", |t, b| {
                t.learner.replay_capacity = b.learner.replay_capacity;
            }),
            ("cf-nstep3.toml", "cf-s1.toml", |t, b| {
                assert_eq!(t.learner.n_step, 3);
                t.learner.n_step = b.learner.n_step;
            }),
        ];
        let mut found: Vec<String> = std::fs::read_dir(dir.join("trials"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        found.sort();
        let mut named: Vec<String> = trials.iter().map(|t| t.0.to_string()).collect();
        named.sort();
        assert_eq!(found, named, "every trial file is checked here");
        for (trial, base, undo) in trials {
            let mut t = RunFile::load(&dir.join("trials").join(trial)).unwrap();
            let b = RunFile::load(&dir.join(base)).unwrap();
            undo(&mut t, &b);
            assert!(t.run.name.starts_with("trial-"), "{trial}");
            t.run.name = b.run.name.clone();
            // A trial's budget may be shorter.
            assert!(
                t.learner.total_updates <= b.learner.total_updates,
                "{trial}"
            );
            t.learner.total_updates = b.learner.total_updates;
            // Paths are written relative to the file (one directory deeper).
            t.houses.eval_episodes = b.houses.eval_episodes.clone();
            t.completion.weights = b.completion.weights.clone();
            if let (Some(tv), Some(bv)) = (&mut t.validation, &b.validation) {
                tv.episodes = bv.episodes.clone();
            }
            assert_eq!(t, b, "{trial} differs from {base} in more");
        }
    }

    #[test]
    fn the_estimated_table1_run_files_differ_from_their_g_plus_twins_only_in_semantics() {
        use crate::segmentation::Segmentation;
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/table1");
        let dir = root.join("estimated");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let f = e.unwrap().path();
            if f.extension().is_none_or(|e| e != "toml") {
                continue;
            }
            n += 1;
            let twin = root.join(f.file_name().unwrap());
            let (mut est, mut gt) = (RunFile::load(&f).unwrap(), RunFile::load(&twin).unwrap());
            assert_eq!(
                est.run.segmentation,
                Segmentation::Estimated,
                "{}",
                f.display()
            );
            assert_eq!(gt.run.segmentation, Segmentation::Gt, "{}", twin.display());
            // The files they name exist and are the ones of the twin where they should be.
            let file = |rf: &RunFile, at: &Path, p: &Path| {
                std::fs::canonicalize(rf.resolve(at, p))
                    .unwrap_or_else(|e| panic!("{} names {}: {e}", at.display(), p.display()))
            };
            let seg = est.run.segmentation_weights.clone().unwrap();
            assert!(file(&est, &f, &seg).ends_with("weights/segmentation-default.safetensors"));
            assert!(
                file(&est, &f, &est.completion.weights)
                    .ends_with("weights/completion-seg.safetensors")
            );
            for (a, b) in [
                (
                    est.houses.eval_episodes.clone(),
                    gt.houses.eval_episodes.clone(),
                ),
                (
                    est.validation.as_ref().unwrap().episodes.clone(),
                    gt.validation.as_ref().unwrap().episodes.clone(),
                ),
            ] {
                assert_eq!(file(&est, &f, &a), file(&gt, &twin, &b), "{}", f.display());
            }
            assert_eq!((est.actors.count, gt.actors.count), (2, 1));
            // Everything else is identical.
            for rf in [&mut est, &mut gt] {
                rf.run.name.clear();
                rf.run.segmentation = Segmentation::Gt;
                rf.run.segmentation_weights = None;
                rf.completion.weights = PathBuf::new();
                rf.houses.eval_episodes = PathBuf::new();
                rf.validation.as_mut().unwrap().episodes = PathBuf::new();
                rf.actors.count = 0;
            }
            assert_eq!(
                est,
                gt,
                "{} differs from {} in more",
                f.display(),
                twin.display()
            );
        }
        assert_eq!(n, 2, "SSCNav and -CF with estimated semantics");
    }

    #[test]
    fn large_houses_train_on_their_own_split() {
        use crate::scene::{HouseId, HouseSize};
        let large = EXAMPLE.replace("size = \"default\"", "size = \"large\"");
        // A default-size range is not in the large houses' train split.
        let err = RunFile::parse(&large, p()).unwrap_err().to_string();
        assert!(
            err.contains("houses.train") && err.contains("30000..40000"),
            "{err}"
        );
        let rf = RunFile::parse(&large.replace("\"0..200\"", "\"30000..30500\""), p()).unwrap();
        assert_eq!(rf.train_seeds(), 30_000..30_500);
        assert_eq!(
            rf.train_house(30_007),
            HouseId::new(HouseSize::Large, 30_007)
        );
        // The key is required like every other, and its value checked.
        let err = RunFile::parse(&EXAMPLE.replace("size = \"default\"\n", ""), p())
            .unwrap_err()
            .to_string();
        assert!(err.contains("size"), "{err}");
        let err = RunFile::parse(
            &EXAMPLE.replace("size = \"default\"", "size = \"huge\""),
            p(),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("huge"), "{err}");
    }
}
