//! The SSCNav agent: egocentric semantic map → completion + confidence (through a
//! [`Completer`]) → the variant's state ([`CompactState`]) → Q network → a pixel of the
//! spatial action map (or one of 8 sparse actions for /SA), greedy or ε-greedy.
//!
//! The same agent runs greedy evaluation (`actor eval --agent dqn`, weights from a file) and
//! training (`actor run`, weights polled from the learner's broadcast through a
//! [`WeightsSource`], every decision handed to the caller through a channel so it can be
//! published as a transition). An error inside [`Agent::act`] (completion or network failure)
//! is kept ([`DqnAgent::take_error`]) and the agent returns `Stop` so the episode ends.

use std::sync::mpsc::Sender;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sscnav_common::completion::Completer;
use sscnav_common::dqn::qnet::{QConfig, QNet, argmax};
use sscnav_common::dqn::schedule::EpsilonSchedule;
use sscnav_common::dqn::state::{ActionSpace, CompactState, needs_completion};
use sscnav_common::ipc::actor_to_learner::NO_WEIGHTS;
use sscnav_common::labels::{Category, NUM_CHANNELS, UNKNOWN_CHANNEL};
use sscnav_common::mapping::{EgoMapper, MapConfig, PixelLabels, TopDownMap};
use sscnav_common::runfile::Variant;
use sscnav_common::task::{Action, Env};

use super::frontier::FrontierAgent;
use super::waypoint::{WaypointConfig, WaypointExecutor};
use super::{Agent, EpisodeStart, Percept};

/// How actions are chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Exploration {
    /// Always the arg-max (evaluation).
    Greedy,
    /// ε-greedy with ε from the schedule at the global env step (see [`DqnAgent::global_step`]).
    EpsilonGreedy {
        /// The schedule.
        schedule: EpsilonSchedule,
        /// Actors of the run (the own-step estimate of the global step is `own × actors`).
        actors: u64,
    },
}

/// One decision of the agent: what the transition stream needs.
#[derive(Debug, Clone)]
pub struct Decision {
    /// The state the action was chosen from.
    pub state: CompactState,
    /// Action index (pixel or sparse action).
    pub action: u32,
    /// Whether the ε branch chose it.
    pub random: bool,
    /// ε in effect.
    pub epsilon: f32,
    /// Update counter of the weights ([`NO_WEIGHTS`] if none yet).
    pub weights_updates: u64,
    /// Index `t` of the state in its episode.
    pub step: u32,
}

/// New weights for the Q network, from wherever they come.
pub trait WeightsSource {
    /// Load the newest weights into `q` if there are any newer than those it has; return their
    /// `(updates, transitions)` counters. A message that does not fit is an error (the old
    /// weights stay).
    fn poll(&mut self, q: &QNet) -> anyhow::Result<Option<(u64, u64)>>;
}

/// The SSCNav agent (all variants).
pub struct DqnAgent {
    variant: Variant,
    map: MapConfig,
    actions: ActionSpace,
    completer: Option<Box<dyn Completer>>,
    qnet: QNet,
    exploration: Exploration,
    mapper: Option<EgoMapper>,
    observed: TopDownMap,
    goal: Category,
    rng: ChaCha8Rng,
    weights_updates: u64,
    weights_transitions: u64,
    own_steps: u64,
    weights: Option<Box<dyn WeightsSource>>,
    poll_every: u32,
    since_poll: u32,
    decisions: Option<Sender<Decision>>,
    stop_requested: bool,
    stop_flag: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    error: Option<anyhow::Error>,
    last_q: Vec<f32>,
    last_completion: Option<(Vec<f32>, Vec<f32>)>,
    /// Waypoint actions: the executor that walks to each chosen pixel (`None`: the paper's
    /// one step per decision).
    waypoint: Option<WaypointExecutor>,
    /// Demonstration mode: the planner whose goals are the decisions (instead of the Q
    /// network), with the agreement count of its own moves and the executor's.
    demonstrator: Option<Demonstrator>,
    /// The pose of the last step (for pictures).
    last_pose: Option<sscnav_common::geom::Pose>,
}

