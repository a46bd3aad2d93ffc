//! The state machine fed by hand-written observations (no twin, no rendering): the lost-move
//! paths (the reply of a move lost, the re-read pose showing it did or did not run, a resend)
//! and the fallbacks (area of interest to full frame, grab again, smaller angles after the tip
//! left the view, lost frames, a refused move), and a whole calibration against a
//! side-looking orthographic camera computed in a few lines.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::{Point3, Vector3};
use tcpcal_geometry::KukaFrame;
use tcpcal_procedure::{
    Action, BoundTarget, DetectionProblem, Failure, MoveRequest, Observation, Procedure,
    ProcedureConfig, Request, StepName, TipMeasurement,
};
use tcpcal_robot::Axes;
use tcpcal_robot::testing::Scenario;

/// A start away from the wrist singularity of HOME (A5 = 0).
const START: Axes = Axes([0.0, -90.0, 90.0, 0.0, 30.0, 0.0]);

/// The KR 10 at [`START`]: the scripted robot's start.
fn start() -> Scenario {
    Scenario::kr10().from_axes(START)
}
/// Sensor size, px.
const SIZE: (usize, usize) = (2048, 2048);
/// Scale of the scripted camera, mm per px.
const MM_PER_PX: f64 = 0.02;
/// The tool of the scripted cell: TCP in the flange frame, mm.
const TCP: [f64; 3] = [2.0, -3.0, 150.0];

/// An orthographic camera looking along base +Y: u along base X, v along base -Z, with the
/// tip `offset_px` from the centre at the start pose.
struct Camera {
    origin: Vector3<f64>,
}

impl Camera {
    fn new(offset_px: [f64; 2]) -> Self {
        let tip = Self::tip_mm(&start().flange());
        let origin = tip - Vector3::new(offset_px[0] * MM_PER_PX, 0.0, -offset_px[1] * MM_PER_PX);
        Self { origin }
    }

    fn tip_mm(flange: &KukaFrame) -> Vector3<f64> {
        (flange.to_isometry() * Point3::new(TCP[0], TCP[1], TCP[2])).coords
    }

    /// Where the tip appears, px; the direction shank -> tip in the image, degrees.
    fn see(&self, flange: &KukaFrame) -> TipMeasurement {
        let d = Self::tip_mm(flange) - self.origin;
        let axis = flange.rotation() * Vector3::new(TCP[0], TCP[1], TCP[2]);
        TipMeasurement {
            u_px: SIZE.0 as f64 / 2.0 + d.x / MM_PER_PX,
            v_px: SIZE.1 as f64 / 2.0 - d.z / MM_PER_PX,
            direction_deg: libm::atan2(-axis.z, axis.x).to_degrees(),
            confidence: 1.0,
            sigma_px: Some(0.05),
            ball_radius_px: None,
            backlight_clip: None,
        }
    }
}

/// The scripted robot and camera: moves land exactly on their target.
struct Cell {
    camera: Camera,
    flange: KukaFrame,
    axes: Axes,
    /// Field of view half-width, px: outside it the detector finds nothing.
    fov_px: f64,
}

impl Cell {
    fn new(offset_px: [f64; 2]) -> Self {
        Self {
            camera: Camera::new(offset_px),
            flange: start().flange(),
            axes: start().start,
            fov_px: 1000.0,
        }
    }

    fn pose(&self, id: u64) -> Observation {
        Observation::Pose {
            id,
            flange: self.flange,
            axes: self.axes,
        }
    }

    fn arrive(&mut self, m: &MoveRequest) {
        self.flange = m.flange;
        self.axes = m.axes;
    }

    fn detection(&self, id: u64) -> Observation {
        let tip = self.camera.see(&self.flange);
        let (du, dv) = (
            tip.u_px - SIZE.0 as f64 / 2.0,
            tip.v_px - SIZE.1 as f64 / 2.0,
        );
        let result = if du.abs() < self.fov_px && dv.abs() < self.fov_px {
            Ok(tip)
        } else {
            Err("the tool tip is at or outside the image border".into())
        };
        Observation::Detection {
            id,
            result,
            full_size: SIZE,
        }
    }

    /// Answers one request the normal way.
    fn answer(&mut self, req: &Request) -> Observation {
        match req {
            Request::ReadPose { id } => self.pose(*id),
            Request::Move { id, motion } => {
                self.arrive(motion);
                Observation::MoveDone {
                    id: *id,
                    flange: self.flange,
                    axes: self.axes,
                }
            }
            Request::Grab { id, .. } => self.detection(*id),
        }
    }
}

fn next(p: &mut Procedure) -> Request {
    match p.poll() {
        Action::Request(r) => r.clone(),
        other => panic!("expected a request, got {other:?}"),
    }
}

/// Full frames, the thesis' 22.5 deg second-stage turns, every first-stage view centred and
/// two verification turns (as before issue 29), so that the tip checks after the first stage's centring moves and
/// the halved angles stay where these tests look for them; `adaptive()` is the default.
fn config() -> ProcedureConfig {
    ProcedureConfig {
        roi_px: 0,
        second_stage_max_angle_deg: None,
        stage1_usable_share: 0.0,
        verification_rotations: 2,
        ..ProcedureConfig::default()
    }
}

/// Reads the pose and the first frame: the procedure then asks for the first planar move.
fn to_first_move(p: &mut Procedure, cell: &mut Cell) -> (u64, MoveRequest) {
    for _ in 0..2 {
        let req = next(p);
        assert!(!matches!(req, Request::Move { .. }), "{req:?}");
        p.handle(cell.answer(&req)).unwrap();
    }
    match next(p) {
        Request::Move { id, motion } => (id, motion),
        other => panic!("expected the first planar move, got {other:?}"),
    }
}

/// The scripted cell with the tip `offset_px` from the centre and a new procedure on it.
fn script(offset_px: [f64; 2]) -> (Cell, Procedure) {
    (Cell::new(offset_px), Procedure::new(config()))
}

/// To the first planar move, whose reply is then lost: the procedure reads the pose to find
/// out whether it ran. The move and the id of that read.
fn first_move_lost(p: &mut Procedure, cell: &mut Cell) -> (MoveRequest, u64) {
    let (id, motion) = to_first_move(p, cell);
    p.handle(Observation::ReplyLost { id }).unwrap();
    (motion, read_id(p))
}

