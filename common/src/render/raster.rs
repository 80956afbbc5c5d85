//! Scanline z-buffer rasterizer of box faces, built to equal the [`RayCaster`](super::RayCaster)
//! pixel for pixel:
//!
//! - a box face is drawn only from its outer side (back faces culled), so a pixel sees a box
//!   where its ray enters it;
//! - faces are clipped against the near plane `z = NEAR` (Sutherland–Hodgman) in camera space;
//! - coverage is decided at pixel centres with a half-open rule on both axes, edges evaluated
//!   from canonically ordered endpoints so two faces sharing an edge never both miss (or both
//!   take) a pixel;
//! - depth is taken from the face plane (`1/z` is affine in pixel coordinates), not from
//!   interpolated vertices; the z-buffer holds `1/z` and is turned into z-depth at the end.
//!
//! Culling never changes the picture: boxes whose bounding sphere or whose 8 corners lie
//! outside one frustum plane are skipped; occluders (walls, floors, ceilings, doors, boxes with
//! a face of at least 1 m²) are drawn first, then a coarse buffer of 8×8-pixel tiles records
//! the farthest occluder depth per tile, and any other box whose nearest corner lies behind
//! that depth in every tile under its screen rectangle is skipped.

use super::boxes::{SolidBox, house_boxes};
use super::camera::{Camera, Frame, NEAR, View};
use super::shade::{Materials, RunPoints};
use crate::geom::{OrientedBox, Pose};
use crate::labels::Category;
use crate::scene::House;
use std::cell::RefCell;

/// Corners of face `f` (see [`SolidBox::face_normal`]): [`OrientedBox::FACES`].
const FACE_CORNERS: [[usize; 4]; 6] = OrientedBox::FACES;

/// Largest polygon after clipping a quad against one plane.
const MAX_VERTS: usize = 5;

#[derive(Debug, Clone, Copy)]
struct RasterBox {
    solid: SolidBox,
    /// Bounding sphere radius around `solid.center`.
    radius: f32,
}

/// Frustum planes in camera space as `(nx, ny, nz)` with the inside where `n·p ≤ 0`,
/// normalised, for the four sides.
#[derive(Debug, Clone, Copy)]
struct Frustum {
    sides: [[f32; 3]; 4],
    tx: f32,
    ty: f32,
}

impl Frustum {
    fn new(view: &View) -> Frustum {
        let tx = view.cx / view.focal;
        let ty = view.cy / view.focal;
        let nx = 1.0 / (1.0 + tx * tx).sqrt();
        let ny = 1.0 / (1.0 + ty * ty).sqrt();
        Frustum {
            sides: [
                [nx, 0.0, -tx * nx],
                [-nx, 0.0, -tx * nx],
                [0.0, ny, -ty * ny],
                [0.0, -ny, -ty * ny],
            ],
            tx,
            ty,
        }
    }

    /// Outcode of a camera-space point: one bit per plane it lies outside of.
    #[inline]
    fn outcode(&self, p: [f32; 3]) -> u8 {
        let (x, y, z) = (p[0], p[1], p[2]);
        (x > self.tx * z) as u8
            | ((x < -self.tx * z) as u8) << 1
            | ((y > self.ty * z) as u8) << 2
            | ((y < -self.ty * z) as u8) << 3
            | ((z < NEAR) as u8) << 4
    }

    /// Whether a sphere lies entirely outside the frustum.
    #[inline]
    fn sphere_outside(&self, c: [f32; 3], r: f32) -> bool {
        if c[2] + r < NEAR {
            return true;
        }
        self.sides
            .iter()
            .any(|n| n[0] * c[0] + n[1] * c[1] + n[2] * c[2] > r)
    }
}

