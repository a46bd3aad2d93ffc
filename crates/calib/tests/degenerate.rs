#![cfg(not(target_arch = "wasm32"))]
#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Degenerate input returns a typed error, never a panic or a NaN; property
//! tests over random (also garbage) inputs.

mod common;

use std::f64::consts::FRAC_PI_8;

use common::{Cell, SplitMix64, iso};
use nalgebra::{Rotation3, Vector2, Vector3};
use proptest::prelude::*;
use tcpcal_calib::*;

fn pose(r: &Rotation3<f64>, p: [f64; 3]) -> FlangePose {
    iso(r, &Vector3::from(p))
}

#[test]
fn fixed_point_degenerate_inputs() {
    let r = Cell::initial_rotation(Vector3::new(0.1, 0.2, 0.3));
    let p = pose(&r, [600.0, 0.0, 500.0]);
    assert!(matches!(
        solve_fixed_point(&[p, p, p], 0.01),
        Err(CalibError::EqualPoses { .. })
    ));
    let moved = [
        p,
        pose(&r, [601.0, 0.0, 500.0]),
        pose(&r, [600.0, 2.0, 500.0]),
    ];
    assert!(matches!(
        solve_fixed_point(&moved, 0.01),
        Err(CalibError::NoRotation { .. })
    ));
    let rz = |a: f64| Rotation3::from_axis_angle(&Vector3::z_axis(), a) * r;
    let parallel = [
        p,
        pose(&rz(0.3), [600.0, 0.0, 500.0]),
        pose(&rz(-0.5), [610.0, 0.0, 500.0]),
    ];
    assert_eq!(
        solve_fixed_point(&parallel, 0.01),
        Err(CalibError::ParallelAxes)
    );
    assert!(matches!(
        solve_fixed_point(&[p, p], 0.01),
        Err(CalibError::TooFew {
            needed: 3,
            got: 2,
            ..
        })
    ));
    let mut bad = moved;
    bad[1].translation.vector.x = f64::NAN;
    assert!(matches!(
        solve_fixed_point(&bad, 0.01),
        Err(CalibError::NonFinite { .. })
    ));
    bad[1].translation.vector.x = f64::INFINITY;
    assert!(matches!(
        solve_fixed_point(&bad, 0.01),
        Err(CalibError::NonFinite { .. })
    ));
    assert!(matches!(
        solve_fixed_point(&parallel, f64::NAN),
        Err(CalibError::NotPositive { .. })
    ));
    assert!(matches!(
        four_point_sphere(&parallel, 0.5),
        Err(CalibError::TooFew { .. })
    ));
    assert!(matches!(
        four_point_sphere(&[p, p, p, p], 0.5),
        Err(CalibError::EqualPoses { .. })
    ));
}

#[test]
fn kuka_frame_input_is_checked() {
    let f = tcpcal_geometry::KukaFrame::new(600.0, 0.0, f64::NAN, 0.0, 90.0, 0.0);
    assert!(matches!(
        flange_pose_from_kuka(&f),
        Err(CalibError::NonFinite { .. })
    ));
    let f = tcpcal_geometry::KukaFrame::new(600.0, 0.0, 400.0, 0.0, 90.0, 0.0);
    let p = flange_pose_from_kuka(&f).unwrap();
    assert!((p.translation.vector - Vector3::new(600.0, 0.0, 400.0)).norm() < 1e-12);
}

