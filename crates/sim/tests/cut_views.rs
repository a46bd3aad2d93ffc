//! Issue 25: a silhouette cut by the border of the procedure's crop is never taken for an
//! apex with a small sigma. Issue 14's cell f7 (a flat 2 mm rod, 2448 x 2048 at 0.006 mm/px,
//! blurred) gave, at seed 3706, a tip 164 px off with sigma 0.022 px: before the camera base
//! is fitted, the procedure centres its 1024 px crop on the last sample, and after a 5 mm
//! planar move (830 px at that scale) the crop cut the 333 px rod at its side. What was
//! left, a rod entering from the top with one corner in view, looks like a 45 deg cone.
//!
//! The f7 file was never shipped; [`F7`] rebuilds it from its description in issue 14, and the
//! views are its accuracy-study start of seed 3706 seen through 1024 px crops whose side
//! border cuts the rod. Every view must be refused (an error, or a 95 % radius the procedure
//! refuses) or give a tip within its own 95 % radius of the truth.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::Vector3;
use tcpcal_procedure::Roi;
use tcpcal_procedure::config::DEFAULT_MAX_TIP_RADIUS95_PX;
use tcpcal_sim::study::{StudyKind, cell_config_on};
use tcpcal_sim::{Cell, CellConfig, CellDesc};
use tcpcal_vision::{TIP_95_FACTOR, detect};

/// The procedure's crop side, px (`ProcedureConfig::roi_px`).
const CROP_PX: usize = 1024;
/// An accepted tip this close to the truth is never called wrong, px: a 95 % radius is
/// exceeded by one view in twenty by definition (issue 25 judges its renders by
/// max(0.3 px, the 95 % radius) too).
const TOLERATED_PX: f64 = 0.3;

/// Issue 14's f7: flat 2 mm rod, 2448 x 2048 at 0.006 mm/px (150 mm at 25 000 px), blur 2 px.
const F7: &str = include_str!("data/f7_flat_2mm.json");

fn cell_file(name: &str) -> CellConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../cells")
        .join(name);
    let desc = CellDesc::from_json(&std::fs::read_to_string(path).unwrap()).unwrap();
    desc.to_config().unwrap()
}

/// What the detector made of one cut view.
#[derive(Debug)]
enum Seen {
    /// Refused: an error, or a 95 % radius above the procedure's limit.
    Refused(String),
    /// Accepted: the distance to the truth and the 95 % radius, px.
    Accepted { error_px: f64, r95_px: f64 },
}

