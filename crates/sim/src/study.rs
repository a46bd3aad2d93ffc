//! The chapter-5 studies on the twin (thesis 5.2 accuracy, 5.3 precision): many seeded
//! calibrations, their statistics against the ground truth, and the manual 4-point sphere
//! method with the same robot noise beside them.

use nalgebra::{Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_calib::{Nakagami, PointStatistics, four_point_sphere};
use tcpcal_procedure::{Procedure, ProcedureConfig};

use crate::cell::CellConfig;
use crate::driver::{Driver, run};
use crate::rng::SimRng;

/// Largest random lateral offset of the start tip from the image centre, mm (accuracy study).
pub const START_OFFSET_MM: f64 = 6.0;
/// Largest random depth offset of the start tip along the optical axis, mm.
pub const START_DEPTH_MM: f64 = 5.0;
/// Largest random tilt of the start orientation about the tip, degrees.
pub const START_TILT_DEG: f64 = 5.0;
/// Tilt of the 4-point sphere poses from the start orientation, degrees.
pub const SPHERE_TILT_DEG: f64 = 30.0;

/// Which study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum StudyKind {
    /// Random initial positions (thesis 5.2).
    Accuracy,
    /// One initial position, repeated (thesis 5.3).
    Precision,
}

/// A study's set-up.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyConfig {
    /// Number of calibrations.
    pub runs: usize,
    /// Seed of the first run (run k uses `seed + k`).
    pub seed: u64,
    /// Accuracy or precision.
    pub kind: StudyKind,
    /// The procedure's configuration.
    pub procedure: ProcedureConfig,
    /// Camera sensor side, px (the reference camera has 2048).
    pub sensor_px: usize,
    /// The arm of the default cell (the procedure's motion check takes its kinematics from
    /// the cell's arm in every study).
    pub robot: tcpcal_robot::RobotModel,
}

impl Default for StudyConfig {
    fn default() -> Self {
        Self {
            runs: 20,
            seed: 1,
            kind: StudyKind::Accuracy,
            procedure: ProcedureConfig::default(),
            sensor_px: crate::camera::SENSOR_PX,
            robot: tcpcal_robot::RobotModel::default(),
        }
    }
}

/// One calibration of a study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyRun {
    /// Seed of the run.
    pub seed: u64,
    /// The TCP found, mm (absent when the run failed).
    pub tcp_mm: Option<[f64; 3]>,
    /// Error against the ground truth, mm.
    pub error_mm: Option<[f64; 3]>,
    /// The failure, when the run failed.
    pub failure: Option<String>,
    /// Moves used.
    pub moves: usize,
    /// Frames used.
    pub images: usize,
    /// Simulated robot time, s.
    pub robot_time_s: f64,
    /// Moves that failed the driver's re-check (must be 0).
    pub unchecked_moves: usize,
    /// The 4-point sphere baseline TCP of the same seed, mm.
    pub sphere_tcp_mm: Option<[f64; 3]>,
    /// Angle between the tool axis found and the true one, degrees.
    #[serde(default)]
    pub axis_error_deg: Option<f64>,
    /// How far the real tip moves when the controller, given the TCP found, turns the tool
    /// about it from the calibration's last pose (`RobotErrors::tip_excursion_mm`), mm.
    #[serde(default)]
    pub tip_excursion_mm: Option<f64>,
    /// The same with the true TCP: on an arm with kinematic errors, not zero either.
    #[serde(default)]
    pub true_tcp_excursion_mm: Option<f64>,
    /// The 95 % bound the calibration claimed for its TCP, mm: a TCP further from the truth
    /// than this is silently wrong.
    #[serde(default)]
    pub bound95_mm: Option<f64>,
    /// The TCP error's component along the true tool axis, mm (negative: the TCP found is
    /// short of the tip, as a silhouette shrunk by clipping or gamma puts it).
    #[serde(default)]
    pub error_along_axis_mm: Option<f64>,
}

