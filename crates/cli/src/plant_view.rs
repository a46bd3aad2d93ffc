//! What the plant page shows, made from the plant database's snapshot at a given time: each
//! cell's state, each tool's checks with their drift statistics (`tcpcal_calib::drift`),
//! and why a tool is due for a check. Pure: the time comes in.

use serde::Serialize;
use tcpcal_bridge::plant::read::{PlantCell, PlantRecord, PlantSnapshot};
use tcpcal_calib::drift::{self, ControlLimits, Forecast, RuleBreak, Trend};
use tcpcal_protocol::tools::CheckVerdict;
use tcpcal_protocol::{RecordDetail, RecordKind, RecordOutcome, ToolInfo, ToolRecord};

/// Microseconds per day.
const US_PER_DAY: f64 = 86_400e6;

/// The whole page.
#[derive(Debug, Serialize)]
pub struct PlantView {
    /// When it was made, Unix microseconds.
    pub generated_us: i64,
    /// A tool whose last check is older than this is due, days.
    pub check_interval_days: f64,
    /// The cells, by name.
    pub cells: Vec<CellView>,
    /// Every tool of every cell.
    pub tools: Vec<ToolView>,
    /// Every record, oldest first (for the history tables and the CSV export).
    pub records: Vec<PlantRecord>,
}

/// A cell's state.
#[derive(Debug, Serialize)]
pub struct CellView {
    /// The cell as the plant knows it.
    #[serde(flatten)]
    pub cell: PlantCell,
    /// Its newest record.
    pub last_record: Option<ToolRecord>,
    /// Its newest check.
    pub last_check: Option<ToolRecord>,
    /// Slots of its tools that are due for a check.
    pub tools_due: Vec<u8>,
}

/// Why a tool should be checked now.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "reason")]
pub enum Due {
    /// Its TCP was written and not checked since.
    NotChecked,
    /// Its last check failed.
    LastCheckFailed,
    /// Its last check is older than the interval.
    Overdue {
        /// Days since the last check.
        days: f64,
    },
    /// Its drift leaves the tolerance before the next check would be due.
    DriftsOut {
        /// Days until it does.
        days: f64,
    },
    /// Its checks break a control rule.
    OutOfControl,
}

/// One check in a tool's drift chart.
#[derive(Debug, Serialize)]
pub struct CheckPoint {
    /// Unix microseconds.
    pub t_us: i64,
    /// Deviation from the stored TCP, X, Y, Z mm.
    pub deviation_mm: [f64; 3],
    /// Its length, mm.
    pub norm_mm: f64,
    /// Passed or failed.
    pub passed: bool,
}

/// Drift statistics of one axis of a tool's checks.
#[derive(Debug, Serialize)]
pub struct AxisDrift {
    /// Individuals chart limits.
    pub limits: Option<ControlLimits>,
    /// Least-squares trend, mm per day.
    pub trend: Option<Trend>,
    /// Points breaking a control rule.
    pub breaks: Vec<RuleBreak>,
}

/// A tool, its checks and where they are heading.
#[derive(Debug, Serialize)]
pub struct ToolView {
    /// The cell.
    pub cell: String,
    /// The tool.
    pub tool: ToolInfo,
    /// Its checks since its TCP was last written (against the reference they measure), oldest first.
    pub checks: Vec<CheckPoint>,
    /// X, Y, Z drift statistics of those checks.
    pub axes: [AxisDrift; 3],
    /// The forecast.
    pub forecast: Forecast,
    /// The forecast in words ("Z drifts +0.020 mm per week: outside ... in about 9 days").
    pub forecast_text: String,
    /// When the trend leaves the tolerance, Unix microseconds.
    pub leaves_tolerance_us: Option<i64>,
    /// True when a check breaks a control rule.
    pub out_of_control: bool,
    /// Why it is due for a check (empty: it is not).
    pub due: Vec<Due>,
}

