//! Contact through parry (placeholder).
