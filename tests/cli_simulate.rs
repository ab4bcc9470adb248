//! `sensorless simulate` end to end: the paper's scenarios through the binary, checked on the
//! metrics of `summary.json` against issue #5's figures, and the plant's energy balance.

use sensorless::model::{BuildOptions, Model};
use sensorless::sim::Simulator;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sensorless-sim-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn simulate(args: &[&str], dir: &Path) {
    let out = Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .arg("simulate")
        .args(args)
        .arg("--out")
        .arg(dir)
        .output()
        .expect("run sensorless");
    assert!(
        out.status.success(),
        "simulate failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn summary(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("valid JSON")
}

#[test]
fn paper_scenarios_meet_the_papers_figures() {
    let dir = out_dir("paper");
    simulate(&["paper"], &dir);
    // Figs. 6-7: masses from [1, 3] to [0.8, 2.3] within 1 %, settled (2 %) by 4 s
    let s = summary(&dir.join("paper-mass"));
    let truth = [0.8, 2.3];
    for (p, t) in s["params"].as_array().unwrap().iter().zip(truth) {
        let f = p["final"].as_f64().unwrap();
        assert!(
            (f - t).abs() <= 0.01 * t,
            "{}: final {f}, true {t}",
            p["name"]
        );
        assert_eq!(p["true"].as_f64().unwrap(), t);
        assert!(
            p["initial"].as_f64().unwrap() != t,
            "must start away from the truth"
        );
    }
    let settle = s["param_settle_time_s"].as_f64().expect("settles");
    assert!(settle <= 4.0, "settle time {settle}");
    // Fig. 8: force error
    let s = summary(&dir.join("paper-force"));
    let rmse = s["force"]["rmse_n"].as_f64().unwrap();
    assert!(rmse <= 0.03, "paper-force rmse {rmse} N");
    assert!(s["force"]["excluded_fraction"].as_f64().unwrap() < 0.5);
    // Fig. 9: hybrid control on the estimated force
    let h = &summary(&dir.join("paper-hybrid"))["hybrid"];
    let (ov, rise, st, pos) = (
        h["overshoot_pct"].as_f64().unwrap(),
        h["rise_time_s"].as_f64().unwrap(),
        h["steady_error_pct"].as_f64().unwrap(),
        h["position_rmse_m"].as_f64().unwrap(),
    );
    assert!(ov <= 10.0, "overshoot {ov} %");
    assert!(rise <= 0.3, "rise {rise} s");
    assert!(st <= 1.0, "steady error {st} % of the step");
    assert!(pos <= 1e-3, "position rmse {pos} m");
    for name in ["paper-mass", "paper-force", "paper-hybrid"] {
        for f in [
            "log.csv",
            "timeseries.csv",
            "estimator.toml",
            "summary.json",
        ] {
            assert!(dir.join(name).join(f).is_file(), "{name}/{f} missing");
        }
    }
    assert!(dir.join("paper-mass/fig6_parameters.svg").is_file());
    assert!(dir.join("paper-force/fig8_force.svg").is_file());
    assert!(dir.join("paper-hybrid/fig9_force_response.svg").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rls_settles_within_half_a_second() {
    let dir = out_dir("rls");
    simulate(
        &[
            "paper-mass",
            "--set",
            "estimator.method=\"rls\"",
            "--set",
            "sim.duration=3",
        ],
        &dir,
    );
    let s = summary(&dir);
    let settle = s["param_settle_time_s"].as_f64().expect("settles");
    assert!(settle <= 0.5, "RLS settle time {settle}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_scenario_input_exits_2() {
    let out = Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .args(["simulate", "no-such-scenario.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no-such-scenario.toml"));
    let out = Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .args(["simulate", "paper-mass", "--set", "sim.durationn=3"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("durationn"));
}

#[test]
fn passive_arm_conserves_energy() {
    // No control, no friction: T + V must stay constant; RK4 at 0.1 ms over 10 s.
    let model = Model::from_urdf_file(
        "robots/planar_2link.urdf",
        &BuildOptions {
            friction: false,
            ..Default::default()
        },
    )
    .unwrap();
    let mut sim = Simulator::new(model, &[0.3, -0.2], &[0.0, 0.0], 1e-4, 3, None, None);
    let e0 = sim.energy();
    let (mut peak_kinetic, mut worst): (f64, f64) = (0.0, 0.0);
    for _ in 0..1000 {
        sim.advance(&[0.0, 0.0], 0.01);
        peak_kinetic = peak_kinetic.max(sim.kinetic());
        worst = worst.max((sim.energy() - e0).abs());
    }
    assert!(peak_kinetic > 1.0, "the arm must swing");
    assert!(
        worst <= 1e-6 * peak_kinetic,
        "energy drift {worst} J of peak kinetic {peak_kinetic} J"
    );
}

#[test]
fn noisy_scenarios_stay_within_their_bounds() {
    // 2^20-count encoders, 1e-3 rad/s velocity noise, bandwidth chosen from the data.
    let dir = out_dir("noisy");
    for f in ["paper_mass", "paper_force", "paper_hybrid"] {
        simulate(&[&format!("examples/noisy/{f}.toml")], &dir.join(f));
    }
    let s = summary(&dir.join("paper_mass"));
    for p in s["params"].as_array().unwrap() {
        let (f, t) = (p["final"].as_f64().unwrap(), p["true"].as_f64().unwrap());
        assert!(
            (f - t).abs() <= 0.02 * t,
            "{}: final {f}, true {t}",
            p["name"]
        );
    }
    let rmse = summary(&dir.join("paper_force"))["force"]["rmse_n"]
        .as_f64()
        .unwrap();
    assert!(rmse <= 0.1, "noisy paper-force rmse {rmse} N");
    let h = &summary(&dir.join("paper_hybrid"))["hybrid"];
    assert!(h["overshoot_pct"].as_f64().unwrap() <= 20.0, "{h}");
    assert!(h["steady_error_pct"].as_f64().unwrap() <= 3.0, "{h}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ur5_force_estimate_within_two_percent() {
    let dir = out_dir("ur5");
    simulate(&["examples/ur5_force.toml"], &dir);
    let f = &summary(&dir)["force"];
    let rel = f["relative_rmse"].as_f64().unwrap();
    assert!(rel <= 0.02, "UR5 force relative rmse {rel}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn auto_gating_learns_wrong_masses_then_holds_them_through_contact() {
    // Masses off by 20 %, learning from the start, a force that starts smoothly at t = 6 s:
    // the detector (on the residual of a delayed snapshot) must stop learning and undo what the
    // fast RLS absorbed of the contact's onset.
    let dir = out_dir("auto");
    simulate(
        &[
            "paper-force",
            "--set",
            "estimator.learn_until=\"auto\"",
            "--set",
            "estimator.method=\"rls\"",
            "--set",
            "force.phase=-6.0",
            "--set",
            "estimator.initial={\"link1.mass\"=0.96,\"link2.mass\"=2.76}",
        ],
        &dir,
    );
    let s = summary(&dir);
    for p in s["params"].as_array().unwrap() {
        let (f, t, i) = (
            p["final"].as_f64().unwrap(),
            p["true"].as_f64().unwrap(),
            p["initial"].as_f64().unwrap(),
        );
        assert!((i - 1.2 * t).abs() < 1e-9, "starts 20 % off");
        assert!(
            (f - t).abs() <= 0.02 * t,
            "{}: final {f}, true {t}",
            p["name"]
        );
    }
    let rel = s["force"]["relative_rmse"].as_f64().unwrap();
    assert!(rel <= 0.05, "force relative rmse {rel}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn estimate_replays_the_simulation_from_its_log_and_estimator_toml() {
    let dir = out_dir("roundtrip");
    simulate(&["paper-force"], &dir);
    let out = Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .args(["estimate", "--urdf", "robots/planar_2link.urdf", "--log"])
        .arg(dir.join("log.csv"))
        .arg("--config")
        .arg(dir.join("estimator.toml"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let est = String::from_utf8(out.stdout).unwrap();
    let ts = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let table = |text: &str| -> (Vec<String>, Vec<Vec<f64>>) {
        let mut lines = text.lines();
        let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
        let rows = lines
            // the contact truth columns hold a link name (or nothing): not compared here
            .map(|l| {
                l.split(',')
                    .map(|v| v.parse().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        (head, rows)
    };
    let (he, re) = table(&est);
    let (ht, rt) = table(&ts);
    assert_eq!(re.len(), rt.len());
    let col = |h: &[String], n: &str| {
        h.iter()
            .position(|x| x == n)
            .unwrap_or_else(|| panic!("no column {n}"))
    };
    let pairs = [
        ("fx", "f_hat.x"),
        ("fz", "f_hat.z"),
        ("tau_ext.joint1", "tau_ext_hat.joint1"),
        ("tau_ext.joint2", "tau_ext_hat.joint2"),
        ("param.link1.mass", "param.link1.mass"),
    ];
    for (a, b) in pairs {
        let (ia, ib) = (col(&he, a), col(&ht, b));
        let worst = re
            .iter()
            .zip(&rt)
            .map(|(x, y)| (x[ia] - y[ib]).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 1e-9, "{a} vs {b}: worst difference {worst}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cutoff_sweep_finds_the_noise_optimum() {
    // Noisy log (1e-3 rad/s): the best second-order cutoff lies near 10 Hz and beats the best
    // first-order one (design.md measured 4.6 % against 9 %).
    let dir = out_dir("sweep");
    simulate(
        &[
            "examples/noisy/paper_force.toml",
            "--set",
            "estimator.adapt=[]",
            "--set",
            "estimator.initial={}",
            "--cutoff-sweep",
        ],
        &dir,
    );
    let best = &summary(&dir)["cutoff_sweep_best"];
    let hz = best["cutoff_hz"].as_f64().unwrap();
    assert_eq!(best["filter_order"].as_u64(), Some(2), "{best}");
    assert!((5.0..=20.0).contains(&hz), "best cutoff {hz} Hz");
    assert!(
        best["tau_ext_relative_rmse"].as_f64().unwrap() < 0.06,
        "{best}"
    );
    let csv = std::fs::read_to_string(dir.join("cutoff_sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 24);
    let _ = std::fs::remove_dir_all(&dir);
}
