//! `sensorless simulate`: run scenarios (the paper's Section 4 by default) and write their
//! outputs.

use super::{emit, CliError, CliResult};
use crate::scenario::metrics::RunStats;
use crate::scenario::output::{summary, write_estimator_toml, write_plots, Outputs};
use crate::scenario::{run::record, Scenario, ScenarioError, BUILTINS};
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

/// The files a run of `simulate` writes into its folder (plus the figures `fig*.svg|png` and the
/// files an earlier run's `summary.json` lists): what a rerun removes before it writes, so that
/// no output of an earlier run (a `--cutoff-sweep`, a figure of another scenario) is left beside
/// the new ones. Other files in the folder are not touched.
const OUTPUT_FILES: [&str; 9] = [
    "log.csv",
    "timeseries.csv",
    "estimator.toml",
    "summary.json",
    "scenario.toml",
    "robot.urdf",
    "cutoff_sweep.csv",
    "cutoff_sweep.svg",
    "cutoff_sweep.png",
];

/// Removes what an earlier run wrote into `dir`; returns the names removed.
fn clear_previous_outputs(dir: &Path) -> Result<Vec<String>, CliError> {
    let mut names: Vec<String> = OUTPUT_FILES.iter().map(|s| s.to_string()).collect();
    if let Ok(text) = std::fs::read_to_string(dir.join("summary.json")) {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) {
            for key in ["files", "plots"] {
                for f in v[key].as_array().into_iter().flatten() {
                    if let Some(f) = f.as_str() {
                        // only plain names inside the folder
                        if Path::new(f).file_name().is_some_and(|n| n == f) {
                            names.push(f.to_string());
                        }
                    }
                }
            }
        }
    }
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.starts_with("fig") && (n.ends_with(".svg") || n.ends_with(".png")) {
                names.push(n);
            }
        }
    }
    names.sort();
    names.dedup();
    let mut removed = Vec::new();
    for n in names {
        let p = dir.join(&n);
        if p.is_file() {
            std::fs::remove_file(&p).map_err(|e| {
                CliError::Failure(format!(
                    "{}: cannot remove the earlier run's output: {e}",
                    p.display()
                ))
            })?;
            removed.push(n);
        }
    }
    Ok(removed)
}

/// A number for people: 4 significant digits (the files keep full precision).
fn human(v: &serde_json::Value) -> String {
    match v.as_f64() {
        None => "n/a".into(),
        Some(x) if x == 0.0 || !x.is_finite() => format!("{x}"),
        Some(x) => {
            let digits = (3 - x.abs().log10().floor() as i32).clamp(0, 12) as usize;
            format!("{x:.digits$}")
        }
    }
}

