//! Synthetic joint logs for the `estimate` / `identify` tests: the engine's own forward dynamics
//! integrated by RK4 at 0.1 ms substeps, the torque held over each 1 ms sample (as the joint-log
//! format says), a known force at a frame added through the Jacobian (`τ_ext = J_vᵀ·f`, world
//! axes, acting on the robot), and a PD + gravity controller tracking a reference.
//!
//! The true external torque, force and the conditioning (σ_min of `J_v`) at each sample are kept
//! beside the log so that the tests can score the estimates.
#![allow(dead_code)]

use nalgebra::{DMatrix, DVector};
use sensorless::dynamics::Workspace;
use sensorless::dynamics::{forward_dynamics, frame_jacobian, gravity_torques, mass_matrix};
use sensorless::io::joint_log::{write_header, write_row, Sample};
use sensorless::model::{BuildOptions, Model};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Absolute path of a file in the repository.
pub fn repo(rel: &str) -> String {
    format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"))
}

/// A fresh temporary directory for one test (removed first if it exists).
pub fn temp_dir(name: &str) -> PathBuf {
    let mut p = std::env::temp_dir();
    p.push(format!("sensorless-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).expect("create temp dir");
    p
}

/// Loads a URDF with the default options (friction on, default gravity).
pub fn load(path: &str) -> Model {
    Model::from_urdf_file(path, &BuildOptions::default()).expect("URDF loads")
}

/// A reference trajectory: `q_d(t)`, `q̇_d(t)`, `q̈_d(t)`.
pub type Reference = Box<dyn Fn(f64, &mut [f64], &mut [f64], &mut [f64]) + Send + Sync>;

/// The paper's reference on the planar arm: `q_d = [sin t, cos t]`.
pub fn paper_reference() -> Reference {
    Box::new(|t, q, qd, qdd| {
        q[0] = t.sin();
        q[1] = t.cos();
        qd[0] = t.cos();
        qd[1] = -t.sin();
        qdd[0] = -t.sin();
        qdd[1] = -t.cos();
    })
}

/// A sum of sines per joint about `q0`: joint `j` gets `Σ_i a·sin(w_i·t + φ_ij)` with the
/// frequencies `w` (rad/s) and amplitudes `amp[j]` split evenly over them.
pub fn sines_reference(q0: Vec<f64>, amp: Vec<f64>, w: Vec<f64>) -> Reference {
    Box::new(move |t, q, qd, qdd| {
        for j in 0..q0.len() {
            let a = amp[j] / w.len() as f64;
            q[j] = q0[j];
            qd[j] = 0.0;
            qdd[j] = 0.0;
            for (i, wi) in w.iter().enumerate() {
                let ph = 0.7 * (i + 1) as f64 * (j + 1) as f64;
                // start at rest offset: the sine's value at 0 is folded into q0 below
                q[j] += a * ((wi * t + ph).sin() - ph.sin());
                qd[j] += a * wi * (wi * t + ph).cos();
                qdd[j] -= a * wi * wi * (wi * t + ph).sin();
            }
        }
    })
}

/// `inner` started from rest: `q_d = q₀ + e(t)·(q_inner(t) − q₀)` with the smootherstep
/// envelope `e` rising from 0 to 1 over `t_ramp` seconds (`q₀ = q_inner(0)`), so that the log
/// begins with the robot at rest.
pub fn ramp_in(inner: Reference, t_ramp: f64) -> Reference {
    Box::new(move |t, q, qd, qdd| {
        let n = q.len();
        let (mut q0, mut z1, mut z2) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        inner(0.0, &mut q0, &mut z1, &mut z2);
        inner(t, q, qd, qdd);
        let x = (t / t_ramp).clamp(0.0, 1.0);
        let (e, e1, e2) = if x >= 1.0 {
            (1.0, 0.0, 0.0)
        } else {
            (
                x * x * x * (10.0 - 15.0 * x + 6.0 * x * x),
                30.0 * x * x * (1.0 - x) * (1.0 - x) / t_ramp,
                60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / (t_ramp * t_ramp),
            )
        };
        for j in 0..n {
            let u = q[j] - q0[j];
            let (u1, u2) = (qd[j], qdd[j]);
            q[j] = q0[j] + e * u;
            qd[j] = e1 * u + e * u1;
            qdd[j] = e2 * u + 2.0 * e1 * u1 + e * u2;
        }
    })
}

/// A force at the frame (world axes, acting on the robot) as a function of time.
pub type ForceFn = Box<dyn Fn(f64) -> [f64; 3] + Send + Sync>;

/// No force.
pub fn no_force() -> ForceFn {
    Box::new(|_| [0.0; 3])
}

/// The paper's `f_e = [sin t, 0, sin t]` N from `t_on` on (zero before).
pub fn paper_force(t_on: f64) -> ForceFn {
    Box::new(move |t| {
        if t >= t_on {
            [t.sin(), 0.0, t.sin()]
        } else {
            [0.0; 3]
        }
    })
}

/// What to simulate.
pub struct SimSpec {
    /// The true plant.
    pub plant: Model,
    /// Frame (link name) where the force acts.
    pub frame: String,
    /// Duration (s); samples at `0, dt, 2dt, ...` up to it.
    pub duration: f64,
    /// Sample period (s).
    pub dt: f64,
    /// RK4 substeps per sample.
    pub substeps: usize,
    /// The controller's reference.
    pub reference: Reference,
    /// The force at the frame.
    pub force: ForceFn,
    /// Where on the frame's link the force acts (frame axes, m; zero: the frame origin).
    pub point: [f64; 3],
    /// Whether `force` is in the frame's axes (it turns with the link, like a probe pressing on
    /// the moving surface: its angle to the surface stays as given) rather than the world's.
    pub force_in_frame: bool,
    /// Closed-loop bandwidth of the PD (rad/s): Kp = ω²·M_ii, Kd = 2ω·M_ii at the start pose.
    pub omega: f64,
    /// Sample times (increasing, from 0), overriding `0, dt, 2dt, …` up to `duration`: a
    /// controller whose ticks jitter. Each interval is integrated with `substeps` RK4 steps.
    pub sample_times: Option<Vec<f64>>,
}

impl SimSpec {
    /// Defaults: 1 ms samples, 10 substeps (0.1 ms), no force, ω = 10 rad/s.
    pub fn new(plant: Model, frame: &str, duration: f64, reference: Reference) -> Self {
        Self {
            plant,
            frame: frame.to_string(),
            duration,
            dt: 1e-3,
            substeps: 10,
            reference,
            force: no_force(),
            point: [0.0; 3],
            force_in_frame: false,
            omega: 10.0,
            sample_times: None,
        }
    }

    /// Sample times `k·dt + u_k`, `u_k` uniform in `±jitter` (seeded), the first at 0.
    pub fn jittered_times(&self, jitter: f64, seed: u64) -> Vec<f64> {
        let mut rng = SplitMix(seed);
        let steps = (self.duration / self.dt).round() as usize;
        (0..=steps)
            .map(|k| {
                let u = if k == 0 {
                    0.0
                } else {
                    jitter * (2.0 * rng.uniform() - 1.0)
                };
                k as f64 * self.dt + u
            })
            .collect()
    }
}

/// A small deterministic random source (SplitMix64) for noise and jitter in the tests.
pub struct SplitMix(pub u64);

impl SplitMix {
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// A simulated log and its truth, one entry per sample.
#[derive(Clone, Debug)]
pub struct SimLog {
    /// Coordinate names.
    pub joints: Vec<String>,
    /// The samples (t, q, q̇, τ held from t on).
    pub samples: Vec<Sample>,
    /// True external torque at each sample.
    pub tau_ext: Vec<Vec<f64>>,
    /// True force at each sample.
    pub force: Vec<[f64; 3]>,
    /// Where it acts at each sample (world, m).
    pub point: Vec<[f64; 3]>,
    /// Smallest singular value of the frame's translational Jacobian at each sample (m).
    pub sigma: Vec<f64>,
}

/// `J_p(q)ᵀ f` of the point `point` (frame axes) of the frame's link: `J_vᵀ f + J_ωᵀ (r × f)`,
/// `r` the point's offset from the frame origin in world axes; `f` in the frame's axes when
/// `in_frame`, else the world's. Returns the point and the force (world).
#[allow(clippy::too_many_arguments)]
fn jv_t_f(
    model: &Model,
    ws: &mut Workspace,
    jac: &mut DMatrix<f64>,
    q: &[f64],
    frame: usize,
    point: &[f64; 3],
    f: &[f64; 3],
    in_frame: bool,
    out: &mut [f64],
) -> ([f64; 3], [f64; 3]) {
    let pose = frame_jacobian(model, ws, q, frame, jac);
    let r = pose.rot * nalgebra::Vector3::from(*point);
    let fv = nalgebra::Vector3::from(*f);
    let fw = if in_frame { pose.rot * fv } else { fv };
    let f = [fw.x, fw.y, fw.z];
    let m = r.cross(&fw);
    for k in 0..model.dof() {
        out[k] = (0..3)
            .map(|i| jac[(i, k)] * f[i] + jac[(i + 3, k)] * m[i])
            .sum();
    }
    let p = pose.trans + r;
    ([p.x, p.y, p.z], f)
}

fn sigma_min_v(jac: &DMatrix<f64>) -> f64 {
    let jv = jac.rows(0, 3).into_owned();
    let sv = jv.svd(false, false).singular_values;
    let k = 3.min(jac.ncols());
    let mut s: Vec<f64> = sv.iter().cloned().collect();
    s.sort_by(|a, b| b.total_cmp(a));
    s[k - 1]
}

/// Runs the simulation.
pub fn simulate(spec: &SimSpec) -> SimLog {
    let model = &spec.plant;
    let n = model.dof();
    let frame = model.frame_id(&spec.frame).expect("frame exists");
    let mut ws = Workspace::new(model);
    let mut jac = DMatrix::zeros(6, n);
    let (mut qr, mut qdr, mut qddr) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    (spec.reference)(0.0, &mut qr, &mut qdr, &mut qddr);
    let mut q = qr.clone();
    let mut qd = qdr.clone();
    let mut m0 = DMatrix::zeros(n, n);
    mass_matrix(model, &mut ws, &q, &mut m0);
    let w = spec.omega;
    let kp: Vec<f64> = (0..n).map(|i| w * w * m0[(i, i)]).collect();
    let kd: Vec<f64> = (0..n).map(|i| 2.0 * w * m0[(i, i)]).collect();
    let mdiag: Vec<f64> = (0..n).map(|i| m0[(i, i)]).collect();
    let times: Vec<f64> = match &spec.sample_times {
        Some(t) => t.clone(),
        None => {
            let steps = (spec.duration / spec.dt).round() as usize;
            (0..=steps).map(|k| k as f64 * spec.dt).collect()
        }
    };
    let steps = times.len() - 1;
    let mut log = SimLog {
        joints: model.coord_names(),
        samples: Vec::with_capacity(steps + 1),
        tau_ext: Vec::with_capacity(steps + 1),
        force: Vec::with_capacity(steps + 1),
        point: Vec::with_capacity(steps + 1),
        sigma: Vec::with_capacity(steps + 1),
    };
    let mut g = vec![0.0; n];
    let mut tau = vec![0.0; n];
    let mut text = vec![0.0; n];
    let mut tot = vec![0.0; n];
    // RK4 stage buffers
    let mut k1q = vec![0.0; n];
    let mut k1v = vec![0.0; n];
    let mut k2q = vec![0.0; n];
    let mut k2v = vec![0.0; n];
    let mut k3q = vec![0.0; n];
    let mut k3v = vec![0.0; n];
    let mut k4q = vec![0.0; n];
    let mut k4v = vec![0.0; n];
    let mut qs = vec![0.0; n];
    let mut vs = vec![0.0; n];
    for k in 0..=steps {
        let t = times[k];
        // controller on the sampled state: PD + gravity + inertial feedforward on the diagonal
        (spec.reference)(t, &mut qr, &mut qdr, &mut qddr);
        gravity_torques(model, &mut ws, &q, &mut g);
        for i in 0..n {
            tau[i] = g[i] + mdiag[i] * qddr[i] + kp[i] * (qr[i] - q[i]) + kd[i] * (qdr[i] - qd[i]);
        }
        // truth at the sample
        let (p, f) = jv_t_f(
            model,
            &mut ws,
            &mut jac,
            &q,
            frame,
            &spec.point,
            &(spec.force)(t),
            spec.force_in_frame,
            &mut text,
        );
        log.point.push(p);
        log.sigma.push(sigma_min_v(&jac));
        log.tau_ext.push(text.clone());
        log.force.push(f);
        let mut s = Sample::new(n);
        s.t = t;
        s.q.copy_from_slice(&q);
        s.dq.copy_from_slice(&qd);
        s.has_dq = true;
        s.tau.copy_from_slice(&tau);
        log.samples.push(s);
        if k == steps {
            break;
        }
        // integrate to the next sample, τ held
        let h = (times[k + 1] - t) / spec.substeps as f64;
        for sub in 0..spec.substeps {
            let t0 = t + sub as f64 * h;
            let mut deriv = |tt: f64, q: &[f64], v: &[f64], dq: &mut [f64], dv: &mut [f64]| {
                let f = (spec.force)(tt);
                jv_t_f(
                    model,
                    &mut ws,
                    &mut jac,
                    q,
                    frame,
                    &spec.point,
                    &f,
                    spec.force_in_frame,
                    &mut text,
                );
                for i in 0..n {
                    tot[i] = tau[i] + text[i];
                }
                forward_dynamics(model, &mut ws, q, v, &tot, None, dv);
                dq.copy_from_slice(v);
            };
            deriv(t0, &q, &qd, &mut k1q, &mut k1v);
            for i in 0..n {
                qs[i] = q[i] + 0.5 * h * k1q[i];
                vs[i] = qd[i] + 0.5 * h * k1v[i];
            }
            deriv(t0 + 0.5 * h, &qs, &vs, &mut k2q, &mut k2v);
            for i in 0..n {
                qs[i] = q[i] + 0.5 * h * k2q[i];
                vs[i] = qd[i] + 0.5 * h * k2v[i];
            }
            deriv(t0 + 0.5 * h, &qs, &vs, &mut k3q, &mut k3v);
            for i in 0..n {
                qs[i] = q[i] + h * k3q[i];
                vs[i] = qd[i] + h * k3v[i];
            }
            deriv(t0 + h, &qs, &vs, &mut k4q, &mut k4v);
            for i in 0..n {
                q[i] += h / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
                qd[i] += h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
            }
        }
    }
    log
}

impl SimLog {
    /// Writes the joint log (with `dq` columns when `with_dq`).
    pub fn write(&self, path: &Path, with_dq: bool) {
        let f = std::fs::File::create(path).expect("create log");
        let mut w = std::io::BufWriter::new(f);
        write_header(&mut w, &self.joints, with_dq).expect("write header");
        for s in &self.samples {
            let mut s2;
            let s = if with_dq {
                s
            } else {
                s2 = s.clone();
                s2.has_dq = false;
                &s2
            };
            write_row(&mut w, s).expect("write row");
        }
        w.flush().expect("flush");
    }

    /// The log without the rows `drop(k)` selects (a logger that lost them): the τ of the row
    /// before a gap is then read as held over the whole gap, as a real log would be.
    pub fn without_rows(&self, drop: impl Fn(usize) -> bool) -> SimLog {
        let keep = |k: &usize| !drop(*k);
        let pick = |n: usize| (0..n).filter(keep);
        SimLog {
            joints: self.joints.clone(),
            samples: pick(self.samples.len())
                .map(|k| self.samples[k].clone())
                .collect(),
            tau_ext: pick(self.samples.len())
                .map(|k| self.tau_ext[k].clone())
                .collect(),
            force: pick(self.samples.len()).map(|k| self.force[k]).collect(),
            point: pick(self.samples.len()).map(|k| self.point[k]).collect(),
            sigma: pick(self.samples.len()).map(|k| self.sigma[k]).collect(),
        }
    }

    /// White noise of `sigma` (rad/s or m/s) added to every measured velocity (seeded); the
    /// truth and the controller (which ran on the true state) are unchanged.
    pub fn add_velocity_noise(&mut self, sigma: f64, seed: u64) {
        let mut rng = SplitMix(seed);
        for smp in &mut self.samples {
            for v in smp.dq.iter_mut() {
                *v += sigma * rng.normal();
            }
        }
    }

    /// Index of the first sample at or after `t`.
    pub fn index_at(&self, t: f64) -> usize {
        self.samples
            .iter()
            .position(|s| s.t >= t - 1e-9)
            .unwrap_or(self.samples.len())
    }
}

/// A CSV read back: header names and numeric rows.
#[derive(Clone, Debug)]
pub struct Table {
    /// Column names.
    pub header: Vec<String>,
    /// Rows of numbers.
    pub rows: Vec<Vec<f64>>,
}

impl Table {
    /// Parses CSV text of numbers under a header.
    pub fn parse(text: &str) -> Table {
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .expect("a header")
            .split(',')
            .map(|s| s.to_string())
            .collect();
        let rows = lines
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                l.split(',')
                    .map(|v| v.parse::<f64>().unwrap_or_else(|_| panic!("number: {v}")))
                    .collect::<Vec<f64>>()
            })
            .collect();
        Table { header, rows }
    }

    /// Index of a column.
    pub fn col(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.header))
    }

    /// A column's values.
    pub fn column(&self, name: &str) -> Vec<f64> {
        let c = self.col(name);
        self.rows.iter().map(|r| r[c]).collect()
    }
}

