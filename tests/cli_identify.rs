//! `sensorless identify` (issue 14): physically consistent fits, whole `<inertial>` output,
//! streaming normal equations, channel delay — through the binary and the library, on logs
//! simulated with the engine's own forward dynamics.

use crate::common_sim::*;
use sensorless::io::joint_log::Sample;
use sensorless::observer::identify::{identify, Delay, IdentifyOptions};
use sensorless::spatial::{SpatialInertia, PARAMS_PER_BODY};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use crate::common::{path_str as s, run_bin as run, stderr_text as stderr};

fn ur5_urdf() -> String {
    repo("robots/ur5.urdf")
}

/// The UR5 in free motion (three sines per joint), 8 s, exact plant.
fn ur5_free() -> &'static (PathBuf, SimLog) {
    static L: OnceLock<(PathBuf, SimLog)> = OnceLock::new();
    L.get_or_init(|| {
        let reference = ramp_in(
            sines_reference(
                vec![0.0, -1.0, 1.3, -1.6, -1.5, 0.0],
                vec![0.7, 0.4, 0.5, 0.7, 0.5, 0.9],
                vec![0.45, 1.1, 1.9],
            ),
            1.0,
        );
        let mut spec = SimSpec::new(load(&ur5_urdf()), "tool0", 8.0, reference);
        spec.substeps = 4;
        let log = simulate(&spec);
        let dir = temp_dir("identify-ur5");
        log.write(&dir.join("log.csv"), true);
        (dir, log)
    })
}

/// The UR5 URDF with its links' masses (whole inertials) scaled: the wrong model to start from.
fn wrong_ur5(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(ur5_urdf()).unwrap();
    let path = dir.join("ur5-wrong.urdf");
    std::fs::write(
        &path,
        scale_links(
            &text,
            &[
                ("upper_arm_link", 1.3),
                ("forearm_link", 0.75),
                ("wrist_1_link", 1.4),
            ],
        ),
    )
    .unwrap();
    path
}

/// RMS over rows ≥ 1.5 s and joints of τ̂_ext from `estimate` (free motion: all error).
fn tau_ext_rms(args: &[&str]) -> f64 {
    let mut all = vec!["estimate"];
    all.extend_from_slice(args);
    let o = run(&all);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = Table::parse(&String::from_utf8(o.stdout).unwrap());
    let tc = t.col("t");
    let cols: Vec<usize> = (0..t.header.len())
        .filter(|&i| t.header[i].starts_with("tau_ext."))
        .collect();
    let (mut sum, mut n) = (0.0, 0);
    for r in t.rows.iter().filter(|r| r[tc] >= 1.5) {
        for &i in &cols {
            sum += r[i] * r[i];
            n += 1;
        }
    }
    (sum / n as f64).sqrt()
}

