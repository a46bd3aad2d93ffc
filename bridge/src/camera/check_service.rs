//! The backlight check as the bridge answers it: run on the capture thread, the report
//! sent to every client and written to the session log (the settings and the image
//! statistics of every check and of every calibration, which runs one first).

use tcpcal_protocol::image::CheckPurpose;
use tcpcal_protocol::{ErrorCode, ServerMessage};

use crate::Services;

/// Runs a backlight check for a client's request; the report goes to everyone (and to the
/// log) and the requester needs no reply of its own.
pub async fn backlight_answer(
    services: &Services,
    purpose: CheckPurpose,
) -> Result<Option<ServerMessage>, (ErrorCode, String)> {
    let Some(feed) = &services.camera else {
        return Err((
            ErrorCode::CameraUnavailable,
            "this bridge streams no camera: start tcpcal-bridge with --camera".into(),
        ));
    };
    match feed.backlight_check(purpose).await {
        Ok(report) => {
            services.hub.publish(&ServerMessage::Backlight {
                report: Box::new(report),
            });
            Ok(None)
        }
        Err(e) => Err((
            ErrorCode::CameraUnavailable,
            format!("the backlight check could not grab: {e}"),
        )),
    }
}
