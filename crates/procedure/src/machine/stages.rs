//! Steps 3 and 4 (thesis 4.5-4.6): the first stage rotates about the flange by a small angle
//! about z, then x of `W_pi`, each re-centred, and the analytic solution (4.40-4.41) gives a
//! rough TCP; the second stage rotates about the current TCP estimate about z, x and
//! optionally y of `W_pi`, in several passes, and every measurement near the centre is an
//! observation of the image-plane least squares (4.17-4.18 generalised).

use nalgebra::{Point3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_calib::{
    AnalyticPoses, CalibError, TcpEstimate, TipObservation, analytic_tcp, solve_image_plane,
};
use tcpcal_geometry::KukaFrame;
use tcpcal_robot::MotionKind;

use super::centring::Goal;
use super::verify::Solved;
use super::{
    Calibrated, Meas, Phase, Procedure, Step, Then, Transition, frame_from, halving, rot_w,
};
use crate::types::{CheckProblem, Failure, MoveRequest, StepName};

/// Step by which a widened second-stage angle is reduced towards the base angle, degrees.
const WIDEN_STEP_DEG: f64 = 7.5;
/// Fewest observations the depth-filtered least squares must keep to replace the first one.
const MIN_KEPT_OBSERVATIONS: usize = 8;

/// The first-stage poses measured so far (pose 1 centred, then pose 2 after z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(super) enum Stage1Pose {
    /// Rotating about z of `W_pi` from pose 1.
    Z { p1: Meas },
    /// Rotating about x of `W_pi` from pose 1; pose 2 is in.
    X { p1: Meas, p2: Meas },
}

impl Stage1Pose {
    /// True for the rotation about x (the second of the first stage).
    pub(super) fn about_x(&self) -> bool {
        matches!(self, Stage1Pose::X { .. })
    }

    fn p1(&self) -> &Meas {
        match self {
            Stage1Pose::Z { p1 } | Stage1Pose::X { p1, .. } => p1,
        }
    }
}

/// Rotation axes of `W_pi` used by the stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub(super) enum AxisKind {
    /// The reference orientation of a pass (no rotation).
    Reference,
    /// About the optical axis.
    Z,
    /// About an image-plane axis (x of `W_pi`, turned by the pass angle).
    X,
    /// About the other image-plane axis.
    Y,
}

/// One planned second-stage orientation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(super) struct Planned {
    pub(super) pass: usize,
    pub(super) kind: AxisKind,
    /// +1 or -1.
    pub(super) sign: f64,
    /// Unit rotation axis in `W_pi`.
    axis: [f64; 3],
}

/// What the second stage has: the rough TCP, the reference pose, the plan and what of it is
/// measured, the least-squares observations and the current TCP estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct Stage2 {
    /// The rough TCP of the first stage, flange frame, mm.
    pub(super) rough_mm: Vector3<f64>,
    /// Reference orientation (pose 1) and its translation centred by its pixel offset (4.15).
    ref_rotation: Rotation3<f64>,
    ref_translation: Vector3<f64>,
    pub(super) plan: Vec<Planned>,
    /// The centred measurement of each planned orientation and its angle, degrees.
    pub(super) done: Vec<Option<(Meas, f64)>>,
    pub(super) observations: Vec<Meas>,
    /// The TCP estimate rotated about, flange frame, mm.
    pub(super) tcp_mm: Vector3<f64>,
}

impl Stage2 {
    /// The reference pose: pose 1's orientation at its translation centred in the image.
    pub(super) fn reference_flange(&self) -> KukaFrame {
        KukaFrame::from_parts(&self.ref_rotation, &self.ref_translation)
    }

    /// The flange pose that turns the reference pose by `angle_deg` about `axis` (in
    /// `W_pi`) around the current TCP estimate.
    fn about_tcp(&self, cal: &Calibrated, axis: &[f64; 3], angle_deg: f64) -> KukaFrame {
        let camera = &cal.camera;
        let (r_ref, t_ref) = (self.ref_rotation, self.ref_translation);
        let c = r_ref * self.tcp_mm + t_ref;
        let q = camera.rotation * rot_w(axis, angle_deg) * camera.rotation.inverse();
        frame_from(&(q * r_ref), &(c + q * (t_ref - c)))
    }
}

impl Procedure {
    /// Pose 2 (about z) or pose 3 (about x) of the first stage: pose 1 rotated about the
    /// flange. Smaller angles are tried when the check refuses.
    pub(super) fn stage1_rotate(
        &self,
        cal: Calibrated,
        pose: Stage1Pose,
        start_deg: f64,
    ) -> Step<Transition> {
        let camera = cal.camera;
        let p1 = *pose.p1();
        let x = pose.about_x();
        let axis = if x { [1.0, 0.0, 0.0] } else { [0.0, 0.0, 1.0] };
        let mut last_reason = CheckProblem::NoAngle {
            min_deg: self.config.min_angle_deg,
        };
        for angle in halving(start_deg, self.config.min_angle_deg) {
            let q = camera.rotation * rot_w(&axis, angle) * camera.rotation.inverse();
            let target = frame_from(&(q * p1.flange.rotation()), &p1.flange.translation());
            match self.plan(target, MotionKind::Ptp) {
                Ok(motion) => {
                    let goal = Goal::Stage1 {
                        pose: Box::new(pose),
                        angle_deg: angle,
                    };
                    return Ok(Transition::new(
                        Phase::Rotated { cal, goal },
                        Then::Checked(motion),
                    )
                    .message(format!(
                        "first stage: rotating {angle:.2} deg about {} of the camera base",
                        if x { "x" } else { "z" }
                    )));
                }
                Err(reason) => last_reason = reason,
            }
        }
        Err(Failure::MotionCheck {
            step: StepName::FirstStage,
            reason: last_reason.into(),
        })
    }

