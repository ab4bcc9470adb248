//! Parameter maps `π = A·θ + b`: what an estimator adapts (θ) as a linear map onto the model's
//! full parameter vector π, so that `τ = Y·π = (Y·A)·θ + Y·b` and no parameterisation needs code
//! of its own (design.md, "Parameterisation").
//!
//! Maps (names as interfaces.md fixes them): [`ParamMap::inertial`] (all 10 per body),
//! [`ParamMap::masses`] (each body's 10-vector scaled with its mass: the paper's φ = [m1, m2]),
//! [`ParamMap::friction`], [`ParamMap::subset`] (any parameters by name), [`ParamMap::base`] (the
//! identifiable combinations, by QR with column pivoting), and [`ParamMap::combine`].

mod base;
mod payload;

pub use base::{base_parameter_counts, BaseParameters, BaseTooLarge, MAX_BASE_COLUMNS};
pub use payload::{payload_form, PayloadShape, PAYLOAD_PARAM_NAMES};

use super::{torque_regressor, Workspace};
use crate::error::UnknownName;
use crate::model::{FrictionTerm, Model, Slot};
use crate::spatial::SpatialInertia;
use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// A parameter selection or a payload that does not fit the model; `key` names the setting
/// (`adapt`, `payload`), the message is the one the estimator's settings error shows.
#[derive(Debug, Error)]
#[error("estimator setting `{key}`: {reason}")]
pub struct SelectionError {
    /// The setting at fault.
    pub key: &'static str,
    /// Why.
    pub reason: String,
}

fn selection_err(key: &'static str, reason: impl Into<String>) -> SelectionError {
    SelectionError {
        key,
        reason: reason.into(),
    }
}

/// Builds the parameter map a list of names describes (`masses`, `inertial`, `friction`, `base`,
/// `armature`, or individual parameter names), rejecting overlaps.
///
/// # Errors
/// [`SelectionError`] (`adapt`) naming the parameter or map at fault.
pub fn build_param_map(model: &Model, names: &[String]) -> Result<ParamMap, SelectionError> {
    let mut maps = Vec::new();
    let mut singles: Vec<&str> = Vec::new();
    // the masses map's own names (`<link>.mass`), as its output columns write them
    let mass_entries = ParamMap::mass_entries(model);
    let mut picked_masses = Vec::new();
    for n in names {
        match n.as_str() {
            "masses" => maps.push(ParamMap::masses(model)),
            "inertial" => maps.push(ParamMap::inertial(model)),
            "friction" => {
                if !model.friction {
                    return Err(selection_err(
                        "adapt",
                        "friction cannot be adapted with --no-friction",
                    ));
                }
                maps.push(ParamMap::friction(model))
            }
            "base" => maps.push(ParamMap::base(model, 0x5eed)),
            "armature" => maps.push(ParamMap::armature(model)),
            "" => {}
            other => match mass_entries.iter().find(|e| e.0 == other) {
                Some(e) => picked_masses.push(e.clone()),
                None => singles.push(other),
            },
        }
    }
    if !picked_masses.is_empty() {
        maps.push(ParamMap::from_selection(model, picked_masses));
    }
    if !singles.is_empty() {
        let all = model.param_names();
        if let Some(unknown) = singles.iter().find(|n| !all.iter().any(|a| a == *n)) {
            return Err(unknown_adapt_name(unknown, &all, &mass_entries));
        }
        maps.push(
            ParamMap::subset(model, &singles).map_err(|e| selection_err("adapt", e.to_string()))?,
        );
    }
    // reject overlaps (e.g. masses and inertial) with a message rather than a panic
    let mut used = vec![false; model.nparams()];
    for m in &maps {
        for col in &m.columns {
            for &(i, _) in col {
                if used[i] {
                    return Err(selection_err(
                        "adapt",
                        format!(
                            "parameter {} is adapted by two maps",
                            model.param_names()[i]
                        ),
                    ));
                }
                used[i] = true;
            }
        }
    }
    Ok(ParamMap::combine(model, &maps))
}

