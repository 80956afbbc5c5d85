//! Tests of [`super`] (the completion networks, their input encodings and checkpoints).

use super::*;

/// Rewrite one metadata key of a checkpoint file in place.
fn rewrite_metadata(path: &Path, key: &str, value: &str) {
    let mut ck = checkpoint::read(path).unwrap();
    ck.metadata.insert(key.into(), value.into());
    let tensors: BTreeMap<String, Tensor> = ck.tensors.into_iter().collect();
    checkpoint::save(path, &tensors, &ck.metadata).unwrap();
}

fn cfg() -> CompletionConfig {
    CompletionConfig {
        preset: Preset::Default,
        cells: 32,
        backend: ConvBackend::Fast,
    }
}

/// Observed cells become the one-hot of their label with confidence 1; unobserved cells
/// keep what the networks said; every compiled SIMD level gives the same result.
#[test]
fn observed_cells_are_kept_as_observed_at_every_simd_level() {
    use crate::mapping::simd::{Level, capped};
    let (batch, cells) = (2, 5);
    let n = cells * cells;
    let labels: Vec<u8> = (0..batch * n)
        .map(|i| {
            if i % 3 == 0 {
                UNKNOWN_CHANNEL as u8
            } else {
                (i * 7 % 40) as u8
            }
        })
        .collect();
    let raw = CompletionOutput {
        batch,
        cells,
        probs: (0..batch * NUM_CHANNELS * n)
            .map(|i| (i % 97) as f32 / 97.0)
            .collect(),
        confidence: (0..batch * n).map(|i| (i % 13) as f32 / 13.0).collect(),
    };
    let mut best = raw.clone();
    keep_observed(&mut best, &labels);
    for b in 0..batch {
        for i in 0..n {
            let l = usize::from(labels[b * n + i]);
            let conf = best.confidence[b * n + i];
            for c in 0..NUM_CHANNELS {
                let at = (b * NUM_CHANNELS + c) * n + i;
                let want = match l {
                    UNKNOWN_CHANNEL => raw.probs[at],
                    _ => f32::from(u8::from(l == c)),
                };
                assert_eq!(best.probs[at], want, "map {b} cell {i} channel {c}");
            }
            let want = if l == UNKNOWN_CHANNEL {
                raw.confidence[b * n + i]
            } else {
                1.0
            };
            assert_eq!(conf, want, "map {b} cell {i}");
        }
    }
    for level in [Level::Avx2, Level::Baseline] {
        let mut o = raw.clone();
        capped(level, || keep_observed(&mut o, &labels));
        assert_eq!(
            (o.probs, o.confidence),
            (best.probs.clone(), best.confidence.clone())
        );
    }
}

#[test]
fn encoding_is_one_hot_plus_observed_mask() {
    let mut labels = vec![UNKNOWN_CHANNEL as u8; 2 * 32 * 32];
    labels[5] = 3;
    labels[1024 + 7] = 0;
    let x = encode_observed(&labels, 2, 32, &Device::Cpu).unwrap();
    let f = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let n = 1024;
    let at = |b: usize, c: usize, i: usize| f[b * 42 * n + c * n + i];
    assert_eq!(at(0, 3, 5), 1.0);
    assert_eq!(at(0, 41, 5), 1.0);
    assert_eq!(at(0, 40, 5), 0.0);
    assert_eq!(at(0, 40, 6), 1.0);
    assert_eq!(at(0, 41, 6), 0.0);
    assert_eq!(at(1, 0, 7), 1.0);
    assert_eq!(f.iter().sum::<f32>(), (2 * n + 2) as f32);
    // The structured encoding stands for the same tensor, bit for bit.
    let sparse = encode_observed_sparse(&labels, 2, 32, 42).unwrap();
    assert_eq!(sparse.to_dense(), f);
    labels[9] = 41;
    let err = encode_observed_sparse(&labels, 2, 32, 42)
        .unwrap_err()
        .to_string();
    assert!(err.contains("label 41"), "{err}");
    let err = encode_observed(&labels, 2, 32, &Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(err.contains("label 41"), "{err}");
    assert!(encode_observed(&labels[..100], 2, 32, &Device::Cpu).is_err());
}

/// The committed weights give the same completions and confidences on the exact sparse
/// input path as on the dense reference, on real partial maps (the training data's
/// inputs of test-split houses).
#[test]
fn the_committed_weights_give_the_same_maps_on_both_input_paths() {
    for file in [
        "completion-default.safetensors",
        "completion-default-softmax.safetensors",
    ] {
        let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights");
        same_maps_on_both_paths(&weights.join(file));
    }
}

fn same_maps_on_both_paths(path: &Path) {
    let ccfg = CompletionConfig {
        preset: Preset::Default,
        cells: 64,
        backend: ConvBackend::Fast,
    };
    let (mut nets, _) = CompletionNets::load(&ccfg, path).unwrap();
    let mut dcfg = crate::dataset::generate::DatagenConfig::new("default", 2, 2).unwrap();
    dcfg.split = "test".into();
    dcfg.seed = 11;
    let samples = crate::dataset::generate::shard_samples(&dcfg, 0).unwrap();
    let labels: Vec<u8> = samples
        .iter()
        .flat_map(|s| [s.inputs[0].clone(), s.inputs[3].clone()])
        .flatten()
        .collect();
    let batch = labels.len() / (64 * 64);
    let fast = nets.complete(&labels, batch).unwrap();
    // Without the confidence network: the same completion to the bit, no confidence.
    for path in [InputPath::Sparse, InputPath::Dense] {
        nets.set_input_path(path);
        let full = nets.complete(&labels, batch).unwrap();
        let only = nets.complete_without_confidence(&labels, batch).unwrap();
        assert_eq!(only.probs, full.probs, "{path:?}");
        for (i, (&c, &l)) in only.confidence.iter().zip(&labels).enumerate() {
            let observed = usize::from(l) != UNKNOWN_CHANNEL;
            assert!(
                if observed { c == 1.0 } else { c.is_nan() },
                "cell {i}: {c}"
            );
        }
    }
    nets.set_input_path(InputPath::Dense);
    let dense = nets.complete(&labels, batch).unwrap();
    let worst = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max)
    };
    assert!(
        worst(&fast.probs, &dense.probs) < 1e-4,
        "{}",
        worst(&fast.probs, &dense.probs)
    );
    assert!(worst(&fast.confidence, &dense.confidence) < 1e-4);
    // The arg-max map is the same wherever the top two classes are not within 1e-4.
    let (lf, ld) = (fast.labels(), dense.labels());
    let n = 64 * 64;
    for (i, (a, b)) in lf.iter().zip(&ld).enumerate() {
        if a != b {
            let (bi, ci) = (i / n, i % n);
            let p = |l: u8| dense.probs[bi * NUM_CHANNELS * n + usize::from(l) * n + ci];
            assert!((p(*a) - p(*b)).abs() < 1e-4, "cell {i}: {a} vs {b}");
        }
    }
}