/// A planner that chooses the decisions of a waypoint agent (recording demonstrations).
#[derive(Debug)]
struct Demonstrator {
    agent: FrontierAgent,
    /// Its own move at the current step.
    own: Option<Action>,
    agreement: Agreement,
}

/// How often the waypoint executor's moves agree with the demonstrator's own (same heading
/// within 30°, or both the stop).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Agreement {
    /// Steps compared.
    pub steps: u64,
    /// Steps that agreed.
    pub agreed: u64,
}

impl std::fmt::Debug for DqnAgent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DqnAgent")
            .field("variant", &self.variant)
            .field("exploration", &self.exploration)
            .field("weights_updates", &self.weights_updates)
            .finish()
    }
}

impl DqnAgent {
    /// An agent of Q configuration `q` acting on maps of `map` (the map's cells must match),
    /// with `completer` (required unless the variant is -CF) and Q network `qnet`.
    pub fn new(
        qnet: QNet,
        map: MapConfig,
        completer: Option<Box<dyn Completer>>,
        exploration: Exploration,
    ) -> anyhow::Result<DqnAgent> {
        let q: QConfig = *qnet.config();
        if map.cells != q.cells {
            anyhow::bail!("map of {} cells for a Q network of {}", map.cells, q.cells);
        }
        match &completer {
            Some(c) if c.cells() != q.cells => {
                anyhow::bail!("completer of {} cells for maps of {}", c.cells(), q.cells)
            }
            None if needs_completion(q.variant) => {
                anyhow::bail!("variant {} needs a completer", q.variant.paper_name())
            }
            _ => {}
        }
        Ok(DqnAgent {
            variant: q.variant,
            map,
            actions: q.actions(),
            completer,
            qnet,
            exploration,
            mapper: None,
            observed: TopDownMap::unknown(q.cells),
            goal: Category::Bed,
            rng: ChaCha8Rng::seed_from_u64(0),
            weights_updates: NO_WEIGHTS,
            weights_transitions: 0,
            own_steps: 0,
            weights: None,
            poll_every: 1,
            since_poll: 0,
            decisions: None,
            stop_requested: false,
            stop_flag: None,
            error: None,
            last_q: Vec::new(),
            last_completion: None,
            waypoint: None,
            demonstrator: None,
            last_pose: None,
        })
    }

    /// Walk waypoints: each chosen pixel is a goal the planner walks to (see
    /// [`super::waypoint`]); one decision per waypoint. Spatial action maps only.
    pub fn with_waypoints(mut self, cfg: WaypointConfig) -> anyhow::Result<Self> {
        if !matches!(self.actions, ActionSpace::Spatial { .. }) {
            anyhow::bail!(
                "waypoint actions need the spatial action map (variant {} has sparse actions)",
                self.variant.paper_name()
            );
        }
        self.waypoint = Some(WaypointExecutor::new(cfg));
        Ok(self)
    }

    /// Demonstration mode (waypoint agents): the decisions are `planner`'s — the pixel of the
    /// window its current goal maps to: the goal itself when it lies inside the 6 m window,
    /// else the last cell of its path inside the window — recorded in the Q network's own
    /// state and action format; the Q network is not asked.
    pub fn with_demonstrator(mut self, planner: FrontierAgent) -> anyhow::Result<Self> {
        if self.waypoint.is_none() {
            anyhow::bail!("demonstrations are recorded through waypoint actions");
        }
        self.demonstrator = Some(Demonstrator {
            agent: planner,
            own: None,
            agreement: Agreement::default(),
        });
        Ok(self)
    }

    /// Demonstration mode: how often the executor's moves agreed with the planner's own.
    pub fn agreement(&self) -> Option<Agreement> {
        self.demonstrator.as_ref().map(|d| d.agreement)
    }

    /// Whether the agent walks waypoints.
    pub fn walks_waypoints(&self) -> bool {
        self.waypoint.is_some()
    }

    /// The Q network's weights are trained ones with this update counter (loaded from a file).
    pub fn set_weights_updates(&mut self, updates: u64) {
        self.weights_updates = updates;
    }

