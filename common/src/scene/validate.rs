//! Structural validation of a [`House`] and a coarse reachability check on an occupancy grid.

use super::error::SceneError;
use super::{HOUSE_FORMAT_VERSION, House, Object};
use crate::labels::Category;

/// Agent radius the reachability check is made for (Habitat's 0.18 m plus a margin).
pub const CHECK_RADIUS: f32 = 0.23;
/// Boxes whose bottom is at or above this height do not block the agent.
pub const OBSTACLE_TOP: f32 = 1.9;
/// A target counts as reachable from a free cell this close to its footprint.
pub const TARGET_REACH: f32 = 1.0;
const TOL: f32 = 2e-3;

fn invalid(house: &House, problem: String) -> SceneError {
    SceneError::Invalid {
        context: format!("house {}", house.scene_id),
        problem,
    }
}

fn obj_name(i: usize, o: &Object) -> String {
    format!("objects[{i}] ({}_{})", o.category.name(), o.instance_id)
}

/// Check the structural rules: version, dense ids from 1, boxes with positive finite sizes,
/// rooms inside the footprint and not overlapping, objects inside the footprint and in known
/// rooms, and a connected door graph in which every room has a door (found geometrically:
/// openings in the walls an agent passes with 0.3 m clearance).
pub fn validate(house: &House) -> Result<(), SceneError> {
    if house.version != HOUSE_FORMAT_VERSION {
        return Err(invalid(
            house,
            format!(
                "version: expected {HOUSE_FORMAT_VERSION}, found {}",
                house.version
            ),
        ));
    }
    let fp = house.footprint;
    let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
    if !finite(&[fp.min[0], fp.min[1], fp.max[0], fp.max[1]])
        || fp.width() <= 0.0
        || fp.depth() <= 0.0
    {
        return Err(invalid(
            house,
            format!(
                "footprint {:?}..{:?} is empty or not finite",
                fp.min, fp.max
            ),
        ));
    }
    if !house.wall_height.is_finite() || house.wall_height <= 0.0 {
        return Err(invalid(
            house,
            format!("wall_height = {} must be positive", house.wall_height),
        ));
    }
    if house.rooms.is_empty() {
        return Err(invalid(
            house,
            "rooms: a house needs at least one room".into(),
        ));
    }
    for (i, r) in house.rooms.iter().enumerate() {
        if r.id as usize != i {
            return Err(invalid(
                house,
                format!("rooms[{i}].id = {} (expected {i})", r.id),
            ));
        }
        let ok = finite(&[r.rect.min[0], r.rect.min[1], r.rect.max[0], r.rect.max[1]])
            && r.rect.width() > 0.0
            && r.rect.depth() > 0.0;
        if !ok {
            return Err(invalid(
                house,
                format!(
                    "rooms[{i}].rect {:?}..{:?} is empty or not finite",
                    r.rect.min, r.rect.max
                ),
            ));
        }
        if r.rect.min[0] < fp.min[0] - TOL
            || r.rect.min[1] < fp.min[1] - TOL
            || r.rect.max[0] > fp.max[0] + TOL
            || r.rect.max[1] > fp.max[1] + TOL
        {
            return Err(invalid(
                house,
                format!("rooms[{i}] ({}) lies outside the footprint", r.kind.name()),
            ));
        }
        for (j, q) in house.rooms.iter().enumerate().skip(i + 1) {
            let ox = r.rect.max[0].min(q.rect.max[0]) - r.rect.min[0].max(q.rect.min[0]);
            let oz = r.rect.max[1].min(q.rect.max[1]) - r.rect.min[1].max(q.rect.min[1]);
            if ox > TOL && oz > TOL {
                return Err(invalid(house, format!("rooms[{i}] and rooms[{j}] overlap")));
            }
        }
    }
    for (i, o) in house.objects.iter().enumerate() {
        if o.instance_id as usize != i + 1 {
            return Err(invalid(
                house,
                format!(
                    "objects[{i}].instance_id = {} (ids must be dense from 1: expected {})",
                    o.instance_id,
                    i + 1
                ),
            ));
        }
        if let Some(r) = o.room
            && r as usize >= house.rooms.len()
        {
            return Err(invalid(
                house,
                format!(
                    "{}: room {r} does not exist ({} rooms)",
                    obj_name(i, o),
                    house.rooms.len()
                ),
            ));
        }
        if o.parts.is_empty() {
            return Err(invalid(
                house,
                format!("{}: parts is empty", obj_name(i, o)),
            ));
        }
        for (k, b) in o.parts.iter().enumerate() {
            if !finite(&b.center)
                || !b.yaw.is_finite()
                || !b.half.iter().all(|h| h.is_finite() && *h > 0.0)
            {
                return Err(invalid(
                    house,
                    format!(
                        "{}: parts[{k}] has half extents {:?} / centre {:?} (must be positive and finite)",
                        obj_name(i, o),
                        b.half,
                        b.center
                    ),
                ));
            }
            for p in b.footprint() {
                if p.x < fp.min[0] - TOL
                    || p.x > fp.max[0] + TOL
                    || p.y < fp.min[1] - TOL
                    || p.y > fp.max[1] + TOL
                {
                    return Err(invalid(
                        house,
                        format!(
                            "{}: parts[{k}] reaches outside the footprint at ({:.3}, {:.3})",
                            obj_name(i, o),
                            p.x,
                            p.y
                        ),
                    ));
                }
            }
        }
    }
    door_graph(house)
}

