//! The boxes of a house flattened into the form both renderers use.

use crate::scene::House;

/// One oriented box of a house in world coordinates, with its instance id.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SolidBox {
    /// Centre.
    pub center: [f32; 3],
    /// Half extents along the local axes.
    pub half: [f32; 3],
    /// Local axes in world coordinates: `axes[0]` = local x, `axes[1]` = +y, `axes[2]` = local z.
    pub axes: [[f32; 3]; 3],
    /// World-space axis-aligned bounds, `[min, max]`.
    pub aabb: [[f32; 3]; 2],
    /// Instance id (≥ 1).
    pub instance: u32,
}

impl SolidBox {
    /// Corner `i`: bit 0 picks `+x`, bit 1 `+y`, bit 2 `+z` (as [`crate::geom::OrientedBox::corners`]).
    #[inline]
    pub fn corner(&self, i: usize) -> [f32; 3] {
        let s = |bit: usize, h: f32| if i & (1 << bit) != 0 { h } else { -h };
        let (lx, ly, lz) = (s(0, self.half[0]), s(1, self.half[1]), s(2, self.half[2]));
        std::array::from_fn(|k| {
            self.center[k] + self.axes[0][k] * lx + self.axes[1][k] * ly + self.axes[2][k] * lz
        })
    }

    /// World coordinates → box-local coordinates of a point.
    #[inline]
    pub fn local_point(&self, p: [f32; 3]) -> [f32; 3] {
        let d = [
            p[0] - self.center[0],
            p[1] - self.center[1],
            p[2] - self.center[2],
        ];
        self.local_dir(d)
    }

    /// World direction → box-local direction.
    #[inline]
    pub fn local_dir(&self, d: [f32; 3]) -> [f32; 3] {
        [
            self.axes[0][0] * d[0] + self.axes[0][2] * d[2],
            d[1],
            self.axes[2][0] * d[0] + self.axes[2][2] * d[2],
        ]
    }

    /// World normal of face `f`: `f / 2` is the local axis, odd `f` is the `+` side.
    #[inline]
    pub fn face_normal(&self, f: usize) -> [f32; 3] {
        let a = self.axes[f / 2];
        if f % 2 == 1 { a } else { [-a[0], -a[1], -a[2]] }
    }
}

/// All boxes of a house with positive volume, in object then part order.
pub(crate) fn house_boxes(house: &House) -> Vec<SolidBox> {
    let mut out = Vec::with_capacity(house.box_count());
    for o in &house.objects {
        for b in &o.parts {
            if !(b.half.iter().all(|h| h.is_finite() && *h > 0.0)
                && b.center.iter().all(|c| c.is_finite())
                && b.yaw.is_finite())
            {
                continue;
            }
            let (s, c) = b.yaw.sin_cos();
            let mut sb = SolidBox {
                center: b.center,
                half: b.half,
                axes: [[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]],
                aabb: [[f32::INFINITY; 3], [f32::NEG_INFINITY; 3]],
                instance: o.instance_id,
            };
            for i in 0..8 {
                let p = sb.corner(i);
                for (k, &v) in p.iter().enumerate() {
                    sb.aabb[0][k] = sb.aabb[0][k].min(v);
                    sb.aabb[1][k] = sb.aabb[1][k].max(v);
                }
            }
            out.push(sb);
        }
    }
    out
}
