//! The layout of the full parameter vector π, owned by the [`Model`](super::Model): which slot of
//! π is which body's inertial parameter, which joint's friction term, which armature.
//!
//! π = `[body 0's 10 | body 1's 10 | … | friction terms of joint 0 | of joint 1 | … | armatures]`:
//! 10 inertial parameters per body (Pinocchio's order, [`crate::spatial::PARAMS_PER_BODY`]), then
//! [`FrictionModel::terms`] per coordinate (none with friction off), then one armature per
//! coordinate that has one. Every piece of code that indexes π asks this type rather than
//! computing offsets: a friction model is a set of [`FrictionTerm`]s, each a slot of π per joint
//! and a column of the regressor ([`FrictionTerm`] documents each term's basis function).

use crate::spatial::PARAMS_PER_BODY;
use std::ops::Range;

/// One friction term of a joint: a column of the regressor and a slot of π per joint. With
/// `s = tanh(q̇/ε)` the smoothed sign, the joint friction is the sum of each term's coefficient
/// times its basis: `fv·q̇ + fc·s + fo + fcd·|s| + fs·s·exp(−(q̇/v_s)²)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FrictionTerm {
    /// Viscous `fv·q̇` (URDF `<dynamics damping>`).
    Viscous,
    /// Coulomb `fc·tanh(q̇/ε)` (URDF `<dynamics friction>`).
    Coulomb,
    /// A constant torque offset `fo` (the torque sensor's bias; signed).
    Offset,
    /// Direction dependence of the Coulomb level, `fcd·|tanh(q̇/ε)|`: the level is `fc + fcd`
    /// moving in the positive direction and `fc − fcd` in the negative one (signed).
    CoulombAsymmetry,
    /// Stribeck's static-friction excess `fs·tanh(q̇/ε)·exp(−(q̇/v_s)²)`, `v_s` the joint's
    /// Stribeck velocity (Armstrong-Hélouvry, Dupont & Canudas de Wit, Automatica 1994).
    Stribeck,
}

impl FrictionTerm {
    /// Every term, in their order in π.
    pub const ALL: [FrictionTerm; 5] = [
        FrictionTerm::Viscous,
        FrictionTerm::Coulomb,
        FrictionTerm::Offset,
        FrictionTerm::CoulombAsymmetry,
        FrictionTerm::Stribeck,
    ];

    /// Suffix of the parameter name (`<joint>.fv`, `<joint>.fc`, interfaces.md; `<joint>.fo`,
    /// `<joint>.fcd`, `<joint>.fs`).
    pub fn suffix(self) -> &'static str {
        match self {
            FrictionTerm::Viscous => "fv",
            FrictionTerm::Coulomb => "fc",
            FrictionTerm::Offset => "fo",
            FrictionTerm::CoulombAsymmetry => "fcd",
            FrictionTerm::Stribeck => "fs",
        }
    }

    /// The keyword of `identify --friction` (`viscous`, `coulomb`, `offset`, `asymmetric`,
    /// `stribeck`).
    pub fn keyword(self) -> &'static str {
        match self {
            FrictionTerm::Viscous => "viscous",
            FrictionTerm::Coulomb => "coulomb",
            FrictionTerm::Offset => "offset",
            FrictionTerm::CoulombAsymmetry => "asymmetric",
            FrictionTerm::Stribeck => "stribeck",
        }
    }

    /// Whether the coefficient may take either sign (an offset, an asymmetry); the others are
    /// kept ≥ 0.
    pub fn is_signed(self) -> bool {
        matches!(self, FrictionTerm::Offset | FrictionTerm::CoulombAsymmetry)
    }

    fn bit(self) -> u8 {
        1 << (self as u8)
    }
}

/// Which joint friction terms are part of the dynamics and of the regressor: a set of
/// [`FrictionTerm`]s, the same for every joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrictionModel {
    bits: u8,
}

