//! Issue 14: flat rod ends on the twin. The TCP of a flat end is the centre of its end face
//! (`sim::tool`); seen at a slant the face is a half ellipse ahead of that centre, and the
//! detector must find the centre, with a sigma that covers its error. A short, wide view of
//! the rod (its corner as far from the border contact as its end's middle) must never give
//! the corner with a confidence the procedure accepts.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::Vector3;
use tcpcal_procedure::config::DEFAULT_MAX_TIP_RADIUS95_PX;
use tcpcal_sim::{Cell, CellConfig, CellDesc};
use tcpcal_vision::{TIP_95_FACTOR, detect};

fn flat_cell() -> CellConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../cells/flat_3mm_1920x1200.json");
    let desc = CellDesc::from_json(&std::fs::read_to_string(path).unwrap()).unwrap();
    desc.to_config().unwrap()
}

/// Detection error against the projected TCP, px, and the detection's 95 % radius.
fn seen(cfg: CellConfig) -> Result<(f64, f64), String> {
    let mut cell = Cell::new(cfg).map_err(|e| e.to_string())?;
    let truth = cell.camera().project(&cell.true_tcp_base_mm()).unwrap();
    let img = cell.grab(None);
    let d = detect(&img).map_err(|e| e.to_string())?;
    let e = ((d.u - truth.0).powi(2) + (d.v - truth.1).powi(2)).sqrt();
    Ok((e, TIP_95_FACTOR * d.sigma_px))
}

#[test]
fn a_flat_end_at_a_slant_gives_its_face_centre() {
    // Tilts towards and away from the camera (base X: the camera looks along +Y), in the
    // image plane (base Y), and both, as the second stage's rotations about the TCP do.
    let views = [
        (Vector3::x(), 22.5),
        (Vector3::x(), -22.5),
        (Vector3::x(), 10.0),
        (Vector3::y(), 20.0),
        (Vector3::new(1.0, 1.0, 0.0), 22.5),
        (Vector3::new(1.0, -1.0, 0.0), -15.0),
    ];
    for (seed, (axis, deg)) in views.into_iter().enumerate() {
        let mut cfg = flat_cell().with_start_offset(Vector3::zeros(), axis, deg);
        cfg.seed = 40 + seed as u64;
        let (e, r95) = seen(cfg).unwrap();
        println!("tilt {deg} deg about {axis:?}: error {e:.3} px, 95 % radius {r95:.3} px");
        assert!(e <= 1.0, "{deg} deg about {axis:?}: {e} px off");
        assert!(
            r95 <= DEFAULT_MAX_TIP_RADIUS95_PX,
            "{deg} deg: accepted by the procedure"
        );
        assert!(
            e <= r95,
            "{deg} deg: error {e} px beyond the 95 % radius {r95} px"
        );
    }
}

#[test]
fn a_short_wide_view_of_a_flat_end_is_right_or_refused() {
    // The tool moved up until only 100-200 px of the 300 px wide rod are in view (seed 703
    // of the accuracy study took the rod's corner as a cone apex, 147 px off, sigma 0.035).
    let mut refused = 0;
    for (k, up_mm) in [4.2, 4.5, 4.8, 4.9, 5.1].into_iter().enumerate() {
        let mut cfg =
            flat_cell().with_start_offset(Vector3::new(0.0, 0.0, up_mm), Vector3::x(), 0.0);
        cfg.seed = 70 + k as u64;
        match seen(cfg) {
            Ok((e, r95)) if r95 <= DEFAULT_MAX_TIP_RADIUS95_PX => {
                println!("up {up_mm} mm: error {e:.3} px, 95 % radius {r95:.3} px");
                assert!(e <= 1.0, "up {up_mm} mm: silent wrong tip, {e} px off");
            }
            other => {
                println!("up {up_mm} mm: refused ({other:?})");
                refused += 1;
            }
        }
    }
    assert!(refused < 5, "every short view refused");
}

fn cell_of(name: &str) -> CellConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../cells")
        .join(name);
    let desc = CellDesc::from_json(&std::fs::read_to_string(path).unwrap()).unwrap();
    desc.to_config().unwrap()
}

