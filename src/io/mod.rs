//! File formats: the joint log (CSV) that `estimate` reads and `simulate` writes.

pub mod joint_log;
