//! Steps 3 and 4 (thesis 4.5-4.6): the first stage rotates about the flange by a small angle
//! about z, then x of `W_pi`, each re-centred, and the analytic solution (4.40-4.41) gives a
//! rough TCP; the second stage rotates about the current TCP estimate about z, x and
//! optionally y of `W_pi`, in several passes, and every measurement near the centre is an
//! observation of the image-plane least squares (4.17-4.18 generalised).

use nalgebra::Point3;
use tcpcal_calib::{
    AnalyticPoses, CalibError, TcpEstimate, TipObservation, analytic_tcp,
    image_plane_worst_shift_mm, solve_image_plane,
};
use tcpcal_robot::MotionKind;

use super::state::{AxisKind, Goal, Planned, Solved, Stage1Pose, Stage2};
use super::{
    Calibrated, Meas, Phase, Procedure, Step, Then, Transition, choice, frame_from, halving, rot_w,
};
use crate::types::{BoundShortfall, BoundTarget, CheckProblem, Failure, MoveRequest, StepName};

/// Step by which a widened second-stage angle is reduced towards the base angle, degrees.
const WIDEN_STEP_DEG: f64 = 7.5;
/// Fewest observations the depth-filtered least squares must keep to replace the first one.
const MIN_KEPT_OBSERVATIONS: usize = 8;
/// The second stage stops at its target bound only after this many orientations.
const MIN_STAGE2_ORIENTATIONS: usize = 4;
/// From this many views on, a bound that cannot reach the target within the plan ends the
/// second stage.
const SCATTER_STOP_VIEWS: usize = 10;
/// A turn ending this close to where the robot stands is no turn, mm ...
const SAME_POSE_MM: f64 = 0.01;
/// ... and degrees.
const SAME_POSE_DEG: f64 = 0.01;
/// Residuals scattering more than this multiple of the noise model name the scatter as why
/// the bound stayed above the target.
const SCATTER_SHARE: f64 = 1.2;

/// How the second stage ended once the arm's own shift of the TCP is added to its bound: a
/// target reached by the views' bound but not with the shift is not reached, for that reason.
fn with_arm_shift(target: BoundTarget, bound95_mm: f64, shift_mm: f64) -> BoundTarget {
    match target {
        BoundTarget::Reached {
            target_mm,
            orientations,
        } if shift_mm > 0.0 && bound95_mm + shift_mm > target_mm => BoundTarget::NotReached {
            target_mm,
            orientations,
            reason: BoundShortfall::ArmErrors { shift_mm },
        },
        other => other,
    }
}

/// True once rotations about z and about an image-plane axis are measured (a turn about a
/// mixed axis counts for either, once two turns are in).
fn has_both_axes(stage2: &Stage2) -> bool {
    let kinds: Vec<AxisKind> = stage2
        .plan
        .iter()
        .zip(&stage2.done)
        .filter(|(p, d)| d.is_some() && p.kind != AxisKind::Reference)
        .map(|(p, _)| p.kind)
        .collect();
    let mixed = kinds.contains(&AxisKind::Mixed);
    let z = kinds.contains(&AxisKind::Z) || mixed;
    let xy = kinds.contains(&AxisKind::X) || kinds.contains(&AxisKind::Y) || mixed;
    z && xy && kinds.len() >= 2
}

