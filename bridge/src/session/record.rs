//! The session as the bridge knows it (issue 27): what passed through the hub since the
//! operator last pressed Start (the page's events, moves, tool writes, an interruption),
//! so a page that connects late is shown the session so far, and the earlier sessions of
//! this bridge run, so support can open one read-only.
//!
//! Memory stays bounded however long a session runs (the older records of the kinds that
//! come once per move are thinned in place), and so does the snapshot a page is sent
//! ([`MAX_SNAPSHOT_BYTES`]).

use std::collections::VecDeque;

use tcpcal_protocol::event::PlanEvent;
use tcpcal_protocol::session::{
    InterruptCause, Interruption, MAX_SNAPSHOT_BYTES, MoveRecord, RunKind, RunStatus, SessionEntry,
    SessionItem, SessionSnapshot, SessionSummary,
};
use tcpcal_protocol::{ServerMessage, SessionEvent};

/// Records of one thinnable kind a snapshot keeps at most: the newest half of this many,
/// and a spread of the older ones for the other half.
const SNAPSHOT_PER_KIND: usize = 400;
/// Plans that keep their whole path in a snapshot (the newest); older ones keep the ends.
const FULL_PLANS: usize = 10;
/// Room left in a snapshot for its summary and the message around it, bytes.
const ENVELOPE_BYTES: usize = 16 * 1024;
/// Records one session keeps in memory before the older thinnable ones are halved.
const MAX_KEPT: usize = 20_000;
/// Bytes of records one session keeps in memory before the older ones are halved.
const MAX_KEPT_BYTES: usize = 16 * 1024 * 1024;
/// Earlier sessions kept (their snapshots), oldest dropped first.
const MAX_EARLIER: usize = 20;

/// The kinds of record that come once per move or image, and may be thinned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Detection,
    Progress,
    Plan,
    Move,
    /// Everything else (start, camera base, result, failure, checks, writes,
    /// interruptions): always kept while there is room.
    Essential,
}

impl Kind {
    const THINNABLE: [Kind; 4] = [Kind::Detection, Kind::Progress, Kind::Plan, Kind::Move];

    fn of(item: &SessionItem) -> Self {
        match item {
            SessionItem::Event { event } => match event {
                SessionEvent::Detection(_) => Kind::Detection,
                SessionEvent::Progress(_) => Kind::Progress,
                SessionEvent::Plan(_) => Kind::Plan,
                _ => Kind::Essential,
            },
            SessionItem::Move(_) => Kind::Move,
            SessionItem::ToolWrite(_) | SessionItem::Interrupted(_) | SessionItem::Light(_) => {
                Kind::Essential
            }
        }
    }
}

/// One record with its kind and its size as JSON.
#[derive(Debug, Clone)]
struct Stored {
    entry: SessionEntry,
    kind: Kind,
    bytes: usize,
}

impl Stored {
    fn new(entry: SessionEntry) -> Self {
        let bytes = json_len(&entry);
        Self {
            kind: Kind::of(&entry.item),
            entry,
            bytes,
        }
    }
}

fn json_len<T: serde::Serialize>(v: &T) -> usize {
    serde_json::to_vec(v).map_or(0, |b| b.len() + 1)
}

/// The session going on.
#[derive(Debug)]
struct Current {
    id: u32,
    started_unix_ms: u64,
    last_unix_ms: u64,
    status: RunStatus,
    moves: usize,
    entries: Vec<Stored>,
    bytes: usize,
    /// Records dropped from memory by thinning.
    pruned: usize,
}

impl Current {
    fn new(id: u32, t_unix_ms: u64) -> Self {
        Self {
            id,
            started_unix_ms: t_unix_ms,
            last_unix_ms: t_unix_ms,
            status: RunStatus::Idle,
            moves: 0,
            entries: Vec::new(),
            bytes: 0,
            pruned: 0,
        }
    }

    fn summary(&self) -> SessionSummary {
        SessionSummary {
            id: self.id,
            started_unix_ms: self.started_unix_ms,
            last_unix_ms: self.last_unix_ms,
            status: self.status.clone(),
            moves: self.moves,
        }
    }

