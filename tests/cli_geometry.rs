//! `inspect` lists each link's collision shapes; `--package-path NAME=DIR` resolves
//! `package://` mesh URIs.

use crate::common::{repo, run_bin_env, stderr_text};
use serde_json::Value;
use std::process::Output;

/// The binary without the caller's `ROS_PACKAGE_PATH` (the tests say where packages are).
fn run(args: &[&str]) -> Output {
    run_bin_env(args, &[("ROS_PACKAGE_PATH", None)])
}

fn json(o: &Output) -> Value {
    assert!(o.status.success(), "{}", stderr_text(o));
    serde_json::from_slice(&o.stdout).expect("JSON on stdout")
}

fn collisions<'a>(v: &'a Value, link: &str) -> &'a Vec<Value> {
    v["links"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["name"] == link)
        .unwrap_or_else(|| panic!("no link {link}"))["collisions"]
        .as_array()
        .unwrap()
}

#[test]
fn inspect_lists_primitive_shapes() {
    let v = json(&run(&[
        "inspect",
        &repo("robots/primitive_arm.urdf"),
        "--json",
    ]));
    let upper = collisions(&v, "upper_arm");
    assert_eq!(upper.len(), 2);
    assert_eq!(upper[0]["type"], "box");
    assert_eq!(upper[0]["size"], serde_json::json!([0.4, 0.1, 0.1]));
    assert_eq!(upper[0]["xyz"], serde_json::json!([0.2, 0.0, 0.0]));
    assert_eq!(upper[1]["type"], "sphere");
    let fore = &collisions(&v, "forearm")[0];
    assert_eq!(
        (
            fore["type"].as_str(),
            fore["radius"].as_f64(),
            fore["length"].as_f64()
        ),
        (Some("cylinder"), Some(0.04), Some(0.35))
    );
    assert!((fore["rpy"][1].as_f64().unwrap() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    let o = run(&["inspect", &repo("robots/primitive_arm.urdf")]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("collision shapes") && text.contains("tool: sphere radius 0.02"),
        "{text}"
    );
}

#[test]
fn inspect_resolves_meshes_through_package_paths() {
    let v = json(&run(&[
        "inspect",
        &repo("robots/panda/panda.urdf"),
        "--json",
    ]));
    let l3 = &collisions(&v, "panda_link3")[0];
    assert_eq!(l3["found"], true, "{l3}");
    assert!(l3["path"]
        .as_str()
        .unwrap()
        .ends_with("robots/panda/meshes/collision/link3.stl"));
    // The reference Panda writes package://example-robot-data/robots/panda_description/...
    let fixture = repo("tests/fixtures/reference/urdf/panda.urdf");
    let v = json(&run(&["inspect", &fixture, "--json"]));
    let l0 = &collisions(&v, "panda_link0")[0];
    assert_eq!(l0["found"], false);
    assert!(
        l0["unresolved"]
            .as_str()
            .unwrap()
            .contains("--package-path example-robot-data=DIR"),
        "{l0}"
    );
    let root = std::env::temp_dir().join(format!("sensorless-pkg-{}", std::process::id()));
    let dir = root.join("example-robot-data");
    let meshes = dir.join("robots/panda_description/meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    let link = meshes.join("collision");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(repo("robots/panda/meshes/collision"), &link).unwrap();
    let flag = format!("example-robot-data={}", dir.display());
    let v = json(&run(&[
        "inspect",
        &fixture,
        "--json",
        "--package-path",
        &flag,
    ]));
    assert_eq!(collisions(&v, "panda_link0")[0]["found"], true);
    assert_eq!(collisions(&v, "panda_hand")[0]["found"], true);
    // ROS_PACKAGE_PATH: the package folder itself, listed
    let ros = format!("/nonexistent:{}", dir.parent().unwrap().display());
    let o = run_bin_env(
        &["inspect", &fixture, "--json"],
        &[("ROS_PACKAGE_PATH", Some(&ros))],
    );
    let _ = json(&o);
    let _ = std::fs::remove_dir_all(&dir);
    let o = run(&["inspect", &fixture, "--package-path", "no-equals-sign"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr_text(&o);
    assert!(
        e.contains("--package-path no-equals-sign") && e.contains("NAME=DIR"),
        "{e}"
    );
}