/// The unit axis halfway between `z` and `lean * side` (both unit and orthogonal).
fn halfway(z: &[f64; 3], side: &[f64; 3], lean: f64) -> [f64; 3] {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    [
        h * (z[0] + lean * side[0]),
        h * (z[1] + lean * side[1]),
        h * (z[2] + lean * side[2]),
    ]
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
            tried: Vec::new(),
            bound95_mm: None,
            axis_bound95_deg: None,
            best_bound95_mm: None,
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
            if self.config.mixed_axes {
                for side in [xa, ya] {
                    for lean in [1.0, -1.0] {
                        let axis = halfway(&za, &side, lean);
                        for sign in [1.0, -1.0] {
                            plan.push(Planned {
                                pass,
                                kind: AxisKind::Mixed,
                                sign,
                                axis,
                            });
                        }
                    }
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
    /// the TCP estimate passes the motion check, and from whose end the way back to the
    /// start pose passes it too, and its checked move.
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
            let motion = self.plan(target, MotionKind::Ptp).ok()?;
            self.returnable_from(&motion.axes)
                .then_some((angle, motion))
        })
    }

    /// The next second-stage orientation: the one, of those the plan holds and the motion
    /// check allows, whose view is predicted to shrink the TCP's 95 % bound most (module
    /// `choice`); or the final least squares once the bound is below the target, or once
    /// no orientation is left (the cap). `_from` is the orientation just measured.
    pub(super) fn stage2_next(
        &self,
        cal: Calibrated,
        stage2: Box<Stage2>,
        _from: usize,
    ) -> Step<Transition> {
        if let Some(target) = self.target_reached(&cal, &stage2) {
            // The verification turns about the TCP from the reference pose: where the first
            // of them cannot be made from here, back to the reference orientation first.
            if !self.can_verify_from_here(&cal, &stage2)
                && let Some((index, motion)) = self.to_reference(&cal, &stage2)
            {
                return Ok(self.back_to_reference(cal, stage2, index, motion));
            }
            return self.finish_stage2(cal, stage2, target);
        }
        // A bound that, shrinking as one over the root of the views, would not reach the
        // target within the plan: the views scatter more than the model allows (an arm with
        // kinematic errors, a tip measured poorly). More turns would not help: the result
        // ends here with its bound and that reason.
        if self.out_of_reach(&cal, &stage2) {
            let target = self.target_missed(&cal, &stage2, BoundShortfall::RotationsUsed);
            return self.finish_stage2(cal, stage2, target);
        }
        // One more turn would leave too few of the budget's moves for the verification and
        // the way back: the result ends here with its bound.
        if self.budget_spent() {
            let budget = BoundShortfall::MoveBudget {
                moves: self.config.move_budget,
            };
            let target = self.target_missed(&cal, &stage2, budget);
            return self.finish_stage2(cal, stage2, target);
        }
        let noise = self.config.noise;
        let camera = cal.camera;
        let seen: Vec<_> = stage2
            .observations
            .iter()
            .map(|m| m.flange.rotation())
            .collect();
        let info = choice::information(&camera, &noise, &seen);
        let now = choice::tcp_covariance(&camera, &noise, &info).map(|c| choice::bound95(&c));
        // Every orientation left, at the widest angle the motion check allows, scored by
        // the bound its view would leave; best first.
        let mut ranked: Vec<(f64, usize, f64, MoveRequest)> = Vec::new();
        let mut refused = 0;
        for (index, planned) in stage2.plan.iter().enumerate() {
            if planned.kind == AxisKind::Reference || stage2.was_tried(index) {
                continue;
            }
            // Turns about an image-plane axis tilt the tool out of the image plane: they
            // stop at the tilt limit, where its silhouette still gives a true direction.
            let angles: Vec<f64> = self
                .angle_candidates()
                .filter(|a| self.tilt_allows(&cal, &stage2, planned, *a))
                .collect();
            let found = self.rotation_about_tcp(&cal, &stage2, &planned.axis, planned.sign, angles);
            let Some((angle, motion)) = found else {
                refused += 1;
                continue;
            };
            // A turn to where the robot already stands (the same turn of another pass, after
            // a view that could not be centred) would show the same view again.
            if self.already_there(&motion) {
                continue;
            }
            let r = motion.flange.rotation();
            let after = info + choice::information(&camera, &noise, [&r]);
            let score = choice::tcp_covariance(&camera, &noise, &after)
                .map_or(f64::INFINITY, |c| choice::bound95(&c).0);
            ranked.push((score, index, angle, motion));
        }
        ranked.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let Some((predicted, index, angle, motion)) = ranked.into_iter().next() else {
            // No turn passes the motion check from here (a wide turn left the wrist far
            // from the others): back to the reference orientation, a view of its own, and
            // the turns are planned from there again.
            if let Some((index, motion)) = self.to_reference(&cal, &stage2) {
                return Ok(self.back_to_reference(cal, stage2, index, motion));
            }
            let target = self.target_missed(&cal, &stage2, BoundShortfall::RotationsUsed);
            let t = self.finish_stage2(cal, stage2, target)?;
            return Ok(if refused > 0 {
                t.or_message(format!(
                    "second stage: {refused} orientations skipped, no angle passes the motion check"
                ))
            } else {
                t
            });
        };
        let why = match now {
            Some((b, dir)) => format!(
                "{}; predicted 95 % bound {b:.3} -> {predicted:.3} mm",
                choice::largest_bound_words(&camera, &stage2.ref_rotation, &dir)
            ),
            None => format!("predicted 95 % bound {predicted:.3} mm"),
        };
        let t = self.stage2_move(cal, stage2, index, angle, motion);
        let said = t.message.clone().unwrap_or_default();
        Ok(t.message(format!("{said}: {why}")))
    }

    /// True when `motion` ends where the robot was last reported (within 0.01 mm and
    /// 0.01 deg).
    fn already_there(&self, motion: &MoveRequest) -> bool {
        self.robot.is_some_and(|r| {
            let apart_mm = (r.flange.translation() - motion.flange.translation()).norm();
            let apart_deg = r
                .flange
                .rotation()
                .angle_to(&motion.flange.rotation())
                .to_degrees();
            apart_mm < SAME_POSE_MM && apart_deg < SAME_POSE_DEG
        })
    }

    /// True when turning by `angle_deg` as `planned` leaves the tool at most
    /// [`crate::ProcedureConfig::second_stage_max_tilt_deg`] out of the image plane (or no
    /// more than at the reference orientation): a silhouette seen at a slant gives a
    /// biased tip and direction (at 45 deg, tool axes 0.17-0.8 deg off on the twin).
    /// Turns about the tool's own line in the image tilt it little and may go wider.
    fn tilt_allows(
        &self,
        cal: &Calibrated,
        stage2: &Stage2,
        planned: &Planned,
        angle_deg: f64,
    ) -> bool {
        let Some(dir) = stage2.tcp_mm.try_normalize(1e-9) else {
            return angle_deg <= self.config.second_stage_max_tilt_deg + 1e-9;
        };
        let tilt = |r: &nalgebra::Rotation3<f64>| {
            let t = cal.camera.rotation.inverse() * (r * dir);
            libm::asin(t.z.abs().min(1.0)).to_degrees()
        };
        let at_ref = tilt(&stage2.ref_rotation);
        let turned = stage2
            .about_tcp(cal, &planned.axis, planned.sign * angle_deg)
            .rotation();
        tilt(&turned) <= self.config.second_stage_max_tilt_deg.max(at_ref + 1.0)
    }

    /// The next unmeasured reference orientation of the plan (a view like any other) and
    /// its move, when the motion check allows it from here.
    fn to_reference(&self, cal: &Calibrated, stage2: &Stage2) -> Option<(usize, MoveRequest)> {
        let (index, planned) = stage2
            .plan
            .iter()
            .enumerate()
            .find(|(i, p)| p.kind == AxisKind::Reference && !stage2.was_tried(*i))?;
        let (_, motion) =
            self.rotation_about_tcp(cal, stage2, &planned.axis, planned.sign, [0.0])?;
        Some((index, motion))
    }

    fn back_to_reference(
        &self,
        cal: Calibrated,
        stage2: Box<Stage2>,
        index: usize,
        motion: MoveRequest,
    ) -> Transition {
        self.stage2_move(cal, stage2, index, 0.0, motion).message(
            "second stage: back to the reference orientation (no turn passes the motion check from here)"
                .into(),
        )
    }

    /// True when the first verification turn passes the motion check from here.
    fn can_verify_from_here(&self, cal: &Calibrated, stage2: &Stage2) -> bool {
        let (axis, sign) = super::verify::verification_axis(0);
        let tilt = self.config.second_stage_max_tilt_deg;
        let angles = self.angle_candidates().filter(move |a| *a <= tilt + 1e-9);
        self.rotation_about_tcp(cal, stage2, &axis, sign, angles)
            .is_some()
    }

    /// True when a further turn, the verification turns and the way back would take the
    /// calibration past [`crate::ProcedureConfig::move_budget`] moves.
    pub(super) fn budget_spent(&self) -> bool {
        let c = &self.config;
        let after = self.moves + 1 + c.verification_rotations + usize::from(c.return_to_start);
        after > c.move_budget
    }

    /// True once [`SCATTER_STOP_VIEWS`] views are in, the views scatter more than the noise
    /// model allows, and the bound would need more views than the plan holds.
    fn out_of_reach(&self, cal: &Calibrated, stage2: &Stage2) -> bool {
        let n = stage2.measured_count();
        let target = self.config.target_bound95_mm;
        if n < SCATTER_STOP_VIEWS || !(target.is_finite() && target > 0.0) {
            return false;
        }
        let Ok(est) = self.solve_all(cal, stage2) else {
            return false;
        };
        let scatter = est
            .residual_sigma_mm
            .is_some_and(|r| r > SCATTER_SHARE * est.model_sigma_mm);
        let needed = n as f64 * (est.bound95_mm / target).powi(2);
        scatter && needed > stage2.plan.len() as f64
    }

    /// The target reached once the rotations about z and an image-plane axis are in, at
    /// least [`MIN_STAGE2_ORIENTATIONS`] orientations are measured and the latest least
    /// squares' 95 % bound (its residuals' scatter included) is below the target.
    fn target_reached(&self, cal: &Calibrated, stage2: &Stage2) -> Option<BoundTarget> {
        let target = self.config.target_bound95_mm;
        let orientations = stage2.measured_count();
        let positive = target.is_finite() && target > 0.0;
        if !positive || orientations < MIN_STAGE2_ORIENTATIONS || !has_both_axes(stage2) {
            return None;
        }
        let (est, used) = self.solve_kept(cal, stage2).ok()?;
        // More views do not shrink what the arm's own errors can shift the TCP by: once
        // that is above the target, the views stop when their own bound is below it.
        if est.bound95_mm > target.max(self.arm_shift_mm(cal, &used)) {
            return None;
        }
        // The tool axis comes from the same views (6.2): its bound must be down too.
        let axis = super::axis::tool_axis_of(cal, stage2, &est.tcp_mm).ok()?;
        (axis.bound95_deg <= self.config.target_axis_bound95_deg).then_some(BoundTarget::Reached {
            target_mm: target,
            orientations,
        })
    }

    /// Why the bound stayed above the target once the second stage ended for `otherwise`
    /// (the rotations or the moves ran out): the views' scatter where it is above the model.
    fn target_missed(
        &self,
        cal: &Calibrated,
        stage2: &Stage2,
        otherwise: BoundShortfall,
    ) -> BoundTarget {
        let target = self.config.target_bound95_mm;
        let orientations = stage2.measured_count();
        let est = self.solve_all(cal, stage2).ok();
        if let Some(e) = &est
            && e.bound95_mm <= target
        {
            return BoundTarget::Reached {
                target_mm: target,
                orientations,
            };
        }
        let reason = match est.and_then(|e| e.residual_sigma_mm.map(|r| (r, e.model_sigma_mm))) {
            Some((r, m)) if r > SCATTER_SHARE * m => BoundShortfall::Scatter {
                residual_sigma_mm: r,
                model_sigma_mm: m,
            },
            _ => otherwise,
        };
        BoundTarget::NotReached {
            target_mm: target,
            orientations,
            reason,
        }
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
            return self.stage2_next(cal, stage2, index);
        };
        let angles = halving(half_deg, self.config.min_angle_deg);
        match self.rotation_about_tcp(&cal, &stage2, &planned.axis, planned.sign, angles) {
            Some((angle, motion)) => Ok(self.stage2_move(cal, stage2, index, angle, motion)),
            None => self.stage2_next(cal, stage2, index),
        }
    }

    fn stage2_move(
        &self,
        cal: Calibrated,
        mut stage2: Box<Stage2>,
        index: usize,
        angle_deg: f64,
        motion: MoveRequest,
    ) -> Transition {
        stage2.mark_tried(index);
        let (kind, sign) = stage2
            .plan
            .get(index)
            .map_or((AxisKind::Reference, 1.0), |p| (p.kind, p.sign));
        let message = format!(
            "second stage: view {} (turn {:+.1} deg about {} of the camera)",
            stage2.measured_count() + 1,
            sign * angle_deg,
            match kind {
                AxisKind::Reference => "nothing",
                AxisKind::Z => "z (the optical axis)",
                AxisKind::X => "x",
                AxisKind::Y => "y",
                AxisKind::Mixed => "an axis between z and the image plane",
            }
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
        self.solve_kept(cal, stage2).map(|(est, _)| est)
    }

    /// [`Procedure::solve_all`] and the observations its solution used.
    fn solve_kept(
        &self,
        cal: &Calibrated,
        stage2: &Stage2,
    ) -> Result<(TcpEstimate, Vec<TipObservation>), CalibError> {
        self.solve_kept_of(cal, &stage2.observations)
    }

    /// [`Procedure::solve_kept`] over the views `views`.
    fn solve_kept_of(
        &self,
        cal: &Calibrated,
        views: &[Meas],
    ) -> Result<(TcpEstimate, Vec<TipObservation>), CalibError> {
        let camera = cal.camera;
        let obs: Vec<TipObservation> = views.iter().map(Meas::observation).collect();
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
            return Ok((first, obs));
        }
        Ok(
            match solve_image_plane(&camera, &kept, &self.config.noise) {
                Ok(second) => (second, kept),
                Err(_) => (first, obs),
            },
        )
    }

    /// How far the arm's own kinematic errors ([`crate::config::ArmAccuracy`]) can shift
    /// the TCP that `used` gives, mm: the offset that turns with the flange as it is, and
    /// the worst the rest can do through the least squares (0 for an arm without).
    fn arm_shift_mm(&self, cal: &Calibrated, used: &[TipObservation]) -> f64 {
        let arm = self.config.arm_accuracy;
        let rest =
            image_plane_worst_shift_mm(&cal.camera, used, &self.config.noise, arm.tip_spread_mm);
        arm.flange_offset_mm.abs() + rest.unwrap_or(f64::INFINITY)
    }

    /// A new TCP estimate to rotate about, once rotations about z and an image-plane axis
    /// are in.
    pub(super) fn update_estimate(&self, cal: &Calibrated, stage2: &mut Stage2) {
        if has_both_axes(stage2)
            && let Ok(est) = self.solve_all(cal, stage2)
            && est.tcp_mm.iter().all(|v| v.is_finite())
        {
            stage2.tcp_mm = est.tcp_mm;
            stage2.bound95_mm = Some(est.bound95_mm).filter(|b| b.is_finite());
            stage2.best_bound95_mm = match (stage2.best_bound95_mm, stage2.bound95_mm) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => b.or(a),
            };
            stage2.axis_bound95_deg = super::axis::tool_axis_of(cal, stage2, &est.tcp_mm)
                .ok()
                .map(|a| a.bound95_deg)
                .filter(|b| b.is_finite());
        }
    }

    /// The final least squares over the second stage's observations, the verification
    /// views that joined them and the setup's views of the same point ([`Self::final_views`]),
    /// what the arm's errors can shift its TCP by, mm, and how many views it used (the
    /// second stage's solution where the new one fails).
    pub(super) fn final_estimate(
        &self,
        cal: &Calibrated,
        solved: &Solved,
    ) -> (TcpEstimate, f64, usize) {
        let views = self.final_views(cal, &solved.stage2, &solved.estimate);
        match self.solve_kept_of(cal, &views) {
            Ok((est, used)) => {
                let shift = self.arm_shift_mm(cal, &used);
                (est, shift, used.len())
            }
            Err(_) => (
                solved.estimate.clone(),
                solved.arm_shift_mm,
                solved.stage2.observations.len(),
            ),
        }
    }

    /// The views of the final least squares: the second stage's and the verification's,
    /// then those of the camera base and the first stage that are views of the same fixed
    /// point: the tip as near the reference point as a second-stage view's must be, and
    /// (with the second stage's solution `est`) at the depth of its fixed point within
    /// [`crate::ProcedureConfig::max_depth_offset_mm`] (the planar moves along the ray are
    /// not).
    fn final_views(&self, cal: &Calibrated, stage2: &Stage2, est: &TcpEstimate) -> Vec<Meas> {
        let camera = cal.camera;
        let same_point = |m: &Meas| {
            let near =
                (cal.view.reference() - m.tip_px()).norm() <= self.config.max_observation_offset_px;
            let tip = m.flange.to_isometry() * Point3::from(est.tcp_mm);
            let depth = camera.to_camera(&(tip.coords - est.fixed_point_mm)).z.abs();
            near && depth <= self.config.max_depth_offset_mm
        };
        let mut views = stage2.observations.clone();
        for m in &self.setup_views {
            if same_point(m) && !views.contains(m) {
                views.push(*m);
            }
        }
        views
    }

    /// The final least squares of the second stage, then the verification.
    fn finish_stage2(
        &self,
        cal: Calibrated,
        mut stage2: Box<Stage2>,
        bound_target: BoundTarget,
    ) -> Step<Transition> {
        let (est, used) = self
            .solve_kept(&cal, &stage2)
            .map_err(|e| Failure::Calibration {
                step: StepName::SecondStage,
                reason: e.into(),
            })?;
        let arm_shift_mm = self.arm_shift_mm(&cal, &used);
        let bound_target = with_arm_shift(bound_target, est.bound95_mm, arm_shift_mm);
        stage2.tcp_mm = est.tcp_mm;
        stage2.bound95_mm = Some(est.bound95_mm).filter(|b| b.is_finite());
        let message = format!(
            "TCP {:.3}, {:.3}, {:.3} mm ({bound_target}); verifying",
            est.tcp_mm.x, est.tcp_mm.y, est.tcp_mm.z
        );
        let solved = Solved {
            stage2: *stage2,
            estimate: est,
            residuals_mm: Vec::new(),
            bound_target,
            arm_shift_mm,
        };
        Ok(self
            .verify_next(cal, Box::new(solved), 0)?
            .or_message(message))
    }
}
