//! The map itself: a label per cell, the height of its highest point, one-hot encoding and a
//! picture.

use crate::labels::{Category, NUM_CHANNELS, UNKNOWN_CHANNEL, UNKNOWN_COLOR};
use image::{Rgb, RgbImage};

/// An agent-centric top-down map: per cell (row-major from the top-left, row 0 ahead of the
/// agent) the map channel of the highest point and its height above the standing floor.
#[derive(Debug, Clone, PartialEq)]
pub struct TopDownMap {
    /// Cells per side.
    pub cells: usize,
    /// Map channel per cell: a [`Category`] discriminant 0..40, or
    /// [`UNKNOWN_CHANNEL`] (40) where nothing was observed.
    pub labels: Vec<u8>,
    /// Height in metres above the standing floor of the point that gave the label;
    /// `f32::NEG_INFINITY` in unknown cells.
    pub heights: Vec<f32>,
}

impl TopDownMap {
    /// A map of `cells × cells` unknown cells.
    pub fn unknown(cells: usize) -> TopDownMap {
        TopDownMap {
            cells,
            labels: vec![UNKNOWN_CHANNEL as u8; cells * cells],
            heights: vec![f32::NEG_INFINITY; cells * cells],
        }
    }

    /// Resize to `cells × cells` and mark every cell unknown (allocates only when growing).
    pub fn reset(&mut self, cells: usize) {
        self.cells = cells;
        self.labels.clear();
        self.labels.resize(cells * cells, UNKNOWN_CHANNEL as u8);
        self.heights.clear();
        self.heights.resize(cells * cells, f32::NEG_INFINITY);
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether the map has no cells.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// Category of a cell, `None` where unknown (or out of range).
    pub fn label(&self, row: usize, col: usize) -> Option<Category> {
        if row >= self.cells || col >= self.cells {
            return None;
        }
        Category::from_channel(self.labels[row * self.cells + col] as usize)
    }

    /// Height above the floor of a cell's highest point, `None` where unknown.
    pub fn height(&self, row: usize, col: usize) -> Option<f32> {
        self.label(row, col)?;
        Some(self.heights[row * self.cells + col])
    }

    /// Whether a cell holds an observation.
    pub fn is_observed(&self, row: usize, col: usize) -> bool {
        self.label(row, col).is_some()
    }

    /// Number of cells that are not unknown.
    pub fn observed_cells(&self) -> usize {
        self.labels
            .iter()
            .filter(|&&l| l as usize != UNKNOWN_CHANNEL)
            .count()
    }

    /// Cells `(row, col)` labelled with a category.
    pub fn cells_of(&self, category: Category) -> Vec<(usize, usize)> {
        let c = category.channel() as u8;
        self.labels
            .iter()
            .enumerate()
            .filter(|(_, l)| **l == c)
            .map(|(i, _)| (i / self.cells, i % self.cells))
            .collect()
    }

    /// One-hot encoding, [`NUM_CHANNELS`] (41) × cells × cells, channel-major (channel `c`
    /// occupies `out[c·n² .. (c+1)·n²]`, rows then columns inside), the unknown channel last.
    pub fn to_one_hot(&self) -> Vec<f32> {
        let mut out = vec![0.0; NUM_CHANNELS * self.len()];
        self.write_one_hot(&mut out);
        out
    }

    /// [`to_one_hot`](Self::to_one_hot) into a caller's buffer of at least
    /// `41 · cells²` values (the first `41 · cells²` are overwritten).
    ///
    /// # Panics
    /// If `out` is shorter than `41 · cells²`.
    pub fn write_one_hot(&self, out: &mut [f32]) {
        let n = self.len();
        let out = &mut out[..NUM_CHANNELS * n];
        out.fill(0.0);
        for (i, &l) in self.labels.iter().enumerate() {
            let c = (l as usize).min(UNKNOWN_CHANNEL);
            out[c * n + i] = 1.0;
        }
    }

    /// Fraction of cells observed in both maps that carry the same label (1 when none is).
    pub fn agreement(&self, other: &TopDownMap) -> (f64, usize) {
        let unknown = UNKNOWN_CHANNEL as u8;
        let (mut same, mut both) = (0usize, 0usize);
        for (&a, &b) in self.labels.iter().zip(&other.labels) {
            if a != unknown && b != unknown {
                both += 1;
                same += (a == b) as usize;
            }
        }
        let frac = if both == 0 {
            1.0
        } else {
            same as f64 / both as f64
        };
        (frac, both)
    }

    /// The map as a picture in the mpcat40 palette (unknown cells white), `px` pixels per
    /// cell, with the agent drawn as a black arrow at the centre pointing up.
    pub fn to_image(&self, px: u32) -> RgbImage {
        let px = px.max(1);
        let side = self.cells as u32 * px;
        let mut img = RgbImage::from_pixel(side, side, Rgb(UNKNOWN_COLOR));
        for (i, &l) in self.labels.iter().enumerate() {
            let color = Category::from_channel(l as usize).map_or(UNKNOWN_COLOR, Category::color);
            let (r, c) = ((i / self.cells) as u32, (i % self.cells) as u32);
            for y in r * px..(r + 1) * px {
                for x in c * px..(c + 1) * px {
                    img.put_pixel(x, y, Rgb(color));
                }
            }
        }
        // Agent: a small upward triangle at the centre.
        let size = (side / 24).max(3) as i64;
        let (cx, cy) = (side as i64 / 2, side as i64 / 2);
        for dy in -size..=size {
            let half_w = (dy + size) / 2;
            for dx in -half_w..=half_w {
                let (x, y) = (cx + dx, cy + dy);
                if x >= 0 && y >= 0 && (x as u32) < side && (y as u32) < side {
                    img.put_pixel(x as u32, y as u32, Rgb([0, 0, 0]));
                }
            }
        }
        img
    }
}
