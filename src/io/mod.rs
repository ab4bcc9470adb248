//! File formats and file output: the joint log (CSV) that `estimate` reads and `simulate`
//! writes, and [`atomic`]: every output written to a temporary file and renamed into place,
//! never onto an input.

pub mod atomic;
pub mod columns;
pub mod joint_log;
