//! Spatial (6-D) algebra on stack types.
//!
//! Conventions, fixed once for the whole crate:
//! - A [`Motion`] (twist, spatial velocity or acceleration) and a [`Force`] (wrench) are pairs of
//!   `Vector3` with named fields `lin` and `ang`, both expressed at the origin of a frame, in that
//!   frame's axes. Flattened (Jacobian rows, wrench outputs, body regressor rows) the order is
//!   **`[linear; angular]`**, as Pinocchio and force/torque sensors do.
//! - A [`Transform`] is a **pose**: `parent_from_child` maps child coordinates to parent
//!   coordinates, `x_parent = rot · x_child + trans`. Featherstone's `Xup` (parent → child
//!   coordinate transform of motions) is its inverse action, [`Transform::inv_act_motion`].
//! - A [`SpatialInertia`] is `(m, h = m·c, I_o)`, `I_o` the rotational inertia about the frame
//!   origin (not the centre of mass), so that it is linear in the 10 inertial parameters.
//!
//! No 6×6 matrix is formed anywhere: every operation is a handful of 3-vector and 3×3 products.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// The skew-symmetric matrix `S(v)` with `S(v)·x = v × x`.
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// `(v·v)·1 − v·vᵀ = S(v)ᵀS(v)`: the parallel-axis term (times a mass) of a point at `v`.
#[inline]
pub fn parallel_axis(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::from_diagonal_element(v.norm_squared()) - v * v.transpose()
}

/// A spatial motion vector (twist, velocity or acceleration) at a frame origin, in its axes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    /// Linear part: velocity of the body point at the frame origin (m/s, or m/s² for accelerations).
    pub lin: Vector3<f64>,
    /// Angular part (rad/s, rad/s²).
    pub ang: Vector3<f64>,
}

/// A spatial force (wrench) at a frame origin, in its axes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Force {
    /// Force (N).
    pub lin: Vector3<f64>,
    /// Moment about the frame origin (N m).
    pub ang: Vector3<f64>,
}

impl Motion {
    /// The zero motion.
    pub const ZERO: Motion = Motion {
        lin: Vector3::new(0.0, 0.0, 0.0),
        ang: Vector3::new(0.0, 0.0, 0.0),
    };

    /// Builds a motion from its linear and angular parts.
    #[inline]
    pub fn new(lin: Vector3<f64>, ang: Vector3<f64>) -> Self {
        Self { lin, ang }
    }

    /// `self ×ₘ m` (Featherstone's crm): the derivative of a motion `m` fixed in a body moving with
    /// velocity `self`.
    #[inline]
    pub fn cross_motion(&self, m: &Motion) -> Motion {
        Motion {
            lin: self.ang.cross(&m.lin) + self.lin.cross(&m.ang),
            ang: self.ang.cross(&m.ang),
        }
    }

    /// `self ×* f` (Featherstone's crf = −crmᵀ): the derivative of a force `f` fixed in a body
    /// moving with velocity `self`.
    #[inline]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            lin: self.ang.cross(&f.lin),
            ang: self.ang.cross(&f.ang) + self.lin.cross(&f.lin),
        }
    }

    /// The scaled motion `self · s`.
    #[inline]
    pub fn scale(&self, s: f64) -> Motion {
        Motion {
            lin: self.lin * s,
            ang: self.ang * s,
        }
    }

    /// `self + m`.
    #[inline]
    pub fn add(&self, m: &Motion) -> Motion {
        Motion {
            lin: self.lin + m.lin,
            ang: self.ang + m.ang,
        }
    }

    /// Power pairing `self · f` (W for a velocity and a wrench).
    #[inline]
    pub fn dot(&self, f: &Force) -> f64 {
        self.lin.dot(&f.lin) + self.ang.dot(&f.ang)
    }
}

impl Force {
    /// The zero force.
    pub const ZERO: Force = Force {
        lin: Vector3::new(0.0, 0.0, 0.0),
        ang: Vector3::new(0.0, 0.0, 0.0),
    };

    /// Builds a force from its linear (force) and angular (moment) parts.
    #[inline]
    pub fn new(lin: Vector3<f64>, ang: Vector3<f64>) -> Self {
        Self { lin, ang }
    }

