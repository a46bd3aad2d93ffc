//! The link actor: the one task that owns the connection to the controller, runs one move
//! (or tool request) at a time through `tcpcal_kuka::handshake::Handshake`, keeps the link
//! alive, reconnects with backoff and applies `stop`.

use std::sync::atomic::Ordering;
use std::time::Duration;

use tcpcal_kuka::handshake::{
    Checked, Handshake, HandshakeConfig, HeldCheck, MoveOutcome as KukaOutcome, MoveSpec,
    MoveTarget as HsTarget, Poll, Snapshot, StateRead,
};
use tcpcal_kuka::krl::KrlValue;
use tcpcal_kuka::kvp::Command;
use tcpcal_kuka::names;
use tcpcal_protocol::{LinkState, Motion, MoveOutcome, MoveTarget, RobotState, ServerMessage};
use tcpcal_robot::RobotModel;
use tokio::sync::{mpsc, watch};

use super::endpoint::{Conn, LinkConfig, LinkError, RobotEndpoint};
use super::request::check_motion;
use super::{InFlight, Job, Robot, Work};

/// Reads a CHAR[] variable as text (quotes removed).
async fn read_name(conn: &mut Conn, name: &str) -> Result<String, String> {
    let text = conn.call(name, Command::Read).await.map_err(|e| {
        format!(
            "cannot read {name} to check the robot model ({e}); the bridge does not move a robot it cannot identify"
        )
    })?;
    Ok(match KrlValue::parse(&text) {
        Ok(KrlValue::Str(s)) => s,
        _ => text.trim().trim_matches('"').to_string(),
    })
}

pub(super) struct Actor {
    /// The arm the bridge was started for (`--robot-model`).
    pub(super) model: RobotModel,
    pub(super) endpoint: RobotEndpoint,
    pub(super) config: LinkConfig,
    pub(super) robot: std::sync::Weak<Robot>,
    pub(super) jobs: mpsc::Receiver<Work>,
    pub(super) stop: watch::Receiver<bool>,
    pub(super) shutting_down: watch::Receiver<bool>,
    /// `$OV_PRO` before `stop` set it to 0.
    pub(super) resume_override: Option<i32>,
    /// Whether the controller's override reflects the current stop request.
    pub(super) applied_stop: bool,
    /// The move being prepared, executed or followed after a reconnect.
    pub(super) in_flight: Option<InFlight>,
    /// The tool write being made or read back after a reconnect.
    pub(super) tool_in_flight: Option<tcpcal_kuka::tooldata::ToolWrite>,
    /// Origin of the handshake's time.
    pub(super) origin: tokio::time::Instant,
    /// A move `stop` could not cancel (a `tcpcal.src` without `TCPCAL_ABORT`): held at
    /// override 0 on the controller; `start` refuses to release the override while it is.
    pub(super) held_seq: Option<i32>,
}

impl Actor {
    pub(super) async fn run(mut self) {
        let mut backoff = self.config.backoff_min;
        loop {
            let Some(robot) = self.robot.upgrade() else {
                return;
            };
            drop(robot);
            let mut conn = match Conn::open(&self.endpoint, self.config.request_timeout).await {
                Ok(c) => c,
                Err(e) => {
                    self.set_state(|s| {
                        s.link = LinkState::Reconnecting;
                        s.message = format!("{e}; retrying in {} ms", backoff.as_millis());
                    });
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(self.config.backoff_max);
                    continue;
                }
            };
            self.applied_stop = false;
            let snap = match self.snapshot(&mut conn).await {
                Ok(s) => s,
                Err(e) => {
                    self.set_state(|s| {
                        s.link = LinkState::Reconnecting;
                        s.message =
                            format!("connected but cannot read the handshake variables: {e}");
                    });
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(self.config.backoff_max);
                    continue;
                }
            };
            if let Err(e) = self.check_model(&mut conn).await {
                // The controller runs another arm: never move it with these kinematics.
                // Keep trying (slowly), so a corrected controller is picked up.
                self.apply_snapshot(&snap, LinkState::Reconnecting, e);
                tokio::time::sleep(self.config.backoff_max).await;
                continue;
            }
            backoff = self.config.backoff_min;
            self.apply_snapshot(
                &snap,
                LinkState::Connected,
                "connected to the controller".into(),
            );
            let now = self.now();
            let result = match self.in_flight.as_mut() {
                Some(f) => {
                    f.handshake.handle_reconnected(&snap, now);
                    if f.handshake.started() {
                        let (id, seq) = (f.request.id, f.handshake.seq());
                        self.set_state(|s| {
                            s.moving = true;
                            s.message = format!(
                                "reconnected during move {id} (seq {seq}): following it to its end; it is not sent again"
                            );
                        });
                    }
                    self.drive(&mut conn).await
                }
                None if self.tool_in_flight.is_some() => self.resume_tool(&mut conn).await,
                None => Ok(()),
            };
            let result = match result {
                Ok(()) => self.serve(&mut conn).await,
                Err(e) => Err(e),
            };
            if let Err(e) = result {
                self.set_state(|s| {
                    s.link = LinkState::Reconnecting;
                    s.message = format!("{e}");
                });
            }
        }
    }

