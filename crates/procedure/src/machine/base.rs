//! Step 1, the camera base `R_pi` (thesis 4.3): three chained planar moves whose image
//! Jacobian gives the viewing ray and the fit of `R_pi`, alpha, beta (4.14), repeated once the
//! tip is at the reference point, along the ray first; or, with `R_pi` given (4.3.1), one diagonal
//! move for alpha, beta (4.16).

use nalgebra::{Matrix2x3, Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_calib::{
    BaseFitOptions, CameraBase, PlanarSample, fit_camera_base, pixel_scales_from_move,
};
use tcpcal_geometry::rotation_from_abc_deg;
use tcpcal_robot::MotionKind;

use super::state::Goal;
use super::{Calibrated, Meas, Phase, Procedure, Step, Then, Transition, View, frame_from};
use crate::ProcedureConfig;
use crate::types::{BaseProblem, DetectionProblem, Failure, StepName};

/// Chained planar moves of the first camera-base step (base X, Y, Z).
pub(super) const BASE_MOVES: usize = 3;
/// The moves repeated at the reference point, chained, in `W_pi` (x, y in sideways steps,
/// z in steps along the ray): along the ray first, then across the reference point to both
/// sides in x and in y, so each sideways direction is measured over twice the step.
const REFINE_PATTERN: [[f64; 3]; 5] = [
    [0.0, 0.0, 1.0],
    [1.0, 0.0, 0.0],
    [-2.0, 0.0, 0.0],
    [1.0, 1.0, 0.0],
    [0.0, -2.0, 0.0],
];
/// Number of moves repeated at the reference point.
pub(super) const REFINE_MOVES: usize = REFINE_PATTERN.len();

/// The planar moves in progress.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct Base {
    view: View,
    /// When repeating the moves at the image centre: the first fit, whose axes they follow.
    pub(super) refine: Option<CameraBase>,
    /// `samples[0]` is where the moves start.
    pub(super) samples: Vec<Meas>,
    /// Length of each planar move, mm, once shortened because the tip left the view
    /// (`None`: `ProcedureConfig::base_step_mm`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) step_mm: Option<f64>,
}

/// A planar move is made the other way where this way leaves an axis closer than this to
/// its limit, degrees.
const AXIS_MARGIN_DEG: f64 = 10.0;

/// The planar moves are shortened at most down to the configured step over this factor.
const MIN_BASE_STEP_SHARE: f64 = 1.0 / 16.0;

/// The diagonal move with a given `R_pi`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct GivenBase {
    view: View,
    /// `R_pi` as KUKA A, B, C, degrees.
    abc_deg: [f64; 3],
    /// The measurement before the move.
    pub(super) start: Meas,
}

fn fail(reason: BaseProblem) -> Failure {
    Failure::CameraBase {
        reason: reason.into(),
    }
}

impl Procedure {
    /// The first measurement: the camera-base step begins.
    pub(super) fn start(&self, m: Meas) -> Step<Transition> {
        let Some(view) = self.view else {
            return Err(Failure::Detection {
                step: StepName::Start,
                reason: DetectionProblem::NoImageSize.into(),
            });
        };
        if let Some(given) = self.config.camera_base {
            let [a, b, c] = given.abc_deg;
            let r = rotation_from_abc_deg(a, b, c);
            let d = self.config.base_step_mm;
            let target = frame_from(
                &m.flange.rotation(),
                &(m.flange.translation() + r * Vector3::new(d, d, 0.0)),
            );
            let phase = Phase::GivenBase(GivenBase {
                view,
                abc_deg: given.abc_deg,
                start: m,
            });
            return Ok(Transition::new(phase, Then::Move(target, MotionKind::Lin))
                .message("measuring the pixel scales with one diagonal move".into()));
        }
        self.base_step(Base {
            view,
            refine: None,
            samples: vec![m],
            step_mm: None,
        })
    }

    /// The planar moves again at the image centre, along the axes of the first fit.
    pub(super) fn refine_base(&self, cal: Calibrated, m: Meas) -> Step<Transition> {
        Ok(self
            .base_step(Base {
                view: cal.view,
                refine: Some(cal.camera),
                samples: vec![m],
                step_mm: None,
            })?
            .or_message("refining the camera base at the image centre".into()))
    }

