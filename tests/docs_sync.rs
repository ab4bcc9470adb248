//! The documentation against the binary, so that neither can drift: README's "Formats" tables
//! and the `--help` lists of `estimate` (its output columns) and `simulate` (the fields of
//! `summary.json`) are parsed and compared with what the binary actually writes on short runs;
//! README's Rust example is the crate's front-page doctest, and every `examples/*.rs` is shown
//! in README with its command.

use crate::common::run_bin;
use serde_json::Value;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn readme() -> String {
    std::fs::read_to_string(repo("README.md")).expect("README.md")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sensorless-docs-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the binary; panics with its stderr unless it exits 0. Returns stdout.
fn run(args: &[&str]) -> String {
    let out = run_bin(args);
    assert!(
        out.status.success(),
        "sensorless {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 output")
}

/// One documented entry: the names it documents and when they are written (README's second
/// column; `None` for the `--help` lists, which have none).
#[derive(Debug, Clone)]
struct Entry {
    names: Vec<String>,
    when: Option<String>,
}

/// The table under the first README heading that contains `heading`: per row, the backticked
/// names of its first cell and its second cell.
fn readme_table(text: &str, heading: &str) -> Vec<Entry> {
    let start = text
        .lines()
        .position(|l| l.starts_with('#') && l.contains(heading))
        .unwrap_or_else(|| panic!("README has no heading with {heading:?}"));
    let lines: Vec<&str> = text.lines().skip(start + 1).collect();
    let first = lines
        .iter()
        .position(|l| l.starts_with('|'))
        .unwrap_or_else(|| panic!("README: no table under {heading:?}"));
    let mut out = Vec::new();
    // the header row and the |---| separator come first
    for line in lines[first + 2..].iter().take_while(|l| l.starts_with('|')) {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let names: Vec<String> = cells[1]
            .split('`')
            .skip(1)
            .step_by(2)
            .map(String::from)
            .collect();
        assert!(
            !names.is_empty(),
            "README {heading:?}: row without a name: {line}"
        );
        out.push(Entry {
            names,
            when: Some(cells[2].to_string()),
        });
    }
    assert!(!out.is_empty(), "README {heading:?}: empty table");
    out
}

/// The list after the line of `help` that starts with `heading` (see src/cli/help.rs): entry
/// lines are indented by exactly two spaces, their names (comma-separated) end at the first run
/// of two spaces; deeper-indented lines continue the meaning; a blank line ends the list.
fn help_list(help: &str, heading: &str) -> Vec<Entry> {
    let start = help
        .lines()
        .position(|l| l.starts_with(heading))
        .unwrap_or_else(|| panic!("--help has no line starting with {heading:?}:\n{help}"));
    let mut out = Vec::new();
    for line in help.lines().skip(start + 1) {
        if line.trim().is_empty() {
            break;
        }
        if line.starts_with("   ") {
            continue;
        }
        let body = line
            .strip_prefix("  ")
            .unwrap_or_else(|| panic!("--help {heading:?}: unexpected line {line:?}"));
        let names_part = body.split("  ").next().unwrap_or("");
        let names: Vec<String> = names_part
            .split(',')
            .map(str::trim)
            .filter(|n| !n.is_empty())
            .map(String::from)
            .collect();
        out.push(Entry { names, when: None });
    }
    assert!(!out.is_empty(), "--help {heading:?}: empty list");
    out
}

fn flat_names(entries: &[Entry]) -> Vec<String> {
    entries.iter().flat_map(|e| e.names.clone()).collect()
}

/// Whether documented `pattern` (e.g. `tau_ext.<joint>`) matches `column`; the placeholder's
/// value is returned (empty for a literal name).
fn matches(pattern: &str, column: &str) -> Option<String> {
    match pattern.find('<') {
        Some(k) => {
            assert!(
                pattern.ends_with('>'),
                "placeholder not at the end: {pattern}"
            );
            let prefix = &pattern[..k];
            column
                .strip_prefix(prefix)
                .filter(|rest| !rest.is_empty())
                .map(String::from)
        }
        None => (pattern == column).then(String::new),
    }
}

/// Checks one header against the documented entries: every column documented, in the
/// documented order, each `<joint>` pattern expanded to exactly `joints` in order, and every
/// entry written "always" present. Returns the documented names the header used.
fn check_header(
    header: &[String],
    doc: &[Entry],
    joints: &[String],
    what: &str,
) -> BTreeSet<String> {
    let mut used = BTreeSet::new();
    let mut at = 0usize; // index of the entry the last column matched
    let mut expansions: Vec<(String, Vec<String>)> = Vec::new();
    for col in header {
        let hit = doc.iter().enumerate().skip(at).find_map(|(i, e)| {
            e.names
                .iter()
                .find_map(|n| matches(n, col).map(|v| (i, n.clone(), v)))
        });
        let (i, name, value) = hit.unwrap_or_else(|| {
            let anywhere = doc
                .iter()
                .any(|e| e.names.iter().any(|n| matches(n, col).is_some()));
            panic!(
                "{what}: column {col:?} is {} (documented: {:?})",
                if anywhere {
                    "documented, but out of the documented order"
                } else {
                    "not documented"
                },
                flat_names(doc)
            )
        });
        at = i;
        if name.ends_with("<joint>") {
            match expansions.last_mut() {
                Some((n, v)) if *n == name => v.push(value),
                _ => expansions.push((name.clone(), vec![value])),
            }
        }
        used.insert(name);
    }
    for (name, values) in &expansions {
        assert_eq!(
            values, joints,
            "{what}: {name} must expand to every joint, in order"
        );
    }
    for e in doc {
        if e.when.as_deref().is_some_and(|w| w.starts_with("always")) {
            for n in &e.names {
                assert!(
                    used.contains(n),
                    "{what}: {n} is documented as always written but is missing"
                );
            }
        }
    }
    used
}

fn csv_header(text: &str) -> Vec<String> {
    let line = text.lines().next().expect("a header line");
    line.split(',').map(String::from).collect()
}

#[test]
fn estimate_columns_in_readme_and_help_are_what_it_writes() {
    let dir = temp_dir("estimate");
    let urdf = "robots/primitive_arm.urdf";
    let sim = dir.join("sim");
    let sim_s = sim.to_str().unwrap();
    run(&[
        "simulate",
        "--urdf",
        urdf,
        "--set",
        "sim.duration=1.5",
        "--out",
        sim_s,
    ]);
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(sim.join("summary.json")).unwrap()).unwrap();
    let joints: Vec<String> = summary["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j.as_str().unwrap().to_string())
        .collect();
    let log = sim.join("log.csv");
    let log = log.to_str().unwrap();
    let fit = dir.join("fit.json");
    let fit_json = run(&[
        "identify", "--urdf", urdf, "--log", log, "--params", "masses", "--json",
    ]);
    std::fs::write(&fit, fit_json).unwrap();
    let fit = fit.to_str().unwrap();

    let readme_doc = readme_table(&readme(), "Output of `estimate`");
    let help = run(&["estimate", "--help"]);
    let help_doc = help_list(&help, "Output columns");
    assert_eq!(
        flat_names(&readme_doc),
        flat_names(&help_doc),
        "README's table and `estimate --help` list different columns"
    );

    let base = ["estimate", "--urdf", urdf, "--log", log];
    let configs: [&[&str]; 3] = [
        &[],
        &["--wrench", "--adapt", "masses", "--contacts"],
        &["--fit", fit],
    ];
    let mut used = BTreeSet::new();
    for extra in configs {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        let header = csv_header(&run(&args));
        let what = format!("estimate {}", extra.join(" "));
        used.extend(check_header(&header, &readme_doc, &joints, &what));
    }
    let documented: BTreeSet<String> = flat_names(&readme_doc).into_iter().collect();
    let never: Vec<_> = documented.difference(&used).collect();
    assert!(never.is_empty(), "documented but never written: {never:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The keys of a JSON object as dotted paths: `a.b` for nested objects, `a[].b` for arrays of
/// objects; arrays of numbers or strings, empty arrays and nulls are leaves.
fn flatten(v: &Value, prefix: &str, out: &mut BTreeSet<String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                match x {
                    Value::Object(_) => flatten(x, &p, out),
                    Value::Array(a) if a.iter().any(Value::is_object) => {
                        for item in a {
                            flatten(item, &format!("{p}[]"), out);
                        }
                    }
                    _ => {
                        out.insert(p);
                    }
                }
            }
        }
        _ => {
            out.insert(prefix.to_string());
        }
    }
}

