//! `sensorless simulate --urdf U` through the binary: the built-in any-URDF scenario on every
//! robot of `robots/` and on public arm descriptions (example-robot-data, see
//! tests/fixtures/README.md), divergence reported as a plant fault with exit 1 and the joint
//! named, `--lock` / `[robot] lock`, and scenario values refused at load naming the key.

use crate::common::repo;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sensorless-any-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn simulate(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .arg("simulate")
        .args(args)
        .arg("--out")
        .arg(dir)
        .output()
        .expect("run sensorless")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn summary(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("valid JSON")
}

/// Every URDF of `robots/` (and its subfolders) and the public arms of the fixtures.
fn arms(with_slow: bool) -> Vec<String> {
    let mut v = Vec::new();
    let mut walk = vec![PathBuf::from(repo("robots"))];
    while let Some(d) = walk.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk.push(p);
            } else if p.extension().is_some_and(|x| x == "urdf") {
                v.push(p.display().to_string());
            }
        }
    }
    v.sort();
    for f in [
        "tests/fixtures/reference/urdf/panda.urdf",
        "tests/fixtures/robots/kuka_iiwa14.urdf",
        "tests/fixtures/robots/kinova_gen2.urdf",
        "tests/fixtures/robots/ur10.urdf",
    ] {
        v.push(repo(f));
    }
    if with_slow {
        // its URDF's Coulomb friction (1 N m on a 0.17 kg wrist) makes the simulator sub-step
        // at ~3 us: a minute of CPU for the 10 s run
        v.push(repo("tests/fixtures/robots/xarm7.urdf"));
    }
    v
}

/// Runs the any-URDF scenario on `urdf` and checks the run: exit 0, the force estimated within
/// 5 % RMS over at most a quarter of samples excluded, the scenario written beside the outputs.
fn check_arm(urdf: &str, sets: &[&str]) {
    let stem = Path::new(urdf).file_stem().unwrap().to_string_lossy();
    let dir = out_dir(&format!("arm-{stem}"));
    let mut args = vec!["--urdf", urdf];
    for s in sets {
        args.extend(["--set", s]);
    }
    let o = simulate(&args, &dir);
    assert!(o.status.success(), "{urdf}: {}", stderr(&o));
    let s = summary(&dir);
    let f = &s["force"];
    let rel = f["relative_rmse"].as_f64().unwrap_or(f64::NAN);
    let excluded = f["excluded_fraction"].as_f64().unwrap();
    assert!(rel <= 0.05, "{urdf}: force relative rmse {rel} ({f})");
    assert!(excluded <= 0.25, "{urdf}: {excluded} of samples excluded");
    assert!(dir.join("scenario.toml").is_file(), "{urdf}");
}

#[test]
fn any_urdf_scenario_estimates_the_force_on_every_arm() {
    // 1 s of force after the 2 s of motion alone; the RK4 step at the control tick's half keeps
    // the cold test short (the full runs are the ignored test below)
    for urdf in arms(false) {
        check_arm(&urdf, &["sim.duration=3", "sim.sim_dt=5e-4"]);
    }
}

#[test]
#[ignore = "full 10 s runs on every arm, xArm7 included (minutes of CPU)"]
fn any_urdf_scenario_full_runs_on_every_arm() {
    for urdf in arms(true) {
        check_arm(&urdf, &[]);
    }
}

#[test]
fn the_written_scenario_reruns_as_a_file() {
    let dir = out_dir("rerun-a");
    let urdf = repo("robots/ur5.urdf");
    let o = simulate(&["--urdf", &urdf, "--set", "sim.duration=2.5"], &dir);
    assert!(o.status.success(), "{}", stderr(&o));
    let file = dir.join("scenario.toml");
    let again = out_dir("rerun-b");
    let o = simulate(&[file.to_str().unwrap()], &again);
    assert!(o.status.success(), "{}", stderr(&o));
    // the file fixes every number, the override included: the same run, row for row
    let a = std::fs::read_to_string(dir.join("log.csv")).unwrap();
    let b = std::fs::read_to_string(again.join("log.csv")).unwrap();
    assert!(a.lines().count() > 2000);
    assert!(
        a == b,
        "the rerun of scenario.toml differs from the run that wrote it"
    );
}

