#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Sphere baseline, camera base fit, 3-point base, tool axis, statistics.

mod common;

use std::f64::consts::FRAC_PI_2;

use common::{Cell, SCALE_MM_PER_PX, SplitMix64, iso};
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use tcpcal_calib::axis_joint::MIN_JOINT_VIEWS;
use tcpcal_calib::*;

fn sphere_poses(cell: &Cell, n: usize, rng: &mut SplitMix64, sigma: f64) -> Vec<FlangePose> {
    (0..n)
        .map(|i| {
            let a = i as f64;
            let r = Cell::initial_rotation(Vector3::new(
                0.35 * libm::sin(a * 1.7),
                0.3 * libm::cos(a * 0.9),
                0.5 * libm::sin(a),
            ));
            iso(&r, &(cell.target + rng.normal3(sigma) - r * cell.tcp))
        })
        .collect()
}

#[test]
fn four_point_sphere_recovers_exact_tcp() {
    let cell = Cell::twin();
    let mut rng = SplitMix64::new(1);
    let poses = sphere_poses(&cell, 4, &mut rng, 0.0);
    let est = four_point_sphere(&poses, 0.5).unwrap();
    assert!(est.distance_mm(&cell.tcp) < 1e-9, "{:?}", est.tcp_mm);
    assert!((est.fixed_point_mm - cell.target).norm() < 1e-9);
    assert_eq!(est.method, TcpMethod::FourPointSphere);
}

#[test]
fn four_point_sphere_covariance_matches_spread() {
    // The baseline with an operator pointing error of 0.2 mm per axis.
    let cell = Cell::twin();
    let sigma = 0.2;
    let mut errs = Vec::new();
    let mut cov = Matrix3::zeros();
    let n = 2000;
    for seed in 0..n {
        let mut rng = SplitMix64::new(seed);
        let poses = sphere_poses(&cell, 4, &mut rng, sigma);
        let est = four_point_sphere(&poses, sigma).unwrap();
        errs.push((est.tcp_mm - cell.tcp).norm_squared());
        let scale = (sigma / est.residual_sigma_mm.unwrap().max(sigma)).powi(2);
        cov += est.covariance_mm2 * scale;
    }
    let empirical = (errs.iter().sum::<f64>() / n as f64).sqrt();
    let predicted = (cov.trace() / n as f64).sqrt();
    assert!(
        (empirical / predicted - 1.0).abs() < 0.05,
        "{empirical} vs {predicted}"
    );
}

fn planar_samples(cell: &Cell, rng: &mut SplitMix64, pixel_sigma: f64) -> Vec<PlanarSample> {
    let r1 = Cell::initial_rotation(Vector3::new(0.1, 0.0, 0.2));
    let p0 = cell.target - r1 * cell.tcp;
    let mut v = Vec::new();
    for i in -2..=2 {
        for j in -2..=2 {
            let d = cell.camera.to_base(&Vector3::new(
                4.0 * i as f64,
                3.0 * j as f64 + 0.5 * i as f64,
                0.0,
            ));
            let obs = cell.observe(&r1, &(p0 + d), rng);
            let noise = Vector2::new(rng.normal(), rng.normal()) * pixel_sigma;
            v.push(PlanarSample {
                flange_mm: p0 + d,
                tip_px: obs.tip_px + noise,
            });
        }
    }
    v
}

#[test]
fn camera_base_fit_recovers_exact_rotation_and_scales() {
    let cell = Cell::twin();
    let mut rng = SplitMix64::new(2);
    let samples = planar_samples(&cell, &mut rng, 0.0);
    let fit = fit_camera_base(&samples, &BaseFitOptions::for_image(2048, 2048)).unwrap();
    assert!((fit.camera.rotation.matrix() - cell.camera.rotation.matrix()).norm() < 1e-9);
    assert!((fit.camera.alpha_mm_per_px - SCALE_MM_PER_PX).abs() < 1e-12);
    assert!((fit.camera.beta_mm_per_px - SCALE_MM_PER_PX).abs() < 1e-12);
    assert!(fit.inliers.iter().all(|k| *k));
    assert!(fit.rms_residual_mm < 1e-9 && fit.skew_deg < 1e-6);
}

