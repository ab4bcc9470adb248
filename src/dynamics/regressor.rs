//! The joint-torque regressor `Y(q, q̇, q̈)` with `τ = Y·π` (the paper's eq. 14, `W·φ`), and its
//! momentum form `Y_p·π = M(q)q̇`, `Y_β·π = C(q,q̇)ᵀq̇ − g(q) − τ_f(q̇)` that the observers filter.
//!
//! One forward pass computes body velocities and accelerations. Entry `Y[j, 10k..10k+10]` is
//! joint j's axis `S_j` paired with body k's 6×10 block (its wrench as a linear function of its
//! 10 parameters), for every body k that joint j supports. Pinocchio carries the ten wrenches of
//! each body down to every joint below it; here each joint's axis is carried out to the bodies
//! it supports instead (one motion transform per (joint, body) pair rather than ten force
//! transforms), and the ten pairings are written out in closed form from the body's velocity and
//! acceleration. Still O(n²), optimal for the block-triangular n × 10n output.
//! [`MappedMomentumRegressors`] does the same for the momentum form already multiplied by a
//! parameter map (one wrench per adapted entry per body).
//!
//! Parameter layout of π (as [`Model::params`]): per body `m, mx, my, mz, ixx, ixy, iyy, ixz,
//! iyz, izz` (about the body frame origin, body axes), then `fv, fc` per coordinate when friction
//! is on, then `ia` per coordinate with armature.

use super::params::ParamMap;
use super::{
    check_len, expand, friction_basis, propagate, update_local_poses, velocity_step, BodyKin,
    Workspace,
};
use crate::model::{FrictionTerm, Model, Slot};
use crate::spatial::{Force, Motion, SpatialInertia, PARAMS_PER_BODY};
use nalgebra::{DMatrix, Vector3};

/// `uᵀ·L(x)`, `L(x)` the 3×6 matrix with `I·x = L(x)·(ixx, ixy, iyy, ixz, iyz, izz)`.
#[inline]
fn inertia_row(u: &Vector3<f64>, x: &Vector3<f64>) -> [f64; 6] {
    [
        u.x * x.x,
        u.x * x.y + u.y * x.x,
        u.y * x.y,
        u.x * x.z + u.z * x.x,
        u.y * x.z + u.z * x.y,
        u.z * x.z,
    ]
}

/// `u · f_k` for the body's 10 regressor wrenches `f_k = ∂(I·a + v ×* (I·v))/∂π_k`, for a motion
/// `u` in body axes (a joint axis carried out to the body): the row of the torque regressor,
/// without forming the wrenches (Pinocchio walks the 10 wrenches down to each joint; carrying the
/// one axis up to the body is 10× fewer transforms).
#[inline]
fn dynamics_row(u: &Motion, k: &BodyKin, out: &mut [f64; PARAMS_PER_BODY]) {
    let (ul, ua) = (&u.lin, &u.ang);
    out[0] = ul.dot(&k.alpha);
    // (S(dw) + S(w)²)ᵀ·ul + alpha × ua
    let h = ul.cross(&k.dw) + k.w * k.w.dot(ul) - ul * k.w.norm_squared() + k.alpha.cross(ua);
    out[1] = h.x;
    out[2] = h.y;
    out[3] = h.z;
    // uaᵀ·L(dw) + (ua × w)ᵀ·L(w)
    let r1 = inertia_row(ua, &k.dw);
    let r2 = inertia_row(&ua.cross(&k.w), &k.w);
    for c in 0..6 {
        out[4 + c] = r1[c] + r2[c];
    }
}

/// `u · f_k` and `u' · f_k + u · g_k` for the body's 10 momentum wrenches `f_k = ∂(I·v)/∂π_k`
/// and gravity wrenches `g_k = ∂(I·(g, 0))/∂π_k` (`v` the body's velocity, `g` gravity in its
/// axes): rows of `Y_p` and `Y_β`.
#[inline(always)]
fn momentum_rows(
    u: &Motion,
    ud: &Motion,
    v: &Motion,
    g: &Vector3<f64>,
    yp: &mut [f64; PARAMS_PER_BODY],
    yb: &mut [f64; PARAMS_PER_BODY],
) {
    let (w, vl) = (&v.ang, &v.lin);
    yp[0] = u.lin.dot(vl);
    yb[0] = ud.lin.dot(vl) + u.lin.dot(g);
    let hp = u.lin.cross(w) + vl.cross(&u.ang);
    let hb = ud.lin.cross(w) + vl.cross(&ud.ang) + g.cross(&u.ang);
    for c in 0..3 {
        yp[1 + c] = hp[c];
        yb[1 + c] = hb[c];
    }
    let rp = inertia_row(&u.ang, w);
    let rb = inertia_row(&ud.ang, w);
    yp[4..].copy_from_slice(&rp);
    yb[4..].copy_from_slice(&rb);
}

fn check_out(model: &Model, y: &DMatrix<f64>, what: &str) {
    assert!(
        y.nrows() == model.dof() && y.ncols() == model.nparams(),
        "{what}: output must be {}x{}, got {}x{}",
        model.dof(),
        model.nparams(),
        y.nrows(),
        y.ncols()
    );
}

