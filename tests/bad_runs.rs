//! `simulate` runs that are too long, fail half way, or outgrow the figures' copy (issue 16,
//! "Resources"): the bounds are named with their values, a failed run leaves the earlier
//! outputs and no temporary file, and a run longer than the figures keep still scores every
//! tick (the summary's metrics recomputed here from `timeseries.csv`).

use crate::common::{path_str, run_bin, stderr_text};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sensorless-bad-runs-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Every file of `dir` with its bytes, by name.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    names(dir)
        .into_iter()
        .map(|n| {
            let bytes = std::fs::read(dir.join(&n)).unwrap();
            (n, bytes)
        })
        .collect()
}

/// Absurd requests are refused at load (exit 2), naming the key and the limit they exceed.
#[test]
fn absurd_durations_and_steps_are_refused_naming_the_bound() {
    let cases = [
        (
            "paper-mass",
            "sim.duration=1e9",
            "`sim.duration`",
            "limit of 1e7 ticks",
        ),
        (
            "paper-mass",
            "sim.sim_dt=1e-12",
            "`sim.sim_dt`",
            "limit of 5e7",
        ),
        (
            "paper-hybrid",
            "contact.stiffness=1e15",
            "`contact.stiffness`",
            "limit of 5e7",
        ),
    ];
    for (scenario, set, key, bound) in cases {
        let d = scratch("absurd");
        let o = run_bin(&["simulate", scenario, "--set", set, "--out", path_str(&d)]);
        let e = stderr_text(&o);
        assert_eq!(o.status.code(), Some(2), "{set}: {e}");
        assert!(e.contains(key) && e.contains(bound), "{set}: {e}");
        assert!(!d.exists(), "{set}: an output folder was made");
    }
}

/// A run whose plant diverges after rows were streamed: exit 1 blaming the plant (not the
/// estimator), the earlier run's files untouched, no temporary file left; into a new folder,
/// no folder at all.
#[test]
fn a_run_failing_half_way_leaves_the_earlier_outputs_and_no_temporary_file() {
    let d = scratch("halfway");
    let out = path_str(&d);
    let o = run_bin(&[
        "simulate",
        "paper-mass",
        "--set",
        "sim.duration=0.5",
        "--out",
        out,
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    let before = snapshot(&d);
    let o = run_bin(&[
        "simulate",
        "paper-mass",
        "--set",
        "sim.control_dt=0.1",
        "--out",
        out,
    ]);
    let e = stderr_text(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("the plant lost tracking")
            && e.contains("joint1")
            && e.contains("sim.control_dt"),
        "{e}"
    );
    assert!(!e.contains("`estimator`"), "{e}");
    let after = snapshot(&d);
    assert!(
        before == after,
        "the earlier outputs changed: {:?}",
        names(&d)
    );
    let fresh = d.join("new").join("deeper");
    let o = run_bin(&[
        "simulate",
        "paper-mass",
        "--set",
        "sim.control_dt=0.1",
        "--out",
        path_str(&fresh),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr_text(&o));
    assert!(
        !d.join("new").exists(),
        "folders of a failed run left behind"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// Column `name` of a CSV read through the csv crate, as numbers.
fn column(header: &csv::StringRecord, rows: &[csv::StringRecord], name: &str) -> Vec<f64> {
    let c = header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    rows.iter().map(|r| r[c].parse().unwrap()).collect()
}

/// 25 s of `paper-force` (25 001 ticks, more than the 20 000 the figures keep): every tick is in
/// `timeseries.csv`, the figures are drawn, and `summary.json`'s force metrics and final
/// parameters are those recomputed here from the file over the force window.
#[test]
fn a_run_longer_than_the_figures_keep_is_scored_on_every_tick() {
    let d = scratch("long");
    let o = run_bin(&[
        "simulate",
        "paper-force",
        "--set",
        "sim.duration=25",
        "--out",
        path_str(&d),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    for f in ["fig6_parameters.svg", "fig7_observer.svg", "fig8_force.svg"] {
        assert!(d.join(f).is_file(), "{f} missing: {:?}", names(&d));
    }
    let mut r = csv::Reader::from_path(d.join("timeseries.csv")).unwrap();
    let header = r.headers().unwrap().clone();
    let rows: Vec<csv::StringRecord> = r.records().map(|x| x.unwrap()).collect();
    assert_eq!(rows.len(), 25_001);
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap();
    let w = [
        s["force"]["window_s"][0].as_f64().unwrap(),
        s["force"]["window_s"][1].as_f64().unwrap(),
    ];
    let t = column(&header, &rows, "t");
    let sigma = column(&header, &rows, "sigma_min");
    let axis = |p: &str| ["x", "y", "z"].map(|a| column(&header, &rows, &format!("{p}.{a}")));
    let (ft, fh) = (axis("f_true"), axis("f_hat"));
    let joints: Vec<String> = s["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j.as_str().unwrap().to_string())
        .collect();
    let tau: Vec<(Vec<f64>, Vec<f64>)> = joints
        .iter()
        .map(|j| {
            (
                column(&header, &rows, &format!("tau_ext_hat.{j}")),
                column(&header, &rows, &format!("tau_ext_true.{j}")),
            )
        })
        .collect();
    let (mut se, mut maxe, mut kept, mut total, mut st, mut nt) = (0.0, 0.0f64, 0, 0, 0.0, 0);
    for k in (0..t.len()).filter(|&k| t[k] >= w[0] && t[k] <= w[1]) {
        total += 1;
        for (hat, tru) in &tau {
            st += (hat[k] - tru[k]).powi(2);
            nt += 1;
        }
        if sigma[k] >= 0.1 {
            kept += 1;
            let e2: f64 = (0..3).map(|a| (fh[a][k] - ft[a][k]).powi(2)).sum();
            se += e2;
            maxe = maxe.max(e2.sqrt());
        }
    }
    assert!(kept > 1000, "{kept} samples kept");
    let close = |key: &str, want: f64| {
        let got = s["force"][key].as_f64().unwrap();
        assert!(
            (got - want).abs() <= 1e-9 * want.abs().max(1e-12),
            "{key}: summary {got}, recomputed {want}"
        );
    };
    close("rmse_n", (se / kept as f64).sqrt());
    close("max_err_n", maxe);
    close("tau_ext_rmse_nm", (st / nt as f64).sqrt());
    close("excluded_fraction", 1.0 - kept as f64 / total as f64);
    for p in s["params"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        let last = *column(&header, &rows, &format!("param.{name}"))
            .last()
            .unwrap();
        assert_eq!(p["final"].as_f64().unwrap(), last, "{name}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// `--out` naming an existing file: refused before the run (exit 2), the file untouched.
#[test]
fn an_out_that_is_a_file_is_refused_and_kept() {
    let d = scratch("outfile");
    std::fs::create_dir_all(&d).unwrap();
    let f = d.join("notes.txt");
    std::fs::write(&f, "keep me\n").unwrap();
    let o = run_bin(&["simulate", "paper-mass", "--out", path_str(&f)]);
    let e = stderr_text(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("--out") && e.contains("not a folder"), "{e}");
    assert_eq!(std::fs::read_to_string(&f).unwrap(), "keep me\n");
    assert_eq!(names(&d), ["notes.txt"]);
    std::fs::remove_dir_all(&d).unwrap();
}