    /// `self + f`.
    #[inline]
    pub fn add(&self, f: &Force) -> Force {
        Force {
            lin: self.lin + f.lin,
            ang: self.ang + f.ang,
        }
    }

    /// `self − f`.
    #[inline]
    pub fn sub(&self, f: &Force) -> Force {
        Force {
            lin: self.lin - f.lin,
            ang: self.ang - f.ang,
        }
    }

    /// The scaled force `self · s`.
    #[inline]
    pub fn scale(&self, s: f64) -> Force {
        Force {
            lin: self.lin * s,
            ang: self.ang * s,
        }
    }
}

/// A rigid transform used as a pose: `x_parent = rot · x_child + trans`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    /// Rotation, child axes → parent axes.
    pub rot: Matrix3<f64>,
    /// Position of the child origin in the parent frame.
    pub trans: Vector3<f64>,
}

impl Default for Transform {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Transform {
    /// The identity pose.
    pub const IDENTITY: Transform = Transform {
        rot: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        trans: Vector3::new(0.0, 0.0, 0.0),
    };

    /// Builds a pose from a rotation and a translation.
    #[inline]
    pub fn new(rot: Matrix3<f64>, trans: Vector3<f64>) -> Self {
        Self { rot, trans }
    }

    /// A pose from URDF `<origin xyz rpy>`: `rpy` are fixed-axis X-Y-Z angles (roll about x, then
    /// pitch about y, then yaw about z, all about the parent's axes), i.e. `R = Rz(y)·Ry(p)·Rx(r)`.
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        let rot = UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2])
            .to_rotation_matrix()
            .into_inner();
        Self {
            rot,
            trans: Vector3::new(xyz[0], xyz[1], xyz[2]),
        }
    }

    /// A pure rotation of `angle` about the unit `axis` (Rodrigues).
    #[inline]
    pub fn rotation_about(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
        let (s, c) = angle.sin_cos();
        Self::rotation_about_sin_cos(axis, s, c)
    }

    /// [`Transform::rotation_about`] from the angle's sine and cosine (for callers that have
    /// them already).
    #[inline]
    pub fn rotation_about_sin_cos(axis: &Vector3<f64>, s: f64, c: f64) -> Matrix3<f64> {
        // I + s·[a]× + (1 − c)·[a]×², with [a]×² = a·aᵀ − 1 for a unit axis: c·1 + s·[a]× +
        // (1 − c)·a·aᵀ (15 products, not the 27 of the squared skew)
        let (x, y, z) = (axis.x, axis.y, axis.z);
        let t = 1.0 - c;
        let (tx, ty, tz) = (t * x, t * y, t * z);
        let (sx, sy, sz) = (s * x, s * y, s * z);
        let (txy, txz, tyz) = (tx * y, tx * z, ty * z);
        Matrix3::new(
            tx * x + c,
            txy - sz,
            txz + sy,
            txy + sz,
            ty * y + c,
            tyz - sx,
            txz - sy,
            tyz + sx,
            tz * z + c,
        )
    }

    /// Composition `self ∘ other`: if `self` is `a_from_b` and `other` is `b_from_c`, the result is
    /// `a_from_c`.
    #[inline]
    pub fn compose(&self, other: &Transform) -> Transform {
        Transform {
            rot: self.rot * other.rot,
            trans: self.rot * other.trans + self.trans,
        }
    }

    /// The inverse pose.
    #[inline]
    pub fn inverse(&self) -> Transform {
        let rt = self.rot.transpose();
        Transform {
            rot: rt,
            trans: -(rt * self.trans),
        }
    }

    /// Maps a point from child to parent coordinates.
    #[inline]
    pub fn act_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot * p + self.trans
    }

    /// A motion at the child origin (child axes) → the same motion at the parent origin (parent axes).
    #[inline]
    pub fn act_motion(&self, m: &Motion) -> Motion {
        let ang = self.rot * m.ang;
        Motion {
            lin: self.rot * m.lin + self.trans.cross(&ang),
            ang,
        }
    }

    /// A motion at the parent origin (parent axes) → at the child origin (child axes)
    /// (Featherstone's `Xup · m`).
    #[inline]
    pub fn inv_act_motion(&self, m: &Motion) -> Motion {
        let rt = self.rot.transpose();
        Motion {
            lin: rt * (m.lin - self.trans.cross(&m.ang)),
            ang: rt * m.ang,
        }
    }

    /// A force at the child origin (child axes) → the same force at the parent origin (parent axes)
    /// (Featherstone's `Xupᵀ · f`).
    #[inline]
    pub fn act_force(&self, f: &Force) -> Force {
        let lin = self.rot * f.lin;
        Force {
            lin,
            ang: self.rot * f.ang + self.trans.cross(&lin),
        }
    }

    /// A force at the parent origin (parent axes) → at the child origin (child axes).
    #[inline]
    pub fn inv_act_force(&self, f: &Force) -> Force {
        let rt = self.rot.transpose();
        Force {
            lin: rt * f.lin,
            ang: rt * (f.ang - self.trans.cross(&f.lin)),
        }
    }

    /// The rotation as a nalgebra `Rotation3` (for users of nalgebra's geometry types).
    pub fn rotation(&self) -> Rotation3<f64> {
        Rotation3::from_matrix_unchecked(self.rot)
    }
}