/// Ball and rounded ends: the silhouette's front is the pole only when the axis lies in the
/// image plane, so the detector reports the sphere's centre (one point of the tool in every
/// view) with its radius; the procedure calibrates the centre and adds the radius along the
/// axis. Tilted towards and away from the camera, the centre stays within 0.2 px of the
/// projected true centre and inside its 95 % radius, and the radius within 0.5 %.
#[test]
fn a_ball_end_gives_its_sphere_centre_in_turned_views() {
    for (name, radius_mm) in [
        ("ball_4mm_on_2mm_stem.json", 2.0),
        ("rounded_coarse_0.05.json", 6.0),
    ] {
        for (k, (axis, deg)) in [
            (Vector3::x(), 22.5),
            (Vector3::x(), -22.5),
            (Vector3::y(), 15.0),
            (Vector3::new(1.0, 1.0, 0.0), -20.0),
        ]
        .into_iter()
        .enumerate()
        {
            let mut cfg = cell_of(name).with_start_offset(Vector3::zeros(), axis, deg);
            cfg.seed = 90 + k as u64;
            let mut cell = Cell::new(cfg).unwrap();
            let axis_base = cell.true_flange().to_isometry().rotation * cell.true_tool_axis();
            let centre = cell.true_tcp_base_mm() - axis_base * radius_mm;
            let truth = cell.camera().project(&centre).unwrap();
            let pole = cell.camera().project(&cell.true_tcp_base_mm()).unwrap();
            let back = cell.camera().project(&(centre - axis_base)).unwrap();
            let img = cell.grab(None);
            let d = detect(&img).unwrap();
            let b = d.ball.expect("a ball end is reported as one");
            let e = ((b.u - truth.0).powi(2) + (b.v - truth.1).powi(2)).sqrt();
            let r95 = TIP_95_FACTOR * b.sigma_px;
            // The outline's radius in px: the sphere's radius over the distance, times the
            // scale the axis shows between the centre and a point 1 mm behind it.
            let px_per_mm = ((truth.0 - back.0).powi(2) + (truth.1 - back.1).powi(2)).sqrt()
                / libm::sin(libm::acos(
                    (centre - cell.camera().centre_base())
                        .normalize()
                        .dot(&axis_base)
                        .abs(),
                ));
            let r_err = (b.radius_px / px_per_mm - radius_mm).abs() / radius_mm;
            let front = ((d.u - pole.0).powi(2) + (d.v - pole.1).powi(2)).sqrt();
            println!(
                "{name} {deg} deg about {axis:?}: centre error {e:.3} px (95 % radius {r95:.3}), \
                 radius error {:.2} %, front {front:.2} px from the pole",
                100.0 * r_err
            );
            assert!(e <= 0.2, "{name} {deg} deg: centre {e} px off");
            assert!(
                e <= r95,
                "{name} {deg} deg: centre error beyond its 95 % radius"
            );
            assert!(r95 <= DEFAULT_MAX_TIP_RADIUS95_PX, "{name}: not accepted");
            assert!(
                r_err <= 0.005,
                "{name} {deg} deg: radius {} % off",
                100.0 * r_err
            );
        }
    }
}

/// A 6 mm ball on a 3 mm stem at 0.01 mm/px (a 289 px radius) seen by a camera looking 26 deg
/// down, as a cell built outside this repository has it (issue 14).
const PITCHED_BALL_CELL: &str = r#"{
  "description": "6 mm ball on 3 mm stem, 2048x1536 at 0.01, camera pitched 26 deg down",
  "seed": 3500,
  "camera": {
    "width_px": 2048, "height_px": 1536, "focal_px": 20000.0,
    "aim": { "target_mm": [650, 0, 450], "direction": [0, 0.9, -0.44], "distance_mm": 200 }
  },
  "tool": { "family": "ball", "tcp_mm": [0, 0, 170], "rod_diameter_mm": 3, "ball_diameter_mm": 6 },
  "start": { "tcp": { "x": 650, "y": 0, "z": 450, "a": 0, "b": 180, "c": 0 } }
}"#;

/// The ball's tool direction in the 1024 x 1024 region of interest the procedure grabs once
/// it has found the tip: the stem shows only some 180 px behind the ball there,
/// and the direction must come from it, not from the coarse midline (+-0.1 deg, which put
/// the calibrated tool axis 0.2-0.54 deg off). Every view within 0.01 deg of the projected
/// true axis.
#[test]
fn a_large_ball_seen_by_a_pitched_camera_gives_its_axis_in_a_cropped_view() {
    let desc = CellDesc::from_json(PITCHED_BALL_CELL).unwrap();
    let (img_w, img_h) = (2048, 1536);
    let views = [
        (Vector3::x(), 12.0),
        (Vector3::y(), 15.0),
        (Vector3::y(), -8.0),
        (Vector3::y(), 4.0),
        (Vector3::new(1.0, 1.0, 0.0), -15.0),
        (Vector3::new(1.0, -1.0, 0.0), 10.0),
    ];
    for (k, (axis, deg)) in views.into_iter().enumerate() {
        let mut cfg = desc
            .to_config()
            .unwrap()
            .with_start_offset(Vector3::zeros(), axis, deg);
        cfg.seed = 140 + k as u64;
        let mut cell = Cell::new(cfg).unwrap();
        let axis_base = cell.true_flange().to_isometry().rotation * cell.true_tool_axis();
        let tcp = cell.true_tcp_base_mm();
        let t = cell.camera().project(&tcp).unwrap();
        let back = cell.camera().project(&(tcp - axis_base * 5.0)).unwrap();
        let true_deg = libm::atan2(t.1 - back.1, t.0 - back.0).to_degrees();
        // As the procedure grabs it: 1024 px square, the tip 512 px from its left and 785 px
        // from its top (the ball's centre some 480 px from the top, the stem 180 px above it).
        let at = |c: f64, from: f64, size: usize| (c - from).clamp(0.0, size as f64 - 1024.0);
        let roi = tcpcal_procedure::Roi {
            x: at(t.0, 512.0, img_w) as usize,
            y: at(t.1, 785.0, img_h) as usize,
            width: 1024,
            height: 1024,
        };
        let img = cell.grab(Some(&roi));
        let d = detect(&img).unwrap();
        assert!(
            d.ball.is_some(),
            "{deg} deg about {axis:?}: no ball reported"
        );
        let err = (d.direction_deg - true_deg + 540.0).rem_euclid(360.0) - 180.0;
        println!("pitched ball {deg} deg about {axis:?}: direction error {err:+.4} deg");
        assert!(
            err.abs() <= 0.01,
            "{deg} deg about {axis:?}: direction {err} deg off the tool axis"
        );
    }
}