fn read_id(p: &mut Procedure) -> u64 {
    match next(p) {
        Request::ReadPose { id } => id,
        other => panic!("expected a pose read, got {other:?}"),
    }
}

#[test]
fn lost_reply_of_a_move_that_ran_is_not_repeated() {
    let (mut cell, mut p) = script([10.0, 5.0]);
    let (id, motion) = to_first_move(&mut p, &mut cell);
    cell.arrive(&motion);
    p.handle(Observation::ReplyLost { id }).unwrap();
    let read = read_id(&mut p);
    p.handle(cell.pose(read)).unwrap();
    assert!(matches!(next(&mut p), Request::Grab { .. }));
    assert_eq!(p.moves(), 1);
}

#[test]
fn lost_move_that_did_not_run_is_resent_once_then_fails() {
    let (mut cell, mut p) = script([10.0, 5.0]);
    let (motion, read) = first_move_lost(&mut p, &mut cell);
    p.handle(cell.pose(read)).unwrap();
    // The same target, checked again, not counted twice.
    let (id, resent) = match next(&mut p) {
        Request::Move { id, motion } => (id, motion),
        other => panic!("expected the move again, got {other:?}"),
    };
    assert_eq!(resent.flange, motion.flange);
    assert_eq!(p.moves(), 1);
    // Lost again and still not run: never a second resend.
    p.handle(Observation::ReplyLost { id }).unwrap();
    let read = read_id(&mut p);
    p.handle(cell.pose(read)).unwrap();
    match p.poll() {
        Action::Failed(Failure::RobotNotWhereExpected { step, .. }) => {
            assert_eq!(*step, StepName::CameraBase);
        }
        other => panic!("expected RobotNotWhereExpected, got {other:?}"),
    }
}

#[test]
fn lost_move_that_ended_elsewhere_fails_with_the_distance() {
    let (mut cell, mut p) = script([10.0, 5.0]);
    let (_, read) = first_move_lost(&mut p, &mut cell);
    let mut moved = cell.flange;
    moved.z += 10.0;
    cell.flange = moved;
    p.handle(cell.pose(read)).unwrap();
    match p.poll() {
        Action::Failed(f @ Failure::RobotNotWhereExpected { distance_mm, .. }) => {
            assert!(*distance_mm > 5.0, "{distance_mm}");
            assert!(f.to_string().contains("nobody jogged it"), "{f}");
        }
        other => panic!("expected RobotNotWhereExpected, got {other:?}"),
    }
}

#[test]
fn a_controller_that_never_answers_the_pose_read_is_lost() {
    let (mut cell, mut p) = script([10.0, 5.0]);
    let (id, _) = to_first_move(&mut p, &mut cell);
    p.handle(Observation::ReplyLost { id }).unwrap();
    for _ in 0..3 {
        let read = read_id(&mut p);
        p.handle(Observation::ReplyLost { id: read }).unwrap();
    }
    assert!(matches!(
        p.poll(),
        Action::Failed(Failure::ControllerLost { .. })
    ));
}

#[test]
fn refused_move_and_lost_frames_fail_with_what_to_do() {
    let (mut cell, mut p) = script([10.0, 5.0]);
    let (id, _) = to_first_move(&mut p, &mut cell);
    p.handle(Observation::MoveRefused {
        id,
        reason: "status 20".into(),
    })
    .unwrap();
    assert!(p.failure().unwrap().to_string().contains("pendant"));

    let mut p = Procedure::new(config());
    let read = read_id(&mut p);
    p.handle(cell.pose(read)).unwrap();
    for _ in 0..3 {
        let id = next(&mut p).id();
        p.handle(Observation::FrameLost { id }).unwrap();
    }
    match p.failure() {
        Some(f @ Failure::Detection { reason, .. }) => {
            assert!(reason.to_string().contains("cable"), "{f}");
        }
        other => panic!("expected a detection failure, got {other:?}"),
    }
}

#[test]
fn missed_tip_in_the_area_of_interest_is_looked_for_in_the_full_frame_then_again() {
    // The first area of interest comes once the camera base gave the pixel scale: in the
    // centring after the first planar moves.
    let mut cell = Cell::new([10.0, 5.0]);
    let mut p = Procedure::new(ProcedureConfig::default());
    let mut grabs = Vec::new();
    for _ in 0..200 {
        let req = next(&mut p);
        if let Request::Grab { roi: Some(_), .. } = req {
            break;
        }
        if let Request::Grab { roi: None, .. } = req {
            grabs.push(p.step());
        }
        p.handle(cell.answer(&req)).unwrap();
    }
    // No crop before the scale is known: the start and the three planar moves were whole.
    assert_eq!(grabs.len(), 4, "{grabs:?}");
    assert!(
        grabs
            .iter()
            .all(|s| matches!(s, StepName::Start | StepName::CameraBase)),
        "{grabs:?}"
    );
    assert_eq!(p.step(), StepName::Centring);
    let no_tip = |id| Observation::Detection {
        id,
        result: Err("no dark object found".into()),
        full_size: SIZE,
    };
    let mut rois = Vec::new();
    let back = loop {
        match next(&mut p) {
            Request::Grab { id, roi } => {
                rois.push(roi.is_some());
                p.handle(no_tip(id)).unwrap();
            }
            Request::Move { id, motion } => break (id, motion),
            other @ Request::ReadPose { .. } => {
                panic!("expected a grab or the way back, got {other:?}")
            }
        }
    };
    // The area of interest, the full frame, the full frame again (detection_attempts = 2),
    // then the detector's reason (there is no move to make smaller in the centring), given
    // once the robot is back where it started.
    assert_eq!(rois, [true, false, false]);
    assert!(p.failure().is_none());
    for k in 0..6 {
        assert!(
            (back.1.axes.0[k] - START.0[k]).abs() < 1e-6,
            "{:?}",
            back.1.axes
        );
    }
    cell.arrive(&back.1);
    p.handle(Observation::MoveDone {
        id: back.0,
        flange: cell.flange,
        axes: cell.axes,
    })
    .unwrap();
    match p.failure() {
        Some(Failure::Detection { step, reason }) => {
            assert_eq!(*step, StepName::Centring);
            assert_eq!(reason.to_string(), "no dark object found");
        }
        other => panic!("expected a detection failure, got {other:?}"),
    }
}