    /// Poll `source` for new weights every `every` steps (and before the first step).
    pub fn with_weights_source(mut self, source: Box<dyn WeightsSource>, every: u32) -> Self {
        self.weights = Some(source);
        self.poll_every = every.max(1);
        self.since_poll = u32::MAX;
        self
    }

    /// Send every decision to `tx`.
    pub fn with_decisions(mut self, tx: Sender<Decision>) -> Self {
        self.decisions = Some(tx);
        self
    }

    /// Env steps this actor has taken before (a restarted actor continues its schedule).
    pub fn set_own_steps(&mut self, steps: u64) {
        self.own_steps = steps;
    }

    /// Return `Stop` from `act` once `flag` is set (shutting down from another place).
    pub fn with_stop_flag(mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) -> Self {
        self.stop_flag = Some(flag);
        self
    }

    /// Make the next `act` return `Stop` (shutting down).
    pub fn request_stop(&mut self) {
        self.stop_requested = true;
    }

    /// The error that ended the last episode early, if any.
    pub fn take_error(&mut self) -> Option<anyhow::Error> {
        self.error.take()
    }

    /// Poll the weights source now (the caller's start-up handshake); whether weights came.
    /// A message that does not fit (another layout version, preset, variant, map size) is
    /// an error here; during episodes the agent only logs it and keeps its weights.
    pub fn poll_weights(&mut self) -> anyhow::Result<bool> {
        let Some(src) = self.weights.as_mut() else {
            return Ok(false);
        };
        Ok(match src.poll(&self.qnet)? {
            Some((u, t)) => {
                self.weights_updates = u;
                self.weights_transitions = t;
                true
            }
            None => false,
        })
    }

    /// Update counter of the weights in use ([`NO_WEIGHTS`] if none).
    pub fn weights_updates(&self) -> u64 {
        self.weights_updates
    }

    /// The global env step of the ε schedule: the learner's transition count from the latest
    /// weights, or this actor's own steps × the number of actors, whichever is larger.
    pub fn global_step(&self) -> u64 {
        let actors = match self.exploration {
            Exploration::EpsilonGreedy { actors, .. } => actors.max(1),
            Exploration::Greedy => 1,
        };
        self.weights_transitions.max(self.own_steps * actors)
    }

    /// ε in effect now.
    pub fn epsilon(&self) -> f64 {
        match self.exploration {
            Exploration::Greedy => 0.0,
            Exploration::EpsilonGreedy { schedule, .. } => {
                if self.weights_updates == NO_WEIGHTS {
                    1.0
                } else {
                    schedule.at(self.global_step())
                }
            }
        }
    }

    /// Q values of the last greedy evaluation (empty if the last action was random).
    pub fn last_q(&self) -> &[f32] {
        &self.last_q
    }

    /// The frame into the egocentric map's history (every step).
    fn push_frame(&mut self, percept: &Percept<'_>) -> anyhow::Result<()> {
        let obs = percept.obs;
        let mapper = match self.mapper.as_mut() {
            Some(m) => m,
            None => anyhow::bail!("act() before reset()"),
        };
        mapper.push(
            &obs.pose,
            &obs.depth,
            PixelLabels::Categories(percept.labels),
        )?;
        Ok(())
    }

    /// One step in waypoint mode: the opening scan, the active waypoint's next move, or a new
    /// decision and its first move.
    fn act_waypoint(&mut self, percept: &Percept<'_>) -> anyhow::Result<Action> {
        self.push_frame(percept)?;
        let pose = percept.obs.pose;
        self.last_pose = Some(pose);
        let Some(wp) = self.waypoint.as_mut() else {
            anyhow::bail!("no waypoint executor");
        };
        wp.observe(percept);
        if let Some(d) = self.demonstrator.as_mut() {
            d.own = Some(d.agent.act(percept, None));
        }
        let action = if let Some(a) = wp.scan_action(&pose) {
            a
        } else if let Some(a) = wp.next_action(&pose) {
            a
        } else {
            let index = self.decide(percept)?;
            let point = WaypointExecutor::pixel_point(index, &pose, &self.map);
            let Some(wp) = self.waypoint.as_mut() else {
                anyhow::bail!("no waypoint executor");
            };
            wp.set_goal(point, &pose);
            wp.next_action(&pose).unwrap_or(Action::MoveToward {
                x: point[0],
                z: point[1],
            })
        };
        if let Some(d) = self.demonstrator.as_mut()
            && let Some(own) = d.own
        {
            d.agreement.steps += 1;
            d.agreement.agreed += u64::from(same_move(&pose, own, action));
        }
        Ok(action)
    }

