//! # sensorless
//!
//! Sensorless force estimation and control for robot arms, after *"Observer Based Sensorless Force
//! Control of Robot Manipulator"*: a disturbance observer on every joint turns the arm into a set of
//! double integrators, an observer estimator with adaptive parameters predicts what the disturbance
//! observer sees in free motion, and their difference is the external torque, mapped to a force at
//! any frame through the Jacobian.
//!
//! In five lines — a model from a URDF, an estimator, one control tick:
//!
//! ```rust
//! use sensorless::model::{BuildOptions, Model};
//! use sensorless::observer::{Estimator, EstimatorConfig};
//!
//! fn main() -> Result<(), Box<dyn std::error::Error>> {
//!     let model = Model::from_urdf_file("robots/ur5.urdf", &BuildOptions::default())?;
//!     let mut estimator = Estimator::new(&model, &EstimatorConfig::default())?;
//!     // one tick: t, q, q̇ (None: differentiated from q), the commanded joint torques
//!     let e = estimator.step(0.0, &[0.1; 6], Some(&[0.0; 6]), &[0.0; 6])?;
//!     println!("tau_ext {} force {:?}", e.tau_ext, &e.wrench[..3]);
//!     Ok(())
//! }
//! ```
//!
//! (README's "From Rust" holds the same lines; `tests/docs_sync.rs` checks they stay the same.)
//!
//! [`observer::EstimatorConfig`] holds every setting of `sensorless estimate`;
//! [`observer::Estimates`] carries one row of its output (README's "Formats" lists the columns).
//! The same from Python (`pip install ./python`; `sensorless.Estimator(model).run(t, q, dq, tau)`
//! takes a whole log) and from the command line (`sensorless estimate --urdf U --log L`): see
//! README.
//!
//! The crate is layered, imports flowing one way:
//!
//! ```text
//! cli -> scenario -> { sim, control, observer } -> dynamics -> model -> spatial
//! ```
//!
//! (`scenario` wires the simulated plant, the controller and the estimator tick by tick; the
//! observers never see the simulator.)
//!
//! - [`spatial`]: 6-D motion/force algebra on stack types (`lin`/`ang` pairs of `Vector3`).
//! - [`model`]: an immutable [`model::Model`] built once from a URDF.
//! - [`dynamics`]: RNEA, CRBA, ABA, Jacobians, the joint-torque regressor and its momentum form,
//!   all as functions over `(&Model, &mut Workspace, inputs, outputs)`.
//! - [`observer`]: disturbance observer, observer estimator, force estimator, momentum observer.
//! - [`control`], [`sim`], [`scenario`]: controllers, the simulated plant with parry contact, and
//!   the scenario files that reproduce the paper's figures.
//! - [`excite`]: excitation design — Fourier-series trajectories optimised for identification.
//! - [`io`]: the joint-log format.
//! - [`check`]: the model's identities (regressor, mass matrix, ABA, Jacobians) checked on any
//!   URDF, for `sensorless check`.
//!
//! Conventions are fixed once: 6-vectors flatten as `[linear; angular]`, inertial parameters per
//! body are `m, mx, my, mz, ixx, ixy, iyy, ixz, iyz, izz` about the body frame origin (Pinocchio's
//! order), forces act **on** the robot, SI units throughout.

pub use nalgebra;

pub mod check;
#[cfg(feature = "cli")]
pub mod cli;
pub mod contact;
pub mod control;
pub mod dynamics;
pub mod error;
pub mod excite;
pub mod geometry;
pub mod io;
pub mod model;
pub mod observer;
#[cfg(feature = "sim")]
pub mod plot;
#[cfg(feature = "sim")]
pub mod plot_contact;
#[cfg(feature = "sim")]
pub mod scenario;
#[cfg(feature = "sim")]
pub mod sim;
pub mod spatial;