impl Default for FrictionModel {
    /// Viscous + Coulomb (interfaces.md: every joint has `fv` and `fc`).
    fn default() -> Self {
        Self::VISCOUS_COULOMB
    }
}

impl FrictionModel {
    /// No friction (`--no-friction`).
    pub const NONE: FrictionModel = FrictionModel { bits: 0 };
    /// Viscous + smoothed Coulomb per joint (the default).
    pub const VISCOUS_COULOMB: FrictionModel = FrictionModel { bits: 0b11 };

    /// The model of these terms.
    pub fn of(terms: &[FrictionTerm]) -> Self {
        Self {
            bits: terms.iter().fold(0, |b, t| b | t.bit()),
        }
    }

    /// Parses a list of keywords ([`FrictionTerm::keyword`]; `none` for no friction, `all`
    /// for every term), e.g. `viscous,coulomb,offset`. Terms are separated by `,` or `+`, and
    /// `viscous-coulomb` names the default pair: the spelling of the interface specification
    /// (`viscous-coulomb+offset`) reads the same as the comma list.
    ///
    /// # Errors
    /// The unknown keyword and the accepted ones.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut bits = 0;
        for word in text
            .split([',', '+'])
            .map(str::trim)
            .filter(|w| !w.is_empty())
        {
            if word.eq_ignore_ascii_case("none") {
                continue;
            }
            if word.eq_ignore_ascii_case("all") {
                bits |= FrictionTerm::ALL.iter().fold(0, |b, t| b | t.bit());
                continue;
            }
            if word.eq_ignore_ascii_case("viscous-coulomb") {
                bits |= Self::VISCOUS_COULOMB.bits;
                continue;
            }
            let t = FrictionTerm::ALL
                .iter()
                .find(|t| t.keyword().eq_ignore_ascii_case(word))
                .ok_or_else(|| {
                    let names: Vec<&str> = FrictionTerm::ALL.iter().map(|t| t.keyword()).collect();
                    format!(
                        "unknown friction term '{word}' (expected a comma list of {}, or none or all)",
                        names.join(", ")
                    )
                })?;
            bits |= t.bit();
        }
        Ok(Self { bits })
    }

    /// Whether the model holds `term`.
    pub fn contains(self, term: FrictionTerm) -> bool {
        self.bits & term.bit() != 0
    }

    /// Whether the model has no term (friction off).
    pub fn is_none(self) -> bool {
        self.bits == 0
    }

    /// The terms per joint, in their order in π.
    pub fn terms(self) -> Vec<FrictionTerm> {
        FrictionTerm::ALL
            .into_iter()
            .filter(|t| self.contains(*t))
            .collect()
    }

    /// The keywords, comma-separated (`none` when empty): what [`FrictionModel::parse`] reads.
    pub fn keywords(self) -> String {
        if self.is_none() {
            return "none".to_string();
        }
        let words: Vec<&str> = self.terms().iter().map(|t| t.keyword()).collect();
        words.join(",")
    }
}

/// What one slot of π is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Slot {
    /// Parameter `k` (0..10) of body `body`'s inertial 10-vector.
    Inertial {
        /// Body index.
        body: usize,
        /// Index in the 10-vector.
        k: usize,
    },
    /// A friction term of a coordinate.
    Friction {
        /// Coordinate index.
        joint: usize,
        /// Which term.
        term: FrictionTerm,
    },
    /// The armature of a coordinate.
    Armature {
        /// Coordinate index.
        joint: usize,
    },
}

/// The layout of π for one model. See the [module docs](self).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct ParamLayout {
    bodies: usize,
    dof: usize,
    friction: FrictionModel,
    /// The friction terms per joint, in order (`friction.terms()`).
    terms: Vec<FrictionTerm>,
    /// Slot of each coordinate's armature (`None`: it has none).
    armature: Vec<Option<usize>>,
    /// Coordinate of each armature slot, in order.
    armature_joints: Vec<usize>,
}

