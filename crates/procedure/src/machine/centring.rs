//! Step 2, centring the tip on the reference point with Algorithm 4.1 (per-axis gains doubled
//! when a move fell short, halved on overshoot), and what the centred measurement is for.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use tcpcal_robot::MotionKind;

use super::state::{Goal, Stage1Pose};
use super::{Calibrated, Meas, Phase, Procedure, Step, Then, Transition, frame_from};
use crate::types::{Failure, StepName};

/// Algorithm 4.1 adapts a gain only when the commanded offset exceeded this many px.
const MIN_ADAPT_PX: f64 = 0.5;
/// The planar moves are repeated from a tip within this share of half the shorter image
/// side of the reference point.
const REFINE_START_SHARE: f64 = 0.02;
/// Algorithm 4.1 gain limits (multiples of the fitted scale).
const GAIN_RANGE: (f64, f64) = (1.0 / 16.0, 16.0);

/// The state of Algorithm 4.1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(super) struct Run {
    moves: usize,
    gain: [f64; 2],
    last_cmd_px: Option<[f64; 2]>,
}

impl Procedure {
    /// Algorithm 4.1 begins with measurement `m`.
    pub(super) fn start_centring(&self, cal: Calibrated, goal: Goal, m: Meas) -> Step<Transition> {
        let run = Run {
            moves: 0,
            gain: [1.0, 1.0],
            last_cmd_px: None,
        };
        self.centring_step(cal, goal, run, m)
    }

    /// One iteration of Algorithm 4.1.
    pub(super) fn centring_step(
        &self,
        cal: Calibrated,
        mut goal: Goal,
        run: Run,
        m: Meas,
    ) -> Step<Transition> {
        let camera = cal.camera;
        let e = cal.view.reference() - m.tip_px();
        if let Goal::Stage2 { stage2, .. } = &mut goal
            && e.norm() <= self.config.max_observation_offset_px
        {
            stage2.observations.push(m);
        }
        // Step 4: at the centre -> stop. A fine camera resolves the robot's own scatter: the
        // tolerance is never below half the repeatability allowed for in the tip check.
        let robot_px = 0.5 * self.robot_scatter_px(&camera);
        let tolerance = if robot_px.is_finite() {
            self.config.centring_tolerance_px.max(robot_px)
        } else {
            self.config.centring_tolerance_px
        };
        // Issue 29: a view that the least squares (or the first stage's analytic solution,
        // which corrects each view by its pixel offset, 4.15) can use where it is needs no
        // centring: the next rotation is planned from the reference pose, not from here.
        let usable_px = match &goal {
            // Before the planar moves are repeated: near the reference point is enough, the
            // centring after them puts the tip on it (and the ray through a point 0.5 % of
            // the image off tilts by 0.01-0.06 deg, which the tool axis fit's camera
            // correction takes up).
            Goal::Initial { may_refine: true } => {
                let (w, h) = cal.view.size;
                REFINE_START_SHARE * 0.5 * w.min(h) as f64
            }
            Goal::Initial { may_refine: false } => 0.0,
            Goal::Stage1 { .. } => {
                let (w, h) = cal.view.size;
                self.config.stage1_usable_share.max(0.0) * 0.5 * w.min(h) as f64
            }
            Goal::Stage2 { .. } => self.config.max_observation_offset_px,
        };
        if e.norm() <= tolerance.max(usable_px) {
            return self.on_centred(cal, goal, m);
        }
        if run.moves >= self.config.centring_max_moves {
            return Err(Failure::Centring {
                step: goal.step(),
                iterations: run.moves,
                offset_px: e.norm(),
            });
        }
        // Steps 5-8: double the gain when the move was too short, halve it on overshoot.
        let mut gain = run.gain;
        if let Some(d) = run.last_cmd_px {
            for (k, g) in gain.iter_mut().enumerate() {
                if d[k].abs() > MIN_ADAPT_PX {
                    let ratio = e[k] / d[k];
                    if ratio >= 0.5 {
                        *g *= 2.0;
                    } else if ratio <= -0.5 {
                        *g /= 2.0;
                    }
                    *g = g.clamp(GAIN_RANGE.0, GAIN_RANGE.1);
                }
            }
        }
        // Steps 2-3 (4.15): move in the image plane of W_pi by alpha dx, beta dy.
        let delta_w = Vector3::new(
            gain[0] * camera.alpha_mm_per_px * e.x,
            gain[1] * camera.beta_mm_per_px * e.y,
            0.0,
        );
        let target = frame_from(
            &m.flange.rotation(),
            &(m.flange.translation() + camera.to_base(&delta_w)),
        );
        // A second-stage view whose centring move the motion check refuses (a wide turn
        // leaves the wrist near its singularity), or that the move budget leaves no move
        // for, is left as it is: the next orientation.
        if matches!(goal, Goal::Stage2 { .. })
            && (self.budget_spent() || self.plan(target, MotionKind::Lin).is_err())
        {
            if let Goal::Stage2 { stage2, index, .. } = goal {
                return self.stage2_next(cal, stage2, index);
            }
            return Err(Failure::Centring {
                step: StepName::SecondStage,
                iterations: run.moves,
                offset_px: e.norm(),
            });
        }
        let run = Run {
            moves: run.moves + 1,
            gain,
            last_cmd_px: Some([e.x, e.y]),
        };
        Ok(Transition::new(
            Phase::Centring { cal, goal, run },
            Then::Move(target, MotionKind::Lin),
        )
        .message(format!("centring: tip {:.1} px from the centre", e.norm())))
    }

    /// The tip is at the reference point: the step the centring served goes on.
    fn on_centred(&self, cal: Calibrated, goal: Goal, m: Meas) -> Step<Transition> {
        match goal {
            Goal::Initial { may_refine } => {
                if may_refine {
                    return self.refine_base(cal, m);
                }
                self.stage1_rotate(
                    cal,
                    Stage1Pose::Z { p1: m },
                    self.config.first_stage_angle_deg,
                )
            }
            Goal::Stage1 { pose, .. } => match *pose {
                Stage1Pose::Z { p1 } => self.stage1_rotate(
                    cal,
                    Stage1Pose::X { p1, p2: m },
                    self.config.first_stage_angle_deg,
                ),
                Stage1Pose::X { p1, p2 } => self.rough_tcp(cal, p1, p2, m),
            },
            Goal::Stage2 {
                mut stage2,
                index,
                angle_deg,
            } => {
                if let Some(slot) = stage2.done.get_mut(index) {
                    *slot = Some((m, angle_deg));
                }
                self.update_estimate(&cal, &mut stage2);
                self.stage2_next(cal, stage2, index + 1)
            }
        }
    }
}
