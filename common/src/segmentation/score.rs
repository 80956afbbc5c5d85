//! Scores of a segmentation against the ground truth: a confusion matrix over the labelled
//! pixels, per-class IoU, mean IoU over the classes that occur, pixel accuracy.

use super::SEG_CLASSES;

/// Columns of a row: one per predicted class, and a last one for "no prediction".
const COLS: usize = SEG_CLASSES + 1;

/// Confusion counts `[truth][predicted]` over pixels whose truth is labelled, with a column
/// for pixels the segmentation left without a label.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Confusion {
    counts: Vec<u64>,
}

impl Default for Confusion {
    fn default() -> Self {
        Confusion::new()
    }
}

impl Confusion {
    /// No pixels yet.
    pub fn new() -> Confusion {
        Confusion {
            counts: vec![0; SEG_CLASSES * COLS],
        }
    }

    /// Add one frame: `truth` and `pred` per pixel (map channels, [`IGNORE_LABEL`](super::IGNORE_LABEL) = none).
    /// Pixels whose truth is [`IGNORE_LABEL`](super::IGNORE_LABEL) are not scored; a labelled pixel predicted
    /// [`IGNORE_LABEL`](super::IGNORE_LABEL) (or out of range) is a miss of its class. Buffers of different
    /// lengths are an error naming both.
    pub fn add(&mut self, truth: &[u8], pred: &[u8]) -> Result<(), String> {
        if truth.len() != pred.len() {
            return Err(format!(
                "truth has {} pixels, prediction {}",
                truth.len(),
                pred.len()
            ));
        }
        for (&t, &p) in truth.iter().zip(pred) {
            let t = usize::from(t);
            if t < SEG_CLASSES {
                self.counts[t * COLS + usize::from(p).min(SEG_CLASSES)] += 1;
            }
        }
        Ok(())
    }

    fn cell(&self, t: usize, p: usize) -> u64 {
        self.counts[t * COLS + p]
    }

    /// Pixels of true class `c`.
    pub fn truth_pixels(&self, c: usize) -> u64 {
        self.counts[c * COLS..(c + 1) * COLS].iter().sum()
    }

    /// IoU of class `c`: `tp / (tp + fp + fn)`; `None` when the class never occurs in the
    /// truth (such a class is left out of the mean).
    pub fn iou(&self, c: usize) -> Option<f64> {
        let truth = self.truth_pixels(c);
        if truth == 0 {
            return None;
        }
        let tp = self.cell(c, c);
        let predicted: u64 = (0..SEG_CLASSES).map(|t| self.cell(t, c)).sum();
        Some(tp as f64 / (truth + predicted - tp) as f64)
    }

    /// Precision of class `c`: `tp / (tp + fp)`, the share of pixels predicted `c` that are
    /// `c` (`None` when nothing is predicted `c`). False positives of a target are what
    /// makes the stop checker stop falsely.
    pub fn precision(&self, c: usize) -> Option<f64> {
        let predicted: u64 = (0..SEG_CLASSES).map(|t| self.cell(t, c)).sum();
        (predicted > 0).then(|| self.cell(c, c) as f64 / predicted as f64)
    }

    /// Recall of class `c`: `tp / (tp + fn)` (`None` when the class never occurs).
    pub fn recall(&self, c: usize) -> Option<f64> {
        let truth = self.truth_pixels(c);
        (truth > 0).then(|| self.cell(c, c) as f64 / truth as f64)
    }

    /// Mean IoU over the classes that occur in the truth (`None` before any pixel).
    pub fn mean_iou(&self) -> Option<f64> {
        let v: Vec<f64> = (0..SEG_CLASSES).filter_map(|c| self.iou(c)).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    }

    /// Fraction of labelled pixels predicted right (`None` before any pixel).
    pub fn pixel_accuracy(&self) -> Option<f64> {
        let total: u64 = self.counts.iter().sum();
        let right: u64 = (0..SEG_CLASSES).map(|c| self.cell(c, c)).sum();
        (total > 0).then(|| right as f64 / total as f64)
    }

    /// Add another matrix's counts.
    pub fn merge(&mut self, other: &Confusion) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segmentation::IGNORE_LABEL;

    #[test]
    fn iou_counts_false_positives_and_negatives_and_skips_unlabelled_truth() {
        let mut m = Confusion::new();
        // class 1: 3 true pixels, 2 right, 1 called 2; class 2: 1 true pixel right, plus the
        // false positive; an unlabelled truth pixel predicted 1 is not scored.
        m.add(&[1, 1, 1, 2, IGNORE_LABEL], &[1, 1, 2, 2, 1])
            .unwrap();
        assert_eq!(m.iou(1), Some(2.0 / 3.0));
        assert_eq!(m.iou(2), Some(1.0 / 2.0));
        assert_eq!(m.iou(3), None);
        assert_eq!(m.mean_iou(), Some((2.0 / 3.0 + 0.5) / 2.0));
        assert_eq!(m.pixel_accuracy(), Some(3.0 / 4.0));
        // Precision: class 1 predicted 2 times, both right; class 2 predicted twice, once
        // right. Recall: class 1 2 of 3, class 2 1 of 1; class 3 neither predicted nor true.
        assert_eq!((m.precision(1), m.recall(1)), (Some(1.0), Some(2.0 / 3.0)));
        assert_eq!((m.precision(2), m.recall(2)), (Some(0.5), Some(1.0)));
        assert_eq!((m.precision(3), m.recall(3)), (None, None));
        let err = m.add(&[1], &[1, 2]).unwrap_err();
        assert!(err.contains("1 pixels, prediction 2"), "{err}");
    }

    #[test]
    fn a_pixel_predicted_as_nothing_is_a_miss_of_its_class() {
        let mut m = Confusion::new();
        m.add(&[4, 4], &[4, IGNORE_LABEL]).unwrap();
        assert_eq!(m.iou(4), Some(0.5));
        assert_eq!(m.pixel_accuracy(), Some(0.5));
        let mut n = Confusion::new();
        n.merge(&m);
        n.merge(&m);
        assert_eq!(n.truth_pixels(4), 4);
        assert_eq!(n.iou(4), Some(0.5));
    }
}