/// A joint's rotation as the joint-space algorithms meet it in aligned frames: a planar rotation
/// about a coordinate axis (4 products per 3-vector), none (a prismatic joint), or any.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointRotation {
    /// No rotation.
    Identity,
    /// About `+x` by the angle whose cosine and sine these are.
    X {
        /// Cosine of the angle.
        c: f64,
        /// Sine of the angle.
        s: f64,
    },
    /// About `+y`.
    Y {
        /// Cosine of the angle.
        c: f64,
        /// Sine of the angle.
        s: f64,
    },
    /// About `+z`.
    Z {
        /// Cosine of the angle.
        c: f64,
        /// Sine of the angle.
        s: f64,
    },
    /// Any rotation matrix.
    General(Matrix3<f64>),
}

/// `v` rotated in the plane of axes `(i, j)` (about the third, `k`): `v_i' = c v_i − s v_j`,
/// `v_j' = s v_i + c v_j`.
#[inline(always)]
fn planar<const I: usize, const J: usize>(v: &[f64; 3], c: f64, s: f64) -> [f64; 3] {
    let mut out = *v;
    out[I] = c * v[I] - s * v[J];
    out[J] = s * v[I] + c * v[J];
    out
}

/// `R·S·Rᵀ` for `S` symmetric and `R` the rotation in the plane `(i, j)` about `k`: the `k`
/// diagonal entry stays, the `(i, k)`, `(j, k)` pair turns like a vector, and the `(i, j)` block
/// turns at twice the angle. In the double-angle form (`cos 2θ = c² − s²`, `sin 2θ = 2cs`) the
/// block's traceless part `(d, S_ij)`, `d = (S_ii − S_jj)/2`, turns like a vector and the trace
/// stays: `S_ii' = S_ii + e`, `S_jj' = S_jj − e` with `e = cos 2θ·d − sin 2θ·S_ij − d`
/// (8 products, not 12).
#[inline(always)]
fn planar_sym<const I: usize, const J: usize, const K: usize>(
    m: &Matrix3<f64>,
    c: f64,
    s: f64,
) -> Matrix3<f64> {
    let (ii, jj, ij) = (m[(I, I)], m[(J, J)], m[(I, J)]);
    let (ik, jk) = (m[(I, K)], m[(J, K)]);
    let (c2, s2) = (c * c - s * s, 2.0 * c * s);
    let d = 0.5 * (ii - jj);
    let e = c2 * d - s2 * ij - d;
    let mut out = Matrix3::zeros();
    out[(I, I)] = ii + e;
    out[(J, J)] = jj - e;
    out[(K, K)] = m[(K, K)];
    let oij = s2 * d + c2 * ij;
    let oik = c * ik - s * jk;
    let ojk = s * ik + c * jk;
    out[(I, J)] = oij;
    out[(J, I)] = oij;
    out[(I, K)] = oik;
    out[(K, I)] = oik;
    out[(J, K)] = ojk;
    out[(K, J)] = ojk;
    out
}

