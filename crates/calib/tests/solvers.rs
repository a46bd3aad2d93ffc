#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Exact synthetic poses: every solver recovers the TCP to 1e-9 mm; the
//! amplification matrices of the thesis; degenerate inputs give typed errors.

mod common;

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, FRAC_PI_8, PI};

use common::{Cell, SplitMix64};
use nalgebra::{Matrix3, Vector2, Vector3};
use tcpcal_calib::*;

const EXACT_MM: f64 = 1e-9;

fn tilt() -> Vector3<f64> {
    Vector3::new(0.11, -0.07, 0.23)
}

#[test]
fn analytic_recovers_exact_tcp() {
    let cell = Cell::twin();
    let r1 = Cell::initial_rotation(tilt());
    let mut rng = SplitMix64::new(1);
    for (az, ax) in [
        (FRAC_PI_8, FRAC_PI_8),
        (1f64.to_radians(), 1f64.to_radians()),
        (PI, FRAC_PI_2),
        (-0.5, 2.0),
    ] {
        let set = cell.analytic_set(&r1, az, ax, None, &mut rng);
        let est = analytic_tcp(&cell.camera, &set, &NoiseModel::default()).unwrap();
        assert!(
            est.distance_mm(&cell.tcp) < EXACT_MM,
            "az {az} ax {ax}: {:?}",
            est.tcp_mm
        );
        assert!(est.max_residual_mm < 1e-9);
        assert!(est.bound95_mm.is_finite() && est.bound95_mm > 0.0);
    }
}

#[test]
fn analytic_with_y_step_recovers_exact_tcp() {
    let cell = Cell::twin();
    let r1 = Cell::initial_rotation(tilt());
    let mut rng = SplitMix64::new(2);
    let set = cell.analytic_set(&r1, FRAC_PI_4, FRAC_PI_2, Some(PI), &mut rng);
    let est = analytic_tcp(&cell.camera, &set, &NoiseModel::default()).unwrap();
    assert!(est.distance_mm(&cell.tcp) < EXACT_MM, "{:?}", est.tcp_mm);
}

#[test]
fn analytic_amplification_is_thesis_matrix_4_43() {
    let cell = Cell::twin();
    let r1 = Cell::initial_rotation(tilt());
    let mut rng = SplitMix64::new(3);
    for (az, ax) in [(FRAC_PI_4, FRAC_PI_4), (0.3, 1.1), (PI, FRAC_PI_2)] {
        let set = cell.analytic_set(&r1, az, ax, None, &mut rng);
        let est = analytic_tcp(&cell.camera, &set, &NoiseModel::default()).unwrap();
        let m = amplification_matrix(az.to_degrees(), ax.to_degrees()).unwrap();
        let k_inv = est.amplification.unwrap();
        assert!((k_inv - m).norm() < 1e-9, "{k_inv} vs {m}");
    }
}

#[test]
fn image_plane_least_squares_recovers_exact_tcp() {
    let cell = Cell::twin();
    let mut rng = SplitMix64::new(4);
    let mut obs = Vec::new();
    for (i, tilt) in [
        tilt(),
        Vector3::new(-0.2, 0.1, 0.0),
        Vector3::new(0.05, 0.3, -0.4),
    ]
    .iter()
    .enumerate()
    {
        let r1 = Cell::initial_rotation(*tilt);
        let set = cell.analytic_set(&r1, 0.4 + 0.1 * i as f64, 0.3, None, &mut rng);
        obs.extend([set.initial, set.z_rotated, set.x_rotated]);
    }
    let est = solve_image_plane(&cell.camera, &obs, &NoiseModel::default()).unwrap();
    assert!(est.distance_mm(&cell.tcp) < EXACT_MM, "{:?}", est.tcp_mm);
    assert_eq!(est.dof, 2 * obs.len() - 5);
    // Just the minimal three poses also work.
    let est3 = solve_image_plane(&cell.camera, &obs[..3], &NoiseModel::default()).unwrap();
    assert!(est3.distance_mm(&cell.tcp) < EXACT_MM);
}

#[test]
fn image_plane_least_squares_uses_pixel_offsets() {
    // The tip is not centred: the offset seen in the image enters the equations.
    let cell = Cell::twin();
    let mut rng = SplitMix64::new(5);
    let r1 = Cell::initial_rotation(tilt());
    let mut obs = Vec::new();
    for k in 0..6 {
        let r = cell.rotate_cam(
            &r1,
            Vector3::new(1.0, 0.5 * k as f64, 1.0 - 0.3 * k as f64),
            0.2 + 0.05 * k as f64,
        );
        let p = cell.target - r1 * cell.tcp + Vector3::new(0.3 * k as f64, -0.2, 0.1 * k as f64);
        obs.push(cell.observe(&r, &p, &mut rng));
    }
    let est = solve_image_plane(&cell.camera, &obs, &NoiseModel::default()).unwrap();
    assert!(est.distance_mm(&cell.tcp) < EXACT_MM, "{:?}", est.tcp_mm);
    // And the analytic solution corrects offsets the same way (4.15).
    let mut set = cell.analytic_set(&r1, 0.5, 0.4, None, &mut rng);
    set.z_rotated.flange.translation.vector += cell.camera.to_base(&Vector3::new(0.2, -0.1, 0.0));
    set.z_rotated = cell.observe(
        &set.z_rotated.flange.rotation.to_rotation_matrix(),
        &set.z_rotated.flange.translation.vector,
        &mut rng,
    );
    let est = analytic_tcp(&cell.camera, &set, &NoiseModel::default()).unwrap();
    assert!(est.distance_mm(&cell.tcp) < EXACT_MM, "{:?}", est.tcp_mm);
}

