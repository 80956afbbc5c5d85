//! Frontier exploration, the classical baseline: a persistent allocentric semantic map
//! ([`map::GlobalMap`]) built from every observation through the same point projection as
//! the egocentric maps ([`sscnav_common::mapping::Projector`]); frontier cells are free cells next to
//! unknown ones. The agent
//!
//! 1. starts (and, when it has nowhere to go, restarts) by turning in place through four
//!    quarter turns, so its 90° camera sees all around;
//! 2. once a cell of the goal category is on the map, plans to the closest reachable known
//!    cell within [`FrontierConfig::goal_radius_m`] of it, then steps toward the target
//!    itself (the runner's stop checker ends the episode when it sees enough of it);
//! 3. otherwise plans to the nearest frontier (path cost at least
//!    [`FrontierConfig::min_frontier_m`] when there is one that far: nearer ones are mostly the
//!    blind spot under the camera);
//! 4. blacklists the region of its goal when it has not moved for
//!    [`FrontierConfig::stuck_steps`] steps, and the region of a target it stood next to for
//!    [`FrontierConfig::approach_steps`] steps without the episode ending.
//!
//! Plans are Dijkstra over known-free cells ([`plan`]), obstacles inflated by the agent
//! radius. The agent sees observations only ([`Access::Observations`]).

pub mod guide;
pub mod map;
pub mod picture;
pub mod plan;

use super::{Access, Agent, EpisodeStart, Percept};
use guide::Guide;
use map::GlobalMap;
use plan::{CostField, Plan};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sscnav_common::labels::Category;
use sscnav_common::mapping::{PointCloud, Projector};
use sscnav_common::nav::AGENT_RADIUS;
use sscnav_common::task::{Action, Env};
use std::collections::VecDeque;

/// Settings of the frontier agent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontierConfig {
    /// Map cell side, metres.
    pub cell_m: f32,
    /// Map side, metres (centred on the start; houses are far smaller).
    pub size_m: f32,
    /// Obstacle inflation radius, metres.
    pub inflate_m: f32,
    /// A target is reached when the agent is within this distance (metres) of a target cell.
    pub goal_radius_m: f32,
    /// Preferred least path cost to a frontier, metres.
    pub min_frontier_m: f32,
    /// Steps without progress that count as stuck.
    pub stuck_steps: usize,
    /// Steps without the plan cost to the committed frontier shrinking by `stuck_dist_m`
    /// before that frontier is given up.
    pub progress_steps: u32,
    /// A frontier within this path cost (metres) counts as reached.
    pub reached_m: f32,
    /// Progress below this (metres) over `stuck_steps` steps is no progress.
    pub stuck_dist_m: f32,
    /// Radius of a blacklisted region, metres.
    pub blacklist_radius_m: f32,
    /// Steps next to a target without the episode ending before the target is given up.
    pub approach_steps: u32,
    /// Cells of the path looked ahead for a straight waypoint.
    pub lookahead: usize,
    /// Radius around the agent's position marked free, metres.
    pub visited_radius_m: f32,
}

impl Default for FrontierConfig {
    fn default() -> Self {
        FrontierConfig {
            cell_m: 0.1,
            size_m: 48.0,
            inflate_m: AGENT_RADIUS,
            goal_radius_m: 0.8,
            min_frontier_m: 1.0,
            stuck_steps: 4,
            progress_steps: 10,
            reached_m: 0.3,
            stuck_dist_m: 0.1,
            blacklist_radius_m: 0.5,
            approach_steps: 6,
            lookahead: 10,
            visited_radius_m: 0.25,
        }
    }
}

/// What the agent is doing (for pictures and logs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Turning in place to look around.
    Scan,
    /// Walking to a frontier.
    Explore,
    /// Walking to (or waiting next to) a seen target.
    Approach,
    /// Nowhere to go: a random move.
    Wander,
}

/// The frontier-exploration agent.
#[derive(Debug)]
pub struct FrontierAgent {
    cfg: FrontierConfig,
    projector: Option<Projector>,
    cloud: PointCloud,
    goal: Category,
    map: Option<GlobalMap>,
    blacklist: Vec<bool>,
    rng: ChaCha8Rng,
    recent: VecDeque<[f32; 2]>,
    scan_left: u8,
    rescans: u32,
    at_target_steps: u32,
    goal_cell: Option<usize>,
    /// Frontier the agent is walking to (kept until reached or invalid, so it does not
    /// oscillate between two frontiers), with the best plan cost to it so far and the step
    /// that cost was reached.
    committed: Option<(usize, f32, u32)>,
    steps: u32,
    plan: Option<Plan>,
    mode: Mode,
    /// The completion-guided frontier choice ([`guide`]); `None` = nearest frontier.
    guide: Option<Guide>,
}

