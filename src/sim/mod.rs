//! The simulated plant.

pub mod contact;
