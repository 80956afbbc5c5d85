//! Losses over per-pixel network outputs.

use candle_core::{D, Result, Tensor};

/// Mean per-pixel cross-entropy of `logits` (b, c, h, w) against class indices `target`
/// (b, h, w), integer dtype (u32 or i64).
pub fn pixel_cross_entropy(logits: &Tensor, target: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = logits.dims4()?;
    if target.dims() != [b, h, w] {
        candle_core::bail!(
            "pixel_cross_entropy: target must be ({b}, {h}, {w}), got {:?}",
            target.dims()
        );
    }
    let _ = c;
    let logp = candle_nn::ops::log_softmax(logits, 1)?;
    let picked = logp.gather(&target.unsqueeze(1)?.contiguous()?, 1)?;
    picked.mean_all()?.neg()
}

/// Q value of one pixel action per sample: `q` (b, 1, h, w), `actions` (b) flat pixel
/// indices `row·w + col` (integer dtype) → (b).
pub fn pixel_q_values(q: &Tensor, actions: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = q.dims4()?;
    if c != 1 || actions.dims() != [b] {
        candle_core::bail!(
            "pixel_q_values: need q (b, 1, h, w) and actions (b), got {:?} and {:?}",
            q.dims(),
            actions.dims()
        );
    }
    q.reshape((b, h * w))?
        .gather(&actions.unsqueeze(1)?, D::Minus1)?
        .squeeze(1)
}
