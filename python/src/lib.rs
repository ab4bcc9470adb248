//! Python bindings of `sensorless` (`import sensorless`): the model and its dynamics, the online
//! estimator and identification, numpy arrays in and out, in the spirit of Pinocchio's API.
//!
//! Everything computes in the Rust library; this crate only converts. Errors raise `ValueError`
//! with the library's (the CLI's) message. `Estimator.run` runs a whole log without the GIL, so
//! threads (e.g. a Dask worker's) run logs in parallel.

use engine::dynamics::{
    coriolis_torques, forward_dynamics, frame_jacobian, frame_pose, friction_torques,
    gravity_torques, inverse_dynamics, mass_matrix, torque_regressor, Workspace,
};
use engine::io::joint_log::Sample;
use engine::model::{BuildOptions, Model};
use engine::observer::identify::{identify as fit_params, IdentifyOptions};
use engine::observer::{Estimates, Estimator, EstimatorConfig};
use nalgebra::{DMatrix, DVector, Vector3};
use numpy::ndarray::{Array1, Array2, ArrayView2};
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLike1, PyArrayLike2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

type Vector<'py> = PyArrayLike1<'py, f64, AllowTypeChange>;
type Matrix<'py> = PyArrayLike2<'py, f64, AllowTypeChange>;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A vector argument with one entry per coordinate, as a `Vec` (the message as the CLI's).
fn joint_vector(model: &Model, what: &str, v: &Vector<'_>) -> PyResult<Vec<f64>> {
    let a = v.as_array();
    let n = model.dof();
    if a.len() != n {
        return Err(value_error(format!(
            "{what}: expected {n} values (joints {}), got {}",
            model.coord_names().join(", "),
            a.len()
        )));
    }
    if let Some(k) = a.iter().position(|x| !x.is_finite()) {
        return Err(value_error(format!(
            "{what}: entry {k} ({}) = {} is not a finite number",
            model.coords()[k].name,
            a[k]
        )));
    }
    Ok(a.to_vec())
}

fn matrix_to_numpy<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

fn vec_to_numpy<'py>(py: Python<'py>, v: Vec<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_vec(py, v)
}

/// A robot model built from a URDF, with the workspace its algorithms reuse.
///
/// Coordinates are the independent moving joints, depth-first from the root; every vector and
/// matrix follows that order (`joint_names`). Parameters are 10 inertial ones per moving body
/// (`m, mx, my, mz, ixx, ixy, iyy, ixz, iyz, izz` about the link frame, Pinocchio's order), then
/// friction (`fv`, `fc` per joint) and armature (`param_names`).
#[pyclass(module = "sensorless", name = "Model")]
pub struct PyModel {
    model: Model,
    ws: Workspace,
}

impl PyModel {
    fn wrap(model: Model) -> Self {
        let ws = Workspace::new(&model);
        Self { model, ws }
    }

    fn frame(&self, frame: &str) -> PyResult<usize> {
        self.model.frame_id(frame).map_err(value_error)
    }
}

#[pymethods]
impl PyModel {
    /// Reads a URDF file.
    ///
    /// `lock`: `{joint: value}` turns moving joints into fixed ones at that position (a
    /// gripper's fingers); `gravity`: the gravity vector in the root frame (default
    /// `[0, 0, -9.81]`); `strict`: non-physical inertias are errors instead of warnings;
    /// `friction=False` removes joint friction (its terms and regressor columns), as Pinocchio
    /// computes the dynamics.
    #[staticmethod]
    #[pyo3(signature = (path, lock=None, gravity=None, strict=false, friction=true))]
    fn from_urdf(
        path: &str,
        lock: Option<&Bound<'_, PyDict>>,
        gravity: Option<Vector<'_>>,
        strict: bool,
        friction: bool,
    ) -> PyResult<Self> {
        let mut opts = BuildOptions {
            friction,
            strict,
            ..Default::default()
        };
        if let Some(lock) = lock {
            for (k, v) in lock.iter() {
                let name: String = k.extract()?;
                let value: f64 = v.extract()?;
                if !value.is_finite() {
                    return Err(value_error(format!(
                        "--lock {name}={value}: '{value}' is not a finite number"
                    )));
                }
                opts.locks.push((name, value));
            }
        }
        if let Some(g) = gravity {
            let g = g.as_array();
            if g.len() != 3 || g.iter().any(|v| !v.is_finite()) {
                return Err(value_error(format!(
                    "--gravity {:?}: expected 3 numbers X,Y,Z",
                    g.to_vec()
                )));
            }
            opts.gravity = Vector3::new(g[0], g[1], g[2]);
        }
        let model = Model::from_urdf_file(path, &opts).map_err(value_error)?;
        Ok(Self::wrap(model))
    }

