//! Completion-guided frontier choice: the SSCNav completion and confidence networks turned
//! into a belief of where the target is, and frontiers scored by that belief against the
//! walk to them (`frontier-completion`, `frontier-confidence`,
//! `frontier-binary`).
//!
//! # Belief
//! Every [`GuideConfig::every`] steps the egocentric map of the last 5 frames (exactly the
//! input the completion was trained on) goes through a [`Completer`]; for every cell of the
//! agent's allocentric map that lies in the 6 m window and is still unknown there, the
//! target belief `b` becomes
//!
//! | guidance | `b` of an unknown cell |
//! |---|---|
//! | [`Guidance::Completion`] | `p` (the completion's probability of the goal category) |
//! | [`Guidance::Confidence`] | `c · p + (1 − c) · prior` (`c`: the confidence network's trust in the completion there) |
//! | [`Guidance::Binary`] | `prior` (/BC's binary confidence is 1 on observed cells, 0 on unknown ones: no prediction is trusted) |
//!
//! Cells never inside a window keep `prior`. The newest prediction of a cell replaces older
//! ones (it saw more of the surroundings).
//!
//! # Frontier score
//! A frontier `f` reached at path cost `d(f)` (metres, the agent's own planner) is worth
//! `U(f) = weight · G(f) − d(f)`, `G(f)` the expected target area (m²) among the unknown cells
//! of the square of half side [`GuideConfig::radius_m`] around it (a summed-area table, so all
//! frontiers cost one pass over the map). The agent walks to the best frontier and keeps it
//! until it is reached or another one beats it by [`GuideConfig::switch_m`].
//!
//! # Heading straight for a predicted target
//! When some unknown cell's belief reaches [`GuideConfig::go_belief`] (for the completion-only
//! agent `p`, for the confidence agent `c · p` dominates `b`), the agent goes to the frontier
//! that minimises the walk to it plus the straight line from it to that cell.

use super::map::{CellState, GlobalMap};
use super::plan::{CostField, Plan};
use image::{Rgb, RgbImage};
use sscnav_common::completion::{Completer, CompletionOutput};
use sscnav_common::labels::{Category, NUM_CHANNELS};
use sscnav_common::mapping::{AgentWindow, EgoMapper, MapConfig, PixelLabels, TopDownMap};
use sscnav_common::render::Camera;
use sscnav_common::task::Observation;

/// How the completion and confidence enter the belief (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Guidance {
    /// The completion's probability, trusted everywhere.
    Completion,
    /// The completion weighted by the learned confidence.
    Confidence,
    /// /BC's binary confidence: observed cells trusted, predicted ones not.
    Binary,
}

impl Guidance {
    /// Agent name of the guidance (`frontier-completion`, …).
    pub fn agent_name(self) -> &'static str {
        match self {
            Guidance::Completion => "frontier-completion",
            Guidance::Confidence => "frontier-confidence",
            Guidance::Binary => "frontier-binary",
        }
    }

    /// Whether the networks are needed (the binary guidance trusts no prediction).
    pub fn needs_completion(self) -> bool {
        self != Guidance::Binary
    }
}

/// Parameters of the guided choice (chosen on validation houses; see docs/guided-exploration.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuideConfig {
    /// Belief of a cell nothing is known about.
    pub prior: f32,
    /// Half side (metres) of the square around a frontier whose belief counts for it.
    pub radius_m: f32,
    /// Metres of walk one m² of expected target area is worth.
    pub weight: f32,
    /// A committed frontier is given up for one whose score is higher by this (metres).
    pub switch_m: f32,
    /// Belief at which the agent heads for the predicted target cell itself.
    pub go_belief: f32,
    /// Steps between completions (1 = every step).
    pub every: u32,
}

impl Default for GuideConfig {
    fn default() -> Self {
        // Chosen on the validation houses (data/episodes/val.json; docs/guided-exploration.md
        // gives the comparison).
        GuideConfig {
            prior: 0.04,
            radius_m: 1.5,
            weight: 40.0,
            switch_m: 1.0,
            go_belief: 0.5,
            every: 2,
        }
    }
}

