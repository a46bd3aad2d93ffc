//! The move handshake against a scripted controller on a simulated clock (no sleeps).
#![cfg(not(target_arch = "wasm32"))]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;
use std::time::Duration;

use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::handshake::{
    Checked, Handshake, HandshakeConfig, MoveOutcome, MoveReport, MoveSpec, MoveTarget, Poll,
    Reply, StateRead,
};
use tcpcal_kuka::{names, status};

/// A controller that executes a request `move_s` after `TCPCAL_GO` (unless `stall`).
struct Fake {
    vars: HashMap<&'static str, String>,
    go_at: Option<Duration>,
    move_s: Duration,
    stall: bool,
    no_abort: bool,
    writes: Vec<(String, String)>,
    /// Drop the link right after the n-th request.
    drop_after: Option<usize>,
    requests: usize,
}

impl Fake {
    fn new(done_seq: i32) -> Self {
        let mut vars = HashMap::new();
        for (n, v) in [
            (names::GO, "FALSE".to_string()),
            (names::DONE_SEQ, done_seq.to_string()),
            (names::SEQ, done_seq.to_string()),
            (names::STATUS, "2".into()),
            (names::MOVE, "1".into()),
            (names::VEL, "10".into()),
            (names::ABORT, "FALSE".into()),
            (
                names::TOOL,
                "{X 0.0, Y 0.0, Z 0.0, A 0.0, B 0.0, C 0.0}".into(),
            ),
            (
                names::SYS_TOOL,
                "{X 0.0, Y 0.0, Z 0.0, A 0.0, B 0.0, C 0.0}".into(),
            ),
            (
                names::SYS_BASE,
                "{X 0.0, Y 0.0, Z 0.0, A 0.0, B 0.0, C 0.0}".into(),
            ),
            (names::OV_PRO, "100".into()),
            (
                names::AXIS_ACT,
                "{A1 0.0, A2 -90.0, A3 90.0, A4 0.0, A5 0.0, A6 0.0}".into(),
            ),
            (
                names::POS_ACT,
                "{X 620.0, Y 0.0, Z 995.0, A 0.0, B 90.0, C 0.0, S 2, T 10}".into(),
            ),
            (
                names::TARGET,
                "{X 0.0, Y 0.0, Z 0.0, A 0.0, B 0.0, C 0.0, S 0, T 0}".into(),
            ),
            (
                names::TARGET_AX,
                "{A1 0.0, A2 0.0, A3 0.0, A4 0.0, A5 0.0, A6 0.0}".into(),
            ),
        ] {
            vars.insert(n, v);
        }
        Self {
            vars,
            go_at: None,
            move_s: Duration::from_millis(300),
            stall: false,
            no_abort: false,
            writes: Vec::new(),
            drop_after: None,
            requests: 0,
        }
    }

    fn tick(&mut self, now: Duration) {
        let Some(t) = self.go_at else { return };
        let aborted = self.vars[names::ABORT] == "TRUE";
        if aborted || (!self.stall && now >= t + self.move_s) {
            let seq = self.vars[names::SEQ].clone();
            let code = if aborted { status::ABORTED } else { status::OK };
            self.vars.insert(names::STATUS, code.to_string());
            self.vars.insert(names::DONE_SEQ, seq);
            self.vars.insert(names::GO, "FALSE".into());
            if !aborted {
                let target = self.vars[names::TARGET_AX].clone();
                self.vars.insert(names::AXIS_ACT, target);
            }
            self.go_at = None;
        }
    }

    /// `None`: the link dropped (the request may or may not have arrived).
    fn call(&mut self, name: &'static str, write: Option<String>, now: Duration) -> Option<Reply> {
        self.requests += 1;
        let reply = match write {
            Some(_) if name == names::ABORT && self.no_abort => Reply::Refused,
            Some(v) => {
                self.writes.push((name.to_string(), v.clone()));
                if name == names::GO && v == "TRUE" {
                    self.go_at = Some(now);
                    self.vars.insert(names::STATUS, "1".into());
                }
                self.vars.insert(name, v.clone());
                Reply::Value(v)
            }
            None if name == names::ABORT && self.no_abort => Reply::Refused,
            None => Reply::Value(self.vars.get(name).cloned().unwrap_or_default()),
        };
        if self.drop_after == Some(self.requests) {
            return None;
        }
        Some(reply)
    }

