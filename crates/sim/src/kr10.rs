//! A KUKA arm (the KR 10 R1100 sixx by default, any `tcpcal_robot::RobotModel` with
//! [`KukaArm::for_model`]) as the simulated controller's [`RobotModel`], on the robot
//! crate's kinematics and limits.
//!
//! PTP to a Cartesian target uses the solution with the target's Status and Turn when it
//! gives them (as a KUKA PTP to an E6POS does), else the one nearest to the current axes.
//! LIN is checked with the robot crate's motion check: a target without solution or outside
//! the limits is refused (the KRL pre-check), a problem on the way (singularity, axis jump,
//! unreachable path point) stops the controller with a message, as a KR C4 stops there.

use nalgebra::{Rotation3, Unit, Vector3};
use tcpcal_geometry::{KukaFrame, rotation_from_abc_deg};
use tcpcal_robot::motion::{
    MotionCheck, MotionConfig, MotionError, MotionKind, MotionTarget, WorkspaceBox,
};
use tcpcal_robot::{Axes, JointLimits, KinematicsError, OpwParameters, turn_bits};

use crate::model::{MoveTarget, PlanError, RobotModel};

/// Half size of the box the twin controller itself allows the TCP in, mm (no limit in practice).
const CONTROLLER_WORKSPACE_MM: f64 = 1.0e6;
/// Largest rotation of one LIN the twin controller allows, deg (no limit in practice).
const CONTROLLER_MAX_STEP_DEG: f64 = 360.0;

/// A KUKA arm with its software limits and axis speeds (default: the KR 10 R1100 sixx).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct KukaArm {
    /// The arm's nominal kinematics.
    pub kinematics: OpwParameters,
    /// Software limits and speeds (`$SOFTN_END`, `$SOFTP_END`, axis speeds).
    pub limits: JointLimits,
    /// How the real arm differs from the nominal kinematics the controller computes with.
    pub errors: RobotErrors,
}

/// Turns of [`RobotErrors::tip_excursion_mm`] about each tool axis, degrees.
pub const EXCURSION_ANGLES_DEG: [f64; 6] = [-30.0, -20.0, -10.0, 10.0, 20.0, 30.0];

/// Kinematic errors of a real arm: the controller reports the nominal forward kinematics
/// of its axes, the camera sees the arm with these errors (true = nominal + error).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotErrors {
    /// Zero (mastering) error of each axis A1..A6, degrees: the true joint angle is the
    /// reported one plus this.
    pub joint_zero_deg: [f64; 6],
    /// Length error of each link, mm, along its nominal offset: A1 height (c1, KR 10 z 400),
    /// A2 offset (a1, x 25), upper arm (c2, x 560), A4 offset (-a2, z 35), forearm (c3, x 515),
    /// wrist to flange (c4, x 80).
    pub link_mm: [f64; 6],
}

impl RobotErrors {
    /// True when the arm is exactly the nominal one.
    pub fn is_none(&self) -> bool {
        self.joint_zero_deg
            .iter()
            .chain(&self.link_mm)
            .all(|v| *v == 0.0)
    }

    /// The flange pose of the real KR 10 for the reported axes ([`RobotErrors::true_flange_of`]).
    pub fn true_flange(&self, axes_deg: &[f64; 6]) -> KukaFrame {
        self.true_flange_of(&OpwParameters::KR10_R1100_SIXX, axes_deg)
    }

