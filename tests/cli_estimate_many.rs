//! `estimate --log DIR/ --out OUTDIR/` through the binary: every log of a folder in parallel,
//! each output byte for byte the one a run on that log alone writes, a bad log named while the
//! others still finish (interfaces.md, "Many logs").

use crate::common::{path_str as s, run_bin_env};
use crate::common_sim::*;
use std::path::Path;
use std::process::Output;

/// Runs the binary with rayon's pool set to `threads`.
fn run(args: &[&str], threads: &str) -> Output {
    run_bin_env(args, &[("RAYON_NUM_THREADS", Some(threads))])
}

/// A folder of three planar-arm logs (different forces, one without `dq`) and a text file that
/// is not a log.
fn folder(name: &str) -> std::path::PathBuf {
    let dir = temp_dir(name);
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    for (k, (file, t_on, with_dq)) in [
        ("a.csv", 0.0, true),
        ("b.csv", 2.0, true),
        ("c.csv", 1.0, false),
    ]
    .into_iter()
    .enumerate()
    {
        let urdf = repo("robots/planar_2link.urdf");
        let mut spec = SimSpec::new(load(&urdf), "tool", 3.0 + k as f64, paper_reference());
        spec.force = paper_force(t_on);
        simulate(&spec).write(&logs.join(file), with_dq);
    }
    std::fs::write(logs.join("notes.txt"), "not a log\n").unwrap();
    dir
}

fn one_at_a_time(urdf: &str, log: &Path, out: &Path) {
    let o = run(
        &[
            "estimate",
            "--urdf",
            urdf,
            "--adapt",
            "masses",
            "--log",
            s(log),
            "--out",
            s(out),
        ],
        "1",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn folder_outputs_equal_the_runs_one_at_a_time_and_a_bad_log_is_named() {
    let dir = folder("estimate-many");
    let logs = dir.join("logs");
    let urdf = repo("robots/planar_2link.urdf");
    let alone = dir.join("alone");
    std::fs::create_dir_all(&alone).unwrap();
    for stem in ["a", "b", "c"] {
        one_at_a_time(
            &urdf,
            &logs.join(format!("{stem}.csv")),
            &alone.join(format!("{stem}.csv")),
        );
    }
    for threads in ["1", "2"] {
        let out = dir.join(format!("out{threads}"));
        let o = run(
            &[
                "estimate",
                "--urdf",
                &urdf,
                "--adapt",
                "masses",
                "--log",
                s(&logs),
                "--out",
                s(&out),
            ],
            threads,
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let mut written: Vec<String> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        written.sort();
        assert_eq!(written, ["a.csv", "b.csv", "c.csv"], "{threads} threads");
        for f in &written {
            let (par, seq) = (
                std::fs::read(out.join(f)).unwrap(),
                std::fs::read(alone.join(f)).unwrap(),
            );
            assert!(
                par == seq,
                "{f}: {threads} threads differs from the run alone"
            );
        }
    }
    // a bad log: named on stderr with its row, exit 2, and the other logs still written
    let text = std::fs::read_to_string(logs.join("b.csv")).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines[5] = "0.004,oops";
    std::fs::write(logs.join("b.csv"), lines.join("\n") + "\n").unwrap();
    let out = dir.join("out_bad");
    let o = run(
        &[
            "estimate",
            "--urdf",
            &urdf,
            "--adapt",
            "masses",
            "--log",
            s(&logs),
            "--out",
            s(&out),
        ],
        "2",
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("b.csv") && err.contains("1 of 3 logs failed"),
        "{err}"
    );
    assert!(!out.join("b.csv").exists());
    for f in ["a.csv", "c.csv"] {
        assert!(std::fs::read(out.join(f)).unwrap() == std::fs::read(alone.join(f)).unwrap());
    }
}

#[test]
fn folder_runs_refuse_writing_onto_the_logs_and_need_an_out_folder() {
    let dir = folder("estimate-many-refusals");
    let logs = dir.join("logs");
    let urdf = repo("robots/planar_2link.urdf");
    let before = std::fs::read(logs.join("a.csv")).unwrap();
    for (out, expect) in [
        (Some(s(&logs).to_string()), "is the folder of the logs"),
        (None, "needs --out OUTDIR/"),
        (
            Some(s(&logs.join("a.csv")).to_string()),
            "--out is a folder",
        ),
    ] {
        let mut args = vec!["estimate", "--urdf", &urdf, "--log", s(&logs)];
        if let Some(o) = &out {
            args.extend_from_slice(&["--out", o]);
        }
        let o = run(&args, "2");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(expect), "{out:?}: {err}");
    }
    assert!(std::fs::read(logs.join("a.csv")).unwrap() == before);
    let names = std::fs::read_dir(&logs).unwrap().count();
    assert_eq!(names, 4, "nothing written into the logs' folder");
}