    fn writes_of(&self, name: &str) -> Vec<String> {
        self.writes
            .iter()
            .filter(|(n, _)| n == name)
            .map(|(_, v)| v.clone())
            .collect()
    }
}

fn spec(target: MoveTarget) -> MoveSpec {
    MoveSpec {
        id: 7,
        target,
        vel_pct: 50,
        tool: KukaFrame::identity(),
        preview_from: [0.0, -90.0, 90.0, 0.0, 0.0, 0.0],
        override_pct: 100,
    }
}

fn checked() -> Checked {
    Checked {
        status: 6,
        turn: 2,
        target_axes: [10.0, -80.0, 85.0, 0.0, 30.0, 5.0],
        duration_s: 0.5,
    }
}

/// Drives `hs` against `c` on a simulated clock; `cancel_at` cancels then.
fn drive(hs: &mut Handshake, c: &mut Fake, cancel_at: Option<Duration>) -> MoveReport {
    let mut now = Duration::ZERO;
    for _ in 0..100_000 {
        if cancel_at.is_some_and(|t| now >= t) {
            hs.cancel();
        }
        hs.handle_timeout(now);
        match hs.poll() {
            Poll::Read(n) => match c.call(n, None, now) {
                Some(r) => {
                    let _ = hs.handle_reply(&r);
                }
                None => hs.handle_link_lost(),
            },
            Poll::Write(n, v) => match c.call(n, Some(v), now) {
                Some(r) => {
                    let _ = hs.handle_reply(&r);
                }
                None => hs.handle_link_lost(),
            },
            Poll::Check { .. } => hs.handle_check(Ok(checked())),
            Poll::Started { .. } => {}
            Poll::WaitUntil(t) => {
                now = t;
                c.tick(now);
            }
            Poll::Relink => {
                c.drop_after = None;
                let mut read = StateRead::new();
                while let Some(n) = read.poll() {
                    read.handle_reply(&c.call(n, None, now).unwrap()).unwrap();
                }
                hs.handle_reconnected(&read.snapshot().unwrap(), now);
            }
            Poll::Done(r) => return r,
        }
    }
    panic!("the handshake never ended")
}

fn pose() -> MoveTarget {
    MoveTarget::Ptp(KukaFrame::new(650.0, 0.0, 450.0, 0.0, 180.0, 0.0))
}

#[test]
fn a_move_runs_once_with_the_next_sequence_and_the_checked_configuration() {
    let mut c = Fake::new(41);
    let mut hs = Handshake::new(spec(pose()), HandshakeConfig::default(), Duration::ZERO);
    let r = drive(&mut hs, &mut c, None);
    assert_eq!(r.outcome, MoveOutcome::Done, "{}", r.message);
    assert_eq!(r.seq, 42);
    assert_eq!(c.writes_of(names::SEQ), vec!["42"]);
    assert_eq!(c.writes_of(names::GO), vec!["TRUE"]);
    assert_eq!(c.writes_of(names::ABORT), vec!["FALSE"]);
    assert!(c.writes_of(names::TARGET)[0].contains("S 6, T 2"));
    assert_eq!(r.message, "move 7 done (seq 42)");
    assert!(r.snapshot.unwrap().flange.is_some());
}

#[test]
fn the_sequence_wraps_like_a_krl_int() {
    let mut c = Fake::new(i32::MAX);
    let mut hs = Handshake::new(spec(pose()), HandshakeConfig::default(), Duration::ZERO);
    assert_eq!(drive(&mut hs, &mut c, None).outcome, MoveOutcome::Done);
    assert_eq!(c.writes_of(names::SEQ), vec!["1"]);
}