#[test]
fn camera_base_fit_rejects_bad_detections() {
    let cell = Cell::twin();
    let mut rng = SplitMix64::new(3);
    let mut samples = planar_samples(&cell, &mut rng, 0.2);
    samples[3].tip_px.x += 40.0;
    samples[17].tip_px.y -= 25.0;
    let fit = fit_camera_base(&samples, &BaseFitOptions::for_image(2048, 2048)).unwrap();
    let rejected: Vec<usize> = (0..samples.len()).filter(|&i| !fit.inliers[i]).collect();
    assert_eq!(rejected, vec![3, 17]);
    let angle = (fit.camera.rotation.inverse() * cell.camera.rotation)
        .angle()
        .to_degrees();
    assert!(angle < 0.05, "rotation off by {angle} deg");
    assert!(angle < fit.rotation_bound95_deg * 3.0);
    assert!((fit.camera.alpha_mm_per_px / SCALE_MM_PER_PX - 1.0).abs() < 2e-3);
    assert!(fit.residuals_mm[3] > 0.5 && fit.residuals_mm[17] > 0.3);
}

#[test]
fn camera_base_fit_with_too_many_outliers_fails() {
    let cell = Cell::twin();
    let mut rng = SplitMix64::new(4);
    let mut samples = planar_samples(&cell, &mut rng, 0.0);
    for (k, s) in samples.iter_mut().enumerate().take(14) {
        s.tip_px.x += 30.0 * ((k * 7919) % 13) as f64 - 150.0;
        s.tip_px.y += 20.0 * ((k * 104_729) % 11) as f64 - 90.0;
    }
    let r = fit_camera_base(&samples, &BaseFitOptions::for_image(2048, 2048));
    assert!(
        matches!(r, Err(CalibError::TooManyOutliers { .. })),
        "{r:?}"
    );
}

#[test]
fn pixel_scales_from_diagonal_move() {
    let s = pixel_scales_from_move(
        2.1,
        &Vector2::new(1000.0, 1000.0),
        &Vector2::new(1100.0, 900.0),
    )
    .unwrap();
    assert!((s.x - 0.021).abs() < 1e-15 && (s.y - 0.021).abs() < 1e-15);
    assert!(pixel_scales_from_move(2.1, &Vector2::new(1.0, 1.0), &Vector2::new(1.0, 5.0)).is_err());
}

#[test]
fn kuka_three_point_base_gives_the_taught_frame() {
    let r = Rotation3::from_euler_angles(0.3, -0.2, 1.1);
    let o = Vector3::new(600.0, -20.0, 400.0);
    let p2 = o + r * Vector3::new(50.0, 0.0, 0.0);
    let p3 = o + r * Vector3::new(-10.0, 30.0, 0.0);
    let base = kuka_three_point_base(&o, &p2, &p3, 0.1).unwrap();
    assert!((base.frame.rotation.to_rotation_matrix().matrix() - r.matrix()).norm() < 1e-12);
    assert!((base.frame.translation.vector - o).norm() < 1e-12);
    assert!(matches!(
        kuka_three_point_base(&o, &o, &p3, 0.1),
        Err(CalibError::DegeneratePoints { .. })
    ));
    let p4 = o + (p2 - o) * 3.0;
    assert!(matches!(
        kuka_three_point_base(&o, &p2, &p4, 0.1),
        Err(CalibError::DegeneratePoints { .. })
    ));
    // The bound covers the spread of noisy teaching.
    let mut rng = SplitMix64::new(11);
    let n = 4000;
    let inside = (0..n)
        .filter(|_| {
            let t = kuka_three_point_base(
                &(o + rng.normal3(0.1)),
                &(p2 + rng.normal3(0.1)),
                &(p3 + rng.normal3(0.1)),
                0.1,
            )
            .unwrap();
            (t.frame.rotation.to_rotation_matrix() * r.inverse())
                .angle()
                .to_degrees()
                <= base.rotation_bound95_deg
        })
        .count();
    let frac = inside as f64 / n as f64;
    assert!(
        frac >= 0.95,
        "{frac} within the bound of {} deg",
        base.rotation_bound95_deg
    );
    assert!(base.rotation_bound95_deg < 1.0);
}