/// The joint-torque regressor: `τ = Y(q, q̇, q̈)·π` exactly, friction and armature included
/// (paper's eq. 14). `y` must be `dof × nparams`.
///
/// # Example
/// ```
/// use sensorless::model::Model;
/// use sensorless::dynamics::{inverse_dynamics, torque_regressor, Workspace};
/// use nalgebra::{DMatrix, DVector};
/// let model = Model::from_urdf_file("robots/planar_2link.urdf", &Default::default()).unwrap();
/// let mut ws = Workspace::new(&model);
/// let (q, qd, qdd) = ([0.3, -0.5], [0.1, 0.2], [0.5, -1.0]);
/// let mut y = DMatrix::zeros(model.dof(), model.nparams());
/// torque_regressor(&model, &mut ws, &q, &qd, &qdd, &mut y);
/// let mut tau = DVector::zeros(2);
/// inverse_dynamics(&model, &mut ws, &q, &qd, &qdd, None, tau.as_mut_slice());
/// assert!((&y * model.params() - tau).norm() < 1e-12);
/// ```
pub fn torque_regressor(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    y: &mut DMatrix<f64>,
) {
    check_len(model, q, "torque_regressor q");
    check_len(model, qd, "torque_regressor qd");
    check_len(model, qdd, "torque_regressor qdd");
    check_out(model, y, "torque_regressor");
    update_local_poses(model, ws, q);
    expand(model, qd, &mut ws.qdb);
    expand(model, qdd, &mut ws.qddb);
    let a0 = Motion::new(-model.gravity, Vector3::zeros());
    for (i, b) in model.bodies.iter().enumerate() {
        let (v, a) = propagate(ws, i, b, &a0);
        ws.v[i] = v;
        ws.a[i] = a;
        ws.kin[i] = BodyKin {
            w: v.ang,
            dw: a.ang,
            alpha: a.lin + v.ang.cross(&v.lin),
        };
    }
    y.as_mut_slice().fill(0.0);
    let n = model.dof();
    let ys = y.as_mut_slice();
    let nb = model.nbodies();
    ws.mark.iter_mut().for_each(|m| *m = usize::MAX);
    let mut row = [0.0; PARAMS_PER_BODY];
    // for each joint j, its axis carried out to every body k it supports
    for j in 0..nb {
        let bj = &model.bodies[j];
        let (r, mult) = (bj.coord, bj.multiplier);
        for k in j..nb {
            if k == j {
                ws.sm[j] = bj.subspace();
            } else {
                match model.bodies[k].parent {
                    Some(p) if ws.mark[p] == j => {
                        ws.sm[k] = ws.xp[k].inv_act_motion(&ws.sm[p]);
                    }
                    _ => continue,
                }
            }
            ws.mark[k] = j;
            dynamics_row(&ws.sm[k], &ws.kin[k], &mut row);
            let base = PARAMS_PER_BODY * k * n + r;
            for (c, v) in row.iter().enumerate() {
                ys[base + c * n] += mult * v;
            }
        }
    }
    joint_columns(model, qd, JointRows::Torque(qdd), y);
}

/// The velocity pass of the momentum form: per body its velocity (`ws.v`) and gravity in its
/// axes (`ws.gb`).
fn momentum_pass(model: &Model, ws: &mut Workspace, q: &[f64], qd: &[f64]) {
    update_local_poses(model, ws, q);
    expand(model, qd, &mut ws.qdb);
    for (i, b) in model.bodies.iter().enumerate() {
        ws.v[i] = velocity_step(ws, i, b).0;
        // gravity in body axes, carried down the tree (no world poses needed)
        let gp = b.parent.map(|p| ws.gb[p]).unwrap_or(model.gravity);
        ws.gb[i] = ws.xp[i].rot.tr_mul(&gp);
    }
}

/// Calls `f(j, k, ws)` for every body `k` and every joint `j` that supports it (`k` itself
/// included), with `ws.sm[k]` = joint `j`'s axis `S_j` and `ws.sm2[k]` = its rate
/// `Ṡ_j = v_j ×ₘ S_j` (the axis turns with its body), both carried out to body `k`'s frame. One
/// pass per joint over the bodies after it: O(n²) motion transforms.
#[inline]
fn for_each_support_pair(
    model: &Model,
    ws: &mut Workspace,
    mut f: impl FnMut(usize, usize, &Workspace),
) {
    let nb = model.nbodies();
    ws.mark.iter_mut().for_each(|m| *m = usize::MAX);
    for j in 0..nb {
        let s = model.bodies[j].subspace();
        ws.sm[j] = s;
        ws.sm2[j] = ws.v[j].cross_motion(&s);
        ws.mark[j] = j;
        f(j, j, ws);
        for k in (j + 1)..nb {
            match model.bodies[k].parent {
                Some(p) if ws.mark[p] == j => {
                    ws.sm[k] = ws.xp[k].inv_act_motion(&ws.sm[p]);
                    ws.sm2[k] = ws.xp[k].inv_act_motion(&ws.sm2[p]);
                    ws.mark[k] = j;
                    f(j, k, ws);
                }
                _ => {}
            }
        }
    }
}

/// Which regressor the joint (friction and armature) columns are written for.
#[derive(Clone, Copy, Debug)]
enum JointRows<'a> {
    /// `Y·π = τ`: friction `+fv·q̇ + fc·tanh(q̇/ε)`, armature `ia·q̈`.
    Torque(&'a [f64]),
    /// `Y_p·π = p`: no friction, armature momentum `ia·q̇`.
    Momentum,
    /// `Y_β·π = β`: friction `−fv·q̇ − fc·tanh(q̇/ε)`, no armature term.
    Beta,
}

/// Friction and armature columns of one of the regressors (slots from [`Model::layout`]).
fn joint_columns(model: &Model, qd: &[f64], rows: JointRows, y: &mut DMatrix<f64>) {
    let layout = model.layout();
    let sign = match rows {
        JointRows::Torque(_) => 1.0,
        JointRows::Momentum => 0.0,
        JointRows::Beta => -1.0,
    };
    for k in 0..model.dof() {
        if sign != 0.0 {
            for (slot, term) in layout.joint_friction(k).zip(layout.friction_terms()) {
                y[(k, slot)] = sign
                    * friction_basis(
                        *term,
                        qd[k],
                        model.coulomb_smoothing,
                        model.coords[k].extra_friction.stribeck_velocity,
                    );
            }
        }
        if let Some(slot) = layout.armature(k) {
            y[(k, slot)] = match rows {
                JointRows::Torque(qdd) => qdd[k],
                JointRows::Momentum => qd[k],
                JointRows::Beta => 0.0,
            };
        }
    }
}

/// The momentum form of the regressor: `Y_p·π = M(q)q̇` (generalized momentum) and
/// `Y_β·π = C(q,q̇)ᵀq̇ − g(q) − τ_f(q̇)`, so that `Y·π = d/dt(Y_p·π) − Y_β·π` along any motion.
/// Needs no acceleration: this is what lets the observer estimator filter its model side exactly
/// like the disturbance observer (design.md, step 4). Both outputs are `dof × nparams`.
pub fn momentum_regressors(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    yp: &mut DMatrix<f64>,
    ybeta: &mut DMatrix<f64>,
) {
    check_len(model, q, "momentum_regressors q");
    check_len(model, qd, "momentum_regressors qd");
    check_out(model, yp, "momentum_regressors yp");
    check_out(model, ybeta, "momentum_regressors ybeta");
    momentum_pass(model, ws, q, qd);
    yp.as_mut_slice().fill(0.0);
    ybeta.as_mut_slice().fill(0.0);
    let n = model.dof();
    let (yps, ybs) = (yp.as_mut_slice(), ybeta.as_mut_slice());
    let (mut rp, mut rb) = ([0.0; PARAMS_PER_BODY], [0.0; PARAMS_PER_BODY]);
    for_each_support_pair(model, ws, |j, k, ws| {
        let bj = &model.bodies[j];
        momentum_rows(&ws.sm[k], &ws.sm2[k], &ws.v[k], &ws.gb[k], &mut rp, &mut rb);
        let base = PARAMS_PER_BODY * k * n + bj.coord;
        for c in 0..PARAMS_PER_BODY {
            yps[base + c * n] += bj.multiplier * rp[c];
            ybs[base + c * n] += bj.multiplier * rb[c];
        }
    });
    joint_columns(model, qd, JointRows::Momentum, yp);
    joint_columns(model, qd, JointRows::Beta, ybeta);
}

