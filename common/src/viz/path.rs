//! A walked path on a house top-down ([`TopDown`]), as the paper's Fig. 5: the path in red,
//! the start blue, the end yellow.

use super::TopDown;
use super::font::put;
use nalgebra::Vector2;

/// Path colour.
pub const PATH_COLOR: [u8; 3] = [230, 0, 0];
/// Start marker colour.
pub const START_COLOR: [u8; 3] = [0, 80, 255];
/// End marker colour.
pub const END_COLOR: [u8; 3] = [255, 220, 0];

impl TopDown {
    /// Draw a line between two world floor points, `width` pixels wide.
    pub fn draw_segment(&mut self, a: Vector2<f32>, b: Vector2<f32>, color: [u8; 3], width: u32) {
        let [ax, ay] = self.world_to_px(a.x, a.y);
        let [bx, by] = self.world_to_px(b.x, b.y);
        let len = ((bx - ax).powi(2) + (by - ay).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as i64;
        let r = (width as i64 - 1) / 2;
        for k in 0..=steps {
            let t = k as f32 / steps as f32;
            let (x, y) = (ax + t * (bx - ax), ay + t * (by - ay));
            for dy in -r..=r {
                for dx in -r..=r {
                    put(&mut self.image, x as i64 + dx, y as i64 + dy, color);
                }
            }
        }
    }

    /// Draw a filled disc of `radius_px` pixels at a world floor point.
    pub fn draw_disc(&mut self, p: Vector2<f32>, radius_px: f32, color: [u8; 3]) {
        let [px, py] = self.world_to_px(p.x, p.y);
        let ri = radius_px.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if ((dx * dx + dy * dy) as f32) <= radius_px * radius_px {
                    put(&mut self.image, px as i64 + dx, py as i64 + dy, color);
                }
            }
        }
    }

    /// Draw a walked path (world floor points in order): red segments, a blue disc at the
    /// start and a yellow one at the end. Nothing for an empty path.
    pub fn draw_path(&mut self, points: &[Vector2<f32>]) {
        let width = ((0.05 * self.px_per_m).round() as u32).max(2);
        for w in points.windows(2) {
            self.draw_segment(w[0], w[1], PATH_COLOR, width);
        }
        let r = (0.15 * self.px_per_m).max(3.0);
        if let (Some(&first), Some(&last)) = (points.first(), points.last()) {
            self.draw_disc(first, r, START_COLOR);
            self.draw_disc(last, r, END_COLOR);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::test_scene;
    use crate::viz::topdown;

    #[test]
    fn path_is_red_between_a_blue_start_and_a_yellow_end() {
        let mut td = topdown(&test_scene::room(), 20.0);
        let (a, m, b) = (
            Vector2::new(1.0, 1.0),
            Vector2::new(3.0, 1.0),
            Vector2::new(3.0, 2.5),
        );
        td.draw_path(&[a, m, b]);
        let at = |p: Vector2<f32>| {
            let [x, y] = td.world_to_px(p.x, p.y);
            td.image.get_pixel(x as u32, y as u32).0
        };
        assert_eq!(at(a), START_COLOR);
        assert_eq!(at(b), END_COLOR);
        assert_eq!(at(Vector2::new(2.0, 1.0)), PATH_COLOR);
        assert_eq!(at(Vector2::new(3.0, 1.7)), PATH_COLOR);
        // Off the path the house picture is untouched.
        assert_ne!(at(Vector2::new(2.0, 2.0)), PATH_COLOR);
    }
}