/// Statistics of one method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodStats {
    /// Per-axis mean error against the ground truth, mm.
    pub mean_error_mm: [f64; 3],
    /// Per-axis standard deviation, mm.
    pub sigma_mm: [f64; 3],
    /// Largest distance from the ground truth, mm.
    pub max_distance_mm: f64,
    /// Largest distance from the mean result (thesis tables 5.1, 5.3), mm.
    pub max_distance_from_mean_mm: f64,
    /// Per-axis largest |value - mean|, mm.
    pub max_abs_deviation_mm: [f64; 3],
    /// Correlation indices xy, zy, xz (5.5).
    pub correlation: [f64; 3],
    /// Nakagami(3/2, 3 sigma^2) of the distance from the mean (5.6): m, Omega, mean, sd.
    pub nakagami: [f64; 4],
}

/// A study's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyReport {
    /// Which study.
    pub kind: StudyKind,
    /// Every run.
    pub runs: Vec<StudyRun>,
    /// The true TCP, mm.
    pub true_tcp_mm: [f64; 3],
    /// The camera method.
    pub procedure: Option<MethodStats>,
    /// The 4-point sphere baseline with the same robot noise.
    pub sphere: Option<MethodStats>,
    /// Mean moves per calibration.
    pub moves_mean: f64,
    /// Mean frames per calibration.
    pub images_mean: f64,
    /// Mean simulated robot time per calibration, s.
    pub robot_time_mean_s: f64,
    /// Runs that failed.
    pub failures: usize,
    /// Moves that failed the driver's re-check, over all runs (must be 0).
    pub unchecked_moves: usize,
}

fn stats(points: &[Vector3<f64>], truth: &Vector3<f64>) -> Option<MethodStats> {
    let s = PointStatistics::from_points(points).ok()?;
    let err = s.mean_mm - truth;
    let max_gt = points
        .iter()
        .map(|p| (p - truth).norm())
        .fold(0.0, f64::max);
    let nk = s
        .nakagami()
        .ok()
        .or_else(|| Nakagami::from_isotropic_sigma(s.pooled_sigma_mm()).ok())?;
    Some(MethodStats {
        mean_error_mm: [err.x, err.y, err.z],
        sigma_mm: [s.std_mm.x, s.std_mm.y, s.std_mm.z],
        max_distance_mm: max_gt,
        max_distance_from_mean_mm: s.max_distance_mm,
        max_abs_deviation_mm: [
            s.max_abs_deviation_mm.x,
            s.max_abs_deviation_mm.y,
            s.max_abs_deviation_mm.z,
        ],
        correlation: [s.correlation.xy, s.correlation.zy, s.correlation.xz],
        nakagami: [nk.m, nk.omega, nk.mean(), nk.std_dev()],
    })
}

/// The cell of run `seed`: the default cell, with a random start for the accuracy study.
pub fn cell_config(kind: StudyKind, seed: u64, sensor_px: usize) -> CellConfig {
    cell_config_for(&tcpcal_robot::RobotModel::default(), kind, seed, sensor_px)
}

/// [`cell_config`] on the default cell of another arm ([`CellConfig::default_cell_for`]).
pub fn cell_config_for(
    robot: &tcpcal_robot::RobotModel,
    kind: StudyKind,
    seed: u64,
    sensor_px: usize,
) -> CellConfig {
    let base = CellConfig::default_cell_for(robot.clone(), seed).with_sensor_px(sensor_px);
    match kind {
        StudyKind::Precision => base,
        StudyKind::Accuracy => {
            let mut rng = SimRng::new(seed ^ 0xA5A5_5A5A_DEAD_BEEF);
            let mut u = || 2.0 * rng.uniform() - 1.0;
            // The camera looks along base +Y: X, Z lateral, Y depth.
            let offset = Vector3::new(
                u() * START_OFFSET_MM,
                u() * START_DEPTH_MM,
                u() * START_OFFSET_MM,
            );
            let axis = Vector3::new(u(), u(), u());
            let tilt = u() * START_TILT_DEG;
            base.with_start_offset(offset, axis, tilt)
        }
    }
}