/// `W·R` for `R` the rotation in the plane `(i, j)`: columns `i` and `j` of `W` turn,
/// `w_i' = c w_i + s w_j`, `w_j' = c w_j − s w_i`, the third stays (12 products, not 27).
#[inline(always)]
fn planar_right<const I: usize, const J: usize>(w: &Matrix3<f64>, c: f64, s: f64) -> Matrix3<f64> {
    let mut out = *w;
    for r in 0..3 {
        out[(r, I)] = c * w[(r, I)] + s * w[(r, J)];
        out[(r, J)] = c * w[(r, J)] - s * w[(r, I)];
    }
    out
}

impl JointRotation {
    /// `W·R`: a frame's rotation `W` followed by this joint rotation (a world pose carried one
    /// joint down the tree).
    #[inline(always)]
    pub fn right_mul(&self, w: &Matrix3<f64>) -> Matrix3<f64> {
        match *self {
            JointRotation::Identity => *w,
            JointRotation::X { c, s } => planar_right::<1, 2>(w, c, s),
            JointRotation::Y { c, s } => planar_right::<2, 0>(w, c, s),
            JointRotation::Z { c, s } => planar_right::<0, 1>(w, c, s),
            JointRotation::General(r) => w * r,
        }
    }

    /// The rotation as a matrix.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::from_columns(&[
            Vector3::from(self.apply(&[1.0, 0.0, 0.0])),
            Vector3::from(self.apply(&[0.0, 1.0, 0.0])),
            Vector3::from(self.apply(&[0.0, 0.0, 1.0])),
        ])
    }

    /// `R·v`.
    #[inline(always)]
    pub fn apply(&self, v: &[f64; 3]) -> [f64; 3] {
        match *self {
            JointRotation::Identity => *v,
            JointRotation::X { c, s } => planar::<1, 2>(v, c, s),
            JointRotation::Y { c, s } => planar::<2, 0>(v, c, s),
            JointRotation::Z { c, s } => planar::<0, 1>(v, c, s),
            JointRotation::General(r) => {
                let w = r * Vector3::from(*v);
                [w.x, w.y, w.z]
            }
        }
    }

    /// `Rᵀ·v`: the inverse rotation (a planar rotation by the opposite angle).
    #[inline(always)]
    pub fn apply_transpose(&self, v: &[f64; 3]) -> [f64; 3] {
        match *self {
            JointRotation::Identity => *v,
            JointRotation::X { c, s } => planar::<1, 2>(v, c, -s),
            JointRotation::Y { c, s } => planar::<2, 0>(v, c, -s),
            JointRotation::Z { c, s } => planar::<0, 1>(v, c, -s),
            JointRotation::General(r) => {
                let w = r.tr_mul(&Vector3::from(*v));
                [w.x, w.y, w.z]
            }
        }
    }

    /// `R·S·Rᵀ` for a symmetric `S` (an inertia seen in the rotated frame).
    #[inline(always)]
    pub fn conjugate_symmetric(&self, m: &Matrix3<f64>) -> Matrix3<f64> {
        match *self {
            JointRotation::Identity => *m,
            JointRotation::X { c, s } => planar_sym::<1, 2, 0>(m, c, s),
            JointRotation::Y { c, s } => planar_sym::<2, 0, 1>(m, c, s),
            JointRotation::Z { c, s } => planar_sym::<0, 1, 2>(m, c, s),
            JointRotation::General(r) => r * m * r.transpose(),
        }
    }
}

/// A rigid body's spatial inertia about a frame origin: mass, first moment `h = m·c`, and the
/// rotational inertia `I_o` about the origin (`I_o = I_com + m·S(c)ᵀS(c)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpatialInertia {
    /// Mass (kg).
    pub mass: f64,
    /// First moment of mass `m·c` (kg m), `c` the centre of mass.
    pub h: Vector3<f64>,
    /// Rotational inertia about the frame origin (kg m²), symmetric.
    pub inertia: Matrix3<f64>,
}

impl Default for SpatialInertia {
    fn default() -> Self {
        Self::ZERO
    }
}

/// Number of inertial parameters per body.
pub const PARAMS_PER_BODY: usize = 10;

