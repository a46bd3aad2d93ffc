//! Drift of a tool across its TCP checks: control limits, control rules, a trend, and the
//! day the trend leaves the tolerance (issue 30). Pure: times come in as days, values in mm.
//!
//! * [`control_limits`]: an individuals chart (Shewhart I-chart): the mean +- 3 sigma, sigma
//!   estimated from the average moving range (MR / d2, d2 = 1.128 for ranges of two), which
//!   a slow drift barely inflates, unlike the plain standard deviation.
//! * [`rule_breaks`]: the points that break a control rule (one beyond the limits, nine in a
//!   row on one side of the mean, six in a row steadily rising or falling).
//! * [`trend`]: a least-squares line through (day, value) with the standard error of its
//!   slope, so that a slope within the noise is not called a drift.
//! * [`forecast`]: where the three trends of a check's deviation take it, and in how many
//!   days its length reaches the tolerance; it reads "Z drifts +0.020 mm per week: outside
//!   the 0.100 mm tolerance in about 9 days".

use serde::Serialize;

/// d2 of the moving range of two consecutive values (the I-MR chart's constant).
pub const D2_MOVING_RANGE: f64 = 1.128;
/// Consecutive points on one side of the mean that break the run rule (Nelson rule 2).
pub const RUN_ON_ONE_SIDE: usize = 9;
/// Consecutive points, each above (or below) the one before, that break the trend rule
/// (Nelson rule 3 counts six points).
pub const RUN_TRENDING: usize = 6;
/// How many standard errors the slope must exceed to count as a drift (about 95 %).
pub const SIGNIFICANT_SLOPE_SE: f64 = 2.0;
/// Slowest change counted as a drift, mm per day (0.07 um a week: below any tolerance).
pub const MIN_DRIFT_MM_PER_DAY: f64 = 1e-5;
/// Differences below this (relative to the values' size) are rounding, not a side or a step.
const ROUNDING: f64 = 1e-9;
/// Fewest points a trend is fitted to.
pub const MIN_TREND_POINTS: usize = 4;

/// Centre line and control limits of an individuals chart, mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ControlLimits {
    /// Mean of the values (the centre line).
    pub mean: f64,
    /// Sigma from the average moving range.
    pub sigma: f64,
    /// Mean - 3 sigma.
    pub lower: f64,
    /// Mean + 3 sigma.
    pub upper: f64,
}

/// The individuals chart of `values` (at least two); `None` with fewer or a non-finite value.
pub fn control_limits(values: &[f64]) -> Option<ControlLimits> {
    if values.len() < 2 || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let mr = values.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>() / (n - 1.0);
    let sigma = mr / D2_MOVING_RANGE;
    Some(ControlLimits {
        mean,
        sigma,
        lower: mean - 3.0 * sigma,
        upper: mean + 3.0 * sigma,
    })
}

/// A control rule a run of points breaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlRule {
    /// A point outside mean +- 3 sigma.
    BeyondLimits,
    /// [`RUN_ON_ONE_SIDE`] points in a row on the same side of the mean: the process moved.
    RunOnOneSide,
    /// [`RUN_TRENDING`] points in a row each higher (or each lower) than the one before.
    Trending,
}

impl ControlRule {
    /// In the maintenance engineer's words.
    pub fn describe(self) -> &'static str {
        match self {
            ControlRule::BeyondLimits => "a check outside the control limits (mean +- 3 sigma)",
            ControlRule::RunOnOneSide => "nine checks in a row on one side of the mean",
            ControlRule::Trending => "six checks in a row steadily rising or falling",
        }
    }
}

/// One point that breaks a rule: its index in the values, and the rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct RuleBreak {
    /// Index of the point (the last of the run for run rules).
    pub index: usize,
    /// The rule.
    pub rule: ControlRule,
}

