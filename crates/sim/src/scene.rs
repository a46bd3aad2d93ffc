//! What the camera sees of the tool: the backlit silhouette rendered through a
//! [`CameraModel`] with its ground truth (tip pixel, 3D TCP), and the flange poses that put
//! the tip where the default cells want it. Apart from `camera` (the optics) and `tool` (the
//! tool's 3D silhouette) so that neither of those imports the other.

use nalgebra::{Vector2, Vector3};
use tcpcal_geometry::KukaFrame;
use tcpcal_vision::GrayImage;
use tcpcal_vision::synth::{RenderParams, render_polygons};

use crate::camera::{CameraError, CameraModel, DEFAULT_TIP_MM};
use crate::tool::{ToolModel, silhouette};

/// A rendered frame with its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// The camera image.
    pub image: GrayImage,
    /// Projection of the 3D TCP, pixels. For a cone this is the silhouette's tip; for a
    /// chisel or a ball seen at a tilt it is not on the outline (the end face shows as a thin
    /// ellipse, the ball's pole projects inside its outline): see `silhouette_tip_px`.
    pub tip_px: (f64, f64),
    /// The silhouette's extreme point along the projected tool axis, pixels
    /// (what a detector of the silhouette's tip measures; equals `tip_px` for a cone).
    pub silhouette_tip_px: (f64, f64),
    /// The TCP in the base frame, mm.
    pub tcp_base_mm: Vector3<f64>,
    /// True when the tip pixel is inside the image.
    pub tip_in_view: bool,
}

/// Where the projected tool axis (the line from `back_px` through `tip_px`) leaves the
/// silhouette: its farthest crossing with the outline. This is the tip as a silhouette
/// detector defines it (cone apex, middle of a chisel's end edge, ball's extreme point).
fn silhouette_tip(polygon: &[(f64, f64)], tip_px: (f64, f64), back_px: (f64, f64)) -> (f64, f64) {
    let o = Vector2::new(back_px.0, back_px.1);
    let d = Vector2::new(tip_px.0 - back_px.0, tip_px.1 - back_px.1);
    let n = polygon.len();
    let mut best: Option<f64> = None;
    for k in 0..n {
        let a = Vector2::new(polygon[k].0, polygon[k].1);
        let b = Vector2::new(polygon[(k + 1) % n].0, polygon[(k + 1) % n].1);
        let e = b - a;
        let denom = d.perp(&e);
        if denom.abs() < 1e-15 {
            continue;
        }
        // o + t d = a + s e
        let ao = a - o;
        let t = ao.perp(&e) / denom;
        let s = ao.perp(&d) / denom;
        if (0.0..=1.0).contains(&s) && best.is_none_or(|bt| t > bt) {
            best = Some(t);
        }
    }
    match best {
        Some(t) => (o.x + t * d.x, o.y + t * d.y),
        None => tip_px,
    }
}

/// Renders the backlit tool for a true flange pose (the twin's ground truth pose, e.g.
/// [`crate::controller::Controller::true_flange_pose`]).
pub fn render(
    camera: &CameraModel,
    tool: &ToolModel,
    flange: &KukaFrame,
    params: &RenderParams,
) -> Result<Rendered, CameraError> {
    let (polygons, tip_px) = silhouette(camera, tool, flange)?;
    let iso = flange.to_isometry();
    let axis = iso.rotation * tool.axis_mm();
    let tcp = tool.tcp_base(flange);
    let back_px = camera
        .project(&(tcp - axis * tool.rod_diameter_mm))
        .ok_or(CameraError::BehindCamera)?;
    let image = render_polygons(camera.width_px, camera.height_px, &polygons, params);
    let tip_polygon = polygons.last().map_or(&[][..], Vec::as_slice);
    Ok(Rendered {
        image,
        tip_px,
        silhouette_tip_px: silhouette_tip(tip_polygon, tip_px, back_px),
        tcp_base_mm: tcp,
        tip_in_view: camera.in_image(tip_px),
    })
}

/// The flange pose of the default cell: tool pointing down (flange +Z along base -Z) with
/// the reference tool's TCP at [`DEFAULT_TIP_MM`].
pub fn default_flange_pose(tool: &ToolModel) -> KukaFrame {
    flange_pose_for_tip(tool, DEFAULT_TIP_MM)
}

