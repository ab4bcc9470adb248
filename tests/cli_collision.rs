//! `examples/panda_collision.toml` through the binary: the Panda moves link 6 into a box at
//! about 0.3 m/s and reacts to what its own estimator detects. With `stop` the peak true
//! contact force is at most half of the run without reaction (`--set reaction.kind=none`), and
//! `retract` and `comply` lower it too; the plant's truth puts the contact on link 6, and
//! `estimate --contacts` on the run's own log isolates link 6.

use crate::cli_contacts::read_csv;
use crate::common::{path_str, run_bin, stderr_text};
use crate::common_sim::*;
use serde_json::Value;
use std::path::Path;

fn simulate(out: &Path, kind: &str) -> Value {
    let set = format!("reaction.kind={kind}");
    let scenario = repo("examples/panda_collision.toml");
    let o = run_bin(&["simulate", &scenario, "--out", path_str(out), "--set", &set]);
    assert!(
        o.status.success(),
        "simulate ({kind}) failed: {}",
        stderr_text(&o)
    );
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    let s: Value = serde_json::from_str(&text).expect("summary is JSON");
    s["collision"].clone()
}

fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"))
}

#[test]
fn reactions_lower_the_peak_force_and_the_contact_is_isolated_on_link_6() {
    let dir = temp_dir("collision");
    let mut peak = std::collections::BTreeMap::new();
    for kind in ["none", "stop", "retract", "comply"] {
        let c = simulate(&dir.join(kind), kind);
        let f = c["peak_force_n"].as_f64().expect("peak_force_n");
        assert_eq!(c["true_link"], "panda_link6", "{kind}: {c}");
        assert_eq!(c["reaction"], kind, "{kind}: {c}");
        let delay = c["detection_delay_s"].as_f64().expect("detected");
        assert!((0.0..=0.025).contains(&delay), "{kind}: delay {delay} s");
        assert_eq!(c["isolated_link"], "panda_link6", "{kind}: {c}");
        if kind == "none" {
            assert!(c["reaction_start_s"].is_null());
        } else {
            let start = c["reaction_start_s"].as_f64().expect("reaction started");
            let detect = c["detection_time_s"].as_f64().unwrap();
            assert!(start >= c["first_flag_s"].as_f64().unwrap() && start <= detect + 1e-9);
        }
        // the arm figure: the box contact's truth and the in-loop pipeline's estimate
        let (truth_marks, est_marks) =
            crate::cli_contacts::arm_figure_markers(&dir.join(kind).join("contact_arm.svg"));
        assert!(
            truth_marks >= 2 && est_marks >= 2,
            "{kind}: contact_arm.svg has {truth_marks} true, {est_marks} estimated markers"
        );
        peak.insert(kind, (f, c));
    }
    let none = peak["none"].0;
    eprintln!(
        "peak contact force: none {none:.1} N, stop {:.1} N, retract {:.1} N, comply {:.1} N",
        peak["stop"].0, peak["retract"].0, peak["comply"].0
    );
    assert!(
        peak["stop"].0 <= 0.5 * none,
        "stop {:?} vs none {none}",
        peak["stop"]
    );
    assert!(
        peak["retract"].0 < none,
        "retract {:?} vs none {none}",
        peak["retract"]
    );
    assert!(
        peak["comply"].0 < none,
        "comply {:?} vs none {none}",
        peak["comply"]
    );
    // stop holds the arm at the box; retract ends ≈ its 5 cm away from it
    let d = |k: &str| {
        peak[k].1["final_distance_m"]
            .as_f64()
            .expect("final distance")
    };
    assert!(d("stop").abs() < 0.005, "stop ends at {} m", d("stop"));
    assert!(d("retract") > 0.03, "retract ends at {} m", d("retract"));

    // the truth columns of the run without reaction: link 6, the force pushing out of the box
    let run = dir.join("none");
    let (h, rows) = read_csv(&run.join("timeseries.csv"));
    let (il, ifx) = (col(&h, "contact_true_link"), col(&h, "contact_true_fx"));
    let touched: Vec<&Vec<String>> = rows.iter().filter(|r| !r[il].is_empty()).collect();
    assert!(touched.len() > 100, "{} rows in contact", touched.len());
    assert!(touched.iter().all(|r| r[il] == "panda_link6"));
    let fx: Vec<f64> = touched.iter().map(|r| r[ifx].parse().unwrap()).collect();
    assert!(
        fx.iter().all(|f| *f <= 0.0),
        "the box's −x face pushes along −x"
    );
    // `f_true` is the force at the scenario's frame (the flange): the box touches link 6, so
    // the truth is in contact_true_* (and tau_ext_true.*) only
    let f_frame = col(&h, "f_true.x");
    assert!(
        rows.iter()
            .all(|r| (0..3).all(|a| r[f_frame + a].parse::<f64>().unwrap() == 0.0)),
        "f_true is non-zero with the box on link 6 only"
    );

    // `estimate --contacts` on the run's own log isolates link 6 once the force is established
    let est = run.join("contacts.csv");
    let o = run_bin(&[
        "estimate",
        "--urdf",
        &repo("robots/panda/panda.urdf"),
        "--lock",
        "panda_finger_joint1=0.02",
        "--contacts",
        "--log",
        path_str(&run.join("log.csv")),
        "--config",
        path_str(&run.join("estimator.toml")),
        "--out",
        path_str(&est),
    ]);
    assert!(o.status.success(), "estimate failed: {}", stderr_text(&o));
    let (eh, erows) = read_csv(&est);
    let (ic, ilink) = (col(&eh, "collision"), col(&eh, "contact_link"));
    let (ify, ifz) = (col(&h, "contact_true_fy"), col(&h, "contact_true_fz"));
    let t_detect = peak["none"].1["detection_time_s"].as_f64().unwrap();
    // the samples from 20 ms after detection on where the true force is at least 5 N
    let mut judged = 0;
    let mut right = 0;
    for (e, tr) in erows.iter().zip(&rows) {
        assert_eq!(e[0], tr[0], "the same time grid");
        let force: f64 = if tr[il].is_empty() {
            0.0
        } else {
            [ifx, ify, ifz]
                .iter()
                .map(|&i| tr[i].parse::<f64>().unwrap().powi(2))
                .sum::<f64>()
                .sqrt()
        };
        if e[0].parse::<f64>().unwrap() >= t_detect + 0.02 && force >= 5.0 {
            judged += 1;
            assert_ne!(e[ic], "0", "contact missed at t = {}", e[0]);
            right += usize::from(e[ilink] == "panda_link6");
        }
    }
    assert!(judged > 100, "{judged} samples in contact");
    let rate = right as f64 / judged as f64;
    eprintln!("estimate --contacts: contact_link = panda_link6 on {right}/{judged} samples in contact from 20 ms after detection");
    assert!(rate >= 0.95, "isolation right on {rate:.3} of the samples");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `examples/panda_collision.toml` with its obstacle replaced by `obstacle` (TOML lines), the
/// URDF path made absolute, written into `dir`.
fn scenario_with_obstacle(dir: &Path, obstacle: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(repo("examples/panda_collision.toml")).unwrap();
    let start = text.find("\n[[obstacles]]").expect("an obstacle table");
    let end = text.find("\n[reaction]").expect("a reaction table");
    let text = format!(
        "{}\n[[obstacles]]\n{obstacle}\n{}",
        &text[..start],
        &text[end..]
    )
    .replace(
        "../robots/panda/panda.urdf",
        &repo("robots/panda/panda.urdf"),
    );
    let path = dir.join("scenario.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn simulate_file(path: &Path, out: &Path, sets: &[&str]) -> std::process::Output {
    let mut args = vec!["simulate", path_str(path), "--out", path_str(out)];
    for s in sets {
        args.extend(["--set", s]);
    }
    run_bin(&args)
}

#[test]
fn bad_obstacles_and_reactions_are_refused_naming_the_key() {
    let dir = temp_dir("collision-bad");
    for (obstacle, key) in [
        ("kind = \"sphere\"\nposition = [0.5, 0.0, 0.8]", "obstacles[0].radius"),
        (
            "kind = \"box\"\nposition = [0.5, 0.0, 0.8]\nsize = [0.2, -0.1, 0.2]",
            "obstacles[0].size",
        ),
        (
            "kind = \"capsule\"\nposition = [0.5, 0.0, 0.8]\nradius = 0.05\nlength = 0.2\nstiffness = -5.0",
            "obstacles[0].stiffness",
        ),
        (
            "kind = \"half_space\"\nposition = [0.0, 0.0, 0.0]\nradius = 0.1",
            "obstacles[0].radius",
        ),
        ("kind = \"cone\"\nposition = [0.0, 0.0, 0.0]", "kind"),
    ] {
        let path = scenario_with_obstacle(&dir, obstacle);
        let o = simulate_file(&path, &dir.join("out"), &[]);
        let err = stderr_text(&o);
        assert_eq!(o.status.code(), Some(2), "{obstacle}: {err}");
        assert!(
            err.contains(key) && err.contains("scenario.toml"),
            "{obstacle}: the message should name the file and {key}: {err}"
        );
    }
    let good = "kind = \"box\"\nposition = [0.465, 0.0, 0.80]\nsize = [0.2, 0.3, 0.2]";
    let path = scenario_with_obstacle(&dir, good);
    for (set, key) in [
        ("reaction.trigger=3", "reaction.trigger"),
        ("reaction.distance=-0.1", "reaction.distance"),
        ("reaction.kind=flee", "kind"),
    ] {
        let o = simulate_file(&path, &dir.join("out"), &[set]);
        let err = stderr_text(&o);
        assert_eq!(o.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(key), "{set}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stiff_obstacle_refines_the_rk4_step_and_says_so() {
    let dir = temp_dir("collision-stiff");
    let stiff =
        "kind = \"box\"\nposition = [0.465, 0.0, 0.80]\nsize = [0.2, 0.3, 0.2]\nstiffness = 1e7";
    let path = scenario_with_obstacle(&dir, stiff);
    let coarse = ["sim.duration=0.02", "sim.sim_dt=0.001"];
    let o = simulate_file(&path, &dir.join("out"), &coarse);
    let err = stderr_text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("too coarse for the plant's contact stiffness"),
        "the RK4 step is checked against the obstacle: {err}"
    );
    // the default 1e4 N/m needs no refinement at that step
    let soft = "kind = \"box\"\nposition = [0.465, 0.0, 0.80]\nsize = [0.2, 0.3, 0.2]";
    let path = scenario_with_obstacle(&dir, soft);
    let o = simulate_file(&path, &dir.join("out"), &coarse);
    let err = stderr_text(&o);
    assert!(
        o.status.success() && !err.contains("contact stiffness"),
        "{err}"
    );
    // 1e15 N/m (issue 16: the plant diverged with no detection) is refused at load, naming
    // the key, before anything is integrated
    let rigid =
        "kind = \"box\"\nposition = [0.465, 0.0, 0.80]\nsize = [0.2, 0.3, 0.2]\nstiffness = 1e15";
    let path = scenario_with_obstacle(&dir, rigid);
    let o = simulate_file(&path, &dir.join("out"), &[]);
    let err = stderr_text(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("obstacles[0].stiffness"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
