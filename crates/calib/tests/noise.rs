#![allow(clippy::unwrap_used, clippy::expect_used)]
//! With noise, the spread of the TCP over 10,000 seeds matches the prediction
//! of the error amplification (4.43) with pixel noise and robot repeatability.

mod common;

use std::f64::consts::{FRAC_PI_2, FRAC_PI_8, PI};

use common::{Cell, SCALE_MM_PER_PX, SplitMix64};
use nalgebra::{Matrix3, Vector2, Vector3};
use tcpcal_calib::*;

const SEEDS: u64 = 10_000;
const TOLERANCE: f64 = 0.05;
const PIXEL_SIGMA_PX: f64 = 0.25;
const ROBOT_SIGMA_MM: f64 = 0.01;

fn noisy_cell() -> Cell {
    let mut c = Cell::twin();
    c.pixel_sigma_px = PIXEL_SIGMA_PX;
    c.robot_sigma_mm = ROBOT_SIGMA_MM;
    c
}

fn noise() -> NoiseModel {
    NoiseModel::new(PIXEL_SIGMA_PX, ROBOT_SIGMA_MM).unwrap()
}

struct Spread {
    cov: Matrix3<f64>,
    within_bound: f64,
}

fn spread(errors: &[Vector3<f64>], bound: f64) -> Spread {
    let n = errors.len() as f64;
    let mean = errors.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for e in errors {
        let d = e - mean;
        cov += d * d.transpose();
    }
    Spread {
        cov: cov / (n - 1.0),
        within_bound: errors.iter().filter(|e| e.norm() <= bound).count() as f64 / n,
    }
}

fn assert_matches(name: &str, empirical: &Matrix3<f64>, predicted: &Matrix3<f64>) {
    for i in 0..3 {
        let e = empirical[(i, i)].sqrt();
        let p = predicted[(i, i)].sqrt();
        assert!(
            (e / p - 1.0).abs() < TOLERANCE,
            "{name} axis {i}: empirical sigma {e:.5} vs predicted {p:.5}"
        );
    }
    let (e, p) = (empirical.trace().sqrt(), predicted.trace().sqrt());
    eprintln!(
        "{name}: rms error empirical {e:.5} mm, predicted {p:.5} mm (ratio {:.4})",
        e / p
    );
    assert!(
        (e / p - 1.0).abs() < TOLERANCE,
        "{name} rms: {e:.5} vs {p:.5}"
    );
}

fn run_analytic(az: f64, ax: f64, ay: Option<f64>) {
    let cell = noisy_cell();
    let r1 = Cell::initial_rotation(Vector3::new(0.1, -0.05, 0.3));
    let angles = RotationAngles {
        alpha_z_deg: az.to_degrees(),
        alpha_x_deg: ax.to_degrees(),
        alpha_y_deg: ay.map(f64::to_degrees),
    };
    let prediction = predict_analytic_error(
        &angles,
        Vector2::new(SCALE_MM_PER_PX, SCALE_MM_PER_PX),
        &noise(),
    )
    .unwrap();
    let r1pi = cell.camera.rotation.inverse() * r1;
    let predicted = prediction.covariance_in_flange(&r1pi);
    let mut errors = Vec::with_capacity(SEEDS as usize);
    let mut est_cov = None;
    for seed in 0..SEEDS {
        let mut rng = SplitMix64::new(seed);
        let set = cell.analytic_set(&r1, az, ax, ay, &mut rng);
        let est = analytic_tcp(&cell.camera, &set, &noise()).unwrap();
        errors.push(est.tcp_mm - cell.tcp);
        est_cov.get_or_insert(est.covariance_mm2);
    }
    let s = spread(&errors, prediction.bound95_mm);
    let name = format!("analytic az {az:.3} ax {ax:.3} ay {ay:?}");
    assert_matches(&name, &s.cov, &predicted);
    if ay.is_none() {
        // With one redundant equation the estimate's own covariance is the model's.
        assert!((est_cov.unwrap() - predicted).norm() < 1e-12 * predicted.norm().max(1.0));
    }
    assert!(
        s.within_bound >= 0.95,
        "{name}: only {:.3} within the 95 % bound",
        s.within_bound
    );
}

#[test]
fn analytic_spread_matches_prediction_thesis_angles() {
    run_analytic(FRAC_PI_8, FRAC_PI_8, None);
}

