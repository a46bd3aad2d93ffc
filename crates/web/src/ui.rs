//! The operator screen as one pure state machine: where the run stands (idle, running,
//! paused, stopped, lost, finished, failed), whether the bridge, the robot and the camera
//! are ready (each with a plain reason), and who is in control. Every button's enabled
//! state and label, the status sentence and the readiness lights follow from it
//! ([`Ui::controls`]); the page only writes them into the DOM. No DOM, socket or clock
//! here (time comes in as `now_ms`), so native tests drive it directly.

use tcpcal_protocol::Role;

/// Grace after connecting before a missing first camera image counts as a fault, ms.
pub const FIRST_FRAME_GRACE_MS: f64 = 3000.0;
/// A camera that sent nothing for this long is shown as lost, ms.
pub const CAMERA_STALE_MS: f64 = 5000.0;
/// Longest wait for the robot's pose or a camera image during a run before it ends, ms.
pub const WAIT_LIMIT_MS: f64 = 15000.0;
/// A move still running after this long is flagged (the run keeps waiting for it), ms.
pub const MOVE_WAIT_LIMIT_MS: f64 = 60000.0;

/// The reason shown while no camera image has arrived.
pub const NO_CAMERA_IMAGE: &str = "No camera image: check the cable and the light";

/// Words that start what an operator should do ("check that the backlight is on").
const ADVICE_VERBS: [&str; 14] = [
    "check",
    "remove",
    "move",
    "make",
    "acknowledge",
    "preview",
    "start",
    "press",
    "reduce",
    "increase",
    "look",
    "jog",
    "turn",
    "clean",
];

/// The run status after a TCP check: its verdict, in the operator's words.
fn check_status(moves: usize, v: &CheckVerdict) -> (String, Tone) {
    let (word, tone) = if v.passed {
        ("passed", Tone::Done)
    } else {
        ("failed", Tone::Warn)
    };
    (
        format!(
            "TCP check of tool {} {word} in {moves} moves: the tip is {:.3} mm from the stored TCP (tolerance {:.3} mm).",
            v.tool, v.deviation_mm, v.tolerance_mm
        ),
        tone,
    )
}

/// A failure reason with what to do first: "check that the backlight is on. (no dark
/// object found ...)" from "no dark object found ...: check that the backlight is on".
/// A reason without advice stays as it is.
pub fn lead_with_advice(reason: &str) -> String {
    let starts_advice = |s: &str| {
        let s = s.trim_start().to_lowercase();
        ADVICE_VERBS
            .iter()
            .any(|v| s.starts_with(v) && s[v.len()..].starts_with([' ', ',']))
    };
    if starts_advice(reason) {
        return reason.trim().to_string();
    }
    let cut = reason
        .match_indices(": ")
        .map(|(i, _)| i)
        .find(|&i| starts_advice(&reason[i + 2..]));
    match cut {
        Some(i) => format!(
            "{}. ({})",
            reason[i + 2..].trim().trim_end_matches('.'),
            reason[..i].trim()
        ),
        None => reason.to_string(),
    }
}

/// One readiness light: green with what is fine, amber while waiting, red with what to do.
#[derive(Debug, Clone, PartialEq)]
pub enum Light {
    /// Ready; the text says what is connected.
    Ok(String),
    /// Not ready yet, expected to come by itself.
    Waiting(String),
    /// Not ready; the text says what to check.
    Bad(String),
}

impl Light {
    /// True when this part is ready.
    pub fn is_ok(&self) -> bool {
        matches!(self, Light::Ok(_))
    }

    /// The text beside the light.
    pub fn text(&self) -> &str {
        match self {
            Light::Ok(t) | Light::Waiting(t) | Light::Bad(t) => t,
        }
    }

    /// CSS class of the light: `ok`, `wait` or `bad`.
    pub fn class(&self) -> &'static str {
        match self {
            Light::Ok(_) => "ok",
            Light::Waiting(_) => "wait",
            Light::Bad(_) => "bad",
        }
    }
}

/// The page's link to the bridge, as the screen needs it.
#[derive(Debug, Clone, PartialEq)]
pub enum Link {
    /// Opening the socket or waiting for the hello.
    Connecting,
    /// Connected (since `since_ms`, page clock).
    Connected {
        /// When the hello was answered, ms.
        since_ms: f64,
    },
    /// The bridge refused the page; why.
    Refused(String),
    /// The connection dropped; the page retries by itself.
    Lost(String),
    /// Demo mode: the twin runs in the page, no bridge.
    Demo,
}

