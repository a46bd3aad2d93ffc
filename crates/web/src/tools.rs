//! The production workflow's decisions (issue 15), pure: writing a TCP into a controller
//! tool slot (read the slot, show old and new, confirm, write with the old value as the
//! guard, show what was read back), the TCP check's inputs (the stored TCP, the camera
//! base, the tolerance) and the Tools view's tables, drift series and CSV. No DOM, socket
//! or clock: [`crate::tools_dom`] draws it and [`crate::app`] sends what it asks.

use tcpcal_geometry::{KukaFrame, rotation_from_abc_deg};
use tcpcal_protocol::event::CheckEvent;
use tcpcal_protocol::tools::DEFAULT_TOLERANCE_MM;
use tcpcal_protocol::{
    ClientMessage, RecordKind, RecordOutcome, ToolInfo, ToolRecord, ToolWriteOutcome,
    ToolWriteReport,
};

/// Tool request ids start here, far from the moves' ids (they share no namespace on the
/// bridge, but the session log reads more easily).
const TOOL_ID_BASE: u64 = 2_000_000_000;
/// A written value and a recorded one are the same TCP within this (the controller
/// stores 32-bit REALs), mm or deg.
const SAME_FRAME: f64 = 2e-3;

/// Why a value is written into a slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WhyWrite {
    /// The calibration's result.
    Calibration,
    /// A failed check's corrected TCP.
    Correction,
    /// The value that was there before the last write.
    Restore,
}

impl WhyWrite {
    /// In the operator's words.
    pub fn text(self) -> &'static str {
        match self {
            WhyWrite::Calibration => "the calibrated TCP",
            WhyWrite::Correction => "the corrected TCP from the check",
            WhyWrite::Restore => "the previous value (restore)",
        }
    }
}

/// Where a write into a slot stands.
#[derive(Debug, Clone, PartialEq)]
pub enum WriteFlow {
    /// Nothing asked.
    Idle,
    /// The slot is being read (request `id`), to show what the write replaces.
    Reading {
        /// The read's id.
        id: u64,
        /// Slot.
        n: u8,
        /// What is to be written.
        new: KukaFrame,
        /// Why.
        why: WhyWrite,
    },
    /// Old and new are shown; the operator confirms or cancels.
    Confirm {
        /// Slot.
        n: u8,
        /// What the slot holds now.
        old: KukaFrame,
        /// What is to be written.
        new: KukaFrame,
        /// Why.
        why: WhyWrite,
    },
    /// Sent (request `id`); waiting for the outcome.
    Writing {
        /// The write's id.
        id: u64,
        /// Slot.
        n: u8,
        /// The value before.
        old: KukaFrame,
        /// The value sent.
        new: KukaFrame,
    },
    /// The bridge reported the outcome.
    Done {
        /// Slot.
        n: u8,
        /// What happened.
        outcome: ToolWriteOutcome,
        /// The value before, when read.
        old: Option<KukaFrame>,
        /// The value as the controller stores it.
        written: KukaFrame,
        /// Read back after the write, when read.
        read_back: Option<KukaFrame>,
        /// The bridge's words.
        message: String,
    },
    /// The slot could not be read, or the bridge refused the request: nothing written.
    Failed {
        /// What happened and what to do.
        message: String,
    },
}

/// A tool-slot read the page is waiting for, and what it is for.
#[derive(Debug, Clone, PartialEq)]
pub enum ReadFor {
    /// The write dialog's old value.
    Write,
    /// The stored TCP of a check of slot `n`.
    Check {
        /// Slot.
        n: u8,
    },
}

/// What a check needs besides the TCP: the camera base of a calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraBase {
    /// `R_pi` as A, B, C, degrees.
    pub abc_deg: [f64; 3],
    /// mm per pixel along u and v.
    pub scale_mm_per_px: [f64; 2],
}

/// The production workflow's state on one page.
#[derive(Debug, Clone, PartialEq)]
pub struct Tools {
    /// The library, as the bridge last sent it.
    pub tools: Vec<ToolInfo>,
    /// Every history row, oldest first.
    pub records: Vec<ToolRecord>,
    /// Why the bridge keeps no history, when it said so.
    pub store_error: Option<String>,
    /// The write dialog.
    pub write: WriteFlow,
    /// The last write that read back equal: what "Restore previous" writes back (slot, old).
    pub restorable: Option<(u8, KukaFrame)>,
    /// A check waiting for its slot's read: (read id, slot).
    pub check_read: Option<(u64, u8)>,
    /// The newest check result seen (own or the operator's).
    pub last_check: Option<CheckEvent>,
    /// The last thing to say about a check (started, could not start, failed).
    pub check_note: Option<String>,
    /// The newest check's corrected TCP has been written into its slot.
    pub correction_written: bool,
    next_id: u64,
}

impl Default for Tools {
    fn default() -> Self {
        Self::new()
    }
}

/// One row of the old/new table: label, old, new, new - old, unit.
pub type DiffRow = (&'static str, f64, f64, f64, &'static str);