    /// The `<robot name>` of the URDF.
    #[getter]
    fn name(&self) -> String {
        self.model.name().to_string()
    }

    /// Number of coordinates (independent moving joints).
    #[getter]
    fn nq(&self) -> usize {
        self.model.dof()
    }

    /// Number of velocity coordinates (the same as `nq`: every joint has one).
    #[getter]
    fn nv(&self) -> usize {
        self.model.dof()
    }

    /// The coordinates' joint names, the order of every vector.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.model.coord_names()
    }

    /// Every frame (URDF link) name.
    #[getter]
    fn frame_names(&self) -> Vec<String> {
        self.model.frames().iter().map(|f| f.name.clone()).collect()
    }

    /// The frame used when none is named: the deepest link.
    #[getter]
    fn default_frame(&self) -> String {
        self.model.frames()[self.model.default_frame()].name.clone()
    }

    /// Names of the parameters, the columns of `regressor`.
    #[getter]
    fn param_names(&self) -> Vec<String> {
        self.model.param_names()
    }

    /// Gravity in the root frame (m/s²).
    #[getter]
    fn gravity_vector<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec_to_numpy(py, self.model.gravity().iter().copied().collect())
    }

    /// Warnings found while reading the URDF (non-physical inertias, missing limits).
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.model.warnings().to_vec()
    }

    /// The model's parameter vector π (`regressor(q, dq, ddq) @ params() == rnea(q, dq, ddq)`).
    fn params<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec_to_numpy(py, self.model.params().as_slice().to_vec())
    }

    /// A copy of the model with the parameter vector `p` (as `params()`).
    fn with_params(&self, p: Vector<'_>) -> PyResult<Self> {
        let a = p.as_array();
        let np = self.model.nparams();
        if a.len() != np {
            return Err(value_error(format!(
                "with_params: expected {np} parameters (param_names), got {}",
                a.len()
            )));
        }
        if let Some(k) = a.iter().position(|x| !x.is_finite()) {
            return Err(value_error(format!(
                "with_params: parameter {} = {} is not a finite number",
                self.model.param_names()[k],
                a[k]
            )));
        }
        Ok(Self::wrap(self.model.with_params(&DVector::from_iterator(
            np,
            a.iter().copied(),
        ))))
    }

    /// Inverse dynamics τ = M(q)q̈ + c(q,q̇) + g(q) + τ_f(q̇) (RNEA).
    fn rnea<'py>(
        &mut self,
        py: Python<'py>,
        q: Vector<'_>,
        dq: Vector<'_>,
        ddq: Vector<'_>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = joint_vector(&self.model, "q", &q)?;
        let dq = joint_vector(&self.model, "dq", &dq)?;
        let ddq = joint_vector(&self.model, "ddq", &ddq)?;
        let mut tau = vec![0.0; self.model.dof()];
        inverse_dynamics(&self.model, &mut self.ws, &q, &dq, &ddq, None, &mut tau);
        Ok(vec_to_numpy(py, tau))
    }

    /// The joint-space mass matrix M(q) (CRBA), n × n.
    fn crba<'py>(&mut self, py: Python<'py>, q: Vector<'_>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = joint_vector(&self.model, "q", &q)?;
        let n = self.model.dof();
        let mut m = DMatrix::zeros(n, n);
        mass_matrix(&self.model, &mut self.ws, &q, &mut m);
        Ok(matrix_to_numpy(py, &m))
    }

    /// Forward dynamics q̈ = M⁻¹(τ − c − g − τ_f) (ABA).
    fn aba<'py>(
        &mut self,
        py: Python<'py>,
        q: Vector<'_>,
        dq: Vector<'_>,
        tau: Vector<'_>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = joint_vector(&self.model, "q", &q)?;
        let dq = joint_vector(&self.model, "dq", &dq)?;
        let tau = joint_vector(&self.model, "tau", &tau)?;
        let mut ddq = vec![0.0; self.model.dof()];
        forward_dynamics(&self.model, &mut self.ws, &q, &dq, &tau, None, &mut ddq);
        Ok(vec_to_numpy(py, ddq))
    }

    /// Gravity torques g(q).
    fn gravity<'py>(
        &mut self,
        py: Python<'py>,
        q: Vector<'_>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = joint_vector(&self.model, "q", &q)?;
        let mut g = vec![0.0; self.model.dof()];
        gravity_torques(&self.model, &mut self.ws, &q, &mut g);
        Ok(vec_to_numpy(py, g))
    }

    /// Coriolis and centrifugal torques c(q, q̇) (no gravity, no friction).
    fn coriolis<'py>(
        &mut self,
        py: Python<'py>,
        q: Vector<'_>,
        dq: Vector<'_>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = joint_vector(&self.model, "q", &q)?;
        let dq = joint_vector(&self.model, "dq", &dq)?;
        let mut c = vec![0.0; self.model.dof()];
        coriolis_torques(&self.model, &mut self.ws, &q, &dq, &mut c);
        Ok(vec_to_numpy(py, c))
    }

    /// Joint friction torques τ_f(q̇) (viscous + smoothed Coulomb).
    fn friction<'py>(
        &self,
        py: Python<'py>,
        dq: Vector<'_>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let dq = joint_vector(&self.model, "dq", &dq)?;
        let mut f = vec![0.0; self.model.dof()];
        friction_torques(&self.model, &dq, &mut f);
        Ok(vec_to_numpy(py, f))
    }

    /// The joint-torque regressor Y(q, q̇, q̈), n × len(param_names): `Y @ params() == rnea`.
    fn regressor<'py>(
        &mut self,
        py: Python<'py>,
        q: Vector<'_>,
        dq: Vector<'_>,
        ddq: Vector<'_>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = joint_vector(&self.model, "q", &q)?;
        let dq = joint_vector(&self.model, "dq", &dq)?;
        let ddq = joint_vector(&self.model, "ddq", &ddq)?;
        let mut y = DMatrix::zeros(self.model.dof(), self.model.nparams());
        torque_regressor(&self.model, &mut self.ws, &q, &dq, &ddq, &mut y);
        Ok(matrix_to_numpy(py, &y))
    }

    /// The geometric Jacobian (6 × n) of a frame's origin, rows `vx vy vz wx wy wz`, world axes
    /// (Pinocchio's LOCAL_WORLD_ALIGNED).
    fn frame_jacobian<'py>(
        &mut self,
        py: Python<'py>,
        frame: &str,
        q: Vector<'_>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let f = self.frame(frame)?;
        let q = joint_vector(&self.model, "q", &q)?;
        let mut j = DMatrix::zeros(6, self.model.dof());
        frame_jacobian(&self.model, &mut self.ws, &q, f, &mut j);
        Ok(matrix_to_numpy(py, &j))
    }

    /// The pose of a frame in the world (root link) frame as a 4 × 4 homogeneous matrix.
    fn frame_pose<'py>(
        &mut self,
        py: Python<'py>,
        frame: &str,
        q: Vector<'_>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let f = self.frame(frame)?;
        let q = joint_vector(&self.model, "q", &q)?;
        let x = frame_pose(&self.model, &mut self.ws, &q, f);
        let mut h = DMatrix::identity(4, 4);
        h.view_mut((0, 0), (3, 3)).copy_from(&x.rot);
        h.view_mut((0, 3), (3, 1)).copy_from(&x.trans);
        Ok(matrix_to_numpy(py, &h))
    }

    fn __repr__(&self) -> String {
        format!(
            "Model(name={:?}, nq={}, joints={:?})",
            self.model.name(),
            self.model.dof(),
            self.model.coord_names()
        )
    }
}