/// Scanline z-buffer rasterizer of a house's boxes (the fast renderer). Immutable after
/// construction and `Sync`; per-thread scratch is kept in a thread-local buffer, so rendering
/// allocates nothing per frame once the frame and scratch have their size.
#[derive(Debug, Clone)]
pub struct Rasterizer {
    /// Occluders first (walls, floors, ceilings, doors, large boxes), then the rest.
    boxes: Vec<RasterBox>,
    /// Number of occluders at the front of `boxes`.
    occluders: usize,
    materials: Materials,
}

/// Side of the square tiles of the coarse occlusion buffer, in pixels.
const TILE: usize = 8;

/// A box whose largest face has at least this area (m²) is drawn in the occluder pass.
const OCCLUDER_AREA: f32 = 1.0;

/// Per-thread scratch buffers, sized on first use.
#[derive(Debug, Default)]
struct Scratch {
    /// Per-pixel `box_index * 8 + face` of the visible surface, for the colour pass.
    face_ids: Vec<u32>,
    /// Per tile, the smallest `1/z` (farthest surface) after the occluder pass.
    tiles: Vec<f32>,
    /// The world points of one run of the colour pass.
    points: RunPoints,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// `ceil(x)` as an integer without a libm call (saturating for huge values).
#[inline]
fn ceil_i(x: f32) -> i64 {
    let i = x as i64;
    if (i as f32) < x {
        i.saturating_add(1)
    } else {
        i
    }
}

/// A polygon edge prepared for scanline evaluation, endpoints ordered by `(y, x)`.
#[derive(Debug, Clone, Copy, Default)]
struct Edge {
    y0: f32,
    y1: f32,
    x0: f32,
    dxdy: f32,
}

impl Rasterizer {
    /// Precompute the boxes of a house.
    pub fn new(house: &House) -> Rasterizer {
        let categories = house.instance_categories();
        let is_occluder = |b: &SolidBox| {
            let structural = matches!(
                categories.get(b.instance as usize).copied().flatten(),
                Some(Category::Wall | Category::Floor | Category::Ceiling | Category::Door)
            );
            let [x, y, z] = b.half.map(|h| 2.0 * h);
            structural || (x * y).max(y * z).max(x * z) >= OCCLUDER_AREA
        };
        let (mut boxes, rest): (Vec<SolidBox>, Vec<SolidBox>) =
            house_boxes(house).into_iter().partition(is_occluder);
        let occluders = boxes.len();
        boxes.extend(rest);
        let boxes = boxes
            .into_iter()
            .map(|solid| RasterBox {
                radius: (solid.half[0] * solid.half[0]
                    + solid.half[1] * solid.half[1]
                    + solid.half[2] * solid.half[2])
                    .sqrt(),
                solid,
            })
            .collect();
        Rasterizer {
            boxes,
            occluders,
            materials: Materials::new(house),
        }
    }

    /// Number of boxes rendered.
    pub fn box_count(&self) -> usize {
        self.boxes.len()
    }

    /// Render one frame. `rgb` selects whether colour is rendered too.
    pub fn render(&self, camera: &Camera, pose: &Pose, frame: &mut Frame, rgb: bool) {
        frame.prepare(camera, rgb);
        let view = camera.view(pose);
        if camera.width == 0 || camera.height == 0 {
            return;
        }
        SCRATCH.with(|scratch| {
            let scratch = &mut *scratch.borrow_mut();
            let tiles = camera.width.div_ceil(TILE) * camera.height.div_ceil(TILE);
            scratch.tiles.resize(tiles, 0.0);
            if rgb {
                scratch
                    .face_ids
                    .resize(camera.width * camera.height, u32::MAX);
                self.draw::<true>(&view, frame, &mut scratch.face_ids, &mut scratch.tiles);
                self.colour(&view, frame, &scratch.face_ids, &mut scratch.points);
            } else {
                self.draw::<false>(&view, frame, &mut [], &mut scratch.tiles);
            }
        });
        for d in frame.depth.iter_mut() {
            *d = if *d > 0.0 { 1.0 / *d } else { 0.0 };
        }
    }