impl FrontierAgent {
    /// A frontier agent with these settings.
    pub fn new(cfg: FrontierConfig) -> FrontierAgent {
        FrontierAgent {
            cfg,
            projector: None,
            cloud: PointCloud::new(),
            goal: Category::Bed,
            map: None,
            blacklist: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(0),
            recent: VecDeque::new(),
            scan_left: 0,
            rescans: 0,
            at_target_steps: 0,
            goal_cell: None,
            committed: None,
            steps: 0,
            plan: None,
            mode: Mode::Scan,
            guide: None,
        }
    }

    /// A frontier agent whose frontiers are chosen by `guide` (see [`guide`]).
    pub fn guided(cfg: FrontierConfig, guide: Guide) -> FrontierAgent {
        FrontierAgent {
            guide: Some(guide),
            ..FrontierAgent::new(cfg)
        }
    }

    /// The guide, if the agent is a guided one.
    pub fn guide(&self) -> Option<&Guide> {
        self.guide.as_ref()
    }

    /// The map (after the first `act` of an episode).
    pub fn map(&self) -> Option<&GlobalMap> {
        self.map.as_ref()
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The plan the last `act` walked (on [`Self::map`]), if it walked one.
    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_ref()
    }

    fn blacklist_around(&mut self, cell: usize, radius_m: f32) {
        if let Some(map) = self.map.as_ref() {
            map.mark_within(cell, radius_m, &mut self.blacklist);
        }
    }

    fn update_map(&mut self, percept: &Percept<'_>) {
        let pose = percept.obs.pose;
        let map = self.map.get_or_insert_with(|| {
            let n = (self.cfg.size_m / self.cfg.cell_m).round() as usize;
            GlobalMap::new(
                [pose.position[0], pose.position[2]],
                pose.position[1],
                n,
                self.cfg.cell_m,
                self.cfg.inflate_m,
                self.cfg.goal_radius_m,
                self.goal,
            )
        });
        if self.blacklist.len() != map.len() {
            self.blacklist = vec![false; map.len()];
        }
        if let Some(projector) = &self.projector {
            map.integrate(
                projector,
                &mut self.cloud,
                percept,
                self.cfg.visited_radius_m,
            );
        }
        if let Some(guide) = self.guide.as_mut() {
            guide.observe(percept.obs, percept.labels, map);
        }
    }

    /// Whether the last `stuck_steps` positions moved less than `stuck_dist_m` in all.
    fn stuck(&self) -> bool {
        if self.recent.len() <= self.cfg.stuck_steps {
            return false;
        }
        let first = self.recent[0];
        self.recent.iter().all(|p| {
            (p[0] - first[0]).powi(2) + (p[1] - first[1]).powi(2)
                < self.cfg.stuck_dist_m * self.cfg.stuck_dist_m
        })
    }

    fn turn_action(percept: &Percept<'_>) -> Action {
        // A point 1 cm to the right: the move turns 90° right and advances 1 cm.
        let p = percept.obs.pose.agent_to_world(0.01, 0.0);
        Action::MoveToward { x: p.x, z: p.y }
    }

    fn walk(&mut self, plan: Plan) -> Action {
        let Some(map) = self.map.as_ref() else {
            return Action::Stop;
        };
        let w = plan::waypoint(map, &plan, self.cfg.lookahead);
        let [x, z] = map.center_of(w);
        self.plan = Some(plan);
        Action::MoveToward { x, z }
    }

