//! Labelled first-person frames for training and evaluating the segmentation network:
//! RGB, depth and the ground-truth category of every pixel, rendered from the houses of one
//! split at random agent poses.
//!
//! Frames are not stored: rendering one costs ~0.2 ms and generating its house ~4 ms, against
//! hundreds of ms for a training step on it, so a frame is made when it is needed. Frame `i`
//! of a [`FrameSource`] is a pure function of `(seed, i)` (its random stream is seeded from
//! both), so a training run draws the same frames whether it is resumed or not, and a held-out
//! set is "frames `0..n` of the test split with seed s" on every machine.
//!
//! A pose is a navigable cell of the house drawn uniformly (any room, corridors included: an
//! exploring agent goes everywhere) with a uniform heading, and the camera is the agent's
//! ([`Camera::habitat`]: 1.25 m high, pitched −30°, HFOV 90°).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{IGNORE_LABEL, SegError};
use crate::geom::Pose;
use crate::labels::Category;
use crate::nav::{AGENT_RADIUS, NavGrid};
use crate::render::{Camera, Frame, Rasterizer};
use crate::scene::{HouseId, HouseSize};
use crate::task::Split;

/// Houses drawn before giving up on finding one with a navigable cell.
const HOUSE_TRIES: usize = 16;

/// One labelled frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LabeledFrame {
    /// The rendered frame: depth (m, 0 = no hit), instance ids and sRGB colour.
    pub frame: Frame,
    /// Category of each pixel as a map channel (`0..40`), [`IGNORE_LABEL`] where nothing was
    /// hit or the surface has no category.
    pub labels: Vec<u8>,
    /// Seed of the house it was rendered in.
    pub house_seed: u64,
    /// The agent pose.
    pub pose: Pose,
}

/// Where frames come from: a split's houses, a seed, a camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameSource {
    /// Split whose houses are rendered.
    pub split: Split,
    /// Size preset of the houses.
    pub house_size: HouseSize,
    /// Seed of every random choice.
    pub seed: u64,
    /// The agent's camera.
    pub camera: Camera,
}

impl FrameSource {
    /// Frames of `split`'s houses of `house_size` with the agent camera at `width × height`.
    pub fn new(
        split: Split,
        house_size: HouseSize,
        seed: u64,
        width: usize,
        height: usize,
    ) -> FrameSource {
        FrameSource {
            split,
            house_size,
            seed,
            camera: Camera::habitat(width, height),
        }
    }

    fn rng(&self, index: u64) -> ChaCha8Rng {
        let mix = self.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15)
            ^ index.wrapping_add(1).wrapping_mul(0xd1b5_4a32_d192_ed03)
            ^ 0x5e9_0000_0000;
        ChaCha8Rng::seed_from_u64(mix)
    }

    /// Frame `index`: a house of the split, a uniform navigable pose and heading, rendered
    /// with colour and labelled from the house's instance table.
    pub fn frame(&self, index: u64) -> Result<LabeledFrame, SegError> {
        let mut rng = self.rng(index);
        let seeds = self.split.seeds_for(self.house_size);
        for _ in 0..HOUSE_TRIES {
            let house_seed = rng.random_range(seeds.clone());
            let house = HouseId::new(self.house_size, house_seed).generate();
            let grid = NavGrid::build(&house, AGENT_RADIUS);
            let cells = grid.navigable_cells();
            if cells.is_empty() {
                continue;
            }
            let p = grid.center_of(cells[rng.random_range(0..cells.len())]);
            let pi = std::f32::consts::PI;
            let pose = Pose {
                position: [p.x, 0.0, p.y],
                heading: rng.random_range(-pi..pi),
            };
            let mut frame = Frame::new(&self.camera);
            Rasterizer::new(&house).render(&self.camera, &pose, &mut frame, true);
            let labels = labels_of(&frame, &house.instance_categories());
            return Ok(LabeledFrame {
                frame,
                labels,
                house_seed,
                pose,
            });
        }
        Err(SegError::NoNavigableHouse {
            index,
            tries: HOUSE_TRIES,
        })
    }

    /// Frames `first..first + count`, made in parallel on the compute pool (the result does
    /// not depend on the thread count).
    pub fn frames(&self, first: u64, count: usize) -> Result<Vec<LabeledFrame>, SegError> {
        use rayon::prelude::*;
        crate::threads::on_compute_pool(|| {
            (first..first + count as u64)
                .into_par_iter()
                .map(|i| self.frame(i))
                .collect()
        })
    }
}

/// Per-pixel map channel of a frame from an instance → category table ([`IGNORE_LABEL`] for
/// no hit, an unknown instance or a surface without category).
pub fn labels_of(frame: &Frame, table: &[Option<Category>]) -> Vec<u8> {
    frame
        .instance
        .iter()
        .zip(&frame.depth)
        .map(
            |(&id, &d)| match table.get(id as usize).copied().flatten() {
                Some(c) if d > 0.0 => c as u8,
                _ => IGNORE_LABEL,
            },
        )
        .collect()
}
