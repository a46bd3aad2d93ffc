//! "Simulate before execute": a motion is interpolated the way the controller would move
//! and the first problem on the way is reported, before anything is sent to the robot.
//!
//! PTP moves all axes linearly and synchronously in axis space (the slowest axis decides
//! the duration, the others are slowed down to arrive together). LIN moves the TCP on a
//! straight line with the orientation interpolated on the shortest rotation (slerp); the
//! axes follow by inverse kinematics at every fine step, continuing from the previous
//! step (a controller never changes configuration during a CP motion).
//!
//! The checks at every interpolation point, in this order: software limits, continuity of
//! the axes (LIN only: a jump between fine steps means a singularity is being crossed),
//! singularities (LIN always, PTP only if configured), the workspace box for the TCP.
//! Before interpolating, the whole move's TCP translation and rotation are compared with
//! the configured maximum step.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use tcpcal_geometry::{KukaFrame, wrap_deg};

use crate::kinematics::{IkSolution, KinematicsError};
use crate::limits::{Axes, JointLimits};
use crate::opw::OpwParameters;

/// Upper bound on interpolation points of one motion; finer configured steps are coarsened
/// so that a hostile configuration cannot exhaust memory.
pub const MAX_INTERPOLATION_POINTS: usize = 100_000;

/// Default largest TCP reorientation of one motion, degrees: about twice the calibration's
/// largest single turn (31.7 deg over 16 twin runs, `examples/travel.rs` of tcpcal-sim).
pub const DEFAULT_MAX_STEP_DEG: f64 = 65.0;

/// Default largest travel of each axis in one motion, degrees: about twice what the
/// calibration's own moves need (A1..A6 at most 12.8, 12.3, 15.8, 36.0, 33.8, 44.0 deg
/// over 16 twin runs, `examples/travel.rs` of tcpcal-sim), far below a configuration
/// flip (A4 and A6 by 180 deg, A5 by twice its angle).
pub const DEFAULT_MAX_AXIS_STEP_DEG: [f64; 6] = [30.0, 30.0, 35.0, 75.0, 70.0, 90.0];

/// An axis-aligned box in the robot base frame, mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WorkspaceBox {
    /// Minimum X, Y, Z in mm.
    pub min_mm: [f64; 3],
    /// Maximum X, Y, Z in mm.
    pub max_mm: [f64; 3],
}

impl Default for WorkspaceBox {
    /// Everything the arm can reach (1101 mm around A2) above the mounting plane Z = 0.
    fn default() -> Self {
        Self {
            min_mm: [-1300.0, -1300.0, 0.0],
            max_mm: [1300.0, 1300.0, 1700.0],
        }
    }
}

impl WorkspaceBox {
    /// True when the point (mm) lies inside the box (boundary included).
    pub fn contains(&self, p: &[f64; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.min_mm[i] && p[i] <= self.max_mm[i])
    }
}

