//! Writing a calibrated TCP into the controller's tool table, `$TOOL_DATA[n]`, sans-IO.
//!
//! One write, in order: `$TOOL_DATA[n]` read and compared with the value the operator saw
//! and confirmed (someone may have changed it since: then nothing is written); the new
//! FRAME written; `$TOOL_DATA[n]` read back and compared (0.001 mm / 0.001 deg, the
//! 32-bit REAL the controller stores). A link that drops after the write was sent is never
//! answered by writing again: after the reconnect the value is only read back, and the
//! report says what the controller holds (the new value, the old one, or something else).

use tcpcal_geometry::KukaFrame;

use crate::handshake::reply::frame_of;
use crate::handshake::{HandshakeError, Reply};
use crate::krl::KrlValue;
use crate::krl::real::{fmt_frame, frames_match, krl_frame};

/// Tool slots of a KR C4 (`$TOOL_DATA[1]` .. `$TOOL_DATA[16]`).
pub const TOOL_SLOTS: u8 = 16;

/// The KRL name of tool slot `n`, or why `n` is not a slot.
pub fn tool_data_name(n: u8) -> Result<String, String> {
    if (1..=TOOL_SLOTS).contains(&n) {
        Ok(format!("$TOOL_DATA[{n}]"))
    } else {
        Err(format!(
            "tool number {n} is not one of the controller's tool slots 1..{TOOL_SLOTS}"
        ))
    }
}

/// One write of a tool slot: what the operator confirmed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolWriteSpec {
    /// The client's id of the request (for messages).
    pub id: u64,
    /// Tool slot 1..16.
    pub n: u8,
    /// The new value (flange frame, mm and degrees).
    pub frame: KukaFrame,
    /// The value the operator saw in the slot when confirming; the write happens only if
    /// the slot still holds it.
    pub expect_old: KukaFrame,
}

/// How a tool write ended: the one type for it, in the report, on the wire
/// (`tool_written`, snake_case) and in the tool history's `outcome` column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ToolWriteOutcome {
    /// Written and read back equal.
    Written,
    /// The slot no longer held the value the operator confirmed: nothing was written.
    Changed,
    /// The controller refused the write: the slot keeps its old value.
    Refused,
    /// Read back different from what was written (or, after a dropped link, neither the
    /// old nor the new value): the slot holds something else.
    Mismatch,
    /// The link dropped after the write was sent and the read back after the reconnect
    /// found the old value: the write did not take effect. Nothing was written again.
    NotWritten,
    /// The link dropped before the write was sent: nothing was written.
    Interrupted,
}

/// The end of one tool write, for the operator, the session record and the tool history: the
/// one type the driver, the bridge's messages and the session log share.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ToolWriteReport {
    /// The request's id.
    pub id: u64,
    /// Tool slot.
    pub n: u8,
    /// How it ended.
    pub outcome: ToolWriteOutcome,
    /// The slot's value read before the write (what "restore" writes back).
    pub old: Option<KukaFrame>,
    /// The value sent (as the controller stores it).
    pub written: KukaFrame,
    /// The slot's value read after the write.
    pub read_back: Option<KukaFrame>,
    /// In words.
    pub message: String,
}

/// What the driver does next.
#[derive(Debug, Clone, PartialEq)]
pub enum ToolPoll {
    /// Read the variable; answer with [`ToolWrite::handle_reply`].
    Read(String),
    /// Write the value text; answer with [`ToolWrite::handle_reply`].
    Write(String, String),
    /// The link is lost: reconnect and call [`ToolWrite::handle_reconnected`].
    Relink,
    /// The write is over.
    Done(ToolWriteReport),
}

#[derive(Debug, Clone, PartialEq)]
enum Step {
    ReadOld,
    Write,
    ReadBack,
    LinkLost,
    Done(ToolWriteReport),
}

/// The tool-write state machine (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct ToolWrite {
    spec: ToolWriteSpec,
    name: String,
    text: String,
    step: Step,
    old: Option<KukaFrame>,
    write_sent: bool,
    link_drops: u32,
}

impl ToolWrite {
    /// A write of `spec`, or why it cannot be sent: a slot outside 1..16, or a value a
    /// 32-bit KRL REAL cannot hold.
    pub fn new(spec: ToolWriteSpec) -> Result<Self, String> {
        let name = tool_data_name(spec.n)?;
        let frame = krl_frame(&spec.frame, &format!("tool {}", spec.n))?;
        let expect_old = krl_frame(&spec.expect_old, "the confirmed old value")?;
        Ok(Self {
            spec: ToolWriteSpec {
                frame,
                expect_old,
                ..spec
            },
            name,
            text: KrlValue::Frame(frame).to_krl(),
            step: Step::ReadOld,
            old: None,
            write_sent: false,
            link_drops: 0,
        })
    }

    /// The write as it will be sent (every number as the controller stores it).
    pub fn spec(&self) -> &ToolWriteSpec {
        &self.spec
    }