/// A log given as arrays: `t` (N), `q` (N × n), `dq` (N × n or None), `tau` (N × n), copied.
struct LogArrays {
    t: Vec<f64>,
    q: Array2<f64>,
    dq: Option<Array2<f64>>,
    tau: Array2<f64>,
}

fn log_arrays(
    model: &Model,
    t: Vector<'_>,
    q: Matrix<'_>,
    dq: Option<Matrix<'_>>,
    tau: Matrix<'_>,
) -> PyResult<LogArrays> {
    let t = t.as_array().to_vec();
    let rows = t.len();
    let n = model.dof();
    let check = |what: &str, a: ArrayView2<'_, f64>| -> PyResult<Array2<f64>> {
        if a.nrows() != rows || a.ncols() != n {
            return Err(value_error(format!(
                "{what}: expected an array of shape ({rows}, {n}) (one row per t, one column per joint: {}), got {:?}",
                model.coord_names().join(", "),
                a.shape()
            )));
        }
        Ok(a.to_owned())
    };
    Ok(LogArrays {
        q: check("q", q.as_array())?,
        dq: dq.map(|d| check("dq", d.as_array())).transpose()?,
        tau: check("tau", tau.as_array())?,
        t,
    })
}

/// The settings of an [`Estimator`] from Python keywords: the named ones, then any other field of
/// the `[estimator]` table of `estimator.toml` (`gamma`, `forgetting`, `nominal_inertia`, ...).
fn estimator_config(py: Python<'_>, settings: &Bound<'_, PyDict>) -> PyResult<EstimatorConfig> {
    let json = py.import("json")?;
    let text: String = json.call_method1("dumps", (settings,))?.extract()?;
    serde_json::from_str(&text).map_err(|e| value_error(format!("Estimator settings: {e}")))
}

