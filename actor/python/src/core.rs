//! The environment core behind `sscnav.ObjectNavEnv` and `sscnav.VectorEnv`, in plain Rust
//! (no Python in it, so `cargo test --workspace` tests it on a machine without Python).
//!
//! A [`World`] is what every environment of one setting shares: the episodes (a file, or
//! sampled from a split's houses), the camera, step limit and semantics. A [`Core`] is one
//! environment: its own random stream (which episode comes next), the last few houses it
//! built ([`HOUSES_KEPT`]: a house's grid and goal fields are built once), the running
//! episode, and its observation written into caller-owned buffers ([`Slot`]), so a batch
//! of cores fills one array per observation key ([`Batch`]).
//!
//! Actions are the project's [`Action`]s as a discrete space ([`ActionSet`]): by default
//! [`NUM_ACTIONS`], where `k` in `0..8` is the /SA sparse action `Sparse(k)` (turn right
//! `k · 45°`, move forward 0.25 m) and [`STOP`] (8) is `Stop`; or the paper's spatial action
//! map, a pixel of the 64 × 64 egocentric map (`row · 64 + col`, row 0 farthest ahead, as in
//! the `egomap` observation) the agent turns toward and moves ≤ 0.25 m to, and `64²` stop. With `stop_checker` on, the project's stop checker runs before
//! each action from the current pose, exactly as `actor eval`'s runner does, and replaces
//! the action with `Stop` when it says stop.

use actor::eval::results::StopReason;
use actor::eval::semantics::{Semantics, SemanticsSpec};
use actor::eval::stop_rule::StopRule;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sscnav_common::geom::{Pose, wrap_angle};
use sscnav_common::labels::{Category, TARGETS, UNKNOWN_CHANNEL};
use sscnav_common::mapping::{AgentWindow, EgoMapper, MapConfig, PixelLabels, TopDownMap};
use sscnav_common::scene::{HouseId, HouseSize};
use sscnav_common::task::{
    Action, Env, EnvConfig, Episode, EpisodeFile, Observation, SamplerConfig, Split,
    sample_episodes,
};
use std::path::PathBuf;
use std::sync::Arc;

/// Size of the discrete action space: 8 sparse moves and stop.
pub const NUM_ACTIONS: i64 = 9;
/// The action that ends the episode.
pub const STOP: i64 = 8;
/// Houses a core keeps built (grid, rasterizer, goal fields) for episodes that come back.
pub const HOUSES_KEPT: usize = 4;
/// Episodes sampled from a split before a category filter gives up.
const SAMPLE_TRIES: usize = 200;

/// The discrete action space of an environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionSet {
    /// `Sparse(k)` for `k` in `0..8`, then stop (/SA).
    Sparse,
    /// A pixel of the egocentric map's window (`MoveToward` its centre), then stop (SSCNav).
    Spatial,
}

impl ActionSet {
    /// The set named `"sparse"` or `"spatial"`.
    pub fn parse(name: &str) -> Result<ActionSet, CoreError> {
        match name {
            "sparse" => Ok(ActionSet::Sparse),
            "spatial" => Ok(ActionSet::Spatial),
            other => Err(CoreError::Value(format!(
                "unknown actions '{other}': expected 'sparse' (8 moves + stop) or 'spatial' (a pixel of the 64 × 64 map + stop)"
            ))),
        }
    }

    /// Number of actions, the stop action included.
    pub fn len(self) -> i64 {
        self.stop() + 1
    }

    /// Always false: every set has at least the stop action.
    pub fn is_empty(self) -> bool {
        false
    }

    /// The index of the stop action (the last one).
    pub fn stop(self) -> i64 {
        match self {
            ActionSet::Sparse => STOP,
            ActionSet::Spatial => (MapConfig::default_preset().cells.pow(2)) as i64,
        }
    }

