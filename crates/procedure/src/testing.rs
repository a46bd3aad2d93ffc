//! Fixtures for the tests of the crates that store, show or send a calibration or a check
//! result (the `testing` feature; never in a shell): one plausible [`CalibrationResult`] and
//! one [`CheckResult`] instead of a copy of their fields in every test file (`duplicates`
//! listed them in bridge's store.rs and tests/tool_store.rs, protocol's event.rs and web's
//! tools.rs).

use tcpcal_geometry::KukaFrame;

use crate::check::CheckResult;
use crate::types::CalibrationResult;

/// A finished calibration of the tool `tool` in the reference cell: the camera base at
/// A, B, C = 0, 0, -90 deg and 0.021 mm/px, uncertainties of the thesis' size (sigma 2 um,
/// 95 % bound 9 um, residual 4 um), 40 moves, images and observations, no reference flange
/// pose. A test changes what it looks at with struct update syntax
/// (`CalibrationResult { moves: 7, ..calibration_result(tool) }`).
pub fn calibration_result(tool: KukaFrame) -> CalibrationResult {
    CalibrationResult {
        tool,
        sigma_mm: [0.002; 3],
        bound95_mm: 0.009,
        verification_residual_mm: 0.004,
        verification_residuals_mm: vec![0.004],
        tool_data_krl: String::new(),
        rough_tcp_mm: [tool.x, tool.y, tool.z],
        analytic_tcp_mm: vec![],
        analytic_combined_tcp_mm: None,
        second_stage_angles_deg: [22.5, 22.5, 22.5],
        tool_axis: [0.0, 0.0, 1.0],
        axis_bound95_deg: 0.02,
        axis_to_tcp_line_deg: 0.4,
        camera_abc_deg: [0.0, 0.0, -90.0],
        camera_scale_mm_per_px: [0.021, 0.021],
        moves: 40,
        images: 40,
        robot_time_s: 30.0,
        observations: 40,
        bound_target: None,
        reference_flange: None,
    }
}

/// A check of the tool stored as `stored` that found the tip `deviation_mm` (flange frame)
/// away from it: judged against a 0.1 mm tolerance, 95 % bound 0.02 mm, the corrected TCP
/// the stored one plus the deviation, 7 moves and 8 images at 0.021 mm/px measured.
pub fn check_result(stored: KukaFrame, deviation_mm: [f64; 3]) -> CheckResult {
    let [dx, dy, dz] = deviation_mm;
    let norm = (dx * dx + dy * dy + dz * dz).sqrt();
    CheckResult {
        deviation_mm,
        deviation_norm_mm: norm,
        bound95_mm: 0.02,
        passed: norm <= 0.1,
        tolerance_mm: 0.1,
        corrected_tcp_mm: [stored.x + dx, stored.y + dy, stored.z + dz],
        residual_rms_px: 0.1,
        scale_mm_per_px: [0.021, 0.021],
        scale_measured: true,
        moves: 7,
        images: 8,
    }
}
