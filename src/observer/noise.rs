//! Velocity-noise estimation (placeholder).