/// The manual 4-point method with the robot noise of the twin: four poses tilted about the
/// true tip, each reported with the repeatability noise of the robot.
fn sphere_baseline(cfg: &CellConfig, seed: u64) -> Option<Vector3<f64>> {
    let mut rng = SimRng::new(seed ^ 0x5151_7E7E_0F0F_1234);
    let f = cfg.start_flange.to_isometry();
    let tip = cfg.tool.tcp_base(&cfg.start_flange);
    let axes = [Vector3::x(), -Vector3::x(), Vector3::z(), -Vector3::z()];
    let sigma = cfg.robot_sigma_mm;
    let poses: Vec<_> = axes
        .iter()
        .map(|a| {
            let q =
                Rotation3::from_axis_angle(&Unit::new_normalize(*a), SPHERE_TILT_DEG.to_radians());
            let r = q * f.rotation.to_rotation_matrix();
            let t = tip
                + q * (f.translation.vector - tip)
                + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma;
            nalgebra::Isometry3::from_parts(t.into(), r.into())
        })
        .collect();
    four_point_sphere(&poses, sigma).ok().map(|e| e.tcp_mm)
}

/// The cell of run `seed` of a study on `base` (a cell from a description): its own seed,
/// and for the accuracy study a random start around the base's, scaled to the field of view
/// (lateral and depth offsets up to 15 % of the shorter side, at most the default study's).
pub fn cell_config_on(base: &CellConfig, kind: StudyKind, seed: u64) -> CellConfig {
    let mut cfg = base.clone();
    cfg.seed = seed;
    if kind == StudyKind::Precision {
        return cfg;
    }
    let cam = &cfg.camera;
    let tip = cfg.tool.tcp_base(&cfg.start_flange);
    let depth = cam.to_camera(&tip).z.max(1.0);
    let fov_mm = cam.mm_per_px_at(depth) * cam.width_px.min(cam.height_px) as f64;
    let lateral = (0.15 * fov_mm).min(START_OFFSET_MM);
    let along = (0.15 * fov_mm).min(START_DEPTH_MM);
    let mut rng = SimRng::new(seed ^ 0xA5A5_5A5A_DEAD_BEEF);
    let mut u = || 2.0 * rng.uniform() - 1.0;
    let rot = cam.pose.rotation();
    let offset = rot * Vector3::new(u() * lateral, u() * lateral, u() * along);
    let axis = Vector3::new(u(), u(), u());
    let tilt = u() * START_TILT_DEG;
    cfg.with_start_offset(offset, axis, tilt)
}

/// The tip error told where an arm's errors cannot be worked out, mm: the largest link
/// error a cell description allows.
const UNKNOWN_ARM_SPREAD_MM: f64 = 5.0;

/// What the arm's kinematic errors do to the tool's tip at the start pose, as the procedure
/// is told them (a mastering report's figures; none for an arm without errors). Where they
/// cannot be worked out (no start axes, too few turns reachable), [`UNKNOWN_ARM_SPREAD_MM`]
/// is told: the bound then says that little is known.
fn arm_accuracy(
    arm: &crate::kr10::RobotErrors,
    nominal: &tcpcal_robot::OpwParameters,
    start_axes: Option<[f64; 6]>,
    tcp_mm: &Vector3<f64>,
) -> tcpcal_procedure::ArmAccuracy {
    if arm.is_none() {
        return tcpcal_procedure::ArmAccuracy::default();
    }
    let (flange_offset_mm, tip_spread_mm) = start_axes
        .and_then(|q| arm.tip_accuracy_mm(nominal, &q, tcp_mm))
        .unwrap_or((0.0, UNKNOWN_ARM_SPREAD_MM));
    tcpcal_procedure::ArmAccuracy {
        flange_offset_mm,
        tip_spread_mm,
    }
}

/// Runs the study on the default cell.
pub fn run_study(cfg: &StudyConfig) -> StudyReport {
    run_study_with(cfg, |seed| {
        cell_config_for(&cfg.robot, cfg.kind, seed, cfg.sensor_px)
    })
}