/// Views of the tool: pose 1, then pose 1 rotated 90 deg about the image vertical.
fn axis_views(cell: &Cell, axis_f: &Vector3<f64>, second_angle: f64) -> Vec<AxisView> {
    let r1 = Cell::initial_rotation(Vector3::new(0.05, -0.08, 0.4));
    let r2 = cell.rotate_cam(&r1, Vector3::y(), second_angle);
    [r1, r2]
        .iter()
        .map(|r| {
            let a = cell.camera.to_camera(&(r * axis_f));
            AxisView {
                flange: iso(r, &Vector3::new(600.0, 0.0, 700.0)),
                direction_px: Vector2::new(
                    a.x / cell.camera.alpha_mm_per_px,
                    a.y / cell.camera.beta_mm_per_px,
                ) * 37.0,
            }
        })
        .collect()
}

#[test]
fn tool_axis_from_two_views_90_degrees_apart() {
    let cell = Cell::twin();
    let axis_f = cell.tcp.normalize();
    let views = axis_views(&cell, &axis_f, FRAC_PI_2);
    let axis = tool_axis_from_views(&cell.camera, &views, &cell.tcp, 0.05).unwrap();
    assert!(
        (axis.axis_flange - axis_f).norm() < 1e-9,
        "{:?}",
        axis.axis_flange
    );
    let tool = axis.tool_frame;
    let rz = tool.rotation() * Vector3::z();
    assert!((rz - axis_f).norm() < 1e-9);
    assert!((tool.translation() - cell.tcp).norm() < 1e-12);
    assert!(axis.bound95_deg > 0.0 && axis.bound95_deg < 1.0);
    assert!((axis.bound95_mm - axis.bound95_deg.to_radians() * cell.tcp.norm()).abs() < 1e-12);
    // A tool along flange z gives the identity orientation.
    let views = axis_views(&cell, &Vector3::z(), FRAC_PI_2);
    let axis =
        tool_axis_from_views(&cell.camera, &views, &Vector3::new(0.0, 0.0, 200.0), 0.05).unwrap();
    assert!(
        axis.tool_frame.a.abs() < 1e-6
            && axis.tool_frame.b.abs() < 1e-6
            && axis.tool_frame.c.abs() < 1e-6
    );
}

#[test]
fn tool_axis_needs_independent_views() {
    let cell = Cell::twin();
    let axis_f = cell.tcp.normalize();
    let mut views = axis_views(&cell, &axis_f, FRAC_PI_2);
    views[1] = views[0];
    let r = tool_axis_from_views(&cell.camera, &views, &cell.tcp, 0.05);
    assert!(matches!(r, Err(CalibError::RankDeficient { .. })), "{r:?}");
    views[1].direction_px = Vector2::zeros();
    let r = tool_axis_from_views(&cell.camera, &views, &cell.tcp, 0.05);
    assert!(
        matches!(r, Err(CalibError::ZeroDirection { view: 1 })),
        "{r:?}"
    );
}

#[test]
fn image_vertical_angle() {
    let cell = Cell::twin();
    let a = angle_from_image_vertical_deg(&cell.camera, &Vector2::new(0.0, 10.0)).unwrap();
    assert!(a.abs() < 1e-12);
    let a = angle_from_image_vertical_deg(&cell.camera, &Vector2::new(10.0, 10.0)).unwrap();
    assert!((a - 45.0).abs() < 1e-12);
}