/// The frontier a guide chose and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Choice {
    /// Path to the frontier.
    pub plan: Plan,
    /// Its score `U` (metres).
    pub score: f32,
    /// The predicted target cell it heads for, if it was chosen for one.
    pub toward: Option<usize>,
}

/// The guide: its own egocentric mapper, the completer and the belief map.
pub struct Guide {
    kind: Guidance,
    cfg: GuideConfig,
    map_cfg: MapConfig,
    completer: Option<Box<dyn Completer>>,
    mapper: Option<EgoMapper>,
    observed: TopDownMap,
    goal: Category,
    belief: Vec<f32>,
    since: u32,
    last: Option<CompletionOutput>,
    error: Option<anyhow::Error>,
    sat: Vec<f32>,
}

impl std::fmt::Debug for Guide {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Guide")
            .field("kind", &self.kind)
            .field("cfg", &self.cfg)
            .finish()
    }
}

impl Guide {
    /// A guide of kind `kind`; `completer` (maps of `map_cfg.cells`) is required unless the
    /// kind needs no completion.
    pub fn new(
        kind: Guidance,
        cfg: GuideConfig,
        map_cfg: MapConfig,
        completer: Option<Box<dyn Completer>>,
    ) -> anyhow::Result<Guide> {
        match &completer {
            None if kind.needs_completion() => {
                anyhow::bail!("{} needs completion networks", kind.agent_name())
            }
            Some(c) if c.cells() != map_cfg.cells => anyhow::bail!(
                "completer of {} cells for maps of {}",
                c.cells(),
                map_cfg.cells
            ),
            _ => {}
        }
        if !(cfg.prior >= 0.0 && cfg.prior <= 1.0) || cfg.every == 0 || cfg.radius_m <= 0.0 {
            anyhow::bail!(
                "guide settings out of range: prior {} (expected 0..=1), every {} (expected ≥ 1), radius {} m (expected > 0)",
                cfg.prior,
                cfg.every,
                cfg.radius_m
            );
        }
        Ok(Guide {
            kind,
            cfg,
            map_cfg,
            completer: completer.filter(|_| kind.needs_completion()),
            mapper: None,
            observed: TopDownMap::unknown(map_cfg.cells),
            goal: Category::Bed,
            belief: Vec::new(),
            since: 0,
            last: None,
            error: None,
            sat: Vec::new(),
        })
    }

    /// The guidance.
    pub fn kind(&self) -> Guidance {
        self.kind
    }

    /// The settings.
    pub fn config(&self) -> &GuideConfig {
        &self.cfg
    }

    /// Start an episode.
    pub fn reset(&mut self, goal: Category, camera: &Camera) {
        self.goal = goal;
        self.belief.clear();
        self.since = 0;
        self.last = None;
        match &mut self.mapper {
            Some(m) if m.projector().camera() == camera => m.clear(),
            _ => match EgoMapper::new(self.map_cfg, camera) {
                Ok(m) => self.mapper = Some(m),
                Err(e) => {
                    self.mapper = None;
                    self.error = Some(e.into());
                }
            },
        }
    }

    /// Whether an error is waiting to be taken.
    pub fn has_error(&self) -> bool {
        self.error.is_some()
    }

    /// The error that made the guide unusable, if any (kept until taken).
    pub fn take_error(&mut self) -> Option<anyhow::Error> {
        self.error.take()
    }

    /// Belief that the target covers a cell.
    pub fn belief(&self, i: usize) -> f32 {
        self.belief.get(i).copied().unwrap_or(self.cfg.prior)
    }

    /// Take in one observation (after `map` has); completes every `every` steps.
    pub fn observe(&mut self, obs: &Observation, labels: &[Option<Category>], map: &GlobalMap) {
        if self.belief.len() != map.len() {
            self.belief = vec![self.cfg.prior; map.len()];
        }
        if let Err(e) = self.try_observe(obs, labels, map) {
            self.error.get_or_insert(e);
        }
    }

