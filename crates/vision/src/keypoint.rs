//! Key point detection (thesis 3.3): tool direction from the skeleton's largest Hough line
//! (3.3.1.2), TCP localisation as the extreme tool point along it (3.3.2, equation 3.10) and
//! TCP optimisation by the mean of the surrounding points (3.3.3, equation 3.11).

use crate::hough::{HoughLine, hough_lines};
use crate::mask::Mask;

/// Thesis 3.3.1.2: the tool direction is the strongest Hough line of the skeleton. Returns
/// the line (its direction `theta' = theta + 90 deg` is the tool axis, up to sign).
pub fn tool_direction(skeleton: &Mask) -> Option<HoughLine> {
    let pts: Vec<(f64, f64)> = skeleton
        .points()
        .into_iter()
        .map(|(i, j)| (i as f64 + 0.5, j as f64 + 0.5))
        .collect();
    hough_lines(&pts).strongest()
}

/// Equation 3.10: coordinates of `p` in the frame rotated by `angle_rad` (x' along the
/// direction `(cos a, sin a)`), about `origin`.
pub fn rotate_into(p: (f64, f64), origin: (f64, f64), angle_rad: f64) -> (f64, f64) {
    let (c, s) = (libm::cos(angle_rad), libm::sin(angle_rad));
    let (x, y) = (p.0 - origin.0, p.1 - origin.1);
    (c * x + s * y, -s * x + c * y)
}

/// Inverse of [`rotate_into`].
pub fn rotate_out(q: (f64, f64), origin: (f64, f64), angle_rad: f64) -> (f64, f64) {
    let (c, s) = (libm::cos(angle_rad), libm::sin(angle_rad));
    (origin.0 + c * q.0 - s * q.1, origin.1 + s * q.0 + c * q.1)
}

/// Thesis 3.3.2: the tool point with the largest coordinate x' along `direction_rad`
/// (the direction pointing to the tip). Returns `(x'_ext, index of that point)`.
pub fn localize_tip(
    points: &[(f64, f64)],
    origin: (f64, f64),
    direction_rad: f64,
) -> Option<(f64, usize)> {
    let mut best: Option<(f64, usize)> = None;
    for (k, &p) in points.iter().enumerate() {
        let x = rotate_into(p, origin, direction_rad).0;
        if best.is_none_or(|b| x > b.0) {
            best = Some((x, k));
        }
    }
    best
}

/// Thesis 3.3.3, equation 3.11: among the points with `|x' - x'_ext| < k`, the mean y';
/// the TCP is `(x'_ext, y'_mean)` rotated back into image coordinates.
pub fn optimise_tip(
    points: &[(f64, f64)],
    origin: (f64, f64),
    direction_rad: f64,
    k: f64,
) -> Option<(f64, f64)> {
    let (x_ext, _) = localize_tip(points, origin, direction_rad)?;
    let (mut sum, mut n) = (0.0, 0usize);
    for &p in points {
        let q = rotate_into(p, origin, direction_rad);
        if (q.0 - x_ext).abs() < k {
            sum += q.1;
            n += 1;
        }
    }
    (n > 0).then(|| rotate_out((x_ext, sum / n as f64), origin, direction_rad))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_round_trips() {
        let p = (3.0, -7.5);
        let q = rotate_into(p, (1.0, 2.0), 0.7);
        let r = rotate_out(q, (1.0, 2.0), 0.7);
        assert!((r.0 - p.0).abs() < 1e-12 && (r.1 - p.1).abs() < 1e-12);
    }

    #[test]
    fn extreme_and_mean_of_a_flat_end() {
        // A horizontal bar pointing +x with a flat end at x = 20: many extreme points.
        let pts: Vec<(f64, f64)> = (0..=20)
            .flat_map(|x| (0..=6).map(move |y| (x as f64, y as f64)))
            .collect();
        let (x, _) = localize_tip(&pts, (0.0, 0.0), 0.0).expect("points");
        assert_eq!(x, 20.0);
        let tip = optimise_tip(&pts, (0.0, 0.0), 0.0, 1.0).expect("points");
        assert!((tip.0 - 20.0).abs() < 1e-12 && (tip.1 - 3.0).abs() < 1e-12);
        // pointing -x: the other end
        let tip = optimise_tip(&pts, (0.0, 0.0), std::f64::consts::PI, 1.0).expect("points");
        assert!(tip.0.abs() < 1e-9 && (tip.1 - 3.0).abs() < 1e-9);
    }

    #[test]
    fn skeleton_direction_of_a_diagonal_bar() {
        let m = Mask::from_fn(60, 60, |i, j| {
            (i as i64 - j as i64).abs() <= 3 && i > 5 && i < 55
        });
        let s = crate::thinning::thin(&m);
        let l = tool_direction(&s).expect("line");
        assert!((l.line_direction_deg() - 45.0).abs() <= 2.0, "{l:?}");
    }
}
