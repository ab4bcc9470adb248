//! What `simulate` writes, through the binary: scenario names kept inside `out/`, reruns that
//! leave no stale file of an earlier run, a built-in that runs from any folder (its URDF
//! embedded, `estimator.toml` replayable there), CSV headers quoted through the csv crate, and
//! numbers on stdout rounded for people.

use crate::common::repo;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sensorless-files-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn sensorless(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run sensorless")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A scenario file: the paper's mass scenario with its URDF path made absolute and `name`.
fn scenario_with_name(dir: &Path, file: &str, name: Option<&str>) -> PathBuf {
    let src = std::fs::read_to_string(repo("examples/paper_mass.toml")).unwrap();
    let mut body = src.replace(
        "../robots/planar_2link.urdf",
        &repo("robots/planar_2link.urdf"),
    );
    body = body
        .lines()
        .filter(|l| !l.starts_with("name ="))
        .collect::<Vec<_>>()
        .join("\n");
    if let Some(n) = name {
        body = format!("name = {}\n{body}", toml::Value::String(n.into()));
    }
    let p = dir.join(file);
    std::fs::write(&p, body).unwrap();
    p
}

#[test]
fn scenario_names_stay_inside_the_output_folder() {
    let dir = temp("names");
    let outside = dir.join("escaped");
    for (file, name) in [
        ("a.toml", Some("../../escaped")),
        ("b.toml", Some(outside.to_str().unwrap())),
        ("c.toml", Some("..")),
        ("..toml", None),
    ] {
        let p = scenario_with_name(&dir, file, name);
        let work = dir.join("work");
        std::fs::create_dir_all(&work).unwrap();
        let o = sensorless(
            &["simulate", p.to_str().unwrap(), "--set", "sim.duration=0.2"],
            &work,
        );
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{file}: {err}");
        assert!(err.contains("`name`"), "{file}: {err}");
        assert!(err.contains("file-name component"), "{file}: {err}");
        assert!(!outside.exists(), "{file}: wrote outside out/");
        assert!(
            !work.join("out").exists(),
            "{file}: created an output folder"
        );
    }
}

#[test]
fn a_rerun_leaves_no_stale_file_of_an_earlier_run() {
    let dir = temp("rerun");
    let out = dir.join("o");
    let o = sensorless(
        &[
            "simulate",
            "paper-mass",
            "--set",
            "sim.duration=1",
            "--cutoff-sweep",
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(out.join("cutoff_sweep.csv").is_file());
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let o = sensorless(
        &[
            "simulate",
            "paper-mass",
            "--set",
            "sim.duration=1",
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stdout = text(&o.stdout);
    assert!(!out.join("cutoff_sweep.csv").exists(), "stale sweep left");
    assert!(stdout.contains("removed"), "{stdout}");
    assert!(stdout.contains("cutoff_sweep.csv"), "{stdout}");
    assert!(stdout.contains("wrote log.csv"), "{stdout}");
    // not ours: kept
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    // summary.json lists exactly the files in the folder (but the user's)
    let sum: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let mut listed: Vec<String> = sum["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap().to_string())
        .collect();
    listed.sort();
    let mut present: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != "notes.txt")
        .collect();
    present.sort();
    assert_eq!(listed, present);
}

/// The built-in runs from a folder with no repository around it, and what it writes replays
/// there: its URDF beside the outputs, `estimator.toml` naming it by a relative path.
#[test]
fn a_builtin_runs_anywhere_and_replays_in_its_folder() {
    let dir = temp("anywhere");
    let o = sensorless(
        &["simulate", "paper-force", "--set", "sim.duration=7"],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = dir.join("out/paper-force");
    assert!(out.join("robot.urdf").is_file());
    let toml = std::fs::read_to_string(out.join("estimator.toml")).unwrap();
    assert!(toml.contains("--urdf robot.urdf "), "{toml}");
    assert!(!toml.contains(env!("CARGO_MANIFEST_DIR")), "{toml}");
    assert!(!toml.contains("/../"), "{toml}");
    let o = sensorless(
        &[
            "estimate",
            "--urdf",
            "robot.urdf",
            "--log",
            "log.csv",
            "--config",
            "estimator.toml",
            "--out",
            "replay.csv",
        ],
        &out,
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    // numbers on stdout are for people: no 17-digit floats (at most 6 significant digits)
    let o = sensorless(
        &["simulate", "paper-hybrid", "--set", "sim.duration=2"],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stdout = text(&o.stdout);
    for word in stdout.split_whitespace() {
        if let Some((_, frac)) = word.trim_end_matches(',').split_once('.') {
            if !frac.is_empty() && frac.chars().all(|c| c.is_ascii_digit()) {
                let digits: String = word.chars().filter(char::is_ascii_digit).collect();
                let significant = digits.trim_start_matches('0').len();
                assert!(significant <= 6, "'{word}' in {stdout}");
            }
        }
    }
}

#[test]
fn joint_names_with_csv_characters_keep_their_columns() {
    let dir = temp("csvnames");
    let urdf = std::fs::read_to_string(repo("robots/planar_2link.urdf"))
        .unwrap()
        .replace("name=\"joint1\"", "name=\"shoulder, &quot;main&quot;\"");
    let path = dir.join("odd.urdf");
    std::fs::write(&path, urdf).unwrap();
    let out = dir.join("o");
    let o = sensorless(
        &[
            "simulate",
            "--urdf",
            path.to_str().unwrap(),
            "--set",
            "sim.duration=0.3",
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    for f in ["log.csv", "timeseries.csv"] {
        let mut r = csv::Reader::from_path(out.join(f)).unwrap();
        let header = r.headers().unwrap().clone();
        assert!(
            header.iter().any(|h| h == "q.shoulder, \"main\""),
            "{f}: {header:?}"
        );
        let row = r.records().next().unwrap().unwrap();
        assert_eq!(row.len(), header.len(), "{f}");
    }
    // and estimate reads the log back
    let o = sensorless(
        &[
            "estimate",
            "--urdf",
            path.to_str().unwrap(),
            "--log",
            out.join("log.csv").to_str().unwrap(),
            "--out",
            dir.join("e.csv").to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
}
