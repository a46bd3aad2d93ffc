//! Forward and closed-form inverse kinematics of ortho-parallel-wrist (OPW) KUKA arms.
//!
//! An arm is described by its OPW parameters ([`OpwParameters`], the convention of
//! ROS-Industrial's opw_kinematics: c1..c4, a1, a2, b, joint offsets, sign corrections).
//! The maths runs on the KUKA joint chain those parameters describe (ROS-Industrial
//! kuka_experimental; joint values equal the controller's axis values): A1 at z c1 rotating
//! about -Z; A2 at x a1 about +Y; A3 at x c2 about +Y; A4 at z -a2 about -X; A5 at x c3
//! about +Y; A6 at x c4 about -X. For the KR 10 R1100 sixx (the default model):
//! c1 400, a1 25, c2 560, a2 -35, c3 515, c4 80 mm. Every function takes the arm: the
//! methods of [`OpwParameters`] (or of `RobotModel`, which adds its limits), so no caller
//! can compute another arm's poses with the KR 10's numbers. The flange frame is
//! KUKA's FLANGE (the URDF's `tool0`): the last link rotated +90 deg about Y, so +Z points
//! out of the flange. KR 10, all axes 0: flange at {X 1180, Y 0, Z 435, A 0, B 90, C 0}.
//!
//! The wrist is spherical (A4, A5, A6 meet in the wrist centre, c4 behind the flange),
//! so the inverse splits into a position problem for A1..A3 and an orientation problem for
//! A4..A6, each with two branches: up to 8 solutions, plus A4/A6 +-360 deg variants.
//!
//! ## Status and Turn (KUKA S and T)
//!
//! Implemented convention (KUKA KSS "Status"/"Turn"):
//! - S bit 0: 1 when the wrist centre lies behind the A1 axis, i.e. its X in the A1
//!   coordinate system is negative (overhead area); 0 in the basic area.
//! - S bit 1: 1 when A3 >= phi, where phi = atan2(-a2, c3) (KR 10: atan2(35, 515) = 3.888
//!   deg) is the A3 value at which the arm is stretched (A2, A3 and the wrist centre in
//!   line); 0 when A3 < phi.
//!   The usual "elbow up" postures (A3 around +90) have bit 1 set.
//! - S bit 2: 1 when A5 <= 0, 0 when A5 > 0.
//! - T bit i (i = 0..5): 1 when axis A(i+1) < 0, 0 when it is >= 0.
//!
//! So HOME has S 6 ('B110', A5 = 0 counts as "<= 0") and T 2 ('B000010').

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_geometry::{KukaFrame, rotation_from_abc_deg, wrap_deg};

use crate::limits::{Axes, JointLimits};

pub use crate::opw::OpwParameters;

/// Below this |sin A5| the wrist is treated as exactly singular in the inverse (A4 and A6
/// then rotate about the same line; only A4 + A6 is defined and A4 is kept from `near`).
const WRIST_SINGULAR_SIN: f64 = 1e-10;
/// Below this distance (mm) of the wrist centre from the A1 axis, A1 is undetermined
/// and is kept from `near`.
const SHOULDER_SINGULAR_MM: f64 = 1e-9;
/// Relative slack on the elbow cosine: targets this little beyond full reach are clamped
/// onto it instead of refused (rounding of FK output at the stretched position).
const REACH_SLACK: f64 = 1e-12;

/// Why no axis values reach a pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// A component of the pose is NaN or infinite.
    #[error("the target pose has a non-finite component; send numbers in mm and degrees")]
    NonFinitePose,
    /// The wrist centre is farther from (or closer to) the A2 axis than the arm can reach.
    #[error(
        "pose out of reach: the wrist centre is {distance_mm:.1} mm from the A2 axis, the arm reaches {min_mm:.1}..{max_mm:.1} mm; move the target closer to the robot"
    )]
    OutOfReach {
        /// Distance of the wrist centre from the A2 axis in mm.
        distance_mm: f64,
        /// Smallest reachable distance in mm.
        min_mm: f64,
        /// Largest reachable distance in mm.
        max_mm: f64,
    },
    /// Geometric solutions exist but every one of them violates a software limit.
    #[error(
        "pose reachable only outside the software limits (nearest: A{axis} = {value_deg:.2} deg); choose another orientation or position"
    )]
    OutsideLimits {
        /// Axis number 1..6 of the first violated limit of the nearest geometric solution.
        axis: usize,
        /// Its value in degrees.
        value_deg: f64,
    },
    /// No solution within the limits has the requested Status and Turn.
    #[error(
        "no solution with Status {status} and Turn {turn} within the limits; {available} other solution(s) exist, drop S/T or pick one of them"
    )]
    NoMatchingConfiguration {
        /// Requested Status.
        status: u8,
        /// Requested Turn.
        turn: u8,
        /// How many solutions within the limits exist with other S/T.
        available: usize,
    },
}

