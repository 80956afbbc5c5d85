//! Planning on the agent's own map: Dijkstra over known-free cells (8-connected, no corner
//! cutting), cells within the inflation radius of an obstacle allowed at a penalty (so an
//! agent that starts next to a wall or must pass a narrow door still finds a way).

use super::map::{CellState, GlobalMap};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Cost factor of a free cell within the inflation radius of an obstacle.
pub const INFLATED_COST: f32 = 6.0;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Item {
    cost: f32,
    cell: usize,
}
impl Eq for Item {}
impl Ord for Item {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .cost
            .total_cmp(&self.cost)
            .then(other.cell.cmp(&self.cell))
    }
}
impl PartialOrd for Item {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// A planned path: cells from the start to the goal, and its cost (metres, penalties
/// included).
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Cell indices, the start first.
    pub cells: Vec<usize>,
    /// Cost of the path.
    pub cost: f32,
}

fn passable(map: &GlobalMap, i: usize) -> bool {
    map.state(i) == CellState::Free
}

/// Cheapest path from `start` to the first cell (in cost order) for which
/// `is_goal(cell, cost)` holds; the start cell itself is always enterable. `None` if no goal
/// cell is reachable.
pub fn plan(
    map: &GlobalMap,
    start: usize,
    is_goal: impl FnMut(usize, f32) -> bool,
) -> Option<Plan> {
    let mut field = CostField::new(map.len());
    let goal = field.expand(map, start, f32::INFINITY, is_goal)?;
    field.path_to(goal)
}

/// Path costs from one start cell to every known-free cell reachable from it (Dijkstra, the
/// same moves and costs as [`plan`]), and the way back from each.
#[derive(Debug, Clone)]
pub struct CostField {
    dist: Vec<f32>,
    prev: Vec<usize>,
    settled: Vec<usize>,
}

impl CostField {
    fn new(len: usize) -> CostField {
        CostField {
            dist: vec![f32::INFINITY; len],
            prev: vec![usize::MAX; len],
            settled: Vec::new(),
        }
    }

    /// Costs from `start` to every cell reachable within `max_cost` metres.
    pub fn from_start(map: &GlobalMap, start: usize, max_cost: f32) -> CostField {
        let mut field = CostField::new(map.len());
        field.expand(map, start, max_cost, |_, _| false);
        field
    }

    /// Cost of the cheapest path to `cell` (infinite if not reached).
    pub fn cost(&self, cell: usize) -> f32 {
        self.dist[cell]
    }

    /// Cells reached, in the order of their cost (the start first).
    pub fn reached(&self) -> &[usize] {
        &self.settled
    }

    /// The cheapest path to a reached cell.
    pub fn path_to(&self, goal: usize) -> Option<Plan> {
        if !self.dist.get(goal)?.is_finite() {
            return None;
        }
        let mut cells = vec![goal];
        let mut c = goal;
        while self.prev[c] != usize::MAX {
            c = self.prev[c];
            cells.push(c);
        }
        cells.reverse();
        Some(Plan {
            cells,
            cost: self.dist[goal],
        })
    }

    /// Dijkstra from `start` until `is_goal` holds for a settled cell (returned) or nothing
    /// within `max_cost` is left.
    fn expand(
        &mut self,
        map: &GlobalMap,
        start: usize,
        max_cost: f32,
        mut is_goal: impl FnMut(usize, f32) -> bool,
    ) -> Option<usize> {
        let n = map.n() as i64;
        let mut heap = BinaryHeap::new();
        self.dist[start] = 0.0;
        heap.push(Item {
            cost: 0.0,
            cell: start,
        });
        while let Some(Item { cost, cell }) = heap.pop() {
            if cost > self.dist[cell] {
                continue;
            }
            self.settled.push(cell);
            if is_goal(cell, cost) {
                return Some(cell);
            }
            let (ix, iz) = map.coords(cell);
            for dz in -1i64..=1 {
                for dx in -1i64..=1 {
                    if dx == 0 && dz == 0 {
                        continue;
                    }
                    let (jx, jz) = (ix as i64 + dx, iz as i64 + dz);
                    if jx < 0 || jz < 0 || jx >= n || jz >= n {
                        continue;
                    }
                    let j = (jz * n + jx) as usize;
                    if !passable(map, j) {
                        continue;
                    }
                    let diagonal = dx != 0 && dz != 0;
                    if diagonal {
                        let a = (iz as i64 * n + jx) as usize;
                        let b = (jz * n + ix as i64) as usize;
                        if !passable(map, a) || !passable(map, b) {
                            continue;
                        }
                    }
                    let len = if diagonal {
                        std::f32::consts::SQRT_2
                    } else {
                        1.0
                    } * map.cell_m();
                    let factor = if map.inflated(j) { INFLATED_COST } else { 1.0 };
                    let c = cost + len * factor;
                    if c < self.dist[j] && c <= max_cost {
                        self.dist[j] = c;
                        self.prev[j] = cell;
                        heap.push(Item { cost: c, cell: j });
                    }
                }
            }
        }
        None
    }
}

/// Whether the straight segment between two cell centres crosses only free, non-inflated
/// cells (sampled every quarter cell); the end cells themselves may be inflated.
pub fn clear_line(map: &GlobalMap, a: usize, b: usize) -> bool {
    let (pa, pb) = (map.center_of(a), map.center_of(b));
    let d = ((pb[0] - pa[0]).powi(2) + (pb[1] - pa[1]).powi(2)).sqrt();
    let steps = (d / (0.25 * map.cell_m())).ceil().max(1.0) as usize;
    (1..steps).all(|k| {
        let t = k as f32 / steps as f32;
        let (x, z) = (pa[0] + t * (pb[0] - pa[0]), pa[1] + t * (pb[1] - pa[1]));
        map.index_of(x, z)
            .is_some_and(|i| i == a || i == b || (passable(map, i) && !map.inflated(i)))
    })
}

/// The waypoint to walk toward along a plan: the farthest cell within `lookahead` cells of the
/// start reachable by a [`clear_line`], else the next cell.
pub fn waypoint(map: &GlobalMap, plan: &Plan, lookahead: usize) -> usize {
    let start = plan.cells[0];
    let last = plan.cells.len() - 1;
    if last == 0 {
        return start;
    }
    (1..=last.min(lookahead))
        .rev()
        .find(|&k| clear_line(map, start, plan.cells[k]))
        .map_or(plan.cells[1], |k| plan.cells[k])
}