#[test]
fn a_busy_controller_gets_nothing_written() {
    let mut c = Fake::new(3);
    c.vars.insert(names::GO, "TRUE".into());
    let mut hs = Handshake::new(spec(pose()), HandshakeConfig::default(), Duration::ZERO);
    let r = drive(&mut hs, &mut c, None);
    assert_eq!(r.outcome, MoveOutcome::Refused);
    assert!(c.writes.is_empty(), "{:?}", c.writes);
}

#[test]
fn a_rejected_check_writes_no_target() {
    let mut c = Fake::new(3);
    let mut hs = Handshake::new(spec(pose()), HandshakeConfig::default(), Duration::ZERO);
    let mut now = Duration::ZERO;
    loop {
        match hs.poll() {
            Poll::Read(n) => drop(hs.handle_reply(&c.call(n, None, now).unwrap())),
            Poll::Write(n, v) => drop(hs.handle_reply(&c.call(n, Some(v), now).unwrap())),
            Poll::Check { .. } => hs.handle_check(Err("A5 beyond its limit".into())),
            Poll::WaitUntil(t) => now = t,
            Poll::Done(r) => {
                assert_eq!(r.outcome, MoveOutcome::Rejected);
                assert_eq!(r.message, "A5 beyond its limit");
                break;
            }
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(
        c.writes_of(names::TARGET).len() + c.writes_of(names::GO).len(),
        0
    );
}

#[test]
fn a_link_drop_after_go_is_followed_and_never_resent() {
    // Requests: GO, DONE, TOOL w, TOOL r, AXIS, TARGET, MOVE, VEL, ABORT, SEQ, 4 reads back,
    // ABORT, TOOL, AXIS, then GO (the 19th).
    let mut c = Fake::new(0);
    c.drop_after = Some(19);
    let mut hs = Handshake::new(spec(pose()), HandshakeConfig::default(), Duration::ZERO);
    let r = drive(&mut hs, &mut c, None);
    assert_eq!(c.writes_of(names::GO), vec!["TRUE"], "GO written once");
    assert_eq!(r.outcome, MoveOutcome::Done, "{}", r.message);
    assert!(r.message.contains("dropped 1 time(s)"), "{}", r.message);
}

#[test]
fn a_link_drop_before_go_interrupts_the_move() {
    let mut c = Fake::new(0);
    c.drop_after = Some(10);
    let mut hs = Handshake::new(spec(pose()), HandshakeConfig::default(), Duration::ZERO);
    let r = drive(&mut hs, &mut c, None);
    assert_eq!(r.outcome, MoveOutcome::Interrupted);
    assert!(c.writes_of(names::GO).is_empty());
    assert!(r.message.contains("not sent again"), "{}", r.message);
}

#[test]
fn a_restarted_program_drops_the_request() {
    let mut c = Fake::new(0);
    c.stall = true;
    let mut hs = Handshake::new(spec(pose()), HandshakeConfig::default(), Duration::ZERO);
    let mut now = Duration::ZERO;
    let r = loop {
        hs.handle_timeout(now);
        match hs.poll() {
            Poll::Read(n) => drop(hs.handle_reply(&c.call(n, None, now).unwrap())),
            Poll::Write(n, v) => drop(hs.handle_reply(&c.call(n, Some(v), now).unwrap())),
            Poll::Check { .. } => hs.handle_check(Ok(checked())),
            Poll::Started { .. } => {}
            Poll::WaitUntil(t) => {
                now = t;
                if now > Duration::from_millis(200) {
                    // The program restarts: GO FALSE, status READY, no echo.
                    c.vars.insert(names::GO, "FALSE".into());
                    c.vars.insert(names::STATUS, status::READY.to_string());
                }
            }
            Poll::Done(r) => break r,
            Poll::Relink => panic!("no link drop here"),
        }
    };
    assert_eq!(r.outcome, MoveOutcome::Dropped, "{}", r.message);
    assert_eq!(r.status_code, Some(status::READY));
}

#[test]
fn a_stalled_controller_times_out_on_simulated_time() {
    let mut c = Fake::new(0);
    c.stall = true;
    let config = HandshakeConfig {
        move_margin: Duration::from_secs(2),
        ..HandshakeConfig::default()
    };
    let mut hs = Handshake::new(spec(pose()), config, Duration::ZERO);
    let r = drive(&mut hs, &mut c, None);
    assert_eq!(r.outcome, MoveOutcome::Timeout, "{}", r.message);
    assert!(r.message.contains("look at the pendant"));
    assert_eq!(c.writes_of(names::GO).len(), 1);
}

#[test]
fn cancel_after_go_writes_abort_once_and_never_resumes() {
    let mut c = Fake::new(5);
    c.stall = true;
    let mut hs = Handshake::new(spec(pose()), HandshakeConfig::default(), Duration::ZERO);
    let r = drive(&mut hs, &mut c, Some(Duration::from_millis(100)));
    assert_eq!(r.outcome, MoveOutcome::Stopped, "{}", r.message);
    assert_eq!(r.status_code, Some(status::ABORTED));
    assert_eq!(c.writes_of(names::ABORT), vec!["FALSE", "TRUE"]);
    assert!(r.message.contains("will not resume"));
}

#[test]
fn cancel_before_go_starts_nothing() {
    let mut c = Fake::new(5);
    let mut hs = Handshake::new(spec(pose()), HandshakeConfig::default(), Duration::ZERO);
    let r = drive(&mut hs, &mut c, Some(Duration::ZERO));
    assert_eq!(r.outcome, MoveOutcome::Stopped);
    assert!(c.writes_of(names::GO).is_empty());
}

#[test]
fn without_tcpcal_abort_a_stopped_move_is_held() {
    let mut c = Fake::new(5);
    c.stall = true;
    c.no_abort = true;
    let mut hs = Handshake::new(spec(pose()), HandshakeConfig::default(), Duration::ZERO);
    let r = drive(&mut hs, &mut c, Some(Duration::from_millis(100)));
    assert_eq!(r.outcome, MoveOutcome::Stopped);
    assert!(r.held, "{}", r.message);
    let mut check = tcpcal_kuka::handshake::HeldCheck::new(r.seq);
    while let Some(n) = check.poll() {
        check
            .handle_reply(&c.call(n, None, Duration::ZERO).unwrap())
            .unwrap();
    }
    assert_eq!(check.still_held(), Some(true));
}

#[test]
fn another_client_changing_the_request_stops_it_before_go() {
    let mut c = Fake::new(0);
    let mut hs = Handshake::new(spec(pose()), HandshakeConfig::default(), Duration::ZERO);
    let mut now = Duration::ZERO;
    let r = loop {
        hs.handle_timeout(now);
        match hs.poll() {
            Poll::Read(n) => {
                if n == names::VEL {
                    c.vars.insert(names::VEL, "100".into());
                }
                drop(hs.handle_reply(&c.call(n, None, now).unwrap()));
            }
            Poll::Write(n, v) => drop(hs.handle_reply(&c.call(n, Some(v), now).unwrap())),
            Poll::Check { .. } => hs.handle_check(Ok(checked())),
            Poll::WaitUntil(t) => now = t,
            Poll::Done(r) => break r,
            other => panic!("{other:?}"),
        }
    };
    assert_eq!(r.outcome, MoveOutcome::Refused);
    assert!(
        r.message
            .contains("TCPCAL_VEL reads 100, the bridge wrote 50"),
        "{}",
        r.message
    );
    assert!(c.writes_of(names::GO).is_empty());
}

#[test]
fn an_axis_move_writes_the_axes_and_move_type_three() {
    let mut c = Fake::new(0);
    let axes = [10.0, -80.0, 85.0, 0.0, 30.0, 5.0];
    let mut hs = Handshake::new(
        spec(MoveTarget::Axes(axes)),
        HandshakeConfig::default(),
        Duration::ZERO,
    );
    let r = drive(&mut hs, &mut c, None);
    assert_eq!(r.outcome, MoveOutcome::Done, "{}", r.message);
    assert_eq!(c.writes_of(names::MOVE), vec!["3"]);
    assert!(c.writes_of(names::TARGET).is_empty());
    assert_eq!(r.snapshot.unwrap().axes, Some(axes));
}
