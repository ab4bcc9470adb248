//! File formats and file output: the joint log (CSV) that `estimate` reads and `simulate`
//! writes, ROS 2 bags read as joint logs and written as outputs ([`bag`], feature `ros`), the
//! one way every command opens a log ([`log_source`]), and [`atomic`]: every output written to
//! a temporary file and renamed into place, never onto an input.

pub mod atomic;
#[cfg(feature = "ros")]
pub mod bag;
pub mod columns;
pub mod joint_log;
pub mod log_source;
