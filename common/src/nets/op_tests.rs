//! Tests of the custom ops: gradients against central finite differences (f64), and
//! forward + backward against stock candle on random inputs.

use candle_core::{D, DType, Device, Result, Tensor, Var};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

fn rand_tensor(dims: &[usize], seed: u64, dtype: DType) -> Tensor {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n: usize = dims.iter().product();
    let v: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    Tensor::from_vec(v, dims, &Device::Cpu)
        .unwrap()
        .to_dtype(dtype)
        .unwrap()
}

/// `Σ f(inputs) · r` for a fixed random `r`, and its gradient for every input.
fn loss_and_grads(
    f: &dyn Fn(&[Tensor]) -> Result<Tensor>,
    inputs: &[Tensor],
    seed: u64,
) -> (f64, Vec<Tensor>) {
    let vars: Vec<Var> = inputs
        .iter()
        .map(|t| Var::from_tensor(t).unwrap())
        .collect();
    let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let out = f(&ts).unwrap();
    let r = rand_tensor(out.dims(), seed ^ 0xabc, out.dtype());
    let loss = (out * r).unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    let g = ts
        .iter()
        .map(|t| grads.get(t).expect("gradient missing").clone())
        .collect();
    (
        loss.to_dtype(DType::F64)
            .unwrap()
            .to_scalar::<f64>()
            .unwrap(),
        g,
    )
}

/// Check every input's analytic gradient against central differences.
fn check_gradients(f: &dyn Fn(&[Tensor]) -> Result<Tensor>, inputs: &[Tensor], seed: u64) {
    let (_, grads) = loss_and_grads(f, inputs, seed);
    let eps = 1e-6;
    for (i, (x, g)) in inputs.iter().zip(&grads).enumerate() {
        let base: Vec<f64> = x.flatten_all().unwrap().to_vec1().unwrap();
        let g: Vec<f64> = g.flatten_all().unwrap().to_vec1().unwrap();
        for j in 0..base.len() {
            let eval = |d: f64| {
                let mut v = base.clone();
                v[j] += d;
                let mut ins = inputs.to_vec();
                ins[i] = Tensor::from_vec(v, x.dims(), &Device::Cpu).unwrap();
                loss_and_grads(f, &ins, seed).0
            };
            let num = (eval(eps) - eval(-eps)) / (2.0 * eps);
            let tol = 1e-6 * (1.0 + num.abs());
            assert!(
                (num - g[j]).abs() < tol,
                "input {i} element {j}: analytic {} vs numeric {num}",
                g[j]
            );
        }
    }
}

