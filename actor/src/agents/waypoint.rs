//! Waypoint actions: a chosen pixel of the spatial action map is a goal that the planner walks
//! to, not one step toward it.
//!
//! The executor keeps the frontier agent's allocentric map ([`GlobalMap`], 0.1 m cells, built
//! from every observation by the same projection) and plans on it with the same Dijkstra
//! ([`plan`]: known-free cells, obstacles inflated by the agent radius). A decision
//! ([`WaypointExecutor::set_goal`]) names a world point, the centre of the chosen pixel of
//! the agent-centred 6 m window; the executor
//!
//! 1. takes the reachable known-free cell nearest to that point (straight-line distance, the
//!    cheaper path on a tie) among those farther than [`WaypointConfig::reached_m`] from the
//!    agent: the point's own cell when it is reachable free floor, the frontier cell closest
//!    to it when it lies in unknown space, the floor next to it when it is a wall or a piece
//!    of furniture, the nearest place to walk to when it is where the agent stands;
//! 2. walks there along the plan (re-planned every step as the map grows; the frontier agent's
//!    look-ahead along a straight free line), for at most `K` steps
//!    ([`WaypointConfig::max_steps`]), until it is within [`WaypointConfig::reached_m`] of the
//!    goal, or until it has not moved for [`WaypointConfig::stuck_steps`] steps;
//! 3. when nothing but the cell it stands on is reachable, takes the paper's action once
//!    instead: turn toward the pixel and move at most 0.25 m.
//!
//! Every decision therefore takes at least one env step. Before the first decision of an
//! episode the executor turns in place through three quarter turns (as the frontier agent
//! does), so the first decision sees all around. The runner's stop checker runs every step,
//! inside a waypoint too.

use sscnav_common::geom::Pose;
use sscnav_common::labels::Category;
use sscnav_common::mapping::{AgentWindow, MapConfig, PointCloud, Projector};

use super::frontier::FrontierConfig;
use super::frontier::map::GlobalMap;
use super::frontier::plan::{self, CostField};
use super::{EpisodeStart, Percept};
use sscnav_common::task::Action;

/// Settings of the waypoint executor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaypointConfig {
    /// Most env steps of one decision (`K`).
    pub max_steps: u32,
    /// A goal within this distance (metres) of the agent is reached.
    pub reached_m: f32,
    /// Steps without moving `stuck_dist_m` that end a decision.
    pub stuck_steps: u32,
    /// Movement below this (metres) over `stuck_steps` steps is none.
    pub stuck_dist_m: f32,
    /// Quarter turns in place at the start of an episode.
    pub scan_turns: u8,
    /// The map and planner (the frontier agent's settings).
    pub map: FrontierConfig,
}

impl WaypointConfig {
    /// The executor of a run's `K` with the frontier agent's map and planner.
    pub fn with_max_steps(max_steps: u32) -> WaypointConfig {
        WaypointConfig {
            max_steps: max_steps.max(1),
            reached_m: 0.3,
            stuck_steps: 4,
            stuck_dist_m: 0.1,
            scan_turns: 3,
            map: FrontierConfig::default(),
        }
    }
}

/// Why a decision ended (for statistics and tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaypointEnd {
    /// Within `reached_m` of the goal.
    Reached,
    /// `K` steps walked.
    MaxSteps,
    /// No movement for `stuck_steps` steps.
    Stuck,
    /// No path to the goal any more (the map changed).
    NoPath,
    /// A single paper-style step (the goal was the agent's own cell).
    OneStep,
}

#[derive(Debug, Clone)]
struct Active {
    /// The decision's world point.
    point: [f32; 2],
    /// The map cell walked to.
    cell: usize,
    /// Steps taken for it.
    steps: u32,
    /// Positions of the last steps.
    recent: Vec<[f32; 2]>,
    /// A single paper-style step was taken: the decision ends at the next call.
    single: bool,
}

/// The executor: the agent's allocentric map, the active waypoint and the episode's scan.
#[derive(Debug)]
pub struct WaypointExecutor {
    cfg: WaypointConfig,
    projector: Option<Projector>,
    cloud: PointCloud,
    map: Option<GlobalMap>,
    goal_category: Category,
    scan_left: u8,
    active: Option<Active>,
    last_end: Option<WaypointEnd>,
}

