//! Reading and writing the controller's tool slots (`$TOOL_DATA[n]`) through the link
//! actor, so a tool write never runs beside a move and shares the move's reconnects.
//! The write itself is `tcpcal_kuka::tooldata::ToolWrite`; this is its IO loop.

use std::sync::atomic::Ordering;

use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::krl::KrlValue;
use tcpcal_kuka::kvp::Command;
use tcpcal_kuka::tooldata::{ToolPoll, ToolWrite, ToolWriteReport, ToolWriteSpec, tool_data_name};
use tcpcal_protocol::{ErrorCode, LinkState, ServerMessage};

use super::{Actor, Conn, LinkError, Refusal, Robot, Work, refusal};
use crate::store::Recorded;

/// A tool-slot request on its way to the link actor.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)] // one job at a time through a channel of one
pub(super) enum ToolJob {
    /// Read `$TOOL_DATA[n]`.
    Read { id: u64, n: u8 },
    /// Write a slot (checked, numbers as the controller stores them).
    Write(ToolWrite),
}

impl Robot {
    /// Queues a read of `$TOOL_DATA[n]`; the value comes to every client as
    /// [`ServerMessage::ToolData`].
    pub fn request_tool_read(&self, id: u64, n: u8) -> Result<(), Refusal> {
        tool_data_name(n).map_err(|e| refusal(ErrorCode::ToolRejected, e))?;
        self.queue_tool(ToolJob::Read { id, n })
    }

    /// Queues a write of `frame` into `$TOOL_DATA[n]`, made only if the slot still holds
    /// `expect_old`; the outcome comes to every client as [`ServerMessage::ToolWritten`].
    /// Refused while a move runs, for a slot outside 1..16 and for values a KRL REAL
    /// cannot hold.
    pub fn request_tool_write(
        &self,
        id: u64,
        n: u8,
        frame: KukaFrame,
        expect_old: KukaFrame,
    ) -> Result<(), Refusal> {
        let write = ToolWrite::new(ToolWriteSpec {
            id,
            n,
            frame,
            expect_old,
        })
        .map_err(|e| refusal(ErrorCode::ToolRejected, format!("{e}; nothing written")))?;
        self.queue_tool(ToolJob::Write(write))
    }

    fn queue_tool(&self, job: ToolJob) -> Result<(), Refusal> {
        if self.state().link != LinkState::Connected {
            return Err(refusal(
                ErrorCode::RobotUnavailable,
                "the controller is not connected; the bridge is reconnecting, try again when the state says connected",
            ));
        }
        if self.busy.swap(true, Ordering::SeqCst) {
            return Err(refusal(
                ErrorCode::Busy,
                "a move or another tool request is executing; wait for its result (a tool is never written while the robot moves)",
            ));
        }
        if self.jobs.try_send(Work::Tool(job)).is_err() {
            self.busy.store(false, Ordering::SeqCst);
            return Err(refusal(ErrorCode::Busy, "the link is busy; try again"));
        }
        Ok(())
    }
}

impl Actor {
    fn publish(&self, message: &ServerMessage) {
        if let Some(r) = self.robot.upgrade() {
            r.hub.publish(message);
        }
    }

    fn release(&self) {
        if let Some(r) = self.robot.upgrade() {
            r.busy.store(false, Ordering::SeqCst);
        }
    }

    /// Runs one tool request.
    pub(super) async fn execute_tool(
        &mut self,
        conn: &mut Conn,
        job: ToolJob,
    ) -> Result<(), LinkError> {
        match job {
            ToolJob::Read { id, n } => {
                let name = tool_data_name(n).unwrap_or_default();
                let read = conn.call(&name, Command::Read).await;
                let (frame, message, result) = match read {
                    Ok(text) => match KrlValue::parse(&text).and_then(|v| v.as_kuka_frame()) {
                        Ok(f) => (Some(f), format!("{name} read"), Ok(())),
                        Err(_) => (
                            None,
                            format!("{name} is not a FRAME on this controller: {text:?}"),
                            Ok(()),
                        ),
                    },
                    Err(LinkError::Controller(e)) => {
                        (None, format!("{name} could not be read: {e}"), Ok(()))
                    }
                    Err(e) => (None, format!("{name} could not be read: {e}"), Err(e)),
                };
                self.release();
                self.publish(&ServerMessage::ToolData {
                    id,
                    n,
                    frame,
                    message,
                });
                result
            }
            ToolJob::Write(write) => {
                self.tool_in_flight = Some(write);
                self.drive_tool(conn).await
            }
        }
    }

    /// After a reconnect: a tool write whose value may have been sent is only read back.
    pub(super) async fn resume_tool(&mut self, conn: &mut Conn) -> Result<(), LinkError> {
        if let Some(w) = self.tool_in_flight.as_mut() {
            w.handle_reconnected();
        }
        self.drive_tool(conn).await
    }

    /// The IO loop around the tool write in flight; reports its end to every client.
    async fn drive_tool(&mut self, conn: &mut Conn) -> Result<(), LinkError> {
        loop {
            let Some(w) = self.tool_in_flight.as_mut() else {
                return Ok(());
            };
            let (name, command) = match w.poll() {
                ToolPoll::Read(name) => (name, Command::Read),
                ToolPoll::Write(name, text) => (name, Command::Write(text)),
                ToolPoll::Relink => {
                    return Err(LinkError::Io(
                        "the link to the controller was lost during a tool write; the slot is read back after the reconnect".into(),
                    ));
                }
                ToolPoll::Done(report) => {
                    self.finish_tool(report).await;
                    return Ok(());
                }
            };
            let result = match conn.exchange(&name, command).await {
                Ok(reply) => w.handle_reply(&reply).map_err(LinkError::from),
                Err(e) => {
                    w.handle_link_lost();
                    Err(e)
                }
            };
            if let Err(e) = result {
                // A write never sent ends here (nothing written): report it now; a sent
                // one is read back after the reconnect.
                if let Some(w) = self.tool_in_flight.as_mut()
                    && let ToolPoll::Done(report) = w.poll()
                {
                    self.finish_tool(report).await;
                }
                return Err(e);
            }
        }
    }

    /// Records the write (before anyone is told of it), frees the link, tells every client.
    /// The row is written on a blocking thread: SQLite waits for the disk.
    async fn finish_tool(&mut self, report: ToolWriteReport) {
        self.tool_in_flight = None;
        let mut message = report.message.clone();
        let store = self.robot.upgrade().and_then(|robot| {
            let (store, session) = robot.store.get()?;
            Some((store.clone(), session.clone(), robot.hub.clock().unix_us()))
        });
        if let Some((store, session, t_us)) = store {
            let row = report.clone();
            let added = tokio::task::spawn_blocking(move || {
                store
                    .add_record(Recorded::Write(&row), session.as_deref(), t_us)
                    .map(|_| ())
                    .map_err(|e| e.to_string())
            })
            .await
            .unwrap_or_else(|e| Err(format!("the tool database task failed: {e}")));
            if let Err(e) = added {
                message = format!("{message}; NOT recorded in the tool history: {e}");
            }
        }
        self.release();
        self.publish(&ServerMessage::ToolWritten(ToolWriteReport {
            message,
            ..report
        }));
    }
}
