//! A move as the page previews it: checked in the browser with the same `robot` crate
//! the bridge uses, then animated in the 3D view (on the operator's page and, from the
//! relayed plan event, on every observer's).

use nalgebra::{Isometry3, Point3, Vector3};
use tcpcal_geometry::KukaFrame;
use tcpcal_protocol::event::PlanEvent;
use tcpcal_robot::{Axes, MotionCheck, MotionConfig, MotionKind, MotionTarget, OpwParameters};

/// Smallest rotation (deg) or axis change (deg) a move summary mentions.
const MENTION_DEG: f64 = 0.05;
/// A rotation axis within this angle (deg) of a camera axis is named after it.
const AXIS_NAME_TOLERANCE_DEG: f64 = 10.0;

/// What a planned move does, in the operator's words: a sentence, the axis changes and
/// how far the tool tip travels.
#[derive(Debug, Clone, PartialEq)]
pub struct MoveSummary {
    /// "rotate 22.5 deg about the camera's z axis", "move 5.0 mm along the camera's x axis".
    pub sentence: String,
    /// Axis changes larger than `MENTION_DEG`: (axis number 1..6, change in deg).
    pub joints: Vec<(usize, f64)>,
    /// Straight-line distance the tool tip travels, mm.
    pub tip_travel_mm: f64,
}

impl MoveSummary {
    /// One line: the sentence, the tip travel and the axis changes.
    pub fn text(&self) -> String {
        let joints: Vec<String> = self
            .joints
            .iter()
            .map(|(i, d)| format!("A{i} {d:+.1}°"))
            .collect();
        format!(
            "{}; the tip travels {:.1} mm; {}",
            self.sentence,
            self.tip_travel_mm,
            if joints.is_empty() {
                "no axis changes".to_string()
            } else {
                joints.join(", ")
            }
        )
    }
}

/// Names `v` (a unit vector in camera coordinates) after the camera axis it lies along.
fn camera_axis_name(v: &Vector3<f64>) -> Option<String> {
    let tol = AXIS_NAME_TOLERANCE_DEG.to_radians();
    [
        ("x", Vector3::x()),
        ("y", Vector3::y()),
        ("z", Vector3::z()),
    ]
    .into_iter()
    .find_map(|(name, axis)| {
        let c = v.dot(&axis).clamp(-1.0, 1.0);
        let angle = libm::acos(c.abs());
        (angle <= tol).then(|| {
            let sign = if c < 0.0 { "-" } else { "" };
            format!("the camera's {sign}{name} axis")
        })
    })
}