/// What the bridge says of the robot, reduced to what readiness needs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotFacts {
    /// The controller link is up.
    pub link_ok: bool,
    /// `$AXIS_ACT` and the flange pose have been read.
    pub pose_known: bool,
    /// The bridge is stopped (after a STOP, until the operator's start).
    pub stopped: bool,
    /// An operator page is connected to the bridge.
    pub operator_connected: bool,
}

/// Where the calibration run stands.
#[derive(Debug, Clone, PartialEq)]
pub enum Run {
    /// No run yet (or the page was reloaded).
    Idle,
    /// A run is going on.
    Running,
    /// Paused by the operator: the current move finished, none is sent.
    Paused,
    /// Stopped by the operator at this move.
    Stopped {
        /// The move number when STOP was pressed.
        at_move: usize,
    },
    /// The bridge went away during the run at this move; the run is over.
    Lost {
        /// The move number when the bridge went away.
        at_move: usize,
        /// True once the page is connected again.
        reconnected: bool,
    },
    /// The calibration finished with a result.
    Finished {
        /// Moves it took.
        moves: usize,
    },
    /// A TCP check ended with a verdict.
    Checked {
        /// Moves it took.
        moves: usize,
        /// What it found.
        verdict: CheckVerdict,
    },
    /// The calibration ended without a result.
    Failed {
        /// The move number when it failed.
        at_move: usize,
        /// Why, saying what to do.
        reason: String,
    },
    /// The run stopped because the page that ran it went away (reloaded, closed): the
    /// bridge paused the robot, nothing moves until the operator presses Start over.
    Interrupted {
        /// Moves done when it stopped.
        at_move: usize,
        /// Its estimate of the moves in all at that point.
        of_about: usize,
        /// What stopped it, in words.
        why: String,
    },
}

/// A TCP check's verdict as the run status says it.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckVerdict {
    /// The controller tool slot checked.
    pub tool: u8,
    /// True when the deviation is within the tolerance.
    pub passed: bool,
    /// How far the real tip is from the stored TCP, mm.
    pub deviation_mm: f64,
    /// The tolerance it was checked against, mm.
    pub tolerance_mm: f64,
}

impl From<&tcpcal_protocol::event::CheckEvent> for CheckVerdict {
    fn from(c: &tcpcal_protocol::event::CheckEvent) -> Self {
        Self {
            tool: c.n,
            passed: c.result.passed,
            deviation_mm: c.result.deviation_norm_mm,
            tolerance_mm: c.result.tolerance_mm,
        }
    }
}

/// What the runner waits for, to time out waits that should not last.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// The robot's pose.
    Pose,
    /// A camera image taken after the last move.
    Frame,
    /// A move's result.
    Move,
    /// The operator's confirmation of a previewed move (step mode): never times out.
    Confirm,
}

/// The answer to pressing Start.
#[derive(Debug, Clone, PartialEq)]
pub enum StartDecision {
    /// Begin a new run now.
    Begin,
    /// A run is going on: the restart question is now shown.
    Ask,
    /// Start is not possible; why.
    Refused(String),
}

/// One button as the screen wants it.
#[derive(Debug, Clone, PartialEq)]
pub struct Button {
    /// Shown at all.
    pub visible: bool,
    /// Can be pressed.
    pub enabled: bool,
    /// Its text.
    pub label: &'static str,
}

impl Button {
    fn new(visible: bool, enabled: bool, label: &'static str) -> Self {
        Self {
            visible,
            enabled: visible && enabled,
            label,
        }
    }
}

/// The status sentence's tone (also its CSS class).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tone {
    /// Nothing wrong.
    Info,
    /// Needs the operator's attention.
    Warn,
    /// Something failed.
    Bad,
    /// Finished with a result.
    Done,
}

impl Tone {
    /// CSS class name.
    pub fn class(self) -> &'static str {
        match self {
            Tone::Info => "info",
            Tone::Warn => "warn",
            Tone::Bad => "bad",
            Tone::Done => "done",
        }
    }
}

