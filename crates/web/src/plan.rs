//! A move as the page previews it: checked in the browser with the same `robot` crate
//! the bridge uses, then animated in the 3D view (on the operator's page and, from the
//! relayed plan event, on every observer's).

use tcpcal_geometry::KukaFrame;
use tcpcal_protocol::event::PlanEvent;
use tcpcal_robot::{Axes, MotionCheck, MotionConfig, MotionKind, MotionTarget};

/// Length of the preview animation of a move, ms.
pub const PREVIEW_MS: f64 = 450.0;

/// What the preview currently shows of a planned move.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedMove {
    /// Axis path of the move as the controller would interpolate it.
    pub path: Vec<Axes>,
    /// None when the move passed its check, else why it failed.
    pub refused: Option<String>,
    /// When the animation started, ms.
    pub started_ms: f64,
    /// Animation length, ms.
    pub duration_ms: f64,
}

impl PlannedMove {
    /// The preview of a checked (or relayed) plan, animated from `now_ms`.
    pub fn from_event(plan: &PlanEvent, now_ms: f64) -> Self {
        Self {
            path: plan.path.iter().copied().map(Axes).collect(),
            refused: plan.refused.clone(),
            started_ms: now_ms,
            duration_ms: PREVIEW_MS,
        }
    }
}

/// Checks a move from `from` with `config`; a refused move keeps a two-point path (from
/// and, for an axis move, its target) so the preview still shows where it would go.
pub fn check_move(
    config: &MotionConfig,
    from: &Axes,
    target: &MotionTarget,
    kind: MotionKind,
) -> PlanEvent {
    match MotionCheck::new(*config).check(from, target, kind, &KukaFrame::identity()) {
        Ok(plan) => PlanEvent {
            path: plan.path.iter().map(|a| a.0).collect(),
            refused: None,
        },
        Err(e) => {
            let end = match target {
                MotionTarget::Axes(a) => *a,
                MotionTarget::Pose { .. } => *from,
            };
            PlanEvent {
                path: vec![from.0, end.0],
                refused: Some(e.to_string()),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tcpcal_robot::HOME;

    #[test]
    fn a_small_axis_move_passes_and_a_limit_violation_is_refused_with_its_target() {
        let cfg = MotionConfig::default();
        let mut near = HOME;
        near.0[0] += 2.0;
        let ok = check_move(&cfg, &HOME, &MotionTarget::Axes(near), MotionKind::Ptp);
        assert_eq!(ok.refused, None);
        assert!(ok.path.len() >= 2, "{:?}", ok.path);
        let mut beyond = HOME;
        beyond.0[4] = 170.0; // A5 is limited to +-120 deg.
        let bad = check_move(&cfg, &HOME, &MotionTarget::Axes(beyond), MotionKind::Ptp);
        assert!(bad.refused.is_some());
        assert_eq!(bad.path, vec![HOME.0, beyond.0]);
        let shown = PlannedMove::from_event(&bad, 10.0);
        assert_eq!(shown.path, vec![HOME, beyond]);
        assert_eq!(shown.started_ms + shown.duration_ms, 10.0 + PREVIEW_MS);
    }
}