    /// The flange pose of the real arm `k` for the reported axes: the chain of the robot
    /// crate's `link_frames` with the link and zero errors applied.
    /// Assumes KUKA's joint signs and offsets (every shipped model has them).
    pub fn true_flange_of(&self, k: &OpwParameters, axes_deg: &[f64; 6]) -> KukaFrame {
        let q: Vec<f64> = axes_deg
            .iter()
            .zip(&self.joint_zero_deg)
            .map(|(a, e)| (a + e).to_radians())
            .collect();
        let l = &self.link_mm;
        let origins = [
            Vector3::new(0.0, 0.0, k.c1_mm + l[0]),
            Vector3::new(k.a1_mm + l[1], 0.0, 0.0),
            Vector3::new(k.c2_mm + l[2], 0.0, 0.0),
            Vector3::new(0.0, 0.0, -k.a2_mm + l[3]),
            Vector3::new(k.c3_mm + l[4], 0.0, 0.0),
            Vector3::new(k.c4_mm + l[5], 0.0, 0.0),
        ];
        let rot = |axis: Unit<Vector3<f64>>, a: f64| Rotation3::from_axis_angle(&axis, a);
        let joints = [
            rot(Vector3::z_axis(), -q[0]),
            rot(Vector3::y_axis(), q[1]),
            rot(Vector3::y_axis(), q[2]),
            rot(Vector3::x_axis(), -q[3]),
            rot(Vector3::y_axis(), q[4]),
            rot(Vector3::x_axis(), -q[5]),
        ];
        let mut p = Vector3::zeros();
        let mut r = Rotation3::identity();
        for (origin, joint) in origins.iter().zip(joints) {
            p += r * origin;
            r *= joint;
        }
        // KUKA FLANGE relative to link 6: +90 deg about Y.
        let flange = r * rotation_from_abc_deg(0.0, 90.0, 0.0);
        KukaFrame::from_parts(&flange, &p)
    }

    /// How far the real tip moves when a controller computing with the nominal kinematics is
    /// given `commanded_tcp_mm` and turns the tool about it by [`EXCURSION_ANGLES_DEG`] about
    /// the tool's x, y and z from `axes_deg`, mm: the figure a TCP is judged by on an arm whose
    /// kinematics are off (there, no TCP keeps the tip still, the true one included).
    /// `None` when a turned pose has no axis solution. `k` is the arm's nominal kinematics.
    pub fn tip_excursion_mm(
        &self,
        k: &OpwParameters,
        axes_deg: &[f64; 6],
        commanded_tcp_mm: &Vector3<f64>,
        true_tcp_mm: &Vector3<f64>,
    ) -> Option<f64> {
        let q0 = Axes(*axes_deg);
        let f0 = k.forward(&q0);
        let r0 = f0.rotation();
        let tip = r0 * commanded_tcp_mm + f0.translation();
        let real_tip = |q: &[f64; 6]| {
            let f = self.true_flange_of(k, q);
            f.rotation() * true_tcp_mm + f.translation()
        };
        let start = real_tip(axes_deg);
        let mut worst: f64 = 0.0;
        for axis in [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()] {
            for deg in EXCURSION_ANGLES_DEG {
                let r = r0 * Rotation3::from_axis_angle(&axis, deg.to_radians());
                let flange = KukaFrame::from_parts(&r, &(tip - r * commanded_tcp_mm));
                let q = k.inverse_continuous(&flange, &q0).ok()?;
                worst = worst.max((real_tip(&q.0) - start).norm());
            }
        }
        Some(worst)
    }
}

/// Turns of [`RobotErrors::tip_accuracy_mm`] about the tool's x and y, degrees: up to the
/// calibration's tilt limit (`ProcedureConfig::second_stage_max_tilt_deg`).
pub const ACCURACY_TILTS_DEG: [f64; 6] = [-30.0, -20.0, -10.0, 10.0, 20.0, 30.0];
/// ... and about its z, degrees: up to its widest turn about the optical axis.
pub const ACCURACY_TURNS_DEG: [f64; 6] = [-45.0, -30.0, -15.0, 15.0, 30.0, 45.0];

