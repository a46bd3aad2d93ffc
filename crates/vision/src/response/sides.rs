//! The straight sides of the outline, each one line through all of its points.
//!
//! A crossing located between two pixels is off by an error that repeats with its
//! sub-pixel phase (most through a clipping or gamma response, whose grey levels are not
//! linear in the light between the pixels). A line fitted to a point's near neighbours
//! follows that error where a side runs close to the pixel grid (the phase changes slowly
//! along it), and the profile's distances inherit it: every sample of a point is displaced
//! alike, the profile's foot and middle bend, and a wrong response fits it best. One line
//! through the whole side averages the phases out; each point is taken on it.

/// Points of one side have normals within this of the side's, rad (about 2 deg).
const SIDE_ANGLE_RAD: f64 = 0.035;
/// ... and lie within this of its line, px.
const SIDE_OFFSET_PX: f64 = 0.5;
/// Fewest points of a side.
const MIN_SIDE_POINTS: usize = 8;
/// A side spans at least this along its line, px.
const MIN_SIDE_SPAN_PX: f64 = 12.0;
/// A side's points scatter about its line by at most this (rms), px: more is a curve.
const MAX_SIDE_RMS_PX: f64 = 0.15;
/// A side whose pixel phase drifts by less than this along it (px: its span times the sine
/// of its angle to the nearer pixel axis) runs along the grid: all its crossings share one
/// phase error, which its line keeps.
const MIN_PHASE_DRIFT_PX: f64 = 1.0;
/// Refits of a side's line (each regathers its points around the last one).
const SIDE_PASSES: usize = 3;

/// A point on an edge and its unit normal (towards the background).
pub(crate) type Oriented = ((f64, f64), (f64, f64));

/// The points with those on a straight side moved onto the side's line (and given its
/// normal); the others as they are. Sides along the pixel grid are left out when the rest
/// are at least as many: their lines are off by their one phase's crossing error, and
/// their samples, all at the same phase, cannot show it.
pub(crate) fn on_sides(points: &[Oriented]) -> Vec<Oriented> {
    let mut out = points.to_vec();
    let mut taken = vec![false; points.len()];
    let mut locked = vec![false; points.len()];
    for seed in 0..points.len() {
        if taken[seed] {
            continue;
        }
        let Some((members, line)) = side_of(points, &taken, points[seed]) else {
            continue;
        };
        let drift = span(points, &members, line) * line.1.0.abs().min(line.1.1.abs());
        for &k in &members {
            taken[k] = true;
            locked[k] = drift < MIN_PHASE_DRIFT_PX;
            let (c, n) = line;
            let p = points[k].0;
            let d = (p.0 - c.0) * n.0 + (p.1 - c.1) * n.1;
            out[k] = ((p.0 - d * n.0, p.1 - d * n.1), n);
        }
    }
    let n_locked = locked.iter().filter(|&&l| l).count();
    if 2 * n_locked > points.len() {
        return out;
    }
    out.into_iter()
        .zip(locked)
        .filter_map(|(o, l)| (!l).then_some(o))
        .collect()
}

/// Length of the members' spread along `line`, px.
fn span(points: &[Oriented], members: &[usize], (c, n): Oriented) -> f64 {
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for &k in members {
        let p = points[k].0;
        let s = (p.1 - c.1) * n.0 - (p.0 - c.0) * n.1;
        lo = lo.min(s);
        hi = hi.max(s);
    }
    (hi - lo).max(0.0)
}

/// The untaken points on the line of `seed`, and that line (a point on it and its normal),
/// when they make a straight side.
fn side_of(points: &[Oriented], taken: &[bool], seed: Oriented) -> Option<(Vec<usize>, Oriented)> {
    let mut line = seed;
    let mut members = Vec::new();
    let cos_tol = libm::cos(SIDE_ANGLE_RAD);
    for _ in 0..SIDE_PASSES {
        let (c, n) = line;
        members = (0..points.len())
            .filter(|&k| {
                let (p, m) = points[k];
                let d = (p.0 - c.0) * n.0 + (p.1 - c.1) * n.1;
                !taken[k] && m.0 * n.0 + m.1 * n.1 > cos_tol && d.abs() < SIDE_OFFSET_PX
            })
            .collect();
        if members.len() < MIN_SIDE_POINTS {
            return None;
        }
        line = fit_line(points, &members, n)?;
    }
    let (c, n) = line;
    let ss: f64 = members
        .iter()
        .map(|&k| ((points[k].0.0 - c.0) * n.0 + (points[k].0.1 - c.1) * n.1).powi(2))
        .sum();
    let rms = (ss / members.len() as f64).sqrt();
    (span(points, &members, line) >= MIN_SIDE_SPAN_PX && rms <= MAX_SIDE_RMS_PX)
        .then_some((members, line))
}

/// The total-least-squares line through the `members`: their centroid and the normal
/// (turned to agree with `towards`).
fn fit_line(points: &[Oriented], members: &[usize], towards: (f64, f64)) -> Option<Oriented> {
    let n = members.len() as f64;
    let (mut mx, mut my) = (0.0, 0.0);
    for &k in members {
        mx += points[k].0.0;
        my += points[k].0.1;
    }
    let c = (mx / n, my / n);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for &k in members {
        let (dx, dy) = (points[k].0.0 - c.0, points[k].0.1 - c.1);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    // The direction of most spread is the line's; its normal is at a right angle.
    let angle = 0.5 * libm::atan2(2.0 * sxy, sxx - syy);
    let mut normal = (-libm::sin(angle), libm::cos(angle));
    if normal.0 * towards.0 + normal.1 * towards.1 < 0.0 {
        normal = (-normal.0, -normal.1);
    }
    (normal.0.is_finite() && normal.1.is_finite()).then_some((c, normal))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_straight_side_is_one_line_and_a_curve_is_left_alone() {
        // A side along y = 10.3 + 0.02 x with a phase-locked wobble, normals towards +y.
        let mut pts: Vec<Oriented> = (0..40)
            .map(|k| {
                let x = k as f64;
                let wobble = 0.08 * libm::sin(2.0 * std::f64::consts::PI * (0.02 * x * 7.0));
                ((x, 10.3 + 0.02 * x + wobble), (0.0, 1.0))
            })
            .collect();
        // An arc of radius 30 about (100, 100).
        pts.extend((0..30).map(|k| {
            let a = 0.05 * k as f64;
            let (c, s) = (libm::cos(a), libm::sin(a));
            ((100.0 + 30.0 * c, 100.0 + 30.0 * s), (c, s))
        }));
        let out = on_sides(&pts);
        for &(p, n) in &out[..40] {
            assert!((p.1 - 10.3 - 0.02 * p.0).abs() < 0.02, "{p:?}");
            assert!((n.0 + 0.02).abs() < 0.01 && n.1 > 0.99, "{n:?}");
        }
        assert_eq!(&out[40..], &pts[40..]);
    }
}