    /// Next planar move, or the fit once all samples are in.
    pub(super) fn base_step(&self, b: Base) -> Step<Transition> {
        let n = b.samples.len();
        let (sideways, along_ray) = self.full_steps_mm(&b);
        let d = b.step_mm.unwrap_or(sideways);
        let (Some(first), Some(last)) = (b.samples.first().copied(), b.samples.last().copied())
        else {
            return Err(fail(BaseProblem::Samples {
                needed: BASE_MOVES + 1,
                got: 0,
            }));
        };
        let total = moves_of(&b);
        if n <= total {
            let step = match b.refine {
                // Along the viewing ray first, while the tip is at the reference point: the
                // fitted ray is then the one through that point, which the tool axis needs
                // (6.2); taken after the sideways moves it would be tilted by their offset.
                // That move keeps the tip where it is, so it may be longer than the sideways
                // ones (shortened in the same ratio).
                Some(c) => {
                    let [x, y, z] = REFINE_PATTERN[n - 1];
                    c.to_base(&Vector3::new(x * d, y * d, z * along_ray * d / sideways))
                }
                None => {
                    let d = d.min(room_step_mm(&b, d));
                    let axis = [Vector3::x(), Vector3::y(), Vector3::z()][n - 1] * d;
                    axis * self.roomier_sign(&first, &last, &axis)
                }
            };
            let target = frame_from(
                &first.flange.rotation(),
                &(last.flange.translation() + step),
            );
            return Ok(
                Transition::new(Phase::Base(b), Then::Move(target, MotionKind::Lin))
                    .message(format!("camera base: planar move {n} of {total}")),
            );
        }
        let camera = self.fit_base(&b)?;
        let cal = Calibrated {
            view: b.view,
            camera,
        };
        let offset = (b.view.reference() - last.tip_px()).norm();
        // After the first moves the centring leads to their repetition at the centre; after
        // that, to the first stage.
        let goal = Goal::Initial {
            may_refine: b.refine.is_none(),
        };
        Ok(self.start_centring(cal, goal, last)?.or_message(format!(
            "camera base found (alpha {:.5} mm/px); centring the tip ({offset:.0} px away)",
            camera.alpha_mm_per_px
        )))
    }

    /// +1, or -1 where the planar move `step` from `last` would leave an axis nearer than
    /// [`AXIS_MARGIN_DEG`] to its limit and the opposite move leaves more room (issue 29: a
    /// calibration starts wherever the operator left the robot).
    fn roomier_sign(&self, first: &Meas, last: &Meas, step: &Vector3<f64>) -> f64 {
        let margin = |sign: f64| {
            let target = frame_from(
                &first.flange.rotation(),
                &(last.flange.translation() + step * sign),
            );
            self.plan(target, MotionKind::Lin)
                .map_or(f64::NEG_INFINITY, |m| self.limit_margin_deg(&m.axes))
        };
        let plus = margin(1.0);
        if plus >= AXIS_MARGIN_DEG || margin(-1.0) <= plus {
            1.0
        } else {
            -1.0
        }
    }

    /// Camera base from chained moves spanning three independent directions (4.14).
    fn fit_base(&self, b: &Base) -> Step<CameraBase> {
        let Some(s0) = b.samples.first().filter(|_| b.samples.len() > BASE_MOVES) else {
            return Err(fail(BaseProblem::Samples {
                needed: BASE_MOVES + 1,
                got: b.samples.len(),
            }));
        };
        let p0 = s0.flange.translation();
        let q0 = s0.tip_px();
        // Least squares of the image motion over the flange motion (exact for three moves).
        let mut m = Matrix3::zeros();
        let mut c = Matrix2x3::zeros();
        for s in &b.samples[1..] {
            let dp = s.flange.translation() - p0;
            let dq = s.tip_px() - q0;
            m += dp * dp.transpose();
            c += dq * dp.transpose();
        }
        let inv = m
            .try_inverse()
            .filter(|_| m.determinant().abs() > f64::EPSILON * m.norm().powi(3))
            .ok_or_else(|| fail(BaseProblem::NotIndependent))?;
        // Image Jacobian (px per mm): its null space is the viewing ray.
        let j = c * inv;
        let ju = Vector3::new(j[(0, 0)], j[(0, 1)], j[(0, 2)]);
        let jv = Vector3::new(j[(1, 0)], j[(1, 1)], j[(1, 2)]);
        let ray = ju
            .cross(&jv)
            .try_normalize(1e-12)
            .ok_or_else(|| fail(BaseProblem::NoTwoDirections))?;
        let planar: Vec<PlanarSample> = b
            .samples
            .iter()
            .map(|s| {
                let p = s.flange.translation();
                PlanarSample {
                    flange_mm: p - ray * (p - p0).dot(&ray),
                    tip_px: s.tip_px(),
                }
            })
            .collect();
        let (w, h) = b.view.size;
        let mut options = BaseFitOptions::for_image(w as u32, h as u32);
        options.reference_px = b.view.reference();
        let fit = fit_camera_base(&planar, &options).map_err(|e| fail(e.into()))?;
        Ok(fit.camera)
    }