/// One inverse-kinematics solution with KUKA's configuration bits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IkSolution {
    /// Axis values in degrees.
    pub axes: Axes,
    /// KUKA Status S (module doc).
    pub status: u8,
    /// KUKA Turn T (module doc).
    pub turn: u8,
}

/// The frames of the kinematic chain in the base frame, mm: for the 3D preview and checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkFrames {
    /// Frames of the links moved by A1..A6 (URDF `link_1`..`link_6`), each at its joint
    /// origin with the URDF's orientation (x along the arm at all-zero axes).
    pub links: [Isometry3<f64>; 6],
    /// KUKA FLANGE frame (URDF `tool0`): +Z out of the flange.
    pub flange: Isometry3<f64>,
}

/// KUKA Turn T of the axes: bit i set when axis A(i+1) is negative.
pub fn turn_bits(axes: &Axes) -> u8 {
    axes.0
        .iter()
        .enumerate()
        .filter(|(_, v)| **v < 0.0)
        .fold(0, |t, (i, _)| t | (1 << i))
}

impl OpwParameters {
    /// The A3 value in degrees at which the arm is stretched (S bit 1 flips there):
    /// atan2(-a2, c3), on the KUKA chain.
    pub fn stretched_a3_deg(&self) -> f64 {
        libm::atan2(-self.a2_mm, self.c3_mm).to_degrees()
    }

    /// The flange pose in the base frame for the given axes (KUKA FLANGE frame, +Z out).
    pub fn forward(&self, axes: &Axes) -> KukaFrame {
        let (p, r) = self.flange_position_rotation(axes);
        let f = KukaFrame::from_parts(&r, &p);
        // `+ 0.0` turns -0.0 into 0.0 so that printed poses read naturally.
        KukaFrame::new(
            f.x + 0.0,
            f.y + 0.0,
            f.z + 0.0,
            f.a + 0.0,
            f.b + 0.0,
            f.c + 0.0,
        )
    }

