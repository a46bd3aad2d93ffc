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