/// An `--adapt` name that is neither a map nor a parameter: the closest name, and what exists.
fn unknown_adapt_name(name: &str, params: &[String], masses: &[Entry]) -> SelectionError {
    const MAPS: [&str; 4] = ["masses", "inertial", "friction", "base"];
    let candidates = MAPS
        .iter()
        .copied()
        .chain(masses.iter().map(|e| e.0.as_str()))
        .chain(params.iter().map(String::as_str));
    let hint = match crate::error::closest(name, candidates) {
        Some(c) => format!("did you mean '{c}'? "),
        None => String::new(),
    };
    let list = |names: &mut dyn Iterator<Item = &str>| {
        let all: Vec<&str> = names.collect();
        let mut s = all.iter().take(6).copied().collect::<Vec<_>>().join(", ");
        if all.len() > 6 {
            s.push_str(&format!(", ... ({} in all)", all.len()));
        }
        s
    };
    selection_err(
        "adapt",
        format!(
            "unknown parameter '{name}': {hint}expected a map ({}) or parameter names: {} (masses), {} (inertial and friction)",
            MAPS.join(", "),
            list(&mut masses.iter().map(|e| e.0.as_str())),
            list(&mut params.iter().map(String::as_str)),
        ),
    )
}

/// A linear map `π = A·θ + b` with a sparse `A` (each θ touches a few entries of π).
#[derive(Clone, Debug)]
pub struct ParamMap {
    /// Names of θ's entries.
    pub names: Vec<String>,
    /// Column `j` of `A` as `(index in π, coefficient)` pairs.
    pub columns: Vec<Vec<(usize, f64)>>,
    /// The fixed part `b` (the model's values of what θ does not cover).
    pub offset: DVector<f64>,
    /// θ at the model's own parameters.
    pub nominal: DVector<f64>,
    /// For each θ: the body whose mass it is (masses map) or whose 10 parameters it belongs to
    /// (inertial map), for the physical projection.
    pub kind: Vec<ThetaKind>,
    /// For base parameters: each combination written out (`base.k = p_i + c·p_j …`).
    pub descriptions: Vec<String>,
}

/// What one entry of θ is, for projection and gains.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ThetaKind {
    /// The mass scale of body `i` (kept positive).
    Mass(usize),
    /// Parameter `k` (0..10) of body `i`'s 10-vector (body kept physical).
    Inertial(usize, usize),
    /// A viscous friction coefficient (kept ≥ 0).
    Viscous,
    /// A Coulomb friction level (kept ≥ 0).
    Coulomb,
    /// Armature (kept ≥ 0).
    Armature,
    /// A base-parameter combination (no constraint).
    Base,
    /// Parameter `k` (0..10, [`SpatialInertia::to_params`] order) of a load attached at a frame
    /// ([`ParamMap::add_payload`]): its mass kept ≥ 0.
    Payload(usize),
}

impl ThetaKind {
    /// What a slot of π is as an entry of θ (each slot adapted on its own).
    pub fn of_slot(slot: Slot) -> ThetaKind {
        match slot {
            Slot::Inertial { body, k } => ThetaKind::Inertial(body, k),
            Slot::Friction {
                term: FrictionTerm::Viscous,
                ..
            } => ThetaKind::Viscous,
            // a non-negative friction level: kept ≥ 0 like Coulomb's
            Slot::Friction {
                term: FrictionTerm::Coulomb | FrictionTerm::Stribeck,
                ..
            } => ThetaKind::Coulomb,
            // a signed friction term (offset, asymmetry): unconstrained, like a base combination
            Slot::Friction {
                term: FrictionTerm::Offset | FrictionTerm::CoulombAsymmetry,
                ..
            } => ThetaKind::Base,
            Slot::Armature { .. } => ThetaKind::Armature,
        }
    }

