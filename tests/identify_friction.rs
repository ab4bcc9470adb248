//! Richer joint friction (issue 14): a torque offset, direction-dependent Coulomb and Stribeck
//! terms, simulated in the plant (the engine's own forward dynamics with the terms set through
//! the parameter layout, no URDF holds them), recovered by `identify --friction` and carried
//! through `--json` into `estimate --fit`.

use crate::common_sim::*;
use sensorless::model::{FrictionModel, FrictionTerm, Model};
use sensorless::observer::identify::{identify, IdentifyOptions, STRIBECK_VELOCITIES};
use std::path::PathBuf;
use std::process::Command;

/// Per joint: fv, fc, fo, fcd, fs, joint k's values scaled by [`JOINT_SCALE`]`[k]` (the wrists
/// are light: more friction would hold them still against the PD).
const TRUE_TERMS: [(FrictionTerm, f64); 5] = [
    (FrictionTerm::Viscous, 0.4),
    (FrictionTerm::Coulomb, 0.8),
    (FrictionTerm::Offset, -0.3),
    (FrictionTerm::CoulombAsymmetry, 0.25),
    (FrictionTerm::Stribeck, 0.5),
];
const STRIBECK_V: f64 = 0.1;

const JOINT_SCALE: [f64; 6] = [1.0, 1.2, 0.8, 0.2, 0.15, 0.05];

fn truth(k: usize, term: FrictionTerm) -> f64 {
    let v = TRUE_TERMS.iter().find(|t| t.0 == term).unwrap().1;
    v * JOINT_SCALE[k]
}

/// The UR5 with a Coulomb smoothing of `eps` rad/s.
fn ur5(eps: f64) -> Model {
    let opts = sensorless::model::BuildOptions {
        coulomb_smoothing: eps,
        ..Default::default()
    };
    Model::from_urdf_file(&repo("robots/ur5.urdf"), &opts).unwrap()
}
/// The smoothing of the library test (wide enough that the Stribeck velocity is well resolved
/// by a 10 s log); the binary runs the URDF's default, [`CLI_EPS`].
const EPS: f64 = 0.05;
const CLI_EPS: f64 = 0.01;

/// The UR5 plant (Coulomb smoothing `eps`) with every friction term, and its free-motion log
/// (10 s), written into a directory of its own.
fn plant_log(eps: f64) -> (Model, SimLog, PathBuf) {
    {
        let urdf = ur5(eps);
        let all = FrictionModel::parse("all").unwrap();
        let rich = urdf.with_friction_model(all, Some(STRIBECK_V));
        let layout = rich.layout();
        let mut pi = rich.params();
        for k in 0..rich.dof() {
            for term in FrictionTerm::ALL {
                pi[layout.friction(k, term).unwrap()] = truth(k, term);
            }
        }
        let plant = rich.with_params(&pi);
        let reference = ramp_in(
            sines_reference(
                vec![0.0, -1.0, 1.3, -1.6, -1.5, 0.0],
                vec![0.7, 0.4, 0.5, 0.7, 0.5, 0.9],
                vec![0.45, 1.1, 1.9],
            ),
            1.0,
        );
        let mut spec = SimSpec::new(plant.clone(), "tool0", 10.0, reference);
        spec.substeps = 4;
        let log = simulate(&spec);
        let dir = temp_dir(&format!("identify-friction-{eps}"));
        log.write(&dir.join("log.csv"), true);
        (plant, log, dir)
    }
}

#[test]
fn every_friction_term_is_recovered_with_the_stribeck_velocity() {
    let (_, log, _) = plant_log(EPS);
    let urdf = ur5(EPS);
    let fit = identify(
        &urdf,
        &log.samples,
        &IdentifyOptions {
            params: vec!["friction".into()],
            friction: Some(FrictionModel::parse("all").unwrap()),
            // noise-free data: no pull toward the URDF's zeros (offset and asymmetry are nearly
            // collinear away from q̇ = 0, and the default 1e-6 biases them by a few %)
            regularization: 0.0,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(
        fit.stribeck_velocity,
        Some(STRIBECK_V),
        "{:?}",
        fit.stribeck_scores
    );
    for (k, c) in urdf.coords().iter().enumerate() {
        for term in FrictionTerm::ALL {
            let name = format!("{}.{}", c.name, term.suffix());
            let j = fit.names.iter().position(|n| *n == name).unwrap();
            let (got, want) = (fit.values[j], truth(k, term));
            assert!(
                (got - want).abs() < 0.02 * want.abs(),
                "{name}: fitted {got}, true {want}"
            );
        }
    }
    // the viscous + Coulomb model cannot explain the plant: a larger residual
    let plain = identify(
        &urdf,
        &log.samples,
        &IdentifyOptions {
            params: vec!["friction".into()],
            ..Default::default()
        },
    )
    .unwrap();
    assert!(
        plain.rms_residual_nm > 10.0 * fit.rms_residual_nm,
        "viscous+Coulomb {} vs all terms {}",
        plain.rms_residual_nm,
        fit.rms_residual_nm
    );
}

#[test]
fn the_friction_model_goes_through_json_into_estimate() {
    let (_, _, dir) = plant_log(CLI_EPS);
    let bin = env!("CARGO_BIN_EXE_sensorless");
    let urdf = repo("robots/ur5.urdf");
    let log = dir.join("log.csv");
    let fit_json = |terms: &str, name: &str| {
        let o = Command::new(bin)
            .args(["identify", "--urdf", &urdf, "--log"])
            .arg(&log)
            .args(["--params", "friction", "--friction", terms, "--json"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let path = dir.join(name);
        std::fs::write(&path, &o.stdout).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        (path, v)
    };
    let (rich, v) = fit_json("viscous,coulomb,offset,asymmetric,stribeck", "rich.json");
    assert_eq!(v["friction"], "viscous,coulomb,offset,asymmetric,stribeck");
    let vs = v["stribeck_velocity"].as_f64().unwrap();
    assert!(STRIBECK_VELOCITIES.contains(&vs), "{vs}");
    assert!(v["params"]
        .as_array()
        .unwrap()
        .iter()
        .any(|p| p["name"] == "shoulder_pan_joint.fo"));
    let (plain, v) = fit_json("viscous,coulomb", "plain.json");
    assert!(
        v.get("friction").is_none(),
        "the default model is not written"
    );
    let rms = |fit: &PathBuf| {
        let o = Command::new(bin)
            .args(["estimate", "--urdf", &urdf, "--log"])
            .arg(&log)
            .arg("--fit")
            .arg(fit)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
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
    };
    let (e_rich, e_plain) = (rms(&rich), rms(&plain));
    eprintln!(
        "estimate tau_ext RMS: rich friction fit {e_rich:.4}, viscous+Coulomb fit {e_plain:.4}"
    );
    assert!(
        e_rich < 0.25 * e_plain,
        "rich {e_rich} vs viscous+Coulomb {e_plain}"
    );
}
