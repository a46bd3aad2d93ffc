//! The messages between the browser app and `tcpcal-bridge`.
//!
//! Control and state travel as JSON text messages tagged by an `op` field
//! (in the style of foxglove's WebSocket protocol); camera frames travel as
//! binary messages with a small fixed header (see [`frame`]). Both sides use
//! these types, so a change here is a change of the protocol and bumps
//! [`PROTOCOL_VERSION`].

use serde::{Deserialize, Serialize};
pub use tcpcal_geometry::KukaFrame;

pub mod event;
pub mod frame;
pub mod image;
pub mod plant;
pub mod session;
pub mod tools;

pub use event::SessionEvent;
pub use session::{SessionSnapshot, SessionSummary};
/// How a tool write ended: one type, the one of `tcpcal_kuka`'s tool-write state machine.
pub use tcpcal_kuka::tooldata::{ToolWriteOutcome, ToolWriteReport};
pub use tools::{RecordDetail, RecordKind, RecordOutcome, ToolInfo, ToolRecord};

/// Version of the browser <-> bridge protocol; both sides refuse a mismatch.
/// 3: session events are typed ([`SessionEvent`]) instead of a free `kind` and `data`.
/// 4: the `check` session event (a TCP check's result, recorded in the tool history);
/// a version-3 bridge could not read it, so a page of version 4 needs a bridge of 4.
/// 5: the session snapshot after hello, the day's sessions, `check_start` and
/// `run_interrupted` (issue 27).
/// 6: `backlight_check` and the `backlight` report (issue 28), the `plant_db` status
/// (issue 30).
pub const PROTOCOL_VERSION: u32 = 6;

/// Largest text message the bridge accepts from a client, in bytes.
pub const MAX_TEXT_MESSAGE_BYTES: usize = 64 * 1024;

/// Largest text message a page accepts from the bridge, in bytes: a session snapshot
/// ([`session::MAX_SNAPSHOT_BYTES`]) with room for its envelope.
pub const MAX_SERVER_MESSAGE_BYTES: usize = session::MAX_SNAPSHOT_BYTES + 4096;

/// Path of the WebSocket endpoint on the bridge's HTTP port.
pub const WS_PATH: &str = "/ws";

/// What a connected client may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Controls the robot: may start, stop and move. One at a time.
    Operator,
    /// Read-only remote support: sees everything, commands nothing.
    Observer,
}

