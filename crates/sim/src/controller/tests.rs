//! Tests of the simulated KR C4's KRL loop against a stand-in gantry robot.

use super::*;
use tcpcal_kuka::kvp::{Reply, Request};

/// A stand-in robot for the loop logic: a gantry whose axes are X-1000, Y, Z-500 (mm)
/// and A, B, C (deg) of the flange. Axis limits +-500 mm / +-170 deg; below Z 0 is
/// unreachable; a LIN ending beyond Y 400 stops the controller.
struct Gantry;

const LIMIT: [f64; 6] = [500.0, 500.0, 500.0, 170.0, 170.0, 170.0];

impl RobotModel for Gantry {
    fn flange_pose(&self, q: &[f64; 6]) -> KukaFrame {
        KukaFrame::new(1000.0 + q[0], q[1], 500.0 + q[2], q[3], q[4], q[5])
    }
    fn status_turn(&self, _q: &[f64; 6]) -> (i32, i32) {
        (2, 0)
    }
    fn plan(&self, _current: &[f64; 6], target: &MoveTarget) -> Result<[f64; 6], PlanError> {
        let q = match *target {
            MoveTarget::Axes(q) => q,
            MoveTarget::Ptp { flange: f, .. } | MoveTarget::Lin { flange: f, .. } => {
                if f.z < 0.0 {
                    return Err(PlanError::Unreachable("below the floor".into()));
                }
                if matches!(target, MoveTarget::Lin { .. }) && f.y > 400.0 {
                    return Err(PlanError::Stop("wrist singularity on the path".into()));
                }
                [f.x - 1000.0, f.y, f.z - 500.0, f.a, f.b, f.c]
            }
        };
        for (i, v) in q.iter().enumerate() {
            if v.abs() > LIMIT[i] {
                return Err(PlanError::AxisLimit {
                    axis: i + 1,
                    value_deg: *v,
                });
            }
        }
        Ok(q)
    }
    fn max_axis_speed_deg_s(&self) -> [f64; 6] {
        [360.0; 6]
    }
}

fn ctl(noise: f64) -> Controller {
    Controller::new(
        ControllerConfig {
            noise_sigma_mm: noise,
            initial_axes_deg: [0.0; 6],
            ..ControllerConfig::default()
        },
        Box::new(Gantry),
    )
}

fn int(c: &Controller, n: &str) -> i32 {
    KrlValue::parse(&c.read(n).unwrap())
        .unwrap()
        .as_int()
        .unwrap()
}

fn go(c: &Controller) -> bool {
    KrlValue::parse(&c.read(names::GO).unwrap())
        .unwrap()
        .as_bool()
        .unwrap()
}

/// The bridge's side of the handshake, up to raising the flag.
fn request(c: &mut Controller, target: &str, move_type: MoveType) -> i32 {
    request_code(c, target, move_type.code())
}

/// A request with a raw `TCPCAL_MOVE` code (also one the program refuses).
fn request_code(c: &mut Controller, target: &str, code: i32) -> i32 {
    let seq = int(c, names::DONE_SEQ) + 1;
    c.write(names::TARGET, target).unwrap();
    c.write(names::MOVE, &code.to_string()).unwrap();
    c.write(names::SEQ, &seq.to_string()).unwrap();
    c.write(names::GO, "TRUE").unwrap();
    seq
}

#[test]
fn handshake_moves_once_and_echoes_the_sequence() {
    let mut c = ctl(0.0);
    assert_eq!(int(&c, names::STATUS), status::READY);
    let seq = request(
        &mut c,
        "{X 1100, Y 20, Z 450, A 10, B 0, C 0}",
        MoveType::Ptp,
    );
    // Until time passes the program has not seen the flag.
    assert!(go(&c));
    let ev = c.advance(0.0);
    assert!(matches!(ev[0], ControllerEvent::Started { seq: 1, .. }));
    assert!(c.is_moving());
    assert_eq!(int(&c, names::STATUS), status::BUSY);
    assert!(go(&c));
    let ev = c.advance(10.0);
    assert!(matches!(&ev[0], ControllerEvent::Moved(r) if r.seq == seq));
    assert!(!go(&c));
    assert_eq!(int(&c, names::DONE_SEQ), seq);
    assert_eq!(int(&c, names::STATUS), status::OK);
    let pos = KrlValue::parse(&c.read(names::POS_ACT).unwrap())
        .unwrap()
        .as_e6pos()
        .unwrap();
    assert!((pos.x - 1100.0).abs() < 1e-9 && (pos.y - 20.0).abs() < 1e-9);
    assert!((pos.z - 450.0).abs() < 1e-9 && (pos.a - 10.0).abs() < 1e-9);
    let ax = KrlValue::parse(&c.read(names::AXIS_ACT).unwrap())
        .unwrap()
        .as_e6axis()
        .unwrap();
    assert_eq!(ax.a, [100.0, 20.0, -50.0, 10.0, 0.0, 0.0]);

    // A stale flag (same sequence) never moves again.
    c.write(names::GO, "TRUE").unwrap();
    c.advance(10.0);
    assert!(!go(&c));
    assert_eq!(int(&c, names::STATUS), status::STALE_SEQ);
    assert_eq!(c.move_log().len(), 1);
    // Waiting with no flag does nothing.
    assert!(c.advance(5.0).is_empty());
    assert_eq!(c.move_log().len(), 1);
}

