//! Hostile values through the real binary (issue 16, second pass): names that need CSV quoting
//! from `simulate` to `estimate`, a stream cut inside its last row, bad values in an estimator
//! config or a scenario's `[estimator]` table, and `--rms-from`'s running sums against the rows
//! it summarises.

use crate::data_safety::{bin, log_text, run, scratch, stderr, URDF};
use std::io::Write as _;
use std::path::Path;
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

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The header and the rows of a CSV, read through the csv crate (quotes honoured).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::Reader::from_path(path).unwrap();
    let head = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|rec| rec.unwrap().iter().map(String::from).collect())
        .collect();
    (head, rows)
}

/// A joint named with a comma, a quote and a line end, and a link named with a comma and a line
/// end: `simulate` writes them quoted in `log.csv` and `timeseries.csv`, `estimate` reads that
/// log back and writes its own header quoted, every row as wide as its header.
#[test]
fn names_with_comma_quote_and_newline_survive_simulate_then_estimate() {
    let d = scratch("quoted-names");
    let joint = "joint,\"2\"\nb";
    let link = "link,2\nx";
    let urdf = std::fs::read_to_string(URDF)
        .unwrap()
        .replace("\"joint2\"", "\"joint,&quot;2&quot;&#10;b\"")
        .replace("\"link2\"", "\"link,2&#10;x\"");
    assert!(urdf.contains("link,2&#10;x"), "the fixture renames link2");
    let urdf_path = d.join("robot.urdf");
    std::fs::write(&urdf_path, urdf).unwrap();
    let sim = d.join("sim");
    let o = run(&[
        "simulate",
        "--urdf",
        s(&urdf_path),
        "--out",
        s(&sim),
        "--set",
        "sim.duration=0.5",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let log_rows = read_csv(&sim.join("log.csv")).1.len();
    for file in ["log.csv", "timeseries.csv"] {
        let (head, rows) = read_csv(&sim.join(file));
        assert!(head.contains(&format!("q.{joint}")), "{file}: {head:?}");
        assert!(rows.len() > 100, "{file}: {} rows", rows.len());
        assert!(rows.iter().all(|r| r.len() == head.len()), "{file}");
    }
    let out = d.join("est.csv");
    let o = run(&[
        "estimate",
        "--urdf",
        s(&urdf_path),
        "--log",
        s(&sim.join("log.csv")),
        "--config",
        s(&sim.join("estimator.toml")),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (head, rows) = read_csv(&out);
    assert!(head.contains(&format!("tau_ext.{joint}")), "{head:?}");
    assert_eq!(rows.len(), log_rows, "one output row per log row");
    assert!(rows.iter().all(|r| r.len() == head.len()));
    assert!(
        stderr(&o).contains("force at frame 'tool'"),
        "{}",
        stderr(&o)
    );

    // `--contacts` names the link in its rows: `link,2\nx` stays one field. A log at rest
    // (gravity held, from `eval`) with 10 N m taken off the renamed joint from t = 2.5 s.
    let o = run(&["eval", s(&urdf_path), "--q", "0.3,1.0"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let eval: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let g: Vec<f64> = eval["gravity"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let log = d.join("contact.csv");
    let mut w = csv::Writer::from_path(&log).unwrap();
    let head = [
        "t",
        "q.joint1",
        &format!("q.{joint}"),
        "tau.joint1",
        &format!("tau.{joint}"),
    ];
    w.write_record(head).unwrap();
    for k in 0..4000 {
        let t = k as f64 * 1e-3;
        let q1 = 0.3 + 0.002 * (2.0 * t).sin();
        let q2 = 1.0 + 0.002 * (3.0 * t).sin();
        let push = if t >= 2.5 { 10.0 } else { 0.0 };
        w.write_record([t, q1, q2, g[0], g[1] - push].map(|v| v.to_string()))
            .unwrap();
    }
    w.flush().unwrap();
    drop(w);
    let th = d.join("thresholds.toml");
    let o = run(&[
        "calibrate",
        "--urdf",
        s(&urdf_path),
        "--log",
        s(&log),
        "--until",
        "2.4",
        "--out",
        s(&th),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = d.join("contacts.csv");
    let o = run(&[
        "estimate",
        "--urdf",
        s(&urdf_path),
        "--log",
        s(&log),
        "--contacts",
        "--thresholds",
        s(&th),
        "--cutoff-hz",
        "20",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (head, rows) = read_csv(&out);
    assert!(rows.iter().all(|r| r.len() == head.len()));
    let at = head.iter().position(|h| h == "contact_link").unwrap();
    assert!(
        rows.iter().any(|r| r[at] == link),
        "the push on the renamed joint is isolated to its link"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

fn estimate_stdin(input: &str) -> Output {
    let mut child = bin()
        .args([
            "estimate",
            "--urdf",
            URDF,
            "--log",
            "-",
            "--cutoff-hz",
            "20",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    child.wait_with_output().unwrap()
}

/// A stream that stops inside its last number (`0.12` of `0.125`) is refused at that row,
/// after the rows before it were written; the same stream with its line end is whole, and a
/// file whose last line lacks its line end is still read in full.
#[test]
fn a_stream_cut_inside_its_last_row_is_refused_at_that_row() {
    let full = log_text(300);
    let cut = &full[..full.len() - 3];
    let o = estimate_stdin(cut);
    assert_bad(&o, &["<stdin>", "row 301 (data row 300)", "cut"]);
    let rows_out = String::from_utf8_lossy(&o.stdout).lines().count();
    assert_eq!(rows_out, 300, "header + the 299 complete rows");

    let o = estimate_stdin(&full);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 301);

    let d = scratch("cut-file");
    let log = d.join("log.csv");
    std::fs::write(&log, full.trim_end()).unwrap();
    let o = run(&["estimate", "--urdf", URDF, "--log", s(&log)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 301);
    std::fs::remove_dir_all(&d).unwrap();
}

/// Bad values in `--config` are refused at load, naming the file and the key.
#[test]
fn config_values_are_validated_at_load_naming_file_and_key() {
    let d = scratch("config-values");
    let log = d.join("log.csv");
    std::fs::write(&log, log_text(300)).unwrap();
    for (line, key) in [
        ("cutoff_hz = nan", "cutoff_hz"),
        ("cutoff_hz = -5.0", "cutoff_hz"),
        ("gamma = inf", "gamma"),
        ("sigma_damping = -1.0", "sigma_damping"),
        ("contact_ratio = nan", "contact_ratio"),
        ("learn_until = inf", "learn_until"),
        ("learn_until = \"soon\"", "learn_until"),
        ("payload = [1.0, nan, 0.0, 0.0]", "payload"),
    ] {
        let cfg = d.join("est.toml");
        std::fs::write(&cfg, format!("[estimator]\n{line}\n")).unwrap();
        let o = run(&[
            "estimate",
            "--urdf",
            URDF,
            "--log",
            s(&log),
            "--config",
            s(&cfg),
        ]);
        assert_bad(&o, &[s(&cfg), key]);
        assert!(o.stdout.is_empty(), "{line}: no output");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// The same checks on a scenario's `[estimator]` table, named as the scenario key.
#[test]
fn scenario_estimator_values_are_validated_at_load() {
    let d = scratch("scenario-estimator");
    for (set, key) in [
        ("estimator.sigma_damping=nan", "estimator.sigma_damping"),
        ("estimator.contact_floor=-1.0", "estimator.contact_floor"),
        ("estimator.cutoff_hz=nan", "estimator.cutoff_hz"),
    ] {
        let o = run(&["simulate", "paper-mass", "--out", s(&d), "--set", set]);
        assert_bad(&o, &["paper-mass", key]);
        assert!(!d.join("log.csv").exists(), "{set}: nothing written");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// `--rms-from T` reports the RMS of the rows it was computed from (running sums over the
/// stream): recomputed here from the output CSV.
#[test]
fn rms_from_matches_the_rows_it_summarises() {
    let d = scratch("rms-from");
    let log = d.join("log.csv");
    // the elbow bent by 1 rad, so the tool's Jacobian is well conditioned (σ_min ≥ 0.1 m)
    let mut text = String::from("t,q.joint1,q.joint2,tau.joint1,tau.joint2\n");
    for k in 0..2000 {
        let t = k as f64 * 1e-3;
        let (a, b) = ((2.0 * t).sin(), (3.0 * t).cos());
        text.push_str(&format!(
            "{t},{},{},{},{}\n",
            0.3 * a,
            1.0 + 0.2 * b,
            8.0 + a,
            2.0 * b
        ));
    }
    std::fs::write(&log, text).unwrap();
    let out = d.join("est.csv");
    let o = run(&[
        "estimate",
        "--urdf",
        URDF,
        "--log",
        s(&log),
        "--rms-from",
        "0.5",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (head, rows) = read_csv(&out);
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    let tau_cols: Vec<usize> = (0..head.len())
        .filter(|&i| head[i].starts_with("tau_ext."))
        .collect();
    let (mut st, mut nt, mut sf, mut nf, mut total) = (0.0, 0, 0.0, 0, 0);
    for r in &rows {
        let v = |i: usize| r[i].parse::<f64>().unwrap();
        if v(col("t")) < 0.5 {
            continue;
        }
        total += 1;
        for &i in &tau_cols {
            st += v(i) * v(i);
            nt += 1;
        }
        if v(col("sigma_min")) >= 0.1 {
            sf += ["fx", "fy", "fz"]
                .iter()
                .map(|c| v(col(c)).powi(2))
                .sum::<f64>();
            nf += 1;
        }
    }
    let e = stderr(&o);
    let number_after = |key: &str| -> f64 {
        e.split(key)
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no '{key}' in: {e}"))
    };
    assert!(e.contains(&format!("({total} rows)")), "{total}: {e}");
    assert!(nf > 100, "{nf} rows with sigma_min >= 0.1 m");
    let tau_rms = (st / nt as f64).sqrt();
    let f_rms = (sf / nf as f64).sqrt();
    assert!((number_after("over all joints ") - tau_rms).abs() <= 5e-5 + 1e-4 * tau_rms);
    assert!((number_after("RMS of |f| ") - f_rms).abs() <= 5e-5 + 1e-4 * f_rms);
    std::fs::remove_dir_all(&d).unwrap();
}

/// A ROS 2 bag whose second JointState claims a 4 GB string (its `name[0]` length field) is
/// refused naming the topic, the message and the field, before anything is allocated for it:
/// the run is held to 3 GB of address space, so an allocation of the claimed length would abort
/// it instead of exiting 2.
#[cfg(all(unix, feature = "ros"))]
#[test]
fn a_bag_message_claiming_a_4_gb_string_is_refused_without_allocating() {
    use sensorless::io::bag::{encode, joint_state_definition, JointState, Time, JOINT_STATE};
    let dir = scratch("bag-4gb");
    let path = dir.join("hostile.mcap");
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::Cursor::new(Vec::new()))
        .unwrap();
    let schema = w
        .add_schema(JOINT_STATE, "ros2msg", joint_state_definition().as_bytes())
        .unwrap();
    let channel = w
        .add_channel(schema, "/joint_states", "cdr", &Default::default())
        .unwrap();
    for k in 0..3u32 {
        let t = 0.001 * f64::from(k + 1);
        let msg = JointState {
            header: sensorless::io::bag::Header {
                stamp: Time::from_seconds(t),
                frame_id: String::new(),
            },
            name: vec!["joint1".into(), "joint2".into()],
            position: vec![0.1, 0.2],
            velocity: vec![0.0, 0.0],
            effort: vec![1.0, 2.0],
        };
        let mut data = encode(&msg).unwrap();
        if k == 1 {
            // payload: stamp 8, frame_id length 4 + its NUL 1, pad to 16, name count 4, then
            // name[0]'s length: "joint1" + NUL
            let at = 4 + 20;
            assert_eq!(&data[at..at + 4], &7u32.to_le_bytes());
            data[at..at + 4].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
        }
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: k,
            log_time: u64::from(k + 1) * 1_000_000,
            publish_time: u64::from(k + 1) * 1_000_000,
        };
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.finish().unwrap();
    std::fs::write(&path, w.into_inner().into_inner()).unwrap();
    for command in [&["estimate"][..], &["identify", "--params", "masses"]] {
        let o = std::process::Command::new("sh")
            .arg("-c")
            .arg("ulimit -v 3000000 && exec \"$0\" \"$@\"")
            .arg(env!("CARGO_BIN_EXE_sensorless"))
            .args(command)
            .args(["--urdf", URDF, "--log", s(&path)])
            .output()
            .unwrap();
        assert_bad(
            &o,
            &[
                "hostile.mcap",
                "/joint_states",
                "message 2",
                "`name[0]`",
                "4294967280",
            ],
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
