//! Issue 14, "Faults found on logs from another engine": each fault reproduced in the
//! simulator (tests/common_sim) on a 7-DOF arm (the KUKA iiwa fixture), and the estimator's fix
//! shown through the binary.

use crate::common_sim::*;
use sensorless::observer::noise::{default_cutoff, NoiseEstimator};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The binary under test; `SENSORLESS_FAULTS_BIN` runs these reproductions against another
/// build (e.g. the one before the fixes, to measure the faults themselves).
fn bin() -> String {
    std::env::var("SENSORLESS_FAULTS_BIN")
        .unwrap_or_else(|_| env!("CARGO_BIN_EXE_sensorless").to_string())
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn iiwa_urdf() -> String {
    repo("tests/fixtures/robots/kuka_iiwa14.urdf")
}

/// Runs `estimate` on `log` with extra flags; returns the output table and stderr.
fn estimate(urdf: &str, log: &Path, frame: &str, extra: &[&str]) -> (Table, String) {
    let mut args = vec![
        "estimate",
        "--urdf",
        urdf,
        "--log",
        s(log),
        "--frame",
        frame,
    ];
    args.extend_from_slice(extra);
    let o = Command::new(bin())
        .args(&args)
        .output()
        .expect("run sensorless");
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "estimate {args:?}: {err}");
    let out = Table::parse(&String::from_utf8(o.stdout).expect("utf-8"));
    (out, err)
}

/// The cutoff `estimate` reports on stderr when it chooses it.
fn reported_cutoff(err: &str) -> f64 {
    err.split("cutoff ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no cutoff reported: {err}"))
}

/// A sum-of-sines excitation of the iiwa about a well-conditioned pose, started from rest.
fn iiwa_reference() -> Reference {
    ramp_in(
        sines_reference(
            vec![0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0],
            vec![0.4, 0.3, 0.4, 0.3, 0.4, 0.4, 0.5],
            vec![0.6, 1.3, 2.1],
        ),
        0.5,
    )
}

/// A smooth 3-D force of a few newtons at the tool, from `t_on`.
fn tool_force(t_on: f64) -> ForceFn {
    Box::new(move |t| {
        if t < t_on {
            return [0.0; 3];
        }
        let u = t - t_on;
        [
            4.0 * (1.1 * u).sin(),
            -3.0 * (0.7 * u).sin(),
            5.0 * (0.9 * u).sin(),
        ]
    })
}

fn write(log: &SimLog, dir: &Path, name: &str) -> PathBuf {
    let p = dir.join(name);
    log.write(&p, true);
    p
}

