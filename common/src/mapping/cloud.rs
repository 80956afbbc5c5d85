//! World-space point clouds from z-depth frames: one point per pixel with depth, carrying the
//! pixel's category.

use super::simd::dispatch;
use super::{FLOOR_TOLERANCE_M, MapConfig, MappingError};
use crate::geom::Pose;
use crate::labels::{Category, UNKNOWN_CHANNEL};
use crate::render::{Camera, Frame};

/// Per-pixel labels of a frame, in any of the forms the pipeline produces. A pixel with no
/// label (`None`, a channel ≥ 40, instance 0 or an id missing from the table) is skipped.
#[derive(Debug, Clone, Copy)]
pub enum PixelLabels<'a> {
    /// One category per pixel (as [`Frame::categories`] or a segmentation network gives).
    Categories(&'a [Option<Category>]),
    /// One map channel per pixel (0..40 a category, ≥ 40 no label).
    Channels(&'a [u8]),
    /// Instance ids (as [`Frame::instance`]) and the house's instance → category table
    /// ([`House::instance_categories`](crate::scene::House::instance_categories)).
    Instances {
        /// Instance id per pixel (0 = no hit).
        ids: &'a [u32],
        /// Instance → category, indexed by id.
        table: &'a [Option<Category>],
    },
}

/// Channel value meaning "skip this pixel" inside the projection loop.
const SKIP: u8 = u8::MAX;

/// Instance tables up to this length are turned into a channel lookup table on the stack.
const LUT_LEN: usize = 4096;

impl PixelLabels<'_> {
    /// Number of pixels labelled.
    pub fn len(&self) -> usize {
        match self {
            PixelLabels::Categories(c) => c.len(),
            PixelLabels::Channels(c) => c.len(),
            PixelLabels::Instances { ids, .. } => ids.len(),
        }
    }

    /// Whether there are no pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Category of pixel `i` (row-major), `None` where unlabelled.
    pub fn category(&self, i: usize) -> Option<Category> {
        match self {
            PixelLabels::Categories(c) => c.get(i).copied().flatten(),
            PixelLabels::Channels(c) => {
                c.get(i).and_then(|&ch| Category::from_channel(ch as usize))
            }
            PixelLabels::Instances { ids, table } => ids
                .get(i)
                .and_then(|&id| table.get(id as usize).copied().flatten()),
        }
    }
}

/// Map channel of a category if it is projected, else [`SKIP`].
#[inline]
fn projected(c: Option<Category>) -> u8 {
    match c {
        Some(c) if c.is_projected() => c as u8,
        _ => SKIP,
    }
}

/// A point cloud in world coordinates, structure-of-arrays: point `i` is
/// `(x[i], y[i], z[i])` with map channel `channel[i]` (a projected category, 0..40).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// World `x` of each point.
    pub x: Vec<f32>,
    /// World `y` (height) of each point.
    pub y: Vec<f32>,
    /// World `z` of each point.
    pub z: Vec<f32>,
    /// Map channel of each point.
    pub channel: Vec<u8>,
}

impl PointCloud {
    /// An empty cloud.
    pub fn new() -> PointCloud {
        PointCloud::default()
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Remove every point (keeps the capacity).
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.channel.clear();
    }

    /// Add one point with a category. Categories that are not projected (ceiling, misc) are
    /// ignored; returns whether the point was added.
    pub fn push(&mut self, p: [f32; 3], category: Category) -> bool {
        if !category.is_projected() || !p.iter().all(|v| v.is_finite()) {
            return false;
        }
        self.push_raw(p, category as u8);
        true
    }

    #[inline]
    fn push_raw(&mut self, p: [f32; 3], channel: u8) {
        self.x.push(p[0]);
        self.y.push(p[1]);
        self.z.push(p[2]);
        self.channel.push(channel);
    }

    /// Point `i` and its category.
    pub fn point(&self, i: usize) -> Option<([f32; 3], Category)> {
        let c = Category::from_channel(*self.channel.get(i)? as usize)?;
        Some(([self.x[i], self.y[i], self.z[i]], c))
    }
}

/// Unprojection of one camera's frames, with the per-column and per-row ray coefficients
/// precomputed: the ray through pixel `(col, row)` is `forward + a[col]·right + b[row]·up`
/// (its forward component is 1, so a z-depth `d` gives the point `eye + d·ray`), exactly
/// [`View::pixel_ray`](crate::render::View::pixel_ray).
#[derive(Debug, Clone, PartialEq)]
pub struct Projector {
    camera: Camera,
    a: Vec<f32>,
    b: Vec<f32>,
}

