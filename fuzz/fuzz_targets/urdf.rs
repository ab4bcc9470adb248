//! Arbitrary bytes → `Model::from_urdf_str` (and, when a model comes out, one evaluation of its
//! dynamics): nothing may panic, whatever the input.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sensorless::dynamics::{forward_dynamics, inverse_dynamics, mass_matrix, Workspace};
use sensorless::model::{BuildOptions, Model};
use sensorless::nalgebra::DMatrix;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let opts = BuildOptions::default();
    let Ok(model) = Model::from_urdf_str(&text, "fuzz.urdf", &opts) else {
        return;
    };
    // A model that loads must evaluate: finite in, finite out.
    let n = model.dof();
    if n > 64 {
        return;
    }
    let q: Vec<f64> = (0..n).map(|k| 0.3 * (k as f64 + 1.0).sin()).collect();
    let qd = vec![0.1; n];
    let mut ws = Workspace::new(&model);
    let mut tau = vec![0.0; n];
    inverse_dynamics(&model, &mut ws, &q, &qd, &qd, None, &mut tau);
    let mut m = DMatrix::zeros(n, n);
    mass_matrix(&model, &mut ws, &q, &mut m);
    let mut qdd = vec![0.0; n];
    forward_dynamics(&model, &mut ws, &q, &qd, &tau, None, &mut qdd);
    assert!(
        tau.iter().chain(m.iter()).all(|v| v.is_finite()),
        "non-finite dynamics from a model that loaded"
    );
});
