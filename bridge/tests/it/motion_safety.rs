//! Issue 12, "a move other than the checked one can run": the robot executes exactly the
//! move the bridge checked. Each case runs on the in-process twin and, for S/T, stale start,
//! a tool left on the controller and a link drop, also against `tcpcal krc-sim` over
//! KUKAVARPROXY with moves that take seconds. The controller's own move log is the witness.

use crate::common;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{
    TOKEN, Ws, connect, idle_state, kvp_bridge, result_of, send, sim_moves, spawn_sim, started,
    tcpcal_bin, twin_bridge, wait_for,
};
use tcpcal_bridge::link::kvp::KvpConnection;
use tcpcal_bridge::twin::Twin;
use tcpcal_kuka::kvp::{Command, Request};
use tcpcal_protocol::{
    ClientMessage, KukaFrame, Motion, MoveOutcome, MoveRequest, MoveTarget, ServerMessage,
};
use tcpcal_robot::Axes;
use tcpcal_robot::testing::Scenario;
use tcpcal_sim::controller::names;

// ---------------------------------------------------------------------------------------
// Helpers

/// The arm the twin and krc-sim run by default (the KR 10 R1100 sixx) at `axes`, no tool:
/// its poses are flange poses.
fn arm_at(axes: &[f64; 6]) -> Scenario {
    Scenario::kr10().from_axes(Axes(*axes))
}

/// How the moves of a scenario run: the twin's fast, or krc-sim's slow enough that each
/// takes seconds as on a real arm (the bridge's reads then happen while the robot moves).
#[derive(Clone, Copy)]
struct Pace {
    vel_pct: u8,
    /// Length of the scenario's own moves, mm (Cartesian) or degrees (one axis).
    size: f64,
}

const FAST: Pace = Pace {
    vel_pct: 50,
    size: 5.0,
};
const SLOW: Pace = Pace {
    vel_pct: 1,
    size: 40.0,
};

fn pose_move(id: u64, motion: Motion, pose: KukaFrame, st: Option<(i32, i32)>) -> MoveRequest {
    MoveRequest {
        id,
        motion,
        target: MoveTarget::Pose {
            pose,
            s: st.map(|v| v.0),
            t: st.map(|v| v.1),
        },
        vel_pct: 50,
        tool: None,
        from_axes_deg: None,
    }
}

fn axes_move(id: u64, axes_deg: [f64; 6], vel_pct: u8) -> MoveRequest {
    MoveRequest {
        id,
        motion: Motion::Ptp,
        target: MoveTarget::Axes { axes_deg },
        vel_pct,
        tool: None,
        from_axes_deg: None,
    }
}

async fn request(ws: &mut Ws, r: MoveRequest) -> common::Finished {
    send(ws, &ClientMessage::Move(r)).await;
    result_of(ws, r.id).await
}

