//! Bad input through the real binary: every case must exit with code 2, name the culprit (the
//! joint or link, or the row and column of a log) on stderr, and never panic. And the other side:
//! real robot URDFs load (with warnings where their inertias are not physical).
//!
//! URDF cases are small edits of one valid 2-link robot, written to a temporary directory; the
//! log cases are the files of `tests/fixtures/bad_logs/` (see its README), run through
//! `sensorless estimate --urdf robots/planar_2link.urdf --log FILE`. The 20 one-defect files of
//! `tests/fixtures/invalid/` are run here too.

use crate::common::{repo, run_bin, stderr_text};
use std::path::{Path, PathBuf};
use std::process::Output;

/// Checks one bad-input run: exit code 2, every culprit on stderr (case-insensitive), no panic,
/// nothing but a clean error on stdout. Returns what is wrong, if anything.
fn check_bad(what: &str, o: &Output, culprits: &[&str]) -> Option<String> {
    let err = stderr_text(o);
    let low = err.to_lowercase();
    let mut wrong = Vec::new();
    if o.status.code() != Some(2) {
        wrong.push(format!("exit code {:?}, expected 2", o.status.code()));
    }
    if low.contains("panicked") || low.contains("backtrace") || low.contains("stack overflow") {
        wrong.push("a panic".to_string());
    }
    for c in culprits {
        if !low.contains(&c.to_lowercase()) {
            wrong.push(format!("no '{c}' in the message"));
        }
    }
    if !err.trim_start().starts_with("error:") && !err.contains("\nerror:") {
        wrong.push("no 'error:' line".to_string());
    }
    (!wrong.is_empty()).then(|| format!("{what}: {}\n    stderr: {}", wrong.join("; "), err.trim()))
}

/// A scratch directory for this test binary's files.
fn scratch() -> PathBuf {
    let d = std::env::temp_dir().join(format!("sensorless-bad-input-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(dir: &Path, name: &str, body: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p.display().to_string()
}

/// The valid robot every URDF case edits: `base -joint1-> link1 -joint2-> link2`, about z.
const BASE: &str = r#"<?xml version="1.0"?>
<robot name="case">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0.25 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.2 0 0"/><mass value="2.0"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/></inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/>
  </joint>
</robot>
"#;

/// `BASE` with each `(from, to)` replaced; every `from` must occur exactly once.
fn edit(edits: &[(&str, &str)]) -> String {
    let mut s = BASE.to_string();
    for (from, to) in edits {
        assert_eq!(s.matches(from).count(), 1, "'{from}' must occur once");
        s = s.replace(from, to);
    }
    s
}

const LINK2_INERTIAL: &str = r#"<inertial><origin xyz="0.2 0 0"/><mass value="2.0"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/></inertial>"#;
const LINK1_INERTIAL: &str = r#"<inertial><origin xyz="0.25 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>"#;
const J2_OPEN: &str = r#"<joint name="joint2" type="revolute">"#;
const J2_ORIGIN: &str = r#"<origin xyz="0.5 0 0" rpy="0 0 0"/>"#;
const J2_LIMIT_LINE: &str = r#"<origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>"#;

/// One URDF case: a name (the file name), the text, the extra command-line flags, and what the
/// message must mention.
struct UrdfCase {
    name: &'static str,
    text: Vec<u8>,
    flags: &'static [&'static str],
    culprits: &'static [&'static str],
}