/// Runs one scenario into `dir`, returning a one-line summary. `scenario_text`: the scenario
/// file to write beside the outputs (the any-URDF built-in).
fn run_one(
    sc: &Scenario,
    dir: &Path,
    sweep: bool,
    scenario_text: Option<&str>,
) -> Result<String, CliError> {
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(1000),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg} [{bar:30}] {percent:>3}% elapsed {elapsed}, ETA {eta}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(format!("simulate {}", sc.name));
    // the rows stream into temporary files in the output folder as the run goes; a run that
    // fails removes them, and the folders it made
    let made = missing_ancestors(dir);
    if dir.exists() && !dir.is_dir() {
        return Err(CliError::Input(format!(
            "--out {}: exists and is not a folder (simulate writes a folder of files)",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| CliError::Failure(format!("{}: cannot create: {e}", dir.display())))?;
    let discard = |e: CliError| {
        for d in &made {
            let _ = std::fs::remove_dir(d); // only if empty: nothing of the user's goes
        }
        e
    };
    let sweep_model = if sweep {
        Some(sc.load_model().map_err(|e| discard(CliError::input(e)))?)
    } else {
        None
    };
    let steps = sc.hybrid.as_ref().map(|h| h.force_steps.as_slice());
    let mut outputs = Outputs::create(dir, sc.sim.duration, RunStats::new(steps, sweep_model))
        .map_err(|e| discard(CliError::failure(e)))?;
    let started = std::time::Instant::now();
    let result = record(sc, &mut outputs, |f| {
        if started.elapsed().as_secs_f64() > 1.0 {
            bar.set_position((f * 1000.0) as u64);
        }
    });
    bar.finish_and_clear();
    let info = match result {
        Ok(info) => info,
        Err(e) => {
            drop(outputs); // removes the temporary files
            return Err(discard(match e {
                // a plant or controller fault, or an output that cannot be written: not bad input
                ScenarioError::Diverged { .. } | ScenarioError::Write { .. } => {
                    CliError::failure(e)
                }
                e => CliError::input(e),
            }));
        }
    };
    for w in &info.warnings {
        eprintln!("warning: {w}");
    }
    let removed = clear_previous_outputs(dir)?;
    let stats = outputs.commit().map_err(CliError::failure)?;
    let mut written: Vec<String> = vec!["log.csv".into(), "timeseries.csv".into()];
    let sum = summary(&info, &stats, sc.sim.duration);
    // the URDF estimate needs: a built-in's embedded file beside the outputs, else the file's
    // normalised absolute path
    let urdf_ref = match sc.embedded_urdf_text() {
        Some(text) => {
            crate::scenario::output::write(&dir.join("robot.urdf"), text)
                .map_err(CliError::failure)?;
            written.push("robot.urdf".into());
            "robot.urdf".to_string()
        }
        None => {
            let p = sc.urdf_path();
            std::fs::canonicalize(&p).unwrap_or(p).display().to_string()
        }
    };
    write_estimator_toml(
        &info,
        &urdf_ref,
        &sc.robot.lock,
        &dir.join("estimator.toml"),
    )
    .map_err(CliError::failure)?;
    written.push("estimator.toml".into());
    if let Some(text) = scenario_text {
        crate::scenario::output::write(&dir.join("scenario.toml"), text)
            .map_err(CliError::failure)?;
        written.push("scenario.toml".into());
    }
    // file names inside `dir` (summary.json travels with its folder)
    let plots: Vec<String> = write_plots(&info, &stats, dir)
        .map_err(CliError::failure)?
        .iter()
        .map(|p| {
            Path::new(p)
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_else(|| p.clone())
        })
        .collect();
    written.extend(plots.iter().cloned());
    let mut sum = sum;
    sum["plots"] = serde_json::json!(plots);
    if let Some(points) = stats.sweep_points() {
        crate::scenario::sweep::write_sweep(&points, &sc.name, dir).map_err(CliError::failure)?;
        for f in ["cutoff_sweep.csv", "cutoff_sweep.svg", "cutoff_sweep.png"] {
            if dir.join(f).is_file() {
                written.push(f.into());
            }
        }
        let best = points
            .iter()
            .min_by(|a, b| a.relative_error.total_cmp(&b.relative_error));
        if let Some(b) = best {
            sum["cutoff_sweep_best"] = serde_json::json!({"cutoff_hz": b.cutoff_hz, "filter_order": b.order, "tau_ext_relative_rmse": b.relative_error});
        }
    }
    written.push("summary.json".into());
    sum["files"] = serde_json::json!(written);
    let text = serde_json::to_string_pretty(&sum).map_err(CliError::failure)?;
    crate::scenario::output::write(&dir.join("summary.json"), &(text + "\n"))
        .map_err(CliError::failure)?;
    let mut line = format!(
        "{}: {:.2} s simulated in {:.3} s -> {}\n  wrote {}",
        sc.name,
        sc.sim.duration,
        info.wall_time_s,
        dir.display(),
        written.join(", ")
    );
    let stale: Vec<&String> = removed.iter().filter(|r| !written.contains(r)).collect();
    if !stale.is_empty() {
        line.push_str(&format!(
            "\n  removed {} file(s) of an earlier run: {}",
            stale.len(),
            stale
                .iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if let Some(p) = sum["params"].as_array() {
        for v in p {
            line.push_str(&format!(
                "\n  {} true {} final {}",
                v["name"].as_str().unwrap_or(""),
                human(&v["true"]),
                human(&v["final"])
            ));
        }
        if !p.is_empty() {
            line.push_str(&format!(
                "\n  param_settle_time_s {}",
                human(&sum["param_settle_time_s"])
            ));
        }
    }
    if let Some(f) = sum.get("force") {
        line.push_str(&format!(
            "\n  force rmse {} N ({} % of its RMS), tau_ext rmse {} N m",
            human(&f["rmse_n"]),
            human(&serde_json::json!(f["relative_rmse"]
                .as_f64()
                .map(|r| 100.0 * r))),
            human(&f["tau_ext_rmse_nm"])
        ));
    }
    if let Some(h) = sum.get("hybrid") {
        line.push_str(&format!(
            "\n  hybrid: overshoot {} %, rise {} s, steady error {} N, position rmse {} m",
            human(&h["overshoot_pct"]),
            human(&h["rise_time_s"]),
            human(&h["steady_error_n"]),
            human(&h["position_rmse_m"])
        ));
    }
    Ok(line)
}

/// The folders `create_dir_all(dir)` would make, deepest first.
fn missing_ancestors(dir: &Path) -> Vec<PathBuf> {
    dir.ancestors()
        .take_while(|d| !d.as_os_str().is_empty() && !d.exists())
        .map(Path::to_path_buf)
        .collect()
}

/// `--lock JOINT=VALUE` flags as a table.
fn parse_locks(locks: &[String]) -> Result<BTreeMap<String, f64>, CliError> {
    let mut out = BTreeMap::new();
    for l in locks {
        let (name, v) = super::parse_lock(l)?;
        if out.contains_key(&name) {
            return Err(CliError::Input(format!("--lock {name}: given twice")));
        }
        out.insert(name, v);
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
        report.push_str(&run_one(&sc, &dir, a.cutoff_sweep, Some(&text))?);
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
            report.push_str(&run_one(&sc, &base.join(name), a.cutoff_sweep, None)?);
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
        report.push_str(&run_one(&sc, &dir, a.cutoff_sweep, None)?);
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