fn assert_close(a: &Tensor, b: &Tensor, tol: f64, what: &str) {
    assert_eq!(a.dims(), b.dims(), "{what}: shapes");
    let d: f64 = (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap()
        .to_scalar()
        .unwrap();
    let m: f64 = b
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap()
        .to_scalar()
        .unwrap();
    assert!(
        d <= tol * (1.0 + m),
        "{what}: max difference {d} (scale {m})"
    );
}

/// Same loss through `fast` and `stock`: equal outputs and equal gradients.
fn check_against_stock(
    fast: &dyn Fn(&[Tensor]) -> Result<Tensor>,
    stock: &dyn Fn(&[Tensor]) -> Result<Tensor>,
    inputs: &[Tensor],
    tol: f64,
) {
    let yf = fast(inputs).unwrap();
    let ys = stock(inputs).unwrap();
    assert_close(&yf, &ys, tol, "forward");
    let (_, gf) = loss_and_grads(fast, inputs, 7);
    let (_, gs) = loss_and_grads(stock, inputs, 7);
    for (i, (a, b)) in gf.iter().zip(&gs).enumerate() {
        assert_close(a, b, tol, &format!("gradient of input {i}"));
    }
}

fn stock_conv(
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    stride: usize,
    padding: usize,
) -> Result<Tensor> {
    let y = x.conv2d(w, padding, stride, 1, 1)?;
    match b {
        Some(b) => y.broadcast_add(&b.reshape((1, (), 1, 1))?),
        None => Ok(y),
    }
}

#[test]
fn conv2d_gradients_match_finite_differences() {
    // (kernel, stride, padding, bias, batch, height, width); the last two cases leave
    // different stride remainders in height and width (where stock candle's backward fails).
    let cases = [
        (3, 1, 1, true, 2, 5, 5),
        (3, 2, 1, false, 3, 5, 5),
        (1, 1, 0, true, 2, 5, 4),
        (7, 2, 3, true, 1, 7, 7),
        (1, 2, 0, false, 1, 4, 3),
        (3, 2, 0, true, 2, 6, 5),
    ];
    for (k, stride, padding, bias, batch, h, w) in cases {
        let x = rand_tensor(&[batch, 2, h, w], 1, DType::F64);
        let w = rand_tensor(&[3, 2, k, k], 2, DType::F64);
        let b = rand_tensor(&[3], 3, DType::F64);
        let f = move |t: &[Tensor]| {
            conv2d(
                &t[0],
                &t[1],
                if bias { Some(&t[2]) } else { None },
                stride,
                padding,
            )
        };
        let inputs = if bias { vec![x, w, b] } else { vec![x, w] };
        check_gradients(&f, &inputs, 11);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]
    #[test]
    fn conv2d_equals_stock_candle(
        batch in 1usize..5, c_in in 1usize..5, c_out in 1usize..5, h in 1usize..12, w in 1usize..12,
        k in prop::sample::select(vec![1usize, 2, 3, 5, 7]), stride in 1usize..3, padding in 0usize..4,
        bias: bool, seed in 0u64..1000,
    ) {
        prop_assume!(h + 2 * padding >= k && w + 2 * padding >= k);
        // Stock candle's conv2d backward sizes its transposed convolution from the height
        // alone, so its input gradient has the wrong width when height and width leave
        // different remainders; those shapes are covered by the finite-difference test.
        prop_assume!((h + 2 * padding - k) % stride == (w + 2 * padding - k) % stride);
        let x = rand_tensor(&[batch, c_in, h, w], seed, DType::F32);
        let wt = rand_tensor(&[c_out, c_in, k, k], seed + 1, DType::F32);
        let b = rand_tensor(&[c_out], seed + 2, DType::F32);
        let fast = move |t: &[Tensor]| conv2d(&t[0], &t[1], if bias { Some(&t[2]) } else { None }, stride, padding);
        let stock = move |t: &[Tensor]| stock_conv(&t[0], &t[1], if bias { Some(&t[2]) } else { None }, stride, padding);
        let inputs = if bias { vec![x, wt, b] } else { vec![x, wt] };
        check_against_stock(&fast, &stock, &inputs, 1e-4);
    }
}

#[test]
fn conv2d_batches_wider_than_one_chunk_and_large_maps_equal_stock() {
    // 48×48 maps: one image per gemm chunk (chunks run in parallel on 2 threads); 4×4 maps:
    // many images per chunk.
    for (h, batch) in [(48, 3), (4, 9)] {
        let x = rand_tensor(&[batch, 5, h, h], 5, DType::F32);
        let w = rand_tensor(&[6, 5, 3, 3], 6, DType::F32);
        let b = rand_tensor(&[6], 7, DType::F32);
        let fast = |t: &[Tensor]| conv2d(&t[0], &t[1], Some(&t[2]), 1, 1);
        let stock = |t: &[Tensor]| stock_conv(&t[0], &t[1], Some(&t[2]), 1, 1);
        check_against_stock(&fast, &stock, &[x, w, b], 1e-4);
    }
}

#[test]
fn conv2d_row_tiles_and_many_channel_chunks_equal_stock() {
    // 16 output channels with a large reduction (K = 24·49): the row-tiled path with many
    // row tiles per image (stride 2, padding 3, 96×96 input, rows of 48 columns).
    let x = rand_tensor(&[2, 24, 96, 96], 15, DType::F32);
    let w = rand_tensor(&[16, 24, 7, 7], 16, DType::F32);
    let b = rand_tensor(&[16], 17, DType::F32);
    let fast = |t: &[Tensor]| conv2d(&t[0], &t[1], Some(&t[2]), 2, 3);
    let stock = |t: &[Tensor]| stock_conv(&t[0], &t[1], Some(&t[2]), 2, 3);
    check_against_stock(&fast, &stock, &[x, w, b], 1e-4);
    // 33 output channels: the whole-chunk column matrix path (several images per chunk).
    let x = rand_tensor(&[3, 4, 9, 9], 18, DType::F32);
    let w = rand_tensor(&[33, 4, 3, 3], 19, DType::F32);
    let fast = |t: &[Tensor]| conv2d(&t[0], &t[1], None, 1, 1);
    let stock = |t: &[Tensor]| stock_conv(&t[0], &t[1], None, 1, 1);
    check_against_stock(&fast, &stock, &[x, w], 1e-4);
}

#[test]
fn conv2d_many_channel_gradients_match_finite_differences() {
    let x = rand_tensor(&[2, 2, 4, 4], 21, DType::F64);
    let w = rand_tensor(&[33, 2, 3, 3], 22, DType::F64);
    let b = rand_tensor(&[33], 23, DType::F64);
    let f = |t: &[Tensor]| conv2d(&t[0], &t[1], Some(&t[2]), 2, 1);
    check_gradients(&f, &[x, w, b], 24);
}

fn rand_classes(n: usize, classes: u32, seed: u64) -> Vec<u32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.random_range(0..classes)).collect()
}