/// What the motion check enforces; `Default` gives values that suit the calibration cell.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotionConfig {
    /// Axis limits and speeds.
    pub limits: JointLimits,
    /// The arm's kinematics (default: the KR 10 R1100 sixx; see `RobotModel::motion_config`).
    /// The default is not written, so configurations saved before robot models existed
    /// serialise unchanged.
    #[serde(skip_serializing_if = "OpwParameters::is_kr10_r1100_sixx")]
    pub kinematics: OpwParameters,
    /// The TCP must stay inside this box.
    pub workspace: WorkspaceBox,
    /// Largest TCP translation one motion may make, mm.
    pub max_step_mm: f64,
    /// Largest TCP rotation one motion may make, degrees.
    pub max_step_deg: f64,
    /// Largest travel of each axis A1..A6 in one motion, degrees: a configuration change
    /// (A4 and A6 by 180 deg, a wrist flip) can leave the TCP where it is and still sweep
    /// the tool through the cell, so the step in Cartesian space alone does not bound it.
    pub max_axis_step_deg: [f64; 6],
    /// Interpolation step of LIN along the path, mm.
    pub interpolation_step_mm: f64,
    /// Interpolation step of LIN orientation and of PTP axes, degrees.
    pub interpolation_step_deg: f64,
    /// Largest change of any axis between two LIN interpolation points, degrees.
    pub max_axis_jump_deg: f64,
    /// |A5| below this is a wrist singularity (A4 and A6 aligned), degrees.
    pub wrist_singularity_deg: f64,
    /// |A3 - stretched angle| below this is an elbow singularity (arm stretched), degrees.
    pub elbow_singularity_deg: f64,
    /// Wrist centre closer than this to the A1 axis is an overhead singularity, mm.
    pub overhead_singularity_mm: f64,
    /// Also refuse PTP motions through singularities (a controller does not need to).
    pub singularities_in_ptp: bool,
    /// Fraction of the axis speeds used (KUKA's override), 0 < f <= 1.
    pub speed_fraction: f64,
    /// Path speed of LIN motions, mm/s (KUKA `$VEL.CP`; 2 m/s is the controller maximum).
    pub lin_speed_mm_s: f64,
    /// Orientation speed of LIN motions, deg/s (KUKA `$VEL.ORI1`).
    pub lin_orientation_speed_deg_s: f64,
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            limits: JointLimits::default(),
            kinematics: OpwParameters::KR10_R1100_SIXX,
            workspace: WorkspaceBox::default(),
            max_step_mm: 500.0,
            max_step_deg: DEFAULT_MAX_STEP_DEG,
            max_axis_step_deg: DEFAULT_MAX_AXIS_STEP_DEG,
            interpolation_step_mm: 1.0,
            interpolation_step_deg: 0.5,
            max_axis_jump_deg: 5.0,
            wrist_singularity_deg: 2.0,
            elbow_singularity_deg: 2.0,
            overhead_singularity_mm: 20.0,
            singularities_in_ptp: false,
            speed_fraction: 1.0,
            lin_speed_mm_s: 2000.0,
            lin_orientation_speed_deg_s: 200.0,
        }
    }
}

/// How the controller moves to the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum MotionKind {
    /// Point to point: synchronous linear interpolation in axis space.
    Ptp,
    /// Straight line of the TCP in Cartesian space.
    Lin,
}

/// Where to move.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum MotionTarget {
    /// Axis values (E6AXIS), degrees.
    Axes(Axes),
    /// TCP pose in the base frame (the flange pose when the tool is the identity), with an
    /// optional KUKA (Status, Turn) that selects the solution for PTP; without it, the
    /// solution nearest to the current axes is taken. LIN ignores S and T, as KUKA does.
    Pose {
        /// TCP pose in the base frame, mm / deg.
        pose: KukaFrame,
        /// Optional (Status, Turn).
        configuration: Option<(u8, u8)>,
    },
}

/// The kind of singularity met.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SingularityKind {
    /// A5 near 0: A4 and A6 rotate about the same line.
    Wrist,
    /// Arm stretched: A3 near the angle where A2, A3 and the wrist centre are in line.
    Elbow,
    /// Wrist centre near the A1 axis.
    Overhead,
}

impl std::fmt::Display for SingularityKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SingularityKind::Wrist => "wrist (A5 near 0)",
            SingularityKind::Elbow => "elbow (arm stretched)",
            SingularityKind::Overhead => "overhead (wrist centre near the A1 axis)",
        })
    }
}

