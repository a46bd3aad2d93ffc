//! Validating a move request before the link actor gets it: the numbers the controller
//! can store, the robot's state, the preview's start, and the bridge's own motion check.

use std::sync::atomic::Ordering;

use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::krl::real::{axes_apart, krl_frame, krl_real};
use tcpcal_protocol::{
    ErrorCode, LinkState, Motion, MoveOutcome, MoveRequest, MoveTarget, ServerMessage,
};
use tcpcal_robot::{Axes, MotionCheck, MotionKind, MotionPlan, MotionTarget};

use super::{Job, Robot, Work};

/// Why a move was not accepted.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// Protocol error code.
    pub code: ErrorCode,
    /// In words.
    pub message: String,
}

pub(super) fn refusal(code: ErrorCode, message: impl Into<String>) -> Refusal {
    Refusal {
        code,
        message: message.into(),
    }
}

/// The request with every number replaced by what the controller will store, or why it
/// cannot be sent. The motion check then runs on exactly the values the robot gets.
pub fn controller_request(request: &MoveRequest) -> Result<MoveRequest, String> {
    if !(1..=100).contains(&request.vel_pct) {
        return Err(format!(
            "vel_pct {} is outside 1..100 percent",
            request.vel_pct
        ));
    }
    let mut r = *request;
    r.target = match request.target {
        MoveTarget::Axes { axes_deg } => {
            if request.motion == Motion::Lin {
                return Err("LIN needs a pose target; use ptp for axis targets".into());
            }
            let mut a = [0.0; 6];
            for (i, v) in axes_deg.iter().enumerate() {
                a[i] = krl_real(*v, &format!("A{}", i + 1))?;
            }
            MoveTarget::Axes { axes_deg: a }
        }
        MoveTarget::Pose { pose, s, t } => {
            match (s, t) {
                (Some(s), _) if !(0..=7).contains(&s) => {
                    return Err(format!("status S {s} is not 0..7"));
                }
                (_, Some(t)) if !(0..=63).contains(&t) => {
                    return Err(format!("turn T {t} is not 0..63"));
                }
                (Some(_), None) | (None, Some(_)) => {
                    return Err(
                        "give both S and T (the configuration the preview checked) or neither (the solution nearest the current axes)"
                            .into(),
                    );
                }
                _ => {}
            }
            MoveTarget::Pose {
                pose: krl_frame(&pose, "target")?,
                s,
                t,
            }
        }
    };
    if let Some(tool) = &request.tool {
        r.tool = Some(krl_frame(tool, "tool")?);
    }
    if let Some(from) = &request.from_axes_deg
        && !from.iter().all(|v| v.is_finite())
    {
        return Err("from_axes_deg must be finite degrees".into());
    }
    Ok(r)
}

/// The bridge's own motion check from `axes` with `tool` (the tool the controller holds).
pub(super) fn check_motion(
    check: &MotionCheck,
    axes: &[f64; 6],
    request: &MoveRequest,
    tool: &KukaFrame,
) -> Result<MotionPlan, String> {
    let kind = match request.motion {
        Motion::Ptp => MotionKind::Ptp,
        Motion::Lin => MotionKind::Lin,
    };
    let target = match request.target {
        MoveTarget::Axes { axes_deg } => MotionTarget::Axes(Axes(axes_deg)),
        MoveTarget::Pose { pose, s, t } => MotionTarget::Pose {
            pose,
            configuration: match (s.map(u8::try_from), t.map(u8::try_from)) {
                (Some(Ok(s)), Some(Ok(t))) => Some((s, t)),
                _ => None,
            },
        },
    };
    check
        .check(&Axes(*axes), &target, kind, tool)
        .map_err(|e| format!("motion refused by the bridge's check, nothing sent: {e}"))
}

impl Robot {
    fn reject(&self, id: u64, message: String) -> Refusal {
        self.hub.publish(&ServerMessage::MoveResult {
            id,
            outcome: MoveOutcome::Rejected,
            status_code: None,
            message: message.clone(),
            axes_deg: None,
            pose: None,
            ended_us: None,
        });
        refusal(ErrorCode::MotionRejected, message)
    }

    /// Checks a move (numbers the controller can hold, limits, steps, workspace) and hands
    /// it to the link actor, which checks it again from `$AXIS_ACT` just before it starts;
    /// the result comes to every client as [`ServerMessage::MoveResult`].
    pub fn request_move(&self, request: MoveRequest) -> Result<(), Refusal> {
        let state = self.state();
        if state.stopped || state.paused {
            return Err(refusal(
                ErrorCode::Paused,
                "moves are paused (stop, or the operator's connection was lost): send start first",
            ));
        }
        if state.link != LinkState::Connected {
            return Err(refusal(
                ErrorCode::RobotUnavailable,
                "the controller is not connected; the bridge is reconnecting, try again when the state says connected",
            ));
        }
        let Some(axes) = state.axes_deg else {
            return Err(refusal(
                ErrorCode::RobotUnavailable,
                "the robot's axes are not known yet; try again in a moment",
            ));
        };
        let request = match controller_request(&request) {
            Ok(r) => r,
            Err(e) => {
                return Err(self.reject(
                    request.id,
                    format!("motion refused by the bridge's check, nothing sent: {e}"),
                ));
            }
        };
        let preview_from = request.from_axes_deg.unwrap_or(axes);
        let (axis, apart) = axes_apart(&preview_from, &axes);
        if apart > self.start_tolerance_deg {
            return Err(self.reject(
                request.id,
                format!(
                    "the move was previewed from A{axis} = {:.3} deg but the robot reports {:.3} deg: preview it again from the current pose; nothing sent",
                    preview_from[axis - 1],
                    axes[axis - 1]
                ),
            ));
        }
        let tool = request.tool.unwrap_or_default();
        if let Err(message) = check_motion(&self.check, &axes, &request, &tool) {
            return Err(self.reject(request.id, message));
        }
        if self.busy.swap(true, Ordering::SeqCst) {
            return Err(refusal(
                ErrorCode::Busy,
                "a move or a tool write is executing; wait for its result",
            ));
        }
        if self
            .jobs
            .try_send(Work::Move(Job {
                request,
                preview_from,
            }))
            .is_err()
        {
            self.busy.store(false, Ordering::SeqCst);
            return Err(refusal(ErrorCode::Busy, "the link is busy; try again"));
        }
        Ok(())
    }
}