#[test]
fn motion_time_follows_axis_speed_and_override() {
    let mut c = ctl(0.0);
    c.write(names::VEL, "10").unwrap();
    c.write(names::TARGET_AX, "{A1 100, A2 0, A3 0, A4 0, A5 0, A6 0}")
        .unwrap();
    c.write(names::MOVE, "3").unwrap();
    c.write(names::SEQ, "1").unwrap();
    c.write(names::GO, "TRUE").unwrap();
    // 100 deg at 10 % of 360 deg/s = 2.777.. s.
    let expected_s = 100.0 / 36.0;
    c.advance(1.0);
    assert!(c.is_moving());
    let q = c.current_axes();
    assert!((q[0] - 36.0).abs() < 1e-9, "interpolated A1 {}", q[0]);
    // Override 0 pauses the move.
    c.write(names::OV_PRO, "0").unwrap();
    c.advance(100.0);
    assert!(c.is_moving());
    c.write(names::OV_PRO, "100").unwrap();
    let ev = c.advance(10.0);
    let ControllerEvent::Moved(r) = &ev[0] else {
        panic!("{ev:?}")
    };
    assert!((r.end_s - r.start_s - (expected_s + 100.0)).abs() < 1e-9);
    assert_eq!(r.to_deg[0], 100.0);
}

#[test]
fn refusals_set_status_echo_sequence_and_never_move() {
    let mut c = ctl(0.0);
    let cases = [
        (
            "{X 1000, Y 0, Z -10, A 0, B 0, C 0}",
            MoveType::Ptp.code(),
            status::UNREACHABLE,
        ),
        (
            "{X 1600, Y 0, Z 500, A 0, B 0, C 0}",
            MoveType::Ptp.code(),
            status::LIMIT_BASE + 1,
        ),
        (
            "{X 1000, Y 0, Z 500, A 0, B 0, C 179}",
            MoveType::Lin.code(),
            status::LIMIT_BASE + 6,
        ),
        ("{X 1000, Y 0, Z 500, A 0, B 0, C 0}", 7, status::BAD_MOVE),
    ];
    for (target, mt, code) in cases {
        let seq = request_code(&mut c, target, mt);
        let ev = c.advance(1.0);
        assert!(
            matches!(&ev[0], ControllerEvent::Refused { status, .. } if *status == code),
            "{ev:?}"
        );
        assert_eq!(int(&c, names::STATUS), code);
        assert_eq!(int(&c, names::DONE_SEQ), seq);
        assert!(!go(&c));
    }
    c.write(names::VEL, "0").unwrap();
    request(&mut c, "{X 1000, Y 0, Z 500, A 0, B 0, C 0}", MoveType::Ptp);
    c.advance(1.0);
    assert_eq!(int(&c, names::STATUS), status::BAD_VEL);
    assert!(c.move_log().is_empty());
    assert_eq!(c.current_axes(), [0.0; 6]);
}

