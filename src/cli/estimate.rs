//! `sensorless estimate`: the sensorless force estimator ([`crate::observer::Estimator`]) run
//! causally over a joint log, one output row per input row, as interfaces.md fixes it.
//!
//! Settings come from, in increasing precedence: the estimator's defaults, `--config FILE` (its
//! `[estimator]` table), `--fit FILE` (values fitted by `identify --json`), and the flags.
//! With `--log -` the log is read from stdin and every output row is written and flushed as soon
//! as it is computed; the bytes are the same as in file mode.
//!
//! Output columns: `t`, `fx, fy, fz` (`mx, my, mz` with `--wrench`), `tau_ext.<joint>` per
//! coordinate, `param.<name>` per adapted parameter, `sigma_min` (smallest singular value of the
//! frame Jacobian used), `contact` and `learning` (0/1), `cutoff_hz`.

mod folder;
mod uncertainty;

pub(crate) use uncertainty::free_motion_levels;

use super::{check_outputs, parse_vector, CliError, CliResult, ModelArgs};
use crate::dynamics::params::build_param_map;
use crate::io::atomic::{self, AtomicFile};
use crate::io::joint_log::{csv_record, RoundTrip, Sample};
use crate::io::log_source::LogSource;
use crate::model::Model;
use crate::observer::adapt::Method;
use crate::observer::align::ChannelDelay;
use crate::observer::identify::FitFile;
use crate::observer::{EstimateError, Estimator, EstimatorConfig, LearnUntil, ObserverKind};
use clap::{Args, ValueEnum};
use std::io::{BufWriter, Write};
use std::path::Path;

/// `--observer`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ObserverArg {
    /// The paper's disturbance observer + observer estimator.
    Dob,
    /// The generalized-momentum observer.
    Momentum,
}

/// `--method`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// Recursive least squares.
    Rls,
    /// The paper's gradient law (eq. 17).
    Gradient,
}

