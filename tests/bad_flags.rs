//! Hostile flags and broken output streams through the real binary (issue 16): each case asserts
//! the exit code and that the message names the flag or file at fault, and no panic.

use crate::data_safety::{bin, log_text, run, scratch, stderr, URDF};
use std::process::{Output, Stdio};

/// Exit 2, every culprit on stderr, no panic.
fn assert_bad(o: &Output, culprits: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    for c in culprits {
        assert!(e.contains(c), "no '{c}' in: {e}");
    }
}

fn planar_log(tag: &str) -> (std::path::PathBuf, String) {
    let d = scratch(tag);
    let log = d.join("log.csv");
    std::fs::write(&log, log_text(400)).unwrap();
    let s = log.display().to_string();
    (d, s)
}

#[test]
fn negative_values_reach_the_flag_and_are_range_checked() {
    let (d, log) = planar_log("neg");
    let est = |extra: &[&str]| {
        let mut a = vec!["estimate", "--urdf", URDF, "--log", &log];
        a.extend_from_slice(extra);
        run(&a)
    };
    assert_bad(
        &est(&["--cutoff-hz", "-5"]),
        &["--cutoff-hz -5", "positive"],
    );
    assert_bad(&est(&["--gamma", "-1"]), &["--gamma -1", "positive"]);
    assert_bad(
        &est(&["--forgetting", "1e-300"]),
        &["--forgetting", "[0.9, 1]"],
    );
    assert_bad(&est(&["--payload", "1,1e300,0,0"]), &["--payload", "range"]);
    assert_bad(&est(&["--rms-from", "nan"]), &["--rms-from"]);
    assert_bad(
        &est(&["--lock", "joint2=0.1", "--lock", "joint2=0.2"]),
        &["--lock joint2", "twice"],
    );
    let o = run(&[
        "identify",
        "--urdf",
        URDF,
        "--log",
        &log,
        "--params",
        "masses",
        "--regularization",
        "-1",
    ]);
    assert_bad(&o, &["--regularization -1"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn fit_and_config_values_are_checked_where_they_enter() {
    let (d, log) = planar_log("fit");
    let fit = |value: &str| {
        let p = d.join("fit.json");
        std::fs::write(
            &p,
            format!(
                r#"{{"params":[{{"name":"link2.mass","value":{value},"nominal":1.0}}],"map":["masses"],"condition":1.0,"rms_residual_nm":0.0,"window":[0.0,1.0]}}"#
            ),
        )
        .unwrap();
        run(&[
            "estimate",
            "--urdf",
            URDF,
            "--log",
            &log,
            "--adapt",
            "",
            "--fit",
            p.to_str().unwrap(),
        ])
    };
    assert_bad(&fit("-2.0"), &["--fit", "link2.mass", "negative"]);
    assert_bad(&fit("1e308"), &["--fit", "link2.mass", "range"]);
    let cfg = d.join("est.toml");
    std::fs::write(
        &cfg,
        "[estimator]\nadapt = []\n\n[estimatr]\ncutoff_hz = 3\n",
    )
    .unwrap();
    let o = run(&[
        "estimate",
        "--urdf",
        URDF,
        "--log",
        &log,
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert_bad(&o, &["est.toml", "[estimatr]", "[estimator]"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn eval_refuses_overflowing_results_naming_the_input() {
    let o = run(&["eval", URDF, "--q", "0.1,0.2", "--dq", "1e200,0"]);
    assert_bad(&o, &["not finite", "--dq"]);
    assert!(o.stdout.is_empty());
}

#[cfg(unix)]
#[test]
fn a_full_stdout_is_exit_1_and_a_full_stderr_no_panic() {
    let (d, log) = planar_log("full");
    let sim_out = d.join("sim").display().to_string();
    let full = || {
        std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap()
    };
    let cases: Vec<Vec<&str>> = vec![
        vec!["inspect", URDF],
        vec!["eval", URDF, "--q", "0.1,0.2"],
        vec![
            "identify", "--urdf", URDF, "--log", &log, "--params", "masses",
        ],
        vec!["bench", URDF, "--batches", "1", "--batch-ms", "0.05"],
        vec!["estimate", "--urdf", URDF, "--log", &log],
        vec!["check", URDF],
        vec![
            "simulate",
            "paper-mass",
            "--set",
            "sim.duration=0.05",
            "--out",
            &sim_out,
        ],
        vec!["--help"],
        vec!["inspect", "--help"],
        vec!["--version"],
    ];
    for args in &cases {
        let o = bin()
            .args(args)
            .stdout(Stdio::from(full()))
            .output()
            .unwrap();
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {e}");
        assert!(
            e.contains("cannot write") && !e.contains("panicked"),
            "{args:?}: {e}"
        );
    }
    // an output file that cannot be written: exit 1 naming it, whichever command writes it
    let files: Vec<Vec<&str>> = vec![
        vec![
            "estimate",
            "--urdf",
            URDF,
            "--log",
            &log,
            "--out",
            "/dev/full",
        ],
        vec![
            "identify",
            "--urdf",
            URDF,
            "--log",
            &log,
            "--params",
            "masses",
            "--out",
            "/dev/full",
        ],
        vec![
            "calibrate",
            "--urdf",
            URDF,
            "--log",
            &log,
            "--out",
            "/dev/full",
        ],
        vec!["excite", "--urdf", URDF, "--out", "/dev/full"],
    ];
    for args in &files {
        let o = run(args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {e}");
        assert!(
            e.contains("/dev/full: cannot write") && !e.contains("panicked"),
            "{args:?}: {e}"
        );
    }
    // stderr gone: the command still runs to its end, without a panic (exit 101)
    let out = d.join("est.csv");
    let o = bin()
        .args([
            "estimate",
            "--urdf",
            URDF,
            "--log",
            &log,
            "--out",
            out.to_str().unwrap(),
        ])
        .stderr(Stdio::from(full()))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    assert_eq!(std::fs::read_to_string(&out).unwrap().lines().count(), 401);
    let o = bin()
        .args(["eval", URDF, "--q", "x"])
        .stderr(Stdio::from(full()))
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "the error still sets the exit code"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_log_in_milliseconds_and_a_cutoff_above_nyquist_are_refused() {
    let d = scratch("units");
    let seconds = log_text(400);
    let mut ms = String::new();
    for (k, line) in seconds.lines().enumerate() {
        if k == 0 {
            ms.push_str(line);
        } else {
            let (t, rest) = line.split_once(',').unwrap();
            ms.push_str(&format!("{},{rest}", t.parse::<f64>().unwrap() * 1e3));
        }
        ms.push('\n');
    }
    let log = d.join("ms.csv");
    std::fs::write(&log, ms).unwrap();
    let log = log.to_str().unwrap();
    let o = run(&["estimate", "--urdf", URDF, "--log", log]);
    assert_bad(&o, &["ms.csv", "'t'", "--time-unit ms"]);
    let o = run(&[
        "estimate",
        "--urdf",
        URDF,
        "--log",
        log,
        "--time-unit",
        "ms",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // the same log in seconds passes the check
    let s_log = d.join("s.csv");
    std::fs::write(&s_log, &seconds).unwrap();
    let s_log = s_log.to_str().unwrap();
    let o = run(&["estimate", "--urdf", URDF, "--log", s_log]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // 1 kHz rows: Nyquist 500 Hz
    let o = run(&[
        "estimate",
        "--urdf",
        URDF,
        "--log",
        s_log,
        "--cutoff-hz",
        "2000",
    ]);
    assert_bad(&o, &["--cutoff-hz 2000", "Nyquist", "500", "s.csv"]);
    let o = run(&[
        "estimate",
        "--urdf",
        URDF,
        "--log",
        s_log,
        "--cutoff-hz",
        "50",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_joint_name_with_a_comma_and_quote_keeps_the_estimate_header_as_wide_as_its_rows() {
    let d = scratch("names");
    let urdf = std::fs::read_to_string(URDF)
        .unwrap()
        .replace("\"joint2\"", "\"joint,&quot;2\"");
    assert!(urdf.contains("joint,&quot;2"));
    let urdf_path = d.join("robot.urdf");
    std::fs::write(&urdf_path, urdf).unwrap();
    let log = log_text(300).replacen(
        "q.joint2,dq.joint1,dq.joint2,tau.joint1,tau.joint2",
        "\"q.joint,\"\"2\",dq.joint1,\"dq.joint,\"\"2\",tau.joint1,\"tau.joint,\"\"2\"",
        1,
    );
    let log_path = d.join("log.csv");
    std::fs::write(&log_path, log).unwrap();
    let o = run(&[
        "estimate",
        "--urdf",
        urdf_path.to_str().unwrap(),
        "--log",
        log_path.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let mut r = csv::Reader::from_reader(&o.stdout[..]);
    let head: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    assert!(head.contains(&"tau_ext.joint,\"2".to_string()), "{head:?}");
    for row in r.records() {
        assert_eq!(row.unwrap().len(), head.len());
    }
    std::fs::remove_dir_all(&d).unwrap();
}
