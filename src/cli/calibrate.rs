//! `sensorless calibrate`: per-joint contact and collision thresholds on the external-torque
//! residual from a contact-free log ([`crate::contact::thresholds::calibrate`]), written as a
//! documented TOML file that `estimate --contacts --thresholds` reads.
//!
//! The residual is the estimator's `τ̂_ext` with the same settings `estimate` would use (its
//! defaults, `--config`, `--cutoff-hz`). The observers' start-up is left out (until the
//! bandwidth is chosen, then five time constants of the low-pass).

use super::estimate::read_config;
use super::{check_outputs, CliError, CliResult, ModelArgs};
use crate::contact::thresholds::{calibrate, CalibrateConfig, JointSeries};
use crate::contact::AccelerationFilter;
use crate::io::joint_log::Sample;
use crate::observer::Estimator;
use clap::Args;

/// Arguments of `calibrate`.
#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// The URDF file (the nominal model).
    #[arg(long)]
    pub urdf: String,
    /// A contact-free joint log: CSV, or a ROS 2 bag (`.mcap`, `.db3`, the bag's folder).
    #[arg(long)]
    pub log: String,
    /// Use only samples at t >= T0 (s).
    #[arg(long, value_name = "T0", allow_hyphen_values = true)]
    pub from: Option<f64>,
    /// Use only samples at t <= T1 (s).
    #[arg(long, value_name = "T1", allow_hyphen_values = true)]
    pub until: Option<f64>,
    /// The thresholds file to write (TOML).
    #[arg(long)]
    pub out: String,
    /// Estimator settings from a TOML file's `[estimator]` table (as for `estimate`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<String>,
    /// Cutoff of the observers' low-pass (Hz); default: chosen from the data.
    #[arg(long, value_name = "HZ")]
    pub cutoff_hz: Option<f64>,
    /// Contact level over the largest normalised residual of the window.
    #[arg(long, default_value_t = CalibrateConfig::default().margin)]
    pub margin: f64,
    /// Collision level over the contact level.
    #[arg(long, default_value_t = CalibrateConfig::default().collision_ratio)]
    pub collision_ratio: f64,
    #[command(flatten)]
    pub input: super::log_input::LogInputArgs,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Runs `calibrate`.