/// Every point of `values` that breaks a rule against `limits`, in order (a point may break
/// more than one). A run longer than the rule's marks each point past its length.
pub fn rule_breaks(values: &[f64], limits: &ControlLimits) -> Vec<RuleBreak> {
    let mut out = Vec::new();
    let eps = ROUNDING * (1.0 + limits.mean.abs() + limits.sigma);
    let sign = |x: f64| -> i8 {
        if x > eps {
            1
        } else if x < -eps {
            -1
        } else {
            0
        }
    };
    let (mut side_run, mut last_side) = (0usize, 0i8);
    let (mut trend_run, mut last_dir) = (1usize, 0i8);
    for (i, &v) in values.iter().enumerate() {
        if v > limits.upper + eps || v < limits.lower - eps {
            out.push(RuleBreak {
                index: i,
                rule: ControlRule::BeyondLimits,
            });
        }
        let side = sign(v - limits.mean);
        side_run = if side != 0 && side == last_side {
            side_run + 1
        } else {
            usize::from(side != 0)
        };
        last_side = side;
        if side_run >= RUN_ON_ONE_SIDE {
            out.push(RuleBreak {
                index: i,
                rule: ControlRule::RunOnOneSide,
            });
        }
        if i > 0 {
            let dir = sign(v - values[i - 1]);
            trend_run = if dir != 0 && dir == last_dir {
                trend_run + 1
            } else if dir != 0 {
                2
            } else {
                1
            };
            last_dir = dir;
        }
        if trend_run >= RUN_TRENDING {
            out.push(RuleBreak {
                index: i,
                rule: ControlRule::Trending,
            });
        }
    }
    out
}

/// A least-squares line `value = intercept + slope * day`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Trend {
    /// mm per day.
    pub slope_per_day: f64,
    /// The value at day 0, mm.
    pub intercept: f64,
    /// Standard error of the slope, mm per day.
    pub slope_se: f64,
    /// True when the slope exceeds [`SIGNIFICANT_SLOPE_SE`] standard errors: a drift, not noise.
    pub significant: bool,
}

impl Trend {
    /// The line's value at `day`.
    pub fn at(&self, day: f64) -> f64 {
        self.intercept + self.slope_per_day * day
    }
}

/// The trend of `(day, value)` points: `None` with fewer than [`MIN_TREND_POINTS`], all on
/// one day, or a non-finite number.
pub fn trend(points: &[(f64, f64)]) -> Option<Trend> {
    if points.len() < MIN_TREND_POINTS
        || points.iter().any(|(t, v)| !t.is_finite() || !v.is_finite())
    {
        return None;
    }
    let n = points.len() as f64;
    let mt = points.iter().map(|p| p.0).sum::<f64>() / n;
    let mv = points.iter().map(|p| p.1).sum::<f64>() / n;
    let stt: f64 = points.iter().map(|p| (p.0 - mt).powi(2)).sum();
    if stt <= f64::EPSILON * n * (1.0 + mt * mt) {
        return None;
    }
    let slope = points.iter().map(|p| (p.0 - mt) * (p.1 - mv)).sum::<f64>() / stt;
    let intercept = mv - slope * mt;
    let sse: f64 = points
        .iter()
        .map(|p| (p.1 - intercept - slope * p.0).powi(2))
        .sum();
    let slope_se = libm::sqrt(sse / (n - 2.0) / stt);
    Some(Trend {
        slope_per_day: slope,
        intercept,
        slope_se,
        significant: slope.abs() > SIGNIFICANT_SLOPE_SE * slope_se
            && slope.abs() > MIN_DRIFT_MM_PER_DAY,
    })
}

/// Axis names of a deviation.
pub const AXES: [&str; 3] = ["X", "Y", "Z"];

/// Where a tool's checks are heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Forecast {
    /// The axis whose significant trend is steepest (0 X, 1 Y, 2 Z); `None`: no drift.
    pub axis: Option<usize>,
    /// Its slope, mm per week.
    pub mm_per_week: f64,
    /// The tolerance on the deviation's length, mm.
    pub tolerance_mm: f64,
    /// Days from `now` until the trend's deviation is as long as the tolerance (0: it is
    /// already); `None` when no significant trend takes it there.
    pub days_to_tolerance: Option<f64>,
}

