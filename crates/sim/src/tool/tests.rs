#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use super::*;
use crate::camera::MM_PER_PX_AT_WORKING_DISTANCE;
use crate::effects::{ImageEffects, Window, render_with_effects};
use crate::scene::render;
use tcpcal_vision::synth::{Clutter, RenderParams, render_polygons};

fn clean() -> RenderParams {
    RenderParams {
        background: 220.0,
        object: 30.0,
        blur_sigma_px: 0.0,
        noise_sigma: 0.0,
        seed: 1,
    }
}

/// A straight tool along flange +Z pointing down with its TCP at the default tip (the image
/// centre of the default camera, 0.021 mm/px, u = base X, v = base -Z).
fn down(tip: TipGeometry, rod: f64, length: f64) -> (ToolModel, KukaFrame) {
    let tool = ToolModel {
        tcp_mm: Vector3::new(0.0, 0.0, length),
        rod_diameter_mm: rod,
        tip,
        bend: None,
    };
    let flange = KukaFrame::new(650.0, 0.0, 450.0 + length, 0.0, 180.0, 0.0);
    (tool, flange)
}

fn px(mm: f64) -> f64 {
    mm / MM_PER_PX_AT_WORKING_DISTANCE
}

fn gray(img: &tcpcal_vision::GrayImage, u: f64, v: f64) -> u8 {
    img.get(u as usize, v as usize).unwrap()
}

#[test]
fn a_torch_shows_its_nozzle_and_the_thin_wire_ending_at_the_tcp() {
    let cam = CameraModel::default_cell();
    let tip = TipGeometry::Torch {
        wire_diameter_mm: 1.2,
        stickout_mm: 10.0,
    };
    let (tool, flange) = down(tip, 16.0, 300.0);
    let r = render(&cam, &tool, &flange, &clean()).unwrap();
    let (u, v) = r.tip_px;
    assert!((u - 1024.0).abs() < 1e-6 && (v - 1024.0).abs() < 1e-6);
    // The wire: dark on its axis, bright 1 mm beside it.
    assert_eq!(gray(&r.image, u, v - px(3.0)), 30);
    assert_eq!(gray(&r.image, u + px(1.0), v - px(3.0)), 220);
    assert_eq!(gray(&r.image, u, v + 3.0), 220);
    // The nozzle above the stickout: dark 5 mm beside the axis, where wire and nozzle overlap too.
    assert_eq!(gray(&r.image, u + px(5.0), v - px(10.5)), 30);
    assert_eq!(gray(&r.image, u, v - px(11.0)), 30);
    assert!((r.silhouette_tip_px.1 - v).abs() < 1e-6);
}

#[test]
fn a_needle_and_a_ball_render_with_their_own_widths() {
    let cam = CameraModel::default_cell();
    let needle = TipGeometry::Needle {
        needle_diameter_mm: 0.5,
        needle_length_mm: 8.0,
    };
    let (tool, flange) = down(needle, 4.0, 150.0);
    let r = render(&cam, &tool, &flange, &clean()).unwrap();
    let (u, v) = r.tip_px;
    assert_eq!(gray(&r.image, u, v - px(2.0)), 30);
    assert_eq!(gray(&r.image, u + px(0.5), v - px(2.0)), 220);
    assert_eq!(gray(&r.image, u + px(1.8), v - px(15.0)), 30);

    let ball = TipGeometry::Ball { diameter_mm: 6.0 };
    let (tool, flange) = down(ball, 2.0, 150.0);
    let r = render(&cam, &tool, &flange, &clean()).unwrap();
    let (u, v) = r.tip_px;
    // Ball centre 3 mm above the pole: dark 2.8 mm beside it; the 2 mm stem above the ball is
    // bright 1.3 mm beside its axis.
    assert_eq!(gray(&r.image, u + px(2.8), v - px(3.0)), 30);
    assert_eq!(gray(&r.image, u + px(1.3), v - px(7.0)), 220);
    assert_eq!(gray(&r.image, u, v - px(7.0)), 30);
    assert!(
        (r.silhouette_tip_px.1 - v).abs() < 0.05,
        "{:?}",
        r.silhouette_tip_px
    );
}

