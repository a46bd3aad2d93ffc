//! OPW parameters: the seven lengths and per-joint offsets and signs with which
//! ROS-Industrial's opw_kinematics describes an ortho-parallel arm with a spherical wrist.
//!
//! Lengths are in millimetres here (opw_kinematics uses metres), offsets in degrees.
//! Joint convention (opw_kinematics): the OPW joint angle of joint i is
//! `sign_corrections[i] * axis_i - offsets_deg[i]`, `axis_i` being the controller's value.
//! The maths of [`crate::kinematics`] runs on the KUKA chain (A1 about -Z, A2 and A3 about
//! +Y, A4 about -X, A5 about +Y, A6 about -X, A2 = -90 deg with the arm upright), i.e. on
//! the OPW angles mapped with [`OpwParameters::KUKA_SIGN_CORRECTIONS`] and
//! [`OpwParameters::KUKA_OFFSETS_DEG`]; for a KUKA arm that mapping is the identity.

use serde::{Deserialize, Serialize};

use crate::limits::Axes;

/// Ortho-parallel arm geometry in the opw_kinematics convention (lengths in mm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpwParameters {
    /// Offset of the A2 axis from the A1 axis (opw a1), mm.
    pub a1_mm: f64,
    /// Offset of the wrist line from the A3 axis, perpendicular to the forearm (opw a2;
    /// KUKA: minus the A4 joint's z in the URDF), mm.
    pub a2_mm: f64,
    /// Lateral offset of the arm plane from the A1 axis (opw b), mm. KUKA arms have 0.
    pub b_mm: f64,
    /// Height of the A2 axis above the base (opw c1), mm.
    pub c1_mm: f64,
    /// Upper arm: A2 to A3 (opw c2), mm.
    pub c2_mm: f64,
    /// Forearm: A3 to the wrist centre along the A4 axis (opw c3), mm.
    pub c3_mm: f64,
    /// Wrist centre to the flange face along A6 (opw c4), mm.
    pub c4_mm: f64,
    /// Joint offsets (opw `offsets`), degrees.
    pub offsets_deg: [f64; 6],
    /// Joint sign corrections (opw `sign_corrections`), each +1 or -1.
    pub sign_corrections: [i8; 6],
}

impl OpwParameters {
    /// Sign corrections of every KUKA six-axis arm in opw_kinematics
    /// (A1, A4 and A6 turn the other way than OPW's joints).
    pub const KUKA_SIGN_CORRECTIONS: [i8; 6] = [-1, 1, 1, -1, 1, -1];
    /// Joint offsets of every KUKA six-axis arm in opw_kinematics (A2 = -90 deg is upright).
    pub const KUKA_OFFSETS_DEG: [f64; 6] = [0.0, -90.0, 0.0, 0.0, 0.0, 0.0];

    /// The KUKA KR 10 R1100 sixx (KR AGILUS), the reference arm of the thesis.
    pub const KR10_R1100_SIXX: OpwParameters = OpwParameters {
        a1_mm: 25.0,
        a2_mm: -35.0,
        b_mm: 0.0,
        c1_mm: 400.0,
        c2_mm: 560.0,
        c3_mm: 515.0,
        c4_mm: 80.0,
        offsets_deg: Self::KUKA_OFFSETS_DEG,
        sign_corrections: Self::KUKA_SIGN_CORRECTIONS,
    };

    /// Axis values of this arm mapped onto the KUKA chain the maths runs on.
    /// Exact (no rounding) when the arm uses KUKA's signs and offsets.
    pub(crate) fn chain_axes(&self, axes: &Axes) -> Axes {
        let mut k = [0.0; 6];
        for (i, v) in k.iter_mut().enumerate() {
            let s = f64::from(self.sign_corrections[i] * Self::KUKA_SIGN_CORRECTIONS[i]);
            let ks = f64::from(Self::KUKA_SIGN_CORRECTIONS[i]);
            // Offset difference first, so the KUKA case adds an exact 0.
            *v = s * axes.0[i] + ks * (Self::KUKA_OFFSETS_DEG[i] - self.offsets_deg[i]);
        }
        Axes(k)
    }

    /// Axis values on the KUKA chain mapped back to this arm's axis values.
    pub(crate) fn axes_from_chain(&self, chain: &Axes) -> Axes {
        let mut q = [0.0; 6];
        for (i, v) in q.iter_mut().enumerate() {
            let s = f64::from(self.sign_corrections[i] * Self::KUKA_SIGN_CORRECTIONS[i]);
            let ms = f64::from(self.sign_corrections[i]);
            *v = s * chain.0[i] + ms * (self.offsets_deg[i] - Self::KUKA_OFFSETS_DEG[i]);
        }
        Axes(q)
    }

    /// True for the default arm, the KR 10 R1100 sixx (serde leaves it out).
    pub fn is_kr10_r1100_sixx(&self) -> bool {
        *self == Self::KR10_R1100_SIXX
    }

    /// True when the arm's signs and offsets are KUKA's (the mapping is the identity).
    pub fn is_kuka_convention(&self) -> bool {
        self.sign_corrections == Self::KUKA_SIGN_CORRECTIONS
            && self.offsets_deg == Self::KUKA_OFFSETS_DEG
    }

    /// Length of the forearm from A3 to the wrist centre, offset included, mm.
    pub fn forearm_mm(&self) -> f64 {
        libm::hypot(self.c3_mm, self.a2_mm)
    }

    /// Largest distance of the flange centre from the A1 axis, mm (arm stretched forward).
    pub fn reach_mm(&self) -> f64 {
        self.a1_mm.abs() + self.c2_mm + self.forearm_mm() + self.c4_mm
    }
}

impl Default for OpwParameters {
    /// The KR 10 R1100 sixx.
    fn default() -> Self {
        Self::KR10_R1100_SIXX
    }
}