/// An occupancy grid on the floor plane.
#[derive(Debug, Clone)]
pub struct OccupancyGrid {
    /// World `(x, z)` of the corner of cell `(0, 0)`.
    pub origin: [f32; 2],
    /// Cell size in metres.
    pub cell: f32,
    /// Cells along `x`.
    pub nx: usize,
    /// Cells along `z`.
    pub nz: usize,
    /// Whether a cell's centre is closer than the inflation radius to an obstacle.
    pub blocked: Vec<bool>,
    /// Room of each cell (`u32::MAX` outside every room).
    pub room: Vec<u32>,
}

impl OccupancyGrid {
    /// Rasterise the boxes of objects accepted by `keep` that reach below [`OBSTACLE_TOP`],
    /// inflated by `inflate`.
    pub fn build(
        house: &House,
        cell: f32,
        inflate: f32,
        keep: impl Fn(&Object) -> bool,
    ) -> OccupancyGrid {
        let fp = house.footprint;
        let nx = (fp.width() / cell).ceil().max(1.0) as usize;
        let nz = (fp.depth() / cell).ceil().max(1.0) as usize;
        let mut g = OccupancyGrid {
            origin: fp.min,
            cell,
            nx,
            nz,
            blocked: vec![true; nx * nz],
            room: vec![u32::MAX; nx * nz],
        };
        for (ri, r) in house.rooms.iter().enumerate() {
            let (i0, i1, j0, j1) =
                g.range(r.rect.min[0], r.rect.max[0], r.rect.min[1], r.rect.max[1]);
            for j in j0..j1 {
                for i in i0..i1 {
                    let (x, z) = g.center(i, j);
                    if r.rect.contains(x, z) && g.room[j * nx + i] == u32::MAX {
                        g.room[j * nx + i] = ri as u32;
                        g.blocked[j * nx + i] = false;
                    }
                }
            }
        }
        for o in house.objects.iter().filter(|o| keep(o)) {
            for b in &o.parts {
                let (y0, y1) = b.y_range();
                if y1 <= 0.02 || y0 >= OBSTACLE_TOP {
                    continue;
                }
                let r = b.footprint_rect();
                let (i0, i1, j0, j1) = g.range(
                    r.min[0] - inflate,
                    r.max[0] + inflate,
                    r.min[1] - inflate,
                    r.max[1] + inflate,
                );
                for j in j0..j1 {
                    for i in i0..i1 {
                        let (x, z) = g.center(i, j);
                        if b.footprint_distance(x, z) < inflate {
                            g.blocked[j * nx + i] = true;
                        }
                    }
                }
            }
        }
        g
    }

    fn range(&self, x0: f32, x1: f32, z0: f32, z1: f32) -> (usize, usize, usize, usize) {
        let c = |v: f32, o: f32, n: usize| (((v - o) / self.cell).floor().max(0.0) as usize).min(n);
        let e = |v: f32, o: f32, n: usize| (((v - o) / self.cell).ceil().max(0.0) as usize).min(n);
        (
            c(x0, self.origin[0], self.nx),
            e(x1, self.origin[0], self.nx),
            c(z0, self.origin[1], self.nz),
            e(z1, self.origin[1], self.nz),
        )
    }

    /// World `(x, z)` of a cell centre.
    pub fn center(&self, i: usize, j: usize) -> (f32, f32) {
        (
            self.origin[0] + (i as f32 + 0.5) * self.cell,
            self.origin[1] + (j as f32 + 0.5) * self.cell,
        )
    }

    /// Connected components of free cells (4-neighbourhood): label per cell (`u32::MAX` for
    /// blocked cells) and the size of each component.
    pub fn components(&self) -> (Vec<u32>, Vec<usize>) {
        let mut label = vec![u32::MAX; self.blocked.len()];
        let mut sizes = Vec::new();
        let mut stack = Vec::new();
        for start in 0..self.blocked.len() {
            if self.blocked[start] || label[start] != u32::MAX {
                continue;
            }
            let id = sizes.len() as u32;
            let mut size = 0;
            label[start] = id;
            stack.push(start);
            while let Some(c) = stack.pop() {
                size += 1;
                let (i, j) = (c % self.nx, c / self.nx);
                let mut visit = |n: usize| {
                    if !self.blocked[n] && label[n] == u32::MAX {
                        label[n] = id;
                        stack.push(n);
                    }
                };
                if i > 0 {
                    visit(c - 1);
                }
                if i + 1 < self.nx {
                    visit(c + 1);
                }
                if j > 0 {
                    visit(c - self.nx);
                }
                if j + 1 < self.nz {
                    visit(c + self.nx);
                }
            }
            sizes.push(size);
        }
        (label, sizes)
    }
}