/// Old and new X, Y, Z, A, B, C side by side with the difference (angles wrapped to
/// (-180, 180]).
pub fn diff_rows(old: &KukaFrame, new: &KukaFrame) -> [DiffRow; 6] {
    let wrap = |d: f64| {
        let mut d = d % 360.0;
        if d > 180.0 {
            d -= 360.0;
        } else if d <= -180.0 {
            d += 360.0;
        }
        d
    };
    [
        ("X", old.x, new.x, new.x - old.x, "mm"),
        ("Y", old.y, new.y, new.y - old.y, "mm"),
        ("Z", old.z, new.z, new.z - old.z, "mm"),
        ("A", old.a, new.a, wrap(new.a - old.a), "deg"),
        ("B", old.b, new.b, wrap(new.b - old.b), "deg"),
        ("C", old.c, new.c, wrap(new.c - old.c), "deg"),
    ]
}

fn same_frame(a: &KukaFrame, b: &KukaFrame) -> bool {
    [
        a.x - b.x,
        a.y - b.y,
        a.z - b.z,
        a.a - b.a,
        a.b - b.b,
        a.c - b.c,
    ]
    .iter()
    .all(|d| d.abs() <= SAME_FRAME)
}

/// True when `r` belongs to slot `n`'s history: its own rows, and a calibration whose
/// result was later written into `n`.
pub fn belongs_to(records: &[ToolRecord], r: &ToolRecord, n: u8) -> bool {
    if r.n == Some(n) {
        return true;
    }
    r.n.is_none()
        && r.kind == RecordKind::Calibration
        && r.frame.is_some_and(|f| {
            records.iter().any(|w| {
                w.kind == RecordKind::Write
                    && w.n == Some(n)
                    && w.outcome == RecordOutcome::WRITTEN
                    && w.t_us >= r.t_us
                    && w.frame.is_some_and(|wf| same_frame(&wf, &f))
            })
        })
}

/// Slot `n`'s history, oldest first.
pub fn history(records: &[ToolRecord], n: u8) -> Vec<&ToolRecord> {
    records
        .iter()
        .filter(|r| belongs_to(records, r, n))
        .collect()
}

/// The angle between the tool axis (tool Z of `f`) and the flange Z, degrees.
pub fn tool_axis_angle_deg(f: &KukaFrame) -> f64 {
    let r = rotation_from_abc_deg(f.a, f.b, f.c);
    let z = r * nalgebra::Vector3::z();
    libm::acos(z.z.clamp(-1.0, 1.0)).to_degrees()
}

/// One point of the drift plot: a measurement of the TCP (calibration or check).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriftPoint {
    /// Unix time, us.
    pub t_us: i64,
    /// X, Y, Z (mm) and the tool-axis angle (deg).
    pub values: [f64; 4],
    /// The 95 % bound of X, Y, Z, mm (0 when not recorded).
    pub bound95_mm: f64,
    /// What measured it.
    pub kind: RecordKind,
}

/// The measurements of slot `n` over time: calibrations and checks, oldest first.
pub fn drift(records: &[ToolRecord], n: u8) -> Vec<DriftPoint> {
    history(records, n)
        .into_iter()
        .filter(|r| matches!(r.kind, RecordKind::Calibration | RecordKind::Check))
        .filter_map(|r| {
            let f = r.frame?;
            let values = [f.x, f.y, f.z, tool_axis_angle_deg(&f)];
            values.iter().all(|v| v.is_finite()).then_some(DriftPoint {
                t_us: r.t_us,
                values,
                bound95_mm: r.bound95_mm.filter(|b| b.is_finite()).unwrap_or(0.0),
                kind: r.kind,
            })
        })
        .collect()
}

/// What the drift plot draws over the measurements of a slot (issue 30), the same
/// statistics as the plant page's (`tcpcal_calib::drift`): the tolerance band around the
/// value the slot holds, the individuals-chart limits of the checks since it was written,
/// and where their trend is heading.
#[derive(Debug, Clone, PartialEq)]
pub struct DriftOverlay {
    /// X, Y, Z of the value the slot holds (the reference), mm.
    pub reference: Option<[f64; 3]>,
    /// The tool's tolerance, mm.
    pub tolerance_mm: f64,
    /// X, Y, Z control limits of the checks' measured TCP (lower, mean, upper), mm.
    pub limits: [Option<(f64, f64, f64)>; 3],
    /// True when a check breaks a control rule.
    pub out_of_control: bool,
    /// The trend of the checks' deviation.
    pub forecast: tcpcal_calib::drift::Forecast,
}

impl DriftOverlay {
    /// "Z drifts +0.020 mm per week: outside the 0.100 mm tolerance in about 9 days", with
    /// "checks break a control rule" when they do.
    pub fn text(&self) -> String {
        if self.out_of_control {
            format!("{}; checks break a control rule", self.forecast)
        } else {
            self.forecast.to_string()
        }
    }
}