/// The page at `now_us`.
pub fn view(snapshot: PlantSnapshot, now_us: i64, check_interval_days: f64) -> PlantView {
    let tools: Vec<ToolView> = snapshot
        .tools
        .iter()
        .map(|t| {
            let records: Vec<&ToolRecord> = snapshot
                .records
                .iter()
                .filter(|r| r.cell == t.cell && r.record.n == Some(t.tool.n))
                .map(|r| &r.record)
                .collect();
            tool_view(&t.cell, &t.tool, &records, now_us, check_interval_days)
        })
        .collect();
    let cells = snapshot
        .cells
        .iter()
        .map(|c| {
            let of_cell = || {
                snapshot
                    .records
                    .iter()
                    .filter(|r| r.cell == c.name)
                    .map(|r| &r.record)
            };
            CellView {
                cell: c.clone(),
                last_record: of_cell().max_by_key(|r| (r.t_us, r.id)).cloned(),
                last_check: of_cell()
                    .filter(|r| r.kind == RecordKind::Check)
                    .max_by_key(|r| (r.t_us, r.id))
                    .cloned(),
                tools_due: tools
                    .iter()
                    .filter(|t| t.cell == c.name && !t.due.is_empty())
                    .map(|t| t.tool.n)
                    .collect(),
            }
        })
        .collect();
    PlantView {
        generated_us: now_us,
        check_interval_days,
        cells,
        tools,
        records: snapshot.records,
    }
}

fn check_point(r: &ToolRecord) -> Option<CheckPoint> {
    let RecordDetail::Check(d) = &r.detail else {
        return None;
    };
    let [x, y, z] = d.deviation_mm;
    Some(CheckPoint {
        t_us: r.t_us,
        deviation_mm: d.deviation_mm,
        norm_mm: (x * x + y * y + z * z).sqrt(),
        passed: r.outcome == RecordOutcome::Check(CheckVerdict::Passed),
    })
}