/// The first problem of a motion. `fraction` is where along the motion it occurs (0 = start,
/// 1 = target).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// A number in the request or the configuration is NaN, infinite or out of range.
    #[error("invalid motion request: {what}; send finite numbers in mm and degrees")]
    InvalidInput {
        /// What is wrong.
        what: String,
    },
    /// The target pose has no solution within the limits.
    #[error("target not reachable: {0}")]
    Unreachable(#[from] KinematicsError),
    /// An axis leaves its software limits.
    #[error(
        "A{axis} would reach {value_deg:.2} deg at {:.0}% of the motion, outside its limits {min_deg}..{max_deg} deg; choose a target nearer the middle of the axis ranges",
        fraction * 100.0
    )]
    JointLimit {
        /// Axis number 1..6.
        axis: usize,
        /// The offending value in degrees.
        value_deg: f64,
        /// Lower limit in degrees.
        min_deg: f64,
        /// Upper limit in degrees.
        max_deg: f64,
        /// Position along the motion, 0..1.
        fraction: f64,
    },
    /// The path passes (too close to) a singularity.
    #[error(
        "{kind} singularity at {:.0}% of the motion (axes {axes:?}); change the orientation or use PTP",
        fraction * 100.0
    )]
    Singularity {
        /// Which singularity.
        kind: SingularityKind,
        /// Axes at that point, degrees.
        axes: Axes,
        /// Position along the motion, 0..1.
        fraction: f64,
    },
    /// The TCP leaves the workspace box.
    #[error(
        "the TCP would leave the workspace box at {point_mm:?} mm ({:.0}% of the motion); move the target inside the box or enlarge it",
        fraction * 100.0
    )]
    OutsideWorkspace {
        /// TCP position in the base frame, mm.
        point_mm: [f64; 3],
        /// Position along the motion, 0..1.
        fraction: f64,
    },
    /// The whole move is larger than allowed for one motion.
    #[error(
        "motion too large: the TCP would move {translation_mm:.1} mm and turn {rotation_deg:.1} deg, the maximum step is {max_mm} mm / {max_deg} deg; split it into smaller moves"
    )]
    StepTooLarge {
        /// TCP translation of the move, mm.
        translation_mm: f64,
        /// TCP rotation of the move, degrees.
        rotation_deg: f64,
        /// Configured maximum translation, mm.
        max_mm: f64,
        /// Configured maximum rotation, degrees.
        max_deg: f64,
    },
    /// One axis would travel further in this motion than allowed (a configuration change
    /// or a large reorientation).
    #[error(
        "A{axis} would travel {travel_deg:.1} deg in one motion, the maximum is {max_deg} deg (a change of arm configuration or a large turn); split it into smaller moves or choose the solution nearer the current axes"
    )]
    AxisStepTooLarge {
        /// Axis number 1..6.
        axis: usize,
        /// Travel of that axis over the motion, degrees.
        travel_deg: f64,
        /// Configured maximum, degrees.
        max_deg: f64,
    },
    /// An axis would jump between two fine LIN steps (a singularity or configuration
    /// change is crossed).
    #[error(
        "A{axis} would jump {jump_deg:.1} deg within one interpolation step at {:.0}% of the LIN motion (a singularity is crossed); use PTP or another orientation",
        fraction * 100.0
    )]
    AxisJump {
        /// Axis number 1..6.
        axis: usize,
        /// Change within one step, degrees.
        jump_deg: f64,
        /// Position along the motion, 0..1.
        fraction: f64,
    },
    /// A LIN path point has no inverse kinematics solution at all.
    #[error(
        "the LIN path leaves the reachable space at {:.0}% of the motion: {source}",
        fraction * 100.0
    )]
    PathUnreachable {
        /// Why the point cannot be reached.
        source: KinematicsError,
        /// Position along the motion, 0..1.
        fraction: f64,
    },
}

/// A motion that passed every check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionPlan {
    /// PTP or LIN.
    pub kind: MotionKind,
    /// Axes at every interpolation point, the current axes first and the target last.
    pub path: Vec<Axes>,
    /// The final axes with their Status and Turn.
    pub target: IkSolution,
    /// Duration from the axis speeds (and for LIN the path speeds), seconds.
    pub duration_s: f64,
}

/// The motion checker: holds a [`MotionConfig`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MotionCheck {
    /// What is enforced.
    pub config: MotionConfig,
}

