//! The shipped twin cells (`cells/*.json` at the repository root), embedded at compile
//! time so that demo mode can run any of them in the page: the list, the parsing into a
//! [`CellConfig`], and the 3D preview's view of a cell. Pure (no DOM), tested natively.

use tcpcal_sim::{CellConfig, CellDesc};

use crate::scene::SceneConfig;

/// One embedded cell description.
#[derive(Debug, Clone, Copy)]
pub struct ShippedCell {
    /// Path below `cells/`, e.g. `torch_bent45.json` or `impossible/two_tools.json`.
    pub file: &'static str,
    /// The JSON text of the file.
    pub json: &'static str,
}

macro_rules! shipped {
    ($($file:literal),* $(,)?) => {
        &[$(ShippedCell {
            file: $file,
            json: include_str!(concat!("../../../cells/", $file)),
        }),*]
    };
}

/// Every cell of `cells/`, the default (reference) first; a test checks that this list
/// holds exactly the files of the folder.
pub const SHIPPED: &[ShippedCell] = shipped![
    "reference.json",
    "arm_kr16_2.json",
    "arm_kr6_r900_sixx.json",
    "ball_4mm_on_2mm_stem.json",
    "chisel_1280x1024.json",
    "cone12_2448x2048_offcentre.json",
    "cone22_1600_rolled18_yaw28.json",
    "cone22_clutter_vignetting.json",
    "cone30_blur_noise.json",
    "cone30_distorted.json",
    "cone30_pitched_rolled.json",
    "cone30_robot_errors.json",
    "cone30_robot_errors_large.json",
    "cone45_vga.json",
    "cone_bent30_tcp110.json",
    "flat_3mm_1920x1200.json",
    "needle_0.4mm_fine.json",
    "needle_0.6mm_2448.json",
    "rounded_coarse_0.05.json",
    "torch_bent45.json",
    "torch_straight_wire1.json",
    "response/ball_4mm_gamma_0.45.json",
    "response/ball_4mm_overexposed_3x.json",
    "response/chisel_gamma_0.45_overexposed_1.3x.json",
    "response/chisel_glare_lut_knee.json",
    "response/cone30_gamma_0.45.json",
    "response/cone30_glare_12pc.json",
    "response/cone30_overexposed_1.5x.json",
    "response/cone30_overexposed_3x.json",
    "response/cone30_underexposed_22pc.json",
    "response/flat_3mm_gamma_0.6.json",
    "response/flat_3mm_overexposed_2x.json",
    "response/needle_0.4mm_gamma_0.6.json",
    "response/needle_0.4mm_overexposed_1.5x.json",
    "response/torch_gamma_0.45_overexposed_2x.json",
    "impossible/tool_never_in_view.json",
    "impossible/two_tools.json",
];

/// The cell demo mode starts on.
pub const DEFAULT_CELL: &str = "reference.json";

/// A shipped cell, parsed and converted.
#[derive(Debug, Clone)]
pub struct LoadedCell {
    /// Path below `cells/`.
    pub file: &'static str,
    /// The description as written.
    pub desc: CellDesc,
    /// The twin cell it describes.
    pub config: CellConfig,
}

/// The shipped cell `file`, or `None` when no cell of that name is embedded.
pub fn find(file: &str) -> Option<&'static ShippedCell> {
    SHIPPED.iter().find(|c| c.file == file)
}

/// Parses and range-checks the shipped cell `file`; the error names the file and the field.
pub fn load(file: &str) -> Result<LoadedCell, String> {
    let shipped = find(file).ok_or_else(|| format!("no shipped cell named {file}"))?;
    let desc = CellDesc::from_json(shipped.json).map_err(|e| format!("cells/{file}: {e}"))?;
    let config = desc.to_config().map_err(|e| format!("cells/{file}: {e}"))?;
    Ok(LoadedCell {
        file: shipped.file,
        desc,
        config,
    })
}

/// The picker's label of a cell: its file name without `.json`, then its description.
pub fn label(file: &str, desc: &CellDesc) -> String {
    let name = file.strip_suffix(".json").unwrap_or(file);
    format!("{name}: {}", desc.description)
}

/// What the page says about the chosen cell under the picker: camera, tool, and for a
/// cell that cannot be calibrated by design, why (what the operator would have to change).
pub fn summary(cell: &LoadedCell) -> String {
    let cam = &cell.config.camera;
    let t = &cell.desc.tool;
    let mut s = format!(
        "{} x {} px camera, {} tool, TCP [{:.1}, {:.1}, {:.1}] mm",
        cam.width_px,
        cam.height_px,
        format!("{:?}", t.family).to_lowercase(),
        t.tcp_mm[0],
        t.tcp_mm[1],
        t.tcp_mm[2]
    );
    if let Some(why) = &cell.desc.impossible_by_design {
        s.push_str(&format!(
            ". Impossible by design: {why}. The calibration must fail with a reason."
        ));
    }
    s
}

/// The 3D preview of a cell: its camera (pose, field at the depth of the true tip at the
/// start) and its tool (the true TCP, drawn as a straight rod of the end section's diameter).
pub fn scene_config(config: &CellConfig, true_tcp_base_mm: &nalgebra::Vector3<f64>) -> SceneConfig {
    let cam = &config.camera;
    let depth = cam.to_camera(true_tcp_base_mm).z;
    let range = if depth.is_finite() && depth > 1.0 {
        depth
    } else {
        tcpcal_sim::camera::reference_working_distance_mm()
    };
    SceneConfig {
        tool_tip_mm: config.tool.tcp_mm,
        tool_diameter_mm: config.tool.rod_diameter_mm,
        camera: cam.pose.to_isometry(),
        camera_half_field_mm: cam.mm_per_px_at(range) * cam.width_px as f64 / 2.0,
        camera_range_mm: range,
        kinematics: config.robot.kinematics,
    }
}

