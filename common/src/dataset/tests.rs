use super::*;
use crate::labels::UNKNOWN_CHANNEL;
use std::path::Path;

/// A small, fast configuration: 64² maps (default preset) from a 48 × 36 camera.
fn small(samples: usize, shard_size: usize) -> DatagenConfig {
    let mut cfg = DatagenConfig::new("default", samples, shard_size).unwrap();
    cfg.camera_width = 48;
    cfg.camera_height = 36;
    cfg.steps_per_episode = 10;
    cfg.samples_per_episode = 4;
    cfg.seed = 7;
    cfg
}

/// A temporary directory, removed when the test ends (pass or fail).
struct Tmp(std::path::PathBuf);

impl std::ops::Deref for Tmp {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn tmp(name: &str) -> Tmp {
    let d = std::env::temp_dir().join(format!("sscnav-dataset-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    Tmp(d)
}

fn write(dir: &Path, cfg: &DatagenConfig) -> (Manifest, Vec<ShardEvent>) {
    let mut events = Vec::new();
    let m = write_dataset(dir, cfg, &mut |e| events.push(e)).unwrap();
    (m, events)
}

fn read_all(dir: &Path, cfg: &DatagenConfig) -> Vec<Vec<u8>> {
    (0..cfg.shards())
        .map(|k| std::fs::read(dir.join(shard_file_name(k))).unwrap())
        .collect()
}

#[test]
fn fnv1a64_known_values() {
    // Reference values of the FNV-1a 64 specification.
    assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
    assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
    assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let cfg = small(5, 3);
    let a = encode_shard(&cfg, 1).unwrap();
    let b = encode_shard(&cfg, 1).unwrap();
    assert_eq!(a, b);
    let mut other = cfg.clone();
    other.seed = 8;
    assert_ne!(a, encode_shard(&other, 1).unwrap());
    assert_ne!(encode_shard(&cfg, 0).unwrap(), a);
    // Two directories written from the same config hold identical files.
    let (d1, d2) = (tmp("det1"), tmp("det2"));
    let (m1, _) = write(&d1, &cfg);
    let (m2, _) = write(&d2, &cfg);
    assert_eq!(m1, m2);
    assert_eq!(read_all(&d1, &cfg), read_all(&d2, &cfg));
    assert_eq!(read_all(&d1, &cfg)[1], a);
    assert_eq!(m1.total_samples, 5);
    assert_eq!(
        m1.shards.iter().map(|s| s.samples).collect::<Vec<_>>(),
        [3, 2]
    );
    assert!(m1.complete);
}

#[test]
fn resume_regenerates_only_the_missing_shard() {
    let cfg = small(6, 2);
    let dir = tmp("resume");
    let (m1, e1) = write(&dir, &cfg);
    assert!(e1.iter().all(|e| matches!(
        e,
        ShardEvent::Written {
            replaced: false,
            ..
        }
    )));
    let bytes1 = read_all(&dir, &cfg);
    let manifest1 = std::fs::read(dir.join(MANIFEST_NAME)).unwrap();
    std::fs::remove_file(dir.join(shard_file_name(1))).unwrap();
    let (m2, e2) = write(&dir, &cfg);
    assert_eq!(
        e2,
        [
            ShardEvent::Kept {
                shard: 0,
                samples: 2
            },
            ShardEvent::Kept {
                shard: 2,
                samples: 2
            },
            ShardEvent::Written {
                shard: 1,
                samples: 2,
                replaced: false
            },
        ]
    );
    assert_eq!(m1, m2);
    assert_eq!(std::fs::read(dir.join(MANIFEST_NAME)).unwrap(), manifest1);
    assert_eq!(read_all(&dir, &cfg), bytes1);
    // A complete directory: nothing to do.
    let (_, e3) = write(&dir, &cfg);
    assert!(e3.iter().all(|e| matches!(e, ShardEvent::Kept { .. })));
}

#[test]
fn truncated_or_corrupt_shard_is_named_and_regenerated() {
    let cfg = small(4, 2);
    let dir = tmp("corrupt");
    write(&dir, &cfg);
    let good = read_all(&dir, &cfg);
    let p1 = dir.join(shard_file_name(1));
    std::fs::write(&p1, &good[1][..good[1].len() - 100]).unwrap();
    let err = Dataset::open(&dir).unwrap_err().to_string();
    assert!(
        err.contains("shard-00001.bin") && err.contains("file size") && err.contains("truncated"),
        "{err}"
    );
    // One flipped payload byte.
    let mut bad = good[0].clone();
    let mid = bad.len() - 50;
    bad[mid] ^= 1;
    std::fs::write(dir.join(shard_file_name(0)), &bad).unwrap();
    std::fs::write(&p1, &good[1]).unwrap();
    let err = Dataset::open(&dir).unwrap_err().to_string();
    assert!(
        err.contains("shard-00000.bin") && err.contains("checksum"),
        "{err}"
    );
    // Rerunning the writer replaces the bad file with identical bytes.
    let (_, events) = write(&dir, &cfg);
    assert!(events.contains(&ShardEvent::Written {
        shard: 0,
        samples: 2,
        replaced: true
    }));
    assert_eq!(read_all(&dir, &cfg), good);
    assert_eq!(Dataset::open(&dir).unwrap().len(), 4);
}

#[test]
fn wrong_preset_is_refused() {
    let cfg = small(2, 2);
    let dir = tmp("preset");
    write(&dir, &cfg);
    let mut paper = cfg.clone();
    paper.preset = "paper".into();
    paper.map = crate::mapping::MapConfig::paper();
    let err = write_dataset(&dir, &paper, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("manifest.json") && err.contains("map preset"),
        "{err}"
    );
    assert!(err.contains("128x128") && err.contains("64x64"), "{err}");
    let err = Dataset::open_expecting(&dir, &paper.map)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("map preset") && err.contains("128x128"),
        "{err}"
    );
    assert!(Dataset::open_expecting(&dir, &cfg.map).is_ok());
    // Another seed into the same directory is refused too (no silent mixing).
    let mut reseeded = cfg.clone();
    reseeded.seed += 1;
    let err = write_dataset(&dir, &reseeded, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("generation config"), "{err}");
}

#[test]
fn shard_from_another_config_is_detected() {
    let cfg = small(2, 2);
    let mut other = cfg.clone();
    other.preset = "paper".into();
    other.map = crate::mapping::MapConfig::paper();
    let bytes = encode_shard(&other, 0).unwrap();
    let path = Path::new("x/shard-00000.bin");
    let err = generate::verify_shard(path, &bytes, &cfg, 0)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("shard-00000.bin") && err.contains("map preset"),
        "{err}"
    );
    let good = encode_shard(&cfg, 0).unwrap();
    let err = generate::verify_shard(path, &good, &cfg, 1)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("shard index"), "{err}");
    let mut v2 = good.clone();
    v2[8] = 2;
    let err = generate::verify_shard(path, &v2, &cfg, 0)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("format version"), "{err}");
}

