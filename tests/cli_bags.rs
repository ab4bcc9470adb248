//! ROS 2 bags through the binary: `--log run.mcap|run.db3|bag_dir/ [--topic]` on estimate,
//! identify and calibrate, and `estimate --out x.mcap`.
//!
//! The fixtures (tests/fixtures/bags, made by scripts/make_test_bags.py with PyPI's `rosbags`)
//! hold one UR5 log as a CSV and as bags whose messages name the joints in a changing order plus
//! a gripper joint the URDF does not have, stamped with the CSV's t while their receive times lag
//! 0.2-0.3 ms behind (and one bag without stamps, whose receive times are the CSV's t).

use crate::common::{repo, run_bin as run};
use sensorless::io::bag::{decode, JointState, Time, WrenchStamped};
use std::collections::HashMap;
use std::process::Output;

fn bags(rel: &str) -> String {
    repo(&format!("tests/fixtures/bags/{rel}"))
}

fn ur5() -> String {
    repo("robots/ur5.urdf")
}

fn ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "sensorless {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Exit code 2 and stderr, which must name every string of `says`.
fn refused(args: &[&str], says: &[&str]) -> String {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{}: {err}", args.join(" "));
    assert!(out.stdout.is_empty(), "nothing on stdout on an error");
    for s in says {
        assert!(err.contains(s), "expected '{s}' in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    err
}

/// Every form of the same recording.
fn bag_inputs() -> Vec<String> {
    vec![
        bags("ur5_mcap"),
        bags("ur5_mcap/ur5_mcap.mcap"),
        bags("ur5_db3/"),
        bags("ur5_db3/ur5_db3.db3"),
        bags("ur5_unstamped_db3"),
    ]
}

#[test]
fn a_bag_gives_the_csv_estimate_byte_for_byte() {
    let csv = bags("ur5_log.csv");
    for flags in [
        &[][..],
        &["--adapt", "masses", "--cutoff-hz", "25", "--wrench"][..],
    ] {
        let urdf = ur5();
        let with = |log: &str| {
            let mut a = vec!["estimate", "--urdf", &urdf, "--log", log];
            a.extend_from_slice(flags);
            ok(&a).stdout
        };
        let reference = with(&csv);
        assert!(reference.len() > 10_000, "a real output");
        for bag in bag_inputs() {
            let got = with(&bag);
            assert!(
                got == reference,
                "{bag} {flags:?}: output differs from the CSV's"
            );
        }
    }
}

#[test]
fn identify_and_calibrate_read_bags_as_the_csv() {
    let csv = bags("ur5_log.csv");
    let identify = |log: &str| {
        ok(&[
            "identify",
            "--urdf",
            &ur5(),
            "--log",
            log,
            "--params",
            "friction",
            "--json",
        ])
        .stdout
    };
    let reference = identify(&csv);
    for bag in [bags("ur5_mcap"), bags("ur5_db3")] {
        assert!(identify(&bag) == reference, "identify on {bag}");
    }
    let dir = tempfile_dir("calibrate");
    let calibrate = |log: &str, name: &str| {
        let out = format!("{dir}/{name}.toml");
        ok(&[
            "calibrate",
            "--urdf",
            &ur5(),
            "--log",
            log,
            "--cutoff-hz",
            "20",
            "--out",
            &out,
        ]);
        let text = std::fs::read_to_string(&out).unwrap();
        // the first line is the command that wrote it, which names the log
        assert!(
            text.starts_with("# Written by") && text.contains(log),
            "{text}"
        );
        text.lines().skip(1).collect::<Vec<_>>().join("\n")
    };
    let reference = calibrate(&csv, "csv");
    assert!(reference.contains("contact"), "{reference}");
    assert_eq!(calibrate(&bags("ur5_mcap"), "mcap"), reference);
    std::fs::remove_dir_all(&dir).ok();
}

/// The bag's messages: (receive time ns, the message).
fn mcap_messages(path: &str, topic: &str) -> Vec<(u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == topic)
        .map(|m| (m.log_time, m.data.into_owned()))
        .collect()
}

#[test]
fn header_stamps_are_used_and_receive_times_without_them() {
    // the fixture is what the test says it is: stamps = the CSV's t, receive times later, the
    // joints in another order and a joint the URDF lacks
    let messages = mcap_messages(&bags("ur5_mcap/ur5_mcap.mcap"), "/joint_states");
    let csv = std::fs::read_to_string(bags("ur5_log.csv")).unwrap();
    let first_t: f64 = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(messages.len(), csv.lines().count() - 1);
    let (receive, data) = &messages[0];
    let m: JointState = decode(data).unwrap();
    assert_eq!(m.header.stamp.nanos() as f64 / 1e9, first_t);
    assert!(*receive as i64 > m.header.stamp.nanos() + 100_000);
    assert!(m.name.iter().any(|n| n == "gripper_finger_joint"));
    assert_ne!(m.name[0], "shoulder_pan_joint");
    // the output's t is the stamp (so the run equals the CSV's, tested above), and the bag read
    // by receive time would differ: shift the stamps' role by reading the unstamped bag, whose
    // receive times are the CSV's t and which gives the same output too
    let out = |log: &str| {
        ok(&[
            "estimate",
            "--urdf",
            &ur5(),
            "--log",
            log,
            "--cutoff-hz",
            "20",
        ])
        .stdout
    };
    let stamped = out(&bags("ur5_mcap"));
    let unstamped = out(&bags("ur5_unstamped_db3"));
    assert!(stamped == unstamped);
    let t_column: Vec<String> = String::from_utf8(stamped)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().to_string())
        .collect();
    for ((receive, _), t) in messages.iter().zip(&t_column) {
        let t: f64 = t.parse().unwrap();
        assert!(
            (*receive as f64 / 1e9 - t) > 1e-4,
            "t is not the receive time"
        );
    }
}