    /// The project's action of index `action` taken at `pose`.
    pub fn decode(self, action: i64, pose: &Pose) -> Result<Action, CoreError> {
        let stop = self.stop();
        match (self, action) {
            (_, a) if a == stop => Ok(Action::Stop),
            (ActionSet::Sparse, 0..=7) => Ok(Action::Sparse(action as u8)),
            (ActionSet::Spatial, a) if (0..stop).contains(&a) => {
                let cfg = MapConfig::default_preset();
                let (row, col) = (a as usize / cfg.cells, a as usize % cfg.cells);
                let [x, z] = AgentWindow::new(pose, &cfg).cell_center_world(row, col);
                Ok(Action::MoveToward { x, z })
            }
            (ActionSet::Sparse, _) => Err(CoreError::Value(format!(
                "action {action} out of range: expected an integer in 0..{NUM_ACTIONS} \
                 (k in 0..8: turn right k·45° and move 0.25 m; {STOP}: stop)"
            ))),
            (ActionSet::Spatial, _) => Err(CoreError::Value(format!(
                "action {action} out of range: expected an integer in 0..{} (row · 64 + col of \
                 the 64 × 64 egocentric map, row 0 farthest ahead; {stop}: stop)",
                stop + 1
            ))),
        }
    }
}

/// What went wrong, by the Python exception it becomes.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// A bad argument (`ValueError`).
    #[error("{0}")]
    Value(String),
    /// A file that is missing or unreadable (`FileNotFoundError`).
    #[error("{0}")]
    File(String),
    /// A call in the wrong state: step before reset, after the end, on a closed env
    /// (`RuntimeError`).
    #[error("{0}")]
    State(String),
}

/// Where episodes come from.
#[derive(Debug, Clone)]
pub enum Episodes {
    /// An episode file (`data/episodes/*.json`).
    File(PathBuf),
    /// Sampled on each reset from the split's houses of a size, as training actors do.
    Split(Split, HouseSize),
}

/// The settings of one environment kind.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Episode source.
    pub episodes: Episodes,
    /// Camera width, pixels.
    pub width: usize,
    /// Camera height, pixels.
    pub height: usize,
    /// Step limit.
    pub max_steps: u32,
    /// Ground-truth or estimated semantics (the network's weights for estimated).
    pub semantics: SemanticsSpec,
    /// Whether observations carry the 5-frame egocentric top-down map.
    pub egomap: bool,
    /// Whether the project's stop checker ends episodes (as in `actor eval`).
    pub stop_checker: bool,
    /// Target categories to keep (empty: all seven).
    pub categories: Vec<Category>,
    /// The action space.
    pub actions: ActionSet,
}

/// What every core of one setting shares (read-only).
#[derive(Debug)]
pub struct World {
    settings: Settings,
    env_config: EnvConfig,
    semantics: Semantics,
    episodes: Vec<Episode>,
}

/// Parse target category names, naming an unknown one and the valid ones.
pub fn parse_categories(names: &[String]) -> Result<Vec<Category>, CoreError> {
    names
        .iter()
        .map(|n| match n.parse::<Category>() {
            Ok(c) if c.is_target() => Ok(c),
            _ => Err(CoreError::Value(format!(
                "unknown target category '{n}': expected one of {}",
                target_names().join(", ")
            ))),
        })
        .collect()
}

/// The seven target names in `objectgoal` index order.
pub fn target_names() -> Vec<&'static str> {
    TARGETS.iter().map(|c| c.name()).collect()
}

impl World {
    /// Check the settings and load what they name (the episode file, the segmentation
    /// network): a missing file, an episode of an unknown category or house, a zero camera
    /// size are refused here, naming what is wrong.
    pub fn new(settings: Settings) -> Result<Arc<World>, CoreError> {
        let s = &settings;
        if s.width == 0 || s.height == 0 || s.width > 4096 || s.height > 4096 {
            return Err(CoreError::Value(format!(
                "camera {}x{}: width and height must be in 1..=4096",
                s.width, s.height
            )));
        }
        if s.max_steps == 0 {
            return Err(CoreError::Value("max_steps must be at least 1".into()));
        }
        let mut env_config = EnvConfig::new(s.width, s.height);
        env_config.max_steps = s.max_steps;
        let semantics = s
            .semantics
            .load(&env_config.camera)
            .map_err(|e| CoreError::File(format!("semantics: {e:#}")))?;
        let episodes = match &s.episodes {
            Episodes::File(path) => load_episodes(path, &s.categories)?,
            Episodes::Split(..) => Vec::new(),
        };
        Ok(Arc::new(World {
            settings,
            env_config,
            semantics,
            episodes,
        }))
    }

    /// The settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Episodes of the file (after the category filter); empty for a split.
    pub fn episodes(&self) -> &[Episode] {
        &self.episodes
    }