/// The output columns of `estimate` for this estimator, in the CSV's order.
fn column_names(est: &Estimator, wrench: bool) -> Vec<String> {
    let mut names: Vec<String> = ["t", "fx", "fy", "fz"].map(String::from).to_vec();
    if wrench {
        names.extend(["mx", "my", "mz"].map(String::from));
    }
    names.extend(
        est.model()
            .coords()
            .iter()
            .map(|c| format!("tau_ext.{}", c.name)),
    );
    names.extend(est.param_names().iter().map(|p| format!("param.{p}")));
    names.extend(["sigma_min", "contact", "learning", "cutoff_hz"].map(String::from));
    names
}

/// One output row in the CSV's column order.
fn row_values(e: &Estimates, wrench: bool, out: &mut Vec<f64>) {
    out.clear();
    out.push(e.t);
    out.extend_from_slice(&e.wrench[..if wrench { 6 } else { 3 }]);
    out.extend(e.tau_ext.iter().chain(e.theta.iter()));
    out.extend([
        e.sigma_min,
        f64::from(u8::from(e.contact)),
        f64::from(u8::from(e.learning)),
        e.cutoff_hz,
    ]);
}

/// The sensorless force estimator of one robot (what `sensorless estimate` runs), causal: each
/// output uses only the samples up to it.
///
/// Keywords as `estimate`'s flags: `frame` (a link; default the deepest), `observer`
/// (`"dob"` or `"momentum"`), `adapt` (maps `masses`, `inertial`, `friction`, `base` or names),
/// `method` (`"rls"` or `"gradient"`), `learn_until` (a time or `"auto"`), `cutoff_hz` (default:
/// chosen from the data), `filter_order` (1 or 2), `wrench`, `payload` (`[mass]` or
/// `[mass, cx, cy, cz]`), `initial` (`{name: value}`); any other field of `estimator.toml`'s
/// `[estimator]` table as a keyword (`gamma`, `forgetting`, `contact_ratio`, ...).
#[pyclass(module = "sensorless", name = "Estimator")]
pub struct PyEstimator {
    est: Estimator,
    wrench: bool,
    columns: Vec<String>,
    row: Vec<f64>,
    rows: u64,
}

fn estimate_error(rows: u64, t: f64, e: impl std::fmt::Display) -> PyErr {
    value_error(format!("data row {rows} (t = {t}): {e}"))
}