#[test]
fn analytic_degenerate_inputs() {
    let cell = Cell::twin();
    let r1 = Cell::initial_rotation(Vector3::new(0.1, 0.0, 0.2));
    let mut rng = SplitMix64::new(1);
    let good = cell.analytic_set(&r1, FRAC_PI_8, FRAC_PI_8, None, &mut rng);
    let noise = NoiseModel::default();
    // Zero rotation about z.
    let mut s = good;
    s.z_rotated.flange.rotation = s.initial.flange.rotation;
    assert!(matches!(
        analytic_tcp(&cell.camera, &s, &noise),
        Err(CalibError::AngleOutOfRange { .. })
    ));
    // Equal poses.
    let mut s = good;
    s.z_rotated = s.initial;
    assert!(matches!(
        analytic_tcp(&cell.camera, &s, &noise),
        Err(CalibError::EqualPoses {
            first: 0,
            second: 1
        })
    ));
    // Second rotation about z as well: parallel axes.
    let mut s = good;
    let r3 = cell.rotate_cam(&r1, Vector3::z(), 0.7);
    s.x_rotated.flange.rotation = nalgebra::UnitQuaternion::from_rotation_matrix(&r3);
    assert_eq!(
        analytic_tcp(&cell.camera, &s, &noise),
        Err(CalibError::ParallelAxes)
    );
    // NaN pixel, infinite pose.
    let mut s = good;
    s.x_rotated.tip_px.x = f64::NAN;
    assert!(matches!(
        analytic_tcp(&cell.camera, &s, &noise),
        Err(CalibError::NonFinite { .. })
    ));
    let mut s = good;
    s.initial.flange.translation.vector.z = f64::NEG_INFINITY;
    assert!(matches!(
        analytic_tcp(&cell.camera, &s, &noise),
        Err(CalibError::NonFinite { .. })
    ));
    // Bad camera and noise.
    let mut cam = cell.camera;
    cam.alpha_mm_per_px = 0.0;
    assert!(matches!(
        analytic_tcp(&cam, &good, &noise),
        Err(CalibError::NotPositive { .. })
    ));
    let mut cam = cell.camera;
    cam.rotation = Rotation3::from_matrix_unchecked(cam.rotation.matrix() * 2.0);
    assert!(matches!(
        analytic_tcp(&cam, &good, &noise),
        Err(CalibError::InvalidRotation { .. })
    ));
    let bad_noise = NoiseModel {
        pixel_sigma_px: -1.0,
        robot_sigma_mm: 0.01,
    };
    assert!(matches!(
        analytic_tcp(&cell.camera, &good, &bad_noise),
        Err(CalibError::NotPositive { .. })
    ));
    assert!(matches!(
        analytic_combined(&cell.camera, &[], &noise),
        Err(CalibError::TooFew { .. })
    ));
}

#[test]
fn image_plane_degenerate_inputs() {
    let cell = Cell::twin();
    let r1 = Cell::initial_rotation(Vector3::new(0.1, 0.0, 0.2));
    let mut rng = SplitMix64::new(2);
    let s = cell.analytic_set(&r1, FRAC_PI_8, FRAC_PI_8, None, &mut rng);
    let noise = NoiseModel::default();
    assert!(matches!(
        solve_image_plane(&cell.camera, &[s.initial, s.z_rotated], &noise),
        Err(CalibError::TooFew { .. })
    ));
    assert!(matches!(
        solve_image_plane(&cell.camera, &[s.initial; 4], &noise),
        Err(CalibError::EqualPoses { .. })
    ));
    // Only rotations about the optical axis: depth component unobservable.
    let obs: Vec<TipObservation> = (1..5)
        .map(|k| {
            let r = cell.rotate_cam(&r1, Vector3::z(), 0.2 * k as f64);
            let p = cell.centre(&(cell.target - r1 * cell.tcp), &r);
            cell.observe(&r, &p, &mut rng)
        })
        .collect();
    assert_eq!(
        solve_image_plane(&cell.camera, &obs, &noise),
        Err(CalibError::ParallelAxes)
    );
}

#[test]
fn amplification_degenerate_angles() {
    for (az, ax) in [
        (0.0, 45.0),
        (45.0, 0.0),
        (45.0, 180.0),
        (f64::NAN, 45.0),
        (45.0, f64::INFINITY),
        (200.0, 45.0),
    ] {
        assert!(
            matches!(
                amplification_matrix(az, ax),
                Err(CalibError::AngleOutOfRange { .. })
            ),
            "{az} {ax}"
        );
    }
    assert!(amplification_matrix_with_y(45.0, 45.0, 0.0).is_err());
    let limits = AngleLimits {
        max_alpha_z_deg: 0.0,
        max_alpha_x_deg: 10.0,
        max_alpha_y_deg: None,
    };
    assert!(recommend_angles(&limits, Vector2::new(0.021, 0.021), &NoiseModel::default()).is_err());
    assert!(max_angle_for_travel_deg(0.0, 10.0).is_err());
    assert!(max_angle_for_travel_deg(200.0, f64::NAN).is_err());
}