/// Messages from the browser to the bridge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum ClientMessage {
    /// First message of every connection.
    Hello {
        /// The client's [`PROTOCOL_VERSION`].
        protocol_version: u32,
        /// Operator token; without it (or with a wrong one) the client is an observer.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        token: Option<String>,
        /// Free text naming the client, for the session log.
        #[serde(default)]
        client: String,
        /// The ticket of a [`ClientMessage::RequestControl`] the operator accepted: while
        /// the hand-over is reserved, only the hello with this ticket becomes the operator.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        ticket: Option<String>,
    },
    /// Liveness probe; the bridge answers [`ServerMessage::Pong`] with the same `id`.
    Ping {
        /// Echoed back.
        id: u64,
    },
    /// Operator only: one motion. The bridge re-checks it (limits, max step, workspace)
    /// and answers [`ServerMessage::MoveResult`] with the same `id`.
    Move(MoveRequest),
    /// Anyone: halt the robot at once (override to 0, the move in flight is cancelled) and
    /// refuse moves until the operator sends `start`. Never refused.
    Stop,
    /// Operator only: allow moves again after `stop` or after a lost operator paused the bridge.
    Start,
    /// Ask for a [`ServerMessage::State`] now (anyone).
    GetState,
    /// Operator only: a record of the calibration the browser runs (plan, detection,
    /// progress, result); the bridge writes it to the session log and relays it to every
    /// client as [`ServerMessage::Event`].
    Publish {
        /// The record.
        event: SessionEvent,
    },
    /// Operator only: read `$TOOL_DATA[n]` from the controller; answered to every client
    /// as [`ServerMessage::ToolData`] with the same `id`.
    ToolRead {
        /// Echoed back.
        id: u64,
        /// Tool slot 1..16.
        n: u8,
    },
    /// Anyone: the tool library and the history ([`ServerMessage::Tools`], to this client).
    ToolsGet,
    /// Operator only: add or change a tool of the library; every client gets the new
    /// [`ServerMessage::Tools`].
    ToolSave {
        /// The tool.
        tool: ToolInfo,
    },
    /// Operator only: write a TCP into `$TOOL_DATA[n]`. The bridge reads the slot first and
    /// writes only if it still holds `expect_old` (what the operator saw and confirmed),
    /// then reads it back; the outcome goes to every client as [`ServerMessage::ToolWritten`].
    /// Refused while a move runs. "Restore" is the same request with the old value.
    ToolWrite {
        /// Echoed back.
        id: u64,
        /// Tool slot 1..16.
        n: u8,
        /// The new value (flange frame, mm and degrees).
        frame: KukaFrame,
        /// The value the operator saw in the slot when confirming.
        expect_old: KukaFrame,
    },
    /// A read-only page that holds the operator token asks the operator for control. The
    /// request shows in [`RobotState::control_request`]; the `ticket` (chosen by the page)
    /// is what its next hello shows when the operator hands over.
    RequestControl {
        /// The requester's own ticket, 8 to 64 characters.
        ticket: String,
    },
    /// Operator only: a new observer link; pages watching with the old one are closed.
    RevokeObserverLink,
    /// Operator only: the answer to the pending [`ClientMessage::RequestControl`]. Accepted,
    /// the operator's connection is closed ([`ErrorCode::HandedOver`]) and the operator
    /// role is kept for the requester's ticket for a few seconds.
    AnswerControl {
        /// True hands control over; false keeps it.
        accept: bool,
    },
    /// Anyone: one of the day's sessions ([`SessionSummary::id`]), answered to this client
    /// as [`ServerMessage::PastSession`] (read-only: result, moves, log).
    SessionGet {
        /// The session's number.
        id: u32,
    },
    /// Anyone: the list of the day's sessions, answered to this client as
    /// [`ServerMessage::Sessions`] (a page asks after a run started or ended).
    SessionsGet,
    /// Operator only: run a backlight check on the camera (gamma and LUT off, the exposure
    /// set for a bright unsaturated background, or advice for a camera that cannot be set);
    /// the report goes to every client as [`ServerMessage::Backlight`] and to the log.
    BacklightCheck {
        /// Why it runs (a button, before a calibration or a TCP check).
        purpose: image::CheckPurpose,
    },
}

/// The `op` values of [`ClientMessage`], to tell an unknown op from a malformed message.
pub const CLIENT_OPS: &[&str] = &[
    "hello",
    "ping",
    "move",
    "stop",
    "start",
    "get_state",
    "publish",
    "tool_read",
    "tool_write",
    "tools_get",
    "tool_save",
    "request_control",
    "answer_control",
    "revoke_observer_link",
    "session_get",
    "sessions_get",
    "backlight_check",
];

/// Default speed of a move in percent of the axis speeds.
pub const DEFAULT_VEL_PCT: u8 = 10;

fn default_vel_pct() -> u8 {
    DEFAULT_VEL_PCT
}

/// How the controller moves (KRL `PTP` or `LIN`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Motion {
    /// Point to point (synchronous axes).
    Ptp,
    /// Straight line of the TCP.
    Lin,
}

/// Where a move goes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum MoveTarget {
    /// TCP pose (of `tool`) in the robot base, mm / deg, with optional KUKA Status and Turn.
    Pose {
        /// The pose.
        pose: KukaFrame,
        /// KUKA Status bits (PTP only).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        s: Option<i32>,
        /// KUKA Turn bits (PTP only).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t: Option<i32>,
    },
    /// Axis values, degrees (PTP only).
    Axes {
        /// A1..A6 in degrees.
        axes_deg: [f64; 6],
    },
}

/// One motion request from the operator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MoveRequest {
    /// Client-chosen id, echoed in [`ServerMessage::MoveResult`].
    pub id: u64,
    /// PTP or LIN.
    pub motion: Motion,
    /// Pose or axes.
    pub target: MoveTarget,
    /// Speed, percent 1..100.
    #[serde(default = "default_vel_pct")]
    pub vel_pct: u8,
    /// Tool (TCP in the flange frame) the pose refers to; the flange when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool: Option<KukaFrame>,
    /// The axes the page previewed the move from, degrees. The bridge reads `$AXIS_ACT`
    /// just before it starts the move and refuses it when the robot is elsewhere, so a
    /// preview can never be shown for a move that starts from another pose. Absent: the
    /// axes of the bridge's last state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from_axes_deg: Option<[f64; 6]>,
}