#[pymethods]
impl PyEstimator {
    #[new]
    #[pyo3(signature = (model, **settings))]
    fn new(
        py: Python<'_>,
        model: PyRef<'_, PyModel>,
        settings: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let settings = match settings {
            Some(s) => s.copy()?,
            None => PyDict::new(py),
        };
        // None means "the default", as an absent flag does.
        for (k, v) in settings.copy()?.iter() {
            if v.is_none() {
                settings.del_item(k)?;
            }
        }
        if let Some(a) = settings.get_item("adapt")? {
            if let Ok(s) = a.extract::<String>() {
                let maps: Vec<String> = s
                    .split(',')
                    .map(|m| m.trim().to_string())
                    .filter(|m| !m.is_empty())
                    .collect();
                settings.set_item("adapt", PyList::new(py, maps)?)?;
            }
        }
        if let Some(c) = settings.get_item("cutoff_hz")? {
            let c: f64 = c.extract()?;
            if !(c.is_finite() && c > 0.0) {
                return Err(value_error(format!(
                    "--cutoff-hz {c}: expected a positive frequency"
                )));
            }
        }
        if let Some(o) = settings.get_item("filter_order")? {
            let o: i64 = o.extract()?;
            if !(o == 1 || o == 2) {
                return Err(value_error(format!("--filter-order {o}: expected 1 or 2")));
            }
        }
        if let Some(p) = settings.get_item("payload")? {
            let v: Vec<f64> = match p.extract::<f64>() {
                Ok(m) => vec![m],
                Err(_) => p.extract()?,
            };
            if !(v.len() == 1 || v.len() == 4) || v[0] < 0.0 || v.iter().any(|x| !x.is_finite()) {
                return Err(value_error(format!(
                    "--payload {v:?}: expected MASS or MASS,CX,CY,CZ with MASS >= 0"
                )));
            }
            settings.set_item("payload", v)?;
        }
        let cfg = estimator_config(py, &settings)?;
        let est = Estimator::new(&model.model, &cfg).map_err(value_error)?;
        let columns = column_names(&est, cfg.wrench);
        Ok(Self {
            est,
            wrench: cfg.wrench,
            columns,
            row: Vec::new(),
            rows: 0,
        })
    }

    /// The output columns, as `estimate` writes them (`t`, `fx`, …, `tau_ext.<joint>`, …).
    #[getter]
    fn columns(&self) -> Vec<String> {
        self.columns.clone()
    }

    /// The adapted parameters' names.
    #[getter]
    fn param_names(&self) -> Vec<String> {
        self.est.param_names().to_vec()
    }

    /// The frame of the force estimate.
    #[getter]
    fn frame(&self) -> String {
        self.est.model().frames()[self.est.frame()].name.clone()
    }

    /// `(cutoff_hz, filter_order, velocity_noise)`: the observers' bandwidth (chosen from the
    /// data when `cutoff_hz` was not given).
    fn bandwidth(&self) -> (f64, u32, f64) {
        let (hz, order, sigma) = self.est.bandwidth();
        (hz, order.number(), sigma)
    }

    /// One tick: `(t, q, dq, tau)`, `tau` the torque commanded from `t` on; `dq=None`
    /// differentiates `q`. Returns the output row as a dict `{column: float}`.
    #[pyo3(signature = (t, q, dq, tau))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        q: Vector<'_>,
        dq: Option<Vector<'_>>,
        tau: Vector<'_>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let model = self.est.model();
        let q = joint_vector(model, "q", &q)?;
        let dq = dq.map(|d| joint_vector(model, "dq", &d)).transpose()?;
        let tau = joint_vector(model, "tau", &tau)?;
        self.rows += 1;
        let e = self
            .est
            .step(t, &q, dq.as_deref(), &tau)
            .map_err(|e| estimate_error(self.rows, t, e))?;
        row_values(e, self.wrench, &mut self.row);
        let d = PyDict::new(py);
        for (k, v) in self.columns.iter().zip(&self.row) {
            d.set_item(k, *v)?;
        }
        Ok(d)
    }

    /// The whole log at once (in Rust, without the GIL): `t` (N), `q`, `dq` (or None), `tau`
    /// (N × n). Returns `{column: array of N}` with `estimate`'s columns; continues from any
    /// earlier `step`/`run`.
    #[pyo3(signature = (t, q, dq, tau))]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        t: Vector<'_>,
        q: Matrix<'_>,
        dq: Option<Matrix<'_>>,
        tau: Matrix<'_>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let log = log_arrays(self.est.model(), t, q, dq, tau)?;
        let ncol = self.columns.len();
        let rows = log.t.len();
        let wrench = self.wrench;
        let est = &mut self.est;
        let start = self.rows;
        let result = py.detach(|| -> Result<Vec<f64>, (u64, f64, String)> {
            let mut out = vec![0.0; rows * ncol];
            let mut row = Vec::with_capacity(ncol);
            let n = est.model().dof();
            let (mut q, mut dq, mut tau) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            for k in 0..rows {
                let copy = |dst: &mut [f64], src: &Array2<f64>| {
                    for (d, s) in dst.iter_mut().zip(src.row(k)) {
                        *d = *s;
                    }
                };
                copy(&mut q, &log.q);
                copy(&mut tau, &log.tau);
                if let Some(d) = &log.dq {
                    copy(&mut dq, d);
                }
                let e = est
                    .step(log.t[k], &q, log.dq.as_ref().map(|_| dq.as_slice()), &tau)
                    .map_err(|e| (start + k as u64 + 1, log.t[k], e.to_string()))?;
                row_values(e, wrench, &mut row);
                for (c, v) in row.iter().enumerate() {
                    out[c * rows + k] = *v;
                }
            }
            Ok(out)
        });
        let out = match result {
            Ok(o) => o,
            Err((r, t, e)) => {
                self.rows = r;
                return Err(estimate_error(r, t, e));
            }
        };
        self.rows += rows as u64;
        let d = PyDict::new(py);
        for (c, name) in self.columns.iter().enumerate() {
            let col = Array1::from(out[c * rows..(c + 1) * rows].to_vec());
            d.set_item(name, col.into_pyarray(py))?;
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Estimator(frame={:?}, params={:?})",
            self.frame(),
            self.est.param_names()
        )
    }
}

