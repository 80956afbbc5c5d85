//! Per-class refinement of the logit adjustment (`tune-prior --per-class-rounds R`).
//!
//! The logit adjustment of [`crate::prior`] is a one-parameter family (`τ`): every class's
//! bias moves by `−τ · ln π_c`. The class-mean IoU is a sum of per-class terms, and a class
//! whose completion is systematically too timid or too eager (thin wall-mounted objects —
//! curtains, blinds, pictures — against large furniture) is not fixed by one `τ`. Starting from
//! the best `τ`, coordinate ascent moves one class's bias at a time by the step of a fixed grid
//! that most increases the class-mean IoU on the tuning cells (training houses only), in rounds
//! of halving step. Each move is exact: with the other classes' biases fixed, a cell predicts
//! class `c` exactly when `l_c + b_c + d` beats the best other class, so every candidate `d`
//! is evaluated on every cell without re-running the arg-max over 41 channels.
//!
//! The result is again a constant per class, folded into the completion head's bias.

use sscnav_common::labels::{NUM_CATEGORIES, NUM_CHANNELS};

use crate::evaluation::IouCounts;

/// The tuning cells: per cell its 41 logits (cell-major), its ground truth and the nearest
/// fill's label (which, as in the evaluation, fixes the class set averaged over).
#[derive(Debug, Default, Clone)]
pub struct TuningCells {
    /// `NUM_CHANNELS` logits per cell.
    pub logits: Vec<f32>,
    /// Ground-truth label per cell.
    pub gt: Vec<u8>,
    /// Nearest-fill label per cell.
    pub fill: Vec<u8>,
}

impl TuningCells {
    /// Number of cells.
    pub fn len(&self) -> usize {
        self.gt.len()
    }

    /// Whether there are no cells.
    pub fn is_empty(&self) -> bool {
        self.gt.is_empty()
    }

    /// Append one cell.
    pub fn push(&mut self, logits: impl Iterator<Item = f32>, gt: u8, fill: u8) {
        let before = self.logits.len();
        self.logits.extend(logits);
        debug_assert_eq!(self.logits.len() - before, NUM_CHANNELS);
        self.gt.push(gt);
        self.fill.push(fill);
    }

    /// Arg-max of `logits + adj` per cell (ties to the lower channel, as everywhere else).
    pub fn predict(&self, adj: &[f32]) -> Vec<u8> {
        self.logits
            .chunks_exact(NUM_CHANNELS)
            .map(|l| {
                let mut best = (0usize, f32::NEG_INFINITY);
                for (c, (&v, &a)) in l.iter().zip(adj).enumerate() {
                    if v + a > best.1 {
                        best = (c, v + a);
                    }
                }
                best.0 as u8
            })
            .collect()
    }

    /// IoU counts of a prediction over all cells.
    pub fn counts(&self, pred: &[u8]) -> IouCounts {
        let mut c = IouCounts::default();
        c.add_all(pred, &self.gt);
        c
    }
}

/// The objective: class-mean IoU of `pred` over the classes with a non-empty union in `pred`'s
/// or the fill's counts (the evaluation's convention).
pub fn objective(pred: &IouCounts, fill: &IouCounts) -> f64 {
    let classes: Vec<usize> = (0..NUM_CATEGORIES).collect();
    pred.mean_over(&classes, &pred.union_with(fill))
}

/// What the refinement did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Refinement {
    /// The refined per-channel adjustment (start + the moves).
    pub adjustment: Vec<f32>,
    /// The objective before the first round and after each round.
    pub objective: Vec<f64>,
    /// Moves accepted per round.
    pub moves: Vec<usize>,
}

