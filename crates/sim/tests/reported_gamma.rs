//! Issue 25: a camera that reports its gamma (a GigE camera's `GammaEnable`/`Gamma`, the
//! twin's camera alike) leaves only its gain to the images. The reference cell with the
//! backlight overexposed 1.5x is refused at its start when the response is estimated from
//! the images alone (one clipped frame cannot tell gamma from gain), and calibrates within
//! the bar when the procedure is told the camera's gamma (`ProcedureConfig::camera_gamma`).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tcpcal_procedure::{Action, CalibrationResult, Procedure, ProcedureConfig};
use tcpcal_sim::study::{StudyKind, cell_config_on};
use tcpcal_sim::{CellConfig, CellDesc, Driver};

const CELL: &str = include_str!("../../../cells/response/cone30_overexposed_1.5x.json");

/// Runs one calibration of `base` at `seed`; the result with the twin's true TCP, or why
/// it failed.
fn calibrate(
    base: &CellConfig,
    seed: u64,
    cfg: ProcedureConfig,
) -> Result<(CalibrationResult, [f64; 3]), String> {
    let mut twin = Driver::new(cell_config_on(base, StudyKind::Accuracy, seed)).unwrap();
    let mut p = Procedure::new(cfg);
    for _ in 0..10_000 {
        let req = match p.poll() {
            Action::Request(r) => r.clone(),
            Action::Done(r) => {
                let t = twin.true_tcp_mm();
                return Ok((r.clone(), [t.x, t.y, t.z]));
            }
            Action::Failed(f) => return Err(f.to_string()),
            Action::Paused => panic!("paused"),
        };
        let obs = twin.execute(&req).unwrap();
        p.handle(obs).unwrap();
    }
    panic!("no end after 10 000 requests");
}

#[test]
fn an_overexposed_camera_that_reports_its_gamma_calibrates_and_one_that_does_not_is_refused() {
    let base = CellDesc::from_json(CELL).unwrap().to_config().unwrap();
    assert_eq!(base.reported_gamma(), Some(1.0));
    let seed = base.seed;
    let blind = calibrate(&base, seed, ProcedureConfig::default());
    let Err(why) = blind else {
        panic!("calibrated although the response was estimated from clipped frames");
    };
    assert!(why.contains("precisely enough"), "{why}");
    let told = ProcedureConfig {
        camera_gamma: base.reported_gamma(),
        ..ProcedureConfig::default()
    };
    let (r, t) = calibrate(&base, seed, told).expect("calibrates told its gamma");
    let e =
        ((r.tool.x - t[0]).powi(2) + (r.tool.y - t[1]).powi(2) + (r.tool.z - t[2]).powi(2)).sqrt();
    assert!(e <= 0.05, "TCP error {e:.4} mm");
    assert!(
        e <= r.bound95_mm,
        "TCP error {e:.4} mm beyond its bound {}",
        r.bound95_mm
    );
}
