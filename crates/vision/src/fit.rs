//! Robust least-squares fits used by the sub-pixel refinement: straight lines (orthogonal
//! regression) and circles (algebraic fit refined geometrically), each with outlier trimming.

/// Rounds of outlier trimming after the first fit.
const TRIM_ROUNDS: usize = 3;
/// Residuals beyond this many robust standard deviations are dropped.
const TRIM_SIGMAS: f64 = 3.0;
/// Floor of the trimming threshold, pixels (so noise-free data keeps all points).
const TRIM_FLOOR_PX: f64 = 0.15;

/// A fitted straight line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// A point on the line (the centroid of the inliers).
    pub point: (f64, f64),
    /// Unit direction.
    pub dir: (f64, f64),
    /// RMS orthogonal residual of the inliers, pixels.
    pub rms: f64,
    /// Number of inliers.
    pub inliers: usize,
    /// Extent of the inliers along the line, pixels.
    pub span: f64,
    /// Sum of the squared positions of the inliers along the line about `point`, px^2 (for
    /// the line's covariance: the angle's variance is residual variance / this).
    pub sxx: f64,
}

impl Line {
    /// Variance of the line's normal offset at the foot of `p`, for residual variance `var`
    /// per point and `corr` points per independent sample: var (1/n + a^2 / Sxx) * corr.
    pub fn offset_variance(&self, p: (f64, f64), var: f64, corr: f64) -> f64 {
        let a = (p.0 - self.point.0) * self.dir.0 + (p.1 - self.point.1) * self.dir.1;
        let n = self.inliers.max(1) as f64;
        var * corr * (1.0 / n + a * a / self.sxx.max(1e-9))
    }

    /// Signed orthogonal distance of `p` (positive to the left of `dir`, y-down frame:
    /// along `(-dir.1, dir.0)`).
    pub fn distance(&self, p: (f64, f64)) -> f64 {
        (p.0 - self.point.0) * -self.dir.1 + (p.1 - self.point.1) * self.dir.0
    }