/// Everything the page shows that follows from the state.
#[derive(Debug, Clone, PartialEq)]
pub struct Controls {
    /// Start (or "Start over..." during a run, which asks first).
    pub start: Button,
    /// Why Start is disabled, when it is.
    pub start_reason: Option<String>,
    /// Pause: only while running.
    pub pause: Button,
    /// Resume: only while paused.
    pub resume: Button,
    /// STOP: always visible; enabled for the operator (and in demo mode).
    pub stop: Button,
    /// Step mode's "Confirm move".
    pub confirm: Button,
    /// The manual jog.
    pub manual: Button,
    /// The studies (in-page twin).
    pub study: Button,
    /// Copy the `$TOOL_DATA` line.
    pub copy: Button,
    /// Download the session record.
    pub download: Button,
    /// The set-up inputs (camera base, angles, mode) are locked during a run.
    pub form_locked: bool,
    /// The restart question is open.
    pub ask_restart: bool,
    /// The status sentence under the buttons.
    pub status: String,
    /// Its tone.
    pub tone: Tone,
    /// The lights: bridge, robot, camera.
    pub lights: [(&'static str, Light); 3],
    /// The read-only banner, for a page that is not in control.
    pub banner: Option<String>,
    /// "Take control": a read-only page with the operator link, while no operator is
    /// connected (the one in control closed the page or lost the connection).
    pub take_control: Button,
    /// "Request control": a read-only page with the operator link asks the operator.
    pub request_control: Button,
    /// The operator's question when another page asks for control ("... asks for control").
    pub handover_ask: Option<String>,
    /// The operator's answers: hand control over (not during a run), or keep it.
    pub hand_over: Button,
    /// Keeps control; the requester is told.
    pub keep_control: Button,
}

/// This page's own request for control.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MyRequest {
    /// None asked (or answered and forgotten).
    None,
    /// Sent; the bridge has not shown it yet.
    Sent,
    /// The bridge shows it to the operator.
    Shown,
    /// The operator kept control.
    Declined,
}

/// The screen's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Ui {
    link: Link,
    role: Option<Role>,
    /// The bridge refused us the operator role although we sent a token.
    operator_refused: Option<String>,
    /// This page was opened with the operator link (it holds the token).
    has_token: bool,
    /// This page was opened with the observer link: it watches read-only by design.
    observer_link: bool,
    /// When the operator in control connected, as "HH:MM" (local), when known.
    operator_since: Option<String>,
    robot: Option<RobotFacts>,
    last_frame_ms: Option<f64>,
    run: Run,
    ask_restart: bool,
    move_no: usize,
    moves_left: usize,
    run_started_ms: f64,
    /// The move number the pace is measured from (0, or where an observer joined).
    pace_from_move: usize,
    step_mode: bool,
    confirm_pending: bool,
    has_result: bool,
    has_session: bool,
    wait: Option<(Wait, f64)>,
    /// Who asks the operator for control, as the bridge names them.
    control_request: Option<String>,
    my_request: MyRequest,
}

impl Default for Ui {
    fn default() -> Self {
        Self::new()
    }
}

impl Ui {
    /// A page that is connecting to the bridge, with no run.
    pub fn new() -> Self {
        Self {
            link: Link::Connecting,
            role: None,
            operator_refused: None,
            has_token: false,
            observer_link: false,
            operator_since: None,
            robot: None,
            last_frame_ms: None,
            run: Run::Idle,
            ask_restart: false,
            move_no: 0,
            moves_left: 0,
            run_started_ms: 0.0,
            pace_from_move: 0,
            step_mode: false,
            confirm_pending: false,
            has_result: false,
            has_session: false,
            wait: None,
            control_request: None,
            my_request: MyRequest::None,
        }
    }

    /// Where the run stands.
    pub fn run(&self) -> &Run {
        &self.run
    }

    /// The move number shown everywhere: moves requested so far in this run.
    pub fn move_no(&self) -> usize {
        self.move_no
    }

    /// True when this page commands the robot (operator, or demo mode).
    pub fn in_control(&self) -> bool {
        self.link == Link::Demo || self.role == Some(Role::Operator)
    }

    /// The page was opened with the operator link (`#token=...`).
    pub fn set_has_token(&mut self, has: bool) {
        self.has_token = has;
    }

    /// The page was opened with the observer link (`#observer=...`).
    pub fn set_observer_link(&mut self, has: bool) {
        self.observer_link = has;
    }

    /// True when this read-only page may take control now: it has the operator link and
    /// no operator is connected.
    pub fn can_take_control(&self) -> bool {
        !self.in_control()
            && self.has_token
            && matches!(self.link, Link::Connected { .. })
            && self.robot.is_some_and(|r| !r.operator_connected)
    }

