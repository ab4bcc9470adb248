//! Joint log reader/writer (placeholder).