    /// Intersection with another line, `None` when (nearly) parallel.
    pub fn intersect(&self, o: &Line) -> Option<(f64, f64)> {
        let det = self.dir.0 * o.dir.1 - self.dir.1 * o.dir.0;
        if det.abs() < 1e-9 {
            return None;
        }
        let (dx, dy) = (o.point.0 - self.point.0, o.point.1 - self.point.1);
        let t = (dx * o.dir.1 - dy * o.dir.0) / det;
        Some((self.point.0 + t * self.dir.0, self.point.1 + t * self.dir.1))
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Mean of the points (the caller ensures there is at least one).
fn centroid(pts: &[(f64, f64)]) -> (f64, f64) {
    let (mut mx, mut my) = (0.0, 0.0);
    for p in pts {
        mx += p.0;
        my += p.1;
    }
    let n = pts.len() as f64;
    (mx / n, my / n)
}

fn line_once(pts: &[(f64, f64)]) -> Option<Line> {
    let n = pts.len();
    if n < 2 {
        return None;
    }
    let (mx, my) = centroid(pts);
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (x, y) = (p.0 - mx, p.1 - my);
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
    }
    let ang = 0.5 * libm::atan2(2.0 * sxy, sxx - syy);
    Some(line_along(pts, (mx, my), (libm::cos(ang), libm::sin(ang))))
}

/// The line through `pts` with the unit direction `dir` (a front known to lie square to an
/// axis), through their centroid; `None` for fewer than two points.
pub(crate) fn line_with_dir(pts: &[(f64, f64)], dir: (f64, f64)) -> Option<Line> {
    (pts.len() >= 2).then(|| line_along(pts, centroid(pts), dir))
}

/// The line through the centroid `(mx, my)` of `pts` along the unit `dir`, with its
/// residuals, span and spread along it.
fn line_along(pts: &[(f64, f64)], (mx, my): (f64, f64), dir: (f64, f64)) -> Line {
    let n = pts.len();
    let mut lo = f64::MAX;
    let mut hi = f64::MIN;
    let mut ss = 0.0;
    for p in pts {
        let (x, y) = (p.0 - mx, p.1 - my);
        let along = x * dir.0 + y * dir.1;
        let d = -x * dir.1 + y * dir.0;
        lo = lo.min(along);
        hi = hi.max(along);
        ss += d * d;
    }
    let mut sxx = 0.0;
    for p in pts {
        let along = (p.0 - mx) * dir.0 + (p.1 - my) * dir.1;
        sxx += along * along;
    }
    Line {
        point: (mx, my),
        dir,
        rms: (ss / n as f64).sqrt(),
        inliers: n,
        span: hi - lo,
        sxx,
    }
}

/// Orthogonal-regression line through `pts`, with iterative trimming of outliers.
pub fn fit_line(pts: &[(f64, f64)]) -> Option<Line> {
    let mut cur: Vec<(f64, f64)> = pts.to_vec();
    let mut line = line_once(&cur)?;
    for _ in 0..TRIM_ROUNDS {
        let mut res: Vec<f64> = pts.iter().map(|&p| line.distance(p).abs()).collect();
        let thr = (TRIM_SIGMAS * 1.4826 * median(&mut res)).max(TRIM_FLOOR_PX);
        let next: Vec<(f64, f64)> = pts
            .iter()
            .copied()
            .filter(|&p| line.distance(p).abs() <= thr)
            .collect();
        if next.len() < 2 || next.len() == cur.len() {
            break;
        }
        cur = next;
        line = line_once(&cur)?;
    }
    Some(line)
}

/// A fitted circle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// Centre.
    pub center: (f64, f64),
    /// Radius, pixels.
    pub radius: f64,
    /// RMS radial residual of the inliers, pixels.
    pub rms: f64,
    /// Number of inliers.
    pub inliers: usize,
    /// Inverse of the Gauss-Newton normal matrix of (centre u, centre v, radius): times the
    /// residual variance it is the covariance of the fit.
    pub inv_normal: [[f64; 3]; 3],
}

pub(crate) fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    if d.abs() < 1e-12 {
        return None;
    }
    let mut out = [0.0; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let mut m = a;
        for r in 0..3 {
            m[r][k] = b[r];
        }
        *o = det(m) / d;
    }
    Some(out)
}

fn circle_once(pts: &[(f64, f64)]) -> Option<Circle> {
    let n = pts.len();
    if n < 3 {
        return None;
    }
    // Centre the data for conditioning.
    let (mx, my) = centroid(pts);
    // Kasa: x^2 + y^2 + D x + E y + F = 0.
    let mut a = [[0.0; 3]; 3];
    let mut b = [0.0; 3];
    for p in pts {
        let (x, y) = (p.0 - mx, p.1 - my);
        let z = x * x + y * y;
        let row = [x, y, 1.0];
        for r in 0..3 {
            for c in 0..3 {
                a[r][c] += row[r] * row[c];
            }
            b[r] -= row[r] * z;
        }
    }
    let s = solve3(a, b)?;
    let (mut cx, mut cy) = (-0.5 * s[0], -0.5 * s[1]);
    let mut r = (cx * cx + cy * cy - s[2]).max(0.0).sqrt();
    // Gauss-Newton on the geometric distance.
    for _ in 0..10 {
        let mut jtj = [[0.0; 3]; 3];
        let mut jtr = [0.0; 3];
        for p in pts {
            let (dx, dy) = (p.0 - mx - cx, p.1 - my - cy);
            let di = (dx * dx + dy * dy).sqrt().max(1e-12);
            let res = di - r;
            let j = [-dx / di, -dy / di, -1.0];
            for rr in 0..3 {
                for cc in 0..3 {
                    jtj[rr][cc] += j[rr] * j[cc];
                }
                jtr[rr] -= j[rr] * res;
            }
        }
        let Some(step) = solve3(jtj, jtr) else { break };
        cx += step[0];
        cy += step[1];
        r += step[2];
        if step.iter().all(|v| v.abs() < 1e-10) {
            break;
        }
    }
    let mut ss = 0.0;
    let mut jtj = [[0.0; 3]; 3];
    for p in pts {
        let (dx, dy) = (p.0 - mx - cx, p.1 - my - cy);
        let di = (dx * dx + dy * dy).sqrt().max(1e-12);
        let d = di - r;
        ss += d * d;
        let j = [-dx / di, -dy / di, -1.0];
        for rr in 0..3 {
            for cc in 0..3 {
                jtj[rr][cc] += j[rr] * j[cc];
            }
        }
    }
    let mut inv_normal = [[0.0; 3]; 3];
    for (k, col) in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        .into_iter()
        .enumerate()
    {
        let x = solve3(jtj, col).unwrap_or([f64::INFINITY; 3]);
        for r in 0..3 {
            inv_normal[r][k] = x[r];
        }
    }
    Some(Circle {
        center: (cx + mx, cy + my),
        radius: r,
        rms: (ss / n as f64).sqrt(),
        inliers: n,
        inv_normal,
    })
}