    /// The demonstrator's decision: the window pixel of its current goal (see
    /// [`Self::with_demonstrator`]).
    fn demonstrated_pixel(&self, pose: &sscnav_common::geom::Pose) -> Option<usize> {
        let d = self.demonstrator.as_ref()?;
        let win = sscnav_common::mapping::AgentWindow::new(pose, &self.map);
        let pixel = |p: [f32; 2]| {
            let (r, f) = win.to_agent(p[0], p[1]);
            win.cell_of_agent(r, f)
                .map(|(row, col)| row * self.map.cells + col)
        };
        if let (Some(plan), Some(map)) = (d.agent.plan(), d.agent.map()) {
            let mut last = None;
            for &c in &plan.cells {
                match pixel(map.center_of(c)) {
                    Some(px) => last = Some(px),
                    None => break,
                }
            }
            if last.is_some() {
                return last;
            }
        }
        // No plan (turning or wandering): the point its own move heads for, clamped into the
        // window.
        let Some(Action::MoveToward { x, z }) = d.own else {
            return None;
        };
        let (r, f) = win.to_agent(x, z);
        let h = win.half - 0.5 * win.cell;
        win.cell_of_agent(r.clamp(-h, h), f.clamp(-h, h))
            .map(|(row, col)| row * self.map.cells + col)
    }

    /// Choose an action index from the current frame history (building the state, asking
    /// the completion and the Q network) and hand the decision to the caller.
    fn decide(&mut self, percept: &Percept<'_>) -> anyhow::Result<usize> {
        let obs = percept.obs;
        let Some(mapper) = self.mapper.as_mut() else {
            anyhow::bail!("act() before reset()");
        };
        mapper.map_into(&obs.pose, &mut self.observed);
        let cells = self.map.cells;
        let completion = match self.completer.as_mut() {
            Some(c) if needs_completion(self.variant) => {
                let out = c.complete_maps(&self.observed.labels, 1)?;
                Some((out.probs, out.confidence))
            }
            _ => None,
        };
        let state = CompactState::build(
            self.variant,
            self.goal,
            cells,
            &self.observed.labels,
            completion
                .as_ref()
                .map(|(p, c)| (p.as_slice(), c.as_slice())),
        )?;
        self.last_completion = completion;
        if self.weights.is_some() {
            self.since_poll = self.since_poll.saturating_add(1);
            if self.since_poll >= self.poll_every {
                self.since_poll = 0;
                if let Err(e) = self.poll_weights() {
                    tracing::warn!("refused weights: {e:#}");
                }
            }
        }
        let demo = if self.demonstrator.is_some() {
            Some(
                self.demonstrated_pixel(&obs.pose)
                    .ok_or_else(|| anyhow::anyhow!("the demonstrator has no move"))?,
            )
        } else {
            None
        };
        let eps = if demo.is_some() { 0.0 } else { self.epsilon() };
        let (index, random) = if let Some(px) = demo {
            self.last_q.clear();
            (px, false)
        } else if eps > 0.0 && self.rng.random::<f64>() < eps {
            self.last_q.clear();
            (self.rng.random_range(0..self.actions.len()), true)
        } else {
            self.last_q = self.qnet.q_of_state(&state)?;
            (argmax(&self.last_q), false)
        };
        self.own_steps += 1;
        if let Some(tx) = &self.decisions {
            // The receiver lives as long as the run loop; a closed channel only means the
            // caller stopped listening.
            let _ = tx.send(Decision {
                state,
                action: index as u32,
                random,
                epsilon: eps as f32,
                weights_updates: self.weights_updates,
                step: obs.step,
            });
        }
        Ok(index)
    }
}

