//! An unknown load rigidly attached at a frame (`identify --payload-at`) as extra columns of a
//! [`ParamMap`]: the load's inertial parameters θ_L (in the frame, about its origin, in its axes)
//! enter the parameters of the body the frame belongs to linearly,
//! `π_body = π_body,URDF + T(X)·θ_L`, with `T(X)` the rigid transformation of a spatial inertia from
//! the frame to the body ([`SpatialInertia::transformed`], linear in the 10 parameters). The
//! regressor of the extra body is then the body's regressor columns times `T(X)`, and the model's
//! own values stay in the map's fixed part `b`: θ_L = 0 is the URDF without a load.

use super::{selection_err, ParamMap, SelectionError, ThetaKind};
use crate::model::Model;
use crate::spatial::{parallel_axis, SpatialInertia, PARAMS_PER_BODY};
use nalgebra::{Matrix3, Vector3};

/// Names of the load's 10 parameters, in [`SpatialInertia::to_params`] order (as the bodies'
/// `<link>.m`, `<link>.mx`, …): mass, first moment `m·c`, rotational inertia about the frame
/// origin (frame axes).
pub const PAYLOAD_PARAM_NAMES: [&str; PARAMS_PER_BODY] = [
    "payload.m",
    "payload.mx",
    "payload.my",
    "payload.mz",
    "payload.ixx",
    "payload.ixy",
    "payload.iyy",
    "payload.ixz",
    "payload.iyz",
    "payload.izz",
];

/// Which of the load's parameters are fitted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PayloadShape {
    /// All 10 (mass, first moment, rotational inertia about the frame origin).
    Full,
    /// Mass and first moment only: a point mass, whose rotational inertia about the frame origin
    /// `m·K(c)` (`K(c) = |c|²·1 − c·cᵀ`) is taken at the centre of mass `com` (frame axes) of
    /// a previous estimate and rides on the mass column. `K(c)` is quadratic in `c`: the fit is
    /// repeated with the new centre until it settles.
    PointMass {
        /// The centre of mass the rotational inertia is taken at (m, frame axes).
        com: Vector3<f64>,
    },
}

impl ParamMap {
    /// Appends the parameters of a load rigidly attached at frame `frame` (module docs): 10
    /// entries with [`PayloadShape::Full`], 4 with [`PayloadShape::PointMass`], named as
    /// [`PAYLOAD_PARAM_NAMES`], of kind [`ThetaKind::Payload`], nominal 0 (no load).
    ///
    /// # Errors
    /// [`SelectionError`] (`payload`) for a frame fixed to the base, or when the map already fits
    /// an inertial parameter of the frame's body (the load and the body could not be told apart).
    pub fn add_payload(
        &mut self,
        model: &Model,
        frame: usize,
        shape: PayloadShape,
    ) -> Result<(), SelectionError> {
        let f = &model.frames[frame];
        let Some(b) = f.body else {
            return Err(selection_err(
                "payload",
                format!(
                    "frame '{}' is fixed to the base: a load there moves nothing",
                    f.name
                ),
            ));
        };
        let range = model.layout().body(b);
        if let Some(j) = self
            .columns
            .iter()
            .position(|col| col.iter().any(|(i, _)| range.contains(i)))
        {
            return Err(selection_err(
                "payload",
                format!(
                    "'{}' is fitted too, a parameter of body '{}' which frame '{}' is attached to: the load and the body cannot be told apart (fit the payload with friction or other bodies only)",
                    self.names[j], model.bodies[b].name, f.name
                ),
            ));
        }
        let unit = |p: [f64; PARAMS_PER_BODY]| -> Vec<(usize, f64)> {
            let in_body = SpatialInertia::from_params(&p)
                .transformed(&f.placement)
                .to_params();
            range
                .clone()
                .zip(in_body)
                .filter(|&(_, c)| c != 0.0)
                .collect()
        };
        let count = match shape {
            PayloadShape::Full => PARAMS_PER_BODY,
            PayloadShape::PointMass { .. } => 4,
        };
        for k in 0..count {
            let mut p = [0.0; PARAMS_PER_BODY];
            p[k] = 1.0;
            if let (PayloadShape::PointMass { com }, 0) = (shape, k) {
                // a unit point mass at `com`: its rotational inertia K(c) about the origin
                let rot = SpatialInertia::from_com(0.0, &Vector3::zeros(), &parallel_axis(&com));
                p[4..].copy_from_slice(&rot.to_params()[4..]);
            }
            self.names.push(PAYLOAD_PARAM_NAMES[k].to_string());
            self.columns.push(unit(p));
            self.kind.push(ThetaKind::Payload(k));
        }
        let mut nominal = self.nominal.as_slice().to_vec();
        nominal.resize(self.names.len(), 0.0);
        self.nominal = nalgebra::DVector::from_vec(nominal);
        Ok(())
    }
}

/// The load in the form `estimate --payload` reads, from its 10 parameters (about the frame
/// origin): mass, centre of mass (frame axes), and the rotational inertia about the centre of
/// mass (frame axes).
pub fn payload_form(p: &[f64; PARAMS_PER_BODY]) -> (f64, Vector3<f64>, Matrix3<f64>) {
    let s = SpatialInertia::from_params(p);
    (s.mass, s.com(), s.inertia_about_com())
}
