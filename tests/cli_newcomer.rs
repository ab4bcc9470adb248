//! What a newcomer meets first (issue 18), through the real binary: `estimate` says which frame
//! it used and refuses one no joint moves, `--adapt` takes the masses map's own names and
//! suggests the closest for a typo, base-parameter expressions carry no `0.000000·` terms, `eval
//! --summary` is a table for people, and `identify` labels an ill-conditioned
//! fit.

use crate::data_safety::{log_text, run, scratch, stderr, URDF};
use std::path::Path;
use std::process::Output;

/// Exit 2, every culprit on stderr, nothing on stdout, no panic.
fn assert_bad(o: &Output, culprits: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    assert!(o.stdout.is_empty(), "nothing on stdout");
    for c in culprits {
        assert!(e.contains(c), "no '{c}' in: {e}");
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn planar_log(tag: &str) -> (std::path::PathBuf, String) {
    let d = scratch(tag);
    let log = d.join("log.csv");
    std::fs::write(&log, log_text(400)).unwrap();
    let l = s(&log).to_string();
    (d, l)
}

#[test]
fn estimate_names_its_frame_and_refuses_one_no_joint_moves() {
    let (d, log) = planar_log("frame");
    let o = run(&["estimate", "--urdf", URDF, "--log", &log]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("force at frame 'tool' (the default, the deepest link"),
        "{}",
        stderr(&o)
    );
    let o = run(&[
        "estimate", "--urdf", URDF, "--log", &log, "--frame", "link1",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("force at frame 'link1' (--frame)"),
        "{}",
        stderr(&o)
    );
    // the root link: its Jacobian is zero, every force would read 0
    let o = run(&[
        "estimate",
        "--urdf",
        URDF,
        "--log",
        &log,
        "--frame",
        "base_link",
    ]);
    assert_bad(&o, &["frame", "'base_link'", "moved by no joint", "'tool'"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn adapt_takes_the_masses_names_and_suggests_the_closest() {
    let (d, log) = planar_log("adapt-names");
    let out = d.join("est.csv");
    let o = run(&[
        "estimate",
        "--urdf",
        URDF,
        "--log",
        &log,
        "--adapt",
        "link2.mass,joint1.fv",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let mut r = csv::Reader::from_path(&out).unwrap();
    let head: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    assert!(head.contains(&"param.link2.mass".to_string()), "{head:?}");
    assert!(head.contains(&"param.joint1.fv".to_string()), "{head:?}");
    assert!(!head.contains(&"param.link1.mass".to_string()), "{head:?}");

    let o = run(&[
        "estimate",
        "--urdf",
        URDF,
        "--log",
        &log,
        "--adapt",
        "link2.mas",
    ]);
    assert_bad(
        &o,
        &[
            "'link2.mas'",
            "did you mean 'link2.mass'?",
            "masses, inertial, friction, base",
        ],
    );
    let o = run(&[
        "estimate", "--urdf", URDF, "--log", &log, "--adapt", "mases",
    ]);
    assert_bad(&o, &["did you mean 'masses'?"]);
    let o = run(&[
        "estimate", "--urdf", URDF, "--log", &log, "--adapt", "xyzzy",
    ]);
    assert_bad(&o, &["'xyzzy'", "link1.mass", "masses, inertial"]);
    assert!(!stderr(&o).contains("did you mean"), "{}", stderr(&o));
    std::fs::remove_dir_all(&d).unwrap();
}

/// The iiwa's placements are written with few digits (rpy 1.5708), so its base-parameter
/// factorisation has coefficients of 1e-7 and less that printed as `0.000000·`.
#[test]
fn base_parameter_expressions_have_no_zero_terms() {
    let urdf = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/robots/kuka_iiwa14.urdf"
    );
    let o = run(&["inspect", urdf]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = out
        .lines()
        .filter(|l| l.trim_start().starts_with("base."))
        .collect();
    assert!(lines.len() > 20, "{out}");
    for l in &lines {
        assert!(!l.contains(" 0.000000·"), "{l}");
    }
    // the terms that matter stay
    assert!(lines.iter().any(|l| l.contains(" 1.000000·")), "{out}");
}

/// `eval` prints its JSON by default (interfaces.md), keys in the order written (`robot`,
/// `joints` first); `--summary` prints a table for people with every joint and the same τ.
#[test]
fn eval_summary_for_people_and_json_by_default() {
    let o = run(&["eval", URDF, "--q", "0.3,-0.5", "--dq", "0.1,0.2"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let keys: Vec<&String> = v.as_object().unwrap().keys().collect();
    assert_eq!(keys[..3], ["robot", "joints", "q"], "{keys:?}");
    let tau0 = v["tau"][0].as_f64().unwrap();

    let o = run(&[
        "eval",
        URDF,
        "--q",
        "0.3,-0.5",
        "--dq",
        "0.1,0.2",
        "--summary",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        serde_json::from_str::<serde_json::Value>(&out).is_err(),
        "{out}"
    );
    assert!(out.contains("robot 'planar_2link', 2 coordinates"), "{out}");
    let row = out
        .lines()
        .find(|l| l.trim_start().starts_with("joint1 "))
        .unwrap_or_else(|| panic!("{out}"));
    // columns: q, dq, ddq, tau, ...: tau is the fourth number, to six significant digits
    let tau_text: f64 = row.split_whitespace().nth(4).unwrap().parse().unwrap();
    assert!(
        (tau_text - tau0).abs() <= 1e-5 * tau0.abs(),
        "{row} vs {tau0}"
    );
    assert!(out.contains("frame 'tool'"), "{out}");
    let o = run(&["eval", URDF, "--q", "0.3,-0.5", "--summary", "--json"]);
    assert_eq!(o.status.code(), Some(2), "--summary and --json conflict");
}

/// Every inertial parameter of the planar arm cannot be identified from its motion: the fit is
/// labelled ill-conditioned, with what to do, on stdout and stderr.
#[test]
fn identify_labels_an_ill_conditioned_fit() {
    let (d, log) = planar_log("identify-cond");
    let o = run(&[
        "identify", "--urdf", URDF, "--log", &log, "--params", "inertial",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    for text in [out.as_ref(), stderr(&o).as_str()] {
        assert!(text.contains("ill-conditioned"), "{text}");
        assert!(text.contains("--params base"), "{text}");
    }
    let o = run(&[
        "identify", "--urdf", URDF, "--log", &log, "--params", "masses",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(!out.contains("ill-conditioned"), "{out}");
    // with --physical, `base` is fitted as every body's inertial parameters: the advice names
    // what holds the unexcited ones instead of sending the user back to `--params base`
    let o = run(&[
        "identify",
        "--urdf",
        URDF,
        "--log",
        &log,
        "--params",
        "base",
        "--physical",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    for text in [out.as_ref(), stderr(&o).as_str()] {
        assert!(text.contains("ill-conditioned"), "{text}");
        assert!(text.contains("held by the physical constraint"), "{text}");
        assert!(!text.contains("fit `--params base` (only"), "{text}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// `identify` prints its window rounded for people (six significant digits, where the log's
/// `t = 399·0.0013` reads `0.5186999999999999` in full) while `--json` keeps the exact values; and
/// neither `identify` nor `inspect` draws its progress spinner when stderr is not a terminal.
#[test]
fn identify_rounds_its_window_for_people_and_spinners_stay_off_pipes() {
    let (d, log) = planar_log("identify-round");
    // times k·0.0013 s: their shortest round-trip text can be long (399·0.0013 = 0.5186999999999999)
    let text = std::fs::read_to_string(&log).unwrap();
    let mut lines = text.lines();
    let mut shifted = format!("{}\n", lines.next().unwrap());
    for (k, line) in lines.enumerate() {
        let rest = line.split_once(',').unwrap().1;
        shifted += &format!("{},{rest}\n", k as f64 * 0.0013);
    }
    std::fs::write(&log, shifted).unwrap();
    let args = [
        "identify", "--urdf", URDF, "--log", &log, "--params", "masses",
    ];
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let inside = out
        .split("over t = [")
        .nth(1)
        .and_then(|r| r.split("] s").next())
        .unwrap_or_else(|| panic!("no window in: {out}"));
    let shown: Vec<&str> = inside.split(", ").collect();
    assert_eq!(shown.len(), 2, "{inside}");
    let o = run(&[&args[..], &["--json"]].concat());
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let exact: Vec<f64> = v["window"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        exact.iter().any(|x| format!("{x}").len() > 10),
        "the test needs a window whose full text is long: {exact:?}"
    );
    for (text, x) in shown.iter().zip(&exact) {
        let digits = text.chars().filter(char::is_ascii_digit).count();
        assert!(digits <= 7, "'{text}' is not rounded for people");
        let y: f64 = text.parse().unwrap();
        assert!((y - x).abs() <= 1e-5 * x.abs().max(1e-3), "{text} vs {x}");
    }
    for o in [
        run(&args),
        run(&["inspect", URDF]),
        run(&["inspect", "--json", URDF]),
    ] {
        let e = stderr(&o);
        assert!(
            !e.contains('\u{1b}'),
            "terminal control codes on a pipe: {e:?}"
        );
        assert!(
            !e.contains("fitting over") && !e.contains("base parameters of"),
            "{e}"
        );
    }
    std::fs::remove_dir_all(&d).unwrap();
}