/// Fault 1: a noise-free log whose sample times jitter ±0.3 ms around 1 ms with 1 % of the rows
/// dropped must give the data-chosen estimator the result of the uniform log (within 10 %):
/// the jitter is not velocity noise, so the cutoff is not cut.
#[test]
fn jittered_sample_times_are_not_read_as_noise() {
    let dir = temp_dir("fault1-jitter");
    let spec = || {
        let mut spec = SimSpec::new(load(&iiwa_urdf()), "iiwa_link_ee", 4.0, iiwa_reference());
        spec.force = tool_force(1.0);
        spec.omega = 20.0;
        spec
    };
    let uniform = simulate(&spec());
    let mut jittered_spec = spec();
    jittered_spec.sample_times = Some(jittered_spec.jittered_times(0.3e-3, 14));
    let jittered = simulate(&jittered_spec).without_rows(|k| k % 100 == 57);
    assert!(jittered.samples.len() < uniform.samples.len());
    let (u_path, j_path) = (
        write(&uniform, &dir, "uniform.csv"),
        write(&jittered, &dir, "jittered.csv"),
    );
    let urdf = iiwa_urdf();
    let (u_out, u_err) = estimate(&urdf, &u_path, "iiwa_link_ee", &[]);
    let (j_out, j_err) = estimate(&urdf, &j_path, "iiwa_link_ee", &[]);
    let (u_hz, j_hz) = (reported_cutoff(&u_err), reported_cutoff(&j_err));
    let u = score(&u_out, &uniform, 1.5, 4.0);
    let j = score(&j_out, &jittered, 1.5, 4.0);
    eprintln!(
        "fault 1: uniform log {u_hz} Hz, tau_ext rel RMS {:.4} %, force {:.4} %; jittered log {j_hz} Hz, {:.4} %, {:.4} %",
        100.0 * u.tau_rel,
        100.0 * u.force_rel,
        100.0 * j.tau_rel,
        100.0 * j.force_rel
    );
    assert!(
        j.tau_rel <= 1.1 * u.tau_rel,
        "jittered {} vs uniform {}",
        j.tau_rel,
        u.tau_rel
    );
    assert!(
        j.force_rel <= 1.1 * u.force_rel,
        "jittered {} vs uniform {}",
        j.force_rel,
        u.force_rel
    );
    // and the fix is the bandwidth, not luck: the same cutoff is chosen on both
    assert!((j_hz / u_hz - 1.0).abs() < 0.1, "{j_hz} vs {u_hz} Hz");
    // the fault itself: the uniform third difference reads the jitter as velocity noise, and the
    // cutoff its noise gives costs accuracy (the test can fail)
    let mut uniform_stencil = NoiseEstimator::new(7);
    for smp in jittered.samples.iter().take(200) {
        uniform_stencil.push(smp.dq.as_slice());
    }
    let sigma = uniform_stencil.sigma_max();
    let (old_hz, _) = default_cutoff(sigma, 1e-3);
    let (o_out, _) = estimate(
        &urdf,
        &j_path,
        "iiwa_link_ee",
        &["--cutoff-hz", &old_hz.to_string()],
    );
    let o = score(&o_out, &jittered, 1.5, 4.0);
    eprintln!(
        "fault 1 as it was: uniform stencil reads {sigma:.2e} rad/s, {old_hz:.1} Hz: tau_ext {:.4} %, force {:.4} %",
        100.0 * o.tau_rel,
        100.0 * o.force_rel
    );
    assert!(
        sigma > 2e-5 && old_hz < 0.5 * u_hz,
        "{sigma} rad/s, {old_hz} Hz"
    );
    assert!(
        o.tau_rel > 1.5 * j.tau_rel,
        "{} vs {}",
        o.tau_rel,
        j.tau_rel
    );
}

/// Viscous friction (N m s/rad) and armature (kg m²) of the fault-2 plant, per iiwa joint.
const PLANT_FV: [f64; 7] = [1.5, 1.5, 1.0, 1.0, 0.6, 0.4, 0.4];
const PLANT_IA: [f64; 7] = [0.3, 0.3, 0.15, 0.15, 0.06, 0.03, 0.03];

/// The iiwa URDF with each joint's `<dynamics>` replaced: `complete` writes the plant's
/// friction and armature (Drake's rotor inertia), otherwise no friction and no armature.
fn iiwa_variant(complete: bool) -> String {
    let text = std::fs::read_to_string(iiwa_urdf()).expect("iiwa URDF");
    let mut out = text.replacen(
        "<robot name=",
        "<robot xmlns:drake=\"http://drake.mit.edu\" name=",
        1,
    );
    for (j, (fv, ia)) in PLANT_FV.iter().zip(PLANT_IA).enumerate() {
        let anchor = format!("<joint name=\"iiwa_joint_{}\" type=\"revolute\">", j + 1);
        let at = out.find(&anchor).expect("joint");
        let rel = out[at..]
            .find("<dynamics damping=\"0.5\"/>")
            .expect("dynamics");
        let with = if complete {
            format!("<dynamics damping=\"{fv}\"/><drake:rotor_inertia value=\"{ia}\"/>")
        } else {
            String::new()
        };
        out.replace_range(
            at + rel..at + rel + "<dynamics damping=\"0.5\"/>".len(),
            &with,
        );
    }
    out
}

/// A push of `f` N at the tool over `[t0, t1]`, with 30 ms smooth edges.
fn push(f: [f64; 3], t0: f64, t1: f64) -> ForceFn {
    Box::new(move |t| {
        let edge = |x: f64| {
            let x = (x / 0.03).clamp(0.0, 1.0);
            x * x * (3.0 - 2.0 * x)
        };
        let e = edge(t - t0) * edge(t1 - t);
        f.map(|v| v * e)
    })
}

/// Fault 2 set-up: the plant has viscous friction and armature, the URDF neither; q̇ noise
/// 2e-3 rad/s; a push of `newtons` N at the tool from 6 to 8 s.
struct Fault2 {
    dir: PathBuf,
    log: SimLog,
    bare: String,
    complete: String,
}