/// How a move request ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MoveOutcome {
    /// The robot moved and is at the target.
    Done,
    /// The bridge's own motion check refused it; nothing was sent to the controller.
    Rejected,
    /// The controller refused it (see `status_code`); nothing moved.
    Refused,
    /// The KRL program was restarted and dropped the request; nothing moved.
    Dropped,
    /// The link to the controller was lost during the move; after reconnecting the
    /// bridge read the controller's state (in the result) and did not send it again.
    Interrupted,
    /// No answer within the time allowed (the controller stopped with a message).
    Timeout,
    /// Cancelled by `stop` while it ran: the robot stands where it was braked (the pose
    /// in the result); it is never resumed.
    Stopped,
}

impl From<tcpcal_kuka::handshake::MoveOutcome> for MoveOutcome {
    /// How the handshake's end of a move reads on the wire.
    fn from(o: tcpcal_kuka::handshake::MoveOutcome) -> Self {
        use tcpcal_kuka::handshake::MoveOutcome as Hs;
        match o {
            Hs::Done => MoveOutcome::Done,
            Hs::Stopped => MoveOutcome::Stopped,
            Hs::Refused => MoveOutcome::Refused,
            Hs::Rejected => MoveOutcome::Rejected,
            Hs::Dropped => MoveOutcome::Dropped,
            Hs::Timeout => MoveOutcome::Timeout,
            Hs::Interrupted => MoveOutcome::Interrupted,
        }
    }
}

/// Where the link to the controller stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkState {
    /// Connected, handshake variables readable.
    Connected,
    /// Not connected; retrying with backoff.
    Reconnecting,
}

/// A pending request for control ([`ClientMessage::RequestControl`]).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ControlRequest {
    /// The requesting page's name (from its hello).
    pub client: String,
    /// When it asked, Unix time in ms.
    pub since_unix_ms: u64,
}

/// The robot as the bridge sees it; sent to every client on every change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    /// Link to the controller.
    pub link: LinkState,
    /// True after `stop` until `start`: no moves are sent.
    pub stopped: bool,
    /// True after the operator's connection was lost, until `start`: no moves are sent.
    pub paused: bool,
    /// True while a move is being executed.
    pub moving: bool,
    /// Whether an operator is connected.
    pub operator_connected: bool,
    /// When the connected operator's page connected, Unix time in ms (for "another
    /// operator is in control since 10:42"); absent from older bridges.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operator_since_unix_ms: Option<u64>,
    /// A read-only page that asks the operator for control, until the operator answers
    /// or the requester leaves.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_request: Option<ControlRequest>,
    /// Number of observers connected.
    pub observers: usize,
    /// `$AXIS_ACT`, degrees, when known.
    pub axes_deg: Option<[f64; 6]>,
    /// The flange pose in the robot base, mm / deg, when known: `$POS_ACT` with the
    /// `$TOOL` and `$BASE` read from the controller taken out, so a tool left on the
    /// controller by someone else never passes for the flange.
    pub pose: Option<KukaFrame>,
    /// `$TOOL` as read from the controller (the frame `$POS_ACT` refers to), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool: Option<KukaFrame>,
    /// `$OV_PRO`, percent, when known.
    pub override_pct: Option<i32>,
    /// `TCPCAL_DONE_SEQ`, when known.
    pub done_seq: Option<i32>,
    /// `TCPCAL_STATUS`, when known.
    pub program_status: Option<i32>,
    /// Last thing worth telling the operator.
    pub message: String,
}

/// The robot model of the bridge, as the page needs it (preview and motion check).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotModelInfo {
    /// Model name (`--robot-model`), e.g. `kr6_r700_sixx`.
    pub name: String,
    /// Name for people, e.g. `KUKA KR 6 R700 sixx`.
    pub display_name: String,
    /// OPW parameters: link lengths and offsets (mm), joint offsets and signs.
    pub kinematics: tcpcal_robot::OpwParameters,
    /// Software limits and axis speeds.
    pub limits: tcpcal_robot::JointLimits,
}