#[test]
fn bad_bags_and_topics_are_named() {
    let bag = bags("errors_mcap");
    let urdf = ur5();
    let est = |topic: Option<&str>, says: &[&str]| {
        let mut a = vec!["estimate", "--urdf", &urdf, "--log", &bag];
        if let Some(t) = topic {
            a.extend(["--topic", t]);
        }
        let mut says = says.to_vec();
        says.push("errors_mcap");
        if let Some(t) = topic {
            says.push(t);
        }
        refused(&a, &says)
    };
    let e = est(
        None,
        &["no topic '/joint_states'", "/unsorted", "/no_effort"],
    );
    assert!(
        !e.contains("/chatter"),
        "only JointState topics are offered: {e}"
    );
    est(Some("/chatter"), &["message 1", "std_msgs/msg/String"]);
    est(
        Some("/unsorted"),
        &["message 3", "header stamp", "not after message 2"],
    );
    est(Some("/no_effort"), &["message 2", "effort has 0 values"]);
    est(
        Some("/partial_velocity"),
        &["message 3", "no velocity", "message 1"],
    );
    est(
        Some("/missing_joint"),
        &["message 2", "no joint 'elbow_joint'", "wrist_1_joint"],
    );
    est(
        Some("/nan"),
        &["message 4", "position", "shoulder_lift_joint", "NaN"],
    );
    est(Some("/lost_stamp"), &["message 2", "header stamp is zero"]);
    est(
        Some("/absent"),
        &["no topic '/absent'", "/partial_velocity"],
    );
    // options of the other format
    refused(
        &[
            "estimate",
            "--urdf",
            &ur5(),
            "--log",
            &bags("ur5_db3"),
            "--columns",
            "q=p_{i}",
        ],
        &["ur5_db3", "--columns applies to CSV logs"],
    );
    refused(
        &[
            "estimate",
            "--urdf",
            &ur5(),
            "--log",
            &bags("ur5_log.csv"),
            "--topic",
            "/joint_states",
        ],
        &["ur5_log.csv", "--topic applies to ROS 2 bags"],
    );
    // files that only claim to be bags
    let dir = tempfile_dir("broken");
    for (name, says) in [("x.mcap", "invalid MCAP"), ("x.db3", "sqlite3")] {
        let path = format!("{dir}/{name}");
        std::fs::write(&path, b"t,q.a\n0,1\n").unwrap();
        refused(
            &["estimate", "--urdf", &ur5(), "--log", &path],
            &[&path, says],
        );
    }
    // a truncated MCAP
    let whole = std::fs::read(bags("ur5_mcap/ur5_mcap.mcap")).unwrap();
    let path = format!("{dir}/cut.mcap");
    std::fs::write(&path, &whole[..whole.len() / 2]).unwrap();
    refused(&["estimate", "--urdf", &ur5(), "--log", &path], &[&path]);
    // identify names the bag's problems alike
    refused(
        &[
            "identify",
            "--urdf",
            &ur5(),
            "--log",
            &bag,
            "--topic",
            "/nan",
            "--params",
            "friction",
        ],
        &["errors_mcap", "/nan", "message 4"],
    );
}

