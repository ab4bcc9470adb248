//! `sensorless estimate` and `sensorless identify` through the binary, on joint logs simulated
//! with the engine's own forward dynamics (tests/common_sim): the must-shows of issues 4 and 6
//! that a log can show.

use crate::common::{run_bin as run, stderr_text as stderr};
use crate::common_sim::*;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_sensorless")
}

/// Runs `estimate` and parses its CSV from stdout.
fn estimate(args: &[&str]) -> (Table, String) {
    let mut all = vec!["estimate"];
    all.extend_from_slice(args);
    let o = run(&all);
    assert!(
        o.status.success(),
        "estimate {args:?} failed: {}",
        stderr(&o)
    );
    let err = stderr(&o);
    (
        Table::parse(&String::from_utf8(o.stdout).expect("utf-8")),
        err,
    )
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn planar_urdf() -> String {
    repo("robots/planar_2link.urdf")
}

fn ur5_urdf() -> String {
    repo("robots/ur5.urdf")
}

/// A log simulated once and shared by the tests that need it.
struct Shared {
    dir: PathBuf,
    log: SimLog,
}

impl Shared {
    fn path(&self) -> PathBuf {
        self.dir.join("log.csv")
    }
}

fn make(name: &str, spec: SimSpec) -> Shared {
    let dir = temp_dir(name);
    let log = simulate(&spec);
    log.write(&dir.join("log.csv"), true);
    Shared { dir, log }
}

/// The planar arm, exact model, q_d = [sin t, cos t], f_e = [sin t, 0, sin t] N at `tool` from 0.
fn planar_force_log() -> &'static Shared {
    static L: OnceLock<Shared> = OnceLock::new();
    L.get_or_init(|| {
        let mut spec = SimSpec::new(load(&planar_urdf()), "tool", 12.0, paper_reference());
        spec.force = paper_force(0.0);
        make("planar-force", spec)
    })
}

/// The planar arm, contact-free until 6 s, then f_e = [sin t, 0, sin t] N (the paper's Fig. 8).
fn planar_late_force_log() -> &'static Shared {
    static L: OnceLock<Shared> = OnceLock::new();
    L.get_or_init(|| {
        let mut spec = SimSpec::new(load(&planar_urdf()), "tool", 12.0, paper_reference());
        spec.force = paper_force(6.0);
        make("planar-late-force", spec)
    })
}

fn ur5_reference() -> Reference {
    ramp_in(
        sines_reference(
            vec![0.0, -1.0, 1.3, -1.6, -1.5, 0.0],
            vec![0.7, 0.4, 0.5, 0.7, 0.5, 0.9],
            vec![0.45, 1.1, 1.9],
        ),
        1.0,
    )
}

/// A 3-D force of a few newtons, smooth, zero at `t_on`.
fn ur5_force(t_on: f64) -> ForceFn {
    Box::new(move |t| {
        if t < t_on {
            return [0.0; 3];
        }
        let u = t - t_on;
        [
            3.0 * (0.8 * u).sin(),
            -2.0 * (0.5 * u).sin(),
            4.0 * (0.6 * u).sin() * (0.3 * u + 0.5).cos(),
        ]
    })
}

/// The UR5 (exact URDF, friction included), sum-of-sines excitation, force at tool0 from 0.
fn ur5_force_log() -> &'static Shared {
    static L: OnceLock<Shared> = OnceLock::new();
    L.get_or_init(|| {
        let mut spec = SimSpec::new(load(&ur5_urdf()), "tool0", 8.0, ur5_reference());
        spec.force = ur5_force(0.0);
        make("ur5-force", spec)
    })
}

/// The UR5, contact-free until 8 s, then the force.
fn ur5_late_force_log() -> &'static Shared {
    static L: OnceLock<Shared> = OnceLock::new();
    L.get_or_init(|| {
        let mut spec = SimSpec::new(load(&ur5_urdf()), "tool0", 14.0, ur5_reference());
        spec.force = ur5_force(8.0);
        make("ur5-late-force", spec)
    })
}

fn last(t: &Table, col: &str) -> f64 {
    *t.column(col).last().expect("rows")
}

// ---------------------------------------------------------------------------------------------
// issue 4: exact model

#[test]
fn planar_exact_model_force_and_torque_within_1_and_2_percent() {
    let l = planar_force_log();
    let log = l.path();
    for observer in ["dob", "momentum"] {
        let (out, err) = estimate(&[
            "--urdf",
            &planar_urdf(),
            "--log",
            s(&log),
            "--frame",
            "tool",
            "--observer",
            observer,
        ]);
        let sc = score(&out, &l.log, 0.5, 12.0);
        eprintln!(
            "planar exact, {observer}: tau_ext rel RMS {:.4} %, force rel RMS {:.4} % ({:.1} % of rows excluded, sigma_min < 0.1); {}",
            100.0 * sc.tau_rel,
            100.0 * sc.force_rel,
            100.0 * sc.excluded,
            err.trim()
        );
        assert!(
            sc.tau_rel < 0.01,
            "{observer}: tau_ext error {}",
            sc.tau_rel
        );
        assert!(
            sc.force_rel < 0.02,
            "{observer}: force error {}",
            sc.force_rel
        );
        assert!(sc.excluded < 0.5);
        // the automatic cutoff is reported once on stderr
        assert_eq!(
            err.matches("cutoff").count(),
            1,
            "one cutoff line expected: {err}"
        );
    }
}

