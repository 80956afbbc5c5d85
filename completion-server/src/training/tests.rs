use super::*;
use sscnav_common::dataset::{DatagenConfig, write_dataset};

/// A temporary directory removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> TempDir {
        let d = std::env::temp_dir().join(format!("sscnav-train-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The configuration of a handful of real samples (64² maps from a small camera).
fn tiny_config(samples: usize) -> DatagenConfig {
    let mut cfg = DatagenConfig::new("default", samples, samples).unwrap();
    cfg.camera_width = 48;
    cfg.camera_height = 36;
    cfg.steps_per_episode = 10;
    cfg.samples_per_episode = 4;
    cfg.seed = 3;
    cfg
}

/// A handful of real samples of the training split.
fn tiny_dataset(dir: &Path, samples: usize) {
    write_dataset(dir, &tiny_config(samples), &mut |_| {}).unwrap();
}

fn opts(data: &Path, out: &Path, steps: u64) -> TrainOptions {
    TrainOptions {
        confidence_input: Default::default(),
        stage: Stage::Completion,
        data: data.to_path_buf(),
        val: None,
        out: out.to_path_buf(),
        init: None,
        preset: Preset::Default,
        backend: ConvBackend::Fast,
        steps,
        batch: 4,
        lr: 3e-3,
        seed: 1,
        eval_every: 10,
        checkpoint_every: 10,
        val_samples: 4,
        stop_after: None,
        class_weights: false,
    }
}

fn metrics(out: &Path) -> Vec<MetricsLine> {
    std::fs::read_to_string(out.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn a_tiny_model_overfits_a_handful_of_samples_then_its_confidence_learns() {
    let tmp = TempDir::new("overfit");
    let (data, out) = (tmp.0.join("data"), tmp.0.join("c"));
    tiny_dataset(&data, 3);
    let w = train(&opts(&data, &out, 150)).unwrap();
    let m = metrics(&out);
    let (first, last) = (m.first().unwrap().loss, m.last().unwrap().loss);
    assert!(last < first / 10.0, "completion loss {first} → {last}");
    assert!(out.join("curve.png").exists());
    // Stage 2 from the trained pair: the confidence MSE falls too.
    let out2 = tmp.0.join("f");
    let mut o = opts(&data, &out2, 60);
    o.stage = Stage::Confidence;
    o.init = Some(w.clone());
    let w2 = train(&o).unwrap();
    let m2 = metrics(&out2);
    let (first, last) = (m2.first().unwrap().loss, m2.last().unwrap().loss);
    assert!(last < first * 0.7, "confidence loss {first} → {last}");
    // The completion part was frozen: identical in both files.
    let a = checkpoint::read(&w).unwrap();
    let b = checkpoint::read(&w2).unwrap();
    for (k, t) in a
        .tensors
        .iter()
        .filter(|(k, _)| k.starts_with("completion."))
    {
        let d = (t - &b.tensors[k])
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap();
        assert_eq!(d.to_scalar::<f32>().unwrap(), 0.0, "{k} changed");
    }
}

#[test]
fn a_stopped_run_resumes_to_the_same_weights_as_an_uninterrupted_one() {
    let tmp = TempDir::new("resume");
    let data = tmp.0.join("data");
    tiny_dataset(&data, 2);
    let (a, b) = (tmp.0.join("a"), tmp.0.join("b"));
    train(&opts(&data, &a, 12)).unwrap();
    let mut o = opts(&data, &b, 12);
    o.stop_after = Some(5);
    train(&o).unwrap();
    assert!(!b.join("weights.safetensors").exists());
    o.stop_after = None;
    train(&o).unwrap();
    let (wa, wb) = (
        checkpoint::read(&a.join("weights.safetensors")).unwrap(),
        checkpoint::read(&b.join("weights.safetensors")).unwrap(),
    );
    assert_eq!(wa.tensors.len(), wb.tensors.len());
    for (k, t) in &wa.tensors {
        let d = (t - &wb.tensors[k])
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap();
        assert_eq!(
            d.to_scalar::<f32>().unwrap(),
            0.0,
            "{k} differs after resuming"
        );
    }
    // Metrics hold each step once.
    let steps: Vec<u64> = metrics(&b).iter().map(|m| m.step).collect();
    assert_eq!(steps, vec![10, 12]);
}

#[test]
fn bad_checkpoints_and_datasets_are_refused_naming_the_file() {
    let tmp = TempDir::new("bad");
    let data = tmp.0.join("data");
    tiny_dataset(&data, 1);
    let out = tmp.0.join("o");
    std::fs::create_dir_all(&out).unwrap();
    // A corrupt checkpoint.
    std::fs::write(
        out.join("checkpoint.safetensors"),
        b"\x10\x00\x00\x00\x00\x00\x00\x00{not json",
    )
    .unwrap();
    let err = format!("{:#}", train(&opts(&data, &out, 2)).unwrap_err());
    assert!(
        err.contains("checkpoint.safetensors") && err.contains("not a valid safetensors"),
        "{err}"
    );
    // A dataset of another preset.
    let mut o = opts(&data, &tmp.0.join("p"), 2);
    o.preset = Preset::Paper;
    let err = format!("{:#}", train(&o).unwrap_err());
    assert!(
        err.contains("manifest.json") && err.contains("map preset"),
        "{err}"
    );
    // Confidence without the completion weights.
    let mut o = opts(&data, &tmp.0.join("q"), 2);
    o.stage = Stage::Confidence;
    let err = format!("{:#}", train(&o).unwrap_err());
    assert!(err.contains("--init"), "{err}");
    // A truncated shard.
    let shard = data.join("shard-00000.bin");
    let bytes = std::fs::read(&shard).unwrap();
    std::fs::write(&shard, &bytes[..bytes.len() - 100]).unwrap();
    let err = format!(
        "{:#}",
        train(&opts(&data, &tmp.0.join("r"), 2)).unwrap_err()
    );
    assert!(err.contains("shard-00000.bin"), "{err}");
}

#[test]
fn tune_prior_folds_the_adjustment_into_the_head_bias_and_refuses_held_out_or_adjusted_input() {
    use crate::prior::{HEAD_BIAS, TuneOptions, adjustment, tune};
    use sscnav_common::nets::checkpoint;
    let tmp = TempDir::new("prior");
    let (data, out) = (tmp.0.join("data"), tmp.0.join("c"));
    tiny_dataset(&data, 3);
    let w = train(&opts(&data, &out, 20)).unwrap();
    let adjusted = tmp.0.join("adjusted.safetensors");
    let topts = |weights: &Path, taus: Vec<f64>, out: Option<PathBuf>| TuneOptions {
        weights: weights.to_path_buf(),
        data: data.clone(),
        preset: Preset::Default,
        samples: 3,
        taus,
        batch: 4,
        out,
        per_class_rounds: 0,
        cell_stride: 1,
    };
    let r = tune(&topts(&w, vec![0.0, 0.5, 2.0], Some(adjusted.clone()))).unwrap();
    assert_eq!(r.rows.len(), 3);
    let best = r
        .rows
        .iter()
        .find(|row| row.tau == r.best_tau)
        .unwrap()
        .clone();
    assert!(r.rows.iter().all(|row| row.mean_iou <= best.mean_iou));
    // The file: only the head bias moved, by exactly the adjustment of the best τ.
    let (a, b) = (
        checkpoint::read(&w).unwrap(),
        checkpoint::read(&adjusted).unwrap(),
    );
    let want = adjustment(&r.prior, r.best_tau);
    for (name, t) in &a.tensors {
        let (x, y) = (
            t.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            b.tensors[name]
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap(),
        );
        for (i, (x, y)) in x.iter().zip(&y).enumerate() {
            let d = if name == HEAD_BIAS { want[i] } else { 0.0 };
            assert!((y - x - d).abs() < 1e-5, "{name}[{i}]: {x} → {y}");
        }
    }
    assert_eq!(
        b.metadata["logit_adjustment_tau"],
        format!("{}", r.best_tau)
    );
    // Behaviour: the adjusted network at τ = 0 predicts what the sweep measured for the best τ.
    let again = tune(&topts(&adjusted, vec![0.0], None)).unwrap();
    assert!((again.rows[0].mean_iou - best.mean_iou).abs() < 1e-9);
    // Per-class refinement: never below the best τ on the tuning maps (with every loss cell
    // kept, its objective is exactly the score of the written biases), and the file carries
    // the refined adjustment.
    let refined = tmp.0.join("refined.safetensors");
    let mut o = topts(&w, vec![0.0, 0.5], Some(refined.clone()));
    o.per_class_rounds = 2;
    let rp = tune(&o).unwrap();
    let pc = rp.per_class.as_ref().unwrap();
    let best_row = rp.rows.iter().map(|row| row.mean_iou).fold(0.0, f64::max);
    assert!(
        pc.mean_iou >= best_row - 1e-12,
        "{} < {best_row}",
        pc.mean_iou
    );
    assert!((pc.mean_iou - pc.refinement.objective.last().unwrap()).abs() < 1e-9);
    let bias = |p: &Path| {
        checkpoint::read(p).unwrap().tensors[HEAD_BIAS]
            .to_vec1::<f32>()
            .unwrap()
    };
    for ((x, y), d) in bias(&w)
        .iter()
        .zip(bias(&refined))
        .zip(rp.final_adjustment())
    {
        assert!((y - x - d).abs() < 1e-5);
    }
    // Adjusting twice, or choosing τ on held-out houses, is refused with the reason.
    let err = format!(
        "{:#}",
        tune(&topts(
            &adjusted,
            vec![0.0],
            Some(tmp.0.join("x.safetensors"))
        ))
        .unwrap_err()
    );
    assert!(err.contains("already logit-adjusted"), "{err}");
    let val = tmp.0.join("val");
    let mut cfg = tiny_config(1);
    cfg.split = "val".into();
    write_dataset(&val, &cfg, &mut |_| {}).unwrap();
    let mut o = topts(&w, vec![0.0], None);
    o.data = val.clone();
    let err = format!("{:#}", tune(&o).unwrap_err());
    assert!(
        err.contains("training split") && err.contains("val"),
        "{err}"
    );
}

#[test]
fn eval_refuses_more_samples_than_the_dataset_and_non_finite_weights() {
    use crate::evaluation::{EvalOptions, evaluate};
    use sscnav_common::completion::{CompletionConfig, CompletionNets};
    let tmp = TempDir::new("evalsamples");
    let data = tmp.0.join("data");
    tiny_dataset(&data, 3);
    let cfg = CompletionConfig {
        preset: Preset::Default,
        cells: 64,
        backend: ConvBackend::Fast,
    };
    let (nets, varmap) = CompletionNets::init(&cfg).unwrap();
    let weights = tmp.0.join("w.safetensors");
    nets.save(&varmap, &weights, &BTreeMap::new()).unwrap();
    let eval = |weights: &Path, samples| {
        evaluate(&EvalOptions {
            weights: weights.to_path_buf(),
            data: data.clone(),
            out: tmp.0.join("eval"),
            preset: Preset::Default,
            samples,
            batch: 4,
            figure_samples: 1,
        })
    };
    assert_eq!(eval(&weights, Some(2)).unwrap().maps, 8);
    assert_eq!(eval(&weights, None).unwrap().maps, 12);
    let e = format!("{:#}", eval(&weights, Some(100)).unwrap_err());
    assert!(e.contains("--samples 100") && e.contains("only 3"), "{e}");
    // Weights of a diverged run: refused at load, not evaluated to an ECE of NaN.
    let mut ck = sscnav_common::nets::checkpoint::read(&weights).unwrap();
    let name = ck
        .tensors
        .keys()
        .find(|k| k.starts_with("confidence."))
        .unwrap()
        .clone();
    let t = &ck.tensors[&name];
    let nan = (t.ones_like().unwrap() * f64::NAN).unwrap();
    ck.tensors.insert(name.clone(), nan);
    let bad = tmp.0.join("nan.safetensors");
    sscnav_common::nets::checkpoint::save(
        &bad,
        &ck.tensors.clone().into_iter().collect(),
        &ck.metadata,
    )
    .unwrap();
    let e = format!("{:#}", eval(&bad, None).unwrap_err());
    assert!(e.contains("non-finite") && e.contains(&name), "{e}");
}
