//! `sensorless simulate`: run scenarios (the paper's Section 4 by default) and write their
//! outputs.

use super::{emit, CliError, CliResult};
use crate::scenario::output::{
    summary, write_estimator_toml, write_log, write_plots, write_timeseries,
};
use crate::scenario::{run::run as run_scenario, Scenario, ScenarioError, BUILTINS};
use clap::Args;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Arguments of `simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// A built-in scenario (`paper-mass`, `paper-force`, `paper-hybrid`, `paper` = all three) or a
    /// scenario TOML file.
    /// (Default `paper`; with `--urdf` and no scenario: the built-in scenario for any URDF.)
    pub scenario: Option<String>,
    /// A URDF: without SCENARIO, runs the built-in scenario for any arm (a joint-space excitation
    /// within the URDF's limits, a 3-D force at the deepest link, computed-torque control; its
    /// `scenario.toml` is written beside the outputs); with SCENARIO, replaces its `robot.urdf`.
    #[arg(long, value_name = "URDF")]
    pub urdf: Option<PathBuf>,
    /// Lock a moving joint at a value (repeatable), e.g. `--lock panda_finger_joint1=0`: as the
    /// scenario's `[robot] lock` table.
    #[arg(long = "lock", value_name = "JOINT=VALUE", allow_hyphen_values = true)]
    pub lock: Vec<String>,
    /// Output directory (default `out/<name>/`; for `paper`, `DIR/<name>/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override a scenario key, e.g. `--set sim.duration=5` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE", allow_hyphen_values = true)]
    pub set: Vec<String>,
    /// Also replay the run's log at cutoffs from 2 to 80 Hz (both filter orders) and write
    /// `cutoff_sweep.csv` and `cutoff_sweep.svg`: error against bandwidth, the truth known.
    #[arg(long)]
    pub cutoff_sweep: bool,
}

/// Runs one scenario into `dir`, returning a one-line summary.
fn run_one(sc: &Scenario, dir: &Path, sweep: bool) -> Result<String, CliError> {
    std::fs::create_dir_all(dir)
        .map_err(|e| CliError::Failure(format!("{}: cannot create: {e}", dir.display())))?;
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(1000),
        indicatif::ProgressDrawTarget::stderr(),
    );
    bar.set_message(sc.name.clone());
    let started = std::time::Instant::now();
    let tr = run_scenario(sc, |f| {
        if started.elapsed().as_secs_f64() > 1.0 {
            bar.set_position((f * 1000.0) as u64);
        }
    })
    .map_err(|e| {
        bar.finish_and_clear();
        match e {
            // a plant or controller fault, not bad input
            ScenarioError::Diverged { .. } => CliError::failure(e),
            e => CliError::input(e),
        }
    })?;
    bar.finish_and_clear();
    for w in &tr.warnings {
        eprintln!("warning: {w}");
    }
    let contact_window = contact_window(&tr);
    let steps = sc.hybrid.as_ref().map(|h| h.force_steps.as_slice());
    let sum = summary(&tr, sc.sim.duration, steps, contact_window);
    write_log(&tr, &dir.join("log.csv")).map_err(CliError::failure)?;
    write_timeseries(&tr, &dir.join("timeseries.csv")).map_err(CliError::failure)?;
    write_estimator_toml(&tr, &sc.urdf_path(), &dir.join("estimator.toml"))
        .map_err(CliError::failure)?;
    let plots = write_plots(&tr, dir).map_err(CliError::failure)?;
    let mut sum = sum;
    sum["plots"] = serde_json::json!(plots);
    if sweep {
        let model = sc.load_model().map_err(CliError::input)?;
        let window = tr
            .force_window
            .or(contact_window)
            .unwrap_or([0.0, sc.sim.duration]);
        let points =
            crate::scenario::sweep::cutoff_sweep(&tr, &model, window).map_err(CliError::input)?;
        crate::scenario::sweep::write_sweep(&points, &sc.name, dir).map_err(CliError::failure)?;
        let best = points
            .iter()
            .min_by(|a, b| a.relative_error.total_cmp(&b.relative_error));
        if let Some(b) = best {
            sum["cutoff_sweep_best"] = serde_json::json!({"cutoff_hz": b.cutoff_hz, "filter_order": b.order, "tau_ext_relative_rmse": b.relative_error});
        }
    }
    let text = serde_json::to_string_pretty(&sum).map_err(CliError::failure)?;
    std::fs::write(dir.join("summary.json"), text + "\n")
        .map_err(|e| CliError::Failure(e.to_string()))?;
    let mut line = format!(
        "{}: {:.2} s simulated in {:.3} s -> {}",
        sc.name,
        sc.sim.duration,
        tr.wall_time_s,
        dir.display()
    );
    if let Some(p) = sum["params"].as_array() {
        for v in p {
            line.push_str(&format!(
                "\n  {} true {} final {:.5}",
                v["name"].as_str().unwrap_or(""),
                v["true"],
                v["final"].as_f64().unwrap_or(f64::NAN)
            ));
        }
        if !p.is_empty() {
            line.push_str(&format!(
                "\n  param_settle_time_s {}",
                sum["param_settle_time_s"]
            ));
        }
    }
    if let Some(f) = sum.get("force") {
        line.push_str(&format!(
            "\n  force rmse {} N, tau_ext rmse {} N m",
            f["rmse_n"], f["tau_ext_rmse_nm"]
        ));
    }
    if let Some(h) = sum.get("hybrid") {
        line.push_str(&format!(
            "\n  hybrid: overshoot {} %, rise {} s, steady error {} N, position rmse {} m",
            h["overshoot_pct"], h["rise_time_s"], h["steady_error_n"], h["position_rmse_m"]
        ));
    }
    Ok(line)
}