/// Which joint parameter a θ entry (or the fixed offset) touches.
#[derive(Clone, Copy, Debug, PartialEq)]
enum JointParam {
    Friction(FrictionTerm),
    Armature,
}

/// [`PartOut::col`] of a part of the offset `b` (not a θ column).
const OFFSET: usize = usize::MAX;

/// [`Store::place`] of a part of the offset `b`.
const OFFSET_PLACE: u32 = u32::MAX;

/// One value a pair writes: part `part` at `place`.
#[derive(Clone, Copy, Debug)]
struct Store {
    part: u32,
    place: u32,
}

/// Values a pair of a unit-rows body writes, many at once: its body rows `c..c + len` at the
/// places `place + i·stride` (a row layout's places of a body's θ columns are mostly
/// consecutive, stride 1; the column-major ones `dof` apart).
#[derive(Clone, Copy, Debug)]
struct Run {
    c: usize,
    len: usize,
    place: usize,
    stride: usize,
}

impl Run {
    /// `op(dst[place + i·stride], src[c + i])` for each i.
    #[inline(always)]
    fn apply(&self, dst: &mut [f64], src: &[f64; PARAMS_PER_BODY], op: impl Fn(&mut f64, f64)) {
        if self.len == 1 {
            // a lone value (a base map's unit entries are mostly scattered): no slices
            op(&mut dst[self.place], src[self.c]);
            return;
        }
        let src = &src[self.c..self.c + self.len];
        if self.stride == 1 {
            for (d, &x) in dst[self.place..self.place + self.len].iter_mut().zip(src) {
                op(d, x);
            }
        } else {
            let dst = dst[self.place..].iter_mut().step_by(self.stride);
            for (d, &x) in dst.zip(src) {
                op(d, x);
            }
        }
    }
}

/// `*d += x`, or, where `d` is known to be the reset `+0` (its first write), `*d = x + 0`: the
/// same bits (`0 + x` is `x + 0`, a −0 made +0 either way) without reading `d` or resetting
/// it first.
#[inline(always)]
fn accumulate(first: bool, d: &mut f64, x: f64) {
    if first {
        *d = x + 0.0;
    } else {
        *d += x;
    }
}

/// What the inner loop of [`MappedMomentumRegressors`] needs of one part, in one place: where
/// its values go, and its non-zero coefficients `(k, c)` over the body's 10 parameters (the
/// first inline, as the one a part of the inertial or a subset map has), with which its value
/// is `Σ c·row_k` from the body's 10 rows.
#[derive(Clone, Copy, Debug)]
struct PartOut {
    /// `t·dof` for θ column `t` (plus the row: the column-major index), or [`OFFSET`].
    col: usize,
    first: (usize, f64),
    /// The further coefficients: a range of `MappedMomentumRegressors::coefs`.
    rest: (usize, usize),
}

/// The momentum-form regressors already multiplied by a parameter map `π = A·θ + b`:
/// `Y_p·A`, `Y_p·b`, `Y_β·A`, `Y_β·b` (what [`ParamMap::apply`] makes of
/// [`momentum_regressors`]), without forming the `dof × nparams` matrices.
///
/// Any `A` column's inertial part on a body is one rigid inertia `I_c` (the 10 parameters are
/// linear in the inertia), so each body contributes one momentum wrench `I_c·v` and one gravity
/// wrench `I_c·(g, 0)` per θ entry that touches it: the masses map is one column per body instead
/// of ten, the full inertial map ten. Built once per (model, map) with
/// [`MappedMomentumRegressors::new`]; [`MappedMomentumRegressors::compute`] allocates nothing.
///
/// # Example
/// ```
/// use sensorless::model::Model;
/// use sensorless::dynamics::{momentum_regressors, MappedMomentumRegressors, ParamMap, Workspace};
/// use nalgebra::DMatrix;
/// let model = Model::from_urdf_file("robots/ur5.urdf", &Default::default()).unwrap();
/// let map = ParamMap::masses(&model);
/// let mut ws = Workspace::new(&model);
/// let (n, p) = (model.dof(), map.len());
/// let (q, qd) = ([0.1, -0.4, 0.8, 0.2, -0.3, 0.5], [0.3, 0.2, -0.1, 0.4, 0.5, -0.6]);
/// let mut mapped = MappedMomentumRegressors::new(&model, &map);
/// let (mut yp, mut yb) = (DMatrix::zeros(n, p), DMatrix::zeros(n, p));
/// let (mut yp0, mut yb0) = (vec![0.0; n], vec![0.0; n]);
/// mapped.compute(&model, &mut ws, &q, &qd, &mut yp, &mut yp0, &mut yb, &mut yb0);
/// // the same as the full regressors times the map
/// let (mut fp, mut fb) = (DMatrix::zeros(n, model.nparams()), DMatrix::zeros(n, model.nparams()));
/// momentum_regressors(&model, &mut ws, &q, &qd, &mut fp, &mut fb);
/// let (mut ap, mut ap0) = (DMatrix::zeros(n, p), vec![0.0; n]);
/// map.apply(&fp, &mut ap, &mut ap0);
/// assert!((&yp - &ap).abs().max() < 1e-12);
/// ```
#[derive(Clone, Debug)]
pub struct MappedMomentumRegressors {
    ntheta: usize,
    nparams: usize,
    /// Inertial parts, grouped by body: `(θ column or None for the offset b, inertia)`.
    parts: Vec<(Option<usize>, SpatialInertia)>,
    /// Per body: the range of its parts.
    ranges: Vec<(usize, usize)>,
    /// Joint parts: `(θ column or None, coordinate, which, coefficient)`.
    joints: Vec<(Option<usize>, usize, JointParam, f64)>,
    /// Per part: where its values go and, where a body has many parts, how they are combined
    /// from the body's 10 rows.
    outs: Vec<PartOut>,
    /// The coefficients after each part's first (ranges `PartOut::rest`).
    coefs: Vec<(usize, f64)>,
    /// Per body: whether its parts are combined from the 10 rows (many parts, e.g. the inertial
    /// map) rather than from one wrench per part (few parts, e.g. the masses map).
    by_rows: Vec<bool>,
    /// Per part: momentum and gravity wrenches at the current state.
    h: Vec<Force>,
    g: Vec<Force>,
    /// The (joint, body) pairs in [`for_each_support_pair`]'s order, found once here rather
    /// than by scanning the bodies after each joint at every call.
    pairs: Vec<Pair>,
    /// Per body: its joint's axis `S` in its own frame.
    axes: Vec<Motion>,
    /// Whether every body's multiplier is 1 (no mimic follower scales its rows): `1·x` is `x`,
    /// so the products are then skipped, the same bits.
    unit_mult: bool,
    /// Where the column-major `dof × len` outputs of [`Self::compute`] take each value; its
    /// `reset` list is the entries that can be non-zero, the row sparsity
    /// [`Self::compute_sparse`] zeroes instead of the whole.
    col_major: MappedLayout,
}

