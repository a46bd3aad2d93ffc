//! Requests out, answers in: request ids, the motion check before every move, lost replies
//! (re-read the pose, resend a move that did not run), frame retries (also of a tip the
//! `checks` rejected) and the area of interest. Nothing here decides what the calibration
//! does next; measurements go on to [`Procedure::on_measurement`].

use serde::{Deserialize, Serialize};
use tcpcal_geometry::KukaFrame;
use tcpcal_robot::{MotionKind, MotionTarget};

use super::{Meas, Phase, Procedure, RobotState, Step, View};
use crate::types::{
    CheckProblem, DetectionProblem, Failure, InputError, MoveRequest, Observation, Request, Roi,
    TipMeasurement,
};

/// A lost reply is followed by at most this many pose reads.
const MAX_POSE_READS: usize = 3;
/// After a lost reply the robot counts as at a pose closer than this, mm.
const AT_POSE_MM: f64 = 0.2;
/// ... and turned less than this from it, degrees.
const AT_POSE_DEG: f64 = 0.05;
/// Frames lost in a row before the camera counts as gone.
const MAX_LOST_FRAMES: usize = 3;

/// What the outstanding request is for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Pending {
    /// Reading the pose at the start or after a lost reply.
    ReadPose {
        after_lost: Option<LostMove>,
        reads: usize,
    },
    /// A move.
    Move { motion: MoveRequest, resent: bool },
    /// A frame.
    Grab {
        roi: Option<Roi>,
        attempt: usize,
        lost: usize,
    },
}

/// A move whose reply was lost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(super) struct LostMove {
    motion: MoveRequest,
    /// The pose before the move.
    from: KukaFrame,
    resent: bool,
}

/// The outstanding request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct Outstanding {
    pub(super) request: Request,
    pending: Pending,
    /// True once [`Procedure::poll`] handed it out.
    pub(super) issued: bool,
}

/// Distance (mm) and angle (deg) between two flange poses.
fn distance(a: &KukaFrame, b: &KukaFrame) -> (f64, f64) {
    let t = (a.translation() - b.translation()).norm();
    let r = a.rotation().angle_to(&b.rotation()).to_degrees();
    (t, r)
}

impl Procedure {
    /// The tip in a frame, through the told camera response if the config has one, else
    /// through the response pooled over the run's frames (this one's added).
    fn detect(
        &mut self,
        image: &tcpcal_vision::GrayImage,
    ) -> Result<tcpcal_vision::Measurement, tcpcal_vision::VisionError> {
        crate::config::detect_through(
            self.config.camera_response.as_ref(),
            &mut self.response_pool,
            image,
        )
    }

    /// After the state was restored from storage: whatever was in flight when the session
    /// ended is re-synchronised (a move becomes a pose read that finds out whether it
    /// happened; a frame or pose read is requested again under a new id).
    pub fn resume_after_restart(&mut self) {
        let Some(o) = self.outstanding.take() else {
            return;
        };
        match o.pending {
            Pending::Move { motion, resent } => self.read_after_lost_move(motion, resent),
            Pending::ReadPose { after_lost, reads } => self.issue_read(after_lost, reads),
            Pending::Grab { roi, attempt, lost } => self.issue_grab_with(roi, attempt, lost),
        }
    }

    fn new_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    pub(super) fn issue_read(&mut self, after_lost: Option<LostMove>, reads: usize) {
        let id = self.new_id();
        self.outstanding = Some(Outstanding {
            request: Request::ReadPose { id },
            pending: Pending::ReadPose { after_lost, reads },
            issued: false,
        });
    }

    /// A move was sent but its outcome is unknown: read the pose to find out whether it ran.
    fn read_after_lost_move(&mut self, motion: MoveRequest, resent: bool) {
        let from = self.robot.map_or(motion.flange, |r| r.flange);
        self.issue_read(
            Some(LostMove {
                motion,
                from,
                resent,
            }),
            0,
        );
    }

    fn issue_grab_with(&mut self, roi: Option<Roi>, attempt: usize, lost: usize) {
        let id = self.new_id();
        self.outstanding = Some(Outstanding {
            request: Request::Grab { id, roi },
            pending: Pending::Grab { roi, attempt, lost },
            issued: false,
        });
    }

    /// A frame: a square around the reference point once the camera base is known.
    fn issue_grab(&mut self) {
        let roi = self.roi();
        self.issue_grab_with(roi, 0, 0);
    }