/// Where contact acted (for scenarios whose force comes from the environment).
fn contact_window(tr: &crate::scenario::run::Trace) -> Option<[f64; 2]> {
    let first = tr.f_true.iter().position(|f| f.iter().any(|v| *v != 0.0))?;
    let last = tr
        .f_true
        .iter()
        .rposition(|f| f.iter().any(|v| *v != 0.0))?;
    Some([tr.t[first], tr.t[last]])
}

/// `--lock JOINT=VALUE` flags as a table.
fn parse_locks(locks: &[String]) -> Result<BTreeMap<String, f64>, CliError> {
    let mut out = BTreeMap::new();
    for l in locks {
        let (name, value) = l
            .split_once('=')
            .ok_or_else(|| CliError::Input(format!("--lock {l}: expected JOINT=VALUE")))?;
        let v: f64 = value
            .trim()
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| {
                CliError::Input(format!("--lock {l}: '{value}' is not a finite number"))
            })?;
        if out.insert(name.trim().to_string(), v).is_some() {
            return Err(CliError::Input(format!(
                "--lock {}: given twice",
                name.trim()
            )));
        }
    }
    Ok(out)
}

/// Applies `--urdf` (to a scenario file) and `--lock` to a loaded scenario.
fn with_overrides(
    mut sc: Scenario,
    urdf: Option<&Path>,
    locks: &BTreeMap<String, f64>,
) -> Scenario {
    if let Some(u) = urdf {
        let abs = std::fs::canonicalize(u).unwrap_or_else(|_| u.to_path_buf());
        sc.robot.urdf = abs.display().to_string();
    }
    for (k, v) in locks {
        sc.robot.lock.insert(k.clone(), *v);
    }
    sc
}

/// Runs `simulate`.
pub fn run_cmd(a: &SimulateArgs) -> CliResult {
    let started = std::time::Instant::now();
    let mut report = String::new();
    let locks = parse_locks(&a.lock)?;
    if let (None, Some(urdf)) = (&a.scenario, &a.urdf) {
        if !urdf.is_file() {
            return Err(CliError::Input(format!(
                "{}: no such URDF file",
                urdf.display()
            )));
        }
        let (sc, text) = Scenario::for_urdf(urdf, &locks, &a.set).map_err(CliError::input)?;
        let dir = a
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("out").join(&sc.name));
        report.push_str(&run_one(&sc, &dir, a.cutoff_sweep)?);
        std::fs::write(dir.join("scenario.toml"), text)
            .map_err(|e| CliError::Failure(format!("{}: cannot write: {e}", dir.display())))?;
        report.push_str(&format!(
            "\n  scenario written to {} (edit a copy and run `simulate` on it)",
            dir.join("scenario.toml").display()
        ));
        report.push('\n');
    } else if a.scenario.as_deref().unwrap_or("paper") == "paper" {
        let base = a.out.clone().unwrap_or_else(|| PathBuf::from("out"));
        for (name, _) in BUILTINS {
            let sc = Scenario::builtin(name, &a.set)
                .expect("built-in exists")
                .map_err(CliError::input)?;
            let sc = with_overrides(sc, a.urdf.as_deref(), &locks);
            report.push_str(&run_one(&sc, &base.join(name), a.cutoff_sweep)?);
            report.push('\n');
        }
    } else {
        let name = a.scenario.as_deref().unwrap_or("paper");
        let sc = match Scenario::builtin(name, &a.set) {
            Some(r) => r.map_err(CliError::input)?,
            None => {
                let p = Path::new(name);
                if !p.exists() {
                    return Err(CliError::Input(format!(
                        "{}: no such scenario file (built-ins: paper, {}; or --urdf FILE)",
                        name,
                        BUILTINS.iter().map(|b| b.0).collect::<Vec<_>>().join(", ")
                    )));
                }
                Scenario::from_path(p, &a.set).map_err(CliError::input)?
            }
        };
        let sc = with_overrides(sc, a.urdf.as_deref(), &locks);
        let dir = a
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("out").join(&sc.name));
        report.push_str(&run_one(&sc, &dir, a.cutoff_sweep)?);
        report.push('\n');
    }
    report.push_str(&format!(
        "total wall time {:.3} s\n",
        started.elapsed().as_secs_f64()
    ));
    emit(&report);
    Ok(())
}

/// Entry point used by the command table.
pub fn run(a: &SimulateArgs) -> CliResult {
    run_cmd(a)
}
