//! `sensorless calibrate` and `estimate --contacts` through the binary: thresholds that do not
//! fire in free motion (on the real Panda log of Gaz et al. 2019 when it is present), a contact
//! in a calibration log reported instead of absorbed, the binding output columns.

use crate::common::{run_bin as run, stderr_text};
use crate::common_sim::*;
use std::process::Output;

/// The run's stderr, once it succeeded.
fn ok(o: &Output, what: &str) -> String {
    let err = stderr_text(o);
    assert!(o.status.success(), "{what} failed: {err}");
    err
}

/// The columns `--contacts` adds, in order (interfaces.md; the last two say how ambiguous).
const CONTACT_COLUMNS: [&str; 11] = [
    "collision",
    "contact_link",
    "contact.x",
    "contact.y",
    "contact.z",
    "contact_fx",
    "contact_fy",
    "contact_fz",
    "contact_residual",
    "contact_candidates",
    "contact_spread",
];

/// The `collision` column and `t` of an `estimate --contacts` output.
fn collisions(path: &std::path::Path) -> (Vec<String>, Vec<(f64, u8)>) {
    let text = std::fs::read_to_string(path).expect("read estimate output");
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    let ic = header
        .iter()
        .position(|h| h == "collision")
        .expect("collision column");
    let rows = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), header.len(), "row width: {l}");
            (f[0].parse().unwrap(), f[ic].parse().unwrap())
        })
        .collect();
    (header, rows)
}

#[test]
fn gaz2019_calibrated_on_70_percent_flags_nothing_in_the_last_30() {
    let dir = repo("../shared/realdata/panda_gaz2019");
    let log = format!("{dir}/log.csv");
    let urdf = format!("{dir}/panda_arm.urdf");
    if !std::path::Path::new(&log).is_file() {
        eprintln!("skipped: {log} is absent");
        return;
    }
    let text = std::fs::read_to_string(&log).unwrap();
    let t_end: f64 = text
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let split = 0.7 * t_end;
    let tmp = temp_dir("gaz-contacts");
    let th = tmp.join("thresholds.toml");
    let out = tmp.join("est.csv");
    // the log's URDF names its collision meshes as example-robot-data's package; robots/panda
    // ships the same STL files: lay them out as that package
    let pkg = tmp.join("erd");
    let mesh_dir = pkg.join("robots/panda_description/meshes");
    std::fs::create_dir_all(&mesh_dir).unwrap();
    let _ = std::fs::remove_file(mesh_dir.join("collision"));
    std::os::unix::fs::symlink(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/panda/meshes/collision"),
        mesh_dir.join("collision"),
    )
    .unwrap();
    let package = format!("example-robot-data={}", pkg.display());
    let err = ok(
        &run(&[
            "calibrate",
            "--urdf",
            &urdf,
            "--log",
            &log,
            "--until",
            &split.to_string(),
            "--out",
            th.to_str().unwrap(),
        ]),
        "calibrate",
    );
    assert!(
        !err.contains("heavy tail"),
        "free motion read as contact: {err}"
    );
    ok(
        &run(&[
            "estimate",
            "--urdf",
            &urdf,
            "--log",
            &log,
            "--contacts",
            "--thresholds",
            th.to_str().unwrap(),
            "--package-path",
            &package,
            "--out",
            out.to_str().unwrap(),
        ]),
        "estimate --contacts",
    );
    let (header, rows) = collisions(&out);
    assert_eq!(
        &header[header.len() - CONTACT_COLUMNS.len()..],
        CONTACT_COLUMNS
    );
    let tail: Vec<_> = rows.iter().filter(|r| r.0 >= split).collect();
    assert!(tail.len() > 5000, "{} rows after the split", tail.len());
    let flagged: Vec<_> = tail.iter().filter(|r| r.1 != 0).collect();
    assert!(
        flagged.is_empty(),
        "{} of {} flagged, first at t = {}",
        flagged.len(),
        tail.len(),
        flagged[0].0
    );
}

