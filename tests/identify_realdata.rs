//! Issue 14 on the real Panda (`../shared/realdata/panda_gaz2019`, GPL-3.0 data that never
//! enters the project; skipped when absent): fit on the first 70 % (t ≤ 14.68 s), estimate over
//! the whole log, score the last 30 % (free motion: every estimated torque is model error).
//! `cargo test --release --test integration identify_realdata -- --ignored --nocapture` prints
//! the README's table ("A real robot").

use crate::common_sim::*;
use std::path::{Path, PathBuf};
use std::process::Command;

const SPLIT: f64 = 14.68;

fn data() -> Option<(String, String)> {
    let dir = format!(
        "{}/../shared/realdata/panda_gaz2019",
        env!("CARGO_MANIFEST_DIR")
    );
    let (urdf, log) = (format!("{dir}/panda_arm.urdf"), format!("{dir}/log.csv"));
    Path::new(&log).exists().then_some((urdf, log))
}

fn sensorless(args: &[&str]) -> std::process::Output {
    let o = Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// `identify ... --json` into a file; returns it and the JSON.
fn fit(urdf: &str, log: &str, extra: &[&str], name: &str) -> (PathBuf, serde_json::Value) {
    let mut args = vec![
        "identify", "--urdf", urdf, "--log", log, "--until", "14.68", "--json",
    ];
    args.extend_from_slice(extra);
    let o = sensorless(&args);
    let path = temp_dir("identify-realdata").join(name);
    std::fs::write(&path, &o.stdout).unwrap();
    (path, serde_json::from_slice(&o.stdout).unwrap())
}

/// Held-out scores of `estimate --fit FIT [--cutoff-hz C]` (`None`: the data-chosen bandwidth):
/// RMS τ̂_ext over all joints, RMS ‖f̂‖ at panda_link8 (rows with σ_min ≥ 0.1 m), per joint the
/// fraction of rows with |τ̂_ext| > 3·tau_ext_sd and the median sd, and the cutoff run.
fn held_out(
    urdf: &str,
    log: &str,
    fit: &Path,
    cutoff: Option<&str>,
) -> (f64, f64, Vec<(f64, f64)>, f64) {
    let mut args = vec![
        "estimate",
        "--urdf",
        urdf,
        "--log",
        log,
        "--fit",
        fit.to_str().unwrap(),
        "--frame",
        "panda_link8",
    ];
    if let Some(c) = cutoff {
        args.extend(["--cutoff-hz", c]);
    }
    let o = sensorless(&args);
    let t = Table::parse(&String::from_utf8(o.stdout).unwrap());
    let hz = t.rows.last().unwrap()[t.col("cutoff_hz")];
    let (tc, sc) = (t.col("t"), t.col("sigma_min"));
    let rows: Vec<&Vec<f64>> = t.rows.iter().filter(|r| r[tc] >= SPLIT).collect();
    let taus: Vec<usize> = (0..t.header.len())
        .filter(|&i| t.header[i].starts_with("tau_ext."))
        .collect();
    let tau = (rows
        .iter()
        .flat_map(|r| taus.iter().map(move |&i| r[i] * r[i]))
        .sum::<f64>()
        / (rows.len() * taus.len()) as f64)
        .sqrt();
    let f = [t.col("fx"), t.col("fy"), t.col("fz")];
    let kept: Vec<&&Vec<f64>> = rows.iter().filter(|r| r[sc] >= 0.1).collect();
    let force = (kept
        .iter()
        .map(|r| f.iter().map(|&i| r[i] * r[i]).sum::<f64>())
        .sum::<f64>()
        / kept.len() as f64)
        .sqrt();
    let calib = taus
        .iter()
        .map(|&i| {
            let name = t.header[i].trim_start_matches("tau_ext.");
            let s = t.col(&format!("tau_ext_sd.{name}"));
            let over = rows.iter().filter(|r| r[i].abs() > 3.0 * r[s]).count();
            let mut sd: Vec<f64> = rows.iter().map(|r| r[s]).collect();
            sd.sort_by(|a, b| a.total_cmp(b));
            (over as f64 / rows.len() as f64, sd[sd.len() / 2])
        })
        .collect();
    (tau, force, calib, hz)
}

#[test]
#[ignore = "reads ../shared/realdata (not part of the project)"]
fn panda_friction_models_physical_fits_and_calibrated_sd() {
    let Some((urdf, log)) = data() else {
        eprintln!("skipped: ../shared/realdata/panda_gaz2019 not found");
        return;
    };
    let mut table = Vec::new();
    for (params, friction, physical) in [
        ("base,friction", "viscous,coulomb", false),
        ("base,friction", "viscous,coulomb,offset", false),
        ("base,friction", "viscous,coulomb,offset,asymmetric", false),
        ("base,friction", "viscous,coulomb,offset,stribeck", false),
        ("base,friction", "all", false),
        ("base,friction", "viscous,coulomb,offset", true),
        ("masses,friction", "viscous,coulomb,offset", true),
    ] {
        let mut extra = vec!["--params", params, "--friction", friction];
        if physical {
            extra.push("--physical");
        }
        let name = format!("{params}-{friction}-{physical}.json");
        let (path, v) = fit(&urdf, &log, &extra, &name);
        let (tau, force, calib, _) = held_out(&urdf, &log, &path, Some("2"));
        let worst = calib.iter().map(|c| c.0).fold(0.0, f64::max);
        let sd: Vec<String> = calib.iter().map(|c| format!("{:.3}", c.1)).collect();
        eprintln!(
            "| `--params {params} --friction {friction}{}` | {tau:.4} N m | {force:.3} N | {:.2} % | {} |",
            if physical { " --physical" } else { "" },
            100.0 * worst,
            sd.join(", ")
        );
        table.push((params, friction, physical, tau, force, worst, v));
    }
    // the offset model reaches the targets: τ̂_ext ≤ 0.13 N m, ‖f̂‖ ≤ 0.75 N
    let (.., tau, force, worst, _) = &table[1];
    assert!(*tau <= 0.13 && *force <= 0.75, "{tau} N m, {force} N");
    // tau_ext_sd calibrated: |τ̂_ext| > 3 sd on at most 1 % of the held-out rows of each joint
    assert!(*worst <= 0.01, "{worst}");
    // the same fit at the data-chosen bandwidth and at forced cutoffs up to 40 Hz: the sd
    // follows the cutoff (measured per cutoff by identify), and the chooser, weighing the fit's
    // measured free-motion error against lag, reaches the targets by itself
    let offset_fit = [
        "--params",
        "base,friction",
        "--friction",
        "viscous,coulomb,offset",
    ];
    let (offset, _) = fit(&urdf, &log, &offset_fit, "offset.json");
    for cutoff in [None, Some("2"), Some("6.9"), Some("20"), Some("40")] {
        let (tau, force, calib, hz) = held_out(&urdf, &log, &offset, cutoff);
        let pct: Vec<String> = calib
            .iter()
            .map(|c| format!("{:.2}", 100.0 * c.0))
            .collect();
        eprintln!(
            "offset fit at {hz:.3} Hz{}: {tau:.4} N m, {force:.3} N; |tau_ext| > 3 sd on [{}] % of the held-out rows per joint",
            if cutoff.is_none() { " (data-chosen)" } else { "" },
            pct.join(", ")
        );
        let worst = calib.iter().map(|c| c.0).fold(0.0, f64::max);
        assert!(
            worst <= 0.01,
            "{cutoff:?} ({hz} Hz): {:.2} %",
            100.0 * worst
        );
        if cutoff.is_none() {
            assert!((2.0..=3.0).contains(&hz), "chosen {hz} Hz");
            assert!(
                tau <= 0.13 && force <= 0.75,
                "default: {tau} N m, {force} N"
            );
        }
    }
    // every friction model with the offset beats viscous + Coulomb
    for row in &table[1..5] {
        assert!(row.3 < table[0].3, "{} vs {}", row.3, table[0].3);
    }
    // physically consistent bodies (the interior-point solver): both targets, and no fitted
    // mass on a bound
    let (.., tau_p, force_p, _, v) = &table[5];
    assert_eq!(v["physical"], true);
    assert!(
        *tau_p <= 0.13 && *force_p <= 0.75,
        "{tau_p} N m, {force_p} N"
    );
    let (.., v) = &table[6];
    let constrained: Vec<&str> = v["constrained"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    assert!(
        !constrained.iter().any(|c| c.ends_with(".mass")),
        "{constrained:?}"
    );
}