impl RobotErrors {
    /// What these errors do to the tip `tcp_mm` (flange frame) of arm `k` at `axes_deg`
    /// and over turns about it by [`ACCURACY_TILTS_DEG`] and [`ACCURACY_TURNS_DEG`], as a
    /// mastering report or a laser tracker would give them: the tip's error (true minus
    /// nominal) fitted as an offset in the base frame (no TCP measurement sees it) plus
    /// one that turns with the flange (a longer or shorter tool), then the largest rest, mm:
    /// `(|flange offset|, largest rest)`. `None` when too few turns have an axis solution
    /// to fit them.
    pub fn tip_accuracy_mm(
        &self,
        k: &OpwParameters,
        axes_deg: &[f64; 6],
        tcp_mm: &Vector3<f64>,
    ) -> Option<(f64, f64)> {
        let q0 = Axes(*axes_deg);
        let f0 = k.forward(&q0);
        let tip = f0.rotation() * tcp_mm + f0.translation();
        let mut samples = vec![(f0.rotation(), self.tip_error(k, axes_deg, tcp_mm))];
        let turns = [
            (Vector3::x_axis(), ACCURACY_TILTS_DEG),
            (Vector3::y_axis(), ACCURACY_TILTS_DEG),
            (Vector3::z_axis(), ACCURACY_TURNS_DEG),
        ];
        for (axis, angles) in turns {
            for deg in angles {
                let r = f0.rotation() * Rotation3::from_axis_angle(&axis, deg.to_radians());
                let flange = KukaFrame::from_parts(&r, &(tip - r * tcp_mm));
                // A turn the arm cannot make there is no turn of the calibration either.
                if let Ok(q) = k.inverse_continuous(&flange, &q0) {
                    samples.push((r, self.tip_error(k, &q.0, tcp_mm)));
                }
            }
        }
        // d_i = w + R_i u in the least-squares sense: the normal equations of [I, R_i].
        let mut ata = nalgebra::Matrix6::<f64>::zeros();
        let mut atb = nalgebra::Vector6::<f64>::zeros();
        for (r, d) in &samples {
            let mut a = nalgebra::Matrix3x6::<f64>::zeros();
            a.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&nalgebra::Matrix3::identity());
            a.fixed_view_mut::<3, 3>(0, 3).copy_from(r.matrix());
            ata += a.transpose() * a;
            atb += a.transpose() * d;
        }
        let x = ata.try_inverse()? * atb;
        let (w, u) = (
            x.fixed_rows::<3>(0).into_owned(),
            x.fixed_rows::<3>(3).into_owned(),
        );
        let rest = samples
            .iter()
            .map(|(r, d)| (d - w - r * u).norm())
            .fold(0.0, f64::max);
        Some((u.norm(), rest))
    }

    /// The real tip minus the nominal one at `axes_deg`, base frame, mm.
    fn tip_error(
        &self,
        k: &OpwParameters,
        axes_deg: &[f64; 6],
        tcp_mm: &Vector3<f64>,
    ) -> Vector3<f64> {
        let nominal = k.forward(&Axes(*axes_deg));
        let real = self.true_flange_of(k, axes_deg);
        (real.rotation() * tcp_mm + real.translation())
            - (nominal.rotation() * tcp_mm + nominal.translation())
    }
}

fn refusal(e: KinematicsError) -> PlanError {
    match e {
        KinematicsError::OutsideLimits { axis, value_deg } if axis >= 1 => {
            PlanError::AxisLimit { axis, value_deg }
        }
        other => PlanError::Unreachable(other.to_string()),
    }
}

impl KukaArm {
    /// The arm of `model` (its kinematics and limits) without kinematic errors.
    pub fn for_model(model: &tcpcal_robot::RobotModel) -> Self {
        Self {
            kinematics: model.kinematics,
            limits: model.limits,
            errors: RobotErrors::default(),
        }
    }

