//! The exact reference renderer: one ray per pixel centre against every oriented box (slab test
//! in box-local coordinates), accelerated by a bounding-volume hierarchy over the boxes'
//! world-space bounds (which only skips boxes a ray cannot hit, so the result is the same as the
//! brute-force loop; a test checks that).
//!
//! A box is seen where the ray *enters* it at a z-depth of at least [`NEAR`]: a box the eye is
//! inside of, or whose entry point is closer than the near plane, is not seen through that
//! pixel. This is exactly what a near-clipped, back-face-culled rasterizer draws.

use super::boxes::{SolidBox, house_boxes};
use super::camera::{Camera, Frame, NEAR, View};
use super::shade::Materials;
use crate::geom::Pose;
use crate::scene::House;

const LEAF_SIZE: usize = 4;
const STACK: usize = 64;
const BOUNDS_PAD: f32 = 1e-4;

#[derive(Debug, Clone, Copy)]
struct Node {
    min: [f32; 3],
    max: [f32; 3],
    /// Leaf: first box index; inner: index of the right child (the left one follows the node).
    start_or_right: u32,
    /// Number of boxes of a leaf, 0 for an inner node.
    count: u32,
}

/// Exact ray-casting renderer (the reference the [`Rasterizer`](super::Rasterizer) is tested
/// against). Immutable after construction and `Sync`: one instance may serve many threads.
#[derive(Debug, Clone)]
pub struct RayCaster {
    boxes: Vec<SolidBox>,
    nodes: Vec<Node>,
    materials: Materials,
}

/// Nearest surface along one ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Hit {
    /// Ray parameter (z-depth when the ray's forward component is 1).
    pub t: f32,
    /// Index of the box in the renderer's box list.
    pub box_index: usize,
    /// Face of the box (`face / 2` = local axis, odd = `+` side).
    pub face: usize,
}

/// Entry of a ray into a box: `(t, face)` if the ray enters it at `t ≥ NEAR` and `t < best`.
#[inline]
pub(crate) fn enter_box(b: &SolidBox, o: [f32; 3], d: [f32; 3], best: f32) -> Option<(f32, usize)> {
    let ol = b.local_point(o);
    let dl = b.local_dir(d);
    let mut tmin = f32::NEG_INFINITY;
    let mut tmax = f32::INFINITY;
    let mut face = 0;
    for a in 0..3 {
        let h = b.half[a];
        if dl[a] == 0.0 {
            if ol[a].abs() > h {
                return None;
            }
            continue;
        }
        let inv = 1.0 / dl[a];
        let t_lo = (-h - ol[a]) * inv;
        let t_hi = (h - ol[a]) * inv;
        let (t_in, t_out, f) = if dl[a] > 0.0 {
            (t_lo, t_hi, 2 * a)
        } else {
            (t_hi, t_lo, 2 * a + 1)
        };
        if t_in > tmin {
            tmin = t_in;
            face = f;
        }
        tmax = tmax.min(t_out);
    }
    (tmin <= tmax && tmin >= NEAR && tmin < best).then_some((tmin, face))
}

impl RayCaster {
    /// Build the reference renderer for a house.
    pub fn new(house: &House) -> RayCaster {
        let mut boxes = house_boxes(house);
        let mut nodes = Vec::with_capacity(2 * boxes.len() / LEAF_SIZE + 1);
        if !boxes.is_empty() {
            let n = boxes.len();
            build(&mut boxes, 0, n, &mut nodes);
        }
        RayCaster {
            boxes,
            nodes,
            materials: Materials::new(house),
        }
    }

    /// Render one frame. `rgb` selects whether colour is rendered too.
    pub fn render(&self, camera: &Camera, pose: &Pose, frame: &mut Frame, rgb: bool) {
        frame.prepare(camera, rgb);
        let view = camera.view(pose);
        for row in 0..camera.height {
            for col in 0..camera.width {
                let d = view.pixel_ray(col, row);
                if let Some(hit) = self.trace(view.eye, d) {
                    self.write(&view, frame, col, row, hit, rgb);
                }
            }
        }
    }

    fn write(&self, view: &View, frame: &mut Frame, col: usize, row: usize, hit: Hit, rgb: bool) {
        let i = row * view.width + col;
        let b = &self.boxes[hit.box_index];
        frame.depth[i] = hit.t;
        frame.instance[i] = b.instance;
        if rgb {
            let p = view.unproject(col, row, hit.t);
            let c = self.materials.shade(b.instance, b.face_normal(hit.face), p);
            frame.rgb[3 * i..3 * i + 3].copy_from_slice(&c);
        }
    }

