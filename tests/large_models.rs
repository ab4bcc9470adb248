//! Large robots through the binary (issue 16, "Resources"): what fits is computed, what cannot fit
//! is refused with a message naming the size and the limit, and nothing aborts with "memory
//! allocation failed".

use crate::common::{run_bin, stderr_text};
use std::path::PathBuf;

/// A serial chain of `n` revolute joints (axes z, y, x in turn) with the same link everywhere.
fn chain_urdf(n: usize) -> PathBuf {
    let mut text = format!("<robot name=\"chain{n}\"><link name=\"l0\"/>\n");
    let axes = ["1 0 0", "0 0 1", "0 1 0"];
    for i in 1..=n {
        text.push_str(&format!(
            "<link name=\"l{i}\"><inertial><origin xyz=\"0.05 0.01 0.02\"/><mass value=\"1\"/>\
             <inertia ixx=\"0.01\" iyy=\"0.012\" izz=\"0.011\" ixy=\"0.001\" ixz=\"0\" iyz=\"0\"/>\
             </inertial></link>\n<joint name=\"j{i}\" type=\"revolute\"><parent link=\"l{}\"/>\
             <child link=\"l{i}\"/><origin xyz=\"0.1 0 0.05\"/><axis xyz=\"{}\"/>\
             <limit lower=\"-3\" upper=\"3\" effort=\"10\" velocity=\"1\"/></joint>\n",
            i - 1,
            axes[i % 3]
        ));
    }
    text.push_str("</robot>\n");
    let dir = std::env::temp_dir().join(format!("sensorless-large-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("chain{n}.urdf"));
    std::fs::write(&path, text).unwrap();
    path
}

/// 600 joints: 7 200 regressor columns, over the base-parameter guard. `inspect` prints the model
/// and says why the base parameters are not there, in the summary and in the JSON.
#[test]
fn inspect_of_a_600_joint_chain_refuses_only_the_base_parameters() {
    let path = chain_urdf(600);
    let p = path.to_str().unwrap();
    let o = run_bin(&["inspect", p]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    assert!(out.contains("600 coordinates"), "{out}");
    assert!(
        out.contains("base parameters not computed")
            && out.contains("7200 columns")
            && out.contains("limit of 1500"),
        "{out}"
    );
    let o = run_bin(&["inspect", "--json", p]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["dof"], 600);
    assert!(v["base_parameters"]["inertial"].is_null());
    let why = v["base_parameters"]["not_computed"].as_str().unwrap();
    assert!(why.contains("7200 columns"), "{why}");
}

/// Under the guard the base parameters are computed: a 40-joint chain (the size of TIAGo).
#[test]
fn inspect_of_a_40_joint_chain_counts_its_base_parameters() {
    let path = chain_urdf(40);
    let o = run_bin(&["inspect", "--json", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (r, rf) = (
        v["base_parameters"]["inertial"].as_u64().unwrap(),
        v["base_parameters"]["with_friction"].as_u64().unwrap(),
    );
    // a chain loses at least the first body's unobservable parameters, and friction adds at
    // most its 80 columns
    assert!(r > 200 && r < 400, "{r}");
    assert!(rf > r && rf <= r + 80, "{r} {rf}");
}

/// 10 000 joints: `eval` would print a 10 000 × 100 000 regressor; it refuses with exit 2 and
/// the sizes, and `inspect` still describes the model.
#[test]
fn a_10000_joint_chain_is_refused_by_eval_and_described_by_inspect() {
    let path = chain_urdf(10_000);
    let p = path.to_str().unwrap();
    let q = vec!["0"; 10_000].join(",");
    let o = run_bin(&["eval", p, "--q", &q]);
    let err = stderr_text(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("10000-joint") && err.contains("over the limit"),
        "{err}"
    );
    assert!(!err.contains("memory allocation"), "{err}");
    let o = run_bin(&["inspect", p]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    assert!(String::from_utf8_lossy(&o.stdout)
        .into_owned()
        .contains("base parameters not computed"));
}

/// 2 000 joints, between the two above: `inspect` describes the model without its base
/// parameters (24 000 columns), `eval` refuses with the sizes and its limit.
#[test]
fn a_2000_joint_chain_is_described_by_inspect_and_refused_by_eval() {
    let path = chain_urdf(2_000);
    let p = path.to_str().unwrap();
    let o = run_bin(&["inspect", p]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    assert!(
        out.contains("2000 coordinates") && out.contains("base parameters not computed"),
        "{out}"
    );
    let q = vec!["0"; 2_000].join(",");
    let o = run_bin(&["eval", p, "--q", &q]);
    let e = stderr_text(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("2000-joint") && e.contains("over the limit"),
        "{e}"
    );
    assert!(!e.contains("memory allocation"), "{e}");
}

/// `bench` on a 100-joint chain with `--batches 1` ends within a minute (it took over 60 s).
/// Measured (release, 2 loaded cores): 13.4 s wall, 5.1 s CPU.
#[test]
#[ignore = "about 5 s of CPU"]
fn bench_of_a_100_joint_chain_with_one_batch_ends_within_a_minute() {
    let path = chain_urdf(100);
    let t = std::time::Instant::now();
    let o = run_bin(&["bench", path.to_str().unwrap(), "--batches", "1"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_text(&o));
    assert!(t.elapsed().as_secs_f64() < 60.0, "{:?}", t.elapsed());
}