    /// True once the new value may have reached the controller.
    pub fn write_sent(&self) -> bool {
        self.write_sent
    }

    /// What to do next.
    pub fn poll(&mut self) -> ToolPoll {
        match &self.step {
            Step::ReadOld | Step::ReadBack => ToolPoll::Read(self.name.clone()),
            Step::Write => {
                self.write_sent = true;
                ToolPoll::Write(self.name.clone(), self.text.clone())
            }
            Step::LinkLost => ToolPoll::Relink,
            Step::Done(r) => ToolPoll::Done(r.clone()),
        }
    }

    /// The controller's reply to the last read or write. An error means the link cannot be
    /// trusted: the driver drops it and calls [`ToolWrite::handle_link_lost`].
    pub fn handle_reply(&mut self, reply: &Reply) -> Result<(), HandshakeError> {
        let result = self.reply(reply);
        if result.is_err() {
            self.handle_link_lost();
        }
        result
    }

    fn reply(&mut self, reply: &Reply) -> Result<(), HandshakeError> {
        self.step = match self.step {
            Step::ReadOld => {
                let old = frame_of(&self.name, reply)?;
                self.old = Some(old);
                if frames_match(&old, &self.spec.expect_old) {
                    Step::Write
                } else {
                    self.done(
                        ToolWriteOutcome::Changed,
                        None,
                        format!(
                            "{} holds {} now, not the {} you confirmed (changed on the pendant or by another program?): nothing written; read it again and confirm",
                            self.name,
                            fmt_frame(&old),
                            fmt_frame(&self.spec.expect_old)
                        ),
                    )
                }
            }
            Step::Write => match reply {
                Reply::Refused => self.done(
                    ToolWriteOutcome::Refused,
                    None,
                    format!(
                        "the controller refused the write of {}: it keeps {}",
                        self.name,
                        self.old.as_ref().map_or("its old value".into(), fmt_frame)
                    ),
                ),
                Reply::Value(_) => Step::ReadBack,
            },
            Step::ReadBack => {
                let back = frame_of(&self.name, reply)?;
                self.read_back(back)
            }
            Step::LinkLost | Step::Done(_) => return Ok(()),
        };
        Ok(())
    }

    fn read_back(&self, back: KukaFrame) -> Step {
        let dropped = if self.link_drops > 0 {
            format!(
                " (the link dropped {} time(s) after the write was sent; the bridge reconnected and read the slot back, it did not write again)",
                self.link_drops
            )
        } else {
            String::new()
        };
        if frames_match(&back, &self.spec.frame) {
            self.done(
                ToolWriteOutcome::Written,
                Some(back),
                format!(
                    "{} = {} written and read back equal{dropped}",
                    self.name,
                    fmt_frame(&back)
                ),
            )
        } else if self.link_drops > 0 && self.old.is_some_and(|o| frames_match(&back, &o)) {
            self.done(
                ToolWriteOutcome::NotWritten,
                Some(back),
                format!(
                    "{} still holds its old value {}: the write did not take effect{dropped}; write it again if you still want it",
                    self.name,
                    fmt_frame(&back)
                ),
            )
        } else {
            self.done(
                ToolWriteOutcome::Mismatch,
                Some(back),
                format!(
                    "{} reads back {} after {} was written: the slot holds neither value; check it on the pendant{dropped}",
                    self.name,
                    fmt_frame(&back),
                    fmt_frame(&self.spec.frame)
                ),
            )
        }
    }

    fn done(
        &self,
        outcome: ToolWriteOutcome,
        read_back: Option<KukaFrame>,
        message: String,
    ) -> Step {
        Step::Done(ToolWriteReport {
            id: self.spec.id,
            n: self.spec.n,
            outcome,
            old: self.old,
            written: self.spec.frame,
            read_back,
            message,
        })
    }

    /// The link dropped: a write not yet sent ends as interrupted; a sent one is read back
    /// after the reconnect.
    pub fn handle_link_lost(&mut self) {
        if matches!(self.step, Step::Done(_)) {
            return;
        }
        if self.write_sent {
            self.link_drops += 1;
            self.step = Step::LinkLost;
        } else {
            self.step = self.done(
                ToolWriteOutcome::Interrupted,
                None,
                format!(
                    "the link to the controller dropped before {} was written: nothing written",
                    self.name
                ),
            );
        }
    }