fn fault2_log(name: &str, newtons: f64) -> Fault2 {
    let dir = temp_dir(name);
    let complete = dir.join("complete.urdf");
    let bare = dir.join("bare.urdf");
    std::fs::write(&complete, iiwa_variant(true)).unwrap();
    std::fs::write(&bare, iiwa_variant(false)).unwrap();
    let plant = load(s(&complete));
    assert!(plant.coords().iter().all(|c| c.armature.is_some()));
    let mut spec = SimSpec::new(plant, "iiwa_link_ee", 9.0, iiwa_reference());
    let direction = [0.6, -0.3, -0.74];
    let norm = direction.iter().map(|v: &f64| v * v).sum::<f64>().sqrt();
    spec.force = push(direction.map(|v| newtons * v / norm), 6.0, 8.0);
    spec.omega = 20.0;
    let mut log = simulate(&spec);
    log.add_velocity_noise(2e-3, 22);
    log.write(&dir.join("log.csv"), true);
    // the truth beside the log, to score other builds by hand (SENSORLESS_FAULTS_BIN)
    let truth: String = log
        .samples
        .iter()
        .zip(&log.tau_ext)
        .map(|(smp, te)| {
            let cols: Vec<String> = te.iter().map(|v| v.to_string()).collect();
            format!("{},{}\n", smp.t, cols.join(","))
        })
        .collect();
    std::fs::write(dir.join("tau_ext_true.csv"), truth).unwrap();
    Fault2 {
        bare: s(&bare).to_string(),
        complete: s(&complete).to_string(),
        dir,
        log,
    }
}

/// First time the contact column is set at or after `t0`.
fn first_contact(out: &Table, t0: f64) -> Option<f64> {
    let (tc, cc) = (out.col("t"), out.col("contact"));
    out.rows
        .iter()
        .find(|r| r[tc] >= t0 && r[cc] != 0.0)
        .map(|r| r[tc])
}

/// Whether any row in `[t0, t1]` adapted.
fn learnt_during(out: &Table, t0: f64, t1: f64) -> bool {
    let (tc, lc) = (out.col("t"), out.col("learning"));
    out.rows
        .iter()
        .any(|r| r[tc] >= t0 && r[tc] <= t1 && r[lc] != 0.0)
}

/// Fault 2: with friction and armature unmodelled and 2e-3 rad/s of velocity noise, online
/// adaptation (`--learn-until auto`) must end within 1.5× the complete model's τ̂_ext error over
/// an 8 N push, never above the unadapted error, and the push must be detected (learning stops).
#[test]
fn online_adaptation_under_noise_is_never_worse_than_none() {
    let f = fault2_log("fault2", 8.0);
    let log = f.dir.join("log.csv");
    let run = |urdf: &str, extra: &[&str]| {
        let (out, _) = estimate(urdf, &log, "iiwa_link_ee", extra);
        (score(&out, &f.log, 6.1, 8.0).tau_rel, out)
    };
    let (complete, _) = run(&f.complete, &[]);
    let (bare, _) = run(&f.bare, &[]);
    let auto = ["--learn-until", "auto"];
    let (friction, fr_out) = run(&f.bare, &[&["--adapt", "friction"][..], &auto].concat());
    let (both, both_out) = run(
        &f.bare,
        &[&["--adapt", "friction,armature"][..], &auto].concat(),
    );
    let last = both_out.rows.last().unwrap();
    let learnt: Vec<String> = (1..=7)
        .map(|j| {
            let fv = last[both_out.col(&format!("param.iiwa_joint_{j}.fv"))];
            let ia = last[both_out.col(&format!("param.iiwa_joint_{j}.ia"))];
            format!(
                "fv {fv:.2}/{} ia {ia:.3}/{}",
                PLANT_FV[j - 1],
                PLANT_IA[j - 1]
            )
        })
        .collect();
    eprintln!(
        "fault 2: tau_ext rel RMS over the push: complete model {:.2} %, URDF without friction/armature {:.2} %, --adapt friction {:.2} % (contact at {:?}), --adapt friction,armature {:.2} % (contact at {:?}); learnt {learnt:?}",
        100.0 * complete,
        100.0 * bare,
        100.0 * friction,
        first_contact(&fr_out, 5.5),
        100.0 * both,
        first_contact(&both_out, 5.5),
    );
    assert!(
        both <= 1.5 * complete,
        "friction,armature {both} vs complete {complete}"
    );
    assert!(
        both <= bare && friction <= bare,
        "{both}, {friction} vs unadapted {bare}"
    );
    for out in [&fr_out, &both_out] {
        let onset = first_contact(out, 5.5).expect("the push is detected");
        assert!((6.0..6.2).contains(&onset), "detected at {onset}");
        assert!(!learnt_during(out, onset, 7.9), "learning stops in contact");
    }
}