impl ParamLayout {
    /// The layout for `bodies` bodies, `dof` coordinates (`has_armature[k]`: coordinate `k` has
    /// an armature parameter) and a friction model.
    pub fn new(bodies: usize, has_armature: &[bool], friction: FrictionModel) -> Self {
        let dof = has_armature.len();
        let terms = friction.terms();
        let start = PARAMS_PER_BODY * bodies + terms.len() * dof;
        let armature_joints: Vec<usize> = (0..dof).filter(|&k| has_armature[k]).collect();
        let mut armature = vec![None; dof];
        for (i, &k) in armature_joints.iter().enumerate() {
            armature[k] = Some(start + i);
        }
        Self {
            bodies,
            dof,
            friction,
            terms,
            armature,
            armature_joints,
        }
    }

    /// Length of π.
    pub fn len(&self) -> usize {
        self.armature_start() + self.armature_joints.len()
    }

    /// Whether π is empty (no body, no joint parameter).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of bodies.
    pub fn bodies(&self) -> usize {
        self.bodies
    }

    /// Number of coordinates.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// The slots of body `b`'s 10 inertial parameters.
    pub fn body(&self, b: usize) -> Range<usize> {
        PARAMS_PER_BODY * b..PARAMS_PER_BODY * (b + 1)
    }

    /// Number of inertial slots (10 per body), which come first.
    pub fn inertial_len(&self) -> usize {
        PARAMS_PER_BODY * self.bodies
    }

    /// The friction model.
    pub fn friction_model(&self) -> FrictionModel {
        self.friction
    }

    /// The friction terms per joint, in order.
    pub fn friction_terms(&self) -> &[FrictionTerm] {
        &self.terms
    }

    /// The slots of every friction term.
    pub fn friction_range(&self) -> Range<usize> {
        self.inertial_len()..self.armature_start()
    }

    /// The slots of joint `k`'s friction terms (in [`Self::friction_terms`] order).
    pub fn joint_friction(&self, k: usize) -> Range<usize> {
        let m = self.friction_terms().len();
        let s = self.inertial_len() + m * k;
        s..s + m
    }

    /// The slot of one friction term of joint `k` (`None`: not in this model).
    pub fn friction(&self, k: usize, term: FrictionTerm) -> Option<usize> {
        let i = self.friction_terms().iter().position(|t| *t == term)?;
        (k < self.dof).then(|| self.joint_friction(k).start + i)
    }

    /// First armature slot.
    pub fn armature_start(&self) -> usize {
        self.inertial_len() + self.friction_terms().len() * self.dof
    }

    /// The slot of joint `k`'s armature (`None`: it has none).
    pub fn armature(&self, k: usize) -> Option<usize> {
        self.armature.get(k).copied().flatten()
    }

    /// The coordinates with an armature, in slot order.
    pub fn armature_joints(&self) -> &[usize] {
        &self.armature_joints
    }

    /// What slot `i` is.
    ///
    /// # Panics
    /// If `i >= len()` (a programming error).
    pub fn slot(&self, i: usize) -> Slot {
        assert!(
            i < self.len(),
            "ParamLayout::slot: {i} out of {}",
            self.len()
        );
        if i < self.inertial_len() {
            return Slot::Inertial {
                body: i / PARAMS_PER_BODY,
                k: i % PARAMS_PER_BODY,
            };
        }
        let a = self.armature_start();
        if i < a {
            let m = self.friction_terms().len();
            let r = i - self.inertial_len();
            return Slot::Friction {
                joint: r / m,
                term: self.friction_terms()[r % m],
            };
        }
        Slot::Armature {
            joint: self.armature_joints[i - a],
        }
    }

