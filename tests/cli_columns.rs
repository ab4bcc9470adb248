//! `estimate --columns/--time-unit` end to end: a UR RTDE-style recording and a libfranka-style
//! export (time in ms) give byte-for-byte the output of the same log in our own layout. The
//! `--columns` strings are README's.

use crate::common::repo;
use sensorless::dynamics::{inverse_dynamics, Workspace};
use std::fmt::Write as _;
use std::process::Command;

const UR_COLUMNS: &str = "t=timestamp,q=actual_q_{i},dq=actual_qd_{i},tau=target_moment_{i}";
const FRANKA_COLUMNS: &str = "t=time,q=q{i},dq=dq{i},tau=tau_J{i}";

/// One row: tick in ms, q, dq, tau.
type Row = (u64, Vec<f64>, Vec<f64>, Vec<f64>);

/// A synthetic joint log (also used by `cli_identify`).
pub(crate) struct Log {
    joints: Vec<String>,
    rows: Vec<Row>,
}

fn ur5_log() -> Log {
    ur5_log_with(1500, 1.0..f64::INFINITY)
}

/// `ticks` rows at 1 kHz of the UR5 on a smooth motion, its exact inverse dynamics, and a 4 N m
/// push on joint 2 while `t` is in `push`.
pub(crate) fn ur5_log_with(ticks: u64, push: std::ops::Range<f64>) -> Log {
    let model = crate::common::load(&repo("robots/ur5.urdf"), true);
    let mut ws = Workspace::new(&model);
    let n = model.dof();
    let rows = (0..ticks)
        .map(|k| {
            let t = k as f64 / 1000.0;
            let q: Vec<f64> = (0..n).map(|j| 0.3 * (t + j as f64).sin()).collect();
            let dq: Vec<f64> = (0..n).map(|j| 0.3 * (t + j as f64).cos()).collect();
            let ddq: Vec<f64> = (0..n).map(|j| -0.3 * (t + j as f64).sin()).collect();
            let mut tau = vec![0.0; n];
            inverse_dynamics(&model, &mut ws, &q, &dq, &ddq, None, &mut tau);
            if push.contains(&t) {
                tau[1] -= 4.0;
            }
            (k, q, dq, tau)
        })
        .collect();
    Log {
        joints: model.coord_names(),
        rows,
    }
}

/// The log as CSV: `header(i, joint, kind)` names the columns, `time(tick)` writes t.
pub(crate) fn csv(
    log: &Log,
    t_name: &str,
    name: impl Fn(usize, &str, &str) -> String,
    time: impl Fn(u64) -> String,
    extra: Option<&str>,
) -> String {
    let mut s = String::from(t_name);
    for kind in ["q", "dq", "tau"] {
        for (i, j) in log.joints.iter().enumerate() {
            let _ = write!(s, ",{}", name(i, j, kind));
        }
    }
    if let Some(e) = extra {
        let _ = write!(s, ",{e}");
    }
    s.push('\n');
    for (k, q, dq, tau) in &log.rows {
        s.push_str(&time(*k));
        for v in q.iter().chain(dq).chain(tau) {
            let _ = write!(s, ",{v:?}");
        }
        if extra.is_some() {
            s.push_str(",0.25");
        }
        s.push('\n');
    }
    s
}

