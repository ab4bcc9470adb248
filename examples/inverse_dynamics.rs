//! Load a URDF and compute inverse dynamics, the mass matrix and the regressor, and check
//! `τ = Y·π` (like Pinocchio's inverse-dynamics example).
//!
//! ```sh
//! cargo run --release --example inverse_dynamics -- robots/ur5.urdf
//! ```

use sensorless::dynamics::{inverse_dynamics, mass_matrix, torque_regressor, Workspace};
use sensorless::model::{BuildOptions, Model};
use sensorless::nalgebra::{DMatrix, DVector};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "robots/ur5.urdf".into());
    let model = Model::from_urdf_file(&path, &BuildOptions::default())?;
    let n = model.dof();
    let mut ws = Workspace::new(&model);
    let q: Vec<f64> = (0..n).map(|k| 0.1 * (k as f64 + 1.0)).collect();
    let qd = vec![0.5; n];
    let qdd = vec![-0.2; n];
    let mut tau = DVector::zeros(n);
    inverse_dynamics(&model, &mut ws, &q, &qd, &qdd, None, tau.as_mut_slice());
    let mut m = DMatrix::zeros(n, n);
    mass_matrix(&model, &mut ws, &q, &mut m);
    let mut y = DMatrix::zeros(n, model.nparams());
    torque_regressor(&model, &mut ws, &q, &qd, &qdd, &mut y);
    println!(
        "robot {} ({} coordinates: {})",
        model.name(),
        n,
        model.coord_names().join(", ")
    );
    println!("tau = {:.6}", tau.transpose());
    println!("M   = {:.6}", m);
    println!("|Y pi - tau| = {:.3e}", (&y * model.params() - &tau).norm());
    Ok(())
}
