//! The load's mass-matrix checks, on the provisional model through the real CRBA
//! ([`crate::dynamics::mass_matrix`]): no second mass matrix is kept here. `M(q)` is
//! evaluated at two generic configurations; a coordinate whose diagonal entry vanishes moves
//! nothing massive (its subtree has no inertia about its axis); a pivot of the Cholesky
//! factorisation that vanishes against its diagonal, in coordinate order with the massless
//! coordinates left out, marks a joint whose motion repeats the joints before it.

use crate::dynamics::{mass_matrix, Workspace};
use crate::error::ModelError;
use crate::model::{JointKind, Model};
use nalgebra::DMatrix;

/// Largest coordinate count for which the load checks M(q) at generic configurations.
pub(super) const MAX_CHECKED_DOF: usize = 500;

/// What the checks found.
pub(super) struct MassMatrixFindings {
    /// Coordinates that move no mass (M's diagonal entry is 0 at both configurations).
    pub massless: Vec<usize>,
    /// The first coordinate whose column depends on the earlier ones at both configurations.
    pub dependent: Option<usize>,
}

/// `M(q)` at a generic configuration of the model (`seed` spreads the angles).
fn mass_matrix_at(model: &Model, ws: &mut Workspace, seed: f64) -> DMatrix<f64> {
    let q: Vec<f64> = model
        .coords
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let s = ((k as f64 + 1.0) * seed).sin();
            match c.kind {
                JointKind::Revolute => 3.0 * s,
                JointKind::Prismatic => 0.3 * s,
            }
        })
        .collect();
    let n = model.dof();
    let mut m = DMatrix::zeros(n, n);
    mass_matrix(model, ws, &q, &mut m);
    m
}

/// Coordinates with a vanishing diagonal, and the first vanishing Cholesky pivot among the
/// others.
fn inspect(m: &DMatrix<f64>, scale: f64) -> (Vec<usize>, Option<usize>) {
    let n = m.nrows();
    let massless: Vec<usize> = (0..n)
        .filter(|&k| {
            let d = m[(k, k)];
            d.is_nan() || d <= 1e-12 * scale
        })
        .collect();
    let kept: Vec<usize> = (0..n).filter(|k| !massless.contains(k)).collect();
    let nk = kept.len();
    let mut l = vec![0.0; nk * nk];
    for (a, &ka) in kept.iter().enumerate() {
        for (b, &kb) in kept.iter().enumerate() {
            l[a * nk + b] = m[(ka, kb)];
        }
    }
    for k in 0..nk {
        let diag = l[k * nk + k];
        let d = diag - (0..k).map(|j| l[k * nk + j].powi(2)).sum::<f64>();
        if d.is_nan() || d <= 1e-9 * diag.abs() || d <= 0.0 {
            return (massless, Some(kept[k]));
        }
        let s = d.sqrt();
        l[k * nk + k] = s;
        for r in k + 1..nk {
            let v = l[r * nk + k] - (0..k).map(|j| l[r * nk + j] * l[k * nk + j]).sum::<f64>();
            l[r * nk + k] = v / s;
        }
    }
    (massless, None)
}

/// Runs the checks (the caller skips them beyond [`MAX_CHECKED_DOF`]).
pub(super) fn mass_matrix_checks(model: &Model) -> MassMatrixFindings {
    let mut ws = Workspace::new(model);
    let scale = 1.0 + model.total_mass();
    let (m1, d1) = inspect(
        &mass_matrix_at(model, &mut ws, 0.618_033_988_749_895),
        scale,
    );
    let (m2, d2) = inspect(
        &mass_matrix_at(model, &mut ws, 1.324_717_957_244_746),
        scale,
    );
    MassMatrixFindings {
        massless: m1.into_iter().filter(|k| m2.contains(k)).collect(),
        dependent: d1.filter(|_| d2.is_some()),
    }
}

/// Applies the findings: a dependent joint is an error; massless coordinates are a warning
/// each, and the model records the first for forward dynamics to refuse.
pub(super) fn apply(model: &mut Model) -> Result<(), ModelError> {
    if model.dof() > MAX_CHECKED_DOF {
        model.warnings.push(format!(
            "{}: {} coordinates: the mass matrix was not checked for joints that repeat earlier ones (done up to {MAX_CHECKED_DOF})",
            model.file,
            model.dof()
        ));
        return Ok(());
    }
    let found = mass_matrix_checks(model);
    if let Some(k) = found.dependent {
        return Err(ModelError::DependentJoint {
            file: model.file.clone(),
            joint: model.coords[k].name.clone(),
        });
    }
    for &k in &found.massless {
        model.warnings.push(format!(
            "{}: joint '{}': the links it moves have no mass or inertia about its axis: the mass matrix is singular, so forward dynamics (simulate) refuses this model; inspect, eval, estimate and identify work",
            model.file, model.coords[k].name
        ));
    }
    model.massless_joint = found
        .massless
        .first()
        .map(|&k| model.coords[k].name.clone());
    Ok(())
}