    /// The area of interest of the next frame: none before the pixel scale is known (a crop
    /// sized in pixels cuts a tool whose size in pixels is unknown: at 0.006 mm/px a 5 mm
    /// planar move is 830 px and a 1024 px crop cut a 2 mm rod into a cone's apex, issue
    /// 29); afterwards centred on where the tip is expected, its side from the scale: the
    /// tool's part around the tip ([`ProcedureConfig::roi_tool_mm`] each way) and the tip
    /// check's margin, at least [`ProcedureConfig::roi_px`].
    ///
    /// [`ProcedureConfig::roi_tool_mm`]: crate::ProcedureConfig::roi_tool_mm
    /// [`ProcedureConfig::roi_px`]: crate::ProcedureConfig::roi_px
    fn roi(&self) -> Option<Roi> {
        let View { size: (w, h), .. } = self.view?;
        // Centred where the first fit predicts the tip during the repeated planar moves
        // (they cross the view), at the reference point once centring has begun.
        let (r, camera) = match &self.phase {
            Phase::Base(b) => {
                let (Some(c), Some(robot), Some(last)) = (b.refine, self.robot, b.samples.last())
                else {
                    return None;
                };
                let d = robot.flange.translation() - last.flange.translation();
                let p = last.tip_px() + super::checks::image_shift(&c, &d);
                if !p.iter().all(|v| v.is_finite()) {
                    return None;
                }
                ([p.x, p.y], c)
            }
            Phase::Start
            | Phase::GivenBase(_)
            | Phase::Returning { .. }
            | Phase::Finished { .. } => {
                return None;
            }
            Phase::Rotated { cal, .. }
            | Phase::Centring { cal, .. }
            | Phase::Verify { cal, .. } => (cal.view.reference_px, cal.camera),
        };
        let side = roi_side_px(
            self.config.roi_px,
            self.config.roi_tool_mm,
            self.config.max_tip_disagreement_px,
            camera.alpha_mm_per_px.min(camera.beta_mm_per_px),
        )?;
        if side >= w || side >= h {
            return None;
        }
        let x = (r[0] - side as f64 / 2.0)
            .round()
            .clamp(0.0, (w - side) as f64) as usize;
        let y = (r[1] - side as f64 / 2.0)
            .round()
            .clamp(0.0, (h - side) as f64) as usize;
        Some(Roi {
            x,
            y,
            width: side,
            height: side,
        })
    }

    /// The smallest distance of any axis to its limits, degrees.
    pub(super) fn limit_margin_deg(&self, axes: &tcpcal_robot::Axes) -> f64 {
        let l = &self.check.config.limits;
        axes.0
            .iter()
            .zip(l.min_deg.iter().zip(l.max_deg.iter()))
            .map(|(a, (lo, hi))| (a - lo).min(hi - a))
            .fold(f64::INFINITY, f64::min)
    }

    /// Checks a move from the last reported axes; the plan or the check's reason.
    pub(super) fn plan(
        &self,
        flange: KukaFrame,
        kind: MotionKind,
    ) -> Result<MoveRequest, CheckProblem> {
        let Some(robot) = self.robot else {
            return Err(CheckProblem::PoseUnknown);
        };
        if !flange.is_finite() {
            return Err(CheckProblem::NonFiniteTarget);
        }
        let target = MotionTarget::Pose {
            pose: flange,
            configuration: None,
        };
        let plan = self
            .check
            .check(&robot.axes, &target, kind, &KukaFrame::identity())?;
        Ok(MoveRequest {
            flange,
            kind,
            status: plan.target.status,
            turn: plan.target.turn,
            axes: plan.target.axes,
            from_axes: robot.axes,
            duration_s: plan.duration_s,
            to_axes: false,
        })
    }

    pub(super) fn issue_move(&mut self, motion: MoveRequest, resent: bool) -> Step {
        if self.moves >= self.config.max_moves {
            return Err(Failure::MoveBudget {
                max_moves: self.config.max_moves,
            });
        }
        self.issue_counted(motion, resent);
        Ok(())
    }

    /// The move back to the start pose: outside the budget (a calibration that used it all
    /// still goes back), counted with the others.
    pub(super) fn issue_return(&mut self, motion: MoveRequest) {
        self.issue_counted(motion, false);
    }

    fn issue_counted(&mut self, motion: MoveRequest, resent: bool) {
        self.moves += 1;
        if motion.duration_s.is_finite() {
            self.motion_time_s += motion.duration_s.max(0.0);
        }
        let id = self.new_id();
        self.outstanding = Some(Outstanding {
            request: Request::Move { id, motion },
            pending: Pending::Move { motion, resent },
            issued: false,
        });
    }