    /// The scale of a parameter of magnitude `value` (its URDF value, or the larger of that and
    /// a starting value): the unit of the adapter's covariance and step clamp and of
    /// identification's normal matrix and regularisation. Floors keep parameters the URDF sets
    /// to zero adaptable: 0.1 for friction, 0.01 for armature, a tool's size for a load
    /// (1 kg, 0.1 kg m, 0.01 kg m²), 1e-3 otherwise.
    pub fn scale(self, value: f64) -> f64 {
        let s = value.abs();
        match self {
            ThetaKind::Viscous | ThetaKind::Coulomb => s.max(0.1),
            ThetaKind::Armature => s.max(0.01),
            // a load of the order of a tool: 1 kg, 0.1 m from the frame, 0.01 kg m²
            ThetaKind::Payload(0) => s.max(1.0),
            ThetaKind::Payload(1..=3) => s.max(0.1),
            ThetaKind::Payload(_) => s.max(0.01),
            _ => s.max(1e-3),
        }
    }

    /// The physical range `[lower, upper]` of a parameter of URDF value `nominal` and scale
    /// `scale` (infinite: unbounded). Masses stay positive and within three orders of magnitude
    /// of the URDF (data that no mass explains must not drive θ to infinity); friction and
    /// armature are non-negative and below 1000 scales; inertial and base entries are bounded by
    /// the physical projection of their body instead; a load's mass is non-negative.
    pub fn bounds(self, nominal: f64, scale: f64) -> (f64, f64) {
        match self {
            ThetaKind::Mass(_) => {
                let m = nominal.abs().max(1e-3);
                (1e-3 * m, 1e3 * m)
            }
            ThetaKind::Viscous | ThetaKind::Coulomb | ThetaKind::Armature => (0.0, 1e3 * scale),
            ThetaKind::Payload(0) => (0.0, f64::INFINITY),
            ThetaKind::Inertial(..) | ThetaKind::Base | ThetaKind::Payload(_) => {
                (f64::NEG_INFINITY, f64::INFINITY)
            }
        }
    }
}

/// One entry of θ while a map is built: its name, its column of A, its kind.
type Entry = (String, Vec<(usize, f64)>, ThetaKind);

impl ParamMap {
    /// The bodies that have inertial entries (`ThetaKind::Inertial`) in θ, ascending, each once.
    pub fn bodies_with_inertial_entries(&self) -> Vec<usize> {
        let mut bodies: Vec<usize> = self
            .kind
            .iter()
            .filter_map(|k| match k {
                ThetaKind::Inertial(b, _) => Some(*b),
                _ => None,
            })
            .collect();
        bodies.sort_unstable();
        bodies.dedup();
        bodies
    }

    fn from_selection(model: &Model, entries: Vec<Entry>) -> ParamMap {
        let pi = model.params();
        let mut offset = pi.clone();
        for (_, col, _) in &entries {
            for &(idx, _) in col {
                offset[idx] = 0.0;
            }
        }
        let mut nominal = DVector::zeros(entries.len());
        for (j, (_, col, kind)) in entries.iter().enumerate() {
            nominal[j] = match kind {
                ThetaKind::Mass(b) => model.bodies[*b].inertia.mass,
                _ => col.first().map(|&(i, c)| pi[i] / c).unwrap_or(0.0),
            };
        }
        ParamMap {
            names: entries.iter().map(|e| e.0.clone()).collect(),
            columns: entries.iter().map(|e| e.1.clone()).collect(),
            kind: entries.iter().map(|e| e.2).collect(),
            offset,
            nominal,
            descriptions: Vec::new(),
        }
    }