impl MotionCheck {
    /// A checker enforcing `config`.
    pub fn new(config: MotionConfig) -> Self {
        Self { config }
    }

    /// Checks a motion from `current` to `target` with the tool `tool` (TCP in the flange
    /// frame; identity for the flange) and returns the planned axis path and its duration,
    /// or the first problem on the way.
    pub fn check(
        &self,
        current: &Axes,
        target: &MotionTarget,
        kind: MotionKind,
        tool: &KukaFrame,
    ) -> Result<MotionPlan, MotionError> {
        let cfg = &self.config;
        self.validate(current, target, tool)?;
        let limits = &cfg.limits;
        if let Some((i, v)) = limits.first_violation(current) {
            return Err(self.limit_error(i, v, 0.0));
        }
        let tool_iso = tool.to_isometry();
        let tool_inv = tool_iso.inverse();
        let start_tcp = cfg.kinematics.forward_isometry(current) * tool_iso;
        let target_tcp = match target {
            MotionTarget::Axes(a) => cfg.kinematics.forward_isometry(a) * tool_iso,
            MotionTarget::Pose { pose, .. } => pose.to_isometry(),
        };
        let translation_mm = (target_tcp.translation.vector - start_tcp.translation.vector).norm();
        let rotation_deg = start_tcp
            .rotation
            .angle_to(&target_tcp.rotation)
            .to_degrees();
        if translation_mm > cfg.max_step_mm || rotation_deg > cfg.max_step_deg {
            return Err(MotionError::StepTooLarge {
                translation_mm,
                rotation_deg,
                max_mm: cfg.max_step_mm,
                max_deg: cfg.max_step_deg,
            });
        }
        match kind {
            MotionKind::Ptp => {
                let goal = match target {
                    MotionTarget::Axes(a) => {
                        if let Some((i, v)) = limits.first_violation(a) {
                            return Err(self.limit_error(i, v, 1.0));
                        }
                        *a
                    }
                    MotionTarget::Pose {
                        pose,
                        configuration,
                    } => {
                        let flange = KukaFrame::from_isometry(&(pose.to_isometry() * tool_inv));
                        match configuration {
                            Some((s, t)) => {
                                cfg.kinematics
                                    .inverse_with_configuration(&flange, *s, *t, current, limits)?
                                    .axes
                            }
                            None => cfg
                                .kinematics
                                .inverse_all(&flange, current, limits)?
                                .first()
                                .map(|s| s.axes)
                                .ok_or(KinematicsError::OutsideLimits {
                                    axis: 0,
                                    value_deg: f64::NAN,
                                })?,
                        }
                    }
                };
                self.ptp(current, &goal, &tool_iso)
            }
            MotionKind::Lin => self.lin(current, &start_tcp, &target_tcp, &tool_inv, &tool_iso),
        }
    }

    fn validate(
        &self,
        current: &Axes,
        target: &MotionTarget,
        tool: &KukaFrame,
    ) -> Result<(), MotionError> {
        let bad = |what: &str| {
            Err(MotionError::InvalidInput {
                what: what.to_string(),
            })
        };
        let c = &self.config;
        if !current.is_finite() {
            return bad("the current axes are not finite");
        }
        let target_ok = match target {
            MotionTarget::Axes(a) => a.is_finite(),
            MotionTarget::Pose { pose, .. } => pose.is_finite(),
        };
        if !target_ok {
            return bad("the target is not finite");
        }
        if !tool.is_finite() {
            return bad("the tool frame is not finite");
        }
        let positive = [
            c.interpolation_step_mm,
            c.interpolation_step_deg,
            c.speed_fraction,
            c.lin_speed_mm_s,
            c.lin_orientation_speed_deg_s,
            c.max_axis_jump_deg,
        ];
        if positive.iter().any(|v| !v.is_finite() || *v <= 0.0)
            || c.limits
                .speed_deg_s
                .iter()
                .any(|v| !v.is_finite() || *v <= 0.0)
            || c.speed_fraction > 1.0
        {
            return bad(
                "the motion configuration needs positive finite steps and speeds (speed fraction at most 1)",
            );
        }
        if [c.max_step_mm, c.max_step_deg].iter().any(|v| v.is_nan())
            || c.max_axis_step_deg.iter().any(|v| v.is_nan() || *v < 0.0)
        {
            return bad("the maximum steps must be numbers >= 0 (mm, deg, deg per axis)");
        }
        // A NaN threshold would silently disable its check: refuse it (fail safe).
        if [
            c.wrist_singularity_deg,
            c.elbow_singularity_deg,
            c.overhead_singularity_mm,
        ]
        .iter()
        .any(|v| v.is_nan() || *v < 0.0)
        {
            return bad("the singularity distances must be numbers >= 0");
        }
        Ok(())
    }