#[test]
fn ur5_exact_model_force_within_2_percent() {
    let l = ur5_force_log();
    for observer in ["dob", "momentum"] {
        let (out, _) = estimate(&[
            "--urdf",
            &ur5_urdf(),
            "--log",
            s(&l.path()),
            "--frame",
            "tool0",
            "--observer",
            observer,
        ]);
        let sc = score(&out, &l.log, 0.5, 8.0);
        eprintln!(
            "ur5 exact, {observer}: tau_ext rel RMS {:.4} %, force rel RMS {:.4} % ({:.1} % excluded)",
            100.0 * sc.tau_rel,
            100.0 * sc.force_rel,
            100.0 * sc.excluded
        );
        assert!(
            sc.force_rel < 0.02,
            "{observer}: force error {}",
            sc.force_rel
        );
        assert!(sc.excluded < 0.5);
    }
}

// ---------------------------------------------------------------------------------------------
// issue 4: wrong masses, adapted before the force starts

#[test]
fn planar_scaled_masses_adapted_then_frozen() {
    let l = planar_late_force_log();
    let text = std::fs::read_to_string(planar_urdf()).unwrap();
    let urdf = l.dir.join("scaled.urdf");
    std::fs::write(
        &urdf,
        scale_links(&text, &[("link1", 1.25), ("link2", 0.8)]),
    )
    .unwrap();
    let (out, _) = estimate(&[
        "--urdf",
        s(&urdf),
        "--log",
        s(&l.path()),
        "--adapt",
        "masses",
        "--learn-until",
        "6",
    ]);
    let m1 = last(&out, "param.link1.mass");
    let m2 = last(&out, "param.link2.mass");
    let sc = score(&out, &l.log, 6.5, 12.0);
    eprintln!(
        "planar masses x[1.25, 0.8], learn until 6 s: masses [{m1:.5}, {m2:.5}] (true [0.8, 2.3]); force rel RMS {:.3} %, tau_ext {:.3} %",
        100.0 * sc.force_rel,
        100.0 * sc.tau_rel
    );
    assert!((m1 / 0.8 - 1.0).abs() < 0.02, "link1 mass {m1}");
    assert!((m2 / 2.3 - 1.0).abs() < 0.02, "link2 mass {m2}");
    assert!(sc.force_rel < 0.05, "force error {}", sc.force_rel);
    // learning is on before 6 s (once the filters have settled), off after
    let t = out.column("t");
    let learning = out.column("learning");
    for (t, l) in t.iter().zip(&learning) {
        if *t >= 6.0 {
            assert_eq!(*l, 0.0, "learning at t = {t}");
        } else if *t >= 0.5 {
            assert_eq!(*l, 1.0, "not learning at t = {t}");
        }
    }
}

#[test]
fn ur5_scaled_masses_adapted_then_frozen() {
    let l = ur5_late_force_log();
    let factors = [
        ("shoulder_link", 1.2),
        ("upper_arm_link", 0.85),
        ("forearm_link", 1.25),
        ("wrist_1_link", 0.8),
        ("wrist_2_link", 1.15),
        ("wrist_3_link", 0.9),
    ];
    let text = std::fs::read_to_string(ur5_urdf()).unwrap();
    let urdf = l.dir.join("scaled.urdf");
    std::fs::write(&urdf, scale_links(&text, &factors)).unwrap();
    let (out, _) = estimate(&[
        "--urdf",
        s(&urdf),
        "--log",
        s(&l.path()),
        "--frame",
        "tool0",
        "--adapt",
        "masses",
        "--learn-until",
        "8",
    ]);
    let truth = load(&ur5_urdf());
    let mut report = Vec::new();
    let mut worst: f64 = 0.0;
    for b in truth.bodies() {
        let m = last(&out, &format!("param.{}.mass", b.name));
        let rel = m / b.inertia.mass - 1.0;
        report.push(format!("{} {:.4} ({:+.2} %)", b.name, m, 100.0 * rel));
        // shoulder_link's COM sits on the vertical pan axis: its mass shows only through a tiny
        // inertia (interfaces.md: "of those the excitation makes identifiable")
        if b.name != "shoulder_link" {
            worst = worst.max(rel.abs());
        }
    }
    let sc = score(&out, &l.log, 8.5, 14.0);
    eprintln!(
        "ur5 masses scaled by 0.8..1.25, learn until 8 s: {}; force rel RMS {:.3} %",
        report.join(", "),
        100.0 * sc.force_rel
    );
    assert!(worst < 0.02, "masses: {}", report.join(", "));
    assert!(sc.force_rel < 0.05, "force error {}", sc.force_rel);
}

// ---------------------------------------------------------------------------------------------
// issue 6: automatic gating, streaming, dirty logs, friction, identify