impl SpatialInertia {
    /// The inertia of nothing.
    pub const ZERO: SpatialInertia = SpatialInertia {
        mass: 0.0,
        h: Vector3::new(0.0, 0.0, 0.0),
        inertia: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// From mass, centre of mass `com` and inertia `i_com` about the COM (all in the frame's axes).
    pub fn from_com(mass: f64, com: &Vector3<f64>, i_com: &Matrix3<f64>) -> Self {
        Self {
            mass,
            h: com * mass,
            inertia: i_com + parallel_axis(com) * mass,
        }
    }

    /// The centre of mass (the origin for a massless body).
    pub fn com(&self) -> Vector3<f64> {
        if self.mass > 0.0 {
            self.h / self.mass
        } else {
            Vector3::zeros()
        }
    }

    /// The rotational inertia about the centre of mass.
    pub fn inertia_about_com(&self) -> Matrix3<f64> {
        if self.mass > 0.0 {
            self.inertia - parallel_axis(&self.h) / self.mass
        } else {
            self.inertia
        }
    }

    /// Momentum `I·v` of a body moving with `v` (linear momentum, angular momentum about the origin).
    #[inline]
    pub fn mul_motion(&self, v: &Motion) -> Force {
        Force {
            lin: v.lin * self.mass - self.h.cross(&v.ang),
            ang: self.inertia * v.ang + self.h.cross(&v.lin),
        }
    }

    /// `self + other` (both about the same origin, same axes).
    #[inline]
    pub fn add(&self, other: &SpatialInertia) -> SpatialInertia {
        SpatialInertia {
            mass: self.mass + other.mass,
            h: self.h + other.h,
            inertia: self.inertia + other.inertia,
        }
    }

    /// The same inertia seen from the parent frame of `parent_from_self` (about the parent origin,
    /// in parent axes): rotation, then the parallel-axis shift, without dividing by the mass.
    pub fn transformed(&self, parent_from_self: &Transform) -> SpatialInertia {
        let r = &parent_from_self.rot;
        let p = &parent_from_self.trans;
        let m = self.mass;
        let h_rot = r * self.h;
        // R·I·Rᵀ is symmetric: form T = R·I, then only the six entries (T·Rᵀ)_ab = T_a·R_b.
        let t = r * self.inertia;
        let rr = |a: usize, b: usize| {
            t[(a, 0)] * r[(b, 0)] + t[(a, 1)] * r[(b, 1)] + t[(a, 2)] * r[(b, 2)]
        };
        // m·K(Rc + p) − m·K(Rc), K(x) = (x·x)1 − x xᵀ, written with h = m·c so m = 0 is fine:
        // δ_ab (2 h·p + m p·p) − (h_a p_b + p_a h_b + m p_a p_b).
        let d = 2.0 * h_rot.dot(p) + m * p.dot(p);
        let sh = |a: usize, b: usize| h_rot[a] * p[b] + p[a] * h_rot[b] + m * p[a] * p[b];
        let xx = rr(0, 0) + d - sh(0, 0);
        let yy = rr(1, 1) + d - sh(1, 1);
        let zz = rr(2, 2) + d - sh(2, 2);
        let xy = rr(0, 1) - sh(0, 1);
        let xz = rr(0, 2) - sh(0, 2);
        let yz = rr(1, 2) - sh(1, 2);
        SpatialInertia {
            mass: m,
            h: h_rot + p * m,
            inertia: Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz),
        }
    }

    /// The 10 parameters `[m, mx, my, mz, ixx, ixy, iyy, ixz, iyz, izz]` (Pinocchio's order).
    pub fn to_params(&self) -> [f64; PARAMS_PER_BODY] {
        let i = &self.inertia;
        [
            self.mass,
            self.h.x,
            self.h.y,
            self.h.z,
            i[(0, 0)],
            i[(0, 1)],
            i[(1, 1)],
            i[(0, 2)],
            i[(1, 2)],
            i[(2, 2)],
        ]
    }

    /// Inverse of [`SpatialInertia::to_params`].
    pub fn from_params(p: &[f64]) -> SpatialInertia {
        SpatialInertia {
            mass: p[0],
            h: Vector3::new(p[1], p[2], p[3]),
            inertia: Matrix3::new(p[4], p[5], p[7], p[5], p[6], p[8], p[7], p[8], p[9]),
        }
    }

