//! `identify --payload-at FRAME` (issue 14, payload identification): an unknown load at the
//! Panda's flange, in the simulated plant only, recovered through the binary from 10 s of free
//! motion, and carried by `--json` into `estimate --fit`.

use crate::common_sim::*;
use std::path::PathBuf;
use std::sync::OnceLock;

use crate::common::{path_str as s, run_bin as run, stderr_text as stderr};

fn panda_urdf() -> String {
    repo("robots/panda/panda.urdf")
}

/// The load: 1.2 kg, 0.1 m beyond the flange (`panda_link8`) along its axis.
const MASS: f64 = 1.2;
const COM: [f64; 3] = [0.0, 0.0, 0.1];

/// 10 s of free motion of the Panda carrying the load (the URDF does not have it): three sines
/// per arm joint from rest, the gripper held; white noise of 1e-3 rad/s on the logged velocities.
fn panda_loaded() -> &'static (PathBuf, SimLog) {
    static L: OnceLock<(PathBuf, SimLog)> = OnceLock::new();
    L.get_or_init(|| {
        let model = load(&panda_urdf());
        let flange = model.frame_id("panda_link8").unwrap();
        let plant = model
            .with_payload(flange, &[MASS, COM[0], COM[1], COM[2]])
            .unwrap();
        let reference = ramp_in(
            sines_reference(
                vec![0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8, 0.02],
                vec![0.9, 0.5, 0.9, 0.6, 1.2, 0.7, 1.5, 0.0],
                vec![0.6, 1.3, 2.3],
            ),
            1.0,
        );
        let mut spec = SimSpec::new(plant, "panda_link8", 10.0, reference);
        spec.substeps = 4;
        let mut log = simulate(&spec);
        log.add_velocity_noise(1e-3, 14);
        let dir = temp_dir("payload-panda");
        log.write(&dir.join("log.csv"), true);
        (dir, log)
    })
}

/// RMS over rows ≥ 1.5 s and joints of `estimate`'s τ̂_ext (free motion: all of it is error).
fn tau_ext_rms(args: &[&str]) -> f64 {
    let mut all = vec!["estimate"];
    all.extend_from_slice(args);
    let o = run(&all);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = Table::parse(&String::from_utf8(o.stdout).unwrap());
    let tc = t.col("t");
    let cols: Vec<usize> = (0..t.header.len())
        .filter(|&c| t.header[c].starts_with("tau_ext."))
        .collect();
    let (mut sum, mut n) = (0.0, 0usize);
    for r in t.rows.iter().filter(|r| r[tc] >= 1.5) {
        for &c in &cols {
            sum += r[c] * r[c];
            n += 1;
        }
    }
    (sum / n as f64).sqrt()
}

#[test]
fn a_load_at_the_flange_is_recovered_and_estimate_fit_applies_it() {
    let (dir, _) = panda_loaded();
    let log = dir.join("log.csv");
    let urdf = panda_urdf();
    let o = run(&[
        "identify",
        "--urdf",
        &urdf,
        "--log",
        s(&log),
        "--payload-at",
        "panda_link8",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let p = &json["payload"];
    let mass = p["mass"].as_f64().unwrap();
    let com: Vec<f64> = (0..3).map(|k| p["com"][k].as_f64().unwrap()).collect();
    let mass_sd = p["mass_sd"].as_f64().unwrap();
    let com_err =
        ((com[0] - COM[0]).powi(2) + (com[1] - COM[1]).powi(2) + (com[2] - COM[2]).powi(2)).sqrt();
    eprintln!(
        "payload: {} mass {mass:.5} kg (sd {mass_sd:.2e}, error {:+.3} %), COM {com:?} (error {:.3} mm)",
        p["shape"],
        100.0 * (mass / MASS - 1.0),
        1e3 * com_err
    );
    assert_eq!(p["frame"], "panda_link8");
    assert!((mass / MASS - 1.0).abs() < 0.02, "mass {mass} vs {MASS}");
    assert!(com_err < 5e-3, "COM {com:?} vs {COM:?}: {com_err} m");
    assert!(mass_sd.is_finite() && mass_sd > 0.0, "mass sd {mass_sd}");
    // no other parameter was fitted: the file holds the load only
    assert_eq!(json["params"].as_array().unwrap().len(), 0, "{text}");

    // estimate --fit adds the load: τ̂_ext falls to a small part of the unloaded model's
    let fit = dir.join("fit.json");
    std::fs::write(&fit, &text).unwrap();
    let without = tau_ext_rms(&["--urdf", &urdf, "--log", s(&log), "--cutoff-hz", "20"]);
    let with = tau_ext_rms(&[
        "--urdf",
        &urdf,
        "--log",
        s(&log),
        "--cutoff-hz",
        "20",
        "--fit",
        s(&fit),
    ]);
    // and so do the `estimate --payload` flags the summary prints
    let o = run(&[
        "identify",
        "--urdf",
        &urdf,
        "--log",
        s(&log),
        "--payload-at",
        "panda_link8",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary = String::from_utf8(o.stdout).unwrap();
    eprintln!("{summary}");
    let flags: Vec<&str> = summary
        .lines()
        .find_map(|l| l.trim().strip_prefix("estimate "))
        .unwrap_or_else(|| panic!("no estimate flags in:\n{summary}"))
        .split_whitespace()
        .collect();
    let mut args = vec!["--urdf", &urdf, "--log", s(&log), "--cutoff-hz", "20"];
    args.extend(flags.iter().copied());
    let flagged = tau_ext_rms(&args);
    eprintln!(
        "tau_ext RMS: {without:.4} N m without the load, {with:.4} with --fit, {flagged:.4} with the printed flags"
    );
    assert!(with < 0.1 * without, "{with} vs {without}");
    assert!(flagged < 0.1 * without, "{flagged} vs {without}");
}

#[test]
fn payload_at_refuses_a_fixed_frame_and_a_fitted_body() {
    let (dir, _) = panda_loaded();
    let log = dir.join("log.csv");
    let urdf = panda_urdf();
    let base = ["identify", "--urdf", &urdf, "--log", s(&log)];
    let bad = |extra: &[&str], words: &[&str]| {
        let mut a: Vec<&str> = base.to_vec();
        a.extend_from_slice(extra);
        let o = run(&a);
        assert_eq!(o.status.code(), Some(2), "{a:?}: {}", stderr(&o));
        for w in words {
            assert!(stderr(&o).contains(w), "{a:?}: '{w}' not in {}", stderr(&o));
        }
    };
    bad(
        &["--payload-at", "panda_link0"],
        &["--payload-at", "panda_link0", "base"],
    );
    bad(&["--payload-at", "nowhere"], &["--payload-at", "nowhere"]);
    bad(
        &["--payload-at", "panda_link8", "--params", "masses"],
        &["--payload-at", "panda_link7.mass"],
    );
    bad(
        &["--payload-at", "panda_link8", "--payload-inertia", "some"],
        &["--payload-inertia", "some"],
    );
}