/// Whether two moves from `pose` head the same way (within 30°; a stop only matches a stop).
fn same_move(pose: &sscnav_common::geom::Pose, a: Action, b: Action) -> bool {
    match (a, b) {
        (Action::MoveToward { x: ax, z: az }, Action::MoveToward { x: bx, z: bz }) => {
            let (px, pz) = (pose.position[0], pose.position[2]);
            let (ux, uz, vx, vz) = (ax - px, az - pz, bx - px, bz - pz);
            let (nu, nv) = (ux.hypot(uz), vx.hypot(vz));
            if nu < 1e-4 || nv < 1e-4 {
                return nu < 1e-4 && nv < 1e-4;
            }
            (ux * vx + uz * vz) / (nu * nv) >= 30f32.to_radians().cos()
        }
        (a, b) => a == b,
    }
}

impl Agent for DqnAgent {
    fn name(&self) -> &'static str {
        "dqn"
    }

    fn reset(&mut self, start: &EpisodeStart) {
        self.goal = start.goal;
        self.rng = ChaCha8Rng::seed_from_u64(start.seed);
        match &mut self.mapper {
            Some(m) if m.projector().camera() == &start.camera => m.clear(),
            _ => match EgoMapper::new(self.map, &start.camera) {
                Ok(m) => self.mapper = Some(m),
                Err(e) => {
                    self.mapper = None;
                    self.error = Some(e.into());
                }
            },
        }
        self.last_q.clear();
        if let Some(wp) = self.waypoint.as_mut() {
            wp.reset(start);
        }
        if let Some(d) = self.demonstrator.as_mut() {
            d.agent.reset(start);
            d.own = None;
        }
    }

    fn act(&mut self, percept: &Percept<'_>, _env: Option<&mut Env>) -> Action {
        let flagged = self
            .stop_flag
            .as_ref()
            .is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed));
        if self.stop_requested || flagged || self.error.is_some() {
            return Action::Stop;
        }
        let step = if self.waypoint.is_some() {
            self.act_waypoint(percept)
        } else {
            self.push_frame(percept)
                .and_then(|()| self.decide(percept))
                .and_then(|index| {
                    Ok(self
                        .actions
                        .to_env_action(index, &percept.obs.pose, &self.map)?)
                })
        };
        match step {
            Ok(a) => a,
            Err(e) => {
                self.error = Some(e);
                Action::Stop
            }
        }
    }

    /// The agent's observed map (its own segmentation), the completion's arg-max (mpcat40
    /// palette), the confidence (turbo, 0 blue → 1 red) and the last greedy Q values
    /// (turbo, min → max; absent after a random action), each 4 pixels per cell.
    fn take_error(&mut self) -> Option<anyhow::Error> {
        DqnAgent::take_error(self)
    }

    fn debug_images(&self) -> Vec<(String, image::RgbImage)> {
        let mut out = Vec::new();
        let n = self.map.cells;
        if self.observed.len() == n * n {
            out.push(("observed".to_string(), self.observed.to_image(4)));
        }
        if let Some((probs, conf)) = &self.last_completion {
            if probs.len() == NUM_CHANNELS * n * n {
                let mut done = TopDownMap::unknown(n);
                for (i, l) in done.labels.iter_mut().enumerate() {
                    let best = (0..NUM_CHANNELS)
                        .max_by(|&a, &b| probs[a * n * n + i].total_cmp(&probs[b * n * n + i]))
                        .unwrap_or(UNKNOWN_CHANNEL);
                    *l = best as u8;
                }
                out.push(("completion".to_string(), done.to_image(4)));
            }
            if conf.len() == n * n {
                out.push(("confidence".to_string(), heat_fixed(conf, n, 0.0, 1.0)));
            }
        }
        if self.last_q.len() == n * n {
            out.push(("Q values".to_string(), heat(&self.last_q, n)));
        }
        if let (Some(wp), Some(pose)) = (&self.waypoint, self.last_pose) {
            if let Some(img) = wp.image(&pose) {
                out.push(("waypoint: map and path".to_string(), img));
            }
            if let Some(d) = &self.demonstrator
                && let Some(map) = d.agent.map()
            {
                out.push((
                    "demonstrator: map and plan".to_string(),
                    super::frontier::picture::map_image(map, d.agent.plan(), &[], None),
                ));
            }
        }
        out
    }
}