/// Fits `params` (maps `masses`, `friction`, `base`, `inertial` or parameter names) of `model` by
/// regularised least squares over the window `[start, until]` of a contact-free log (what
/// `sensorless identify` does). Returns the dict `identify --json` prints (the file
/// `estimate --fit` reads), plus `values` and `params_full` (the whole parameter vector at the
/// fit, for `Model.with_params`) as arrays.
#[pyfunction]
#[pyo3(signature = (model, t, q, dq, tau, params, start=None, until=None, filter_hz=5.0, regularization=1e-6))]
fn identify<'py>(
    py: Python<'py>,
    model: PyRef<'_, PyModel>,
    t: Vector<'_>,
    q: Matrix<'_>,
    dq: Option<Matrix<'_>>,
    tau: Matrix<'_>,
    params: &Bound<'_, PyAny>,
    start: Option<f64>,
    until: Option<f64>,
    filter_hz: f64,
    regularization: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let model = &model.model;
    let names: Vec<String> = match params.extract::<String>() {
        Ok(s) => s.split(',').map(str::to_string).collect(),
        Err(_) => params.extract()?,
    };
    let names: Vec<String> = names
        .iter()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect();
    for (flag, v) in [("--from", start), ("--until", until)] {
        if let Some(t) = v {
            if !t.is_finite() {
                return Err(value_error(format!("{flag} {t}: expected a time in s")));
            }
        }
    }
    if let (Some(f), Some(u)) = (start, until) {
        if u <= f {
            return Err(value_error(format!(
                "--from {f} --until {u}: the window is empty (T1 must be after T0)"
            )));
        }
    }
    let log = log_arrays(model, t, q, dq, tau)?;
    let n = model.dof();
    let mut samples = Vec::with_capacity(log.t.len());
    for (k, &tk) in log.t.iter().enumerate() {
        let mut s = Sample::new(n);
        s.t = tk;
        s.q.iter_mut().zip(log.q.row(k)).for_each(|(d, v)| *d = *v);
        s.tau
            .iter_mut()
            .zip(log.tau.row(k))
            .for_each(|(d, v)| *d = *v);
        if let Some(dq) = &log.dq {
            s.dq.iter_mut().zip(dq.row(k)).for_each(|(d, v)| *d = *v);
            s.has_dq = true;
        }
        samples.push(s);
    }
    let opts = IdentifyOptions {
        params: names,
        from: start,
        until,
        filter_hz,
        regularization,
        ..Default::default()
    };
    let fit = py
        .detach(|| fit_params(model, &samples, &opts))
        .map_err(value_error)?;
    let text = serde_json::to_string(&fit.to_file(model)).map_err(value_error)?;
    let d = py.import("json")?.call_method1("loads", (text,))?;
    d.set_item("values", vec_to_numpy(py, fit.values.as_slice().to_vec()))?;
    d.set_item(
        "params_full",
        vec_to_numpy(py, fit.params_full.as_slice().to_vec()),
    )?;
    d.set_item("names", fit.names.clone())?;
    Ok(d)
}

/// Sensorless force estimation for robot arms (the Rust crate `sensorless`, from Python).
#[pymodule]
#[pyo3(name = "sensorless")]
fn sensorless_py(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyModel>()?;
    m.add_class::<PyEstimator>()?;
    m.add_function(wrap_pyfunction!(identify, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