    /// LIN as the controller runs it: the robot crate's motion check (Cartesian
    /// interpolation, singularities, axis jumps), with no workspace box or step limit of its
    /// own (the controller's workspace monitoring is the cell's business; the bridge applies
    /// its stricter check before sending).
    fn check_lin(
        &self,
        current: &Axes,
        flange: &KukaFrame,
        tool: &KukaFrame,
    ) -> Result<[f64; 6], PlanError> {
        let config = MotionConfig {
            limits: self.limits,
            kinematics: self.kinematics,
            workspace: WorkspaceBox {
                min_mm: [-CONTROLLER_WORKSPACE_MM; 3],
                max_mm: [CONTROLLER_WORKSPACE_MM; 3],
            },
            max_step_mm: CONTROLLER_WORKSPACE_MM,
            max_step_deg: CONTROLLER_MAX_STEP_DEG,
            ..MotionConfig::default()
        };
        let target = MotionTarget::Pose {
            pose: flange.compose(tool),
            configuration: None,
        };
        match MotionCheck::new(config).check(current, &target, MotionKind::Lin, tool) {
            Ok(plan) => Ok(plan.target.axes.0),
            // What KRL's INVERSE pre-check sees at the target: refused, nothing moves.
            Err(MotionError::Unreachable(e)) => Err(refusal(e)),
            Err(MotionError::InvalidInput { what }) => Err(PlanError::Unreachable(what)),
            Err(MotionError::JointLimit {
                axis,
                value_deg,
                fraction,
                ..
            }) if fraction >= 1.0 => Err(PlanError::AxisLimit { axis, value_deg }),
            // Found only on the way: the controller stops with a message.
            Err(other) => Err(PlanError::Stop(other.to_string())),
        }
    }
}

impl RobotModel for KukaArm {
    fn flange_pose(&self, axes_deg: &[f64; 6]) -> KukaFrame {
        self.kinematics.forward(&Axes(*axes_deg))
    }

    fn true_flange_pose(&self, axes_deg: &[f64; 6]) -> KukaFrame {
        if self.errors.is_none() {
            self.kinematics.forward(&Axes(*axes_deg))
        } else {
            self.errors.true_flange_of(&self.kinematics, axes_deg)
        }
    }

    fn status_turn(&self, axes_deg: &[f64; 6]) -> (i32, i32) {
        let a = Axes(*axes_deg);
        (
            i32::from(self.kinematics.status_bits(&a)),
            i32::from(turn_bits(&a)),
        )
    }

    fn plan(&self, current_deg: &[f64; 6], target: &MoveTarget) -> Result<[f64; 6], PlanError> {
        let current = Axes(*current_deg);
        match target {
            MoveTarget::Axes(q) => {
                let axes = Axes(*q);
                if !axes.is_finite() {
                    return Err(PlanError::Unreachable(
                        "axis target has a non-finite value".into(),
                    ));
                }
                match self.limits.first_violation(&axes) {
                    Some((i, v)) => Err(PlanError::AxisLimit {
                        axis: i + 1,
                        value_deg: v,
                    }),
                    None => Ok(*q),
                }
            }
            MoveTarget::Ptp { flange, s, t } => {
                let sol = match (s, t) {
                    (Some(s), Some(t)) => {
                        let (Ok(s), Ok(t)) = (u8::try_from(*s), u8::try_from(*t)) else {
                            return Err(PlanError::Unreachable(format!(
                                "Status {s} / Turn {t} are not valid configuration bits"
                            )));
                        };
                        self.kinematics.inverse_with_configuration(
                            flange,
                            s,
                            t,
                            &current,
                            &self.limits,
                        )
                    }
                    _ => self.kinematics.inverse(flange, &current, &self.limits),
                }
                .map_err(refusal)?;
                Ok(sol.axes.0)
            }
            MoveTarget::Lin { flange, tool } => self.check_lin(&current, flange, tool),
        }
    }

    fn max_axis_speed_deg_s(&self) -> [f64; 6] {
        self.limits.speed_deg_s
    }