    /// Whether this is a physical rigid body: `m > 0`, the inertia about the COM positive
    /// semi-definite and its principal moments satisfying the triangle inequalities
    /// (`I_a + I_b ≥ I_c`). Returns the reason when not.
    pub fn physical_check(&self, tol: f64) -> Result<(), String> {
        physical_check_com(self.mass, &self.inertia_about_com(), tol)
    }

    /// Whether [`SpatialInertia::physical_check`] passes, without allocating its message.
    pub fn is_physical(&self, tol: f64) -> bool {
        is_physical_com(self.mass, &self.inertia_about_com(), tol)
    }
}

/// The physical-consistency check of a body given by its mass and inertia about the COM.
/// `tol` is a relative tolerance on the principal moments.
pub fn physical_check_com(mass: f64, i_com: &Matrix3<f64>, tol: f64) -> Result<(), String> {
    match physical_violation(mass, i_com, tol) {
        None => Ok(()),
        Some(Violation::Mass) => Err(format!("mass {mass} is not positive")),
        Some(Violation::NotPsd(a, b, c)) => Err(format!(
            "inertia about the COM is not positive semi-definite (principal moments {a:.6e}, {b:.6e}, {c:.6e})"
        )),
        Some(Violation::Triangle(a, b, c)) => Err(format!(
            "principal moments {a:.6e}, {b:.6e}, {c:.6e} break the triangle inequality"
        )),
    }
}

/// Whether a body given by its mass and inertia about the COM is physical (the test of
/// [`physical_check_com`] without building a message: no allocation, for control loops).
pub fn is_physical_com(mass: f64, i_com: &Matrix3<f64>, tol: f64) -> bool {
    physical_violation(mass, i_com, tol).is_none()
}

/// Eigenvalues of a symmetric 3×3 matrix in closed form (the trigonometric solution of the
/// characteristic cubic): absolute accuracy ~1e-16 of the largest, no iteration, for the checks
/// that run every control tick. Falls back to nalgebra's iterative solver for non-finite input.
pub fn symmetric_eigenvalues_3(m: &Matrix3<f64>) -> [f64; 3] {
    let (a00, a11, a22) = (m[(0, 0)], m[(1, 1)], m[(2, 2)]);
    let (a01, a02, a12) = (m[(0, 1)], m[(0, 2)], m[(1, 2)]);
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    let q = (a00 + a11 + a22) / 3.0;
    let (d0, d1, d2) = (a00 - q, a11 - q, a22 - q);
    let p2 = d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * p1;
    if !(p2.is_finite() && q.is_finite()) {
        let e = m.symmetric_eigenvalues();
        return [e[0], e[1], e[2]];
    }
    if p2 == 0.0 {
        return [a00, a11, a22];
    }
    let p = (p2 / 6.0).sqrt();
    // det((A − qI)/p) / 2, in [−1, 1] up to rounding
    let det =
        d0 * (d1 * d2 - a12 * a12) - a01 * (a01 * d2 - a12 * a02) + a02 * (a01 * a12 - d1 * a02);
    let r = (det / (2.0 * p * p * p)).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let e1 = q + 2.0 * p * phi.cos();
    let e3 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    [e1, 3.0 * q - e1 - e3, e3]
}

/// What makes a body non-physical (principal moments where they matter).
enum Violation {
    Mass,
    NotPsd(f64, f64, f64),
    Triangle(f64, f64, f64),
}

fn physical_violation(mass: f64, i_com: &Matrix3<f64>, tol: f64) -> Option<Violation> {
    if !mass.is_finite() || mass <= 0.0 {
        return Some(Violation::Mass);
    }
    let sym = (i_com + i_com.transpose()) * 0.5;
    let [a, b, c] = symmetric_eigenvalues_3(&sym);
    moments_violation(a, b, c, tol)?;
    // the closed form's error grows to ~√ε of the largest moment near a double eigenvalue (a
    // rod-like body on the triangle inequality's boundary fails by 1e-10 of its moments): a
    // violation found with it is confirmed by the iterative solver
    let e = sym.symmetric_eigenvalues();
    moments_violation(e[0], e[1], e[2], tol)
}

