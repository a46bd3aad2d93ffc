//! What a second-stage rotation would teach (issue 29): the image-plane least squares
//! (4.17-4.18 generalised, `tcpcal_calib::solve_image_plane`) has rows that depend only on
//! the flange rotation of each view (`R_pi^T R_i` and the fixed point's image-plane offset),
//! so the covariance of the TCP after one more view is known before the robot moves. The
//! procedure predicts it for every rotation the motion check allows and takes the one that
//! shrinks the 95 % bound most.

use nalgebra::{Matrix3, Rotation3, SMatrix, SymmetricEigen, Vector3};
use tcpcal_calib::{CameraBase, NoiseModel};

/// Unknowns of the image-plane least squares: the TCP (3) and the fixed point across the
/// optical axis (2).
type Info = SMatrix<f64, 5, 5>;

/// chi-square of 3 degrees of freedom at 95 %: the 95 % bound is the radius of the sphere
/// enclosing the ellipsoid, `sqrt(7.815 * largest eigenvalue)` (as `TcpEstimate::bound95_mm`).
const CHI2_3_95: f64 = 7.814_727_903_251_178;
/// A ridge on the information (1 / mm^2 per unit weight) so that a prediction from fewer
/// views than unknowns stays finite: far below what one view adds (about 1).
const RIDGE: f64 = 1e-6;

/// The information of the image-plane least squares from the views at flange rotations
/// `rotations`, in units of the noise model's per-coordinate variance.
pub(super) fn information<'a>(
    camera: &CameraBase,
    noise: &NoiseModel,
    rotations: impl IntoIterator<Item = &'a Rotation3<f64>>,
) -> Info {
    let rt = camera.rotation.inverse();
    let (sx, sy) = (
        noise.image_plane_sigma_mm(camera.alpha_mm_per_px),
        noise.image_plane_sigma_mm(camera.beta_mm_per_px),
    );
    let sref = sx.max(sy);
    let w = [weight(sref, sx), weight(sref, sy)];
    let mut m = Info::zeros();
    for r in rotations {
        let q = (rt * r).into_inner();
        for (k, wk) in w.iter().enumerate() {
            let mut row = SMatrix::<f64, 5, 1>::zeros();
            for j in 0..3 {
                row[j] = wk * q[(k, j)];
            }
            row[3 + k] = -wk;
            m += row * row.transpose();
        }
    }
    m
}

fn weight(sref: f64, s: f64) -> f64 {
    if s > 0.0 { sref / s } else { 1.0 }
}

/// The TCP's covariance (flange frame, mm^2) the information `m` gives with the noise
/// model's sigma; `None` when it cannot be inverted.
pub(super) fn tcp_covariance(
    camera: &CameraBase,
    noise: &NoiseModel,
    m: &Info,
) -> Option<Matrix3<f64>> {
    let sref = noise
        .image_plane_sigma_mm(camera.alpha_mm_per_px)
        .max(noise.image_plane_sigma_mm(camera.beta_mm_per_px));
    let inv = (m + Info::identity() * RIDGE).try_inverse()?;
    let cov: Matrix3<f64> = inv.fixed_view::<3, 3>(0, 0).into_owned() * (sref * sref);
    cov.iter().all(|v| v.is_finite()).then_some(cov)
}

/// The 95 % bound (mm) of a TCP covariance and the direction of its largest axis.
pub(super) fn bound95(cov: &Matrix3<f64>) -> (f64, Vector3<f64>) {
    let eig = SymmetricEigen::new((cov + cov.transpose()) * 0.5);
    let (k, lmax) = eig
        .eigenvalues
        .iter()
        .copied()
        .enumerate()
        .fold((0, f64::MIN), |a, (i, v)| if v > a.1 { (i, v) } else { a });
    let dir = eig.eigenvectors.column(k).into_owned();
    ((CHI2_3_95 * lmax.max(0.0)).sqrt(), dir)
}

/// Words for where the bound is largest: along the optical axis or across it, from the
/// direction `dir_flange` (flange frame) of its largest axis at flange rotation `r`.
pub(super) fn largest_bound_words(
    camera: &CameraBase,
    r: &Rotation3<f64>,
    dir_flange: &Vector3<f64>,
) -> &'static str {
    let d = camera.rotation.inverse() * (r * dir_flange);
    if d.z.abs() >= d.x.abs().max(d.y.abs()) {
        "the bound along the optical axis is the largest"
    } else if d.x.abs() >= d.y.abs() {
        "the bound across the optical axis (image u) is the largest"
    } else {
        "the bound across the optical axis (image v) is the largest"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Unit, Vector2};

    fn camera() -> CameraBase {
        CameraBase::new(Rotation3::identity(), 0.02, 0.02, Vector2::zeros()).unwrap()
    }

    fn turn(axis: Vector3<f64>, deg: f64) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Unit::new_normalize(axis), deg.to_radians())
    }

    #[test]
    fn a_turn_about_an_image_axis_teaches_the_depth_a_turn_about_the_optical_axis_does_not() {
        let (c, n) = (camera(), NoiseModel::default());
        let views = [
            Rotation3::identity(),
            turn(Vector3::z(), 30.0),
            turn(Vector3::z(), -30.0),
        ];
        let m = information(&c, &n, &views);
        let (before, dir) = bound95(&tcp_covariance(&c, &n, &m).unwrap());
        // Only turns about the optical axis: the depth (flange z here) is unknown.
        assert!(dir.z.abs() > 0.99, "{dir:?}");
        assert_eq!(
            largest_bound_words(&c, &Rotation3::identity(), &dir),
            "the bound along the optical axis is the largest"
        );
        let gain = |r: Rotation3<f64>| {
            let m2 = m + information(&c, &n, &[r]);
            bound95(&tcp_covariance(&c, &n, &m2).unwrap()).0
        };
        let about_x = gain(turn(Vector3::x(), 30.0));
        let about_z = gain(turn(Vector3::z(), 15.0));
        assert!(about_x < 0.1 * before, "{before} -> {about_x}");
        assert!(about_z > 0.5 * before, "{before} -> {about_z}");
        // A wider turn about x teaches more.
        assert!(gain(turn(Vector3::x(), 45.0)) < about_x);
    }
}