#[test]
fn inputs_are_subsets_of_the_ground_truth() {
    let cfg = small(12, 6);
    let dir = tmp("masks");
    write(&dir, &cfg);
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!(ds.len(), 12);
    let unknown = UNKNOWN_CHANNEL as u8;
    let (mut observed, mut agree, mut gt_obs, mut in_obs) = (0usize, 0usize, 0usize, 0usize);
    for i in 0..ds.len() {
        let s = ds.get(i).unwrap();
        assert_eq!(s.gt.len(), 64 * 64);
        assert!(crate::task::Split::Train.seeds().contains(&s.house_seed));
        let mask = s.loss_mask();
        gt_obs += mask.iter().filter(|&&m| m).count();
        for k in 0..INPUTS_PER_SAMPLE {
            let un = s.unobserved(k).unwrap();
            for (c, &l) in s.inputs[k].iter().enumerate() {
                if l == unknown {
                    assert!(un[c]);
                    continue;
                }
                assert!(l < unknown);
                // Every observed input cell is observed in the ground truth.
                assert!(mask[c], "sample {i} input {k} cell {c}");
                observed += 1;
                agree += usize::from(s.gt[c] == l);
            }
            in_obs += s.inputs[k].iter().filter(|&&l| l != unknown).count();
        }
    }
    let rate = agree as f64 / observed as f64;
    eprintln!("label agreement input vs gt: {rate:.4} over {observed} cells");
    assert!(rate >= 0.95, "{rate}");
    // Inputs miss views: strictly fewer observed cells than the ground truth on average.
    let mean_in = in_obs as f64 / (ds.len() * INPUTS_PER_SAMPLE) as f64;
    let mean_gt = gt_obs as f64 / ds.len() as f64;
    eprintln!("observed cells: gt {mean_gt:.1}, inputs {mean_in:.1}");
    assert!(mean_in < mean_gt && mean_in > 0.0, "{mean_in} vs {mean_gt}");
    assert!(matches!(
        ds.get(12),
        Err(DatasetError::OutOfRange { index: 12, len: 12 })
    ));
}