#[test]
fn fused_cross_entropy_gradient_matches_finite_differences() {
    let t = Tensor::from_vec(rand_classes(2 * 3 * 2, 4, 31), (2, 3, 2), &Device::Cpu).unwrap();
    let x = (rand_tensor(&[2, 4, 3, 2], 32, DType::F64) * 3.0).unwrap();
    let f = move |v: &[Tensor]| ce_op::pixel_cross_entropy_fused(&v[0], &t);
    check_gradients(&f, &[x], 33);
}

#[test]
fn fused_cross_entropy_equals_stock_for_u32_and_i64_targets() {
    let labels = rand_classes(3 * 5 * 7, 41, 41);
    let t32 = Tensor::from_vec(labels.clone(), (3, 5, 7), &Device::Cpu).unwrap();
    let t64 = t32.to_dtype(DType::I64).unwrap();
    // Large logits: the max subtraction must keep exp finite.
    let x = (rand_tensor(&[3, 41, 5, 7], 42, DType::F32) * 40.0).unwrap();
    for t in [t32, t64] {
        let t2 = t.clone();
        let fast = move |v: &[Tensor]| loss::pixel_cross_entropy(&v[0], &t);
        let stock = move |v: &[Tensor]| loss::pixel_cross_entropy_reference(&v[0], &t2);
        check_against_stock(&fast, &stock, std::slice::from_ref(&x), 1e-5);
    }
}

fn with_ignored(labels: &[u32], seed: u64) -> Vec<u32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    labels
        .iter()
        .map(|&l| {
            if rng.random_bool(0.4) {
                ce_op::IGNORE_INDEX
            } else {
                l
            }
        })
        .collect()
}

#[test]
fn masked_cross_entropy_gradient_matches_finite_differences_and_stock() {
    let labels = with_ignored(&rand_classes(2 * 3 * 4, 5, 61), 62);
    let t = Tensor::from_vec(labels, (2, 3, 4), &Device::Cpu).unwrap();
    let x = (rand_tensor(&[2, 5, 3, 4], 63, DType::F64) * 3.0).unwrap();
    let t1 = t.clone();
    let f = move |v: &[Tensor]| ce_op::pixel_cross_entropy_fused(&v[0], &t1);
    check_gradients(&f, std::slice::from_ref(&x), 64);
    let t64 = t.to_dtype(DType::I64).unwrap(); // u32::MAX stays positive: map to -1 instead
    let t64 = t64
        .ge(i64::from(ce_op::IGNORE_INDEX))
        .unwrap()
        .where_cond(
            &Tensor::full(-1i64, t64.shape(), &Device::Cpu).unwrap(),
            &t64,
        )
        .unwrap();
    for t in [t, t64] {
        let t2 = t.clone();
        let fast = move |v: &[Tensor]| loss::pixel_cross_entropy(&v[0], &t);
        let stock = move |v: &[Tensor]| loss::pixel_cross_entropy_reference(&v[0], &t2);
        check_against_stock(&fast, &stock, std::slice::from_ref(&x), 1e-9);
    }
}

