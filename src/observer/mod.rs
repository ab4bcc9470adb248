//! Observers: disturbance observer, observer estimator, force estimator, momentum observer.

pub mod filter;
pub mod noise;
