//! The `inspect` and `eval` commands as interfaces.md fixes them, run as the built binary:
//! every JSON key, values consistent with the library, both `--q -0.3,0.5` and `--q=-0.3,0.5`,
//! the Panda's mimic object; and bad input: every file of tests/fixtures/invalid/ exits 2 naming
//! its culprit without a panic, the non-physical inertia warns (and fails with `--strict`), a
//! missing file, a wrong vector length, an unknown frame, an unknown lock, a NaN all exit 2.

use crate::common::{run_bin as run, stderr_text as stderr, *};
use nalgebra::DMatrix;
use sensorless::dynamics::Workspace;
use serde_json::Value;
use std::process::Output;

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Runs a command that must succeed and print one JSON object.
fn run_json(args: &[&str]) -> Value {
    let o = run(args);
    assert_eq!(o.status.code(), Some(0), "{args:?} failed: {}", stderr(&o));
    serde_json::from_str(&stdout(&o))
        .unwrap_or_else(|e| panic!("{args:?}: not JSON ({e}): {}", stdout(&o)))
}

/// Runs a command that must fail with exit code 2, without a panic; returns stderr.
fn run_bad(args: &[&str]) -> String {
    let o = run(args);
    let err = stderr(&o);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{args:?}: expected exit 2, stderr: {err}"
    );
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    assert!(
        !err.contains("RUST_BACKTRACE"),
        "{args:?}: backtrace: {err}"
    );
    assert!(
        stdout(&o).trim().is_empty(),
        "{args:?}: nothing on stdout, got {}",
        stdout(&o)
    );
    assert!(
        !err.trim().is_empty(),
        "{args:?}: an error message on stderr"
    );
    err
}

fn nums(v: &Value, what: &str) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("{what}: not an array: {v}"))
        .iter()
        .map(|x| {
            x.as_f64()
                .unwrap_or_else(|| panic!("{what}: not a number: {x}"))
        })
        .collect()
}

fn matrix(v: &Value, rows: usize, cols: usize, what: &str) -> DMatrix<f64> {
    let r = v
        .as_array()
        .unwrap_or_else(|| panic!("{what}: not an array of rows"));
    assert_eq!(r.len(), rows, "{what}: rows");
    let data: Vec<Vec<f64>> = r.iter().map(|row| nums(row, what)).collect();
    for row in &data {
        assert_eq!(row.len(), cols, "{what}: columns");
    }
    DMatrix::from_fn(rows, cols, |i, j| data[i][j])
}

const EVAL_2LINK: [&str; 8] = [
    "eval",
    "robots/planar_2link.urdf",
    "--q",
    "0.3,-0.5",
    "--dq",
    "0.1,0.2",
    "--ddq",
    "0.5,-1",
];

