//! Step 6, the tool axis orientation (thesis 6.2): from the tool directions the camera saw in
//! the second-stage views, with the TCP known, fitted together with a correction of the
//! camera base's rotation ([`tcpcal_calib::tool_axis_with_camera`]).

use nalgebra::{Vector2, Vector3};
use tcpcal_calib::{AxisView, CalibError, ToolAxis, tool_axis_with_camera};

use super::Calibrated;
use super::state::{Solved, Stage2};

/// Standard deviation assumed for each detected tool direction, degrees (until the joint
/// fit's residuals give their own).
const DIRECTION_SIGMA_DEG: f64 = 0.2;
/// Prior standard deviation of the camera base's rotation per axis, degrees: the planar
/// moves' robot scatter over their length (0.1-0.3 deg), with a margin.
const CAMERA_SIGMA_DEG: f64 = 1.0;

/// The tool axis from every centred second-stage view.
pub(super) fn tool_axis(cal: &Calibrated, solved: &Solved) -> Result<ToolAxis, CalibError> {
    tool_axis_of(cal, &solved.stage2, &solved.estimate.tcp_mm)
}

/// The tool axis from the second-stage views measured so far, with the TCP `tcp_mm`.
pub(super) fn tool_axis_of(
    cal: &Calibrated,
    stage2: &Stage2,
    tcp_mm: &Vector3<f64>,
) -> Result<ToolAxis, CalibError> {
    let views: Vec<AxisView> = stage2
        .done
        .iter()
        .flatten()
        .map(|(m, _)| {
            let a = m.tip.direction_deg.to_radians();
            AxisView {
                flange: m.flange.to_isometry(),
                direction_px: Vector2::new(libm::cos(a), libm::sin(a)),
            }
        })
        .collect();
    tool_axis_with_camera(
        &cal.camera,
        &views,
        tcp_mm,
        DIRECTION_SIGMA_DEG,
        CAMERA_SIGMA_DEG,
    )
    .map(|j| j.axis)
}
