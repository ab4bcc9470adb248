//! Dynamics algorithms (placeholder, being written).
