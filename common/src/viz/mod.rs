//! Pictures for people: PNG writing, frames as images (colour, colormapped depth, semantic
//! palette), a top-down view of a house in the mpcat40 palette with room names, and a tiny
//! bitmap [`font`] for labels; [`plot`] draws line plots of training curves.

pub mod font;
pub mod gif;
pub mod panels;
pub mod path;
pub mod plot;

use crate::geom::Pose;
use crate::labels::Category;
use crate::render::Frame;
use crate::scene::House;
use image::{Rgb, RgbImage};
use std::path::{Path, PathBuf};

/// Errors of picture making.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// A PNG could not be written.
    #[error("cannot write PNG {path}: {source}")]
    Write {
        /// File that was being written.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: image::ImageError,
    },
    /// A frame buffer does not have the size its frame claims.
    #[error("frame buffer `{field}` has {found} values, expected {expected}")]
    BufferSize {
        /// Buffer name (`rgb`, `depth`, `instance`).
        field: &'static str,
        /// Length implied by the frame's width and height.
        expected: usize,
        /// Actual length.
        found: usize,
    },
}

/// Colour of pixels where nothing was hit, and of the outside of a house top-down.
pub const NO_HIT_COLOR: [u8; 3] = [0, 0, 0];

/// Write an image as PNG.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<(), VizError> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| VizError::Write {
            path: path.to_path_buf(),
            source,
        })
}

fn check(field: &'static str, found: usize, expected: usize) -> Result<(), VizError> {
    if found == expected {
        Ok(())
    } else {
        Err(VizError::BufferSize {
            field,
            expected,
            found,
        })
    }
}

/// The colour buffer of a frame as an image (error if colour was not rendered).
pub fn frame_rgb(frame: &Frame) -> Result<RgbImage, VizError> {
    check("rgb", frame.rgb.len(), 3 * frame.len())?;
    RgbImage::from_raw(frame.width as u32, frame.height as u32, frame.rgb.clone()).ok_or(
        VizError::BufferSize {
            field: "rgb",
            expected: 3 * frame.len(),
            found: frame.rgb.len(),
        },
    )
}

/// The "turbo" colormap (polynomial approximation by Google): `t` in `[0, 1]`, blue → red.
pub fn turbo(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let r = 0.135_721_4
        + t * (4.615_392_6
            + t * (-42.660_32 + t * (132.131_08 + t * (-152.942_39 + t * 59.286_38))));
    let g = 0.091_402_6
        + t * (2.194_188_4
            + t * (4.842_966_6 + t * (-14.185_033 + t * (4.277_299 + t * 2.829_566))));
    let b = 0.106_673_3
        + t * (12.641_946 + t * (-60.582_05 + t * (110.362_77 + t * (-89.903_11 + t * 27.348_25))));
    [r, g, b].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// Depth as an image through [`turbo`]: 0 m is blue, `max_m` and beyond red, no hit black.
pub fn depth_image(frame: &Frame, max_m: f32) -> Result<RgbImage, VizError> {
    check("depth", frame.depth.len(), frame.len())?;
    let scale = if max_m > 0.0 { 1.0 / max_m } else { 0.0 };
    Ok(RgbImage::from_fn(
        frame.width as u32,
        frame.height as u32,
        |x, y| {
            let d = frame.depth[y as usize * frame.width + x as usize];
            Rgb(if d > 0.0 {
                turbo(d * scale)
            } else {
                NO_HIT_COLOR
            })
        },
    ))
}

/// Instance categories in the mpcat40 palette (through an instance → category table as from
/// [`House::instance_categories`]); no hit or an unknown id is black.
pub fn semantic_image(frame: &Frame, table: &[Option<Category>]) -> Result<RgbImage, VizError> {
    check("instance", frame.instance.len(), frame.len())?;
    Ok(RgbImage::from_fn(
        frame.width as u32,
        frame.height as u32,
        |x, y| {
            let id = frame.instance[y as usize * frame.width + x as usize] as usize;
            Rgb(table
                .get(id)
                .copied()
                .flatten()
                .map_or(NO_HIT_COLOR, |c| c.color()))
        },
    ))
}

/// Per-pixel map channels (`0..40` a category, anything else no label) of a `width × height`
/// image in the mpcat40 palette, unlabelled pixels black.
pub fn channel_image(width: usize, height: usize, channels: &[u8]) -> Result<RgbImage, VizError> {
    check("channels", channels.len(), width * height)?;
    Ok(RgbImage::from_fn(width as u32, height as u32, |x, y| {
        let c = channels[y as usize * width + x as usize];
        Rgb(Category::from_channel(usize::from(c)).map_or(NO_HIT_COLOR, |c| c.color()))
    }))
}

/// A top-down picture of a house with its world ↔ pixel mapping (image `x` = world `x`,
/// image `y` = world `z`, so heading 0 points up).
#[derive(Debug, Clone)]
pub struct TopDown {
    /// The picture.
    pub image: RgbImage,
    /// World `(x, z)` of the image's top-left corner.
    pub origin: [f32; 2],
    /// Pixels per metre.
    pub px_per_m: f32,
}

impl TopDown {
    /// Pixel coordinates (fractional) of a world floor point.
    pub fn world_to_px(&self, x: f32, z: f32) -> [f32; 2] {
        [
            (x - self.origin[0]) * self.px_per_m,
            (z - self.origin[1]) * self.px_per_m,
        ]
    }

    /// Mark an agent pose: a disc with a line along its heading.
    pub fn draw_pose(&mut self, pose: &Pose, color: [u8; 3]) {
        let [px, py] = self.world_to_px(pose.position[0], pose.position[2]);
        let r = (0.15 * self.px_per_m).max(2.0);
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if ((dx * dx + dy * dy) as f32) <= r * r {
                    font::put(&mut self.image, px as i64 + dx, py as i64 + dy, color);
                }
            }
        }
        let f = crate::geom::forward(pose.heading);
        let len = 0.6 * self.px_per_m;
        let steps = (len * 2.0) as i64;
        for k in 0..=steps {
            let t = k as f32 / steps.max(1) as f32 * len;
            font::put(
                &mut self.image,
                (px + f.x * t) as i64,
                (py + f.z * t) as i64,
                color,
            );
        }
    }
}

