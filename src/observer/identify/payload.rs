//! Payload identification (`identify --payload-at FRAME`, issue 14): the mass, centre of mass and
//! (when the log excites it) rotational inertia of an unknown load rigidly attached at a frame,
//! from a free-motion log, with the rest of the model known.
//!
//! The load's 10 inertial parameters θ_L enter the dynamics linearly through the regressor
//! columns of the body the frame belongs to, transformed to the frame
//! ([`ParamMap::add_payload`](crate::dynamics::ParamMap::add_payload)); the model's own values
//! stay in the fixed part, so the least squares of [`super`] fit θ_L on `τ − τ_model` with every
//! tool of the ordinary fit (the streaming normal equations, weights, `--delay`, friction
//! alongside with `--params friction`, standard deviations).
//!
//! A short log rarely excites all six inertia entries of a small load, while its mass and first
//! moment show in gravity alone. So two fits are made:
//! - **full**: all 10 parameters;
//! - **point mass**: mass and first moment, the rotational inertia about the frame origin that of
//!   a point mass at the current centre of mass, `m·K(c)` with `K(c) = |c|²·1 − c·cᵀ` (quadratic
//!   in `c`: the fit is repeated from the full fit's centre until `c` moves less than 1 µm,
//!   [`POINT_MASS_TOLERANCE`]).
//!
//! With [`PayloadInertia::Auto`], the inertia is reported when the full fit identifies it: the
//! load is physically consistent (PSD inertia about its centre of mass, triangle inequalities)
//! and every inertia entry's standard deviation is below [`PAYLOAD_INERTIA_SD_RATIO`] of the
//! largest principal moment; otherwise the point-mass fit is reported (mass and centre of mass
//! only). Standard deviations of the mass, centre of mass and inertia about the centre of mass
//! follow from the fit's covariance by first-order propagation through `c = h/m`,
//! `I_c = I_o − K(h)/m`.

use super::{cfg_err, identify_model, Fit, IdentifyError, IdentifyOptions};
use crate::dynamics::params::{payload_form, PayloadShape, ThetaKind};
use crate::io::joint_log::Sample;
use crate::model::Model;
use crate::spatial::{is_physical_com, PARAMS_PER_BODY};
use nalgebra::{DMatrix, Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Whether the load's rotational inertia is fitted (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PayloadInertia {
    /// Reported when the log identifies it, else a point mass.
    #[default]
    Auto,
    /// Always all 10 parameters.
    Fit,
    /// Always a point mass (mass and centre of mass).
    PointMass,
}

impl PayloadInertia {
    /// Parses `auto`, `fit`, `point-mass`.
    ///
    /// # Errors
    /// Any other word, with the accepted ones.
    pub fn parse(text: &str) -> Result<Self, String> {
        match text.trim() {
            "auto" => Ok(Self::Auto),
            "fit" => Ok(Self::Fit),
            "point-mass" => Ok(Self::PointMass),
            other => Err(format!("'{other}': expected auto, fit or point-mass")),
        }
    }
}

/// What [`IdentifyOptions::payload`] asks for.
#[derive(Clone, Debug, PartialEq)]
pub struct PayloadOptions {
    /// The frame (URDF link) the load is rigidly attached at.
    pub frame: String,
    /// Whether its rotational inertia is fitted.
    pub inertia: PayloadInertia,
}

/// With [`PayloadInertia::Auto`], the inertia is reported when every entry's standard deviation
/// is below this fraction of the largest principal moment about the centre of mass.
pub const PAYLOAD_INERTIA_SD_RATIO: f64 = 0.2;

/// The point-mass fit stops when the centre of mass moves less than this (m).
pub const POINT_MASS_TOLERANCE: f64 = 1e-6;

/// At most this many point-mass fits.
const MAX_POINT_MASS_FITS: usize = 8;

/// The load fitted at a frame, in the form `estimate --payload MASS,CX,CY,CZ` reads (and
/// `estimate --fit` applies): frame axes, m, kg, kg m².
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PayloadEstimate {
    /// The frame (URDF link) the load is attached at.
    pub frame: String,
    /// `full` (10 parameters) or `point-mass` (module docs).
    pub shape: String,
    /// Mass (kg).
    pub mass: f64,
    /// Its standard deviation.
    pub mass_sd: f64,
    /// Centre of mass (m, frame axes).
    pub com: [f64; 3],
    /// Their standard deviations.
    pub com_sd: [f64; 3],
    /// Rotational inertia about the centre of mass, frame axes, `[ixx, ixy, ixz, iyy, iyz,
    /// izz]` (kg m²), when identified (`shape` = `full`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[f64; 6]>,
    /// Their standard deviations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia_sd: Option<[f64; 6]>,
    /// Why the inertia is not reported (with `shape` = `point-mass`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl PayloadEstimate {
    /// The values of [`Model::with_payload`]: `[m, cx, cy, cz]`, then the six inertia entries
    /// when identified.
    pub fn values(&self) -> Vec<f64> {
        let mut v = vec![self.mass, self.com[0], self.com[1], self.com[2]];
        if let Some(i) = self.inertia {
            v.extend_from_slice(&i);
        }
        v
    }

    /// The `estimate` flags that apply the load: `--frame FRAME --payload M,CX,CY,CZ`.
    pub fn estimate_flags(&self) -> String {
        format!(
            "--frame {} --payload {},{},{},{}",
            self.frame, self.mass, self.com[0], self.com[1], self.com[2]
        )
    }
}