/// Gaussian noise of standard deviation `sigma` (rad/s) on the logged velocities: a real
/// encoder's velocity is never exact, and a noise-free residual has no scale to test against.
pub fn add_velocity_noise(log: &mut SimLog, sigma: f64, seed: u64) {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let nd = Normal::new(0.0, sigma).unwrap();
    for s in &mut log.samples {
        for v in s.dq.iter_mut() {
            *v += nd.sample(&mut rng);
        }
    }
}

/// A 6 s log of the planar 3-link arm in motion with a 30 N push at its tip from 3.0 to 3.3 s.
fn pushed_log(dir: &std::path::Path) -> (String, String) {
    let urdf = repo("robots/planar_3link.urdf");
    let plant = load(&urdf);
    let frame = plant.frames()[plant.default_frame()].name.clone();
    let mut spec = SimSpec::new(
        plant,
        &frame,
        6.0,
        ramp_in(
            sines_reference(vec![0.3, 0.6, -0.4], vec![0.5, 0.4, 0.4], vec![1.1, 2.3]),
            0.5,
        ),
    );
    spec.force = Box::new(|t| {
        if (3.0..3.3).contains(&t) {
            [30.0, 0.0, 0.0]
        } else {
            [0.0; 3]
        }
    });
    let mut log = simulate(&spec);
    add_velocity_noise(&mut log, 2e-3, 7);
    let path = dir.join("log.csv");
    log.write(&path, true);
    (urdf, path.to_str().unwrap().to_string())
}

#[test]
fn calibrate_reports_a_contact_in_its_log_and_leaves_it_out() {
    let tmp = temp_dir("calib-contact");
    let (urdf, log) = pushed_log(&tmp);
    let th_all = tmp.join("all.toml");
    let th_free = tmp.join("free.toml");
    let err = ok(
        &run(&[
            "calibrate",
            "--urdf",
            &urdf,
            "--log",
            &log,
            "--out",
            th_all.to_str().unwrap(),
        ]),
        "calibrate",
    );
    assert!(err.contains("heavy tail from t = "), "{err}");
    // the stretch named covers the push
    let line = err.lines().find(|l| l.contains("heavy tail")).unwrap();
    let nums: Vec<f64> = line
        .split("t = ")
        .skip(1)
        .map(|s| s.split_whitespace().next().unwrap().parse().unwrap())
        .collect();
    assert!(
        nums[0] <= 3.05 && nums[1] >= 3.25 && nums[1] < 3.6,
        "{line}"
    );
    let err = ok(
        &run(&[
            "calibrate",
            "--urdf",
            &urdf,
            "--log",
            &log,
            "--until",
            "2.9",
            "--out",
            th_free.to_str().unwrap(),
        ]),
        "calibrate clean window",
    );
    assert!(!err.contains("heavy tail"), "{err}");
    // thresholds from the log with the push are not raised by it
    let read = |p: &std::path::Path| -> Vec<f64> {
        let v: toml::Table = std::fs::read_to_string(p).unwrap().parse().unwrap();
        v["joint"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| j["contact"]["constant"].as_float().unwrap())
            .collect()
    };
    let (all, free) = (read(&th_all), read(&th_free));
    for (a, f) in all.iter().zip(&free) {
        assert!(*a < 2.0 * f, "contact levels {all:?} vs clean {free:?}");
    }
    // and estimate with them finds the push, not the free motion
    let out = tmp.join("est.csv");
    ok(
        &run(&[
            "estimate",
            "--urdf",
            &urdf,
            "--log",
            &log,
            "--contacts",
            "--thresholds",
            th_all.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]),
        "estimate",
    );
    let (_, rows) = collisions(&out);
    let during = rows
        .iter()
        .filter(|r| (3.05..3.3).contains(&r.0))
        .filter(|r| r.1 > 0)
        .count();
    let outside = rows
        .iter()
        .filter(|r| r.0 > 1.0 && !(2.95..3.5).contains(&r.0))
        .filter(|r| r.1 > 0)
        .count();
    assert!(during > 200, "{during} samples of the push detected");
    assert_eq!(outside, 0, "false positives outside the push");
}

