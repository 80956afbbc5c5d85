use super::*;
use crate::nets::ConvBackend;
use crate::nets::layers::NormMode;
use crate::scene::HouseSize;
use crate::task::Split;

fn source() -> FrameSource {
    FrameSource::new(Split::Train, HouseSize::Default, 7, 40, 30)
}

#[test]
fn a_frame_is_a_function_of_seed_and_index() {
    let s = source();
    let a = s.frame(3).unwrap();
    assert_eq!(a, s.frame(3).unwrap());
    assert_ne!(a.pose, s.frame(4).unwrap().pose);
    let other = FrameSource { seed: 8, ..s };
    assert_ne!(a.pose, other.frame(3).unwrap().pose);
    assert!(Split::Train.seeds().contains(&a.house_seed));
    assert_eq!(a.frame.rgb.len(), 3 * 40 * 30);
}

#[test]
fn labels_are_the_instance_categories_where_there_is_depth() {
    let s = source();
    for i in 0..4 {
        let f = s.frame(i).unwrap();
        let house = crate::scene::HouseId::new(HouseSize::Default, f.house_seed).generate();
        let table = house.instance_categories();
        for ((&l, &id), &d) in f.labels.iter().zip(&f.frame.instance).zip(&f.frame.depth) {
            match table.get(id as usize).copied().flatten() {
                Some(c) if d > 0.0 => assert_eq!(l, c as u8),
                _ => assert_eq!(l, IGNORE_LABEL),
            }
        }
        // Houses have floors, walls and ceilings: most pixels are labelled.
        let labelled = f.labels.iter().filter(|&&l| l != IGNORE_LABEL).count();
        assert!(
            labelled * 2 > f.labels.len(),
            "{labelled} of {}",
            f.labels.len()
        );
    }
}

#[test]
fn the_height_channel_is_zero_on_the_floor_and_the_camera_height_at_the_horizon() {
    let s = FrameSource::new(Split::Train, HouseSize::Default, 1, 64, 48);
    let cfg = SegConfig::new(64, 48, ConvBackend::Fast);
    let (ph, pw) = cfg.padded();
    assert_eq!((ph, pw), (48, 64));
    let mut floor = 0;
    for i in 0..6 {
        let f = s.frame(i).unwrap();
        let x = encode(&cfg, &s.camera, &[&f.frame]).unwrap();
        let geo = x.geo.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let plane = ph * pw;
        for (p, &l) in f.labels.iter().enumerate() {
            let h_m = geo[plane + p] * 3.0;
            if l == crate::labels::Category::Floor as u8 {
                assert!(h_m.abs() < 0.02, "floor pixel {p} at height {h_m} m");
                floor += 1;
            }
            if l == crate::labels::Category::Ceiling as u8 {
                assert!(h_m > 2.0, "ceiling pixel {p} at height {h_m} m");
            }
            assert_eq!(
                geo[2 * plane + p],
                f32::from(u8::from(f.frame.depth[p] > 0.0))
            );
        }
    }
    assert!(floor > 100, "only {floor} floor pixels seen");
}

#[test]
fn padding_centres_the_frame_and_the_logits_are_cropped_back() {
    let cfg = SegConfig::new(40, 30, ConvBackend::Fast);
    assert_eq!(cfg.padded(), (32, 48));
    assert_eq!(cfg.offset(), (1, 4));
    let s = source();
    let f = s.frame(0).unwrap();
    let x = encode(&cfg, &s.camera, &[&f.frame, &f.frame]).unwrap();
    let rgb = x.rgb.to_vec3::<f32>();
    assert!(rgb.is_err(), "rank 4");
    let v = x.rgb.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    // Row 0 of the padded image is padding; row 1, column 4 is the frame's first pixel.
    assert_eq!(v[0], 0.0);
    assert_eq!(v[48 + 4], f32::from(f.frame.rgb[0]) / 255.0 - 0.5);
    let (net, _vm) = SegNet::init_seeded(&cfg, 3).unwrap();
    let logits = net.logits(&x, NormMode::Running).unwrap();
    assert_eq!(logits.dims(), &[2, SEG_CLASSES, 30, 40]);
    let pred = net.predict(&s.camera, &[&f.frame]).unwrap();
    assert_eq!(pred[0].len(), 40 * 30);
    for (&p, &d) in pred[0].iter().zip(&f.frame.depth) {
        assert_eq!(p == IGNORE_LABEL, d <= 0.0);
    }
}