    /// Cells per side of the egocentric map (0 when it is off).
    pub fn egomap_cells(&self) -> usize {
        if self.settings.egomap {
            MapConfig::default_preset().cells
        } else {
            0
        }
    }
}

fn load_episodes(path: &std::path::Path, keep: &[Category]) -> Result<Vec<Episode>, CoreError> {
    if !path.is_file() {
        return Err(CoreError::File(format!(
            "episode file {} does not exist (or is not a file)",
            path.display()
        )));
    }
    let file = EpisodeFile::load(path).map_err(|e| CoreError::Value(e.to_string()))?;
    let mut out = Vec::new();
    for (i, ep) in file.episodes.into_iter().enumerate() {
        let bad = |what: String| {
            CoreError::Value(format!(
                "episode file {}: episode #{i} (id '{}'): {what}",
                path.display(),
                ep.episode_id
            ))
        };
        let cat = ep.category().map_err(|e| bad(e.to_string()))?;
        if ep.house_id().is_none() {
            return Err(bad(format!(
                "scene id '{}' is not a generated house",
                ep.scene_id
            )));
        }
        if keep.is_empty() || keep.contains(&cat) {
            out.push(ep);
        }
    }
    if out.is_empty() {
        return Err(CoreError::Value(format!(
            "episode file {} has no episode{}",
            path.display(),
            if keep.is_empty() {
                String::new()
            } else {
                format!(
                    " of the categories {}",
                    keep.iter().map(|c| c.name()).collect::<Vec<_>>().join(", ")
                )
            }
        )));
    }
    Ok(out)
}

/// Side information of the running episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Info {
    /// Episode id.
    pub episode_id: String,
    /// House.
    pub scene_id: String,
    /// Target category name.
    pub category: &'static str,
    /// Shortest path length from the start (what SPL divides by), metres.
    pub geodesic_distance: f32,
    /// Geodesic distance to the closest target's success region now, metres.
    pub distance_to_goal: f32,
    /// Whether the episode ended with success (only ever true at its end).
    pub success: bool,
    /// SPL at the end of the episode, `None` before.
    pub spl: Option<f32>,
    /// Actions taken.
    pub steps: u32,
    /// Steps with a collision.
    pub collisions: u32,
    /// Length walked, metres.
    pub path_length: f32,
    /// Why the episode ended, `None` while it runs.
    pub stop_reason: Option<StopReason>,
}

/// What one step returns besides the observation.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Reward (the paper's terms summed).
    pub reward: f32,
    /// Ended by a stop (the agent's or the stop checker's).
    pub terminated: bool,
    /// Ended by the step limit.
    pub truncated: bool,
    /// Side information after the step.
    pub info: Info,
}

#[derive(Debug)]
struct Built {
    id: HouseId,
    env: Env,
    stop: StopRule,
}

#[derive(Debug)]
struct Running {
    house: HouseId,
    category: Category,
    start: Pose,
    obs: Observation,
    info: Info,
}

/// One environment (see the [module documentation](self)).
#[derive(Debug)]
pub struct Core {
    world: Arc<World>,
    rng: ChaCha8Rng,
    houses: Vec<Built>,
    run: Option<Running>,
    mapper: Option<EgoMapper>,
    labels: Vec<Option<Category>>,
    egomap: TopDownMap,
    closed: bool,
}

impl Core {
    /// A core of a world, not reset yet.
    pub fn new(world: Arc<World>) -> Result<Core, CoreError> {
        let mapper = if world.settings.egomap {
            Some(
                EgoMapper::new(MapConfig::default_preset(), &world.env_config.camera)
                    .map_err(|e| CoreError::Value(e.to_string()))?,
            )
        } else {
            None
        };
        Ok(Core {
            rng: ChaCha8Rng::seed_from_u64(0),
            houses: Vec::new(),
            run: None,
            mapper,
            labels: Vec::new(),
            egomap: TopDownMap::unknown(world.egomap_cells()),
            closed: false,
            world,
        })
    }

    /// The world it runs in.
    pub fn world(&self) -> &World {
        &self.world
    }

    fn check_open(&self) -> Result<(), CoreError> {
        if self.closed {
            Err(CoreError::State("the environment is closed".into()))
        } else {
            Ok(())
        }
    }

