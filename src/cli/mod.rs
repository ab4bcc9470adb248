//! The command-line interface (`sensorless inspect | eval | estimate | identify | simulate |
//! bench`), as `../shared/interfaces.md` fixes it. The binary only calls [`main`]; each command
//! lives in its own file and uses the library's public API.
//!
//! Exit codes: 0 success, 2 bad usage or bad input (the message names the file and the element,
//! row or column at fault), 1 anything else.

/// Writes one line to stderr, like `eprintln!`, but never panics: with stderr gone (`2>/dev/full`,
/// a closed terminal) the line is dropped and the command goes on.
macro_rules! note {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr().lock(), $($arg)*);
    }};
}

mod bench;
mod calibrate;
mod check;
mod contacts;
mod estimate;
mod eval;
mod excite;
mod fit_checks;
mod help;
mod identify;
mod inspect;
mod log_checks;
mod log_input;
mod simulate;

pub use bench::thread_cpu_seconds;

use crate::model::{BuildOptions, Model};
use clap::{Args, Parser, Subcommand};
use nalgebra::Vector3;
use std::process::ExitCode;

/// An error of a command, with its exit code.
#[derive(Debug)]
pub enum CliError {
    /// Bad usage or bad input: exit code 2.
    Input(String),
    /// Anything else: exit code 1.
    Failure(String),
}

impl CliError {
    /// A bad-input error from anything displayable.
    pub fn input(e: impl std::fmt::Display) -> Self {
        CliError::Input(e.to_string())
    }

    /// A runtime failure from anything displayable.
    pub fn failure(e: impl std::fmt::Display) -> Self {
        CliError::Failure(e.to_string())
    }
}

impl From<crate::io::atomic::AtomicError> for CliError {
    fn from(e: crate::io::atomic::AtomicError) -> Self {
        match e {
            crate::io::atomic::AtomicError::SameFile { .. } => CliError::input(e),
            _ => CliError::failure(e),
        }
    }
}

/// Result of a command.
pub type CliResult = Result<(), CliError>;

#[derive(Parser, Debug)]
#[command(
    name = "sensorless",
    version,
    about = "Sensorless force estimation and control for robot arms, from URDF and joint logs"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Summarise a URDF model: joints, links, masses, frames, base parameters.
    Inspect(inspect::InspectArgs),
    /// Evaluate the dynamics at one state: τ, M, g, c, friction, frame pose, Jacobian, regressor.
    Eval(eval::EvalArgs),
    /// Estimate external torques and forces from a joint log (CSV) or a ROS 2 bag, causally.
    #[command(after_long_help = help::ESTIMATE)]
    Estimate(Box<estimate::EstimateArgs>),
    /// Contact and collision thresholds per joint from a contact-free log (TOML).
    Calibrate(calibrate::CalibrateArgs),
    /// Fit masses, friction or base parameters to a contact-free window of a joint log.
    Identify(identify::IdentifyArgs),
    /// Design an exciting trajectory for identification (Fourier series, 1 kHz CSV).
    Excite(excite::ExciteArgs),
    /// Run a scenario (the paper's Figs. 6-9 by default) and write logs, summary and plots.
    #[command(after_long_help = help::SIMULATE)]
    Simulate(simulate::SimulateArgs),
    /// Time the hot paths (median ns per call).
    Bench(bench::BenchArgs),
    /// Check the model's identities (regressor, mass matrix, ABA, Jacobians) on a URDF.
    Check(check::CheckArgs),
}

/// Options shared by every command that reads a URDF.
#[derive(Args, Debug, Clone, Default)]
pub struct ModelArgs {
    /// Lock a moving joint at a value (repeatable), e.g. `--lock panda_finger_joint1=0`.
    #[arg(long = "lock", value_name = "JOINT=VALUE", allow_hyphen_values = true)]
    pub lock: Vec<String>,
    /// Gravity vector in the root frame (m/s²).
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub gravity: Option<String>,
    /// Remove joint friction from the model (its terms and regressor columns).
    #[arg(long)]
    pub no_friction: bool,
    /// Treat non-physical inertias as errors instead of warnings.
    #[arg(long)]
    pub strict: bool,
    /// Where `package://NAME/...` mesh URIs point (repeatable); `ROS_PACKAGE_PATH` is searched
    /// after these.
    #[arg(long = "package-path", value_name = "NAME=DIR")]
    pub package_path: Vec<String>,
}