    /// Takes the answer to the outstanding request. A stale or mismatched observation is
    /// rejected and changes nothing.
    pub fn handle(&mut self, obs: Observation) -> Result<(), InputError> {
        if self.is_finished() {
            return Err(InputError::Finished);
        }
        let expected = self.outstanding.as_ref().map(|o| o.request.id());
        if expected != Some(obs.id()) {
            return Err(InputError::UnexpectedId {
                got: obs.id(),
                expected,
            });
        }
        let Some(out) = self.outstanding.take() else {
            return Err(InputError::UnexpectedId {
                got: obs.id(),
                expected,
            });
        };
        let id = obs.id();
        let r = match (out.pending.clone(), obs) {
            (Pending::ReadPose { after_lost, .. }, Observation::Pose { flange, axes, .. }) => {
                if !flange.is_finite() || !axes.is_finite() {
                    self.outstanding = Some(out);
                    return Err(InputError::NonFinite {
                        what: "reported pose",
                    });
                }
                let state = RobotState { flange, axes };
                self.robot = Some(state);
                if after_lost.is_none() && self.start.is_none() {
                    self.start = Some(state);
                }
                self.after_pose_read(after_lost)
            }
            (Pending::ReadPose { after_lost, reads }, Observation::ReplyLost { .. }) => {
                if reads + 1 >= MAX_POSE_READS {
                    Err(Failure::ControllerLost { step: self.step() })
                } else {
                    self.message = "no reply from the controller; reading the pose again".into();
                    self.issue_read(after_lost, reads + 1);
                    Ok(())
                }
            }
            (Pending::Move { .. }, Observation::MoveDone { flange, axes, .. }) => {
                if !flange.is_finite() || !axes.is_finite() {
                    self.outstanding = Some(out);
                    return Err(InputError::NonFinite {
                        what: "reported pose",
                    });
                }
                self.robot = Some(RobotState { flange, axes });
                if self.returning() {
                    self.end_return(None);
                } else {
                    self.issue_grab();
                }
                Ok(())
            }
            (Pending::Move { .. }, Observation::MoveRefused { reason, .. }) if self.returning() => {
                self.end_return(Some(format!("the controller refused the move ({reason})")));
                Ok(())
            }
            (Pending::Move { .. }, Observation::MoveRefused { reason, .. }) => {
                Err(Failure::MoveRefused {
                    step: self.step(),
                    reason,
                })
            }
            (Pending::Move { .. }, Observation::ReplyLost { .. }) if self.returning() => {
                self.end_return(Some("no reply from the controller to the move".into()));
                Ok(())
            }
            (Pending::Move { motion, resent }, Observation::ReplyLost { .. }) => {
                self.message =
                    "no reply to the move; reading the pose to see where the robot is".into();
                self.read_after_lost_move(motion, resent);
                Ok(())
            }
            (
                Pending::Grab { roi, attempt, .. },
                Observation::Frame {
                    image,
                    origin,
                    full_size,
                    ..
                },
            ) => {
                self.images += 1;
                self.note_size(full_size);
                let det = self
                    .detect(&image)
                    .map(|m| TipMeasurement::from_measurement(&m, origin))
                    .map_err(DetectionProblem::from);
                self.on_detection(det, roi, attempt)
            }
            (
                Pending::Grab { roi, attempt, .. },
                Observation::Detection {
                    result, full_size, ..
                },
            ) => {
                self.images += 1;
                self.note_size(full_size);
                let result = match result {
                    Ok(t) if t.is_usable() => Ok(t),
                    Ok(_) => Err(DetectionProblem::NonFinite),
                    Err(reason) => Err(DetectionProblem::Remote(reason)),
                };
                self.on_detection(result, roi, attempt)
            }
            (Pending::Grab { roi, attempt, lost }, Observation::FrameLost { .. }) => {
                if lost + 1 >= MAX_LOST_FRAMES {
                    Err(Failure::Detection {
                        step: self.step(),
                        reason: DetectionProblem::NoFrames.into(),
                    })
                } else {
                    self.issue_grab_with(roi, attempt, lost + 1);
                    Ok(())
                }
            }
            (pending, _) => {
                let expected = match pending {
                    Pending::ReadPose { .. } => "a pose read (Pose or ReplyLost)",
                    Pending::Move { .. } => "a move (MoveDone, MoveRefused or ReplyLost)",
                    Pending::Grab { .. } => "a frame grab (Frame, Detection or FrameLost)",
                };
                self.outstanding = Some(out);
                return Err(InputError::WrongKind { id, expected });
            }
        };
        self.run(r);
        Ok(())
    }

