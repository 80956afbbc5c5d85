//! Semantic segmentation of the agent's RGB-D frames (the paper's III-A, ACNet there): the
//! network ([`net`]), the labelled frames it learns from and is measured on ([`frames`]),
//! and [`NetLabeler`], the seam through which its labels reach the mapper and the stop
//! checker in place of the ground truth.
//!
//! Classes are the 40 mpcat40 categories as map channels `0..40`; a pixel with no depth (or,
//! in the ground truth, a surface without category) has [`IGNORE_LABEL`]: no loss, no score,
//! and the mapper skips it either way.

pub mod frames;
pub mod net;
pub mod score;
#[cfg(test)]
mod tests;

pub use frames::{FrameSource, LabeledFrame, labels_of};
pub use net::{SegConfig, SegInput, SegNet, encode};
pub use score::Confusion;

use crate::labels::{Category, NUM_CATEGORIES};
use crate::render::{Camera, Frame};

/// Classes the network scores: the mpcat40 categories.
pub const SEG_CLASSES: usize = NUM_CATEGORIES;

/// Label of a pixel that has none (no depth, or no category in the ground truth).
pub const IGNORE_LABEL: u8 = u8::MAX;

/// Errors of the segmentation module.
#[derive(Debug, thiserror::Error)]
pub enum SegError {
    /// Every house drawn for a frame lacked a navigable cell.
    #[error("frame {index}: {tries} houses in a row without a navigable cell")]
    NoNavigableHouse {
        /// Frame index.
        index: u64,
        /// Houses tried.
        tries: usize,
    },
    /// A tensor operation failed.
    #[error("segmentation network: {0}")]
    Candle(#[from] candle_core::Error),
}

/// The segmentation network as a [`crate::stop::PixelLabeler`]: each frame (with colour) is
/// labelled by the network; pixels without depth get no label.
#[derive(Debug)]
pub struct NetLabeler {
    net: SegNet,
    camera: Camera,
}

impl NetLabeler {
    /// A labeler for frames of `camera` (its size must be the network's).
    pub fn new(net: SegNet, camera: Camera) -> Result<NetLabeler, SegError> {
        let cfg = net.config();
        if (cfg.width, cfg.height) != (camera.width, camera.height) {
            return Err(SegError::Candle(candle_core::Error::Msg(format!(
                "the segmentation network takes {}×{} frames, the camera renders {}×{}",
                cfg.width, cfg.height, camera.width, camera.height
            ))));
        }
        Ok(NetLabeler { net, camera })
    }

    /// Labels of one frame as map channels ([`IGNORE_LABEL`] where there is no depth).
    pub fn channels(&self, frame: &Frame) -> Result<Vec<u8>, SegError> {
        let mut out = self.net.predict(&self.camera, &[frame])?;
        Ok(out.pop().unwrap_or_default())
    }
}

impl crate::stop::PixelLabeler for NetLabeler {
    fn needs_rgb(&self) -> bool {
        true
    }

    /// Labels of `frame`; a frame the network cannot take (no colour, another size) is
    /// labelled nowhere and the error is logged (the trait has no error path).
    fn label(&mut self, frame: &Frame, out: &mut Vec<Option<Category>>) {
        out.clear();
        match self.channels(frame) {
            Ok(ch) => out.extend(ch.iter().map(|&c| Category::from_channel(usize::from(c)))),
            Err(e) => {
                tracing::error!("segmentation failed, frame left unlabelled: {e}");
                out.resize(frame.depth.len(), None);
            }
        }
    }
}
