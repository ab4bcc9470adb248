//! `sensorless excite` (issue 14, excitation design) through the binary: the written trajectory
//! (1 kHz, rest to rest, within the limits, its derivatives consistent), the conditioning it
//! reaches against the initial multi-sine, `simulate` tracking it from a scenario's
//! `[trajectory] file`, and — on the Panda (`#[ignore]`, README "Excitation design") —
//! identification of the base parameters from the simulated optimised trajectory.

use crate::common::{path_str as s, run_bin as run, stderr_text as stderr};
use crate::common_sim::{load, repo, scale_links, temp_dir, Table};
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "exit {:?}: {}",
        o.status.code(),
        stderr(o)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// `(initial, optimised)` condition numbers from excite's stdout.
fn conditions(stdout: &str) -> (f64, f64) {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("condition number"))
        .unwrap_or_else(|| panic!("no condition line in {stdout}"));
    let nums: Vec<f64> = line
        .split([' ', ','])
        .filter_map(|w| w.parse::<f64>().ok())
        .collect();
    (nums[0], nums[1])
}

/// The UR5 trajectory (cylinders: self-collision checked), a short search.
fn ur5_traj() -> &'static (PathBuf, String) {
    static T: OnceLock<(PathBuf, String)> = OnceLock::new();
    T.get_or_init(|| {
        let dir = temp_dir("excite-ur5");
        let out = dir.join("traj.csv");
        let stdout = ok(&run(&[
            "excite",
            "--urdf",
            &repo("robots/ur5.urdf"),
            "--evaluations",
            "400",
            "--restarts",
            "1",
            "--out",
            s(&out),
        ]));
        (out, stdout)
    })
}

#[test]
fn excite_writes_a_rest_to_rest_1khz_trajectory_within_limits_better_conditioned() {
    let (path, stdout) = ur5_traj();
    let t = Table::parse(&std::fs::read_to_string(path).unwrap());
    let joints = [
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ];
    let mut expected = vec!["t".to_string()];
    for p in ["q", "dq", "ddq"] {
        expected.extend(joints.iter().map(|j| format!("{p}.{j}")));
    }
    assert_eq!(t.header, expected);
    let time = t.column("t");
    assert_eq!(time.len(), 10_001, "10 s at 1 kHz, both ends");
    for w in time.windows(2) {
        assert!((w[1] - w[0] - 1e-3).abs() < 1e-9, "{w:?}");
    }
    // the URDF's limits scaled by the default 0.9 about the middle of each range (all
    // symmetric about 0 on the UR5)
    let model = load(&repo("robots/ur5.urdf"));
    let limits: Vec<(f64, f64)> = model
        .coords()
        .iter()
        .map(|c| (c.upper.unwrap(), c.velocity_limit.unwrap()))
        .collect();
    let last = time.len() - 1;
    for (j, name) in joints.iter().enumerate() {
        let (q, dq, ddq) = (
            t.column(&format!("q.{name}")),
            t.column(&format!("dq.{name}")),
            t.column(&format!("ddq.{name}")),
        );
        let (range, vel) = limits[j];
        assert!(q.iter().all(|v| v.abs() <= 0.9 * range + 1e-9), "{name}");
        assert!(dq.iter().all(|v| v.abs() <= 0.9 * vel + 1e-9), "{name}");
        for k in [0, last] {
            assert!(
                dq[k].abs() < 1e-9 && ddq[k].abs() < 1e-9,
                "{name} not at rest at row {k}"
            );
        }
        assert!((q[0] - q[last]).abs() < 1e-9, "{name} ends where it starts");
        // the columns are each other's derivatives (central differences, 1 ms)
        for k in (1..last).step_by(97) {
            let v = (q[k + 1] - q[k - 1]) / 2e-3;
            let a = (dq[k + 1] - dq[k - 1]) / 2e-3;
            assert!((v - dq[k]).abs() < 1e-4, "{name} row {k}: {v} vs {}", dq[k]);
            assert!(
                (a - ddq[k]).abs() < 1e-3,
                "{name} row {k}: {a} vs {}",
                ddq[k]
            );
        }
        let peak = dq.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(peak > 0.3 * vel, "{name} hardly moves: peak {peak}");
    }
    let (initial, optimised) = conditions(stdout);
    assert!(
        optimised < 0.9 * initial,
        "optimised {optimised} vs initial {initial}"
    );
    assert!(stdout.contains("self-collision: none"), "{stdout}");
}

