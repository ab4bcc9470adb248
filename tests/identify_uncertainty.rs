//! `tau_ext_sd` (issue 14, "Uncertainty"): `identify --json` carries each joint's residual
//! variance as a function of speed, measured through the estimator at each observer cutoff, and
//! `estimate --fit` reports the standard deviation of τ̂_ext from it at its own cutoff. On a
//! simulated free-motion log with torque and velocity noise and a wrong model (masses off,
//! friction unmodelled), fitted on the first 70 %, the held-out 30 % must exceed 3·sd on at most
//! 1 % of the samples of each joint, with an sd of the size of the error (not absurdly large),
//! at 2 Hz and at 20 Hz. With friction fitted too, the sensor noise through the observer
//! dominates and grows with the cutoff (τ̂_ext RMS 0.005 N m at 2 Hz, 0.092 at 20 Hz on
//! shoulder_pan_joint), which a single model of the residual, seen through identify's 5 Hz
//! filter, cannot follow: the same fit without its table (a fit file of before it) was exceeded
//! on 48.9 % of the rows of a joint at 20 Hz (measured; the test asserts > 5 %).

use crate::common::{path_str, run_bin, stderr_text};
use crate::common_sim::*;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::path::Path;

#[test]
fn tau_ext_sd_is_calibrated_on_held_out_free_motion() {
    let urdf = repo("robots/ur5.urdf");
    // viscous 0.3 and Coulomb 0.4 N m on the big joints, less on the light wrists (which more
    // friction would hold still against the PD)
    let model = load(&urdf);
    let mut pi = model.params();
    for (k, s) in [1.0, 1.0, 0.8, 0.2, 0.15, 0.05].iter().enumerate() {
        let fr = model.layout().joint_friction(k);
        pi[fr.start] = 0.3 * s;
        pi[fr.start + 1] = 0.4 * s;
    }
    let plant = model.with_params(&pi);
    let reference = ramp_in(
        sines_reference(
            vec![0.0, -1.0, 1.3, -1.6, -1.5, 0.0],
            vec![0.7, 0.4, 0.5, 0.7, 0.5, 0.9],
            vec![0.45, 1.1, 1.9],
        ),
        1.0,
    );
    let mut spec = SimSpec::new(plant, "tool0", 20.0, reference);
    spec.substeps = 4;
    let mut log = simulate(&spec);
    // sensor noise: 0.05 N m on τ, 2e-3 rad/s on q̇
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let (nt, nv) = (
        Normal::new(0.0, 0.05).unwrap(),
        Normal::new(0.0, 2e-3).unwrap(),
    );
    for s in &mut log.samples {
        for j in 0..s.tau.len() {
            s.tau[j] += nt.sample(&mut rng);
            s.dq[j] += nv.sample(&mut rng);
        }
    }
    let dir = temp_dir("identify-uncertainty");
    let path = dir.join("log.csv");
    log.write(&path, true);
    let wrong = dir.join("ur5-wrong.urdf");
    std::fs::write(
        &wrong,
        scale_links(
            &std::fs::read_to_string(&urdf).unwrap(),
            &[("upper_arm_link", 1.1), ("forearm_link", 0.9)],
        ),
    )
    .unwrap();
    let (wrong, path) = (path_str(&wrong), path_str(&path));
    // fit masses only: friction stays unmodelled model error that the sd must cover (it
    // dominates at every cutoff); masses and friction: the model error is small and the sensor
    // noise through the observer dominates, growing with the cutoff
    for (params, name) in [("masses", "masses.json"), ("masses,friction", "mf.json")] {
        let o = run_bin(&[
            "identify", "--urdf", wrong, "--log", path, "--params", params, "--until", "14",
            "--json",
        ]);
        assert!(o.status.success(), "{}", stderr_text(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["tau_ext_sd"]["joints"].as_array().unwrap().len(), 6);
        assert!(
            v["tau_ext_sd"]["by_cutoff"].as_array().unwrap().len() >= 10,
            "the sd is measured at each cutoff of the grid"
        );
        let fit = dir.join(name);
        std::fs::write(&fit, &o.stdout).unwrap();
        for cutoff in ["2", "20"] {
            for (joint, frac, rms, median) in held_out(wrong, path, &fit, cutoff) {
                eprintln!(
                    "--params {params}, {cutoff} Hz, {joint}: |tau_ext| > 3 sd on {:.2} %, RMS tau_ext {rms:.4}, median sd {median:.4}",
                    100.0 * frac
                );
                assert!(
                    frac <= 0.01,
                    "{params}, {cutoff} Hz, {joint}: {:.2} % above 3 sd",
                    100.0 * frac
                );
                // the sd is of the error's size, except where the fit's own residual floors
                // it: with friction fitted, the 5 Hz residual is sensor noise, which the 2 Hz
                // observer filters out (measured: median sd 0.028 against RMS 0.005 N m on
                // shoulder_pan_joint), so there it is conservative
                let floored = params == "masses,friction" && cutoff == "2";
                assert!(
                    median > 0.0 && (floored || median <= 3.0 * rms),
                    "{params}, {cutoff} Hz, {joint}: median sd {median} against RMS {rms}"
                );
            }
        }
    }
    // the same fit without its table and prediction factor (a fit file of before them): the
    // residual's model seen through identify's 5 Hz filter, at every cutoff; at 20 Hz the noise
    // passes it
    let mut v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("mf.json")).unwrap()).unwrap();
    let sd = v["tau_ext_sd"].as_object_mut().unwrap();
    sd.remove("by_cutoff").unwrap();
    sd.remove("prediction_factor").unwrap();
    let old = dir.join("mf-without-table.json");
    std::fs::write(&old, serde_json::to_vec(&v).unwrap()).unwrap();
    let worst = held_out(wrong, path, &old, "20")
        .iter()
        .map(|c| c.1)
        .fold(0.0, f64::max);
    eprintln!(
        "without the table, 20 Hz: |tau_ext| > 3 sd on up to {:.2} %",
        100.0 * worst
    );
    assert!(worst > 0.05, "{worst}");
}