/// Top-down view of a house: per pixel the category colour of the highest box covering it
/// (ceiling and misc excluded, as in the paper's maps), room names at room centres.
pub fn topdown(house: &House, px_per_m: f32) -> TopDown {
    let margin = 0.3;
    let fp = house.footprint;
    let origin = [fp.min[0] - margin, fp.min[1] - margin];
    let w = ((fp.width() + 2.0 * margin) * px_per_m).ceil().max(1.0) as u32;
    let h = ((fp.depth() + 2.0 * margin) * px_per_m).ceil().max(1.0) as u32;
    let mut top = vec![f32::NEG_INFINITY; (w * h) as usize];
    let mut img = RgbImage::from_pixel(w, h, Rgb(NO_HIT_COLOR));
    for o in house.objects.iter().filter(|o| o.category.is_projected()) {
        let color = Rgb(o.category.color());
        for b in &o.parts {
            let y_top = b.y_range().1;
            let r = b.footprint_rect();
            let px0 = (((r.min[0] - origin[0]) * px_per_m - 0.5).ceil().max(0.0)) as u32;
            let py0 = (((r.min[1] - origin[1]) * px_per_m - 0.5).ceil().max(0.0)) as u32;
            let px1 = (((r.max[0] - origin[0]) * px_per_m - 0.5)
                .floor()
                .min(w as f32 - 1.0)) as i64;
            let py1 = (((r.max[1] - origin[1]) * px_per_m - 0.5)
                .floor()
                .min(h as f32 - 1.0)) as i64;
            let (s, c) = b.yaw.sin_cos();
            for py in py0 as i64..=py1 {
                let z = origin[1] + (py as f32 + 0.5) / px_per_m;
                for px in px0 as i64..=px1 {
                    let x = origin[0] + (px as f32 + 0.5) / px_per_m;
                    let (dx, dz) = (x - b.center[0], z - b.center[2]);
                    let inside = (c * dx - s * dz).abs() <= b.half[0]
                        && (s * dx + c * dz).abs() <= b.half[2];
                    let i = (py as u32 * w + px as u32) as usize;
                    if inside && y_top > top[i] {
                        top[i] = y_top;
                        img.put_pixel(px as u32, py as u32, color);
                    }
                }
            }
        }
    }
    for room in &house.rooms {
        let [cx, cz] = room.rect.center();
        let name = room.kind.name();
        let room_px = room.rect.width() * px_per_m;
        let scale = if font::text_width(name, 2) as f32 <= room_px * 0.9 {
            2
        } else {
            1
        };
        let px = ((cx - origin[0]) * px_per_m) as i64;
        let py = ((cz - origin[1]) * px_per_m) as i64;
        font::draw_label(&mut img, px, py, name, [0, 0, 0], [255, 255, 255], scale);
    }
    TopDown {
        image: img,
        origin,
        px_per_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{Camera, Rasterizer, test_scene};

    #[test]
    fn topdown_shows_walls_furniture_and_floor() {
        let house = test_scene::room();
        let td = topdown(&house, 20.0);
        let at = |x: f32, z: f32| {
            let [px, py] = td.world_to_px(x, z);
            td.image.get_pixel(px as u32, py as u32).0
        };
        // Bed top (0.52 m) is above the floor; the table top is above its legs; the south wall.
        assert_eq!(at(1.1, 3.6), Category::Bed.color());
        assert_eq!(at(4.0, 2.0), Category::Table.color());
        assert_eq!(at(3.0, 5.05), Category::Wall.color());
        assert_eq!(at(2.0, 2.6), Category::Floor.color());
        // Outside the house.
        assert_eq!(td.image.get_pixel(0, 0).0, NO_HIT_COLOR);
    }

    #[test]
    fn frame_images_have_the_frame_size_and_palette() {
        let house = test_scene::room();
        let cam = Camera::habitat(40, 30);
        let mut f = Frame::new(&cam);
        Rasterizer::new(&house).render(&cam, &Pose::new(3.0, 2.5, 0.0), &mut f, false);
        assert!(matches!(
            frame_rgb(&f),
            Err(VizError::BufferSize { field: "rgb", .. })
        ));
        let sem = semantic_image(&f, &house.instance_categories()).unwrap();
        assert_eq!(sem.dimensions(), (40, 30));
        assert_eq!(sem.get_pixel(20, 29).0, Category::Floor.color());
        let d = depth_image(&f, 5.0).unwrap();
        assert_ne!(d.get_pixel(20, 29).0, d.get_pixel(20, 0).0);
        assert_eq!(turbo(0.0), turbo(-1.0));
        assert_ne!(turbo(0.0), turbo(1.0));
    }
}