/// Arguments of `estimate`.
#[derive(Args, Debug, Clone)]
pub struct EstimateArgs {
    /// The URDF file (the nominal model).
    #[arg(long)]
    pub urdf: String,
    /// The joint log: a CSV file (`-` reads stdin row by row and writes each row as it is
    /// computed), a ROS 2 bag (`run.mcap`, `run.db3` or the bag's folder: its
    /// sensor_msgs/msg/JointState on --topic, joints matched by name), or a folder of `*.csv`
    /// logs, run in parallel into `--out OUTDIR/<stem>.csv`.
    #[arg(long)]
    pub log: String,
    /// Frame (URDF link) of the force estimate (default: the deepest link).
    #[arg(long)]
    pub frame: Option<String>,
    /// Output CSV (default: stdout); a name ending in `.mcap` writes an MCAP bag instead:
    /// geometry_msgs/msg/WrenchStamped on /sensorless/wrench (at the frame, in its axes) and
    /// τ̂_ext as sensor_msgs/msg/JointState effort on /sensorless/tau_ext.
    #[arg(long)]
    pub out: Option<String>,
    /// `dob` (default): disturbance observer + observer estimator; `momentum`: the
    /// generalized-momentum observer.
    #[arg(long, value_enum)]
    pub observer: Option<ObserverArg>,
    /// Parameters to adapt: masses, inertial, friction, base, armature or parameter names, comma-separated.
    #[arg(long, value_name = "MAP[,MAP]", value_delimiter = ',')]
    pub adapt: Vec<String>,
    /// Adaptation law: `rls` (default) or `gradient` (the paper's eq. 17).
    #[arg(long, value_enum)]
    pub method: Option<MethodArg>,
    /// Adapt for t < T, frozen after; `auto`: while no contact is detected.
    #[arg(long, value_name = "T|auto", allow_hyphen_values = true)]
    pub learn_until: Option<String>,
    /// Cutoff of the observers' low-pass (Hz); default: chosen from the data.
    #[arg(long, value_name = "HZ", allow_negative_numbers = true)]
    pub cutoff_hz: Option<f64>,
    /// Order of the observers' low-pass: 1 or 2.
    #[arg(long, value_name = "1|2")]
    pub filter_order: Option<u32>,
    /// Estimate the 6-D wrench (fx, fy, fz, mx, my, mz) instead of the point force.
    #[arg(long)]
    pub wrench: bool,
    /// A known load rigidly attached at the frame: MASS or MASS,CX,CY,CZ (COM in frame axes).
    #[arg(long, value_name = "MASS[,CX,CY,CZ]", allow_hyphen_values = true)]
    pub payload: Option<String>,
    /// Start from parameters fitted by `identify --json`.
    #[arg(long, value_name = "FILE")]
    pub fit: Option<String>,
    /// Delay of the torque behind q, q̇ (s; negative: the kinematics lag), applied causally
    /// (default: the delay `identify` fitted with, from `--fit`, else 0).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub delay: Option<f64>,
    /// Estimator settings from a TOML file's `[estimator]` table (flags override it).
    #[arg(long, value_name = "FILE")]
    pub config: Option<String>,
    /// Gain γ of the gradient law (1/s).
    #[arg(long, allow_negative_numbers = true)]
    pub gamma: Option<f64>,
    /// RLS forgetting factor per millisecond, in [0.9, 1] (1 = none).
    #[arg(long, allow_negative_numbers = true)]
    pub forgetting: Option<f64>,
    /// Also plot τ̂_ext per joint and the force over time into this file: PNG when its name ends
    /// in `.png`, else SVG.
    #[arg(long, value_name = "FILE.svg|FILE.png")]
    pub plot: Option<String>,
    /// Print on stderr the RMS of τ̂_ext (all joints) and of ‖f̂‖ (where σ_min ≥ 0.1 m) over
    /// t ≥ T: in free motion, the estimator's error.
    #[arg(long, value_name = "T", allow_hyphen_values = true)]
    pub rms_from: Option<f64>,
    /// Collision handling: adds the columns `collision` (0/1/2), `contact_link`, `contact.x/y/z`,
    /// `contact_fx/fy/fz`, `contact_residual`, `contact_candidates`, `contact_spread`.
    #[arg(long)]
    pub contacts: bool,
    /// Thresholds of `--contacts` (written by `calibrate`); default: learnt from the log's
    /// first second of motion.
    #[arg(long, value_name = "FILE", requires = "contacts")]
    pub thresholds: Option<String>,
    /// Temporal filter of the contact localization.
    #[arg(long, value_enum, requires = "contacts")]
    pub contact_filter: Option<super::contacts::ContactFilterArg>,
    #[command(flatten)]
    pub input: super::log_input::LogInputArgs,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Reads `--config FILE`: its `[estimator]` table (or, without one, the whole file) as an
/// [`EstimatorConfig`].
pub(super) fn read_config(path: &str) -> Result<(EstimatorConfig, bool), CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::Input(format!("{path}: cannot read: {e}")))?;
    let table: toml::Table = text
        .parse()
        .map_err(|e| CliError::Input(format!("{path}: invalid TOML: {e}")))?;
    if table.contains_key("estimator") {
        // a table spelt almost like `[estimator]` beside it is a typo whose settings would be lost
        for (key, v) in &table {
            if key != "estimator"
                && v.is_table()
                && crate::error::edit_distance(key, "estimator") <= 3
            {
                return Err(CliError::Input(format!(
                    "{path}: table [{key}]: not a table the estimator reads (did you mean [estimator]? its settings would be ignored)"
                )));
            }
        }
    }
    let (value, what) = match table.get("estimator") {
        Some(v) => (v.clone(), "[estimator]"),
        None => (toml::Value::Table(table.clone()), "the file"),
    };
    let learn_until_set = value
        .as_table()
        .is_some_and(|t| t.contains_key("learn_until"));
    let cfg: EstimatorConfig = value.try_into().map_err(|e| {
        CliError::Input(format!(
            "{path}: {what}: {} (expected the estimator settings, as `simulate` writes them in estimator.toml)",
            e.to_string().trim()
        ))
    })?;
    // a NaN cutoff or a negative gain is refused here, naming the file, not as a later
    // non-finite estimate
    cfg.validate()
        .map_err(|e| CliError::Input(format!("{path}: {what}: {e}")))?;
    Ok((cfg, learn_until_set))
}