#[test]
fn segmentation_names_and_settings_are_checked() {
    assert_eq!("gt".parse::<Segmentation>(), Ok(Segmentation::Gt));
    assert_eq!(
        "Estimated".parse::<Segmentation>(),
        Ok(Segmentation::Estimated)
    );
    let err = "rednet".parse::<Segmentation>().unwrap_err();
    assert!(err.contains("rednet") && err.contains("gt"), "{err}");
    assert!(DatagenConfig::new("huge", 1, 1).is_err());
    let mut cfg = small(1, 1);
    cfg.split = "nope".into();
    assert!(cfg.validate().is_err());
    let mut cfg = small(1, 1);
    cfg.segmentation = Segmentation::Estimated;
    let err = cfg.validate().unwrap_err().to_string();
    assert!(
        err.contains("estimated") && err.contains("weights"),
        "{err}"
    );
}

/// `estimated`: the input maps are the network's, the completion's target stays the truth
/// (the same houses, poses and target maps as the `gt` dataset of the same settings); a
/// changed weights file is refused by its fingerprint.
#[test]
fn estimated_inputs_come_from_the_network_and_the_target_stays_true() {
    use crate::segmentation::{SegConfig, SegNet};
    let mut cfg = small(4, 4);
    let truth = shard_samples(&cfg, 0).unwrap();
    let dir = tmp("seg-weights");
    std::fs::create_dir_all(&*dir).unwrap();
    let w = dir.join("seg.safetensors");
    let (net, vm) = SegNet::init_seeded(&SegConfig::new(48, 36, Default::default()), 3).unwrap();
    net.save(&vm, &w, &Default::default()).unwrap();
    cfg.segmentation = Segmentation::Estimated;
    cfg.segmentation_weights = Some(SegWeights::of(&w).unwrap());
    let est = shard_samples(&cfg, 0).unwrap();
    assert_eq!(truth.len(), est.len());
    for (a, b) in truth.iter().zip(&est) {
        assert_eq!(a.house_seed, b.house_seed);
        assert!(a.gt == b.gt, "the target map is the true one");
    }
    assert!(
        truth.iter().zip(&est).any(|(a, b)| a.inputs != b.inputs),
        "an untrained network labels differently from the truth"
    );
    assert_eq!(shard_samples(&cfg, 0).unwrap().len(), est.len());
    std::fs::write(&w, b"not the network").unwrap();
    let err = shard_samples(&cfg, 0).unwrap_err().to_string();
    assert!(
        err.contains("fingerprint") && err.contains("seg.safetensors"),
        "{err}"
    );
}

#[test]
fn incomplete_dataset_is_refused_by_the_reader() {
    let cfg = small(4, 2);
    let dir = tmp("incomplete");
    write(&dir, &cfg);
    let mpath = dir.join(MANIFEST_NAME);
    let mut m: Manifest = serde_json::from_slice(&std::fs::read(&mpath).unwrap()).unwrap();
    m.shards.pop();
    m.complete = false;
    std::fs::write(&mpath, serde_json::to_vec(&m).unwrap()).unwrap();
    let err = Dataset::open(&dir).unwrap_err().to_string();
    assert!(
        err.contains("manifest.json") && err.contains("shards listed"),
        "{err}"
    );
}

#[test]
fn an_out_of_range_label_names_shard_sample_map_and_cell() {
    let cfg = small(4, 2);
    let dir = tmp("badlabel");
    write(&dir, &cfg);
    // Shard 1, its sample 1 (dataset index 3), input 2, cell 5 := 77, checksums kept valid.
    let p1 = dir.join(shard_file_name(1));
    let mut bytes = std::fs::read(&p1).unwrap();
    let hlen = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let n2 = cfg.map.cells * cfg.map.cells;
    let at = 16 + hlen + n2 * (1 + crate::dataset::INPUTS_PER_SAMPLE) + n2 * 3 + 5;
    bytes[at] = 77;
    let body = bytes.len() - 8;
    let sum = super::fnv1a64(&bytes[..body]);
    bytes[body..].copy_from_slice(&sum.to_le_bytes());
    std::fs::write(&p1, &bytes).unwrap();
    let mpath = dir.join(MANIFEST_NAME);
    let mut m: Manifest = serde_json::from_slice(&std::fs::read(&mpath).unwrap()).unwrap();
    m.shards[1].fnv1a64 = format!("{sum:016x}");
    std::fs::write(&mpath, serde_json::to_vec(&m).unwrap()).unwrap();
    let ds = Dataset::open(&dir).unwrap();
    assert!(ds.get(2).is_ok());
    let err = ds.get(3).unwrap_err().to_string();
    assert!(
        err.contains("shard-00001.bin")
            && err.contains("sample 1 (dataset index 3)")
            && err.contains("input 2")
            && err.contains("label 77 at cell 5"),
        "{err}"
    );
}