/// Coordinate ascent from `start` over the channels in `classes`: `rounds` rounds, round `r`
/// trying the moves `k · step / 2^r`, `k = ±1 … ±4`, for each class in turn and keeping the
/// best one when it increases the objective. The objective never decreases.
pub fn refine(
    cells: &TuningCells,
    start: &[f32],
    classes: &[usize],
    rounds: usize,
    step: f32,
) -> Refinement {
    let fill = cells.counts(&cells.fill);
    let mut adj = start.to_vec();
    let mut best = objective(&cells.counts(&cells.predict(&adj)), &fill);
    let mut objectives = vec![best];
    let mut moves = Vec::new();
    let n = cells.len();
    let mut other = vec![0f32; n];
    let mut other_label = vec![0u8; n];
    for r in 0..rounds {
        let s = step / (1u32 << r.min(20)) as f32;
        let deltas: Vec<f32> = (1..=4)
            .flat_map(|k| [k as f32 * s, -(k as f32) * s])
            .collect();
        let mut accepted = 0;
        for &c in classes {
            // The best other class per cell under the current biases.
            for (i, l) in cells.logits.chunks_exact(NUM_CHANNELS).enumerate() {
                let mut o = (0usize, f32::NEG_INFINITY);
                for (k, (&v, &a)) in l.iter().zip(&adj).enumerate() {
                    if k != c && v + a > o.1 {
                        o = (k, v + a);
                    }
                }
                other[i] = o.1;
                other_label[i] = o.0 as u8;
            }
            let mut choice: Option<(f32, f64)> = None;
            let mut trial = vec![0u8; n];
            for &d in &deltas {
                for (i, l) in cells.logits.chunks_exact(NUM_CHANNELS).enumerate() {
                    let v = l[c] + (adj[c] + d);
                    let wins = v > other[i] || (v == other[i] && c < usize::from(other_label[i]));
                    trial[i] = if wins { c as u8 } else { other_label[i] };
                }
                let value = objective(&cells.counts(&trial), &fill);
                if value > choice.map_or(best, |(_, v)| v) {
                    choice = Some((d, value));
                }
            }
            if let Some((d, value)) = choice {
                adj[c] += d;
                best = value;
                accepted += 1;
            }
        }
        // Re-scored from the biases themselves, so the reported value is theirs.
        best = objective(&cells.counts(&cells.predict(&adj)), &fill);
        objectives.push(best);
        moves.push(accepted);
        tracing::info!(
            "per-class round {}: step {s}, {accepted} moves, class-mean IoU {best:.4}",
            r + 1
        );
    }
    Refinement {
        adjustment: adj,
        objective: objectives,
        moves,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cells_from(rows: &[(Vec<(usize, f32)>, u8)]) -> TuningCells {
        let mut t = TuningCells::default();
        for (logits, gt) in rows {
            let mut l = vec![-10.0f32; NUM_CHANNELS];
            for &(c, v) in logits {
                l[c] = v;
            }
            t.push(l.into_iter(), *gt, 1);
        }
        t
    }

    #[test]
    fn a_timid_class_gets_a_higher_bias_and_the_mean_iou_rises() {
        // Class 5 is right on every cell where it scores 0.6 below floor, but never wins.
        let mut rows = Vec::new();
        for _ in 0..20 {
            rows.push((vec![(1, 1.0), (5, 0.4)], 5u8));
            rows.push((vec![(1, 1.0), (5, -2.0)], 1u8));
        }
        let cells = cells_from(&rows);
        let start = vec![0.0f32; NUM_CHANNELS];
        let r = refine(
            &cells,
            &start,
            &(0..NUM_CATEGORIES).collect::<Vec<_>>(),
            3,
            0.5,
        );
        assert!(
            r.adjustment[5] - r.adjustment[1] > 0.6,
            "{:?}",
            &r.adjustment[..6]
        );
        assert!(r.adjustment[5] - r.adjustment[1] < 3.0);
        assert_eq!(*r.objective.last().unwrap(), 1.0, "{:?}", r.objective);
        assert!(r.objective[0] < 0.6);
        // The refined biases predict exactly the ground truth.
        assert_eq!(cells.predict(&r.adjustment), cells.gt);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// On random cells the ascent never lowers the objective, and its reported value is
        /// the objective of its own biases.
        #[test]
        fn the_objective_never_decreases(
            seed_rows in prop::collection::vec(
                (prop::collection::vec((0usize..6, -2.0f32..2.0), 1..4), 0u8..6, 0u8..6),
                5..60,
            )
        ) {
            let mut t = TuningCells::default();
            for (logits, gt, fill) in &seed_rows {
                let mut l = vec![-5.0f32; NUM_CHANNELS];
                for &(c, v) in logits {
                    l[c] = v;
                }
                t.push(l.into_iter(), *gt, *fill);
            }
            let start = vec![0.0f32; NUM_CHANNELS];
            let r = refine(&t, &start, &[0, 1, 2, 3, 4, 5], 2, 0.5);
            for w in r.objective.windows(2) {
                prop_assert!(w[1] >= w[0], "{:?}", r.objective);
            }
            let fill = t.counts(&t.fill);
            let again = objective(&t.counts(&t.predict(&r.adjustment)), &fill);
            prop_assert!((again - r.objective.last().unwrap()).abs() < 1e-12);
        }
    }
}