fn tempfile_dir(tag: &str) -> String {
    let dir =
        std::env::temp_dir().join(format!("sensorless-cli-bags-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.display().to_string()
}

fn csv_columns(text: &str) -> HashMap<String, Vec<f64>> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut cols: HashMap<String, Vec<f64>> = HashMap::new();
    for line in lines {
        for (name, v) in header.iter().zip(line.split(',')) {
            cols.entry(name.to_string())
                .or_default()
                .push(v.parse().unwrap());
        }
    }
    cols
}

#[test]
fn the_mcap_output_holds_the_wrench_in_the_frame_and_the_residual() {
    let dir = tempfile_dir("out");
    let out = format!("{dir}/estimate.mcap");
    let args = ["--urdf", &ur5(), "--cutoff-hz", "20", "--wrench"];
    let csv = ok(&[&["estimate", "--log", &bags("ur5_log.csv")][..], &args].concat()).stdout;
    let quiet = ok(&[
        &["estimate", "--log", &bags("ur5_db3"), "--out", &out][..],
        &args,
    ]
    .concat());
    assert!(quiet.stdout.is_empty());
    let cols = csv_columns(&String::from_utf8(csv).unwrap());
    let model = crate::common::load(&ur5(), true);
    let joints = model.coord_names();
    let frame = model.default_frame();
    let frame_name = &model.frames()[frame].name;
    let log = csv_columns(&std::fs::read_to_string(bags("ur5_log.csv")).unwrap());
    let wrenches = mcap_messages(&out, "/sensorless/wrench");
    let taus = mcap_messages(&out, "/sensorless/tau_ext");
    let rows = cols["t"].len();
    assert_eq!((wrenches.len(), taus.len()), (rows, rows));
    let mut ws = sensorless::dynamics::Workspace::new(&model);
    for k in 0..rows {
        let t = cols["t"][k];
        let stamp = Time::from_seconds(t);
        let w: WrenchStamped = decode(&wrenches[k].1).unwrap();
        assert_eq!((w.header.stamp, &w.header.frame_id), (stamp, frame_name));
        assert_eq!(wrenches[k].0, stamp.nanos() as u64);
        // back to world axes: R · f_frame = f_world
        let q: Vec<f64> = joints.iter().map(|j| log[&format!("q.{j}")][k]).collect();
        let rot = sensorless::dynamics::frame_pose(&model, &mut ws, &q, frame).rot;
        let f = rot * nalgebra::Vector3::new(w.wrench.force.x, w.wrench.force.y, w.wrench.force.z);
        let m =
            rot * nalgebra::Vector3::new(w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z);
        for (i, name) in ["fx", "fy", "fz", "mx", "my", "mz"].iter().enumerate() {
            let want = cols[*name][k];
            let got = if i < 3 { f[i] } else { m[i - 3] };
            assert!(
                (got - want).abs() <= 1e-12 * want.abs().max(1.0),
                "row {k} {name}: {got} vs {want}"
            );
        }
        let tau: JointState = decode(&taus[k].1).unwrap();
        assert_eq!(tau.name, joints);
        assert!(tau.position.is_empty() && tau.velocity.is_empty());
        for (j, name) in joints.iter().enumerate() {
            assert_eq!(tau.effort[j], cols[&format!("tau_ext.{name}")][k]);
        }
    }
    // the schemas say what the messages are, in ros2msg, for Foxglove and PlotJuggler
    let bytes = std::fs::read(&out).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut found: Vec<(String, String, String, String)> = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().unwrap();
            (
                c.topic.clone(),
                c.message_encoding.clone(),
                s.name.clone(),
                s.encoding.clone(),
            )
        })
        .collect();
    found.sort();
    let want = |topic: &str, ty: &str| (topic.into(), "cdr".into(), ty.into(), "ros2msg".into());
    assert_eq!(
        found,
        vec![
            want("/sensorless/tau_ext", "sensor_msgs/msg/JointState"),
            want("/sensorless/wrench", "geometry_msgs/msg/WrenchStamped"),
        ]
    );
    // --contacts has no place in the bag
    refused(
        &[
            &[
                "estimate",
                "--log",
                &bags("ur5_db3"),
                "--out",
                &out,
                "--contacts",
            ][..],
            &args,
        ]
        .concat(),
        &["--contacts", "MCAP"],
    );
    std::fs::remove_dir_all(&dir).ok();
}
