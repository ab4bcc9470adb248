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

/// The existing 10 s excitation: three sines per arm joint from rest, the gripper held.
fn three_sines() -> Reference {
    ramp_in(
        sines_reference(
            vec![0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8, 0.02],
            vec![0.9, 0.5, 0.9, 0.6, 1.2, 0.7, 1.5, 0.0],
            vec![0.6, 1.3, 2.3],
        ),
        1.0,
    )
}

/// Free motion of the Panda carrying `payload` (the values of `Model::with_payload`) at its
/// flange, the URDF not having it: `reference` tracked for `duration` s, white noise of 1e-3
/// rad/s on the logged velocities. Returns the log's folder.
fn simulate_loaded(name: &str, payload: &[f64], reference: Reference, duration: f64) -> PathBuf {
    let model = load(&panda_urdf());
    let flange = model.frame_id("panda_link8").unwrap();
    let plant = model.with_payload(flange, payload).unwrap();
    let mut spec = SimSpec::new(plant, "panda_link8", duration, reference);
    spec.substeps = 4;
    let mut log = simulate(&spec);
    log.add_velocity_noise(1e-3, 14);
    let dir = temp_dir(name);
    log.write(&dir.join("log.csv"), true);
    dir
}

/// 10 s of [`three_sines`] with the point load ([`MASS`] at [`COM`]).
fn panda_loaded() -> &'static PathBuf {
    static L: OnceLock<PathBuf> = OnceLock::new();
    L.get_or_init(|| {
        simulate_loaded(
            "payload-panda",
            &[MASS, COM[0], COM[1], COM[2]],
            three_sines(),
            10.0,
        )
    })
}

/// `identify --payload-at panda_link8 EXTRA...` on `log`: its standard output.
fn identify_payload_text(urdf: &str, log: &std::path::Path, extra: &[&str]) -> String {
    let mut args = vec![
        "identify",
        "--urdf",
        urdf,
        "--log",
        s(log),
        "--payload-at",
        "panda_link8",
    ];
    args.extend_from_slice(extra);
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8(o.stdout).unwrap()
}

/// `identify --payload-at panda_link8 --json` on `log`: its text and its JSON.
fn identify_payload(urdf: &str, log: &std::path::Path) -> (String, serde_json::Value) {
    let text = identify_payload_text(urdf, log, &["--json"]);
    let json = serde_json::from_str(&text).unwrap();
    (text, json)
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
    let dir = panda_loaded();
    let log = dir.join("log.csv");
    let urdf = panda_urdf();
    let (text, json) = identify_payload(&urdf, &log);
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
    // a point load has no inertia about its COM for the log to show: `auto` (the default) falls
    // back to a point mass, saying why
    assert_eq!(p["shape"], "point-mass", "{p}");
    assert!(p["inertia"].is_null(), "{p}");
    assert!(p["note"].as_str().is_some_and(|n| !n.is_empty()), "{p}");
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
    let summary = identify_payload_text(&urdf, &log, &[]);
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
    let dir = panda_loaded();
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

/// The boxed load: 1.2 kg, 0.2 × 0.1 × 0.05 m, its centre 0.08 m beyond the flange and off its
/// axis, turned (roll, pitch, yaw 0.4, −0.3, 0.7 rad) against the flange's axes. Returns the
/// values of `Model::with_payload`: mass, COM, and the inertia about the COM in flange axes
/// `[ixx, ixy, ixz, iyy, iyz, izz]`.
fn box_load() -> [f64; 10] {
    let (m, [a, b, c]) = (1.2, [0.2, 0.1, 0.05]);
    let principal = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(
        m / 12.0 * (b * b + c * c),
        m / 12.0 * (a * a + c * c),
        m / 12.0 * (a * a + b * b),
    ));
    let r = nalgebra::Rotation3::from_euler_angles(0.4, -0.3, 0.7);
    let i = r.matrix() * principal * r.matrix().transpose();
    [
        m,
        0.03,
        -0.02,
        0.08,
        i[(0, 0)],
        i[(0, 1)],
        i[(0, 2)],
        i[(1, 1)],
        i[(1, 2)],
        i[(2, 2)],
    ]
}