    fn approach_target(&mut self, here: usize) -> Option<Action> {
        let map = self.map.as_ref()?;
        let blacklist = &self.blacklist;
        let plan = plan::plan(map, here, |i, _| map.near_target(i) && !blacklist[i])?;
        self.mode = Mode::Approach;
        self.goal_cell = plan.cells.last().copied();
        // Next to a target (within `reached_m`, straight line, of the cell the plan goes to)
        // and the episode goes on: count the step, wherever the last move took the agent, so
        // that stepping toward the target and sliding back off it (a 3-step cycle with a
        // falsely seen target) does not start the count again; give the target up after
        // `approach_steps` such steps.
        let goal = map.center_of(*plan.cells.last()?);
        let at = map.center_of(here);
        let near = (goal[0] - at[0]).hypot(goal[1] - at[1]) <= self.cfg.reached_m + 1e-3;
        if near {
            self.at_target_steps += 1;
            if self.at_target_steps > self.cfg.approach_steps {
                tracing::debug!(
                    cell = here,
                    "frontier agent next to a target without the episode ending: giving it up"
                );
                self.at_target_steps = 0;
                self.blacklist_around(here, self.cfg.goal_radius_m + 0.7);
                return None;
            }
        } else {
            self.at_target_steps = 0;
        }
        if plan.cells.len() > 1 {
            return Some(self.walk(plan));
        }
        let nearest = map.target_cells().min_by(|&a, &b| {
            let d = |i: usize| {
                let c = map.center_of(i);
                (c[0] - at[0]).powi(2) + (c[1] - at[1]).powi(2)
            };
            d(a).total_cmp(&d(b))
        })?;
        let [x, z] = map.center_of(nearest);
        self.plan = Some(plan);
        Some(Action::MoveToward { x, z })
    }

    fn explore(&mut self, here: usize) -> Option<Action> {
        if self.guide.is_some() {
            return self.explore_guided(here);
        }
        if let Some(a) = self.follow_committed(here) {
            return Some(a);
        }
        let map = self.map.as_ref()?;
        let blacklist = &self.blacklist;
        let min = self.cfg.min_frontier_m;
        let far = plan::plan(map, here, |i, c| {
            c >= min && !blacklist[i] && map.is_frontier(i)
        });
        let plan = match far {
            Some(p) => p,
            None => plan::plan(map, here, |i, c| {
                c > 0.0 && !blacklist[i] && map.is_frontier(i)
            })?,
        };
        self.mode = Mode::Explore;
        self.goal_cell = plan.cells.last().copied();
        self.committed = self.goal_cell.map(|g| (g, plan.cost, self.steps));
        Some(self.walk(plan))
    }

    /// The guide's choice of frontier (its score against the committed one), with the same
    /// progress rule as [`Self::follow_committed`].
    fn explore_guided(&mut self, here: usize) -> Option<Action> {
        let mut committed = None;
        if let Some((g, best, since)) = self.committed.take() {
            let map = self.map.as_ref()?;
            if !self.blacklist[g] && map.is_frontier(g) {
                let cost = plan::plan(map, here, |i, _| i == g).map(|p| p.cost);
                match cost {
                    Some(c) if c > self.cfg.reached_m => {
                        let (best, since) = if c < best - self.cfg.stuck_dist_m {
                            (c, self.steps)
                        } else {
                            (best, since)
                        };
                        if self.steps - since > self.cfg.progress_steps {
                            self.blacklist_around(g, self.cfg.blacklist_radius_m);
                        } else {
                            committed = Some((g, best, since));
                        }
                    }
                    _ => {}
                }
            }
        }
        let map = self.map.as_ref()?;
        let field = CostField::from_start(map, here, f32::INFINITY);
        let choice = self.guide.as_mut()?.choose(
            map,
            &field,
            &self.blacklist,
            self.cfg.min_frontier_m,
            committed.map(|c| c.0),
        )?;
        let g = *choice.plan.cells.last()?;
        self.committed = match committed {
            Some(c) if c.0 == g => Some(c),
            _ => Some((g, choice.plan.cost, self.steps)),
        };
        self.mode = Mode::Explore;
        self.goal_cell = Some(g);
        Some(self.walk(choice.plan))
    }

