//! Steps 3 and 4 (thesis 4.5-4.6): the first stage rotates about the flange by a small angle
//! about z, then x of `W_pi`, each re-centred, and the analytic solution (4.40-4.41) gives a
//! rough TCP; the second stage rotates about the current TCP estimate about z, x and
//! optionally y of `W_pi`, in several passes, and every measurement near the centre is an
//! observation of the image-plane least squares (4.17-4.18 generalised).

use nalgebra::Point3;
use tcpcal_calib::{
    AnalyticPoses, CalibError, TcpEstimate, TipObservation, analytic_tcp, solve_image_plane,
};
use tcpcal_robot::MotionKind;

use super::state::{AxisKind, Goal, Planned, Solved, Stage1Pose, Stage2};
use super::{
    Calibrated, Meas, Phase, Procedure, Step, Then, Transition, frame_from, halving, rot_w,
};
use crate::types::{CheckProblem, Failure, MoveRequest, StepName};

/// Step by which a widened second-stage angle is reduced towards the base angle, degrees.
const WIDEN_STEP_DEG: f64 = 7.5;
/// Fewest observations the depth-filtered least squares must keep to replace the first one.
const MIN_KEPT_OBSERVATIONS: usize = 8;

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
