//! The TCP check (issue 15) against the twin: calibrate a cell, then bring the tool back
//! (unchanged, or bent: its TCP shifted by a known vector) and check it with
//! [`TcpCheck`]. The ground truth says how far the reported deviation is from the real one.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use tcpcal_procedure::{
    CheckAction, CheckConfig, CheckError, CheckResult, Procedure, ProcedureConfig, TcpCheck,
};

use crate::cell::CellConfig;
use crate::driver::{Driver, DriverError, run};
use crate::rng::SimRng;
use crate::study::{StudyKind, cell_config};

/// Where the tool comes back to the camera for its check, from the cell's start pose, in
/// the camera frame (x, y across the optical axis, z along it), mm.
const RETURN_OFFSET_MM: [f64; 3] = [4.0, -3.0, 2.0];
/// Requests after which a check counts as runaway (a driver or check bug).
const MAX_CHECK_REQUESTS: usize = 200;

/// Runs `check` against the cell of `driver` until it finishes.
pub fn run_check(
    check: &mut TcpCheck,
    driver: &mut Driver,
) -> Result<Result<CheckResult, CheckError>, DriverError> {
    for _ in 0..MAX_CHECK_REQUESTS {
        let request = match check.poll() {
            CheckAction::Request(r) => r,
            CheckAction::Done(r) => return Ok(Ok(r)),
            CheckAction::Failed(e) => return Ok(Err(e)),
        };
        let obs = driver.execute(&request)?;
        // A rejected observation would be a driver bug; the check stays consistent.
        let _ = check.handle(obs);
    }
    Err(DriverError::Runaway(MAX_CHECK_REQUESTS))
}

/// One check of a study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckRun {
    /// Seed of the cell.
    pub seed: u64,
    /// The shift given to the tool's TCP after the calibration, flange frame, mm.
    pub shift_mm: [f64; 3],
    /// Its length, mm.
    pub shift_norm_mm: f64,
    /// The deviation the check reported, mm (flange frame).
    pub deviation_mm: [f64; 3],
    /// Its length, mm.
    pub deviation_norm_mm: f64,
    /// The check's 95 % bound, mm.
    pub bound95_mm: f64,
    /// Distance between the reported deviation and the shift, mm.
    pub error_vs_shift_mm: f64,
    /// Distance between the reported deviation and the real one (true TCP minus the stored
    /// one, which includes the calibration's own error), mm.
    pub error_vs_truth_mm: f64,
    /// Passed the tolerance.
    pub passed: bool,
    /// Robot moves of the check.
    pub moves: usize,
    /// Robot time of the check, s.
    pub robot_time_s: f64,
    /// The check started with a move to the calibration's reference pose (false: it
    /// centred the tip where the robot was, as for a TCP read from `$TOOL_DATA` only).
    pub from_reference: bool,
}

/// Calibrates the default cell of `seed` (`sensor_px` camera), shifts the tool's TCP by
/// `shift_mm` in a seeded random direction and checks it, from the calibration's reference
/// pose when `from_reference` (else centring the tip from the cell's start pose). Errors
/// say what failed.
pub fn check_run(
    seed: u64,
    sensor_px: usize,
    shift_mm: f64,
    from_reference: bool,
) -> Result<CheckRun, String> {
    let cfg = cell_config(StudyKind::Precision, seed, sensor_px);
    check_run_on(&cfg, seed, shift_mm, from_reference)
}

/// As [`check_run`] on the cell `cfg`.
pub fn check_run_on(
    cfg: &CellConfig,
    seed: u64,
    shift_mm: f64,
    from_reference: bool,
) -> Result<CheckRun, String> {
    let mut driver = Driver::new(cfg.clone()).map_err(|e| e.to_string())?;
    let mut procedure = Procedure::new(ProcedureConfig::default());
    let report = run(&mut procedure, &mut driver).map_err(|e| e.to_string())?;
    let calib = report
        .outcome
        .map_err(|f| format!("the calibration before the check failed: {f}"))?;
    let stored = Vector3::new(calib.tool.x, calib.tool.y, calib.tool.z);

    let mut rng = SimRng::new(seed ^ 0xC4EC_0000_7C90_0015);
    let dir = Vector3::new(rng.normal(), rng.normal(), rng.normal())
        .try_normalize(1e-12)
        .unwrap_or_else(Vector3::z);
    let shift = dir * shift_mm;
    let mut later = cfg.clone();
    later.seed = seed.wrapping_add(1_000_003);
    later.tool.tcp_mm += shift;
    // The tool comes back from production elsewhere: the cell's start pose moved across the
    // optical axis (the tip off the image centre) and along it.
    let [ca, cb, cc] = calib.camera_abc_deg;
    let away = tcpcal_geometry::rotation_from_abc_deg(ca, cb, cc) * Vector3::from(RETURN_OFFSET_MM);
    let f = &mut later.start_flange;
    (f.x, f.y, f.z) = (f.x + away.x, f.y + away.y, f.z + away.z);
    let truth = later.tool.tcp_mm - stored;
    let mut driver = Driver::new(later).map_err(|e| e.to_string())?;
    let mut config = CheckConfig::new(
        [stored.x, stored.y, stored.z],
        calib.camera_abc_deg,
        calib.camera_scale_mm_per_px,
    );
    if from_reference {
        config.reference = Some(
            calib
                .reference_flange
                .ok_or("the calibration has no reference pose")?,
        );
    }
    let mut check = TcpCheck::new(config).map_err(|e| e.to_string())?;
    let result = run_check(&mut check, &mut driver)
        .map_err(|e| e.to_string())?
        .map_err(|e| e.to_string())?;
    let d = Vector3::from(result.deviation_mm);
    Ok(CheckRun {
        seed,
        shift_mm: [shift.x, shift.y, shift.z],
        shift_norm_mm: shift.norm(),
        deviation_mm: result.deviation_mm,
        deviation_norm_mm: result.deviation_norm_mm,
        bound95_mm: result.bound95_mm,
        error_vs_shift_mm: (d - shift).norm(),
        error_vs_truth_mm: (d - truth).norm(),
        passed: result.passed,
        moves: result.moves,
        robot_time_s: driver.robot_time_s(),
        from_reference,
    })
}
