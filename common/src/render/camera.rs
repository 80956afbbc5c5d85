//! Pinhole camera with Habitat's conventions and the frame it renders into.

use crate::geom::{self, Pose};
use crate::labels::Category;

/// Near clipping plane (metres of z-depth). Surfaces closer than this are not seen.
pub const NEAR: f32 = 0.01;

/// A first-person pinhole camera mounted on the agent.
///
/// The eye is at `(x, floor + height_m, z)` of the agent pose, looking along the agent's forward
/// direction tilted by `pitch_deg` about the agent's right axis (negative looks down). Image row
/// 0 is the top; `fx = fy = (width / 2) / tan(hfov / 2)`, the principal point is the image
/// centre and rays go through pixel centres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Horizontal field of view in degrees, in `(0, 180)` (other values give meaningless but
    /// harmless pictures).
    pub hfov_deg: f32,
    /// Height of the eye above the agent's feet in metres.
    pub height_m: f32,
    /// Pitch in degrees (negative looks down).
    pub pitch_deg: f32,
}

impl Camera {
    /// Habitat's ObjectNav sensor as used by SSCNav: HFOV 90°, 1.25 m high, pitched −30°.
    pub fn habitat(width: usize, height: usize) -> Camera {
        Camera {
            width,
            height,
            hfov_deg: 90.0,
            height_m: 1.25,
            pitch_deg: -30.0,
        }
    }

    /// Focal length in pixels (`fx = fy`).
    pub fn focal_px(&self) -> f32 {
        (self.width as f32 * 0.5) / (self.hfov_deg.to_radians() * 0.5).tan()
    }

    /// World-space eye position and camera axes for an agent pose.
    pub fn view(&self, pose: &Pose) -> View {
        let f = geom::forward(pose.heading);
        let r = geom::right(pose.heading);
        let (sp, cp) = self.pitch_deg.to_radians().sin_cos();
        let forward = [f.x * cp, sp, f.z * cp];
        let up = [-f.x * sp, cp, -f.z * sp];
        let focal = self.focal_px();
        View {
            eye: [
                pose.position[0],
                pose.position[1] + self.height_m,
                pose.position[2],
            ],
            right: [r.x, r.y, r.z],
            up,
            forward,
            focal,
            cx: self.width as f32 * 0.5,
            cy: self.height as f32 * 0.5,
            width: self.width,
            height: self.height,
        }
    }
}

/// A camera placed in the world: eye, orthonormal axes and intrinsics.
///
/// Camera coordinates of a world point `p` are `(right·(p−eye), up·(p−eye), forward·(p−eye))`;
/// the third one is the z-depth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Eye position in world coordinates.
    pub eye: [f32; 3],
    /// Image `+x` (columns grow) in world coordinates.
    pub right: [f32; 3],
    /// Image up (rows shrink) in world coordinates.
    pub up: [f32; 3],
    /// Optical axis in world coordinates.
    pub forward: [f32; 3],
    /// Focal length in pixels.
    pub focal: f32,
    /// Principal point column (image centre).
    pub cx: f32,
    /// Principal point row (image centre).
    pub cy: f32,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
}

impl View {
    /// Camera coordinates of a world point.
    #[inline]
    pub fn to_camera(&self, p: [f32; 3]) -> [f32; 3] {
        let d = [p[0] - self.eye[0], p[1] - self.eye[1], p[2] - self.eye[2]];
        [dot(self.right, d), dot(self.up, d), dot(self.forward, d)]
    }

    /// Camera-space direction of a world direction.
    #[inline]
    pub fn dir_to_camera(&self, d: [f32; 3]) -> [f32; 3] {
        [dot(self.right, d), dot(self.up, d), dot(self.forward, d)]
    }

    /// World direction of the ray through the centre of pixel `(col, row)`, scaled so that
    /// its forward component is 1 (so the ray parameter is the z-depth).
    #[inline]
    pub fn pixel_ray(&self, col: usize, row: usize) -> [f32; 3] {
        let a = (col as f32 + 0.5 - self.cx) / self.focal;
        let b = -(row as f32 + 0.5 - self.cy) / self.focal;
        [
            self.forward[0] + a * self.right[0] + b * self.up[0],
            self.forward[1] + a * self.right[1] + b * self.up[1],
            self.forward[2] + a * self.right[2] + b * self.up[2],
        ]
    }

    /// World point seen at z-depth `z` through the centre of pixel `(col, row)`.
    #[inline]
    pub fn unproject(&self, col: usize, row: usize, z: f32) -> [f32; 3] {
        let d = self.pixel_ray(col, row);
        [
            self.eye[0] + z * d[0],
            self.eye[1] + z * d[1],
            self.eye[2] + z * d[2],
        ]
    }
}

#[inline]
pub(crate) fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// One rendered observation: z-depth, instance ids and (optionally) colour, row-major from the
/// top-left pixel.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Z-depth in metres (distance along the optical axis, not along the ray); 0 = no hit.
    pub depth: Vec<f32>,
    /// Instance id of the surface seen by each pixel; 0 = no hit.
    pub instance: Vec<u32>,
    /// sRGB colour, 3 bytes per pixel; empty if colour was not rendered.
    pub rgb: Vec<u8>,
}

impl Frame {
    /// An empty frame sized for a camera (no colour buffer until colour is rendered).
    pub fn new(camera: &Camera) -> Frame {
        let n = camera.width * camera.height;
        Frame {
            width: camera.width,
            height: camera.height,
            depth: vec![0.0; n],
            instance: vec![0; n],
            rgb: Vec::new(),
        }
    }

    /// Resize the buffers for a camera and clear depth and ids (colour is cleared when `rgb`
    /// is false, sized and left to be overwritten when true). Allocates only when growing.
    pub(crate) fn prepare(&mut self, camera: &Camera, rgb: bool) {
        let n = camera.width * camera.height;
        self.width = camera.width;
        self.height = camera.height;
        self.depth.clear();
        self.depth.resize(n, 0.0);
        self.instance.clear();
        self.instance.resize(n, 0);
        if rgb {
            self.rgb.resize(3 * n, 0);
        } else {
            self.rgb.clear();
        }
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// Whether the frame has no pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Category of every pixel through an instance → category table (as returned by
    /// [`House::instance_categories`](crate::scene::House::instance_categories)); `None` where
    /// nothing was hit or the id is not in the table.
    pub fn categories(&self, table: &[Option<Category>]) -> Vec<Option<Category>> {
        self.instance
            .iter()
            .map(|&id| table.get(id as usize).copied().flatten())
            .collect()
    }

    /// Category of one pixel through an instance → category table.
    pub fn category_at(
        &self,
        table: &[Option<Category>],
        col: usize,
        row: usize,
    ) -> Option<Category> {
        let id = *self.instance.get(row * self.width + col)?;
        table.get(id as usize).copied().flatten()
    }
}