/// The overlay of slot `n` at `now_us`: its checks since the slot was last written.
pub fn drift_overlay(
    records: &[ToolRecord],
    n: u8,
    tolerance_mm: f64,
    now_us: i64,
) -> DriftOverlay {
    use tcpcal_calib::drift;
    const US_PER_DAY: f64 = 86_400e6;
    let written = records.iter().rev().find(|r| {
        r.kind == RecordKind::Write && r.n == Some(n) && r.outcome == RecordOutcome::WRITTEN
    });
    let since = written.map_or(i64::MIN, |r| r.t_us);
    let checks: Vec<(&ToolRecord, [f64; 3])> = records
        .iter()
        .filter(|r| r.kind == RecordKind::Check && r.n == Some(n) && r.t_us >= since)
        .filter_map(|r| match &r.detail {
            tcpcal_protocol::RecordDetail::Check(d) => Some((r, d.deviation_mm)),
            _ => None,
        })
        .collect();
    let mut limits = [None; 3];
    let mut trends = [None; 3];
    let mut out_of_control = false;
    for (i, (lim, trend)) in limits.iter_mut().zip(trends.iter_mut()).enumerate() {
        let measured: Vec<f64> = checks
            .iter()
            .filter_map(|(r, _)| r.frame.map(|f| [f.x, f.y, f.z][i]))
            .collect();
        if let Some(l) = drift::control_limits(&measured) {
            out_of_control |= !drift::rule_breaks(&measured, &l).is_empty();
            *lim = Some((l.lower, l.mean, l.upper));
        }
        let points: Vec<(f64, f64)> = checks
            .iter()
            .map(|(r, d)| (r.t_us as f64 / US_PER_DAY, d[i]))
            .collect();
        *trend = drift::trend(&points);
    }
    DriftOverlay {
        reference: written.and_then(|r| r.frame).map(|f| [f.x, f.y, f.z]),
        tolerance_mm,
        limits,
        out_of_control,
        forecast: drift::forecast(&trends, now_us as f64 / US_PER_DAY, tolerance_mm),
    }
}

/// The value slot `n` holds according to the history: the newest write that read back
/// equal.
pub fn latest_written(records: &[ToolRecord], n: u8) -> Option<KukaFrame> {
    records
        .iter()
        .rev()
        .find(|r| {
            r.kind == RecordKind::Write && r.n == Some(n) && r.outcome == RecordOutcome::WRITTEN
        })
        .and_then(|r| r.frame)
}

/// The camera base of the newest calibration in the history (it belongs to the cell, not
/// to a tool).
pub fn latest_camera(records: &[ToolRecord]) -> Option<CameraBase> {
    records
        .iter()
        .rev()
        .filter(|r| r.kind == RecordKind::Calibration)
        .find_map(|r| {
            let (abc, scale) = r.detail.camera()?;
            abc.iter()
                .chain(scale.iter())
                .all(|v| v.is_finite())
                .then_some(CameraBase {
                    abc_deg: abc,
                    scale_mm_per_px: scale,
                })
        })
}

/// The reference pose of the newest calibration in the history that has one (the flange
/// pose where its tip was centred): where a check starts, with that calibration's camera.
pub fn latest_reference(records: &[ToolRecord]) -> Option<KukaFrame> {
    records
        .iter()
        .rev()
        .filter(|r| r.kind == RecordKind::Calibration)
        .find_map(|r| r.reference.filter(KukaFrame::is_finite))
}

/// "2026-12-17 17:24:33" (UTC) for a Unix time in microseconds.
pub fn utc_text(t_us: i64) -> String {
    let secs = t_us.div_euclid(1_000_000);
    let days = secs.div_euclid(86_400);
    let tod = secs.rem_euclid(86_400);
    // Days since 1970-01-01 to a civil date (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}",
        tod / 3600,
        (tod / 60) % 60,
        tod % 60
    )
}

fn kind_word(k: RecordKind) -> &'static str {
    match k {
        RecordKind::Calibration => "calibration",
        RecordKind::Check => "check",
        RecordKind::Write => "write",
    }
}

fn opt(v: Option<f64>, decimals: usize) -> String {
    v.filter(|v| v.is_finite())
        .map(|v| format!("{v:.decimals$}"))
        .unwrap_or_default()
}

fn frame_cells(f: Option<&KukaFrame>) -> [String; 6] {
    match f {
        Some(f) => [f.x, f.y, f.z, f.a, f.b, f.c].map(|v| format!("{v:.3}")),
        None => Default::default(),
    }
}

/// The history table's columns.
pub const HISTORY_COLUMNS: [&str; 14] = [
    "time (UTC)",
    "kind",
    "X [mm]",
    "Y [mm]",
    "Z [mm]",
    "A [deg]",
    "B [deg]",
    "C [deg]",
    "95% bound [mm]",
    "residual / deviation [mm]",
    "moves",
    "outcome",
    "old value (X, Y, Z, A, B, C)",
    "light (camera, levels)",
];