fn fixed_point_poses(cell: &Cell, n: usize) -> Vec<FlangePose> {
    (0..n)
        .map(|i| {
            let r = Cell::fixed_point_rotation(i);
            common::iso(&r, &(cell.target - r * cell.tcp))
        })
        .collect()
}

#[test]
fn fixed_point_least_squares_recovers_exact_tcp() {
    let cell = Cell::twin();
    for n in [3, 4, 10, 50] {
        let poses = fixed_point_poses(&cell, n);
        let est = solve_fixed_point(&poses, 0.01).unwrap();
        assert!(
            est.distance_mm(&cell.tcp) < EXACT_MM,
            "n {n}: {:?}",
            est.tcp_mm
        );
        assert!((est.fixed_point_mm - cell.target).norm() < EXACT_MM);
        assert_eq!(est.dof, 3 * n - 6);
    }
}

#[test]
fn fixed_point_with_offsets_recovers_exact_tcp() {
    let cell = Cell::twin();
    let poses = fixed_point_poses(&cell, 5);
    let offsets: Vec<Vector3<f64>> = (0..5)
        .map(|i| Vector3::new(0.1 * i as f64, -0.05, 0.02 * i as f64))
        .collect();
    let shifted: Vec<FlangePose> = poses
        .iter()
        .zip(&offsets)
        .map(|(p, o)| {
            let mut q = *p;
            q.translation.vector += o;
            q
        })
        .collect();
    let est = solve_fixed_point_with_offsets(&shifted, &offsets, 0.01).unwrap();
    assert!(est.distance_mm(&cell.tcp) < EXACT_MM);
}

#[test]
fn thesis_matrix_4_48_to_two_decimals() {
    let m = amplification_matrix(45.0, 45.0).unwrap();
    let printed = Matrix3::new(0.5, -1.21, 0.0, 1.21, 0.5, 0.0, -0.5, -0.21, 1.41);
    for i in 0..3 {
        for j in 0..3 {
            let rounded = (m[(i, j)] * 100.0).round() / 100.0;
            assert!(
                (rounded - printed[(i, j)]).abs() < 1e-12,
                "({i},{j}) {} vs {}",
                m[(i, j)],
                printed[(i, j)]
            );
        }
    }
    // And the exact form (4.47). The thesis prints sqrt(2)/2 for the (3,3)
    // entry, a typo: 1/sin(pi/4) = 2/sqrt(2) = 1.41, as its own (4.48) says.
    let s2 = 2f64.sqrt();
    let exact = Matrix3::new(
        0.5,
        -s2 / (4.0 - 2.0 * s2),
        0.0,
        s2 / (4.0 - 2.0 * s2),
        0.5,
        0.0,
        -0.5,
        -(2.0 - s2) / (2.0 * s2),
        2.0 / s2,
    );
    assert!((m - exact).norm() < 1e-12);
}

#[test]
fn thesis_matrices_4_44_and_4_46_at_optimal_angles() {
    let m = amplification_matrix(180.0, 90.0).unwrap();
    let m44 = Matrix3::new(0.5, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, -0.5, 1.0);
    assert!((m - m44).norm() < 1e-12, "{m}");
    let m = amplification_matrix_with_y(180.0, 90.0, 180.0).unwrap();
    assert!((m - Matrix3::identity() * 0.5).norm() < 1e-12, "{m}");
    // The solver's exact matrix of the four-pose sequence has the same magnitudes.
    let p = predict_analytic_error(
        &RotationAngles {
            alpha_z_deg: 180.0,
            alpha_x_deg: 90.0,
            alpha_y_deg: Some(180.0),
        },
        nalgebra::Vector2::new(0.021, 0.021),
        &NoiseModel::default(),
    )
    .unwrap();
    assert!(
        (p.amplification.abs() - Matrix3::identity() * 0.5).norm() < 1e-12,
        "{}",
        p.amplification
    );
}