/// `[m, c, I_c]` (1 + 3 + 6, inertia as [`PayloadEstimate::inertia`]) of the 10 parameters.
fn load_form(p: &[f64; PARAMS_PER_BODY]) -> [f64; 10] {
    let (m, c, i) = payload_form(p);
    [
        m,
        c.x,
        c.y,
        c.z,
        i[(0, 0)],
        i[(0, 1)],
        i[(0, 2)],
        i[(1, 1)],
        i[(1, 2)],
        i[(2, 2)],
    ]
}

/// The load of a fit: its payload entries' values (10, zero where not fitted), their indices in
/// the fit, and the form [`load_form`] with its standard deviations (first-order propagation of
/// the covariance, the Jacobian by central differences).
fn load_of(fit: &Fit) -> ([f64; 10], [f64; 10]) {
    let mut p = [0.0; PARAMS_PER_BODY];
    let mut at = Vec::new();
    for (c, k) in fit.kinds.iter().enumerate() {
        if let ThetaKind::Payload(k) = *k {
            p[k] = fit.values[c];
            at.push((c, k));
        }
    }
    let form = load_form(&p);
    let mut jac = DMatrix::zeros(10, at.len());
    for (col, &(c, k)) in at.iter().enumerate() {
        let h = 1e-6 * fit.values[c].abs().max(ThetaKind::Payload(k).scale(0.0));
        let (mut a, mut b) = (p, p);
        a[k] += h;
        b[k] -= h;
        let (fa, fb) = (load_form(&a), load_form(&b));
        for r in 0..10 {
            jac[(r, col)] = (fa[r] - fb[r]) / (2.0 * h);
        }
    }
    let cov = DMatrix::from_fn(at.len(), at.len(), |a, b| {
        fit.covariance[(at[a].0, at[b].0)]
    });
    let var = &jac * cov * jac.transpose();
    let sd = std::array::from_fn(|r| var[(r, r)].max(0.0).sqrt());
    (form, sd)
}

fn estimate_of(fit: &Fit, frame: &str, full: bool, note: Option<String>) -> PayloadEstimate {
    let (v, sd) = load_of(fit);
    PayloadEstimate {
        frame: frame.to_string(),
        shape: if full { "full" } else { "point-mass" }.to_string(),
        mass: v[0],
        mass_sd: sd[0],
        com: [v[1], v[2], v[3]],
        com_sd: [sd[1], sd[2], sd[3]],
        inertia: full.then(|| std::array::from_fn(|k| v[4 + k])),
        inertia_sd: full.then(|| std::array::from_fn(|k| sd[4 + k])),
        note,
    }
}

/// Why the full fit's inertia is not identified (`None`: it is).
fn inertia_unidentified(e: &PayloadEstimate) -> Option<String> {
    let (Some(i), Some(sd)) = (e.inertia, e.inertia_sd) else {
        return Some("the inertia was not fitted".into());
    };
    let ic = Matrix3::new(i[0], i[1], i[2], i[1], i[3], i[4], i[2], i[4], i[5]);
    if !(e.mass > 0.0 && is_physical_com(e.mass, &ic, 1e-9)) {
        return Some(
            "the 10-parameter fit is not physically consistent: the log does not excite the load's inertia"
                .into(),
        );
    }
    let largest = ic.symmetric_eigenvalues().max();
    let worst = sd.iter().cloned().fold(0.0, f64::max);
    if worst >= PAYLOAD_INERTIA_SD_RATIO * largest {
        return Some(format!(
            "the inertia's sd ({worst:.2e} kg m²) is not below {PAYLOAD_INERTIA_SD_RATIO} of its largest principal moment ({largest:.2e} kg m²)"
        ));
    }
    None
}

/// The fits of [`IdentifyOptions::payload`] (module docs): returns the fit reported, with
/// [`Fit::payload`] set.
pub(super) fn fit(
    model: &Model,
    samples: &[Sample],
    opts: &IdentifyOptions,
    p: &PayloadOptions,
) -> Result<Fit, IdentifyError> {
    let frame = model
        .frame_id(&p.frame)
        .map_err(|e| cfg_err("--payload-at", e.to_string()))?;
    let full = match p.inertia {
        PayloadInertia::PointMass => None,
        _ => {
            let f = identify_model(model, samples, opts, Some((frame, PayloadShape::Full)))?;
            let e = estimate_of(&f, &p.frame, true, None);
            Some((f, e))
        }
    };
    if let Some((mut f, e)) = full.clone() {
        let why = inertia_unidentified(&e);
        if p.inertia == PayloadInertia::Fit || why.is_none() {
            f.payload = Some(e);
            return Ok(f);
        }
    }
    // a point mass, started where the full fit put the centre of mass
    let mut com = match &full {
        Some((_, e)) if e.mass > 0.0 && e.com.iter().all(|c| c.abs() < 100.0) => {
            Vector3::from(e.com)
        }
        _ => Vector3::zeros(),
    };
    let mut fit = None;
    for _ in 0..MAX_POINT_MASS_FITS {
        let f = identify_model(
            model,
            samples,
            opts,
            Some((frame, PayloadShape::PointMass { com })),
        )?;
        let e = estimate_of(&f, &p.frame, false, None);
        let next = Vector3::from(e.com);
        let moved = (next - com).norm();
        com = next;
        fit = Some(f);
        if moved < POINT_MASS_TOLERANCE || e.mass <= 0.0 {
            break;
        }
    }
    let mut f = fit.expect("at least one point-mass fit");
    let note = match &full {
        Some((_, e)) => inertia_unidentified(e),
        None => Some("point mass asked for (--payload-inertia point-mass)".into()),
    };
    f.payload = Some(estimate_of(&f, &p.frame, false, note));
    Ok(f)
}