/// One history row as the table's cells.
pub fn history_cells(r: &ToolRecord) -> [String; 14] {
    let [x, y, z, a, b, c] = frame_cells(r.frame.as_ref());
    let old = r
        .old
        .map(|o| {
            format!(
                "{:.3}, {:.3}, {:.3}, {:.3}, {:.3}, {:.3}",
                o.x, o.y, o.z, o.a, o.b, o.c
            )
        })
        .unwrap_or_default();
    [
        utc_text(r.t_us),
        kind_word(r.kind).into(),
        x,
        y,
        z,
        a,
        b,
        c,
        opt(r.bound95_mm, 4),
        opt(r.residual_mm, 4),
        r.moves.map(|m| m.to_string()).unwrap_or_default(),
        r.outcome.word(),
        old,
        r.light
            .as_ref()
            .map(tcpcal_protocol::image::LightSummary::words)
            .unwrap_or_default(),
    ]
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The history rows as CSV (one header line, then one line per row, UTC times).
pub fn csv(rows: &[&ToolRecord]) -> String {
    let mut out = String::from(
        "time_utc,kind,tool,x_mm,y_mm,z_mm,a_deg,b_deg,c_deg,bound95_mm,residual_mm,moves,outcome,old_x_mm,old_y_mm,old_z_mm,old_a_deg,old_b_deg,old_c_deg,software,session,exposure_us,gain,gamma,saturated_pct,tool_level,background_level\n",
    );
    for r in rows {
        let mut cells: Vec<String> = vec![
            utc_text(r.t_us),
            kind_word(r.kind).into(),
            r.n.map(|n| n.to_string()).unwrap_or_default(),
        ];
        cells.extend(frame_cells(r.frame.as_ref()));
        cells.push(opt(r.bound95_mm, 6));
        cells.push(opt(r.residual_mm, 6));
        cells.push(r.moves.map(|m| m.to_string()).unwrap_or_default());
        cells.push(r.outcome.word());
        cells.extend(frame_cells(r.old.as_ref()));
        cells.push(r.software.clone());
        cells.push(r.session.clone().unwrap_or_default());
        cells.extend(light_cells(r.light.as_ref()));
        let line: Vec<String> = cells.iter().map(|c| csv_field(c)).collect();
        out.push_str(&line.join(","));
        out.push('\n');
    }
    out
}

/// The CSV's light columns: the camera's exposure, gain and gamma and the image's levels
/// at the backlight check before the run, empty where not known (a write has none).
fn light_cells(light: Option<&tcpcal_protocol::image::LightSummary>) -> [String; 6] {
    let Some(l) = light else {
        return Default::default();
    };
    [
        opt(l.exposure_us, 1),
        opt(l.gain, 3),
        opt(l.gamma, 3),
        format!("{:.2}", 100.0 * l.saturated_share),
        l.tool_level.map(|t| t.to_string()).unwrap_or_default(),
        l.background_level.to_string(),
    ]
}

/// A tool of the library from the edit form; says what is wrong when it cannot be saved.
pub fn tool_from_form(
    n: f64,
    name: &str,
    tip: &str,
    tolerance_mm: f64,
    notes: &str,
) -> Result<ToolInfo, String> {
    if !(n.is_finite() && n.fract() == 0.0 && (1.0..=16.0).contains(&n)) {
        return Err("the tool number must be a controller slot 1..16".into());
    }
    if name.trim().is_empty() {
        return Err("give the tool a name".into());
    }
    if !(tolerance_mm.is_finite() && tolerance_mm > 0.0) {
        return Err("the check tolerance must be a positive number of mm".into());
    }
    Ok(ToolInfo {
        n: n as u8,
        name: name.trim().to_string(),
        tip: tip.trim().to_string(),
        tolerance_mm,
        notes: notes.trim().to_string(),
    })
}

/// What the page knows besides [`Tools`] when it shows the production buttons.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Context {
    /// This page is the operator's.
    pub operator: bool,
    /// Connected to a bridge (tool slots exist only there, not in the demo).
    pub bridge: bool,
    /// A calibration or a check runs.
    pub running: bool,
    /// This page shows a calibration result.
    pub has_result: bool,
    /// The tool number of the result panel.
    pub n: u8,
}

/// A production button: shown, enabled, label.
#[derive(Debug, Clone, PartialEq)]
pub struct ToolButton {
    /// Shown at all.
    pub visible: bool,
    /// Can be pressed.
    pub enabled: bool,
    /// What it says.
    pub label: String,
}

fn button(visible: bool, enabled: bool, label: String) -> ToolButton {
    ToolButton {
        visible,
        enabled: visible && enabled,
        label,
    }
}

/// The production buttons; every one is enabled only on the operator's page, connected to
/// a bridge, with no run going on and no tool request outstanding.
#[derive(Debug, Clone, PartialEq)]
pub struct ToolButtons {
    /// "Write to tool n" (the result).
    pub write: ToolButton,
    /// "Check tool n".
    pub check: ToolButton,
    /// "Restore previous".
    pub restore: ToolButton,
    /// "Write" in the confirmation.
    pub confirm: ToolButton,
    /// "Cancel" in the confirmation.
    pub cancel: ToolButton,
    /// "Write the corrected TCP to tool n" after a failed check.
    pub correct: ToolButton,
    /// "Save tool" of the library form.
    pub save: ToolButton,
}

impl Tools {
    /// No library yet, nothing asked.
    pub fn new() -> Self {
        Self {
            tools: Vec::new(),
            records: Vec::new(),
            store_error: None,
            write: WriteFlow::Idle,
            restorable: None,
            check_read: None,
            last_check: None,
            check_note: None,
            correction_written: false,
            next_id: TOOL_ID_BASE,
        }
    }

