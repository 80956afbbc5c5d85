//! Semantic segmentation of the agent's RGB-D frames (the paper's III-A, ACNet there): the
//! network ([`net`]), the labelled frames it learns from and is measured on ([`frames`]),
//! and [`NetLabeler`], the seam through which its labels reach the mapper and the stop
//! checker in place of the ground truth.
//!
//! Classes are the 40 mpcat40 categories as map channels `0..40`; a pixel with no depth (or,
//! in the ground truth, a surface without category) has [`IGNORE_LABEL`]: no loss, no score,
//! and the mapper skips it either way.

pub mod frames;
mod head;
pub mod net;
pub mod score;
#[cfg(test)]
mod tests;

pub use frames::{FrameSource, LabeledFrame, labels_of};
pub use net::{RgbdImage, SegConfig, SegInput, SegNet, encode};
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
    /// A weights file cannot be read, is not the fingerprinted one, or does not load.
    #[error("segmentation weights {path}: {detail}")]
    Weights {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        detail: String,
    },
}

/// A segmentation network's weights file and the FNV-1a 64 fingerprint of its bytes: what a
/// dataset or an evaluation records of the network that labelled it, checked on load.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SegWeights {
    /// Weights file (`completion-server train-segmentation`'s `weights.safetensors`).
    pub path: std::path::PathBuf,
    /// Fingerprint of its bytes (16 hex digits).
    pub fingerprint: String,
}

impl SegWeights {
    /// The network at `path`, fingerprinted now.
    pub fn of(path: &std::path::Path) -> Result<SegWeights, SegError> {
        let bytes = std::fs::read(path).map_err(|e| SegError::Weights {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        let mut h = crate::dataset::Fnv1a64::new();
        h.update(&bytes);
        Ok(SegWeights {
            path: path.to_path_buf(),
            fingerprint: format!("{:016x}", h.finish()),
        })
    }

    /// Load the network for `camera`'s frames, checking the file is the fingerprinted one.
    pub fn load(&self, camera: &Camera) -> Result<NetLabeler, SegError> {
        let now = SegWeights::of(&self.path)?;
        let bad = |detail: String| SegError::Weights {
            path: self.path.clone(),
            detail,
        };
        if now.fingerprint != self.fingerprint {
            return Err(bad(format!(
                "fingerprint {} but {} was recorded",
                now.fingerprint, self.fingerprint
            )));
        }
        let cfg = SegConfig::new(camera.width, camera.height, Default::default());
        let (net, _) = SegNet::load(&cfg, &self.path).map_err(|e| {
            bad(format!(
                "{e} (the camera renders {}×{} frames)",
                camera.width, camera.height
            ))
        })?;
        NetLabeler::new(net, *camera)
    }
}

/// Where per-pixel semantics come from (a run file's `run.segmentation`, `actor eval
/// --segmentation`, `actor datagen --segmentation`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Segmentation {
    /// Ground truth: the house's instance → category table (the paper's G+).
    #[default]
    Gt,
    /// Estimated: the segmentation network on each RGB-D frame.
    Estimated,
}

impl Segmentation {
    /// The name in run files and on command lines.
    pub fn name(self) -> &'static str {
        match self {
            Segmentation::Gt => "gt",
            Segmentation::Estimated => "estimated",
        }
    }

    /// Whether `weights` goes with this kind: `estimated` needs a network, `gt` takes none.
    pub fn check_weights(self, weights: Option<&std::path::Path>) -> Result<(), WeightsMismatch> {
        match (self, weights) {
            (Segmentation::Estimated, None) => Err(WeightsMismatch::Missing),
            (Segmentation::Gt, Some(w)) => Err(WeightsMismatch::Unused(w.to_path_buf())),
            _ => Ok(()),
        }
    }
}

/// A segmentation kind and a weights file that do not go together
/// ([`Segmentation::check_weights`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WeightsMismatch {
    /// `estimated` without the network's weights.
    Missing,
    /// `gt` with a weights file, which only `estimated` uses.
    Unused(std::path::PathBuf),
}

impl std::fmt::Display for Segmentation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Segmentation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "gt" => Ok(Segmentation::Gt),
            "estimated" => Ok(Segmentation::Estimated),
            other => Err(format!(
                "segmentation '{other}' is not known (expected 'gt', ground-truth labels, or 'estimated', the segmentation network)"
            )),
        }
    }
}

/// The segmentation network as a [`crate::stop::PixelLabeler`]: each frame (with colour) is
/// labelled by the network; pixels without depth get no label.
#[derive(Debug, Clone)]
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
    pub fn channels<F: RgbdImage>(&self, frame: &F) -> Result<Vec<u8>, SegError> {
        let mut out = self.net.predict(&self.camera, &[frame])?;
        Ok(out.pop().unwrap_or_default())
    }

    /// Labels of one frame as categories (`None` where there is no depth), into `out`.
    pub fn categories<F: RgbdImage>(
        &self,
        frame: &F,
        out: &mut Vec<Option<Category>>,
    ) -> Result<(), SegError> {
        let ch = self.channels(frame)?;
        out.clear();
        out.extend(ch.iter().map(|&c| Category::from_channel(usize::from(c))));
        Ok(())
    }

    /// The camera whose frames it labels.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }
}

impl crate::stop::PixelLabeler for NetLabeler {
    fn needs_rgb(&self) -> bool {
        true
    }

    /// Labels of `frame`; a frame the network cannot take (no colour, another size) is
    /// labelled nowhere and the error is logged (the trait has no error path).
    fn label(&mut self, frame: &Frame, out: &mut Vec<Option<Category>>) {
        if let Err(e) = self.categories(frame, out) {
            tracing::error!("segmentation failed, frame left unlabelled: {e}");
            out.clear();
            out.resize(frame.depth.len(), None);
        }
    }
}
