//! The world tools, run as a user runs them: the real `actor` binary.

use sscnav_common::scene::House;
use sscnav_tests::{bin_path, temp_dir};
use std::process::Command;

fn actor(args: &[&str]) -> std::process::Output {
    let bin = bin_path("actor").expect("actor binary");
    Command::new(bin)
        .args(args)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .expect("spawn actor")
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