/// Reads the `--fit` file (the JSON of `identify --json`).
fn read_fit(path: &str) -> Result<FitFile, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::Input(format!("--fit {path}: cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| {
        CliError::Input(format!(
            "--fit {path}: {e} (expected the JSON of `identify --json`)"
        ))
    })
}

/// Applies `--fit FILE`: fitted values of adapted parameters become their initial values; the
/// others correct the model. Base-parameter fits (no URDF can hold them) are adapted from their
/// fitted values with learning frozen, unless `--adapt`/`--learn-until` say otherwise.
fn apply_fit(
    model: Model,
    cfg: &mut EstimatorConfig,
    path: &str,
    learn_until_set: bool,
) -> Result<Model, CliError> {
    apply_fit_file(model, cfg, &read_fit(path)?, path, learn_until_set)
}

/// [`apply_fit`] on a fit already read (`path` names it in messages): also what `identify`
/// runs to calibrate the sd of the fit it writes ([`uncertainty::free_motion_levels`]).
fn apply_fit_file(
    model: Model,
    cfg: &mut EstimatorConfig,
    fit: &FitFile,
    path: &str,
    learn_until_set: bool,
) -> Result<Model, CliError> {
    // the fit's friction model (offset, asymmetry, Stribeck terms get their slots in π)
    let mut model = fit
        .model_for(&model)
        .map_err(|e| CliError::Input(format!("--fit {path}: {e}")))?;
    // a load fitted by `identify --payload-at`, added at its frame
    if let Some(p) = &fit.payload {
        let frame = model
            .frame_id(&p.frame)
            .map_err(|e| CliError::Input(format!("--fit {path}: payload: {e}")))?;
        model = model
            .with_payload(frame, &p.values())
            .map_err(|e| CliError::Input(format!("--fit {path}: {e}")))?;
    }
    let is_base = |name: &str| name.starts_with("base.");
    let has_base =
        fit.map.iter().any(|m| m == "base") || fit.params.iter().any(|p| is_base(&p.name));
    if has_base && cfg.adapt.is_empty() {
        cfg.adapt = fit.map.clone();
        if !learn_until_set {
            cfg.learn_until = Some(LearnUntil::Time(0.0));
        }
    }
    let bad = |e: EstimateError| CliError::Input(format!("--fit {path}: {e}"));
    let adapted = build_param_map(&model, &cfg.adapt).map_err(|e| bad(e.into()))?;
    let mut rest = Vec::new();
    for p in &fit.params {
        if !p.value.is_finite() || p.value.abs() > 1e9 {
            return Err(CliError::Input(format!(
                "--fit {path}: parameter '{}' = {} is out of range (finite, |value| <= 1e9)",
                p.name, p.value
            )));
        }
        if p.name.ends_with(".mass") && p.value < 0.0 {
            return Err(CliError::Input(format!(
                "--fit {path}: parameter '{}' = {}: a mass cannot be negative",
                p.name, p.value
            )));
        }
        if let Some(j) = adapted.names.iter().position(|n| *n == p.name) {
            let now = adapted.nominal[j];
            if is_base(&p.name) && (now - p.nominal).abs() > 1e-6 * now.abs().max(1.0) {
                note!(
                    "warning: --fit {path}: '{}' has nominal {} in the fit but {} with this URDF: the fit was made on another model",
                    p.name, p.nominal, now
                );
            }
            cfg.initial.insert(p.name.clone(), p.value);
        } else if is_base(&p.name) {
            return Err(CliError::Input(format!(
                "--fit {path}: '{}' is a base-parameter combination, which only the estimator can hold: adapt it (`--adapt base`, or no --adapt)",
                p.name
            )));
        } else {
            rest.push(p);
        }
    }
    if rest.is_empty() {
        return Ok(model);
    }
    let maps: Vec<String> = fit.map.iter().filter(|m| *m != "base").cloned().collect();
    let map = build_param_map(&model, &maps).map_err(|e| bad(e.into()))?;
    let mut theta = map.nominal.clone();
    for p in rest {
        let j = map.names.iter().position(|n| *n == p.name).ok_or_else(|| {
            CliError::Input(format!(
                "--fit {path}: '{}' is not a parameter of {} (its map {} has {})",
                p.name,
                model.file,
                maps.join(","),
                map.names.join(", ")
            ))
        })?;
        theta[j] = p.value;
    }
    let mut pi = model.params();
    map.to_full(theta.as_slice(), &mut pi);
    Ok(model.with_params(&pi))
}