fn estimate(dir: &std::path::Path, log: &str, flags: &[&str]) -> Vec<u8> {
    let path = dir.join("in.csv");
    std::fs::write(&path, log).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .args(["estimate", "--urdf", &repo("robots/ur5.urdf"), "--log"])
        .arg(&path)
        .args(["--cutoff-hz", "20"])
        .args(flags)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

#[test]
fn ur_and_franka_layouts_give_the_output_of_our_layout() {
    let dir = std::env::temp_dir().join(format!("sensorless-columns-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = ur5_log();
    let seconds = |k: u64| format!("{:?}", k as f64 / 1000.0);
    let ours = csv(&log, "t", |_, j, kind| format!("{kind}.{j}"), seconds, None);
    let reference = estimate(&dir, &ours, &[]);
    let ur_names = |i: usize, _: &str, kind: &str| match kind {
        "q" => format!("actual_q_{i}"),
        "dq" => format!("actual_qd_{i}"),
        _ => format!("target_moment_{i}"),
    };
    let ur = csv(
        &log,
        "timestamp",
        ur_names,
        seconds,
        Some("actual_TCP_pose_0"),
    );
    assert_eq!(estimate(&dir, &ur, &["--columns", UR_COLUMNS]), reference);
    let franka_names = |i: usize, _: &str, kind: &str| match kind {
        "tau" => format!("tau_J{i}"),
        k => format!("{k}{i}"),
    };
    let franka = csv(&log, "time", franka_names, |k| k.to_string(), None);
    let flags = ["--columns", FRANKA_COLUMNS, "--time-unit", "ms"];
    assert_eq!(estimate(&dir, &franka, &flags), reference);
    // without the time unit the steps read as 1 s: the 20 Hz cutoff is above that log's
    // Nyquist frequency, and estimate refuses it (exit 2) rather than give another result
    std::fs::write(dir.join("in.csv"), &franka).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .args(["estimate", "--urdf", &repo("robots/ur5.urdf"), "--log"])
        .arg(dir.join("in.csv"))
        .args(["--cutoff-hz", "20"])
        .args(&flags[..2])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("Nyquist"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_bad_columns_option_is_bad_usage_naming_the_entry() {
    let out = Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .args(["estimate", "--urdf", &repo("robots/ur5.urdf"), "--log", "-"])
        .args(["--columns", "q=actual_q,tau=x_{i}"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("--columns") && e.contains("'q=actual_q'"), "{e}");
}

/// Runs `sensorless ARGS…` in `dir`, expecting success; returns stdout.
pub(crate) fn run_ok(dir: &std::path::Path, args: &[&str]) -> Vec<u8> {
    let out = Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// `identify` and `calibrate` read the log through the same `--columns`/`--time-unit` mapping as
/// `estimate`: a libfranka-style export (time in ms, `q{i}`/`dq{i}`/`tau_J{i}`) gives the same fit
/// and the same thresholds file as our own layout.
#[test]
fn identify_and_calibrate_read_a_mapped_layout_as_our_own() {
    let dir = std::env::temp_dir().join(format!("sensorless-columns-fit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = ur5_log();
    let seconds = |k: u64| format!("{:?}", k as f64 / 1000.0);
    let ours = csv(&log, "t", |_, j, kind| format!("{kind}.{j}"), seconds, None);
    let franka_names = |i: usize, _: &str, kind: &str| match kind {
        "tau" => format!("tau_J{i}"),
        k => format!("{k}{i}"),
    };
    let franka = csv(&log, "time", franka_names, |k| k.to_string(), None);
    std::fs::write(dir.join("ours.csv"), &ours).unwrap();
    std::fs::write(dir.join("franka.csv"), &franka).unwrap();
    let urdf = repo("robots/ur5.urdf");
    let mapped = ["--columns", FRANKA_COLUMNS, "--time-unit", "ms"];

    // identify on the contact-free first second (the log pushes on joint 2 from t = 1 s)
    let identify = |log: &str, extra: &[&str]| {
        let mut args = vec!["identify", "--urdf", &urdf, "--log", log];
        args.extend(["--params", "masses", "--until", "0.95", "--json"]);
        args.extend(extra);
        run_ok(&dir, &args)
    };
    let fit_ours = identify("ours.csv", &[]);
    assert!(!fit_ours.is_empty());
    assert_eq!(identify("franka.csv", &mapped), fit_ours);

    let calibrate = |log: &str, out: &str, extra: &[&str]| {
        let mut args = vec!["calibrate", "--urdf", &urdf, "--log", log];
        args.extend(["--until", "0.95", "--out", out]);
        args.extend(extra);
        run_ok(&dir, &args);
        std::fs::read_to_string(dir.join(out)).unwrap()
    };
    let thresholds_ours = calibrate("ours.csv", "ours.toml", &[]);
    let thresholds_franka = calibrate("franka.csv", "franka.toml", &mapped);
    // the files name their source log; everything else is the same
    let body = |s: &str| {
        s.lines()
            .filter(|l| !l.contains(".csv"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(thresholds_ours.matches("[[joint]]").count(), 6);
    assert_eq!(body(&thresholds_franka), body(&thresholds_ours));
    std::fs::remove_dir_all(&dir).ok();
}