/// Where the default cell of `model` puts the tip (tool pointing down), base frame, mm.
/// The KR 10 R1100 sixx: [`DEFAULT_TIP_MM`]. Another arm: the same posture scaled to its
/// reach: the wrist centre at the KR 10's direction and relative distance from A2 (65 % of
/// the reach, 27 deg above A2's plane), so the calibration's tilts stay well inside.
pub fn default_tip_mm(model: &tcpcal_robot::RobotModel, tool: &ToolModel) -> [f64; 3] {
    let k = &model.kinematics;
    if k.is_kr10_r1100_sixx() {
        return DEFAULT_TIP_MM;
    }
    let kr10 = tcpcal_robot::OpwParameters::KR10_R1100_SIXX;
    // The KR 10's default wrist centre relative to its A2 axis.
    let down = KukaFrame::new(0.0, 0.0, 0.0, 0.0, 180.0, 0.0).rotation();
    let kr10_flange = default_flange_pose(tool);
    let kr10_wrist = kr10_flange.translation() - down * Vector3::new(0.0, 0.0, kr10.c4_mm);
    let rel = Vector3::new(kr10_wrist.x - kr10.a1_mm, 0.0, kr10_wrist.z - kr10.c1_mm);
    let scale = (k.c2_mm + k.forearm_mm()) / (kr10.c2_mm + kr10.forearm_mm());
    let wrist = Vector3::new(k.a1_mm, 0.0, k.c1_mm) + rel * scale;
    let flange = wrist + down * Vector3::new(0.0, 0.0, k.c4_mm);
    let tip = flange + down * tool.tcp_mm;
    [tip.x, tip.y, tip.z]
}