/// Fault 2: a 5 N push is detected while learning, whatever the adapter does: with the RLS
/// law, the gradient law and with no forgetting of a wrong start.
#[test]
fn a_five_newton_push_is_detected_during_learning() {
    let f = fault2_log("fault2-5n", 5.0);
    let log = f.dir.join("log.csv");
    for extra in [
        &["--adapt", "friction,armature", "--learn-until", "auto"][..],
        &[
            "--adapt",
            "friction",
            "--learn-until",
            "auto",
            "--method",
            "gradient",
        ][..],
        &["--adapt", "masses,friction", "--learn-until", "auto"][..],
    ] {
        let (out, _) = estimate(&f.bare, &log, "iiwa_link_ee", extra);
        let onset = first_contact(&out, 5.5);
        eprintln!("fault 2, 5 N push, {extra:?}: contact at {onset:?}");
        let onset = onset.unwrap_or_else(|| panic!("{extra:?}: the 5 N push is not detected"));
        assert!(
            (6.0..6.25).contains(&onset),
            "{extra:?}: detected at {onset}"
        );
        assert!(
            !learnt_during(&out, onset, 7.9),
            "{extra:?}: learning stops in contact"
        );
    }
}

/// A contact force with fast content for the planar 2-DoF arm's tool (a leg on the ground: in
/// contact from the first sample, tens of newtons at 1–3 Hz).
fn fast_contact_force() -> ForceFn {
    use std::f64::consts::TAU;
    Box::new(|t| {
        let x = 15.0 * (TAU * 1.3 * t).sin() + 8.0 * (TAU * 2.9 * t + 1.0).sin();
        let z = 12.0 * (TAU * 1.7 * t + 0.5).sin() + 6.0 * (TAU * 3.1 * t).sin();
        [x, 0.0, z]
    })
}

/// Fault 3: with noisy drive velocities (3e-2 rad/s, where the noise-only rule puts 2.6 Hz) and
/// a contact force with fast content, the data-chosen bandwidth must weigh the noise against
/// the lag it costs on the signal: its error stays near the best of 10, 15 and 20 Hz and well
/// below the noise-only rule's.
#[test]
fn the_bandwidth_weighs_noise_against_lag() {
    let dir = temp_dir("fault3-lag");
    let urdf = repo("robots/planar_2link.urdf");
    let mut spec = SimSpec::new(load(&urdf), "tool", 3.0, paper_reference());
    spec.force = fast_contact_force();
    let mut log = simulate(&spec);
    let sigma = 3e-2;
    log.add_velocity_noise(sigma, 31);
    let path = write(&log, &dir, "log.csv");
    let rule_hz = default_cutoff(sigma, 1e-3).0;
    assert!((rule_hz - 2.57).abs() < 0.05, "{rule_hz}");
    let (out, err) = estimate(&urdf, &path, "tool", &[]);
    let chosen_hz = reported_cutoff(&err);
    let chosen = score(&out, &log, 0.5, 3.0).force_rel;
    let forced = |hz: f64| {
        let (o, _) = estimate(&urdf, &path, "tool", &["--cutoff-hz", &hz.to_string()]);
        score(&o, &log, 0.5, 3.0).force_rel
    };
    let rule = forced(rule_hz);
    let best = [10.0, 15.0, 20.0].map(forced);
    eprintln!(
        "fault 3: chosen {chosen_hz} Hz, force rel error {chosen:.4}; noise-only rule {rule_hz:.2} Hz {rule:.4}; 10/15/20 Hz {best:?}"
    );
    let best = best.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(
        (6.0..=40.0).contains(&chosen_hz),
        "chosen {chosen_hz} Hz (rule {rule_hz})"
    );
    assert!(chosen <= 1.2 * best, "chosen {chosen} vs best {best}");
    assert!(
        rule >= 2.0 * best,
        "the fault itself: rule {rule} vs {best}"
    );
}
