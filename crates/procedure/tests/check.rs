//! The TCP check's machine on scripted observations (no twin): a tip seen exactly where a
//! tool with a known deviation would be gives back that deviation; failures say what to do.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Vector2, Vector3};
use tcpcal_geometry::{KukaFrame, rotation_from_abc_deg};
use tcpcal_procedure::{CheckAction, CheckConfig, CheckError, Observation, Request, TcpCheck};
use tcpcal_robot::{Axes, JointLimits, OpwParameters};

/// The arm these tests are written for (the default model).
const KR10: OpwParameters = OpwParameters::KR10_R1100_SIXX;

const ABC: [f64; 3] = [0.0, 0.0, -90.0];
const SCALE: [f64; 2] = [0.02, 0.021];

fn start() -> (KukaFrame, Axes) {
    let flange = KukaFrame::new(600.0, 0.0, 500.0, 0.0, 90.0, 0.0);
    let near = Axes([0.0, -90.0, 90.0, 0.0, 45.0, 0.0]);
    let sol = KR10
        .inverse_all(&flange, &near, &JointLimits::default())
        .unwrap()
        .into_iter()
        .min_by(|a, b| {
            let d = |s: &tcpcal_robot::IkSolution| {
                s.axes
                    .0
                    .iter()
                    .zip(near.0.iter())
                    .map(|(x, y)| (x - y).abs())
                    .sum::<f64>()
            };
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    (flange, sol.axes)
}

/// Where a tool whose tip is `tcp + d` (flange frame) is seen at `flange`: the stored TCP at
/// the start pose is seen `off_px` from the centre of the 2048 x 1600 image.
fn seen(
    flange: &KukaFrame,
    tcp: &Vector3<f64>,
    d: &Vector3<f64>,
    off_px: Vector2<f64>,
) -> Vector2<f64> {
    let r_pi = rotation_from_abc_deg(ABC[0], ABC[1], ABC[2]);
    let cam = |f: &KukaFrame, d: &Vector3<f64>| {
        let c = r_pi.inverse() * (f.translation() + f.rotation() * (tcp + d));
        Vector2::new(c.x / SCALE[0], c.y / SCALE[1])
    };
    let origin = cam(&start().0, &Vector3::zeros());
    Vector2::new(1024.0, 800.0) + off_px + cam(flange, d) - origin
}

fn run(d: Vector3<f64>, refuse_move: Option<usize>, blind: bool) -> CheckAction {
    run_with(
        d,
        refuse_move,
        blind,
        tcpcal_procedure::check::DEFAULT_ROBOT_SIGMA_MM,
        1.0,
    )
}

fn run_with(
    d: Vector3<f64>,
    refuse_move: Option<usize>,
    blind: bool,
    robot_sigma_mm: f64,
    stored_scale_factor: f64,
) -> CheckAction {
    let stored_scale = SCALE.map(|s| s * stored_scale_factor);
    let config = CheckConfig {
        robot_sigma_mm,
        ..CheckConfig::new(TCP, ABC, stored_scale)
    };
    run_config(
        d,
        refuse_move,
        blind,
        config,
        Vector2::zeros(),
        &mut Vec::new(),
    )
}

const TCP: [f64; 3] = [1.0, -2.0, 150.0];

/// The check with `config`, the tip seen `off_px` off the image centre at the start; the
/// flange poses of the moves requested go to `targets`.
fn run_config(
    d: Vector3<f64>,
    refuse_move: Option<usize>,
    blind: bool,
    config: CheckConfig,
    off_px: Vector2<f64>,
    targets: &mut Vec<KukaFrame>,
) -> CheckAction {
    let tcp = Vector3::from(TCP);
    let mut check = TcpCheck::new(config).unwrap();
    let (flange0, axes0) = start();
    let mut at = (flange0, axes0);
    let mut moves = 0;
    for _ in 0..100 {
        let obs = match check.poll() {
            CheckAction::Request(Request::ReadPose { id }) => Observation::Pose {
                id,
                flange: at.0,
                axes: at.1,
            },
            CheckAction::Request(Request::Move { id, motion }) => {
                moves += 1;
                targets.push(motion.flange);
                if refuse_move == Some(moves) {
                    Observation::MoveRefused {
                        id,
                        reason: "status 20".into(),
                    }
                } else {
                    at = (motion.flange, motion.axes);
                    Observation::MoveDone {
                        id,
                        flange: motion.flange,
                        axes: motion.axes,
                    }
                }
            }
            CheckAction::Request(Request::Grab { id, .. }) => {
                let p = seen(&at.0, &tcp, &d, off_px);
                Observation::Detection {
                    id,
                    result: if blind {
                        Err("no dark object".into())
                    } else {
                        Ok(tcpcal_procedure::TipMeasurement {
                            u_px: p.x,
                            v_px: p.y,
                            direction_deg: 90.0,
                            confidence: 1.0,
                            sigma_px: Some(0.01),
                            ball_radius_px: None,
                            backlight_clip: None,
                        })
                    },
                    full_size: (2048, 1600),
                }
            }
            other => return other,
        };
        check.handle(obs).unwrap();
    }
    panic!("the check did not finish");
}

#[test]
fn a_known_deviation_is_found_and_judged_against_the_tolerance() {
    for (d, pass) in [
        (Vector3::zeros(), true),
        (Vector3::new(0.05, -0.03, 0.04), true),
        (Vector3::new(0.2, 0.1, -0.2), false),
    ] {
        let CheckAction::Done(r) = run_with(d, None, false, 0.0, 1.0) else {
            panic!("no result")
        };
        let got = Vector3::from(r.deviation_mm);
        assert!((got - d).norm() < 1e-6, "{got} vs {d}");
        assert_eq!(r.passed, pass);
        assert_eq!(r.moves, 7);
        assert!(r.bound95_mm < 1e-6, "exact data: {}", r.bound95_mm);
        // With the robot's repeatability as a floor, exact data still has a bound.
        let CheckAction::Done(f) = run(d, None, false) else {
            panic!("no result")
        };
        assert!(
            f.bound95_mm > 0.01 && f.bound95_mm < 0.06,
            "{}",
            f.bound95_mm
        );
        let c = Vector3::from(r.corrected_tcp_mm);
        assert!((c - Vector3::new(1.0, -2.0, 150.0) - d).norm() < 1e-6);
    }
}

#[test]
fn a_refused_move_and_a_tip_never_found_fail_with_what_to_do() {
    match run(Vector3::zeros(), Some(3), false) {
        CheckAction::Failed(CheckError::Move(reason)) => assert!(reason.contains("status 20")),
        other => panic!("{other:?}"),
    }
    match run(Vector3::zeros(), None, true) {
        CheckAction::Failed(e @ CheckError::TipNotFound { view: 0, .. }) => {
            assert!(e.to_string().contains("recalibrate"), "{e}");
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        TcpCheck::new(CheckConfig {
            angle_deg: 90.0,
            ..CheckConfig::new([0.0; 3], ABC, SCALE)
        }),
        Err(CheckError::Config(_))
    ));
}

/// The calibration's pixel scale holds at the depth it was measured at (a pinhole's scale is
/// proportional to depth); the check measures its own where the tip is, so a stored scale
/// 6.7 % off (the twin's calibration: a ray step deeper) does not scale the deviation.
#[test]
fn the_check_measures_the_pixel_scale_where_the_tip_is() {
    let d = Vector3::new(0.2, -0.15, 0.18);
    for factor in [1.067, 0.95] {
        let CheckAction::Done(r) = run_with(d, None, false, 0.0, factor) else {
            panic!("no result")
        };
        assert!(r.scale_measured);
        let got = Vector3::from(r.deviation_mm);
        assert!(
            (got - d).norm() < 1e-6,
            "stored scale x{factor}: {got} vs {d}"
        );
        for (m, s) in r.scale_mm_per_px.iter().zip(SCALE) {
            assert!((m - s).abs() < 1e-9, "{m} vs {s}");
        }
        assert_eq!(r.moves, 7);
    }
}

/// With the calibration's reference pose the first move goes there (checked like every
/// move) and the turns are made about the stored TCP from it.
#[test]
fn the_check_starts_at_the_calibration_reference_pose() {
    let d = Vector3::new(0.1, 0.2, -0.15);
    let (flange0, _) = start();
    let reference = KukaFrame {
        x: flange0.x + 3.0,
        z: flange0.z - 2.0,
        ..flange0
    };
    let config = CheckConfig {
        robot_sigma_mm: 0.0,
        reference: Some(reference),
        ..CheckConfig::new(TCP, ABC, SCALE)
    };
    let mut targets = Vec::new();
    let CheckAction::Done(r) = run_config(d, None, false, config, Vector2::zeros(), &mut targets)
    else {
        panic!("no result")
    };
    assert_eq!(targets.first(), Some(&reference));
    assert!((Vector3::from(r.deviation_mm) - d).norm() < 1e-6, "{r:?}");
    assert_eq!(r.moves, tcpcal_procedure::check::CHECK_MOVES + 1);
    // The turns keep the stored TCP where it is at the reference pose.
    let at = |f: &KukaFrame| f.translation() + f.rotation() * Vector3::from(TCP);
    assert!((at(&targets[1]) - at(&reference)).norm() < 1e-6);
}

/// Without a reference pose (a TCP from `$TOOL_DATA` only) a tip off the image centre is
/// centred first; the result is the same.
#[test]
fn without_a_reference_the_tip_is_centred_first() {
    let d = Vector3::new(-0.12, 0.05, 0.2);
    let config = CheckConfig {
        robot_sigma_mm: 0.0,
        ..CheckConfig::new(TCP, ABC, SCALE)
    };
    let mut targets = Vec::new();
    let off = Vector2::new(400.0, -300.0);
    let CheckAction::Done(r) = run_config(d, None, false, config, off, &mut targets) else {
        panic!("no result")
    };
    assert!((Vector3::from(r.deviation_mm) - d).norm() < 1e-6, "{r:?}");
    assert_eq!(r.moves, tcpcal_procedure::check::CHECK_MOVES + 1);
    // The centring move is a translation that brings the (real) tip to the centre.
    let (flange0, _) = start();
    let back = Vector2::new(1024.0, 800.0) - seen(&flange0, &Vector3::from(TCP), &d, off);
    let r_pi = rotation_from_abc_deg(ABC[0], ABC[1], ABC[2]);
    let moved = r_pi.inverse() * (targets[0].translation() - flange0.translation());
    assert!(
        (moved.x - back.x * SCALE[0]).abs() < 1e-6 && (moved.y - back.y * SCALE[1]).abs() < 1e-6,
        "{moved} {back}"
    );
    assert_eq!(targets[0].rotation(), flange0.rotation());
}