#[test]
fn a_bent_neck_puts_the_end_section_on_its_own_axis() {
    let cam = CameraModel::default_cell();
    // Bend 100 mm out on flange Z, end section 150 mm tilted 40 deg towards flange +X.
    let t = 40f64.to_radians();
    let axis = Vector3::new(libm::sin(t), 0.0, libm::cos(t));
    let tcp = Vector3::new(0.0, 0.0, 100.0) + axis * 150.0;
    let tool = ToolModel {
        tcp_mm: tcp,
        rod_diameter_mm: 8.0,
        tip: TipGeometry::Cone {
            half_angle_deg: 30.0,
        },
        bend: Some(Bend {
            axis,
            section_length_mm: 150.0,
            neck_diameter_mm: 20.0,
        }),
    };
    assert!(tcp.x > 95.0, "TCP {tcp} should be far off the flange axis");
    assert!((tool.axis_mm() - axis).norm() < 1e-12);
    // Point the end section straight down (flange turned by 40 deg), the TCP at the default tip.
    let r_flange = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), -t);
    let down = r_flange * axis;
    assert!((down + Vector3::z()).norm() < 1e-9, "{down}");
    let origin = Vector3::new(650.0, 0.0, 450.0) - r_flange * tcp;
    let flange = KukaFrame::from_parts(&r_flange, &origin);
    let (polygons, tip_px) = silhouette(&cam, &tool, &flange).unwrap();
    assert_eq!(polygons.len(), 2, "neck and end section");
    assert!((tip_px.0 - 1024.0).abs() < 1e-6 && (tip_px.1 - 1024.0).abs() < 1e-6);
    let r = render(&cam, &tool, &flange, &clean()).unwrap();
    // The end section runs straight up from the tip in the image.
    assert_eq!(gray(&r.image, 1024.0, 1024.0 - px(20.0)), 30);
    assert_eq!(gray(&r.image, 1024.0 + px(4.5), 1024.0 - px(20.0)), 220);
    assert!((r.silhouette_tip_px.0 - 1024.0).abs() < 1e-6);
}

#[test]
fn distortion_bends_the_straight_flanks_of_the_rod() {
    let mut cam = CameraModel::default_cell();
    let (tool, flange) = down(
        TipGeometry::Cone {
            half_angle_deg: 30.0,
        },
        8.0,
        190.0,
    );
    let (straight, _) = silhouette(&cam, &tool, &flange).unwrap();
    cam.k1 = -0.5;
    let (bent, tip) = silhouette(&cam, &tool, &flange).unwrap();
    assert!(
        bent[0].len() > 20 * straight[0].len(),
        "edges are subdivided"
    );
    // The TCP on the optical axis does not move; points on the rod's left flank off the
    // centre bend towards it.
    assert!((tip.0 - 1024.0).abs() < 1e-9 && (tip.1 - 1024.0).abs() < 1e-9);
    let flank: Vec<&(f64, f64)> = bent[0]
        .iter()
        .filter(|p| p.0 < 1024.0 - px(3.9) && p.1 > 0.0 && p.1 < 1024.0 - px(7.0))
        .collect();
    let (umin, umax) = flank
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    // At 0.09 of the normalised radius k1 -0.5 moves the flank by 0.4 % of its 190 px offset.
    assert!(
        umax - umin > 0.5,
        "the flank stays straight: {umin} .. {umax}"
    );
}

#[test]
fn vignetting_darkens_the_corners_and_clutter_is_drawn_in_image_pixels() {
    let params = clean();
    let none = ImageEffects::default();
    let window = Window {
        origin: (0, 0),
        size: (200, 100),
        full: (200, 100),
    };
    let square = vec![vec![(50.0, 20.0), (80.0, 20.0), (80.0, 60.0), (50.0, 60.0)]];
    assert_eq!(
        render_with_effects(&window, square.clone(), &none, &params),
        render_polygons(200, 100, &square, &params)
    );
    let effects = ImageEffects {
        vignetting: 0.4,
        clutter: vec![Clutter::Speck {
            center: (150.0, 50.0),
            diameter_px: 10.0,
        }],
        ..ImageEffects::default()
    };
    let img = render_with_effects(&window, square.clone(), &effects, &params);
    assert_eq!(img.get(100, 50), Some(220));
    let corner = img.get(0, 0).unwrap();
    assert!((130..=135).contains(&corner), "{corner}");
    assert!(img.get(150, 50).unwrap() < 40);
    // A window of the same image sees the same clutter and vignetting.
    let roi = Window {
        origin: (120, 30),
        size: (60, 40),
        full: (200, 100),
    };
    let part = render_with_effects(&roi, vec![vec![]], &effects, &params);
    assert_eq!(part.get(30, 20), img.get(150, 50));
    assert_eq!(part.get(0, 0), img.get(120, 30));
}
