//! The `krl/` program as the PC sees it: the variable names of `krl/tcpcal.dat` (and the
//! system variables the handshake reads), the `TCPCAL_STATUS` codes, the move types of
//! `TCPCAL_MOVE`, and the KRL INT wrap of the sequence counter.

/// Names of the KRL variables of `krl/tcpcal.dat` and the system variables served.
pub mod names {
    /// BOOL: PC sets TRUE to request a move, the robot sets FALSE when done or refused.
    pub const GO: &str = "TCPCAL_GO";
    /// INT: sequence number of the requested move.
    pub const SEQ: &str = "TCPCAL_SEQ";
    /// INT: sequence number of the last finished request.
    pub const DONE_SEQ: &str = "TCPCAL_DONE_SEQ";
    /// INT: move type, see [`super::MoveType`].
    pub const MOVE: &str = "TCPCAL_MOVE";
    /// INT: speed in percent, 1..100.
    pub const VEL: &str = "TCPCAL_VEL";
    /// INT: outcome of the last request (see [`super::status`]).
    pub const STATUS: &str = "TCPCAL_STATUS";
    /// E6POS: Cartesian target of the active TCP in the robot base.
    pub const TARGET: &str = "TCPCAL_TARGET";
    /// E6AXIS: axis target for move type 3.
    pub const TARGET_AX: &str = "TCPCAL_TARGET_AX";
    /// FRAME: `$TOOL` the program uses for the moves.
    pub const TOOL: &str = "TCPCAL_TOOL";
    /// BOOL: PC sets TRUE to cancel the move in flight (the program brakes, reports
    /// `ABORTED` and never resumes it); the PC sets it FALSE before the next request.
    pub const ABORT: &str = "TCPCAL_ABORT";
    /// CHAR[]: the robot's name.
    pub const ROBNAME: &str = "$ROBNAME[]";
    /// CHAR[]: the robot model.
    pub const MODEL_NAME: &str = "$MODEL_NAME[]";
    /// CHAR[]: the kinematics the controller runs (`$machine.dat`), e.g.
    /// `#KR210R2700 EXTRA C4 FLR`; checked against the chosen robot model at connect.
    pub const TRAFONAME: &str = "$TRAFONAME[]";
    /// E6AXIS: current axes (read-only).
    pub const AXIS_ACT: &str = "$AXIS_ACT";
    /// E6POS: current TCP pose in `$BASE` (read-only).
    pub const POS_ACT: &str = "$POS_ACT";
    /// FRAME: active tool in the flange frame.
    pub const SYS_TOOL: &str = "$TOOL";
    /// FRAME: active base in the world frame.
    pub const SYS_BASE: &str = "$BASE";
    /// INT: program override in percent, 0..100.
    pub const OV_PRO: &str = "$OV_PRO";
    /// BOOL: a stop message is active (read-only).
    pub const STOPMESS: &str = "$STOPMESS";
    /// ENUM: operating mode (read-only, `#AUT` in the twin).
    pub const MODE_OP: &str = "$MODE_OP";
}

/// `TCPCAL_STATUS` codes (same as the constants in `krl/tcpcal.dat`).
pub mod status {
    /// The move was executed.
    pub const OK: i32 = 0;
    /// Checking or moving (stays so when the controller stopped with a message).
    pub const BUSY: i32 = 1;
    /// The program (re)started; any pending request was dropped.
    pub const READY: i32 = 2;
    /// `TCPCAL_GO` with `TCPCAL_SEQ == TCPCAL_DONE_SEQ`: nothing moved.
    pub const STALE_SEQ: i32 = 3;
    /// Cancelled by `TCPCAL_ABORT`: the robot braked where it was (or never started).
    pub const ABORTED: i32 = 4;
    /// Unknown move type: nothing moved.
    pub const BAD_MOVE: i32 = 10;
    /// Speed outside 1..100: nothing moved.
    pub const BAD_VEL: i32 = 11;
    /// No axis solution for the target: nothing moved.
    pub const UNREACHABLE: i32 = 20;
    /// 30 + n: the target puts axis An outside its software limits.
    pub const LIMIT_BASE: i32 = 30;
}

/// `TCPCAL_STATUS` in words (krl/README.md), for operator messages.
pub fn status_text(code: i32) -> String {
    match code {
        status::OK => "OK".into(),
        status::BUSY => "busy (or stopped with a message)".into(),
        status::READY => "program restarted".into(),
        status::STALE_SEQ => "stale sequence number, nothing moved".into(),
        status::ABORTED => "cancelled by TCPCAL_ABORT (stop)".into(),
        status::BAD_MOVE => "bad move type".into(),
        status::BAD_VEL => "speed outside 1..100".into(),
        status::UNREACHABLE => "target unreachable (no INVERSE solution)".into(),
        c if (status::LIMIT_BASE + 1..=status::LIMIT_BASE + 6).contains(&c) => {
            format!("A{} outside its software limits", c - status::LIMIT_BASE)
        }
        c => format!("status {c}"),
    }
}

/// `TCPCAL_MOVE`: how the program moves to the target; the only place the numbers 1, 2, 3
/// of `krl/tcpcal.src` are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MoveType {
    /// `PTP TCPCAL_TARGET` (Cartesian target, S and T select the axis solution).
    Ptp,
    /// `LIN TCPCAL_TARGET` (straight line of the TCP).
    Lin,
    /// `PTP TCPCAL_TARGET_AX` (axis target).
    PtpAxes,
}

impl MoveType {
    /// Every move type, in the order of their codes.
    pub const ALL: [MoveType; 3] = [MoveType::Ptp, MoveType::Lin, MoveType::PtpAxes];

    /// The INT written to `TCPCAL_MOVE`.
    pub fn code(self) -> i32 {
        match self {
            MoveType::Ptp => 1,
            MoveType::Lin => 2,
            MoveType::PtpAxes => 3,
        }
    }

    /// The move type of a `TCPCAL_MOVE` value, `None` for a value the program refuses
    /// ([`status::BAD_MOVE`]).
    pub fn from_code(code: i32) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.code() == code)
    }

    /// The target variable the program reads for this move type.
    pub fn target_name(self) -> &'static str {
        match self {
            MoveType::Ptp | MoveType::Lin => names::TARGET,
            MoveType::PtpAxes => names::TARGET_AX,
        }
    }
}

/// The sequence number of the next request after `TCPCAL_DONE_SEQ` = `done`: `done + 1`,
/// wrapping like a 32-bit KRL INT from 2147483647 back to 1 (krl/README.md, step 3); a
/// negative `done` (never written by the program) also restarts at 1.
pub fn next_seq(done: i32) -> i32 {
    if !(0..i32::MAX).contains(&done) {
        1
    } else {
        done + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_wraps_like_krl_int() {
        assert_eq!(next_seq(0), 1);
        assert_eq!(next_seq(41), 42);
        assert_eq!(next_seq(i32::MAX), 1);
        assert_eq!(next_seq(-5), 1);
    }

    #[test]
    fn move_types_round_trip_their_codes() {
        for m in MoveType::ALL {
            assert_eq!(MoveType::from_code(m.code()), Some(m));
        }
        assert_eq!(MoveType::from_code(0), None);
        assert_eq!(MoveType::from_code(4), None);
        assert_eq!(MoveType::PtpAxes.target_name(), names::TARGET_AX);
    }

    #[test]
    fn limit_codes_name_the_axis() {
        assert_eq!(
            status_text(status::LIMIT_BASE + 3),
            "A3 outside its software limits"
        );
        assert_eq!(status_text(99), "status 99");
    }
}