#[test]
fn class_weighted_cross_entropy_matches_finite_differences_and_its_definition() {
    let labels = with_ignored(&rand_classes(2 * 3 * 4, 5, 81), 82);
    let t = Tensor::from_vec(labels.clone(), (2, 3, 4), &Device::Cpu).unwrap();
    let x = (rand_tensor(&[2, 5, 3, 4], 83, DType::F64) * 3.0).unwrap();
    let w = [0.5, 2.0, 1.0, 0.0, 3.0];
    let t1 = t.clone();
    let f = move |v: &[Tensor]| ce_op::pixel_cross_entropy_weighted(&v[0], &t1, Some(&w));
    check_gradients(&f, std::slice::from_ref(&x), 84);
    // Definition: Σ w[t]·nll / Σ w[t] from per-pixel log-softmax.
    let logp = candle_nn::ops::log_softmax(&x, 1).unwrap();
    let lp: Vec<f64> = logp.flatten_all().unwrap().to_vec1().unwrap();
    let (mut num, mut den) = (0.0, 0.0);
    for (i, &l) in labels.iter().enumerate() {
        if l == ce_op::IGNORE_INDEX {
            continue;
        }
        let (img, p) = (i / 12, i % 12);
        num += w[l as usize] * -lp[img * 60 + l as usize * 12 + p];
        den += w[l as usize];
    }
    let got = ce_op::pixel_cross_entropy_weighted(&x, &t, Some(&w))
        .unwrap()
        .to_scalar::<f64>()
        .unwrap();
    assert!((got - num / den).abs() < 1e-12, "{got} vs {}", num / den);
    assert!(ce_op::pixel_cross_entropy_weighted(&x, &t, Some(&w[..3])).is_err());
    assert!(
        ce_op::pixel_cross_entropy_weighted(&x, &t, Some(&[1.0, -1.0, 1.0, 1.0, 1.0])).is_err()
    );
}

#[test]
fn the_loss_ignores_cells_outside_the_mask() {
    // Changing the logits of ignored cells changes neither the loss nor its gradient
    // elsewhere, and their own gradient is exactly zero.
    let labels = with_ignored(&rand_classes(4 * 6, 41, 71), 72);
    let t = Tensor::from_vec(labels.clone(), (1, 4, 6), &Device::Cpu).unwrap();
    let x = rand_tensor(&[1, 41, 4, 6], 73, DType::F32);
    let noise = (rand_tensor(&[1, 41, 4, 6], 74, DType::F32) * 50.0).unwrap();
    let ignored: Vec<f32> = labels
        .iter()
        .map(|&l| f32::from(u8::from(l == ce_op::IGNORE_INDEX)))
        .collect();
    let m = Tensor::from_vec(ignored, (1, 1, 4, 6), &Device::Cpu).unwrap();
    let x2 = (&x + noise.broadcast_mul(&m).unwrap()).unwrap();
    let run = |x: &Tensor| {
        let v = candle_core::Var::from_tensor(x).unwrap();
        let l = loss::pixel_cross_entropy(v.as_tensor(), &t).unwrap();
        let g = l.backward().unwrap().get(v.as_tensor()).unwrap().clone();
        (
            l.to_scalar::<f32>().unwrap(),
            g.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        )
    };
    let ((l1, g1), (l2, g2)) = (run(&x), run(&x2));
    assert!((l1 - l2).abs() < 1e-6, "{l1} vs {l2}");
    for (i, (a, b)) in g1.iter().zip(&g2).enumerate() {
        assert!((a - b).abs() < 1e-6, "gradient {i}: {a} vs {b}");
        if labels[i % 24] == ce_op::IGNORE_INDEX {
            assert_eq!(*a, 0.0, "ignored cell {} has a gradient", i % 24);
        }
    }
    // All ignored: zero loss, zero gradient, no NaN.
    let none = Tensor::full(ce_op::IGNORE_INDEX, (1, 4, 6), &Device::Cpu).unwrap();
    let l = loss::pixel_cross_entropy(&x, &none)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert_eq!(l, 0.0);
}

