use super::eval::{SegEvalOptions, evaluate};
use super::*;

fn opts(out: &Path, steps: u64) -> SegTrainOptions {
    SegTrainOptions {
        out: out.to_path_buf(),
        width: 40,
        height: 30,
        house_size: HouseSize::Default,
        backend: ConvBackend::Fast,
        steps,
        batch: 4,
        lr: 3e-3,
        seed: 11,
        eval_every: 3,
        checkpoint_every: 2,
        val_frames: 4,
        stop_after: None,
        class_weights: true,
        class_weight_power: 0.5,
    }
}

/// Rarer classes weigh more, the more so the larger the power; power 0 weighs all alike;
/// the frequency-weighted mean is 1.
#[test]
fn class_weights_follow_the_power_of_the_frequencies() {
    use sscnav_common::geom::Pose;
    use sscnav_common::render::{Camera, Frame};
    // Class 0 on 90 pixels, class 1 on 10, and 5 unlabelled.
    let mut labels = vec![0u8; 90];
    labels.extend([1u8; 10]);
    labels.extend([sscnav_common::segmentation::IGNORE_LABEL; 5]);
    let f = LabeledFrame {
        frame: Frame::new(&Camera::habitat(105, 1)),
        labels,
        house_seed: 0,
        pose: Pose::new(0.0, 0.0, 0.0),
    };
    let frames = [f];
    let mean = |w: &[f64]| 0.9 * w[0] + 0.1 * w[1];
    let half = class_weights(&frames, 0.5);
    let quarter = class_weights(&frames, 0.25);
    assert!((mean(&half) - 1.0).abs() < 1e-9 && (mean(&quarter) - 1.0).abs() < 1e-9);
    let ratio = |w: &[f64]| w[1] / w[0];
    assert!((ratio(&half) - ((0.9f64 + 1e-4) / (0.1 + 1e-4)).sqrt()).abs() < 1e-9);
    assert!(1.0 < ratio(&quarter) && ratio(&quarter) < ratio(&half));
    assert!(
        class_weights(&frames, 0.0)[..2]
            .iter()
            .all(|w| (w - 1.0).abs() < 1e-9)
    );
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sscnav-segtrain-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn a_resumed_run_ends_with_the_weights_of_an_uninterrupted_one() {
    let (a, b) = (tmp("whole"), tmp("pieces"));
    let whole = train(&opts(&a, 6)).unwrap();
    let mut o = opts(&b, 6);
    o.stop_after = Some(4);
    let ck = train(&o).unwrap();
    assert!(ck.ends_with("checkpoint.safetensors"), "{}", ck.display());
    assert!(!b.join("weights.safetensors").exists());
    let pieces = train(&o).unwrap();
    let (wa, wb) = (
        checkpoint::read(&whole).unwrap(),
        checkpoint::read(&pieces).unwrap(),
    );
    assert_eq!(wa.tensors.len(), wb.tensors.len());
    for (k, t) in &wa.tensors {
        let u = &wb.tensors[k];
        let d = (t - u).unwrap().abs().unwrap().max_all().unwrap();
        assert_eq!(d.to_scalar::<f32>().unwrap(), 0.0, "{k} differs");
    }
    // Each step is in metrics.jsonl once: train and val lines at steps 3 and 6.
    let text = std::fs::read_to_string(b.join("metrics.jsonl")).unwrap();
    let lines: Vec<SegMetricsLine> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let steps: Vec<(u64, &str)> = lines.iter().map(|m| (m.step, m.split.as_str())).collect();
    assert_eq!(steps, [(3, "train"), (3, "val"), (6, "train"), (6, "val")]);
    assert!(lines[1].mean_iou.is_some_and(|m| (0.0..=1.0).contains(&m)));
    assert!(b.join("curve.png").exists());
    // Another configuration in the same directory is refused, naming the key.
    let mut other = opts(&b, 6);
    other.batch = 2;
    let err = format!("{:#}", train(&other).unwrap_err());
    assert!(err.contains("\"batch\""), "{err}");
    for d in [a, b] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn training_on_a_few_frames_fits_them() {
    // 4 frames seen again and again: the loss must fall well below its start.
    let src = FrameSource::new(Split::Train, HouseSize::Default, 3, 40, 30);
    let frames = make_frames(&src, 0, 4).unwrap();
    let refs: Vec<&LabeledFrame> = frames.iter().collect();
    let cfg = SegConfig::new(40, 30, ConvBackend::Fast);
    let (net, vm) = SegNet::init_seeded(&cfg, 1).unwrap();
    let mut adam = Adam::new(
        &vm,
        "seg.",
        AdamConfig {
            lr: 5e-3,
            ..Default::default()
        },
    )
    .unwrap();
    let mut losses = Vec::new();
    for _ in 0..60 {
        let (loss, _) = batch_loss(&net, &src, &refs, NormMode::Batch, None).unwrap();
        losses.push(loss.to_scalar::<f32>().unwrap());
        adam.backward_step(&loss).unwrap();
    }
    let (first, last) = (losses[0], *losses.last().unwrap());
    assert!(last < 0.4 * first, "loss {first} → {last}");
}

#[test]
fn the_evaluation_scores_the_frames_and_draws_them() {
    let a = tmp("eval");
    let w = train(&opts(&a, 2)).unwrap();
    let out = a.join("eval");
    let r = evaluate(&SegEvalOptions {
        weights: w.clone(),
        split: Split::Test,
        house_size: HouseSize::Default,
        frames: 5,
        seed: 0,
        width: 40,
        height: 30,
        backend: ConvBackend::Fast,
        out: out.clone(),
        pictures: 2,
    })
    .unwrap();
    assert_eq!(r.frames, 5);
    assert!((0.0..=1.0).contains(&r.mean_iou) && (0.0..=1.0).contains(&r.pixel_accuracy));
    // The scores are those of the frames: recount from the network's own predictions.
    let (net, _) = load_net(&w, 40, 30, ConvBackend::Fast).unwrap();
    let src = FrameSource::new(Split::Test, HouseSize::Default, 0, 40, 30);
    let mut conf = Confusion::new();
    for f in make_frames(&src, 0, 5).unwrap() {
        let p = net.predict(&src.camera, &[&f.frame]).unwrap();
        conf.add(&f.labels, &p[0]).unwrap();
    }
    assert_eq!(r.mean_iou, conf.mean_iou().unwrap());
    assert!(r.classes.windows(2).all(|w| w[0].pixels >= w[1].pixels));
    for f in ["eval.json", "table.md", "frames.png"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // A network for another frame size is refused with the size.
    let Err(err) = load_net(&w, 64, 48, ConvBackend::Fast) else {
        panic!("a 40×30 network loaded as 64×48");
    };
    let err = format!("{err:#}");
    assert!(err.contains("height"), "{err}");
    std::fs::remove_dir_all(a).unwrap();
}
