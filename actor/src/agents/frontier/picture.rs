//! A picture of the frontier agent's map: known cells in the mpcat40 palette (floor for free
//! cells), unknown dark grey, frontiers cyan, blacklisted cells dimmed, the plan white, the
//! agent yellow. Cropped to the known part; image `x` = world `x`, image `y` = world `z`.
//! [`belief_image`] is the same crop with the guided agents' target belief on unknown cells.

use super::guide::Guide;
use super::map::{CellState, GlobalMap};
use super::plan::Plan;
use image::{Rgb, RgbImage};
use sscnav_common::labels::Category;

/// Pixels per map cell.
pub const PX_PER_CELL: u32 = 3;
const UNKNOWN: [u8; 3] = [40, 40, 40];
const FRONTIER: [u8; 3] = [0, 255, 255];
const PLAN: [u8; 3] = [255, 255, 255];
const AGENT: [u8; 3] = [255, 255, 0];

/// The map as a picture (see the module documentation).
pub fn map_image(
    map: &GlobalMap,
    plan: Option<&Plan>,
    blacklist: &[bool],
    agent: Option<&[f32; 2]>,
) -> RgbImage {
    draw(map, plan, agent, 3, |i| {
        let mut c = known_color(map, i);
        if blacklist.get(i).copied().unwrap_or(false) {
            c = c.map(|v| v / 2);
        }
        c
    })
}

/// The guided agents' target belief: unknown cells in the turbo palette from 0 (blue) to the
/// highest belief on the map (red; at least twice the prior), known cells dimmed, plan and
/// agent as in [`map_image`]; the crop reaches 3 m past the known part (where the predictions
/// are).
pub fn belief_image(
    map: &GlobalMap,
    guide: &Guide,
    plan: Option<&Plan>,
    agent: Option<&[f32; 2]>,
) -> RgbImage {
    let top = (0..map.len())
        .filter(|&i| map.state(i) == CellState::Unknown)
        .map(|i| guide.belief(i))
        .fold(2.0 * guide.config().prior, f32::max)
        .max(1e-6);
    let margin = (3.0 / map.cell_m()).round() as usize;
    draw(map, plan, agent, margin, |i| {
        if map.state(i) == CellState::Unknown {
            sscnav_common::viz::turbo((guide.belief(i) / top).clamp(0.0, 1.0))
        } else {
            known_color(map, i).map(|v| v / 3)
        }
    })
}

fn known_color(map: &GlobalMap, i: usize) -> [u8; 3] {
    let mut c = match map.state(i) {
        CellState::Unknown => UNKNOWN,
        _ if map.is_frontier(i) => FRONTIER,
        CellState::Free => Category::Floor.color(),
        CellState::Obstacle => map.label(i).map_or(UNKNOWN, |l| l.color()),
    };
    if map.is_target(i) {
        c = map.label(i).map_or(c, |l| l.color());
    }
    c
}

/// The known part of the map (plus `m` cells) with every cell coloured by `color`.
fn draw(
    map: &GlobalMap,
    plan: Option<&Plan>,
    agent: Option<&[f32; 2]>,
    m: usize,
    color: impl Fn(usize) -> [u8; 3],
) -> RgbImage {
    let n = map.n();
    let (mut lo, mut hi) = ((n, n), (0usize, 0usize));
    for i in (0..map.len()).filter(|&i| map.state(i) != CellState::Unknown) {
        let (x, z) = map.coords(i);
        lo = (lo.0.min(x), lo.1.min(z));
        hi = (hi.0.max(x), hi.1.max(z));
    }
    if lo.0 > hi.0 {
        return RgbImage::from_pixel(PX_PER_CELL, PX_PER_CELL, Rgb(UNKNOWN));
    }
    let (x0, z0) = (lo.0.saturating_sub(m), lo.1.saturating_sub(m));
    let (x1, z1) = ((hi.0 + m).min(n - 1), (hi.1 + m).min(n - 1));
    let (w, h) = ((x1 - x0 + 1) as u32, (z1 - z0 + 1) as u32);
    let mut img = RgbImage::new(w * PX_PER_CELL, h * PX_PER_CELL);
    let paint = |img: &mut RgbImage, i: usize, c: [u8; 3]| {
        let (x, z) = map.coords(i);
        if x < x0 || x > x1 || z < z0 || z > z1 {
            return;
        }
        let (px, py) = ((x - x0) as u32 * PX_PER_CELL, (z - z0) as u32 * PX_PER_CELL);
        for dy in 0..PX_PER_CELL {
            for dx in 0..PX_PER_CELL {
                img.put_pixel(px + dx, py + dy, Rgb(c));
            }
        }
    };
    for z in z0..=z1 {
        for x in x0..=x1 {
            let i = z * n + x;
            paint(&mut img, i, color(i));
        }
    }
    if let Some(p) = plan {
        for &i in &p.cells {
            paint(&mut img, i, PLAN);
        }
    }
    if let Some(i) = agent.and_then(|a| map.index_of(a[0], a[1])) {
        paint(&mut img, i, AGENT);
        for j in map.neighbours4(i) {
            paint(&mut img, j, AGENT);
        }
    }
    img
}