fn door_graph(house: &House) -> Result<(), SceneError> {
    let n = house.rooms.len();
    if n == 1 {
        return Ok(());
    }
    let g = OccupancyGrid::build(house, 0.05, 0.3, |o| {
        matches!(
            o.category,
            Category::Wall | Category::Window | Category::Door
        )
    });
    let mut adj = vec![Vec::<usize>::new(); n];
    let mut link = |a: u32, b: u32| {
        if a != b && a != u32::MAX && b != u32::MAX && !adj[a as usize].contains(&(b as usize)) {
            adj[a as usize].push(b as usize);
            adj[b as usize].push(a as usize);
        }
    };
    for j in 0..g.nz {
        for i in 0..g.nx {
            let c = j * g.nx + i;
            if g.blocked[c] {
                continue;
            }
            if i + 1 < g.nx && !g.blocked[c + 1] {
                link(g.room[c], g.room[c + 1]);
            }
            if j + 1 < g.nz && !g.blocked[c + g.nx] {
                link(g.room[c], g.room[c + g.nx]);
            }
        }
    }
    if let Some(r) = (0..n).find(|&r| adj[r].is_empty()) {
        return Err(invalid(
            house,
            format!(
                "rooms[{r}] ({}) has no door an agent can pass",
                house.rooms[r].kind.name()
            ),
        ));
    }
    let mut seen = vec![false; n];
    let mut stack = vec![0];
    seen[0] = true;
    while let Some(r) = stack.pop() {
        for &q in &adj[r] {
            if !seen[q] {
                seen[q] = true;
                stack.push(q);
            }
        }
    }
    if let Some(r) = (0..n).find(|&r| !seen[r]) {
        return Err(invalid(
            house,
            format!(
                "door graph is not connected: rooms[{r}] ({}) cannot be reached from rooms[0]",
                house.rooms[r].kind.name()
            ),
        ));
    }
    Ok(())
}

/// Result of the coarse reachability check.
#[derive(Debug, Clone, Default)]
pub struct Reachability {
    /// Free cells of the 10 cm grid.
    pub free_cells: usize,
    /// Cells of the largest connected free component.
    pub main_cells: usize,
    /// Rooms with no cell in the main component.
    pub unreachable_rooms: Vec<u32>,
    /// Target instances with no main-component cell within [`TARGET_REACH`] of their footprint.
    pub unreachable_targets: Vec<u32>,
}

impl Reachability {
    /// Whether every room and every target is reachable.
    pub fn ok(&self) -> bool {
        self.unreachable_rooms.is_empty() && self.unreachable_targets.is_empty()
    }
}

/// Coarse reachability for an agent of radius [`CHECK_RADIUS`]: a 10 cm occupancy grid of all
/// objects but floors and ceilings, its largest free component, and whether every room and
/// every target instance touches it.
pub fn reachability(house: &House) -> Reachability {
    let g = OccupancyGrid::build(house, 0.1, CHECK_RADIUS, |o| {
        !matches!(o.category, Category::Floor | Category::Ceiling)
    });
    let (label, sizes) = g.components();
    let Some((main, &main_cells)) = sizes.iter().enumerate().max_by_key(|(_, s)| **s) else {
        return Reachability {
            unreachable_rooms: (0..house.rooms.len() as u32).collect(),
            unreachable_targets: house
                .objects
                .iter()
                .filter(|o| o.category.is_target())
                .map(|o| o.instance_id)
                .collect(),
            ..Default::default()
        };
    };
    let main = main as u32;
    let mut room_ok = vec![false; house.rooms.len()];
    for (c, &l) in label.iter().enumerate() {
        if l == main && g.room[c] != u32::MAX {
            room_ok[g.room[c] as usize] = true;
        }
    }
    let mut unreachable_targets = Vec::new();
    for o in house.objects.iter().filter(|o| o.category.is_target()) {
        let reach = TARGET_REACH - 0.5 * g.cell;
        let found = o.parts.iter().any(|b| {
            let r = b.footprint_rect();
            let (i0, i1, j0, j1) = g.range(
                r.min[0] - reach,
                r.max[0] + reach,
                r.min[1] - reach,
                r.max[1] + reach,
            );
            (j0..j1).any(|j| {
                (i0..i1).any(|i| {
                    let c = j * g.nx + i;
                    let (x, z) = g.center(i, j);
                    label[c] == main && b.footprint_distance(x, z) <= reach
                })
            })
        });
        if !found {
            unreachable_targets.push(o.instance_id);
        }
    }
    Reachability {
        free_cells: sizes.iter().sum(),
        main_cells,
        unreachable_rooms: (0..house.rooms.len())
            .filter(|&r| !room_ok[r])
            .map(|r| r as u32)
            .collect(),
        unreachable_targets,
    }
}