    /// [`render`](Self::render) with colour, its colour pass pixel by pixel (the reference of
    /// the run-wise pass).
    #[cfg(test)]
    pub(crate) fn render_colour_per_pixel(&self, camera: &Camera, pose: &Pose, frame: &mut Frame) {
        frame.prepare(camera, true);
        let view = camera.view(pose);
        let mut face_ids = vec![u32::MAX; camera.width * camera.height];
        let mut tiles = vec![0.0; camera.width.div_ceil(TILE) * camera.height.div_ceil(TILE)];
        self.draw::<true>(&view, frame, &mut face_ids, &mut tiles);
        self.colour_per_pixel(&view, frame, &face_ids);
        for d in frame.depth.iter_mut() {
            *d = if *d > 0.0 { 1.0 / *d } else { 0.0 };
        }
    }

    /// Z-buffer pass: `frame.depth` receives `1/z`, `frame.instance` the ids. Occluders are
    /// drawn first; every other box is skipped when the coarse tile buffer proves it hidden.
    fn draw<const RGB: bool>(
        &self,
        view: &View,
        frame: &mut Frame,
        face_ids: &mut [u32],
        tiles: &mut [f32],
    ) {
        let frustum = Frustum::new(view);
        // Camera-space image of the world's vertical axis (the same for every box).
        let y_c = view.dir_to_camera([0.0, 1.0, 0.0]);
        for bi in 0..self.occluders {
            self.draw_box::<RGB>(bi, view, &frustum, y_c, frame, face_ids, None);
        }
        // Farthest occluder surface per tile (0 where any pixel is still empty).
        let (w, h) = (view.width, view.height);
        let tw = w.div_ceil(TILE);
        for (t, v) in tiles.iter_mut().enumerate() {
            let (tx, ty) = (t % tw, t / tw);
            let mut m = f32::INFINITY;
            for row in ty * TILE..((ty + 1) * TILE).min(h) {
                let line = &frame.depth[row * w + tx * TILE..row * w + ((tx + 1) * TILE).min(w)];
                m = line.iter().fold(m, |a, &b| a.min(b));
            }
            *v = m;
        }
        for bi in self.occluders..self.boxes.len() {
            self.draw_box::<RGB>(bi, view, &frustum, y_c, frame, face_ids, Some(tiles));
        }
    }