pub fn run(a: &CalibrateArgs) -> CliResult {
    check_outputs(
        &[("--out", Some(&a.out))],
        &[
            ("--urdf", Some(&a.urdf)),
            ("--log", Some(&a.log)),
            ("--config", a.config.as_deref()),
        ],
    )?;
    for (flag, v) in [
        ("--margin", a.margin),
        ("--collision-ratio", a.collision_ratio),
    ] {
        if !(v.is_finite() && v >= 1.0) {
            return Err(CliError::Input(format!(
                "{flag} {v}: expected a number >= 1"
            )));
        }
    }
    let model = a.model.load(&a.urdf)?;
    let mut cfg = match &a.config {
        Some(p) => read_config(p)?.0,
        None => Default::default(),
    };
    if let Some(c) = a.cutoff_hz {
        if !(c.is_finite() && c > 0.0) {
            return Err(CliError::Input(format!(
                "--cutoff-hz {c}: expected a positive frequency"
            )));
        }
        cfg.cutoff_hz = Some(c);
    }
    let mut est = Estimator::new(&model, &cfg).map_err(|e| CliError::Input(e.to_string()))?;
    let joints = model.coord_names();
    let n = model.dof();
    let mut reader = a.input.open(&a.log, &joints)?;
    let ccfg = CalibrateConfig {
        margin: a.margin,
        collision_ratio: a.collision_ratio,
        ..Default::default()
    };
    let mut accel = AccelerationFilter::new(n, ccfg.acceleration_filter_hz);
    let mut sample = Sample::new(n);
    let mut dq = vec![0.0; n];
    let mut r = vec![0.0; n];
    let mut prev: Option<(f64, Vec<f64>)> = None;
    let mut t = Vec::new();
    let mut series = vec![JointSeries::default(); n];
    let mut settled_at: Option<f64> = None;
    let (from, until) = (
        a.from.unwrap_or(f64::NEG_INFINITY),
        a.until.unwrap_or(f64::INFINITY),
    );
    let mut rows = 0usize;
    while reader.next_into(&mut sample).map_err(CliError::input)? {
        rows += 1;
        let has_dq = sample.has_dq;
        let tau_ext = &est
            .step(
                sample.t,
                sample.q.as_slice(),
                has_dq.then(|| sample.dq.as_slice()),
                sample.tau.as_slice(),
            )
            .map_err(|e| {
                CliError::Input(format!(
                    "{}: data row {} (t = {}): {e}",
                    a.log,
                    reader.rows_read(),
                    sample.t
                ))
            })?
            .tau_ext;
        r.copy_from_slice(tau_ext.as_slice());
        if has_dq {
            dq.copy_from_slice(sample.dq.as_slice());
        } else if let Some((tp, qp)) = &prev {
            let h = sample.t - tp;
            for j in 0..n {
                dq[j] = (sample.q[j] - qp[j]) / h;
            }
        }
        prev = Some((sample.t, sample.q.as_slice().to_vec()));
        let ddq = accel.update(sample.t, &dq);
        if settled_at.is_none() && !est.choosing_cutoff() {
            let (hz, _, _) = est.bandwidth();
            settled_at = Some(sample.t + 5.0 / (2.0 * std::f64::consts::PI * hz));
        }
        let settled = settled_at.is_some_and(|s| sample.t >= s);
        if settled && sample.t >= from && sample.t <= until {
            t.push(sample.t);
            for j in 0..n {
                series[j].residual.push(r[j].abs());
                series[j].velocity.push(dq[j].abs());
                series[j].acceleration.push(ddq[j].abs());
            }
        }
    }
    let (hz, _, _) = est.bandwidth();
    let (th, report) = calibrate(&joints, &t, &series, &ccfg, Some(hz)).map_err(|e| {
        CliError::Input(format!(
            "{}: {e} (rows read: {rows}; window --from {from} --until {until}, after the observers' start-up)",
            a.log
        ))
    })?;
    for (t0, t1, joint) in &report.excluded {
        eprintln!(
            "warning: {}: the residual has a heavy tail from t = {t0:.3} s to t = {t1:.3} s (largest on {joint}): this looks like a contact, not free motion; those samples were left out of the thresholds",
            a.log
        );
    }
    for (j, jt) in th.joint.iter().enumerate() {
        eprintln!(
            "calibrate: {}: contact {:.4} N m + {:.4}*|dq| + {:.4}*|ddq|, collision x{} ({})",
            jt.name,
            jt.contact.constant,
            jt.contact.per_velocity,
            jt.contact.per_acceleration,
            a.collision_ratio,
            report.terms[j]
        );
    }
    let mut header = format!(
        "Written by `sensorless calibrate --urdf {} --log {}{}{}`\nfrom {} samples (t = {:.3} .. {:.3} s), observers' cutoff {:.4} Hz, margin {}.",
        a.urdf,
        a.log,
        a.from.map_or(String::new(), |v| format!(" --from {v}")),
        a.until.map_or(String::new(), |v| format!(" --until {v}")),
        report.samples,
        t.first().copied().unwrap_or(0.0),
        t.last().copied().unwrap_or(0.0),
        hz,
        a.margin
    );
    for (t0, t1, joint) in &report.excluded {
        header.push_str(&format!(
            "\nLeft out as a contact (heavy tail of the residual, largest on {joint}): t = {t0:.3} .. {t1:.3} s"
        ));
    }
    crate::io::atomic::write(std::path::Path::new(&a.out), th.to_toml(&header).as_bytes())
        .map_err(|e| CliError::Failure(format!("--out {}: {e}", a.out)))?;
    Ok(())
}