#[test]
fn fused_cross_entropy_rejects_bad_targets() {
    let x = rand_tensor(&[1, 3, 2, 2], 51, DType::F32);
    let dev = &Device::Cpu;
    let out_of_range = Tensor::from_vec(vec![0u32, 1, 2, 3], (1, 2, 2), dev).unwrap();
    assert!(ce_op::pixel_cross_entropy_fused(&x, &out_of_range).is_err());
    let too_big = Tensor::from_vec(vec![0i64, 7, 2, 1], (1, 2, 2), dev).unwrap();
    assert!(ce_op::pixel_cross_entropy_fused(&x, &too_big).is_err());
    let wrong_shape = Tensor::from_vec(vec![0u32, 1, 2], (1, 3, 1), dev).unwrap();
    assert!(ce_op::pixel_cross_entropy_fused(&x, &wrong_shape).is_err());
    let float_target = Tensor::from_vec(vec![0f32, 1., 2., 1.], (1, 2, 2), dev).unwrap();
    assert!(ce_op::pixel_cross_entropy_fused(&x, &float_target).is_err());
}

#[test]
fn conv2d_skips_the_input_gradient_of_plain_tensors() {
    let x = rand_tensor(&[1, 2, 5, 5], 1, DType::F32);
    let w = Var::from_tensor(&rand_tensor(&[3, 2, 3, 3], 2, DType::F32)).unwrap();
    let y = conv2d(&x, w.as_tensor(), None, 1, 1).unwrap();
    let grads = y.sum_all().unwrap().backward().unwrap();
    assert!(grads.get(&x).is_none());
    assert!(grads.get(w.as_tensor()).is_some());
}

#[test]
fn conv2d_rejects_mismatched_shapes() {
    let x = rand_tensor(&[1, 2, 5, 5], 1, DType::F32);
    assert!(conv2d(&x, &rand_tensor(&[3, 4, 3, 3], 2, DType::F32), None, 1, 1).is_err());
    assert!(conv2d(&x, &rand_tensor(&[3, 2, 9, 9], 2, DType::F32), None, 1, 1).is_err());
    assert!(
        conv2d(
            &x,
            &rand_tensor(&[3, 2, 3, 3], 2, DType::F32),
            Some(&rand_tensor(&[2], 3, DType::F32)),
            1,
            1
        )
        .is_err()
    );
    assert!(conv2d(&x, &rand_tensor(&[3, 2, 3, 3], 2, DType::U8), None, 1, 1).is_err());
}

/// The correct 2×2 max-pool through stock ops (reshape + two max reductions).
fn stock_max_pool(x: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    x.reshape((b, c, h / 2, 2, w / 2, 2))?.max(5)?.max(3)
}

