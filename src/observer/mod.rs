//! Observers: what a real controller can run, from measured `q`, `q̇` and the commanded `τ` only
//! (never the simulator's truth).
//!
//! Entry points:
//! - [`Estimator`]: the whole sensorless force estimator of one robot (DOB + observer estimator
//!   with adaptation + force estimator, or the momentum observer), one tick at a time;
//! - [`DisturbanceObserver`] (the paper's Fig. 1); [`FilteredObserver`] (DOB + observer
//!   estimator, fixed parameters) and [`MomentumObserver`] behind [`TorqueObserver`];
//! - [`ForceEstimator`] (eq. 21), [`adapt::Adapter`] (eq. 17 and RLS), [`adapt::ContactDetector`];
//! - [`filter::LowPass`] (exact discretisation of Q(s)), [`noise::NoiseEstimator`].

pub mod adapt;
pub mod align;
pub mod dob;
pub mod estimator;
pub mod filter;
pub mod force;
pub mod identify;
pub mod noise;

pub use dob::{DisturbanceObserver, FilteredObserver, MomentumObserver, TorqueObserver};
pub use estimator::{
    EstimateError, Estimates, Estimator, EstimatorConfig, LearnUntil, ObserverKind,
};
pub use force::{ForceEstimator, ForceKind};
