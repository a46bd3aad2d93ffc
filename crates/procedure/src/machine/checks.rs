//! The checks a tip measurement passes before the calibration uses it: its 95 % radius
//! against [`ProcedureConfig::max_tip_radius95_px`], and, after a flange translation with the
//! camera base known, its distance to where the translation must have put the tip
//! ([`ProcedureConfig::max_tip_disagreement_px`]). A rejected detection is grabbed again
//! (`requests`), and fails the calibration with a [`DetectionProblem`] when every attempt is.
//!
//! [`ProcedureConfig::max_tip_radius95_px`]: crate::ProcedureConfig::max_tip_radius95_px
//! [`ProcedureConfig::max_tip_disagreement_px`]: crate::ProcedureConfig::max_tip_disagreement_px

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_calib::CameraBase;

use super::{Meas, Phase, Procedure};
use crate::types::{BacklightClip, DetectionProblem};

/// Flange orientations closer than this count as the same (the move was a translation),
/// degrees.
const SAME_ORIENTATION_DEG: f64 = 1e-3;

/// What the tip checks saw over one calibration (for the studies and for choosing limits).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TipChecks {
    /// Detections checked.
    pub checked: usize,
    /// Detections rejected (grabbed again, or the calibration failed).
    pub rejected: usize,
    /// Detections without an uncertainty (`sigma_px: None`).
    pub without_sigma: usize,
    /// Largest 95 % radius of any detection, px.
    pub largest_radius95_px: Option<f64>,
    /// Detections compared with the tip their move predicted.
    pub predicted: usize,
    /// Largest distance between a seen and a predicted tip, px.
    pub largest_disagreement_px: Option<f64>,
    /// Largest disagreement as a share of its limit (1.0: at the limit).
    pub largest_disagreement_share: Option<f64>,
}

/// Why a detection was rejected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Rejection {
    /// 95 % radius above the limit (with the clipped backlight it was seen through, if any).
    Imprecise {
        radius95_px: f64,
        limit_px: f64,
        clip: Option<BacklightClip>,
    },
    /// Too far from the predicted tip.
    Disagrees { offset_px: f64, limit_px: f64 },
    /// No sigma, and one is required.
    NoSigma,
    /// A ball centre where the calibration so far measured a tip, or the other way round.
    ShapeChanged,
}

impl Rejection {
    /// The failure reason after `images` images were rejected.
    pub(super) fn problem(self, images: usize) -> DetectionProblem {
        match self {
            Rejection::Imprecise {
                radius95_px,
                limit_px,
                clip: None,
            } => DetectionProblem::Imprecise {
                radius95_px,
                limit_px,
                images,
            },
            Rejection::Imprecise {
                radius95_px,
                limit_px,
                clip: Some(clip),
            } => DetectionProblem::ClippedBacklight {
                radius95_px,
                limit_px,
                images,
                saturated_pct: 100.0 * clip.saturated_share,
                edge_shift_sd_px: clip.edge_shift_sd_px,
            },
            Rejection::Disagrees {
                offset_px,
                limit_px,
            } => DetectionProblem::Disagrees {
                offset_px,
                limit_px,
                images,
            },
            Rejection::NoSigma => DetectionProblem::NoSigma,
            Rejection::ShapeChanged => DetectionProblem::ShapeChanged { images },
        }
    }
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rejection::Imprecise {
                radius95_px,
                limit_px,
                ..
            } => write!(
                f,
                "tip too imprecise: 95 % radius {radius95_px:.2} px > {limit_px:.2} px"
            ),
            Rejection::Disagrees {
                offset_px,
                limit_px,
            } => write!(
                f,
                "tip {offset_px:.1} px from where the move must have put it (limit {limit_px:.1} px)"
            ),
            Rejection::NoSigma => f.write_str("the detection carries no uncertainty"),
            Rejection::ShapeChanged => {
                f.write_str("the end was seen as a ball where it was not before, or the reverse")
            }
        }
    }
}

fn larger(a: Option<f64>, b: f64) -> f64 {
    a.map_or(b, |a| a.max(b))
}

impl Procedure {
    /// The camera base the current phase works with, if it has one.
    fn known_camera(&self) -> Option<CameraBase> {
        match &self.phase {
            Phase::Base(b) => b.refine,
            Phase::Rotated { cal, .. }
            | Phase::Centring { cal, .. }
            | Phase::Verify { cal, .. } => Some(cal.camera),
            Phase::Start
            | Phase::GivenBase(_)
            | Phase::Returning { .. }
            | Phase::Finished { .. } => None,
        }
    }