fn apart(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn shifted(p: &KukaFrame, dx: f64) -> KukaFrame {
    KukaFrame { x: p.x + dx, ..*p }
}

fn flange_distance(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    (arm_at(a).flange().translation() - arm_at(b).flange().translation()).norm()
}

/// Another configuration of the same flange pose: a wrist flip (A4 and A6 by ~180 deg).
fn flipped_configuration(pose: &KukaFrame, axes: &[f64; 6]) -> (i32, i32) {
    let arm = arm_at(axes);
    let sols = arm.model.inverse_all(pose, &arm.start).unwrap();
    let flip = sols
        .iter()
        .find(|s| (s.axes.0[3] - axes[3]).abs() > 90.0 && (s.axes.0[0] - axes[0]).abs() < 1.0)
        .expect("a wrist-flipped solution within the limits");
    (i32::from(flip.status), i32::from(flip.turn))
}

/// krc-sim's log shows a move of the scenario that took seconds. The simulator prints a
/// move after it ends and a reader thread carries the line, so it may trail the bridge's
/// report on a busy machine: the log is read until it has the line (10 s at most).
async fn assert_slow(log: &Arc<Mutex<Vec<String>>>) {
    let secs = || -> Vec<f64> {
        log.lock()
            .unwrap()
            .iter()
            .filter(|l| l.starts_with("move seq="))
            .filter_map(|l| l.split("] in ").nth(1)?.split(' ').next()?.parse().ok())
            .collect()
    };
    for _ in 0..500 {
        if secs().iter().any(|t| *t >= 1.0) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let secs = secs();
    eprintln!("krc-sim moves took {secs:?} s");
    assert!(
        secs.iter().any(|t| *t >= 1.0),
        "no move of the scenario took a second: {secs:?}"
    );
}

/// (seq, from, to) of every move the twin's controller executed.
fn twin_moves(twin: &Twin) -> Vec<(i64, [f64; 6], [f64; 6])> {
    let log = twin.move_log();
    let axes = |v: &serde_json::Value| -> [f64; 6] {
        let a: Vec<f64> = v
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        [a[0], a[1], a[2], a[3], a[4], a[5]]
    };
    log["moves"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            (
                m["seq"].as_i64().unwrap(),
                axes(&m["from_deg"]),
                axes(&m["to_deg"]),
            )
        })
        .collect()
}

/// The (from, to) axes of every move the twin's controller executed, as the scenarios read them.
fn twin_executed(twin: &Arc<Twin>) -> impl Fn() -> Vec<([f64; 6], [f64; 6])> + use<> {
    let twin = Arc::clone(twin);
    move || {
        twin_moves(&twin)
            .into_iter()
            .map(|(_, f, to)| (f, to))
            .collect()
    }
}

/// A `tcpcal krc-sim` (killed on drop: a failed assertion leaks no simulator), a bridge on
/// it over KUKAVARPROXY and the operator connected to that bridge.
struct OnKrcSim {
    sim: common::KillOnDrop,
    addr: std::net::SocketAddr,
    _bridge: common::Bridge,
    op: Ws,
    /// The simulator's stdout lines.
    log: Arc<Mutex<Vec<String>>>,
}

/// Starts krc-sim with `extra` arguments, the bridge on it, and connects the operator.
async fn on_krc_sim(extra: &[&str]) -> OnKrcSim {
    let log = Arc::new(Mutex::new(Vec::new()));
    let (sim, addr) = spawn_sim(&tcpcal_bin(), "127.0.0.1:0", extra, &log);
    let sim = common::KillOnDrop(sim);
    let bridge = kvp_bridge(addr).await;
    let op = connect(bridge.addr, Some(TOKEN)).await;
    OnKrcSim {
        sim,
        addr,
        _bridge: bridge,
        op,
        log,
    }
}

impl OnKrcSim {
    /// The controller's (from, to) log of executed moves, as the scenarios read it.
    fn executed(&self) -> impl Fn() -> Vec<([f64; 6], [f64; 6])> + use<> {
        let log = self.log.clone();
        move || sim_moves(&log)
    }

    /// Ends the simulator; it must stop when told.
    fn stop(mut self) {
        self.sim.0.kill().unwrap();
        self.sim.0.wait().unwrap();
    }
}

fn twin_call(twin: &Twin, name: &str, command: Command) -> String {
    let reply = twin.handle(&Request {
        msg_id: 7,
        name: name.into(),
        command,
    });
    assert!(reply.ok, "{name}: refused");
    reply.value
}

/// Another program (or the pendant) moves the robot behind the bridge's back.
async fn move_behind_the_bridge(call: &mut impl AsyncCall, axes: [f64; 6]) {
    let done: i32 = call
        .call(names::DONE_SEQ, Command::Read)
        .await
        .parse()
        .unwrap();
    let target = format!(
        "{{A1 {}, A2 {}, A3 {}, A4 {}, A5 {}, A6 {}}}",
        axes[0], axes[1], axes[2], axes[3], axes[4], axes[5]
    );
    for (name, value) in [
        (names::TARGET_AX, target),
        (names::MOVE, "3".into()),
        (names::VEL, "100".into()),
        (names::SEQ, (done + 1).to_string()),
        (names::GO, "TRUE".into()),
    ] {
        call.call(name, Command::Write(value)).await;
    }
    for _ in 0..500 {
        if call.call(names::GO, Command::Read).await == "FALSE" {
            return;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("the other client's move did not finish");
}

/// A KUKAVARPROXY client that is not the bridge: the twin in-process or a TCP connection.
trait AsyncCall {
    async fn call(&mut self, name: &str, command: Command) -> String;
}

impl AsyncCall for Arc<Twin> {
    async fn call(&mut self, name: &str, command: Command) -> String {
        twin_call(self, name, command)
    }
}

impl AsyncCall for KvpConnection {
    async fn call(&mut self, name: &str, command: Command) -> String {
        let reply = KvpConnection::call(self, name, command).await.unwrap();
        assert!(reply.ok, "{name}: refused");
        reply.value
    }
}

// ---------------------------------------------------------------------------------------
// 1. S and T: the complete target with the checked solution's S and T.

/// The controller's log once it holds `n` moves (krc-sim's log lines come through a
/// reader thread and may trail the bridge's report on a busy machine), at most 5 s.
async fn settled(
    executed: &dyn Fn() -> Vec<([f64; 6], [f64; 6])>,
    n: usize,
) -> Vec<([f64; 6], [f64; 6])> {
    for _ in 0..100 {
        let log = executed();
        if log.len() >= n {
            return log;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    executed()
}

/// The scenarios of item 1 and 4 against any controller; `executed` returns the controller's
/// own (from, to) log of executed moves.
async fn st_scenario(op: &mut Ws, pace: Pace, executed: &dyn Fn() -> Vec<([f64; 6], [f64; 6])>) {
    let st = idle_state(op).await;
    let (p, axes) = (st.pose.unwrap(), st.axes_deg.unwrap());
    let before = executed().len();
    // A PTP to the same pose in the wrist-flipped configuration: rotation limited per axis.
    let flip = flipped_configuration(&p, &axes);
    let r = request(op, pose_move(1, Motion::Ptp, p, Some(flip))).await;
    assert_eq!(r.outcome, MoveOutcome::Rejected, "{}", r.message);
    assert!(r.message.contains("would travel"), "{}", r.message);
    // Only T (the controller would keep an earlier S): refused, nothing sent.
    let mut partial = pose_move(2, Motion::Ptp, p, None);
    partial.target = MoveTarget::Pose {
        pose: p,
        s: None,
        t: Some(flip.1),
    };
    let r = request(op, partial).await;
    assert_eq!(r.outcome, MoveOutcome::Rejected, "{}", r.message);
    assert_eq!(executed().len(), before, "nothing ran");
    // A LIN, then a PTP to where the robot is without S/T: a null move, not a flip.
    let mut lin = pose_move(3, Motion::Lin, shifted(&p, pace.size), None);
    lin.vel_pct = pace.vel_pct;
    send(op, &ClientMessage::Move(lin)).await;
    let (_, _, checked3) = started(op, 3).await;
    let r = result_of(op, 3).await;
    assert_eq!(r.outcome, MoveOutcome::Done, "{}", r.message);
    let here = idle_state(op).await.pose.unwrap();
    send(
        op,
        &ClientMessage::Move(pose_move(4, Motion::Ptp, here, None)),
    )
    .await;
    let (_, from4, checked4) = started(op, 4).await;
    let r = result_of(op, 4).await;
    assert_eq!(r.outcome, MoveOutcome::Done, "{}", r.message);
    let log = settled(executed, before + 2).await;
    assert_eq!(log.len(), before + 2, "{log:?}");
    // The controller ran exactly the checked solutions.
    assert!(
        apart(&log[before].1, &checked3) < 2e-3,
        "{log:?} vs {checked3:?}"
    );
    assert!(
        apart(&log[before + 1].1, &checked4) < 2e-3,
        "{log:?} vs {checked4:?}"
    );
    assert!(
        apart(&log[before + 1].0, &log[before + 1].1) < 2e-3,
        "the PTP to the current pose moved the axes: {:?}",
        log[before + 1]
    );
    assert!(apart(&from4, &checked4) < 1e-3);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twin_runs_the_checked_configuration_and_never_a_partial_one() {
    let twin = Twin::new(3);
    let b = twin_bridge(twin.clone()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    st_scenario(&mut op, FAST, &twin_executed(&twin)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn krc_sim_runs_the_checked_configuration_and_never_a_partial_one() {
    let mut k = on_krc_sim(&[]).await;
    // krc-sim starts at HOME (A5 = 0, the wrist singularity): leave it first.
    let home = idle_state(&mut k.op).await.axes_deg.unwrap();
    let mut away = home;
    away[4] = 30.0;
    let r = request(&mut k.op, axes_move(100, away, 100)).await;
    assert_eq!(r.outcome, MoveOutcome::Done, "{}", r.message);
    // The scenario counts the controller's moves from here: this one's line first.
    settled(&k.executed(), 1).await;
    let executed = k.executed();
    st_scenario(&mut k.op, SLOW, &executed).await;
    assert_slow(&k.log).await;
    k.stop();
}

// ---------------------------------------------------------------------------------------
// 2. Stale start: the check starts from $AXIS_ACT read just before the flag.

async fn stale_scenario(
    op: &mut Ws,
    other: &mut impl AsyncCall,
    pace: Pace,
    executed: &dyn Fn() -> usize,
) {
    let st = idle_state(op).await;
    let stale = st.axes_deg.unwrap();
    let before = executed();
    let mut moved = stale;
    moved[0] += 25.0;
    move_behind_the_bridge(other, moved).await;
    // The controller's log line may arrive a moment after GO went FALSE.
    for _ in 0..100 {
        if executed() > before {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(executed(), before + 1);
    // The page previews a small move from the axes it knows; the robot is elsewhere.
    let mut small = stale;
    small[5] += 1.0;
    let mut r = axes_move(10, small, 50);
    r.from_axes_deg = Some(stale);
    let res = request(op, r).await;
    assert_eq!(res.outcome, MoveOutcome::Rejected, "{}", res.message);
    assert!(res.message.contains("preview"), "{}", res.message);
    assert_eq!(executed(), before + 1, "the stale move ran");
    // The rejection carries the pose read; previewed again from there, it runs.
    let fresh = idle_state(op).await.axes_deg.unwrap();
    assert!(apart(&fresh, &moved) < 1e-3, "{fresh:?}");
    let mut small = fresh;
    small[5] += pace.size;
    let mut r = axes_move(11, small, pace.vel_pct);
    r.from_axes_deg = Some(fresh);
    let res = request(op, r).await;
    assert_eq!(res.outcome, MoveOutcome::Done, "{}", res.message);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twin_refuses_a_move_previewed_from_where_the_robot_no_longer_is() {
    let twin = Twin::new(4);
    let b = twin_bridge(twin.clone()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let mut other = twin.clone();
    let t = twin.clone();
    stale_scenario(&mut op, &mut other, FAST, &move || twin_moves(&t).len()).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn krc_sim_refuses_a_move_previewed_from_where_the_robot_no_longer_is() {
    let mut k = on_krc_sim(&[]).await;
    idle_state(&mut k.op).await;
    let mut other = KvpConnection::connect(k.addr, Duration::from_secs(2))
        .await
        .unwrap();
    let executed = k.executed();
    stale_scenario(&mut k.op, &mut other, SLOW, &move || executed().len()).await;
    assert_slow(&k.log).await;
    k.stop();
}

// ---------------------------------------------------------------------------------------
// 3. and 4. Numbers a controller cannot hold; rotation limited per axis.

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn numbers_a_krl_real_cannot_hold_and_axis_flips_are_refused() {
    let twin = Twin::new(5);
    let b = twin_bridge(twin.clone()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let st = idle_state(&mut op).await;
    let (p, axes) = (st.pose.unwrap(), st.axes_deg.unwrap());
    // Each case names the reason it must be refused for: the first guard that meets it,
    // before anything is written to the controller (a later guard, such as the read back
    // of the target, would still refuse, but only after the controller held the value).
    let flip = flipped_configuration(&p, &axes);
    let cases: Vec<(&str, MoveRequest, &str)> = vec![
        (
            "LIN with A 3.6e9",
            pose_move(1, Motion::Lin, KukaFrame { a: 3.6e9, ..p }, None),
            "beyond +-",
        ),
        (
            "PTP with A = B = 1e308",
            pose_move(
                2,
                Motion::Ptp,
                KukaFrame {
                    a: 1e308,
                    b: 1e308,
                    ..p
                },
                None,
            ),
            "beyond +-",
        ),
        (
            "tool angles 1e308",
            {
                let mut r = pose_move(3, Motion::Ptp, p, None);
                r.tool = Some(KukaFrame::new(0.0, 0.0, 0.0, 1e308, 1e308, 1e308));
                r
            },
            "tool A",
        ),
        (
            "X rounded by the 32-bit REAL",
            pose_move(4, Motion::Ptp, KukaFrame { x: 70000.004, ..p }, None),
            "32 bit",
        ),
        (
            "A6 by 180 deg (same TCP, tool turned: the reorientation limit)",
            {
                let mut a = axes;
                a[5] += 180.0;
                axes_move(5, a, 50)
            },
            "turn 180.0 deg",
        ),
        (
            "the same pose in the wrist-flipped configuration (zero displacement)",
            pose_move(7, Motion::Ptp, p, Some(flip)),
            "would travel",
        ),
    ];
    for (what, r, why) in cases {
        let res = request(&mut op, r).await;
        assert_eq!(
            res.outcome,
            MoveOutcome::Rejected,
            "{what}: {}",
            res.message
        );
        assert!(
            res.message.contains(why),
            "{what}: refused for another reason than \"{why}\": {}",
            res.message
        );
    }
    assert!(twin_moves(&twin).is_empty(), "nothing ran");
    // Angles are normalised before the check: A + 360 is the pose the robot has.
    let res = request(
        &mut op,
        pose_move(
            6,
            Motion::Ptp,
            KukaFrame {
                a: p.a + 360.0,
                ..p
            },
            None,
        ),
    )
    .await;
    assert_eq!(res.outcome, MoveOutcome::Done, "{}", res.message);
    let moves = twin_moves(&twin);
    assert!(apart(&moves[0].1, &moves[0].2) < 1e-3, "{moves:?}");
}

// ---------------------------------------------------------------------------------------
// 5. A tool left on the controller: poses are flange poses, checked with the tool it holds.

async fn left_tool_scenario(
    op: &mut Ws,
    pace: Pace,
    executed: &dyn Fn() -> Vec<([f64; 6], [f64; 6])>,
) {
    let st = idle_state(op).await;
    let axes = st.axes_deg.unwrap();
    let flange = arm_at(&axes).flange();
    let pose = st.pose.unwrap();
    assert!(
        (pose.x - flange.x).abs() < 2e-3
            && (pose.y - flange.y).abs() < 2e-3
            && (pose.z - flange.z).abs() < 2e-3,
        "the state's pose {pose:?} is not the flange {flange:?}"
    );
    let tool = st.tool.expect("$TOOL read");
    assert!((tool.z - 150.0).abs() < 1e-6, "{tool:?}");
    // The procedure's first planar move from the flange pose.
    let mut first = pose_move(1, Motion::Ptp, shifted(&pose, pace.size), None);
    first.vel_pct = pace.vel_pct;
    let before = executed().len();
    let res = request(op, first).await;
    assert_eq!(res.outcome, MoveOutcome::Done, "{}", res.message);
    let log = settled(executed, before + 1).await;
    let (from, to) = log.last().expect("the controller logged the move");
    let d = flange_distance(from, to);
    assert!(
        (d - pace.size).abs() < 0.01,
        "the flange moved {d} mm for a {} mm move",
        pace.size
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twin_with_a_tool_left_on_the_controller_moves_the_flange_as_checked() {
    let twin = Twin::with_controller_tool(6, KukaFrame::new(0.0, 0.0, 150.0, 0.0, 0.0, 0.0));
    let b = twin_bridge(twin.clone()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    left_tool_scenario(&mut op, FAST, &twin_executed(&twin)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn krc_sim_with_a_tool_left_on_the_controller_moves_the_flange_as_checked() {
    let mut k = on_krc_sim(&["--tool", "0,0,150,0,0,0"]).await;
    let executed = k.executed();
    left_tool_scenario(&mut k.op, SLOW, &executed).await;
    assert_slow(&k.log).await;
    k.stop();
}

// ---------------------------------------------------------------------------------------
// 6. A link drop during a long move: followed to its end, reported as it really ended.

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twin_link_drop_during_a_move_is_followed_to_its_end() {
    let twin = Twin::new(7);
    let b = twin_bridge(twin.clone()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let mut target = idle_state(&mut op).await.axes_deg.unwrap();
    target[0] += 10.0;
    twin.drop_link_after_next_go();
    let res = request(&mut op, axes_move(1, target, 5)).await;
    assert_eq!(res.outcome, MoveOutcome::Done, "{}", res.message);
    assert!(res.message.contains("dropped 1 time"), "{}", res.message);
    assert!(apart(&res.axes_deg.unwrap(), &target) < 1e-3);
    assert_eq!(twin_moves(&twin).len(), 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twin_program_restart_half_way_reports_the_pose_reached() {
    let twin = Twin::new(8);
    let b = twin_bridge(twin.clone()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let st = idle_state(&mut op).await;
    let mut r = pose_move(1, Motion::Lin, shifted(&st.pose.unwrap(), 40.0), None);
    r.vel_pct = 2;
    let start = twin.true_flange();
    send(&mut op, &ClientMessage::Move(r)).await;
    started(&mut op, 1).await;
    common::twin_moved(&twin, &start, 2.0).await;
    twin.restart_program();
    let res = result_of(&mut op, 1).await;
    assert_eq!(res.outcome, MoveOutcome::Dropped, "{}", res.message);
    assert!(
        res.message.contains("moved and stands at"),
        "{}",
        res.message
    );
    let reached = res.axes_deg.unwrap();
    let d = flange_distance(&st.axes_deg.unwrap(), &reached);
    assert!(d > 1.0 && d < 39.0, "moved {d} mm of 40");
}

/// A TCP proxy whose connections can all be cut at once (a network drop).
async fn proxy(
    upstream: std::net::SocketAddr,
) -> (std::net::SocketAddr, tokio::sync::watch::Sender<u32>) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (cut_tx, cut_rx) = tokio::sync::watch::channel(0u32);
    tokio::spawn(async move {
        while let Ok((mut down, _)) = listener.accept().await {
            let mut cut = cut_rx.clone();
            cut.borrow_and_update();
            tokio::spawn(async move {
                let Ok(mut up) = tokio::net::TcpStream::connect(upstream).await else {
                    return;
                };
                tokio::select! {
                    _ = tokio::io::copy_bidirectional(&mut down, &mut up) => {}
                    _ = cut.changed() => {}
                }
            });
        }
    });
    (addr, cut_tx)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn krc_sim_link_drop_during_a_long_move_is_followed_to_its_end() {
    let log = Arc::new(Mutex::new(Vec::new()));
    let (sim, addr) = spawn_sim(&tcpcal_bin(), "127.0.0.1:0", &[], &log);
    // Killed on drop: a failed assertion leaks no simulator.
    let mut sim = common::KillOnDrop(sim);
    let (via, cut) = proxy(addr).await;
    let b = kvp_bridge(via).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let from = idle_state(&mut op).await.axes_deg.unwrap();
    let mut target = from;
    target[0] += 25.0;
    // 25 deg at 3 % of 360 deg/s: about 2.3 s.
    send(&mut op, &ClientMessage::Move(axes_move(1, target, 3))).await;
    started(&mut op, 1).await;
    common::controller_moved(addr, &from, 1.0).await;
    cut.send_modify(|n| *n += 1);
    let res = result_of(&mut op, 1).await;
    assert_eq!(res.outcome, MoveOutcome::Done, "{}", res.message);
    assert!(res.message.contains("dropped 1 time"), "{}", res.message);
    assert!(apart(&res.axes_deg.unwrap(), &target) < 1e-3);
    // The next move goes through as usual; the controller saw each move once.
    let mut back = target;
    back[0] -= 5.0;
    let res = request(&mut op, axes_move(2, back, 50)).await;
    assert_eq!(res.outcome, MoveOutcome::Done, "{}", res.message);
    let l = log.clone();
    let moves = settled(&move || sim_moves(&l), 2).await;
    assert_eq!(moves.len(), 2, "{:#?}", log.lock().unwrap());
    assert!(
        !log.lock().unwrap().iter().any(|l| l.starts_with("refused")),
        "{:#?}",
        log.lock().unwrap()
    );
    sim.0.kill().unwrap();
    sim.0.wait().unwrap();
}

// ---------------------------------------------------------------------------------------
// 8. Stop on a controller whose tcpcal.src cannot cancel: start must not resume the move.

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_without_abort_support_keeps_the_move_held_until_the_program_is_restarted() {
    let twin = Twin::new(9);
    twin.emulate_controller_without_abort();
    let b = twin_bridge(twin.clone()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let mut target = idle_state(&mut op).await.axes_deg.unwrap();
    target[0] += 20.0;
    let start = twin.true_flange();
    send(&mut op, &ClientMessage::Move(axes_move(1, target, 1))).await;
    started(&mut op, 1).await;
    common::twin_moved(&twin, &start, 1.0).await;
    send(&mut op, &ClientMessage::Stop).await;
    let res = result_of(&mut op, 1).await;
    assert_eq!(res.outcome, MoveOutcome::Stopped, "{}", res.message);
    assert!(
        res.message.contains("restart tcpcal.src"),
        "{}",
        res.message
    );
    let held = twin.true_flange();
    // Start would release the override and finish the move: refused, still stopped.
    send(&mut op, &ClientMessage::Start).await;
    wait_for(&mut op, |m| {
        matches!(m, ServerMessage::State { state } if state.stopped && state.message.contains("start refused"))
    })
    .await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(twin.true_flange(), held, "the held move resumed");
    // The operator restarts the program on the pendant: the request is dropped; start works.
    twin.restart_program();
    send(&mut op, &ClientMessage::Start).await;
    wait_for(&mut op, |m| {
        matches!(m, ServerMessage::State { state } if !state.stopped && state.override_pct.is_some_and(|o| o > 0))
    })
    .await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(twin.true_flange(), held, "the dropped move resumed");
}

/// Found while testing item 8: `start` wrote the override saved at `stop` back over one the
/// pendant operator had set in between.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn start_keeps_an_override_set_on_the_pendant_while_stopped() {
    let twin = Twin::new(10);
    let b = twin_bridge(twin.clone()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    idle_state(&mut op).await;
    send(&mut op, &ClientMessage::Stop).await;
    wait_for(&mut op, |m| {
        matches!(m, ServerMessage::State { state } if state.stopped && state.override_pct == Some(0))
    })
    .await;
    twin_call(&twin, names::OV_PRO, Command::Write("30".into()));
    send(&mut op, &ClientMessage::Start).await;
    wait_for(&mut op, |m| {
        matches!(m, ServerMessage::State { state } if !state.stopped && state.override_pct.is_some_and(|o| o > 0))
    })
    .await;
    assert_eq!(twin_call(&twin, names::OV_PRO, Command::Read), "30");
}