/// One `--lock JOINT=VALUE` flag: the joint's name and a finite value.
pub(crate) fn parse_lock(l: &str) -> Result<(String, f64), CliError> {
    let (name, value) = l
        .split_once('=')
        .ok_or_else(|| CliError::Input(format!("--lock {l}: expected JOINT=VALUE")))?;
    let v: f64 = value
        .trim()
        .parse()
        .ok()
        .filter(|v: &f64| v.is_finite())
        .ok_or_else(|| CliError::Input(format!("--lock {l}: '{value}' is not a finite number")))?;
    Ok((name.trim().to_string(), v))
}

impl ModelArgs {
    /// The build options these flags describe.
    pub fn build_options(&self) -> Result<BuildOptions, CliError> {
        let mut opts = BuildOptions {
            friction: !self.no_friction,
            strict: self.strict,
            ..Default::default()
        };
        for l in &self.lock {
            let (name, v) = parse_lock(l)?;
            if let Some((_, before)) = opts.locks.iter().find(|(n, _)| *n == name) {
                if *before != v {
                    return Err(CliError::Input(format!(
                        "--lock {name}: given twice, as {before} and {v}: lock each joint once"
                    )));
                }
                continue;
            }
            opts.locks.push((name, v));
        }
        if let Some(g) = &self.gravity {
            let v = parse_vector(g, "--gravity")?;
            if v.len() != 3 {
                return Err(CliError::Input(format!(
                    "--gravity {g}: expected 3 numbers X,Y,Z"
                )));
            }
            opts.gravity = Vector3::new(v[0], v[1], v[2]);
        }
        Ok(opts)
    }

    /// Where `package://` URIs point: the `--package-path` pairs, then `ROS_PACKAGE_PATH`.
    pub fn package_paths(&self) -> Result<crate::geometry::PackagePaths, CliError> {
        let mut named = Vec::new();
        for p in &self.package_path {
            match p.split_once('=') {
                Some((name, dir)) if !name.trim().is_empty() && !dir.trim().is_empty() => named
                    .push((
                        name.trim().to_string(),
                        std::path::PathBuf::from(dir.trim()),
                    )),
                _ => {
                    return Err(CliError::Input(format!(
                        "--package-path {p}: expected NAME=DIR"
                    )))
                }
            }
        }
        Ok(crate::geometry::PackagePaths::from_env(named))
    }

    /// Loads the model at `path` with these options, printing its warnings on stderr; a robot
    /// with no moving joint is refused (every command but `inspect` needs one).
    pub fn load(&self, path: &str) -> Result<Model, CliError> {
        let model = self.load_any(path)?;
        if model.dof() == 0 {
            return Err(CliError::Input(format!(
                "{path}: robot has no moving joint (revolute, continuous or prismatic): this command needs one (`inspect` shows such a robot)"
            )));
        }
        Ok(model)
    }

    /// [`ModelArgs::load`], accepting a robot with no moving joint (for `inspect`).
    pub fn load_any(&self, path: &str) -> Result<Model, CliError> {
        let opts = self.build_options()?;
        let model = Model::from_urdf_file(path, &opts).map_err(CliError::input)?;
        for w in &model.warnings {
            note!("warning: {w}");
        }
        Ok(model)
    }
}

/// Parses a comma-separated list of finite numbers (`-0.3,0.5`).
pub fn parse_vector(text: &str, what: &str) -> Result<Vec<f64>, CliError> {
    text.split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    CliError::Input(format!(
                        "{what} {text}: '{}' is not a finite number",
                        t.trim()
                    ))
                })
        })
        .collect()
}

/// Parses a vector option that must have `n` entries (one per coordinate), naming the joints.
pub fn parse_joint_vector(
    text: Option<&str>,
    what: &str,
    model: &Model,
) -> Result<Vec<f64>, CliError> {
    let n = model.dof();
    match text {
        None => Ok(vec![0.0; n]),
        Some(t) => {
            let v = parse_vector(t, what)?;
            if v.len() != n {
                return Err(CliError::Input(format!(
                    "{what} {t}: expected {n} values (joints {}), got {}",
                    model.coord_names().join(", "),
                    v.len()
                )));
            }
            Ok(v)
        }
    }
}