    /// The robot repeatability allowed for in the tip checks (`tip_check_robot_mm`) in px at
    /// `camera`'s scale.
    pub(super) fn robot_scatter_px(&self, camera: &CameraBase) -> f64 {
        self.config.tip_check_robot_mm / camera.alpha_mm_per_px.min(camera.beta_mm_per_px)
    }

    /// Where the tip must be seen at `m`'s pose after a translation `d` from the last
    /// accepted measurement, once the camera base is known (4.15: `R_pi^T d` scaled by
    /// 1 / alpha, 1 / beta), the length of `d` in px (`|d| / alpha`) and the robot's
    /// repeatability in px: the base's error in
    /// direction and scale acts on the whole move, also on its part along the optical axis
    /// (the refining planar move along z of the first fit, whose z is the viewing ray where
    /// the tip started, not at the centre).
    fn predicted_tip(&self, m: &Meas) -> Option<(Vector2<f64>, f64, f64)> {
        let last = self.last_meas?;
        let camera = self.known_camera()?;
        let turn_deg = last
            .flange
            .rotation()
            .angle_to(&m.flange.rotation())
            .to_degrees();
        if turn_deg > SAME_ORIENTATION_DEG {
            return None;
        }
        let d = m.flange.translation() - last.flange.translation();
        let shift = image_shift(&camera, &d);
        let move_px = d.norm() / camera.alpha_mm_per_px.min(camera.beta_mm_per_px);
        let robot_px = self.robot_scatter_px(&camera);
        (shift.iter().all(|v| v.is_finite()) && move_px.is_finite() && robot_px.is_finite())
            .then(|| (last.tip_px() + shift, move_px, robot_px))
    }

    /// Checks a measurement before it is used, and records what the check saw.
    pub(super) fn check_tip(&mut self, m: &Meas) -> Result<(), Rejection> {
        let r = self.judge_tip(m);
        if r.is_err() {
            self.tip_checks.rejected += 1;
        }
        r
    }

    fn judge_tip(&mut self, m: &Meas) -> Result<(), Rejection> {
        let (radius_limit, share) = (
            self.config.max_tip_radius95_px,
            self.config.tip_prediction_share,
        );
        // Every measurement of one calibration is of the same point: a ball's centre or the tip.
        if self
            .last_meas
            .is_some_and(|l| l.tip.ball_radius_px.is_some() != m.tip.ball_radius_px.is_some())
        {
            self.tip_checks.checked += 1;
            return Err(Rejection::ShapeChanged);
        }
        let stats = &mut self.tip_checks;
        stats.checked += 1;
        match m.tip.radius95_px() {
            Some(radius95_px) => {
                stats.largest_radius95_px = Some(larger(stats.largest_radius95_px, radius95_px));
                if !radius95_px.is_finite() || radius95_px > radius_limit {
                    return Err(Rejection::Imprecise {
                        radius95_px,
                        limit_px: radius_limit,
                        clip: m.tip.backlight_clip,
                    });
                }
            }
            None => {
                stats.without_sigma += 1;
                if self.config.require_tip_sigma {
                    return Err(Rejection::NoSigma);
                }
            }
        }
        if let Some((expected, move_px, robot_px)) = self.predicted_tip(m) {
            let limit_px = self.config.max_tip_disagreement_px + share * move_px + robot_px;
            let offset_px = (m.tip_px() - expected).norm();
            let stats = &mut self.tip_checks;
            stats.predicted += 1;
            stats.largest_disagreement_px = Some(larger(stats.largest_disagreement_px, offset_px));
            stats.largest_disagreement_share = Some(larger(
                stats.largest_disagreement_share,
                offset_px / limit_px,
            ));
            if offset_px > limit_px {
                return Err(Rejection::Disagrees {
                    offset_px,
                    limit_px,
                });
            }
        }
        Ok(())
    }
}

/// How far (px) a flange translation `d` (base frame, mm, orientation unchanged) moves the
/// tip in the image (4.15: `R_pi^T d` scaled by 1 / alpha, 1 / beta).
pub(super) fn image_shift(camera: &CameraBase, d: &Vector3<f64>) -> Vector2<f64> {
    let c = camera.to_camera(d);
    Vector2::new(c.x / camera.alpha_mm_per_px, c.y / camera.beta_mm_per_px)
}