/// The paper's DOB controller (`M_n = diag M(q0)`) on the iiwa diverges, as the issue found:
/// the run stops with exit 1 naming the joint, the time and the setting to change, never the
/// estimator.
#[test]
fn a_diverging_plant_exits_1_naming_the_joint() {
    let dir = out_dir("diverge");
    let urdf = repo("tests/fixtures/robots/kuka_iiwa14.urdf");
    let o = simulate(
        &[
            "--urdf",
            &urdf,
            "--set",
            "controller.kind=dob",
            "--set",
            "controller.dob_cutoff_hz=60",
            "--set",
            "sim.duration=3",
        ],
        &dir,
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("lost tracking: joint 'iiwa_joint_"), "{err}");
    assert!(err.contains("controller.kind"), "{err}");
    assert!(!err.contains("estimator"), "{err}");
    assert!(
        !dir.join("summary.json").exists(),
        "no summary of a diverged run"
    );

    // a control period too long for the loop: a plant/controller fault, not the estimator's
    let o = simulate(
        &["paper-mass", "--set", "sim.control_dt=0.1"],
        &out_dir("dt"),
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("lost tracking: joint 'joint"), "{err}");
    assert!(err.contains("sim.control_dt"), "{err}");
}

#[test]
fn lock_fixes_joints_from_the_flag_and_from_the_robot_table() {
    let urdf = repo("tests/fixtures/reference/urdf/panda.urdf");
    let short = ["--set", "sim.duration=0.5"];
    let dir = out_dir("lock-flag");
    let mut args = vec!["--urdf", &urdf, "--lock", "panda_finger_joint1=0.02"];
    args.extend(short);
    let o = simulate(&args, &dir);
    assert!(o.status.success(), "{}", stderr(&o));
    let joints: Vec<String> = summary(&dir)["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j.as_str().unwrap().to_string())
        .collect();
    assert_eq!(joints.len(), 7, "{joints:?}");
    assert!(!joints.iter().any(|j| j.contains("finger")), "{joints:?}");
    let text = std::fs::read_to_string(dir.join("scenario.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    assert_eq!(
        table["robot"]["lock"]["panda_finger_joint1"].as_float(),
        Some(0.02),
        "{text}"
    );

    // the same as a key of the scenario's [robot] table
    let file = dir.join("scenario.toml");
    let dir2 = out_dir("lock-table");
    let o = simulate(
        &[file.to_str().unwrap(), "--set", "sim.duration=0.5"],
        &dir2,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(summary(&dir2)["joints"].as_array().unwrap().len(), 7);

    // a joint the URDF does not have is bad input, named
    let o = simulate(
        &["--urdf", &urdf, "--lock", "panda_finger_joint9=0.01"],
        &out_dir("lock-bad"),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("panda_finger_joint9"), "{}", stderr(&o));
    // twice the same joint: refused, not the last one silently winning
    let o = simulate(
        &[
            "--urdf",
            &urdf,
            "--lock",
            "panda_finger_joint1=0.01",
            "--lock",
            "panda_finger_joint1=0.02",
        ],
        &out_dir("lock-twice"),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("given twice"), "{}", stderr(&o));
}

#[test]
fn a_trajectory_beyond_the_urdf_limits_is_refused_at_load() {
    let ur5 = repo("examples/ur5_force.toml");
    // shoulder_lift_joint (index 1) is limited to ±2π; elbow (index 2) to ±π
    let o = simulate(
        &[
            &ur5,
            "--set",
            "trajectory.amplitude=[0.6, 0.4, 2.0, 0.6, 0.6, 0.8]",
        ],
        &out_dir("lim-pos"),
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("trajectory.offset[2]"), "{err}");
    assert!(err.contains("elbow_joint"), "{err}");
    assert!(err.contains("upper limit"), "{err}");
    // 0.8 rad at 5 rad/s is 4 rad/s: above the wrist's 3.2 rad/s
    let o = simulate(
        &[
            &ur5,
            "--set",
            "trajectory.omega=[0.7, 0.9, 1.1, 1.3, 1.5, 5.0]",
        ],
        &out_dir("lim-vel"),
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("trajectory.amplitude[5]"), "{err}");
    assert!(err.contains("wrist_3_joint"), "{err}");
    assert!(err.contains("limit velocity"), "{err}");
}

/// Values that would surface later as an estimator fault or an endless run are refused at load,
/// naming the scenario and the key.
#[test]
fn bad_scenario_values_are_refused_naming_the_key() {
    let cases: [(&str, &str, &str); 10] = [
        (
            "paper-mass",
            "sensor.velocity_noise=-1",
            "sensor.velocity_noise",
        ),
        (
            "paper-mass",
            "trajectory.offset=[nan, 0.0]",
            "trajectory.offset[0]",
        ),
        ("paper-mass", "controller.omega=-3", "controller.omega"),
        ("paper-mass", "controller.omega=nan", "controller.omega"),
        (
            "paper-mass",
            "controller.dob_cutoff_hz=nan",
            "controller.dob_cutoff_hz",
        ),
        (
            "paper-hybrid",
            "hybrid.normal=[0.0, 0.0, 0.0]",
            "hybrid.normal",
        ),
        (
            "paper-hybrid",
            "hybrid.tangent=[0.0, 0.0, 0.0]",
            "hybrid.tangent",
        ),
        ("paper-mass", "sim.duration=1e9", "sim.duration"),
        ("paper-mass", "sim.sim_dt=1e-12", "sim.sim_dt"),
        (
            "paper-hybrid",
            "contact.stiffness=1e15",
            "contact.stiffness",
        ),
    ];
    for (scenario, set, key) in cases {
        let o = simulate(&[scenario, "--set", set], &out_dir("bad"));
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(scenario), "{set}: {err}");
        assert!(err.contains(&format!("`{key}`")), "{set}: {err}");
        assert!(!err.contains("estimator"), "{set}: {err}");
    }
}

/// `examples/panda_push.toml`: pushes on links 3 to 7 in turn. The contact truth columns name
/// the link pushed in each window, and agree with the true external torque through the point
/// Jacobian computed independently by `eval` (τ = J_vᵀ f + J_ωᵀ (r × f) at the link origin);
/// the estimate follows the true torque.
#[test]
fn pushes_on_links_are_written_as_contact_truth() {
    let dir = out_dir("push");
    let o = simulate(&[&repo("examples/panda_push.toml")], &dir);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut r = csv::Reader::from_path(dir.join("timeseries.csv")).unwrap();
    let h = r.headers().unwrap().clone();
    let col = |name: &str| {
        h.iter()
            .position(|c| c == name)
            .unwrap_or_else(|| panic!("{name}"))
    };
    let rows: Vec<csv::StringRecord> = r.records().map(|x| x.unwrap()).collect();
    let joints: Vec<String> = (1..=7).map(|j| format!("panda_joint{j}")).collect();
    let num = |row: &csv::StringRecord, c: &str| row[col(c)].parse::<f64>().unwrap();
    let (mut se, mut st) = (0.0, 0.0);
    for (i, link) in (3..=7).enumerate() {
        let name = format!("panda_link{link}");
        let t0 = 1.5 + i as f64;
        // every tick of the window names the link; none outside the pushes
        for row in &rows {
            let t = num(row, "t");
            let l = &row[col("contact_true_link")];
            if t >= t0 + 0.001 && t < t0 + 0.999 {
                assert_eq!(l, name, "t = {t}");
            }
            if !(1.5..6.5).contains(&t) {
                assert_eq!(l, "", "t = {t}");
            }
        }
        // one tick in the window, checked against eval's Jacobian of the link
        let row = rows.iter().find(|row| num(row, "t") >= t0 + 0.5).unwrap();
        let q: Vec<String> = joints
            .iter()
            .map(|j| row[col(&format!("q.{j}"))].to_string())
            .collect();
        let out = Command::new(env!("CARGO_BIN_EXE_sensorless"))
            .args([
                "eval",
                &repo("robots/panda/panda.urdf"),
                "--lock",
                "panda_finger_joint1=0.02",
            ])
            .args(["--frame", &name, "--q", &q.join(",")])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        let jac: Vec<Vec<f64>> = v["jacobian"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            })
            .collect();
        let origin: Vec<f64> = v["frame"]["position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let p: Vec<f64> = ["x", "y", "z"]
            .iter()
            .map(|a| num(row, &format!("contact_true.{a}")))
            .collect();
        let f: Vec<f64> = ["fx", "fy", "fz"]
            .iter()
            .map(|a| num(row, &format!("contact_true_{a}")))
            .collect();
        let rv = [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]];
        let m = [
            rv[1] * f[2] - rv[2] * f[1],
            rv[2] * f[0] - rv[0] * f[2],
            rv[0] * f[1] - rv[1] * f[0],
        ];
        for (k, j) in joints.iter().enumerate() {
            let tau: f64 = (0..3)
                .map(|a| jac[a][k] * f[a] + jac[a + 3][k] * m[a])
                .sum();
            let truth = num(row, &format!("tau_ext_true.{j}"));
            assert!((tau - truth).abs() < 1e-6, "{name} {j}: {tau} vs {truth}");
        }
        // the estimate over the middle of the window
        for row in rows.iter().filter(|row| {
            let t = num(row, "t");
            t > t0 + 0.1 && t < t0 + 0.9
        }) {
            for j in &joints {
                let d =
                    num(row, &format!("tau_ext_hat.{j}")) - num(row, &format!("tau_ext_true.{j}"));
                se += d * d;
                st += num(row, &format!("tau_ext_true.{j}")).powi(2);
            }
        }
    }
    let rel = (se / st).sqrt();
    assert!(rel < 0.05, "tau_ext relative error {rel}");
}