impl WaypointExecutor {
    /// An executor with these settings.
    pub fn new(cfg: WaypointConfig) -> WaypointExecutor {
        WaypointExecutor {
            cfg,
            projector: None,
            cloud: PointCloud::new(),
            map: None,
            goal_category: Category::Bed,
            scan_left: 0,
            active: None,
            last_end: None,
        }
    }

    /// Its settings.
    pub fn config(&self) -> &WaypointConfig {
        &self.cfg
    }

    /// Start an episode.
    pub fn reset(&mut self, start: &EpisodeStart) {
        self.projector = Some(Projector::new(&start.camera));
        self.map = None;
        self.goal_category = start.goal;
        self.scan_left = self.cfg.scan_turns;
        self.active = None;
        self.last_end = None;
    }

    /// The allocentric map (after the first observation).
    pub fn map(&self) -> Option<&GlobalMap> {
        self.map.as_ref()
    }

    /// Why the last decision ended.
    pub fn last_end(&self) -> Option<WaypointEnd> {
        self.last_end
    }

    /// Add an observation to the map (every step, before [`Self::next_action`]).
    pub fn observe(&mut self, percept: &Percept<'_>) {
        let pose = percept.obs.pose;
        let c = self.cfg.map;
        let goal = self.goal_category;
        let map = self.map.get_or_insert_with(|| {
            let n = (c.size_m / c.cell_m).round() as usize;
            GlobalMap::new(
                [pose.position[0], pose.position[2]],
                pose.position[1],
                n,
                c.cell_m,
                c.inflate_m,
                c.goal_radius_m,
                goal,
            )
        });
        if let Some(projector) = &self.projector {
            map.integrate(projector, &mut self.cloud, percept, c.visited_radius_m);
        }
    }

    /// Whether the episode's opening scan is still turning (no decision is asked for then).
    pub fn scanning(&self) -> bool {
        self.scan_left > 0
    }

    /// The opening scan's next quarter turn (`None` once it is done).
    pub fn scan_action(&mut self, pose: &Pose) -> Option<Action> {
        if self.scan_left == 0 {
            return None;
        }
        self.scan_left -= 1;
        // A point 1 cm to the right: the move turns 90° right and advances 1 cm.
        let p = pose.agent_to_world(0.01, 0.0);
        Some(Action::MoveToward { x: p.x, z: p.y })
    }

    /// The world point of pixel `index` of the agent-centred window of `map_cfg` at `pose`.
    pub fn pixel_point(index: usize, pose: &Pose, map_cfg: &MapConfig) -> [f32; 2] {
        let win = AgentWindow::new(pose, map_cfg);
        win.cell_center_world(index / map_cfg.cells, index % map_cfg.cells)
    }

    /// The reachable known-free cell nearest to `point` from the agent's cell `here` (see the
    /// module docs), among the cells farther than `min_m` from the agent at `at`: a goal the
    /// agent already stands on (a pixel behind the wall beside it) becomes the nearest place it
    /// can walk to instead, so a decision changes the agent's position — a repeated choice of
    /// an unreachable pixel does not bump into the same wall for the rest of the episode.
    /// `here` itself only when nothing else is reachable.
    pub fn nearest_reachable(
        map: &GlobalMap,
        here: usize,
        point: [f32; 2],
        at: [f32; 2],
        min_m: f32,
    ) -> usize {
        let away = |i: usize| {
            let c = map.center_of(i);
            (c[0] - at[0]).hypot(c[1] - at[1]) > min_m
        };
        if let Some(g) = map.index_of(point[0], point[1])
            && away(g)
            && let Some(p) = plan::plan(map, here, |i, _| i == g)
        {
            return *p.cells.last().unwrap_or(&here);
        }
        let field = CostField::from_start(map, here, f32::INFINITY);
        let d2 = |i: usize| {
            let c = map.center_of(i);
            (c[0] - point[0]).powi(2) + (c[1] - point[1]).powi(2)
        };
        field
            .reached()
            .iter()
            .copied()
            .filter(|&i| away(i))
            .min_by(|&a, &b| {
                d2(a)
                    .total_cmp(&d2(b))
                    .then(field.cost(a).total_cmp(&field.cost(b)))
            })
            .unwrap_or(here)
    }

