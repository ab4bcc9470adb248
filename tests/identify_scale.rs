//! Identification at scale (issue 17): `identify` on a 30-joint tree over a 60 000-row log,
//! the streaming normal equations holding no stacked regressor. The log is generated here (an
//! analytic multi-sine per joint, the torque from inverse dynamics at each interval's midpoint,
//! which is what the held-torque interval equations integrate to O(h³)).
//!
//! `cargo test --release --test integration identify_scale -- --ignored --nocapture` times the
//! release binary (the 2 s target of issue 17 is checked there); in a debug build the test only
//! checks the fit recovers the generating model.

use crate::common_sim::*;
use sensorless::dynamics::{inverse_dynamics, Workspace};
use sensorless::io::joint_log::{write_header, write_row, Sample};
use sensorless::model::{BuildOptions, Model};
use sensorless::observer::identify::{identify, IdentifyOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// A tree of `branches` serial branches of `per_branch` revolute joints on a fixed torso (axes
/// z, y, x in turn, each link a 1 kg box off its joint).
pub fn tree_urdf(branches: usize, per_branch: usize) -> String {
    let mut s = String::from("<robot name=\"tree\">\n<link name=\"torso\"/>\n");
    for b in 0..branches {
        let mut parent = "torso".to_string();
        for k in 0..per_branch {
            let name = format!("b{b}l{k}");
            let axis = ["0 0 1", "0 1 0", "1 0 0"][(k + b) % 3];
            let (x, y) = if k == 0 {
                let a = std::f64::consts::TAU * b as f64 / branches as f64;
                (0.2 * a.cos(), 0.2 * a.sin())
            } else {
                (0.0, 0.0)
            };
            let z = if k == 0 { 0.1 } else { 0.12 };
            let m = 1.0 - 0.05 * k as f64;
            s.push_str(&format!(
                "<link name=\"{name}\"><inertial><origin xyz=\"0.01 0.005 0.06\"/><mass value=\"{m}\"/>\
                 <inertia ixx=\"0.004\" ixy=\"0.0001\" ixz=\"0\" iyy=\"0.0035\" iyz=\"0.0002\" izz=\"0.002\"/></inertial></link>\n\
                 <joint name=\"j{b}_{k}\" type=\"revolute\"><parent link=\"{parent}\"/><child link=\"{name}\"/>\
                 <origin xyz=\"{x} {y} {z}\" rpy=\"0 0 0\"/><axis xyz=\"{axis}\"/>\
                 <limit lower=\"-3\" upper=\"3\" effort=\"100\" velocity=\"5\"/><dynamics damping=\"0.05\" friction=\"0.02\"/></joint>\n"
            ));
            parent = name;
        }
    }
    s.push_str("</robot>\n");
    s
}

/// `rows` samples at 1 kHz of `model` (a [`tree_urdf`]) following an analytic multi-sine per
/// joint, each with the torque held over its interval (inverse dynamics at its midpoint).
pub fn tree_samples(model: &Model, rows: usize) -> Vec<Sample> {
    let n = model.dof();
    let mut ws = Workspace::new(model);
    let state = |t: f64, q: &mut [f64], qd: &mut [f64], qdd: &mut [f64]| {
        for j in 0..n {
            (q[j], qd[j], qdd[j]) = (0.0, 0.0, 0.0);
            for (i, w) in [0.7, 1.9, 3.1].iter().enumerate() {
                let (a, ph) = (0.35, 0.9 * (i + 1) as f64 * (j + 1) as f64);
                let w = w * (1.0 + 0.03 * j as f64);
                q[j] += a * (w * t + ph).sin();
                qd[j] += a * w * (w * t + ph).cos();
                qdd[j] -= a * w * w * (w * t + ph).sin();
            }
        }
    };
    let (h, mut s) = (1e-3, Sample::new(n));
    s.has_dq = true;
    let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    (0..rows)
        .map(|k| {
            let t = k as f64 * h;
            s.t = t;
            state(t, &mut q, &mut qd, &mut qdd);
            s.q.copy_from_slice(&q);
            s.dq.copy_from_slice(&qd);
            // the torque held over [t, t + h): inverse dynamics at the midpoint
            state(t + 0.5 * h, &mut q, &mut qd, &mut qdd);
            inverse_dynamics(model, &mut ws, &q, &qd, &qdd, None, s.tau.as_mut_slice());
            s.clone()
        })
        .collect()
}

/// Writes the 30-joint tree's URDF and a log of `rows` rows ([`tree_samples`]) into `dir`:
/// returns their paths.
pub fn tree_log(dir: &Path, rows: usize) -> (PathBuf, PathBuf) {
    let urdf = dir.join("tree30.urdf");
    std::fs::write(&urdf, tree_urdf(3, 10)).unwrap();
    let model = load(urdf.to_str().unwrap());
    let log = dir.join("tree30.csv");
    let mut out = std::io::BufWriter::new(std::fs::File::create(&log).unwrap());
    write_header(&mut out, &model.coord_names(), true).unwrap();
    for s in tree_samples(&model, rows) {
        write_row(&mut out, &s).unwrap();
    }
    out.flush().unwrap();
    (urdf, log)
}

#[test]
#[ignore = "a 60 000-row log of a 30-joint tree: run with --release -- --ignored"]
fn identify_on_a_30_joint_tree_over_60000_rows() {
    let dir = temp_dir("identify-scale");
    let (urdf, log) = tree_log(&dir, 60_000);
    for params in ["masses,friction", "inertial,friction"] {
        let t0 = Instant::now();
        let o = Command::new(env!("CARGO_BIN_EXE_sensorless"))
            .args(["identify", "--urdf", urdf.to_str().unwrap()])
            .args(["--log", log.to_str().unwrap(), "--params", params, "--json"])
            .output()
            .unwrap();
        let wall = t0.elapsed().as_secs_f64();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let fit: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let (rms, rows) = (&fit["rms_residual_nm"], &fit["rows"]);
        eprintln!(
            "identify --params {params}: {wall:.2} s wall, {} parameters, {rows} rows, residual {rms} N m",
            fit["params"].as_array().unwrap().len()
        );
        assert_eq!(rows.as_u64(), Some(60_000));
        // the model that generated the log: nothing left to explain
        assert!(rms.as_f64().unwrap() < 1e-3, "residual {rms}");
        if !cfg!(debug_assertions) {
            assert!(wall < 2.0, "{params}: {wall:.2} s (target < 2 s)");
        }
    }
}

/// The streamed sums carry each chunk's shared rows to the next instead of forming them again,
/// and only the core of a chunk enters them: on a branching tree, chunks shorter than the
/// filter's overlap (so that a chunk's rows all come from the previous one) and longer ones give
/// the one-chunk solution. Not bit for bit: each chunk's zero-phase filter starts from its own
/// edges, whose transient is below 1e-9 of the signal, and the fit's conditioning amplifies it
/// (normwise, as least-squares error bounds are).
#[test]
fn chunked_sums_on_a_tree_give_the_one_chunk_fit() {
    let model =
        Model::from_urdf_str(&tree_urdf(2, 3), "tree6.urdf", &BuildOptions::default()).unwrap();
    let samples = tree_samples(&model, 3_000);
    let fit = |chunk_rows| {
        let opts = IdentifyOptions {
            params: vec!["base".into(), "friction".into()],
            chunk_rows,
            ..Default::default()
        };
        identify(&model, &samples, &opts).unwrap()
    };
    let whole = fit(usize::MAX / 4);
    let size = whole.values.norm();
    for chunk_rows in [150, 1_100] {
        let chunked = fit(chunk_rows);
        let diff = (&chunked.values - &whole.values).norm();
        assert!(
            diff <= 1e-7 * size,
            "{chunk_rows}-row chunks: θ off by {diff:e} (‖θ‖ = {size:e})"
        );
        // the residual of a noise-free log is rounding-sized itself: compare it on the torques'
        // scale
        let (a, b) = (chunked.rms_residual_nm, whole.rms_residual_nm);
        assert!(
            (a - b).abs() <= 1e-9 * whole.rms_torque_nm,
            "rms {a} chunked, {b} whole"
        );
    }
}

/// The streamed sums are spread over rayon's threads in a fixed order: `identify --json` (the
/// fit, the delay search and `tau_ext_sd`'s calibration) writes the same bytes on one thread as
/// on three.
#[test]
fn identify_json_is_the_same_bytes_on_one_thread_and_on_three() {
    let dir = temp_dir("identify-threads");
    let urdf = dir.join("tree6.urdf");
    std::fs::write(&urdf, tree_urdf(2, 3)).unwrap();
    let model = load(urdf.to_str().unwrap());
    let log = dir.join("tree6.csv");
    let mut out = std::io::BufWriter::new(std::fs::File::create(&log).unwrap());
    write_header(&mut out, &model.coord_names(), true).unwrap();
    for s in tree_samples(&model, 3_000) {
        write_row(&mut out, &s).unwrap();
    }
    out.flush().unwrap();
    drop(out);
    let run = |threads: &str| {
        let o = Command::new(env!("CARGO_BIN_EXE_sensorless"))
            .env("RAYON_NUM_THREADS", threads)
            .args(["identify", "--urdf", urdf.to_str().unwrap()])
            .args([
                "--log",
                log.to_str().unwrap(),
                "--params",
                "inertial,friction",
            ])
            .args(["--delay", "auto", "--json"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        o.stdout
    };
    let one = run("1");
    let fit: serde_json::Value = serde_json::from_slice(&one).unwrap();
    assert!(fit["tau_ext_sd"]["by_cutoff"]
        .as_array()
        .is_some_and(|t| !t.is_empty()));
    assert!(one == run("3"), "the JSON differs between 1 and 3 threads");
}
