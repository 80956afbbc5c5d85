//! Shape ops of the fast path as candle custom ops with their own backward: 2×2 max-pool
//! (gradient 1 at the arg-max, unlike candle 0.11's `max_pool2d`), nearest ×2 up-sampling,
//! ReLU and fused `relu(a + b)`.

use candle_core::backend::BackendStorage;
use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, DType, Layout, Result, Shape, Tensor, WithDType,
};

use super::conv_op::{contiguous_slice, dispatch};

/// Dimensions (b·c, h, w) of a rank-4 layout.
fn planes(op: &str, l: &Layout) -> Result<(usize, usize, usize, [usize; 4])> {
    match *l.dims() {
        [b, c, h, w] => Ok((b * c, h, w, [b, c, h, w])),
        ref d => candle_core::bail!("{op}: input must be (b,c,h,w), got {d:?}"),
    }
}

/// 2×2 max-pool with stride 2 (odd trailing rows/columns are dropped, as in PyTorch).
struct MaxPool2;

impl CustomOp1 for MaxPool2 {
    fn name(&self) -> &'static str {
        "nets-max-pool-2x2"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (p, h, w, [b, c, ..]) = planes(self.name(), l)?;
        let (ho, wo) = (h / 2, w / 2);
        type K = fn(&CpuStorage, &Layout, usize, usize, usize) -> Result<CpuStorage>;
        fn f<T: WithDType>() -> K {
            |s, l, p, h, w| {
                let x = contiguous_slice::<T>("nets-max-pool-2x2", s, l)?;
                let (ho, wo) = (h / 2, w / 2);
                let mut out = Vec::with_capacity(p * ho * wo);
                for plane in x.chunks(h * w).take(p) {
                    for oy in 0..ho {
                        let (r0, r1) = (&plane[2 * oy * w..][..w], &plane[(2 * oy + 1) * w..][..w]);
                        for ox in 0..wo {
                            let mut m = r0[2 * ox];
                            for v in [r0[2 * ox + 1], r1[2 * ox], r1[2 * ox + 1]] {
                                if v > m {
                                    m = v;
                                }
                            }
                            out.push(m);
                        }
                    }
                }
                Ok(T::to_cpu_storage_owned(out))
            }
        }
        let k = dispatch!(s.dtype(), self.name(), f);
        Ok((k(s, l, p, h, w)?, Shape::from((b, c, ho, wo))))
    }

    fn bwd(&self, x: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(
            x.apply_op2_no_bwd(&grad.contiguous()?, &MaxPool2Grad)?,
        ))
    }
}

/// `(x, dy) -> dx`: each window's gradient goes to its first maximum.
struct MaxPool2Grad;

impl CustomOp2 for MaxPool2Grad {
    fn name(&self) -> &'static str {
        "nets-max-pool-2x2-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (p, h, w, dims) = planes(self.name(), l1)?;
        if l2.dims() != [dims[0], dims[1], h / 2, w / 2] {
            candle_core::bail!(
                "{}: gradient shape {:?} does not match the output",
                self.name(),
                l2.dims()
            );
        }
        type K = fn([(&CpuStorage, &Layout); 2], usize, usize, usize) -> Result<CpuStorage>;
        fn f<T: WithDType>() -> K {
            |[(s1, l1), (s2, l2)], p, h, w| {
                let x = contiguous_slice::<T>("nets-max-pool-2x2-grad", s1, l1)?;
                let dy = contiguous_slice::<T>("nets-max-pool-2x2-grad", s2, l2)?;
                let (ho, wo) = (h / 2, w / 2);
                let mut dx = vec![T::from_f64(0.0); p * h * w];
                for ((plane, dplane), g) in x
                    .chunks(h * w)
                    .zip(dx.chunks_mut(h * w))
                    .zip(dy.chunks(ho * wo))
                {
                    for oy in 0..ho {
                        for ox in 0..wo {
                            let idx = [
                                2 * oy * w + 2 * ox,
                                2 * oy * w + 2 * ox + 1,
                                (2 * oy + 1) * w + 2 * ox,
                                (2 * oy + 1) * w + 2 * ox + 1,
                            ];
                            let mut best = idx[0];
                            for &i in &idx[1..] {
                                if plane[i] > plane[best] {
                                    best = i;
                                }
                            }
                            dplane[best] += g[oy * wo + ox];
                        }
                    }
                }
                Ok(T::to_cpu_storage_owned(dx))
            }
        }
        let k = dispatch!(s1.dtype(), self.name(), f);
        Ok((k([(s1, l1), (s2, l2)], p, h, w)?, l1.shape().clone()))
    }
}

/// Nearest-neighbour ×2 up-sampling.
struct Upsample2;

impl CustomOp1 for Upsample2 {
    fn name(&self) -> &'static str {
        "nets-upsample-nearest-2x"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (_, h, w, [b, c, ..]) = planes(self.name(), l)?;
        type K = fn(&CpuStorage, &Layout, usize, usize) -> Result<CpuStorage>;
        fn f<T: WithDType>() -> K {
            |s, l, h, w| {
                let x = contiguous_slice::<T>("nets-upsample-nearest-2x", s, l)?;
                let mut out = Vec::with_capacity(x.len() * 4);
                for row in x.chunks(w) {
                    let start = out.len();
                    for &v in row {
                        out.push(v);
                        out.push(v);
                    }
                    out.extend_from_within(start..start + 2 * w);
                }
                debug_assert_eq!(out.len(), x.len() / (h * w) * 4 * h * w);
                Ok(T::to_cpu_storage_owned(out))
            }
        }
        let k = dispatch!(s.dtype(), self.name(), f);
        Ok((k(s, l, h, w)?, Shape::from((b, c, 2 * h, 2 * w))))
    }

    fn bwd(&self, _x: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&Upsample2Grad)?))
    }
}

