//! Observers: what a real controller can run, from measured `q`, `q̇` and the commanded `τ` only
//! (never the simulator's truth).
//!
//! Entry points:
//! - [`Estimator`]: the whole sensorless force estimator of one robot, one tick at a time: the
//!   wiring of the units below (DOB + observer estimator with adaptation + force estimator, or
//!   the momentum observer);
//! - the paper's blocks, each a type with `new` + `update`: [`DisturbanceObserver`] (Fig. 1),
//!   [`ObserverEstimator`] (eq. 15, Fig. 3; with fixed parameters the "DOB + observer estimator"),
//!   [`adapt::Adapter`] (eqs. 16–17 and RLS), [`ContactGate`] (detector + snapshots + restore),
//!   [`BandwidthChooser`] (noise, warm-up, cutoff), [`ForceEstimator`] (eq. 21), and
//!   [`MomentumObserver`] behind [`TorqueObserver`];
//! - [`filter::LowPass`] (exact discretisation of Q(s)), [`noise::NoiseEstimator`].
//!
//! # Paper → code
//!
//! | Paper | What | Code |
//! |---|---|---|
//! | eq. 2, Fig. 1 | disturbance observer `τ̂_d = Q[τ] − M_n·(s·Q)[q̇]` | [`DisturbanceObserver::update`] |
//! | `Q(s)` | binomial low-pass, exact for held/linear inputs | [`filter::LowPass::step_zoh`], [`filter::LowPass::step_foh`] |
//! | eq. 14 | regressor `τ = Y·π` (momentum form `Y_p`, `Y_β`) | [`crate::dynamics::torque_regressor`], [`crate::dynamics::MappedMomentumRegressors::compute`] |
//! | eq. 15, Fig. 3 | observer estimator `τ̂_d,model = Y_f·θ + y_f0 − M_n·(s·Q)[q̇]` | [`ObserverEstimator::predict`] (filters: [`ObserverEstimator::update`]) |
//! | eqs. 16–17 | adaptation of θ on `τ̃ = Q[τ] − Y_f·θ − y_f0` | [`adapt::Adapter::step`] (residual: [`ObserverEstimator::residual`]) |
//! | — | contact gate: adapt only in free motion | [`ContactGate::update`], [`ContactGate::restore`] |
//! | eq. 20 | external torque `τ̂_ext = τ̂_d,model − τ̂_d` (= −τ̂_e) | [`external_torque`] |
//! | eq. 21 | force `f̂` from `Jᵀ·f = τ̂_ext` (damped least squares) | [`ForceEstimator::estimate`] |
//! | — | generalized-momentum observer (De Luca) | [`MomentumObserver`] |
//! | — | bandwidth from the velocity noise | [`BandwidthChooser::update`], [`noise::default_cutoff`] |

pub mod adapt;
pub mod align;
pub mod bandwidth;
pub mod dob;
pub mod estimator;
pub mod filter;
pub mod force;
pub mod gate;
pub mod identify;
pub mod noise;
pub mod observer_estimator;
pub mod uncertainty;

pub use bandwidth::BandwidthChooser;
pub use dob::{DisturbanceObserver, MomentumObserver, TorqueObserver};
pub use estimator::{
    external_torque, EstimateError, Estimates, Estimator, EstimatorConfig, LearnUntil, ObserverKind,
};
pub use force::{ForceEstimator, ForceKind};
pub use gate::ContactGate;
pub use observer_estimator::ObserverEstimator;