/// Parses `--learn-until T|auto`.
fn parse_learn_until(text: &str) -> Result<LearnUntil, CliError> {
    let t = text.trim();
    if t.eq_ignore_ascii_case("auto") {
        return Ok(LearnUntil::Keyword("auto".into()));
    }
    t.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .map(LearnUntil::Time)
        .ok_or_else(|| {
            CliError::Input(format!(
                "--learn-until {text}: expected a time in s or 'auto'"
            ))
        })
}

/// Where the rows go: a file is written beside its destination and renamed into place only
/// when the run completes ([`AtomicFile`]).
enum Sink {
    File(AtomicFile),
    Stdout(BufWriter<std::io::StdoutLock<'static>>),
    /// `--out x.mcap`: the rows go into the bag, not into a CSV.
    Discard(std::io::Sink),
}

impl Sink {
    fn writer(&mut self) -> &mut dyn Write {
        match self {
            Sink::File(w) => w,
            Sink::Stdout(w) => w,
            Sink::Discard(w) => w,
        }
    }
}

/// A write error: a closed pipe ends the run quietly, anything else is a failure.
enum WriteEnd {
    Closed,
    Failed(CliError),
}

fn write_err(e: std::io::Error, out: &str) -> WriteEnd {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        WriteEnd::Closed
    } else {
        WriteEnd::Failed(CliError::Failure(format!("{out}: cannot write: {e}")))
    }
}

/// Runs `estimate`.
pub fn run(a: &EstimateArgs) -> CliResult {
    // a bag's folder (metadata.yaml beside its files) is one log, not a folder of logs
    if Path::new(&a.log).is_dir()
        && crate::io::bag::bag_kind(Path::new(&a.log)) != Some(crate::io::bag::BagKind::Folder)
    {
        return folder::run_folder(a);
    }
    check_outputs(
        &[("--out", a.out.as_deref()), ("--plot", a.plot.as_deref())],
        &[
            ("--log", Some(a.log.as_str())),
            ("--urdf", Some(a.urdf.as_str())),
            ("--config", a.config.as_deref()),
            ("--fit", a.fit.as_deref()),
        ],
    )?;
    if a.contacts && is_mcap(a.out.as_deref()) {
        return Err(CliError::Input(format!(
            "--contacts with --out {}: the contact columns have no place in the MCAP output (WrenchStamped and JointState); write a CSV",
            a.out.as_deref().unwrap_or_default()
        )));
    }
    let model = a.model.load(&a.urdf)?;
    let (mut cfg, mut learn_until_set) = match &a.config {
        Some(p) => read_config(p)?,
        None => (EstimatorConfig::default(), false),
    };
    if let Some(f) = &a.frame {
        cfg.frame = Some(f.clone());
    }
    if let Some(o) = a.observer {
        cfg.observer = match o {
            ObserverArg::Dob => ObserverKind::Dob,
            ObserverArg::Momentum => ObserverKind::Momentum,
        };
    }
    let adapt: Vec<String> = a
        .adapt
        .iter()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect();
    if !adapt.is_empty() {
        cfg.adapt = adapt;
    }
    if let Some(m) = a.method {
        cfg.method = match m {
            MethodArg::Rls => Method::Rls,
            MethodArg::Gradient => Method::Gradient,
        };
    }
    if let Some(l) = &a.learn_until {
        cfg.learn_until = Some(parse_learn_until(l)?);
        learn_until_set = true;
    }
    if let Some(c) = a.cutoff_hz {
        if !(c.is_finite() && c > 0.0) {
            return Err(CliError::Input(format!(
                "--cutoff-hz {c}: expected a positive frequency"
            )));
        }
        cfg.cutoff_hz = Some(c);
    }
    if let Some(o) = a.filter_order {
        if !(o == 1 || o == 2) {
            return Err(CliError::Input(format!(
                "--filter-order {o}: expected 1 or 2"
            )));
        }
        cfg.filter_order = Some(o);
    }
    if a.wrench {
        cfg.wrench = true;
    }
    if let Some(p) = &a.payload {
        let v = parse_vector(p, "--payload")?;
        if !(v.len() == 1 || v.len() == 4) || v[0] < 0.0 {
            return Err(CliError::Input(format!(
                "--payload {p}: expected MASS or MASS,CX,CY,CZ with MASS >= 0"
            )));
        }
        if v[0] > 1e4 || v[1..].iter().any(|c| c.abs() > 100.0) {
            return Err(CliError::Input(format!(
                "--payload {p}: out of range: MASS at most 1e4 kg, each COM coordinate within 100 m of the frame"
            )));
        }
        cfg.payload = Some(v);
    }
    if let Some(g) = a.gamma {
        if !(g.is_finite() && g > 0.0 && g <= 1e12) {
            return Err(CliError::Input(format!(
                "--gamma {g}: expected a positive gain (1/s), at most 1e12"
            )));
        }
        cfg.gamma = g;
    }
    if let Some(f) = a.forgetting {
        // per millisecond: 0.9 already forgets 1 - 0.9^1000 of the past within a second
        if !(f.is_finite() && (0.9..=1.0).contains(&f)) {
            return Err(CliError::Input(format!(
                "--forgetting {f}: expected a factor per millisecond in [0.9, 1] (1 = no forgetting)"
            )));
        }
        cfg.forgetting = f;
    }
    if let Some(t) = a.rms_from {
        if !t.is_finite() {
            return Err(CliError::Input(format!(
                "--rms-from {t}: expected a finite time in s"
            )));
        }
    }
    let model = match &a.fit {
        Some(path) => apply_fit(model, &mut cfg, path, learn_until_set)?,
        None => model,
    };
    let delay = channel_delay(a)?;
    let mut est = Estimator::new(&model, &cfg).map_err(|e| CliError::Input(e.to_string()))?;
    let frame = &est.model().frames()[est.frame()].name;
    let how = match (&a.frame, &cfg.frame) {
        (Some(_), _) => "--frame",
        (None, Some(_)) => "from --config",
        (None, None) => "the default, the deepest link; --frame NAME for another",
    };
    note!("estimate: force at frame '{frame}' ({how})");
    let mut contacts = match a.contacts {
        true => Some(super::contacts::ContactRun::new(
            &model,
            &a.model,
            a.thresholds.as_deref(),
            a.contact_filter,
            cfg.cutoff_hz,
            a.plot.is_some(),
        )?),
        false => None,
    };
    let joints = model.coord_names();
    let reader = a.input.open(&a.log, &joints)?;
    run_loop(a, &mut est, &cfg, reader, contacts.as_mut(), delay)
}

