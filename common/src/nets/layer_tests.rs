//! The layers and the reference network give the same results on both backends.

use candle_core::{DType, Device, ModuleT, Tensor};
use candle_nn::{VarBuilder, VarMap};

use super::*;

fn rand(dims: &[usize], seed: u64) -> Tensor {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let v: Vec<f32> = (0..dims.iter().product::<usize>())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    Tensor::from_vec(v, dims, &Device::Cpu).unwrap()
}

/// Build the network on both backends with identical variables.
fn twin_nets(in_c: usize, out_c: usize) -> [(ResUNet, VarMap); 2] {
    let mk = |backend| {
        let vm = VarMap::new();
        let cfg = ResUNetConfig {
            in_channels: in_c,
            out_channels: out_c,
            widths: [4, 6, 8, 8],
            backend,
        };
        (
            ResUNet::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap(),
            vm,
        )
    };
    let (fast, vf) = mk(ConvBackend::Fast);
    // Seeded, so the weights do not depend on which tests drew from candle's global generator
    // first (the gradient tolerance below holds for these weights, not for every draw).
    super::init::reinit_seeded(&vf, 11).unwrap();
    let (stock, vs) = mk(ConvBackend::Candle);
    let src = vf.data().lock().unwrap();
    for (name, var) in vs.data().lock().unwrap().iter() {
        var.set(
            src.get(name)
                .unwrap_or_else(|| panic!("{name} missing on the fast side")),
        )
        .unwrap();
    }
    drop(src);
    [(fast, vf), (stock, vs)]
}

fn max_rel_diff(a: &Tensor, b: &Tensor) -> f32 {
    let d = (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    let m = b
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    d / (1.0 + m)
}

#[test]
fn res_unet_trains_identically_on_both_backends() {
    let [(fast, vf), (stock, vs)] = twin_nets(5, 3);
    assert_eq!(
        vf.data()
            .lock()
            .unwrap()
            .keys()
            .collect::<std::collections::BTreeSet<_>>(),
        vs.data()
            .lock()
            .unwrap()
            .keys()
            .collect::<std::collections::BTreeSet<_>>(),
        "both backends name the same variables"
    );
    let x = rand(&[2, 5, 32, 32], 1);
    let r = rand(&[2, 3, 32, 32], 2);
    let yf = fast.forward_t(&x, true).unwrap();
    let ys = stock.forward_t(&x, true).unwrap();
    assert_eq!(yf.dims(), &[2, 3, 32, 32]);
    assert!(max_rel_diff(&yf, &ys) < 1e-4, "train forward differs");
    let gf = (&yf * &r).unwrap().sum_all().unwrap().backward().unwrap();
    let gs = (&ys * &r).unwrap().sum_all().unwrap().backward().unwrap();
    let (df, ds) = (vf.data().lock().unwrap(), vs.data().lock().unwrap());
    let mut checked = 0;
    for (name, var) in df.iter() {
        let other = &ds[name];
        if name.contains("running") {
            // Updated by the forward on both sides, identically.
            assert!(
                max_rel_diff(var.as_tensor(), other.as_tensor()) < 1e-5,
                "{name}"
            );
            continue;
        }
        let (a, b) = (gf.get(var.as_tensor()), gs.get(other.as_tensor()));
        let (a, b) = (
            a.unwrap_or_else(|| panic!("no fast gradient for {name}")),
            b.unwrap(),
        );
        assert!(
            max_rel_diff(a, b) < 2e-3,
            "gradient of {name} differs: {}",
            max_rel_diff(a, b)
        );
        checked += 1;
    }
    assert!(checked > 40);
    drop((df, ds));
    // Eval mode uses the (updated) running statistics on both sides.
    let ef = fast.forward(&x).unwrap();
    let es = stock.forward_t(&x, false).unwrap();
    assert!(max_rel_diff(&ef, &es) < 1e-4, "eval forward differs");
    assert!(
        max_rel_diff(&ef, &yf) > 1e-3,
        "eval must not use batch statistics"
    );
}

/// Per-sample normalisation of a batch is each sample run alone in training mode: the same
/// values and the same gradients (summed over the samples), on both backends, and the
/// running statistics stay as they were.
#[test]
fn per_sample_norm_equals_each_sample_alone() {
    for (net, vm) in twin_nets(5, 2) {
        let x = rand(&[3, 5, 32, 32], 7);
        let r = rand(&[3, 2, 32, 32], 8);
        let running = |vm: &VarMap| -> Vec<Vec<f32>> {
            let d = vm.data().lock().unwrap();
            let mut keys: Vec<_> = d.keys().filter(|k| k.contains("running")).collect();
            keys.sort();
            keys.iter()
                .map(|k| d[*k].as_tensor().to_vec1::<f32>().unwrap())
                .collect()
        };
        let before = running(&vm);
        let batched = net.forward_mode(&x, NormMode::PerSample).unwrap();
        assert_eq!(
            running(&vm),
            before,
            "per-sample mode must not touch running statistics"
        );
        let alone: Vec<Tensor> = (0..3)
            .map(|i| {
                net.forward_mode(&x.narrow(0, i, 1).unwrap(), NormMode::Batch)
                    .unwrap()
            })
            .collect();
        let alone = Tensor::cat(&alone, 0).unwrap();
        assert!(max_rel_diff(&batched, &alone) < 1e-4, "forward differs");
        // A batch norm over the batch would differ: the test can tell the modes apart.
        let whole = net.forward_mode(&x, NormMode::Batch).unwrap();
        assert!(max_rel_diff(&whole, &alone) > 1e-3);
        let gb = (&batched * &r)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let ga = (&alone * &r)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let d = vm.data().lock().unwrap();
        let mut checked = 0;
        for (name, var) in d.iter().filter(|(k, _)| !k.contains("running")) {
            let (a, b) = (
                gb.get(var.as_tensor()).unwrap(),
                ga.get(var.as_tensor()).unwrap(),
            );
            assert!(
                max_rel_diff(a, b) < 2e-3,
                "gradient of {name}: {}",
                max_rel_diff(a, b)
            );
            checked += 1;
        }
        assert!(checked > 40);
    }
}

#[test]
fn res_unet_rejects_bad_inputs_and_configs() {
    let [(fast, _), _] = twin_nets(5, 3);
    assert!(
        fast.forward(&rand(&[1, 5, 48, 32], 3)).is_err(),
        "48 is not a multiple of 32"
    );
    assert!(
        fast.forward(&rand(&[1, 4, 32, 32], 3)).is_err(),
        "wrong channel count"
    );
    let vm = VarMap::new();
    let cfg = ResUNetConfig {
        in_channels: 0,
        out_channels: 1,
        widths: [4, 4, 4, 4],
        backend: ConvBackend::Fast,
    };
    assert!(ResUNet::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).is_err());
}