    fn try_observe(
        &mut self,
        obs: &Observation,
        labels: &[Option<Category>],
        map: &GlobalMap,
    ) -> anyhow::Result<()> {
        let Some(completer) = self.completer.as_mut() else {
            return Ok(());
        };
        let Some(mapper) = self.mapper.as_mut() else {
            anyhow::bail!("guide: observation before reset");
        };
        mapper.push(&obs.pose, &obs.depth, PixelLabels::Categories(labels))?;
        self.since += 1;
        if self.since < self.cfg.every && self.last.is_some() {
            return Ok(());
        }
        self.since = 0;
        mapper.map_into(&obs.pose, &mut self.observed);
        let out = if self.kind == Guidance::Completion {
            completer.complete_maps_without_confidence(&self.observed.labels, 1)?
        } else {
            completer.complete_maps(&self.observed.labels, 1)?
        };
        let n = out.cells * out.cells;
        if out.probs.len() != NUM_CHANNELS * n || out.confidence.len() != n {
            anyhow::bail!(
                "completion of {} values and confidence of {} (expected {} and {n})",
                out.probs.len(),
                out.confidence.len(),
                NUM_CHANNELS * n
            );
        }
        let p = &out.probs[self.goal.channel() * n..(self.goal.channel() + 1) * n];
        let c = &out.confidence;
        let window = AgentWindow::new(&obs.pose, &self.map_cfg);
        let reach = window.half * std::f32::consts::SQRT_2 + map.cell_m();
        let here = [obs.pose.position[0], obs.pose.position[2]];
        let prior = self.cfg.prior;
        for_cells_near(map, here, reach, |i| {
            if map.state(i) != CellState::Unknown {
                return;
            }
            let [x, z] = map.center_of(i);
            let Some((row, col)) = window.cell_of_world(x, z) else {
                return;
            };
            let k = row * out.cells + col;
            self.belief[i] = match self.kind {
                Guidance::Completion => p[k],
                Guidance::Confidence => c[k] * p[k] + (1.0 - c[k]) * prior,
                Guidance::Binary => prior,
            };
        });
        self.last = Some(out);
        Ok(())
    }

    /// Score every frontier reachable in `field` (skipping `blocked` cells) and choose one:
    /// the best `U` among those at least `min_m` away when there are such, else among all
    /// but the start. A cell with belief ≥ `go_belief` turns the choice into "nearest way to
    /// that cell". `committed` (a frontier and its path) is kept unless beaten by
    /// `switch_m`.
    pub fn choose(
        &mut self,
        map: &GlobalMap,
        field: &CostField,
        blocked: &[bool],
        min_m: f32,
        committed: Option<usize>,
    ) -> Option<Choice> {
        let frontiers: Vec<usize> = field
            .reached()
            .iter()
            .copied()
            .filter(|&i| field.cost(i) > 0.0 && !blocked[i] && map.is_frontier(i))
            .collect();
        if frontiers.is_empty() {
            return None;
        }
        let far: Vec<usize> = frontiers
            .iter()
            .copied()
            .filter(|&i| field.cost(i) >= min_m)
            .collect();
        let pool = if far.is_empty() { &frontiers } else { &far };
        if let Some(t) = self.go_target(map) {
            let tc = map.center_of(t);
            let best = pool.iter().copied().min_by(|&a, &b| {
                let v = |i: usize| {
                    let c = map.center_of(i);
                    field.cost(i) + ((c[0] - tc[0]).powi(2) + (c[1] - tc[1]).powi(2)).sqrt()
                };
                v(a).total_cmp(&v(b)).then(a.cmp(&b))
            })?;
            return Some(Choice {
                plan: field.path_to(best)?,
                score: f32::INFINITY,
                toward: Some(t),
            });
        }
        self.build_sat(map);
        let score = |i: usize| self.cfg.weight * self.gain(map, i) - field.cost(i);
        let best = pool
            .iter()
            .copied()
            .max_by(|&a, &b| score(a).total_cmp(&score(b)).then(b.cmp(&a)))?;
        let (best, s) = match committed {
            Some(g) if field.cost(g).is_finite() && g != best => {
                if score(best) > score(g) + self.cfg.switch_m {
                    (best, score(best))
                } else {
                    (g, score(g))
                }
            }
            _ => (best, score(best)),
        };
        Some(Choice {
            plan: field.path_to(best)?,
            score: s,
            toward: None,
        })
    }