#[test]
fn a_tip_missed_after_the_first_planar_move_means_shorter_moves() {
    let mut cell = Cell::new([10.0, 5.0]);
    let mut p = Procedure::new(ProcedureConfig::default());
    let (id, motion) = to_first_move(&mut p, &mut cell);
    let start = cell.flange;
    cell.arrive(&motion);
    p.handle(Observation::MoveDone {
        id,
        flange: cell.flange,
        axes: cell.axes,
    })
    .unwrap();
    let no_tip = |id| Observation::Detection {
        id,
        result: Err("no dark object found".into()),
        full_size: SIZE,
    };
    let rois: Vec<bool> = (0..2)
        .map(|_| {
            let req = next(&mut p);
            let Request::Grab { id, roi } = req else {
                panic!("expected a grab, got {req:?}");
            };
            p.handle(no_tip(id)).unwrap();
            roi.is_some()
        })
        .collect();
    // Before the pixel scale is known every frame is whole: the full frame, again
    // (detection_attempts = 2), then shorter planar moves from the start pose (the tip may
    // have left a small view) ...
    assert_eq!(rois, [false, false]);
    assert!(p.failure().is_none(), "{:?}", p.failure());
    let mut steps_mm = Vec::new();
    for _ in 0..200 {
        if p.failure().is_some() {
            break;
        }
        match next(&mut p) {
            Request::Move { id, motion } => {
                cell.arrive(&motion);
                steps_mm.push((cell.flange.translation() - start.translation()).norm());
                p.handle(Observation::MoveDone {
                    id,
                    flange: cell.flange,
                    axes: cell.axes,
                })
                .unwrap();
            }
            Request::Grab { id, .. } => p.handle(no_tip(id)).unwrap(),
            other @ Request::ReadPose { .. } => p.handle(cell.answer(&other)).unwrap(),
        }
    }
    // ... each half as long (5 mm -> 2.5, 1.25, 0.625, 0.3125), then the way back to the
    // start pose, then the reason.
    assert_eq!(steps_mm.len(), 5, "{steps_mm:?}");
    assert!(steps_mm[4] < 1e-9, "{steps_mm:?}");
    for (k, d) in steps_mm.iter().take(4).enumerate() {
        let want = 5.0 / f64::from(2u32 << k);
        assert!((d - want).abs() < 1e-6, "move {k}: {d} mm, want {want}");
    }
    match p.failure() {
        Some(Failure::Detection { step, reason }) => {
            assert_eq!(*step, StepName::CameraBase);
            assert_eq!(reason.to_string(), "no dark object found");
        }
        other => panic!("expected a detection failure, got {other:?}"),
    }
}

/// Drives the procedure against `cell` to the end; returns the result or the failure and
/// the rotation angle (deg) of each move that turned the flange.
fn calibrate(p: &mut Procedure, cell: &mut Cell) -> (Result<[f64; 3], Failure>, Vec<f64>) {
    let mut turns = Vec::new();
    for _ in 0..2000 {
        let req = match p.poll() {
            Action::Request(r) => r.clone(),
            Action::Done(r) => return (Ok([r.tool.x, r.tool.y, r.tool.z]), turns),
            Action::Failed(f) => return (Err(f.clone()), turns),
            Action::Paused => panic!("paused"),
        };
        if let Request::Move { motion, .. } = &req {
            let turn = cell.flange.rotation().angle_to(&motion.flange.rotation());
            if turn > 1e-9 {
                turns.push(turn.to_degrees());
            }
        }
        let obs = cell.answer(&req);
        p.handle(obs).unwrap();
    }
    panic!("the procedure did not end");
}

#[test]
fn exact_observations_give_the_exact_tcp() {
    let (mut cell, mut p) = script([80.0, -60.0]);
    let (tcp, _) = calibrate(&mut p, &mut cell);
    let tcp = tcp.unwrap();
    for k in 0..3 {
        assert!((tcp[k] - TCP[k]).abs() < 1e-3, "{tcp:?}");
    }
    assert_eq!(p.progress().step, StepName::Finished);
}

#[test]
fn the_setups_views_of_the_reference_point_join_the_final_least_squares() {
    let (mut cell, mut p) = script([80.0, -60.0]);
    let (tcp, _) = calibrate(&mut p, &mut cell);
    assert!(tcp.is_ok(), "{tcp:?}");
    let Action::Done(r) = p.poll() else {
        panic!("no result")
    };
    let orientations = match r.bound_target {
        Some(
            BoundTarget::Reached { orientations, .. }
            | BoundTarget::NotReached { orientations, .. },
        ) => orientations,
        None => panic!("no bound target"),
    };
    // The exact camera needs no centring after a turn: the second stage alone gives the
    // reference view, one per orientation and one per verification turn. The first
    // stage's view after its turn about the optical axis (re-centred, at the reference
    // depth) joins them.
    let second_stage = 1 + orientations + config().verification_rotations;
    assert!(
        r.observations > second_stage,
        "{} observations, {second_stage} from the second stage and the verification",
        r.observations
    );
    for k in 0..3 {
        assert!(
            ([r.tool.x, r.tool.y, r.tool.z][k] - TCP[k]).abs() < 1e-3,
            "{:?}",
            r.tool
        );
    }
}

#[test]
fn tip_leaving_the_view_in_the_first_stage_halves_the_angle() {
    // 4 deg about the flange moves the tip ~10 mm (500 px): outside a 300 px half-width.
    let mut cell = Cell::new([10.0, 5.0]);
    cell.fov_px = 300.0;
    let cfg = ProcedureConfig {
        first_stage_angle_deg: 4.0,
        ..config()
    };
    let mut p = Procedure::new(cfg);
    let (tcp, turns) = calibrate(&mut p, &mut cell);
    assert!(tcp.is_ok(), "{tcp:?}");
    assert!((turns[0] - 4.0).abs() < 1e-6, "{turns:?}");
    // The tip came back at 2 deg after the first try was lost.
    assert!(turns.iter().any(|a| (a - 2.0).abs() < 1e-6), "{turns:?}");
}

