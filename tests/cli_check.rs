//! `sensorless check` end to end: every identity passes on the robots of `robots/` and on the
//! reference URDFs, and a deliberately broken model fails (exit 1) naming the check.

use crate::common::repo;
use std::process::{Command, Output};

fn check(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .arg("check")
        .args(args)
        .output()
        .expect("runs")
}

fn urdfs() -> Vec<String> {
    let mut v = crate::common::robot_files();
    for dir in [
        "tests/fixtures/robots",
        "tests/fixtures/reference/urdf",
        "../shared/reference/urdf",
        "../shared/realdata/panda_gaz2019",
    ] {
        if let Ok(entries) = std::fs::read_dir(repo(dir)) {
            let mut found: Vec<String> = entries
                .filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "urdf"))
                .map(|p| p.to_string_lossy().into_owned())
                .collect();
            found.sort();
            v.extend(found);
        }
    }
    v
}

#[test]
fn every_check_passes_on_every_shipped_and_reference_urdf() {
    for urdf in urdfs() {
        let out = check(&[&urdf, "--samples", "6", "--json"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{urdf}: {stderr}");
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
        assert_eq!(v["passed"], true, "{urdf}");
        let checks = v["checks"].as_array().unwrap();
        assert_eq!(checks.len(), 7, "{urdf}");
        for c in checks {
            let (worst, tol) = (c["worst_error"].as_f64(), c["tolerance"].as_f64());
            assert!(worst.unwrap() <= tol.unwrap(), "{urdf}: {c}");
            assert!(c["state"]["q"].as_array().is_some(), "{urdf}: {c}");
        }
    }
}

#[test]
fn the_text_output_has_one_line_per_check_with_its_worst_error_and_state() {
    let out = check(&[&repo("robots/ur5.urdf"), "--samples", "3"]);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(lines.len(), 7, "{text}");
    for l in lines {
        assert!(
            l.starts_with("PASS ") && l.contains("worst ") && l.contains("at q = ["),
            "{l}"
        );
    }
}

/// The planar arm with its first link's inertia about the axis made negative (`iyy` = −1.7 kg m²
/// about its COM, accepted with a warning without `--strict`): det M = 0.61 − 1.32·cos²q2 (kg² m⁴)
/// changes sign, so M is regular where the loader tests its rank but indefinite for
/// |cos q2| > 0.68, and `check` must fail there, and say which check.
#[test]
fn a_broken_model_fails_with_exit_1_naming_the_check() {
    let text = std::fs::read_to_string(repo("robots/planar_2link.urdf")).unwrap();
    let broken = text.replacen("iyy=\"0.0666666667\"", "iyy=\"-1.7\"", 1);
    assert_ne!(broken, text, "the fixture has the inertia this test breaks");
    let dir = std::env::temp_dir().join(format!("sensorless-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("broken.urdf");
    std::fs::write(&path, broken).unwrap();
    let out = check(&[path.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(
        stderr.contains("checks failed") && stderr.contains("mass_matrix_spd"),
        "{stderr}"
    );
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("FAIL mass_matrix_spd")),
        "{stdout}"
    );
    let json = check(&[path.to_str().unwrap(), "--json"]);
    assert_eq!(json.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["passed"], false);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn zero_samples_is_bad_usage() {
    let out = check(&[&repo("robots/ur5.urdf"), "--samples", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--samples 0"));
}