    /// The unknown cell of highest belief if it reaches `go_belief`.
    fn go_target(&self, map: &GlobalMap) -> Option<usize> {
        if !self.kind.needs_completion() {
            return None;
        }
        let (mut best, mut bv) = (None, self.cfg.go_belief);
        for (i, &b) in self.belief.iter().enumerate() {
            if b >= bv && map.state(i) == CellState::Unknown {
                (best, bv) = (Some(i), b);
            }
        }
        best
    }

    /// Summed-area table of `belief × cell area` over unknown cells.
    fn build_sat(&mut self, map: &GlobalMap) {
        let n = map.n();
        let area = map.cell_m() * map.cell_m();
        self.sat.clear();
        self.sat.resize((n + 1) * (n + 1), 0.0);
        for z in 0..n {
            let mut row = 0.0f32;
            for x in 0..n {
                let i = z * n + x;
                if map.state(i) == CellState::Unknown {
                    row += self.belief(i) * area;
                }
                self.sat[(z + 1) * (n + 1) + x + 1] = self.sat[z * (n + 1) + x + 1] + row;
            }
        }
    }

    /// Expected target area (m²) of the unknown cells within `radius_m` (a square) of a cell.
    fn gain(&self, map: &GlobalMap, i: usize) -> f32 {
        let n = map.n();
        let r = (self.cfg.radius_m / map.cell_m()).round() as usize;
        let (x, z) = map.coords(i);
        let (x0, z0) = (x.saturating_sub(r), z.saturating_sub(r));
        let (x1, z1) = ((x + r + 1).min(n), (z + r + 1).min(n));
        let w = n + 1;
        self.sat[z1 * w + x1] - self.sat[z0 * w + x1] - self.sat[z1 * w + x0]
            + self.sat[z0 * w + x0]
    }

    /// Pictures of the last completion (arg-max labels), its confidence (the confidence agent
    /// only: the others do not run it) and the goal
    /// category's probability (relative to its maximum, at least 0.05), egocentric (the agent
    /// at the centre, facing up).
    pub fn images(&self) -> Vec<(String, RgbImage)> {
        let Some(out) = &self.last else {
            return Vec::new();
        };
        let cells = out.cells;
        let px = 4;
        let labels = TopDownMap {
            cells,
            labels: out.labels(),
            heights: vec![0.0; cells * cells],
        };
        let n = cells * cells;
        let p = &out.probs[self.goal.channel() * n..(self.goal.channel() + 1) * n];
        // The goal's probability is small almost everywhere: shown relative to its maximum.
        let top = p.iter().copied().fold(0.0f32, f32::max);
        let scaled: Vec<f32> = p.iter().map(|&v| v / top.max(0.05)).collect();
        let mut pics = vec![("guide: completion".to_string(), labels.to_image(px))];
        if self.kind == Guidance::Confidence {
            pics.push((
                "guide: confidence".into(),
                heat(&out.confidence, cells, px, [255, 255, 255]),
            ));
        }
        pics.push((
            format!("guide: p({}) max {:.2}", self.goal.name(), top),
            heat(&scaled, cells, px, [255, 64, 64]),
        ));
        pics
    }
}

/// Visit the cells of `map` whose centres lie within the square of half side `reach` around
/// `c`.
fn for_cells_near(map: &GlobalMap, c: [f32; 2], reach: f32, mut f: impl FnMut(usize)) {
    let n = map.n();
    let cell = map.cell_m();
    let Some(mid) = map.index_of(c[0], c[1]) else {
        return;
    };
    let (mx, mz) = map.coords(mid);
    let r = (reach / cell).ceil() as usize;
    for z in mz.saturating_sub(r)..(mz + r + 1).min(n) {
        for x in mx.saturating_sub(r)..(mx + r + 1).min(n) {
            f(z * n + x);
        }
    }
}

/// A `[0, 1]` field as a picture, black to `hot`.
fn heat(v: &[f32], cells: usize, px: u32, hot: [u8; 3]) -> RgbImage {
    let side = cells as u32 * px;
    RgbImage::from_fn(side, side, |x, y| {
        let i = (y / px) as usize * cells + (x / px) as usize;
        let t = v.get(i).copied().unwrap_or(0.0).clamp(0.0, 1.0);
        Rgb(hot.map(|h| (f32::from(h) * t) as u8))
    })
}

#[cfg(test)]
#[path = "guide_tests.rs"]
mod tests;