    /// Nearest box entry along the ray `o + t d`, `t ≥ NEAR`, through the hierarchy.
    pub(crate) fn trace(&self, o: [f32; 3], d: [f32; 3]) -> Option<Hit> {
        if self.nodes.is_empty() {
            return None;
        }
        let inv: [f32; 3] = std::array::from_fn(|k| {
            let v = if d[k].abs() < 1e-30 {
                1e-30f32.copysign(d[k])
            } else {
                d[k]
            };
            1.0 / v
        });
        let mut best = f32::INFINITY;
        let mut hit = None;
        let mut stack = [0u32; STACK];
        let mut sp = 0;
        let mut node = 0usize;
        loop {
            let n = &self.nodes[node];
            if n.count > 0 {
                let s = n.start_or_right as usize;
                for bi in s..s + n.count as usize {
                    if let Some((t, face)) = enter_box(&self.boxes[bi], o, d, best) {
                        best = t;
                        hit = Some(Hit {
                            t,
                            box_index: bi,
                            face,
                        });
                    }
                }
            } else {
                let (l, r) = (node + 1, n.start_or_right as usize);
                let tl = slab(&self.nodes[l], o, inv, best);
                let tr = slab(&self.nodes[r], o, inv, best);
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let (near, far) = if a <= b { (l, r) } else { (r, l) };
                        if sp < STACK {
                            stack[sp] = far as u32;
                            sp += 1;
                            node = near;
                            continue;
                        }
                        // Stack full (degenerate tree): fall back to testing the far subtree's
                        // boxes directly so the result stays exact.
                        self.brute_subtree(far, o, d, &mut best, &mut hit);
                        node = near;
                        continue;
                    }
                    (Some(_), None) => {
                        node = l;
                        continue;
                    }
                    (None, Some(_)) => {
                        node = r;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            // Pop the next subtree still worth visiting.
            loop {
                if sp == 0 {
                    return hit;
                }
                sp -= 1;
                let cand = stack[sp] as usize;
                if slab(&self.nodes[cand], o, inv, best).is_some() {
                    node = cand;
                    break;
                }
            }
        }
    }

    fn brute_subtree(
        &self,
        node: usize,
        o: [f32; 3],
        d: [f32; 3],
        best: &mut f32,
        hit: &mut Option<Hit>,
    ) {
        let n = &self.nodes[node];
        if n.count > 0 {
            let s = n.start_or_right as usize;
            for bi in s..s + n.count as usize {
                if let Some((t, face)) = enter_box(&self.boxes[bi], o, d, *best) {
                    *best = t;
                    *hit = Some(Hit {
                        t,
                        box_index: bi,
                        face,
                    });
                }
            }
        } else {
            self.brute_subtree(node + 1, o, d, best, hit);
            self.brute_subtree(n.start_or_right as usize, o, d, best, hit);
        }
    }

    /// Nearest entry over all boxes without the hierarchy (tests check `trace` against it).
    #[cfg(test)]
    pub(crate) fn trace_brute(&self, o: [f32; 3], d: [f32; 3]) -> Option<Hit> {
        let mut best = f32::INFINITY;
        let mut hit = None;
        for (bi, b) in self.boxes.iter().enumerate() {
            if let Some((t, face)) = enter_box(b, o, d, best) {
                best = t;
                hit = Some(Hit {
                    t,
                    box_index: bi,
                    face,
                });
            }
        }
        hit
    }

    /// Number of boxes rendered.
    pub fn box_count(&self) -> usize {
        self.boxes.len()
    }
}

/// Ray vs node bounds: the entry parameter if the ray meets the bounds before `best`.
#[inline]
fn slab(n: &Node, o: [f32; 3], inv: [f32; 3], best: f32) -> Option<f32> {
    let mut t0 = f32::NEG_INFINITY;
    let mut t1 = best;
    for k in 0..3 {
        let a = (n.min[k] - o[k]) * inv[k];
        let b = (n.max[k] - o[k]) * inv[k];
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    // Entries behind the near plane may still lead to boxes entered beyond it.
    (t0 <= t1 && t1 >= NEAR).then_some(t0)
}

/// Median-split build over `boxes[start..end]`, appending nodes depth-first.
fn build(boxes: &mut [SolidBox], start: usize, end: usize, nodes: &mut Vec<Node>) -> usize {
    let mut min = [f32::INFINITY; 3];
    let mut max = [f32::NEG_INFINITY; 3];
    let mut cmin = [f32::INFINITY; 3];
    let mut cmax = [f32::NEG_INFINITY; 3];
    for b in &boxes[start..end] {
        for k in 0..3 {
            min[k] = min[k].min(b.aabb[0][k]);
            max[k] = max[k].max(b.aabb[1][k]);
            let c = 0.5 * (b.aabb[0][k] + b.aabb[1][k]);
            cmin[k] = cmin[k].min(c);
            cmax[k] = cmax[k].max(c);
        }
    }
    // Pad the bounds so rounding can never make the hierarchy skip a box a ray enters.
    for k in 0..3 {
        min[k] -= BOUNDS_PAD;
        max[k] += BOUNDS_PAD;
    }
    let me = nodes.len();
    nodes.push(Node {
        min,
        max,
        start_or_right: start as u32,
        count: (end - start) as u32,
    });
    if end - start <= LEAF_SIZE {
        return me;
    }
    let axis = (0..3)
        .max_by(|&a, &b| (cmax[a] - cmin[a]).total_cmp(&(cmax[b] - cmin[b])))
        .unwrap_or(0);
    let mid = start + (end - start) / 2;
    let key = |b: &SolidBox| b.aabb[0][axis] + b.aabb[1][axis];
    boxes[start..end].select_nth_unstable_by(mid - start, |a, b| key(a).total_cmp(&key(b)));
    build(boxes, start, mid, nodes);
    let right = build(boxes, mid, end, nodes);
    nodes[me].start_or_right = right as u32;
    nodes[me].count = 0;
    me
}
