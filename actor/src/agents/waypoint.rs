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
//! With [`WaypointGoal::Frontier`] (`actors.waypoint_goal = "frontier"`) step 1 takes, among
//! the reachable cells farther than `reached_m` from the agent that are not given up, the
//! frontier cell (known free, next to unknown) or target approach cell (within the frontier
//! agent's goal radius of a seen target cell) nearest to the point — every decision then
//! either uncovers new space or walks up to the target; at an approach cell it steps toward
//! the nearest target cell, as the frontier agent does, up to its
//! [`FrontierConfig::approach_steps`], so the stop checker looks at it from up close (no stuck
//! check while it does: bumping into the target is the point). A decision that ends
//! stuck or without a path gives up the region around its goal
//! ([`WaypointConfig::blacklist_radius_m`]), and so does an approach cell reached
//! [`WaypointConfig::target_visits`] times without the episode ending; the free-cell rule
//! is the fallback when no such cell is left.
//!
//! Every decision therefore takes at least one env step. Before the first decision of an
//! episode the executor turns in place through three quarter turns (as the frontier agent
//! does), so the first decision sees all around. The runner's stop checker runs every step,
//! inside a waypoint too.

use sscnav_common::geom::Pose;
use sscnav_common::labels::Category;
use sscnav_common::mapping::{AgentWindow, MapConfig, PointCloud, Projector};
pub use sscnav_common::runfile::WaypointGoal;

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
    /// Which cells a pixel may send the agent to.
    pub goals: WaypointGoal,
    /// [`WaypointGoal::Frontier`]: radius (metres) of the region given up around a goal the
    /// agent got stuck on.
    pub blacklist_radius_m: f32,
    /// [`WaypointGoal::Frontier`]: approach decisions in a row ending within 1 m of each other
    /// (next to one target, the episode going on) before that target's region is given up.
    pub target_visits: u32,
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
            goals: WaypointGoal::Free,
            blacklist_radius_m: 0.5,
            target_visits: 3,
            map: FrontierConfig::default(),
        }
    }

    /// The executor of a run file's waypoint settings (`None` for one-step actions).
    pub fn of_run(rf: &sscnav_common::runfile::RunFile) -> Option<WaypointConfig> {
        let k = rf.waypoint_steps()?;
        Some(WaypointConfig {
            goals: rf.actors.waypoint_goal,
            ..WaypointConfig::with_max_steps(k)
        })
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
    /// A single paper-style step was taken: the decision ends at the next call, as this says.
    single: Option<WaypointEnd>,
    /// Steps toward the target taken from its approach cell ([`WaypointGoal::Frontier`]).
    approach: u32,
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
    /// Cells given up ([`WaypointGoal::Frontier`]).
    blacklist: Vec<bool>,
    /// Where the last approach decisions ended, and how many in a row ended within 1 m of it.
    target_visit: Option<([f32; 2], u32)>,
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
            blacklist: Vec::new(),
            target_visit: None,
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
        self.blacklist.clear();
        self.target_visit = None;
    }

    /// Whether map cell `i` was given up.
    pub fn given_up(&self, i: usize) -> bool {
        self.blacklist.get(i).copied().unwrap_or(false)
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
        if self.blacklist.len() != map.len() {
            self.blacklist = vec![false; map.len()];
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

    /// The reachable target approach cell or frontier cell farther than `min_m` from the agent
    /// at `at` nearest to `point` (straight line, the cheaper path on a tie), among those not
    /// in `given_up`; `None` when there is none. (An approach cell the agent stands on is one:
    /// the decision then steps toward the target.)
    pub fn nearest_candidate(
        map: &GlobalMap,
        here: usize,
        point: [f32; 2],
        at: [f32; 2],
        min_m: f32,
        given_up: &[bool],
    ) -> Option<usize> {
        let field = CostField::from_start(map, here, f32::INFINITY);
        let score = |i: usize| {
            let c = map.center_of(i);
            (c[0] - point[0]).powi(2) + (c[1] - point[1]).powi(2)
        };
        field
            .reached()
            .iter()
            .copied()
            .filter(|&i| {
                let c = map.center_of(i);
                let away = (c[0] - at[0]).hypot(c[1] - at[1]) > min_m;
                !given_up.get(i).copied().unwrap_or(false)
                    && (map.near_target(i) || (away && map.is_frontier(i)))
            })
            .min_by(|&a, &b| {
                score(a)
                    .total_cmp(&score(b))
                    .then(field.cost(a).total_cmp(&field.cost(b)))
            })
    }

    /// The goal cell of a decision toward `point` from the agent at `pose`.
    fn goal_cell(&self, point: [f32; 2], pose: &Pose) -> Option<usize> {
        let m = self.map.as_ref()?;
        let here = m.index_of(pose.position[0], pose.position[2])?;
        let at = [pose.position[0], pose.position[2]];
        let min = self.cfg.reached_m;
        if self.cfg.goals == WaypointGoal::Frontier
            && let Some(c) = Self::nearest_candidate(m, here, point, at, min, &self.blacklist)
        {
            return Some(c);
        }
        Some(Self::nearest_reachable(m, here, point, at, min))
    }

    /// Give up the cells within `radius_m` of cell `cell`.
    fn give_up_around(&mut self, cell: usize, radius_m: f32) {
        if let Some(map) = self.map.as_ref() {
            map.mark_within(cell, radius_m, &mut self.blacklist);
        }
    }

    /// Record why a decision ended; with frontier goals, give up what it could not reach.
    fn finish(&mut self, e: WaypointEnd, goal: usize) {
        self.last_end = Some(e);
        if self.cfg.goals != WaypointGoal::Frontier {
            return;
        }
        match e {
            WaypointEnd::Stuck | WaypointEnd::NoPath => {
                self.give_up_around(goal, self.cfg.blacklist_radius_m);
            }
            _ => {}
        }
    }

    /// An approach decision ended next to a target at `at`: count it, and give the target's
    /// region up after [`WaypointConfig::target_visits`] in a row near one place.
    fn visited_target(&mut self, at: [f32; 2], goal: usize) {
        let n = match self.target_visit {
            Some((p, n)) if (p[0] - at[0]).hypot(p[1] - at[1]) <= 1.0 => n + 1,
            _ => 1,
        };
        self.target_visit = Some((at, n));
        if n >= self.cfg.target_visits {
            self.target_visit = None;
            let r = self.cfg.map.goal_radius_m + 0.7;
            self.give_up_around(goal, r);
        }
    }

    /// Start a decision: walk toward world point `point` (a pixel's centre).
    pub fn set_goal(&mut self, point: [f32; 2], pose: &Pose) {
        let cell = self.goal_cell(point, pose).unwrap_or(usize::MAX);
        self.active = Some(Active {
            point,
            cell,
            steps: 0,
            recent: Vec::new(),
            single: None,
            approach: 0,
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
        let goal = act.cell;
        let end = |e: WaypointEnd, me: &mut Self| {
            me.finish(e, goal);
            None
        };
        if let Some(e) = act.single {
            return end(e, self);
        }
        if !first && act.approach == 0 {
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
        let approach = cfg.goals == WaypointGoal::Frontier
            && act.cell < map.len()
            && map.near_target(act.cell);
        if approach && near(act.cell) {
            // At a target's approach cell: step toward the nearest target cell, as the
            // frontier agent does, so the stop checker's views face it from up close.
            if act.approach < cfg.map.approach_steps && act.steps < cfg.max_steps {
                let nearest = map.target_cells().min_by(|&a, &b| {
                    let d = |i: usize| {
                        let c = map.center_of(i);
                        (c[0] - pos[0]).powi(2) + (c[1] - pos[1]).powi(2)
                    };
                    d(a).total_cmp(&d(b))
                });
                if let Some(t) = nearest {
                    let [x, z] = map.center_of(t);
                    act.steps += 1;
                    act.approach += 1;
                    self.active = Some(act);
                    return Some(Action::MoveToward { x, z });
                }
            }
            self.visited_target(pos, goal);
            return end(WaypointEnd::Reached, self);
        }
        if near(act.cell) || act.cell >= map.len() {
            if first {
                // Nowhere to walk: the paper's one step toward the pixel.
                act.steps += 1;
                act.single = Some(WaypointEnd::OneStep);
                let [x, z] = act.point;
                self.active = Some(act);
                return Some(Action::MoveToward { x, z });
            }
            return end(WaypointEnd::Reached, self);
        }
        let Some(p) = plan::plan(map, here, |i, _| i == goal) else {
            // The map changed under the goal: the nearest goal cell again, once.
            if cfg.goals == WaypointGoal::Frontier {
                self.give_up_around(goal, cfg.blacklist_radius_m);
            }
            let again = self.goal_cell(act.point, pose).unwrap_or(here);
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
