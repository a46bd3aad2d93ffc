//! Step 5, verification: rotations about the computed TCP, each about an axis mixing all
//! three directions of `W_pi`; the tip's image-plane motion in mm must stay within the limit.

use super::state::{Solved, Verify};
use super::{Calibrated, Meas, Phase, Procedure, Step, Then, Transition, halving};
use crate::types::MoveRequest;

/// The axis (in `W_pi`) and sign of verification rotation `index`: axes mixing all three
/// directions, alternating in sign.
pub(super) fn verification_axis(index: usize) -> ([f64; 3], f64) {
    let s = if index.is_multiple_of(2) { 1.0 } else { -1.0 };
    let k = index as f64 * 0.7;
    ([libm::cos(k), s * libm::sin(k).abs().max(0.5), s], s)
}

impl Procedure {
    /// Verification rotation `index` by the first of `angles` that passes the check.
    fn verification_rotation(
        &self,
        cal: &Calibrated,
        solved: &Solved,
        index: usize,
        angles: impl IntoIterator<Item = f64>,
    ) -> Option<(f64, MoveRequest)> {
        let (axis, sign) = verification_axis(index);
        self.rotation_about_tcp(cal, &solved.stage2, &axis, sign, angles)
    }

    fn verify_move(
        cal: Calibrated,
        solved: Box<Solved>,
        index: usize,
        angle_deg: f64,
        motion: MoveRequest,
    ) -> Transition {
        let verify = Verify {
            solved,
            index,
            angle_deg,
        };
        Transition::new(Phase::Verify { cal, verify }, Then::Checked(motion))
    }

    /// Requests verification rotation `index` (or the next feasible one), or finishes.
    pub(super) fn verify_next(
        &self,
        cal: Calibrated,
        solved: Box<Solved>,
        mut index: usize,
    ) -> Step<Transition> {
        while index < self.config.verification_rotations {
            // Its axis mixes the image-plane directions: it tilts the tool, so it stops at
            // the tilt limit of the second stage's turns.
            let tilt = self.config.second_stage_max_tilt_deg;
            let angles = self.angle_candidates().filter(move |a| *a <= tilt + 1e-9);
            let found = self.verification_rotation(&cal, &solved, index, angles);
            if let Some((angle, motion)) = found {
                return Ok(
                    Self::verify_move(cal, solved, index, angle, motion).message(format!(
                        "verification rotation {} ({angle:.1} deg)",
                        index + 1
                    )),
                );
            }
            index += 1;
        }
        self.finish(cal, &solved)
    }

    /// The tip was lost after verification rotation `index`: the same at half the angle,
    /// or the next rotation.
    pub(super) fn verify_retry(&self, cal: Calibrated, v: Verify) -> Step<Transition> {
        let half = halving(v.angle_deg / 2.0, self.config.min_angle_deg).take(1);
        match self.verification_rotation(&cal, &v.solved, v.index, half) {
            Some((angle, motion)) => Ok(Self::verify_move(cal, v.solved, v.index, angle, motion)),
            None => self.verify_next(cal, v.solved, v.index + 1),
        }
    }

    /// The tip after verification rotation `index`: its image-plane offset in mm.
    pub(super) fn verify_measured(
        &self,
        cal: Calibrated,
        mut v: Verify,
        m: Meas,
    ) -> Step<Transition> {
        let off = cal.camera.image_offset_mm(&m.tip_px());
        v.solved.residuals_mm.push(off.norm());
        // A turn about the TCP like the second stage's: where the tip stays in the part of
        // the image the least squares uses, its view enters the final solution too.
        if (cal.view.reference() - m.tip_px()).norm() <= self.config.max_observation_offset_px {
            v.solved.stage2.observations.push(m);
        }
        self.verify_next(cal, v.solved, v.index + 1)
    }
}