/// The demo's comparison of a result with the twin's ground truth (flange frame): the TCP
/// error and the tool axis' angle from the true end axis.
pub fn truth_text(
    found_tcp_mm: &nalgebra::Vector3<f64>,
    found_axis: &nalgebra::Vector3<f64>,
    true_tcp_mm: &nalgebra::Vector3<f64>,
    true_axis: &nalgebra::Vector3<f64>,
) -> String {
    let err = (found_tcp_mm - true_tcp_mm).norm();
    let a = found_axis;
    let cos = a.dot(true_axis) / (a.norm() * true_axis.norm()).max(1e-12);
    let axis_deg = libm::acos(cos.clamp(-1.0, 1.0)).to_degrees();
    format!(
        "twin ground truth: TCP [{:.3}, {:.3}, {:.3}] mm; error {err:.4} mm; tool axis {axis_deg:.3} deg off",
        true_tcp_mm.x, true_tcp_mm.y, true_tcp_mm.z
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    fn json_files(dir: &Path, below: &str, out: &mut Vec<String>) {
        let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        for entry in entries.flatten() {
            let path = entry.path();
            let name = entry.file_name().to_string_lossy().into_owned();
            if path.is_dir() {
                json_files(&path, &format!("{below}{name}/"), out);
            } else if name.ends_with(".json") {
                out.push(format!("{below}{name}"));
            }
        }
    }

    #[test]
    fn the_list_holds_exactly_the_files_of_cells() {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../cells");
        let mut on_disk = Vec::new();
        json_files(&dir, "", &mut on_disk);
        on_disk.sort();
        let mut listed: Vec<String> = SHIPPED.iter().map(|c| c.file.to_string()).collect();
        listed.sort();
        assert_eq!(
            listed, on_disk,
            "crates/web/src/cells.rs SHIPPED must list every cells/**/*.json"
        );
        assert!(on_disk.len() >= 15, "{on_disk:?}");
    }

    #[test]
    fn the_default_is_the_reference_cell_and_comes_first() {
        assert_eq!(SHIPPED[0].file, DEFAULT_CELL);
        let cell = load(DEFAULT_CELL).expect("the reference cell loads");
        assert_eq!(cell.desc.impossible_by_design, None);
    }

    #[test]
    fn every_shipped_cell_parses_converts_and_has_a_label() {
        for c in SHIPPED {
            let cell = load(c.file).unwrap_or_else(|e| panic!("{e}"));
            assert!(!cell.desc.description.trim().is_empty(), "{}", c.file);
            let l = label(c.file, &cell.desc);
            assert!(!l.contains(".json") && l.contains(&cell.desc.description));
            // The picker's cell must be one the twin can start on.
            assert!(cell.config.start_axes().is_ok(), "{}", c.file);
        }
    }

    #[test]
    fn impossible_cells_say_why_and_possible_ones_do_not() {
        for c in SHIPPED {
            let cell = load(c.file).unwrap_or_else(|e| panic!("{e}"));
            let impossible = c.file.starts_with("impossible/");
            assert_eq!(
                cell.desc.impossible_by_design.is_some(),
                impossible,
                "{}",
                c.file
            );
            assert_eq!(
                summary(&cell).contains("Impossible by design"),
                impossible,
                "{}",
                c.file
            );
        }
    }

    #[test]
    fn unknown_names_are_refused_not_panicked_on() {
        assert!(find("nope.json").is_none());
        let e = load("../Cargo.toml").expect_err("not a shipped cell");
        assert!(e.contains("no shipped cell"), "{e}");
    }

    #[test]
    fn the_preview_shows_the_cells_camera_and_tool() {
        let torch = load("torch_bent45.json").expect("loads");
        let reference = load(DEFAULT_CELL).expect("loads");
        let tip = |c: &LoadedCell| {
            tcpcal_sim::Cell::new(c.config.clone())
                .expect("starts")
                .true_tcp_base_mm()
        };
        let s = scene_config(&torch.config, &tip(&torch));
        let r = scene_config(&reference.config, &tip(&reference));
        assert_eq!(s.tool_tip_mm, torch.config.tool.tcp_mm);
        assert_ne!(s.tool_tip_mm, r.tool_tip_mm);
        assert!(s.camera_range_mm > 1.0 && s.camera_half_field_mm > 0.0);
        // The reference cell: the default scene's camera at the working distance.
        let d = crate::app::default_scene_config();
        assert!(
            (r.camera_range_mm - d.camera_range_mm).abs() < 1.0,
            "{}",
            r.camera_range_mm
        );
        assert!((r.camera_half_field_mm - d.camera_half_field_mm).abs() < 0.2);
    }

    #[test]
    fn the_truth_line_gives_the_tcp_error_and_the_axis_angle() {
        let a = 0.1f64.to_radians();
        let t = truth_text(
            &nalgebra::Vector3::new(1.0, 2.0, 100.03),
            &nalgebra::Vector3::new(0.0, libm::sin(a), libm::cos(a)),
            &nalgebra::Vector3::new(1.0, 2.0, 100.0),
            &nalgebra::Vector3::z(),
        );
        assert!(t.contains("error 0.0300 mm"), "{t}");
        assert!(t.contains("tool axis 0.100 deg off"), "{t}");
    }
}