/// `--delay S`, or the delay the `--fit` file was fitted with.
fn channel_delay(a: &EstimateArgs) -> Result<ChannelDelay, CliError> {
    #[derive(serde::Deserialize)]
    struct FitDelay {
        #[serde(default)]
        delay_s: f64,
    }
    let delay = match (a.delay, &a.fit) {
        (Some(d), _) => d,
        (None, Some(path)) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| CliError::Input(format!("--fit {path}: cannot read: {e}")))?;
            let d = serde_json::from_str::<FitDelay>(&text)
                .map(|f| f.delay_s)
                .unwrap_or(0.0);
            if d != 0.0 {
                note!(
                    "estimate: delay {:+.1} ms of tau behind q, dq, from --fit {path}",
                    1e3 * d
                );
            }
            d
        }
        (None, None) => 0.0,
    };
    if !(delay.is_finite() && delay.abs() <= 1.0) {
        return Err(CliError::Input(format!(
            "--delay {delay}: expected a delay in s within ±1"
        )));
    }
    Ok(ChannelDelay::new(delay))
}

/// The header of the output CSV.
fn header(est: &Estimator, wrench: bool) -> String {
    let mut fields: Vec<String> = ["t", "fx", "fy", "fz"].map(String::from).to_vec();
    if wrench {
        fields.extend(["mx", "my", "mz"].map(String::from));
    }
    for c in &est.model().coords {
        fields.push(format!("tau_ext.{}", c.name));
    }
    for p in est.param_names() {
        fields.push(format!("param.{p}"));
    }
    fields.extend(["sigma_min", "contact", "learning", "cutoff_hz"].map(String::from));
    // a joint or link name with a comma, quote or newline is quoted: the header stays as wide
    // as the rows
    csv_record(&fields)
}

