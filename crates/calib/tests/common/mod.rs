//! Synthetic cells for the calibration tests: a camera base, a tool, and the
//! poses Algorithm 4.1 would reach, with seeded noise.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use tcpcal_calib::{AnalyticPoses, CameraBase, TipObservation};

/// The TCP of the thesis tool (table 5.1), flange frame, mm.
pub const THESIS_TCP_MM: [f64; 3] = [4.11, -21.95, 187.58];
/// Pixel scale of the reference set-up (mm/px).
pub const SCALE_MM_PER_PX: f64 = 0.021;

/// SplitMix64: a tiny seeded PRNG, so the tests need no extra crates.
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * libm::log(u1)).sqrt() * libm::cos(std::f64::consts::TAU * u2)
    }
    pub fn normal3(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::new(self.normal(), self.normal(), self.normal()) * sigma
    }
}

/// The twin's camera: looks along world +Y, image u = world +X, v = world -Z.
pub fn twin_camera() -> CameraBase {
    let r = Matrix3::from_columns(&[Vector3::x(), -Vector3::z(), Vector3::y()]);
    CameraBase::new(
        Rotation3::from_matrix_unchecked(r),
        SCALE_MM_PER_PX,
        SCALE_MM_PER_PX,
        Vector2::new(1024.0, 1024.0),
    )
    .unwrap()
}

pub fn iso(r: &Rotation3<f64>, p: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(*p),
        UnitQuaternion::from_rotation_matrix(r),
    )
}

/// A synthetic cell: camera, tool, fixed optical-axis point, noise.
pub struct Cell {
    pub camera: CameraBase,
    pub tcp: Vector3<f64>,
    /// Where the tip of pose 1 is (base frame, mm), on the optical axis.
    pub target: Vector3<f64>,
    pub pixel_sigma_px: f64,
    pub robot_sigma_mm: f64,
}

impl Cell {
    pub fn twin() -> Self {
        Self {
            camera: twin_camera(),
            tcp: Vector3::from(THESIS_TCP_MM),
            target: Vector3::new(650.0, 0.0, 450.0),
            pixel_sigma_px: 0.0,
            robot_sigma_mm: 0.0,
        }
    }

    /// Flange rotation of pose 1: tool pointing down, tilted by `tilt` (rad) about
    /// a few axes so that R_1pi is not trivial.
    pub fn initial_rotation(tilt: Vector3<f64>) -> Rotation3<f64> {
        Rotation3::from_scaled_axis(tilt)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    }

    /// Flange rotation of pose `i` of the fixed-point sets: [`Cell::initial_rotation`] with a
    /// tilt that differs from pose to pose, so every set is well conditioned.
    pub fn fixed_point_rotation(i: usize) -> Rotation3<f64> {
        let a = i as f64;
        Self::initial_rotation(Vector3::new(
            0.3 * libm::sin(a * 1.3),
            0.25 * libm::cos(a * 0.7),
            0.4 * libm::sin(a),
        ))
    }

    /// The flange position that puts the tip on the optical axis point's image
    /// position after rotating about the flange from `start` (Algorithm 4.1:
    /// the flange moves in the image plane only, depth unchanged).
    pub fn centre(&self, start: &Vector3<f64>, rotation: &Rotation3<f64>) -> Vector3<f64> {
        let tip = start + rotation * self.tcp;
        let mut d = self.camera.to_camera(&(self.target - tip));
        d.z = 0.0;
        start + self.camera.to_base(&d)
    }

    /// Observe the tool at a commanded flange pose: the robot lands with
    /// repeatability noise, the camera sees the tip with pixel noise.
    pub fn observe(
        &self,
        r: &Rotation3<f64>,
        p_cmd: &Vector3<f64>,
        rng: &mut SplitMix64,
    ) -> TipObservation {
        let actual = p_cmd + rng.normal3(self.robot_sigma_mm);
        let tip = actual + r * self.tcp;
        let rel = self.camera.to_camera(&(tip - self.target));
        let px = self.camera.reference_px
            + Vector2::new(
                rel.x / self.camera.alpha_mm_per_px + self.pixel_sigma_px * rng.normal(),
                rel.y / self.camera.beta_mm_per_px + self.pixel_sigma_px * rng.normal(),
            );
        TipObservation {
            flange: iso(r, p_cmd),
            tip_px: px,
        }
    }

    /// The rotation about axis `axis_cam` of W_pi by `angle` applied to `r`.
    pub fn rotate_cam(
        &self,
        r: &Rotation3<f64>,
        axis_cam: Vector3<f64>,
        angle: f64,
    ) -> Rotation3<f64> {
        let axis = self.camera.to_base(&axis_cam);
        Rotation3::from_scaled_axis(axis.normalize() * angle) * r
    }

    /// The analytic pose set from initial rotation `r1` with angles (rad);
    /// pose 1's tip is on the target.
    pub fn analytic_set(
        &self,
        r1: &Rotation3<f64>,
        az: f64,
        ax: f64,
        ay: Option<f64>,
        rng: &mut SplitMix64,
    ) -> AnalyticPoses {
        let p1 = self.target - r1 * self.tcp;
        let r2 = self.rotate_cam(r1, Vector3::z(), az);
        let r3 = self.rotate_cam(r1, Vector3::x(), ax);
        let p2 = self.centre(&p1, &r2);
        let p3 = self.centre(&p1, &r3);
        let y_step = ay.map(|a| {
            let r4 = self.rotate_cam(&r3, Vector3::z(), a);
            let p4 = self.centre(&p3, &r4);
            self.observe(&r4, &p4, rng)
        });
        AnalyticPoses {
            initial: self.observe(r1, &p1, rng),
            z_rotated: self.observe(&r2, &p2, rng),
            x_rotated: self.observe(&r3, &p3, rng),
            y_step,
        }
    }
}