    /// Serves jobs, keep-alives and stop requests until the connection fails.
    async fn serve(&mut self, conn: &mut Conn) -> Result<(), LinkError> {
        let mut keepalive = tokio::time::interval(self.config.keepalive);
        keepalive.reset();
        loop {
            self.apply_stop(conn).await?;
            tokio::select! {
                job = self.jobs.recv() => {
                    let Some(job) = job else { return Ok(()) };
                    match job {
                        Work::Move(job) => self.execute(conn, job).await?,
                        Work::Tool(job) => self.execute_tool(conn, job).await?,
                    }
                    keepalive.reset();
                }
                _ = keepalive.tick() => {
                    let ov = conn.read_int(names::OV_PRO).await?;
                    self.set_state_quiet(|s| s.override_pct = Some(ov));
                }
                changed = self.stop.changed() => {
                    if changed.is_err() { return Ok(()) }
                }
            }
        }
    }

    /// Makes the controller follow the stop request: override 0 and the move in flight
    /// cancelled on `stop`; on `start` the override comes back only when no cancelled move
    /// can resume, and the state is read again.
    async fn apply_stop(&mut self, conn: &mut Conn) -> Result<(), LinkError> {
        let stopped = *self.stop.borrow_and_update();
        if *self.shutting_down.borrow() && !stopped {
            self.cancel_in_flight(conn).await?;
        }
        if stopped {
            if !self.applied_stop {
                let ov = conn.read_int(names::OV_PRO).await?;
                if ov > 0 {
                    self.resume_override = Some(ov);
                }
                conn.write(names::OV_PRO, "0".into()).await?;
                self.applied_stop = true;
                self.set_state(|s| s.override_pct = Some(0));
            }
            return self.cancel_in_flight(conn).await;
        }
        if !self.applied_stop && self.resume_override.is_none() {
            return Ok(());
        }
        if let Some(seq) = self.held_seq {
            let mut check = HeldCheck::new(seq);
            while let Some(name) = check.poll() {
                let reply = conn.exchange(name, Command::Read).await?;
                check.handle_reply(&reply)?;
            }
            if check.still_held() == Some(true) {
                // Releasing the override would finish the cancelled move: stay stopped.
                if let Some(r) = self.robot.upgrade() {
                    r.stopped.send_replace(true);
                    r.update(|s| {
                        s.stopped = true;
                        s.message = format!(
                            "start refused: the controller still holds the stopped move (seq {seq}) and would finish it at the override; restart tcpcal.src on the pendant to drop it (or update tcpcal.src to a version with TCPCAL_ABORT), then press start"
                        );
                    });
                }
                let _ = self.stop.borrow_and_update();
                return Ok(());
            }
            self.held_seq = None;
        }
        if let Some(ov) = self.resume_override.take() {
            // Restore only the bridge's own 0: an override someone set on the pendant while
            // stopped is theirs to keep.
            if conn.read_int(names::OV_PRO).await? == 0 {
                conn.write(names::OV_PRO, ov.to_string()).await?;
            }
        }
        self.applied_stop = false;
        let snap = self.snapshot(conn).await?;
        self.apply_snapshot(
            &snap,
            LinkState::Connected,
            "moves allowed: the controller's state was read again; nothing resumes, send a new move".into(),
        );
        Ok(())
    }

    /// Cancels the move in flight: the handshake writes `TCPCAL_ABORT` = TRUE once if its
    /// flag was sent (a `tcpcal.src` without the variable leaves it held), or abandons it
    /// before the flag.
    async fn cancel_in_flight(&mut self, _conn: &mut Conn) -> Result<(), LinkError> {
        if let Some(f) = self.in_flight.as_mut() {
            f.handshake.cancel();
        }
        Ok(())
    }

    /// The handshake's time: since the actor started, on tokio's clock.
    fn now(&self) -> Duration {
        self.origin.elapsed()
    }

    /// Reads `$ROBNAME[]` and `$TRAFONAME[]` and compares them with the chosen model; the
    /// error is the operator's message (what the controller is, how to choose its model).
    async fn check_model(&self, conn: &mut Conn) -> Result<(), String> {
        let robname = read_name(conn, names::ROBNAME).await?;
        let trafoname = read_name(conn, names::TRAFONAME).await?;
        self.model
            .check_controller_names(&robname, &trafoname)
            .map_err(|e| format!("refusing to move: {e}"))
    }

    async fn snapshot(&self, conn: &mut Conn) -> Result<Snapshot, LinkError> {
        let mut read = StateRead::new();
        while let Some(name) = read.poll() {
            let reply = conn.exchange(name, Command::Read).await?;
            read.handle_reply(&reply)?;
        }
        read.snapshot()
            .ok_or_else(|| LinkError::Protocol("the state read did not complete".into()))
    }

    fn apply_snapshot(&self, snap: &Snapshot, link: LinkState, message: String) {
        self.set_state(|s| {
            s.link = link;
            s.axes_deg = snap.axes;
            s.pose = snap.flange;
            s.tool = snap.tool;
            s.override_pct = Some(snap.override_pct);
            s.done_seq = Some(snap.done_seq);
            s.program_status = Some(snap.status);
            s.moving = snap.go;
            s.message = message;
        });
    }

