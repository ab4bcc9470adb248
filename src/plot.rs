//! SVG plots (placeholder).
