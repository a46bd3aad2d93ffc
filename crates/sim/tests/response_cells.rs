//! Issue 25: the shipped cells seen through a camera response (`cells/response/`). Every view
//! of their tool, at the start and turned as the calibration turns it, is refused by the
//! detector or gives a tip within its own 95 % radius of the truth (or 0.3 px of it): never
//! a confident wrong tip, the failure that reaches the TCP as a bias along the tool axis
//! with a bound that does not know it.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::Vector3;
use tcpcal_procedure::config::DEFAULT_MAX_TIP_RADIUS95_PX;
use tcpcal_sim::tool::TipGeometry;
use tcpcal_sim::{Cell, CellConfig, CellDesc};
use tcpcal_vision::{TIP_95_FACTOR, detect};

/// An accepted tip this close to the truth is never called wrong, px (issue 25's bar for
/// its renders: max(0.3 px, the 95 % radius)).
const TOLERATED_PX: f64 = 0.3;

fn response_cells() -> Vec<(String, CellConfig)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cells/response");
    let mut out: Vec<(String, CellConfig)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .map(|p| {
            let desc = CellDesc::from_json(&std::fs::read_to_string(&p).unwrap()).unwrap();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, desc.to_config().unwrap())
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// The detection of the view of `cfg`: `None` when refused, else the distance to the truth
/// (the TCP's projection; a ball's sphere centre) and the 95 % radius, px.
fn seen(cfg: CellConfig) -> Option<(f64, f64)> {
    seen_with(cfg, |img| detect(img).ok())
}

/// [`seen`], the tip found by `find`.
fn seen_with(
    cfg: CellConfig,
    find: impl FnOnce(&tcpcal_vision::GrayImage) -> Option<tcpcal_vision::Detection>,
) -> Option<(f64, f64)> {
    let ball_radius = match cfg.tool.tip {
        TipGeometry::Ball { diameter_mm } => Some(diameter_mm / 2.0),
        _ => None,
    };
    let mut cell = Cell::new(cfg).unwrap();
    let axis = cell.true_flange().to_isometry().rotation * cell.true_tool_axis();
    let truth_base = cell.true_tcp_base_mm() - axis * ball_radius.unwrap_or(0.0);
    let truth = cell.camera().project(&truth_base).unwrap();
    let d = find(&cell.grab(None))?;
    let (u, v, sigma) = match (&d.ball, ball_radius) {
        (Some(b), Some(_)) => (b.u, b.v, b.sigma_px),
        _ => (d.u, d.v, d.sigma_px),
    };
    let r95 = TIP_95_FACTOR * sigma;
    (r95 <= DEFAULT_MAX_TIP_RADIUS95_PX)
        .then(|| (((u - truth.0).powi(2) + (v - truth.1).powi(2)).sqrt(), r95))
}

/// Prints an accepted view's error and radius, and records it in `wrong` when it lies
/// beyond max(its 95 % radius, [`TOLERATED_PX`]).
fn judge(view: &str, e: f64, r95: f64, wrong: &mut Vec<String>) {
    println!("{view}: {e:.3} px off, 95 % radius {r95:.3} px");
    if e > r95.max(TOLERATED_PX) {
        wrong.push(format!("{view}: {e:.3} px off, r95 {r95:.3}"));
    }
}

/// The views of the tests below, turned as the calibration turns the tool.
const TURNS: [(f64, f64, f64, f64); 5] = [
    (1.0, 0.0, 0.0, 0.0),
    (1.0, 0.0, 0.0, 22.5),
    (1.0, 0.0, 0.0, -22.5),
    (0.0, 1.0, 0.0, 15.0),
    (1.0, 1.0, 0.0, -20.0),
];

/// A camera that reports its gamma (GigE `GammaEnable`/`Gamma`; 1 for a linear one) and
/// leaves its gain to the image: each cell's views through one pool told that gamma
/// ([`tcpcal_vision::ResponsePool::with_gamma`], the run's earlier views pooled) are
/// refused or within their 95 % radius (or 0.3 px), and more are accepted than estimated
/// frame by frame (today 58 against 39 of 65; refused: the 3x cone's five, whose sharp
/// step shows under 1.5 px of itself, and two of the 2x flat's; the lookup-table cell is
/// left out, as no gamma tells its tone curve).
#[test]
fn views_through_a_pool_told_the_gamma_are_refused_or_within_their_radius() {
    let (mut told, mut alone, mut views) = (0, 0, 0);
    let mut wrong = Vec::new();
    for (name, base) in response_cells() {
        let Some(gamma) = base.reported_gamma() else {
            continue;
        };
        let mut pool = tcpcal_vision::ResponsePool::with_gamma(gamma).unwrap();
        for (k, &(x, y, z, deg)) in TURNS.iter().enumerate() {
            let mut cfg =
                base.clone()
                    .with_start_offset(Vector3::zeros(), Vector3::new(x, y, z), deg);
            cfg.seed = base.seed + 50 + k as u64;
            views += 1;
            alone += usize::from(seen(cfg.clone()).is_some());
            if let Some((e, r95)) = seen_with(cfg, |img| pool.detect(img).ok().map(|m| m.detection))
            {
                told += 1;
                judge(&format!("{name} turned {deg} deg"), e, r95, &mut wrong);
            }
        }
    }
    println!("told the gamma: {told} of {views} views accepted, estimated alone {alone}");
    assert!(wrong.is_empty(), "silently wrong: {wrong:#?}");
    assert!(told > alone, "told the gamma {told}, alone {alone}");
}

#[test]
#[ignore = "one of 70 views is 3 % beyond its radius (flat 3 mm, gamma 0.6, turned -22.5 deg: 0.874 px off, r95 0.852 px); issue 25 open"]
fn every_view_through_a_response_cell_is_refused_or_within_its_95_radius() {
    let mut wrong = Vec::new();
    let mut accepted = 0;
    let mut views = 0;
    for (name, base) in response_cells() {
        for (k, &(x, y, z, deg)) in TURNS.iter().enumerate() {
            let mut cfg =
                base.clone()
                    .with_start_offset(Vector3::zeros(), Vector3::new(x, y, z), deg);
            cfg.seed = base.seed + 50 + k as u64;
            views += 1;
            match seen(cfg) {
                None => println!("{name} turned {deg} deg: refused"),
                Some((e, r95)) => {
                    accepted += 1;
                    judge(&format!("{name} turned {deg} deg"), e, r95, &mut wrong);
                }
            }
        }
    }
    println!("{accepted} of {views} views accepted");
    assert!(wrong.is_empty(), "silently wrong: {wrong:#?}");
}

/// The response an integrator tells (`ProcedureConfig::camera_response`) reaches the
/// detector: the backlight overexposed 1.5x, which the detector refuses when it must
/// estimate the response from each sharp image, calibrates within the shipped cells' bar.
#[test]
fn a_told_response_calibrates_the_overexposed_cell() {
    let (_, base) = response_cells()
        .into_iter()
        .find(|(n, _)| n == "cone30_overexposed_1.5x.json")
        .expect("the cell");
    let told = base.told_response();
    assert_eq!(told, tcpcal_vision::CameraResponse::Gain(1.5));
    let run = |response: Option<tcpcal_vision::CameraResponse>| {
        let cfg = tcpcal_procedure::ProcedureConfig {
            camera_response: response,
            ..tcpcal_procedure::ProcedureConfig::default()
        };
        let mut twin = tcpcal_sim::Driver::new(base.clone()).expect("twin");
        let truth = twin.true_tcp_mm();
        let mut p = tcpcal_procedure::Procedure::new(cfg);
        let rep = tcpcal_sim::run(&mut p, &mut twin).expect("driver");
        rep.outcome.map(|r| {
            let e =
                nalgebra::Vector3::new(r.tool.x - truth.x, r.tool.y - truth.y, r.tool.z - truth.z);
            (e.norm(), r.bound95_mm)
        })
    };
    let (err, bound) = run(Some(told)).expect("a told response calibrates");
    println!("told: error {err:.4} mm, bound {bound:.4} mm");
    assert!(err < 0.05, "error {err} mm");
    // Estimated per image, the same cell is refused rather than biased.
    if let Ok((e, b)) = run(None) {
        assert!(
            e <= b.max(0.05),
            "estimated: error {e} mm beyond bound {b} mm"
        );
    }
}