    fn set_state(&self, f: impl FnOnce(&mut RobotState)) {
        if let Some(r) = self.robot.upgrade() {
            r.update(f);
        }
    }

    fn set_state_quiet(&self, f: impl FnOnce(&mut RobotState)) {
        if let Some(r) = self.robot.upgrade() {
            r.state.send_modify(f);
        }
    }

    fn finish(
        &self,
        id: u64,
        outcome: MoveOutcome,
        status_code: Option<i32>,
        message: String,
        snap: Option<&Snapshot>,
    ) {
        if let Some(r) = self.robot.upgrade() {
            r.busy.store(false, Ordering::SeqCst);
            r.hub.publish(&ServerMessage::MoveResult {
                id,
                outcome,
                status_code,
                message,
                axes_deg: snap.and_then(|s| s.axes),
                pose: snap.and_then(|s| s.flange),
                ended_us: Some(r.hub.clock().now_us()),
            });
        }
    }

    /// Runs the handshake of a new move.
    async fn execute(&mut self, conn: &mut Conn, job: Job) -> Result<(), LinkError> {
        let req = job.request;
        self.set_state(|s| s.moving = true);
        let target = match req.target {
            MoveTarget::Axes { axes_deg } => HsTarget::Axes(axes_deg),
            MoveTarget::Pose { pose, .. } if req.motion == Motion::Lin => HsTarget::Lin(pose),
            MoveTarget::Pose { pose, .. } => HsTarget::Ptp(pose),
        };
        let override_pct = self
            .robot
            .upgrade()
            .and_then(|r| r.state().override_pct)
            .unwrap_or(100);
        let spec = MoveSpec {
            id: req.id,
            target,
            vel_pct: req.vel_pct,
            tool: req.tool.unwrap_or_default(),
            preview_from: job.preview_from,
            override_pct,
        };
        let config = HandshakeConfig {
            poll_interval: self.config.poll,
            move_margin: self.config.move_margin,
            start_tolerance_deg: self.config.start_tolerance_deg,
        };
        // From here until the result, a connection failure leaves the move in flight.
        self.in_flight = Some(InFlight {
            request: req,
            handshake: Handshake::new(spec, config, self.now()),
        });
        self.drive(conn).await
    }

    /// The IO loop around the handshake of the move in flight: its requests over the
    /// connection, the motion check, tokio time, stop; reports the move's end.
    async fn drive(&mut self, conn: &mut Conn) -> Result<(), LinkError> {
        loop {
            self.apply_stop(conn).await?;
            let now = self.now();
            let applied_stop = self.applied_stop;
            let Some(f) = self.in_flight.as_mut() else {
                return Ok(());
            };
            f.handshake.set_override_held(applied_stop);
            f.handshake.handle_timeout(now);
            let command = match f.handshake.poll() {
                Poll::Read(name) => (name, Command::Read),
                Poll::Write(name, value) => (name, Command::Write(value)),
                Poll::Check { axes, tool } => {
                    let Some(robot) = self.robot.upgrade() else {
                        return Ok(());
                    };
                    let result =
                        check_motion(&robot.check, &axes, &f.request, &tool).map(|plan| Checked {
                            status: plan.target.status,
                            turn: plan.target.turn,
                            target_axes: plan.target.axes.0,
                            duration_s: plan.duration_s,
                        });
                    f.handshake.handle_check(result);
                    continue;
                }
                Poll::Started {
                    seq,
                    from_axes,
                    target_axes,
                } => {
                    if let Some(robot) = self.robot.upgrade() {
                        robot.hub.publish(&ServerMessage::MoveStarted {
                            request: f.request,
                            seq,
                            from_axes_deg: Some(from_axes),
                            axes_deg: Some(target_axes),
                        });
                    }
                    continue;
                }
                Poll::WaitUntil(t) => {
                    tokio::time::sleep_until(self.origin + t).await;
                    continue;
                }
                Poll::Relink => {
                    return Err(LinkError::Io(
                        "the link to the controller was lost during the move".into(),
                    ));
                }
                Poll::Done(report) => {
                    self.in_flight = None;
                    if report.held {
                        self.held_seq = Some(report.seq);
                    }
                    let outcome = MoveOutcome::from(report.outcome);
                    if let (Some(snap), false) =
                        (&report.snapshot, report.outcome == KukaOutcome::Interrupted)
                    {
                        self.apply_snapshot(snap, LinkState::Connected, report.message.clone());
                    }
                    self.finish(
                        report.id,
                        outcome,
                        report.status_code,
                        report.message,
                        report.snapshot.as_ref(),
                    );
                    return Ok(());
                }
            };
            let (name, command) = command;
            match conn.exchange(name, command).await {
                Ok(reply) => f.handshake.handle_reply(&reply)?,
                Err(e) => {
                    f.handshake.handle_link_lost();
                    return Err(e);
                }
            }
        }
    }
}