#[test]
fn physical_fit_keeps_every_body_physical_and_writes_whole_inertials() {
    let (dir, _) = ur5_free();
    let log = dir.join("log.csv");
    let wrong = wrong_ur5(dir);
    let out = dir.join("ur5-physical.urdf");
    let o = run(&[
        "identify",
        "--urdf",
        s(&wrong),
        "--log",
        s(&log),
        "--params",
        "base",
        "--physical",
        "--out",
        s(&out),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["physical"], true);
    assert_eq!(
        v["map"][0], "inertial",
        "base --physical fits every inertial parameter"
    );
    // every body's 10 fitted values form a physical body
    let params = v["params"].as_array().unwrap();
    assert_eq!(params.len() % PARAMS_PER_BODY, 0);
    for body in params.chunks(PARAMS_PER_BODY) {
        let p: Vec<f64> = body.iter().map(|x| x["value"].as_f64().unwrap()).collect();
        let b = SpatialInertia::from_params(&p);
        assert!(
            b.is_physical(1e-9),
            "{}: {:?}",
            body[0]["name"],
            b.physical_check(1e-9)
        );
        assert!(body.iter().all(|x| x["sd"].as_f64().is_some()));
    }
    let fit = dir.join("ur5-physical.json");
    std::fs::write(&fit, &o.stdout).unwrap();
    // the URDF written with whole <inertial> elements is the same model as the fit
    let with_fit = tau_ext_rms(&["--urdf", s(&wrong), "--log", s(&log), "--fit", s(&fit)]);
    let with_urdf = tau_ext_rms(&["--urdf", s(&out), "--log", s(&log)]);
    let wrong_rms = tau_ext_rms(&["--urdf", s(&wrong), "--log", s(&log)]);
    let exact = tau_ext_rms(&["--urdf", &ur5_urdf(), "--log", s(&log)]);
    eprintln!(
        "UR5 base --physical: tau_ext RMS {with_fit:.4} (--fit), {with_urdf:.4} (--out URDF), wrong URDF {wrong_rms:.4}, exact {exact:.4} N m"
    );
    assert!((with_fit - with_urdf).abs() < 1e-6 * with_fit.max(1e-3) + 1e-9);
    assert!(with_fit < wrong_rms / 5.0, "{with_fit} vs {wrong_rms}");
    assert!(with_fit < 2.0 * exact + 1e-3, "{with_fit} vs exact {exact}");
    // masses with --physical: positive masses, the true scales recovered
    let o = run(&[
        "identify",
        "--urdf",
        s(&wrong),
        "--log",
        s(&log),
        "--params",
        "masses",
        "--physical",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let truth = load(&ur5_urdf());
    for p in v["params"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        let link = name.trim_end_matches(".mass");
        let b = truth.bodies().iter().find(|b| b.name == link).unwrap();
        let value = p["value"].as_f64().unwrap();
        assert!(
            (value / b.inertia.mass - 1.0).abs() < 0.02,
            "{name} = {value}, truth {}",
            b.inertia.mass
        );
    }
}

fn options(params: &str) -> IdentifyOptions {
    IdentifyOptions {
        params: params.split(',').map(String::from).collect(),
        ..Default::default()
    }
}

#[test]
fn streaming_chunks_give_the_whole_log_result() {
    let (_, log) = ur5_free();
    let model = load(&ur5_urdf());
    let whole = identify(
        &model,
        &log.samples,
        &IdentifyOptions {
            chunk_rows: usize::MAX / 4,
            ..options("base")
        },
    )
    .unwrap();
    let chunked = identify(
        &model,
        &log.samples,
        &IdentifyOptions {
            chunk_rows: 777,
            ..options("base")
        },
    )
    .unwrap();
    // Chunks change only the order in which YᵀY and Yᵀτ are summed, so the two solutions agree
    // to rounding amplified by the fit's conditioning: normwise, as least-squares error bounds
    // are (a base parameter near zero is not resolved to 1e-9 absolute).
    let norm = |v: &mut dyn Iterator<Item = f64>| v.map(|x| x * x).sum::<f64>().sqrt();
    let size = norm(&mut whole.values.iter().copied());
    let diff = norm(&mut whole.values.iter().zip(&chunked.values).map(|(a, b)| a - b));
    assert!(
        diff <= 1e-7 * size,
        "chunked solution off by {diff:e} (whole ‖θ‖ = {size:e})"
    );
    // the residual of this noise-free log is ~4e-5 N m, itself rounding-sized: summing the
    // normal equations in chunks reorders the sums, so compare against the torques' scale
    // (tens of N m), to 1e-9 of it
    let (a, b) = (whole.rms_residual_nm, chunked.rms_residual_nm);
    assert!((a - b).abs() < 1e-8, "rms {a} whole, {b} in chunks");
}

/// The log with its torque column `lag` s late: τ logged at t is the torque of t − lag.
fn delayed(samples: &[Sample], lag: f64) -> Vec<Sample> {
    samples
        .iter()
        .map(|s| {
            let mut d = s.clone();
            let t = s.t - lag;
            let k = samples.partition_point(|x| x.t <= t).max(1) - 1;
            d.tau.copy_from(&samples[k].tau);
            d
        })
        .collect()
}

#[test]
fn delay_auto_finds_a_planted_lag_and_estimate_delay_removes_it() {
    let (dir, log) = ur5_free();
    let model = load(&ur5_urdf());
    let lagged = delayed(&log.samples, 0.004);
    let fit = identify(
        &model,
        &lagged,
        &IdentifyOptions {
            delay: Delay::Auto,
            ..options("masses")
        },
    )
    .unwrap();
    eprintln!("planted 4 ms, found {:.1} ms", 1e3 * fit.delay_s);
    assert!((fit.delay_s - 0.004).abs() < 1.5e-3, "{}", fit.delay_s);
    // estimate --delay on the lagged log gets back toward the aligned log's error
    let mut lag_log = SimLog {
        samples: lagged,
        ..log.clone()
    };
    lag_log.tau_ext.clear();
    let path = dir.join("lagged.csv");
    lag_log.write(&path, true);
    let urdf = ur5_urdf();
    let aligned = tau_ext_rms(&["--urdf", &urdf, "--log", s(&dir.join("log.csv"))]);
    let without = tau_ext_rms(&["--urdf", &urdf, "--log", s(&path)]);
    let with = tau_ext_rms(&["--urdf", &urdf, "--log", s(&path), "--delay", "0.004"]);
    eprintln!(
        "tau_ext RMS: aligned {aligned:.4}, lagged {without:.4}, --delay 0.004 {with:.4} N m"
    );
    assert!(with < without / 2.0, "{with} vs {without}");
    // bad values are input errors
    let o = run(&[
        "estimate",
        "--urdf",
        &urdf,
        "--log",
        s(&path),
        "--delay",
        "nan",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = run(&[
        "identify",
        "--urdf",
        &urdf,
        "--log",
        s(&path),
        "--params",
        "masses",
        "--delay",
        "soon",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// A push inside the identification window biases the fit: `identify` says where its residual
/// stands far above its level and how to leave the push out; the same motion without the push
/// gives no such warning (the exact model's rounding noise is never reported).
#[test]
fn a_push_inside_the_window_is_reported_with_its_time() {
    use crate::cli_columns::{csv, ur5_log_with};
    let dir = std::env::temp_dir().join(format!("sensorless-id-contact-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let header = |_: usize, j: &str, kind: &str| format!("{kind}.{j}");
    let seconds = |k: u64| format!("{:?}", k as f64 / 1000.0);
    let pushed = csv(&ur5_log_with(12_000, 7.0..8.0), "t", header, seconds, None);
    let free = csv(
        &ur5_log_with(12_000, 100.0..101.0),
        "t",
        header,
        seconds,
        None,
    );
    std::fs::write(dir.join("pushed.csv"), pushed).unwrap();
    std::fs::write(dir.join("free.csv"), free).unwrap();
    let urdf = ur5_urdf();
    let stderr_of = |log: &str| {
        let args = [
            "identify", "--urdf", &urdf, "--log", log, "--params", "masses",
        ];
        let out = Command::new(env!("CARGO_BIN_EXE_sensorless"))
            .current_dir(&dir)
            .args(args)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
        stderr(&out)
    };
    let e = stderr_of("pushed.csv");
    let line = e
        .lines()
        .find(|l| l.contains("a contact or collision in the window"))
        .unwrap_or_else(|| panic!("no contact warning: {e}"));
    // the reported stretch overlaps the push, names the pushed joint and says what to do
    let times: Vec<f64> = line
        .split("t = ")
        .skip(1)
        .filter_map(|s| {
            let (a, rest) = s.split_once("..")?;
            let b = rest.split_whitespace().next()?;
            Some([a.parse::<f64>().ok()?, b.parse::<f64>().ok()?])
        })
        .flatten()
        .collect();
    assert!(
        times.chunks(2).any(|w| w[0] <= 8.0 && w[1] >= 7.0),
        "{line}"
    );
    assert!(
        line.contains("shoulder_lift") && line.contains("--until"),
        "{line}"
    );
    let e = stderr_of("free.csv");
    assert!(!e.contains("contact"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
