//! tcpcal-procedure: the autonomous TCP calibration (thesis 4.3-4.6, 6.2) as a
//! deterministic sans-IO state machine. It knows nothing of the digital twin: the driver
//! that runs it against the twin, and the studies, live in `tcpcal-sim`.
//!
//! Driving it (the browser app, the bridge, the CLI and the tests all do this):
//!
//! ```no_run
//! use tcpcal_procedure::{Action, Procedure, ProcedureConfig};
//! let mut p = Procedure::new(ProcedureConfig::default());
//! loop {
//!     match p.poll() {
//!         Action::Request(_req) => {
//!             // execute the request (read pose, move, grab frame), then answer:
//!             // p.handle(Observation::MoveDone { id: req.id(), flange, axes })?;
//!             break;
//!         }
//!         Action::Paused => break,
//!         Action::Done(result) => { println!("{}", result.tool_data_krl); break; }
//!         Action::Failed(why) => { println!("{why}"); break; }
//!     }
//! }
//! ```
//!
//! The state ([`Procedure`]) serialises with serde; after restoring it call
//! [`Procedure::resume_after_restart`]. [`Procedure::progress`] gives the step, the moves
//! done and an estimate of the moves left. Every tip measurement is checked before it is
//! used (its 95 % radius, and after a translation its distance to the tip the camera base
//! predicts; [`ProcedureConfig::max_tip_radius95_px`]), grabbed again when rejected, and
//! the calibration fails with a [`DetectionProblem`] rather than use it. Pure: no I/O, clocks, threads or unseeded
//! randomness; compiles for `wasm32-unknown-unknown`.

pub mod check;
pub mod config;
pub mod machine;
#[cfg(feature = "testing")]
pub mod testing;
pub mod types;

pub use check::{CheckAction, CheckConfig, CheckError, CheckResult, TcpCheck};
pub use config::{ArmAccuracy, CameraTold, GivenCameraBase, ProcedureConfig};
pub use machine::{Procedure, TipChecks};
pub use types::{
    Action, BacklightClip, BoundShortfall, BoundTarget, CalibrationResult, DetectionProblem,
    Failure, InputError, MoveRequest, Observation, Progress, Request, Roi, StepName,
    TipMeasurement,
};