    fn limit_error(&self, index: usize, value_deg: f64, fraction: f64) -> MotionError {
        MotionError::JointLimit {
            axis: index + 1,
            value_deg,
            min_deg: self
                .config
                .limits
                .min_deg
                .get(index)
                .copied()
                .unwrap_or(f64::NAN),
            max_deg: self
                .config
                .limits
                .max_deg
                .get(index)
                .copied()
                .unwrap_or(f64::NAN),
            fraction,
        }
    }

    /// Refuses a motion in which one axis travels further than configured.
    fn check_axis_travel(&self, from: &Axes, to: &Axes) -> Result<(), MotionError> {
        for (i, max_deg) in self.config.max_axis_step_deg.iter().enumerate() {
            let travel_deg = (to.0[i] - from.0[i]).abs();
            if travel_deg > *max_deg {
                return Err(MotionError::AxisStepTooLarge {
                    axis: i + 1,
                    travel_deg,
                    max_deg: *max_deg,
                });
            }
        }
        Ok(())
    }

    /// The singularity at `axes`, if it is within the configured distances.
    pub fn singularity(&self, axes: &Axes) -> Option<SingularityKind> {
        let c = &self.config;
        let k = &c.kinematics;
        let chain = k.chain_axes(axes);
        if wrap_deg(chain.0[4]).abs() < c.wrist_singularity_deg {
            return Some(SingularityKind::Wrist);
        }
        if (chain.0[2] - k.stretched_a3_deg()).abs() < c.elbow_singularity_deg {
            return Some(SingularityKind::Elbow);
        }
        let wc = k.wrist_centre(&KukaFrame::from_isometry(&k.forward_isometry(axes)));
        if libm::hypot(wc.x, wc.y) < c.overhead_singularity_mm {
            return Some(SingularityKind::Overhead);
        }
        None
    }

    /// Checks one interpolation point (limits, singularity if asked, workspace).
    fn check_point(
        &self,
        axes: &Axes,
        tool: &Isometry3<f64>,
        fraction: f64,
        singularities: bool,
    ) -> Result<(), MotionError> {
        if let Some((i, v)) = self.config.limits.first_violation(axes) {
            return Err(self.limit_error(i, v, fraction));
        }
        if let Some(kind) = singularities.then(|| self.singularity(axes)).flatten() {
            return Err(MotionError::Singularity {
                kind,
                axes: *axes,
                fraction,
            });
        }
        let tcp = (self.config.kinematics.forward_isometry(axes) * tool)
            .translation
            .vector;
        let point_mm = [tcp.x, tcp.y, tcp.z];
        if !self.config.workspace.contains(&point_mm) {
            return Err(MotionError::OutsideWorkspace { point_mm, fraction });
        }
        Ok(())
    }