/// A richer excitation than [`three_sines`]: four sines per arm joint up to 4.2 rad/s, the wrist
/// swinging wide (its accelerations are what show a small load's rotational inertia).
fn wide_wrist_sines() -> Reference {
    ramp_in(
        sines_reference(
            vec![0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.0, 0.02],
            vec![0.9, 0.5, 0.9, 0.6, 2.0, 1.2, 2.4, 0.0],
            vec![0.8, 1.7, 2.9, 4.2],
        ),
        1.0,
    )
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn a_boxed_load_s_inertia_is_recovered_from_a_rich_log() {
    let truth = box_load();
    let dir = simulate_loaded("payload-box", &truth, wide_wrist_sines(), 10.0);
    let log = dir.join("log.csv");
    let urdf = panda_urdf();
    let (text, json) = identify_payload(&urdf, &log);
    let p = &json["payload"];
    // `auto` (the default) finds the inertia identified
    assert_eq!(p["shape"], "full", "{p}");
    let mass = p["mass"].as_f64().unwrap();
    let com = floats(&p["com"]);
    let com_err = (0..3)
        .map(|k| (com[k] - truth[1 + k]).powi(2))
        .sum::<f64>()
        .sqrt();
    eprintln!(
        "box: mass {mass:.5} kg ({:+.3} %), COM error {:.3} mm",
        100.0 * (mass / truth[0] - 1.0),
        1e3 * com_err
    );
    assert!((mass / truth[0] - 1.0).abs() < 0.02, "mass {mass}");
    assert!(com_err < 5e-3, "COM {com:?}: {com_err} m");
    // The inertia about the COM, entry by entry, within 3 of the fit's own sds (a 99.7 % band
    // were the sds exact; they come from the residual assumed white before the low-pass, which
    // overstates them on a noise-free plant, so 3 sd is a safe margin that still fails on a
    // biased fit), and those sds small against the load: below 5 % of its largest principal
    // moment, so that the band is a real test (the poor 10 s log of the other tests gives 11 %).
    let i = floats(&p["inertia"]);
    let sd = floats(&p["inertia_sd"]);
    let principal = nalgebra::Matrix3::new(
        truth[4], truth[5], truth[6], truth[5], truth[7], truth[8], truth[6], truth[8], truth[9],
    )
    .symmetric_eigenvalues()
    .max();
    for k in 0..6 {
        let err = i[k] - truth[4 + k];
        eprintln!(
            "  inertia[{k}] {:.4e} (truth {:.4e}, sd {:.2e}, error {:+.2} sd)",
            i[k],
            truth[4 + k],
            sd[k],
            err / sd[k]
        );
        assert!(
            err.abs() <= 3.0 * sd[k],
            "inertia[{k}] {} vs {}",
            i[k],
            truth[4 + k]
        );
        assert!(sd[k] < 0.05 * principal, "inertia sd[{k}] {}", sd[k]);
    }

    // estimate --fit applies the inertia: better than the printed flags (mass and COM only)
    let fit = dir.join("fit.json");
    std::fs::write(&fit, &text).unwrap();
    let cut = ["--cutoff-hz", "20"];
    let mut a = vec!["--urdf", &urdf, "--log", s(&log), "--fit", s(&fit)];
    a.extend_from_slice(&cut);
    let with_fit = tau_ext_rms(&a);
    let flags = [
        "--frame".to_string(),
        "panda_link8".into(),
        "--payload".into(),
        format!("{mass},{},{},{}", com[0], com[1], com[2]),
    ];
    let mut a = vec!["--urdf", &urdf, "--log", s(&log)];
    a.extend(flags.iter().map(String::as_str));
    a.extend_from_slice(&cut);
    let point = tau_ext_rms(&a);
    eprintln!("tau_ext RMS: {with_fit:.4} N m with --fit (inertia), {point:.4} as a point mass");
    assert!(with_fit < point, "{with_fit} vs {point}");
    // so the summary, whose `estimate --payload` flags are a point mass, says so
    let summary = identify_payload_text(&urdf, &log, &[]);
    let after_flags: Vec<&str> = summary
        .lines()
        .skip_while(|l| !l.trim().starts_with("estimate "))
        .collect();
    assert!(
        after_flags.len() > 1 && after_flags[1].contains("--fit"),
        "{summary}"
    );
}