/// Scores of an estimate against the truth.
#[derive(Clone, Copy, Debug)]
pub struct Scores {
    /// sqrt(Σ‖τ̂_ext − τ_ext‖² / Σ‖τ_ext‖²) over the rows scored.
    pub tau_rel: f64,
    /// sqrt(Σ‖f̂ − f‖² / Σ‖f‖²) over the rows scored with σ_min ≥ 0.1 m.
    pub force_rel: f64,
    /// Fraction of the scored rows left out of the force score (σ_min < 0.1 m).
    pub excluded: f64,
}

/// Scores `out` (the CSV of `estimate`) against `log` over `t ∈ [t0, t1]`.
pub fn score(out: &Table, log: &SimLog, t0: f64, t1: f64) -> Scores {
    assert_eq!(
        out.rows.len(),
        log.samples.len(),
        "one output row per input row"
    );
    let tcol = out.col("t");
    let fc = [out.col("fx"), out.col("fy"), out.col("fz")];
    let tc: Vec<usize> = log
        .joints
        .iter()
        .map(|j| out.col(&format!("tau_ext.{j}")))
        .collect();
    let (mut et, mut nt, mut ef, mut nf) = (0.0, 0.0, 0.0, 0.0);
    let (mut kept, mut total) = (0usize, 0usize);
    for (k, row) in out.rows.iter().enumerate() {
        let t = row[tcol];
        assert!(
            (t - log.samples[k].t).abs() < 1e-12,
            "row {k}: t {t} vs {}",
            log.samples[k].t
        );
        if t < t0 || t > t1 {
            continue;
        }
        total += 1;
        for (j, &c) in tc.iter().enumerate() {
            let d = row[c] - log.tau_ext[k][j];
            et += d * d;
            nt += log.tau_ext[k][j] * log.tau_ext[k][j];
        }
        if log.sigma[k] >= 0.1 {
            kept += 1;
            for r in 0..3 {
                let d = row[fc[r]] - log.force[k][r];
                ef += d * d;
                nf += log.force[k][r] * log.force[k][r];
            }
        }
    }
    Scores {
        tau_rel: (et / nt.max(1e-300)).sqrt(),
        force_rel: (ef / nf.max(1e-300)).sqrt(),
        excluded: 1.0 - kept as f64 / total.max(1) as f64,
    }
}

