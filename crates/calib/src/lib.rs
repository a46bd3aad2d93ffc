//! TCP calibration mathematics (thesis chapters 4 and 5), pure and wasm32-safe.
//!
//! * [`lsq`]: least squares (4.17-4.18) for a fixed 3-D point and for
//!   camera-centred poses (image-plane constraints), solved by SVD.
//! * [`analytic`]: the analytic solution (4.30-4.41, 4.45) and the combination
//!   of several initial positions (end of 4.6).
//! * [`amplification`]: the error amplification matrix (4.43), predicted TCP
//!   error from pixel noise and robot repeatability, angle recommendation.
//! * [`sphere`]: the manual 4-point sphere method (1.1), the baseline.
//! * [`base`]: camera base `R_pi` and pixel scales from planar moves (4.14,
//!   4.16), and KUKA's 3-point base method (4.3.1).
//! * [`axis`]: the tool axis from two views 90 deg apart (6.2).
//! * [`stats`]: the chapter-5 statistics and the Nakagami model (5.5-5.10).
//! * [`drift`]: drift of a tool across its checks: control limits, rules, trend, forecast.
//! * [`motion`]: the flange poses the methods prescribe (rotation about a
//!   camera axis through the flange or the TCP, centring step of 4.15).
//!
//! Units: mm and degrees at every public interface, radians inside. Poses are
//! `nalgebra::Isometry3` (flange -> base, mm); KUKA A, B, C conversions are in
//! `tcpcal-geometry`. Every result carries a covariance and a 95 % bound.
//!
//! How a procedure uses it: rotate the flange about z, then x, of `W_pi`,
//! re-centre the tip each time, and hand the poses with the detected tips in:
//!
//! ```
//! use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
//! use tcpcal_calib::{AnalyticPoses, CameraBase, NoiseModel, TipObservation, analytic_tcp, solve_image_plane};
//!
//! // Camera looking along base +Y: image u = base +X, v = base -Z.
//! let r_pi = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
//!     Vector3::x(), -Vector3::z(), Vector3::y(),
//! ]));
//! let camera = CameraBase::new(r_pi, 0.021, 0.021, Vector2::new(1024.0, 1024.0))?;
//! let tcp = Vector3::new(4.11, -21.95, 187.58); // unknown to the procedure
//! let tip = Vector3::new(650.0, 0.0, 450.0);    // a point on the optical axis
//! let r1 = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
//! // What Algorithm 4.1 would reach: tip back on the reference pixel.
//! let seen = |r: Rotation3<f64>, depth_shift: f64| {
//!     let p = tip + r_pi * Vector3::new(0.0, 0.0, depth_shift) - r * tcp;
//!     let pose = Isometry3::from_parts(Translation3::from(p), UnitQuaternion::from_rotation_matrix(&r));
//!     TipObservation::centred(pose, &camera)
//! };
//! let about = |axis: Vector3<f64>, deg: f64| Rotation3::from_scaled_axis(r_pi * axis * deg.to_radians());
//! let r3 = about(Vector3::x(), 22.5) * r1;
//! let depth3 = (r_pi.inverse() * (r3 * tcp - r1 * tcp)).z; // x rotation changes the depth
//! let poses = AnalyticPoses {
//!     initial: seen(r1, 0.0),
//!     z_rotated: seen(about(Vector3::z(), 22.5) * r1, 0.0),
//!     x_rotated: seen(r3, depth3),
//!     y_step: None,
//! };
//! let est = analytic_tcp(&camera, &poses, &NoiseModel::default())?;
//! assert!((est.tcp_mm - tcp).norm() < 1e-9);
//! println!("TCP {:?} mm, 95 % bound {:.3} mm", est.tcp_mm, est.bound95_mm);
//! // Any number of centred poses: least squares on the image-plane constraints.
//! let ls = solve_image_plane(&camera, &[poses.initial, poses.z_rotated, poses.x_rotated], &NoiseModel::default())?;
//! assert!((ls.tcp_mm - tcp).norm() < 1e-9);
//! # Ok::<(), tcpcal_calib::CalibError>(())
//! ```

pub mod amplification;
pub mod analytic;
pub mod axis;
pub mod axis_joint;
pub mod base;
pub mod camera;
pub mod drift;
pub mod error;
pub mod estimate;
mod linalg;
pub mod lsq;
pub mod motion;
pub mod pose;
pub mod sphere;
pub mod stats;
pub mod uncertainty;

pub use amplification::{
    AngleLimits, AngleRecommendation, ErrorPrediction, RotationAngles, amplification_matrix,
    amplification_matrix_with_y, max_angle_for_travel_deg, predict_analytic_error,
    recommend_angles,
};
pub use analytic::{AnalyticPoses, analytic_combined, analytic_tcp};
pub use axis::{
    AxisView, ToolAxis, angle_from_image_vertical_deg, rotation_for_axis, tool_axis_from_views,
};
pub use axis_joint::{JointAxis, tool_axis_with_camera};
pub use base::{
    BaseFitOptions, CameraBaseFit, PlanarSample, TaughtBase, fit_camera_base,
    kuka_three_point_base, pixel_scales_from_move,
};
pub use camera::{CameraBase, TipObservation};
pub use error::{CalibError, Result};
pub use estimate::{TcpEstimate, TcpMethod};
pub use lsq::{
    image_plane_worst_shift_mm, solve_fixed_point, solve_fixed_point_with_offsets,
    solve_image_plane,
};
pub use motion::{CameraAxis, centring_pose, rotate_about_camera_axis};
pub use pose::{FlangePose, flange_pose_from_kuka};
pub use sphere::four_point_sphere;
pub use stats::{Correlation, Histogram, Nakagami, PointStatistics};
pub use uncertainty::NoiseModel;