/// The flange pose with the tool pointing down (flange +Z along base -Z) and the tool's TCP
/// at `tip_mm`.
pub fn flange_pose_for_tip(tool: &ToolModel, tip_mm: [f64; 3]) -> KukaFrame {
    let [x, y, z] = tip_mm;
    // B 180: flange +Z = base -Z.
    let rot = KukaFrame::new(0.0, 0.0, 0.0, 0.0, 180.0, 0.0);
    let offset = rot.rotation() * tool.tcp_mm;
    KukaFrame::new(x - offset.x, y - offset.y, z - offset.z, 0.0, 180.0, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{MM_PER_PX_AT_WORKING_DISTANCE, SENSOR_PX, reference_working_distance_mm};
    use crate::tool::{ROD_DIAMETER_MM, TipGeometry};
    use nalgebra::Point3;
    use tcpcal_vision::synth::coverage_in;

    fn clean() -> RenderParams {
        RenderParams {
            background: 220.0,
            object: 30.0,
            blur_sigma_px: 0.0,
            noise_sigma: 0.0,
            seed: 1,
        }
    }

    #[test]
    fn reference_camera_numbers() {
        let cam = CameraModel::default_cell();
        let d = reference_working_distance_mm();
        assert!((d - 240.909).abs() < 1e-3, "{d}");
        assert!((cam.focal_px - 11_471.86).abs() < 0.01, "{}", cam.focal_px);
        assert!((cam.mm_per_px_at(d) - MM_PER_PX_AT_WORKING_DISTANCE).abs() < 1e-12);
        // The field of view at the working distance is about 43 mm.
        assert!((cam.mm_per_px_at(d) * SENSOR_PX as f64 - 43.0).abs() < 0.1);
    }

    #[test]
    fn default_cell_puts_the_tip_in_the_image_centre_and_scales_0_021_mm_per_px() {
        let cam = CameraModel::default_cell();
        let tool = ToolModel::default();
        let flange = default_flange_pose(&tool);
        let r = render(&cam, &tool, &flange, &clean()).unwrap();
        assert!((r.tip_px.0 - 1024.0).abs() < 1e-9 && (r.tip_px.1 - 1024.0).abs() < 1e-9);
        assert!((r.tcp_base_mm - Vector3::new(650.0, 0.0, 450.0)).norm() < 1e-9);
        // 0.21 mm along base +X is 10 px along +u; 0.21 mm up (base +Z) is 10 px along -v.
        let mut moved = flange;
        moved.x += 0.21;
        moved.z += 0.21;
        let r2 = render(&cam, &tool, &moved, &clean()).unwrap();
        assert!(
            (r2.tip_px.0 - r.tip_px.0 - 10.0).abs() < 1e-6,
            "{:?}",
            r2.tip_px
        );
        assert!(
            (r2.tip_px.1 - r.tip_px.1 + 10.0).abs() < 1e-6,
            "{:?}",
            r2.tip_px
        );
        // Tool points down: the silhouette is dark above the tip, bright below it.
        let (u, v) = (r.tip_px.0 as usize, r.tip_px.1 as usize);
        assert_eq!(r.image.get(u, v - 40), Some(30));
        assert_eq!(r.image.get(u, v + 5), Some(220));
        let st = r.silhouette_tip_px;
        assert!((st.0 - r.tip_px.0).abs() < 1e-6 && (st.1 - r.tip_px.1).abs() < 1e-6);
    }

    /// Area of the part of the unit pixel square at (i, j) that lies left of every directed
    /// line in `lines` (point, direction): Sutherland-Hodgman clipping, then the shoelace sum.
    type Line = ((f64, f64), (f64, f64));

    fn wedge_area(i: i64, j: i64, lines: &[Line]) -> f64 {
        let (x, y) = (i as f64, j as f64);
        let mut poly = vec![(x, y), (x + 1.0, y), (x + 1.0, y + 1.0), (x, y + 1.0)];
        for &((px, py), (dx, dy)) in lines {
            let side = |p: (f64, f64)| dx * (p.1 - py) - dy * (p.0 - px);
            let mut out = Vec::new();
            for k in 0..poly.len() {
                let a = poly[k];
                let b = poly[(k + 1) % poly.len()];
                let (sa, sb) = (side(a), side(b));
                if sa >= 0.0 {
                    out.push(a);
                }
                if (sa >= 0.0) != (sb >= 0.0) {
                    let t = sa / (sa - sb);
                    out.push((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)));
                }
            }
            poly = out;
            if poly.is_empty() {
                return 0.0;
            }
        }
        let n = poly.len();
        (0..n)
            .map(|k| {
                let (a, b) = (poly[k], poly[(k + 1) % n]);
                a.0 * b.1 - b.0 * a.1
            })
            .sum::<f64>()
            .abs()
            / 2.0
    }

    #[test]
    fn rendered_tip_is_known_to_a_hundredth_of_a_pixel() {
        let cam = CameraModel::default_cell();
        let tool = ToolModel::default();
        // A pose off the image centre and tilted, so nothing is symmetric by accident.
        let base = default_flange_pose(&tool);
        let flange = KukaFrame::new(base.x + 3.3, base.y + 1.7, base.z - 2.9, 12.0, 172.0, 6.0);
        let (polygons, tip_px) = silhouette(&cam, &tool, &flange).unwrap();
        let polygon = polygons[0].clone();

        // Analytic projection of the TCP: the default camera sits at (650, -d, 450) looking
        // along base +Y with u along +X and v along -Z.
        let tcp = flange
            .to_isometry()
            .transform_point(&Point3::new(4.11, -21.95, 187.58));
        let d = reference_working_distance_mm();
        let depth = tcp.y - (0.0 - d);
        let f = cam.focal_px;
        let expected = (
            1024.0 + f * (tcp.x - 650.0) / depth,
            1024.0 - f * (tcp.z - 450.0) / depth,
        );
        assert!((tip_px.0 - expected.0).abs() < 1e-9 && (tip_px.1 - expected.1).abs() < 1e-9);

        // Near the apex the silhouette is the wedge between the two projected cone flanks.
        // The flank ends are the polygon vertices next to the apex.
        let k = polygon
            .iter()
            .position(|p| (p.0 - tip_px.0).abs() < 1e-9 && (p.1 - tip_px.1).abs() < 1e-9)
            .unwrap();
        let before = polygon[k - 1];
        let after = polygon[k + 1];
        let wedge = |apex: (f64, f64)| {
            // Directed lines apex->after and before->apex keep the wedge on one side; pick the
            // orientation so that a point just inside (towards the body) is "left".
            let l1 = (apex, (after.0 - apex.0, after.1 - apex.1));
            let l2 = (before, (apex.0 - before.0, apex.1 - before.1));
            let inside = ((before.0 + after.0) / 2.0, (before.1 + after.1) / 2.0);
            let left = |l: ((f64, f64), (f64, f64)), p: (f64, f64)| {
                l.1.0 * (p.1 - l.0.1) - l.1.1 * (p.0 - l.0.0) >= 0.0
            };
            let fix = |l: ((f64, f64), (f64, f64))| {
                if left(l, inside) {
                    l
                } else {
                    (l.0, (-l.1.0, -l.1.1))
                }
            };
            [fix(l1), fix(l2)]
        };
        let (ci, cj) = (tip_px.0.floor() as i64, tip_px.1.floor() as i64);
        let half = 6;
        let cov = coverage_in(
            std::slice::from_ref(&polygon),
            ci - half,
            cj - half,
            ci + half + 1,
            cj + half + 1,
        );
        let max_diff = |apex: (f64, f64)| {
            let lines = wedge(apex);
            let mut m = 0.0f64;
            for j in cj - half..=cj + half {
                for i in ci - half..=ci + half {
                    let a = wedge_area(i, j, &lines);
                    m = m.max((a - f64::from(cov.at(i, j))).abs());
                }
            }
            m
        };
        // The renderer's coverage matches the analytic wedge at the analytic tip ...
        let at_truth = max_diff(expected);
        assert!(at_truth < 1e-4, "coverage differs by {at_truth}");
        // ... and a tip displaced by 0.01 px in any direction would be visible in it.
        for (du, dv) in [(0.01, 0.0), (-0.01, 0.0), (0.0, 0.01), (0.0, -0.01)] {
            let off = max_diff((expected.0 + du, expected.1 + dv));
            assert!(
                off > 10.0 * at_truth.max(1e-6),
                "shift ({du}, {dv}) gives only {off}"
            );
        }
    }

    #[test]
    fn chisel_and_rounded_tips_render_with_their_silhouette_tip_near_the_tcp() {
        let cam = CameraModel::default_cell();
        for tip in [
            TipGeometry::Chisel {
                half_angle_deg: 30.0,
                end_diameter_mm: 2.0,
            },
            TipGeometry::Rounded,
        ] {
            let tool = ToolModel {
                tip,
                ..ToolModel::default()
            };
            let flange = default_flange_pose(&tool);
            let r = render(&cam, &tool, &flange, &clean()).unwrap();
            assert!(r.tip_in_view);
            let d = libm::hypot(
                r.silhouette_tip_px.0 - r.tip_px.0,
                r.silhouette_tip_px.1 - r.tip_px.1,
            );
            // The tool axis leans towards the camera by asin(21.95 / 188.9) = 6.7 deg: the
            // chisel's end face shows as a thin ellipse (semi-axis r_e sin(tilt)), the ball's
            // pole projects R (1 - cos(tilt)) short of its outline. Both in pixels at 0.021 mm/px.
            let sin_tilt = 21.95 / tool.length_mm();
            let cos_tilt = (1.0 - sin_tilt * sin_tilt).sqrt();
            let expected = match tip {
                TipGeometry::Chisel {
                    end_diameter_mm, ..
                } => end_diameter_mm / 2.0 * sin_tilt,
                _ => ROD_DIAMETER_MM / 2.0 * (1.0 - cos_tilt),
            } / MM_PER_PX_AT_WORKING_DISTANCE;
            assert!(
                (d - expected).abs() < 0.1,
                "{tip:?}: silhouette tip {d} px from the TCP, expected {expected}"
            );
            let (u, v) = (r.tip_px.0 as usize, r.tip_px.1 as usize);
            assert_eq!(r.image.get(u, v - 20), Some(30));
            let below = (r.silhouette_tip_px.1 + 3.0) as usize;
            assert_eq!(
                r.image.get(r.silhouette_tip_px.0 as usize, below),
                Some(220)
            );
            // Rounded: 4 mm radius = 190 px; 100 px beside the tip row, 100 px up, is still dark.
            if tip == TipGeometry::Rounded {
                assert_eq!(r.image.get(u + 100, v - 100), Some(30));
            }
        }
    }

    #[test]
    fn noise_is_seeded_and_blur_softens_edges() {
        let cam = CameraModel::default_cell();
        let tool = ToolModel::default();
        let flange = default_flange_pose(&tool);
        let p = RenderParams {
            noise_sigma: 2.0,
            blur_sigma_px: 1.0,
            seed: 9,
            ..clean()
        };
        let a = render(&cam, &tool, &flange, &p).unwrap();
        let b = render(&cam, &tool, &flange, &p).unwrap();
        assert_eq!(a.image, b.image);
        let c = render(&cam, &tool, &flange, &RenderParams { seed: 10, ..p }).unwrap();
        assert_ne!(a.image, c.image);
    }

    #[test]
    fn bad_geometry_and_camera_inside_are_errors() {
        let cam = CameraModel::default_cell();
        let bad = ToolModel {
            rod_diameter_mm: -1.0,
            ..ToolModel::default()
        };
        assert!(matches!(
            render(&cam, &bad, &default_flange_pose(&bad), &clean()),
            Err(CameraError::BadTool(_))
        ));
        let tool = ToolModel::default();
        let mut behind = default_flange_pose(&tool);
        behind.y -= 1000.0;
        assert!(render(&cam, &tool, &behind, &clean()).is_err());
    }
}
