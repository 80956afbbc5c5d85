//! Training batches from a dataset: which (sample, input) pairs a step uses, the encoded
//! inputs, and the loss targets (cells unobserved in the input and observed in the ground
//! truth; every other cell is ignored).

use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sscnav_common::completion::encode_observed;
use sscnav_common::dataset::{Dataset, INPUTS_PER_SAMPLE};
use sscnav_common::labels::UNKNOWN_CHANNEL;
use sscnav_common::nets::ce_op::IGNORE_INDEX;

/// One batch: encoded inputs, ground truth and the loss mask.
#[derive(Debug)]
pub struct Batch {
    /// Maps in the batch.
    pub size: usize,
    /// Cells per side.
    pub cells: usize,
    /// Completion-network input (b, 42, cells, cells).
    pub x: Tensor,
    /// Ground-truth labels, `b × cells²`.
    pub gt: Vec<u8>,
    /// Loss mask, `b × cells²`: unobserved in the input, observed in the ground truth.
    pub mask: Vec<bool>,
}

impl Batch {
    /// Completion target (b, cells, cells) u32: the ground-truth class where the mask is
    /// set, [`IGNORE_INDEX`] elsewhere.
    pub fn completion_target(&self) -> candle_core::Result<Tensor> {
        let t: Vec<u32> = self
            .gt
            .iter()
            .zip(&self.mask)
            .map(|(&g, &m)| if m { u32::from(g) } else { IGNORE_INDEX })
            .collect();
        Tensor::from_vec(t, (self.size, self.cells, self.cells), &Device::Cpu)
    }

    /// The mask as a (b, 1, cells, cells) f32 tensor of 0 / 1.
    pub fn mask_tensor(&self) -> candle_core::Result<Tensor> {
        let m: Vec<f32> = self.mask.iter().map(|&m| f32::from(u8::from(m))).collect();
        Tensor::from_vec(m, (self.size, 1, self.cells, self.cells), &Device::Cpu)
    }
}

/// The loss mask of one (input, ground truth) pair.
pub fn loss_mask(input: &[u8], gt: &[u8]) -> Vec<bool> {
    let unknown = UNKNOWN_CHANNEL as u8;
    input
        .iter()
        .zip(gt)
        .map(|(&i, &g)| i == unknown && g != unknown)
        .collect()
}

/// The (sample, input) pairs of training step `step`: uniform, from a generator seeded by
/// `(seed, step)` alone, so a resumed run draws the same batches.
pub fn step_pairs(seed: u64, step: u64, batch: usize, len: usize) -> Vec<(usize, usize)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    (0..batch)
        .map(|_| {
            (
                rng.random_range(0..len),
                rng.random_range(0..INPUTS_PER_SAMPLE),
            )
        })
        .collect()
}

/// The observed inputs and ground truths of the given (sample, input) pairs, each
/// `pairs.len() × cells²` bytes, in pair order.
pub fn gather(ds: &Dataset, pairs: &[(usize, usize)]) -> anyhow::Result<(Vec<u8>, Vec<u8>)> {
    let n = ds.cells() * ds.cells();
    let mut inputs = Vec::with_capacity(pairs.len() * n);
    let mut gt = Vec::with_capacity(pairs.len() * n);
    for &(i, k) in pairs {
        let s = ds.get(i)?;
        inputs.extend_from_slice(&s.inputs[k]);
        gt.extend_from_slice(&s.gt);
    }
    Ok((inputs, gt))
}

/// Load and encode the given (sample, input) pairs.
pub fn load_batch(ds: &Dataset, pairs: &[(usize, usize)]) -> anyhow::Result<Batch> {
    let cells = ds.cells();
    let (inputs, gt) = gather(ds, pairs)?;
    let mask = loss_mask(&inputs, &gt);
    let x = encode_observed(&inputs, pairs.len(), cells, &Device::Cpu)?;
    Ok(Batch {
        size: pairs.len(),
        cells,
        x,
        gt,
        mask,
    })
}

/// The fixed validation pairs: the first `count` samples, input `i mod 4`.
pub fn validation_pairs(len: usize, count: usize) -> Vec<(usize, usize)> {
    (0..count.min(len))
        .map(|i| (i, i % INPUTS_PER_SAMPLE))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mask_is_unobserved_in_the_input_and_observed_in_the_ground_truth() {
        let u = UNKNOWN_CHANNEL as u8;
        let input = [u, u, 3, 3];
        let gt = [u, 5, 3, u];
        assert_eq!(loss_mask(&input, &gt), vec![false, true, false, false]);
    }

    #[test]
    fn step_pairs_are_a_function_of_seed_and_step() {
        assert_eq!(step_pairs(1, 7, 16, 100), step_pairs(1, 7, 16, 100));
        assert_ne!(step_pairs(1, 7, 16, 100), step_pairs(1, 8, 16, 100));
        assert_ne!(step_pairs(1, 7, 16, 100), step_pairs(2, 7, 16, 100));
        assert!(
            step_pairs(3, 0, 64, 10)
                .iter()
                .all(|&(i, k)| i < 10 && k < 4)
        );
    }
}
