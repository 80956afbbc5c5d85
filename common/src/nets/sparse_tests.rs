//! The exact sparse input layers against the dense reference: values and weight gradients on
//! random structured inputs (every part: entries, constants, shared planes, a dense block),
//! at every SIMD level, and whole networks on either path.

use std::sync::Arc;

use candle_core::{DType, Device, Tensor, Var};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::layers::conv_input;
use super::sparse_input::{NetInput, SparseInput};
use super::{ConvBackend, NormMode, ResUNet, ResUNetConfig, conv2d};
use crate::mapping::simd::{Level, capped};

/// A random structured input: up to `k` entries a pixel (some pixels empty), a constant
/// channel in some samples, and (when `shared`) two shared planes.
fn random_input(
    seed: u64,
    batch: usize,
    channels: usize,
    h: usize,
    w: usize,
    k: usize,
    shared: bool,
) -> SparseInput {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut x = SparseInput::new(batch, channels, h, w, k).unwrap();
    for b in 0..batch {
        for i in 0..h * w {
            let m = rng.random_range(0..=k);
            for _ in 0..m {
                let c = rng.random_range(0..channels);
                x.push(b, i, c, rng.random_range(-1.0f32..1.0)).unwrap();
            }
        }
        if rng.random_bool(0.7) {
            let c = rng.random_range(0..channels);
            x.push_constant(b, c, rng.random_range(0.5f32..1.5))
                .unwrap();
        }
    }
    if shared {
        let p1: Vec<f32> = (0..h * w).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let p2: Vec<f32> = (0..h * w).map(|i| (i % 7) as f32 * 0.1).collect();
        x.set_shared(&[(channels - 1, &p1), (0, &p2)]).unwrap();
    }
    x
}