fn case(name: &'static str, text: String, culprits: &'static [&'static str]) -> UrdfCase {
    UrdfCase {
        name,
        text: text.into_bytes(),
        flags: &[],
        culprits,
    }
}

fn urdf_cases() -> Vec<UrdfCase> {
    let nonphysical = LINK2_INERTIAL.replace(
        r#"ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03""#,
        r#"ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.03""#,
    );
    let massless_inertia = LINK2_INERTIAL.replace(r#"<mass value="2.0"/>"#, r#"<mass value="0"/>"#);
    vec![
        case(
            "missing_mass.urdf",
            edit(&[(r#"<mass value="2.0"/>"#, "")]),
            &["link2", "<mass>"],
        ),
        case(
            "missing_inertia.urdf",
            edit(&[(
                r#"<inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/>"#,
                "",
            )]),
            &["link2", "<inertia>"],
        ),
        case(
            "missing_izz.urdf",
            edit(&[(r#"iyz="0" izz="0.03""#, r#"iyz="0""#)]),
            &["link2", "izz"],
        ),
        case(
            "joint_without_parent.urdf",
            edit(&[(r#"<parent link="link1"/>"#, "")]),
            &["joint2", "<parent>"],
        ),
        case(
            "parent_without_link.urdf",
            edit(&[(r#"<parent link="link1"/>"#, "<parent/>")]),
            &["joint2", "<parent>", "link"],
        ),
        case(
            "joint_without_type.urdf",
            edit(&[(J2_OPEN, r#"<joint name="joint2">"#)]),
            &["joint2", "type"],
        ),
        case(
            "misspelt_type.urdf",
            edit(&[(J2_OPEN, r#"<joint name="joint2" type="revolut">"#)]),
            &["joint2", "revolut"],
        ),
        case(
            "spherical_joint.urdf",
            edit(&[(J2_OPEN, r#"<joint name="joint2" type="spherical">"#)]),
            &["joint2", "spherical", "not supported"],
        ),
        case(
            "link_without_name.urdf",
            edit(&[(r#"<link name="link2">"#, "<link>")]),
            &["<link>", "line 7", "name"],
        ),
        case(
            "repeated_origin.urdf",
            edit(&[(J2_ORIGIN, &format!("{J2_ORIGIN}<origin xyz=\"0 0 1\"/>"))]),
            &["joint2", "<origin>", "more than once"],
        ),
        case(
            "repeated_inertial.urdf",
            edit(&[(LINK2_INERTIAL, &format!("{LINK2_INERTIAL}{LINK2_INERTIAL}"))]),
            &["link2", "<inertial>", "more than once"],
        ),
        case(
            "xacro_source.urdf",
            edit(&[(
                r#"<robot name="case">"#,
                r#"<robot name="case" xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:property name="l" value="0.5"/>"#,
            )]),
            &["xacro", "line 2"],
        ),
        case(
            "drake_planar_joint.urdf",
            edit(&[(
                "</robot>",
                r#"<link name="cart"/><drake:joint name="slider" type="planar"><parent link="link2"/><child link="cart"/></drake:joint></robot>"#,
            )]),
            &["slider", "planar"],
        ),
        case(
            "mimic_itself.urdf",
            edit(&[(J2_ORIGIN, &format!("{J2_ORIGIN}<mimic joint=\"joint2\"/>"))]),
            &["joint2", "itself"],
        ),
        case(
            "mimic_fixed_leader.urdf",
            edit(&[
                (
                    r#"<joint name="joint1" type="revolute">"#,
                    r#"<joint name="joint1" type="fixed">"#,
                ),
                (J2_ORIGIN, &format!("{J2_ORIGIN}<mimic joint=\"joint1\"/>")),
            ]),
            &["joint2", "joint1", "fixed"],
        ),
        case(
            "mimic_of_a_follower.urdf",
            edit(&[
                (J2_ORIGIN, &format!("{J2_ORIGIN}<mimic joint=\"joint1\"/>")),
                (
                    "</robot>",
                    &format!(
                        r#"<link name="link3">{}</link><joint name="joint3" type="revolute"><parent link="link2"/><child link="link3"/><origin xyz="0.4 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="joint2" multiplier="2"/></joint></robot>"#,
                        LINK1_INERTIAL
                    ),
                ),
            ]),
            &["joint3", "joint2", "mimic follower"],
        ),
        case(
            "coincident_axes.urdf",
            edit(&[
                (LINK1_INERTIAL, ""),
                (J2_ORIGIN, r#"<origin xyz="0 0 0.1"/>"#),
            ]),
            &["joint2", "singular"],
        ),
        case(
            "comma_separated_axis.urdf",
            edit(&[(J2_LIMIT_LINE, &J2_LIMIT_LINE.replace("0 0 1", "0,0,1"))]),
            &["joint2", "<axis>", "0,0,1", "3 finite numbers"],
        ),
        case(
            "huge_origin.urdf",
            edit(&[(J2_ORIGIN, r#"<origin xyz="1e12 0 0" rpy="0 0 0"/>"#)]),
            &["joint2", "1e12", "at most"],
        ),
        case(
            "nan_limit.urdf",
            edit(&[(
                r#"<axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/>
  </joint>
</robot>"#,
                r#"<axis xyz="0 0 1"/>
    <limit lower="nan" upper="3" effort="10" velocity="2"/>
  </joint>
</robot>"#,
            )]),
            &["joint2", "lower", "nan"],
        ),
        case(
            "negative_damping.urdf",
            edit(&[(
                J2_ORIGIN,
                &format!("{J2_ORIGIN}<dynamics damping=\"-0.5\"/>"),
            )]),
            &["joint2", "<dynamics>", "damping", "not negative"],
        ),
        case(
            "box_with_two_sizes.urdf",
            edit(&[(
                LINK2_INERTIAL,
                &format!(
                    "{LINK2_INERTIAL}<visual><geometry><box size=\"0.1 0.1\"/></geometry></visual>"
                ),
            )]),
            &["link2", "<visual><geometry><box>", "size"],
        ),
        case(
            "zero_quaternion.urdf",
            edit(&[
                (
                    r#"<robot name="case">"#,
                    r#"<robot name="case" version="1.1">"#,
                ),
                (J2_ORIGIN, r#"<origin xyz="0.5 0 0" quat_xyzw="0 0 0 0"/>"#),
            ]),
            &["joint2", "quat_xyzw"],
        ),
        case(
            "rpy_and_quaternion.urdf",
            edit(&[
                (
                    r#"<robot name="case">"#,
                    r#"<robot name="case" version="1.1">"#,
                ),
                (
                    J2_ORIGIN,
                    r#"<origin xyz="0.5 0 0" rpy="0 0 0" quat_xyzw="0 0 0 1"/>"#,
                ),
            ]),
            &["joint2", "both"],
        ),
        case(
            "self_loop.urdf",
            edit(&[(
                r#"<parent link="link1"/><child link="link2"/>"#,
                r#"<parent link="link2"/><child link="link2"/>"#,
            )]),
            &["link2", "loop"],
        ),
        case(
            "no_root.urdf",
            edit(&[(
                "</robot>",
                r#"<joint name="joint0" type="fixed"><parent link="link2"/><child link="base"/></joint></robot>"#,
            )]),
            &["loop", "base", "link1", "link2"],
        ),
        case(
            "no_links.urdf",
            r#"<robot name="nothing"></robot>"#.into(),
            &["no <link>"],
        ),
        case(
            "sdf_not_urdf.urdf",
            r#"<sdf version="1.6"><model name="m"/></sdf>"#.into(),
            &["<sdf>", "<robot>"],
        ),
        case(
            "empty_file.urdf",
            String::new(),
            &["empty_file.urdf", "XML"],
        ),
        case(
            "truncated.urdf",
            BASE[..BASE.len() / 2].to_string(),
            &["truncated.urdf", "malformed XML", "line"],
        ),
        UrdfCase {
            name: "not_utf8.urdf",
            text: b"<robot name=\"\xff\xfe\"><link name=\"base\"/></robot>".to_vec(),
            flags: &[],
            culprits: &["not_utf8.urdf", "utf-8"],
        },
        UrdfCase {
            name: "strict_nonphysical.urdf",
            text: edit(&[(LINK2_INERTIAL, &nonphysical)]).into_bytes(),
            flags: &["--strict"],
            culprits: &["link2", "triangle inequality"],
        },
        UrdfCase {
            name: "strict_massless_with_inertia.urdf",
            text: edit(&[(LINK2_INERTIAL, &massless_inertia)]).into_bytes(),
            flags: &["--strict"],
            culprits: &["link2", "mass 0"],
        },
        UrdfCase {
            name: "lock_out_of_the_file.urdf",
            text: BASE.as_bytes().to_vec(),
            flags: &["--lock", "joint9=0.1"],
            culprits: &["joint9"],
        },
    ]
}

#[test]
fn bad_urdfs_exit_2_naming_the_culprit() {
    let dir = scratch();
    let mut failures = Vec::new();
    let cases = urdf_cases();
    for c in &cases {
        let path = write(&dir, c.name, &c.text);
        let mut args = vec!["inspect", path.as_str()];
        args.extend_from_slice(c.flags);
        let o = run_bin(&args);
        let mut culprits = c.culprits.to_vec();
        culprits.push(c.name); // the file is named too
        if let Some(f) = check_bad(c.name, &o, &culprits) {
            failures.push(f);
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases fail:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

/// The same defect is reported by every command that reads a URDF, not just `inspect`.
#[test]
fn every_command_refuses_a_bad_urdf() {
    let dir = scratch();
    let path = write(
        &dir,
        "every_command.urdf",
        edit(&[(J2_OPEN, r#"<joint name="joint2" type="floating">"#)]).as_bytes(),
    );
    let log = repo("tests/fixtures/bad_logs/nan_value.csv");
    let runs: Vec<(&str, Vec<&str>)> = vec![
        ("inspect", vec!["inspect", &path]),
        ("eval", vec!["eval", &path, "--q", "0,0"]),
        ("estimate", vec!["estimate", "--urdf", &path, "--log", &log]),
        (
            "identify",
            vec![
                "identify", "--urdf", &path, "--log", &log, "--params", "masses",
            ],
        ),
        ("bench", vec!["bench", &path]),
    ];
    let failures: Vec<String> = runs
        .iter()
        .filter_map(|(what, args)| check_bad(what, &run_bin(args), &["joint2", "floating"]))
        .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The 20 one-defect files of tests/fixtures/invalid/ (their culprits: its README; the table is
/// checked in full by tests/cli_model.rs): exit 2, no panic, the file named.
#[test]
fn the_invalid_fixtures_exit_2_without_panic() {
    let dir = repo("tests/fixtures/invalid");
    let mut n = 0;
    let mut failures = Vec::new();
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "urdf") {
            n += 1;
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            let o = run_bin(&["inspect", &p.display().to_string()]);
            if let Some(f) = check_bad(&name, &o, &[&name]) {
                failures.push(f);
            }
        }
    }
    // 18 since no_moving_joint and singular_subtree load (tests/fixtures/edge, issue 16)
    assert!(n >= 18, "the invalid fixtures are there ({n})");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The joint-log cases of tests/fixtures/bad_logs/ (see its README): file, what the message must
/// name (row and column).
const LOG_CASES: &[(&str, &[&str])] = &[
    ("nan_value.csv", &["row 4", "q.joint2", "NaN"]),
    ("inf_value.csv", &["row 3", "tau.joint1", "inf"]),
    ("neg_infinity.csv", &["row 6", "q.joint1", "-Infinity"]),
    ("not_a_number.csv", &["row 5", "dq.joint1", "abc"]),
    ("empty_field.csv", &["row 3", "dq.joint2"]),
    ("short_row.csv", &["row 3", "tau.joint2", "6 fields", "7"]),
    ("long_row.csv", &["row 4", "8 fields", "7"]),
    ("missing_q_column.csv", &["row 1", "q.joint2"]),
    ("missing_tau_column.csv", &["row 1", "tau.joint1"]),
    ("missing_t_column.csv", &["row 1", "'t'"]),
    ("partial_dq.csv", &["row 1", "dq.joint2", "dq.joint1"]),
    ("duplicate_column.csv", &["row 1", "q.joint1", "twice"]),
    ("repeated_t.csv", &["row 4", "'t'", "0.001"]),
    ("decreasing_t.csv", &["row 5", "'t'", "0.0005"]),
    ("empty.csv", &["empty"]),
    ("header_only.csv", &["no data rows"]),
    ("no_header.csv", &["row 1", "header"]),
    ("invalid_utf8.csv", &["row 5", "utf-8"]),
    ("blank_lines_crlf.csv", &["row 6", "tau.joint2", "1.2.3"]),
];

#[test]
fn bad_logs_exit_2_naming_row_and_column() {
    let readme = std::fs::read_to_string(repo("tests/fixtures/bad_logs/README.md")).unwrap();
    let mut failures = Vec::new();
    for (file, culprits) in LOG_CASES {
        assert!(
            readme.contains(&format!("`{file}`")),
            "{file} in the README"
        );
        let path = format!("tests/fixtures/bad_logs/{file}");
        let o = run_bin(&[
            "estimate",
            "--urdf",
            "robots/planar_2link.urdf",
            "--log",
            &path,
        ]);
        let mut c = culprits.to_vec();
        c.push(file);
        if let Some(f) = check_bad(file, &o, &c) {
            failures.push(f);
        }
        if !o.stdout.is_empty()
            && String::from_utf8_lossy(&o.stdout)
                .into_owned()
                .to_lowercase()
                .contains("error")
        {
            failures.push(format!("{file}: an error on stdout"));
        }
    }
    let n = std::fs::read_dir(repo("tests/fixtures/bad_logs"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "csv")
        })
        .count();
    assert_eq!(n, LOG_CASES.len(), "a case for every file of bad_logs/");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// `identify` reads logs through the same reader: the same errors.
#[test]
fn identify_refuses_the_same_logs() {
    let mut failures = Vec::new();
    for (file, culprits) in LOG_CASES.iter().take(6) {
        let path = format!("tests/fixtures/bad_logs/{file}");
        let o = run_bin(&[
            "identify",
            "--urdf",
            "robots/planar_2link.urdf",
            "--log",
            &path,
            "--params",
            "masses",
        ]);
        if let Some(f) = check_bad(file, &o, culprits) {
            failures.push(f);
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn a_missing_log_or_urdf_is_named() {
    let o = run_bin(&[
        "estimate",
        "--urdf",
        "robots/planar_2link.urdf",
        "--log",
        "no/such/log.csv",
    ]);
    assert!(
        check_bad("missing log", &o, &["no/such/log.csv"]).is_none(),
        "{}",
        stderr_text(&o)
    );
    let o = run_bin(&[
        "estimate",
        "--urdf",
        "no/such/robot.urdf",
        "--log",
        "tests/fixtures/bad_logs/nan_value.csv",
    ]);
    assert!(
        check_bad("missing urdf", &o, &["no/such/robot.urdf"]).is_none(),
        "{}",
        stderr_text(&o)
    );
}

/// A log whose numbers are finite but so large that the estimate overflows must not come out as
/// NaN with exit code 0 ("never a wrong number quietly").
#[test]
fn a_log_that_overflows_the_estimate_is_refused() {
    let dir = scratch();
    let mut body = String::from("t,q.joint1,q.joint2,dq.joint1,dq.joint2,tau.joint1,tau.joint2\n");
    for k in 0..6 {
        body.push_str(&format!(
            "{},0.1,0.2,1e200,-1e200,1e300,0.8\n",
            k as f64 * 1e-3
        ));
    }
    let path = write(&dir, "huge.csv", body.as_bytes());
    let o = run_bin(&[
        "estimate",
        "--urdf",
        "robots/planar_2link.urdf",
        "--log",
        &path,
        "--cutoff-hz",
        "5",
    ]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.code() == Some(2) && !out.contains("NaN") && !out.contains("inf"),
        "exit {:?}, stdout: {out}",
        o.status.code()
    );
}

/// Deeply nested XML outside links and joints (which would overflow the stack of urdf-rs's XML
/// layer) loads, quickly: urdf-rs only sees the links and joints.
#[test]
fn deeply_nested_xml_does_not_overflow() {
    let dir = scratch();
    let n = 200_000;
    let body = edit(&[(
        "</robot>",
        &format!(
            "<gazebo>{}{}</gazebo></robot>",
            "<plugin>".repeat(n),
            "</plugin>".repeat(n)
        ),
    )]);
    let path = write(&dir, "deep.urdf", body.as_bytes());
    let t = std::time::Instant::now();
    let o = run_bin(&["inspect", &path]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    assert!(t.elapsed().as_secs_f64() < 20.0, "{:?}", t.elapsed());
}

/// Every real and public-style robot loads, evaluates to finite numbers, and says what is not
/// physical in it (stderr only, stdout stays JSON).
#[test]
fn real_robot_urdfs_load() {
    let mut files = Vec::new();
    for dir in [
        "robots",
        "tests/fixtures/reference/urdf",
        "tests/fixtures/robots",
    ] {
        for e in std::fs::read_dir(repo(dir)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "urdf") {
                files.push(p.display().to_string());
            }
        }
    }
    files.sort();
    assert!(files.len() >= 11, "{files:?}");
    for f in &files {
        let o = run_bin(&["inspect", "--json", f]);
        let err = stderr_text(&o);
        assert_eq!(o.status.code(), Some(0), "{f}: {err}");
        assert!(!err.contains("panicked"), "{f}: {err}");
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON on stdout");
        let dof = v["dof"].as_u64().unwrap() as usize;
        assert!(dof >= 1, "{f}");
        let warned: Vec<&str> = v["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w.as_str().unwrap())
            .collect();
        for w in &warned {
            assert!(err.contains(w), "{f}: warning '{w}' printed on stderr");
        }
        let q = vec!["0.3"; dof].join(",");
        let o = run_bin(&["eval", f, "--q", &q, "--dq", &vec!["-0.2"; dof].join(",")]);
        assert_eq!(o.status.code(), Some(0), "{f}: {}", stderr_text(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        for key in ["tau", "gravity", "coriolis"] {
            for x in v[key].as_array().unwrap() {
                assert!(x.as_f64().is_some_and(f64::is_finite), "{f}: {key} {x}");
            }
        }
    }
}

#[test]
fn nonphysical_public_style_robot_warns_and_strict_refuses() {
    let f = "tests/fixtures/robots/ros_style_gripper_arm.urdf";
    for args in [vec!["inspect", f], vec!["eval", f, "--q", "0,0,0,0,0"]] {
        let o = run_bin(&args);
        let err = stderr_text(&o);
        assert_eq!(o.status.code(), Some(0), "{err}");
        assert!(
            err.contains("warning:") && err.contains("wrist_link"),
            "{args:?}: a warning naming wrist_link: {err}"
        );
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        if args[0] == "inspect" {
            // inspect lists them in its summary too
            assert!(
                out.contains("warnings:") && out.contains("wrist_link"),
                "{out}"
            );
        } else {
            assert!(!out.contains("warning"), "warnings stay off eval's JSON");
            serde_json::from_str::<serde_json::Value>(&out).expect("pure JSON");
        }
    }
    let o = run_bin(&["inspect", "--json", f]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let w = v["warnings"].as_array().unwrap();
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(w[0].as_str().unwrap().contains("wrist_link"));
    let o = run_bin(&["inspect", "--strict", f]);
    assert!(
        check_bad("--strict", &o, &["wrist_link"]).is_none(),
        "{}",
        stderr_text(&o)
    );
}

#[test]
fn at_least_25_distinct_bad_input_cases() {
    let urdf = urdf_cases().len();
    let names: std::collections::HashSet<&str> = urdf_cases().iter().map(|c| c.name).collect();
    assert_eq!(names.len(), urdf, "distinct names");
    assert!(urdf + LOG_CASES.len() >= 25, "{urdf} + {}", LOG_CASES.len());
}