#[test]
fn excite_refuses_a_duration_that_is_not_whole_periods() {
    let dir = temp_dir("excite-bad");
    let o = run(&[
        "excite",
        "--urdf",
        &repo("robots/planar_2link.urdf"),
        "--duration",
        "7",
        "--out",
        s(&dir.join("t.csv")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains("--duration") && err.contains("period"),
        "{err}"
    );
    assert!(!dir.join("t.csv").exists());
}

/// A scenario for `urdf` tracking `traj` (computed torque, 1 kHz control).
fn file_scenario(dir: &Path, urdf: &str, traj: &Path, extra: &str) -> PathBuf {
    let sc = dir.join("scenario.toml");
    std::fs::write(
        &sc,
        format!(
            "name = \"excite-track\"\n[robot]\nurdf = \"{urdf}\"\n{extra}\n[sim]\nduration = 10.0\ncontrol_dt = 0.001\nsim_dt = 0.0002\n\
             [trajectory]\nfile = \"{}\"\n[estimator]\nobserver = \"dob\"\ncutoff_hz = 40.0\n",
            traj.display()
        ),
    )
    .unwrap();
    sc
}

#[test]
fn simulate_tracks_a_trajectory_file_and_refuses_one_beyond_the_limits() {
    let (traj, _) = ur5_traj();
    let dir = temp_dir("excite-track");
    let sc = file_scenario(&dir, &repo("robots/ur5.urdf"), traj, "");
    let out = dir.join("out");
    ok(&run(&["simulate", s(&sc), "--out", s(&out)]));
    let log = Table::parse(&std::fs::read_to_string(out.join("log.csv")).unwrap());
    let reference = Table::parse(&std::fs::read_to_string(traj).unwrap());
    let (tl, tr) = (log.column("t"), reference.column("t"));
    let q = log.column("q.elbow_joint");
    let q_ref = reference.column("q.elbow_joint");
    let mut worst = 0.0f64;
    for (k, t) in tl.iter().enumerate() {
        let r = ((t * 1000.0).round() as usize).min(tr.len() - 1);
        worst = worst.max((q[k] - q_ref[r]).abs());
    }
    let swing = q_ref.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - q_ref.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(swing > 0.5, "elbow swing {swing}");
    assert!(
        worst < 0.02 * swing,
        "tracking error {worst} rad of a {swing} rad swing"
    );

    // the same file sped up (time compressed) until its fastest joint, relative to its limit,
    // is 10 % over the URDF's velocity limit: refused at load
    let limits: Vec<f64> = load(&repo("robots/ur5.urdf"))
        .coords()
        .iter()
        .map(|c| c.velocity_limit.unwrap())
        .collect();
    let dq_columns: Vec<&String> = reference
        .header
        .iter()
        .filter(|h| h.starts_with("dq."))
        .collect();
    assert_eq!(dq_columns.len(), limits.len());
    let speed = 1.1
        * dq_columns
            .iter()
            .zip(&limits)
            .map(|(c, v)| {
                let peak = reference
                    .column(c)
                    .iter()
                    .fold(0.0f64, |m, x| m.max(x.abs()));
                v / peak
            })
            .fold(f64::INFINITY, f64::min);
    let text = std::fs::read_to_string(traj).unwrap();
    let fast = dir.join("fast.csv");
    let mut lines = text.lines();
    let mut out_text = format!("{}\n", lines.next().unwrap());
    for l in lines {
        let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        let n = (v.len() - 1) / 3;
        let row: Vec<String> = v
            .iter()
            .enumerate()
            .map(|(i, x)| match i {
                0 => format!("{}", x / speed),
                i if i <= n => format!("{x}"),
                i if i <= 2 * n => format!("{}", x * speed),
                _ => format!("{}", x * speed * speed),
            })
            .collect();
        out_text.push_str(&row.join(","));
        out_text.push('\n');
    }
    std::fs::write(&fast, out_text).unwrap();
    let sc = file_scenario(&dir, &repo("robots/ur5.urdf"), &fast, "");
    let o = run(&["simulate", s(&sc), "--out", s(&dir.join("out-fast"))]);
    assert_ne!(o.status.code(), Some(0));
    let err = stderr(&o);
    assert!(
        err.contains("trajectory.file") && err.contains("joint '"),
        "{err}"
    );
}

/// `‖θ̂ − θ‖ / ‖θ‖` of `identify --params base --json` from a URDF with wrong masses, against
/// the base parameters of the true URDF (the plant's).
fn base_error(log: &Path, wrong: &Path, truth: &str) -> f64 {
    let fit = |urdf: &str| -> serde_json::Value {
        let out = ok(&run(&[
            "identify",
            "--urdf",
            urdf,
            "--lock",
            "panda_finger_joint1=0.02",
            "--log",
            s(log),
            "--params",
            "base",
            "--json",
        ]));
        serde_json::from_str(&out).expect("JSON")
    };
    let (est, tru) = (fit(s(wrong)), fit(truth));
    let (mut num, mut den) = (0.0, 0.0);
    let (pe, pt) = (
        est["params"].as_array().unwrap(),
        tru["params"].as_array().unwrap(),
    );
    assert_eq!(pe.len(), pt.len());
    for (e, t) in pe.iter().zip(pt) {
        assert_eq!(e["name"], t["name"]);
        let (v, n) = (e["value"].as_f64().unwrap(), t["nominal"].as_f64().unwrap());
        num += (v - n) * (v - n);
        den += n * n;
    }
    (num / den).sqrt()
}

/// Issue 14: on the Panda, excite's trajectory has at most a third of the initial multi-sine's
/// condition number, within limits and free of self-collision; simulated with q̇ noise
/// (examples/excite_panda.toml), `identify --params base` from a URDF with three links' masses
/// wrong recovers the true base parameters within 1 %, better than from a random trajectory
/// of the same length and harmonics.
/// `cargo test --release --test integration cli_excite::panda -- --ignored --nocapture`
#[test]
#[ignore = "minutes: the Panda search and two simulations (README, Excitation design)"]
fn panda_excitation_identifies_the_base_parameters_within_one_percent() {
    let dir = temp_dir("excite-panda");
    let urdf = repo("robots/panda/panda.urdf");
    let lock = ["--lock", "panda_finger_joint1=0.02"];
    let traj = |name: &str, extra: &[&str]| -> (PathBuf, String) {
        let out = dir.join(name);
        let mut args = vec!["excite", "--urdf", &urdf, "--out", s(&out)];
        args.extend_from_slice(&lock);
        args.extend_from_slice(extra);
        let stdout = ok(&run(&args));
        eprintln!("{stdout}");
        (out, stdout)
    };
    let (optimised, stdout) = traj("optimised.csv", &[]);
    let (initial, best) = conditions(&stdout);
    assert!(
        best <= initial / 3.0,
        "optimised {best} vs initial {initial}"
    );
    assert!(stdout.contains("self-collision: none"), "{stdout}");
    assert!(
        stdout.contains("position 0.00e0, velocity 0.00e0"),
        "{stdout}"
    );
    let (random, _) = traj(
        "random.csv",
        &["--initial", "random", "--seed", "11", "--evaluations", "0"],
    );

    let example = std::fs::read_to_string(repo("examples/excite_panda.toml")).unwrap();
    let wrong = dir.join("panda-wrong.urdf");
    std::fs::write(
        &wrong,
        scale_links(
            &std::fs::read_to_string(&urdf).unwrap(),
            &[
                ("panda_link2", 1.3),
                ("panda_link4", 0.8),
                ("panda_link6", 1.25),
            ],
        ),
    )
    .unwrap();
    let mut errors = Vec::new();
    for (name, file) in [("optimised", &optimised), ("random", &random)] {
        let sc = dir.join(format!("{name}.toml"));
        let text = example
            .replace("../robots/panda/panda.urdf", &urdf)
            .replace("../out/excite_panda_traj.csv", s(file));
        assert_ne!(text, example);
        std::fs::write(&sc, text).unwrap();
        let out = dir.join(format!("sim-{name}"));
        ok(&run(&["simulate", s(&sc), "--out", s(&out)]));
        let e = base_error(&out.join("log.csv"), &wrong, &urdf);
        eprintln!("{name}: base-parameter error {e:.5}");
        errors.push(e);
    }
    assert!(
        errors[0] <= 0.01,
        "optimised trajectory: error {}",
        errors[0]
    );
    assert!(
        errors[0] < errors[1],
        "optimised {} vs random {}",
        errors[0],
        errors[1]
    );
}