    /// Start a decision: walk toward world point `point` (a pixel's centre).
    pub fn set_goal(&mut self, point: [f32; 2], pose: &Pose) {
        let cell = self
            .map
            .as_ref()
            .and_then(|m| {
                let here = m.index_of(pose.position[0], pose.position[2])?;
                let at = [pose.position[0], pose.position[2]];
                Some(Self::nearest_reachable(
                    m,
                    here,
                    point,
                    at,
                    self.cfg.reached_m,
                ))
            })
            .unwrap_or(usize::MAX);
        self.active = Some(Active {
            point,
            cell,
            steps: 0,
            recent: Vec::new(),
            single: false,
        });
        self.last_end = None;
    }

    /// Whether a decision is under way.
    pub fn active(&self) -> bool {
        self.active.is_some()
    }

    /// The next move of the active decision, or `None` when it has ended (then
    /// [`Self::last_end`] says why and a new decision is due). The first step of a decision
    /// always moves.
    pub fn next_action(&mut self, pose: &Pose) -> Option<Action> {
        let cfg = self.cfg;
        let map = self.map.as_ref()?;
        let mut act = self.active.take()?;
        let pos = [pose.position[0], pose.position[2]];
        let first = act.steps == 0;
        let end = |e: WaypointEnd, me: &mut Self| {
            me.last_end = Some(e);
            None
        };
        if act.single {
            return end(WaypointEnd::OneStep, self);
        }
        if !first {
            if act.steps >= cfg.max_steps {
                return end(WaypointEnd::MaxSteps, self);
            }
            act.recent.push(pos);
            let n = act.recent.len();
            if n > cfg.stuck_steps as usize {
                let a = act.recent[n - 1 - cfg.stuck_steps as usize];
                let moved = (pos[0] - a[0]).hypot(pos[1] - a[1]);
                if moved < cfg.stuck_dist_m {
                    return end(WaypointEnd::Stuck, self);
                }
            }
        } else {
            act.recent.push(pos);
        }
        let here = map.index_of(pos[0], pos[1])?;
        let near = |cell: usize| {
            cell < map.len() && {
                let c = map.center_of(cell);
                (c[0] - pos[0]).hypot(c[1] - pos[1]) <= cfg.reached_m
            }
        };
        if near(act.cell) || act.cell >= map.len() {
            if first {
                // Nowhere to walk: the paper's one step toward the pixel.
                act.steps += 1;
                act.single = true;
                let [x, z] = act.point;
                self.active = Some(act);
                return Some(Action::MoveToward { x, z });
            }
            return end(WaypointEnd::Reached, self);
        }
        let goal = act.cell;
        let Some(p) = plan::plan(map, here, |i, _| i == goal) else {
            // The map changed under the goal: the nearest reachable cell again, once.
            let again = Self::nearest_reachable(map, here, act.point, pos, cfg.reached_m);
            if again == here || again == goal {
                return end(WaypointEnd::NoPath, self);
            }
            act.cell = again;
            self.active = Some(act);
            return self.next_action(pose);
        };
        let w = plan::waypoint(map, &p, cfg.map.lookahead);
        let [x, z] = map.center_of(w);
        act.steps += 1;
        self.active = Some(act);
        Some(Action::MoveToward { x, z })
    }

    /// The plan from `pose` to the active decision's goal (for pictures).
    pub fn current_plan(&self, pose: &Pose) -> Option<plan::Plan> {
        let map = self.map.as_ref()?;
        let goal = self.active.as_ref()?.cell;
        let here = map.index_of(pose.position[0], pose.position[2])?;
        plan::plan(map, here, |i, _| i == goal)
    }

    /// The executor's map with the path to the active goal (for the episode viewer).
    pub fn image(&self, pose: &Pose) -> Option<image::RgbImage> {
        let map = self.map.as_ref()?;
        let plan = self.current_plan(pose);
        let at = [pose.position[0], pose.position[2]];
        Some(super::frontier::picture::map_image(
            map,
            plan.as_ref(),
            &[],
            Some(&at),
        ))
    }

    /// End the active decision now (the episode goes on with a new one).
    pub fn cancel(&mut self) {
        self.active = None;
    }
}

#[cfg(test)]
#[path = "waypoint_tests.rs"]
mod tests;
