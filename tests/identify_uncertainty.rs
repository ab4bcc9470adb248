//! `tau_ext_sd` (issue 14, "Uncertainty"): `identify --json` carries each joint's residual
//! variance as a function of speed, and `estimate --fit` reports the standard deviation of
//! τ̂_ext from it. On a simulated free-motion log with torque and velocity noise and a wrong
//! model (masses off, friction unmodelled), fitted on the first 70 %, the held-out 30 % must
//! exceed 3·sd on at most 1 % of the samples of each joint, with an sd of the size of the error
//! (not absurdly large).

use crate::common_sim::*;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::process::Command;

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
    let bin = env!("CARGO_BIN_EXE_sensorless");
    // fit masses only: friction stays unmodelled model error that the sd must cover
    let o = Command::new(bin)
        .args(["identify", "--urdf"])
        .arg(&wrong)
        .arg("--log")
        .arg(&path)
        .args(["--params", "masses", "--until", "14", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["tau_ext_sd"]["joints"].as_array().unwrap().len(), 6);
    let fit = dir.join("fit.json");
    std::fs::write(&fit, &o.stdout).unwrap();
    let o = Command::new(bin)
        .args(["estimate", "--urdf"])
        .arg(&wrong)
        .arg("--log")
        .arg(&path)
        .arg("--fit")
        .arg(&fit)
        .args(["--cutoff-hz", "2"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = Table::parse(&String::from_utf8(o.stdout).unwrap());
    let tc = t.col("t");
    for name in &log.joints {
        let (ci, si) = (
            t.col(&format!("tau_ext.{name}")),
            t.col(&format!("tau_ext_sd.{name}")),
        );
        let rows: Vec<&Vec<f64>> = t.rows.iter().filter(|r| r[tc] >= 14.0).collect();
        let over = rows.iter().filter(|r| r[ci].abs() > 3.0 * r[si]).count();
        let frac = over as f64 / rows.len() as f64;
        let rms = (rows.iter().map(|r| r[ci] * r[ci]).sum::<f64>() / rows.len() as f64).sqrt();
        let mut sds: Vec<f64> = rows.iter().map(|r| r[si]).collect();
        sds.sort_by(|a, b| a.total_cmp(b));
        let median = sds[sds.len() / 2];
        eprintln!(
            "{name}: |tau_ext| > 3 sd on {:.2} %, RMS tau_ext {rms:.4}, median sd {median:.4}",
            100.0 * frac
        );
        assert!(frac <= 0.01, "{name}: {:.2} % above 3 sd", 100.0 * frac);
        assert!(
            median <= 3.0 * rms && median > 0.0,
            "{name}: median sd {median} against RMS {rms}"
        );
    }
}