    /// Cull, clip and draw the visible faces of box `bi`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn draw_box<const RGB: bool>(
        &self,
        bi: usize,
        view: &View,
        frustum: &Frustum,
        y_c: [f32; 3],
        frame: &mut Frame,
        face_ids: &mut [u32],
        tiles: Option<&[f32]>,
    ) {
        let rb = &self.boxes[bi];
        let b = &rb.solid;
        let c = view.to_camera(b.center);
        if frustum.sphere_outside(c, rb.radius) {
            return;
        }
        // Faces whose outer side holds the eye.
        let e = b.local_point(view.eye);
        let mut faces = 0u8;
        for (a, (&ea, &ha)) in e.iter().zip(&b.half).enumerate() {
            if ea < -ha {
                faces |= 1 << (2 * a);
            } else if ea > ha {
                faces |= 1 << (2 * a + 1);
            }
        }
        if faces == 0 {
            return;
        }
        let ax = view.dir_to_camera(b.axes[0]);
        let az = view.dir_to_camera(b.axes[2]);
        let hx: [f32; 3] = std::array::from_fn(|k| ax[k] * b.half[0]);
        let hy: [f32; 3] = std::array::from_fn(|k| y_c[k] * b.half[1]);
        let hz: [f32; 3] = std::array::from_fn(|k| az[k] * b.half[2]);
        let corners: [[f32; 3]; 8] = std::array::from_fn(|i| {
            let sx = if i & 1 != 0 { 1.0 } else { -1.0 };
            let sy = if i & 2 != 0 { 1.0 } else { -1.0 };
            let sz = if i & 4 != 0 { 1.0 } else { -1.0 };
            std::array::from_fn(|k| c[k] + sx * hx[k] + sy * hy[k] + sz * hz[k])
        });
        let codes: [u8; 8] = std::array::from_fn(|i| frustum.outcode(corners[i]));
        if codes.iter().fold(0x1f, |acc, c| acc & c) != 0 {
            return;
        }
        if let Some(tiles) = tiles
            && codes.iter().all(|c| c & 0x10 == 0)
            && hidden(view, &corners, tiles)
        {
            return;
        }
        for (f, &idx) in FACE_CORNERS.iter().enumerate() {
            if faces & (1 << f) == 0 {
                continue;
            }
            if idx.iter().fold(0x1f, |acc, &i| acc & codes[i]) != 0 {
                continue;
            }
            let a = f / 2;
            // Camera-space plane n·p = d with d < 0 (the eye is on the outer side).
            let dist = if f % 2 == 1 {
                e[a] - b.half[a]
            } else {
                -e[a] - b.half[a]
            };
            let axis_c = [ax, y_c, az][a];
            let n = if f % 2 == 1 {
                axis_c
            } else {
                [-axis_c[0], -axis_c[1], -axis_c[2]]
            };
            let quad = [
                corners[idx[0]],
                corners[idx[1]],
                corners[idx[2]],
                corners[idx[3]],
            ];
            let clip_any = idx.iter().any(|&i| codes[i] & 0x10 != 0);
            let mut poly = [[0.0f32; 3]; MAX_VERTS];
            let count = if clip_any {
                clip_near(&quad, &mut poly)
            } else {
                poly[..4].copy_from_slice(&quad);
                4
            };
            if count < 3 {
                continue;
            }
            let tag = (bi as u32) * 8 + f as u32;
            self.fill::<RGB>(
                view,
                frame,
                face_ids,
                &poly[..count],
                n,
                -dist,
                b.instance,
                tag,
            );
        }
    }