/// A (joint `j`, body `k`) pair of [`MappedMomentumRegressors`]: joint j supports body k.
#[derive(Clone, Copy, Debug)]
struct Pair {
    k: usize,
    /// Body k's parent, whose carried axis k's is transformed from (`None` when `k == j`).
    from: Option<usize>,
    /// Joint j's coordinate (the output row) and multiplier.
    row: usize,
    mult: f64,
    /// Whether body k's parts are combined from its rows (`by_rows`), and whether each is one
    /// of the body's 10 parameters with coefficient 1 into a θ column (the inertial map, the
    /// base map's independent entries), whose values are then the rows' entries themselves.
    by_rows: bool,
    unit_rows: bool,
}

/// Where [`MappedMomentumRegressors`] puts its values in an output: per pair the parts it
/// stores and their places, the joint parameters' places, and the entries reset first. The
/// column-major `dof × len` matrices are one layout; [`MappedMomentumRegressors::row_layout`]
/// makes others (each row's chosen θ columns contiguous).
#[derive(Clone, Debug, Default)]
pub struct MappedLayout {
    /// Per pair: its range of `stores`, and (a unit-rows body's) of `runs`.
    pair_stores: Vec<(usize, usize)>,
    pair_runs: Vec<(usize, usize)>,
    /// A unit-rows body's stores, as runs.
    runs: Vec<Run>,
    /// What each pair writes; a place [`OFFSET_PLACE`] is `Y·b`'s entry of the pair's row.
    stores: Vec<Store>,
    /// Per entry of `MappedMomentumRegressors::joints`: its place, [`OFFSET`], or `None` when
    /// the layout does not hold it.
    joints: Vec<Option<usize>>,
    /// Entries of an output.
    len: usize,
    /// The entries that can be non-zero (sorted): what the sparse reset zeroes.
    reset: Vec<usize>,
    /// Whether no place is written by two pairs (no mimic follower shares a row, no θ column
    /// spans bodies): each pair's write is then the entry's first, made without a reset, and
    /// only `rest` is reset.
    unique: bool,
    /// With `unique`: the places no pair writes (the joint parameters', and the ones nothing
    /// can touch), what is reset.
    rest: Vec<usize>,
    /// Per row: its range of places (a row layout; empty for the column-major one).
    rows: Vec<(usize, usize)>,
}

impl MappedLayout {
    /// Entries of each output (`Y_p·A`, `Y_β·A`) in this layout.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the outputs have no entry.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The places of row `r`'s entries (a [`MappedMomentumRegressors::row_layout`]'s).
    pub fn row(&self, r: usize) -> std::ops::Range<usize> {
        let (a, b) = self.rows[r];
        a..b
    }
}