    /// True when this read-only page may ask the operator for control: it has the
    /// operator link, an operator is connected, and no request is pending.
    pub fn can_request_control(&self) -> bool {
        !self.in_control()
            && self.has_token
            && matches!(self.link, Link::Connected { .. })
            && self.robot.is_some_and(|r| r.operator_connected)
            && self.control_request.is_none()
            && matches!(self.my_request, MyRequest::None | MyRequest::Declined)
    }

    /// This page sent its request for control.
    pub fn request_sent(&mut self) {
        self.my_request = MyRequest::Sent;
    }

    /// The bridge refused this page's request (another page asked first, say).
    pub fn request_refused(&mut self) {
        self.my_request = MyRequest::None;
    }

    /// This page's own request for control.
    pub fn my_request(&self) -> MyRequest {
        self.my_request
    }

    /// The pending request for control in the bridge's state (who asks), after
    /// [`Ui::robot`] of the same state. True when this page's request was granted: the
    /// operator left with it pending (handed over), and the page takes control now.
    pub fn control_request(&mut self, who: Option<String>) -> bool {
        self.control_request = who;
        let operator_gone = self.robot.is_some_and(|r| !r.operator_connected);
        match (self.my_request, &self.control_request) {
            (MyRequest::Sent, Some(_)) => self.my_request = MyRequest::Shown,
            (MyRequest::Sent | MyRequest::Shown, None) if operator_gone => {
                self.my_request = MyRequest::None;
                return true;
            }
            (MyRequest::Shown, None) => self.my_request = MyRequest::Declined,
            _ => {}
        }
        false
    }

    /// Demo mode: the twin in the page is always ready.
    pub fn demo(&mut self, now_ms: f64) {
        self.link = Link::Demo;
        self.role = Some(Role::Operator);
        self.last_frame_ms = Some(now_ms);
    }

    /// The socket is opening.
    pub fn connecting(&mut self) {
        if self.link != Link::Demo {
            self.link = Link::Connecting;
        }
    }

    /// The bridge answered the hello with this role.
    pub fn connected(&mut self, role: Role, now_ms: f64) {
        self.link = Link::Connected { since_ms: now_ms };
        self.role = Some(role);
        if role == Role::Operator {
            self.operator_refused = None;
        }
        self.robot = None;
        self.last_frame_ms = None;
        if let Run::Lost { at_move, .. } = self.run {
            self.run = Run::Lost {
                at_move,
                reconnected: true,
            };
        }
    }

    /// The bridge said why we are not the operator ("another operator is connected").
    pub fn operator_refused(&mut self, why: &str) {
        self.operator_refused = Some(why.to_string());
    }

    /// The bridge refused the connection.
    pub fn refused(&mut self, why: &str) {
        self.link = Link::Refused(why.to_string());
    }

    /// The connection to the bridge dropped: a run going on is lost.
    pub fn bridge_lost(&mut self, why: &str) {
        self.link = Link::Lost(why.to_string());
        self.robot = None;
        self.ask_restart = false;
        self.wait = None;
        self.confirm_pending = false;
        if matches!(self.run, Run::Running | Run::Paused) {
            self.run = Run::Lost {
                at_move: self.move_no,
                reconnected: false,
            };
        }
    }

    /// The bridge's robot state; `operator_since` is when the operator in control
    /// connected, formatted "HH:MM". An observer sees the operator's STOP here.
    pub fn robot(&mut self, facts: RobotFacts, operator_since: Option<String>) {
        self.operator_since = operator_since;
        if facts.stopped && !self.in_control() && matches!(self.run, Run::Running | Run::Paused) {
            self.run = Run::Stopped {
                at_move: self.move_no,
            };
        }
        self.robot = Some(facts);
    }

    /// A camera image arrived.
    pub fn frame(&mut self, now_ms: f64) {
        self.last_frame_ms = Some(now_ms);
    }

