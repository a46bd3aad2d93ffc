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
    let ball_radius = match cfg.tool.tip {
        TipGeometry::Ball { diameter_mm } => Some(diameter_mm / 2.0),
        _ => None,
    };
    let mut cell = Cell::new(cfg).unwrap();
    let axis = cell.true_flange().to_isometry().rotation * cell.true_tool_axis();
    let truth_base = cell.true_tcp_base_mm() - axis * ball_radius.unwrap_or(0.0);
    let truth = cell.camera().project(&truth_base).unwrap();
    let d = detect(&cell.grab(None)).ok()?;
    let (u, v, sigma) = match (&d.ball, ball_radius) {
        (Some(b), Some(_)) => (b.u, b.v, b.sigma_px),
        _ => (d.u, d.v, d.sigma_px),
    };
    let r95 = TIP_95_FACTOR * sigma;
    (r95 <= DEFAULT_MAX_TIP_RADIUS95_PX)
        .then(|| (((u - truth.0).powi(2) + (v - truth.1).powi(2)).sqrt(), r95))
}

#[test]
#[ignore = "needs the v1 detector"]
fn every_view_through_a_response_cell_is_refused_or_within_its_95_radius() {
    let turns = [
        (Vector3::x(), 0.0),
        (Vector3::x(), 22.5),
        (Vector3::x(), -22.5),
        (Vector3::y(), 15.0),
        (Vector3::new(1.0, 1.0, 0.0), -20.0),
    ];
    let mut wrong = Vec::new();
    let mut accepted = 0;
    let mut views = 0;
    for (name, base) in response_cells() {
        for (k, (axis, deg)) in turns.iter().enumerate() {
            let mut cfg = base
                .clone()
                .with_start_offset(Vector3::zeros(), *axis, *deg);
            cfg.seed = base.seed + 50 + k as u64;
            views += 1;
            match seen(cfg) {
                None => println!("{name} turned {deg} deg: refused"),
                Some((e, r95)) => {
                    accepted += 1;
                    println!("{name} turned {deg} deg: {e:.3} px off, 95 % radius {r95:.3} px");
                    if e > r95.max(TOLERATED_PX) {
                        wrong.push(format!(
                            "{name} turned {deg} deg: {e:.3} px off, r95 {r95:.3}"
                        ));
                    }
                }
            }
        }
    }
    println!("{accepted} of {views} views accepted");
    assert!(wrong.is_empty(), "silently wrong: {wrong:#?}");
}