#[test]
fn max_pool_gradient_is_one_at_the_argmax() {
    let x = rand_tensor(&[2, 3, 4, 6], 4, DType::F64);
    check_gradients(
        &|t: &[Tensor]| max_pool2x2(&t[0]),
        std::slice::from_ref(&x),
        5,
    );
    check_against_stock(
        &|t: &[Tensor]| max_pool2x2(&t[0]),
        &|t: &[Tensor]| stock_max_pool(&t[0]),
        std::slice::from_ref(&x),
        1e-12,
    );
    let y = max_pool2x2(&x).unwrap();
    assert_close(
        &y,
        &x.max_pool2d(2).unwrap(),
        0.0,
        "forward vs candle max_pool2d",
    );
    // Each window sends exactly one unit of gradient back.
    let v = Var::from_tensor(&x).unwrap();
    let g = max_pool2x2(v.as_tensor())
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    let g = g
        .get(v.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f64>()
        .unwrap();
    assert_eq!(g.iter().filter(|&&v| v == 1.0).count(), 2 * 3 * 2 * 3);
    assert_eq!(
        g.iter().filter(|&&v| v == 0.0).count(),
        2 * 3 * 4 * 6 - 2 * 3 * 2 * 3
    );
}

#[test]
fn max_pool_drops_odd_edges_like_pytorch() {
    let x = rand_tensor(&[1, 2, 5, 3], 8, DType::F32);
    let y = max_pool2x2(&x).unwrap();
    assert_eq!(y.dims(), &[1, 2, 2, 1]);
    assert_close(&y, &x.max_pool2d(2).unwrap(), 0.0, "odd sizes");
}

#[test]
fn upsample_equals_stock_and_has_correct_gradients() {
    let x = rand_tensor(&[2, 3, 3, 5], 9, DType::F64);
    check_gradients(
        &|t: &[Tensor]| upsample_nearest2x(&t[0]),
        std::slice::from_ref(&x),
        6,
    );
    check_against_stock(
        &|t: &[Tensor]| upsample_nearest2x(&t[0]),
        &|t: &[Tensor]| t[0].upsample_nearest2d(6, 10),
        &[x],
        1e-12,
    );
}

#[test]
fn relu_and_add_relu_match_stock() {
    let a = rand_tensor(&[2, 3, 4, 4], 10, DType::F64);
    let b = rand_tensor(&[2, 3, 4, 4], 11, DType::F64);
    check_gradients(
        &|t: &[Tensor]| add_relu(&t[0], &t[1]),
        &[a.clone(), b.clone()],
        3,
    );
    check_gradients(&|t: &[Tensor]| relu(&t[0]), std::slice::from_ref(&a), 3);
    check_against_stock(
        &|t: &[Tensor]| add_relu(&t[0], &t[1]),
        &|t: &[Tensor]| (&t[0] + &t[1])?.relu(),
        &[a.clone(), b],
        1e-12,
    );
    check_against_stock(
        &|t: &[Tensor]| relu(&t[0]),
        &|t: &[Tensor]| t[0].relu(),
        &[a],
        1e-12,
    );
}

/// Training-mode batch norm through stock candle ops (what `candle_nn::BatchNorm` computes).
fn stock_batch_norm(x: &Tensor, g: &Tensor, b: &Tensor, relu: bool) -> Result<Tensor> {
    let c = x.dim(1)?;
    let xt = x.transpose(0, 1)?.flatten_from(1)?;
    let mean = xt.mean_keepdim(1)?;
    let xc = xt.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(1)?;
    let y = xc
        .broadcast_div(&(var + 1e-5)?.sqrt()?)?
        .broadcast_mul(&g.reshape((c, 1))?)?
        .broadcast_add(&b.reshape((c, 1))?)?;
    let dims = x.transpose(0, 1)?.dims().to_vec();
    let y = y.reshape(dims)?.transpose(0, 1)?;
    if relu { y.relu() } else { Ok(y) }
}

#[test]
fn batch_norm_gradients_match_finite_differences_and_stock() {
    let x = rand_tensor(&[3, 2, 3, 4], 12, DType::F64);
    let g = (rand_tensor(&[2], 13, DType::F64) + 1.5).unwrap();
    let b = rand_tensor(&[2], 14, DType::F64);
    for relu in [false, true] {
        let fast = move |t: &[Tensor]| Ok(batch_norm(&t[0], &t[1], &t[2], None, 1e-5, relu)?.0);
        let stock = move |t: &[Tensor]| stock_batch_norm(&t[0], &t[1], &t[2], relu);
        check_gradients(&fast, &[x.clone(), g.clone(), b.clone()], 15);
        check_against_stock(&fast, &stock, &[x.clone(), g.clone(), b.clone()], 1e-10);
    }
    // Large enough for the multi-threaded kernels.
    let xl = rand_tensor(&[2, 4, 64, 64], 18, DType::F64);
    let (gl, bl) = (
        rand_tensor(&[4], 19, DType::F64),
        rand_tensor(&[4], 20, DType::F64),
    );
    let fast = |t: &[Tensor]| Ok(batch_norm(&t[0], &t[1], &t[2], None, 1e-5, true)?.0);
    let stock = |t: &[Tensor]| stock_batch_norm(&t[0], &t[1], &t[2], true);
    check_against_stock(&fast, &stock, &[xl, gl, bl], 1e-9);
    // Eval mode: fixed statistics.
    let stats = BnStats {
        mean: vec![0.3, -0.2],
        var: vec![0.5, 2.0],
        count: 36,
    };
    let fast =
        move |t: &[Tensor]| Ok(batch_norm(&t[0], &t[1], &t[2], Some(stats.clone()), 1e-5, true)?.0);
    check_gradients(&fast, &[x, g, b], 16);
}

#[test]
fn batch_norm_returns_the_batch_statistics() {
    let x = rand_tensor(&[4, 3, 5, 5], 17, DType::F32);
    let (_, st) = batch_norm(
        &x,
        &Tensor::ones(3, DType::F32, &Device::Cpu).unwrap(),
        &Tensor::zeros(3, DType::F32, &Device::Cpu).unwrap(),
        None,
        1e-5,
        false,
    )
    .unwrap();
    let xt = x
        .to_dtype(DType::F64)
        .unwrap()
        .transpose(0, 1)
        .unwrap()
        .flatten_from(1)
        .unwrap();
    let mean: Vec<f64> = xt.mean(D::Minus1).unwrap().to_vec1().unwrap();
    let var: Vec<f64> = xt
        .broadcast_sub(&xt.mean_keepdim(1).unwrap())
        .unwrap()
        .sqr()
        .unwrap()
        .mean(1)
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(st.count, 100);
    for c in 0..3 {
        assert!((st.mean[c] - mean[c]).abs() < 1e-6 && (st.var[c] - var[c]).abs() < 1e-6);
    }
}

#[test]
fn conv2d_direct_kernels_equal_the_im2col_path_at_every_simd_level() {
    use crate::mapping::simd::{Level, capped};
    use direct_conv::without_direct;
    // (batch, c_in, c_out, h, w, kernel, stride, padding): the 7×7/2 stem shape, channel
    // counts that leave partial register tiles (9, 5), non-square maps, 5×5 and strided 3×3.
    let cases = [
        (2, 5, 16, 20, 20, 7, 2, 3),
        (2, 6, 9, 13, 11, 3, 1, 1),
        (1, 3, 5, 9, 12, 5, 1, 2),
        (3, 4, 20, 10, 9, 3, 2, 1),
        (1, 2, 31, 7, 7, 3, 1, 0),
    ];
    for (i, &(batch, c_in, c_out, h, w, k, stride, padding)) in cases.iter().enumerate() {
        let seed = 100 + 10 * i as u64;
        let x = rand_tensor(&[batch, c_in, h, w], seed, DType::F32);
        let wt = rand_tensor(&[c_out, c_in, k, k], seed + 1, DType::F32);
        let b = rand_tensor(&[c_out], seed + 2, DType::F32);
        let f = move |t: &[Tensor]| conv2d(&t[0], &t[1], Some(&t[2]), stride, padding);
        let inputs = [x, wt, b];
        let reference = without_direct(|| {
            let (_, g) = loss_and_grads(&f, &inputs, 9);
            (f(&inputs).unwrap(), g)
        });
        for level in [Level::Baseline, Level::Avx2, Level::Avx512] {
            capped(level, || {
                let y = f(&inputs).unwrap();
                assert_close(
                    &y,
                    &reference.0,
                    1e-5,
                    &format!("case {i} {level:?} forward"),
                );
                let (_, g) = loss_and_grads(&f, &inputs, 9);
                for (j, (a, r)) in g.iter().zip(&reference.1).enumerate() {
                    assert_close(a, r, 1e-5, &format!("case {i} {level:?} gradient {j}"));
                }
            });
        }
    }
}

#[test]
fn conv2d_non_square_kernels_equal_the_im2col_path() {
    // A 3×5 kernel with padding 1 on f32 with few output channels: the direct forward and
    // weight gradient, and the im2col input gradient (the direct one needs a square kernel).
    let x = rand_tensor(&[2, 3, 9, 11], 40, DType::F32);
    let w = rand_tensor(&[4, 3, 3, 5], 41, DType::F32);
    let f = |t: &[Tensor]| conv2d(&t[0], &t[1], None, 1, 1);
    let inputs = [x, w];
    let (_, want) = direct_conv::without_direct(|| loss_and_grads(&f, &inputs, 3));
    let (_, got) = loss_and_grads(&f, &inputs, 3);
    for (i, (a, b)) in got.iter().zip(&want).enumerate() {
        assert_close(a, b, 1e-5, &format!("gradient of input {i}"));
    }
}