fn tool_view(
    cell: &str,
    tool: &ToolInfo,
    records: &[&ToolRecord],
    now_us: i64,
    interval: f64,
) -> ToolView {
    let since = records
        .iter()
        .filter(|r| r.kind == RecordKind::Write && r.outcome == RecordOutcome::WRITTEN)
        .map(|r| r.t_us)
        .max()
        .unwrap_or(i64::MIN);
    let checks: Vec<CheckPoint> = records
        .iter()
        .filter(|r| r.kind == RecordKind::Check && r.t_us >= since)
        .filter_map(|r| check_point(r))
        .collect();
    let axes = [0, 1, 2].map(|i| {
        let values: Vec<f64> = checks.iter().map(|c| c.deviation_mm[i]).collect();
        let limits = drift::control_limits(&values);
        let points: Vec<(f64, f64)> = checks
            .iter()
            .map(|c| (c.t_us as f64 / US_PER_DAY, c.deviation_mm[i]))
            .collect();
        AxisDrift {
            limits,
            trend: drift::trend(&points),
            breaks: limits
                .map(|l| drift::rule_breaks(&values, &l))
                .unwrap_or_default(),
        }
    });
    let now_days = now_us as f64 / US_PER_DAY;
    let forecast = drift::forecast(
        &[axes[0].trend, axes[1].trend, axes[2].trend],
        now_days,
        tool.tolerance_mm,
    );
    let out_of_control = axes.iter().any(|a| !a.breaks.is_empty());
    let mut due = Vec::new();
    match checks.last() {
        None if since > i64::MIN => due.push(Due::NotChecked),
        None => {}
        Some(last) => {
            if !last.passed {
                due.push(Due::LastCheckFailed);
            }
            let days = (now_us - last.t_us) as f64 / US_PER_DAY;
            if days > interval {
                due.push(Due::Overdue { days });
            }
        }
    }
    if let Some(days) = forecast.days_to_tolerance
        && days < interval
    {
        due.push(Due::DriftsOut { days });
    }
    if out_of_control {
        due.push(Due::OutOfControl);
    }
    ToolView {
        cell: cell.to_string(),
        tool: tool.clone(),
        checks,
        axes,
        forecast_text: forecast.to_string(),
        leaves_tolerance_us: forecast
            .days_to_tolerance
            .map(|d| now_us + (d * US_PER_DAY) as i64),
        forecast,
        out_of_control,
        due,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tcpcal_bridge::plant::read::PlantTool;
    use tcpcal_protocol::KukaFrame;
    use tcpcal_protocol::tools::CheckDetail;

    fn check(id: i64, day: f64, dz: f64, tol: f64) -> PlantRecord {
        let passed = dz.abs() <= tol;
        PlantRecord {
            cell: "weld-1".into(),
            uid: format!("u{id}"),
            record: ToolRecord {
                id,
                t_us: (day * US_PER_DAY) as i64,
                kind: RecordKind::Check,
                n: Some(2),
                frame: None,
                bound95_mm: Some(0.01),
                residual_mm: Some(dz.abs()),
                moves: Some(7),
                outcome: CheckVerdict::of(passed).into(),
                old: None,
                software: "test".into(),
                session: None,
                detail: RecordDetail::Check(CheckDetail {
                    stored: KukaFrame::identity(),
                    deviation_mm: [0.0, 0.0, dz],
                    tolerance_mm: tol,
                    residual_rms_px: 0.1,
                    images: 8,
                }),
                reference: None,
                light: None,
            },
        }
    }

    fn snapshot(records: Vec<PlantRecord>) -> PlantSnapshot {
        PlantSnapshot {
            cells: vec![PlantCell {
                name: "weld-1".into(),
                robot_model: "kr16_2".into(),
                software: "test".into(),
                last_seen_us: 0,
            }],
            tools: vec![PlantTool {
                cell: "weld-1".into(),
                tool: ToolInfo {
                    n: 2,
                    name: "torch".into(),
                    tip: "wire".into(),
                    tolerance_mm: 0.1,
                    notes: String::new(),
                },
            }],
            records,
        }
    }

    /// Z rising 0.02 mm a week from 0 over 4 weeks of daily-ish checks: a drift, the date it
    /// leaves 0.1 mm, the tool due because that comes before the next check.
    #[test]
    fn a_drifting_tool_is_forecast_and_due() {
        let per_day = 0.02 / 7.0;
        let records = (0..15)
            .map(|i| check(i, 20_000.0 + 2.0 * i as f64, per_day * 2.0 * i as f64, 0.1))
            .collect();
        let now = ((20_000.0 + 28.0) * US_PER_DAY) as i64;
        let v = view(snapshot(records), now, 7.0);
        let t = &v.tools[0];
        assert_eq!(t.forecast.axis, Some(2));
        assert!((t.forecast.mm_per_week - 0.02).abs() < 1e-9);
        // 0.08 mm at day 28, 0.02 to go: 7 days.
        let days = t.forecast.days_to_tolerance.unwrap_or(f64::NAN);
        assert!((days - 7.0).abs() < 1e-6, "{days}");
        assert!(
            t.forecast_text.starts_with("Z drifts +0.020 mm per week"),
            "{}",
            t.forecast_text
        );
        assert!(
            t.out_of_control,
            "fourteen rising checks break the trend rule"
        );
        assert!(t.due.contains(&Due::OutOfControl));
        assert!(
            !t.due.iter().any(|d| matches!(d, Due::DriftsOut { .. })),
            "7 days is not before the 7-day interval"
        );
        let v = view(
            snapshot(
                (0..15)
                    .map(|i| check(i, 20_000.0 + 2.0 * i as f64, per_day * 2.0 * i as f64, 0.1))
                    .collect(),
            ),
            now,
            10.0,
        );
        assert!(
            v.tools[0]
                .due
                .iter()
                .any(|d| matches!(d, Due::DriftsOut { .. }))
        );
        assert_eq!(v.cells[0].tools_due, vec![2]);
        assert_eq!(v.cells[0].last_check.as_ref().map(|r| r.id), Some(14));
    }

    #[test]
    fn a_failed_or_old_check_makes_the_tool_due() {
        let now = (20_030.0 * US_PER_DAY) as i64;
        let v = view(
            snapshot(vec![
                check(1, 20_000.0, 0.02, 0.1),
                check(2, 20_001.0, 0.3, 0.1),
            ]),
            now,
            7.0,
        );
        let due = &v.tools[0].due;
        assert!(due.contains(&Due::LastCheckFailed), "{due:?}");
        assert!(
            due.iter()
                .any(|d| matches!(d, Due::Overdue { days } if (*days - 29.0).abs() < 1e-6)),
            "{due:?}"
        );
        let fresh = view(snapshot(vec![check(1, 20_029.0, 0.02, 0.1)]), now, 7.0);
        assert!(fresh.tools[0].due.is_empty());
        assert!(fresh.cells[0].tools_due.is_empty());
    }
}