/// What a greedy DQN agent is built from: the run file (preset, variant, completion weights)
/// and the Q weights (a learner checkpoint or a Q blob file).
#[derive(Debug, Clone)]
pub struct DqnSpec {
    /// The parsed run file.
    pub run_file: sscnav_common::runfile::RunFile,
    /// Where it was read from (relative paths in it resolve against its directory).
    pub run_file_path: std::path::PathBuf,
    /// Q weights.
    pub weights: std::path::PathBuf,
}

impl DqnSpec {
    /// The Q configuration of the run.
    pub fn q_config(&self) -> QConfig {
        q_config(&self.run_file)
    }

    /// A greedy agent: Q weights from the file, completion networks in-process.
    pub fn greedy_agent(&self) -> anyhow::Result<DqnAgent> {
        self.evaluation_agent(0.0)
    }

    /// An evaluation agent: greedy when `epsilon` is 0, else ε-greedy with that fixed ε (a
    /// uniformly random action with probability ε, from the episode's seeded generator; the
    /// DQN papers' test-time ε, which breaks the loops a deterministic policy falls into
    /// where its state does not change, such as walking into a wall).
    pub fn evaluation_agent(&self, epsilon: f64) -> anyhow::Result<DqnAgent> {
        if !(0.0..=1.0).contains(&epsilon) {
            anyhow::bail!("evaluation epsilon {epsilon} (expected 0..=1)");
        }
        let qcfg = self.q_config();
        let qnet = QNet::new(&qcfg, 0)?;
        let updates = qnet.load_file(&self.weights)?;
        let completer = local_completer(&self.run_file, &self.run_file_path)?;
        let exploration = if epsilon > 0.0 {
            Exploration::EpsilonGreedy {
                schedule: sscnav_common::dqn::schedule::EpsilonSchedule {
                    start: epsilon,
                    end: epsilon,
                    decay_steps: 0,
                },
                actors: 1,
            }
        } else {
            Exploration::Greedy
        };
        let mut agent = with_action_mode(
            DqnAgent::new(qnet, map_config(&self.run_file), completer, exploration)?,
            &self.run_file,
        )?;
        agent.set_weights_updates(updates);
        Ok(agent)
    }
}

/// The agent with the run file's action mode (`actors.action_mode`: waypoints or one step).
pub fn with_action_mode(
    agent: DqnAgent,
    rf: &sscnav_common::runfile::RunFile,
) -> anyhow::Result<DqnAgent> {
    match WaypointConfig::of_run(rf) {
        Some(cfg) => agent.with_waypoints(cfg),
        None => Ok(agent),
    }
}

/// The Q configuration of a run file (fast CPU kernels).
pub fn q_config(rf: &sscnav_common::runfile::RunFile) -> QConfig {
    QConfig {
        preset: rf.run.preset,
        variant: rf.run.variant,
        cells: rf.map_cells(),
        backend: sscnav_common::nets::ConvBackend::Fast,
    }
}

/// The egocentric map of a run file's preset (6 m, 1.55 m, 5 frames).
pub fn map_config(rf: &sscnav_common::runfile::RunFile) -> MapConfig {
    MapConfig {
        cells: rf.map_cells(),
        ..MapConfig::default_preset()
    }
}

/// The completion + confidence networks of the run file, in-process (`None` for -CF, which
/// needs none).
pub fn local_completer(
    rf: &sscnav_common::runfile::RunFile,
    run_file_path: &std::path::Path,
) -> anyhow::Result<Option<Box<dyn Completer>>> {
    if !needs_completion(rf.run.variant) {
        return Ok(None);
    }
    let cfg = sscnav_common::completion::CompletionConfig {
        preset: rf.run.preset,
        cells: rf.map_cells(),
        backend: sscnav_common::nets::ConvBackend::Fast,
    };
    let path = rf.resolve(run_file_path, &rf.completion.weights);
    let (nets, _) = sscnav_common::completion::CompletionNets::load(&cfg, &path).map_err(|e| {
        // A file that does not load now never will: a configuration error (not restarted).
        sscnav_common::exit::ConfigError(format!(
            "completion weights {} (run file completion.weights): {e}",
            path.display()
        ))
    })?;
    Ok(Some(Box::new(nets)))
}