/// [`physical_violation`]'s test of the principal moments.
fn moments_violation(a: f64, b: f64, c: f64, tol: f64) -> Option<Violation> {
    let scale = a.abs().max(b.abs()).max(c.abs()).max(1e-12);
    if a.min(b).min(c) < -tol * scale {
        return Some(Violation::NotPsd(a, b, c));
    }
    for (x, y, z) in [(a, b, c), (b, c, a), (c, a, b)] {
        if x + y < z - tol * scale {
            return Some(Violation::Triangle(a, b, c));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn sample_transform() -> Transform {
        Transform::from_xyz_rpy([0.3, -0.2, 0.5], [0.4, -0.7, 1.1])
    }

    #[test]
    fn rpy_is_fixed_axis_xyz() {
        let t = Transform::from_xyz_rpy([0.0; 3], [0.4, -0.7, 1.1]);
        let rx = Transform::rotation_about(&Vector3::x(), 0.4);
        let ry = Transform::rotation_about(&Vector3::y(), -0.7);
        let rz = Transform::rotation_about(&Vector3::z(), 1.1);
        assert_relative_eq!(t.rot, rz * ry * rx, epsilon = 1e-14);
    }

    #[test]
    fn motion_and_force_transforms_preserve_power() {
        let x = sample_transform();
        let v = Motion::new(Vector3::new(0.1, 0.2, -0.3), Vector3::new(1.0, -2.0, 0.5));
        let f = Force::new(Vector3::new(3.0, -1.0, 2.0), Vector3::new(0.2, 0.4, -0.6));
        // v given in child coordinates, f in parent coordinates: power is frame-independent.
        let p_child = v.dot(&x.inv_act_force(&f));
        let p_parent = x.act_motion(&v).dot(&f);
        assert_relative_eq!(p_child, p_parent, epsilon = 1e-12);
        let back = x.inv_act_motion(&x.act_motion(&v));
        assert_relative_eq!(back.lin, v.lin, epsilon = 1e-12);
        assert_relative_eq!(back.ang, v.ang, epsilon = 1e-12);
        let fb = x.inv_act_force(&x.act_force(&f));
        assert_relative_eq!(fb.ang, f.ang, epsilon = 1e-12);
    }

    #[test]
    fn cross_force_is_minus_transpose_of_cross_motion() {
        let v = Motion::new(Vector3::new(0.1, 0.2, -0.3), Vector3::new(1.0, -2.0, 0.5));
        let m = Motion::new(Vector3::new(-0.4, 0.7, 0.1), Vector3::new(0.3, 0.2, -0.9));
        let f = Force::new(Vector3::new(3.0, -1.0, 2.0), Vector3::new(0.2, 0.4, -0.6));
        assert_relative_eq!(
            v.cross_motion(&m).dot(&f),
            -m.dot(&v.cross_force(&f)),
            epsilon = 1e-12
        );
    }

    #[test]
    fn inertia_transform_matches_momentum_transform() {
        // h_parent = X*·(I·(X⁻¹ v)) must equal I_parent · v for any v.
        let x = sample_transform();
        let i_com = Matrix3::new(0.3, 0.01, -0.02, 0.01, 0.2, 0.03, -0.02, 0.03, 0.25);
        let body = SpatialInertia::from_com(2.5, &Vector3::new(0.1, -0.05, 0.2), &i_com);
        let v = Motion::new(Vector3::new(0.1, 0.2, -0.3), Vector3::new(1.0, -2.0, 0.5));
        let expected = x.act_force(&body.mul_motion(&x.inv_act_motion(&v)));
        let got = body.transformed(&x).mul_motion(&v);
        assert_relative_eq!(got.lin, expected.lin, epsilon = 1e-12);
        assert_relative_eq!(got.ang, expected.ang, epsilon = 1e-12);
        let round = SpatialInertia::from_params(&body.to_params());
        assert_relative_eq!(round.inertia, body.inertia, epsilon = 0.0);
        assert_relative_eq!(body.inertia_about_com(), i_com, epsilon = 1e-12);
    }

    #[test]
    fn closed_form_eigenvalues_match_nalgebra() {
        let mut seed = 0x1234_5678_u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for k in 0..2000 {
            let a = Matrix3::from_fn(|_, _| next());
            let mut m = a * a.transpose() * (1.0 + k as f64);
            if k % 3 == 0 {
                m[(0, 1)] = 0.0;
                m[(1, 0)] = 0.0;
            }
            if k % 7 == 0 {
                m = Matrix3::from_diagonal(&Vector3::new(next(), next(), next()));
            }
            if k % 11 == 0 {
                // a repeated eigenvalue
                m = Matrix3::from_diagonal_element(2.0 + next());
            }
            let mut e = symmetric_eigenvalues_3(&m);
            let mut f: Vec<f64> = m.symmetric_eigenvalues().iter().cloned().collect();
            e.sort_by(f64::total_cmp);
            f.sort_by(f64::total_cmp);
            let scale = f.iter().fold(1e-300f64, |s, x| s.max(x.abs()));
            for (x, y) in e.iter().zip(&f) {
                assert!((x - y).abs() <= 1e-13 * scale, "{m}: {e:?} vs {f:?}");
            }
        }
    }

    #[test]
    fn a_rod_on_the_triangle_boundary_is_physical() {
        // principal moments (a, a, ~0), rotated: a thin rod, the triangle inequality tight; the
        // closed-form eigenvalues split the double moment by ~1e-10 of it
        let (a, eps) = (0.025287159623, 1.2e-12);
        for k in 0..20 {
            let r = Transform::from_xyz_rpy([0.0; 3], [0.3 * k as f64, -0.2 * k as f64, 0.7]).rot;
            let i = r * Matrix3::from_diagonal(&Vector3::new(a, a, eps)) * r.transpose();
            assert!(physical_check_com(1.7, &i, 1e-9).is_ok(), "{k}: {i}");
            // and a rod beyond the boundary is still caught
            let bad = r * Matrix3::from_diagonal(&Vector3::new(a, 0.9 * a, eps)) * r.transpose();
            assert!(physical_check_com(1.7, &bad, 1e-9).is_err(), "{k}");
        }
    }

    #[test]
    fn physical_check_catches_triangle_inequality() {
        let ok = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.5));
        assert!(physical_check_com(1.0, &ok, 1e-9).is_ok());
        let bad = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 3.0));
        assert!(physical_check_com(1.0, &bad, 1e-9).is_err());
        assert!(physical_check_com(-1.0, &ok, 1e-9).is_err());
        let neg = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
        assert!(physical_check_com(1.0, &neg, 1e-9).is_err());
    }

    #[test]
    fn planar_joint_rotations_match_rodrigues() {
        let angle = 0.7_f64;
        let (s, c) = angle.sin_cos();
        let v = [0.3, -1.2, 2.5];
        let sym = Matrix3::new(2.0, 0.3, -0.4, 0.3, 1.5, 0.2, -0.4, 0.2, 1.1);
        let cases = [
            (JointRotation::X { c, s }, Vector3::x()),
            (JointRotation::Y { c, s }, Vector3::y()),
            (JointRotation::Z { c, s }, Vector3::z()),
            (JointRotation::Z { c, s: -s }, -Vector3::z()),
        ];
        for (rot, axis) in cases {
            let r = Transform::rotation_about(&axis, angle);
            assert!((rot.matrix() - r).amax() < 1e-15, "{rot:?}");
            let w = rot.apply(&v);
            assert!((Vector3::from(w) - r * Vector3::from(v)).amax() < 1e-15);
            let back = rot.apply_transpose(&v);
            assert!((Vector3::from(back) - r.transpose() * Vector3::from(v)).amax() < 1e-15);
            let expected = r * sym * r.transpose();
            assert!((rot.conjugate_symmetric(&sym) - expected).amax() < 1e-15);
            let w = sample_transform().rot;
            assert!((rot.right_mul(&w) - w * r).amax() < 1e-15, "{rot:?}");
        }
        let general = JointRotation::General(Transform::rotation_about(
            &Vector3::new(0.6, 0.0, 0.8),
            angle,
        ));
        assert!(
            (general.matrix() * general.matrix().transpose() - Matrix3::identity()).amax() < 1e-15
        );
        let back = general.apply_transpose(&general.apply(&v));
        assert!((Vector3::from(back) - Vector3::from(v)).amax() < 1e-15);
        assert_eq!(JointRotation::Identity.apply(&v), v);
    }
}