#[test]
fn tip_leaving_the_view_with_no_smaller_angle_left_fails() {
    let mut cell = Cell::new([10.0, 5.0]);
    cell.fov_px = 300.0;
    let cfg = ProcedureConfig {
        first_stage_angle_deg: 4.0,
        min_angle_deg: 3.0,
        ..config()
    };
    let mut p = Procedure::new(cfg);
    let (tcp, _) = calibrate(&mut p, &mut cell);
    match tcp {
        Err(Failure::TipLeftView { step, angle_deg }) => {
            assert_eq!(step, StepName::FirstStage);
            assert_eq!(angle_deg, 4.0);
        }
        other => panic!("expected TipLeftView, got {other:?}"),
    }
}

#[test]
fn a_rotation_no_angle_of_which_passes_the_check_fails_with_the_check_reason() {
    // The motion check allows only tiny rotations: the first stage finds no angle.
    let mut cfg = config();
    cfg.motion.max_step_deg = 0.1;
    let mut cell = Cell::new([10.0, 5.0]);
    let mut p = Procedure::new(cfg);
    let (tcp, _) = calibrate(&mut p, &mut cell);
    match tcp {
        Err(f @ Failure::MotionCheck { step, .. }) => {
            assert_eq!(step, StepName::FirstStage);
            let typed = match &f {
                Failure::MotionCheck { reason, .. } => reason.typed().cloned(),
                _ => None,
            };
            assert!(
                matches!(
                    typed,
                    Some(tcpcal_procedure::types::CheckProblem::Motion(_))
                ),
                "{f}"
            );
            // The source chain reaches the robot crate's error.
            let source = std::error::Error::source(&f).map(ToString::to_string);
            assert!(
                source.is_some_and(|s| s.contains("motion too large")),
                "{f}"
            );
        }
        other => panic!("expected a motion-check failure, got {other:?}"),
    }
}

#[test]
fn tip_lost_in_the_second_stage_and_in_verification_uses_a_smaller_angle() {
    // Wide second-stage rotations (22.5 deg about the TCP) are fine; make the tip vanish
    // for the first wide rotation and for the first verification rotation.
    let (mut cell, mut p) = script([10.0, 5.0]);
    let mut lost_stage2 = false;
    let mut lost_verify = false;
    let mut turns_after = Vec::new();
    loop {
        let req = match p.poll() {
            Action::Request(r) => r.clone(),
            Action::Done(_) => break,
            other => panic!("{other:?}"),
        };
        let step = p.step();
        if let Request::Move { motion, .. } = &req {
            let turn = cell.flange.rotation().angle_to(&motion.flange.rotation());
            if lost_stage2 && turn > 1e-9 {
                turns_after.push((step, turn.to_degrees()));
            }
        }
        let mut obs = cell.answer(&req);
        if let Observation::Detection { id, .. } = obs {
            let rotated = cell
                .flange
                .rotation()
                .angle_to(&start().flange().rotation())
                > 0.2;
            let lose = (step == StepName::SecondStage && rotated && !lost_stage2)
                || (step == StepName::Verification && !lost_verify);
            if lose {
                obs = Observation::Detection {
                    id,
                    result: Err("scripted loss".into()),
                    full_size: SIZE,
                };
                // Lost for both attempts, then the procedure must pick a smaller angle.
                if let Request::Grab { id: again, .. } = {
                    p.handle(obs).unwrap();
                    next(&mut p)
                } {
                    p.handle(Observation::Detection {
                        id: again,
                        result: Err("scripted loss".into()),
                        full_size: SIZE,
                    })
                    .unwrap();
                }
                if step == StepName::SecondStage {
                    lost_stage2 = true;
                } else {
                    lost_verify = true;
                }
                continue;
            }
        }
        p.handle(obs).unwrap();
    }
    assert!(lost_stage2 && lost_verify);
    let r = p.result().unwrap();
    assert!((r.tool.z - TCP[2]).abs() < 1e-3, "{:?}", r.tool);
    assert_eq!(r.verification_residuals_mm.len(), 2);
    // After the loss the second stage turned back by about half of 22.5 deg.
    assert!(
        turns_after
            .iter()
            .any(|(s, a)| *s == StepName::SecondStage && (a - 11.25).abs() < 0.5),
        "{turns_after:?}"
    );
}

#[test]
fn a_restored_failure_keeps_its_text_without_the_type() {
    let mut cfg = config();
    cfg.motion.max_step_deg = 0.1;
    let mut cell = Cell::new([10.0, 5.0]);
    let mut p = Procedure::new(cfg);
    let _ = calibrate(&mut p, &mut cell);
    let json = serde_json::to_string(&p).unwrap();
    let restored: Procedure = serde_json::from_str(&json).unwrap();
    let (a, b) = (p.failure().unwrap(), restored.failure().unwrap());
    assert_eq!(a.to_string(), b.to_string());
    match b {
        Failure::MotionCheck { reason, .. } => assert!(reason.typed().is_none()),
        other => panic!("{other:?}"),
    }
}

// ---------------------------------------------------------------------------------------
// The tip checks: precision (95 % radius) and agreement with the tip a translation predicts

/// What a tampering hook is told about each detection: the step, whether the move before it
/// was a pure translation, and how many grabs since that move came before this one.
#[derive(Debug, Clone, Copy)]
struct Seen {
    step: StepName,
    after_translation: bool,
    grab: usize,
}

/// Like [`calibrate`], letting `tamper` change each detected tip; returns the outcome and
/// every progress message.
fn calibrate_tampered(
    p: &mut Procedure,
    cell: &mut Cell,
    mut tamper: impl FnMut(Seen, &mut TipMeasurement),
) -> (Result<[f64; 3], Failure>, Vec<String>) {
    let mut messages = Vec::new();
    let mut after_translation = false;
    let mut grab = 0;
    for _ in 0..2000 {
        let req = match p.poll() {
            Action::Request(r) => r.clone(),
            Action::Done(r) => return (Ok([r.tool.x, r.tool.y, r.tool.z]), messages),
            Action::Failed(f) => return (Err(f.clone()), messages),
            Action::Paused => panic!("paused"),
        };
        if let Request::Move { motion, .. } = &req {
            after_translation = cell.flange.rotation().angle_to(&motion.flange.rotation()) < 1e-9;
            grab = 0;
        }
        let step = p.step();
        let mut obs = cell.answer(&req);
        if let Observation::Detection {
            result: Ok(tip), ..
        } = &mut obs
        {
            tamper(
                Seen {
                    step,
                    after_translation,
                    grab,
                },
                tip,
            );
            grab += 1;
        }
        p.handle(obs).unwrap();
        messages.push(p.progress().message);
    }
    panic!("the procedure did not end");
}