fn report_cutoff(est: &Estimator, cfg: &EstimatorConfig, samples: u64) {
    let (hz, order, sigma) = est.bandwidth();
    note!(
        "estimate: cutoff {hz} Hz, filter order {}, chosen from the measured velocity noise {sigma:.3e} (rad/s or m/s, largest over joints) over the first {} samples",
        order.number(),
        samples.min(cfg.warmup_samples as u64)
    );
}

/// Whether `--out` names an MCAP output.
fn is_mcap(out: Option<&str>) -> bool {
    out.is_some_and(|p| {
        Path::new(p)
            .extension()
            .is_some_and(|x| x.eq_ignore_ascii_case("mcap"))
    })
}

fn run_loop(
    a: &EstimateArgs,
    est: &mut Estimator,
    cfg: &EstimatorConfig,
    mut reader: LogSource,
    mut contacts: Option<&mut super::contacts::ContactRun>,
    mut delay: ChannelDelay,
) -> CliResult {
    let streaming = a.log == "-";
    let out_name = a.out.as_deref().unwrap_or("<stdout>").to_string();
    let mut bag = match is_mcap(a.out.as_deref()) {
        true => Some(
            crate::io::bag::EstimateBag::new(
                &out_name,
                &est.model().frames[est.frame()].name,
                &est.model().coord_names(),
            )
            .map_err(CliError::failure)?,
        ),
        false => None,
    };
    let mut tau_ext = vec![0.0; est.model().dof()];
    let mut sink = match &a.out {
        _ if bag.is_some() => Sink::Discard(std::io::sink()),
        Some(p) => Sink::File(AtomicFile::create(Path::new(p)).map_err(CliError::failure)?),
        None => Sink::Stdout(BufWriter::with_capacity(1 << 16, std::io::stdout().lock())),
    };
    let log_name = if a.log == "-" { "<stdin>" } else { &a.log };
    let auto_cutoff = cfg.cutoff_hz.is_none();
    let mut reported = !auto_cutoff;
    let wrench = cfg.wrench;
    let n = est.model().dof();
    let mut sample = Sample::new(n);
    let mut line = String::with_capacity(64 * (n + est.param_names().len() + 12));
    // the last cutoff's bits and text (a NaN's bits, which no cutoff has, before the first)
    let mut cutoff_text = (f64::NAN.to_bits(), String::with_capacity(32));
    let mut rec = Record::new(a);
    let mut sd = uncertainty::fit_uncertainty(a, est)?;
    let mut exceed = uncertainty::ExceedCount::new(n);
    let result = (|| -> Result<(), WriteEnd> {
        let w = sink.writer();
        let mut head = header(est, wrench);
        if sd.is_some() {
            head.pop();
            for c in &est.model().coords {
                head.push_str(",tau_ext_sd.");
                head.push_str(&c.name);
            }
            head.push('\n');
        }
        if let Some(c) = &contacts {
            head.pop();
            head.push_str(c.header());
            head.push('\n');
        }
        w.write_all(head.as_bytes())
            .map_err(|e| write_err(e, &out_name))?;
        if streaming {
            w.flush().map_err(|e| write_err(e, &out_name))?;
        }
        let mut k: u64 = 0;
        // a bag's stamps are ns: its time unit is known
        let unit_known = a.input.time_unit.is_some() || reader.is_bag();
        let mut checks = super::log_checks::LogChecks::new(log_name, unit_known, cfg.cutoff_hz);
        loop {
            let more = reader
                .next_into(&mut sample)
                .map_err(|e| WriteEnd::Failed(CliError::input(e)))?;
            if !more {
                checks.finish().map_err(WriteEnd::Failed)?;
                break;
            }
            checks.observe(&sample).map_err(WriteEnd::Failed)?;
            delay.apply(&mut sample);
            let dq = sample.has_dq.then(|| sample.dq.as_slice());
            let e = est
                .step(sample.t, sample.q.as_slice(), dq, sample.tau.as_slice())
                .map_err(|e| {
                    WriteEnd::Failed(CliError::Input(format!(
                        "{log_name}: data row {} (t = {}): {e}",
                        reader.rows_read(),
                        sample.t
                    )))
                })?;
            if bag.is_some() {
                rec.push(a, e);
                let (t, w6) = (e.t, e.wrench);
                tau_ext.copy_from_slice(e.tau_ext.as_slice());
                // a WrenchStamped is read in its frame_id's axes: rotate from the world's
                let rot = est.frame_pose(sample.q.as_slice()).rot.transpose();
                let f = rot * nalgebra::Vector3::new(w6[0], w6[1], w6[2]);
                let m = match wrench {
                    true => rot * nalgebra::Vector3::new(w6[3], w6[4], w6[5]),
                    false => nalgebra::Vector3::zeros(),
                };
                if let Some(b) = bag.as_mut() {
                    b.write(t, f.into(), m.into(), &tau_ext)
                        .map_err(|e| WriteEnd::Failed(CliError::failure(e)))?;
                }
                k += 1;
                if !reported && !est.choosing_cutoff() {
                    report_cutoff(est, cfg, k);
                    reported = true;
                }
                continue;
            }
            line.clear();
            RoundTrip(e.t).push_to(&mut line);
            let nw = if wrench { 6 } else { 3 };
            let values = [
                &e.wrench[..nw],
                e.tau_ext.as_slice(),
                e.theta.as_slice(),
                std::slice::from_ref(&e.sigma_min),
            ];
            // plain loops over the slices (not an iterator chain over them)
            for s in values {
                for v in s {
                    line.push(',');
                    RoundTrip(*v).push_to(&mut line);
                }
            }
            line.push_str(if e.contact { ",1," } else { ",0," });
            line.push_str(if e.learning { "1," } else { "0," });
            // the cutoff is the same on every row after the warm-up: its text is kept
            if e.cutoff_hz.to_bits() != cutoff_text.0 {
                cutoff_text.1.clear();
                RoundTrip(e.cutoff_hz).push_to(&mut cutoff_text.1);
                cutoff_text.0 = e.cutoff_hz.to_bits();
            }
            line.push_str(&cutoff_text.1);
            if let Some(sd) = sd.as_mut() {
                let s = sd.step(sample.t, sample.q.as_slice(), dq, e.cutoff_hz);
                for v in s {
                    line.push(',');
                    RoundTrip(*v).push_to(&mut line);
                }
                if a.rms_from.is_some_and(|t0| e.t >= t0) {
                    exceed.add(e.tau_ext.as_slice(), s);
                }
            }
            if let Some(c) = contacts.as_deref_mut() {
                c.row(
                    &mut line,
                    e.t,
                    sample.q.as_slice(),
                    dq,
                    e.tau_ext.as_slice(),
                );
            }
            line.push('\n');
            w.write_all(line.as_bytes())
                .map_err(|e| write_err(e, &out_name))?;
            if streaming {
                w.flush().map_err(|e| write_err(e, &out_name))?;
            }
            rec.push(a, e);
            k += 1;
            if !reported && !est.choosing_cutoff() {
                report_cutoff(est, cfg, k);
                reported = true;
            }
        }
        if !reported {
            report_cutoff(est, cfg, k);
        }
        if let (Some(t0), true) = (a.rms_from, sd.is_some()) {
            exceed.report(t0, &est.model().coord_names());
        }
        w.flush().map_err(|e| write_err(e, &out_name))
    })();
    match result {
        Ok(()) | Err(WriteEnd::Closed) => {
            if let Sink::File(f) = sink {
                f.commit().map_err(CliError::failure)?;
            }
            if let Some(b) = bag {
                let bytes = b.finish().map_err(CliError::failure)?;
                atomic::write(Path::new(&out_name), &bytes).map_err(CliError::failure)?;
            }
            if let (Some(c), Some(p)) = (contacts, &a.plot) {
                for f in c.write_plots(est.model(), p)? {
                    eprintln!("estimate: wrote {f}");
                }
            }
            rec.finish(a, est)
        }
        Err(WriteEnd::Failed(e)) => Err(e),
    }
}