impl RobotModelInfo {
    /// What the page needs of `model`.
    pub fn of(model: &tcpcal_robot::RobotModel) -> Self {
        Self {
            name: model.name.clone(),
            display_name: model.display_name.clone(),
            kinematics: model.kinematics,
            limits: model.limits,
        }
    }
}

/// Messages from the bridge to the browser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum ServerMessage {
    /// Answer to [`ClientMessage::Hello`].
    Hello {
        /// The bridge's [`PROTOCOL_VERSION`].
        protocol_version: u32,
        /// Version of the `tcpcal-bridge` binary.
        bridge_version: String,
        /// The role granted to this connection.
        role: Role,
        /// Which robot the bridge drives (e.g. "digital twin", "kvp://10.0.0.5:7000").
        robot: String,
        /// Which camera source the bridge streams (e.g. "sim").
        camera: String,
        /// The robot model the bridge was started for (`--robot-model`), so the page draws
        /// and checks that arm; absent from older bridges (the page then assumes the KR 10).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        robot_model: Option<RobotModelInfo>,
    },
    /// Answer to [`ClientMessage::Ping`].
    Pong {
        /// The `id` of the ping.
        id: u64,
    },
    /// The robot's state; sent after hello and on every change.
    State {
        /// The state.
        state: RobotState,
    },
    /// A move was accepted and is being sent to the controller (everyone sees planned moves).
    MoveStarted {
        /// The request.
        request: MoveRequest,
        /// The controller sequence number used (the handshake's sequence variable, `tcpcal_kuka::names::SEQ`).
        seq: i32,
        /// The axes the bridge checked the move from (`$AXIS_ACT` read just before), degrees.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        from_axes_deg: Option<[f64; 6]>,
        /// The target axes of the checked solution: exactly what the controller is sent
        /// (its S and T, or these axes for an axis move), degrees.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        axes_deg: Option<[f64; 6]>,
    },
    /// How a [`ClientMessage::Move`] ended (sent to every client).
    MoveResult {
        /// The request's id.
        id: u64,
        /// What happened.
        outcome: MoveOutcome,
        /// `TCPCAL_STATUS` when the controller answered.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        status_code: Option<i32>,
        /// In words, for the operator.
        message: String,
        /// `$AXIS_ACT` after the move, when read.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        axes_deg: Option<[f64; 6]>,
        /// The flange pose after the move (as [`RobotState::pose`]), when read.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pose: Option<KukaFrame>,
        /// When the bridge had read the move's end, on the clock of the frames'
        /// `timestamp_us`: only frames stamped at or after it show where the move left the
        /// robot (a frame grabbed earlier can arrive later).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        ended_us: Option<u64>,
    },
    /// The camera stream that follows as binary frames (sent after hello).
    Camera {
        /// Source, e.g. `sim`, `folder:/data`, `gige:10.0.0.2`.
        source: String,
        /// Full sensor width in pixels.
        width: u32,
        /// Full sensor height in pixels.
        height: u32,
        /// Nominal frame rate of the source.
        fps: f64,
        /// Unix time in microseconds of frame timestamp 0 (to measure latency).
        clock_origin_unix_us: u64,
        /// Binning of the frames this client gets (1: full resolution).
        binning: u8,
    },
    /// A record published by the operator's browser (plan, detection, result), relayed.
    Event {
        /// The record.
        event: SessionEvent,
    },
    /// `$TOOL_DATA[n]` as read for [`ClientMessage::ToolRead`] (sent to every client).
    ToolData {
        /// The request's id.
        id: u64,
        /// Tool slot.
        n: u8,
        /// The value the controller holds, when it could be read.
        frame: Option<KukaFrame>,
        /// In words (why it could not be read, when it could not).
        message: String,
    },
    /// How a [`ClientMessage::ToolWrite`] ended (sent to every client and logged).
    ToolWritten(ToolWriteReport),
    /// Where the replication to the plant database stands (sent to every client at hello
    /// and on each change, when the bridge replicates).
    PlantDb {
        /// The status.
        status: plant::PlantDbStatus,
    },
    /// To the operator only: the observer link's secret (a page opened with
    /// `#observer=TOKEN` may watch from another machine), at hello and after each revoke.
    ObserverLink {
        /// The secret of the link.
        token: String,
    },
    /// The tool library and every history row, oldest first.
    Tools {
        /// The tools.
        tools: Vec<ToolInfo>,
        /// The history.
        records: Vec<ToolRecord>,
    },
    /// Right after the greeting: the current session as the bridge recorded it (a page
    /// that joins late, or reloads, shows what happened before it came), and the day's
    /// earlier sessions.
    Session {
        /// The current session (thinned when long).
        current: SessionSnapshot,
        /// The earlier sessions of this bridge run, oldest first.
        earlier: Vec<SessionSummary>,
    },
    /// A run going on stopped because the page that ran it went away (sent to every
    /// client); the bridge is paused until the operator presses Start.
    RunInterrupted {
        /// Where it stood and why.
        interruption: session::Interruption,
    },
    /// Answer to [`ClientMessage::SessionsGet`]: the current session and the earlier ones.
    Sessions {
        /// The current session.
        current: SessionSummary,
        /// The earlier sessions of this bridge run, oldest first.
        earlier: Vec<SessionSummary>,
    },
    /// Answer to [`ClientMessage::SessionGet`]: an earlier session, to be shown read-only.
    PastSession {
        /// The session.
        session: SessionSnapshot,
    },
    /// A backlight check's report (sent to every client and logged).
    Backlight {
        /// The report.
        report: Box<image::BacklightReport>,
    },
    /// A request was refused or failed; the connection stays open.
    Error {
        /// Machine-readable kind of error.
        code: ErrorCode,
        /// What happened and what to do, in words for the operator.
        message: String,
    },
}