    /// [`OpwParameters::forward`] as a rigid transform (flange to base, mm).
    pub fn forward_isometry(&self, axes: &Axes) -> Isometry3<f64> {
        let (p, r) = self.flange_position_rotation(axes);
        Isometry3::from_parts(
            Translation3::from(p),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }

    /// Closed-form flange position and rotation: arm in the A1 plane, then the wrist.
    fn flange_position_rotation(&self, axes: &Axes) -> (Vector3<f64>, Rotation3<f64>) {
        let [q1, q2, q3, q4, q5, q6] = self.chain_axes(axes).to_radians();
        let a4_offset = -self.a2_mm;
        let (s2, c2) = libm::sincos(q2);
        let (s23, c23) = libm::sincos(q2 + q3);
        // Wrist centre in the A1 frame's x-z plane (rotation about +Y maps x to (cos, -sin)).
        let u = self.a1_mm + self.c2_mm * c2 + self.c3_mm * c23 + a4_offset * s23;
        let v = self.c1_mm - self.c2_mm * s2 - self.c3_mm * s23 + a4_offset * c23;
        let r1 = rot_z(-q1);
        let wrist_centre = r1 * Vector3::new(u, 0.0, v);
        let r6 = r1 * rot_y(q2 + q3) * rot_x(-q4) * rot_y(q5) * rot_x(-q6);
        let p = wrist_centre + r6 * Vector3::new(self.c4_mm, 0.0, 0.0);
        (p, r6 * flange_from_link6())
    }

    /// Every link frame (of the KUKA chain, joint origins as in kuka_experimental's
    /// KR AGILUS URDFs) and the flange frame for the given axes.
    pub fn link_frames(&self, axes: &Axes) -> LinkFrames {
        let q = self.chain_axes(axes).to_radians();
        // (joint origin offset in the parent link, rotation of the joint) per link.
        let origins = [
            Vector3::new(0.0, 0.0, self.c1_mm),
            Vector3::new(self.a1_mm, 0.0, 0.0),
            Vector3::new(self.c2_mm, 0.0, 0.0),
            Vector3::new(0.0, 0.0, -self.a2_mm),
            Vector3::new(self.c3_mm, 0.0, 0.0),
            Vector3::new(self.c4_mm, 0.0, 0.0),
        ];
        let joints = [
            rot_z(-q[0]),
            rot_y(q[1]),
            rot_y(q[2]),
            rot_x(-q[3]),
            rot_y(q[4]),
            rot_x(-q[5]),
        ];
        let mut p = Vector3::zeros();
        let mut r = Rotation3::identity();
        let mut links = [Isometry3::identity(); 6];
        for ((link, origin), joint) in links.iter_mut().zip(origins).zip(joints) {
            p += r * origin;
            r *= joint;
            *link = Isometry3::from_parts(
                Translation3::from(p),
                UnitQuaternion::from_rotation_matrix(&r),
            );
        }
        let flange = Isometry3::from_parts(
            Translation3::from(p),
            UnitQuaternion::from_rotation_matrix(&(r * flange_from_link6())),
        );
        LinkFrames { links, flange }
    }

    /// The wrist centre (intersection of A4, A5, A6) in the base frame for a flange pose, mm.
    pub fn wrist_centre(&self, flange: &KukaFrame) -> Vector3<f64> {
        let r = flange.rotation();
        // The A6 axis is the flange +Z; the wrist centre lies c4 behind the flange face.
        flange.translation() - r * Vector3::new(0.0, 0.0, self.c4_mm)
    }

    /// X of the wrist centre in the A1 coordinate system (negative: overhead area), mm.
    pub fn wrist_centre_x_in_a1_mm(&self, axes: &Axes) -> f64 {
        let [_, q2, q3, ..] = self.chain_axes(axes).to_radians();
        self.a1_mm + self.c2_mm * libm::cos(q2) + self.c3_mm * libm::cos(q2 + q3)
            - self.a2_mm * libm::sin(q2 + q3)
    }

    /// KUKA Status S of the axes (convention in the module doc), on the KUKA chain.
    pub fn status_bits(&self, axes: &Axes) -> u8 {
        let chain = self.chain_axes(axes);
        let mut s = 0;
        if self.wrist_centre_x_in_a1_mm(axes) < 0.0 {
            s |= 1;
        }
        if chain.0[2] >= self.stretched_a3_deg() {
            s |= 2;
        }
        if chain.0[4] <= 0.0 {
            s |= 4;
        }
        s
    }

    /// The solution for `axes` with its Status and Turn.
    pub fn solution(&self, axes: Axes) -> IkSolution {
        // `+ 0.0` turns -0.0 into 0.0 (same axis value, reads naturally when printed).
        let axes = Axes(axes.0.map(|v| v + 0.0));
        IkSolution {
            axes,
            status: self.status_bits(&axes),
            turn: turn_bits(&axes),
        }
    }

    /// All inverse-kinematics solutions of a flange pose within `limits`, nearest to `near`
    /// first (nearest = smallest largest-axis-difference, i.e. the fastest synchronous PTP;
    /// ties broken by the sum of squares). Includes the +-360 deg variants of every axis that
    /// fit the limits (in practice A4 and A6). At a wrist singularity (A5 = 0) A4 is taken
    /// from `near`, at a shoulder singularity (wrist centre on the A1 axis) A1 is.
    pub fn inverse_all(
        &self,
        flange: &KukaFrame,
        near: &Axes,
        limits: &JointLimits,
    ) -> Result<Vec<IkSolution>, KinematicsError> {
        let raw = self.geometric_solutions(flange, near)?;
        let mut out: Vec<IkSolution> = Vec::new();
        for deg in &raw {
            // Per axis: the value and its +-360 variants that fit the limits.
            let candidates: Vec<Vec<f64>> = (0..6)
                .map(|i| {
                    [deg.0[i], deg.0[i] - 360.0, deg.0[i] + 360.0]
                        .into_iter()
                        .filter(|v| limits.axis_ok(i, *v))
                        .collect()
                })
                .collect();
            let mut combos = vec![[0.0; 6]];
            for (i, cands) in candidates.iter().enumerate() {
                combos = combos
                    .iter()
                    .flat_map(|c| {
                        cands.iter().map(move |v| {
                            let mut n = *c;
                            n[i] = *v;
                            n
                        })
                    })
                    .collect();
            }
            out.extend(combos.into_iter().map(|c| self.solution(Axes(c))));
        }
        if out.is_empty() {
            // Report the first violated limit of the geometrically nearest solution.
            let nearest = raw.iter().min_by(|a, b| {
                a.max_abs_diff_deg(near)
                    .total_cmp(&b.max_abs_diff_deg(near))
            });
            let (axis, value_deg) = nearest
                .and_then(|a| limits.first_violation(a))
                .unwrap_or((0, f64::NAN));
            return Err(KinematicsError::OutsideLimits {
                axis: axis + 1,
                value_deg,
            });
        }
        out.sort_by(|a, b| {
            let key = |s: &IkSolution| {
                (
                    s.axes.max_abs_diff_deg(near),
                    s.axes
                        .0
                        .iter()
                        .zip(near.0)
                        .map(|(x, y)| (x - y) * (x - y))
                        .sum::<f64>(),
                )
            };
            let (ka, kb) = (key(a), key(b));
            ka.0.total_cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
        });
        out.dedup_by(|a, b| a.axes.max_abs_diff_deg(&b.axes) < 1e-9);
        Ok(out)
    }

    /// The solution within `limits` nearest to `near` (see [`OpwParameters::inverse_all`]).
    pub fn inverse(
        &self,
        flange: &KukaFrame,
        near: &Axes,
        limits: &JointLimits,
    ) -> Result<IkSolution, KinematicsError> {
        self.inverse_all(flange, near, limits)?
            .into_iter()
            .next()
            .ok_or(KinematicsError::OutsideLimits {
                axis: 0,
                value_deg: f64::NAN,
            })
    }

    /// The solution within `limits` with the given Status and Turn (what a KUKA PTP to an
    /// E6POS with S and T does); the one nearest to `near` if several match.
    pub fn inverse_with_configuration(
        &self,
        flange: &KukaFrame,
        status: u8,
        turn: u8,
        near: &Axes,
        limits: &JointLimits,
    ) -> Result<IkSolution, KinematicsError> {
        let all = self.inverse_all(flange, near, limits)?;
        let available = all.len();
        all.into_iter()
            .find(|s| s.status == status && s.turn == turn)
            .ok_or(KinematicsError::NoMatchingConfiguration {
                status,
                turn,
                available,
            })
    }

    /// The solution that continues smoothly from `near`, limits not applied: of the
    /// geometric solutions, each axis shifted by whole turns to the value nearest `near`,
    /// the one with the smallest largest-axis change. This is what a controller follows
    /// along a LIN path; check the result against the limits afterwards.
    pub fn inverse_continuous(
        &self,
        flange: &KukaFrame,
        near: &Axes,
    ) -> Result<Axes, KinematicsError> {
        let raw = self.geometric_solutions(flange, near)?;
        raw.iter()
            .map(|q| {
                let mut a = *q;
                for (v, n) in a.0.iter_mut().zip(near.0) {
                    *v = n + wrap_deg(*v - n);
                }
                a
            })
            .min_by(|a, b| {
                a.max_abs_diff_deg(near)
                    .total_cmp(&b.max_abs_diff_deg(near))
            })
            .ok_or(KinematicsError::NonFinitePose)
    }

    /// The geometric solutions as this arm's axis values in degrees (computed on the KUKA
    /// chain with A4/A6 wrapped into (-pi, pi], no limits applied).
    fn geometric_solutions(
        &self,
        flange: &KukaFrame,
        near: &Axes,
    ) -> Result<Vec<Axes>, KinematicsError> {
        if !flange.is_finite() {
            return Err(KinematicsError::NonFinitePose);
        }
        let (c1, c2, c3) = (self.c1_mm, self.c2_mm, self.c3_mm);
        let a4_offset = -self.a2_mm;
        let near_rad = self.chain_axes(near).to_radians();
        let r_flange = flange.rotation();
        let wc = self.wrist_centre(flange);
        let radial = libm::hypot(wc.x, wc.y);
        // A1 rotates about -Z: the wrist centre is Rz(-q1) * (u, 0, v).
        let q1_front = if radial < SHOULDER_SINGULAR_MM {
            wrap_rad(near_rad[0])
        } else {
            -libm::atan2(wc.y, wc.x)
        };
        let forearm = libm::hypot(c3, a4_offset);
        let phi = libm::atan2(a4_offset, c3);
        let max_reach = c2 + forearm;
        let min_reach = (c2 - forearm).abs();
        let mut out = Vec::with_capacity(8);
        let mut front_distance = None;
        for (q1, u) in [
            (q1_front, radial),
            (wrap_rad(q1_front + std::f64::consts::PI), -radial),
        ] {
            // Wrist centre relative to the A2 axis in the arm plane.
            let du = u - self.a1_mm;
            let dv = wc.z - c1;
            let d2 = du * du + dv * dv;
            front_distance.get_or_insert(d2.sqrt());
            // Law of cosines: |d|^2 = L2^2 + L3^2 + 2 L2 L3 cos(q3 - phi).
            let k = (d2 - c2 * c2 - forearm * forearm) / (2.0 * c2 * forearm);
            if !(-1.0 - REACH_SLACK..=1.0 + REACH_SLACK).contains(&k) {
                continue;
            }
            let elbow = libm::acos(k.clamp(-1.0, 1.0));
            let elbows: &[f64] = if elbow == 0.0 {
                &[0.0]
            } else {
                &[elbow, -elbow]
            };
            for e in elbows {
                let q3 = phi + e;
                let (s3, c3s) = libm::sincos(q3);
                // Wrist centre in the A2 link frame before A2 rotates (x, z components).
                let wu = c2 + c3 * c3s + a4_offset * s3;
                let wv = -c3 * s3 + a4_offset * c3s;
                // Rotation about +Y by q2 turns the x-z plane by -q2.
                let q2 = wrap_rad(libm::atan2(wv, wu) - libm::atan2(dv, du));
                let r03 = rot_z(-q1) * rot_y(q2 + q3);
                let m_rot = r03.inverse() * r_flange * flange_from_link6().inverse();
                // m = Rx(-q4) Ry(q5) Rx(-q6): an X-Y-X Euler decomposition.
                let m = m_rot.matrix();
                let s5 = libm::hypot(m[(1, 0)], m[(2, 0)]);
                let c5 = m[(0, 0)];
                if s5 < WRIST_SINGULAR_SIN {
                    if c5 < 0.0 {
                        // A5 = 180 deg: far outside any A5 limit.
                        continue;
                    }
                    // m = Rx(-(q4 + q6)).
                    let sum = -libm::atan2(m[(2, 1)], m[(1, 1)]);
                    let q4 = wrap_rad(near_rad[3]);
                    out.push([q1, q2, q3, q4, 0.0, sum - q4]);
                    continue;
                }
                let q5 = libm::atan2(s5, c5);
                let q4 = -libm::atan2(m[(1, 0)], -m[(2, 0)]);
                for (q4, q5) in [(q4, q5), (wrap_rad(q4 + std::f64::consts::PI), -q5)] {
                    // A6 from the residual rotation, so that the solution reproduces the pose
                    // exactly even where A4 is ill-conditioned (|sin A5| tiny).
                    let rest = (rot_x(-q4) * rot_y(q5)).inverse() * m_rot;
                    let q6 = -libm::atan2(rest[(2, 1)], rest[(1, 1)]);
                    out.push([q1, q2, q3, q4, q5, q6]);
                }
            }
        }
        if out.is_empty() {
            return Err(KinematicsError::OutOfReach {
                distance_mm: front_distance.unwrap_or(f64::NAN),
                min_mm: min_reach,
                max_mm: max_reach,
            });
        }
        Ok(out
            .into_iter()
            .map(|q| self.axes_from_chain(&Axes::from_radians(q)))
            .collect())
    }
}

/// Angle wrapped into (-pi, pi].
fn wrap_rad(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let mut w = a % tau;
    if w <= -std::f64::consts::PI {
        w += tau;
    } else if w > std::f64::consts::PI {
        w -= tau;
    }
    w
}

/// URDF `tool0` (KUKA FLANGE) relative to `link_6`: +90 deg about Y, so +Z points along
/// the last link's +X, out of the flange.
fn flange_from_link6() -> Rotation3<f64> {
    rotation_from_abc_deg(0.0, 90.0, 0.0)
}

fn rot_x(a: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::x_axis(), a)
}

fn rot_y(a: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::y_axis(), a)
}

fn rot_z(a: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), a)
}