    fn id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }

    /// Slot `n`'s tool of the library, when it has one.
    pub fn tool(&self, n: u8) -> Option<&ToolInfo> {
        self.tools.iter().find(|t| t.n == n)
    }

    /// The tolerance of slot `n`'s checks, mm (the library's, or the default).
    pub fn tolerance_mm(&self, n: u8) -> f64 {
        self.tool(n)
            .map(|t| t.tolerance_mm)
            .filter(|t| t.is_finite() && *t > 0.0)
            .unwrap_or(DEFAULT_TOLERANCE_MM)
    }

    /// True while a read or a write is outstanding (no second one is started).
    pub fn busy(&self) -> bool {
        matches!(
            self.write,
            WriteFlow::Reading { .. } | WriteFlow::Writing { .. }
        ) || self.check_read.is_some()
    }

    /// Starts writing `new` into slot `n`: the slot is read first. Returns the request.
    pub fn begin_write(&mut self, n: u8, new: KukaFrame, why: WhyWrite) -> Option<ClientMessage> {
        if self.busy() {
            return None;
        }
        let id = self.id();
        self.write = WriteFlow::Reading { id, n, new, why };
        Some(ClientMessage::ToolRead { id, n })
    }

    /// "Restore previous": writes back the value the last write replaced.
    pub fn begin_restore(&mut self) -> Option<ClientMessage> {
        let (n, old) = self.restorable?;
        self.begin_write(n, old, WhyWrite::Restore)
    }

    /// Starts a check of slot `n`: its stored TCP is read from the controller first.
    pub fn begin_check_read(&mut self, n: u8) -> Option<ClientMessage> {
        if self.busy() {
            return None;
        }
        let id = self.id();
        self.check_read = Some((id, n));
        self.check_note = Some(format!("reading $TOOL_DATA[{n}] for the check..."));
        Some(ClientMessage::ToolRead { id, n })
    }

    /// A slot's value arrived. Returns what the read was for when it was this page's.
    pub fn on_tool_data(
        &mut self,
        id: u64,
        frame: Option<KukaFrame>,
        message: &str,
    ) -> Option<ReadFor> {
        if let WriteFlow::Reading {
            id: want,
            n,
            new,
            why,
        } = self.write
            && want == id
        {
            self.write = match frame {
                Some(old) if old.is_finite() => WriteFlow::Confirm { n, old, new, why },
                _ => WriteFlow::Failed {
                    message: format!(
                        "$TOOL_DATA[{n}] could not be read, so nothing is written: {message}"
                    ),
                },
            };
            return Some(ReadFor::Write);
        }
        if let Some((want, n)) = self.check_read
            && want == id
        {
            self.check_read = None;
            return Some(ReadFor::Check { n });
        }
        None
    }

    /// The operator confirmed: the write request, guarded by the old value shown.
    pub fn confirm(&mut self) -> Option<ClientMessage> {
        let WriteFlow::Confirm { n, old, new, .. } = self.write else {
            return None;
        };
        let id = self.id();
        self.write = WriteFlow::Writing { id, n, old, new };
        Some(ClientMessage::ToolWrite {
            id,
            n,
            frame: new,
            expect_old: old,
        })
    }

    /// The operator cancelled the confirmation: nothing is written.
    pub fn cancel(&mut self) {
        if matches!(self.write, WriteFlow::Confirm { .. }) {
            self.write = WriteFlow::Idle;
        }
    }

    /// A write's outcome arrived (any page's: an observer sees the operator's).
    #[allow(clippy::too_many_arguments)]
    pub fn on_written(&mut self, report: &ToolWriteReport) {
        let ToolWriteReport {
            id,
            n,
            outcome,
            old,
            written,
            read_back,
            ref message,
        } = *report;
        let ours = matches!(self.write, WriteFlow::Writing { id: want, .. } if want == id);
        let watching = !matches!(
            self.write,
            WriteFlow::Reading { .. } | WriteFlow::Confirm { .. } | WriteFlow::Writing { .. }
        );
        if !(ours || watching) {
            return;
        }
        if outcome == ToolWriteOutcome::Written
            && let Some(old) = old
        {
            self.restorable = Some((n, old));
        }
        if outcome == ToolWriteOutcome::Written
            && self
                .last_check
                .as_ref()
                .is_some_and(|c| c.n == n && same_frame(&c.corrected(), &written))
        {
            self.correction_written = true;
        }
        self.write = WriteFlow::Done {
            n,
            outcome,
            old,
            written,
            read_back,
            message: message.clone(),
        };
    }

    /// The bridge refused a request of this page (`message` says why): a read or a write
    /// waiting for its answer ends (nothing was written).
    pub fn on_refused(&mut self, message: &str) {
        if matches!(
            self.write,
            WriteFlow::Reading { .. } | WriteFlow::Writing { .. }
        ) {
            self.write = WriteFlow::Failed {
                message: format!("refused by the bridge, nothing written: {message}"),
            };
        }
        if self.check_read.take().is_some() {
            self.check_note = Some(format!("the check did not start: {message}"));
        }
    }

    /// The production buttons for `ctx`.
    pub fn buttons(&self, ctx: &Context) -> ToolButtons {
        let free = ctx.operator && ctx.bridge && !ctx.running && !self.busy();
        let n = ctx.n;
        let confirming = matches!(self.write, WriteFlow::Confirm { .. });
        let restore = self.restorable.map(|(rn, _)| rn);
        let correct = self
            .last_check
            .as_ref()
            .filter(|c| !c.result.passed && !self.correction_written)
            .map(|c| c.n);
        ToolButtons {
            write: button(
                true,
                free && ctx.has_result && !confirming,
                format!("Write to tool {n}"),
            ),
            check: button(true, free && !confirming, format!("Check tool {n}")),
            restore: button(
                restore.is_some(),
                free && !confirming,
                format!("Restore previous value of tool {}", restore.unwrap_or(n)),
            ),
            confirm: button(confirming, ctx.operator && ctx.bridge, "Write".into()),
            cancel: button(confirming, ctx.operator, "Cancel".into()),
            correct: button(
                correct.is_some(),
                free && !confirming,
                format!("Write the corrected TCP to tool {}", correct.unwrap_or(n)),
            ),
            save: button(true, ctx.operator && ctx.bridge, "Save tool".into()),
        }
    }

    /// The stored TCP to check slot `n` against: the slot as read (`read`), else the
    /// history's last written value.
    pub fn stored_tcp(&self, n: u8, read: Option<KukaFrame>) -> Option<KukaFrame> {
        read.filter(KukaFrame::is_finite)
            .or_else(|| latest_written(&self.records, n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tcpcal_procedure::testing::calibration_result;

    fn rec(id: i64, kind: RecordKind, n: Option<u8>, f: KukaFrame, outcome: &str) -> ToolRecord {
        let outcome = RecordOutcome::from_word(outcome).unwrap_or_else(|| panic!("{outcome}"));
        let detail = match kind {
            RecordKind::Calibration => {
                tcpcal_protocol::RecordDetail::Calibration(Box::new(calibration_result(f)))
            }
            _ => tcpcal_protocol::RecordDetail::default(),
        };
        ToolRecord {
            id,
            t_us: id * 1_000_000,
            kind,
            n,
            frame: Some(f),
            bound95_mm: Some(0.01),
            residual_mm: Some(0.004),
            moves: Some(40),
            outcome,
            old: None,
            reference: None,
            software: "0.1.0".into(),
            session: None,
            detail,
            light: None,
        }
    }

    const TCP: KukaFrame = KukaFrame::new(4.11, -21.95, 187.58, 0.0, 6.7, 1.3);

    #[test]
    fn a_write_reads_the_slot_shows_old_and_new_then_writes_guarded_by_the_old_value() {
        let mut t = Tools::new();
        let Some(ClientMessage::ToolRead { id, n: 1 }) =
            t.begin_write(1, TCP, WhyWrite::Calibration)
        else {
            panic!("no read")
        };
        assert!(t.busy());
        assert!(t.begin_write(2, TCP, WhyWrite::Calibration).is_none());
        // Another page's read is not ours.
        assert_eq!(t.on_tool_data(id + 100, None, "x"), None);
        let old = KukaFrame::identity();
        assert_eq!(t.on_tool_data(id, Some(old), "read"), Some(ReadFor::Write));
        assert!(matches!(t.write, WriteFlow::Confirm { n: 1, .. }));
        let Some(ClientMessage::ToolWrite {
            id: wid,
            n: 1,
            frame,
            expect_old,
        }) = t.confirm()
        else {
            panic!("no write")
        };
        assert_eq!((frame, expect_old), (TCP, old));
        t.on_written(&ToolWriteReport {
            id: wid,
            n: 1,
            outcome: ToolWriteOutcome::Written,
            old: Some(old),
            written: TCP,
            read_back: Some(TCP),
            message: "ok".into(),
        });
        assert!(matches!(
            t.write,
            WriteFlow::Done {
                outcome: ToolWriteOutcome::Written,
                ..
            }
        ));
        // Restore writes the old value back through the same read and confirmation.
        let Some(ClientMessage::ToolRead { id: rid, n: 1 }) = t.begin_restore() else {
            panic!("no restore read")
        };
        t.on_tool_data(rid, Some(TCP), "read");
        assert!(matches!(
            t.write,
            WriteFlow::Confirm { old, new, why: WhyWrite::Restore, .. } if old == TCP && new == KukaFrame::identity()
        ));
        t.cancel();
        assert_eq!(t.write, WriteFlow::Idle);
    }

    #[test]
    fn a_written_correction_is_offered_no_more() {
        let mut t = Tools::new();
        let check = CheckEvent {
            n: 1,
            stored: TCP,
            result: tcpcal_procedure::testing::check_result(TCP, [0.2, -0.2, 0.1]),
        };
        let corrected = check.corrected();
        t.last_check = Some(check);
        let ctx = Context {
            operator: true,
            bridge: true,
            running: false,
            has_result: false,
            n: 1,
        };
        assert!(t.buttons(&ctx).correct.enabled);
        let Some(ClientMessage::ToolRead { id, .. }) =
            t.begin_write(1, corrected, WhyWrite::Correction)
        else {
            panic!("no read")
        };
        t.on_tool_data(id, Some(TCP), "read");
        let Some(ClientMessage::ToolWrite { id, .. }) = t.confirm() else {
            panic!("no write")
        };
        t.on_written(&ToolWriteReport {
            id,
            n: 1,
            outcome: ToolWriteOutcome::Written,
            old: Some(TCP),
            written: corrected,
            read_back: Some(corrected),
            message: "ok".into(),
        });
        assert!(t.correction_written);
        assert!(!t.buttons(&ctx).correct.visible);
        assert!(t.buttons(&ctx).restore.visible, "and it can be undone");
    }

    #[test]
    fn an_unreadable_slot_or_a_refusal_writes_nothing() {
        let mut t = Tools::new();
        let Some(ClientMessage::ToolRead { id, .. }) = t.begin_write(3, TCP, WhyWrite::Correction)
        else {
            panic!()
        };
        t.on_tool_data(id, None, "not a FRAME");
        assert!(
            matches!(&t.write, WriteFlow::Failed { message } if message.contains("nothing is written"))
        );
        assert!(t.confirm().is_none());
        t.begin_write(3, TCP, WhyWrite::Correction);
        t.on_refused("a move is executing");
        assert!(!t.busy());
        assert!(matches!(&t.write, WriteFlow::Failed { message } if message.contains("move")));
    }

    #[test]
    fn old_and_new_side_by_side_with_wrapped_angle_differences() {
        let old = KukaFrame::new(1.0, 2.0, 3.0, 179.0, 0.0, -179.5);
        let new = KukaFrame::new(1.5, 2.0, 2.0, -179.0, 0.0, 179.5);
        let rows = diff_rows(&old, &new);
        assert_eq!(rows[0], ("X", 1.0, 1.5, 0.5, "mm"));
        assert_eq!(rows[2].3, -1.0);
        assert!((rows[3].3 - 2.0).abs() < 1e-9, "{:?}", rows[3]);
        assert!((rows[5].3 + 1.0).abs() < 1e-9, "{:?}", rows[5]);
    }

    #[test]
    fn a_calibration_written_to_a_slot_is_in_its_history_with_checks_and_writes() {
        let bent = KukaFrame::new(4.41, -21.95, 187.58, 0.0, 6.7, 1.3);
        let other = KukaFrame::new(9.0, 0.0, 100.0, 0.0, 0.0, 0.0);
        let mut written = rec(2, RecordKind::Write, Some(1), TCP, "written");
        written.old = Some(KukaFrame::identity());
        // The controller stores 32-bit REALs: the written value differs in the 4th decimal.
        written.frame = Some(KukaFrame::new(4.1101, -21.9499, 187.58, 0.0, 6.7, 1.3));
        let records = vec![
            rec(1, RecordKind::Calibration, None, TCP, "calibrated"),
            written,
            rec(3, RecordKind::Check, Some(1), TCP, "passed"),
            rec(4, RecordKind::Check, Some(1), bent, "failed"),
            rec(5, RecordKind::Calibration, None, other, "calibrated"),
            rec(6, RecordKind::Write, Some(2), other, "written"),
        ];
        let h: Vec<i64> = history(&records, 1).iter().map(|r| r.id).collect();
        assert_eq!(h, vec![1, 2, 3, 4]);
        let d = drift(&records, 1);
        assert_eq!(d.len(), 3);
        assert!((d[2].values[0] - 4.41).abs() < 1e-12);
        assert!((d[0].values[3] - tool_axis_angle_deg(&TCP)).abs() < 1e-12);
        assert_eq!(
            latest_written(&records, 1).map(|f| f.x),
            Some(4.1101),
            "the slot holds what was written"
        );
        assert_eq!(latest_written(&records, 5), None);
        let cam = latest_camera(&records).unwrap_or_else(|| panic!("no camera"));
        assert_eq!(cam.abc_deg, [0.0, 0.0, -90.0]);
        let t = Tools {
            records,
            ..Tools::new()
        };
        assert_eq!(t.stored_tcp(2, None), Some(other));
        assert_eq!(t.stored_tcp(2, Some(TCP)), Some(TCP));
        assert_eq!(t.tolerance_mm(1), DEFAULT_TOLERANCE_MM);
    }

    /// Checks of slot 1 whose Z rises 0.02 mm a week after the write: the band is around
    /// the written value, the limits come from the checks, the forecast says when it leaves.
    #[test]
    fn the_drift_overlay_has_the_band_the_limits_and_the_forecast() {
        const DAY: i64 = 86_400_000_000;
        let mut written = rec(1, RecordKind::Write, Some(1), TCP, "written");
        written.t_us = 0;
        let mut records = vec![written];
        for i in 0..10 {
            let dz = 0.02 / 7.0 * i as f64;
            let mut r = rec(
                2 + i,
                RecordKind::Check,
                Some(1),
                KukaFrame::new(TCP.x, TCP.y, TCP.z + dz, TCP.a, TCP.b, TCP.c),
                "passed",
            );
            r.t_us = i * DAY;
            r.detail = tcpcal_protocol::RecordDetail::Check(tcpcal_protocol::tools::CheckDetail {
                stored: TCP,
                deviation_mm: [0.0, 0.0, dz],
                tolerance_mm: 0.1,
                residual_rms_px: 0.1,
                images: 8,
            });
            records.push(r);
        }
        let o = drift_overlay(&records, 1, 0.1, 9 * DAY);
        assert_eq!(o.reference, Some([TCP.x, TCP.y, TCP.z]));
        let (lo, mean, hi) = o.limits[2].unwrap_or_else(|| panic!("Z limits"));
        assert!(lo < mean && mean < hi && (mean - (TCP.z + 0.02 / 7.0 * 4.5)).abs() < 1e-9);
        assert_eq!(o.forecast.axis, Some(2));
        // 0.0257 mm at day 9, 0.0743 to go at 0.02/7 a day: 26 days.
        let days = o.forecast.days_to_tolerance.unwrap_or(f64::NAN);
        assert!((days - 26.0).abs() < 1e-6, "{days}");
        assert!(o.out_of_control, "ten rising checks break the trend rule");
        assert!(
            o.text().starts_with(
                "Z drifts +0.020 mm per week: outside the 0.100 mm tolerance in about 26 days"
            ),
            "{}",
            o.text()
        );
        // Another slot: nothing to say.
        let none = drift_overlay(&records, 2, 0.1, 9 * DAY);
        assert_eq!((none.reference, none.forecast.axis), (None, None));
    }

    /// A check starts at the reference pose of the newest calibration that has one; an
    /// older history (schema 1) has none and the check centres the tip instead.
    #[test]
    fn the_reference_pose_comes_from_the_newest_calibration_that_has_one() {
        let pose = KukaFrame::new(650.0, -240.9, 450.0, 0.0, 90.0, 0.0);
        let mut old = rec(1, RecordKind::Calibration, None, TCP, "calibrated");
        old.reference = Some(pose);
        let newer = rec(2, RecordKind::Calibration, None, TCP, "calibrated");
        let mut check = rec(3, RecordKind::Check, Some(1), TCP, "passed");
        check.reference = Some(KukaFrame::identity());
        assert_eq!(latest_reference(&[old.clone(), newer.clone()]), Some(pose));
        assert_eq!(latest_reference(&[old.clone(), check]), Some(pose));
        assert_eq!(latest_reference(&[newer]), None);
        let mut nan = rec(4, RecordKind::Calibration, None, TCP, "calibrated");
        nan.reference = Some(KukaFrame::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0));
        assert_eq!(latest_reference(&[old, nan]), Some(pose));
    }

    #[test]
    fn tool_axis_angle_of_a_straight_tool_is_zero_and_of_a_tilted_one_its_tilt() {
        assert!(tool_axis_angle_deg(&KukaFrame::identity()).abs() < 1e-9);
        let tilted = KukaFrame::new(0.0, 0.0, 100.0, 0.0, 30.0, 0.0);
        assert!((tool_axis_angle_deg(&tilted) - 30.0).abs() < 1e-9);
    }

    #[test]
    fn times_print_in_utc_and_csv_quotes_what_needs_it() {
        assert_eq!(utc_text(0), "1970-01-01 00:00:00");
        // 2026-12-17 17:24:33 UTC.
        assert_eq!(utc_text(1_797_528_273_000_000), "2026-12-17 17:24:33");
        assert_eq!(utc_text(951_782_400_000_000), "2000-02-29 00:00:00");
        let mut r = rec(1, RecordKind::Write, Some(1), TCP, "written");
        r.old = Some(KukaFrame::identity());
        r.session = Some("logs/a,b".into());
        let text = csv(&[&r]);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(
            lines[0].split(',').count(),
            lines[1].split(',').count() - 1,
            "one quoted comma"
        );
        assert!(lines[1].starts_with("1970-01-01 00:00:01,write,1,4.110,-21.950,187.580,"));
        assert!(
            lines[1].ends_with(",0.1.0,\"logs/a,b\",,,,,,"),
            "a write has no light: {}",
            lines[1]
        );
        let cells = history_cells(&r);
        assert_eq!(cells[11], "written");
        assert!(cells[12].starts_with("0.000, 0.000, 0.000"));
        assert_eq!(cells[13], "", "a write has no light");
        r.light = Some(tcpcal_protocol::image::LightSummary::example());
        assert_eq!(
            history_cells(&r)[13],
            "exposure 2793 us, gain 0.0 · background 214, tool 25, 0.0 % saturated"
        );
        let lit = csv(&[&r]);
        let lit: Vec<&str> = lit.lines().collect();
        assert!(
            lit[1].ends_with(",\"logs/a,b\",2793.0,0.000,,0.00,25,214"),
            "the light's columns: {}",
            lit[1]
        );
        assert_eq!(lit[0].split(',').count(), lit[1].split(',').count() - 1);
    }

    #[test]
    fn only_the_operator_with_nothing_going_on_gets_enabled_buttons() {
        let mut t = Tools::new();
        let ctx = Context {
            operator: true,
            bridge: true,
            running: false,
            has_result: true,
            n: 1,
        };
        let b = t.buttons(&ctx);
        assert!(b.write.enabled && b.check.enabled && b.save.enabled);
        assert_eq!(b.write.label, "Write to tool 1");
        assert!(!b.restore.visible && !b.confirm.visible && !b.correct.visible);
        let observer = t.buttons(&Context {
            operator: false,
            ..ctx
        });
        assert!(!observer.write.enabled && !observer.check.enabled && !observer.save.enabled);
        assert!(
            observer.write.visible,
            "observers see the buttons, disabled"
        );
        let running = t.buttons(&Context {
            running: true,
            ..ctx
        });
        assert!(!running.write.enabled && !running.check.enabled);
        t.begin_write(1, TCP, WhyWrite::Calibration);
        assert!(!t.buttons(&ctx).write.enabled, "one request at a time");
    }

    #[test]
    fn the_tool_form_is_checked_before_it_is_saved() {
        assert!(tool_from_form(1.0, "cone 30", "cone", 0.1, "").is_ok());
        assert!(tool_from_form(0.0, "x", "", 0.1, "").is_err());
        assert!(tool_from_form(1.5, "x", "", 0.1, "").is_err());
        assert!(tool_from_form(2.0, "  ", "", 0.1, "").is_err());
        assert!(tool_from_form(2.0, "x", "", 0.0, "").is_err());
        assert!(tool_from_form(2.0, "x", "", f64::NAN, "").is_err());
    }
}