/// The view of `cfg` through a square crop (the procedure's 1024 px, at most half the
/// image) whose border crosses the rod's silhouette at `fraction` of its width, a rod's
/// length behind the tip: the left or right border for a rod seen upright, the top or
/// bottom one for a rod seen lying; `first` takes the left (top) border. The tip sits at
/// 60 % of the crop along the rod. `None` when that crop does not fit in the image.
fn cut_view(cfg: &CellConfig, fraction: f64, first: bool) -> Option<Seen> {
    let mut cell = Cell::new(cfg.clone()).unwrap();
    let cam = *cell.camera();
    let side_px = CROP_PX.min(cam.width_px / 2).min(cam.height_px / 2);
    let crop = side_px as f64;
    let flange = cell.true_flange().to_isometry();
    let axis = flange.rotation * cell.true_tool_axis();
    let tcp = cell.true_tcp_base_mm();
    let radius = cfg.tool.rod_diameter_mm / 2.0;
    // The ball's detection is its sphere's centre; every other end's is the TCP.
    let ball_radius = match cfg.tool.tip {
        tcpcal_sim::tool::TipGeometry::Ball { diameter_mm } => Some(diameter_mm / 2.0),
        _ => None,
    };
    let truth_base = tcp - axis * ball_radius.unwrap_or(0.0);
    let truth = cam.project(&truth_base)?;
    let truth = [truth.0, truth.1];
    // The rod's sides: the points a rod radius beside the axis, a rod diameter and the
    // end's length behind the tip.
    let back = tcp - axis * (2.0 * cfg.tool.rod_diameter_mm + 2.0 * ball_radius.unwrap_or(0.0));
    let beside = axis
        .cross(&(cam.centre_base() - back))
        .try_normalize(1e-9)?;
    let a = cam.project(&(back - beside * radius))?;
    let b = cam.project(&(back + beside * radius))?;
    let mid = [(a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0];
    let pointing = [truth[0] - mid[0], truth[1] - mid[1]];
    // Upright rod: the border is a column (index 0 cut, 1 along); lying: a row.
    let (cut_i, along_i) = if pointing[1].abs() >= pointing[0].abs() {
        (0, 1)
    } else {
        (1, 0)
    };
    let (lo, hi) = {
        let (p, q) = ([a.0, a.1][cut_i], [b.0, b.1][cut_i]);
        (p.min(q), p.max(q))
    };
    let cut = lo + fraction * (hi - lo);
    let mut origin = [0.0; 2];
    origin[cut_i] = if first { cut } else { cut - crop };
    origin[along_i] = if pointing[along_i] > 0.0 {
        truth[along_i] - 0.6 * crop
    } else {
        truth[along_i] - 0.4 * crop
    };
    let size = [cam.width_px as f64, cam.height_px as f64];
    if (0..2).any(|k| origin[k] < 0.0 || origin[k] + crop > size[k]) {
        return None;
    }
    let roi = Roi {
        x: origin[0].round() as usize,
        y: origin[1].round() as usize,
        width: side_px,
        height: side_px,
    };
    let img = cell.grab(Some(&roi));
    let (tu, tv) = (truth[0] - roi.x as f64, truth[1] - roi.y as f64);
    Some(match detect(&img) {
        Err(e) => Seen::Refused(e.to_string()),
        Ok(d) => {
            let (u, v, sigma) = match (&d.ball, ball_radius) {
                (Some(b), Some(_)) => (b.u, b.v, b.sigma_px),
                _ => (d.u, d.v, d.sigma_px),
            };
            let r95_px = TIP_95_FACTOR * sigma;
            if r95_px > DEFAULT_MAX_TIP_RADIUS95_PX {
                Seen::Refused(format!("95 % radius {r95_px:.2} px"))
            } else {
                Seen::Accepted {
                    error_px: ((u - tu).powi(2) + (v - tv).powi(2)).sqrt(),
                    r95_px,
                }
            }
        }
    })
}

/// The cut views of `cfg` (both borders, the cut across the rod), printed: how many fit, and
/// the ones accepted with the tip further from the truth than their 95 % radius.
fn silent_wrong_cut_views(name: &str, cfg: &CellConfig) -> (usize, Vec<String>) {
    let mut seen = 0;
    let mut wrong = Vec::new();
    for from_left in [false, true] {
        for fraction in [0.1, 0.25, 0.4, 0.5, 0.6, 0.75, 0.9] {
            let Some(s) = cut_view(cfg, fraction, from_left) else {
                continue;
            };
            seen += 1;
            let border = if from_left { "first" } else { "second" };
            let label = format!("{name}: {border} border at {fraction:.2} of the rod");
            match s {
                Seen::Refused(why) => println!("{label}: refused ({why})"),
                Seen::Accepted { error_px, r95_px } => {
                    println!("{label}: {error_px:.3} px off, 95 % radius {r95_px:.3} px");
                    if error_px > r95_px.max(TOLERATED_PX) {
                        wrong.push(format!("{label}: {error_px:.2} px off, r95 {r95_px:.3}"));
                    }
                }
            }
        }
    }
    (seen, wrong)
}

#[test]
fn f7_seed_3706_cut_by_the_crop_is_refused_or_within_its_95_radius() {
    let base = CellDesc::from_json(F7).unwrap().to_config().unwrap();
    let mut views = 0;
    let mut wrong = Vec::new();
    // The start of seed 3706, and that start moved 1.5 mm (250 px) across the view or up
    // and down, so that crops on both sides fit in the image.
    for (dx, dz) in [(0.0, 0.0), (-1.5, 0.0), (1.5, 0.0), (0.0, -1.5), (0.0, 1.5)] {
        let cfg = cell_config_on(&base, StudyKind::Accuracy, 3706).with_start_offset(
            Vector3::new(dx, 0.0, dz),
            Vector3::x(),
            0.0,
        );
        let name = format!("f7 seed 3706, x {dx:+} z {dz:+} mm");
        let (n, w) = silent_wrong_cut_views(&name, &cfg);
        views += n;
        wrong.extend(w);
    }
    assert!(views >= 40, "only {views} cut views fit in the image");
    assert!(wrong.is_empty(), "silently wrong: {wrong:#?}");
}

#[test]
fn cut_views_of_every_family_are_refused_or_within_their_95_radius() {
    let mut wrong = Vec::new();
    for name in [
        "reference.json",
        "chisel_1280x1024.json",
        "flat_3mm_1920x1200.json",
        "ball_4mm_on_2mm_stem.json",
        "torch_straight_wire1.json",
        "needle_0.6mm_2448.json",
    ] {
        let cfg = cell_file(name);
        let (n, w) = silent_wrong_cut_views(name, &cfg);
        assert!(n >= 4, "{name}: only {n} cut views fit in the image");
        wrong.extend(w);
    }
    assert!(wrong.is_empty(), "silently wrong: {wrong:#?}");
}