/// Kinds of [`ServerMessage::Error`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The message was not valid JSON of a known `op`.
    BadMessage,
    /// The message was larger than [`MAX_TEXT_MESSAGE_BYTES`].
    TooLarge,
    /// The client speaks another protocol version.
    VersionMismatch,
    /// The first message was not `hello`.
    HelloRequired,
    /// The client's role does not allow this request.
    Forbidden,
    /// The `op` is not one this bridge knows.
    UnknownOp,
    /// The motion failed the bridge's safety check; nothing was sent.
    MotionRejected,
    /// Moves are refused after `stop` or a lost operator until `start`.
    Paused,
    /// A move is already executing; wait for its result.
    Busy,
    /// The controller is not connected (or its axes are not known yet).
    RobotUnavailable,
    /// A tool write that cannot be sent (slot outside 1..16, a value a KRL REAL cannot
    /// hold); nothing was written.
    ToolRejected,
    /// The bridge keeps no tool database, or it could not be read or written.
    StoreUnavailable,
    /// This operator handed control over to the page that asked for it; the connection
    /// closes and the page is read-only from now on.
    HandedOver,
    /// Watching from another machine needs the observer link (or it was revoked); the
    /// connection closes.
    ObserverLinkRequired,
    /// The bridge has no camera, or the camera failed the request.
    CameraUnavailable,
}

/// Why a received text message could not be used.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Over [`MAX_TEXT_MESSAGE_BYTES`].
    #[error("message of {0} bytes is larger than the limit of {MAX_TEXT_MESSAGE_BYTES} bytes")]
    TooLarge(usize),
    /// A message from the bridge over [`MAX_SERVER_MESSAGE_BYTES`].
    #[error(
        "message of {0} bytes from the bridge is larger than the limit of {MAX_SERVER_MESSAGE_BYTES} bytes"
    )]
    ServerTooLarge(usize),
    /// Not JSON, or not one of the known messages.
    #[error("message is not a valid tcpcal message: {0}")]
    Invalid(#[from] serde_json::Error),
    /// Valid JSON with an `op` nobody knows.
    #[error("unknown op {0:?}; this bridge knows: {ops}", ops = CLIENT_OPS.join(", "))]
    UnknownOp(String),
}

impl DecodeError {
    /// The protocol error code to report for this failure.
    pub fn code(&self) -> ErrorCode {
        match self {
            DecodeError::TooLarge(_) | DecodeError::ServerTooLarge(_) => ErrorCode::TooLarge,
            DecodeError::Invalid(_) => ErrorCode::BadMessage,
            DecodeError::UnknownOp(_) => ErrorCode::UnknownOp,
        }
    }
}