#[test]
fn nakagami_reproduces_tables_5_2_and_5_4() {
    // Table 5.2: sigma = 0.0717 mm, Omega printed as 0.0154, mean 0.1143.
    let acc = Nakagami::from_isotropic_sigma(0.0717).unwrap();
    assert!((acc.omega - 0.0154).abs() < 5e-5);
    let printed = Nakagami::new(1.5, 0.0154).unwrap();
    assert_eq!((printed.mean() * 1e4).round() / 1e4, 0.1143);
    assert!((acc.mean() - 0.1143).abs() < 2e-4, "{}", acc.mean());
    // Table 5.4: sigma = 0.0363 mm, Omega 0.0039, mean 0.0575.
    let prec = Nakagami::from_isotropic_sigma(0.0363).unwrap();
    assert!((prec.omega - 0.0039).abs() < 1e-4);
    assert_eq!(
        (Nakagami::new(1.5, 0.0039).unwrap().mean() * 1e4).round() / 1e4,
        0.0575
    );
    assert!((prec.mean() - 0.0575).abs() < 5e-4, "{}", prec.mean());
    // The printed variance 0.0073 is Omega (1 - Gamma(m)^2 / (m Gamma(m + 1/2)^2)),
    // the gamma ratio inverted; the Nakagami variance is 0.00233.
    let inverted = 0.0154 * (1.0 - (std::f64::consts::PI / 4.0) / 1.5);
    assert_eq!((inverted * 1e4).round() / 1e4, 0.0073);
    assert!((printed.variance() - 0.0154 * (1.0 - 4.0 / std::f64::consts::PI / 1.5)).abs() < 1e-15);
    assert!(
        (acc.variance() - 0.002_331).abs() < 2e-6,
        "{}",
        acc.variance()
    );
}

#[test]
fn nakagami_matches_sampled_distances() {
    let sigma = 0.0717;
    let nk = Nakagami::from_isotropic_sigma(sigma).unwrap();
    let mut rng = SplitMix64::new(9);
    let n = 200_000;
    let d: Vec<f64> = (0..n).map(|_| rng.normal3(sigma).norm()).collect();
    let mean = d.iter().sum::<f64>() / n as f64;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    assert!(
        (mean / nk.mean() - 1.0).abs() < 0.01,
        "{mean} vs {}",
        nk.mean()
    );
    assert!(
        (var / nk.variance() - 1.0).abs() < 0.02,
        "{var} vs {}",
        nk.variance()
    );
    let q95 = nk.quantile(0.95).unwrap();
    assert!((q95 - sigma * 7.814_727_903_251_178_f64.sqrt()).abs() < 1e-9);
    let frac = d.iter().filter(|&&x| x <= q95).count() as f64 / n as f64;
    assert!((frac - 0.95).abs() < 0.003, "{frac}");
    // pdf integrates to the cdf.
    let (mut acc, h) = (0.0, 1e-4);
    let mut x = h / 2.0;
    while x < 0.2 {
        acc += nk.pdf(x) * h;
        x += h;
    }
    assert!((acc - nk.cdf(0.2)).abs() < 1e-6);
}

#[test]
fn point_statistics_of_known_points() {
    let pts: Vec<Vector3<f64>> = (0..5)
        .map(|i| {
            let t = i as f64 - 2.0;
            Vector3::new(t, 2.0 * t, -t + 10.0)
        })
        .collect();
    let s = PointStatistics::from_points(&pts).unwrap();
    assert!((s.mean_mm - Vector3::new(0.0, 0.0, 10.0)).norm() < 1e-12);
    let sd = (10.0f64 / 4.0).sqrt();
    assert!((s.std_mm - Vector3::new(sd, 2.0 * sd, sd)).norm() < 1e-12);
    assert!(
        (s.correlation.xy - 1.0).abs() < 1e-12
            && (s.correlation.zy + 1.0).abs() < 1e-12
            && (s.correlation.xz + 1.0).abs() < 1e-12
    );
    assert!((s.max_abs_deviation_mm - Vector3::new(2.0, 4.0, 2.0)).norm() < 1e-12);
    assert!((s.max_distance_mm - 2.0 * 6f64.sqrt()).abs() < 1e-12);
    let h = s.distance_histogram(4).unwrap();
    assert_eq!(h.counts.iter().sum::<usize>(), 5);
    assert_eq!(h.counts, vec![1, 0, 2, 2]);
    assert_eq!(h.edges_mm.len(), 5);
    assert!(PointStatistics::from_points(&pts[..1]).is_err());
    assert!(
        PointStatistics::from_points(&[Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros()])
            .is_err()
    );
}