/// A top-4 confidence network: the same function on both input paths, and its kind
/// travels in the checkpoint's metadata (a file without the key reads the softmax).
#[test]
fn a_top4_confidence_network_is_exact_on_both_paths_and_saved_as_such() {
    let (mut nets, vm) = CompletionNets::init_seeded(&cfg(), 5).unwrap();
    nets.set_confidence_input(ConfidenceInput::Top4);
    let labels: Vec<u8> = (0..2 * 1024)
        .map(|i| if i % 5 == 0 { (i % 40) as u8 } else { 40 })
        .collect();
    let fast = nets.complete(&labels, 2).unwrap();
    let mut dense_nets = nets.clone();
    dense_nets.set_input_path(InputPath::Dense);
    let dense = dense_nets.complete(&labels, 2).unwrap();
    let worst = fast
        .confidence
        .iter()
        .zip(&dense.confidence)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(worst < 1e-5, "{worst}");
    // It differs from the same weights reading the full softmax.
    let mut soft = nets.clone();
    soft.set_confidence_input(ConfidenceInput::Softmax);
    assert_ne!(
        soft.complete(&labels, 2).unwrap().confidence,
        fast.confidence
    );
    let dir = std::env::temp_dir().join(format!("sscnav-top4-{}", std::process::id()));
    let path = dir.join("c.safetensors");
    nets.save(&vm, &path, &BTreeMap::new()).unwrap();
    let (back, _) = CompletionNets::load(&cfg(), &path).unwrap();
    assert_eq!(back.confidence_input(), ConfidenceInput::Top4);
    assert_eq!(
        back.complete(&labels, 2).unwrap().confidence,
        fast.confidence
    );
    rewrite_metadata(&path, CONFIDENCE_INPUT_KEY, "top5");
    let err = CompletionNets::load(&cfg(), &path)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("confidence_input") && err.contains("top5"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
    // The committed default reads the top 4; the paper-input weights carry no key.
    let c64 = CompletionConfig { cells: 64, ..cfg() };
    for (file, want) in [
        ("completion-default.safetensors", ConfidenceInput::Top4),
        (
            "completion-default-softmax.safetensors",
            ConfidenceInput::Softmax,
        ),
    ] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../weights")
            .join(file);
        let (w, _) = CompletionNets::load(&c64, &path).unwrap();
        assert_eq!(w.confidence_input(), want, "{file}");
    }
}

#[test]
fn save_load_round_trips_and_refuses_another_preset() {
    let dir = std::env::temp_dir().join(format!("sscnav-completion-{}", std::process::id()));
    let path = dir.join("c.safetensors");
    let (nets, vm) = CompletionNets::init(&cfg()).unwrap();
    nets.save(&vm, &path, &BTreeMap::new()).unwrap();
    let labels = vec![UNKNOWN_CHANNEL as u8; 1024];
    let a = nets.complete(&labels, 1).unwrap();
    let (back, _) = CompletionNets::load(&cfg(), &path).unwrap();
    let b = back.complete(&labels, 1).unwrap();
    assert_eq!(a.probs, b.probs);
    assert_eq!(a.confidence, b.confidence);
    assert!(a.confidence.iter().all(|&c| (0.0..=1.0).contains(&c)));
    let s: f32 = (0..41).map(|c| a.probs[c * 1024]).sum();
    assert!((s - 1.0).abs() < 1e-4);
    // Observed cells keep their observation with confidence 1.
    let mut obs = labels.clone();
    obs[3] = 7;
    let o = nets.complete(&obs, 1).unwrap();
    assert_eq!(o.labels()[3], 7);
    assert_eq!(o.probs[7 * 1024 + 3], 1.0);
    assert_eq!(o.confidence[3], 1.0);
    // Another map size: metadata mismatch naming the key.
    let other = CompletionConfig { cells: 64, ..cfg() };
    let err = CompletionNets::load(&other, &path)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("\"cells\"") && err.contains("c.safetensors"),
        "{err}"
    );
    // Another preset's widths: a shape error naming a tensor.
    let paper = CompletionConfig {
        preset: Preset::Paper,
        ..cfg()
    };
    let (pn, pvm) = CompletionNets::init(&paper).unwrap();
    pn.save(&pvm, &path, &BTreeMap::new()).unwrap();
    rewrite_metadata(&path, "preset", "default");
    let err = CompletionNets::load(&cfg(), &path)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("has shape") && err.contains("expected"),
        "{err}"
    );
    // Truncated file.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = CompletionNets::load(&cfg(), &path)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("not a valid safetensors"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