    /// Scan-convert one clipped, camera-space convex polygon on plane `n·p = d`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn fill<const RGB: bool>(
        &self,
        view: &View,
        frame: &mut Frame,
        face_ids: &mut [u32],
        poly: &[[f32; 3]],
        n: [f32; 3],
        d: f32,
        instance: u32,
        tag: u32,
    ) {
        let (w, h) = (view.width, view.height);
        let mut scr = [[0.0f32; 2]; MAX_VERTS];
        let mut ymin = f32::INFINITY;
        let mut ymax = f32::NEG_INFINITY;
        for (s, p) in scr.iter_mut().zip(poly) {
            let iz = 1.0 / p[2];
            *s = [
                view.cx + view.focal * p[0] * iz,
                view.cy - view.focal * p[1] * iz,
            ];
            ymin = ymin.min(s[1]);
            ymax = ymax.max(s[1]);
        }
        let row0 = ceil_i(ymin - 0.5).max(0) as usize;
        let row1 = ceil_i(ymax - 0.5).clamp(0, h as i64) as usize;
        if row0 >= row1 {
            return;
        }
        let mut edges = [Edge::default(); MAX_VERTS];
        let mut ne = 0;
        for i in 0..poly.len() {
            let (p, q) = (scr[i], scr[(i + 1) % poly.len()]);
            if p[1] == q[1] {
                continue;
            }
            let (a, b) = if (p[1], p[0]) < (q[1], q[0]) {
                (p, q)
            } else {
                (q, p)
            };
            edges[ne] = Edge {
                y0: a[1],
                y1: b[1],
                x0: a[0],
                dxdy: (b[0] - a[0]) / (b[1] - a[1]),
            };
            ne += 1;
        }
        let edges = &edges[..ne];
        // 1/z at pixel (col, row) = ka * col + kb * row + kc.
        let inv = 1.0 / (d * view.focal);
        let ka = n[0] * inv;
        let kb = -n[1] * inv;
        let kc = (n[0] * (0.5 - view.cx) - n[1] * (0.5 - view.cy) + n[2] * view.focal) * inv;
        for row in row0..row1 {
            let yc = row as f32 + 0.5;
            let mut xl = f32::INFINITY;
            let mut xr = f32::NEG_INFINITY;
            for e in edges {
                if yc >= e.y0 && yc < e.y1 {
                    let x = e.x0 + (yc - e.y0) * e.dxdy;
                    xl = xl.min(x);
                    xr = xr.max(x);
                }
            }
            if xl >= xr {
                continue;
            }
            let c0 = ceil_i(xl - 0.5).max(0) as usize;
            let c1 = ceil_i(xr - 0.5).clamp(0, w as i64) as usize;
            if c0 >= c1 {
                continue;
            }
            let base = row * w;
            let rowc = kb * row as f32 + kc;
            let zs = &mut frame.depth[base + c0..base + c1];
            let ids = &mut frame.instance[base + c0..base + c1];
            if RGB {
                let fs = &mut face_ids[base + c0..base + c1];
                span::<true>(zs, ids, fs, c0, ka, rowc, instance, tag);
            } else {
                span::<false>(zs, ids, &mut [], c0, ka, rowc, instance, tag);
            }
        }
    }

    /// Colour pass over the visible surfaces (depth still holds `1/z`).
    /// Each row goes by runs of pixels on one face, shaded together
    /// ([`Materials::shade_run`]: the same bytes as shading pixel by pixel).
    fn colour(&self, view: &View, frame: &mut Frame, face_ids: &[u32], points: &mut RunPoints) {
        let w = view.width;
        for row in 0..view.height {
            let base = row * w;
            let mut col = 0;
            while col < w {
                let i = base + col;
                if frame.instance[i] == 0 {
                    frame.rgb[3 * i..3 * i + 3].fill(0);
                    col += 1;
                    continue;
                }
                let tag = face_ids[i];
                let mut end = col + 1;
                while end < w && frame.instance[base + end] != 0 && face_ids[base + end] == tag {
                    end += 1;
                }
                points.clear();
                for c in col..end {
                    points.push(view.unproject(c, row, 1.0 / frame.depth[base + c]));
                }
                let b = &self.boxes[tag as usize / 8].solid;
                self.materials.shade_run(
                    b.instance,
                    b.face_normal(tag as usize % 8),
                    points,
                    &mut frame.rgb[3 * i..3 * (base + end)],
                );
                col = end;
            }
        }
    }

    /// The colour pass pixel by pixel with [`Materials::shade`] (the reference of
    /// [`colour`](Self::colour)).
    #[cfg(test)]
    fn colour_per_pixel(&self, view: &View, frame: &mut Frame, face_ids: &[u32]) {
        for row in 0..view.height {
            for col in 0..view.width {
                let i = row * view.width + col;
                let px = &mut frame.rgb[3 * i..3 * i + 3];
                if frame.instance[i] == 0 {
                    px.fill(0);
                    continue;
                }
                let tag = face_ids[i] as usize;
                let b = &self.boxes[tag / 8].solid;
                let p = view.unproject(col, row, 1.0 / frame.depth[i]);
                px.copy_from_slice(&self.materials.shade(b.instance, b.face_normal(tag % 8), p));
            }
        }
    }
}

/// Lane offsets of one chunk of a span.
const LANES: [f32; 8] = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];