    /// Start an episode. `seed` restarts the core's random stream (`None` continues it);
    /// the episode is the file's `index`-th (after the category filter) when given, else
    /// drawn from the stream.
    pub fn reset(&mut self, seed: Option<u64>, index: Option<usize>) -> Result<Info, CoreError> {
        self.check_open()?;
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
        }
        let episode = self.next_episode(index)?;
        let category = episode
            .category()
            .map_err(|e| CoreError::Value(e.to_string()))?;
        let id = episode.house_id().ok_or_else(|| {
            CoreError::Value(format!(
                "scene id '{}' is not a generated house",
                episode.scene_id
            ))
        })?;
        let w = &self.world;
        let at = match self.houses.iter().position(|h| h.id == id) {
            Some(i) => i,
            None => {
                if self.houses.len() >= HOUSES_KEPT {
                    self.houses.remove(0);
                }
                let env = Env::for_house(id, w.env_config.clone());
                let stop = StopRule::with_semantics(&env, &w.semantics);
                self.houses.push(Built { id, env, stop });
                self.houses.len() - 1
            }
        };
        let h = &mut self.houses[at];
        let bad = |e: &dyn std::fmt::Display| {
            CoreError::Value(format!("episode '{}': {e}", episode.episode_id))
        };
        let obs = h.env.reset(&episode).map_err(|e| bad(&e))?;
        let start = obs.pose;
        let geodesic = h
            .env
            .geodesic_distance(category, start.xz())
            .unwrap_or(episode.info.geodesic_distance);
        let distance = h
            .env
            .goal_field(category)
            .distance_at(start.position[0], start.position[2]);
        h.stop.label(&obs, &mut self.labels).map_err(|e| bad(&e))?;
        if let Some(m) = self.mapper.as_mut() {
            m.clear();
        }
        let info = Info {
            episode_id: episode.episode_id.clone(),
            scene_id: episode.scene_id.clone(),
            category: category.name(),
            geodesic_distance: geodesic,
            distance_to_goal: distance,
            success: false,
            spl: None,
            steps: 0,
            collisions: 0,
            path_length: 0.0,
            stop_reason: None,
        };
        self.run = Some(Running {
            house: id,
            category,
            start,
            obs,
            info: info.clone(),
        });
        self.update_map()?;
        Ok(info)
    }

    fn next_episode(&mut self, index: Option<usize>) -> Result<Episode, CoreError> {
        let w = self.world.clone();
        match &w.settings.episodes {
            Episodes::File(path) => {
                let n = w.episodes.len();
                let i = match index {
                    Some(i) if i < n => i,
                    Some(i) => {
                        return Err(CoreError::Value(format!(
                            "episode index {i} out of range: {} holds {n} episodes{}",
                            path.display(),
                            if w.settings.categories.is_empty() {
                                ""
                            } else {
                                " of the chosen categories"
                            }
                        )));
                    }
                    None => self.rng.random_range(0..n),
                };
                Ok(w.episodes[i].clone())
            }
            Episodes::Split(split, size) => {
                if index.is_some() {
                    return Err(CoreError::Value(
                        "an episode index needs an episode file (this environment samples its episodes from a split)"
                            .into(),
                    ));
                }
                for _ in 0..SAMPLE_TRIES {
                    let s: u64 = self.rng.random();
                    let size = *size;
                    let mut eps = sample_episodes(
                        split.seeds_for(size),
                        1,
                        s,
                        &SamplerConfig::default(),
                        |seed| HouseId::new(size, seed).generate(),
                        |_| {},
                    )
                    .map_err(|e| CoreError::Value(format!("sampling an episode: {e}")))?;
                    let mut ep = eps.remove(0);
                    let keep = w.settings.categories.is_empty()
                        || ep
                            .category()
                            .is_ok_and(|c| w.settings.categories.contains(&c));
                    if keep {
                        ep.episode_id = format!("{}-{s:016x}", split.name());
                        return Ok(ep);
                    }
                }
                Err(CoreError::Value(format!(
                    "no episode of the chosen categories in {SAMPLE_TRIES} samples of the {} split",
                    split.name()
                )))
            }
        }
    }

    fn update_map(&mut self) -> Result<(), CoreError> {
        let (Some(m), Some(run)) = (self.mapper.as_mut(), self.run.as_ref()) else {
            return Ok(());
        };
        m.push(
            &run.obs.pose,
            &run.obs.depth,
            PixelLabels::Categories(&self.labels),
        )
        .map_err(|e| CoreError::Value(format!("egocentric map: {e}")))?;
        m.map_into(&run.obs.pose, &mut self.egomap);
        Ok(())
    }

    /// Take one action (see the [module documentation](self)).
    pub fn step(&mut self, action: i64) -> Result<Step, CoreError> {
        self.check_open()?;
        let Some(run) = self.run.as_mut() else {
            return Err(CoreError::State("step() before reset()".into()));
        };
        let mut act = self.world.settings.actions.decode(action, &run.obs.pose)?;
        if run.info.stop_reason.is_some() {
            return Err(CoreError::State(format!(
                "step() after episode '{}' ended: call reset()",
                run.info.episode_id
            )));
        }
        let h = self
            .houses
            .iter_mut()
            .find(|h| h.id == run.house)
            .ok_or_else(|| CoreError::State("the episode's house is gone".into()))?;
        let bad = |e: &dyn std::fmt::Display| {
            CoreError::State(format!("episode '{}': {e}", run.info.episode_id))
        };
        let mut reason = StopReason::Agent;
        if self.world.settings.stop_checker {
            let verdict = h
                .stop
                .check_observed(&h.env, &run.obs, &self.labels, run.category)
                .map_err(|e| bad(&e))?;
            if verdict.stop {
                act = Action::Stop;
                reason = StopReason::StopChecker;
            }
        }
        let r = h.env.step(act).map_err(|e| bad(&e))?;
        h.stop
            .label(&r.observation, &mut self.labels)
            .map_err(|e| bad(&e))?;
        let stopped = act == Action::Stop;
        let i = &mut run.info;
        i.distance_to_goal = r.info.distance_to_goal;
        i.success = r.info.success;
        i.spl = r.info.spl;
        i.steps = r.info.steps;
        i.collisions = r.info.collisions;
        i.path_length = r.info.path_length;
        if r.done {
            i.stop_reason = Some(if stopped {
                reason
            } else {
                StopReason::StepLimit
            });
        }
        let info = i.clone();
        run.obs = r.observation;
        self.update_map()?;
        Ok(Step {
            reward: r.reward,
            terminated: r.done && stopped,
            truncated: r.done && !stopped,
            info,
        })
    }

    /// Gymnasium 1.x autoreset (next-step mode): after an episode's last step, the next call
    /// ignores `action`, starts the next episode from the core's stream and returns its
    /// first observation with reward 0 and neither flag set (`true` in the second place).
    pub fn step_or_reset(&mut self, action: i64) -> Result<(Step, bool), CoreError> {
        let ended = self
            .run
            .as_ref()
            .is_some_and(|r| r.info.stop_reason.is_some());
        if ended {
            let info = self.reset(None, None)?;
            let step = Step {
                reward: 0.0,
                terminated: false,
                truncated: false,
                info,
            };
            return Ok((step, true));
        }
        Ok((self.step(action)?, false))
    }

    /// Write the current observation into `slot` (sized by [`Batch`] for this world).
    pub fn write_obs(&self, slot: Slot<'_>) -> Result<(), CoreError> {
        self.check_open()?;
        let run = self
            .run
            .as_ref()
            .ok_or_else(|| CoreError::State("no observation before reset()".into()))?;
        fill_slot(
            slot,
            &run.obs,
            &self.labels,
            &run.start,
            run.category,
            &self.egomap,
        );
        Ok(())
    }

    /// The current colour frame (`height × width × 3` bytes), `None` before a reset.
    pub fn rgb(&self) -> Option<&[u8]> {
        self.run.as_ref().map(|r| r.obs.rgb.as_slice())
    }

    /// The running episode's side information, `None` before a reset.
    pub fn info(&self) -> Option<&Info> {
        self.run.as_ref().map(|r| &r.info)
    }

    /// Free the houses; every later call fails with a "closed" error.
    pub fn close(&mut self) {
        self.closed = true;
        self.houses.clear();
        self.run = None;
    }
}

