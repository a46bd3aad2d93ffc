//! Helpers shared by the robot crate's test files: an independent rotation and frame
//! algebra for evaluating URDF chains, a seeded PRNG and a pose comparison.
#![allow(dead_code)] // each test file uses its own subset

use nalgebra::{Matrix3, Matrix4, Vector3};
use tcpcal_robot::{Axes, JointLimits};

/// URDF lengths are metres, ours millimetres.
pub const M_TO_MM: f64 = 1000.0;

/// Rodrigues' formula, written out (independent of nalgebra's axis-angle code).
pub fn rodrigues(axis: [f64; 3], angle: f64) -> Matrix3<f64> {
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let [x, y, z] = axis.map(|v| v / n);
    let (s, c) = libm::sincos(angle);
    let t = 1.0 - c;
    Matrix3::new(
        t * x * x + c,
        t * x * y - s * z,
        t * x * z + s * y,
        t * x * y + s * z,
        t * y * y + c,
        t * y * z - s * x,
        t * x * z - s * y,
        t * y * z + s * x,
        t * z * z + c,
    )
}

/// URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll).
pub fn rpy(r: [f64; 3]) -> Matrix3<f64> {
    rodrigues([0.0, 0.0, 1.0], r[2])
        * rodrigues([0.0, 1.0, 0.0], r[1])
        * rodrigues([1.0, 0.0, 0.0], r[0])
}

pub fn homogeneous(r: Matrix3<f64>, t: [f64; 3]) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m[(0, 3)] = t[0];
    m[(1, 3)] = t[1];
    m[(2, 3)] = t[2];
    m
}

/// Deterministic PRNG for the test (splitmix64).
pub struct Rng(pub u64);
impl Rng {
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn axes_within(&mut self, l: &JointLimits) -> Axes {
        let mut a = [0.0; 6];
        for (i, v) in a.iter_mut().enumerate() {
            *v = l.min_deg[i] + (l.max_deg[i] - l.min_deg[i]) * self.next_f64();
        }
        Axes(a)
    }
}

pub fn compare(m: &Matrix4<f64>, iso: &nalgebra::Isometry3<f64>) -> (f64, f64) {
    let h = iso.to_homogeneous();
    let dp = (m.fixed_view::<3, 1>(0, 3) - h.fixed_view::<3, 1>(0, 3)).norm();
    let r1 = m.fixed_view::<3, 3>(0, 0).into_owned();
    let r2 = h.fixed_view::<3, 3>(0, 0).into_owned();
    let d = r1.transpose() * r2;
    let skew = Vector3::new(
        d[(2, 1)] - d[(1, 2)],
        d[(0, 2)] - d[(2, 0)],
        d[(1, 0)] - d[(0, 1)],
    );
    let angle = libm::atan2(0.5 * skew.norm(), 0.5 * (d.trace() - 1.0));
    (dp, angle)
}