/// What `--plot` needs of every row (kept only when asked for), and `--rms-from`'s running sums
/// (a log of any length in constant memory).
#[derive(Default)]
struct Record {
    t: Vec<f64>,
    tau: Vec<f64>,
    force: Vec<[f64; 3]>,
    rms: Option<RunningRms>,
}

/// Sums of squares over `t >= from`: of τ̂_ext over all joints, and of ‖f̂‖ where σ_min ≥ 0.1 m.
#[derive(Default)]
struct RunningRms {
    from: f64,
    rows: usize,
    tau_sq: f64,
    tau_n: usize,
    force_sq: f64,
    force_rows: usize,
}

impl Record {
    fn new(a: &EstimateArgs) -> Self {
        Self {
            rms: a.rms_from.map(|from| RunningRms {
                from,
                ..RunningRms::default()
            }),
            ..Self::default()
        }
    }

    fn push(&mut self, a: &EstimateArgs, e: &crate::observer::Estimates) {
        if let Some(r) = &mut self.rms {
            if e.t >= r.from {
                r.rows += 1;
                r.tau_sq += e.tau_ext.iter().map(|v| v * v).sum::<f64>();
                r.tau_n += e.tau_ext.len();
                if e.sigma_min >= 0.1 {
                    r.force_sq += e.wrench[..3].iter().map(|v| v * v).sum::<f64>();
                    r.force_rows += 1;
                }
            }
        }
        if a.plot.is_some() {
            self.t.push(e.t);
            self.tau.extend_from_slice(e.tau_ext.as_slice());
            self.force.push([e.wrench[0], e.wrench[1], e.wrench[2]]);
        }
    }