#[test]
fn learn_until_auto_learns_then_holds_through_a_later_contact() {
    let l = planar_late_force_log();
    let text = std::fs::read_to_string(planar_urdf()).unwrap();
    let urdf = l.dir.join("heavy.urdf");
    std::fs::write(&urdf, scale_links(&text, &[("link1", 1.2), ("link2", 1.2)])).unwrap();
    let (out, _) = estimate(&[
        "--urdf",
        s(&urdf),
        "--log",
        s(&l.path()),
        "--adapt",
        "masses",
        "--learn-until",
        "auto",
    ]);
    let m1 = last(&out, "param.link1.mass");
    let m2 = last(&out, "param.link2.mass");
    let sc = score(&out, &l.log, 6.0, 12.0);
    let t = out.column("t");
    let learning = out.column("learning");
    let contact = out.column("contact");
    let learnt_before = t
        .iter()
        .zip(&learning)
        .filter(|(t, l)| **t < 6.0 && **l == 1.0)
        .count();
    let learnt_after = t
        .iter()
        .zip(&learning)
        .filter(|(t, l)| **t >= 6.0 && **l == 1.0)
        .count();
    let contact_after = t
        .iter()
        .zip(&contact)
        .filter(|(t, c)| **t >= 6.0 && **c == 1.0)
        .count();
    eprintln!(
        "learn-until auto, masses x1.2: end [{m1:.5}, {m2:.5}] (true [0.8, 2.3]); force rel RMS {:.3} % over the contact; rows learning before/after 6 s: {learnt_before}/{learnt_after}, contact rows after 6 s: {contact_after}",
        100.0 * sc.force_rel
    );
    assert!(learnt_before > 5000, "learns while free: {learnt_before}");
    assert!((m1 / 0.8 - 1.0).abs() < 0.02, "link1 mass {m1}");
    assert!((m2 / 2.3 - 1.0).abs() < 0.02, "link2 mass {m2}");
    assert!(sc.force_rel < 0.05, "force error {}", sc.force_rel);
}

#[test]
fn streaming_from_stdin_is_byte_identical_to_file_mode() {
    let l = planar_late_force_log();
    let args = [
        "estimate",
        "--urdf",
        &planar_urdf(),
        "--adapt",
        "masses,friction",
        "--learn-until",
        "auto",
    ];
    let mut file_args = args.to_vec();
    let log = l.path();
    file_args.extend_from_slice(&["--log", s(&log)]);
    let file_mode = run(&file_args);
    assert!(file_mode.status.success(), "{}", stderr(&file_mode));
    let mut stream_args = args.to_vec();
    stream_args.extend_from_slice(&["--log", "-"]);
    let mut child = Command::new(bin())
        .args(&stream_args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let bytes = std::fs::read(&log).unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        // in pieces, as a live source would
        for chunk in bytes.chunks(4093) {
            stdin.write_all(chunk).unwrap();
        }
    });
    let streamed = child.wait_with_output().expect("wait");
    writer.join().unwrap();
    assert!(streamed.status.success(), "{}", stderr(&streamed));
    assert_eq!(file_mode.stdout.len(), streamed.stdout.len());
    assert!(
        file_mode.stdout == streamed.stdout,
        "streamed output differs from file mode"
    );
    assert_eq!(stderr(&file_mode), stderr(&streamed));
    // and --out writes the same bytes
    let out = l.dir.join("est.csv");
    let mut out_args = file_args.clone();
    out_args.extend_from_slice(&["--out", s(&out)]);
    let o = run(&out_args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(o.stdout.is_empty());
    assert!(std::fs::read(&out).unwrap() == file_mode.stdout);
}

