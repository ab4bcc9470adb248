//! The estimator the way a 1 kHz controller runs it: one sample in, one estimate out, no
//! allocation inside the loop.
//!
//! ```sh
//! cargo run --release -- simulate paper-force            # writes out/paper-force/log.csv
//! cargo run --release --example realtime_loop -- robots/planar_2link.urdf out/paper-force/log.csv tool
//! ```
//! Prints the external force at the frame every 0.5 s of log time and the cost per tick.

use sensorless::io::joint_log::{JointLogReader, Sample};
use sensorless::model::{BuildOptions, Model};
use sensorless::observer::{Estimator, EstimatorConfig};
use std::path::Path;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        eprintln!("usage: realtime_loop URDF LOG.csv [FRAME]");
        std::process::exit(2);
    }
    let model = Model::from_urdf_file(&args[1], &BuildOptions::default())?;
    let cfg = EstimatorConfig {
        frame: args.get(3).cloned(),
        ..Default::default()
    };
    // Everything is allocated here, before the loop: the estimator, its workspace, the sample.
    let mut estimator = Estimator::new(&model, &cfg)?;
    let mut reader = JointLogReader::open(Path::new(&args[2]), &model.coord_names())?;
    let mut sample = Sample::new(model.dof());
    let (mut ticks, mut busy, mut next_print) = (0u64, 0.0f64, 0.0f64);
    // The control loop: read the sensors, step the estimator, use the force.
    while reader.next_into(&mut sample)? {
        let started = Instant::now();
        let dq = if sample.has_dq {
            Some(sample.dq.as_slice())
        } else {
            None
        };
        let est = estimator.step(sample.t, sample.q.as_slice(), dq, sample.tau.as_slice())?;
        busy += started.elapsed().as_secs_f64();
        ticks += 1;
        if est.t >= next_print {
            let f = &est.wrench;
            println!(
                "t = {:7.3} s  f = [{:+.4}, {:+.4}, {:+.4}] N  sigma_min = {:.3} m  contact = {}",
                est.t, f[0], f[1], f[2], est.sigma_min, est.contact
            );
            next_print += 0.5;
        }
    }
    let (hz, order, sigma) = estimator.bandwidth();
    println!(
        "{ticks} ticks, {:.2} us per tick; bandwidth {hz:.2} Hz (order {}), velocity noise {sigma:.2e} rad/s",
        1e6 * busy / ticks.max(1) as f64,
        order.number()
    );
    Ok(())
}
