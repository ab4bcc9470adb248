//! The long help texts (`--help`, after the options) that document file formats where a user
//! looks for them: the joint log `estimate` reads and the columns it writes, and the fields of
//! `simulate`'s `summary.json`. README's "Formats" section holds the same lists;
//! `tests/docs_sync.rs` checks both against what the binary actually writes, so neither can
//! drift from the code.
//!
//! Layout the test relies on: each list starts after a line ending in `:` that names it
//! (`Output columns`, `summary.json fields`), one entry per line indented by two spaces, the
//! names (comma-separated) separated from their meaning by at least two spaces; a blank line
//! ends the list.

/// After `estimate --help`'s options: the input log and every output column.
pub(super) const ESTIMATE: &str = "\
Input log (CSV): a header row, then one row per sample (uniform or not in time):
  t, q.<joint> for every coordinate, dq.<joint> for each (optional: all or none; without them
  q is differentiated causally), tau.<joint> for each. Columns in any order; extra columns are
  ignored. <joint> is the URDF joint name; coordinates are the moving joints (mimic followers
  and --lock'ed joints excluded), base to tip.
  Units: SI. t in s (--time-unit ns|us|ms|s for others), q in rad (m for a prismatic joint),
  dq in rad/s (m/s), tau in N m (N).
  tau is the joint torque the motors apply, positive along the joint axis. Row k holds q(t_k),
  dq(t_k) and the torque commanded over [t_k, t_(k+1)) (zero-order hold): the motion from
  t_(k-1) to t_k was driven by row k-1's tau.
  Another layout: --columns 'q=actual_q_{i},dq=actual_qd_{i},tau=target_moment_{i},t=timestamp'
  ({i}: 0-based joint index, {name}: joint name). A ROS 2 bag (.mcap, .db3 or its folder):
  sensor_msgs/msg/JointState on --topic (position, velocity, effort; joints matched by name).

Output columns (in this order; one row per input row, numbers at full round-trip precision):
  t                       time of the input row (s)
  fx, fy, fz              force acting on the robot at the frame origin, world axes (N)
  mx, my, mz              with --wrench: moment about the frame origin, world axes (N m)
  tau_ext.<joint>         external joint torque acting on the robot (N m; N for prismatic)
  param.<name>            with --adapt (or a base-parameter --fit): the adapted parameter
  sigma_min               smallest singular value of the frame Jacobian used (translational
                          rows for a point force); below 0.1 m the force is poorly observable
  contact                 1 while the estimator's contact detector sees a contact, else 0
  learning                1 while the parameters adapt on this row, else 0
  cutoff_hz               cutoff of the observers' low-pass in use (Hz)
  tau_ext_sd.<joint>      with a --fit carrying identify's residual model: standard
                          deviation of tau_ext.<joint> (N m) at the cutoff in use
  collision               with --contacts: 0 none, 1 contact, 2 collision
  contact_link            with --contacts: the URDF link judged touched (empty when none)
  contact.x, contact.y, contact.z
                          with --contacts: contact point on that link's collision surface,
                          world axes (m; empty when not located)
  contact_fx, contact_fy, contact_fz
                          with --contacts: force on the robot at that point, world axes (N)
  contact_residual        with --contacts: |J_p^T f - tau_ext| / |tau_ext| at the estimate
  contact_candidates      with --contacts: distinct points (2 cm apart) that explain the
                          torques as well (1: unambiguous)
  contact_spread          with --contacts: farthest such point from the estimate (m)

With --out x.mcap: geometry_msgs/msg/WrenchStamped on /sensorless/wrench (in the frame's axes)
and tau_ext as sensor_msgs/msg/JointState effort on /sensorless/tau_ext, stamped with t.
";

/// After `simulate --help`'s options: the files of a run and every field of `summary.json`.
pub(super) const SIMULATE: &str = "\
Writes into its folder: log.csv (the measured signals, a joint log `estimate` reads),
estimator.toml (the estimator's settings: `estimate --config estimator.toml` reproduces the
run's estimates), timeseries.csv (truth and estimates over time), the figures (SVG and PNG),
scenario.toml (with --urdf: the scenario as run), robot.urdf (built-in scenarios: their URDF),
with --cutoff-sweep cutoff_sweep.csv/.svg/.png, and summary.json.

summary.json fields:
  scenario                the scenario's name
  duration_s              simulated time (s)
  dt_s                    control period: the log's sample interval (s)
  wall_time_s             wall time of the simulation (s)
  joints                  the coordinates' joint names, in order
  params[].name, params[].true, params[].initial, params[].final
                          each adapted parameter: its name, the plant's true value, the
                          estimator's start and its value at the end
  param_settle_time_s     first time after which every adapted parameter stays within 2 % of
                          its true value (null if never)
  force.rmse_n            where a force acts: RMS of |f_hat - f| over the window, leaving out
                          samples with sigma_min < 0.1 m (N)
  force.max_err_n         largest |f_hat - f| over the kept samples (N)
  force.window_s          [t0, t1] of the force window (s)
  force.tau_ext_rmse_nm   RMS over samples and joints of tau_ext_hat - tau_ext (N m)
  force.excluded_fraction
                          fraction of the window's samples left out (0-1)
  force.relative_rmse     force.rmse_n over the RMS of |f| on the kept samples
  force.tau_ext_relative_rmse
                          force.tau_ext_rmse_nm over the RMS of tau_ext
  hybrid.force_rmse_n     hybrid task: RMS of f - f_ref along the wall normal after the first
                          step (N)
  hybrid.overshoot_pct    worst peak beyond the new level, % of the step
  hybrid.rise_time_s      worst 10-90 % rise time (s)
  hybrid.steady_error_n   worst mean |f - f_ref| over the last 10 % of a step (N)
  hybrid.steady_error_pct
                          the same in % of that step
  hybrid.position_rmse_m  RMS tool position error along the motion-controlled directions (m)
  collision.true_link     with obstacles: the link the plant's contact is on
  collision.contact_time_s
                          first time the true contact force reaches 5 N (s)
  collision.detection_time_s
                          first collision flag (>= 1) from then on (s)
  collision.detection_delay_s
                          detection_time_s - contact_time_s (s)
  collision.first_flag_s  first flag at all: a false alarm shows here (s)
  collision.isolated_link
                          the pipeline's most frequent link from detection on
  collision.peak_force_n  largest true contact force (N)
  collision.peak_force_time_s
                          when it occurred (s)
  collision.reaction      the [reaction] kind
  collision.reaction_start_s
                          when the reaction started (s)
  collision.impulse_after_detection_ns
                          integral of the true contact force's norm after detection (N s)
  collision.final_distance_m
                          links to obstacles at the end, negative while overlapping (m)
  energy_j.first, energy_j.last
                          the plant's mechanical energy T + V at the start and the end (J)
  cutoff_sweep_best.cutoff_hz, cutoff_sweep_best.filter_order,
  cutoff_sweep_best.tau_ext_relative_rmse
                          with --cutoff-sweep: the sweep's best cutoff, its filter order and
                          its relative RMS error of tau_ext
  plots                   the figure files written
  files                   every file written into the folder
";