/// Describes the move from `from` to `to` of the arm `arm` (the kinematics of the robot
/// model the bridge drives) for a tool tip at `tool_tip_mm` (flange frame) and a camera at
/// `camera` (base frame): the rotation or translation in camera axes, the axis changes and
/// the tip's travel.
pub fn describe(
    arm: &OpwParameters,
    from: &Axes,
    to: &Axes,
    tool_tip_mm: &Vector3<f64>,
    camera: &Isometry3<f64>,
) -> MoveSummary {
    let a = arm.forward_isometry(from);
    let b = arm.forward_isometry(to);
    let tip = Point3::from(*tool_tip_mm);
    let tip_travel_mm = ((b * tip) - (a * tip)).norm();
    let rel = b.rotation * a.rotation.inverse();
    let angle_deg = rel.angle().to_degrees();
    let to_camera = camera.rotation.inverse();
    let sentence = if angle_deg >= MENTION_DEG {
        let axis = rel
            .axis()
            .map(|u| to_camera * u.into_inner())
            .unwrap_or_else(Vector3::z);
        match camera_axis_name(&axis) {
            Some(name) => format!("rotate {angle_deg:.1} deg about {name}"),
            None => format!(
                "rotate {angle_deg:.1} deg about ({:.2}, {:.2}, {:.2}) in camera axes",
                axis.x, axis.y, axis.z
            ),
        }
    } else {
        let d = to_camera * (b.translation.vector - a.translation.vector);
        let len = d.norm();
        let along = (len > 1e-6).then(|| camera_axis_name(&(d / len))).flatten();
        let in_plane =
            len > 1e-6 && (d.z / len).abs() <= libm::sin(AXIS_NAME_TOLERANCE_DEG.to_radians());
        match along {
            Some(name) => format!("move {len:.1} mm along {name}, no rotation"),
            None if in_plane => format!("move {len:.1} mm in the image plane, no rotation"),
            None => format!("move {len:.1} mm, no rotation"),
        }
    };
    let joints = (0..6)
        .filter_map(|i| {
            let d = to.0[i] - from.0[i];
            (d.abs() >= MENTION_DEG).then_some((i + 1, d))
        })
        .collect();
    MoveSummary {
        sentence,
        joints,
        tip_travel_mm,
    }
}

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
    use tcpcal_robot::{HOME, RobotModel};

    const KR10: OpwParameters = OpwParameters::KR10_R1100_SIXX;

    #[test]
    fn the_preview_of_a_kr6_r700_move_names_that_arms_numbers() {
        // An A2 move of 10 deg from the KR 6's HOME: the tip travels by the KR 6's arm
        // lengths (an upper arm of 315 mm, not the KR 10's 560 mm).
        let kr6 = RobotModel::builtin("kr6_r700_sixx").expect("shipped model");
        let from = kr6.home;
        let mut to = from;
        to.0[1] += 10.0;
        let tip = Vector3::new(0.0, 0.0, 150.0);
        let camera = Isometry3::identity();
        let s = describe(&kr6.kinematics, &from, &to, &tip, &camera);
        let p = Point3::from(tip);
        let kr6_travel = (kr6.forward_isometry(&to) * p - kr6.forward_isometry(&from) * p).norm();
        let kr10_travel =
            (KR10.forward_isometry(&to) * p - KR10.forward_isometry(&from) * p).norm();
        assert!((s.tip_travel_mm - kr6_travel).abs() < 1e-9, "{s:?}");
        assert!(
            (kr6_travel - kr10_travel).abs() > 10.0,
            "the arms must differ for this test to tell them apart: {kr6_travel} vs {kr10_travel}"
        );
        assert!(
            s.text()
                .contains(&format!("the tip travels {kr6_travel:.1} mm; A2 +10.0°")),
            "{}",
            s.text()
        );
        assert!(
            !s.text().contains(&format!("{kr10_travel:.1} mm")),
            "{}",
            s.text()
        );
    }

    #[test]
    fn a_turn_of_a6_is_a_rotation_about_the_flange_axis_in_camera_words() {
        let mut to = HOME;
        to.0[5] += 22.5;
        // A camera whose z axis is the flange's +Z at HOME (the flange points down at HOME
        // after A5 = 0? take it from the kinematics, so the test does not guess).
        let f = KR10.forward_isometry(&HOME);
        let camera = Isometry3::from_parts(nalgebra::Translation3::identity(), f.rotation);
        let s = describe(&KR10, &HOME, &to, &Vector3::new(0.0, 0.0, 100.0), &camera);
        assert!(
            s.sentence.starts_with("rotate 22.5 deg about the camera's"),
            "{}",
            s.sentence
        );
        assert!(s.sentence.ends_with("z axis"), "{}", s.sentence);
        assert_eq!(s.joints, vec![(6, 22.5)]);
        // A tip on the flange axis does not move when A6 turns.
        assert!(s.tip_travel_mm < 1e-6, "{}", s.tip_travel_mm);
        let off = describe(&KR10, &HOME, &to, &Vector3::new(10.0, 0.0, 100.0), &camera);
        // 2 * 10 mm * sin(11.25 deg) = 3.90 mm.
        assert!(
            (off.tip_travel_mm - 3.902).abs() < 0.01,
            "{}",
            off.tip_travel_mm
        );
        assert!(
            off.text().contains("the tip travels 3.9 mm; A6 +22.5°"),
            "{}",
            off.text()
        );
    }

    #[test]
    fn a_pure_translation_names_its_camera_axis() {
        let camera = Isometry3::identity();
        let from = HOME;
        let target = KR10.forward(&from);
        let moved = KukaFrame {
            z: target.z + 5.0,
            ..target
        };
        let to = KR10.inverse_continuous(&moved, &from).expect("reachable");
        let s = describe(&KR10, &from, &to, &Vector3::zeros(), &camera);
        assert_eq!(
            s.sentence,
            "move 5.0 mm along the camera's z axis, no rotation"
        );
        assert!((s.tip_travel_mm - 5.0).abs() < 1e-6);
        assert!(!s.joints.is_empty());
    }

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
