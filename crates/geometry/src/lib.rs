//! Poses in the KUKA convention, shared by every crate that talks about frames.
//!
//! KUKA writes a frame as X, Y, Z in millimetres and A, B, C in degrees with
//! `R = Rz(A) * Ry(B) * Rx(C)`. This crate is the single place where that
//! convention is converted to and from nalgebra rotations, so the robot model,
//! the calibration maths and the KRL formatting can never disagree about it.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Below this |cos B| the A/C split of a rotation is ambiguous (gimbal lock);
/// C is then set to 0 and the whole rotation about the vertical goes into A.
const GIMBAL_EPS: f64 = 1e-12;

/// A frame as the KUKA controller writes it: position in mm, orientation in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct KukaFrame {
    /// X in mm.
    pub x: f64,
    /// Y in mm.
    pub y: f64,
    /// Z in mm.
    pub z: f64,
    /// Rotation about Z in degrees (applied first in `Rz(A) Ry(B) Rx(C)`).
    pub a: f64,
    /// Rotation about the new Y in degrees.
    pub b: f64,
    /// Rotation about the new X in degrees.
    pub c: f64,
}

impl KukaFrame {
    /// A frame from its six KUKA components (mm, deg).
    pub const fn new(x: f64, y: f64, z: f64, a: f64, b: f64, c: f64) -> Self {
        Self { x, y, z, a, b, c }
    }

    /// The identity frame `{X 0, Y 0, Z 0, A 0, B 0, C 0}`.
    pub const fn identity() -> Self {
        Self::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    }

    /// True when every component is finite (no NaN, no infinity).
    pub fn is_finite(&self) -> bool {
        [self.x, self.y, self.z, self.a, self.b, self.c]
            .iter()
            .all(|v| v.is_finite())
    }

    /// The position part in mm.
    pub fn translation(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.z)
    }

    /// The orientation part as a rotation matrix.
    pub fn rotation(&self) -> Rotation3<f64> {
        rotation_from_abc_deg(self.a, self.b, self.c)
    }

    /// The frame as a rigid transform (maps points of this frame into its parent).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.x, self.y, self.z),
            UnitQuaternion::from_rotation_matrix(&self.rotation()),
        )
    }

    /// The KUKA frame of a rigid transform.
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let (a, b, c) = abc_deg_from_rotation(&iso.rotation.to_rotation_matrix());
        Self::new(t.x, t.y, t.z, a, b, c)
    }

    /// The KUKA frame of a rotation matrix and a translation in mm.
    pub fn from_parts(rotation: &Rotation3<f64>, translation: &Vector3<f64>) -> Self {
        let (a, b, c) = abc_deg_from_rotation(rotation);
        Self::new(translation.x, translation.y, translation.z, a, b, c)
    }

    /// `self * other` as transforms (KUKA's geometric operator `:`).
    pub fn compose(&self, other: &KukaFrame) -> KukaFrame {
        KukaFrame::from_isometry(&(self.to_isometry() * other.to_isometry()))
    }

    /// The inverse transform.
    pub fn inverse(&self) -> KukaFrame {
        KukaFrame::from_isometry(&self.to_isometry().inverse())
    }
}

/// `Rz(a) * Ry(b) * Rx(c)` with the angles in degrees (KUKA's A, B, C).
pub fn rotation_from_abc_deg(a_deg: f64, b_deg: f64, c_deg: f64) -> Rotation3<f64> {
    rotation_from_abc_rad(a_deg.to_radians(), b_deg.to_radians(), c_deg.to_radians())
}

/// `Rz(a) * Ry(b) * Rx(c)` with the angles in radians.
pub fn rotation_from_abc_rad(a: f64, b: f64, c: f64) -> Rotation3<f64> {
    let (sa, ca) = libm::sincos(a);
    let (sb, cb) = libm::sincos(b);
    let (sc, cc) = libm::sincos(c);
    Rotation3::from_matrix_unchecked(Matrix3::new(
        ca * cb,
        ca * sb * sc - sa * cc,
        ca * sb * cc + sa * sc,
        sa * cb,
        sa * sb * sc + ca * cc,
        sa * sb * cc - ca * sc,
        -sb,
        cb * sc,
        cb * cc,
    ))
}