/// The completion server of the run as a [`Completer`]: connects with the run's prefix and
/// name, and while the server is down or restarting (a retryable error) waits and retries
/// for up to `patience`, so a crashed server that the launcher restarts costs the actor a
/// pause, not a crash. Variants without completion need none (`None`).
///
/// A termination request (SIGINT / SIGTERM) ends every wait at once and sets `stop_flag`
/// (iceoryx2 hands it to whichever node looks first, so the actor's loop reads it there).
pub fn served_completer(
    rf: &sscnav_common::runfile::RunFile,
    prefix: &sscnav_common::ipc::RunPrefix,
    patience: std::time::Duration,
    stop_flag: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> anyhow::Result<Option<Box<dyn Completer>>> {
    if !needs_completion(rf.run.variant) {
        return Ok(None);
    }
    Ok(Some(served_completer_of(
        prefix,
        &rf.run.name,
        rf.map_cells(),
        patience,
        stop_flag,
    )?))
}

/// The completion server serving run `run` under `prefix` (maps of `cells`) as a
/// [`Completer`], waiting up to `patience` for it (see [`served_completer`]).
pub fn served_completer_of(
    prefix: &sscnav_common::ipc::RunPrefix,
    run: &str,
    cells: usize,
    patience: std::time::Duration,
    stop_flag: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> anyhow::Result<Box<dyn Completer>> {
    let mut client = sscnav_common::ipc::completion_client::CompletionClient::connect(
        prefix,
        run,
        cells,
        std::time::Duration::from_secs(10),
    )?
    .with_stop_flag(stop_flag);
    client
        .wait_for_server(patience)
        .map_err(|e| anyhow::anyhow!("waiting for the completion server of run {run}: {e}"))?;
    Ok(Box::new(PatientCompleter {
        inner: client,
        patience,
    }))
}

/// The server's client, retrying retryable completion errors for up to `patience`.
#[derive(Debug)]
struct PatientCompleter {
    inner: sscnav_common::ipc::completion_client::CompletionClient,
    patience: std::time::Duration,
}

impl Completer for PatientCompleter {
    fn cells(&self) -> usize {
        self.inner.cells()
    }

    fn complete_maps(
        &mut self,
        labels: &[u8],
        batch: usize,
    ) -> Result<
        sscnav_common::completion::CompletionOutput,
        sscnav_common::completion::CompleterError,
    > {
        let deadline = std::time::Instant::now() + self.patience;
        loop {
            match self.inner.complete_maps(labels, batch) {
                Err(sscnav_common::completion::CompleterError::Ipc(e))
                    if e.is_retryable()
                        && std::time::Instant::now() < deadline
                        && !self.inner.termination_requested() =>
                {
                    tracing::warn!("completion server not answering ({e}); retrying");
                    std::thread::sleep(std::time::Duration::from_millis(200));
                }
                other => return other,
            }
        }
    }
}

/// A value map in the turbo palette, its minimum blue, its maximum red, 4 pixels per cell.
fn heat(v: &[f32], n: usize) -> image::RgbImage {
    let lo = v.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    heat_fixed(v, n, lo, hi)
}

/// A value map in the turbo palette over `[lo, hi]`, 4 pixels per cell.
fn heat_fixed(v: &[f32], n: usize, lo: f32, hi: f32) -> image::RgbImage {
    let span = (hi - lo).max(1e-12);
    let px = 4u32;
    image::RgbImage::from_fn(n as u32 * px, n as u32 * px, |x, y| {
        let i = (y / px) as usize * n + (x / px) as usize;
        image::Rgb(sscnav_common::viz::turbo(
            ((v[i] - lo) / span).clamp(0.0, 1.0),
        ))
    })
}