/// The forecast of the three axes' trends (`None` for an axis without one) at day `now`:
/// the deviation the significant trends project, `p + b s` after `s` days, reaches the
/// tolerance where `|p + b s| = tolerance`. Trends within their noise count as flat.
pub fn forecast(trends: &[Option<Trend>; 3], now: f64, tolerance_mm: f64) -> Forecast {
    let mut p = [0.0; 3];
    let mut b = [0.0; 3];
    let mut axis: Option<usize> = None;
    for (i, t) in trends.iter().enumerate() {
        let Some(t) = t else { continue };
        p[i] = t.at(now);
        if t.significant {
            b[i] = t.slope_per_day;
            if axis.is_none_or(|a| t.slope_per_day.abs() > b[a].abs()) {
                axis = Some(i);
            }
        }
    }
    let dot = |u: &[f64; 3], v: &[f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let (pp, pb, bb) = (dot(&p, &p), dot(&p, &b), dot(&b, &b));
    let tol2 = tolerance_mm * tolerance_mm;
    let days_to_tolerance = if axis.is_none() {
        None
    } else if pp >= tol2 {
        Some(0.0)
    } else {
        // bb s^2 + 2 pb s + (pp - tol2) = 0 has one positive root, since pp < tol2.
        Some((-pb + libm::sqrt(pb * pb - bb * (pp - tol2))) / bb)
    };
    Forecast {
        axis,
        mm_per_week: axis.map_or(0.0, |a| b[a] * 7.0),
        tolerance_mm,
        days_to_tolerance,
    }
}

impl std::fmt::Display for Forecast {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let Some(axis) = self.axis else {
            return write!(f, "no significant drift");
        };
        write!(
            f,
            "{} drifts {:+.3} mm per week: ",
            AXES[axis], self.mm_per_week
        )?;
        match self.days_to_tolerance {
            Some(d) if d <= 0.0 => {
                write!(f, "outside the {:.3} mm tolerance now", self.tolerance_mm)
            }
            Some(d) => write!(
                f,
                "outside the {:.3} mm tolerance in about {:.0} days",
                self.tolerance_mm,
                d.max(1.0)
            ),
            None => write!(f, "stays inside the {:.3} mm tolerance", self.tolerance_mm),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, eps: f64) -> bool {
        (a - b).abs() <= eps
    }

    /// sigma is the mean moving range / 1.128, the limits 3 sigma about the mean.
    #[test]
    fn limits_come_from_the_moving_range() {
        let l = control_limits(&[1.0, 3.0, 2.0, 4.0]).unwrap();
        assert!(close(l.mean, 2.5, 1e-12));
        // moving ranges 2, 1, 2: mean 5/3.
        assert!(close(l.sigma, 5.0 / 3.0 / 1.128, 1e-12));
        assert!(close(l.upper, 2.5 + 3.0 * l.sigma, 1e-12));
        assert!(close(l.lower, 2.5 - 3.0 * l.sigma, 1e-12));
        assert!(control_limits(&[1.0]).is_none());
        assert!(control_limits(&[1.0, f64::NAN]).is_none());
    }

    #[test]
    fn a_point_beyond_the_limits_is_marked() {
        let mut v = vec![0.0, 0.01, -0.01, 0.0, 0.01, -0.01, 0.0];
        let l = control_limits(&v).unwrap();
        v.push(l.upper + 0.001);
        let b = rule_breaks(&v, &l);
        assert_eq!(
            b,
            vec![RuleBreak {
                index: 7,
                rule: ControlRule::BeyondLimits
            }]
        );
    }

    #[test]
    fn runs_on_one_side_and_steady_rises_are_marked() {
        let l = ControlLimits {
            mean: 0.0,
            sigma: 1.0,
            lower: -3.0,
            upper: 3.0,
        };
        // Nine above the mean, alternating so that no trend run forms.
        let side: Vec<f64> = (0..9).map(|i| if i % 2 == 0 { 0.5 } else { 0.4 }).collect();
        let b = rule_breaks(&side, &l);
        assert_eq!(
            b,
            vec![RuleBreak {
                index: 8,
                rule: ControlRule::RunOnOneSide
            }]
        );
        // Six rising, crossing the mean so that no side run forms.
        let rise = [-1.0, -0.8, -0.5, 0.1, 0.3, 0.7];
        assert_eq!(
            rule_breaks(&rise, &l),
            vec![RuleBreak {
                index: 5,
                rule: ControlRule::Trending
            }]
        );
        // Five rising is not yet a break.
        assert!(rule_breaks(&rise[..5], &l).is_empty());
    }

    #[test]
    fn a_line_is_fitted_exactly_and_noise_is_not_a_drift() {
        let pts: Vec<(f64, f64)> = (0..6)
            .map(|i| (f64::from(i), 0.01 + 0.002 * f64::from(i)))
            .collect();
        let t = trend(&pts).unwrap();
        assert!(close(t.slope_per_day, 0.002, 1e-12));
        assert!(close(t.intercept, 0.01, 1e-12));
        assert!(t.significant);
        // Alternating noise around a flat line: the slope is within its error.
        let noise: Vec<(f64, f64)> = (0..8)
            .map(|i| (f64::from(i), if i % 2 == 0 { 0.01 } else { -0.01 }))
            .collect();
        assert!(!trend(&noise).unwrap().significant);
        // A constant series, whatever its rounding, neither drifts nor breaks a rule.
        let flat: Vec<(f64, f64)> = (0..6).map(|i| (20_000.0 + f64::from(i), 0.005)).collect();
        assert!(!trend(&flat).unwrap().significant);
        let values = [0.005; 6];
        assert!(rule_breaks(&values, &control_limits(&values).unwrap()).is_empty());
        assert!(trend(&pts[..3]).is_none());
        assert!(trend(&[(1.0, 0.0), (1.0, 1.0), (1.0, 2.0), (1.0, 3.0)]).is_none());
    }

    /// Z at 0.01 mm rising 0.02 mm per week with a 0.1 mm tolerance: 0.09 mm to go at
    /// 0.02/7 mm a day is 31.5 days; the sentence says so.
    #[test]
    fn the_forecast_says_when_the_trend_leaves_the_tolerance() {
        let per_day = 0.02 / 7.0;
        let z: Vec<(f64, f64)> = (0..10)
            .map(|i| (f64::from(i), 0.01 - 9.0 * per_day + per_day * f64::from(i)))
            .collect();
        let flat: Vec<(f64, f64)> = (0..10).map(|i| (f64::from(i), 0.0)).collect();
        let trends = [trend(&flat), None, trend(&z)];
        let f = forecast(&trends, 9.0, 0.1);
        assert_eq!(f.axis, Some(2));
        assert!(close(f.mm_per_week, 0.02, 1e-12));
        assert!(close(f.days_to_tolerance.unwrap(), 31.5, 1e-9));
        assert_eq!(
            f.to_string(),
            "Z drifts +0.020 mm per week: outside the 0.100 mm tolerance in about 32 days"
        );
        // Already outside: 0 days, "now".
        let f = forecast(&trends, 60.0, 0.1);
        assert_eq!(f.days_to_tolerance, Some(0.0));
        assert!(f.to_string().ends_with("tolerance now"), "{f}");
        // No trend at all: no drift, no date.
        let f = forecast(&[trend(&flat), None, None], 9.0, 0.1);
        assert_eq!((f.axis, f.days_to_tolerance), (None, None));
        assert_eq!(f.to_string(), "no significant drift");
    }

    /// Two axes drifting together reach the tolerance sooner than either alone: the length
    /// of the projected deviation is what is compared.
    #[test]
    fn the_deviation_length_reaches_the_tolerance() {
        let line = |slope: f64| -> Vec<(f64, f64)> {
            (0..5)
                .map(|i| (f64::from(i), slope * f64::from(i)))
                .collect()
        };
        let both = [trend(&line(0.01)), trend(&line(0.01)), None];
        let f = forecast(&both, 0.0, 0.1);
        // |(0.01 s, 0.01 s)| = 0.1 at s = 0.1 / (0.01 sqrt 2).
        assert!(close(
            f.days_to_tolerance.unwrap(),
            10.0 / 2f64.sqrt(),
            1e-9
        ));
    }
}