    fn push(&mut self, t_unix_ms: u64, item: SessionItem) {
        self.follow(&item);
        if self.entries.is_empty() {
            self.started_unix_ms = t_unix_ms;
        }
        self.last_unix_ms = t_unix_ms;
        let stored = Stored::new(SessionEntry { t_unix_ms, item });
        self.bytes += stored.bytes;
        self.entries.push(stored);
        if self.entries.len() > MAX_KEPT || self.bytes > MAX_KEPT_BYTES {
            self.prune();
        }
    }

    /// The run's status after `item`.
    fn follow(&mut self, item: &SessionItem) {
        let running = |run| RunStatus::Running {
            run,
            at_move: 0,
            of_about: 0,
        };
        match item {
            SessionItem::Event { event } => match event {
                SessionEvent::Start { .. } => self.status = running(RunKind::Calibration),
                SessionEvent::CheckStart { n, .. } => {
                    self.status = running(RunKind::Check { n: *n });
                }
                SessionEvent::Progress(p) => {
                    if let RunStatus::Running {
                        at_move, of_about, ..
                    } = &mut self.status
                    {
                        *at_move = p.moves_done;
                        *of_about = p.moves_done + p.moves_left_estimate;
                    }
                }
                SessionEvent::Result(_) => {
                    let moves = match &self.status {
                        RunStatus::Running { at_move, .. } => *at_move,
                        _ => 0,
                    };
                    self.status = RunStatus::Finished { moves };
                }
                SessionEvent::Failed { reason } => {
                    self.status = RunStatus::Failed {
                        reason: reason.clone(),
                    }
                }
                SessionEvent::Stopped { at_move } => {
                    self.status = RunStatus::Stopped { at_move: *at_move }
                }
                SessionEvent::Check(c) => {
                    self.status = RunStatus::Checked {
                        n: c.n,
                        passed: c.result.passed,
                    }
                }
                SessionEvent::Plan(_)
                | SessionEvent::Detection(_)
                | SessionEvent::CameraBase(_) => {}
            },
            SessionItem::Move(_) => self.moves += 1,
            SessionItem::Interrupted(i) => self.status = RunStatus::Interrupted(i.clone()),
            SessionItem::ToolWrite(_) | SessionItem::Light(_) => {}
        }
    }

    /// Halves the older half's thinnable records (every second one goes); when there are
    /// none, the oldest quarter goes.
    fn prune(&mut self) {
        let half = self.entries.len() / 2;
        let mut seen = 0usize;
        let before = self.entries.len();
        let mut index = 0usize;
        self.entries.retain(|s| {
            let keep = index >= half || s.kind == Kind::Essential || {
                seen += 1;
                seen.is_multiple_of(2)
            };
            index += 1;
            keep
        });
        if self.entries.len() == before {
            self.entries.drain(..before / 4);
        }
        self.pruned += before - self.entries.len();
        self.bytes = self.entries.iter().map(|s| s.bytes).sum();
    }

    /// The session as a page is sent it: thinned to [`SNAPSHOT_PER_KIND`] of each kind that
    /// comes once per move, older plans without their paths, under [`MAX_SNAPSHOT_BYTES`].
    fn snapshot(&self) -> SessionSnapshot {
        let mut keep = vec![true; self.entries.len()];
        for kind in Kind::THINNABLE {
            let of_kind: Vec<usize> = (0..self.entries.len())
                .filter(|&i| self.entries[i].kind == kind)
                .collect();
            for (j, &i) in of_kind.iter().enumerate() {
                keep[i] = kept_of(j, of_kind.len(), SNAPSHOT_PER_KIND);
            }
        }
        let plans = self.entries.iter().filter(|s| s.kind == Kind::Plan).count();
        let mut plan_no = 0usize;
        let mut picked: Vec<Stored> = Vec::new();
        for (s, keep) in self.entries.iter().zip(keep) {
            if s.kind == Kind::Plan {
                plan_no += 1;
            }
            if !keep {
                continue;
            }
            if s.kind == Kind::Plan && plans - plan_no >= FULL_PLANS {
                picked.push(Stored::new(without_path(&s.entry)));
            } else {
                picked.push(s.clone());
            }
        }
        fit_budget(&mut picked, MAX_SNAPSHOT_BYTES - ENVELOPE_BYTES);
        SessionSnapshot {
            summary: self.summary(),
            thinned: self.pruned + self.entries.len() - picked.len(),
            entries: picked.into_iter().map(|s| s.entry).collect(),
        }
    }
}

