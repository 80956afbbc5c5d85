//! Geometry conventions shared by every module (Habitat's): metres, `y` up, the floor at
//! `y = 0`, and the agent facing `-z` at heading 0.
//!
//! A heading `h` (radians) is a right-handed rotation about `+y`; the forward direction is
//! `(-sin h, 0, -cos h)` and the right direction `(cos h, 0, -sin h)`. Positions on the floor
//! plane are written `(x, z)`.

use nalgebra::{Point3, Rotation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Forward unit vector (on the floor plane) for a heading in radians.
pub fn forward(heading: f32) -> Vector3<f32> {
    Vector3::new(-heading.sin(), 0.0, -heading.cos())
}

/// Right unit vector (on the floor plane) for a heading in radians.
pub fn right(heading: f32) -> Vector3<f32> {
    Vector3::new(heading.cos(), 0.0, -heading.sin())
}

/// Heading (radians, in `(-π, π]`) that faces from `from` towards `to` on the floor plane.
pub fn heading_towards(from: Vector2<f32>, to: Vector2<f32>) -> f32 {
    let d = to - from;
    (-d.x).atan2(-d.y)
}

/// Wrap an angle to `(-π, π]`.
pub fn wrap_angle(a: f32) -> f32 {
    let two_pi = std::f32::consts::TAU;
    let mut a = a % two_pi;
    if a <= -std::f32::consts::PI {
        a += two_pi;
    } else if a > std::f32::consts::PI {
        a -= two_pi;
    }
    a
}

/// Habitat's `start_rotation` quaternion `[x, y, z, w]` for a heading about `+y`.
pub fn heading_to_quaternion(heading: f32) -> [f32; 4] {
    let q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), heading);
    [q.i, q.j, q.k, q.w]
}

/// Heading about `+y` of a Habitat quaternion `[x, y, z, w]` (the yaw of its forward vector).
pub fn quaternion_to_heading(q: [f32; 4]) -> f32 {
    let uq = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
    let f = uq * Vector3::new(0.0, 0.0, -1.0);
    heading_towards(Vector2::zeros(), Vector2::new(f.x, f.z))
}

/// Agent pose: position of its feet on the floor and heading about `+y`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position `[x, y, z]` in metres (`y` is the floor height, 0 in single-floor houses).
    pub position: [f32; 3],
    /// Heading in radians (0 faces `-z`).
    pub heading: f32,
}

impl Pose {
    /// Pose on the floor at `(x, z)` with a heading.
    pub fn new(x: f32, z: f32, heading: f32) -> Self {
        Pose {
            position: [x, 0.0, z],
            heading,
        }
    }

    /// Floor-plane position `(x, z)`.
    pub fn xz(&self) -> Vector2<f32> {
        Vector2::new(self.position[0], self.position[2])
    }

    /// Position as a point.
    pub fn point(&self) -> Point3<f32> {
        Point3::from(self.position)
    }

    /// World coordinates of a point given in the agent frame as `(right, forward)` metres.
    pub fn agent_to_world(&self, right_m: f32, forward_m: f32) -> Vector2<f32> {
        let f = forward(self.heading);
        let r = right(self.heading);
        self.xz() + Vector2::new(r.x, r.z) * right_m + Vector2::new(f.x, f.z) * forward_m
    }

    /// Agent-frame `(right, forward)` metres of a world floor point.
    pub fn world_to_agent(&self, p: Vector2<f32>) -> (f32, f32) {
        let d = p - self.xz();
        let f = forward(self.heading);
        let r = right(self.heading);
        (d.x * r.x + d.y * r.z, d.x * f.x + d.y * f.z)
    }
}

/// Axis-aligned rectangle on the floor plane, `min = (x, z)`, `max = (x, z)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    /// Smallest `(x, z)` corner.
    pub min: [f32; 2],
    /// Largest `(x, z)` corner.
    pub max: [f32; 2],
}

impl Rect {
    /// Rectangle from its corners (`min` must not exceed `max`).
    pub fn new(min: [f32; 2], max: [f32; 2]) -> Self {
        Rect { min, max }
    }
    /// Width along `x`.
    pub fn width(&self) -> f32 {
        self.max[0] - self.min[0]
    }
    /// Depth along `z`.
    pub fn depth(&self) -> f32 {
        self.max[1] - self.min[1]
    }
    /// Area in m².
    pub fn area(&self) -> f32 {
        self.width().max(0.0) * self.depth().max(0.0)
    }
    /// Centre `(x, z)`.
    pub fn center(&self) -> [f32; 2] {
        [
            0.5 * (self.min[0] + self.max[0]),
            0.5 * (self.min[1] + self.max[1]),
        ]
    }
    /// Whether `(x, z)` lies inside (borders included).
    pub fn contains(&self, x: f32, z: f32) -> bool {
        x >= self.min[0] && x <= self.max[0] && z >= self.min[1] && z <= self.max[1]
    }
}

/// A box rotated about the vertical axis: the primitive every house is built from.
///
/// The local `x` axis maps to `(cos yaw, 0, -sin yaw)` and local `z` to `(sin yaw, 0, cos yaw)`
/// (a right-handed rotation by `yaw` about `+y`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrientedBox {
    /// Centre `[x, y, z]` in metres.
    pub center: [f32; 3],
    /// Half extents along the box's local `x`, `y`, `z` axes, in metres (all > 0).
    pub half: [f32; 3],
    /// Rotation about `+y` in radians.
    pub yaw: f32,
}

