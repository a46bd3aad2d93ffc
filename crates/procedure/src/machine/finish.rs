//! Step 7, the result: the verification limit, the analytic solutions of the second-stage
//! sets and their combination (end of 4.6), the tool axis and the KRL line.

use nalgebra::Vector3;
use tcpcal_calib::{AnalyticPoses, analytic_combined, analytic_tcp};
use tcpcal_geometry::abc_deg_from_rotation;

use super::state::{AxisKind, Solved, Stage2};
use super::{Calibrated, Meas, Outcome, Procedure, Step, Transition, axis, v3};
use crate::types::{CalibrationResult, Failure, StepName};

impl Stage2 {
    /// The centred measurement of orientation (`pass`, `kind`, `sign`), if it was measured.
    fn measured(&self, pass: usize, kind: AxisKind, sign: f64) -> Option<Meas> {
        self.plan
            .iter()
            .zip(&self.done)
            .find(|(p, _)| p.pass == pass && p.kind == kind && p.sign == sign)
            .and_then(|(_, d)| d.map(|(m, _)| m))
    }

    /// The widest angle used about axes of `kind`, degrees.
    fn widest_deg(&self, kind: AxisKind) -> f64 {
        self.plan
            .iter()
            .zip(&self.done)
            .filter(|(p, _)| p.kind == kind)
            .filter_map(|(_, d)| d.map(|(_, a)| a))
            .fold(0.0, f64::max)
    }

    /// The analytic pose sets (reference, +-z, +-x) of every pass that measured them all.
    fn analytic_sets(&self, passes: usize) -> Vec<AnalyticPoses> {
        let mut sets = Vec::new();
        for pass in 0..passes {
            for sign in [1.0, -1.0] {
                if let (Some(r), Some(z), Some(x)) = (
                    self.measured(pass, AxisKind::Reference, 1.0),
                    self.measured(pass, AxisKind::Z, sign),
                    self.measured(pass, AxisKind::X, sign),
                ) {
                    sets.push(AnalyticPoses {
                        initial: r.observation(),
                        z_rotated: z.observation(),
                        x_rotated: x.observation(),
                        y_step: None,
                    });
                }
            }
        }
        sets
    }
}

impl Procedure {
    /// Analytic solutions of the sets, tool axis and the result (steps 6 and 7).
    pub(super) fn finish(&self, cal: Calibrated, solved: &Solved) -> Step<Transition> {
        let camera = cal.camera;
        // The verification views are in the observations now: the final least squares.
        let (est, arm_shift_mm, used) = self.final_estimate(&cal, solved);
        let est = &est;
        let stage2 = &solved.stage2;
        let residual = solved.residuals_mm.iter().copied().fold(0.0, f64::max);
        if residual > self.config.verification_limit_mm {
            return Err(Failure::Verification {
                residual_mm: residual,
                limit_mm: self.config.verification_limit_mm,
            });
        }
        let sets = stage2.analytic_sets(self.config.passes.max(1));
        let noise = self.config.noise;
        let analytic: Vec<[f64; 3]> = sets
            .iter()
            .filter_map(|s| analytic_tcp(&camera, s, &noise).ok())
            .map(|e| v3(&e.tcp_mm))
            .collect();
        let combined = analytic_combined(&camera, &sets, &noise)
            .ok()
            .map(|e| v3(&e.tcp_mm));
        let axis = axis::tool_axis(&cal, solved).map_err(|e| Failure::Calibration {
            step: StepName::ToolAxis,
            reason: e.into(),
        })?;
        // A ball or rounded end: the calibrated point is its sphere's centre; the TCP (its
        // pole) lies one radius beyond it along the tool axis.
        let pole =
            ball_radius_mm(&cal, solved).map_or_else(Vector3::zeros, |r| axis.axis_flange * r);
        let at_pole = |p: [f64; 3]| [p[0] + pole.x, p[1] + pole.y, p[2] + pole.z];
        let analytic: Vec<[f64; 3]> = analytic.into_iter().map(at_pole).collect();
        let combined = combined.map(at_pole);
        let tcp_mm = est.tcp_mm + pole;
        let mut tool = axis.tool_frame;
        (tool.x, tool.y, tool.z) = (tcp_mm.x, tcp_mm.y, tcp_mm.z);
        let line = tcp_mm.try_normalize(1e-12).unwrap_or_else(Vector3::z);
        let axis_to_line = axis.axis_flange.angle(&line).to_degrees();
        let (ca, cb, cc) = abc_deg_from_rotation(&camera.rotation);
        let n = self.config.tool_number;
        let result = CalibrationResult {
            tool,
            sigma_mm: v3(&est.sigma_mm),
            bound95_mm: est.bound95_mm + arm_shift_mm,
            verification_residual_mm: residual,
            verification_residuals_mm: solved.residuals_mm.clone(),
            tool_data_krl: format!(
                "$TOOL_DATA[{n}]={{X {:.3},Y {:.3},Z {:.3},A {:.3},B {:.3},C {:.3}}}",
                tool.x, tool.y, tool.z, tool.a, tool.b, tool.c
            ),
            rough_tcp_mm: v3(&(stage2.rough_mm + pole)),
            analytic_tcp_mm: analytic,
            analytic_combined_tcp_mm: combined,
            second_stage_angles_deg: [
                stage2.widest_deg(AxisKind::Z),
                stage2.widest_deg(AxisKind::X),
                stage2.widest_deg(AxisKind::Y),
            ],
            tool_axis: v3(&axis.axis_flange),
            axis_bound95_deg: axis.bound95_deg,
            axis_to_tcp_line_deg: axis_to_line,
            camera_abc_deg: [ca, cb, cc],
            camera_scale_mm_per_px: [camera.alpha_mm_per_px, camera.beta_mm_per_px],
            moves: self.moves,
            images: self.images,
            robot_time_s: self.motion_time_s,
            observations: used,
            bound_target: Some(solved.bound_target),
            reference_flange: Some(stage2.reference_flange()),
        };
        Ok(Transition::finished(
            Some(v3(&tcp_mm)),
            Outcome::Done(Box::new(result)),
        ))
    }
}

/// The radius of a ball or rounded end in mm, when the second stage measured the centre of its
/// sphere: the median outline radius of its views (px) at the camera base's scale (the
/// views are centred, so at the depth the scale was measured at).
fn ball_radius_mm(cal: &Calibrated, solved: &Solved) -> Option<f64> {
    let mut radii: Vec<f64> = solved
        .stage2
        .done
        .iter()
        .flatten()
        .filter_map(|(m, _)| m.tip.ball_radius_px)
        .collect();
    if radii.is_empty() {
        return None;
    }
    radii.sort_by(f64::total_cmp);
    let n = radii.len();
    let median = if n % 2 == 1 {
        radii[n / 2]
    } else {
        0.5 * (radii[n / 2 - 1] + radii[n / 2])
    };
    let scale = 0.5 * (cal.camera.alpha_mm_per_px + cal.camera.beta_mm_per_px);
    Some(median * scale).filter(|r| r.is_finite())
}