/// A chisel's end face at a slant: a shallow half ellipse between converging flanks, whose
/// centre (the TCP) lies behind its front. Accepted detections are within 0.5 px of it, and
/// most views are accepted.
#[test]
fn a_chisel_face_at_a_slant_gives_its_centre() {
    let mut accepted = 0;
    let views = [
        (Vector3::x(), 5.0),
        (Vector3::x(), -10.0),
        (Vector3::x(), 22.5),
        (Vector3::y(), 15.0),
        (Vector3::new(1.0, 1.0, 0.0), -20.0),
    ];
    for (k, (axis, deg)) in views.into_iter().enumerate() {
        let mut cfg =
            cell_of("chisel_1280x1024.json").with_start_offset(Vector3::zeros(), axis, deg);
        cfg.seed = 60 + k as u64;
        match seen(cfg) {
            Ok((e, r95)) if r95 <= DEFAULT_MAX_TIP_RADIUS95_PX => {
                println!("chisel {deg} deg about {axis:?}: error {e:.3} px, 95 % radius {r95:.3}");
                assert!(e <= 0.5, "chisel {deg} deg: {e} px off");
                accepted += 1;
            }
            other => println!("chisel {deg} deg about {axis:?}: refused ({other:?})"),
        }
    }
    assert!(accepted >= 4, "only {accepted} of 5 chisel views accepted");
}

/// A 1.2 mm needle at 0.05 mm/px (24 px across, the coarsest scale of issue 14): too few
/// front points between the blurred corners to see its face's ellipse, unless the whole arc
/// is used.
fn thin_needle_cell() -> CellConfig {
    let desc = CellDesc::from_json(
        r#"{"description": "needle 1.2 x 20 mm from an 8 mm body, 640 x 480 at 0.05 mm/px, rolled 90 deg",
            "seed": 3300,
            "camera": {"width_px": 640, "height_px": 480, "focal_px": 4800,
                       "aim": {"target_mm": [650, 0, 450], "direction": [0, 1, 0], "distance_mm": 240, "roll_deg": 90}},
            "tool": {"family": "needle", "tcp_mm": [0, 0, 150], "rod_diameter_mm": 8,
                     "needle_diameter_mm": 1.2, "needle_length_mm": 20},
            "start": {"tcp": {"x": 650, "y": 0, "z": 450, "a": 0, "b": 180, "c": 0}}}"#,
    )
    .unwrap();
    desc.to_config().unwrap()
}

#[test]
fn a_thin_needle_at_a_coarse_scale_is_right_or_refused() {
    // Seed 3303 of this cell's study took a face tilted 23 deg for its front: 4.7 px off
    // with a sigma of 0.07 px. Every view is now right within its 95 % radius or refused;
    // the clearly slanted ones (10 deg and more) are measured.
    let views = [
        (Vector3::x(), 0.0),
        (Vector3::x(), 3.0),
        (Vector3::x(), -3.0),
        (Vector3::x(), 5.0),
        (Vector3::x(), -6.0),
        (Vector3::x(), 7.0),
        (Vector3::x(), -8.0),
        (Vector3::x(), 10.0),
        (Vector3::x(), -22.5),
        (Vector3::y(), 22.5),
        (Vector3::new(1.0, 1.0, 0.0), 22.5),
        (Vector3::new(1.0, -1.0, 0.0), -15.0),
    ];
    for (k, (axis, deg)) in views.into_iter().enumerate() {
        let mut cfg = thin_needle_cell().with_start_offset(Vector3::zeros(), axis, deg);
        cfg.seed = 90 + k as u64;
        let (e, r95) = seen(cfg).unwrap();
        let accepted = r95 <= DEFAULT_MAX_TIP_RADIUS95_PX;
        println!("tilt {deg} deg about {axis:?}: error {e:.3} px, 95 % radius {r95:.3} px");
        if accepted {
            assert!(
                e <= 1.0,
                "{deg} deg about {axis:?}: silent wrong tip, {e} px off"
            );
        }
        let slanted = deg.abs() >= 10.0 && axis.x != 0.0;
        if slanted {
            assert!(accepted, "{deg} deg about {axis:?}: refused ({r95} px)");
            assert!(e <= 0.3, "{deg} deg about {axis:?}: {e} px off");
        }
    }
}