    /// Every inertial parameter of every body (`<link>.m`, `<link>.mx`, …).
    pub fn inertial(model: &Model) -> ParamMap {
        let names = model.param_names();
        let layout = model.layout();
        let entries = (0..layout.inertial_len())
            .map(|i| {
                (
                    names[i].clone(),
                    vec![(i, 1.0)],
                    ThetaKind::of_slot(layout.slot(i)),
                )
            })
            .collect();
        Self::from_selection(model, entries)
    }

    /// One mass per body with the shape fixed: θ_i scales body i's whole 10-vector
    /// (`<link>.mass`). Bodies without mass cannot be scaled and stay fixed.
    pub fn masses(model: &Model) -> ParamMap {
        Self::from_selection(model, Self::mass_entries(model))
    }

    /// The entries of [`ParamMap::masses`], one per body with mass.
    fn mass_entries(model: &Model) -> Vec<Entry> {
        model
            .bodies
            .iter()
            .enumerate()
            .filter(|(_, b)| b.inertia.mass > 0.0)
            .map(|(i, b)| {
                let p = b.inertia.to_params();
                let col = model
                    .layout()
                    .body(i)
                    .zip(p)
                    .filter(|&(_, pk)| pk != 0.0)
                    .map(|(slot, pk)| (slot, pk / b.inertia.mass))
                    .collect();
                (format!("{}.mass", b.name), col, ThetaKind::Mass(i))
            })
            .collect()
    }

    /// Viscous and Coulomb friction per coordinate (`<joint>.fv`, `<joint>.fc`); empty when the
    /// model has friction off.
    pub fn friction(model: &Model) -> ParamMap {
        let layout = model.layout();
        let entries = layout
            .friction_range()
            .map(|i| {
                let slot = layout.slot(i);
                let Slot::Friction { joint, term } = slot else {
                    unreachable!("friction_range holds friction slots")
                };
                (
                    format!("{}.{}", model.coords[joint].name, term.suffix()),
                    vec![(i, 1.0)],
                    ThetaKind::of_slot(slot),
                )
            })
            .collect();
        Self::from_selection(model, entries)
    }

    /// The armature (reflected rotor inertia) of every coordinate that has one (`<joint>.ia`);
    /// [`Model::with_armature_slots`] gives every coordinate one.
    pub fn armature(model: &Model) -> ParamMap {
        let names = model.param_names();
        let layout = model.layout();
        let entries = layout
            .armature_joints()
            .iter()
            .filter_map(|&k| layout.armature(k))
            .map(|i| (names[i].clone(), vec![(i, 1.0)], ThetaKind::Armature))
            .collect();
        Self::from_selection(model, entries)
    }

    /// Any parameters of π by name (as [`Model::param_names`]).
    ///
    /// # Errors
    /// [`UnknownName`] for a name that is not a parameter.
    pub fn subset(model: &Model, names: &[&str]) -> Result<ParamMap, UnknownName> {
        let all = model.param_names();
        let mut entries = Vec::new();
        for n in names {
            let i = all
                .iter()
                .position(|a| a == n)
                .ok_or_else(|| UnknownName::new("parameter", n, all.iter().map(|s| s.as_str())))?;
            let kind = ThetaKind::of_slot(model.layout().slot(i));
            entries.push((n.to_string(), vec![(i, 1.0)], kind));
        }
        Ok(Self::from_selection(model, entries))
    }