/// Sum of each 2×2 block: the adjoint of [`Upsample2`].
struct Upsample2Grad;

impl CustomOp1 for Upsample2Grad {
    fn name(&self) -> &'static str {
        "nets-upsample-nearest-2x-grad"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (_, h2, w2, [b, c, ..]) = planes(self.name(), l)?;
        if h2 % 2 != 0 || w2 % 2 != 0 {
            candle_core::bail!(
                "{}: gradient {h2}×{w2} is not an up-sampled size",
                self.name()
            );
        }
        type K = fn(&CpuStorage, &Layout, usize) -> Result<CpuStorage>;
        fn f<T: WithDType>() -> K {
            |s, l, w2| {
                let g = contiguous_slice::<T>("nets-upsample-nearest-2x-grad", s, l)?;
                let mut out = Vec::with_capacity(g.len() / 4);
                for pair in g.chunks(2 * w2) {
                    let (r0, r1) = pair.split_at(w2);
                    for x in 0..w2 / 2 {
                        out.push(r0[2 * x] + r0[2 * x + 1] + r1[2 * x] + r1[2 * x + 1]);
                    }
                }
                Ok(T::to_cpu_storage_owned(out))
            }
        }
        let k = dispatch!(s.dtype(), self.name(), f);
        Ok((k(s, l, w2)?, Shape::from((b, c, h2 / 2, w2 / 2))))
    }
}

/// `relu(a + b)`, or `relu(a)` when `b` is absent.
struct AddRelu;

impl AddRelu {
    fn kernel<T: WithDType>(a: &[T], b: Option<&[T]>) -> Vec<T> {
        let zero = T::from_f64(0.0);
        let relu = |v: T| if v > zero { v } else { zero };
        match b {
            Some(b) => a.iter().zip(b).map(|(&x, &y)| relu(x + y)).collect(),
            None => a.iter().map(|&x| relu(x)).collect(),
        }
    }
}

impl CustomOp1 for AddRelu {
    fn name(&self) -> &'static str {
        "nets-relu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        type K = fn(&CpuStorage, &Layout) -> Result<CpuStorage>;
        fn f<T: WithDType>() -> K {
            |s, l| {
                Ok(T::to_cpu_storage_owned(AddRelu::kernel(
                    contiguous_slice::<T>("nets-relu", s, l)?,
                    None,
                )))
            }
        }
        let k = dispatch!(s.dtype(), "nets-relu", f);
        Ok((k(s, l)?, l.shape().clone()))
    }

    fn bwd(&self, _x: &Tensor, res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(res.apply_op2_no_bwd(&grad.contiguous()?, &ReluGrad)?))
    }
}

impl CustomOp2 for AddRelu {
    fn name(&self) -> &'static str {
        "nets-add-relu"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        if l1.dims() != l2.dims() {
            candle_core::bail!(
                "nets-add-relu: shapes differ: {:?} and {:?}",
                l1.dims(),
                l2.dims()
            );
        }
        type K = fn([(&CpuStorage, &Layout); 2]) -> Result<CpuStorage>;
        fn f<T: WithDType>() -> K {
            |[(s1, l1), (s2, l2)]| {
                let a = contiguous_slice::<T>("nets-add-relu", s1, l1)?;
                let b = contiguous_slice::<T>("nets-add-relu", s2, l2)?;
                Ok(T::to_cpu_storage_owned(AddRelu::kernel(a, Some(b))))
            }
        }
        let k = dispatch!(s1.dtype(), "nets-add-relu", f);
        Ok((k([(s1, l1), (s2, l2)])?, l1.shape().clone()))
    }

    fn bwd(
        &self,
        _a: &Tensor,
        _b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let g = res.apply_op2_no_bwd(&grad.contiguous()?, &ReluGrad)?;
        Ok((Some(g.clone()), Some(g)))
    }
}

/// `(relu output, dy) -> dy · [output > 0]`.
struct ReluGrad;

impl CustomOp2 for ReluGrad {
    fn name(&self) -> &'static str {
        "nets-relu-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        if l1.dims() != l2.dims() {
            candle_core::bail!(
                "nets-relu-grad: shapes differ: {:?} and {:?}",
                l1.dims(),
                l2.dims()
            );
        }
        type K = fn([(&CpuStorage, &Layout); 2]) -> Result<CpuStorage>;
        fn f<T: WithDType>() -> K {
            |[(s1, l1), (s2, l2)]| {
                let y = contiguous_slice::<T>("nets-relu-grad", s1, l1)?;
                let g = contiguous_slice::<T>("nets-relu-grad", s2, l2)?;
                let zero = T::from_f64(0.0);
                Ok(T::to_cpu_storage_owned(
                    y.iter()
                        .zip(g)
                        .map(|(&y, &g)| if y > zero { g } else { zero })
                        .collect(),
                ))
            }
        }
        let k = dispatch!(s1.dtype(), "nets-relu-grad", f);
        Ok((k([(s1, l1), (s2, l2)])?, l1.shape().clone()))
    }
}

/// 2×2 max-pool, stride 2, NCHW; the gradient goes to each window's (first) maximum.
pub fn max_pool2x2(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(MaxPool2)
}

/// Nearest-neighbour ×2 up-sampling, NCHW.
pub fn upsample_nearest2x(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Upsample2)
}

/// ReLU with a one-pass backward (gradient 0 where the output is 0).
pub fn relu(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(AddRelu)
}

/// `relu(a + b)` in one pass (the residual join), with a one-pass backward.
pub fn add_relu(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    a.contiguous()?.apply_op2(&b.contiguous()?, AddRelu)
}
