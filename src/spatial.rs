//! Spatial algebra (placeholder, being written).