fn decode<T: for<'de> Deserialize<'de>>(text: &str) -> Result<T, DecodeError> {
    if text.len() > MAX_SERVER_MESSAGE_BYTES {
        return Err(DecodeError::ServerTooLarge(text.len()));
    }
    Ok(serde_json::from_str(text)?)
}

fn encode<T: Serialize>(msg: &T) -> String {
    // Serialising these plain enums of strings and numbers cannot fail; fall back
    // to an error object rather than panicking should that ever change.
    serde_json::to_string(msg).unwrap_or_else(|e| {
        format!(r#"{{"op":"error","code":"bad_message","message":"encode failed: {e}"}}"#)
    })
}

/// Who may send a [`ClientMessage`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Every client, observers included.
    Anyone,
    /// The operator only; an observer's is refused ([`ErrorCode::Forbidden`]).
    Operator,
}

/// Whether a [`ClientMessage`] changes something (logged in full as a command) or only asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effect {
    /// Changes the robot, the library, the session log or who is in control.
    Command,
    /// Asks or greets; counted, not logged one by one.
    Query,
}

impl ClientMessage {
    /// The one table of the client messages: `op`, who may send it, what it does. Every
    /// variant has its row (no catch-all), so a new message cannot go unclassified.
    fn row(&self) -> (&'static str, Access, Effect) {
        use Access::{Anyone, Operator};
        use Effect::{Command, Query};
        match self {
            ClientMessage::Hello { .. } => ("hello", Anyone, Query),
            ClientMessage::Ping { .. } => ("ping", Anyone, Query),
            ClientMessage::Move(_) => ("move", Operator, Command),
            ClientMessage::Stop => ("stop", Anyone, Command),
            ClientMessage::Start => ("start", Operator, Command),
            ClientMessage::GetState => ("get_state", Anyone, Query),
            ClientMessage::Publish { .. } => ("publish", Operator, Command),
            ClientMessage::ToolRead { .. } => ("tool_read", Operator, Query),
            ClientMessage::ToolsGet => ("tools_get", Anyone, Query),
            ClientMessage::ToolSave { .. } => ("tool_save", Operator, Command),
            ClientMessage::ToolWrite { .. } => ("tool_write", Operator, Command),
            ClientMessage::RequestControl { .. } => ("request_control", Anyone, Query),
            ClientMessage::RevokeObserverLink => ("revoke_observer_link", Operator, Command),
            ClientMessage::AnswerControl { .. } => ("answer_control", Operator, Command),
            ClientMessage::SessionGet { .. } => ("session_get", Anyone, Query),
            ClientMessage::SessionsGet => ("sessions_get", Anyone, Query),
            ClientMessage::BacklightCheck { .. } => ("backlight_check", Operator, Command),
        }
    }

    /// The `op` tag of this message on the wire (one of [`CLIENT_OPS`]).
    pub fn op(&self) -> &'static str {
        self.row().0
    }

    /// Who may send it.
    pub fn access(&self) -> Access {
        self.row().1
    }

    /// True when only the operator may send it.
    pub fn requires_operator(&self) -> bool {
        self.access() == Access::Operator
    }

    /// True when it changes something: the bridge logs it in full, with who sent it.
    pub fn is_command(&self) -> bool {
        self.row().2 == Effect::Command
    }

    /// Parses a text message received by the bridge.
    pub fn decode(text: &str) -> Result<Self, DecodeError> {
        if text.len() > MAX_TEXT_MESSAGE_BYTES {
            return Err(DecodeError::TooLarge(text.len()));
        }
        let value: serde_json::Value = serde_json::from_str(text)?;
        if let Some(op) = value.get("op").and_then(|o| o.as_str())
            && !CLIENT_OPS.contains(&op)
        {
            return Err(DecodeError::UnknownOp(op.chars().take(64).collect()));
        }
        Ok(serde_json::from_value(value)?)
    }
    /// The JSON text of this message.
    pub fn encode(&self) -> String {
        encode(self)
    }
}