    /// True where a rejected tip is followed by a shorter move or a smaller turn: the planar
    /// moves, the second stage and the verification.
    fn retries_smaller(&self) -> bool {
        match &self.phase {
            Phase::Base(_) | Phase::Verify { .. } => true,
            Phase::Rotated { goal, .. } | Phase::Centring { goal, .. } => {
                matches!(goal, super::state::Goal::Stage2 { .. })
            }
            Phase::Start
            | Phase::GivenBase(_)
            | Phase::Returning { .. }
            | Phase::Finished { .. } => false,
        }
    }

    fn note_size(&mut self, full: (usize, usize)) {
        if self.view.is_none() && full.0 > 0 && full.1 > 0 {
            let reference_px = self
                .config
                .reference_px
                .unwrap_or([full.0 as f64 / 2.0, full.1 as f64 / 2.0]);
            self.view = Some(View {
                size: full,
                reference_px,
            });
        }
    }

    /// The pose read at the start, or after a lost reply: did the lost move run?
    fn after_pose_read(&mut self, after_lost: Option<LostMove>) -> Step {
        if self.returning() {
            // Restored on the way back: the outcome stands wherever the robot is now.
            let problem = match (self.robot, self.start) {
                (Some(r), Some(s)) if distance(&r.flange, &s.flange).0 < AT_POSE_MM => None,
                _ => Some("the session restarted on the way back".into()),
            };
            self.end_return(problem);
            return Ok(());
        }
        let Some(lost) = after_lost else {
            self.issue_grab();
            return Ok(());
        };
        let Some(robot) = self.robot else {
            return Err(Failure::ControllerLost { step: self.step() });
        };
        let (dt, dr) = distance(&robot.flange, &lost.motion.flange);
        let (ft, fr) = distance(&robot.flange, &lost.from);
        let at_target = dt < AT_POSE_MM && dr < AT_POSE_DEG;
        let at_start = ft < AT_POSE_MM && fr < AT_POSE_DEG;
        // A move shorter than the tolerance leaves both true: it is requested again (a null
        // move if it had run), so the robot is surely at the target the next image is for.
        let resend = at_start && !lost.resent;
        if at_target && !resend {
            self.message = "the move had been executed".into();
            self.issue_grab();
            return Ok(());
        }
        if resend {
            // Not moved: the same target, checked again from the axes just read.
            self.message = "the move had not been executed; requesting it again".into();
            let step = self.step();
            let motion = self
                .plan(lost.motion.flange, lost.motion.kind)
                .map_err(|reason| Failure::MotionCheck {
                    step,
                    reason: reason.into(),
                })?;
            // The resent move is not counted twice against the budget.
            self.moves = self.moves.saturating_sub(1);
            return self.issue_move(motion, true);
        }
        Err(Failure::RobotNotWhereExpected {
            step: self.step(),
            distance_mm: dt,
        })
    }

    fn on_detection(
        &mut self,
        det: Result<TipMeasurement, DetectionProblem>,
        roi: Option<Roi>,
        attempt: usize,
    ) -> Step {
        match det {
            Ok(tip) => {
                let Some(robot) = self.robot else {
                    return Err(Failure::ControllerLost { step: self.step() });
                };
                // A tip near an edge of the area of interest inside the sensor may be a corner
                // the area cut out of the tool (a flat rod's side and the area's edge pass
                // for a cone's flanks): the whole image is looked at instead.
                if let (Some(r), Some(view)) = (roi, self.view)
                    && near_inner_edge(&tip, &r, view.size)
                {
                    self.issue_grab_with(None, attempt, 0);
                    return Ok(());
                }
                let m = Meas {
                    flange: robot.flange,
                    axes: robot.axes,
                    tip,
                };
                match self.check_tip(&m) {
                    Ok(()) => {
                        self.last_meas = Some(m);
                        self.on_measurement(m)
                    }
                    // Grabbed again (same area: the tip was found in it) while attempts
                    // are left, then the reason ends the calibration.
                    Err(rejection) if attempt + 1 < self.config.detection_attempts.max(1) => {
                        self.message = format!("{rejection}; grabbing again");
                        self.issue_grab_with(roi, attempt + 1, 0);
                        Ok(())
                    }
                    // In the planar moves an imprecise tip is mostly one leaving the
                    // view: shorter moves are tried as for a lost tip; after a wide
                    // second-stage or verification turn it is mostly a silhouette seen
                    // at a slant (a chisel's or a flat end's): a smaller turn is tried.
                    Err(rejection) if self.retries_smaller() => {
                        self.on_tip_lost(rejection.problem(attempt + 1))
                    }
                    Err(rejection) => Err(Failure::Detection {
                        step: self.step(),
                        reason: rejection.problem(attempt + 1).into(),
                    }),
                }
            }
            Err(reason) => {
                if roi.is_some() {
                    // The tip may be outside the area of interest: look at the whole image.
                    self.issue_grab_with(None, attempt, 0);
                    Ok(())
                } else if attempt + 1 < self.config.detection_attempts.max(1) {
                    self.message = format!("no tip found ({reason}); grabbing again");
                    self.issue_grab_with(None, attempt + 1, 0);
                    Ok(())
                } else {
                    self.on_tip_lost(reason)
                }
            }
        }
    }
}