    /// The tip left the view during the planar moves (a small field of view): the move
    /// is made again at half the length from the last pose where the tip was seen (the
    /// samples before it stay: the fit takes chained moves of any length), and the moves
    /// after it keep that length, down to [`MIN_BASE_STEP_SHARE`] of the configured step;
    /// `None` when that is reached.
    pub(super) fn base_shorter(&self, b: &Base) -> Option<Step<Transition>> {
        let (full, _) = self.full_steps_mm(b);
        let d = b.step_mm.unwrap_or(full) / 2.0;
        if b.samples.is_empty() || d < full * MIN_BASE_STEP_SHARE {
            return None;
        }
        Some(self.base_step(Base {
            view: b.view,
            refine: b.refine,
            samples: b.samples.clone(),
            step_mm: Some(d),
        }))
    }

    /// Lengths (mm) of the sideways planar moves and of the one along the viewing ray before
    /// any shortening: the configured step for the first moves; at the reference point as
    /// far as [`refine_step_mm`] allows sideways, and at least the configured step along the
    /// ray (the tip stays where it is).
    fn full_steps_mm(&self, b: &Base) -> (f64, f64) {
        let step = self.config.base_step_mm;
        match &b.refine {
            Some(c) => {
                let sideways =
                    refine_step_mm(&self.config, &b.view, c).max(step * MIN_BASE_STEP_SHARE);
                (sideways, sideways.max(step))
            }
            None => (step, step),
        }
    }

    /// The diagonal move is done: alpha, beta from the tip's image motion (4.16).
    pub(super) fn given_base(&self, g: &GivenBase, m: Meas) -> Step<Transition> {
        let [a, b, c] = g.abc_deg;
        let scales =
            pixel_scales_from_move(self.config.base_step_mm, &g.start.tip_px(), &m.tip_px())
                .map_err(|e| fail(e.into()))?;
        let camera = CameraBase::new(
            rotation_from_abc_deg(a, b, c),
            scales.x,
            scales.y,
            g.view.reference(),
        )
        .map_err(|e| fail(e.into()))?;
        let cal = Calibrated {
            view: g.view,
            camera,
        };
        self.start_centring(cal, Goal::Initial { may_refine: false }, m)
    }
}

/// Length (mm) of the planar moves repeated at the image centre: the tip moves
/// `base_refine_share` of the way from the reference point to the nearest border at the
/// scale of the first fit. The robot's scatter tilts the fitted axes by about its size
/// over this length, and the tool axis with them (thesis 6.2).
fn refine_step_mm(config: &ProcedureConfig, view: &View, camera: &CameraBase) -> f64 {
    let (w, h) = (view.size.0 as f64, view.size.1 as f64);
    let r = view.reference();
    let room_px = r.x.min(w - r.x).min(r.y).min(h - r.y).max(0.0);
    let scale = camera.alpha_mm_per_px.min(camera.beta_mm_per_px);
    let d = config.base_refine_share * room_px * scale;
    if d.is_finite() { d.max(0.0) } else { 0.0 }
}

/// Share of the image's shorter side kept between the tip and the border after a planar
/// move (the detector needs the tip and some of the tool inside the frame).
const BORDER_SHARE: f64 = 0.1;

/// The longest of the first planar moves (at most `d`, mm) that keeps the tip inside the
/// image whichever way it goes (issue 29: on a small field of view a 5 mm move leaves it, and
/// the moves start again shorter): the image moves so far say how many px a mm moves the tip
/// at most. `d` before any move is measured, or where none moved the tip.
fn room_step_mm(b: &Base, d: f64) -> f64 {
    let px_per_mm = b
        .samples
        .windows(2)
        .filter_map(|w| {
            let mm = (w[1].flange.translation() - w[0].flange.translation()).norm();
            (mm > 0.0).then(|| (w[1].tip_px() - w[0].tip_px()).norm() / mm)
        })
        .fold(0.0, f64::max);
    let Some(last) = b.samples.last() else {
        return d;
    };
    let (w, h) = (b.view.size.0 as f64, b.view.size.1 as f64);
    let t = last.tip_px();
    let room_px = t.x.min(w - t.x).min(t.y).min(h - t.y) - BORDER_SHARE * w.min(h);
    if px_per_mm > 0.0 && room_px.is_finite() {
        (room_px / px_per_mm).clamp(d * MIN_BASE_STEP_SHARE, d)
    } else {
        d
    }
}

/// Number of planar moves of this pass: three at the start, the refine pattern at the
/// reference point.
fn moves_of(b: &Base) -> usize {
    if b.refine.is_some() {
        REFINE_MOVES
    } else {
        BASE_MOVES
    }
}

/// Planar moves still to come in this pass and, at the start, in the one repeated at the
/// reference point (for the progress estimate).
pub(super) fn moves_left(b: &Base) -> usize {
    let later = if b.refine.is_some() { 0 } else { REFINE_MOVES };
    (moves_of(b) + 1).saturating_sub(b.samples.len()) + later
}
