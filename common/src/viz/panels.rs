//! Side-by-side panels with titles: the layout of the episode viewer's frames (first-person
//! view, maps, and later completion, confidence and Q-value heat maps). Every panel is scaled
//! (nearest neighbour) to a common height and gets its title above it.

use super::font::{draw_text, text_height};
use image::{Rgb, RgbImage, imageops};

/// Background of the layout.
pub const PANEL_BACKGROUND: [u8; 3] = [24, 24, 24];
/// Pixels between panels and around the layout.
pub const PANEL_GAP: u32 = 4;
/// Scale of the title font.
pub const TITLE_SCALE: u32 = 1;

/// One titled picture of a layout.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Title drawn above the picture.
    pub title: String,
    /// The picture.
    pub image: RgbImage,
}

impl Panel {
    /// A panel.
    pub fn new(title: impl Into<String>, image: RgbImage) -> Panel {
        Panel {
            title: title.into(),
            image,
        }
    }
}

/// Lay panels out in one row, each scaled to `height` pixels (keeping its aspect ratio), with
/// titles above, and optional caption lines under the row. An empty list gives a small blank
/// picture.
pub fn compose_row(panels: &[Panel], height: u32, caption: &[String]) -> RgbImage {
    let height = height.max(1);
    let title_h = text_height(TITLE_SCALE) + 2;
    let scaled: Vec<RgbImage> = panels
        .iter()
        .map(|p| {
            let (w, h) = (p.image.width().max(1), p.image.height().max(1));
            let new_w = ((w as f32 * height as f32 / h as f32).round() as u32).max(1);
            imageops::resize(&p.image, new_w, height, imageops::FilterType::Nearest)
        })
        .collect();
    let width = scaled.iter().map(|i| i.width() + PANEL_GAP).sum::<u32>() + PANEL_GAP;
    let caption_h = caption.len() as u32 * (text_height(TITLE_SCALE) + 2);
    let total_h = PANEL_GAP + title_h + height + PANEL_GAP + caption_h;
    let mut out = RgbImage::from_pixel(width.max(8), total_h, Rgb(PANEL_BACKGROUND));
    let mut x = PANEL_GAP;
    for (panel, img) in panels.iter().zip(&scaled) {
        draw_text(
            &mut out,
            x as i64,
            PANEL_GAP as i64,
            &panel.title,
            [230, 230, 230],
            TITLE_SCALE,
        );
        imageops::replace(&mut out, img, x as i64, (PANEL_GAP + title_h) as i64);
        x += img.width() + PANEL_GAP;
    }
    let mut y = PANEL_GAP + title_h + height + PANEL_GAP / 2;
    for line in caption {
        draw_text(
            &mut out,
            PANEL_GAP as i64,
            y as i64,
            line,
            [230, 230, 230],
            TITLE_SCALE,
        );
        y += text_height(TITLE_SCALE) + 2;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panels_share_a_height_and_keep_their_pixels() {
        let red = RgbImage::from_pixel(40, 30, Rgb([255, 0, 0]));
        let green = RgbImage::from_pixel(10, 10, Rgb([0, 255, 0]));
        let out = compose_row(
            &[Panel::new("rgb", red), Panel::new("map", green)],
            60,
            &["step 3".to_string()],
        );
        let title_h = text_height(TITLE_SCALE) + 2;
        let y = PANEL_GAP + title_h + 30;
        // First panel: 40×30 scaled to 80×60; second: 60×60 after it.
        assert_eq!(out.get_pixel(PANEL_GAP + 40, y).0, [255, 0, 0]);
        assert_eq!(
            out.get_pixel(PANEL_GAP + 80 + PANEL_GAP + 30, y).0,
            [0, 255, 0]
        );
        assert_eq!(out.width(), PANEL_GAP + 80 + PANEL_GAP + 60 + PANEL_GAP);
        assert!(out.height() > 60 + title_h);
    }
}