/// The untampered result of the cell the tip-check tests use.
fn reference_tcp() -> [f64; 3] {
    let (mut cell, mut p) = script([80.0, -60.0]);
    let (tcp, _) = calibrate_tampered(&mut p, &mut cell, |_, _| {});
    assert_eq!(p.tip_checks().rejected, 0);
    tcp.unwrap()
}

/// The first grab after a first-stage centring move: a translation of ~130 px (1 deg about
/// the flange moves the tip of a 150 mm tool 2.6 mm), after which a tip 30 px off is outside
/// the limit (5 px + 15 % of 130 px). The first centring move after the camera base is
/// longer (~300 px): a 30 px error there passes, and the next move's check catches it.
fn first_after_centring_move(s: Seen) -> bool {
    s.step == StepName::FirstStage && s.after_translation && s.grab == 0
}

/// A calibration whose first tip after a first-stage centring move is changed by `change`
/// (once: the grab again sees the true tip).
fn calibrate_with_one_bad_tip(
    p: &mut Procedure,
    cell: &mut Cell,
    change: impl Fn(&mut TipMeasurement),
) -> (Result<[f64; 3], Failure>, Vec<String>) {
    let mut done = false;
    let out = calibrate_tampered(p, cell, |s, tip| {
        if first_after_centring_move(s) && !done {
            change(tip);
            done = true;
        }
    });
    assert!(done, "no tip after a first-stage centring move was seen");
    out
}

#[test]
fn an_imprecise_detection_is_grabbed_again_and_the_next_one_used() {
    let (mut cell, mut p) = script([80.0, -60.0]);
    let (tcp, messages) =
        calibrate_with_one_bad_tip(&mut p, &mut cell, |tip| tip.sigma_px = Some(2.0));
    // The re-grab's tip is the one used: the result is exactly the untampered one.
    assert_eq!(tcp.unwrap(), reference_tcp());
    assert_eq!(p.tip_checks().rejected, 1);
    assert!(
        messages
            .iter()
            .any(|m| m.contains("95 % radius 4.90 px > 1.00 px") && m.contains("grabbing again")),
        "{messages:?}"
    );
}

#[test]
fn a_tip_that_stays_imprecise_fails_with_what_to_check() {
    let (mut cell, mut p) = script([80.0, -60.0]);
    let (tcp, _) = calibrate_tampered(&mut p, &mut cell, |s, tip| {
        if s.step == StepName::FirstStage {
            tip.sigma_px = Some(1.3);
        }
    });
    let f = tcp.unwrap_err();
    match &f {
        Failure::Detection { step, reason } => {
            assert_eq!(*step, StepName::FirstStage);
            match reason.typed() {
                Some(DetectionProblem::Imprecise {
                    radius95_px,
                    limit_px,
                    images,
                }) => {
                    assert!((radius95_px - 1.3 * 2.4477).abs() < 1e-3, "{radius95_px}");
                    assert_eq!((*limit_px, *images), (1.0, 2));
                }
                other => panic!("expected Imprecise, got {other:?}"),
            }
        }
        other => panic!("expected a detection failure, got {other:?}"),
    }
    let text = f.to_string();
    assert!(
        text.contains("precisely enough: 95 % radius 3.18 px > 1.00 px in 2 images")
            && text.contains("check focus, backlight and clutter near the tip"),
        "{text}"
    );
}

#[test]
fn a_tip_imprecise_behind_a_clipped_backlight_says_to_lower_the_exposure() {
    let (mut cell, mut p) = script([80.0, -60.0]);
    let clip = tcpcal_procedure::BacklightClip {
        saturated_share: 0.93,
        edge_shift_sd_px: 0.8,
    };
    let (tcp, _) = calibrate_tampered(&mut p, &mut cell, |s, tip| {
        if s.step == StepName::FirstStage {
            tip.sigma_px = Some(1.3);
            tip.backlight_clip = Some(clip);
        }
    });
    let f = tcp.unwrap_err();
    match &f {
        Failure::Detection { reason, .. } => match reason.typed() {
            Some(DetectionProblem::ClippedBacklight {
                saturated_pct,
                edge_shift_sd_px,
                images,
                ..
            }) => {
                assert!((saturated_pct - 93.0).abs() < 1e-9, "{saturated_pct}");
                assert_eq!((*edge_shift_sd_px, *images), (0.8, 2));
            }
            other => panic!("expected ClippedBacklight, got {other:?}"),
        },
        other => panic!("expected a detection failure, got {other:?}"),
    }
    let text = f.to_string();
    assert!(
        text.contains("95 % radius 3.18 px > 1.00 px in 2 images, with 93 % of the background")
            && text.contains("lower the exposure, gain or backlight")
            && text.contains("--camera-response"),
        "{text}"
    );
}

#[test]
fn a_confident_tip_30_px_off_after_a_translation_is_grabbed_again_never_used() {
    let (mut cell, mut p) = script([80.0, -60.0]);
    let (tcp, messages) = calibrate_with_one_bad_tip(&mut p, &mut cell, |tip| tip.u_px += 30.0);
    assert_eq!(tcp.unwrap(), reference_tcp());
    assert_eq!(p.tip_checks().rejected, 1);
    assert!(
        messages
            .iter()
            .any(|m| m.contains("tip 30.0 px from where the move must have put it")),
        "{messages:?}"
    );
}