    /// The analytic solution of the first stage (4.40-4.41), then the second stage.
    pub(super) fn rough_tcp(
        &self,
        cal: Calibrated,
        p1: Meas,
        p2: Meas,
        p3: Meas,
    ) -> Step<Transition> {
        let camera = cal.camera;
        let poses = AnalyticPoses {
            initial: p1.observation(),
            z_rotated: p2.observation(),
            x_rotated: p3.observation(),
            y_step: None,
        };
        let est = analytic_tcp(&camera, &poses, &self.config.noise).map_err(|e| {
            Failure::Calibration {
                step: StepName::FirstStage,
                reason: e.into(),
            }
        })?;
        let plan = self.build_plan();
        let stage2 = Stage2 {
            rough_mm: est.tcp_mm,
            // Stage 2 reference: pose 1, translation corrected for its pixel offset (4.15).
            ref_rotation: p1.flange.rotation(),
            ref_translation: p1.observation().centred_translation_mm(&camera),
            done: vec![None; plan.len()],
            plan,
            observations: vec![p1],
            tcp_mm: est.tcp_mm,
        };
        Ok(self
            .stage2_next(cal, Box::new(stage2), 0)?
            .or_message(format!(
                "rough TCP {:.2}, {:.2}, {:.2} mm",
                est.tcp_mm.x, est.tcp_mm.y, est.tcp_mm.z
            )))
    }

    fn build_plan(&self) -> Vec<Planned> {
        let passes = self.config.passes.max(1);
        let mut plan = Vec::new();
        for pass in 0..passes {
            let phi = std::f64::consts::FRAC_PI_2 * pass as f64 / passes as f64;
            let xa = [libm::cos(phi), libm::sin(phi), 0.0];
            let ya = [-libm::sin(phi), libm::cos(phi), 0.0];
            let za = [0.0, 0.0, 1.0];
            plan.push(Planned {
                pass,
                kind: AxisKind::Reference,
                sign: 1.0,
                axis: za,
            });
            for sign in [1.0, -1.0] {
                plan.push(Planned {
                    pass,
                    kind: AxisKind::Z,
                    sign,
                    axis: za,
                });
                plan.push(Planned {
                    pass,
                    kind: AxisKind::X,
                    sign,
                    axis: xa,
                });
                if self.config.y_rotation {
                    plan.push(Planned {
                        pass,
                        kind: AxisKind::Y,
                        sign,
                        axis: ya,
                    });
                }
            }
        }
        plan
    }

    /// Angles to try for a second-stage or verification rotation, widest first: down from
    /// the widened maximum (if configured) in steps, then halving from the base angle.
    pub(super) fn angle_candidates(&self) -> impl Iterator<Item = f64> + use<> {
        let base = self.config.second_stage_angle_deg;
        let widened = self
            .config
            .second_stage_max_angle_deg
            .into_iter()
            .flat_map(move |max| {
                std::iter::successors(Some(max), |a| Some(a - WIDEN_STEP_DEG))
                    .take_while(move |a| *a > base)
            });
        widened.chain(halving(base, self.config.min_angle_deg))
    }

    /// The first of `angles` whose rotation by `sign * angle` about `axis` (in `W_pi`) around
    /// the TCP estimate passes the motion check, and its checked move.
    pub(super) fn rotation_about_tcp(
        &self,
        cal: &Calibrated,
        stage2: &Stage2,
        axis: &[f64; 3],
        sign: f64,
        angles: impl IntoIterator<Item = f64>,
    ) -> Option<(f64, MoveRequest)> {
        angles.into_iter().find_map(|angle| {
            let target = stage2.about_tcp(cal, axis, sign * angle);
            self.plan(target, MotionKind::Ptp).ok().map(|m| (angle, m))
        })
    }

    /// Requests second-stage orientation `index` (or the next feasible one).
    pub(super) fn stage2_next(
        &self,
        cal: Calibrated,
        stage2: Box<Stage2>,
        mut index: usize,
    ) -> Step<Transition> {
        let mut skipped = None;
        while let Some(&planned) = stage2.plan.get(index) {
            let found = if planned.kind == AxisKind::Reference {
                self.rotation_about_tcp(&cal, &stage2, &planned.axis, planned.sign, [0.0])
            } else {
                self.rotation_about_tcp(
                    &cal,
                    &stage2,
                    &planned.axis,
                    planned.sign,
                    self.angle_candidates(),
                )
            };
            if let Some((angle, motion)) = found {
                return Ok(self.stage2_move(cal, stage2, index, angle, motion));
            }
            skipped = Some(format!(
                "second stage: orientation {} skipped, no angle passes the motion check",
                index + 1
            ));
            index += 1;
        }
        let t = self.finish_stage2(cal, stage2)?;
        Ok(match skipped {
            Some(message) => t.or_message(message),
            None => t,
        })
    }

