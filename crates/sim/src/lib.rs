//! The digital twin of the calibration cell.
//!
//! * [`cell`]: the one twin [`Cell`] (controller, mounted tool, camera, faults, ground
//!   truth, frames) that the bridge, the page's demo and the driver all use.
//! * [`controller`]: the simulated KR C4 running the `krl/tcpcal.src` loop (names, status
//!   codes, KRL values and the KUKAVARPROXY codec come from `tcpcal-kuka`).
//! * [`link`]: the move handshake of `tcpcal-kuka` driven against the controller on simulated time.
//! * [`model`]: what the controller needs of a robot ([`model::RobotModel`], move targets,
//!   refusals); the controller and the models both depend on it, not on each other.
//! * [`kr10`]: the KR 10 R1100 sixx (robot crate kinematics) as the controller's robot model.
//! * [`camera`]: the simulated camera (pinhole with radial distortion, ground truth).
//! * [`tool`]: the tool families as surfaces of revolution (bent necks too), their silhouette.
//! * [`desc`]: cells as data (JSON, serde only), converted into a [`CellConfig`].
//! * [`effects`]: vignetting and clutter fixed in the camera image, the camera's response.
//! * [`response`]: the camera's response (gain and clipping, gamma, lookup table, glare).
//! * [`rng`]: the seeded random generator behind every noise source.
//! * [`driver`]: runs `tcpcal-procedure` against the twin (used by `tcpcal simulate`, the
//!   page's studies and the tests); ground truth and injected faults stay on this side.
//! * [`study`]: the chapter-5 accuracy and precision studies over many seeded runs.
//!
//! Everything here is pure (no sockets, clocks, threads or unseeded randomness)
//! and compiles for `wasm32-unknown-unknown`; the network shell is `tcpcal krc-sim`.

pub mod camera;
pub mod cell;
pub mod check;
pub mod controller;
pub mod desc;
pub mod driver;
pub mod effects;
pub mod kr10;
mod lens;
mod light;
pub mod link;
pub mod model;
pub mod response;
pub mod rng;
pub mod scene;
pub mod study;
pub mod tool;

pub use cell::{Cell, CellConfig, CellError, Exposure, Faults};
pub use desc::{CellDesc, DescError};
pub use driver::{Driver, DriverError, RunReport, run};
pub use study::{StudyConfig, StudyKind, StudyReport, run_study, run_study_with};
