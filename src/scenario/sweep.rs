//! Error against bandwidth: replays a run's measured log through the estimator at a range of
//! cutoffs and both filter orders, and measures τ̂_ext against the truth (issue #6: the
//! observers' filter is the noise/bandwidth knob).

use super::run::Trace;
use super::ScenarioError;
use crate::model::Model;
use crate::observer::Estimator;
use crate::plot::{plot_figure, FigureOptions, LineStyle, Panel, Series};
use std::fmt::Write as _;
use std::path::Path;

/// Cutoffs swept (Hz).
pub const CUTOFFS_HZ: [f64; 12] = [
    2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 14.0, 20.0, 28.0, 40.0, 56.0, 80.0,
];

/// One point of the sweep.
#[derive(Debug, Clone, Copy)]
pub struct SweepPoint {
    /// Cutoff (Hz).
    pub cutoff_hz: f64,
    /// Filter order.
    pub order: u32,
    /// RMS of τ̂_ext − τ_ext over RMS of τ_ext, over `window`.
    pub relative_error: f64,
}

/// Replays the trace's log at every cutoff of [`CUTOFFS_HZ`] and both orders.
///
/// # Errors
/// An estimator setting that does not work.
pub fn cutoff_sweep(
    tr: &Trace,
    model: &Model,
    window: [f64; 2],
) -> Result<Vec<SweepPoint>, ScenarioError> {
    let n = tr.joints.len();
    let mut out = Vec::new();
    for order in [1u32, 2] {
        for &hz in &CUTOFFS_HZ {
            let mut cfg = tr.estimator_config.clone();
            cfg.cutoff_hz = Some(hz);
            cfg.filter_order = Some(order);
            let mut est = Estimator::new(model, &cfg).map_err(|e| ScenarioError::Invalid {
                path: tr.name.clone(),
                field: "estimator".into(),
                reason: e.to_string(),
            })?;
            let (mut se, mut st) = (0.0, 0.0);
            for k in 0..tr.t.len() {
                let r = k * n..(k + 1) * n;
                let e = est
                    .step(
                        tr.t[k],
                        &tr.q_meas[r.clone()],
                        Some(&tr.dq_meas[r.clone()]),
                        &tr.tau[r.clone()],
                    )
                    .map_err(|e| ScenarioError::Invalid {
                        path: tr.name.clone(),
                        field: "log".into(),
                        reason: e.to_string(),
                    })?;
                if tr.t[k] >= window[0] && tr.t[k] <= window[1] {
                    for j in 0..n {
                        se += (e.tau_ext[j] - tr.tau_ext_true[k * n + j]).powi(2);
                        st += tr.tau_ext_true[k * n + j].powi(2);
                    }
                }
            }
            out.push(SweepPoint {
                cutoff_hz: hz,
                order,
                relative_error: (se / st.max(1e-300)).sqrt(),
            });
        }
    }
    Ok(out)
}

/// Writes `cutoff_sweep.csv` and `cutoff_sweep.svg` into `dir`.
///
/// # Errors
/// A file that cannot be written.
pub fn write_sweep(points: &[SweepPoint], name: &str, dir: &Path) -> Result<(), ScenarioError> {
    let mut csv = String::from("cutoff_hz,filter_order,tau_ext_relative_rmse\n");
    for p in points {
        let _ = writeln!(csv, "{},{},{}", p.cutoff_hz, p.order, p.relative_error);
    }
    let path = dir.join("cutoff_sweep.csv");
    crate::io::atomic::write(&path, csv.as_bytes()).map_err(|e| ScenarioError::Write {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let xs: Vec<Vec<f64>> = [1, 2]
        .iter()
        .map(|o| {
            points
                .iter()
                .filter(|p| p.order == *o)
                .map(|p| p.cutoff_hz)
                .collect()
        })
        .collect();
    let ys: Vec<Vec<f64>> = [1, 2]
        .iter()
        .map(|o| {
            points
                .iter()
                .filter(|p| p.order == *o)
                .map(|p| 100.0 * p.relative_error)
                .collect()
        })
        .collect();
    let series = vec![
        Series {
            label: "first-order Q".into(),
            x: &xs[0],
            y: &ys[0],
            style: LineStyle::Solid,
            color_index: 0,
        },
        Series {
            label: "second-order binomial Q".into(),
            x: &xs[1],
            y: &ys[1],
            style: LineStyle::Solid,
            color_index: 1,
        },
    ];
    let path = dir.join("cutoff_sweep.svg");
    plot_figure(
        &path,
        &format!("{name}: external-torque error against the observers' cutoff"),
        "cutoff [Hz] (log scale)",
        &[Panel {
            title: "relative RMS error of tau_ext".into(),
            y_label: "error [%]".into(),
            series,
        }],
        &FigureOptions {
            x_log: true,
            ..FigureOptions::default()
        },
    )
    .map_err(|e| ScenarioError::Write {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}