    /// The union of maps over disjoint parts of π (e.g. masses and friction).
    ///
    /// # Panics
    /// If two maps touch the same entry of π (a programming error).
    pub fn combine(model: &Model, maps: &[ParamMap]) -> ParamMap {
        let mut used = vec![false; model.nparams()];
        let mut offset = model.params();
        let mut out = ParamMap {
            names: Vec::new(),
            columns: Vec::new(),
            offset: DVector::zeros(0),
            nominal: DVector::zeros(0),
            kind: Vec::new(),
            descriptions: Vec::new(),
        };
        let mut nominal = Vec::new();
        let pi = model.params();
        for m in maps {
            // keep what a map fixed differently from the model (the base map folds its dependent
            // parameters into the base ones and zeroes them)
            for (i, (&o, &p)) in m.offset.iter().zip(pi.iter()).enumerate() {
                if o != p {
                    offset[i] = o;
                }
            }
            for (j, col) in m.columns.iter().enumerate() {
                for &(i, _) in col {
                    assert!(!used[i], "ParamMap::combine: parameter {i} adapted twice");
                    used[i] = true;
                    offset[i] = 0.0;
                }
                out.names.push(m.names[j].clone());
                out.columns.push(col.clone());
                out.kind.push(m.kind[j]);
                nominal.push(m.nominal[j]);
            }
            out.descriptions.extend(m.descriptions.iter().cloned());
        }
        out.offset = offset;
        out.nominal = DVector::from_vec(nominal);
        out
    }

    /// Number of entries of θ.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether θ is empty.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// `π = A·θ + b`.
    pub fn to_full(&self, theta: &[f64], pi: &mut DVector<f64>) {
        pi.copy_from(&self.offset);
        for (j, col) in self.columns.iter().enumerate() {
            for &(i, c) in col {
                pi[i] += c * theta[j];
            }
        }
    }

    /// `Y_θ = Y·A` (`dof × len`) and `y_b = Y·b` (`dof`), from a full regressor `Y`.
    /// No allocation.
    pub fn apply(&self, y: &DMatrix<f64>, y_theta: &mut DMatrix<f64>, y_b: &mut [f64]) {
        let n = y.nrows();
        assert!(
            y_theta.nrows() == n && y_theta.ncols() == self.columns.len() && y_b.len() >= n,
            "ParamMap::apply: outputs must be {n}x{} and {n}",
            self.columns.len()
        );
        // column slices of the column-major matrices: no per-entry index arithmetic
        let ys = y.as_slice();
        let yt = y_theta.as_mut_slice();
        yt.fill(0.0);
        for (col, dst) in self.columns.iter().zip(yt.chunks_exact_mut(n.max(1))) {
            for &(i, c) in col {
                let src = &ys[i * n..(i + 1) * n];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += c * s;
                }
            }
        }
        let yb = &mut y_b[..n];
        yb.fill(0.0);
        for (i, &b) in self.offset.as_slice().iter().enumerate() {
            if b != 0.0 {
                let src = &ys[i * n..(i + 1) * n];
                for (d, s) in yb.iter_mut().zip(src) {
                    *d += s * b;
                }
            }
        }
    }
}

/// A small deterministic generator (SplitMix64) for the random states of the rank computation:
/// reproducible across platforms and releases, which `inspect` output relies on.
pub(crate) struct SplitMix(pub u64);

impl SplitMix {
    /// Uniform in [0, 1).
    pub(crate) fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub(crate) fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
}

/// A random state: q within the joint limits (or ±π), q̇ and q̈ in ±2.
pub(crate) fn random_state(
    model: &Model,
    rng: &mut SplitMix,
    q: &mut [f64],
    qd: &mut [f64],
    qdd: &mut [f64],
) {
    for (k, c) in model.coords.iter().enumerate() {
        let (lo, hi) = match (c.lower, c.upper) {
            (Some(l), Some(u)) if u > l => (l, u),
            _ => (-std::f64::consts::PI, std::f64::consts::PI),
        };
        q[k] = rng.uniform(lo, hi);
        qd[k] = rng.uniform(-2.0, 2.0);
        qdd[k] = rng.uniform(-2.0, 2.0);
    }
}

