//! Losses over per-pixel network outputs.

use candle_core::{D, DType, Result, Tensor};

/// Mean per-pixel cross-entropy of `logits` (b, c, h, w) against class indices `target`
/// (b, h, w), integer dtype (u32 or i64). Pixels whose target is
/// [`IGNORE_INDEX`](super::ce_op::IGNORE_INDEX) (u32) or negative (i64) are left out of the
/// loss and of the mean (the loss mask of scene completion).
///
/// f32 / f64 CPU tensors go through the fused op
/// ([`super::ce_op::pixel_cross_entropy_fused`]); anything else through
/// [`pixel_cross_entropy_reference`].
pub fn pixel_cross_entropy(logits: &Tensor, target: &Tensor) -> Result<Tensor> {
    check_dims(logits, target)?;
    if logits.device().is_cpu() && matches!(logits.dtype(), DType::F32 | DType::F64) {
        super::ce_op::pixel_cross_entropy_fused(logits, target)
    } else {
        pixel_cross_entropy_reference(logits, target)
    }
}

fn check_dims(logits: &Tensor, target: &Tensor) -> Result<()> {
    let (b, _, h, w) = logits.dims4()?;
    if target.dims() != [b, h, w] {
        candle_core::bail!(
            "pixel_cross_entropy: target must be ({b}, {h}, {w}), got {:?}",
            target.dims()
        );
    }
    Ok(())
}

/// [`pixel_cross_entropy`] from stock candle ops (`log_softmax`, `gather`, `mean`): the
/// definition the fused op is tested against, and the loss of the stock-candle benchmark.
pub fn pixel_cross_entropy_reference(logits: &Tensor, target: &Tensor) -> Result<Tensor> {
    check_dims(logits, target)?;
    // Ignored pixels: gather class 0 and weight 0.
    let target_i = target.to_dtype(DType::I64)?;
    let keep = target_i.ge(0i64)?;
    if target.dtype() == DType::U32 {
        let ignore = Tensor::full(super::ce_op::IGNORE_INDEX, target.shape(), target.device())?;
        let keep_u = target.ne(&ignore)?;
        return masked_reference(
            logits,
            &keep_u.where_cond(target, &target.zeros_like()?)?,
            &keep_u,
        );
    }
    masked_reference(
        logits,
        &keep.where_cond(&target_i, &target_i.zeros_like()?)?,
        &keep,
    )
}

fn masked_reference(logits: &Tensor, target: &Tensor, keep: &Tensor) -> Result<Tensor> {
    let logp = candle_nn::ops::log_softmax(logits, 1)?;
    let picked = logp
        .gather(&target.unsqueeze(1)?.contiguous()?, 1)?
        .squeeze(1)?;
    let w = keep.to_dtype(logits.dtype())?;
    let n = w
        .sum_all()?
        .to_dtype(DType::F64)?
        .to_scalar::<f64>()?
        .max(1.0);
    (picked * w)?.sum_all()?.affine(-1.0 / n, 0.0)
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