#[test]
fn a_confident_tip_that_stays_30_px_off_fails_with_the_disagreement() {
    let (mut cell, mut p) = script([80.0, -60.0]);
    let (tcp, _) = calibrate_tampered(&mut p, &mut cell, |s, tip| {
        if s.step == StepName::FirstStage && s.after_translation {
            tip.u_px += 30.0;
        }
    });
    let f = tcp.unwrap_err();
    match &f {
        Failure::Detection { step, reason } => {
            assert_eq!(*step, StepName::FirstStage);
            match reason.typed() {
                Some(DetectionProblem::Disagrees {
                    offset_px,
                    limit_px,
                    images,
                }) => {
                    assert!((offset_px - 30.0).abs() < 0.1, "{offset_px}");
                    assert!(*limit_px < 30.0, "{limit_px}");
                    assert_eq!(*images, 2);
                }
                other => panic!("expected Disagrees, got {other:?}"),
            }
        }
        other => panic!("expected a detection failure, got {other:?}"),
    }
    assert!(
        f.to_string()
            .contains("check that the camera and the tool are fixed")
    );
    // Nothing after the failure: no result, and the last TCP estimate is not a result.
    assert!(p.result().is_none());
}

#[test]
fn a_detection_without_sigma_is_used_unless_required() {
    let (mut cell, mut p) = script([80.0, -60.0]);
    let (tcp, _) = calibrate_tampered(&mut p, &mut cell, |_, tip| tip.sigma_px = None);
    assert_eq!(tcp.unwrap(), reference_tcp());
    assert!(p.tip_checks().without_sigma > 0);

    let mut cell = Cell::new([80.0, -60.0]);
    let mut p = Procedure::new(ProcedureConfig {
        require_tip_sigma: true,
        ..config()
    });
    let (tcp, _) = calibrate_tampered(&mut p, &mut cell, |_, tip| tip.sigma_px = None);
    match tcp {
        Err(Failure::Detection { reason, .. }) => {
            assert_eq!(reason.typed(), Some(&DetectionProblem::NoSigma));
        }
        other => panic!("expected NoSigma, got {other:?}"),
    }
}

#[test]
fn a_non_finite_or_negative_sigma_is_refused() {
    let (mut cell, mut p) = script([10.0, 5.0]);
    let (tcp, _) = calibrate_tampered(&mut p, &mut cell, |_, tip| tip.sigma_px = Some(-1.0));
    match tcp {
        Err(Failure::Detection { reason, .. }) => {
            assert_eq!(reason.typed(), Some(&DetectionProblem::NonFinite));
        }
        other => panic!("expected NonFinite, got {other:?}"),
    }
}