    /// Reconnected: the slot is read back (never written again).
    pub fn handle_reconnected(&mut self) {
        if self.step == Step::LinkLost {
            self.step = Step::ReadBack;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(n: u8) -> ToolWriteSpec {
        ToolWriteSpec {
            id: 7,
            n,
            frame: KukaFrame::new(1.25, -2.5, 160.125, 0.0, 12.5, 0.0),
            expect_old: KukaFrame::identity(),
        }
    }

    fn value(f: &KukaFrame) -> Reply {
        Reply::Value(KrlValue::Frame(*f).to_krl())
    }

    fn report(w: &mut ToolWrite) -> ToolWriteReport {
        match w.poll() {
            ToolPoll::Done(r) => r,
            other => panic!("not done: {other:?}"),
        }
    }

    #[test]
    fn slots_outside_1_to_16_and_unstorable_values_are_refused() {
        assert!(ToolWrite::new(spec(0)).is_err());
        assert!(ToolWrite::new(spec(17)).is_err());
        let mut s = spec(1);
        s.frame.z = f64::NAN;
        assert!(ToolWrite::new(s).is_err());
        s.frame.z = 3.6e9;
        assert!(ToolWrite::new(s).is_err());
        assert_eq!(tool_data_name(16).unwrap(), "$TOOL_DATA[16]");
    }

    #[test]
    fn reads_old_writes_and_reads_back() {
        let mut w = ToolWrite::new(spec(3)).unwrap();
        assert_eq!(w.poll(), ToolPoll::Read("$TOOL_DATA[3]".into()));
        w.handle_reply(&value(&KukaFrame::identity())).unwrap();
        let ToolPoll::Write(name, text) = w.poll() else {
            panic!()
        };
        assert_eq!(name, "$TOOL_DATA[3]");
        let sent = KrlValue::parse(&text).unwrap().as_kuka_frame().unwrap();
        assert!(frames_match(&sent, &spec(3).frame));
        w.handle_reply(&Reply::Value(text)).unwrap();
        assert_eq!(w.poll(), ToolPoll::Read("$TOOL_DATA[3]".into()));
        w.handle_reply(&value(&sent)).unwrap();
        let r = report(&mut w);
        assert_eq!(r.outcome, ToolWriteOutcome::Written, "{}", r.message);
        assert_eq!(r.old, Some(KukaFrame::identity()));
    }

    #[test]
    fn a_slot_changed_since_the_confirmation_is_not_written() {
        let mut w = ToolWrite::new(spec(1)).unwrap();
        w.poll();
        w.handle_reply(&value(&KukaFrame::new(0.0, 0.0, 150.0, 0.0, 0.0, 0.0)))
            .unwrap();
        let r = report(&mut w);
        assert_eq!(r.outcome, ToolWriteOutcome::Changed);
        assert!(!w.write_sent());
    }

    #[test]
    fn a_read_back_that_differs_is_a_mismatch_and_a_refused_write_keeps_the_old() {
        let mut w = ToolWrite::new(spec(1)).unwrap();
        w.poll();
        w.handle_reply(&value(&KukaFrame::identity())).unwrap();
        w.poll();
        w.handle_reply(&Reply::Value("x".into())).unwrap();
        w.poll();
        w.handle_reply(&value(&KukaFrame::new(1.25, -2.5, 160.2, 0.0, 12.5, 0.0)))
            .unwrap();
        assert_eq!(report(&mut w).outcome, ToolWriteOutcome::Mismatch);

        let mut w = ToolWrite::new(spec(1)).unwrap();
        w.poll();
        w.handle_reply(&value(&KukaFrame::identity())).unwrap();
        w.poll();
        w.handle_reply(&Reply::Refused).unwrap();
        assert_eq!(report(&mut w).outcome, ToolWriteOutcome::Refused);
    }

    #[test]
    fn a_link_dropped_after_the_write_is_read_back_never_written_again() {
        for (held, want) in [
            (spec(2).frame, ToolWriteOutcome::Written),
            (KukaFrame::identity(), ToolWriteOutcome::NotWritten),
            (
                KukaFrame::new(9.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                ToolWriteOutcome::Mismatch,
            ),
        ] {
            let mut w = ToolWrite::new(spec(2)).unwrap();
            w.poll();
            w.handle_reply(&value(&KukaFrame::identity())).unwrap();
            assert!(matches!(w.poll(), ToolPoll::Write(..)));
            w.handle_link_lost();
            assert_eq!(w.poll(), ToolPoll::Relink);
            w.handle_reconnected();
            assert_eq!(w.poll(), ToolPoll::Read("$TOOL_DATA[2]".into()));
            w.handle_reply(&value(&held)).unwrap();
            let r = report(&mut w);
            assert_eq!(r.outcome, want, "{}", r.message);
            assert!(r.message.contains("did not write again"), "{}", r.message);
        }
    }

    #[test]
    fn a_link_dropped_before_the_write_writes_nothing() {
        let mut w = ToolWrite::new(spec(2)).unwrap();
        w.poll();
        w.handle_link_lost();
        assert_eq!(report(&mut w).outcome, ToolWriteOutcome::Interrupted);
        let mut w = ToolWrite::new(spec(2)).unwrap();
        w.poll();
        assert!(w.handle_reply(&Reply::Value("garbage".into())).is_err());
        assert_eq!(report(&mut w).outcome, ToolWriteOutcome::Interrupted);
    }
}