    /// The three readiness lights at `now_ms`.
    pub fn readiness(&self, now_ms: f64) -> [(&'static str, Light); 3] {
        let bridge = match &self.link {
            Link::Demo => Light::Ok("in-page twin (demo)".into()),
            Link::Connected { .. } => Light::Ok("connected".into()),
            Link::Connecting => Light::Waiting("connecting to the bridge...".into()),
            Link::Lost(_) => Light::Bad(
                "Bridge lost: check that tcpcal-bridge is running (the page reconnects by itself)"
                    .into(),
            ),
            Link::Refused(why) => Light::Bad(format!("Bridge refused this page: {why}")),
        };
        let robot = match (&self.link, self.robot) {
            (Link::Demo, _) => Light::Ok("digital twin".into()),
            (Link::Connected { .. }, Some(r)) if !r.link_ok => Light::Bad(
                "Controller not answering: check that the controller is on and KUKAVARPROXY runs"
                    .into(),
            ),
            (Link::Connected { .. }, Some(r)) if !r.pose_known => {
                Light::Waiting("reading the robot's pose...".into())
            }
            (Link::Connected { .. }, Some(_)) => Light::Ok("controller connected".into()),
            (Link::Connected { .. }, None) => {
                Light::Waiting("waiting for the robot's state...".into())
            }
            _ => Light::Waiting("unknown without the bridge".into()),
        };
        let camera = match (&self.link, self.last_frame_ms) {
            (Link::Demo, _) => Light::Ok("twin camera".into()),
            (Link::Connected { .. }, Some(t)) if now_ms - t > CAMERA_STALE_MS => {
                Light::Bad(format!(
                    "No camera image for {:.0} s: check the cable and the light",
                    (now_ms - t) / 1000.0
                ))
            }
            (Link::Connected { .. }, Some(_)) => Light::Ok("images arriving".into()),
            (Link::Connected { since_ms }, None) if now_ms - since_ms < FIRST_FRAME_GRACE_MS => {
                Light::Waiting("waiting for the first camera image...".into())
            }
            (Link::Connected { .. }, None) => Light::Bad(NO_CAMERA_IMAGE.into()),
            _ => Light::Waiting("unknown without the bridge".into()),
        };
        [("Bridge", bridge), ("Robot", robot), ("Camera", camera)]
    }

    /// Why a run cannot start now (the first light that is not green), if anything.
    pub fn not_ready(&self, now_ms: f64) -> Option<String> {
        if !self.in_control() {
            return Some(self.read_only_text());
        }
        self.readiness(now_ms)
            .into_iter()
            .find(|(_, l)| !l.is_ok())
            .map(|(name, l)| match l {
                Light::Waiting(t) => format!("{name}: {t}"),
                other => other.text().to_string(),
            })
    }

    fn read_only_text(&self) -> String {
        if self.observer_link && !self.has_token {
            return self.watcher_text();
        }
        let who = match (
            &self.operator_since,
            self.robot.map(|r| r.operator_connected),
        ) {
            (Some(since), Some(true)) => format!("Another operator is in control since {since}"),
            (None, Some(true)) => "Another operator is in control".to_string(),
            _ if self.can_take_control() => {
                return "No operator is in control: this page is read-only until you press Take control."
                    .to_string();
            }
            _ => "No operator is in control".to_string(),
        };
        let why = match &self.operator_refused {
            Some(w) if w.contains("wrong") => " (wrong operator token)",
            _ => "",
        };
        let request = match self.my_request {
            MyRequest::Sent | MyRequest::Shown => {
                " You asked for control: waiting for the operator's answer."
            }
            MyRequest::Declined => " The operator kept control.",
            MyRequest::None if self.has_token => " Press Request control to ask for it.",
            MyRequest::None => "",
        };
        format!(
            "{who}{why}: this page is read-only. You see the camera, the preview, the progress and the result.{request}"
        )
    }

    /// The banner of a page opened with the observer link: it watches, as it asked to.
    fn watcher_text(&self) -> String {
        let operator = match (
            &self.operator_since,
            self.robot.map(|r| r.operator_connected),
        ) {
            (Some(since), Some(true)) => format!("the operator is in control since {since}"),
            (None, Some(true)) => "the operator is in control".to_string(),
            _ => "no operator is in control".to_string(),
        };
        format!(
            "You watch read-only with the observer link ({operator}). You see the camera, the preview, the progress and the result."
        )
    }

    /// Start was pressed at `now_ms`.
    pub fn start_pressed(&mut self, now_ms: f64) -> StartDecision {
        if let Some(why) = self.not_ready(now_ms) {
            return StartDecision::Refused(why);
        }
        if matches!(self.run, Run::Running | Run::Paused) {
            self.ask_restart = true;
            return StartDecision::Ask;
        }
        StartDecision::Begin
    }

    /// The operator answered the restart question: true starts over (the caller stops the
    /// current run and begins a new one), false keeps the run going.
    pub fn restart_answer(&mut self, start_over: bool, now_ms: f64) -> StartDecision {
        if !self.ask_restart {
            return StartDecision::Refused("no restart was asked".into());
        }
        self.ask_restart = false;
        if !start_over {
            return StartDecision::Refused("the run goes on".into());
        }
        match self.not_ready(now_ms) {
            Some(why) => StartDecision::Refused(why),
            None => StartDecision::Begin,
        }
    }

    /// A run began (here, or the operator's, seen by an observer).
    pub fn run_started(&mut self, step_mode: bool, now_ms: f64) {
        self.run = Run::Running;
        self.ask_restart = false;
        self.move_no = 0;
        self.moves_left = 0;
        self.run_started_ms = now_ms;
        self.pace_from_move = 0;
        self.step_mode = step_mode;
        self.confirm_pending = false;
        self.has_result = false;
        self.has_session = true;
        self.wait = None;
    }

    /// The procedure's progress: moves requested so far, the estimate of those left, and
    /// whether it is paused. A page not in control follows the operator's run by it (it
    /// may have joined after the start).
    pub fn progress(&mut self, moves_done: usize, moves_left: usize, paused: bool, now_ms: f64) {
        self.move_no = moves_done;
        self.moves_left = moves_left;
        if !self.in_control() && matches!(self.run, Run::Idle | Run::Running | Run::Paused) {
            if self.run == Run::Idle {
                // Joined mid-run: the pace counts from here.
                self.run_started_ms = now_ms;
                self.pace_from_move = moves_done;
            }
            self.run = if paused { Run::Paused } else { Run::Running };
        }
    }

    /// Pause pressed; false when there is nothing to pause.
    pub fn pause(&mut self) -> bool {
        if self.run == Run::Running && self.in_control() {
            self.run = Run::Paused;
            true
        } else {
            false
        }
    }

    /// Resume pressed; false (nothing happens) unless the run is paused.
    pub fn resume(&mut self) -> bool {
        if self.run == Run::Paused && self.in_control() {
            self.run = Run::Running;
            true
        } else {
            false
        }
    }

    /// STOP pressed on this page: a run going on ends as stopped by the operator.
    pub fn stop(&mut self) {
        self.ask_restart = false;
        self.confirm_pending = false;
        self.wait = None;
        if matches!(self.run, Run::Running | Run::Paused) {
            self.run = Run::Stopped {
                at_move: self.move_no,
            };
        }
    }

    /// The operator's run (seen by a page not in control, or replayed) was stopped at
    /// `at_move`.
    pub fn stopped_at(&mut self, at_move: usize) {
        self.move_no = at_move;
        self.run = Run::Stopped { at_move };
        self.ask_restart = false;
        self.wait = None;
        self.confirm_pending = false;
    }

    /// The calibration finished with a result.
    pub fn finished(&mut self) {
        self.run = Run::Finished {
            moves: self.move_no,
        };
        self.has_result = true;
        self.ask_restart = false;
        self.wait = None;
        self.confirm_pending = false;
    }

    /// A TCP check began on this page: a run like a calibration's, but the calibration's
    /// result, if any, stays (Copy keeps working).
    pub fn check_started(&mut self, step_mode: bool, now_ms: f64) {
        let had_result = self.has_result;
        self.run_started(step_mode, now_ms);
        self.has_result = had_result;
    }

    /// A TCP check finished with this verdict (shown with the tools too; the calibration's
    /// result, if any, stays).
    pub fn check_finished(&mut self, verdict: CheckVerdict) {
        self.run = Run::Checked {
            moves: self.move_no,
            verdict,
        };
        self.ask_restart = false;
        self.wait = None;
        self.confirm_pending = false;
    }

    /// The calibration ended without a result.
    pub fn failed(&mut self, reason: &str) {
        if matches!(self.run, Run::Stopped { .. }) {
            return;
        }
        self.run = Run::Failed {
            at_move: self.move_no,
            reason: reason.to_string(),
        };
        self.ask_restart = false;
        self.wait = None;
        self.confirm_pending = false;
    }

    /// The run stopped at move `at_move` of about `of_about` because its page went away
    /// (`why`): the bridge paused, the run is over.
    pub fn interrupted(&mut self, at_move: usize, of_about: usize, why: &str) {
        self.run = Run::Interrupted {
            at_move,
            of_about,
            why: why.to_string(),
        };
        self.move_no = at_move;
        self.moves_left = of_about.saturating_sub(at_move);
        self.ask_restart = false;
        self.wait = None;
        self.confirm_pending = false;
    }

    /// The page caught up with a run that was going on before it came (the session's
    /// records replayed): the pace of the time left counts from now.
    pub fn caught_up(&mut self, now_ms: f64) {
        self.run_started_ms = now_ms;
        self.pace_from_move = self.move_no;
    }

    /// Step mode: a checked move waits (true) or no longer waits for the confirmation.
    pub fn confirm_pending(&mut self, on: bool) {
        self.confirm_pending = on && self.run == Run::Running;
    }

    /// What the runner waits for and since when (page clock, ms), at `now_ms`. Returns the
    /// reason the run must end when a wait for the pose or an image lasted too long (the
    /// caller ends the run; the state is then failed with that reason).
    pub fn waiting(&mut self, wait: Option<(Wait, f64)>, now_ms: f64) -> Option<String> {
        self.wait = wait;
        if self.run != Run::Running {
            return None;
        }
        let (what, since) = wait?;
        if now_ms - since <= WAIT_LIMIT_MS {
            return None;
        }
        let secs = WAIT_LIMIT_MS / 1000.0;
        let reason = match what {
            Wait::Pose => format!(
                "The robot's pose was not read for {secs:.0} s: check the controller and its link (KUKAVARPROXY), then Start"
            ),
            Wait::Frame => format!(
                "No camera image for {secs:.0} s: check the cable and the light, then Start"
            ),
            Wait::Move | Wait::Confirm => return None,
        };
        self.failed(&reason);
        Some(reason)
    }

    /// "move 11 of about 39, about 30 s left" (the time from this run's pace so far);
    /// before the procedure has planned a move, "preparing the first move".
    pub fn progress_text(&self, now_ms: f64) -> String {
        let total = self.move_no + self.moves_left;
        if total == 0 {
            return "preparing the first move".into();
        }
        let mut text = format!("move {} of about {}", self.move_no, total);
        let paced = self.move_no.saturating_sub(self.pace_from_move);
        if !self.step_mode && paced >= 3 && self.moves_left > 0 {
            let per_move_ms = (now_ms - self.run_started_ms) / paced as f64;
            let left_s = (per_move_ms * self.moves_left as f64 / 1000.0).max(1.0);
            if left_s >= 90.0 {
                text.push_str(&format!(", about {:.0} min left", left_s / 60.0));
            } else {
                text.push_str(&format!(
                    ", about {:.0} s left",
                    (left_s / 5.0).ceil() * 5.0
                ));
            }
        }
        text
    }

    /// The status sentence and its tone at `now_ms`.
    fn status(&self, now_ms: f64) -> (String, Tone) {
        let not_ready = self.not_ready(now_ms);
        match &self.run {
            Run::Idle => match not_ready {
                None => ("Ready: press Start.".into(), Tone::Info),
                Some(why) if !self.in_control() => (why, Tone::Info),
                Some(_) => (
                    "Not ready: fix what is red or amber above, then press Start.".into(),
                    Tone::Warn,
                ),
            },
            Run::Running => {
                let mut text = format!("Running: {}.", self.progress_text(now_ms));
                let mut tone = Tone::Info;
                match self.wait {
                    Some((Wait::Move, since)) if now_ms - since > MOVE_WAIT_LIMIT_MS => {
                        text = format!(
                            "Move {} has not ended for {:.0} s: check the robot (drives on, override, no fault on the pendant), or press STOP.",
                            self.move_no,
                            (now_ms - since) / 1000.0
                        );
                        tone = Tone::Warn;
                    }
                    Some((Wait::Confirm, _)) if self.confirm_pending => {
                        text.push_str(" Check the move in the preview, then press Confirm move.");
                    }
                    _ => {}
                }
                (text, tone)
            }
            Run::Paused => (
                format!(
                    "Paused at move {}: press Resume to go on, or Start over.",
                    self.move_no
                ),
                Tone::Warn,
            ),
            Run::Stopped { at_move } if self.in_control() => (
                format!("Stopped by the operator at move {at_move}. Press Start for a new run."),
                Tone::Warn,
            ),
            Run::Stopped { at_move } => (
                format!("Stopped by the operator at move {at_move}."),
                Tone::Warn,
            ),
            Run::Lost {
                at_move,
                reconnected: false,
            } => (
                format!(
                    "Bridge lost at move {at_move}: the robot ends or halts that move by itself; the page reconnects."
                ),
                Tone::Bad,
            ),
            Run::Lost {
                at_move,
                reconnected: true,
            } => (
                format!("The run was lost at move {at_move}: check the robot, then Start."),
                Tone::Bad,
            ),
            Run::Finished { moves } => (
                format!("Finished in {moves} moves: the result is below."),
                Tone::Done,
            ),
            Run::Checked { moves, verdict } => check_status(*moves, verdict),
            Run::Failed { at_move, reason } => (
                format!("Failed at move {at_move}: {}", lead_with_advice(reason)),
                Tone::Bad,
            ),
            Run::Interrupted {
                at_move,
                of_about,
                why,
            } if self.in_control() => (
                format!(
                    "The run was interrupted at move {at_move} of about {of_about}: {why}. The bridge paused the robot: nothing moves until you press Start over."
                ),
                Tone::Warn,
            ),
            Run::Interrupted {
                at_move,
                of_about,
                why,
            } => (
                format!(
                    "The operator's run was interrupted at move {at_move} of about {of_about}: {why}."
                ),
                Tone::Warn,
            ),
        }
    }

    /// Every button, the status and the lights, as they follow from the state at `now_ms`.
    pub fn controls(&self, now_ms: f64) -> Controls {
        let control = self.in_control();
        let not_ready = self.not_ready(now_ms);
        let active = matches!(self.run, Run::Running | Run::Paused);
        let start_label = match self.run {
            _ if active => "Start over...",
            Run::Interrupted { .. } => "Start over",
            _ => "Start",
        };
        let start = Button::new(
            true,
            control && not_ready.is_none() && !self.ask_restart,
            start_label,
        );
        // A page not in control has the banner for the reason, a lost or refused bridge
        // the error bar: no second copy under Start.
        let bridge_down = matches!(self.link, Link::Lost(_) | Link::Refused(_));
        let start_reason = match (&not_ready, start.enabled) {
            (Some(why), false) if control && !bridge_down => Some(why.clone()),
            _ => None,
        };
        let idle = !active;
        let (status, tone) = self.status(now_ms);
        Controls {
            start,
            start_reason,
            pause: Button::new(self.run == Run::Running, control, "Pause"),
            resume: Button::new(self.run == Run::Paused, control, "Resume"),
            // Anyone may stop the robot (the bridge never refuses a STOP).
            stop: Button::new(
                true,
                matches!(self.link, Link::Demo | Link::Connected { .. }),
                "STOP",
            ),
            confirm: Button::new(
                control && self.step_mode && active,
                self.confirm_pending && self.run == Run::Running,
                "Confirm move",
            ),
            manual: Button::new(
                true,
                control && idle && not_ready.is_none(),
                "Preview & move",
            ),
            study: Button::new(true, control && idle, "Run study"),
            copy: Button::new(true, self.has_result, "Copy"),
            download: Button::new(true, self.has_session && idle, "Download"),
            form_locked: !control || active,
            ask_restart: self.ask_restart,
            status,
            tone,
            lights: self.readiness(now_ms),
            banner: (!control && matches!(self.link, Link::Connected { .. }))
                .then(|| self.read_only_text()),
            take_control: Button::new(self.can_take_control(), true, "Take control"),
            request_control: Button::new(
                !control
                    && self.has_token
                    && self.robot.is_some_and(|r| r.operator_connected)
                    && matches!(self.link, Link::Connected { .. }),
                self.can_request_control(),
                match self.my_request {
                    MyRequest::Sent | MyRequest::Shown => "Asked: waiting...",
                    _ => "Request control",
                },
            ),
            handover_ask: self
                .control_request
                .as_ref()
                .filter(|_| control && self.link != Link::Demo)
                .map(|who| {
                    if active {
                        format!(
                            "{who} asks for control. Finish or stop the run first, then hand over."
                        )
                    } else {
                        format!(
                            "{who} asks for control. Hand it over? This page becomes read-only."
                        )
                    }
                }),
            hand_over: Button::new(control && self.control_request.is_some(), idle, "Hand over"),
            keep_control: Button::new(
                control && self.control_request.is_some(),
                true,
                "Keep control",
            ),
        }
    }
}

#[cfg(test)]
mod tests;