/// A fixed, deterministic state strictly within the joint limits `(q, q̇, q̈)`: what `bench`
/// and the criterion benches time (the same recipe as dynibo's benches).
pub fn interior_state(model: &Model) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = model.dof();
    let q = model
        .coords
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (lo, hi) = match (c.lower, c.upper) {
                (Some(l), Some(u)) if u > l => (l, u),
                _ => (-std::f64::consts::PI, std::f64::consts::PI),
            };
            (lo + hi) * 0.5 + (hi - lo) * 0.1 * (0.37 * (i + 1) as f64).sin()
        })
        .collect();
    let qd = (0..n)
        .map(|i| (0.23 * (i + 1) as f64).cos() * 0.4)
        .collect();
    let qdd = (0..n)
        .map(|i| (0.41 * (i + 1) as f64).sin() * 0.3)
        .collect();
    (q, qd, qdd)
}

/// The regressor stacked over `states` random states (0 = enough for a rank: 200 or 4·nparams).
pub fn stacked_regressor(model: &Model, seed: u64, states: usize) -> DMatrix<f64> {
    let n = model.dof();
    let p = model.nparams();
    let states = if states == 0 {
        200.max(4 * p / n.max(1))
    } else {
        states
    };
    let mut ws = Workspace::new(model);
    let mut rng = SplitMix(seed);
    let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut y = DMatrix::zeros(n, p);
    let mut w = DMatrix::zeros(n * states, p);
    for s in 0..states {
        random_state(model, &mut rng, &mut q, &mut qd, &mut qdd);
        torque_regressor(model, &mut ws, &q, &qd, &qdd, &mut y);
        w.view_mut((s * n, 0), (n, p)).copy_from(&y);
    }
    w
}

/// Numerical rank by singular values, with numpy's default tolerance
/// (`σ > σ_max · max(rows, cols) · ε`), so that counts match Pinocchio-based references.
pub fn numerical_rank(w: &DMatrix<f64>) -> usize {
    if w.ncols() == 0 {
        return 0;
    }
    let sv = w.clone().svd(false, false).singular_values;
    let smax = sv.iter().cloned().fold(0.0, f64::max);
    let tol = smax * (w.nrows().max(w.ncols()) as f64) * f64::EPSILON;
    sv.iter().filter(|&&s| s > tol).count()
}

/// Whether a body's inertia about its COM `I_c` is clearly physical: its second moment of mass
/// `Σ = ½·tr(I_c)·1 − I_c` positive definite by an LDLᵀ factorisation. `Σ ⪰ 0` is exactly
/// "`I_c` positive semi-definite with the triangle inequalities" (the principal moments are
/// `λᵢ = σⱼ + σₖ`; Wensing et al., "Linear matrix inequalities for physically consistent
/// inertial parameter identification", 2017), and a factorisation that succeeds in floating point
/// is exact for a `Σ` within ~1e-15 relative (Cholesky's backward stability), far inside the
/// 1e-9 tolerance of [`SpatialInertia::is_physical`]: where this is true, that test is too.
/// ~20 flops instead of the closed-form eigenvalues' `acos` and `cos`, for every tick of the
/// inertial map's projection. False (not clearly physical) for non-finite input.
fn second_moment_positive(i_com: &nalgebra::Matrix3<f64>) -> bool {
    // the symmetric part, as the eigenvalue test takes it
    let sym = (i_com + i_com.transpose()) * 0.5;
    let half_trace = 0.5 * sym.trace();
    let s = |r: usize, c: usize| {
        if r == c {
            half_trace - sym[(r, c)]
        } else {
            -sym[(r, c)]
        }
    };
    // the pivots; where one is not positive the later ones are garbage, never looked at
    let d0 = s(0, 0);
    let (l10, l20) = (s(1, 0) / d0, s(2, 0) / d0);
    let d1 = s(1, 1) - l10 * s(1, 0);
    let l21 = (s(2, 1) - l20 * s(1, 0)) / d1;
    let d2 = s(2, 2) - l20 * s(2, 0) - l21 * l21 * d1;
    d0 > 0.0 && d1 > 0.0 && d2 > 0.0
}