/// A CSV with a header as rows of strings (link names and empty fields among the numbers).
pub fn read_csv(path: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).expect("read csv");
    let mut lines = text.lines();
    let header = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (header, rows)
}

/// The contact markers of an arm figure (src/plot_contact.rs), legend left out: the true
/// contacts are hollow black circles, the estimates filled red ones, one per contact and view.
pub fn arm_figure_markers(path: &std::path::Path) -> (usize, usize) {
    let svg = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let circles: Vec<&str> = svg
        .split("<circle")
        .skip(1)
        .map(|c| c.split('>').next().unwrap_or(""))
        .collect();
    let count = |pred: &dyn Fn(&str) -> bool| circles.iter().filter(|c| pred(c)).count();
    let truth = count(&|c| c.contains("fill=\"none\"") && c.contains("stroke=\"#000000\""));
    let est = count(&|c| c.contains("fill=\"#D62728\""));
    // the legend shows one marker of each kind present, in each of the two views
    let legend = |n: usize, label: &str| {
        if svg.contains(label) {
            n.saturating_sub(2)
        } else {
            assert_eq!(n, 0, "{}: {n} markers without a legend", path.display());
            0
        }
    };
    (
        legend(truth, "true point, force"),
        legend(est, "estimated point, force"),
    )
}