    fn soft_limits_deg(&self) -> Option<([f64; 6], [f64; 6])> {
        Some((self.limits.min_deg, self.limits.max_deg))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{Controller, ControllerConfig, ControllerEvent, names, status};
    use tcpcal_kuka::MoveType;
    use tcpcal_kuka::krl::KrlValue;

    fn twin() -> Controller {
        Controller::new(
            ControllerConfig {
                noise_sigma_mm: 0.0,
                ..ControllerConfig::default()
            },
            Box::new(KukaArm::default()),
        )
    }

    fn pos_act(c: &Controller) -> KukaFrame {
        KrlValue::parse(&c.read(names::POS_ACT).unwrap())
            .unwrap()
            .as_kuka_frame()
            .unwrap()
    }

    fn run(c: &mut Controller, target: &str, move_type: MoveType) -> Vec<ControllerEvent> {
        let seq: i32 = c.read(names::DONE_SEQ).unwrap().parse::<i32>().unwrap() + 1;
        c.write(names::TARGET, target).unwrap();
        c.write(names::MOVE, &move_type.code().to_string()).unwrap();
        c.write(names::SEQ, &seq.to_string()).unwrap();
        c.write(names::GO, "TRUE").unwrap();
        c.advance(100.0)
    }

    #[test]
    fn the_tip_excursion_judges_a_tcp_by_how_the_nominal_controller_uses_it() {
        let axes = [0.0, -60.0, 100.0, 10.0, 50.0, -5.0];
        let tcp = Vector3::new(4.0, -22.0, 187.0);
        let kr10 = OpwParameters::KR10_R1100_SIXX;
        let perfect = RobotErrors::default();
        let still = perfect.tip_excursion_mm(&kr10, &axes, &tcp, &tcp).unwrap();
        assert!(still < 1e-9, "{still}");
        // On a perfect arm a TCP 0.1 mm off moves the tip by 2 sin(15 deg) * 0.1 at 30 deg.
        let off = Vector3::new(0.1, 0.0, 0.0);
        let moved = perfect
            .tip_excursion_mm(&kr10, &axes, &(tcp + off), &tcp)
            .unwrap();
        let expected = 2.0 * libm::sin(15f64.to_radians()) * 0.1;
        assert!((moved - expected).abs() < 1e-6, "{moved} vs {expected}");
        // A flange 0.3 mm longer than nominal: the true TCP moves the tip, the TCP 0.3 mm
        // further along flange Z (what a calibration sees) keeps it still.
        let longer = RobotErrors {
            link_mm: [0.0, 0.0, 0.0, 0.0, 0.0, 0.3],
            ..RobotErrors::default()
        };
        let seen = tcp + Vector3::new(0.0, 0.0, 0.3);
        assert!(longer.tip_excursion_mm(&kr10, &axes, &seen, &tcp).unwrap() < 1e-6);
        assert!(longer.tip_excursion_mm(&kr10, &axes, &tcp, &tcp).unwrap() > 0.1);
    }

    #[test]
    fn errors_of_zero_give_the_nominal_arm_and_errors_move_the_true_flange() {
        let axes = [10.0, -80.0, 95.0, 20.0, -30.0, 40.0];
        let nominal = OpwParameters::KR10_R1100_SIXX.forward(&Axes(axes));
        let exact = RobotErrors::default().true_flange(&axes);
        assert!((exact.translation() - nominal.translation()).norm() < 1e-9);
        assert!(exact.rotation().angle_to(&nominal.rotation()) < 1e-12);
        let link = RobotErrors {
            link_mm: [0.0, 0.0, 0.5, 0.0, 0.0, 0.0],
            ..RobotErrors::default()
        };
        let d = (link.true_flange(&axes).translation() - nominal.translation()).norm();
        assert!((d - 0.5).abs() < 1e-9, "{d}");
        let zero = RobotErrors {
            joint_zero_deg: [0.0, 0.0, 0.0, 0.0, 0.0, 0.1],
            ..RobotErrors::default()
        };
        let t = zero.true_flange(&axes);
        assert!((t.translation() - nominal.translation()).norm() < 1e-9);
        let angle = t.rotation().angle_to(&nominal.rotation()).to_degrees();
        assert!((angle - 0.1).abs() < 1e-9, "{angle}");
    }

    #[test]
    fn home_pose_and_software_limits_are_reported() {
        let c = twin();
        assert_eq!(c.read("$SOFTN_END[2]").unwrap(), "-190.0");
        assert_eq!(c.read("$SOFTP_END[3]").unwrap(), "156.0");
        let p = pos_act(&c);
        assert!((p.x - 620.0).abs() < 1e-6 && p.y.abs() < 1e-6 && (p.z - 995.0).abs() < 1e-6);
    }

    #[test]
    fn ptp_and_lin_reach_the_target_tcp_with_a_tool() {
        let mut c = twin();
        c.write(names::TOOL, "{X 4.11, Y -21.95, Z 187.58, A 0, B 0, C 0}")
            .unwrap();
        // Tool pointing down, tip at X 650 Y 0 Z 450 (the twin's default cell); S and T
        // of the nearest solution, as the bridge sends them.
        let tool = KukaFrame::new(4.11, -21.95, 187.58, 0.0, 0.0, 0.0);
        let tcp = KukaFrame::new(650.0, 0.0, 450.0, 0.0, 180.0, 0.0);
        let sol = OpwParameters::KR10_R1100_SIXX
            .inverse(
                &tcp.compose(&tool.inverse()),
                &tcpcal_robot::HOME,
                &JointLimits::default(),
            )
            .unwrap();
        let target = format!(
            "{{X 650, Y 0, Z 450, A 0, B 180, C 0, S {}, T {}}}",
            sol.status, sol.turn
        );
        let ev = run(&mut c, &target, MoveType::Ptp);
        assert!(
            matches!(ev.last(), Some(ControllerEvent::Moved(_))),
            "{ev:?}"
        );
        let p = pos_act(&c);
        assert!((p.x - 650.0).abs() < 1e-5 && p.y.abs() < 1e-5 && (p.z - 450.0).abs() < 1e-5);
        let ev = run(
            &mut c,
            "{X 660, Y 5, Z 440, A 0, B 180, C 0}",
            MoveType::Lin,
        );
        assert!(
            matches!(ev.last(), Some(ControllerEvent::Moved(_))),
            "{ev:?}"
        );
        let p = pos_act(&c);
        assert!((p.x - 660.0).abs() < 1e-5 && (p.y - 5.0).abs() < 1e-5);
        assert_eq!(c.read(names::STATUS).unwrap(), status::OK.to_string());
    }

    #[test]
    fn out_of_reach_and_limits_are_refused_like_the_krl_check() {
        let mut c = twin();
        run(
            &mut c,
            "{X 3000, Y 0, Z 450, A 0, B 180, C 0}",
            MoveType::Ptp,
        );
        assert_eq!(
            c.read(names::STATUS).unwrap(),
            status::UNREACHABLE.to_string()
        );
        c.write(names::TARGET_AX, "{A1 0, A2 -90, A3 170, A4 0, A5 0, A6 0}")
            .unwrap();
        run(&mut c, "{X 620}", MoveType::PtpAxes);
        assert_eq!(
            c.read(names::STATUS).unwrap(),
            (status::LIMIT_BASE + 3).to_string()
        );
        assert!(c.move_log().is_empty());
    }

    #[test]
    fn lin_through_the_wrist_singularity_stops_the_controller() {
        // HOME has A5 = 0: a LIN from there starts in the wrist singularity.
        let mut c = twin();
        let ev = run(
            &mut c,
            "{X 650, Y 20, Z 800, A 0, B 90, C 0}",
            MoveType::Lin,
        );
        assert!(
            matches!(ev.last(), Some(ControllerEvent::Stopped { .. })),
            "{ev:?}"
        );
        assert_eq!(c.read(names::GO).unwrap(), "TRUE");
        assert_eq!(c.read(names::STATUS).unwrap(), status::BUSY.to_string());
        assert!(c.stop_message().is_some_and(|m| m.contains("singularity")));
    }
}
