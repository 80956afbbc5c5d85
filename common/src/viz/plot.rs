//! Line plots for training curves (steps/s, success rate, loss over time): axes with tick
//! labels in the bitmap [`font`](super::font), one polyline per series, a legend.

use super::font::{draw_text, put, text_height, text_width};
use image::{Rgb, RgbImage};

/// Colours given to series in order (then repeated).
pub const SERIES_COLORS: [[u8; 3]; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [23, 190, 207],
];

/// One named series of `(x, y)` points, drawn in order as a polyline. Non-finite points are
/// skipped (they break the line).
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// Points in drawing order.
    pub points: Vec<(f64, f64)>,
}

/// A line plot: title, axis labels and series.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinePlot {
    /// Title above the plot.
    pub title: String,
    /// Label under the x axis.
    pub x_label: String,
    /// Label above the y axis.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
}

const BG: [u8; 3] = [255, 255, 255];
const INK: [u8; 3] = [30, 30, 30];
const GRID: [u8; 3] = [225, 225, 225];

/// `lo..hi` widened to a non-empty range, with about `n` "nice" ticks (1, 2, 5 × 10^k).
fn nice_ticks(lo: f64, hi: f64, n: usize) -> (f64, f64, Vec<f64>) {
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        let pad = if lo.abs() > 0.0 { lo.abs() * 0.1 } else { 1.0 };
        (lo - pad, hi + pad)
    };
    let raw = (hi - lo) / n.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let start = (lo / step).floor() * step;
    let end = (hi / step).ceil() * step;
    let count = ((end - start) / step).round() as usize;
    let ticks = (0..=count).map(|k| start + k as f64 * step).collect();
    (start, end, ticks)
}

/// A tick label: plain for moderate magnitudes, else scientific (`1.5E-4`).
fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-2..1e5).contains(&a) {
        format!("{v:.1E}")
    } else if a >= 100.0 || (v.fract() == 0.0) {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), color: [u8; 3], width: i64) {
    let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    let steps = (len * 2.0).ceil().max(1.0) as i64;
    let r = (width - 1) / 2;
    for k in 0..=steps {
        let t = k as f64 / steps as f64;
        let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        for dy in -r..=r {
            for dx in -r..=r {
                put(img, x.round() as i64 + dx, y.round() as i64 + dy, color);
            }
        }
    }
}

impl LinePlot {
    /// A plot with a title and axis labels and no series yet.
    pub fn new(title: &str, x_label: &str, y_label: &str) -> LinePlot {
        LinePlot {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
        }
    }

    /// Add a series.
    pub fn with_series(mut self, name: &str, points: Vec<(f64, f64)>) -> LinePlot {
        self.series.push(Series {
            name: name.into(),
            points,
        });
        self
    }

    /// Bounds `(x_min, x_max, y_min, y_max)` of the finite points, `None` if there are none.
    pub fn bounds(&self) -> Option<(f64, f64, f64, f64)> {
        let mut b: Option<(f64, f64, f64, f64)> = None;
        for &(x, y) in self.series.iter().flat_map(|s| s.points.iter()) {
            if !(x.is_finite() && y.is_finite()) {
                continue;
            }
            b = Some(match b {
                None => (x, x, y, y),
                Some((x0, x1, y0, y1)) => (x0.min(x), x1.max(x), y0.min(y), y1.max(y)),
            });
        }
        b
    }

