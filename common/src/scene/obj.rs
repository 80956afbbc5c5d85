//! Wavefront OBJ / MTL export of a [`House`]: one group per object, one quad per box face.

use super::House;
use crate::labels::Category;
use std::fmt::Write;

impl House {
    /// Wavefront OBJ text: `mtllib <scene_id>.mtl`, then per object a group `g <category>_<id>`
    /// with `usemtl <category>`, 8 vertices and 6 outward-facing quads per box.
    pub fn to_obj(&self) -> String {
        let mut s = String::with_capacity(self.box_count() * 400 + 256);
        let _ = writeln!(
            s,
            "# sscnav-rs house {} (seed {})",
            self.scene_id, self.seed
        );
        let _ = writeln!(s, "mtllib {}.mtl", self.scene_id);
        let mut base = 1usize;
        for o in &self.objects {
            let _ = writeln!(s, "g {}_{}", o.category.name(), o.instance_id);
            let _ = writeln!(s, "usemtl {}", o.category.name());
            for b in &o.parts {
                for c in b.corners() {
                    let _ = writeln!(s, "v {:.4} {:.4} {:.4}", c.x, c.y, c.z);
                }
                for f in crate::geom::OrientedBox::FACES {
                    let _ = writeln!(
                        s,
                        "f {} {} {} {}",
                        base + f[0],
                        base + f[1],
                        base + f[2],
                        base + f[3]
                    );
                }
                base += 8;
            }
        }
        s
    }

    /// Wavefront MTL text with one material per mpcat40 category, coloured by
    /// [`Category::color`].
    pub fn to_mtl(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# mpcat40 palette");
        for c in Category::ALL {
            let [r, g, b] = c.color();
            let _ = writeln!(s, "newmtl {}", c.name());
            let _ = writeln!(
                s,
                "Kd {:.4} {:.4} {:.4}",
                f32::from(r) / 255.0,
                f32::from(g) / 255.0,
                f32::from(b) / 255.0
            );
            let _ = writeln!(s, "Ka 0 0 0\nd 1\nillum 1\n");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::OrientedBox;

    #[test]
    fn box_faces_point_outwards() {
        let b = OrientedBox {
            center: [1.0, 0.5, -2.0],
            half: [0.3, 0.5, 0.8],
            yaw: 0.7,
        };
        let c = b.corners();
        let centre = nalgebra::Vector3::from(b.center);
        for f in crate::geom::OrientedBox::FACES {
            let (p0, p1, p2) = (c[f[0]].coords, c[f[1]].coords, c[f[2]].coords);
            let n = (p1 - p0).cross(&(p2 - p1));
            let face_centre =
                (c[f[0]].coords + c[f[1]].coords + c[f[2]].coords + c[f[3]].coords) / 4.0;
            assert!(
                n.dot(&(face_centre - centre)) > 0.0,
                "face {f:?} points inwards"
            );
        }
    }
}