/// Depth-test and write one span of a row starting at column `c0`, 8 pixels at a time
/// (branch-free so the compiler vectorises it). `1/z = ka * col + rowc`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn span<const RGB: bool>(
    zs: &mut [f32],
    ids: &mut [u32],
    fs: &mut [u32],
    c0: usize,
    ka: f32,
    rowc: f32,
    instance: u32,
    tag: u32,
) {
    let n = zs.len();
    let mut start = 0;
    while start < n {
        let len = (n - start).min(8);
        let b = ka * (c0 + start) as f32 + rowc;
        let z = &mut zs[start..start + len];
        let id = &mut ids[start..start + len];
        if len == 8 {
            let z: &mut [f32; 8] = z.try_into().unwrap_or_else(|_| unreachable!());
            let id: &mut [u32; 8] = id.try_into().unwrap_or_else(|_| unreachable!());
            let mut m = [false; 8];
            for j in 0..8 {
                let iz = b + ka * LANES[j];
                m[j] = iz > z[j];
                z[j] = if m[j] { iz } else { z[j] };
                id[j] = if m[j] { instance } else { id[j] };
            }
            if RGB {
                let f: &mut [u32; 8] = (&mut fs[start..start + 8])
                    .try_into()
                    .unwrap_or_else(|_| unreachable!());
                for j in 0..8 {
                    f[j] = if m[j] { tag } else { f[j] };
                }
            }
        } else {
            for j in 0..len {
                let iz = b + ka * LANES[j];
                if iz > z[j] {
                    z[j] = iz;
                    id[j] = instance;
                    if RGB {
                        fs[start + j] = tag;
                    }
                }
            }
        }
        start += len;
    }
}

/// Clip a camera-space quad against `z ≥ NEAR`; returns the vertex count written to `out`.
/// Intersections are computed from the inside endpoint towards the outside one, so an edge
/// shared by two faces is cut at bit-identical points.
fn clip_near(quad: &[[f32; 3]; 4], out: &mut [[f32; 3]; MAX_VERTS]) -> usize {
    let mut n = 0;
    for i in 0..4 {
        let p = quad[i];
        let q = quad[(i + 1) % 4];
        let p_in = p[2] >= NEAR;
        let q_in = q[2] >= NEAR;
        if p_in {
            out[n] = p;
            n += 1;
        }
        if p_in != q_in {
            let (a, b) = if p_in { (p, q) } else { (q, p) };
            let t = (NEAR - a[2]) / (b[2] - a[2]);
            out[n] = [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, NEAR];
            n += 1;
        }
    }
    n
}

/// Whether a box lying wholly beyond the near plane is hidden by the occluder pass: every tile
/// under the bounding rectangle of its projected corners holds surfaces nearer than the box's
/// nearest corner (the nearest point of a box is a corner, and its image lies in the
/// rectangle, so this never hides a visible box).
fn hidden(view: &View, corners: &[[f32; 3]; 8], tiles: &[f32]) -> bool {
    let mut umin = f32::INFINITY;
    let mut umax = f32::NEG_INFINITY;
    let mut vmin = f32::INFINITY;
    let mut vmax = f32::NEG_INFINITY;
    let mut zmin = f32::INFINITY;
    for p in corners {
        let iz = 1.0 / p[2];
        let u = view.cx + view.focal * p[0] * iz;
        let v = view.cy - view.focal * p[1] * iz;
        umin = umin.min(u);
        umax = umax.max(u);
        vmin = vmin.min(v);
        vmax = vmax.max(v);
        zmin = zmin.min(p[2]);
    }
    let (w, h) = (view.width as i64, view.height as i64);
    let c0 = (umin as i64).clamp(0, w - 1) as usize / TILE;
    let c1 = ceil_i(umax).clamp(0, w - 1) as usize / TILE;
    let r0 = (vmin as i64).clamp(0, h - 1) as usize / TILE;
    let r1 = ceil_i(vmax).clamp(0, h - 1) as usize / TILE;
    if c0 > c1 || r0 > r1 {
        return false;
    }
    let tw = view.width.div_ceil(TILE);
    let nearest = 1.0 / zmin;
    (r0..=r1).all(|r| {
        tiles[r * tw + c0..=r * tw + c1]
            .iter()
            .all(|&t| t > nearest)
    })
}