/// KUKA's A, B, C in degrees of a rotation, with B in [-90, 90] and A, C in (-180, 180].
pub fn abc_deg_from_rotation(r: &Rotation3<f64>) -> (f64, f64, f64) {
    let (a, b, c) = abc_rad_from_rotation(r);
    (a.to_degrees(), b.to_degrees(), c.to_degrees())
}

/// KUKA's A, B, C in radians of a rotation, with B in [-pi/2, pi/2].
pub fn abc_rad_from_rotation(r: &Rotation3<f64>) -> (f64, f64, f64) {
    let m = r.matrix();
    let sb = (-m[(2, 0)]).clamp(-1.0, 1.0);
    let cb = libm::hypot(m[(0, 0)], m[(1, 0)]);
    let b = libm::atan2(sb, cb);
    if cb > GIMBAL_EPS {
        let a = libm::atan2(m[(1, 0)], m[(0, 0)]);
        let c = libm::atan2(m[(2, 1)], m[(2, 2)]);
        (a, b, c)
    } else {
        // Gimbal lock: only A - C (B = +90) or A + C (B = -90) is defined; put it all in A.
        // With C = 0 both cases (A - C at B = +90, A + C at B = -90) read the same entries.
        (libm::atan2(-m[(0, 1)], m[(1, 1)]), b, 0.0)
    }
}

/// Wraps an angle in degrees into (-180, 180].
pub fn wrap_deg(angle: f64) -> f64 {
    let mut a = angle % 360.0;
    if a <= -180.0 {
        a += 360.0;
    } else if a > 180.0 {
        a -= 360.0;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn flange_at_zero_axes_has_b_90() {
        // Flange +Z along base +X: Ry(90).
        let r = rotation_from_abc_deg(0.0, 90.0, 0.0);
        let z = r * Vector3::z();
        assert!((z - Vector3::x()).norm() < 1e-12);
        let (a, b, c) = abc_deg_from_rotation(&r);
        assert!(a.abs() < 1e-9 && (b - 90.0).abs() < 1e-9 && c.abs() < 1e-9);
    }

    #[test]
    fn matches_nalgebra_euler_composition() {
        let (a, b, c) = (0.3_f64, -0.7_f64, 1.9_f64);
        let expect = Rotation3::from_axis_angle(&Vector3::z_axis(), a)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), b)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), c);
        let got = rotation_from_abc_rad(a, b, c);
        assert!((expect.matrix() - got.matrix()).norm() < 1e-14);
    }

    #[test]
    fn wrap() {
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(540.0), 180.0);
    }

    proptest! {
        #[test]
        fn abc_round_trip(a in -179.9f64..180.0, b in -89.9f64..89.9, c in -179.9f64..180.0) {
            let r = rotation_from_abc_deg(a, b, c);
            let (a2, b2, c2) = abc_deg_from_rotation(&r);
            let r2 = rotation_from_abc_deg(a2, b2, c2);
            prop_assert!((r.matrix() - r2.matrix()).norm() < 1e-12);
            prop_assert!((wrap_deg(a - a2)).abs() < 1e-8);
            prop_assert!((b - b2).abs() < 1e-8);
            prop_assert!((wrap_deg(c - c2)).abs() < 1e-8);
        }

        #[test]
        fn compose_inverse_is_identity(x in -2000.0f64..2000.0, a in -180.0f64..180.0, b in -90.0f64..90.0, c in -180.0f64..180.0) {
            let f = KukaFrame::new(x, 0.5 * x, -x, a, b, c);
            let id = f.compose(&f.inverse());
            prop_assert!(id.translation().norm() < 1e-9);
            prop_assert!(id.rotation().angle() < 1e-9);
        }
    }
}