#[test]
fn path_problem_stops_the_controller_until_restart() {
    let mut c = ctl(0.0);
    let seq = request(
        &mut c,
        "{X 1000, Y 450, Z 500, A 0, B 0, C 0}",
        MoveType::Lin,
    );
    let ev = c.advance(1.0);
    assert!(matches!(&ev[0], ControllerEvent::Stopped { .. }));
    assert!(go(&c));
    assert_eq!(int(&c, names::STATUS), status::BUSY);
    assert_eq!(c.read(names::STOPMESS).unwrap(), "TRUE");
    assert!(c.advance(10.0).is_empty());
    c.restart_program();
    assert!(!go(&c));
    assert_eq!(int(&c, names::STATUS), status::READY);
    assert_ne!(int(&c, names::DONE_SEQ), seq);
    assert_eq!(c.read(names::STOPMESS).unwrap(), "FALSE");
    assert!(c.move_log().is_empty());
}

#[test]
fn tool_frame_shifts_pos_act_and_targets() {
    let mut c = ctl(0.0);
    c.write(names::TOOL, "{X 0, Y 0, Z 100, A 0, B 0, C 0}")
        .unwrap();
    request(&mut c, "{X 1000, Y 0, Z 600, A 0, B 0, C 0}", MoveType::Ptp);
    c.advance(10.0);
    // Flange at Z 500 (axes 0), TCP 100 mm further along flange +Z (= world +Z here).
    assert_eq!(c.current_axes(), [0.0; 6]);
    let tcp = KrlValue::parse(&c.read(names::POS_ACT).unwrap())
        .unwrap()
        .as_kuka_frame()
        .unwrap();
    assert!((tcp.z - 600.0).abs() < 1e-9);
    assert_eq!(
        KrlValue::parse(&c.read(names::SYS_TOOL).unwrap()).unwrap(),
        KrlValue::parse("{FRAME: X 0, Y 0, Z 100, A 0, B 0, C 0}").unwrap()
    );
}

#[test]
fn repeatability_noise_is_seeded_and_has_the_configured_sigma() {
    let run = |seed: u64| {
        let mut c = Controller::new(
            ControllerConfig {
                seed,
                initial_axes_deg: [0.0; 6],
                ..ControllerConfig::default()
            },
            Box::new(Gantry),
        );
        let mut errs = Vec::new();
        for i in 0..400 {
            let x = 1000.0 + f64::from(i % 2) * 10.0;
            request(
                &mut c,
                &format!("{{X {x}, Y 0, Z 500, A 0, B 0, C 0}}"),
                MoveType::Ptp,
            );
            c.advance(10.0);
            let t = c.true_flange_pose();
            errs.extend([t.x - x, t.y, t.z - 500.0]);
        }
        errs
    };
    let a = run(5);
    assert_eq!(a, run(5));
    assert_ne!(a, run(6));
    let n = a.len() as f64;
    let sd = (a.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    assert!((sd - DEFAULT_NOISE_SIGMA_MM).abs() < 0.001, "sigma {sd}");
}

#[test]
fn kvp_requests_get_kukavarproxy_replies() {
    let mut c = ctl(0.0);
    let r = c.handle(&Request::read(1, "$ROBNAME[]"));
    assert_eq!(r, Reply::success(1, 0, format!("\"{DEFAULT_ROBNAME}\"")));
    assert_eq!(c.handle(&Request::read(2, "PING")).value, "PONG");
    // Unknown variable: failure trailer, empty value.
    assert_eq!(
        c.handle(&Request::read(3, "NO_SUCH_VAR")),
        Reply::failure(3, 0, "")
    );
    // Bad value: failure, echo.
    assert_eq!(
        c.handle(&Request::write(4, "TCPCAL_GO", "MAYBE")),
        Reply::failure(4, 1, "MAYBE")
    );
    assert!(!c.handle(&Request::write(5, "TCPCAL_SEQ", "1.5")).ok);
    assert!(!c.handle(&Request::write(6, "$POS_ACT", "{X 1}")).ok);
    assert!(!c.handle(&Request::write(7, "$OV_PRO", "150")).ok);
    assert!(!c.handle(&Request::write(8, "TCPCAL_TARGET", "{Q 1}")).ok);
    // Case-insensitive names, partial aggregate writes.
    assert!(
        c.handle(&Request::write(9, "tcpcal_target", "{X 123.5}"))
            .ok
    );
    let t = KrlValue::parse(&c.read(names::TARGET).unwrap())
        .unwrap()
        .as_e6pos()
        .unwrap();
    assert_eq!(t.x, 123.5);
    let r = c.handle(&Request::write(10, "TCPCAL_SEQ", "41"));
    assert_eq!(r, Reply::success(10, 1, "41"));
    assert_eq!(c.read("TCPCAL_SEQ").unwrap(), "41");
}