fn summary_keys(dir: &Path) -> BTreeSet<String> {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    let v: Value = serde_json::from_str(&text).expect("valid JSON");
    let mut keys = BTreeSet::new();
    flatten(&v, "", &mut keys);
    keys
}

#[test]
fn summary_fields_in_readme_and_help_are_what_simulate_writes() {
    let dir = temp_dir("summary");
    let out = |n: &str| dir.join(n).to_str().unwrap().to_string();
    // the paper's three (params, force, hybrid blocks), a sweep, and a run with obstacles
    run(&["simulate", "paper", "--out", &out("paper")]);
    run(&[
        "simulate",
        "paper-mass",
        "--set",
        "sim.duration=1",
        "--cutoff-sweep",
        "--out",
        &out("sweep"),
    ]);
    run(&[
        "simulate",
        "examples/panda_collision.toml",
        "--set",
        "sim.duration=0.3",
        "--out",
        &out("collision"),
    ]);
    let runs = [
        dir.join("paper/paper-mass"),
        dir.join("paper/paper-force"),
        dir.join("paper/paper-hybrid"),
        dir.join("sweep"),
        dir.join("collision"),
    ];

    let readme_doc = readme_table(&readme(), "`summary.json` of `simulate`");
    let help = run(&["simulate", "--help"]);
    let help_doc = help_list(&help, "summary.json fields");
    assert_eq!(
        flat_names(&readme_doc),
        flat_names(&help_doc),
        "README's table and `simulate --help` list different summary.json fields"
    );
    let documented: BTreeSet<String> = flat_names(&readme_doc).into_iter().collect();
    let always: Vec<&String> = readme_doc
        .iter()
        .filter(|e| e.when.as_deref().is_some_and(|w| w.starts_with("always")))
        .flat_map(|e| &e.names)
        .collect();
    let mut written = BTreeSet::new();
    for r in &runs {
        let keys = summary_keys(r);
        // an empty array of objects (`params` without adaptation) shows as its bare name
        let is_documented = |k: &String| {
            documented.contains(k) || documented.iter().any(|d| d.starts_with(&format!("{k}[].")))
        };
        let undocumented: Vec<_> = keys.iter().filter(|k| !is_documented(k)).collect();
        assert!(
            undocumented.is_empty(),
            "{}/summary.json: fields not in README's table: {undocumented:?}",
            r.display()
        );
        for a in &always {
            // `params[]` is empty without adaptation: its fields cannot show
            if !a.starts_with("params[]") || r.ends_with("paper-mass") {
                assert!(
                    keys.contains(*a),
                    "{}: `{a}` documented as always written",
                    r.display()
                );
            }
        }
        written.extend(keys);
    }
    let never: Vec<_> = documented.difference(&written).collect();
    assert!(
        never.is_empty(),
        "documented but written by none of the runs: {never:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The lines of the first fenced ```rust block in `text`, with `prefix` stripped from each line.
fn rust_block(text: &str, prefix: &str) -> Vec<String> {
    let lines: Vec<String> = text
        .lines()
        .filter_map(|l| l.strip_prefix(prefix))
        .map(|l| match prefix.is_empty() {
            true => l.to_string(),
            false => l.strip_prefix(' ').unwrap_or(l).to_string(),
        })
        .collect();
    let start = lines
        .iter()
        .position(|l| l == "```rust")
        .expect("a ```rust block")
        + 1;
    let len = lines[start..]
        .iter()
        .position(|l| l == "```")
        .expect("its end");
    lines[start..start + len].to_vec()
}

#[test]
fn readme_rust_example_is_the_doctested_front_page() {
    let lib = std::fs::read_to_string(repo("src/lib.rs")).unwrap();
    let front = rust_block(&lib, "//!");
    let readme = rust_block(&readme(), "");
    assert_eq!(
        readme, front,
        "README's Rust example differs from src/lib.rs's doctest"
    );
    assert!(front.iter().any(|l| l.contains("estimator.step(")));
}

#[test]
fn readme_shows_every_example_with_its_command() {
    let text = readme();
    let mut names: Vec<String> = std::fs::read_dir(repo("examples"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".rs"))
        .collect();
    names.sort();
    assert!(!names.is_empty());
    for n in names {
        let stem = n.trim_end_matches(".rs");
        assert!(
            text.contains(&format!("examples/{n}")),
            "README does not show examples/{n}"
        );
        assert!(
            text.contains(&format!("cargo run --release --example {stem}")),
            "README does not give the command of examples/{n}"
        );
    }
}

/// README's `timeseries.csv` table against the headers `simulate` writes: every column
/// documented, every documented name written by one of the runs, the "always" ones by each
/// (the per-joint columns interleave, so the check is by name, not by order).
#[test]
fn timeseries_columns_in_readme_are_what_simulate_writes() {
    let doc = readme_table(&readme(), "`timeseries.csv` of `simulate`");
    let dir = temp_dir("timeseries");
    let paper = dir.join("paper");
    run(&[
        "simulate",
        "paper",
        "--set",
        "sim.duration=0.05",
        "--out",
        paper.to_str().unwrap(),
    ]);
    let collision = dir.join("collision");
    run(&[
        "simulate",
        "examples/panda_collision.toml",
        "--set",
        "sim.duration=0.02",
        "--out",
        collision.to_str().unwrap(),
    ]);
    let mut used = BTreeSet::new();
    for run_dir in [
        paper.join("paper-mass"),
        paper.join("paper-force"),
        paper.join("paper-hybrid"),
        collision,
    ] {
        let text = std::fs::read_to_string(run_dir.join("timeseries.csv")).unwrap();
        let header = csv_header(&text);
        let mut here = BTreeSet::new();
        for col in &header {
            let name = doc
                .iter()
                .flat_map(|e| e.names.iter())
                .find(|n| matches(n, col).is_some())
                .unwrap_or_else(|| panic!("{}: column {col:?} not documented", run_dir.display()));
            here.insert(name.clone());
        }
        for e in &doc {
            if e.when.as_deref().is_some_and(|w| w.starts_with("always")) {
                for n in &e.names {
                    assert!(here.contains(n), "{}: {n} missing", run_dir.display());
                }
            }
        }
        used.extend(here);
    }
    let documented: BTreeSet<String> = flat_names(&doc).into_iter().collect();
    let never: Vec<_> = documented.difference(&used).collect();
    assert!(never.is_empty(), "documented but never written: {never:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