/// Whether record `j` of `n` of one kind stays in a snapshot that keeps at most `cap`:
/// all when they fit, else the newest `cap / 2` and `cap / 2` spread evenly over the rest.
fn kept_of(j: usize, n: usize, cap: usize) -> bool {
    if n <= cap {
        return true;
    }
    let newest = cap / 2;
    let older = n - newest;
    if j >= older {
        return true;
    }
    let spread = cap - newest;
    // The k-th of `spread` picks is record ceil(k * older / spread): j is one when the
    // pick its position falls in lands on it.
    let k = j * spread / older;
    (k * older).div_ceil(spread) == j
}

/// A plan's record with only the ends of its path (where the move went from and to).
fn without_path(entry: &SessionEntry) -> SessionEntry {
    let mut entry = entry.clone();
    if let SessionItem::Event {
        event: SessionEvent::Plan(PlanEvent { path, .. }),
    } = &mut entry.item
        && path.len() > 2
    {
        let (first, last) = (path[0], path[path.len() - 1]);
        *path = vec![first, last];
    }
    entry
}

/// Drops records, oldest thinnable first, then oldest of any kind, until `picked` fits in
/// `budget` bytes.
fn fit_budget(picked: &mut Vec<Stored>, budget: usize) {
    let mut total: usize = picked.iter().map(|s| s.bytes).sum();
    if total <= budget {
        return;
    }
    let mut drop = vec![false; picked.len()];
    for essential in [false, true] {
        for (i, s) in picked.iter().enumerate() {
            if total <= budget {
                break;
            }
            if (s.kind == Kind::Essential) == essential && !drop[i] {
                drop[i] = true;
                total -= s.bytes;
            }
        }
    }
    let mut i = 0;
    picked.retain(|_| {
        i += 1;
        !drop[i - 1]
    });
}

/// The current session and the earlier ones of this bridge run.
#[derive(Debug)]
pub(crate) struct Record {
    current: Current,
    earlier: VecDeque<SessionSnapshot>,
}

impl Default for Record {
    fn default() -> Self {
        Self {
            current: Current::new(1, 0),
            earlier: VecDeque::new(),
        }
    }
}

impl Record {
    /// Notes a message the hub publishes at `t_unix_ms`: the session's records, and a new
    /// session when the operator starts a calibration after an earlier run.
    pub(crate) fn note(&mut self, msg: &ServerMessage, t_unix_ms: u64) {
        let item = match msg {
            ServerMessage::Event { event } => {
                if matches!(event, SessionEvent::Start { .. })
                    && self.current.status != RunStatus::Idle
                {
                    self.begin_new(t_unix_ms);
                }
                SessionItem::Event {
                    event: event.clone(),
                }
            }
            ServerMessage::MoveResult {
                id,
                outcome,
                message,
                pose,
                ..
            } => SessionItem::Move(MoveRecord {
                id: *id,
                outcome: *outcome,
                pose: *pose,
                message: message.clone(),
            }),
            ServerMessage::ToolWritten(report) => SessionItem::ToolWrite(report.clone()),
            ServerMessage::RunInterrupted { interruption } => {
                SessionItem::Interrupted(interruption.clone())
            }
            ServerMessage::Backlight { report } => SessionItem::Light(report.clone()),
            _ => return,
        };
        self.current.push(t_unix_ms, item);
    }

    /// The current session ends (kept as an earlier one) and a new one begins.
    fn begin_new(&mut self, t_unix_ms: u64) {
        let next = Current::new(self.current.id + 1, t_unix_ms);
        let done = std::mem::replace(&mut self.current, next);
        self.earlier.push_back(done.snapshot());
        while self.earlier.len() > MAX_EARLIER {
            self.earlier.pop_front();
        }
    }

    /// Where the run stood when its page went away (`cause`), when one was going on.
    pub(crate) fn interruption(&self, cause: InterruptCause) -> Option<Interruption> {
        match &self.current.status {
            RunStatus::Running {
                run,
                at_move,
                of_about,
            } => Some(Interruption {
                run: *run,
                at_move: *at_move,
                of_about: *of_about,
                cause,
            }),
            _ => None,
        }
    }