#[test]
fn combined_analytic_systems_recover_exact_tcp() {
    let cell = Cell::twin();
    let mut rng = SplitMix64::new(6);
    let sets: Vec<AnalyticPoses> = [
        tilt(),
        Vector3::new(0.3, 0.0, -0.2),
        Vector3::new(-0.1, 0.2, 0.5),
    ]
    .iter()
    .map(|t| {
        cell.analytic_set(
            &Cell::initial_rotation(*t),
            FRAC_PI_8,
            FRAC_PI_8,
            None,
            &mut rng,
        )
    })
    .collect();
    let est = analytic_combined(&cell.camera, &sets, &NoiseModel::default()).unwrap();
    assert!(est.distance_mm(&cell.tcp) < EXACT_MM, "{:?}", est.tcp_mm);
    assert_eq!(est.dof, 6);
}

#[test]
fn commanded_motions_feed_the_solver() {
    // Rotate about camera axes through the flange, centre with the image, solve.
    let cell = Cell::twin();
    let r1 = Cell::initial_rotation(tilt());
    let f1 = common::iso(&r1, &(cell.target - r1 * cell.tcp));
    let mut rng = SplitMix64::new(9);
    let mut observe = |f: &FlangePose| {
        let o = cell.observe(
            &f.rotation.to_rotation_matrix(),
            &f.translation.vector,
            &mut rng,
        );
        // One centring step with exact scales lands on the reference pixel.
        let c = motion::centring_pose(f, &cell.camera, &o.tip_px).unwrap();
        cell.observe(
            &c.rotation.to_rotation_matrix(),
            &c.translation.vector,
            &mut rng,
        )
    };
    let zero = Vector3::zeros();
    let f2 = rotate_about_camera_axis(&f1, &cell.camera, CameraAxis::Z, 30.0, &zero).unwrap();
    let f3 = rotate_about_camera_axis(&f1, &cell.camera, CameraAxis::X, 20.0, &zero).unwrap();
    let set = AnalyticPoses {
        initial: observe(&f1),
        z_rotated: observe(&f2),
        x_rotated: observe(&f3),
        y_step: None,
    };
    for o in [&set.z_rotated, &set.x_rotated] {
        assert!((o.tip_px - cell.camera.reference_px).norm() < 1e-6);
    }
    let est = analytic_tcp(&cell.camera, &set, &NoiseModel::default()).unwrap();
    assert!(est.distance_mm(&cell.tcp) < EXACT_MM);
    // Rotating about the TCP keeps the tip in place.
    let f4 = rotate_about_camera_axis(&f1, &cell.camera, CameraAxis::Y, 45.0, &cell.tcp).unwrap();
    assert!(((f4 * nalgebra::Point3::from(cell.tcp)).coords - cell.target).norm() < 1e-9);
}

#[test]
fn systematic_tip_errors_shift_the_image_plane_tcp_no_more_than_the_worst_case() {
    // Exact views (the twin cell has no noise by default), then every view's tip moved by a
    // systematic error of at most 0.02 mm: the TCP moves, but never beyond the worst case.
    let cell = Cell::twin();
    let mut rng = SplitMix64::new(9);
    let r1 = Cell::initial_rotation(tilt());
    let obs: Vec<TipObservation> = (0..8)
        .map(|k| {
            let r = cell.rotate_cam(
                &r1,
                Vector3::new(1.0 - 0.2 * k as f64, 0.4 * k as f64, 1.0),
                0.3 + 0.05 * k as f64,
            );
            let p = cell.centre(&(cell.target - r1 * cell.tcp), &r);
            cell.observe(&r, &p, &mut rng)
        })
        .collect();
    let noise = NoiseModel::default();
    let exact = solve_image_plane(&cell.camera, &obs, &noise).unwrap();
    let e = 0.02;
    let worst = image_plane_worst_shift_mm(&cell.camera, &obs, &noise, e).unwrap();
    assert!(worst >= e, "{worst}");
    let mut largest: f64 = 0.0;
    for trial in 0..200 {
        let moved: Vec<TipObservation> = obs
            .iter()
            .map(|o| {
                let a = rng.uniform() * std::f64::consts::TAU;
                let len = if trial % 2 == 0 { e } else { e * rng.uniform() };
                let mut o = *o;
                o.tip_px += Vector2::new(
                    len * libm::cos(a) / cell.camera.alpha_mm_per_px,
                    len * libm::sin(a) / cell.camera.beta_mm_per_px,
                );
                o
            })
            .collect();
        let est = solve_image_plane(&cell.camera, &moved, &noise).unwrap();
        largest = largest.max((est.tcp_mm - exact.tcp_mm).norm());
    }
    assert!(largest > 0.0 && largest <= worst, "{largest} > {worst}");
    // No error, no shift; a negative one is refused.
    assert_eq!(
        image_plane_worst_shift_mm(&cell.camera, &obs, &noise, 0.0).unwrap(),
        0.0
    );
    assert!(image_plane_worst_shift_mm(&cell.camera, &obs, &noise, -1.0).is_err());
}