#[test]
fn streaming_writes_each_row_before_the_input_ends() {
    let l = planar_force_log();
    let text = std::fs::read_to_string(l.path()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let mut child = Command::new(bin())
        .args([
            "estimate",
            "--urdf",
            &planar_urdf(),
            "--log",
            "-",
            "--cutoff-hz",
            "20",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    // header + 50 rows, then wait for 50 output rows while stdin stays open
    for l in &lines[..51] {
        writeln!(stdin, "{l}").unwrap();
    }
    stdin.flush().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        let mut got = 0;
        let mut line = String::new();
        while got < 51 {
            line.clear();
            if stdout.read_line(&mut line).unwrap() == 0 {
                break;
            }
            got += 1;
        }
        tx.send(got).unwrap();
        stdout
    });
    let got = rx
        .recv_timeout(std::time::Duration::from_secs(30))
        .expect("rows arrive while the input is still open");
    assert_eq!(got, 51, "header and 50 rows");
    let _stdout = reader.join().unwrap();
    // one more row: one more line
    drop(stdin);
    let status = child.wait().unwrap();
    assert!(status.success());
}

#[test]
fn bad_logs_exit_2_naming_row_and_column() {
    let l = planar_force_log();
    let dir = temp_dir("bad-logs");
    let text = std::fs::read_to_string(l.path()).unwrap();
    let lines: Vec<&str> = text.lines().take(40).collect();
    let header = lines[0];
    let cols: Vec<&str> = header.split(',').collect();
    let join = |ls: &[String]| ls.join("\n") + "\n";
    let good: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
    let mut cases: Vec<(&str, String, Vec<&str>)> = Vec::new();
    // NaN in row 11 (file line 11), column q.joint2
    let mut nan = good.clone();
    let mut f: Vec<String> = nan[10].split(',').map(|s| s.to_string()).collect();
    let qj2 = cols.iter().position(|c| *c == "q.joint2").unwrap();
    f[qj2] = "NaN".into();
    nan[10] = f.join(",");
    cases.push(("nan", join(&nan), vec!["row 11", "q.joint2"]));
    // repeated t at line 21
    let mut rep = good.clone();
    rep[20] = rep[19].clone();
    cases.push(("repeated-t", join(&rep), vec!["row 21", "'t'"]));
    // missing column tau.joint2
    let tj2 = cols.iter().position(|c| *c == "tau.joint2").unwrap();
    let drop_col: Vec<String> = good
        .iter()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != tj2)
                .map(|(_, v)| v)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect();
    cases.push((
        "missing-column",
        join(&drop_col),
        vec!["tau.joint2", "row 1"],
    ));
    // short row at line 16
    let mut short = good.clone();
    let mut f: Vec<&str> = short[15].split(',').collect();
    f.pop();
    short[15] = f.join(",");
    cases.push(("short-row", join(&short), vec!["row 16", "tau.joint2"]));
    // not a number
    let mut word = good.clone();
    let mut f: Vec<String> = good[5].split(',').map(|s| s.to_string()).collect();
    f[1] = "abc".into();
    word[5] = f.join(",");
    cases.push(("not-a-number", join(&word), vec!["row 6", cols[1]]));
    // empty file, header only
    cases.push(("empty", String::new(), vec!["empty"]));
    cases.push(("header-only", format!("{header}\n"), vec!["no data rows"]));
    for (name, body, needles) in cases {
        let p = dir.join(format!("{name}.csv"));
        std::fs::write(&p, &body).unwrap();
        for stream in [false, true] {
            let o = if stream {
                let mut c = Command::new(bin())
                    .args(["estimate", "--urdf", &planar_urdf(), "--log", "-"])
                    .stdin(Stdio::piped())
                    .stdout(Stdio::piped())
                    .stderr(Stdio::piped())
                    .spawn()
                    .unwrap();
                c.stdin.take().unwrap().write_all(body.as_bytes()).unwrap();
                c.wait_with_output().unwrap()
            } else {
                run(&["estimate", "--urdf", &planar_urdf(), "--log", s(&p)])
            };
            let err = stderr(&o);
            assert_eq!(o.status.code(), Some(2), "{name} (stream {stream}): {err}");
            for n in &needles {
                assert!(
                    err.contains(n),
                    "{name} (stream {stream}): '{n}' not in: {err}"
                );
            }
            assert!(!err.contains("panicked"), "{name}: {err}");
            if !stream {
                assert!(err.contains(s(&p)), "{name}: file not named: {err}");
            }
        }
    }
    // bad options are exit 2 as well
    let log = l.path();
    for args in [
        vec!["--frame", "nowhere"],
        vec!["--adapt", "wings"],
        vec!["--learn-until", "later"],
        vec!["--filter-order", "3"],
        vec!["--cutoff-hz", "-5"],
        vec!["--payload", "1,2"],
    ] {
        let planar = planar_urdf();
        let mut all = vec!["estimate", "--urdf", &planar, "--log", s(&log)];
        all.extend_from_slice(&args);
        let o = run(&all);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(o.stdout.is_empty(), "{args:?}: nothing on stdout");
    }
}

/// The planar arm with friction (viscous 0.3, Coulomb 0.2 per joint) that the URDF lacks;
/// contact-free until 8 s, then the paper's force.
fn friction_log() -> &'static Shared {
    static L: OnceLock<Shared> = OnceLock::new();
    L.get_or_init(|| {
        let plant = with_friction(&load(&planar_urdf()), 0.3, 0.2);
        let mut spec = SimSpec::new(plant, "tool", 14.0, ramp_in(paper_reference(), 1.0));
        spec.force = paper_force(8.0);
        make("friction", spec)
    })
}