/// Stage-2-like views: the start orientation turned by +-22.5 deg about the camera's x, y and
/// z, and by both about x and y; directions as the true camera sees them, with noise.
fn stage2_views(
    cell: &Cell,
    truth: &CameraBase,
    axis_f: &Vector3<f64>,
    sigma_deg: f64,
    rng: &mut SplitMix64,
) -> Vec<AxisView> {
    let r0 = Cell::initial_rotation(Vector3::new(0.05, -0.08, 0.4));
    let a = 22.5f64.to_radians();
    let mut rs = vec![r0];
    for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
        for s in [-1.0, 1.0] {
            rs.push(cell.rotate_cam(&r0, axis, s * a));
        }
    }
    for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
        let r = cell.rotate_cam(&r0, Vector3::x(), sx * a);
        rs.push(cell.rotate_cam(&r, Vector3::y(), sy * a));
    }
    rs.iter()
        .map(|r| {
            let c = truth.to_camera(&(r * axis_f));
            let th = libm::atan2(c.x, c.y) + rng.normal() * sigma_deg.to_radians();
            AxisView {
                flange: iso(r, &Vector3::new(600.0, 0.0, 700.0)),
                direction_px: Vector2::new(
                    libm::sin(th) / truth.alpha_mm_per_px,
                    libm::cos(th) / truth.beta_mm_per_px,
                ),
            }
        })
        .collect()
}

#[test]
fn joint_axis_fit_removes_the_camera_base_rotation_and_aspect_error() {
    let cell = Cell::twin();
    let axis_f = cell.tcp.normalize();
    let mut rng = SplitMix64::new(14);
    // The camera base the procedure has: turned by ~0.3 deg and 0.4 % off in aspect.
    let mut est = cell.camera;
    est.rotation *= Rotation3::new(Vector3::new(0.004, -0.003, 0.005));
    est.alpha_mm_per_px *= 1.004;
    let views = stage2_views(&cell, &cell.camera, &axis_f, 0.003, &mut rng);
    let angle = |a: &Vector3<f64>| libm::acos(a.dot(&axis_f).clamp(-1.0, 1.0)).to_degrees();
    let linear = tool_axis_from_views(&est, &views, &cell.tcp, 0.2).unwrap();
    let joint = tool_axis_with_camera(&est, &views, &cell.tcp, 0.2, 1.0).unwrap();
    let (el, ej) = (angle(&linear.axis_flange), angle(&joint.axis.axis_flange));
    assert!(
        el > 0.2,
        "the linear axis carries the base's error: {el} deg"
    );
    assert!(ej < 0.02, "joint axis off by {ej} deg (linear {el})");
    // The correction found is the base's rotation error, undone.
    let c = joint.camera_correction_deg;
    let want = Vector3::new(-0.004, 0.003, -0.005).map(f64::to_degrees);
    assert!((c - want).norm() < 0.1, "{c:?} vs {want:?}");
    assert!(
        joint.direction_sigma_deg < 0.01,
        "{}",
        joint.direction_sigma_deg
    );
    // Its bound covers the true error; where the views hardly fix the camera, the prior on
    // its rotation (1 deg here) is what the bound carries.
    let b = joint.axis.bound95_deg;
    assert!(b >= ej && b < 0.5, "bound {b} deg, error {ej} deg");
}

#[test]
fn joint_axis_fit_needs_enough_views_and_keeps_the_linear_result_otherwise() {
    let cell = Cell::twin();
    let axis_f = cell.tcp.normalize();
    let mut rng = SplitMix64::new(15);
    let views = stage2_views(&cell, &cell.camera, &axis_f, 0.003, &mut rng);
    let few = &views[..MIN_JOINT_VIEWS - 1];
    let linear = tool_axis_from_views(&cell.camera, few, &cell.tcp, 0.2).unwrap();
    let joint = tool_axis_with_camera(&cell.camera, few, &cell.tcp, 0.2, 1.0).unwrap();
    assert_eq!(joint.axis, linear);
    assert_eq!(joint.camera_correction_deg, Vector3::zeros());
    // Bad input is refused as by the linear method.
    let r = tool_axis_with_camera(&cell.camera, &views, &cell.tcp, 0.2, 0.0);
    assert!(r.is_err(), "{r:?}");
    let mut bad = views.clone();
    bad[3].direction_px = Vector2::new(f64::NAN, 1.0);
    assert!(tool_axis_with_camera(&cell.camera, &bad, &cell.tcp, 0.2, 1.0).is_err());
}