    fn finish(&self, a: &EstimateArgs, est: &Estimator) -> CliResult {
        let n = est.model().dof();
        if let Some(r) = &self.rms {
            note!(
                "estimate: over t >= {} ({} rows): RMS of tau_ext over all joints {:.4} N m; RMS of |f| {:.4} N over the {} rows with sigma_min >= 0.1 m",
                r.from,
                r.rows,
                (r.tau_sq / r.tau_n.max(1) as f64).sqrt(),
                (r.force_sq / r.force_rows.max(1) as f64).sqrt(),
                r.force_rows
            );
        }
        if let Some(path) = &a.plot {
            use crate::plot::{render_png, render_svg, FigureOptions, LineStyle, Panel, Series};
            let joints = est.model().coord_names();
            let taus: Vec<Vec<f64>> = (0..n)
                .map(|j| (0..self.t.len()).map(|k| self.tau[k * n + j]).collect())
                .collect();
            let forces: Vec<Vec<f64>> = (0..3)
                .map(|i| self.force.iter().map(|f| f[i]).collect())
                .collect();
            let tau_series = (0..n)
                .map(|j| Series {
                    label: format!("tau_ext.{}", joints[j]),
                    x: &self.t,
                    y: &taus[j],
                    style: LineStyle::Solid,
                    color_index: j,
                })
                .collect();
            let force_series = ["fx", "fy", "fz"]
                .iter()
                .enumerate()
                .map(|(i, l)| Series {
                    label: l.to_string(),
                    x: &self.t,
                    y: &forces[i],
                    style: LineStyle::Solid,
                    color_index: i,
                })
                .collect();
            let panels = [
                Panel {
                    title: "estimated external torque per joint".into(),
                    y_label: "tau_ext [N m]".into(),
                    series: tau_series,
                },
                Panel {
                    title: format!(
                        "estimated force at {}",
                        est.model().frames[est.frame()].name
                    ),
                    y_label: "force [N]".into(),
                    series: force_series,
                },
            ];
            // titled with the log's file name (its folder is the user's business), drawn as
            // PNG when the file asks for it, else SVG
            let log_name = Path::new(&a.log)
                .file_name()
                .map_or(a.log.clone(), |f| f.to_string_lossy().into_owned());
            let title = format!("sensorless estimate: {log_name}");
            let target = Path::new(path);
            let opts = FigureOptions::default();
            let bytes = if target
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("png"))
            {
                render_png(target, &title, "time t [s]", &panels, &opts)
            } else {
                render_svg(target, &title, "time t [s]", &panels, &opts).map(String::into_bytes)
            }
            .map_err(CliError::failure)?;
            atomic::write(target, &bytes)
                .map_err(|e| CliError::Failure(format!("--plot {path}: {e}")))?;
        }
        Ok(())
    }
}