#[test]
fn presets_and_reference_configs() {
    let c = ResUNetConfig::completion(Preset::Default, ConvBackend::Fast);
    assert_eq!(
        (c.in_channels, c.out_channels, c.widths),
        (42, 41, [16, 32, 64, 64])
    );
    let q = ResUNetConfig::q(Preset::Paper, ConvBackend::Candle);
    assert_eq!(
        (q.in_channels, q.out_channels, q.widths),
        (87, 1, [32, 64, 128, 128])
    );
    // The paper preset has the 1.15 M parameters of the measured reference network.
    let vm = VarMap::new();
    let cfg = ResUNetConfig::completion(Preset::Paper, ConvBackend::Fast);
    ResUNet::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
    let params: usize = vm
        .data()
        .lock()
        .unwrap()
        .iter()
        .filter(|(n, _)| !n.contains("running"))
        .map(|(_, v)| v.elem_count())
        .sum();
    assert!(
        (1_100_000..1_200_000).contains(&params),
        "{params} parameters"
    );
    assert_eq!("fast".parse::<ConvBackend>(), Ok(ConvBackend::Fast));
    assert!("gpu".parse::<ConvBackend>().is_err());
    assert_eq!("paper".parse::<Preset>(), Ok(Preset::Paper));
}

#[test]
fn pixel_losses_pick_the_right_entries() {
    let logits = rand(&[2, 4, 3, 3], 4);
    let target = Tensor::from_vec(
        (0..18u32).map(|i| i % 4).collect::<Vec<_>>(),
        (2, 3, 3),
        &Device::Cpu,
    )
    .unwrap();
    let ce = loss::pixel_cross_entropy(&logits, &target)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    let lv: Vec<f32> = logits.flatten_all().unwrap().to_vec1().unwrap();
    let mut want = 0.0;
    for b in 0..2 {
        for p in 0..9 {
            let z: Vec<f32> = (0..4).map(|c| lv[(b * 4 + c) * 9 + p]).collect();
            let lse = z.iter().map(|v| v.exp()).sum::<f32>().ln();
            want += lse - z[(b * 9 + p) % 4];
        }
    }
    assert!((ce - want / 18.0).abs() < 1e-5);
    let q = rand(&[2, 1, 3, 3], 5);
    let a = Tensor::new(&[4u32, 8], &Device::Cpu).unwrap();
    let qa: Vec<f32> = loss::pixel_q_values(&q, &a).unwrap().to_vec1().unwrap();
    let qv: Vec<f32> = q.flatten_all().unwrap().to_vec1().unwrap();
    assert_eq!(qa, vec![qv[4], qv[9 + 8]]);
    assert!(loss::pixel_cross_entropy(&logits, &a).is_err());
}