fn rand_tensor(dims: &[usize], seed: u64) -> Tensor {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n: usize = dims.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    Tensor::from_vec(v, dims, &Device::Cpu).unwrap()
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    assert_eq!(a.dims(), b.dims());
    let a: Vec<f32> = a.flatten_all().unwrap().to_vec1().unwrap();
    let b: Vec<f32> = b.flatten_all().unwrap().to_vec1().unwrap();
    a.iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Output, weight gradient and bias gradient of `Σ conv(x) · r` for one input path.
fn conv_and_grads(
    x: &NetInput,
    w: &Tensor,
    bias: &Tensor,
    s: usize,
    p: usize,
    seed: u64,
) -> (Tensor, Tensor, Tensor) {
    let (wv, bv) = (
        Var::from_tensor(w).unwrap(),
        Var::from_tensor(bias).unwrap(),
    );
    let y = conv_input(x, wv.as_tensor(), Some(bv.as_tensor()), s, p, None).unwrap();
    let r = rand_tensor(y.dims(), seed);
    let g = (&y * r).unwrap().sum_all().unwrap().backward().unwrap();
    (
        y,
        g.get(wv.as_tensor()).unwrap().clone(),
        g.get(bv.as_tensor()).unwrap().clone(),
    )
}

/// Compare the structured path with the dense one on one random case.
#[allow(clippy::too_many_arguments)]
fn check_case(
    seed: u64,
    batch: usize,
    channels: usize,
    hw: (usize, usize),
    c_out: usize,
    kernel: usize,
    stride: usize,
    dense_block: bool,
) {
    let (h, w) = hw;
    let padding = kernel / 2;
    let sparse = random_input(seed, batch, channels, h, w, 3, true);
    let dense = dense_block.then(|| {
        let len = channels.min(3);
        (channels - len, rand_tensor(&[batch, len, h, w], seed ^ 5))
    });
    let x = NetInput::Structured {
        sparse: Arc::new(sparse),
        dense,
    };
    let xd = NetInput::Dense(x.to_dense().unwrap());
    let wt = rand_tensor(&[c_out, channels, kernel, kernel], seed ^ 1);
    let bias = rand_tensor(&[c_out], seed ^ 2);
    let (y_ref, dw_ref, db_ref) = conv_and_grads(&xd, &wt, &bias, stride, padding, seed ^ 3);
    for level in [Level::Avx512, Level::Avx2, Level::Baseline] {
        let (y, dw, db) = capped(level, || {
            conv_and_grads(&x, &wt, &bias, stride, padding, seed ^ 3)
        });
        let tol = |t: &Tensor| 1e-4 * (1.0 + max_abs(t));
        assert!(
            max_abs_diff(&y, &y_ref) <= tol(&y_ref),
            "{level:?}: values differ by {}",
            max_abs_diff(&y, &y_ref)
        );
        assert!(
            max_abs_diff(&dw, &dw_ref) <= tol(&dw_ref),
            "{level:?}: weight gradients differ by {}",
            max_abs_diff(&dw, &dw_ref)
        );
        assert!(
            max_abs_diff(&db, &db_ref) <= tol(&db_ref),
            "{level:?}: bias gradients differ"
        );
    }
}

fn max_abs(t: &Tensor) -> f32 {
    let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

#[test]
fn the_network_layers_shapes_equal_the_dense_convolution() {
    // The stem (7×7/2) and the last up block's input half (3×3/1) of the default and paper
    // presets' Q network at 32², with 16 and 32 output channels.
    check_case(1, 2, 87, (32, 32), 16, 7, 2, false);
    check_case(2, 2, 87, (32, 32), 16, 3, 1, false);
    check_case(3, 1, 87, (32, 32), 32, 7, 2, false);
    // The confidence network: 42 structured channels + a dense block.
    check_case(4, 2, 83, (32, 32), 16, 3, 1, true);
    // Wide enough for interior groups of every specialised walk of the AVX-512 gather (7×7/2
    // and 3×3/1, groups of 8 pixels × 16 channels and 4 × 32).
    check_case(5, 1, 87, (64, 64), 16, 7, 2, false);
    check_case(6, 1, 87, (32, 32), 32, 3, 1, false);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    #[test]
    fn sparse_conv_equals_dense_conv(
        seed in 0u64..1_000_000,
        batch in 1usize..4,
        channels in 1usize..12,
        h in 1usize..13,
        w in 1usize..13,
        c_out in 1usize..40,
        kernel in prop::sample::select(vec![1usize, 3, 5, 7]),
        stride in 1usize..3,
        dense_block in any::<bool>(),
    ) {
        prop_assume!(h + 2 * (kernel / 2) >= kernel && w + 2 * (kernel / 2) >= kernel);
        check_case(seed, batch, channels, (h, w), c_out, kernel, stride, dense_block);
    }
}

#[test]
fn to_dense_sums_entries_constants_and_shared_planes() {
    let mut x = SparseInput::new(2, 3, 2, 2, 2).unwrap();
    x.push(0, 1, 2, 0.5).unwrap();
    x.push(0, 1, 2, 0.25).unwrap();
    x.push(1, 3, 0, -1.0).unwrap();
    x.push(1, 3, 0, 0.0).unwrap(); // a zero is not stored: the pixel keeps a free slot
    x.push(1, 3, 1, 2.0).unwrap();
    x.push_constant(1, 1, 3.0).unwrap();
    x.set_shared(&[(0, &[1.0, 2.0, 3.0, 4.0])]).unwrap();
    let d = x.to_dense();
    let at = |b: usize, c: usize, i: usize| d[b * 12 + c * 4 + i];
    assert_eq!(at(0, 2, 1), 0.75);
    assert_eq!(at(0, 0, 2), 3.0);
    assert_eq!(at(1, 0, 3), 3.0);
    assert_eq!(at(1, 1, 3), 5.0);
    assert_eq!(at(1, 1, 0), 3.0);
    assert_eq!(at(0, 1, 0), 0.0);
    // Errors name what is wrong.
    let e = x.push(0, 1, 0, 1.0).unwrap_err().to_string();
    assert!(e.contains("already holds 2"), "{e}");
    let e = x.push(0, 0, 3, 1.0).unwrap_err().to_string();
    assert!(e.contains("channel 3 outside 0..3"), "{e}");
    let e = x.push(2, 0, 0, 1.0).unwrap_err().to_string();
    assert!(e.contains("sample 2"), "{e}");
    let e = x.set_shared(&[(0, &[1.0])]).unwrap_err().to_string();
    assert!(e.contains("1 values (expected 4)"), "{e}");
    let e = x.clone().with_channels(2).unwrap_err().to_string();
    assert!(e.contains("2 channels"), "{e}");
    let wide = x.clone().with_channels(5).unwrap();
    assert_eq!(wide.to_dense().len(), 2 * 5 * 4);
    // A weight of the wrong channel count is refused by the op.
    let wt = rand_tensor(&[4, 2, 1, 1], 0);
    let e = super::sparse_conv2d(&Arc::new(x), &wt, 1, 0, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("2 input channels, the input 3"), "{e}");
}

/// Every variable's gradient of `Σ net(x) · r`, by name.
fn net_grads(
    net: &ResUNet,
    vm: &candle_nn::VarMap,
    x: &NetInput,
    mode: NormMode,
) -> (Tensor, Vec<(String, Tensor)>) {
    let y = net.forward_input(x, mode).unwrap();
    let r = rand_tensor(y.dims(), 77);
    let g = (&y * r).unwrap().sum_all().unwrap().backward().unwrap();
    let data = vm.data().lock().unwrap();
    let mut out: Vec<(String, Tensor)> = data
        .iter()
        .filter_map(|(k, v)| g.get(v.as_tensor()).map(|t| (k.clone(), t.clone())))
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    (y, out)
}

#[test]
fn a_whole_q_network_is_the_same_function_on_either_path() {
    let cfg = ResUNetConfig::q(super::Preset::Default, ConvBackend::Fast);
    let vm = candle_nn::VarMap::new();
    let vb = candle_nn::VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let net = ResUNet::new(&cfg, vb).unwrap();
    // Seeded weights: with a draw of the global generator, rounding (the two paths sum in
    // another order) can flip a near-tie of the max-pool and send a gradient elsewhere.
    super::init::reinit_seeded(&vm, 3).unwrap();
    let mut sparse = random_input(9, 2, cfg.in_channels, 32, 32, 6, true);
    sparse.push_constant(0, 50, 1.0).unwrap();
    let x = NetInput::Structured {
        sparse: Arc::new(sparse),
        dense: None,
    };
    let xd = NetInput::Dense(x.to_dense().unwrap());
    let (y, g) = net_grads(&net, &vm, &x, NormMode::PerSample);
    let (y_ref, g_ref) = net_grads(&net, &vm, &xd, NormMode::PerSample);
    assert!(max_abs_diff(&y, &y_ref) <= 1e-4 * (1.0 + max_abs(&y_ref)));
    assert_eq!(g.len(), g_ref.len());
    for ((name, a), (_, b)) in g.iter().zip(&g_ref) {
        let d = max_abs_diff(a, b);
        assert!(
            d <= 1e-4 * (1.0 + max_abs(b)),
            "{name}: gradients differ by {d}"
        );
    }
    // The stock backend reads the structured input through its dense expansion.
    let stock = ResUNet::new(
        &ResUNetConfig {
            backend: ConvBackend::Candle,
            ..cfg
        },
        candle_nn::VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu),
    )
    .unwrap();
    let ys = stock.forward_input(&x, NormMode::PerSample).unwrap();
    assert!(max_abs_diff(&ys, &y_ref) <= 1e-3 * (1.0 + max_abs(&y_ref)));
    // And the plain dense convolution agrees with the structured stem on its own.
    let w = rand_tensor(&[16, cfg.in_channels, 7, 7], 4);
    let a = conv_input(&x, &w, None, 2, 3, None).unwrap();
    let b = conv2d(&x.to_dense().unwrap(), &w, None, 2, 3).unwrap();
    assert!(max_abs_diff(&a, &b) <= 1e-4 * (1.0 + max_abs(&b)));
}

#[test]
fn a_layer_cache_never_serves_results_of_old_weights() {
    let cache = super::SparseCache::default();
    let x = NetInput::Structured {
        sparse: Arc::new(random_input(21, 2, 10, 12, 12, 3, true)),
        dense: None,
    };
    let xd = x.to_dense().unwrap();
    let w = Var::from_tensor(&rand_tensor(&[16, 10, 3, 3], 1)).unwrap();
    for step in 0..3u64 {
        // Twice with the same weight (the second from the cache), then a changed weight.
        for _ in 0..2 {
            let a = conv_input(&x, w.as_tensor(), None, 1, 1, Some(&cache)).unwrap();
            let b = conv2d(&xd, w.as_tensor(), None, 1, 1).unwrap();
            assert!(
                max_abs_diff(&a, &b) <= 1e-4 * (1.0 + max_abs(&b)),
                "step {step}"
            );
        }
        w.set(&rand_tensor(&[16, 10, 3, 3], 100 + step)).unwrap();
    }
    // Other shared planes with the same weight.
    let y = NetInput::Structured {
        sparse: Arc::new(random_input(22, 1, 10, 12, 12, 3, true)),
        dense: None,
    };
    let a = conv_input(&y, w.as_tensor(), None, 1, 1, Some(&cache)).unwrap();
    let b = conv2d(&y.to_dense().unwrap(), w.as_tensor(), None, 1, 1).unwrap();
    assert!(max_abs_diff(&a, &b) <= 1e-4 * (1.0 + max_abs(&b)));
}

/// `push_plane` is `push` at every pixel: the same entries (zeros skipped), and the same
/// errors for a channel outside the input or a full pixel.
#[test]
fn a_pushed_plane_equals_pushing_each_pixel() {
    let (h, w) = (3, 4);
    let chans: Vec<u8> = (0..12).map(|i| (i * 5 % 7) as u8).collect();
    let vals: Vec<f32> = (0..12)
        .map(|i| if i % 4 == 0 { 0.0 } else { i as f32 * 0.5 })
        .collect();
    let mut a = SparseInput::new(2, 10, h, w, 2).unwrap();
    let mut b = a.clone();
    a.push(1, 5, 9, 1.0).unwrap();
    b.push(1, 5, 9, 1.0).unwrap();
    a.push_plane(1, 3, &chans, &vals).unwrap();
    for i in 0..h * w {
        b.push(1, i, 3 + usize::from(chans[i]), vals[i]).unwrap();
    }
    assert_eq!(a, b);
    assert_eq!(a.to_dense(), b.to_dense());
    // Pixel 5 is now full (two entries): a third is refused, naming it.
    let e = a
        .push_plane(1, 0, &chans, &[1.0; 12])
        .unwrap_err()
        .to_string();
    assert!(e.contains("pixel 5 already holds 2"), "{e}");
    let e = b.push_plane(0, 4, &chans, &vals).unwrap_err().to_string();
    assert!(e.contains("channel 10 outside 0..10"), "{e}");
    let e = b.push_plane(2, 0, &chans, &vals).unwrap_err().to_string();
    assert!(e.contains("sample 2"), "{e}");
}