#[test]
fn eval_prints_every_documented_key() {
    let v = run_json(&EVAL_2LINK);
    for key in [
        "joints",
        "tau",
        "mass_matrix",
        "gravity",
        "coriolis",
        "friction",
        "frame",
        "jacobian",
        "regressor",
        "params",
        "param_names",
    ] {
        assert!(v.get(key).is_some(), "eval output lacks `{key}`: {v}");
    }
    assert!(v.get("ddq").is_none(), "`ddq` only with --tau");
    let joints: Vec<&str> = v["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j.as_str().unwrap())
        .collect();
    assert_eq!(joints, ["joint1", "joint2"]);
    let frame = &v["frame"];
    assert_eq!(frame["name"], "tool", "default frame: the deepest link");
    assert_eq!(nums(&frame["position"], "position").len(), 3);
    let rot = matrix(&frame["rotation"], 3, 3, "rotation");
    assert!(
        (rot.transpose() * &rot - DMatrix::identity(3, 3))
            .abs()
            .max()
            < 1e-12
    );

    // the values are the library's
    let model = load(&repo("robots/planar_2link.urdf"), true);
    let mut ws = Workspace::new(&model);
    let (q, dq, ddq) = ([0.3, -0.5], [0.1, 0.2], [0.5, -1.0]);
    let tau = rnea(&model, &mut ws, &q, &dq, &ddq);
    assert_vec_close(&nums(&v["tau"], "tau"), &tau, 1e-15, "tau");
    let m = matrix(&v["mass_matrix"], 2, 2, "mass_matrix");
    assert_mat_close(&m, &mass(&model, &mut ws, &q), 1e-15, "mass_matrix");
    let j = matrix(&v["jacobian"], 6, 2, "jacobian");
    let tool = model.frame_id("tool").unwrap();
    assert_mat_close(&j, &jacobian(&model, &mut ws, &q, tool), 1e-15, "jacobian");
    // τ = Mq̈ + c + g + τ_f from the printed parts
    let (g, c, f) = (
        nums(&v["gravity"], "gravity"),
        nums(&v["coriolis"], "coriolis"),
        nums(&v["friction"], "friction"),
    );
    for k in 0..2 {
        let sum = m[(k, 0)] * ddq[0] + m[(k, 1)] * ddq[1] + c[k] + g[k] + f[k];
        assert_close(sum, tau[k], 1e-12, "printed parts add up to tau");
    }
    // regressor · params = tau
    let params = nums(&v["params"], "params");
    let names: Vec<&str> = v["param_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    assert_eq!(params.len(), names.len());
    assert_eq!(params.len(), 24, "2 bodies x 10 + 2 joints x (fv, fc)");
    assert_eq!(
        &names[..10],
        &[
            "link1.m",
            "link1.mx",
            "link1.my",
            "link1.mz",
            "link1.ixx",
            "link1.ixy",
            "link1.iyy",
            "link1.ixz",
            "link1.iyz",
            "link1.izz"
        ]
    );
    assert_eq!(
        &names[20..],
        &["joint1.fv", "joint1.fc", "joint2.fv", "joint2.fc"]
    );
    let y = matrix(&v["regressor"], 2, params.len(), "regressor");
    let yp = &y * dvec(&params);
    assert_vec_close(yp.as_slice(), &tau, 1e-12, "regressor · params = tau");
}

#[test]
fn eval_with_tau_adds_forward_dynamics() {
    let mut args = EVAL_2LINK.to_vec();
    args.extend(["--tau", "1.5,-2"]);
    let v = run_json(&args);
    let ddq = nums(&v["ddq"], "ddq");
    let model = load(&repo("robots/planar_2link.urdf"), true);
    let mut ws = Workspace::new(&model);
    let expected = fd(&model, &mut ws, &[0.3, -0.5], &[0.1, 0.2], &[1.5, -2.0]);
    assert_vec_close(&ddq, &expected, 1e-15, "ddq");
    // and it inverts: tau of that ddq is the given tau
    let tau = rnea(&model, &mut ws, &[0.3, -0.5], &[0.1, 0.2], &ddq);
    assert_vec_close(&tau, &[1.5, -2.0], 1e-10, "RNEA(ddq)");
}

#[test]
fn vector_options_accept_a_leading_minus_both_ways() {
    let a = run_json(&[
        "eval",
        "robots/planar_2link.urdf",
        "--q=-0.3,0.5",
        "--dq=-1,2",
    ]);
    let b = run_json(&[
        "eval",
        "robots/planar_2link.urdf",
        "--q",
        "-0.3,0.5",
        "--dq",
        "-1,2",
    ]);
    assert_eq!(a["tau"], b["tau"]);
    assert_eq!(a["mass_matrix"], b["mass_matrix"]);
    let model = load(&repo("robots/planar_2link.urdf"), true);
    let mut ws = Workspace::new(&model);
    let tau = rnea(&model, &mut ws, &[-0.3, 0.5], &[-1.0, 2.0], &[0.0, 0.0]);
    assert_vec_close(&nums(&a["tau"], "tau"), &tau, 1e-15, "--q=-0.3,0.5");
    // omitted --dq/--ddq are zeros
    let z = run_json(&["eval", "robots/planar_2link.urdf", "--q=-0.3,0.5"]);
    let g = rnea(&model, &mut ws, &[-0.3, 0.5], &[0.0, 0.0], &[0.0, 0.0]);
    assert_vec_close(&nums(&z["tau"], "tau"), &g, 1e-15, "zeros by default");
    assert_eq!(z["tau"], z["gravity"]);
}

#[test]
fn eval_options_frame_no_friction_gravity_lock() {
    let v = run_json(&[
        "eval",
        "robots/planar_3link.urdf",
        "--q",
        "0.1,0.2,0.3",
        "--dq",
        "1,-1,0.5",
        "--frame",
        "link2",
        "--no-friction",
        "--gravity",
        "0,0,0",
    ]);
    assert_eq!(v["frame"]["name"], "link2");
    let names: Vec<&str> = v["param_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    assert_eq!(names.len(), 30, "--no-friction drops the friction columns");
    assert!(names
        .iter()
        .all(|n| !n.ends_with(".fv") && !n.ends_with(".fc")));
    assert!(nums(&v["friction"], "friction").iter().all(|x| *x == 0.0));
    assert!(nums(&v["gravity"], "gravity").iter().all(|x| *x == 0.0));
    let j = matrix(&v["jacobian"], 6, 3, "jacobian");
    assert!(
        j.column(2).iter().all(|x| *x == 0.0),
        "link2's frame does not move with joint3"
    );

    let with_f = run_json(&[
        "eval",
        "robots/planar_3link.urdf",
        "--q",
        "0.1,0.2,0.3",
        "--dq",
        "1,-1,0.5",
    ]);
    let f = nums(&with_f["friction"], "friction");
    assert!(
        f.iter().all(|x| x.abs() > 0.0),
        "planar_3link has friction: {f:?}"
    );

    let p = run_json(&[
        "eval",
        "tests/fixtures/reference/urdf/panda.urdf",
        "--q",
        "0,0,0,-1.5,0,1.5,0.7",
        "--lock",
        "panda_finger_joint1=0",
    ]);
    assert_eq!(p["joints"].as_array().unwrap().len(), 7);
    let free = run_json(&[
        "eval",
        "tests/fixtures/reference/urdf/panda.urdf",
        "--q",
        "0,0,0,-1.5,0,1.5,0.7,0.02",
    ]);
    assert_eq!(free["joints"].as_array().unwrap().len(), 8);
    assert_eq!(free["joints"][7], "panda_finger_joint1");
}

#[test]
fn inspect_json_summary() {
    let v = run_json(&["inspect", "robots/planar_2link.urdf", "--json"]);
    for key in [
        "name",
        "dof",
        "joints",
        "links",
        "total_mass",
        "frames",
        "base_parameters",
    ] {
        assert!(v.get(key).is_some(), "inspect --json lacks `{key}`");
    }
    assert_eq!(v["name"], "planar_2link");
    assert_eq!(v["dof"], 2);
    let joints = v["joints"].as_array().unwrap();
    assert_eq!(joints.len(), 2);
    for j in joints {
        for key in [
            "name", "type", "parent", "child", "axis", "lower", "upper", "mimic",
        ] {
            assert!(j.get(key).is_some(), "joint lacks `{key}`: {j}");
        }
        assert_eq!(j["type"], "revolute");
        assert!(j["mimic"].is_null());
        assert_eq!(nums(&j["axis"], "axis"), [0.0, -1.0, 0.0]);
    }
    assert_eq!(joints[0]["name"], "joint1");
    assert_eq!(joints[0]["parent"], "base_link");
    assert_eq!(joints[0]["child"], "link1");
    let model = load(&repo("robots/planar_2link.urdf"), true);
    assert_eq!(joints[1]["lower"].as_f64(), model.coords()[1].lower);
    assert_eq!(joints[1]["upper"].as_f64(), model.coords()[1].upper);
    assert!(model.coords()[1].lower.is_some_and(|l| l < -6.0));
    let links = v["links"].as_array().unwrap();
    let lnames: Vec<&str> = links.iter().map(|l| l["name"].as_str().unwrap()).collect();
    assert_eq!(
        lnames,
        ["base_link", "link1", "link2", "tool"],
        "every link, fixed ones too"
    );
    for l in links {
        assert!(l["mass"].is_number() && nums(&l["com"], "com").len() == 3);
    }
    assert_eq!(links[2]["mass"], 2.3);
    assert_eq!(nums(&links[1]["com"], "com"), [0.5, 0.0, 0.0]);
    assert_close(v["total_mass"].as_f64().unwrap(), 3.1, 1e-12, "total_mass");
    let frames: Vec<&str> = v["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    assert_eq!(frames, ["base_link", "link1", "link2", "tool"]);
    assert_eq!(v["base_parameters"]["inertial"], 6);
    assert_eq!(v["base_parameters"]["with_friction"], 10);

    let u = run_json(&["inspect", "--json", "robots/ur5.urdf"]);
    assert_eq!(u["dof"], 6);
    assert_eq!(u["base_parameters"]["inertial"], 36);
    let s = run_json(&["inspect", "--json", "robots/scara_rrpr.urdf"]);
    let types: Vec<&str> = s["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["type"].as_str().unwrap())
        .collect();
    assert_eq!(types, ["revolute", "revolute", "prismatic", "revolute"]);
}

#[test]
fn inspect_shows_the_panda_mimic() {
    let v = run_json(&[
        "inspect",
        "--json",
        "tests/fixtures/reference/urdf/panda.urdf",
    ]);
    assert_eq!(v["dof"], 8);
    let joints = v["joints"].as_array().unwrap();
    let f2 = joints
        .iter()
        .find(|j| j["name"] == "panda_finger_joint2")
        .expect("the mimic follower is listed");
    assert_eq!(f2["type"], "prismatic");
    let m = &f2["mimic"];
    assert_eq!(m["joint"], "panda_finger_joint1");
    assert_eq!(m["multiplier"], 1.0);
    assert_eq!(m["offset"], 0.0);
    for j in joints.iter().filter(|j| j["name"] != "panda_finger_joint2") {
        assert!(j["mimic"].is_null(), "{} is no mimic", j["name"]);
    }
    let f1 = joints
        .iter()
        .find(|j| j["name"] == "panda_finger_joint1")
        .unwrap();
    assert_eq!(f1["lower"], 0.0);
    assert_eq!(f1["upper"], 0.04);
    let links: Vec<&str> = v["links"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["name"].as_str().unwrap())
        .collect();
    assert!(links.contains(&"panda_hand_tcp") && links.contains(&"panda_rightfinger"));
    let locked = run_json(&[
        "inspect",
        "--json",
        "tests/fixtures/reference/urdf/panda.urdf",
        "--lock",
        "panda_finger_joint1=0",
    ]);
    assert_eq!(locked["dof"], 7);
    assert_eq!(
        locked["links"].as_array().unwrap().len(),
        links.len(),
        "locking keeps every link"
    );
}

#[test]
fn inspect_human_summary_runs_on_every_robot() {
    for f in robot_files() {
        let o = run(&["inspect", &f]);
        assert_eq!(o.status.code(), Some(0), "{f}: {}", stderr(&o));
        let out = stdout(&o);
        assert!(out.contains("base parameters"), "{f}: {out}");
    }
}

#[test]
fn unlimited_joints_have_null_limits() {
    let dir = std::env::temp_dir().join(format!("sensorless_cli_model_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("wheel.urdf");
    std::fs::write(
        &path,
        r#"<robot name="wheel"><link name="base"/>
        <link name="w"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
        <joint name="spin" type="continuous"><parent link="base"/><child link="w"/><axis xyz="0 0 1"/></joint></robot>"#,
    )
    .unwrap();
    let v = run_json(&["inspect", "--json", path.to_str().unwrap()]);
    let j = &v["joints"][0];
    assert_eq!(j["type"], "continuous");
    assert!(j["lower"].is_null() && j["upper"].is_null(), "{j}");
    std::fs::remove_dir_all(&dir).ok();
}

/// What the error for each invalid file must mention (tests/fixtures/invalid/README.md):
/// every string of `all`, and at least one of `any` when it is not empty.
const CULPRITS: &[(&str, &[&str], &[&str])] = &[
    ("malformed_xml.urdf", &[], &["line 12", "12:", "link1"]),
    ("bad_number_token.urdf", &["joint2", "abc"], &[]),
    ("wrong_count.urdf", &["joint2"], &[]),
    ("unknown_parent.urdf", &["joint2", "lnk1"], &[]),
    ("unknown_child.urdf", &["joint2", "link2"], &[]),
    ("two_parents.urdf", &["link2"], &[]),
    ("cycle.urdf", &[], &["link1", "link2"]),
    ("two_roots.urdf", &["stray"], &[]),
    ("duplicate_link.urdf", &["link1"], &[]),
    ("duplicate_joint.urdf", &["joint1"], &[]),
    ("floating_joint.urdf", &["joint2", "floating"], &[]),
    ("planar_joint.urdf", &["joint2", "planar"], &[]),
    ("mimic_unknown_leader.urdf", &["joint2", "joint9"], &[]),
    ("zero_axis.urdf", &["joint2"], &[]),
    ("negative_mass.urdf", &["link2"], &[]),
    ("nan_value.urdf", &["joint2"], &[]),
    ("inf_value.urdf", &["link2"], &[]),
    ("lower_gt_upper.urdf", &["joint2"], &[]),
];

#[test]
fn every_invalid_urdf_exits_2_naming_its_culprit() {
    let dir = repo("tests/fixtures/invalid");
    let readme = std::fs::read_to_string(format!("{dir}/README.md")).unwrap();
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != "README.md")
        .collect();
    files.sort();
    assert_eq!(
        files.len(),
        CULPRITS.len(),
        "a culprit for every file: {files:?}"
    );
    let mut failures = Vec::new();
    for file in &files {
        let (_, all, any) = CULPRITS
            .iter()
            .find(|(f, _, _)| f == file)
            .unwrap_or_else(|| panic!("{file}: not in the culprit table"));
        assert!(
            readme.contains(&format!("`{file}`")),
            "{file}: listed in the README"
        );
        let rel = format!("tests/fixtures/invalid/{file}");
        let err = run_bad(&["inspect", &rel]);
        let low = err.to_lowercase();
        let mut missing: Vec<&str> = all
            .iter()
            .copied()
            .filter(|s| !low.contains(&s.to_lowercase()))
            .collect();
        if !any.is_empty() && !any.iter().any(|s| low.contains(&s.to_lowercase())) {
            missing.push("one of the alternatives");
        }
        if !err.contains(file.as_str()) {
            missing.push("the file name");
        }
        if !missing.is_empty() {
            failures.push(format!(
                "{file}: stderr lacks {missing:?} (all {all:?}, any {any:?}): {}",
                err.trim()
            ));
        }
        // the library reports the same
        let lib = sensorless::model::Model::from_urdf_file(&repo(&rel), &Default::default());
        assert!(lib.is_err(), "{file}: the library loader accepts it");
    }
    assert!(
        failures.is_empty(),
        "culprits not named:\n{}",
        failures.join("\n")
    );
}

#[test]
fn nonphysical_inertia_warns_and_strict_refuses() {
    let f = "tests/fixtures/nonphysical_inertia.urdf";
    let o = run(&["inspect", f]);
    assert_eq!(o.status.code(), Some(0), "loads: {}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("warning") && err.contains("link1"),
        "warning naming link1: {err}"
    );
    assert!(!stdout(&o).contains("warning:"), "warnings on stderr only");
    let o = run(&["inspect", "--json", f]);
    assert_eq!(o.status.code(), Some(0));
    serde_json::from_str::<Value>(&stdout(&o)).expect("stdout stays pure JSON");
    let err = run_bad(&["inspect", "--strict", f]);
    assert!(err.contains("link1"), "--strict names link1: {err}");
}

#[test]
fn bad_command_lines_exit_2() {
    let err = run_bad(&["inspect", "no/such/file.urdf"]);
    assert!(err.contains("no/such/file.urdf"), "names the file: {err}");
    let err = run_bad(&["eval", "no/such/file.urdf", "--q", "0"]);
    assert!(err.contains("no/such/file.urdf"), "names the file: {err}");

    let err = run_bad(&["eval", "robots/planar_2link.urdf", "--q", "0.1"]);
    assert!(
        err.contains("joint1") && err.contains("joint2"),
        "names the joints: {err}"
    );
    let err = run_bad(&[
        "eval",
        "robots/planar_2link.urdf",
        "--q",
        "0.1,0.2",
        "--dq",
        "1,2,3",
    ]);
    assert!(err.contains("--dq") && err.contains("joint1"), "{err}");

    let err = run_bad(&[
        "eval",
        "robots/planar_2link.urdf",
        "--q",
        "0.1,0.2",
        "--frame",
        "nope",
    ]);
    assert!(err.contains("nope"), "names the frame: {err}");

    let err = run_bad(&[
        "eval",
        "robots/planar_2link.urdf",
        "--q",
        "0.1,0.2",
        "--lock",
        "nonexistent=0",
    ]);
    assert!(err.contains("nonexistent"), "names the joint: {err}");
    let err = run_bad(&[
        "inspect",
        "robots/planar_2link.urdf",
        "--lock",
        "nonexistent=0",
    ]);
    assert!(err.contains("nonexistent"), "{err}");
    run_bad(&["inspect", "robots/planar_2link.urdf", "--lock", "joint1"]);
    run_bad(&[
        "inspect",
        "robots/planar_2link.urdf",
        "--lock",
        "joint1=abc",
    ]);

    let err = run_bad(&["eval", "robots/planar_2link.urdf", "--q", "0.1,NaN"]);
    assert!(err.to_lowercase().contains("nan"), "{err}");
    run_bad(&["eval", "robots/planar_2link.urdf", "--q", "0.1,inf"]);
    run_bad(&["eval", "robots/planar_2link.urdf", "--q", "0.1,x"]);
    run_bad(&[
        "eval",
        "robots/planar_2link.urdf",
        "--q",
        "0.1,0.2",
        "--gravity",
        "0,0",
    ]);
    run_bad(&["eval", "robots/planar_2link.urdf"]); // --q is required
    run_bad(&["frobnicate"]);
}
