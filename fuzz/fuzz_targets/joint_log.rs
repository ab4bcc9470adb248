//! Arbitrary bytes → `JointLogReader` over a fixed joint list, every row read: nothing may
//! panic, and every row that is returned holds finite numbers with strictly increasing t.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sensorless::io::joint_log::{JointLogReader, Sample};

fuzz_target!(|data: &[u8]| {
    let joints = ["joint1".to_string(), "joint2".to_string()];
    let Ok(mut log) = JointLogReader::new("fuzz.csv", data, &joints) else {
        return;
    };
    let mut s = Sample::new(joints.len());
    let mut prev = f64::NEG_INFINITY;
    while let Ok(true) = log.next_into(&mut s) {
        assert!(s.t > prev, "t must increase strictly");
        prev = s.t;
        assert!(s.t.is_finite() && s.q.iter().chain(s.tau.iter()).all(|v| v.is_finite()));
        if s.has_dq {
            assert!(s.dq.iter().all(|v| v.is_finite()));
        }
    }
});
