//! The world tools, run as a user runs them: the real `actor` binary.

use sscnav_common::scene::House;
use sscnav_tests::{run_bin, temp_dir};

fn actor(args: &[&str]) -> std::process::Output {
    run_bin("actor", args).expect("spawn actor")
}

#[test]
fn exported_house_loads_back_and_its_obj_has_a_group_per_object() {
    let dir = temp_dir("export").unwrap();
    let out = actor(&[
        "houses",
        "export",
        "--seed",
        "7",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let house = House::load(&dir.join("proc_7.json")).expect("exported house loads");
    assert_eq!(house, sscnav_common::scene::generate(7));
    let obj = std::fs::read_to_string(dir.join("proc_7.obj")).unwrap();
    let groups = obj.lines().filter(|l| l.starts_with("g ")).count();
    assert_eq!(groups, house.objects.len());
    assert!(dir.join("proc_7.mtl").is_file());
}

#[test]
fn a_bad_seed_range_is_refused_with_a_message() {
    let out = actor(&["houses", "stats", "--seeds", "9..3"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("9..3"), "error should name the range: {err}");
}

#[test]
fn a_malformed_house_file_is_refused_naming_the_file_and_field() {
    let dir = temp_dir("bad-house").unwrap();
    let out = actor(&[
        "houses",
        "export",
        "--seed",
        "3",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let path = dir.join("proc_3.json");
    let text = std::fs::read_to_string(&path).unwrap();
    // Drop the wall height: a missing field.
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v.as_object_mut().unwrap().remove("wall_height");
    std::fs::write(&path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let view_dir = dir.join("view");
    let out = actor(&[
        "view",
        "--house",
        path.to_str().unwrap(),
        "--out",
        view_dir.to_str().unwrap(),
    ]);
    assert!(
        !out.status.success(),
        "a house without wall_height was accepted"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("proc_3.json"),
        "error should name the file: {err}"
    );
    assert!(
        err.contains("wall_height"),
        "error should name the field: {err}"
    );
}

#[test]
fn view_writes_the_four_pictures_at_the_asked_size() {
    let dir = temp_dir("view").unwrap();
    let out = actor(&[
        "view",
        "--house-seed",
        "20001",
        "--width",
        "80",
        "--height",
        "60",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for name in ["rgb.png", "depth.png", "semantic.png"] {
        let img = image::open(dir.join(name)).unwrap();
        assert_eq!((img.width(), img.height()), (80, 60), "{name}");
    }
    let top = image::open(dir.join("topdown.png")).unwrap();
    assert!(top.width() > 100 && top.height() > 100);
}
