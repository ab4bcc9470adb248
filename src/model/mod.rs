//! Robot model (placeholder, being written).