/// Write one observation into `slot`: the frame, its labels as map channels, the goal's
/// target index, compass and GPS relative to `start`, the egocentric map (when the slot has
/// room for one). The evaluator's Python agents see exactly what the environments return.
pub fn fill_slot(
    slot: Slot<'_>,
    obs: &Observation,
    labels: &[Option<Category>],
    start: &Pose,
    category: Category,
    egomap: &TopDownMap,
) {
    slot.rgb.copy_from_slice(&obs.rgb);
    slot.depth.copy_from_slice(&obs.depth);
    for (d, l) in slot.semantic.iter_mut().zip(labels) {
        *d = l.map_or(UNKNOWN_CHANNEL as u8, |c| c.channel() as u8);
    }
    *slot.objectgoal = category.target_index().unwrap_or(0) as i64;
    *slot.compass = wrap_angle(obs.pose.heading - start.heading);
    let (right, forward) = start.world_to_agent(obs.pose.xz());
    slot.gps.copy_from_slice(&[forward, right]);
    let n = slot.egomap.len();
    slot.egomap.copy_from_slice(&egomap.labels[..n]);
}

/// One environment's share of a [`Batch`].
#[derive(Debug)]
pub struct Slot<'a> {
    /// `height × width × 3` colour bytes.
    pub rgb: &'a mut [u8],
    /// `height × width` z-depth, metres.
    pub depth: &'a mut [f32],
    /// `height × width` category channel per pixel (40: none).
    pub semantic: &'a mut [u8],
    /// Target index into the seven targets.
    pub objectgoal: &'a mut i64,
    /// Heading relative to the start, radians in `(-π, π]`.
    pub compass: &'a mut f32,
    /// `[forward, right]` metres from the start, in the start's frame (Habitat's GPS).
    pub gps: &'a mut [f32],
    /// `cells × cells` egocentric map channels (empty when the map is off).
    pub egomap: &'a mut [u8],
}

