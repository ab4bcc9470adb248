//! Observers against simulated ground truth (issue #4): the DOB path and the momentum observer
//! follow a known external torque with the response their filter predicts, and full inertial
//! adaptation on a 6-DOF arm stays bounded and physical while its prediction error falls.

use sensorless::observer::filter::{FilterOrder, LowPass};
use sensorless::scenario::run::{run, Trace};
use sensorless::scenario::Scenario;
use sensorless::spatial::SpatialInertia;
use std::path::Path;

const HOLD: &str = r#"
[robot]
urdf = "robots/planar_2link.urdf"
frame = "tool"
[sim]
duration = 2.0
control_dt = 0.001
sim_dt = 0.0001
[trajectory]
amplitude = [0.0, 0.0]
omega = [0.0, 0.0]
phase = [0.0, 0.0]
offset = [0.4, 0.8]
[controller]
omega = 30.0
dob_cutoff_hz = 20.0
dob_order = 1
[estimator]
cutoff_hz = 10.0
filter_order = 2
[force]
start = 1.0
end = 3.0
offset = [3.0, 0.0, -2.0]
"#;

fn run_toml(text: &str, sets: &[String]) -> Trace {
    let sc = Scenario::from_toml(
        text,
        "test.toml",
        Path::new(env!("CARGO_MANIFEST_DIR")),
        sets,
    )
    .expect("scenario");
    run(&sc, |_| {}).expect("run")
}

/// The true external torque passed through the observer's own filter (ZOH, exact).
fn filtered_truth(tr: &Trace, hz: f64, order: FilterOrder) -> Vec<f64> {
    let n = tr.info.joints.len();
    let mut lp = LowPass::new(n, hz, order).unwrap();
    lp.reset_to(&tr.tau_ext_true[0..n]);
    let mut out = tr.tau_ext_true[0..n].to_vec();
    for k in 1..tr.t.len() {
        lp.step_zoh(tr.t[k] - tr.t[k - 1], &tr.tau_ext_true[(k - 1) * n..k * n]);
        out.extend_from_slice(lp.output());
    }
    out
}

fn step_check(tr: &Trace, hz: f64, order: FilterOrder) -> f64 {
    let n = tr.info.joints.len();
    let expect = filtered_truth(tr, hz, order);
    let step: f64 = (0..n)
        .map(|j| tr.tau_ext_true[(tr.t.len() - 1) * n + j].abs())
        .fold(0.0, f64::max);
    assert!(step > 1.0, "the step must be sizeable: {step} N m");
    let worst = (0..tr.t.len() * n)
        .map(|i| (tr.tau_ext_hat[i] - expect[i]).abs())
        .fold(0.0, f64::max);
    worst / step
}

#[test]
fn dob_path_follows_a_torque_step_as_q_predicts() {
    let tr = run_toml(HOLD, &[]);
    let rel = step_check(&tr, 10.0, FilterOrder::Second);
    assert!(
        rel < 0.01,
        "DOB + observer estimator vs Q(s)·τ_ext: worst error {:.3} % of the step",
        rel * 100.0
    );
}

#[test]
fn momentum_observer_follows_a_torque_step_without_acceleration() {
    let tr = run_toml(
        HOLD,
        &[
            "estimator.observer=\"momentum\"".into(),
            "estimator.filter_order=1".into(),
        ],
    );
    let rel = step_check(&tr, 10.0, FilterOrder::First);
    assert!(
        rel < 0.01,
        "momentum observer vs K/(s+K)·τ_ext: worst error {:.3} % of the step",
        rel * 100.0
    );
}

#[test]
fn exact_model_dob_and_momentum_agree_with_the_truth_within_the_lag() {
    // f_e = [sin t, 0, sin t] at the tool while the arm tracks [sin t, cos t]: τ̂_ext within 1 %.
    let text = std::fs::read_to_string("examples/paper_force.toml")
        .unwrap()
        .replace("../robots", "robots");
    for obs in ["dob", "momentum"] {
        let sets = vec![
            "estimator.adapt=[]".to_string(),
            "estimator.initial={}".to_string(),
            format!("estimator.observer=\"{obs}\""),
            "estimator.filter_order=1".to_string(),
            "estimator.cutoff_hz=40.0".to_string(),
        ];
        let tr = run_toml(&text, &sets);
        let m = sensorless::scenario::metrics::force_metrics(&tr, [6.0, 12.0]);
        let rel = m.tau_ext_rmse_nm / m.tau_ext_rms_nm;
        assert!(rel < 0.01, "{obs}: τ̂_ext relative RMS error {rel}");
        assert!(
            m.rmse_n / m.rms_force_n < 0.02,
            "{obs}: force relative RMS error {}",
            m.rmse_n / m.rms_force_n
        );
    }
}