    /// Draw the plot into a `width × height` image (at least 160 × 120). A plot without
    /// finite points shows its axes and "NO DATA".
    pub fn render(&self, width: u32, height: u32) -> RgbImage {
        let (w, h) = (width.max(160), height.max(120));
        let mut img = RgbImage::from_pixel(w, h, Rgb(BG));
        let s = 1;
        let th = text_height(s) as i64;
        let (left, right, top, bottom) = (64i64, 12i64, 2 * th + 14, 2 * th + 16);
        let (pw, ph) = (w as i64 - left - right, h as i64 - top - bottom);
        draw_text(
            &mut img,
            (w as i64 - text_width(&self.title, 2) as i64) / 2,
            4,
            &self.title,
            INK,
            2,
        );
        draw_text(&mut img, 4, top - th - 4, &self.y_label, INK, s);
        draw_text(
            &mut img,
            left + (pw - text_width(&self.x_label, s) as i64) / 2,
            h as i64 - th - 3,
            &self.x_label,
            INK,
            s,
        );
        let Some((x0, x1, y0, y1)) = self.bounds() else {
            let msg = "NO DATA";
            draw_text(
                &mut img,
                left + (pw - text_width(msg, 2) as i64) / 2,
                top + ph / 2,
                msg,
                INK,
                2,
            );
            self.frame(&mut img, left, top, pw, ph);
            return img;
        };
        let (xa, xb, xt) = nice_ticks(x0, x1, 6);
        let (ya, yb, yt) = nice_ticks(y0, y1, 5);
        let px = |x: f64| left as f64 + (x - xa) / (xb - xa) * pw as f64;
        let py = |y: f64| (top + ph) as f64 - (y - ya) / (yb - ya) * ph as f64;
        for &t in &yt {
            let y = py(t).round() as i64;
            line(
                &mut img,
                (left as f64, y as f64),
                ((left + pw) as f64, y as f64),
                GRID,
                1,
            );
            let label = tick_label(t);
            draw_text(
                &mut img,
                left - 4 - text_width(&label, s) as i64,
                y - th / 2,
                &label,
                INK,
                s,
            );
        }
        for &t in &xt {
            let x = px(t).round() as i64;
            line(
                &mut img,
                (x as f64, top as f64),
                (x as f64, (top + ph) as f64),
                GRID,
                1,
            );
            let label = tick_label(t);
            draw_text(
                &mut img,
                x - text_width(&label, s) as i64 / 2,
                top + ph + 4,
                &label,
                INK,
                s,
            );
        }
        self.frame(&mut img, left, top, pw, ph);
        for (k, series) in self.series.iter().enumerate() {
            let color = SERIES_COLORS[k % SERIES_COLORS.len()];
            let mut prev: Option<(f64, f64)> = None;
            for &(x, y) in &series.points {
                if !(x.is_finite() && y.is_finite()) {
                    prev = None;
                    continue;
                }
                let p = (px(x), py(y));
                match prev {
                    Some(q) => line(&mut img, q, p, color, 2),
                    None => line(&mut img, p, p, color, 3),
                }
                prev = Some(p);
            }
            // Legend, top right inside the plot area.
            let lx = left + pw - 8 - text_width(&series.name, s) as i64 - 16;
            let ly = top + 6 + k as i64 * (th + 4);
            line(
                &mut img,
                (lx as f64, (ly + th / 2) as f64),
                ((lx + 12) as f64, (ly + th / 2) as f64),
                color,
                3,
            );
            draw_text(&mut img, lx + 16, ly, &series.name, INK, s);
        }
        img
    }

    fn frame(&self, img: &mut RgbImage, left: i64, top: i64, pw: i64, ph: i64) {
        let (l, t, r, b) = (
            left as f64,
            top as f64,
            (left + pw) as f64,
            (top + ph) as f64,
        );
        line(img, (l, b), (r, b), INK, 1);
        line(img, (l, t), (l, b), INK, 1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(img: &RgbImage, color: [u8; 3]) -> usize {
        img.pixels().filter(|p| p.0 == color).count()
    }

    #[test]
    fn ticks_cover_the_range_with_nice_steps() {
        let (a, b, t) = nice_ticks(0.13, 9.7, 5);
        assert!(a <= 0.13 && b >= 9.7);
        assert_eq!(t.first().copied(), Some(a));
        assert!((t[1] - t[0] - 2.0).abs() < 1e-9, "{t:?}");
        let (a, b, t) = nice_ticks(3.0, 3.0, 5);
        assert!(a < 3.0 && b > 3.0 && t.len() >= 2);
    }

    #[test]
    fn series_are_drawn_in_their_colours_and_non_finite_points_are_skipped() {
        let plot = LinePlot::new("loss", "updates", "loss")
            .with_series("a", vec![(0.0, 1.0), (10.0, 0.5), (20.0, 0.25)])
            .with_series("b", vec![(0.0, 0.0), (5.0, f64::NAN), (20.0, 1.0)]);
        assert_eq!(plot.bounds(), Some((0.0, 20.0, 0.0, 1.0)));
        let img = plot.render(320, 200);
        assert_eq!(img.dimensions(), (320, 200));
        assert!(count(&img, SERIES_COLORS[0]) > 100);
        assert!(count(&img, SERIES_COLORS[1]) > 10);
    }

    #[test]
    fn an_empty_plot_still_renders_its_axes() {
        let img = LinePlot::new("empty", "x", "y").render(10, 10);
        assert_eq!(img.dimensions(), (160, 120));
        assert!(count(&img, INK) > 50);
        assert_eq!(count(&img, SERIES_COLORS[0]), 0);
    }

    #[test]
    fn tick_labels_stay_short() {
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(tick_label(20000.0), "20000");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(0.0001), "1.0E-4");
    }
}
