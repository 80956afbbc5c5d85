//! Line charts as PNG images (learning curves, throughput over time): axes with tick
//! labels, one colour per series, a legend. No plotting dependency: drawn on an `RgbImage`
//! with the bitmap font of [`super::font`].

use image::{Rgb, RgbImage};

use super::font::{draw_text, text_width};

/// One line of a chart.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// Points `(x, y)`, drawn in order; non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
    /// Line colour.
    pub color: [u8; 3],
}

/// Colours for series 0, 1, 2, … (cycled).
pub const PALETTE: [[u8; 3]; 6] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
];

/// Format an axis value compactly.
fn fmt_tick(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.1e}")
    } else if a >= 100.0 || v.fract() == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
    }
}

/// A `width × height` chart of `series` titled `title`, x axis labelled `x_label`.
pub fn line_chart(
    series: &[Series],
    title: &str,
    x_label: &str,
    width: u32,
    height: u32,
) -> RgbImage {
    let (w, h) = (width.max(160), height.max(120));
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let (left, right, top, bottom) = (70i64, 12i64, 28i64, 40i64);
    let (pw, ph) = (
        (w as i64 - left - right).max(10),
        (h as i64 - top - bottom).max(10),
    );
    let pts = series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 < 1e-12 {
        x1 = x0 + 1.0;
    }
    if y1 - y0 < 1e-12 {
        y1 = y0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    let (y0, y1) = (y0 - pad, y1 + pad);
    let to_px = |x: f64, y: f64| -> (f64, f64) {
        (
            left as f64 + (x - x0) / (x1 - x0) * pw as f64,
            top as f64 + (1.0 - (y - y0) / (y1 - y0)) * ph as f64,
        )
    };
    let grey = Rgb([200, 200, 200]);
    let black = [0, 0, 0];
    for i in 0..=4 {
        let fy = y0 + (y1 - y0) * f64::from(i) / 4.0;
        let (_, py) = to_px(x0, fy);
        for px in left..left + pw {
            put(&mut img, px, py as i64, grey);
        }
        let t = fmt_tick(fy);
        draw_text(
            &mut img,
            left - 6 - i64::from(text_width(&t, 1)),
            py as i64 - 3,
            &t,
            black,
            1,
        );
        let fx = x0 + (x1 - x0) * f64::from(i) / 4.0;
        let (px, _) = to_px(fx, y0);
        for py in top..top + ph {
            put(&mut img, px as i64, py, grey);
        }
        let t = fmt_tick(fx);
        draw_text(
            &mut img,
            px as i64 - i64::from(text_width(&t, 1)) / 2,
            top + ph + 6,
            &t,
            black,
            1,
        );
    }
    for px in left..=left + pw {
        put(&mut img, px, top + ph, Rgb(black));
    }
    for py in top..=top + ph {
        put(&mut img, left, py, Rgb(black));
    }
    draw_text(&mut img, left, 8, title, black, 1);
    draw_text(
        &mut img,
        left + pw / 2 - i64::from(text_width(x_label, 1)) / 2,
        top + ph + 20,
        x_label,
        black,
        1,
    );
    let mut legend_x = left + pw;
    for s in series.iter().rev() {
        legend_x -= i64::from(text_width(&s.name, 1)) + 20;
        for dx in 0..10 {
            for dy in 0..3 {
                put(&mut img, legend_x + dx, 12 + dy, Rgb(s.color));
            }
        }
        draw_text(&mut img, legend_x + 13, 8, &s.name, black, 1);
    }
    for s in series {
        let mut prev: Option<(f64, f64)> = None;
        for &(x, y) in &s.points {
            if !(x.is_finite() && y.is_finite()) {
                prev = None;
                continue;
            }
            let p = to_px(x, y);
            if let Some(q) = prev {
                line(&mut img, q, p, Rgb(s.color));
            } else {
                put(&mut img, p.0 as i64, p.1 as i64, Rgb(s.color));
            }
            prev = Some(p);
        }
    }
    img
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        put(img, x.round() as i64, y.round() as i64, c);
        put(img, x.round() as i64, y.round() as i64 + 1, c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rising_series_is_drawn_from_bottom_left_to_top_right() {
        let s = Series {
            name: "loss".into(),
            points: (0..=10).map(|i| (f64::from(i), f64::from(i))).collect(),
            color: [255, 0, 0],
        };
        let img = line_chart(&[s], "t", "step", 400, 300);
        let red: Vec<(u32, u32)> = img
            .enumerate_pixels()
            .filter(|(_, _, p)| p.0 == [255, 0, 0])
            .map(|(x, y, _)| (x, y))
            .filter(|&(_, y)| y > 25) // not the legend
            .collect();
        assert!(red.len() > 100);
        let lowest_x = red.iter().max_by_key(|p| p.1).unwrap().0;
        let highest_x = red.iter().min_by_key(|p| p.1).unwrap().0;
        assert!(lowest_x < 100 && highest_x > 300, "{lowest_x} {highest_x}");
        // Empty and degenerate inputs do not panic.
        let _ = line_chart(&[], "empty", "x", 10, 10);
        let flat = Series {
            name: "f".into(),
            points: vec![(1.0, 2.0), (1.0, f64::NAN)],
            color: [0, 0, 255],
        };
        let _ = line_chart(&[flat], "flat", "x", 200, 150);
    }
}