impl MappedMomentumRegressors {
    /// Prepares the products for `map` on `model` (the model the map was built from).
    ///
    /// # Panics
    /// If the map's size is not the model's `nparams()` (a programming error).
    pub fn new(model: &Model, map: &ParamMap) -> Self {
        let nin = PARAMS_PER_BODY * model.nbodies();
        let np = model.nparams();
        assert_eq!(
            map.offset.len(),
            np,
            "MappedMomentumRegressors: the map is for {} parameters, the model has {np}",
            map.offset.len()
        );
        let layout = model.layout();
        let joint_of = |i: usize| -> (usize, JointParam) {
            match layout.slot(i) {
                Slot::Friction { joint, term } => (joint, JointParam::Friction(term)),
                Slot::Armature { joint } => (joint, JointParam::Armature),
                Slot::Inertial { .. } => unreachable!("joint_of: an inertial slot"),
            }
        };
        let mut per_body: Vec<Vec<(Option<usize>, [f64; PARAMS_PER_BODY])>> =
            vec![Vec::new(); model.nbodies()];
        let mut joints = Vec::new();
        let mut add = |target: Option<usize>, i: usize, c: f64| {
            if i < nin {
                let (b, k) = (i / PARAMS_PER_BODY, i % PARAMS_PER_BODY);
                let list = &mut per_body[b];
                match list.iter_mut().find(|(t, _)| *t == target) {
                    Some((_, coef)) => coef[k] += c,
                    None => {
                        let mut coef = [0.0; PARAMS_PER_BODY];
                        coef[k] = c;
                        list.push((target, coef));
                    }
                }
            } else {
                let (k, w) = joint_of(i);
                joints.push((target, k, w, c));
            }
        };
        for (j, col) in map.columns.iter().enumerate() {
            for &(i, c) in col {
                add(Some(j), i, c);
            }
        }
        for (i, &b) in map.offset.iter().enumerate() {
            if b != 0.0 {
                add(None, i, b);
            }
        }
        let n = model.dof();
        let mut parts = Vec::new();
        let mut ranges = Vec::with_capacity(model.nbodies());
        let (mut outs, mut coefs, mut by_rows) = (Vec::new(), Vec::new(), Vec::new());
        for list in per_body {
            let start = parts.len();
            // one wrench per part costs two 6-dots per (joint, body) pair; ten rows cost about
            // as much as four parts
            by_rows.push(list.len() > 3);
            for (t, coef) in list {
                parts.push((t, SpatialInertia::from_params(&coef)));
                let mut nonzero = coef
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| **c != 0.0)
                    .map(|(k, c)| (k, *c));
                // none (all cancelled): 0·row_0, the empty sum's 0
                let first = nonzero.next().unwrap_or((0, 0.0));
                let c0 = coefs.len();
                coefs.extend(nonzero);
                outs.push(PartOut {
                    col: t.map_or(OFFSET, |t| t * n),
                    first,
                    rest: (c0, coefs.len()),
                });
            }
            ranges.push((start, parts.len()));
        }
        let unit_rows: Vec<bool> = ranges
            .iter()
            .map(|&(s, e)| {
                outs[s..e]
                    .iter()
                    .all(|o| o.col != OFFSET && o.first.1 == 1.0 && o.rest.0 == o.rest.1)
            })
            .collect();
        let np_parts = parts.len();
        // the pairs of for_each_support_pair, in its order (the order the sums are formed in)
        let nb = model.nbodies();
        let mut pairs = Vec::new();
        let mut mark = vec![usize::MAX; nb];
        for j in 0..nb {
            mark[j] = j;
            let pair = |k: usize, from: Option<usize>| Pair {
                k,
                from,
                row: model.bodies[j].coord,
                mult: model.bodies[j].multiplier,
                by_rows: by_rows[k],
                unit_rows: by_rows[k] && unit_rows[k],
            };
            pairs.push(pair(j, None));
            for k in (j + 1)..nb {
                if let Some(p) = model.bodies[k].parent.filter(|&p| mark[p] == j) {
                    mark[k] = j;
                    pairs.push(pair(k, Some(p)));
                }
            }
        }
        let mut mapped = Self {
            ntheta: map.len(),
            nparams: np,
            parts,
            ranges,
            outs,
            coefs,
            by_rows,
            joints,
            h: vec![Force::ZERO; np_parts],
            g: vec![Force::ZERO; np_parts],
            pairs,
            axes: model.bodies.iter().map(|b| b.subspace()).collect(),
            unit_mult: model.bodies.iter().all(|b| b.multiplier == 1.0),
            col_major: MappedLayout::default(),
        };
        // column-major `dof × len`: θ column t of row r at t·dof + r
        mapped.col_major = mapped.layout(n * map.len(), Vec::new(), |r, t| Some(t * n + r));
        mapped
    }

    /// The layout that puts row `r`'s value of θ column `t` at `place(r, t)` (`None`: not
    /// kept), `len` entries, with the row ranges `rows`.
    fn layout(
        &self,
        len: usize,
        rows: Vec<(usize, usize)>,
        place: impl Fn(usize, usize) -> Option<usize>,
    ) -> MappedLayout {
        assert!(
            len < OFFSET_PLACE as usize,
            "MappedMomentumRegressors: outputs too large"
        );
        let (mut pair_stores, mut stores) = (Vec::with_capacity(self.pairs.len()), Vec::new());
        let (mut pair_runs, mut runs) = (Vec::with_capacity(self.pairs.len()), Vec::<Run>::new());
        let mut reset = Vec::new();
        for pair in &self.pairs {
            let (s, e) = self.ranges[pair.k];
            let start = stores.len();
            for part in s..e {
                let at = match self.parts[part].0 {
                    None => OFFSET_PLACE,
                    Some(t) => match place(pair.row, t) {
                        Some(i) => {
                            reset.push(i);
                            i as u32
                        }
                        None => continue,
                    },
                };
                stores.push(Store {
                    part: part as u32,
                    place: at,
                });
            }
            pair_stores.push((start, stores.len()));
            let first_run = runs.len();
            if pair.unit_rows {
                // each store a run of one, joined to the last when it continues it
                for st in &stores[start..] {
                    let (c, place) = (self.outs[st.part as usize].first.0, st.place as usize);
                    match runs[first_run..].last_mut() {
                        Some(r) if r.c + r.len == c && place > r.place => {
                            if r.len == 1 {
                                r.stride = place - r.place;
                            }
                            if r.place + r.len * r.stride == place {
                                r.len += 1;
                                continue;
                            }
                        }
                        _ => {}
                    }
                    runs.push(Run {
                        c,
                        len: 1,
                        place,
                        stride: 1,
                    });
                }
            }
            pair_runs.push((first_run, runs.len()));
        }
        let joints = self
            .joints
            .iter()
            .map(|&(t, k, _, _)| match t {
                None => Some(OFFSET),
                Some(t) => place(k, t),
            })
            .collect::<Vec<_>>();
        let mut by_pairs = reset.clone();
        by_pairs.sort_unstable();
        let unique = by_pairs.windows(2).all(|w| w[0] != w[1]);
        reset.extend(joints.iter().flatten().filter(|&&i| i != OFFSET));
        reset.sort_unstable();
        reset.dedup();
        // in a row layout every place is reset (a column nothing touches stays zero); in the
        // column-major one the entries that can be non-zero
        let all: Vec<usize> = if rows.is_empty() {
            reset.clone()
        } else {
            (0..len).collect()
        };
        let rest = all
            .into_iter()
            .filter(|i| by_pairs.binary_search(i).is_err())
            .collect();
        MappedLayout {
            pair_stores,
            pair_runs,
            runs,
            stores,
            joints,
            len,
            reset,
            unique,
            rest,
            rows,
        }
    }

    /// A layout of the outputs of [`Self::compute_rows`] by rows: row `r`'s values of the θ
    /// columns `columns[r]` (any order, each once) contiguous, in that order, rows one after
    /// the other; the other columns are not kept (what a caller that knows them to be zero
    /// leaves out). Entries a row cannot touch are zero.
    ///
    /// # Panics
    /// If `columns` does not have one list per row or names a column twice in a row.
    pub fn row_layout(&self, model: &Model, columns: &[Vec<usize>]) -> MappedLayout {
        let n = model.dof();
        assert_eq!(columns.len(), n, "row_layout: one column list per row");
        let mut at = vec![vec![None; self.ntheta]; n];
        let mut rows = Vec::with_capacity(n);
        let mut len = 0;
        for (r, cols) in columns.iter().enumerate() {
            for (i, &t) in cols.iter().enumerate() {
                assert!(
                    at[r][t].is_none(),
                    "row_layout: column {t} twice in row {r}"
                );
                at[r][t] = Some(len + i);
            }
            rows.push((len, len + cols.len()));
            len += cols.len();
        }
        self.layout(len, rows, |r, t| at[r][t])
    }

    /// Number of θ entries (columns of the outputs).
    pub fn len(&self) -> usize {
        self.ntheta
    }

    /// Whether the map adapts nothing.
    pub fn is_empty(&self) -> bool {
        self.ntheta == 0
    }

    /// `Y_p·A` (`dof × len`), `Y_p·b` (`dof`), `Y_β·A`, `Y_β·b` at `(q, q̇)`: the momentum form of
    /// [`momentum_regressors`] multiplied by the map, so that `p = Y_p·A·θ + Y_p·b` and
    /// `β = Y_β·A·θ + Y_β·b`. No allocation.
    ///
    /// # Panics
    /// If a size differs from `dof`/`len` or the model is not the one of [`Self::new`]
    /// (programming errors).
    pub fn compute(
        &mut self,
        model: &Model,
        ws: &mut Workspace,
        q: &[f64],
        qd: &[f64],
        yp_theta: &mut DMatrix<f64>,
        yp_offset: &mut [f64],
        yb_theta: &mut DMatrix<f64>,
        yb_offset: &mut [f64],
    ) {
        self.check_matrices(model, yp_theta, yb_theta);
        let (ypt, ybt) = (yp_theta.as_mut_slice(), yb_theta.as_mut_slice());
        self.compute_into(model, ws, q, qd, ypt, yp_offset, ybt, yb_offset, false);
    }

    /// [`Self::compute`] for outputs whose entries outside the row sparsity are already zero
    /// (matrices that start zero and are written by nothing else, such as a row-by-row caller's
    /// reused buffers): only the entries that can be non-zero (joint j's row over the θ
    /// entries of the bodies j supports, and j's own joint parameters) are reset and
    /// accumulated, not the whole `dof × len` (on a 30-joint tree with every inertial
    /// parameter, 1 710 of 10 800 entries per output). The same values as [`Self::compute`],
    /// bit for bit. No allocation.
    ///
    /// # Panics
    /// As [`Self::compute`].
    #[allow(clippy::too_many_arguments)]
    pub fn compute_sparse(
        &mut self,
        model: &Model,
        ws: &mut Workspace,
        q: &[f64],
        qd: &[f64],
        yp_theta: &mut DMatrix<f64>,
        yp_offset: &mut [f64],
        yb_theta: &mut DMatrix<f64>,
        yb_offset: &mut [f64],
    ) {
        self.check_matrices(model, yp_theta, yb_theta);
        let (ypt, ybt) = (yp_theta.as_mut_slice(), yb_theta.as_mut_slice());
        self.compute_into(model, ws, q, qd, ypt, yp_offset, ybt, yb_offset, true);
    }

    fn check_matrices(&self, model: &Model, yp_theta: &DMatrix<f64>, yb_theta: &DMatrix<f64>) {
        let n = model.dof();
        for m in [yp_theta, yb_theta] {
            assert!(
                m.nrows() == n && m.ncols() == self.ntheta,
                "MappedMomentumRegressors: outputs must be {n}x{}",
                self.ntheta
            );
        }
    }

    /// [`Self::compute`] (`sparse` false) or [`Self::compute_sparse`] (`sparse` true) into
    /// column-major `dof × len` slices: what the observer estimator's filter channels hold
    /// (`[Y·A | Y·b]`), so that it needs no copy of the outputs.
    ///
    /// # Panics
    /// As [`Self::compute`].
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn compute_into(
        &mut self,
        model: &Model,
        ws: &mut Workspace,
        q: &[f64],
        qd: &[f64],
        ypt: &mut [f64],
        yp_offset: &mut [f64],
        ybt: &mut [f64],
        yb_offset: &mut [f64],
        sparse: bool,
    ) {
        let n = model.dof();
        assert!(
            ypt.len() == n * self.ntheta && ybt.len() == n * self.ntheta,
            "MappedMomentumRegressors: outputs must have {n}x{} entries",
            self.ntheta
        );
        self.prepare(model, ws, q, qd, yp_offset, yb_offset);
        let lay = &self.col_major;
        if !sparse {
            ypt.fill(0.0);
            ybt.fill(0.0);
        } else {
            for &i in if lay.unique { &lay.rest } else { &lay.reset } {
                ypt[i] = 0.0;
                ybt[i] = 0.0;
            }
        }
        self.write(model, ws, lay, qd, ypt, yp_offset, ybt, yb_offset);
    }

    /// [`Self::compute`] into the outputs of a [`Self::row_layout`] (`layout.len()` entries
    /// each): row r's values of its chosen θ columns, in their order. The same values as
    /// [`Self::compute`]'s entries, bit for bit. No allocation.
    ///
    /// # Panics
    /// If a size differs from the layout's or `dof`, or the model is not the one of
    /// [`Self::new`] (programming errors).
    #[allow(clippy::too_many_arguments)]
    pub fn compute_rows(
        &mut self,
        model: &Model,
        ws: &mut Workspace,
        q: &[f64],
        qd: &[f64],
        layout: &MappedLayout,
        yp: &mut [f64],
        yp_offset: &mut [f64],
        yb: &mut [f64],
        yb_offset: &mut [f64],
    ) {
        assert!(
            yp.len() == layout.len
                && yb.len() == layout.len
                && layout.pair_stores.len() == self.pairs.len(),
            "MappedMomentumRegressors: outputs must have the layout's {} entries",
            layout.len
        );
        self.prepare(model, ws, q, qd, yp_offset, yb_offset);
        if layout.unique {
            for &i in &layout.rest {
                yp[i] = 0.0;
                yb[i] = 0.0;
            }
        } else {
            yp.fill(0.0);
            yb.fill(0.0);
        }
        self.write(model, ws, layout, qd, yp, yp_offset, yb, yb_offset);
    }

    /// The checks, the velocity pass, the wrenches of the bodies that are not combined from
    /// their rows, and the offsets zeroed.
    fn prepare(
        &mut self,
        model: &Model,
        ws: &mut Workspace,
        q: &[f64],
        qd: &[f64],
        yp_offset: &mut [f64],
        yb_offset: &mut [f64],
    ) {
        let n = model.dof();
        check_len(model, q, "MappedMomentumRegressors q");
        check_len(model, qd, "MappedMomentumRegressors qd");
        assert!(
            model.nparams() == self.nparams && self.ranges.len() == model.nbodies(),
            "MappedMomentumRegressors: built for another model"
        );
        assert!(
            yp_offset.len() == n && yb_offset.len() == n,
            "MappedMomentumRegressors: offsets must have {n} entries"
        );
        momentum_pass(model, ws, q, qd);
        for (k, &(s, e)) in self.ranges.iter().enumerate() {
            if self.by_rows[k] {
                continue;
            }
            let v = &ws.v[k];
            let gk = Motion::new(ws.gb[k], Vector3::zeros());
            for p in s..e {
                let inertia = &self.parts[p].1;
                self.h[p] = inertia.mul_motion(v);
                self.g[p] = inertia.mul_motion(&gk);
            }
        }
        yp_offset.fill(0.0);
        yb_offset.fill(0.0);
    }

    /// Adds every pair's values and the joint parameters' into outputs of layout `lay` (after
    /// [`Self::prepare`]): for each pair in turn, joint j's axis and its rate carried out to
    /// body k (`ws.sm`, `ws.sm2`, as [`for_each_support_pair`]), then the parts' values.
    #[allow(clippy::too_many_arguments)]
    fn write(
        &self,
        model: &Model,
        ws: &mut Workspace,
        lay: &MappedLayout,
        qd: &[f64],
        ypt: &mut [f64],
        yp_offset: &mut [f64],
        ybt: &mut [f64],
        yb_offset: &mut [f64],
    ) {
        let (outs, coefs, h, g) = (&self.outs, &self.coefs, &self.h, &self.g);
        let (mut rp, mut rb) = ([0.0; PARAMS_PER_BODY], [0.0; PARAMS_PER_BODY]);
        for (pi, (pair, &(a, b))) in self.pairs.iter().zip(&lay.pair_stores).enumerate() {
            let k = pair.k;
            let (s, sd) = match pair.from {
                None => {
                    let s = self.axes[k];
                    (s, ws.v[k].cross_motion(&s))
                }
                Some(p) => {
                    let x = &ws.xp[k];
                    (x.inv_act_motion(&ws.sm[p]), x.inv_act_motion(&ws.sm2[p]))
                }
            };
            ws.sm[k] = s;
            ws.sm2[k] = sd;
            let stores = &lay.stores[a..b];
            if stores.is_empty() {
                continue;
            }
            let (r, mult, first) = (pair.row, pair.mult, lay.unique);
            let mut put = |place: u32, vp: f64, vb: f64| {
                let (vp, vb) = (mult * vp, mult * vb);
                if place == OFFSET_PLACE {
                    yp_offset[r] += vp;
                    yb_offset[r] += vb;
                } else {
                    accumulate(first, &mut ypt[place as usize], vp);
                    accumulate(first, &mut ybt[place as usize], vb);
                }
            };
            if pair.unit_rows {
                momentum_rows(&s, &sd, &ws.v[k], &ws.gb[k], &mut rp, &mut rb);
                // `put` of `0 + 1·row_c`: the entry itself (a −0 made +0 there, and a zero
                // term leaves the sums, reset to +0, as they are: the same bits); `1·x` is x
                let (ra, rz) = lay.pair_runs[pi];
                for run in &lay.runs[ra..rz] {
                    match (self.unit_mult, first) {
                        (true, true) => {
                            run.apply(ypt, &rp, |d, x| *d = x + 0.0);
                            run.apply(ybt, &rb, |d, x| *d = x + 0.0);
                        }
                        (true, false) => {
                            run.apply(ypt, &rp, |d, x| *d += x);
                            run.apply(ybt, &rb, |d, x| *d += x);
                        }
                        _ => {
                            run.apply(ypt, &rp, |d, x| accumulate(first, d, mult * x));
                            run.apply(ybt, &rb, |d, x| accumulate(first, d, mult * x));
                        }
                    }
                }
            } else if pair.by_rows {
                momentum_rows(&s, &sd, &ws.v[k], &ws.gb[k], &mut rp, &mut rb);
                for st in stores {
                    // Σ c·row_k from zero, in the coefficients' order
                    let out = &outs[st.part as usize];
                    let (c, x) = out.first;
                    let (mut vp, mut vb) = (0.0 + x * rp[c], 0.0 + x * rb[c]);
                    for &(c, x) in &coefs[out.rest.0..out.rest.1] {
                        vp += x * rp[c];
                        vb += x * rb[c];
                    }
                    put(st.place, vp, vb);
                }
            } else {
                for st in stores {
                    let p = st.part as usize;
                    put(st.place, s.dot(&h[p]), sd.dot(&h[p]) + s.dot(&g[p]));
                }
            }
        }
        for (&(t, k, w, c), place) in self.joints.iter().zip(&lay.joints) {
            let Some(place) = *place else { continue };
            // Y_p: armature·q̇; Y_β: −fv·q̇ − fc·tanh(q̇/ε) (momentum_regressors' joint columns)
            let (vp, vb) = match w {
                JointParam::Armature => (qd[k], 0.0),
                JointParam::Friction(term) => (
                    0.0,
                    -friction_basis(
                        term,
                        qd[k],
                        model.coulomb_smoothing,
                        model.coords[k].extra_friction.stribeck_velocity,
                    ),
                ),
            };
            match t {
                Some(_) => {
                    ypt[place] += c * vp;
                    ybt[place] += c * vb;
                }
                None => {
                    yp_offset[k] += c * vp;
                    yb_offset[k] += c * vb;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::BuildOptions;

    /// The 3-DOF arm with friction and Drake armature shared with the integration tests.
    const ARMATURE_URDF: &str = include_str!("../../tests/fixtures/armature_arm.urdf");

    fn models() -> Vec<Model> {
        let root = env!("CARGO_MANIFEST_DIR");
        let panda = format!("{root}/tests/fixtures/reference/urdf/panda.urdf");
        let mut v = vec![
            Model::from_urdf_file(&format!("{root}/robots/ur5.urdf"), &Default::default()).unwrap(),
            Model::from_urdf_file(
                &format!("{root}/robots/scara_rrpr.urdf"),
                &Default::default(),
            )
            .unwrap(),
            // free fingers: a mimic follower
            Model::from_urdf_file(&panda, &Default::default()).unwrap(),
        ];
        for friction in [true, false] {
            let opts = BuildOptions {
                friction,
                ..Default::default()
            };
            v.push(Model::from_urdf_str(ARMATURE_URDF, "armature_arm.urdf", &opts).unwrap());
        }
        v
    }

    fn maps(model: &Model) -> Vec<(&'static str, ParamMap)> {
        let mut v = vec![
            ("masses", ParamMap::masses(model)),
            ("inertial", ParamMap::inertial(model)),
            ("base", ParamMap::base(model, 7)),
        ];
        if model.friction {
            v.push(("friction", ParamMap::friction(model)));
            v.push((
                "masses,friction",
                ParamMap::combine(model, &[ParamMap::masses(model), ParamMap::friction(model)]),
            ));
        }
        let names = model.param_names();
        let picked: Vec<&str> = names.iter().rev().step_by(3).map(|s| s.as_str()).collect();
        v.push(("subset", ParamMap::subset(model, &picked).unwrap()));
        v
    }

    #[test]
    fn mapped_momentum_regressors_equal_the_map_applied_to_the_full_ones() {
        for model in models() {
            let n = model.dof();
            let np = model.nparams();
            let mut ws = Workspace::new(&model);
            let (mut fp, mut fb) = (DMatrix::zeros(n, np), DMatrix::zeros(n, np));
            for (name, map) in maps(&model) {
                let p = map.len();
                let mut mapped = MappedMomentumRegressors::new(&model, &map);
                let (mut yp, mut yb) = (DMatrix::zeros(n, p), DMatrix::zeros(n, p));
                let (mut yp0, mut yb0) = (vec![0.0; n], vec![0.0; n]);
                let (mut ap, mut ab) = (DMatrix::zeros(n, p), DMatrix::zeros(n, p));
                let (mut ap0, mut ab0) = (vec![0.0; n], vec![0.0; n]);
                for s in 0..4 {
                    let q: Vec<f64> = (0..n).map(|i| 0.1 * ((i + s) as f64 * 1.3).sin()).collect();
                    let qd: Vec<f64> = (0..n)
                        .map(|i| 0.7 * ((i * 2 + s) as f64 * 0.9).cos())
                        .collect();
                    mapped.compute(
                        &model, &mut ws, &q, &qd, &mut yp, &mut yp0, &mut yb, &mut yb0,
                    );
                    momentum_regressors(&model, &mut ws, &q, &qd, &mut fp, &mut fb);
                    map.apply(&fp, &mut ap, &mut ap0);
                    map.apply(&fb, &mut ab, &mut ab0);
                    let scale = 1.0 + fp.abs().max().max(fb.abs().max());
                    let err = (&yp - &ap).abs().max().max((&yb - &ab).abs().max()).max(
                        yp0.iter()
                            .zip(&ap0)
                            .chain(yb0.iter().zip(&ab0))
                            .map(|(a, b)| (a - b).abs())
                            .fold(0.0, f64::max),
                    );
                    assert!(
                        err <= 1e-12 * scale,
                        "{} / {name}: mapped regressors differ by {err:e}",
                        model.name
                    );
                }
            }
        }
    }

    /// The row-sparse form resets only the entries that can be non-zero: on buffers reused from
    /// state to state (zero at first, written by nothing else) it gives what the dense form
    /// gives, bit for bit, on every model and map (a mimic follower's rows and joint
    /// parameters included); an entry it does not list stays zero in the dense form.
    #[test]
    fn sparse_mapped_regressors_are_the_dense_ones_bit_for_bit() {
        for model in models() {
            let n = model.dof();
            let mut ws = Workspace::new(&model);
            for (name, map) in maps(&model) {
                let p = map.len();
                let mut mapped = MappedMomentumRegressors::new(&model, &map);
                let (mut yp, mut yb) = (DMatrix::zeros(n, p), DMatrix::zeros(n, p));
                let (mut sp, mut sb) = (DMatrix::zeros(n, p), DMatrix::zeros(n, p));
                let (mut yp0, mut yb0) = (vec![0.0; n], vec![0.0; n]);
                let (mut sp0, mut sb0) = (vec![1.0; n], vec![-1.0; n]);
                for s in 0..5 {
                    let q: Vec<f64> = (0..n).map(|i| 0.4 * ((i + s) as f64 * 1.3).sin()).collect();
                    let qd: Vec<f64> = (0..n)
                        .map(|i| 0.7 * ((i * 2 + s) as f64 * 0.9).cos())
                        .collect();
                    mapped.compute(
                        &model, &mut ws, &q, &qd, &mut yp, &mut yp0, &mut yb, &mut yb0,
                    );
                    mapped.compute_sparse(
                        &model, &mut ws, &q, &qd, &mut sp, &mut sp0, &mut sb, &mut sb0,
                    );
                    let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                    assert_eq!(
                        bits(yp.as_slice()),
                        bits(sp.as_slice()),
                        "{}/{name} Y_p",
                        model.name
                    );
                    assert_eq!(
                        bits(yb.as_slice()),
                        bits(sb.as_slice()),
                        "{}/{name} Y_β",
                        model.name
                    );
                    assert_eq!(bits(&yp0), bits(&sp0), "{}/{name} Y_p·b", model.name);
                    assert_eq!(bits(&yb0), bits(&sb0), "{}/{name} Y_β·b", model.name);
                }
                for (i, v) in yp.iter().chain(yb.iter()).enumerate() {
                    if *v != 0.0 {
                        assert!(
                            mapped.col_major.reset.binary_search(&(i % (n * p))).is_ok(),
                            "{}/{name}: entry {i} not listed",
                            model.name
                        );
                    }
                }
            }
        }
    }

    /// A row layout holds, bit for bit, the dense outputs' entries of the columns it names, in
    /// its order: every model and map, each row's columns a shuffled subset (columns a row
    /// cannot touch included, kept zero), the layout reused from state to state.
    #[test]
    fn row_layout_holds_the_dense_entries_bit_for_bit() {
        for model in models() {
            let n = model.dof();
            let mut ws = Workspace::new(&model);
            for (name, map) in maps(&model) {
                let p = map.len();
                let mut mapped = MappedMomentumRegressors::new(&model, &map);
                let mut rng = crate::dynamics::params::SplitMix(5 + p as u64);
                let columns: Vec<Vec<usize>> = (0..n)
                    .map(|_| {
                        let mut c: Vec<usize> =
                            (0..p).filter(|_| rng.uniform(0.0, 1.0) < 0.7).collect();
                        for i in (1..c.len()).rev() {
                            c.swap(
                                i,
                                (rng.uniform(0.0, 1.0) * (i + 1) as f64) as usize % (i + 1),
                            );
                        }
                        c
                    })
                    .collect();
                let layout = mapped.row_layout(&model, &columns);
                let (mut yp, mut yb) = (DMatrix::zeros(n, p), DMatrix::zeros(n, p));
                let (mut yp0, mut yb0) = (vec![0.0; n], vec![0.0; n]);
                let (mut rp, mut rb) = (vec![1.0; layout.len()], vec![-1.0; layout.len()]);
                let (mut rp0, mut rb0) = (vec![1.0; n], vec![-1.0; n]);
                for s in 0..4 {
                    let q: Vec<f64> = (0..n).map(|i| 0.4 * ((i + s) as f64 * 1.3).sin()).collect();
                    let qd: Vec<f64> = (0..n)
                        .map(|i| 0.7 * ((i * 2 + s) as f64 * 0.9).cos())
                        .collect();
                    mapped.compute(
                        &model, &mut ws, &q, &qd, &mut yp, &mut yp0, &mut yb, &mut yb0,
                    );
                    mapped.compute_rows(
                        &model, &mut ws, &q, &qd, &layout, &mut rp, &mut rp0, &mut rb, &mut rb0,
                    );
                    for (r, cols) in columns.iter().enumerate() {
                        let at = layout.row(r);
                        assert_eq!(at.len(), cols.len());
                        for (i, &c) in at.zip(cols) {
                            let what = format!("{}/{name} ({r}, {c})", model.name);
                            assert_eq!(yp[(r, c)].to_bits(), rp[i].to_bits(), "Y_p {what}");
                            assert_eq!(yb[(r, c)].to_bits(), rb[i].to_bits(), "Y_β {what}");
                        }
                    }
                    let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&yp0), bits(&rp0), "{}/{name} Y_p·b", model.name);
                    assert_eq!(bits(&yb0), bits(&rb0), "{}/{name} Y_β·b", model.name);
                }
            }
        }
    }
}