#[test]
fn measurements_and_configs_older_than_sigma_still_parse() {
    let tip: TipMeasurement =
        serde_json::from_str(r#"{"u_px":1.0,"v_px":2.0,"direction_deg":90.0,"confidence":1.0}"#)
            .unwrap();
    assert_eq!(tip.sigma_px, None);
    // A missing sigma is not written either, so older readers parse new measurements.
    assert!(!serde_json::to_string(&tip).unwrap().contains("sigma"));
    let cfg: ProcedureConfig = serde_json::from_str(r#"{"roi_px":0}"#).unwrap();
    assert_eq!(
        cfg.max_tip_radius95_px,
        ProcedureConfig::default().max_tip_radius95_px
    );
}

/// The default configuration (issue 29: views where they fall, turns chosen by what they
/// teach, a stop at the target bound) with full frames.
fn adaptive() -> ProcedureConfig {
    ProcedureConfig {
        roi_px: 0,
        ..ProcedureConfig::default()
    }
}

/// A whole run: the result, each move's (step, request, turn in deg), the messages.
type Logged = (
    Result<tcpcal_procedure::CalibrationResult, Failure>,
    Vec<(StepName, MoveRequest, f64)>,
    Vec<String>,
);

/// Runs to the end, answering every request the normal way, changing the tip of each
/// detection with `tamper` (given the step and the number of detections so far); the
/// result, each move's (step, request, turn in deg) and the progress messages.
fn calibrate_logged(
    p: &mut Procedure,
    cell: &mut Cell,
    mut tamper: impl FnMut(StepName, usize, &mut TipMeasurement),
) -> Logged {
    let (mut moves, mut messages, mut seen) = (Vec::new(), Vec::new(), 0);
    for _ in 0..2000 {
        let req = match p.poll() {
            Action::Request(r) => r.clone(),
            Action::Done(r) => return (Ok(r.clone()), moves, messages),
            Action::Failed(f) => return (Err(f.clone()), moves, messages),
            Action::Paused => panic!("paused"),
        };
        if let Request::Move { motion, .. } = &req {
            let turn = cell.flange.rotation().angle_to(&motion.flange.rotation());
            moves.push((p.step(), *motion, turn.to_degrees()));
            messages.push(p.progress().message);
        }
        let step = p.step();
        let mut obs = cell.answer(&req);
        if let Observation::Detection {
            result: Ok(tip), ..
        } = &mut obs
        {
            tamper(step, seen, tip);
            seen += 1;
        }
        p.handle(obs).unwrap();
    }
    panic!("the procedure did not end");
}

fn exact(r: &tcpcal_procedure::CalibrationResult) -> bool {
    (r.tool.x - TCP[0]).abs() < 1e-3
        && (r.tool.y - TCP[1]).abs() < 1e-3
        && (r.tool.z - TCP[2]).abs() < 1e-3
}

#[test]
fn the_second_stage_stops_once_the_bound_is_below_the_target() {
    let (mut cell, _) = script([80.0, -60.0]);
    let mut p = Procedure::new(adaptive());
    let (r, moves, messages) = calibrate_logged(&mut p, &mut cell, |_, _, _| {});
    let r = r.unwrap();
    assert!(exact(&r), "{:?}", r.tool);
    let target = ProcedureConfig::default().target_bound95_mm;
    let Some(tcpcal_procedure::BoundTarget::Reached { orientations, .. }) = r.bound_target else {
        panic!("{:?}", r.bound_target);
    };
    assert!(r.bound95_mm <= target, "{}", r.bound95_mm);
    // Far fewer views than the 35 of the fixed plan, and no fewer than the stop allows.
    assert!((4..=15).contains(&orientations), "{orientations}");
    let stage2 = moves
        .iter()
        .filter(|(s, _, t)| *s == StepName::SecondStage && *t > 1e-6)
        .count();
    assert_eq!(stage2, orientations, "{moves:?}");
    // Each turn says why it was chosen, with the bound it is predicted to leave.
    assert!(
        messages
            .iter()
            .filter(|m| m.starts_with("second stage: view"))
            .all(|m| m.contains("is the largest; predicted 95 % bound")),
        "{messages:?}"
    );
    // The progress showed the bound on its way to the target.
    assert_eq!(p.progress().target_bound95_mm, target);
    assert!(p.progress().bound95_mm.is_some_and(|b| b <= target));
}

#[test]
fn a_target_out_of_reach_ends_with_the_bound_and_the_reason() {
    let (mut cell, _) = script([80.0, -60.0]);
    // No move budget: the plan's rotations are the cap here.
    let mut p = Procedure::new(ProcedureConfig {
        target_bound95_mm: 1e-4,
        passes: 2,
        move_budget: usize::MAX,
        ..adaptive()
    });
    let (r, _, _) = calibrate_logged(&mut p, &mut cell, |_, _, _| {});
    // Not a failure: the result is usable with its own bound.
    let r = r.unwrap();
    assert!(exact(&r), "{:?}", r.tool);
    match r.bound_target {
        Some(tcpcal_procedure::BoundTarget::NotReached {
            orientations,
            reason,
            target_mm,
        }) => {
            assert_eq!(target_mm, 1e-4);
            // Every orientation of the two passes' plan was made: six turns about the plain
            // axes and eight about the mixed ones each and, once no turn was left, the
            // passes' reference orientations.
            assert_eq!(orientations, 30);
            assert_eq!(reason, tcpcal_procedure::BoundShortfall::RotationsUsed);
        }
        other => panic!("{other:?}"),
    }
    assert!(r.bound95_mm > 1e-4);
    let text = r.bound_target.unwrap().to_string();
    assert!(text.contains("usable with its own bound"), "{text}");
}

#[test]
fn a_turn_the_motion_check_refuses_is_not_requested_the_next_best_is() {
    // A6 may not pass +4 deg: the turns about the optical axis one way are refused beyond
    // that; the others, and the smaller ones, are taken instead.
    let mut cfg = adaptive();
    cfg.motion.limits.max_deg[5] = 4.0;
    let (mut cell, _) = script([80.0, -60.0]);
    let mut p = Procedure::new(cfg);
    let (r, moves, _) = calibrate_logged(&mut p, &mut cell, |_, _, _| {});
    let r = r.unwrap();
    assert!(exact(&r), "{:?}", r.tool);
    assert!(
        moves.iter().all(|(_, m, _)| m.axes.0[5] <= 4.0 + 1e-9),
        "{moves:?}"
    );
    // The unlimited run turns A6 beyond 4 deg in the second stage: the limit changed what
    // was chosen.
    let (mut cell, _) = script([80.0, -60.0]);
    let mut free = Procedure::new(adaptive());
    let (_, free_moves, _) = calibrate_logged(&mut free, &mut cell, |_, _, _| {});
    assert!(free_moves.iter().any(|(_, m, _)| m.axes.0[5] > 4.0 + 1e-9));
}

#[test]
fn a_view_outside_the_models_part_of_the_image_is_centred_first() {
    // One first-stage view 3 px off: the rough TCP is then some 3 mm off, and the first
    // wide turn about it puts the tip beyond the 60 px where views are used as they fall.
    let (mut cell, _) = script([80.0, -60.0]);
    let mut p = Procedure::new(adaptive());
    let mut changed = false;
    let (r, moves, _) = calibrate_logged(&mut p, &mut cell, |step, _, tip| {
        if step == StepName::FirstStage && !changed {
            tip.u_px += 3.0;
            changed = true;
        }
    });
    assert!(changed);
    let r = r.unwrap();
    // The first stage's views do not enter the least squares: the result is exact.
    assert!(exact(&r), "{:?}", r.tool);
    let recentred = moves
        .iter()
        .filter(|(s, _, t)| *s == StepName::SecondStage && *t < 1e-6)
        .count();
    assert!(recentred >= 1, "{moves:?}");
}

#[test]
fn a_planar_move_goes_the_way_that_leaves_an_axis_more_room() {
    // Reaching out along base X lowers A3; with A3 only 5 deg above its lower limit the
    // first planar move goes the other way.
    let first_move = |limit: Option<f64>| {
        let mut cfg = adaptive();
        if let Some(l) = limit {
            cfg.motion.limits.min_deg[2] = l;
        }
        let (mut cell, mut p) = (Cell::new([10.0, 5.0]), Procedure::new(cfg));
        let (_, motion) = to_first_move(&mut p, &mut cell);
        (motion.axes.0[2], motion.flange.x - cell.flange.x)
    };
    let (free_a3, free_dx) = first_move(None);
    assert!(free_dx > 0.0 && free_a3 < START.0[2], "{free_dx} {free_a3}");
    let (a3, dx) = first_move(Some(START.0[2] - 5.0));
    assert!((dx + 5.0).abs() < 1e-6, "{dx}");
    assert!(a3 > START.0[2], "A3 {} -> {a3}", START.0[2]);
}

#[test]
fn views_that_scatter_more_than_the_model_end_the_second_stage_with_that_reason() {
    // Tips scattered by up to 1 px (0.02 mm) where the noise model expects 0.011 mm: a 0.01 mm
    // bound would need far more views than the plan holds, so the second stage ends soon
    // after ten views (of the plan's 35) with its bound and the scatter as the reason, not
    // with a failure. The plan without the mixed axes' turns: with them (75 orientations,
    // each teaching more) the 0.01 mm bound is within reach (39 views).
    let (mut cell, _) = script([80.0, -60.0]);
    // No move budget: the scatter is what ends the second stage here.
    let mut p = Procedure::new(ProcedureConfig {
        target_bound95_mm: 0.01,
        move_budget: usize::MAX,
        mixed_axes: false,
        ..adaptive()
    });
    let (r, _, _) = calibrate_logged(&mut p, &mut cell, |step, k, tip| {
        if step == StepName::SecondStage {
            let s = ((k * 7919) % 11) as f64 / 5.0 - 1.0;
            tip.u_px += s;
            tip.v_px -= s;
        }
    });
    let r = r.unwrap();
    match r.bound_target {
        Some(tcpcal_procedure::BoundTarget::NotReached {
            orientations,
            reason:
                tcpcal_procedure::BoundShortfall::Scatter {
                    residual_sigma_mm,
                    model_sigma_mm,
                },
            ..
        }) => {
            assert!((10..=14).contains(&orientations), "{orientations}");
            assert!(
                residual_sigma_mm > 1.2 * model_sigma_mm,
                "{residual_sigma_mm} {model_sigma_mm}"
            );
        }
        other => panic!("{other:?}"),
    }
    assert!(r.bound95_mm > 0.01);
    assert!(r.bound_target.unwrap().to_string().contains("scatter"));
}

#[test]
fn a_target_the_move_budget_cannot_reach_ends_with_the_bound_and_the_budget() {
    let (mut cell, _) = script([80.0, -60.0]);
    let mut p = Procedure::new(ProcedureConfig {
        target_bound95_mm: 1e-4,
        move_budget: 20,
        ..adaptive()
    });
    let (r, moves, _) = calibrate_logged(&mut p, &mut cell, |_, _, _| {});
    let r = r.unwrap();
    assert!(exact(&r), "{:?}", r.tool);
    // The verification turn and the way back included (the result counts the moves before
    // the way back).
    assert!(moves.len() <= 20, "{} moves: {moves:?}", moves.len());
    assert_eq!(r.moves + 1, moves.len());
    match r.bound_target {
        Some(tcpcal_procedure::BoundTarget::NotReached { reason, .. }) => assert_eq!(
            reason,
            tcpcal_procedure::BoundShortfall::MoveBudget { moves: 20 }
        ),
        other => panic!("{other:?}"),
    }
    assert!(r.bound95_mm > 1e-4);
    assert!(
        r.bound_target
            .unwrap()
            .to_string()
            .contains("budget of 20 moves")
    );
}

#[test]
fn an_arm_whose_errors_shift_the_tcp_widens_the_bound_by_that_and_says_so() {
    let run = |arm: tcpcal_procedure::ArmAccuracy| {
        let (mut cell, _) = script([80.0, -60.0]);
        let mut p = Procedure::new(ProcedureConfig {
            arm_accuracy: arm,
            ..adaptive()
        });
        let (r, moves, _) = calibrate_logged(&mut p, &mut cell, |_, _, _| {});
        (r.unwrap(), moves.len())
    };
    let (mastered, mastered_moves) = run(tcpcal_procedure::ArmAccuracy::default());
    let (r, arm_moves) = run(tcpcal_procedure::ArmAccuracy {
        flange_offset_mm: 0.04,
        tip_spread_mm: 0.01,
    });
    // The views are exact: the TCP is, and only the bound says what the arm may add.
    assert!(exact(&r), "{:?}", r.tool);
    let Some(tcpcal_procedure::BoundTarget::NotReached {
        reason: tcpcal_procedure::BoundShortfall::ArmErrors { shift_mm },
        ..
    }) = r.bound_target
    else {
        panic!("{:?}", r.bound_target);
    };
    // The flange offset as it is, and the spread at least once more.
    assert!(shift_mm >= 0.05, "{shift_mm}");
    assert!(r.bound95_mm >= shift_mm, "{} {shift_mm}", r.bound95_mm);
    assert!(r.bound95_mm > mastered.bound95_mm + 0.04);
    assert!(
        r.bound_target
            .unwrap()
            .to_string()
            .contains("kinematic errors")
    );
    // More views would not help: the views stop once their own bound is below the shift.
    assert!(
        arm_moves <= mastered_moves,
        "{arm_moves} > {mastered_moves}"
    );
}

/// The camera's gamma read after the run was made (the page's backlight check before the
/// first move) is taken before the first frame only, and never over a told response.
#[test]
fn the_cameras_gamma_is_taken_before_the_first_frame_only() {
    let (mut cell, mut p) = script([0.0, 0.0]);
    assert!(p.set_camera_gamma(Some(1.0)));
    assert_eq!(p.config().camera_gamma, Some(1.0));
    to_first_move(&mut p, &mut cell);
    assert!(!p.set_camera_gamma(Some(0.45)));
    assert_eq!(p.config().camera_gamma, Some(1.0));
    let mut told = Procedure::new(ProcedureConfig {
        camera_response: Some(tcpcal_vision::CameraResponse::Linear),
        ..config()
    });
    assert!(!told.set_camera_gamma(Some(1.0)));
    assert_eq!(told.config().camera_gamma, None);
}

/// The integrator's `--camera-response`, passed on after the run was made: a tone curve
/// alone leaves the clip to the frames (it is the backlight's), a response with its clip
/// is used whole; either only before the first frame.
#[test]
fn a_told_camera_response_is_taken_before_the_first_frame_only() {
    use tcpcal_procedure::CameraTold;
    use tcpcal_vision::CameraResponse as R;
    assert_eq!(CameraTold::from(R::Linear), CameraTold::Gamma(1.0));
    assert_eq!(CameraTold::from(R::Gamma(0.45)), CameraTold::Gamma(0.45));
    assert_eq!(
        CameraTold::from(R::Gain(1.6)),
        CameraTold::Response(R::Gain(1.6))
    );
    let (_, mut p) = script([0.0, 0.0]);
    assert!(p.tell_camera(CameraTold::from(R::Gamma(0.6))));
    assert_eq!(p.config().camera_gamma, Some(0.6));
    assert_eq!(p.config().camera_response, None);
    assert!(p.tell_camera(CameraTold::from(R::Gain(1.6))));
    assert_eq!(p.config().camera_response, Some(R::Gain(1.6)));
    assert!(
        !p.tell_camera(CameraTold::from(R::Gain(2.0))),
        "not over a told one"
    );
    assert_eq!(p.config().camera_response, Some(R::Gain(1.6)));
    let (mut cell, mut p) = script([0.0, 0.0]);
    to_first_move(&mut p, &mut cell);
    assert!(!p.tell_camera(CameraTold::from(R::Gain(1.6))));
    assert!(!p.tell_camera(CameraTold::from(R::Gamma(0.45))));
    assert_eq!(p.config().camera_response, None);
}