    /// Keep walking to the committed frontier while it is still a frontier, reachable, not
    /// reached and getting closer; else drop it (blacklisting it if progress stalled).
    fn follow_committed(&mut self, here: usize) -> Option<Action> {
        let (g, best, since) = self.committed.take()?;
        let map = self.map.as_ref()?;
        if self.blacklist[g] || !map.is_frontier(g) {
            return None;
        }
        let plan = plan::plan(map, here, |i, _| i == g)?;
        if plan.cost <= self.cfg.reached_m {
            return None;
        }
        let (best, since) = if plan.cost < best - self.cfg.stuck_dist_m {
            (plan.cost, self.steps)
        } else {
            (best, since)
        };
        if self.steps - since > self.cfg.progress_steps {
            tracing::debug!(
                cell = g,
                "frontier agent makes no progress: blacklisting its goal"
            );
            self.blacklist_around(g, self.cfg.blacklist_radius_m);
            return None;
        }
        self.committed = Some((g, best, since));
        self.mode = Mode::Explore;
        self.goal_cell = Some(g);
        Some(self.walk(plan))
    }
}

impl Agent for FrontierAgent {
    fn name(&self) -> &'static str {
        self.guide
            .as_ref()
            .map_or("frontier", |g| g.kind().agent_name())
    }

    fn access(&self) -> Access {
        Access::Observations
    }

    fn reset(&mut self, start: &EpisodeStart) {
        let guide = self.guide.take();
        *self = FrontierAgent::new(self.cfg);
        self.guide = guide;
        if let Some(g) = self.guide.as_mut() {
            g.reset(start.goal, &start.camera);
        }
        self.projector = Some(Projector::new(&start.camera));
        self.goal = start.goal;
        self.rng = ChaCha8Rng::seed_from_u64(start.seed);
        self.scan_left = 3;
    }

    fn act(&mut self, percept: &Percept<'_>, _env: Option<&mut Env>) -> Action {
        self.steps += 1;
        self.update_map(percept);
        if self.guide.as_ref().is_some_and(Guide::has_error) {
            return Action::Stop;
        }
        let pose = percept.obs.pose;
        self.recent.push_back([pose.position[0], pose.position[2]]);
        while self.recent.len() > self.cfg.stuck_steps + 1 {
            self.recent.pop_front();
        }
        if self.scan_left > 0 {
            self.scan_left -= 1;
            self.mode = Mode::Scan;
            self.recent.clear();
            return Self::turn_action(percept);
        }
        if self.stuck() {
            if let Some(g) = self.goal_cell.take() {
                tracing::debug!(cell = g, "frontier agent stuck: blacklisting its goal");
                self.blacklist_around(g, self.cfg.blacklist_radius_m);
            }
            self.recent.clear();
        }
        let Some(here) = self
            .map
            .as_ref()
            .and_then(|m| m.index_of(pose.position[0], pose.position[2]))
        else {
            return Action::Stop;
        };
        if let Some(a) = self.approach_target(here) {
            self.committed = None;
            tracing::trace!(
                step = self.steps,
                here,
                goal = ?self.goal_cell,
                plan = self.plan.as_ref().map_or(0, |p| p.cells.len()),
                at_target = self.at_target_steps,
                "frontier agent approaches a target"
            );
            return a;
        }
        self.at_target_steps = 0;
        if let Some(a) = self.explore(here) {
            self.rescans = 0;
            tracing::trace!(
                step = self.steps,
                here,
                goal = ?self.goal_cell,
                plan = self.plan.as_ref().map_or(0, |p| p.cells.len()),
                "frontier agent explores"
            );
            return a;
        }
        self.plan = None;
        self.goal_cell = None;
        if self.rescans < 2 {
            self.rescans += 1;
            self.scan_left = 3;
            self.mode = Mode::Scan;
            self.recent.clear();
            return Self::turn_action(percept);
        }
        self.mode = Mode::Wander;
        let right = self.rng.random_range(-3.0f32..3.0);
        let forward = self.rng.random_range(-3.0f32..3.0);
        let p = pose.agent_to_world(right, forward);
        Action::MoveToward { x: p.x, z: p.y }
    }

    fn debug_images(&self) -> Vec<(String, image::RgbImage)> {
        let mut out = Vec::new();
        if let Some(map) = &self.map {
            out.push((
                "frontier map".to_string(),
                picture::map_image(map, self.plan.as_ref(), &self.blacklist, self.recent.back()),
            ));
            if let Some(g) = &self.guide {
                out.push((
                    "guide: target belief".to_string(),
                    picture::belief_image(map, g, self.plan.as_ref(), self.recent.back()),
                ));
                out.extend(g.images());
            }
        }
        out
    }

    fn take_error(&mut self) -> Option<anyhow::Error> {
        self.guide.as_mut().and_then(Guide::take_error)
    }
}