/// `estimate --fit FIT --cutoff-hz C` over the log, scored on t ≥ 14 s: per joint its name, the
/// share of rows with |τ̂_ext| > 3·tau_ext_sd, τ̂_ext's RMS and the median sd.
fn held_out(urdf: &str, log: &str, fit: &Path, cutoff: &str) -> Vec<(String, f64, f64, f64)> {
    let o = run_bin(&[
        "estimate",
        "--urdf",
        urdf,
        "--log",
        log,
        "--fit",
        path_str(fit),
        "--cutoff-hz",
        cutoff,
    ]);
    assert!(o.status.success(), "{}", stderr_text(&o));
    let t = Table::parse(&String::from_utf8(o.stdout).unwrap());
    let tc = t.col("t");
    let rows: Vec<&Vec<f64>> = t.rows.iter().filter(|r| r[tc] >= 14.0).collect();
    let joints: Vec<String> = t
        .header
        .iter()
        .filter_map(|h| h.strip_prefix("tau_ext."))
        .map(String::from)
        .collect();
    joints
        .into_iter()
        .map(|name| {
            let (ci, si) = (
                t.col(&format!("tau_ext.{name}")),
                t.col(&format!("tau_ext_sd.{name}")),
            );
            let over = rows.iter().filter(|r| r[ci].abs() > 3.0 * r[si]).count();
            let rms = (rows.iter().map(|r| r[ci] * r[ci]).sum::<f64>() / rows.len() as f64).sqrt();
            let mut sds: Vec<f64> = rows.iter().map(|r| r[si]).collect();
            sds.sort_by(|a, b| a.total_cmp(b));
            let median = sds[sds.len() / 2];
            (name, over as f64 / rows.len() as f64, rms, median)
        })
        .collect()
}
