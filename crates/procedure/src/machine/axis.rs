//! Step 6, the tool axis orientation (thesis 6.2): from the tool directions the camera saw in
//! the second-stage views, with the TCP known.

use nalgebra::Vector2;
use tcpcal_calib::{AxisView, CalibError, ToolAxis, tool_axis_from_views};

use super::Calibrated;
use super::verify::Solved;

/// Standard deviation assumed for each detected tool direction, degrees.
const DIRECTION_SIGMA_DEG: f64 = 0.2;

/// The tool axis from every centred second-stage view.
pub(super) fn tool_axis(cal: &Calibrated, solved: &Solved) -> Result<ToolAxis, CalibError> {
    let views: Vec<AxisView> = solved
        .stage2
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
    tool_axis_from_views(
        &cal.camera,
        &views,
        &solved.estimate.tcp_mm,
        DIRECTION_SIGMA_DEG,
    )
}