/// Circle through `pts` (algebraic fit, refined geometrically), with outlier trimming.
pub fn fit_circle(pts: &[(f64, f64)]) -> Option<Circle> {
    let mut c = circle_once(pts)?;
    let mut used = pts.len();
    for _ in 0..TRIM_ROUNDS {
        let dist = |p: &(f64, f64)| {
            (((p.0 - c.center.0).powi(2) + (p.1 - c.center.1).powi(2)).sqrt() - c.radius).abs()
        };
        let mut res: Vec<f64> = pts.iter().map(dist).collect();
        let thr = (TRIM_SIGMAS * 1.4826 * median(&mut res)).max(TRIM_FLOOR_PX);
        let next: Vec<(f64, f64)> = pts.iter().copied().filter(|p| dist(p) <= thr).collect();
        if next.len() < 3 || next.len() == used {
            break;
        }
        used = next.len();
        c = circle_once(&next)?;
    }
    Some(c)
}

/// Median of a copy of `v` (0 for an empty slice).
pub fn median_of(v: &[f64]) -> f64 {
    let mut w = v.to_vec();
    median(&mut w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_fit_ignores_an_outlier() {
        let mut pts: Vec<(f64, f64)> = (0..20).map(|k| (k as f64, 0.5 * k as f64 + 1.0)).collect();
        pts.push((5.0, 30.0));
        let l = fit_line(&pts).expect("line");
        assert_eq!(l.inliers, 20);
        assert!(l.rms < 1e-9);
        assert!((l.dir.1 / l.dir.0 - 0.5).abs() < 1e-9);
        let v = Line {
            point: (3.0, 0.0),
            dir: (0.0, 1.0),
            rms: 0.0,
            inliers: 2,
            span: 1.0,
            sxx: 1.0,
        };
        let p = l.intersect(&v).expect("crossing");
        assert!((p.0 - 3.0).abs() < 1e-9 && (p.1 - 2.5).abs() < 1e-9);
    }

    #[test]
    fn circle_fit_on_an_arc() {
        let pts: Vec<(f64, f64)> = (0..30)
            .map(|k| {
                let a = -1.2 + 2.4 * k as f64 / 29.0;
                (10.0 + 7.0 * libm::cos(a), -4.0 + 7.0 * libm::sin(a))
            })
            .collect();
        let c = fit_circle(&pts).expect("circle");
        assert!((c.center.0 - 10.0).abs() < 1e-6 && (c.center.1 + 4.0).abs() < 1e-6);
        assert!((c.radius - 7.0).abs() < 1e-6);
    }
}