/// End to end through the binary: `simulate examples/panda_push.toml` (5 N pushes on Panda
/// links 3–7 in turn), then `estimate --contacts --plot` on its `log.csv`, scored against the
/// truth columns of its `timeseries.csv`: each push detected within 25 ms of the force reaching
/// 5 N, the right link on ≥ 95 % of the samples from 20 ms after detection to the push's end;
/// the point and force errors are printed (README's collision section); both figures written,
/// and `simulate`'s `contact_arm.svg` holds the true and the estimated contacts.
#[test]
fn panda_push_scenario_scored_against_its_truth_through_the_binary() {
    let tmp = temp_dir("panda-push-e2e");
    let sim_dir = tmp.join("sim");
    ok(
        &run(&[
            "simulate",
            &repo("examples/panda_push.toml"),
            "--out",
            sim_dir.to_str().unwrap(),
        ]),
        "simulate",
    );
    let est = tmp.join("est.csv");
    let plot = tmp.join("est.svg");
    let err = ok(
        &run(&[
            "estimate",
            "--urdf",
            &repo("robots/panda/panda.urdf"),
            "--lock",
            "panda_finger_joint1=0.02",
            "--log",
            sim_dir.join("log.csv").to_str().unwrap(),
            "--config",
            sim_dir.join("estimator.toml").to_str().unwrap(),
            "--contacts",
            "--out",
            est.to_str().unwrap(),
            "--plot",
            plot.to_str().unwrap(),
        ]),
        "estimate --contacts",
    );
    for fig in ["est_contact_residual.svg", "est_contact_arm.svg"] {
        let svg = std::fs::read_to_string(tmp.join(fig)).expect(fig);
        assert!(svg.contains("<svg") && svg.len() > 10_000, "{fig}: {err}");
    }
    // simulate's own arm figure: the plant's true contacts beside the in-loop pipeline's
    // estimates, one of each per push, in both views (estimate's has no truth to draw)
    let (truth_marks, est_marks) = arm_figure_markers(&sim_dir.join("contact_arm.svg"));
    assert!(
        truth_marks >= 2 * 5 && est_marks >= 2 * 5,
        "contact_arm.svg: {truth_marks} true and {est_marks} estimated markers for 5 pushes in 2 views"
    );
    let (truth_est, _) = arm_figure_markers(&tmp.join("est_contact_arm.svg"));
    assert_eq!(truth_est, 0, "estimate drew true contacts it cannot know");
    let residual_svg = std::fs::read_to_string(tmp.join("est_contact_residual.svg")).unwrap();
    assert!(residual_svg.contains("panda_joint7") && residual_svg.contains("collision level"));
    let (th, truth) = read_csv(&sim_dir.join("timeseries.csv"));
    // `f_true` is the force at the scenario's frame (panda_link8): the pushes act on links
    // 3–7, so it stays zero and the truth is in contact_true_* (and tau_ext_true.*)
    let f_frame = th.iter().position(|x| x == "f_true.x").expect("f_true.x");
    assert!(
        truth
            .iter()
            .all(|r| (0..3).all(|a| r[f_frame + a].parse::<f64>() == Ok(0.0))),
        "f_true is non-zero with the pushes on links 3–7 only"
    );
    let (eh, rows) = read_csv(&est);
    assert_eq!(
        truth.len(),
        rows.len(),
        "one estimate row per simulated sample"
    );
    let ti = |h: &[String], n: &str| h.iter().position(|x| x == n).expect(n);
    let num = |r: &[String], i: usize| r[i].parse::<f64>().unwrap_or(f64::NAN);
    let (t_link, t_p, t_f) = (
        ti(&th, "contact_true_link"),
        ti(&th, "contact_true.x"),
        ti(&th, "contact_true_fx"),
    );
    let (e_col, e_link, e_p, e_f) = (
        ti(&eh, "collision"),
        ti(&eh, "contact_link"),
        ti(&eh, "contact.x"),
        ti(&eh, "contact_fx"),
    );
    let mut failures = Vec::new();
    // the scenario is physical: each push acts at a point of its link's collision surface and
    // pushes into it (else no point of the surface explains the torques and no estimator could
    // find the truth)
    let model = sensorless::model::Model::from_urdf_file(
        &repo("robots/panda/panda.urdf"),
        &sensorless::model::BuildOptions {
            locks: vec![("panda_finger_joint1".to_string(), 0.02)],
            ..Default::default()
        },
    )
    .expect("Panda loads");
    let geo = sensorless::geometry::RobotGeometry::build(&model, &Default::default())
        .expect("Panda collision geometry");
    let q_cols: Vec<usize> = model
        .coord_names()
        .iter()
        .map(|j| ti(&th, &format!("q.{j}")))
        .collect();
    let mut ws = sensorless::dynamics::Workspace::new(&model);
    for link in [
        "panda_link3",
        "panda_link4",
        "panda_link5",
        "panda_link6",
        "panda_link7",
    ] {
        let on: Vec<usize> = (0..truth.len())
            .filter(|&k| truth[k][t_link] == link)
            .collect();
        assert!(!on.is_empty(), "no push on {link} in the scenario's truth");
        {
            let k = on[on.len() / 2];
            let q: Vec<f64> = q_cols.iter().map(|&c| num(&truth[k], c)).collect();
            let frame = model.frame_id(link).expect("link");
            let body = model.frames()[frame].body.expect("moving link");
            let pose = sensorless::dynamics::frame_pose(&model, &mut ws, &q, frame);
            let p = nalgebra::Vector3::new(
                num(&truth[k], t_p),
                num(&truth[k], t_p + 1),
                num(&truth[k], t_p + 2),
            );
            let f = nalgebra::Vector3::new(
                num(&truth[k], t_f),
                num(&truth[k], t_f + 1),
                num(&truth[k], t_f + 2),
            );
            let local = pose.rot.transpose() * (p - pose.trans);
            let pr = geo.body(body).closest_point(&local).expect("geometry");
            let inward = -(pose.rot * pr.surface.normal).dot(&f) / f.norm();
            assert!(
                pr.distance < 2e-3 && inward > 0.5,
                "{link}: the scenario's point is {:.1} mm from the surface, force·(−n)/|f| = {inward:.2}",
                pr.distance * 1e3
            );
        }
        let fnorm = |k: usize| {
            (0..3)
                .map(|a| num(&truth[k], t_f + a).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let peak = on.iter().map(|&k| fnorm(k)).fold(0.0, f64::max);
        let cross = *on
            .iter()
            .find(|&&k| fnorm(k) >= 5.0f64.min(0.99 * peak))
            .unwrap();
        let t = |k: usize| num(&rows[k], 0);
        let det = on
            .iter()
            .copied()
            .find(|&k| k >= cross && num(&rows[k], e_col) >= 1.0);
        let Some(det) = det else {
            failures.push(format!("{link}: never detected"));
            continue;
        };
        let delay = t(det) - t(cross);
        let scored: Vec<usize> = on
            .iter()
            .copied()
            .filter(|&k| t(k) >= t(det) + 0.02)
            .collect();
        let right: Vec<usize> = scored
            .iter()
            .copied()
            .filter(|&k| rows[k][e_link] == link)
            .collect();
        let isolation = right.len() as f64 / scored.len().max(1) as f64;
        let mut perr: Vec<f64> = right
            .iter()
            .map(|&k| {
                (0..3)
                    .map(|a| (num(&rows[k], e_p + a) - num(&truth[k], t_p + a)).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect();
        perr.sort_by(f64::total_cmp);
        // the force where the pipeline says the torques determine it (empty fields otherwise)
        let with_force: Vec<usize> = right
            .iter()
            .copied()
            .filter(|&k| !rows[k][e_f].is_empty())
            .collect();
        let mut candidates: Vec<f64> = right
            .iter()
            .map(|&k| num(&rows[k], ti(&eh, "contact_candidates")))
            .collect();
        candidates.sort_by(f64::total_cmp);
        let median_candidates = candidates.get(candidates.len() / 2).copied().unwrap_or(0.0);
        let ferr = (with_force
            .iter()
            .map(|&k| {
                (0..3)
                    .map(|a| (num(&rows[k], e_f + a) - num(&truth[k], t_f + a)).powi(2))
                    .sum::<f64>()
                    / fnorm(k).powi(2)
            })
            .sum::<f64>()
            / with_force.len().max(1) as f64)
            .sqrt();
        let force_text = if with_force.is_empty() {
            "force undetermined on every sample".to_string()
        } else {
            format!(
                "force RMS {:.1} % on {:.0} % of the samples (undetermined on the rest)",
                ferr * 100.0,
                100.0 * with_force.len() as f64 / right.len().max(1) as f64
            )
        };
        eprintln!(
            "{link}: delay {:.1} ms, isolation {:.1} %, median point error {:.1} mm, {force_text}, median candidates {median_candidates}",
            delay * 1e3,
            isolation * 100.0,
            perr.get(perr.len() / 2).copied().unwrap_or(f64::NAN) * 1e3,
        );
        // a force given is within the 10 % RMS target; on link 3 the torques never determine
        // it (the axes of joints 1–3 meet at the shoulder: a force along the line from there to
        // the point makes no torque, tests/contact_pipeline.rs) and the pipeline must say so,
        // leaving it empty, with the point's ambiguity in contact_candidates
        let given = with_force.len() as f64 / right.len().max(1) as f64;
        if !with_force.is_empty() && ferr > 0.1 {
            failures.push(format!(
                "{link}: force RMS {ferr} on the {:.0} % of samples where given",
                given * 100.0
            ));
        }
        if link == "panda_link3" && (given > 0.05 || median_candidates <= 1.0) {
            failures.push(format!(
                "{link}: force given on {:.0} % of the samples, median candidates {median_candidates}: the torques do not determine it",
                given * 100.0
            ));
        }
        if delay > 0.025 {
            failures.push(format!("{link}: delay {delay} s"));
        }
        if isolation < 0.95 {
            failures.push(format!("{link}: isolation {isolation}"));
        }
        // the survey's targets: 2 cm with ≥ 5 joints upstream (links 5–7), 5 cm on link 4
        let median_error = perr.get(perr.len() / 2).copied().unwrap_or(f64::INFINITY);
        // link 3 (3 joints upstream, 5 unknowns): met, or the ambiguity reported
        let target = match link {
            "panda_link3" if median_candidates > 1.0 => None,
            "panda_link3" | "panda_link4" => Some(0.05),
            _ => Some(0.02),
        };
        if let Some(target) = target.filter(|&m| median_error > m) {
            failures.push(format!(
                "{link}: median point error {median_error} m > {target} m"
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
