//! Real URDFs that used to be refused (issue 16), through the binary: a robot with no moving
//! joint, a joint that moves no mass, ignored elements with any content, URDF versions, deep
//! nesting, and a massless root welded to the world.

use crate::common::{repo, run_bin, stderr_text};
use serde_json::Value;
use std::process::{Command, Output};

fn ok_json(o: &Output) -> Value {
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(o));
    serde_json::from_slice(&o.stdout).expect("JSON on stdout")
}

fn refused(o: &Output, words: &[&str]) {
    let e = stderr_text(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    for w in words {
        assert!(e.contains(w), "'{w}' not in: {e}");
    }
}

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!(
        "sensorless-urdf-edge-{name}-{}",
        std::process::id()
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

/// A joint log (`t`, then q, dq, tau per joint) long enough for `estimate` and `identify`.
fn joint_log(dir: &std::path::Path, joints: &[&str]) -> String {
    let mut s = String::from("t");
    for j in joints {
        s += &format!(",q.{j}");
    }
    for j in joints {
        s += &format!(",dq.{j}");
    }
    for j in joints {
        s += &format!(",tau.{j}");
    }
    s.push('\n');
    for k in 0..3000 {
        let t = k as f64 * 1e-3;
        let q: Vec<f64> = joints
            .iter()
            .enumerate()
            .map(|(i, _)| (t * (1.0 + i as f64)).sin())
            .collect();
        let dq: Vec<f64> = joints
            .iter()
            .enumerate()
            .map(|(i, _)| (1.0 + i as f64) * (t * (1.0 + i as f64)).cos())
            .collect();
        let tau: Vec<f64> = joints.iter().map(|_| 0.1 * t.sin()).collect();
        s += &format!("{t}");
        for v in q.iter().chain(&dq).chain(&tau) {
            s += &format!(",{v}");
        }
        s.push('\n');
    }
    write(dir, "log.csv", &s)
}

#[test]
fn a_robot_with_no_moving_joint_loads_in_inspect_only() {
    let f = repo("tests/fixtures/edge/no_moving_joint.urdf");
    let v = ok_json(&run_bin(&["inspect", &f, "--json"]));
    assert_eq!(v["dof"], 0);
    assert_eq!(v["frames"], serde_json::json!(["base", "link1", "link2"]));
    assert_eq!(v["total_mass"], 2.0);
    let o = run_bin(&["inspect", &f]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("0 coordinates"));
    refused(
        &run_bin(&["eval", &f, "--q", ""]),
        &["no_moving_joint.urdf", "no moving joint", "inspect"],
    );
    let dir = scratch("nodof");
    let log = write(&dir, "log.csv", "t,x\n0,1\n");
    refused(
        &run_bin(&[
            "estimate",
            "--urdf",
            &f,
            "--log",
            &log,
            "--out",
            &dir.join("o.csv").display().to_string(),
        ]),
        &["no moving joint"],
    );
    refused(
        &run_bin(&[
            "identify", "--urdf", &f, "--log", &log, "--params", "masses",
        ]),
        &["no moving joint"],
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_joint_that_moves_no_mass_loads_with_a_warning_and_only_forward_dynamics_refuses() {
    let f = repo("tests/fixtures/edge/massless_subtree.urdf");
    let o = run_bin(&["inspect", &f, "--json"]);
    let v = ok_json(&o);
    assert_eq!(v["dof"], 2);
    let e = stderr_text(&o);
    assert!(
        e.contains("warning:") && e.contains("joint 'joint2'") && e.contains("no mass"),
        "{e}"
    );
    let v = ok_json(&run_bin(&[
        "eval", &f, "--q", "0.3,-0.2", "--dq", "0.1,0.2", "--ddq", "0.5,1",
    ]));
    assert!(v["tau"][0].as_f64().unwrap().is_finite());
    assert!(v["jacobian"].is_array());
    refused(
        &run_bin(&[
            "eval", &f, "--q", "0.3,-0.2", "--dq", "0.1,0.2", "--tau", "1,0",
        ]),
        &["joint 'joint2'", "forward dynamics", "--tau"],
    );
    let dir = scratch("massless");
    let log = joint_log(&dir, &["joint1", "joint2"]);
    let out = dir.join("est.csv").display().to_string();
    let o = run_bin(&["estimate", "--urdf", &f, "--log", &log, "--out", &out]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    assert!(std::fs::read_to_string(&out).unwrap().lines().count() > 100);
    let o = run_bin(&[
        "identify", "--urdf", &f, "--log", &log, "--params", "masses",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    // simulate: a scenario on this robot is refused naming the joint
    let paper = std::fs::read_to_string(repo("examples/paper_mass.toml")).unwrap();
    let sc = write(
        &dir,
        "massless.toml",
        &paper.replace("\"../robots/planar_2link.urdf\"", &format!("\"{f}\"")),
    );
    let o = Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .args(["simulate", &sc])
        .current_dir(&dir)
        .output()
        .unwrap();
    refused(&o, &["joint 'joint2'", "forward dynamics"]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn ignored_elements_are_ignored_whatever_they_hold() {
    let f = repo("tests/fixtures/edge/ignored_content.urdf");
    let o = run_bin(&["inspect", &f, "--json"]);
    let v = ok_json(&o);
    assert_eq!(v["dof"], 1);
    assert!(!stderr_text(&o).contains("warning"), "{}", stderr_text(&o));
    // and an error inside them still names the element and its line
    let text = std::fs::read_to_string(&f).unwrap().replace(
        r#"<color rgba="0 0 0 1" />"#,
        r#"<color rgba="0 0 zero 1" />"#,
    );
    let dir = scratch("ignored");
    let bad = write(&dir, "bad.urdf", &text);
    refused(
        &run_bin(&["inspect", &bad]),
        &[
            "link 'base'",
            "<visual><material><color>",
            "line 13",
            "rgba",
        ],
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn urdf_versions_are_read_or_refused() {
    let dir = scratch("versions");
    let robot = |version: &str| {
        format!(
            r#"<robot name="v" version="{version}"><link name="base"/>
            <link name="arm"><inertial><mass value="1"/><origin xyz="0.3 0 0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
            <joint name="j" type="continuous"><parent link="base"/><child link="arm"/><origin xyz="1 0 0" quat_xyzw="0 0 0.7071067811865476 0.7071067811865476"/><axis xyz="1 0 0"/></joint></robot>"#
        )
    };
    for version in ["1.1", "1.1.0", "1.2"] {
        let f = write(&dir, "v.urdf", &robot(version));
        let o = run_bin(&["eval", &f, "--q", "0", "--gravity", "0,0,-9.81", "--json"]);
        let o = if o.status.code() == Some(2) {
            run_bin(&["eval", &f, "--q", "0"])
        } else {
            o
        };
        let v = ok_json(&o);
        assert!(
            !stderr_text(&o).contains("quat_xyzw"),
            "{version}: {}",
            stderr_text(&o)
        );
        let inspect = ok_json(&run_bin(&["inspect", &f, "--json"]));
        assert_eq!(inspect["joints"][0]["axis"][0], 1.0, "{version}");
        assert!(v["tau"].is_array(), "{version}");
    }
    for version in ["one", "2.0", "1.3", "1", "1.1.0.0", ""] {
        let f = write(&dir, "v.urdf", &robot(version));
        refused(
            &run_bin(&["inspect", &f]),
            &[&format!("version=\"{version}\""), "line 1", "1.0"],
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// The quaternion of a 1.1.0 file is used, not dropped: the frame of `arm` is turned.
#[test]
fn version_1_1_0_reads_its_quaternions() {
    let dir = scratch("quat");
    let text = |version: &str| {
        format!(
            r#"<robot name="v" version="{version}"><link name="base"/>
            <link name="arm"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
            <joint name="j" type="continuous"><parent link="base"/><child link="arm"/><origin xyz="0 0 0" quat_xyzw="0 0.7071067811865476 0 0.7071067811865476"/><axis xyz="1 0 0"/></joint></robot>"#
        )
    };
    // axis x turned a quarter about y is −z: the Jacobian's angular rows say so
    let f = write(&dir, "q.urdf", &text("1.1.0"));
    let v = ok_json(&run_bin(&["eval", &f, "--q", "0", "--frame", "arm"]));
    let wz = v["jacobian"][5][0].as_f64().unwrap();
    assert!((wz + 1.0).abs() < 1e-12, "{v}");
    let _ = std::fs::remove_dir_all(dir);
}

/// 100 000 elements nested inside a link are refused quickly (one linear pass), naming the
/// link and the line.
#[test]
fn deep_nesting_in_a_link_is_refused_in_linear_time() {
    let dir = scratch("deep");
    let n = 100_000;
    let text = format!(
        r#"<robot name="d"><link name="base"/><link name="arm"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
        {}{}</link><joint name="j" type="continuous"><parent link="base"/><child link="arm"/></joint></robot>"#,
        "<x>".repeat(n),
        "</x>".repeat(n)
    );
    let f = write(&dir, "deep.urdf", &text);
    let t = std::time::Instant::now();
    let o = run_bin(&["inspect", &f]);
    let took = t.elapsed().as_secs_f64();
    refused(&o, &["link 'arm'", "line 1", "nested more than 64"]);
    assert!(took < 5.0, "{took} s");
    let _ = std::fs::remove_dir_all(dir);
}

/// A massless root welded to the world (`world` → fixed → a base with a small non-physical
/// inertia, as many exported files have) does not enter the dynamics: no warning about it.
#[test]
fn no_warning_for_a_massless_root_welded_to_the_world() {
    let dir = scratch("world");
    let text = r#"<robot name="w">
      <link name="world"><inertial><mass value="0"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <link name="base_link"><inertial><mass value="0"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="weld" type="fixed"><parent link="world"/><child link="base_link"/></joint>
      <link name="arm"><inertial><mass value="1"/><origin xyz="0.3 0 0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="j" type="continuous"><parent link="base_link"/><child link="arm"/><axis xyz="0 0 1"/></joint></robot>"#;
    let f = write(&dir, "w.urdf", text);
    let o = run_bin(&["inspect", &f, "--json"]);
    let v = ok_json(&o);
    assert_eq!(v["warnings"], serde_json::json!([]), "{}", stderr_text(&o));
    assert!(stderr_text(&o).is_empty(), "{}", stderr_text(&o));
    // the same link moving is still reported
    let moving = text.replace(r#"type="fixed""#, r#"type="continuous""#);
    let f = write(&dir, "w2.urdf", &moving);
    let o = run_bin(&["inspect", &f, "--json"]);
    let _ = ok_json(&o);
    assert!(
        stderr_text(&o).contains("link 'base_link'") && stderr_text(&o).contains("not physical"),
        "{}",
        stderr_text(&o)
    );
    let _ = std::fs::remove_dir_all(dir);
}