/// The URDF text with each listed link's whole `<inertial>` scaled (mass and inertia × factor).
pub fn scale_links(text: &str, factors: &[(&str, f64)]) -> String {
    let doc = roxmltree::Document::parse(text).expect("URDF XML");
    let mut edits: Vec<(std::ops::Range<usize>, String)> = Vec::new();
    for link in doc
        .root_element()
        .children()
        .filter(|n| n.has_tag_name("link"))
    {
        let Some(&(_, f)) = factors
            .iter()
            .find(|(name, _)| link.attribute("name") == Some(*name))
        else {
            continue;
        };
        for el in link.descendants().filter(|n| n.is_element()) {
            let attrs: &[&str] = match el.tag_name().name() {
                "mass" => &["value"],
                "inertia" => &["ixx", "ixy", "ixz", "iyy", "iyz", "izz"],
                _ => continue,
            };
            for a in el.attributes().filter(|a| attrs.contains(&a.name())) {
                let v: f64 = a.value().trim().parse().expect("number");
                edits.push((a.range_value(), format!("{}", v * f)));
            }
        }
    }
    edits.sort_by_key(|e| std::cmp::Reverse(e.0.start));
    let mut out = text.to_string();
    for (r, s) in edits {
        out.replace_range(r, &s);
    }
    out
}

/// The model with viscous `fv` and Coulomb `fc` friction on every joint.
pub fn with_friction(model: &Model, fv: f64, fc: f64) -> Model {
    let mut pi: DVector<f64> = model.params();
    let layout = model.layout();
    for k in 0..model.dof() {
        let fr = layout.joint_friction(k);
        pi[fr.start] = fv;
        pi[fr.start + 1] = fc;
    }
    model.with_params(&pi)
}