    /// What a page is sent after its hello: the current session and the earlier ones.
    pub(crate) fn greeting(&self) -> ServerMessage {
        ServerMessage::Session {
            current: self.current.snapshot(),
            earlier: self.earlier.iter().map(|s| s.summary.clone()).collect(),
        }
    }

    /// The list of the sessions: the current one and the earlier ones.
    pub(crate) fn list(&self) -> ServerMessage {
        ServerMessage::Sessions {
            current: self.current.summary(),
            earlier: self.earlier.iter().map(|s| s.summary.clone()).collect(),
        }
    }

    /// Session `id` (an earlier one, or the current), to be shown read-only.
    pub(crate) fn session(&self, id: u32) -> Option<SessionSnapshot> {
        if id == self.current.id {
            return Some(self.current.snapshot());
        }
        self.earlier.iter().find(|s| s.summary.id == id).cloned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tcpcal_protocol::event::{DetectionEvent, TipOutcome};

    fn detection(id: u64) -> ServerMessage {
        ServerMessage::Event {
            event: SessionEvent::Detection(DetectionEvent {
                move_id: Some(id),
                outcome: TipOutcome::Found {
                    tip_px: [1000.0 + id as f64, 900.0],
                },
            }),
        }
    }

    #[test]
    fn the_thinning_keeps_the_newest_and_a_spread_and_the_ends() {
        let kept: Vec<usize> = (0..1000).filter(|&j| kept_of(j, 1000, 400)).collect();
        assert_eq!(kept.len(), 400, "{kept:?}");
        assert_eq!(kept[0], 0);
        assert!(kept.contains(&999) && kept.contains(&800) && !kept.contains(&799));
        // The older ones are spread: no gap longer than a few strides.
        let gaps = kept.windows(2).map(|w| w[1] - w[0]).max();
        assert!(gaps.is_some_and(|g| g <= 5), "{gaps:?}");
        assert!((0..10).all(|j| kept_of(j, 10, 400)));
    }

    #[test]
    fn a_start_after_a_run_begins_a_new_session_and_keeps_the_old_one() {
        let mut r = Record::default();
        let start = ServerMessage::Event {
            event: SessionEvent::Start { step_mode: false },
        };
        r.note(&start, 10);
        r.note(&detection(1), 11);
        r.note(
            &ServerMessage::Event {
                event: SessionEvent::Failed {
                    reason: "no tip".into(),
                },
            },
            12,
        );
        r.note(&start, 20);
        let ServerMessage::Session { current, earlier } = r.greeting() else {
            panic!("not a session message")
        };
        assert_eq!(current.summary.id, 2);
        assert_eq!(current.entries.len(), 1);
        assert_eq!(earlier.len(), 1);
        assert_eq!(earlier[0].id, 1);
        assert!(matches!(earlier[0].status, RunStatus::Failed { .. }));
        assert_eq!(r.session(1).map(|s| s.entries.len()), Some(3));
        assert!(r.interruption(InterruptCause::OperatorLeft).is_some());
        // A run the operator stopped is not interrupted when the page goes afterwards.
        r.note(
            &ServerMessage::Event {
                event: SessionEvent::Stopped { at_move: 4 },
            },
            21,
        );
        assert_eq!(r.interruption(InterruptCause::OperatorLeft), None);
        assert_eq!(r.current.status, RunStatus::Stopped { at_move: 4 });
    }

    #[test]
    fn memory_stays_bounded_and_essentials_stay() {
        let mut r = Record::default();
        r.note(
            &ServerMessage::Event {
                event: SessionEvent::Start { step_mode: false },
            },
            1,
        );
        for i in 0..(3 * MAX_KEPT as u64) {
            r.note(&detection(i), 2 + i);
        }
        assert!(r.current.entries.len() <= MAX_KEPT);
        assert!(matches!(
            r.current.entries[0].entry.item,
            SessionItem::Event {
                event: SessionEvent::Start { .. }
            }
        ));
        let snap = r.current.snapshot();
        assert!(json_len(&snap) < MAX_SNAPSHOT_BYTES);
        assert_eq!(snap.thinned + snap.entries.len(), 1 + 3 * MAX_KEPT);
    }
}