#[test]
fn identify_friction_and_estimate_with_the_identified_urdf() {
    let l = friction_log();
    let log = l.path();
    let fitted = l.dir.join("fitted.urdf");
    let o = run(&[
        "identify",
        "--urdf",
        &planar_urdf(),
        "--log",
        s(&log),
        "--params",
        "friction",
        "--until",
        "8",
        "--out",
        s(&fitted),
        "--json",
    ]);
    assert!(o.status.success(), "identify: {}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let params = v["params"].as_array().unwrap();
    let mut fitted_values = Vec::new();
    for p in params {
        let name = p["name"].as_str().unwrap();
        let value = p["value"].as_f64().unwrap();
        let truth = if name.ends_with(".fv") { 0.3 } else { 0.2 };
        fitted_values.push(format!("{name} {value:.5}"));
        assert!(
            (value / truth - 1.0).abs() < 0.03,
            "{name}: fitted {value}, true {truth}"
        );
    }
    assert!(v["condition"].as_f64().unwrap() >= 1.0);
    assert!(v["rms_residual_nm"].as_f64().unwrap() < 0.01);
    assert_eq!(v["window"][0].as_f64(), Some(0.0));
    assert!((v["window"][1].as_f64().unwrap() - 8.0).abs() < 1e-9);
    // the written URDF loads and carries the friction on both joints
    let text = std::fs::read_to_string(&fitted).unwrap();
    assert_eq!(text.matches("<dynamics").count(), 2, "{text}");
    let m = load(s(&fitted));
    for c in m.coords() {
        assert!((c.viscous / 0.3 - 1.0).abs() < 0.03 && (c.coulomb / 0.2 - 1.0).abs() < 0.03);
    }
    // estimate: without friction, with the identified URDF, with friction adaptation
    let f = |urdf: &str, extra: &[&str]| {
        let mut args = vec!["--urdf", urdf, "--log", s(&log)];
        args.extend_from_slice(extra);
        score(&estimate(&args).0, &l.log, 8.5, 14.0).force_rel
    };
    let without = f(&planar_urdf(), &[]);
    let identified = f(s(&fitted), &[]);
    let adapted = f(
        &planar_urdf(),
        &["--adapt", "friction", "--learn-until", "8"],
    );
    let exact_urdf = l.dir.join("exact.urdf");
    std::fs::write(
        &exact_urdf,
        std::fs::read_to_string(planar_urdf()).unwrap().replace(
            "<axis xyz=\"0 -1 0\"/>",
            "<axis xyz=\"0 -1 0\"/>\n    <dynamics damping=\"0.3\" friction=\"0.2\"/>",
        ),
    )
    .unwrap();
    let exact = f(s(&exact_urdf), &[]);
    eprintln!(
        "friction plant: identified {}; force rel RMS without friction {:.2} %, identified URDF {:.3} %, --adapt friction {:.3} %, exact {:.3} %",
        fitted_values.join(", "),
        100.0 * without,
        100.0 * identified,
        100.0 * adapted,
        100.0 * exact
    );
    assert!(identified < without / 5.0, "{identified} vs {without}");
    assert!(
        identified < 2.0 * exact.max(0.005),
        "{identified} vs {exact}"
    );
    assert!(adapted < 2.0 * exact.max(0.005), "{adapted} vs {exact}");
}

#[test]
fn identify_masses_and_base_then_estimate_with_fit() {
    let l = planar_late_force_log();
    let text = std::fs::read_to_string(planar_urdf()).unwrap();
    let urdf = l.dir.join("fit-scaled.urdf");
    std::fs::write(
        &urdf,
        scale_links(&text, &[("link1", 1.25), ("link2", 0.8)]),
    )
    .unwrap();
    let log = l.path();
    let exact = score(
        &estimate(&["--urdf", &planar_urdf(), "--log", s(&log)]).0,
        &l.log,
        6.5,
        12.0,
    )
    .force_rel;
    let wrong = score(
        &estimate(&["--urdf", s(&urdf), "--log", s(&log)]).0,
        &l.log,
        6.5,
        12.0,
    )
    .force_rel;
    for map in ["masses", "base", "masses,friction"] {
        let o = run(&[
            "identify",
            "--urdf",
            s(&urdf),
            "--log",
            s(&log),
            "--params",
            map,
            "--from",
            "0",
            "--until",
            "6",
            "--json",
        ]);
        assert!(o.status.success(), "identify {map}: {}", stderr(&o));
        let fit = l.dir.join(format!("fit-{map}.json"));
        std::fs::write(&fit, &o.stdout).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        if map.starts_with("masses") {
            for p in v["params"].as_array().unwrap() {
                let (name, value) = (p["name"].as_str().unwrap(), p["value"].as_f64().unwrap());
                let truth = match name {
                    "link1.mass" => 0.8,
                    "link2.mass" => 2.3,
                    _ => 0.0,
                };
                if truth > 0.0 {
                    assert!((value / truth - 1.0).abs() < 0.01, "{name} = {value}");
                } else {
                    assert!(value.abs() < 0.01, "{name} = {value}");
                }
            }
        }
        let (out, _) = estimate(&["--urdf", s(&urdf), "--log", s(&log), "--fit", s(&fit)]);
        let with_fit = score(&out, &l.log, 6.5, 12.0).force_rel;
        eprintln!(
            "identify {map} on [0, 6] s, estimate --fit: force rel RMS {:.3} % (wrong URDF {:.2} %, exact {:.3} %)",
            100.0 * with_fit,
            100.0 * wrong,
            100.0 * exact
        );
        assert!(with_fit < 2.0 * exact.max(0.005), "{map}: {with_fit}");
        if map == "base" {
            // base parameters are adapted from their fitted values, frozen
            assert!(out.header.iter().any(|h| h.starts_with("param.base.")));
            assert!(out.column("learning").iter().all(|v| *v == 0.0));
        }
    }
    // text output names the parameters and the conditioning
    let o = run(&[
        "identify",
        "--urdf",
        s(&urdf),
        "--log",
        s(&log),
        "--params",
        "masses",
        "--until",
        "6",
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    assert!(
        text.contains("link1.mass") && text.contains("condition number"),
        "{text}"
    );
    // a window without rows is bad input
    let o = run(&[
        "identify",
        "--urdf",
        s(&urdf),
        "--log",
        s(&log),
        "--params",
        "masses",
        "--from",
        "50",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn config_file_then_flags() {
    let l = planar_force_log();
    let log = l.path();
    let cfg = l.dir.join("estimator.toml");
    std::fs::write(
        &cfg,
        "[estimator]\nobserver = \"momentum\"\ncutoff_hz = 25.0\nfilter_order = 1\n",
    )
    .unwrap();
    let (out, err) = estimate(&[
        "--urdf",
        &planar_urdf(),
        "--log",
        s(&log),
        "--config",
        s(&cfg),
    ]);
    assert!(out.column("cutoff_hz").iter().all(|v| *v == 25.0));
    assert!(
        !err.contains("cutoff"),
        "a fixed cutoff is not reported: {err}"
    );
    let (out2, _) = estimate(&[
        "--urdf",
        &planar_urdf(),
        "--log",
        s(&log),
        "--config",
        s(&cfg),
        "--cutoff-hz",
        "30",
    ]);
    assert!(out2.column("cutoff_hz").iter().all(|v| *v == 30.0));
    // the config's observer is used: same as the flag
    let (out3, _) = estimate(&[
        "--urdf",
        &planar_urdf(),
        "--log",
        s(&log),
        "--observer",
        "momentum",
        "--cutoff-hz",
        "25",
        "--filter-order",
        "1",
    ]);
    assert_eq!(out.rows, out3.rows);
    // an unknown key is bad input, naming it
    std::fs::write(&cfg, "[estimator]\ncutoff = 25.0\n").unwrap();
    let o = run(&[
        "estimate",
        "--urdf",
        &planar_urdf(),
        "--log",
        s(&log),
        "--config",
        s(&cfg),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("cutoff"), "{}", stderr(&o));
}

#[test]
fn wrench_columns_and_payload() {
    // a 0.5 kg payload at the tool that the URDF lacks: the estimator sees its weight
    let dir = temp_dir("payload");
    let model = load(&planar_urdf());
    let tool = model.frame_id("tool").unwrap();
    let plant = model.with_payload(tool, &[0.5]).unwrap();
    let spec = SimSpec::new(plant, "tool", 4.0, paper_reference());
    let log = simulate(&spec);
    let path = dir.join("log.csv");
    log.write(&path, true);
    let (out, _) = estimate(&["--urdf", &planar_urdf(), "--log", s(&path), "--wrench"]);
    for c in ["fx", "fy", "fz", "mx", "my", "mz"] {
        out.col(c);
    }
    let (free, _) = estimate(&["--urdf", &planar_urdf(), "--log", s(&path)]);
    let (loaded, _) = estimate(&[
        "--urdf",
        &planar_urdf(),
        "--log",
        s(&path),
        "--payload",
        "0.5",
    ]);
    let mean_fz = |t: &Table| {
        let (tc, fz) = (t.col("t"), t.col("fz"));
        let rows: Vec<&Vec<f64>> = t
            .rows
            .iter()
            .enumerate()
            .filter(|(k, r)| r[tc] > 0.5 && log.sigma[*k] > 0.1)
            .map(|(_, r)| r)
            .collect();
        rows.iter().map(|r| r[fz]).sum::<f64>() / rows.len() as f64
    };
    let (fz_free, fz_loaded) = (mean_fz(&free), mean_fz(&loaded));
    eprintln!("payload 0.5 kg: mean fz without --payload {fz_free:.4} N, with {fz_loaded:.5} N");
    // the weight −m·g, up to the payload's own inertial force −m·a (mean of a over the window
    // is not zero): within 3 %
    assert!((fz_free / (-0.5 * 9.81) - 1.0).abs() < 0.03, "{fz_free}");
    assert!(fz_loaded.abs() < 0.02, "{fz_loaded}");
}

// ---------------------------------------------------------------------------------------------
// Logs that begin with the robot already moving and accelerating: the estimator must not learn
// its own start-up transient (≈ M(q₀)·q̈(0) while the filters settle). Before the library's
// start-up handling (commit b761d78) RLS diverged on both: the UR5 masses reached 1e30 within
// 50 ms (upper_arm_link 8.393 → 32.5 after one sample, even with the exact URDF), and joint2's
// friction of the planar arm ran away (fc 63 N m at 0.25 s, 1172 at 8 s).

#[test]
fn ur5_masses_adapted_on_a_log_that_starts_in_motion() {
    let dir = temp_dir("ur5-in-motion");
    let reference = sines_reference(
        vec![0.0, -1.0, 1.3, -1.6, -1.5, 0.0],
        vec![0.7, 0.4, 0.5, 0.7, 0.5, 0.9],
        vec![0.45, 1.1, 1.9],
    );
    let mut spec = SimSpec::new(load(&ur5_urdf()), "tool0", 14.0, reference);
    spec.force = ur5_force(8.0);
    let log = simulate(&spec);
    let path = dir.join("log.csv");
    log.write(&path, true);
    let text = std::fs::read_to_string(ur5_urdf()).unwrap();
    let urdf = dir.join("scaled.urdf");
    let factors = [
        ("shoulder_link", 0.8),
        ("upper_arm_link", 1.25),
        ("forearm_link", 0.9),
        ("wrist_1_link", 1.2),
        ("wrist_2_link", 0.85),
        ("wrist_3_link", 1.1),
    ];
    std::fs::write(&urdf, scale_links(&text, &factors)).unwrap();
    let (out, _) = estimate(&[
        "--urdf",
        s(&urdf),
        "--log",
        s(&path),
        "--frame",
        "tool0",
        "--adapt",
        "masses",
        "--learn-until",
        "8",
    ]);
    let truth = load(&ur5_urdf());
    let mut report = Vec::new();
    for b in truth.bodies() {
        let m = last(&out, &format!("param.{}.mass", b.name));
        report.push(format!("{} {m:.4}", b.name));
        assert!((m / b.inertia.mass - 1.0).abs() < 0.02, "{}: {m}", b.name);
    }
    let f = score(&out, &log, 8.5, 14.0).force_rel;
    eprintln!(
        "ur5 in motion from t = 0, masses scaled: {}; force rel RMS {:.3} %",
        report.join(", "),
        100.0 * f
    );
    assert!(f < 0.05, "force error {f}");
}

#[test]
fn friction_adapted_on_a_log_that_starts_in_motion() {
    let dir = temp_dir("friction-in-motion");
    let plant = with_friction(&load(&planar_urdf()), 0.3, 0.2);
    let mut spec = SimSpec::new(plant, "tool", 14.0, paper_reference());
    spec.force = paper_force(8.0);
    let log = simulate(&spec);
    let path = dir.join("log.csv");
    log.write(&path, true);
    let f = |urdf: &str, extra: &[&str]| {
        let mut args = vec!["--urdf", urdf, "--log", s(&path)];
        args.extend_from_slice(extra);
        score(&estimate(&args).0, &log, 8.5, 14.0).force_rel
    };
    let adapted = f(
        &planar_urdf(),
        &["--adapt", "friction", "--learn-until", "8"],
    );
    let exact_urdf = dir.join("exact.urdf");
    std::fs::write(
        &exact_urdf,
        std::fs::read_to_string(planar_urdf()).unwrap().replace(
            "<axis xyz=\"0 -1 0\"/>",
            "<axis xyz=\"0 -1 0\"/>\n    <dynamics damping=\"0.3\" friction=\"0.2\"/>",
        ),
    )
    .unwrap();
    let exact = f(s(&exact_urdf), &[]);
    eprintln!(
        "friction, in motion from t = 0: --adapt friction {:.3} %, exact {:.3} %",
        100.0 * adapted,
        100.0 * exact
    );
    assert!(adapted < 2.0 * exact, "{adapted} vs {exact}");
}

/// `--adapt base` started from the URDF (learning frozen) must reproduce the estimate of the
/// URDF itself: the base map folds the dependent inertial parameters into the base ones, and
/// `ParamMap::combine` must keep them out of the offset (it once restored them: 565 % error).
#[test]
fn adapting_base_parameters_from_the_urdf_changes_nothing() {
    let l = planar_force_log();
    let log = l.path();
    let (plain, _) = estimate(&["--urdf", &planar_urdf(), "--log", s(&log)]);
    let (base, _) = estimate(&[
        "--urdf",
        &planar_urdf(),
        "--log",
        s(&log),
        "--adapt",
        "base",
        "--learn-until",
        "0",
    ]);
    let a = score(&plain, &l.log, 0.5, 12.0);
    let b = score(&base, &l.log, 0.5, 12.0);
    assert!(
        (a.force_rel - b.force_rel).abs() < 1e-3,
        "force error {} without, {} with --adapt base",
        a.force_rel,
        b.force_rel
    );
}

/// Issue 6 on a real robot (`../shared/realdata/panda_gaz2019`, GPL-3.0 data that never enters
/// the project; skipped when absent): `identify --params masses,friction --until 14.68`, then
/// `estimate` with the URDF it wrote, scored over the last 30 % (free motion: every estimated
/// torque is model error). Measured: τ̂_ext RMS 0.241 N m (target ≤ 0.3), f̂ at panda_link8
/// 1.316 N RMS (target ≤ 2.0); the URDF as shipped: 0.445 N m, 3.507 N. Going further,
/// `identify --params base,friction` + `estimate --fit`: 0.114 N m, 0.825 N (0.158 N m, 0.991 N
/// before the fit carried its free-motion error per cutoff, which moved the data-chosen
/// bandwidth from 6.9 Hz down: README, "Uncertainty"). Fitting masses this way drives panda_link1 and panda_link2 to their lower bound
/// (0.1 % of the URDF's): their mass shows only weakly, and the fit uses them to absorb model
/// error.
#[test]
#[ignore = "reads ../shared/realdata (not part of the project)"]
fn panda_real_log_identify_then_estimate() {
    let dir = format!(
        "{}/../shared/realdata/panda_gaz2019",
        env!("CARGO_MANIFEST_DIR")
    );
    let (urdf, log) = (format!("{dir}/panda_arm.urdf"), format!("{dir}/log.csv"));
    if !Path::new(&log).exists() {
        eprintln!("skipped: {log} not found");
        return;
    }
    let tmp = temp_dir("panda");
    let fitted = tmp.join("fitted.urdf");
    let o = run(&[
        "identify",
        "--urdf",
        &urdf,
        "--log",
        &log,
        "--params",
        "masses,friction",
        "--until",
        "14.68",
        "--out",
        s(&fitted),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let held_out = |t: &Table| {
        let tc = t.col("t");
        let sc = t.col("sigma_min");
        let taus: Vec<usize> = (0..t.header.len())
            .filter(|&i| t.header[i].starts_with("tau_ext."))
            .collect();
        let f = [t.col("fx"), t.col("fy"), t.col("fz")];
        let (mut st, mut nt, mut sf, mut nf) = (0.0, 0, 0.0, 0);
        for r in t.rows.iter().filter(|r| r[tc] >= 14.68) {
            for &i in &taus {
                st += r[i] * r[i];
                nt += 1;
            }
            if r[sc] >= 0.1 {
                sf += f.iter().map(|&i| r[i] * r[i]).sum::<f64>();
                nf += 1;
            }
        }
        ((st / nt as f64).sqrt(), (sf / nf as f64).sqrt())
    };
    let (tau, force) = held_out(&estimate(&["--urdf", s(&fitted), "--log", &log]).0);
    let o = run(&[
        "identify",
        "--urdf",
        &urdf,
        "--log",
        &log,
        "--params",
        "base,friction",
        "--until",
        "14.68",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let fit = tmp.join("fit.json");
    std::fs::write(&fit, &o.stdout).unwrap();
    let (tau_b, force_b) =
        held_out(&estimate(&["--urdf", &urdf, "--log", &log, "--fit", s(&fit)]).0);
    eprintln!(
        "panda, last 30 %: masses+friction URDF: tau_ext RMS {tau:.3} N m, force RMS {force:.3} N; base+friction --fit: {tau_b:.3} N m, {force_b:.3} N"
    );
    assert!(tau <= 0.3 && force <= 2.0, "{tau} N m, {force} N");
    assert!(tau_b <= 0.3 && force_b <= 2.0, "{tau_b} N m, {force_b} N");
}

/// Issue 6: a 6-DOF, 60 s log at 1 kHz (60 000 rows) in under 0.5 s. Timing needs the release
/// binary: `cargo build --release` and `cargo test --release --test cli_estimate -- --ignored`.
#[test]
#[ignore]
fn ur5_60000_rows_under_half_a_second() {
    let dir = temp_dir("timing");
    let mut spec = SimSpec::new(load(&ur5_urdf()), "tool0", 59.999, ur5_reference());
    spec.substeps = 2;
    spec.force = ur5_force(0.0);
    let log = simulate(&spec);
    assert_eq!(log.samples.len(), 60_000);
    let path = dir.join("log.csv");
    log.write(&path, true);
    let out = dir.join("out.csv");
    let t0 = std::time::Instant::now();
    let o = run(&[
        "estimate",
        "--urdf",
        &ur5_urdf(),
        "--log",
        s(&path),
        "--out",
        s(&out),
    ]);
    let secs = t0.elapsed().as_secs_f64();
    assert!(o.status.success(), "{}", stderr(&o));
    eprintln!("60 000 rows, 6 DOF: {secs:.3} s");
    assert!(secs < 0.5, "{secs} s");
}

/// Online friction adaptation on the real Panda log (free motion: every estimated torque is
/// error) must stay bounded: RLS once fitted the sensor offsets at rest with the Coulomb column
/// and reached fc = 100 N m (τ̂_ext 9.7 N m RMS). With RLS's measurement variance taken from the
/// running prediction error it stays at the URDF's level (measured 0.447 N m over the last 30 %).
#[test]
#[ignore = "reads ../shared/realdata (not part of the project)"]
fn panda_online_friction_adaptation_stays_bounded() {
    let dir = repo("../shared/realdata/panda_gaz2019");
    let (urdf, log) = (format!("{dir}/panda_arm.urdf"), format!("{dir}/log.csv"));
    let o = run(&[
        "estimate",
        "--urdf",
        &urdf,
        "--log",
        &log,
        "--adapt",
        "friction",
        "--learn-until",
        "auto",
        "--frame",
        "panda_link8",
        "--rms-from",
        "14.68",
        "--out",
        "/dev/null",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let rms: f64 = err
        .split("RMS of tau_ext over all joints ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no RMS line in: {err}"));
    assert!(
        rms < 0.5,
        "online friction adaptation: τ̂_ext RMS {rms} N m over the last 30 %"
    );
}

/// The planar log with white noise of `sigma` rad/s on the measured velocities (seeded).
fn noisy_copy(l: &Shared, name: &str, sigma: f64) -> PathBuf {
    let mut log = l.log.clone();
    log.add_velocity_noise(sigma, 0x9e37_79b9_7f4a_7c15);
    let dir = temp_dir(name);
    let path = dir.join("log.csv");
    log.write(&path, true);
    path
}

/// Issue 12: the data-chosen cutoff must be exactly what `--cutoff-hz` with the reported value
/// gives (same order too, issue 14 fault 4): every row from the end of the warm-up on is
/// identical, byte for byte, for both observers.
#[test]
fn automatic_cutoff_equals_the_explicit_flag_at_the_reported_value() {
    let log = noisy_copy(planar_force_log(), "auto_vs_explicit", 1e-3);
    let dir = log.parent().unwrap().to_path_buf();
    for observer in ["dob", "momentum"] {
        let auto_out = dir.join(format!("auto_{observer}.csv"));
        let o = run(&[
            "estimate",
            "--urdf",
            &planar_urdf(),
            "--log",
            s(&log),
            "--frame",
            "tool",
            "--observer",
            observer,
            "--out",
            s(&auto_out),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let err = stderr(&o);
        let hz: f64 = err
            .split("cutoff ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no cutoff reported: {err}"));
        assert!(
            (3.0..30.0).contains(&hz),
            "1e-3 rad/s of noise puts the cutoff near 10 Hz, not {hz}"
        );
        let explicit_out = dir.join(format!("explicit_{observer}.csv"));
        let o = run(&[
            "estimate",
            "--urdf",
            &planar_urdf(),
            "--log",
            s(&log),
            "--frame",
            "tool",
            "--observer",
            observer,
            "--cutoff-hz",
            &hz.to_string(),
            "--out",
            s(&explicit_out),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let a = std::fs::read_to_string(&auto_out).unwrap();
        let b = std::fs::read_to_string(&explicit_out).unwrap();
        let (a, b): (Vec<&str>, Vec<&str>) = (a.lines().collect(), b.lines().collect());
        assert_eq!(a.len(), b.len());
        // header + the 200 warm-up rows (provisional: emitted before the choice)
        let warmup = 200;
        assert!(a.len() > 10 * warmup);
        for (i, (x, y)) in a.iter().zip(&b).enumerate().skip(warmup + 1) {
            assert_eq!(x, y, "{observer}: row {i} differs");
        }
        // and the warm-up rows really were provisional (the test can fail)
        assert_ne!(
            a[2], b[2],
            "{observer}: the first rows ran at the 80 Hz start"
        );
    }
}
