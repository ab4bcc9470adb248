//! No command writes onto one of its inputs, and a failed run never leaves a torn output: through
//! the real binary, each case asserting the exit code, the message, and the files afterwards
//! (the input byte for byte unchanged, no temporary file left beside the output).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sensorless"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

pub fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("the binary runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A fresh scratch folder for one test.
pub fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sensorless-safety-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub const URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/planar_2link.urdf");

/// A plain joint log of the planar 2-link robot: `rows` rows at 1 kHz, smooth motion, with dq.
pub fn log_text(rows: usize) -> String {
    let mut s = String::from("t,q.joint1,q.joint2,dq.joint1,dq.joint2,tau.joint1,tau.joint2\n");
    for k in 0..rows {
        let t = k as f64 * 1e-3;
        let (a, b) = ((2.0 * t).sin(), (3.0 * t).cos());
        s.push_str(&format!(
            "{t},{},{},{},{},{},{}\n",
            0.3 * a,
            0.2 * b,
            0.6 * (2.0 * t).cos(),
            -0.6 * (3.0 * t).sin(),
            1.0 + a,
            0.5 * b
        ));
    }
    s
}

fn names(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Asserts a refused run: exit 2, the message names both flags and says it refuses.
fn assert_refused(o: &Output, out_flag: &str, in_flag: &str) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains(out_flag) && e.contains(in_flag) && e.contains("same file"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn estimate_never_writes_onto_its_log_urdf_config_or_fit() {
    let d = scratch("estimate");
    let log = d.join("log.csv");
    let body = log_text(300);
    std::fs::write(&log, &body).unwrap();
    let urdf = d.join("robot.urdf");
    std::fs::copy(URDF, &urdf).unwrap();
    let urdf_body = std::fs::read(&urdf).unwrap();
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(&log, d.join("link.csv")).unwrap();
        std::fs::hard_link(&log, d.join("hard.csv")).unwrap();
    }
    let base = ["estimate", "--urdf", s(&urdf), "--log", s(&log)];
    let mut cases: Vec<(Vec<String>, &str, &str)> = vec![
        (vec!["--out".into(), s(&log).into()], "--out", "--log"),
        (vec!["--out".into(), s(&urdf).into()], "--out", "--urdf"),
        (vec!["--plot".into(), s(&log).into()], "--plot", "--log"),
        (
            // the same file under another spelling of its path
            vec!["--out".into(), format!("{}/./log.csv", d.display())],
            "--out",
            "--log",
        ),
    ];
    #[cfg(unix)]
    {
        cases.push((
            vec!["--out".into(), s(&d.join("link.csv")).into()],
            "--out",
            "--log",
        ));
        cases.push((
            vec!["--out".into(), s(&d.join("hard.csv")).into()],
            "--out",
            "--log",
        ));
    }
    for (extra, out_flag, in_flag) in &cases {
        let mut args: Vec<&str> = base.to_vec();
        args.extend(extra.iter().map(String::as_str));
        let o = run(&args);
        assert_refused(&o, out_flag, in_flag);
        assert_eq!(std::fs::read_to_string(&log).unwrap(), body, "{extra:?}");
        assert_eq!(std::fs::read(&urdf).unwrap(), urdf_body, "{extra:?}");
    }
    // --config and --fit are inputs too
    let cfg = d.join("estimator.toml");
    std::fs::write(&cfg, "[estimator]\nadapt = []\n").unwrap();
    let mut args = base.to_vec();
    args.extend(["--config", s(&cfg), "--out", s(&cfg)]);
    assert_refused(&run(&args), "--out", "--config");
    assert_eq!(
        std::fs::read_to_string(&cfg).unwrap(),
        "[estimator]\nadapt = []\n"
    );
    // two outputs onto one file
    let est = d.join("est.csv");
    let mut args = base.to_vec();
    args.extend(["--out", s(&est), "--plot", s(&est)]);
    let o = run(&args);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--plot") && stderr(&o).contains("--out"));
    // and the log through stdin, redirected from the file: refused as well
    let o = bin()
        .args([
            "estimate",
            "--urdf",
            s(&urdf),
            "--log",
            "-",
            "--out",
            s(&log),
        ])
        .stdin(Stdio::from(std::fs::File::open(&log).unwrap()))
        .output()
        .unwrap();
    assert_refused(&o, "--out", "--log");
    assert_eq!(std::fs::read_to_string(&log).unwrap(), body);
    let mut expected = vec!["estimator.toml", "log.csv", "robot.urdf"];
    #[cfg(unix)]
    expected.extend(["hard.csv", "link.csv"]);
    expected.sort();
    assert_eq!(names(&d), expected, "nothing else written");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn identify_never_writes_onto_its_log_or_urdf() {
    let d = scratch("identify");
    let log = d.join("log.csv");
    let body = log_text(300);
    std::fs::write(&log, &body).unwrap();
    let urdf = d.join("robot.urdf");
    std::fs::copy(URDF, &urdf).unwrap();
    let urdf_body = std::fs::read(&urdf).unwrap();
    for (target, in_flag) in [(&log, "--log"), (&urdf, "--urdf")] {
        let o = run(&[
            "identify",
            "--urdf",
            s(&urdf),
            "--log",
            s(&log),
            "--params",
            "masses",
            "--out",
            s(target),
        ]);
        assert_refused(&o, "--out", in_flag);
        assert_eq!(std::fs::read_to_string(&log).unwrap(), body);
        assert_eq!(std::fs::read(&urdf).unwrap(), urdf_body);
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_failed_estimate_leaves_the_previous_output_whole_and_no_temporary_file() {
    let d = scratch("torn");
    let mut body = log_text(2000);
    body.push_str("2.5,0.1,0.2,0.3,0.4,oops,0.6\n");
    let log = d.join("log.csv");
    std::fs::write(&log, &body).unwrap();
    let out = d.join("est.csv");
    std::fs::write(&out, "previous result\n").unwrap();
    let o = run(&[
        "estimate",
        "--urdf",
        URDF,
        "--log",
        s(&log),
        "--out",
        s(&out),
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("tau.joint1") && e.contains("oops"), "{e}");
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        "previous result\n",
        "the old output is not replaced by half a new one"
    );
    assert_eq!(names(&d), ["est.csv", "log.csv"]);
    // the same log without its bad row: the output is replaced, whole
    std::fs::write(&log, log_text(2000)).unwrap();
    let o = run(&[
        "estimate",
        "--urdf",
        URDF,
        "--log",
        s(&log),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().count(), 2001, "header and every row");
    assert_eq!(names(&d), ["est.csv", "log.csv"]);
    // a device is written directly (no rename onto /dev/null)
    #[cfg(unix)]
    {
        let o = run(&[
            "estimate",
            "--urdf",
            URDF,
            "--log",
            s(&log),
            "--out",
            "/dev/null",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        assert!(std::fs::metadata("/dev/null").unwrap().len() == 0);
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// A scenario that fails before it has anything to write leaves no output folder behind.
#[test]
fn a_failed_simulate_creates_no_output_folder() {
    let d = scratch("sim-fail");
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/paper_mass.toml"
    ))
    .unwrap();
    let text: String = text
        .lines()
        .map(|l| match l.split_whitespace().next() {
            Some("name") => "name = \"lost\"".to_string(),
            Some("urdf") => "urdf = \"missing.urdf\"".to_string(),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert!(text.contains("name = \"lost\"") && text.contains("missing.urdf"));
    let scenario = d.join("lost.toml");
    std::fs::write(&scenario, text).unwrap();
    let o = bin()
        .current_dir(&d)
        .args(["simulate", s(&scenario)])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("missing.urdf"), "{}", stderr(&o));
    assert!(
        !d.join("out").join("lost").exists(),
        "out/lost/ was created"
    );
    std::fs::remove_dir_all(&d).ok();
}