impl Projector {
    /// Precompute the rays of a camera.
    pub fn new(camera: &Camera) -> Projector {
        let view = camera.view(&Pose::new(0.0, 0.0, 0.0));
        let a = (0..camera.width)
            .map(|c| (c as f32 + 0.5 - view.cx) / view.focal)
            .collect();
        let b = (0..camera.height)
            .map(|r| -(r as f32 + 0.5 - view.cy) / view.focal)
            .collect();
        Projector {
            camera: *camera,
            a,
            b,
        }
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Number of pixels of the camera.
    pub fn pixels(&self) -> usize {
        self.camera.width * self.camera.height
    }

    /// Check that a per-pixel buffer has one value per camera pixel.
    pub(crate) fn check_len(&self, field: &'static str, found: usize) -> Result<(), MappingError> {
        if found == self.pixels() {
            Ok(())
        } else {
            Err(MappingError::BufferSize {
                field,
                expected: self.pixels(),
                found,
            })
        }
    }

    /// Call `f(pixel_index, world_point)` for every pixel with positive finite depth, seen
    /// from `pose`. `depth` must have one value per pixel (checked by the callers).
    #[inline]
    pub(crate) fn for_each_point(
        &self,
        pose: &Pose,
        depth: &[f32],
        mut f: impl FnMut(usize, [f32; 3]),
    ) {
        let view = self.camera.view(pose);
        let (fw, up, rt, eye) = (view.forward, view.up, view.right, view.eye);
        let w = self.camera.width;
        for (row, (&b, depth_row)) in self.b.iter().zip(depth.chunks_exact(w)).enumerate() {
            let base = [fw[0] + b * up[0], fw[1] + b * up[1], fw[2] + b * up[2]];
            let start = row * w;
            for (col, (&a, &d)) in self.a.iter().zip(depth_row).enumerate() {
                // `d > 0` is false for NaN; infinities are rejected below.
                if d > 0.0 && d < f32::INFINITY {
                    let p = [
                        eye[0] + d * (base[0] + a * rt[0]),
                        eye[1] + d * (base[1] + a * rt[1]),
                        eye[2] + d * (base[2] + a * rt[2]),
                    ];
                    f(start + col, p);
                }
            }
        }
    }

    /// Unproject a depth frame seen from `pose` into `out` (cleared first): one point per pixel
    /// with depth and a projected category whose height lies in
    /// `[floor − FLOOR_TOLERANCE_M, floor + cfg.max_height]` (floor = `pose.position[1]`).
    pub fn project(
        &self,
        pose: &Pose,
        depth: &[f32],
        labels: PixelLabels<'_>,
        cfg: &MapConfig,
        out: &mut PointCloud,
    ) -> Result<(), MappingError> {
        self.check_len("depth", depth.len())?;
        self.check_len("labels", labels.len())?;
        // No `clear`: the loop overwrites every position it keeps and truncates, and growing
        // from the last frame's length fills only the few pixels it lacked.
        let lo = pose.position[1] - FLOOR_TOLERANCE_M;
        let hi = pose.position[1] + cfg.max_height;
        // Each closure fills the channels of the `row.len()` pixels from pixel `start`.
        match labels {
            PixelLabels::Categories(c) => {
                self.project_with(pose, depth, lo, hi, out, |start, row| {
                    for (o, &x) in row.iter_mut().zip(&c[start..]) {
                        *o = projected(x);
                    }
                })
            }
            PixelLabels::Channels(c) => {
                self.project_with(pose, depth, lo, hi, out, |start, row| {
                    for (o, &ch) in row.iter_mut().zip(&c[start..]) {
                        *o = if (ch as usize) < UNKNOWN_CHANNEL {
                            projected(Category::from_channel(ch as usize))
                        } else {
                            SKIP
                        };
                    }
                })
            }
            PixelLabels::Instances { ids, table } if table.len() < LUT_LEN => {
                // The table as map channels (SKIP where not projected), on the stack.
                // Ids past the table (and the last entry, `table.len() < LUT_LEN`) are SKIP.
                let mut lut = [SKIP; LUT_LEN];
                for (l, &c) in lut.iter_mut().zip(table) {
                    *l = projected(c);
                }
                self.project_with(pose, depth, lo, hi, out, |start, row| {
                    for (o, &id) in row.iter_mut().zip(&ids[start..]) {
                        *o = lut[(id as usize).min(LUT_LEN - 1)];
                    }
                })
            }
            PixelLabels::Instances { ids, table } => {
                self.project_with(pose, depth, lo, hi, out, |start, row| {
                    for (o, &id) in row.iter_mut().zip(&ids[start..]) {
                        *o = projected(table.get(id as usize).copied().flatten());
                    }
                })
            }
        }
        Ok(())
    }

    /// [`project`](Self::project) of a rendered frame with its instance → category table.
    pub fn project_frame(
        &self,
        pose: &Pose,
        frame: &Frame,
        table: &[Option<Category>],
        cfg: &MapConfig,
        out: &mut PointCloud,
    ) -> Result<(), MappingError> {
        let labels = PixelLabels::Instances {
            ids: &frame.instance,
            table,
        };
        self.project(pose, &frame.depth, labels, cfg, out)
    }

    /// The projection loop (with AVX-512 or AVX2 where the CPU has it, see [`simd`]).
    #[inline]
    fn project_with(
        &self,
        pose: &Pose,
        depth: &[f32],
        lo: f32,
        hi: f32,
        out: &mut PointCloud,
        channel: impl Fn(usize, &mut [u8]),
    ) {
        dispatch!(
            project_avx512(self, pose, depth, lo, hi, out, channel),
            project_avx2(self, pose, depth, lo, hi, out, channel),
            project_rows(self, pose, depth, lo, hi, out, channel)
        )
    }
}

/// [`project_rows`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn project_avx2(
    pr: &Projector,
    pose: &Pose,
    depth: &[f32],
    lo: f32,
    hi: f32,
    out: &mut PointCloud,
    channel: impl Fn(usize, &mut [u8]),
) {
    project_rows(pr, pose, depth, lo, hi, out, channel)
}