    /// The tip was lost at orientation `index`: the same orientation at `half_deg` or less,
    /// or the next orientation.
    pub(super) fn stage2_retry(
        &self,
        cal: Calibrated,
        stage2: Box<Stage2>,
        index: usize,
        half_deg: f64,
    ) -> Step<Transition> {
        let Some(&planned) = stage2.plan.get(index) else {
            return self.stage2_next(cal, stage2, index + 1);
        };
        let angles = halving(half_deg, self.config.min_angle_deg);
        match self.rotation_about_tcp(&cal, &stage2, &planned.axis, planned.sign, angles) {
            Some((angle, motion)) => Ok(self.stage2_move(cal, stage2, index, angle, motion)),
            None => self.stage2_next(cal, stage2, index + 1),
        }
    }

    fn stage2_move(
        &self,
        cal: Calibrated,
        stage2: Box<Stage2>,
        index: usize,
        angle_deg: f64,
        motion: MoveRequest,
    ) -> Transition {
        let message = format!(
            "second stage: orientation {} of {} ({angle_deg:.1} deg about {:?})",
            index + 1,
            stage2.plan.len(),
            stage2
                .plan
                .get(index)
                .map_or(AxisKind::Reference, |p| p.kind)
        );
        let goal = Goal::Stage2 {
            stage2,
            index,
            angle_deg,
        };
        Transition::new(Phase::Rotated { cal, goal }, Then::Checked(motion)).message(message)
    }

    /// Least squares over every usable second-stage observation.
    ///
    /// The camera constrains the tip to the viewing ray through the reference pixel; the
    /// fitted `W_pi` z may deviate from it by the base's small error, which turns a depth
    /// difference into an image-plane error. Observations whose tip (with the first
    /// solution) lies farther than `max_depth_offset_mm` along the optical axis from the
    /// common point (taken while the rotation centre was still rough) are therefore left
    /// out of the second solution.
    fn solve_all(&self, cal: &Calibrated, stage2: &Stage2) -> Result<TcpEstimate, CalibError> {
        let camera = cal.camera;
        let obs: Vec<TipObservation> = stage2.observations.iter().map(Meas::observation).collect();
        let first = solve_image_plane(&camera, &obs, &self.config.noise)?;
        let depth = |o: &TipObservation| {
            let tip = o.flange * Point3::from(first.tcp_mm);
            camera
                .to_camera(&(tip.coords - first.fixed_point_mm))
                .z
                .abs()
        };
        let kept: Vec<TipObservation> = obs
            .iter()
            .copied()
            .filter(|o| depth(o) <= self.config.max_depth_offset_mm)
            .collect();
        if kept.len() == obs.len() || kept.len() < MIN_KEPT_OBSERVATIONS {
            return Ok(first);
        }
        Ok(solve_image_plane(&camera, &kept, &self.config.noise).unwrap_or(first))
    }

    /// A new TCP estimate to rotate about, once rotations about z and an image-plane axis
    /// are in.
    pub(super) fn update_estimate(&self, cal: &Calibrated, stage2: &mut Stage2) {
        let kinds: Vec<AxisKind> = stage2
            .plan
            .iter()
            .zip(&stage2.done)
            .filter(|(_, d)| d.is_some())
            .map(|(p, _)| p.kind)
            .collect();
        let has_z = kinds.contains(&AxisKind::Z);
        let has_xy = kinds.contains(&AxisKind::X) || kinds.contains(&AxisKind::Y);
        if has_z
            && has_xy
            && let Ok(est) = self.solve_all(cal, stage2)
            && est.tcp_mm.iter().all(|v| v.is_finite())
        {
            stage2.tcp_mm = est.tcp_mm;
        }
    }

    /// The final least squares of the second stage, then the verification.
    fn finish_stage2(&self, cal: Calibrated, mut stage2: Box<Stage2>) -> Step<Transition> {
        let est = self
            .solve_all(&cal, &stage2)
            .map_err(|e| Failure::Calibration {
                step: StepName::SecondStage,
                reason: e.into(),
            })?;
        stage2.tcp_mm = est.tcp_mm;
        let message = format!(
            "TCP {:.3}, {:.3}, {:.3} mm (95 % bound {:.3} mm); verifying",
            est.tcp_mm.x, est.tcp_mm.y, est.tcp_mm.z, est.bound95_mm
        );
        let solved = Solved {
            stage2: *stage2,
            estimate: est,
            residuals_mm: Vec::new(),
        };
        Ok(self
            .verify_next(cal, Box::new(solved), 0)?
            .or_message(message))
    }
}