#[test]
fn bad_frames_are_refused_with_the_sizes() {
    let cfg = SegConfig::new(40, 30, ConvBackend::Fast);
    let s = source();
    let mut f = s.frame(0).unwrap().frame;
    f.rgb.clear();
    let err = encode(&cfg, &s.camera, &[&f]).unwrap_err().to_string();
    assert!(err.contains("0 colour values"), "{err}");
    let other = crate::render::Camera::habitat(64, 48);
    let err = encode(&cfg, &other, &[&f]).unwrap_err().to_string();
    assert!(err.contains("64×48"), "{err}");
}

#[test]
fn a_saved_network_loads_with_the_same_predictions_and_another_size_is_refused() {
    let cfg = SegConfig::new(40, 30, ConvBackend::Fast);
    let (net, vm) = SegNet::init_seeded(&cfg, 5).unwrap();
    let dir = std::env::temp_dir().join(format!("sscnav-seg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("seg.safetensors");
    net.save(&vm, &path, &Default::default()).unwrap();
    let (back, _) = SegNet::load(&cfg, &path).unwrap();
    let s = source();
    let f = s.frame(1).unwrap();
    assert_eq!(
        net.predict(&s.camera, &[&f.frame]).unwrap(),
        back.predict(&s.camera, &[&f.frame]).unwrap()
    );
    let Err(err) = SegNet::load(&SegConfig::new(64, 48, ConvBackend::Fast), &path) else {
        panic!("a 40×30 network loaded as 64×48");
    };
    let err = err.to_string();
    assert!(
        err.contains("\"height\" is Some(\"30\"), expected \"48\""),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn argmax_classes_agrees_with_candles_argmax() {
    use candle_core::{Device, Tensor};
    let t = Tensor::randn(0f32, 1.0, (2, 5, 3, 4), &Device::Cpu).unwrap();
    let ours = net::argmax_classes(&t).unwrap();
    let theirs = t
        .argmax(1)
        .unwrap()
        .flatten_from(1)
        .unwrap()
        .to_vec2::<u32>()
        .unwrap();
    for (a, b) in ours.iter().zip(&theirs) {
        assert_eq!(a.iter().map(|&x| u32::from(x)).collect::<Vec<_>>(), *b);
    }
    // A cropped (non-contiguous) view is read as what it shows.
    let crop = t.narrow(2, 1, 2).unwrap();
    let theirs = crop
        .argmax(1)
        .unwrap()
        .flatten_from(1)
        .unwrap()
        .to_vec2::<u32>()
        .unwrap();
    let ours = net::argmax_classes(&crop).unwrap();
    assert_eq!(
        ours[1].iter().map(|&x| u32::from(x)).collect::<Vec<_>>(),
        theirs[1]
    );
}

#[test]
fn the_fused_head_gives_the_arg_max_of_the_logits() {
    let cfg = SegConfig::new(40, 30, ConvBackend::Fast);
    let (net, _vm) = SegNet::init_seeded(&cfg, 9).unwrap();
    let s = source();
    let frames = s.frames(0, 3).unwrap();
    let imgs: Vec<_> = frames.iter().map(|f| &f.frame).collect();
    let x = encode(&cfg, &s.camera, &imgs).unwrap();
    let reference = net::argmax_classes(&net.logits(&x, NormMode::Running).unwrap()).unwrap();
    let fused = net
        .head_argmax(&net.features(&x, NormMode::Running, |_| {}).unwrap())
        .unwrap();
    let same: usize = reference
        .iter()
        .flatten()
        .zip(fused.iter().flatten())
        .filter(|(a, b)| a == b)
        .count();
    // Equal up to near-ties broken differently by rounding.
    assert!(
        same * 1000 >= 999 * 3 * 40 * 30,
        "{same} of {}",
        3 * 40 * 30
    );
}

#[test]
fn segmentation_kind_and_weights_must_agree() {
    use super::{Segmentation, WeightsMismatch};
    let w = std::path::Path::new("net.safetensors");
    assert_eq!(Segmentation::Gt.check_weights(None), Ok(()));
    assert_eq!(Segmentation::Estimated.check_weights(Some(w)), Ok(()));
    assert_eq!(
        Segmentation::Estimated.check_weights(None),
        Err(WeightsMismatch::Missing)
    );
    assert_eq!(
        Segmentation::Gt.check_weights(Some(w)),
        Err(WeightsMismatch::Unused(w.to_path_buf()))
    );
}