/// Projects a body's 10-vector onto the physical set: mass at least `min_mass`, inertia about the
/// COM positive semi-definite with principal moments satisfying the triangle inequalities.
/// Returns whether it changed.
pub fn project_physical(p: &mut [f64], min_mass: f64) -> bool {
    let body = SpatialInertia::from_params(p);
    let clearly = second_moment_positive(&body.inertia_about_com());
    if body.mass.is_finite() && body.mass >= min_mass && clearly {
        // clearly inside: the eigenvalue test below would pass (a shortcut, no other result)
        return false;
    }
    if body.is_physical(1e-9) && body.mass >= min_mass {
        return false;
    }
    let m = body.mass.max(min_mass);
    let c = if body.mass > 0.0 {
        body.h / body.mass
    } else {
        nalgebra::Vector3::zeros()
    };
    let i_com = body.inertia - crate::spatial::parallel_axis(&c) * m;
    let sym = (i_com + i_com.transpose()) * 0.5;
    let eig = sym.symmetric_eigen();
    let mut d = eig.eigenvalues;
    for k in 0..3 {
        d[k] = d[k].max(0.0);
    }
    // triangle inequality: each principal moment at most the sum of the other two
    for _ in 0..3 {
        for k in 0..3 {
            let (a, b) = (d[(k + 1) % 3], d[(k + 2) % 3]);
            if d[k] > a + b {
                let excess = d[k] - (a + b);
                d[k] -= excess / 3.0 * 2.0;
                d[(k + 1) % 3] += excess / 3.0;
                d[(k + 2) % 3] += excess / 3.0;
            }
        }
    }
    let i_fixed =
        eig.eigenvectors * nalgebra::Matrix3::from_diagonal(&d) * eig.eigenvectors.transpose();
    let fixed = SpatialInertia::from_com(m, &c, &i_fixed);
    p.copy_from_slice(&fixed.to_params());
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::is_physical_com;
    use nalgebra::{Matrix3, Rotation3, Vector3};
    use rand::{Rng, SeedableRng};

    /// The LDLᵀ shortcut of `project_physical` never calls physical a body the eigenvalue test
    /// refuses, on bodies on both sides of and on the boundary (a principal moment the sum of the
    /// other two, or zero, up to ±1e-6 relative), at scales from 1e-8 to 1e4; and it fires on
    /// bodies clearly inside (so it saves the eigenvalues there).
    #[test]
    fn second_moment_test_implies_the_eigenvalue_test() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let (mut fired, mut inside) = (0, 0);
        for k in 0..20_000 {
            let scale = 10f64.powf(rng.random_range(-8.0..4.0));
            let (a, b) = (rng.random_range(0.0..1.0), rng.random_range(0.0..1.0));
            let edge = 10f64.powf(rng.random_range(-16.0..-6.0)) * rng.random_range(-1.0..1.0);
            let moments = match k % 4 {
                0 => [a, b, (a + b) * (1.0 + edge)],
                1 => [a, b, edge],
                2 => [a, b, rng.random_range(0.0..(a + b))],
                _ => [a, b, (a + b) * (1.0 + rng.random_range(-1.0..1.0))],
            };
            let d = Matrix3::from_diagonal(&Vector3::from(moments)) * scale;
            let r = Rotation3::from_euler_angles(
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
            );
            let i_com = r * d * r.transpose();
            let clearly = second_moment_positive(&i_com);
            if clearly {
                assert!(is_physical_com(1.0, &i_com, 1e-9), "{moments:?} x {scale}");
            }
            let [x, y, z] = moments;
            let margin = (x + y - z)
                .min(y + z - x)
                .min(z + x - y)
                .min(x)
                .min(y)
                .min(z);
            if margin > 1e-6 {
                inside += 1;
                fired += usize::from(clearly);
            }
        }
        assert!(inside > 1000 && fired == inside, "{fired} of {inside}");
        assert!(!second_moment_positive(&Matrix3::from_element(f64::NAN)));
    }
}