/// [`project_rows`] compiled for AVX-512.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512dq")]
fn project_avx512(
    pr: &Projector,
    pose: &Pose,
    depth: &[f32],
    lo: f32,
    hi: f32,
    out: &mut PointCloud,
    channel: impl Fn(usize, &mut [u8]),
) {
    project_rows(pr, pose, depth, lo, hi, out, channel)
}

/// The projection loop, row by row: the labels gathered, every pixel's point computed in a
/// vectorised pass straight into the output, then (only in rows where some pixel is not kept)
/// compacted in place. Output buffers are sized for every pixel, then truncated.
#[inline(always)]
fn project_rows(
    pr: &Projector,
    pose: &Pose,
    depth: &[f32],
    lo: f32,
    hi: f32,
    out: &mut PointCloud,
    channel: impl Fn(usize, &mut [u8]),
) {
    let n = depth.len();
    out.x.resize(n, 0.0);
    out.y.resize(n, 0.0);
    out.z.resize(n, 0.0);
    out.channel.resize(n, 0);
    let view = pr.camera.view(pose);
    let (fw, up, rt, eye) = (view.forward, view.up, view.right, view.eye);
    let w = pr.camera.width;
    // Points kept so far; always at most the pixels seen so far, so row `row` is written
    // at `k..k + w` with `k ≤ row·w`.
    let mut k = 0usize;
    for (row, (&b, depth_row)) in pr.b.iter().zip(depth.chunks_exact(w)).enumerate() {
        let base = [fw[0] + b * up[0], fw[1] + b * up[1], fw[2] + b * up[2]];
        let start = row * w;
        channel(start, &mut out.channel[k..k + w]);
        let cs = &out.channel[k..k + w];
        let (xs, ys, zs) = (
            &mut out.x[k..k + w],
            &mut out.y[k..k + w],
            &mut out.z[k..k + w],
        );
        let mut kept = 0u32;
        for (((((x, y), z), &a), &d), &c) in xs
            .iter_mut()
            .zip(ys.iter_mut())
            .zip(zs.iter_mut())
            .zip(&pr.a)
            .zip(depth_row)
            .zip(cs)
        {
            let h = eye[1] + d * base[1];
            *x = eye[0] + d * (base[0] + a * rt[0]);
            *y = h;
            *z = eye[2] + d * (base[2] + a * rt[2]);
            // `d > 0` is false for NaN; infinite depths give infinite (or NaN) heights,
            // dropped by the height test.
            kept += ((d > 0.0) & (c != SKIP) & (h >= lo) & (h <= hi)) as u32;
        }
        if kept as usize == w {
            k += w;
            continue;
        }
        // Compact from the first pixel not kept (the ones before stay where they are).
        let first = depth_row
            .iter()
            .zip(&out.y[k..k + w])
            .zip(&out.channel[k..k + w])
            .position(|((&d, &y), &c)| !((d > 0.0) & (c != SKIP) & (y >= lo) & (y <= hi)))
            .unwrap_or(w);
        let mut m = k + first;
        for (col, &d) in depth_row.iter().enumerate().skip(first) {
            let j = k + col;
            let (x, y, z, c) = (out.x[j], out.y[j], out.z[j], out.channel[j]);
            let keep = (d > 0.0) & (c != SKIP) & (y >= lo) & (y <= hi);
            // m ≤ j: moves go backwards over values already read.
            out.x[m] = x;
            out.y[m] = y;
            out.z[m] = z;
            out.channel[m] = c;
            m += keep as usize;
        }
        k = m;
    }
    out.x.truncate(k);
    out.y.truncate(k);
    out.z.truncate(k);
    out.channel.truncate(k);
}