    /// The name of every slot (`link.m`, `joint.fv`, `joint.ia`, interfaces.md), from the body
    /// and joint names.
    pub fn names(&self, body_names: &[&str], joint_names: &[&str]) -> Vec<String> {
        const SUFFIX: [&str; PARAMS_PER_BODY] = [
            "m", "mx", "my", "mz", "ixx", "ixy", "iyy", "ixz", "iyz", "izz",
        ];
        (0..self.len())
            .map(|i| match self.slot(i) {
                Slot::Inertial { body, k } => format!("{}.{}", body_names[body], SUFFIX[k]),
                Slot::Friction { joint, term } => {
                    format!("{}.{}", joint_names[joint], term.suffix())
                }
                Slot::Armature { joint } => format!("{}.ia", joint_names[joint]),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every slot maps back to itself through its description, and the ranges tile π.
    #[test]
    fn slots_tile_pi_and_round_trip() {
        let l = ParamLayout::new(
            3,
            &[true, false, true, true],
            FrictionModel::VISCOUS_COULOMB,
        );
        assert_eq!(l.len(), 30 + 8 + 3);
        assert_eq!(l.friction_range(), 30..38);
        assert_eq!(l.armature_joints(), &[0, 2, 3]);
        for i in 0..l.len() {
            let back = match l.slot(i) {
                Slot::Inertial { body, k } => l.body(body).start + k,
                Slot::Friction { joint, term } => l.friction(joint, term).unwrap(),
                Slot::Armature { joint } => l.armature(joint).unwrap(),
            };
            assert_eq!(back, i);
        }
        assert_eq!(l.armature(1), None);
        let off = ParamLayout::new(3, &[true, false, true, true], FrictionModel::NONE);
        assert_eq!(off.len(), 33);
        assert_eq!(off.friction(0, FrictionTerm::Viscous), None);
        assert_eq!(off.armature(0), Some(30));
        let names = l.names(&["a", "b", "c"], &["j0", "j1", "j2", "j3"]);
        assert_eq!(names[10], "b.m");
        assert_eq!(names[31], "j0.fc");
        assert_eq!(names[39], "j2.ia");
    }

    /// The friction keywords parse into the terms in π order and print back; a richer model
    /// puts every joint's terms together.
    #[test]
    fn friction_models_parse_and_lay_out_their_terms() {
        let fm = FrictionModel::parse("stribeck, viscous,coulomb,offset").unwrap();
        assert_eq!(
            fm.terms(),
            vec![
                FrictionTerm::Viscous,
                FrictionTerm::Coulomb,
                FrictionTerm::Offset,
                FrictionTerm::Stribeck
            ]
        );
        assert_eq!(FrictionModel::parse(&fm.keywords()).unwrap(), fm);
        assert_eq!(FrictionModel::parse("none").unwrap(), FrictionModel::NONE);
        // interfaces.md's spelling: `viscous-coulomb` (the default pair) and `+` between terms
        assert_eq!(
            FrictionModel::parse("viscous-coulomb+offset").unwrap(),
            FrictionModel::parse("viscous,coulomb,offset").unwrap()
        );
        assert_eq!(
            FrictionModel::parse("viscous-coulomb").unwrap(),
            FrictionModel::VISCOUS_COULOMB
        );
        assert_eq!(
            FrictionModel::parse("viscous+coulomb").unwrap(),
            FrictionModel::of(&[FrictionTerm::Viscous, FrictionTerm::Coulomb])
        );
        assert_eq!(FrictionModel::parse("all").unwrap().terms().len(), 5);
        assert!(FrictionModel::parse("viscous,sticky")
            .unwrap_err()
            .contains("sticky"));
        let l = ParamLayout::new(2, &[false, true], fm);
        assert_eq!(l.friction_range(), 20..28);
        assert_eq!(l.friction(1, FrictionTerm::Offset), Some(26));
        assert_eq!(l.friction(1, FrictionTerm::CoulombAsymmetry), None);
        assert_eq!(l.armature(1), Some(28));
        let names = l.names(&["a", "b"], &["j0", "j1"]);
        assert_eq!(&names[20..24], &["j0.fv", "j0.fc", "j0.fo", "j0.fs"]);
    }
}