impl ServerMessage {
    /// Parses a text message received by the browser (up to [`MAX_SERVER_MESSAGE_BYTES`]).
    pub fn decode(text: &str) -> Result<Self, DecodeError> {
        decode(text)
    }
    /// The JSON text of this message.
    pub fn encode(&self) -> String {
        encode(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hello_round_trip_and_wire_form() {
        let m = ClientMessage::Hello {
            protocol_version: PROTOCOL_VERSION,
            token: None,
            client: "test".into(),
            ticket: None,
        };
        let text = m.encode();
        assert!(text.contains(r#""op":"hello""#), "{text}");
        assert!(!text.contains("token"), "absent token is not sent: {text}");
        assert_eq!(ClientMessage::decode(&text).ok(), Some(m));

        let s = ServerMessage::Hello {
            protocol_version: 1,
            bridge_version: "0.1.0".into(),
            role: Role::Observer,
            robot: "digital twin".into(),
            camera: "sim".into(),
            robot_model: None,
        };
        let text = s.encode();
        assert!(text.contains(r#""role":"observer""#), "{text}");
        assert!(!text.contains("robot_model"), "{text}");
        assert_eq!(ServerMessage::decode(&text).ok(), Some(s));
        // A bridge with a robot model tells the page its geometry.
        let kr6 = tcpcal_robot::RobotModel::builtin("kr6_r700_sixx").expect("shipped");
        let s = ServerMessage::Hello {
            protocol_version: 1,
            bridge_version: "0.1.0".into(),
            role: Role::Operator,
            robot: "digital twin".into(),
            camera: "sim".into(),
            robot_model: Some(RobotModelInfo::of(&kr6)),
        };
        let text = s.encode();
        assert!(text.contains(r#""c2_mm":315.0"#), "{text}");
        assert_eq!(ServerMessage::decode(&text).ok(), Some(s));
    }

    #[test]
    fn move_wire_form() {
        let text = r#"{"op":"move","id":3,"motion":"ptp","target":{"kind":"pose","pose":{"x":600,"y":0,"z":500,"a":0,"b":90,"c":0},"s":2},"vel_pct":20}"#;
        let m = ClientMessage::decode(text).unwrap_or_else(|e| panic!("{e}"));
        let ClientMessage::Move(req) = &m else {
            panic!("not a move: {m:?}")
        };
        assert_eq!(req.id, 3);
        assert_eq!(req.vel_pct, 20);
        assert!(matches!(
            req.target,
            MoveTarget::Pose {
                s: Some(2),
                t: None,
                ..
            }
        ));
        assert_eq!(ClientMessage::decode(&m.encode()).ok(), Some(m));
        let axes = r#"{"op":"move","id":4,"motion":"ptp","target":{"kind":"axes","axes_deg":[0,-90,90,0,0,0]}}"#;
        let m = ClientMessage::decode(axes).unwrap_or_else(|e| panic!("{e}"));
        assert!(matches!(
            m,
            ClientMessage::Move(MoveRequest {
                vel_pct: DEFAULT_VEL_PCT,
                ..
            })
        ));
        assert_eq!(
            ClientMessage::decode(r#"{"op":"stop"}"#).ok(),
            Some(ClientMessage::Stop)
        );
    }

    #[test]
    fn publish_and_event_carry_a_typed_session_event() {
        let text = r#"{"op":"publish","event":{"kind":"failed","reason":"no tip found"}}"#;
        let m = ClientMessage::decode(text).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            m,
            ClientMessage::Publish {
                event: SessionEvent::Failed {
                    reason: "no tip found".into()
                }
            }
        );
        assert_eq!(ClientMessage::decode(&m.encode()).ok(), Some(m));
        let relayed = ServerMessage::Event {
            event: SessionEvent::Start { step_mode: true },
        };
        let text = relayed.encode();
        assert_eq!(
            text,
            r#"{"op":"event","event":{"kind":"start","step_mode":true}}"#
        );
        assert_eq!(ServerMessage::decode(&text).ok(), Some(relayed));
        // Version 2's free kind and data, and kinds the protocol does not know, are refused.
        for old in [
            r#"{"op":"publish","kind":"detection","data":{"tip_px":[1,2]}}"#,
            r#"{"op":"publish","event":{"kind":"note","text":"hi"}}"#,
        ] {
            assert!(
                matches!(ClientMessage::decode(old), Err(DecodeError::Invalid(_))),
                "{old}"
            );
        }
    }

    /// One of each client message.
    fn every_client_message() -> Vec<ClientMessage> {
        let frame = KukaFrame::identity();
        let tool = ToolInfo {
            n: 1,
            name: "cone".into(),
            tip: String::new(),
            tolerance_mm: 0.1,
            notes: String::new(),
        };
        vec![
            ClientMessage::Hello {
                protocol_version: PROTOCOL_VERSION,
                token: None,
                client: "t".into(),
                ticket: None,
            },
            ClientMessage::Ping { id: 1 },
            ClientMessage::Move(MoveRequest {
                id: 1,
                motion: Motion::Ptp,
                target: MoveTarget::Axes {
                    axes_deg: [0.0, -90.0, 90.0, 0.0, 0.0, 0.0],
                },
                vel_pct: DEFAULT_VEL_PCT,
                tool: None,
                from_axes_deg: None,
            }),
            ClientMessage::Stop,
            ClientMessage::Start,
            ClientMessage::GetState,
            ClientMessage::Publish {
                event: SessionEvent::Start { step_mode: false },
            },
            ClientMessage::ToolRead { id: 1, n: 1 },
            ClientMessage::ToolsGet,
            ClientMessage::ToolSave { tool },
            ClientMessage::ToolWrite {
                id: 1,
                n: 1,
                frame,
                expect_old: frame,
            },
            ClientMessage::RequestControl {
                ticket: "ticket-0001".into(),
            },
            ClientMessage::RevokeObserverLink,
            ClientMessage::AnswerControl { accept: false },
            ClientMessage::SessionGet { id: 1 },
            ClientMessage::SessionsGet,
            ClientMessage::BacklightCheck {
                purpose: image::CheckPurpose::Button,
            },
        ]
    }

    /// `op()` is the tag serde writes, `CLIENT_OPS` lists exactly those, and the operator's
    /// messages and the commands are the ones of the protocol's rules.
    #[test]
    fn every_client_message_names_its_op_access_and_effect() {
        let all = every_client_message();
        let mut ops: Vec<&str> = Vec::new();
        for m in &all {
            let v = serde_json::to_value(m).unwrap_or_default();
            assert_eq!(v["op"], m.op(), "{m:?}");
            ops.push(m.op());
        }
        let mut listed = CLIENT_OPS.to_vec();
        listed.sort_unstable();
        ops.sort_unstable();
        assert_eq!(ops, listed);
        let operator: Vec<&str> = all
            .iter()
            .filter(|m| m.requires_operator())
            .map(ClientMessage::op)
            .collect();
        assert_eq!(
            operator,
            [
                "move",
                "start",
                "publish",
                "tool_read",
                "tool_save",
                "tool_write",
                "revoke_observer_link",
                "answer_control",
                "backlight_check"
            ]
        );
        let commands: Vec<&str> = all
            .iter()
            .filter(|m| m.is_command())
            .map(ClientMessage::op)
            .collect();
        assert_eq!(
            commands,
            [
                "move",
                "stop",
                "start",
                "publish",
                "tool_save",
                "tool_write",
                "revoke_observer_link",
                "answer_control",
                "backlight_check"
            ]
        );
    }

    #[test]
    fn rejects_unknown_op_garbage_and_oversize() {
        assert!(matches!(
            ClientMessage::decode(r#"{"op":"launch_missiles"}"#),
            Err(DecodeError::UnknownOp(_))
        ));
        assert!(matches!(
            ClientMessage::decode(r#"{"op":"move","id":1}"#),
            Err(DecodeError::Invalid(_))
        ));
        assert!(matches!(
            ClientMessage::decode("not json"),
            Err(DecodeError::Invalid(_))
        ));
        let big = format!(
            r#"{{"op":"ping","id":1,"pad":"{}"}}"#,
            "x".repeat(MAX_TEXT_MESSAGE_BYTES)
        );
        let err = ClientMessage::decode(&big);
        assert!(matches!(err, Err(DecodeError::TooLarge(_))));
        assert_eq!(err.err().map(|e| e.code()), Some(ErrorCode::TooLarge));
    }
}