#[test]
fn analytic_spread_matches_prediction_optimal_angles_with_y_step() {
    run_analytic(PI, FRAC_PI_2, Some(PI));
}

#[test]
fn image_plane_least_squares_spread_matches_its_covariance() {
    let cell = noisy_cell();
    let tilts = [
        Vector3::new(0.1, -0.05, 0.3),
        Vector3::new(-0.2, 0.1, 0.0),
        Vector3::new(0.05, 0.25, -0.3),
    ];
    let mut errors = Vec::with_capacity(SEEDS as usize);
    let mut model_cov = Matrix3::zeros();
    for seed in 0..SEEDS {
        let mut rng = SplitMix64::new(seed);
        let mut obs = Vec::new();
        for t in &tilts {
            let set = cell.analytic_set(
                &Cell::initial_rotation(*t),
                FRAC_PI_8,
                FRAC_PI_8,
                None,
                &mut rng,
            );
            obs.extend([set.initial, set.z_rotated, set.x_rotated]);
        }
        let est = solve_image_plane(&cell.camera, &obs, &noise()).unwrap();
        errors.push(est.tcp_mm - cell.tcp);
        // dof = 13 >= 3: the estimate may raise sigma from residuals; use the
        // model part for the comparison (unit-weight sigma = model sigma).
        let scale =
            (est.model_sigma_mm / est.residual_sigma_mm.unwrap().max(est.model_sigma_mm)).powi(2);
        model_cov += est.covariance_mm2 * scale;
    }
    model_cov /= SEEDS as f64;
    let s = spread(&errors, f64::INFINITY);
    assert_matches("image-plane LS", &s.cov, &model_cov);
}

#[test]
fn fixed_point_least_squares_spread_matches_its_covariance() {
    let cell = Cell::twin();
    let sigma = 0.02;
    let mut errors = Vec::with_capacity(SEEDS as usize);
    let mut model_cov = None;
    for seed in 0..SEEDS {
        let mut rng = SplitMix64::new(seed);
        let poses: Vec<FlangePose> = (0..6)
            .map(|i| {
                let r = Cell::fixed_point_rotation(i);
                // The tip misses the common point by N(0, sigma^2) per axis.
                common::iso(&r, &(cell.target + rng.normal3(sigma) - r * cell.tcp))
            })
            .collect();
        let est = solve_fixed_point(&poses, sigma).unwrap();
        errors.push(est.tcp_mm - cell.tcp);
        let scale = (sigma / est.residual_sigma_mm.unwrap().max(sigma)).powi(2);
        model_cov.get_or_insert(est.covariance_mm2 * scale);
    }
    let s = spread(&errors, f64::INFINITY);
    assert_matches("fixed-point LS", &s.cov, &model_cov.unwrap());
}

#[test]
fn residuals_raise_an_optimistic_noise_model() {
    // The tip really strays by 0.05 mm, the model claims 0.001 mm: the
    // covariance must follow the residuals, not the model.
    let cell = Cell::twin();
    let (true_sigma, model_sigma) = (0.05, 0.001);
    let mut ratio_sum = 0.0;
    let n = 500;
    let mut errors = Vec::new();
    let mut cov_sum = Matrix3::zeros();
    for seed in 0..n {
        let mut rng = SplitMix64::new(seed);
        let poses: Vec<FlangePose> = (0..8)
            .map(|i| {
                let r = Cell::fixed_point_rotation(i);
                common::iso(&r, &(cell.target + rng.normal3(true_sigma) - r * cell.tcp))
            })
            .collect();
        let est = solve_fixed_point(&poses, model_sigma).unwrap();
        ratio_sum += est.residual_sigma_mm.unwrap() / true_sigma;
        errors.push(est.tcp_mm - cell.tcp);
        cov_sum += est.covariance_mm2;
    }
    let mean_ratio = ratio_sum / n as f64;
    assert!(
        (mean_ratio - 1.0).abs() < 0.1,
        "residual sigma / true sigma = {mean_ratio}"
    );
    let s = spread(&errors, f64::INFINITY);
    let (e, p) = (s.cov.trace().sqrt(), (cov_sum.trace() / n as f64).sqrt());
    assert!((e / p - 1.0).abs() < 0.15, "spread {e} vs reported {p}");
}