    fn ptp(
        &self,
        current: &Axes,
        goal: &Axes,
        tool: &Isometry3<f64>,
    ) -> Result<MotionPlan, MotionError> {
        let c = &self.config;
        self.check_axis_travel(current, goal)?;
        let travel = current.max_abs_diff_deg(goal);
        let steps = step_count(travel / c.interpolation_step_deg);
        let mut path = Vec::with_capacity(steps + 1);
        path.push(*current);
        for i in 1..=steps {
            let f = i as f64 / steps as f64;
            let mut q = [0.0; 6];
            for (k, v) in q.iter_mut().enumerate() {
                *v = current.0[k] + (goal.0[k] - current.0[k]) * f;
            }
            let q = if i == steps { *goal } else { Axes(q) };
            self.check_point(&q, tool, f, c.singularities_in_ptp)?;
            path.push(q);
        }
        Ok(MotionPlan {
            kind: MotionKind::Ptp,
            path,
            target: self.config.kinematics.solution(*goal),
            duration_s: c.limits.ptp_duration_s(current, goal, c.speed_fraction),
        })
    }

    fn lin(
        &self,
        current: &Axes,
        start: &Isometry3<f64>,
        goal: &Isometry3<f64>,
        tool_inv: &Isometry3<f64>,
        tool: &Isometry3<f64>,
    ) -> Result<MotionPlan, MotionError> {
        let c = &self.config;
        let distance = (goal.translation.vector - start.translation.vector).norm();
        let angle_deg = start.rotation.angle_to(&goal.rotation).to_degrees();
        let steps = step_count(
            (distance / c.interpolation_step_mm).max(angle_deg / c.interpolation_step_deg),
        );
        let mut path = Vec::with_capacity(steps + 1);
        path.push(*current);
        let mut prev = *current;
        let mut duration_s = 0.0;
        let seg_mm = distance / steps as f64;
        let seg_deg = angle_deg / steps as f64;
        for i in 1..=steps {
            let f = i as f64 / steps as f64;
            let p = start.translation.vector.lerp(&goal.translation.vector, f);
            // Shortest-arc interpolation; exactly opposite orientations (180 deg) have no
            // unique shortest arc, nalgebra's slerp then picks one consistently.
            let r: UnitQuaternion<f64> = start.rotation.slerp(&goal.rotation, f);
            let tcp = Isometry3::from_parts(Translation3::from(p), r);
            let flange = KukaFrame::from_isometry(&(tcp * tool_inv));
            let q = self
                .config
                .kinematics
                .inverse_continuous(&flange, &prev)
                .map_err(|source| MotionError::PathUnreachable {
                    source,
                    fraction: f,
                })?;
            if let Some((k, v)) = c.limits.first_violation(&q) {
                return Err(self.limit_error(k, v, f));
            }
            let (k, jump) =
                q.0.iter()
                    .zip(prev.0)
                    .map(|(a, b)| (a - b).abs())
                    .enumerate()
                    .fold((0, 0.0), |m, x| if x.1 > m.1 { x } else { m });
            if jump > c.max_axis_jump_deg {
                return Err(MotionError::AxisJump {
                    axis: k + 1,
                    jump_deg: jump,
                    fraction: f,
                });
            }
            self.check_point(&q, tool, f, true)?;
            duration_s += (c.limits.ptp_duration_s(&prev, &q, 1.0))
                .max(seg_mm / c.lin_speed_mm_s)
                .max(seg_deg / c.lin_orientation_speed_deg_s)
                / c.speed_fraction;
            path.push(q);
            prev = q;
        }
        self.check_axis_travel(current, &prev)?;
        Ok(MotionPlan {
            kind: MotionKind::Lin,
            path,
            target: self.config.kinematics.solution(prev),
            duration_s,
        })
    }
}

/// Number of interpolation steps for a motion `units` steps long: at least 1, at most
/// [`MAX_INTERPOLATION_POINTS`].
fn step_count(units: f64) -> usize {
    if units.is_finite() && units > 1.0 {
        (units.ceil() as usize).min(MAX_INTERPOLATION_POINTS)
    } else {
        1
    }
}