/// Observation buffers of `n` environments, one array per key (environment-major).
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Environments.
    pub n: usize,
    /// `n × h × w × 3`.
    pub rgb: Vec<u8>,
    /// `n × h × w`.
    pub depth: Vec<f32>,
    /// `n × h × w`.
    pub semantic: Vec<u8>,
    /// `n`.
    pub objectgoal: Vec<i64>,
    /// `n`.
    pub compass: Vec<f32>,
    /// `n × 2`.
    pub gps: Vec<f32>,
    /// `n × cells × cells`.
    pub egomap: Vec<u8>,
}

impl Batch {
    /// Zeroed buffers of `n` environments of `world`.
    pub fn new(world: &World, n: usize) -> Batch {
        let s = &world.settings;
        Batch::sized(n, s.width, s.height, world.egomap_cells())
    }

    /// Zeroed buffers of `n` frames of `width × height` and maps of `cells × cells`.
    pub fn sized(n: usize, width: usize, height: usize, cells: usize) -> Batch {
        let px = width * height;
        Batch {
            n,
            rgb: vec![0; n * px * 3],
            depth: vec![0.0; n * px],
            semantic: vec![0; n * px],
            objectgoal: vec![0; n],
            compass: vec![0.0; n],
            gps: vec![0.0; n * 2],
            egomap: vec![0; n * cells * cells],
        }
    }

    /// One [`Slot`] per environment.
    pub fn slots(&mut self) -> Vec<Slot<'_>> {
        let n = self.n.max(1);
        let (px3, px, cells2) = (
            self.rgb.len() / n,
            self.depth.len() / n,
            self.egomap.len() / n,
        );
        let mut rgb = self.rgb.chunks_mut(px3.max(1));
        let mut depth = self.depth.chunks_mut(px.max(1));
        let mut semantic = self.semantic.chunks_mut(px.max(1));
        let mut gps = self.gps.chunks_mut(2);
        let mut egomap = self.egomap.chunks_mut(cells2.max(1));
        self.objectgoal
            .iter_mut()
            .zip(self.compass.iter_mut())
            .map(|(objectgoal, compass)| Slot {
                rgb: rgb.next().unwrap_or_default(),
                depth: depth.next().unwrap_or_default(),
                semantic: semantic.next().unwrap_or_default(),
                objectgoal,
                compass,
                gps: gps.next().unwrap_or_default(),
                egomap: egomap.next().unwrap_or_default(),
            })
            .collect()
    }
}

#[cfg(test)]
#[path = "core_tests.rs"]
mod tests;
