//! Hough transform for straight lines (thesis 3.2.6, algorithm 3.3).

/// Number of orientation bins over 180 deg (1 deg steps as in the thesis).
pub const THETA_BINS: usize = 180;

/// A line `r = (x - cx) cos(theta) + (y - cy) sin(theta)` about the accumulator centre
/// `(cx, cy)`; `theta` is the direction of the line's normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoughLine {
    /// Normal direction, degrees in `[0, 180)`.
    pub theta_deg: f64,
    /// Signed distance from the centre, pixels.
    pub r: f64,
    /// Number of points voting for the line.
    pub votes: u32,
}

impl HoughLine {
    /// Direction of the line itself (theta' = theta + 90 deg), degrees in `[0, 180)`.
    pub fn line_direction_deg(&self) -> f64 {
        (self.theta_deg + 90.0) % 180.0
    }
}

/// Accumulation matrix M(r, theta) of algorithm 3.3.
#[derive(Debug, Clone, PartialEq)]
pub struct HoughAccumulator {
    /// Centre `(cx, cy)` about which distances are measured.
    pub center: (f64, f64),
    /// Largest |r| represented, pixels; r bins are 1 px wide.
    pub r_max: usize,
    /// Votes, `theta * (2 r_max + 1) + (r + r_max)`.
    pub votes: Vec<u32>,
}

impl HoughAccumulator {
    fn r_bins(&self) -> usize {
        2 * self.r_max + 1
    }

    /// Votes of bin `(theta_index, r_index)`.
    pub fn at(&self, t: usize, r: usize) -> u32 {
        self.votes[t * self.r_bins() + r]
    }

    fn line(&self, t: usize, r: usize) -> HoughLine {
        HoughLine {
            theta_deg: t as f64 * 180.0 / THETA_BINS as f64,
            r: r as f64 - self.r_max as f64,
            votes: self.at(t, r),
        }
    }

    /// The absolute maximum of the accumulator (thesis 3.3.1.2), `None` when empty.
    pub fn strongest(&self) -> Option<HoughLine> {
        let (k, &v) = self
            .votes
            .iter()
            .enumerate()
            .max_by_key(|&(k, &v)| (v, std::cmp::Reverse(k)))?;
        (v > 0).then(|| self.line(k / self.r_bins(), k % self.r_bins()))
    }

    /// Steps 4-5: local maxima (3 x 3, theta wrapping) with at least `n_l / k` votes, where
    /// `n_l` is the strongest line's vote count; strongest first.
    pub fn lines(&self, k: f64) -> Vec<HoughLine> {
        let Some(best) = self.strongest() else {
            return Vec::new();
        };
        let rho = f64::from(best.votes) / k.max(1.0);
        let rb = self.r_bins();
        let mut out = Vec::new();
        for t in 0..THETA_BINS {
            for r in 0..rb {
                let v = self.at(t, r);
                if f64::from(v) < rho || v == 0 {
                    continue;
                }
                let mut is_max = true;
                'n: for dt in [THETA_BINS - 1, 0, 1] {
                    for dr in [-1i64, 0, 1] {
                        let tt = (t + dt) % THETA_BINS;
                        // Wrapping theta by 180 deg flips the sign of r.
                        let rr = if t + dt >= THETA_BINS || (t == 0 && dt == THETA_BINS - 1) {
                            (rb as i64 - 1 - r as i64) + dr
                        } else {
                            r as i64 + dr
                        };
                        if (dt == 0 && dr == 0) || rr < 0 || rr >= rb as i64 {
                            continue;
                        }
                        let w = self.at(tt, rr as usize);
                        if w > v || (w == v && (tt * rb + rr as usize) < t * rb + r) {
                            is_max = false;
                            break 'n;
                        }
                    }
                }
                if is_max {
                    out.push(self.line(t, r));
                }
            }
        }
        out.sort_by_key(|l| std::cmp::Reverse(l.votes));
        out
    }
}

/// Algorithm 3.3, steps 1-3: every point votes for the 180 lines through it.
pub fn hough_accumulate(
    points: &[(f64, f64)],
    center: (f64, f64),
    r_max: usize,
) -> HoughAccumulator {
    let rb = 2 * r_max + 1;
    let mut votes = vec![0u32; THETA_BINS * rb];
    let table: Vec<(f64, f64)> = (0..THETA_BINS)
        .map(|t| {
            let a = (t as f64 * 180.0 / THETA_BINS as f64).to_radians();
            (libm::cos(a), libm::sin(a))
        })
        .collect();
    for &(x, y) in points {
        let (dx, dy) = (x - center.0, y - center.1);
        for (t, &(c, s)) in table.iter().enumerate() {
            let r = (dx * c + dy * s + r_max as f64 + 0.5).floor();
            if r >= 0.0 && (r as usize) < rb {
                votes[t * rb + r as usize] += 1;
            }
        }
    }
    HoughAccumulator {
        center,
        r_max,
        votes,
    }
}

/// Hough transform of a point set about its bounding-box centre.
pub fn hough_lines(points: &[(f64, f64)]) -> HoughAccumulator {
    if points.is_empty() {
        return hough_accumulate(points, (0.0, 0.0), 0);
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for &(x, y) in points {
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    let c = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let r_max = (0.5 * ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt()).ceil() as usize + 1;
    hough_accumulate(points, c, r_max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_a_diagonal_line_and_a_weaker_one() {
        let mut pts: Vec<(f64, f64)> = (0..100).map(|k| (k as f64, k as f64 + 5.0)).collect();
        pts.extend((0..40).map(|k| (k as f64, 80.0)));
        let acc = hough_lines(&pts);
        let best = acc.strongest().expect("line");
        assert!((best.theta_deg - 135.0).abs() <= 1.0, "{best:?}");
        assert!((best.line_direction_deg() - 45.0).abs() <= 1.0);
        assert!(best.votes >= 90);
        let lines = acc.lines(4.0);
        assert!(lines.len() >= 2);
        assert!(
            lines.iter().any(|l| (l.theta_deg - 90.0).abs() <= 1.0),
            "{lines:?}"
        );
        assert!(
            lines
                .iter()
                .all(|l| f64::from(l.votes) >= f64::from(best.votes) / 4.0)
        );
    }

    #[test]
    fn empty_input_has_no_line() {
        assert!(hough_lines(&[]).strongest().is_none());
    }
}