/// Side of the area of interest, px: `tool_mm` of the tool each way from the tip at
/// `scale_mm_per_px`, plus `margin_px` each way for a tip off its prediction, and at least
/// `min_px`; `None` for no crop (`min_px` 0, or a scale that is no number).
fn roi_side_px(min_px: usize, tool_mm: f64, margin_px: f64, scale_mm_per_px: f64) -> Option<usize> {
    if min_px == 0 || !(scale_mm_per_px.is_finite() && scale_mm_per_px > 0.0) {
        return None;
    }
    let half = tool_mm.max(0.0) / scale_mm_per_px + margin_px.max(0.0);
    let side = (2.0 * half).ceil();
    if !side.is_finite() {
        return None;
    }
    Some((side as usize).max(min_px))
}

/// A tip closer than this share of the area's shorter side to one of its edges inside the
/// sensor is looked at again in the whole image.
const ROI_INNER_EDGE_SHARE: f64 = 0.2;

/// Whether `tip` (full-image px) lies near an edge of `roi` that is not the sensor's own
/// edge (sensor `size`, px).
fn near_inner_edge(tip: &TipMeasurement, roi: &Roi, size: (usize, usize)) -> bool {
    let margin = ROI_INNER_EDGE_SHARE * roi.width.min(roi.height) as f64;
    let (x0, y0) = (roi.x as f64, roi.y as f64);
    let (x1, y1) = (x0 + roi.width as f64, y0 + roi.height as f64);
    (roi.x > 0 && tip.u_px - x0 < margin)
        || (roi.y > 0 && tip.v_px - y0 < margin)
        || (roi.x + roi.width < size.0 && x1 - tip.u_px < margin)
        || (roi.y + roi.height < size.1 && y1 - tip.v_px < margin)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tip(u: f64, v: f64) -> TipMeasurement {
        TipMeasurement {
            u_px: u,
            v_px: v,
            direction_deg: 90.0,
            confidence: 1.0,
            sigma_px: Some(0.02),
            ball_radius_px: None,
            backlight_clip: None,
        }
    }

    #[test]
    fn the_crop_holds_the_tool_at_the_measured_scale() {
        // 0.021 mm/px: 6 mm each way is 286 px, the 1024 px floor holds.
        assert_eq!(roi_side_px(1024, 6.0, 5.0, 0.021), Some(1024));
        // 0.006 mm/px (issue 14's f7): 6 mm each way is 1000 px, the crop 2010 px.
        assert_eq!(roi_side_px(1024, 6.0, 5.0, 0.006), Some(2010));
        assert_eq!(roi_side_px(0, 6.0, 5.0, 0.006), None);
        assert_eq!(roi_side_px(1024, 6.0, 5.0, f64::NAN), None);
    }

    #[test]
    fn a_tip_near_an_edge_the_area_cut_into_the_sensor_is_looked_at_whole() {
        let roi = Roi {
            x: 455,
            y: 176,
            width: 1024,
            height: 1024,
        };
        let size = (1920, 1200);
        // flat_3mm seed 709: the tip 14 px from the area's right edge, inside the sensor.
        assert!(near_inner_edge(&tip(1465.0, 766.0), &roi, size));
        assert!(!near_inner_edge(&tip(967.0, 688.0), &roi, size));
        // The bottom edge of this area is the sensor's own (176 + 1024 = 1200): not cut.
        assert!(!near_inner_edge(&tip(967.0, 1150.0), &roi, size));
        assert!(near_inner_edge(&tip(967.0, 200.0), &roi, size));
    }
}