/// Refuses outputs that are one of the inputs (the same file, through symlinks and hard links
/// too) or the same file as another output. Each entry is `(flag, path if given)`.
pub(crate) fn check_outputs(
    outputs: &[(&str, Option<&str>)],
    inputs: &[(&str, Option<&str>)],
) -> CliResult {
    use crate::io::atomic::{ensure_not_input, same_file};
    use std::path::Path;
    let inputs: Vec<(&str, &Path)> = inputs
        .iter()
        .filter_map(|(f, p)| p.map(|p| (*f, Path::new(p))))
        .collect();
    let outputs: Vec<(&str, &str)> = outputs
        .iter()
        .filter_map(|(f, p)| p.map(|p| (*f, p)))
        .collect();
    for (k, (flag, out)) in outputs.iter().enumerate() {
        ensure_not_input(Path::new(out), flag, &inputs).map_err(CliError::input)?;
        for (flag2, out2) in &outputs[..k] {
            if out == out2 || same_file(Path::new(out), Path::new(out2)) {
                return Err(CliError::Input(format!(
                    "{flag} {out}: is the same file as {flag2} {out2}: give each output its own file"
                )));
            }
        }
    }
    Ok(())
}

/// Runs the command line; returns the process exit code.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let printed = e.print();
            if e.use_stderr() {
                return ExitCode::from(2);
            }
            // `--help` / `--version` on stdout: a full disk fails them like any other output
            return match printed {
                Err(err) if err.kind() != std::io::ErrorKind::BrokenPipe => {
                    note!("error: <stdout>: cannot write: {err}");
                    ExitCode::from(1)
                }
                _ => ExitCode::SUCCESS,
            };
        }
    };
    let result = match cli.command {
        Command::Inspect(a) => inspect::run(&a),
        Command::Eval(a) => eval::run(&a),
        Command::Estimate(a) => estimate::run(&a),
        Command::Identify(a) => identify::run(&a),
        Command::Excite(a) => excite::run(&a),
        Command::Calibrate(a) => calibrate::run(&a),
        Command::Simulate(a) => simulate::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Check(a) => check::run(&a),
    };
    // a stdout that could not be written (`> /dev/full`) fails the command, whichever wrote it
    let result = result.and_then(|()| match STDOUT_ERROR.lock().map(|mut e| e.take()) {
        Ok(Some(e)) => Err(CliError::Failure(format!("<stdout>: cannot write: {e}"))),
        _ => Ok(()),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError::Input(m)) => {
            note!("error: {m}");
            ExitCode::from(2)
        }
        Err(CliError::Failure(m)) => {
            note!("error: {m}");
            ExitCode::from(1)
        }
    }
}

/// The first error writing stdout, other than a closed pipe; [`main`] turns it into exit 1.
static STDOUT_ERROR: std::sync::Mutex<Option<std::io::Error>> = std::sync::Mutex::new(None);

/// Writes a JSON value to stdout, pretty-printed.
pub(crate) fn print_json(v: &serde_json::Value) -> CliResult {
    let mut s = serde_json::to_string_pretty(v).map_err(CliError::failure)?;
    s.push('\n');
    emit(&s);
    Ok(())
}

/// Writes text to stdout. A closed pipe (`| head`) ends the output quietly; any other failure
/// (`> /dev/full`) is recorded and makes the command exit 1 with a message (see [`main`]).
pub(crate) fn emit(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_all(text.as_bytes()).and_then(|_| out.flush()) {
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            if let Ok(mut slot) = STDOUT_ERROR.lock() {
                slot.get_or_insert(e);
            }
        }
    }
}

/// A matrix as a JSON array of rows.
pub(crate) fn matrix_json(m: &nalgebra::DMatrix<f64>) -> serde_json::Value {
    serde_json::Value::Array(
        (0..m.nrows())
            .map(|r| serde_json::json!(m.row(r).iter().cloned().collect::<Vec<f64>>()))
            .collect(),
    )
}
