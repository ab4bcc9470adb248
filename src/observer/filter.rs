//! Low-pass filters (placeholder).