/// Runs the study on the cells `make` gives for each run's seed.
pub fn run_study_with(cfg: &StudyConfig, make: impl Fn(u64) -> CellConfig) -> StudyReport {
    let mut runs = Vec::new();
    let mut truth = Vector3::zeros();
    for k in 0..cfg.runs {
        let seed = cfg.seed.wrapping_add(k as u64);
        let cell_cfg = make(seed);
        let robot = cell_cfg.robot.clone();
        truth = cell_cfg.tool.tcp_mm;
        let true_axis = cell_cfg.tool.axis_mm();
        let sphere = sphere_baseline(&cell_cfg, seed).map(|t| [t.x, t.y, t.z]);
        let mut run_rec = StudyRun {
            seed,
            tcp_mm: None,
            error_mm: None,
            failure: None,
            moves: 0,
            images: 0,
            robot_time_s: 0.0,
            unchecked_moves: 0,
            sphere_tcp_mm: sphere,
            axis_error_deg: None,
            tip_excursion_mm: None,
            true_tcp_excursion_mm: None,
            bound95_mm: None,
            error_along_axis_mm: None,
        };
        let (arm, nominal) = (cell_cfg.robot_errors, cell_cfg.robot.kinematics);
        let start_axes = cell_cfg.start_axes().ok();
        match Driver::new(cell_cfg) {
            Err(e) => run_rec.failure = Some(e.to_string()),
            Ok(mut driver) => {
                let mut procedure = cfg.procedure.clone();
                procedure.motion = robot.apply_to(&procedure.motion);
                procedure.arm_accuracy = arm_accuracy(&arm, &nominal, start_axes, &truth);
                let mut p = Procedure::new(procedure);
                match run(&mut p, &mut driver) {
                    Err(e) => run_rec.failure = Some(e.to_string()),
                    Ok(rep) => {
                        run_rec.moves = rep.moves;
                        run_rec.images = rep.images;
                        run_rec.robot_time_s = rep.robot_time_s;
                        run_rec.unchecked_moves = rep.unchecked_moves;
                        match rep.outcome {
                            Ok(r) => {
                                let t = Vector3::new(r.tool.x, r.tool.y, r.tool.z);
                                let e = t - rep.true_tcp_mm;
                                run_rec.tcp_mm = Some([t.x, t.y, t.z]);
                                run_rec.error_mm = Some([e.x, e.y, e.z]);
                                run_rec.bound95_mm = Some(r.bound95_mm);
                                run_rec.error_along_axis_mm = Some(e.dot(&true_axis));
                                if let Some(last) = driver.cell().move_log().last() {
                                    let truth = rep.true_tcp_mm;
                                    run_rec.tip_excursion_mm =
                                        arm.tip_excursion_mm(&nominal, &last.to_deg, &t, &truth);
                                    run_rec.true_tcp_excursion_mm = arm.tip_excursion_mm(
                                        &nominal,
                                        &last.to_deg,
                                        &truth,
                                        &truth,
                                    );
                                }
                                let found = Vector3::from(r.tool_axis);
                                run_rec.axis_error_deg = Some(
                                    libm::acos(
                                        (found.dot(&true_axis) / found.norm().max(1e-12))
                                            .clamp(-1.0, 1.0),
                                    )
                                    .to_degrees(),
                                );
                            }
                            Err(f) => run_rec.failure = Some(f.to_string()),
                        }
                    }
                }
            }
        }
        runs.push(run_rec);
    }
    let pts: Vec<Vector3<f64>> = runs
        .iter()
        .filter_map(|r| r.tcp_mm.map(|t| Vector3::new(t[0], t[1], t[2])))
        .collect();
    let sph: Vec<Vector3<f64>> = runs
        .iter()
        .filter_map(|r| r.sphere_tcp_mm.map(|t| Vector3::new(t[0], t[1], t[2])))
        .collect();
    let n = runs.len().max(1) as f64;
    StudyReport {
        kind: cfg.kind,
        true_tcp_mm: [truth.x, truth.y, truth.z],
        procedure: stats(&pts, &truth),
        sphere: stats(&sph, &truth),
        moves_mean: runs.iter().map(|r| r.moves as f64).sum::<f64>() / n,
        images_mean: runs.iter().map(|r| r.images as f64).sum::<f64>() / n,
        robot_time_mean_s: runs.iter().map(|r| r.robot_time_s).sum::<f64>() / n,
        failures: runs.iter().filter(|r| r.failure.is_some()).count(),
        unchecked_moves: runs.iter().map(|r| r.unchecked_moves).sum(),
        runs,
    }
}