#[test]
fn recommendation_finds_the_thesis_optimum_and_respects_limits() {
    let noise = NoiseModel::default();
    let scale = Vector2::new(0.021, 0.021);
    let free = AngleLimits {
        max_alpha_z_deg: 180.0,
        max_alpha_x_deg: 179.0,
        max_alpha_y_deg: None,
    };
    let rec = recommend_angles(&free, scale, &noise).unwrap();
    assert!(
        (rec.angles.alpha_z_deg - 180.0).abs() < 1e-9,
        "{:?}",
        rec.angles
    );
    // With alpha_z = 180 the z row is (0, -tan(ax/2)/2, 1/sin ax) on correlated
    // differences: variance tan^2/2 + 2/sin^2 - tan/sin, smallest at 90 deg (4.44).
    assert!(
        (rec.angles.alpha_x_deg - 90.0).abs() < 0.02,
        "{:?}",
        rec.angles
    );
    let at90 = predict_analytic_error(
        &RotationAngles {
            alpha_z_deg: 180.0,
            alpha_x_deg: 90.0,
            alpha_y_deg: None,
        },
        scale,
        &noise,
    )
    .unwrap();
    assert!(rec.prediction.rms_mm <= at90.rms_mm + 1e-15);
    let limited = AngleLimits {
        max_alpha_z_deg: 30.0,
        max_alpha_x_deg: 20.0,
        max_alpha_y_deg: Some(45.0),
    };
    let rec = recommend_angles(&limited, scale, &noise).unwrap();
    assert!(rec.angles.alpha_z_deg <= 30.0 && rec.angles.alpha_x_deg <= 20.0);
    assert!(rec.angles.alpha_y_deg.unwrap() <= 45.0);
    assert!(rec.prediction.rms_mm.is_finite() && rec.prediction.bound95_mm > rec.prediction.rms_mm);
    let a =
        max_angle_for_travel_deg(200.0, 2.0 * 200.0 * libm::sin(10f64.to_radians() / 2.0)).unwrap();
    assert!((a - 10.0).abs() < 1e-9);
}