impl OrientedBox {
    /// The 6 faces as indices into [`OrientedBox::corners`] (bit 0 = `+x`, bit 1 = `+y`,
    /// bit 2 = `+z`), in the order −x, +x, −y, +y, −z, +z, each counter-clockwise seen from
    /// outside so that normals point outwards.
    pub const FACES: [[usize; 4]; 6] = [
        [0, 4, 6, 2],
        [1, 3, 7, 5],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 2, 3, 1],
        [4, 5, 7, 6],
    ];

    /// Axis-aligned box from its minimum and maximum corners.
    pub fn from_min_max(min: [f32; 3], max: [f32; 3]) -> Self {
        OrientedBox {
            center: [
                0.5 * (min[0] + max[0]),
                0.5 * (min[1] + max[1]),
                0.5 * (min[2] + max[2]),
            ],
            half: [
                0.5 * (max[0] - min[0]),
                0.5 * (max[1] - min[1]),
                0.5 * (max[2] - min[2]),
            ],
            yaw: 0.0,
        }
    }

    /// Box with a centre on the floor plane, a footprint size, a vertical range and a yaw.
    pub fn on_floor(
        cx: f32,
        cz: f32,
        size_x: f32,
        size_z: f32,
        y0: f32,
        y1: f32,
        yaw: f32,
    ) -> Self {
        OrientedBox {
            center: [cx, 0.5 * (y0 + y1), cz],
            half: [0.5 * size_x, 0.5 * (y1 - y0), 0.5 * size_z],
            yaw,
        }
    }

    /// Rotation from box-local to world coordinates.
    pub fn rotation(&self) -> Rotation3<f32> {
        Rotation3::from_axis_angle(&Vector3::y_axis(), self.yaw)
    }

    /// Lowest and highest `y` of the box.
    pub fn y_range(&self) -> (f32, f32) {
        (self.center[1] - self.half[1], self.center[1] + self.half[1])
    }

    /// The 8 corners in world coordinates; bit 0 of the index picks `+x`, bit 1 `+y`, bit 2 `+z`.
    pub fn corners(&self) -> [Point3<f32>; 8] {
        let r = self.rotation();
        let c = Vector3::from(self.center);
        std::array::from_fn(|i| {
            let s = |bit: usize, h: f32| if i & (1 << bit) != 0 { h } else { -h };
            let local = Vector3::new(s(0, self.half[0]), s(1, self.half[1]), s(2, self.half[2]));
            Point3::from(c + r * local)
        })
    }

    /// The 4 footprint corners `(x, z)` in counter-clockwise order seen from above.
    pub fn footprint(&self) -> [Vector2<f32>; 4] {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let ax = Vector2::new(c, -s) * self.half[0];
        let az = Vector2::new(s, c) * self.half[2];
        let p = Vector2::new(self.center[0], self.center[2]);
        [p - ax - az, p + ax - az, p + ax + az, p - ax + az]
    }

    /// Axis-aligned bounding rectangle of the footprint.
    pub fn footprint_rect(&self) -> Rect {
        let f = self.footprint();
        let mut r = Rect::new([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for p in f {
            r.min[0] = r.min[0].min(p.x);
            r.min[1] = r.min[1].min(p.y);
            r.max[0] = r.max[0].max(p.x);
            r.max[1] = r.max[1].max(p.y);
        }
        r
    }

    /// Euclidean distance on the floor plane from `(x, z)` to the box footprint (0 inside).
    pub fn footprint_distance(&self, x: f32, z: f32) -> f32 {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let dx = x - self.center[0];
        let dz = z - self.center[2];
        // world -> local: inverse rotation.
        let lx = c * dx - s * dz;
        let lz = s * dx + c * dz;
        let ex = (lx.abs() - self.half[0]).max(0.0);
        let ez = (lz.abs() - self.half[2]).max(0.0);
        (ex * ex + ez * ez).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::FRAC_PI_2;

    #[test]
    fn heading_conventions() {
        let f = forward(0.0);
        assert!((f - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-6);
        // Turning left (+90° about +y) faces -x.
        let f = forward(FRAC_PI_2);
        assert!((f - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-6);
        assert!((right(0.0) - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-6);
        for h in [-3.0f32, -1.0, 0.0, 0.5, 2.0, 3.1] {
            let f = forward(h);
            let h2 = heading_towards(Vector2::zeros(), Vector2::new(f.x, f.z));
            assert!((wrap_angle(h - h2)).abs() < 1e-5);
            assert!((wrap_angle(quaternion_to_heading(heading_to_quaternion(h)) - h)).abs() < 1e-5);
        }
    }

    #[test]
    fn agent_frame_round_trip() {
        let p = Pose::new(1.0, 2.0, 0.7);
        let w = p.agent_to_world(0.3, 1.2);
        let (r, f) = p.world_to_agent(w);
        assert!((r - 0.3).abs() < 1e-5 && (f - 1.2).abs() < 1e-5);
    }

    #[test]
    fn box_footprint_and_distance() {
        let b = OrientedBox::on_floor(0.0, 0.0, 2.0, 1.0, 0.0, 1.0, FRAC_PI_2);
        // Rotated by 90°: local x (2 m) now runs along z.
        let r = b.footprint_rect();
        assert!((r.width() - 1.0).abs() < 1e-5 && (r.depth() - 2.0).abs() < 1e-5);
        assert!(b.footprint_distance(0.0, 0.9) == 0.0);
        assert!((b.footprint_distance(1.5, 0.0) - 1.0).abs() < 1e-5);
        let corners = b.corners();
        assert!(corners.iter().all(|c| c.y >= -1e-6 && c.y <= 1.0 + 1e-6));
    }
}
