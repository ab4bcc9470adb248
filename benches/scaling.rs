//! How the cost of RNEA, ABA and the joint-torque regressor grows with the number of links:
//! O(n), O(n) and O(n²) (the regressor is n × 10n, and each body's 6×10 block is carried up its
//! whole support path).
//!
//! `cargo bench --features bench --bench scaling` times each on generated serial chains of 10, 30 and 100 revolute
//! links (URDF text through the real parser: axes cycling z, y, x and a general one, offsets and
//! rpy on every joint, a different inertia on every link), then prints the cost per link and the
//! growth exponent between sizes, from criterion's own medians when they are there.

use criterion::{BenchmarkId, Criterion};
use nalgebra::DMatrix;
use sensorless::dynamics::{forward_dynamics, inverse_dynamics, torque_regressor, Workspace};
use sensorless::model::{BuildOptions, Model};
use std::fmt::Write as _;
use std::hint::black_box;
use std::time::Duration;

const SIZES: [usize; 3] = [10, 30, 100];

/// A serial chain of `n` revolute links as URDF text.
fn chain_urdf(n: usize) -> String {
    let mut s = String::from("<robot name=\"chain\">\n<link name=\"l0\"/>\n");
    let axes = ["0 0 1", "0 1 0", "1 0 0", "0.48 -0.6 0.64"];
    for k in 1..=n {
        let m = 1.0 + 0.5 * ((k as f64) * 0.7).sin();
        let _ = writeln!(
            s,
            r#"<link name="l{k}"><inertial><origin xyz="0.05 0.01 0.02" rpy="0.1 0.2 0.3"/><mass value="{m}"/><inertia ixx="{}" ixy="0" ixz="0" iyy="{}" iyz="0" izz="{}"/></inertial></link>"#,
            0.01 * m,
            0.012 * m,
            0.008 * m
        );
        let _ = writeln!(
            s,
            r#"<joint name="j{k}" type="revolute"><parent link="l{}"/><child link="l{k}"/><origin xyz="0.1 0.02 0.05" rpy="0.3 -0.2 0.1"/><axis xyz="{}"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>"#,
            k - 1,
            axes[k % axes.len()]
        );
    }
    s.push_str("</robot>\n");
    s
}

struct Chain {
    model: Model,
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    tau: Vec<f64>,
}

fn chain(n: usize) -> Chain {
    let opts = BuildOptions {
        friction: false,
        ..Default::default()
    };
    let model = Model::from_urdf_str(&chain_urdf(n), &format!("chain{n}.urdf"), &opts)
        .expect("the generated chain loads");
    let q: Vec<f64> = (0..n).map(|i| (0.37 * (i + 1) as f64).sin()).collect();
    let qd: Vec<f64> = (0..n)
        .map(|i| 0.4 * (0.23 * (i + 1) as f64).cos())
        .collect();
    let qdd: Vec<f64> = (0..n)
        .map(|i| 0.3 * (0.41 * (i + 1) as f64).sin())
        .collect();
    let mut ws = Workspace::new(&model);
    let mut tau = vec![0.0; n];
    inverse_dynamics(&model, &mut ws, &q, &qd, &qdd, None, &mut tau);
    Chain {
        model,
        q,
        qd,
        qdd,
        tau,
    }
}

fn bench(c: &mut Criterion) {
    let chains: Vec<(usize, Chain)> = SIZES.iter().map(|&n| (n, chain(n))).collect();
    let mut g = c.benchmark_group("scaling");
    for (n, ch) in &chains {
        let m = &ch.model;
        let mut ws = Workspace::new(m);
        let mut out = vec![0.0; *n];
        g.bench_with_input(BenchmarkId::new("rnea", n), n, |b, _| {
            b.iter(|| {
                inverse_dynamics(
                    m,
                    &mut ws,
                    black_box(&ch.q),
                    black_box(&ch.qd),
                    black_box(&ch.qdd),
                    None,
                    &mut out,
                );
                black_box(out[0])
            })
        });
        g.bench_with_input(BenchmarkId::new("aba", n), n, |b, _| {
            b.iter(|| {
                forward_dynamics(
                    m,
                    &mut ws,
                    black_box(&ch.q),
                    black_box(&ch.qd),
                    black_box(&ch.tau),
                    None,
                    &mut out,
                );
                black_box(out[0])
            })
        });
        let mut y = DMatrix::zeros(*n, m.nparams());
        g.bench_with_input(BenchmarkId::new("regressor", n), n, |b, _| {
            b.iter(|| {
                torque_regressor(
                    m,
                    &mut ws,
                    black_box(&ch.q),
                    black_box(&ch.qd),
                    black_box(&ch.qdd),
                    &mut y,
                );
                black_box(y[(0, 0)])
            })
        });
    }
    g.finish();
}

/// Criterion's median estimate (ns) of `scaling/<path>/<n>`, if it wrote one.
fn median_ns(path: &str, n: usize) -> Option<f64> {
    let dir = std::env::var("CARGO_TARGET_DIR")
        .unwrap_or_else(|_| format!("{}/target", env!("CARGO_MANIFEST_DIR")));
    let file = format!("{dir}/criterion/scaling/{path}/{n}/new/estimates.json");
    let text = std::fs::read_to_string(file).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["median"]["point_estimate"].as_f64()
}

/// The summary: ns per call, per link, and the exponent `log(t2/t1) / log(n2/n1)`.
fn report() {
    println!("\nscaling summary (criterion medians; exponent between successive sizes):");
    println!(
        "{:<10} {:>6} {:>14} {:>12} {:>9}",
        "path", "links", "ns/call", "ns/link", "exponent"
    );
    for path in ["rnea", "aba", "regressor"] {
        let mut prev: Option<(usize, f64)> = None;
        for n in SIZES {
            let Some(t) = median_ns(path, n) else {
                continue;
            };
            let exp = prev.map_or(String::from("-"), |(n0, t0)| {
                format!("{:.2}", (t / t0).ln() / (n as f64 / n0 as f64).ln())
            });
            println!(
                "{path:<10} {n:>6} {t:>14.0} {:>12.1} {exp:>9}",
                t / n as f64
            );
            prev = Some((n, t));
        }
    }
}

fn main() {
    let mut c = Criterion::default()
        .sample_size(10)
        .measurement_time(Duration::from_secs(1))
        .warm_up_time(Duration::from_millis(300))
        .configure_from_args();
    bench(&mut c);
    c.final_summary();
    report();
}