fn finite_estimate(e: &TcpEstimate) -> bool {
    e.tcp_mm.iter().all(|v| v.is_finite())
        && e.covariance_mm2.iter().all(|v| v.is_finite())
        && e.bound95_mm.is_finite()
        && e.residuals_mm
            .iter()
            .all(|r| r.iter().all(|v| v.is_finite()))
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -2000.0f64..2000.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(0.0),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn random_exact_poses_recover_the_tcp(
        tcp in prop::array::uniform3(-300.0f64..300.0),
        target in prop::array::uniform3(-1000.0f64..1000.0),
        rots in prop::collection::vec(prop::array::uniform3(-3.0f64..3.0), 3..8),
    ) {
        let tcp = Vector3::from(tcp);
        let c = Vector3::from(target);
        let poses: Vec<FlangePose> = rots.iter().map(|r| {
            let r = Rotation3::from_scaled_axis(Vector3::from(*r));
            iso(&r, &(c - r * tcp))
        }).collect();
        match solve_fixed_point(&poses, 0.01) {
            Ok(e) => {
                prop_assert!(finite_estimate(&e));
                // Accuracy scales with the conditioning of the random geometry.
                prop_assert!(e.distance_mm(&tcp) < 1e-12 * e.condition_number * (1.0 + c.norm() + tcp.norm()) * 10.0,
                    "error {} cond {}", e.distance_mm(&tcp), e.condition_number);
            }
            Err(err) => {
                let expected = matches!(err, CalibError::RankDeficient { .. } | CalibError::ParallelAxes | CalibError::NoRotation { .. });
                prop_assert!(expected, "unexpected error {:?}", err);
            }
        }
    }

    #[test]
    fn garbage_poses_never_panic_or_nan(
        vals in prop::collection::vec((prop::array::uniform3(any_f64()), prop::array::uniform4(any_f64()), prop::array::uniform2(any_f64())), 0..7),
        sigma in any_f64(),
    ) {
        let cell = Cell::twin();
        let obs: Vec<TipObservation> = vals.iter().map(|(p, q, px)| {
            let quat = nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
            let quat = if quat.coords.iter().all(|v| v.is_finite()) && quat.coords.norm() > 0.0 {
                nalgebra::UnitQuaternion::new_normalize(*quat.quaternion())
            } else { quat };
            TipObservation { flange: FlangePose::from_parts(Vector3::from(*p).into(), quat), tip_px: Vector2::from(*px) }
        }).collect();
        let poses: Vec<FlangePose> = obs.iter().map(|o| o.flange).collect();
        if let Ok(e) = solve_fixed_point(&poses, sigma) { prop_assert!(finite_estimate(&e)); }
        if let Ok(e) = solve_image_plane(&cell.camera, &obs, &NoiseModel::default()) { prop_assert!(finite_estimate(&e)); }
        if poses.len() >= 4
            && let Ok(e) = four_point_sphere(&poses[..4], 0.5)
        {
            prop_assert!(finite_estimate(&e));
        }
        if obs.len() >= 3 {
            let set = AnalyticPoses { initial: obs[0], z_rotated: obs[1], x_rotated: obs[2], y_step: obs.get(3).copied() };
            if let Ok(e) = analytic_tcp(&cell.camera, &set, &NoiseModel::default()) { prop_assert!(finite_estimate(&e)); }
            if let Ok(e) = analytic_combined(&cell.camera, &[set, set], &NoiseModel::default()) { prop_assert!(finite_estimate(&e)); }
        }
        let samples: Vec<PlanarSample> = vals.iter().map(|(p, _, px)| PlanarSample { flange_mm: Vector3::from(*p), tip_px: Vector2::from(*px) }).collect();
        if let Ok(f) = fit_camera_base(&samples, &BaseFitOptions::for_image(2048, 2048)) {
            prop_assert!(f.camera.validate().is_ok() && f.bound95_mm.is_finite());
        }
        let views: Vec<AxisView> = obs.iter().map(|o| AxisView { flange: o.flange, direction_px: o.tip_px }).collect();
        if let Ok(a) = tool_axis_from_views(&cell.camera, &views, &Vector3::new(0.0, 0.0, 100.0), 0.1) {
            prop_assert!(a.axis_flange.iter().all(|v| v.is_finite()) && a.bound95_deg.is_finite());
        }
        let pts: Vec<Vector3<f64>> = vals.iter().map(|(p, _, _)| Vector3::from(*p)).collect();
        if let Ok(s) = PointStatistics::from_points(&pts) {
            prop_assert!(s.std_mm.iter().all(|v| v.is_finite()));
            if let Ok(n) = s.nakagami() { prop_assert!(n.mean().is_finite() && n.variance().is_finite()); }
        }
    }

    #[test]
    fn amplification_is_finite_or_an_error(az in any_f64(), ax in any_f64(), ay in any_f64()) {
        if let Ok(m) = amplification_matrix(az, ax) { prop_assert!(m.iter().all(|v| v.is_finite())); }
        if let Ok(m) = amplification_matrix_with_y(az, ax, ay) { prop_assert!(m.iter().all(|v| v.is_finite())); }
        let angles = RotationAngles { alpha_z_deg: az, alpha_x_deg: ax, alpha_y_deg: Some(ay) };
        if let Ok(p) = predict_analytic_error(&angles, Vector2::new(0.021, 0.021), &NoiseModel::default()) {
            prop_assert!(p.rms_mm.is_finite() && p.bound95_mm.is_finite());
        }
    }

    #[test]
    fn analytic_recovers_random_tcp_and_angles(
        tcp in prop::array::uniform3(-300.0f64..300.0),
        tilt in prop::array::uniform3(-1.0f64..1.0),
        az in 0.02f64..3.13, ax in 0.02f64..3.1,
    ) {
        let mut cell = Cell::twin();
        cell.tcp = Vector3::from(tcp);
        let mut rng = SplitMix64::new(0);
        let set = cell.analytic_set(&Cell::initial_rotation(Vector3::from(tilt)), az, ax, None, &mut rng);
        let e = analytic_tcp(&cell.camera, &set, &NoiseModel::default()).unwrap();
        prop_assert!(finite_estimate(&e));
        prop_assert!(e.distance_mm(&cell.tcp) < 1e-9 * (1.0 + 1.0 / (az * ax)), "err {}", e.distance_mm(&cell.tcp));
        let m = amplification_matrix(az.to_degrees(), ax.to_degrees()).unwrap();
        prop_assert!((e.amplification.unwrap() - m).norm() < 1e-8 * m.norm());
    }
}