#[test]
fn inertial_adaptation_on_a_6dof_arm_stays_bounded_and_physical() {
    // All 60 inertial parameters of the UR5, started 20 % heavy, gradient law, 60 s of excitation.
    let text = std::fs::read_to_string("examples/ur5_force.toml")
        .unwrap()
        .replace("../robots", "robots");
    let model =
        sensorless::model::Model::from_urdf_file("robots/ur5.urdf", &Default::default()).unwrap();
    let mut sets = vec![
        "sim.duration=60.0".to_string(),
        "force.start=1000.0".to_string(),
        "force.end=1001.0".to_string(),
        "estimator.adapt=[\"inertial\"]".to_string(),
        "estimator.method=\"gradient\"".to_string(),
        "estimator.learn_until=1000.0".to_string(),
    ];
    let names = model.param_names();
    let pi = model.params();
    let mut init = Vec::new();
    for i in 0..10 * model.nbodies() {
        init.push(format!("\"{}\"={}", names[i], 1.2 * pi[i]));
    }
    sets.push(format!("estimator.initial={{{}}}", init.join(",")));
    let tr = run_toml(&text, &sets);
    let n = tr.info.joints.len();
    let np = tr.info.param_names.len();
    assert_eq!(np, 60);
    let rms = |t0: f64, t1: f64| {
        let (mut s, mut c) = (0.0, 0);
        for (k, &t) in tr.t.iter().enumerate() {
            if t >= t0 && t < t1 {
                for j in 0..n {
                    s += tr.tau_ext_hat[k * n + j].powi(2);
                    c += 1;
                }
            }
        }
        (s / c as f64).sqrt()
    };
    let (first, last) = (rms(0.0, 10.0), rms(50.0, 60.0));
    assert!(
        last < 0.3 * first,
        "prediction error RMS: first 10 s {first}, last 10 s {last}"
    );
    let last_k = tr.t.len() - 1;
    for b in 0..model.nbodies() {
        let p = &tr.theta[last_k * np + 10 * b..last_k * np + 10 * b + 10];
        assert!(
            p.iter().all(|v| v.is_finite() && v.abs() < 1e3),
            "body {b} unbounded: {p:?}"
        );
        SpatialInertia::from_params(p)
            .physical_check(1e-6)
            .unwrap_or_else(|e| panic!("body {b} not physical: {e}"));
    }
}

#[test]
fn default_bandwidth_serves_clean_and_noisy_logs() {
    // Issue #6: the same defaults (bandwidth chosen from the measured velocity noise) keep the
    // clean log within 1 % and a noisy one (q noise 1e-5 rad, q̇ noise 1e-3 rad/s) within 6 %.
    let text = std::fs::read_to_string("examples/noisy/paper_force.toml")
        .unwrap()
        .replace("../../robots", "robots");
    let base = [
        "estimator.adapt=[]".to_string(),
        "estimator.initial={}".to_string(),
        "sensor.encoder_counts=0".to_string(),
    ];
    let rel = |extra: &[&str]| {
        let mut sets = base.to_vec();
        sets.extend(extra.iter().map(|s| s.to_string()));
        let tr = run_toml(&text, &sets);
        let m = sensorless::scenario::metrics::force_metrics(&tr, [6.0, 12.0]);
        m.tau_ext_rmse_nm / m.tau_ext_rms_nm
    };
    let clean = rel(&["sensor.velocity_noise=0.0"]);
    assert!(clean < 0.01, "clean log: τ̂_ext relative RMS error {clean}");
    let noisy = rel(&[
        "sensor.velocity_noise=1e-3",
        "sensor.position_noise=1e-5",
        "sensor.seed=3",
    ]);
    assert!(noisy < 0.06, "noisy log: τ̂_ext relative RMS error {noisy}");
}
