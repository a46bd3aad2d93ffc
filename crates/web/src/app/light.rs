//! The page's side of the backlight check (issue 28): the button, the check before a
//! calibration's first move (the run's runner is made only when the report is in, and not
//! at all when the detector says the image cannot be measured), and the reports shown.

use tcpcal_protocol::image::{BacklightReport, CheckPurpose, LightVerdict, ResponseForRun};
use tcpcal_protocol::{ClientMessage, SessionEvent};

use super::App;
use crate::dom::Level;
use crate::runner::Runner;

/// A run (a calibration or a TCP check) waiting for its backlight check.
#[derive(Default)]
pub struct LightGate {
    /// The run to start when the report is in.
    pending: Option<Runner>,
}

impl App {
    /// "Check the light" pressed.
    pub(super) fn light_check_pressed(&mut self) {
        if self.is_demo() {
            self.log(
                Level::Info,
                "the twin in this page has no camera settings: the backlight check runs on a bridge's camera",
            );
            return;
        }
        if !self.is_operator() {
            return;
        }
        if self.send(&ClientMessage::BacklightCheck {
            purpose: CheckPurpose::Button,
        }) {
            crate::dom::set_text(&self.doc, "light-report", "checking the light...");
            self.log(Level::Info, "backlight check asked");
        }
    }

    /// Starts `run` on the bridge after a backlight check: its first move waits for the
    /// report.
    pub(super) fn start_after_light_check(&mut self, run: Runner, purpose: CheckPurpose) {
        if self.send(&ClientMessage::BacklightCheck { purpose }) {
            self.light_gate.pending = Some(run);
            crate::dom::set_text(
                &self.doc,
                "light-report",
                "checking the light before the first move...",
            );
        } else {
            self.runner = Some(run);
        }
    }

    /// A backlight check's report (every page gets every report).
    pub(super) fn on_backlight(&mut self, report: &BacklightReport) {
        crate::image_light::show_report(&self.doc, report);
        self.log(
            Level::Info,
            &format!("backlight check: {}", report.summary()),
        );
        for advice in &report.advice {
            self.log(Level::Warn, &format!("light: {advice}"));
        }
        let Some(run) = self.light_gate.pending.take() else {
            return;
        };
        match &report.verdict {
            LightVerdict::Unmeasurable { reason } => {
                // What is wrong with the light, then what to change: the light's advice
                // (the detector's own advice would be about the tool).
                let words = report.stats.readiness().words();
                let why = match (
                    report.stats.readiness().is_bad_light(),
                    words.split_once(": "),
                ) {
                    (true, Some((what, advice))) => {
                        let detector = reason.split_once(": ").map_or(reason.as_str(), |r| r.0);
                        format!("{what} and the image cannot be measured ({detector}): {advice}")
                    }
                    _ => format!("the image cannot be measured: {reason}"),
                };
                self.publish(SessionEvent::Failed { reason: why });
            }
            _ => {
                let mut run = run;
                self.tell_run_the_response(&mut run, report);
                self.runner = Some(run);
            }
        }
    }

    /// Tells `run` what the check knows of the camera's response (issue 25): the
    /// integrator's where the check used it, else the camera's reported gamma.
    fn tell_run_the_response(&mut self, run: &mut Runner, report: &BacklightReport) {
        let words = match report.response_for_run() {
            ResponseForRun::Told(r) => run
                .tell_camera(r.clone().into())
                .then(|| format!("the detector uses the camera response it was told: {r}")),
            ResponseForRun::Reported(g) => run.set_camera_gamma(Some(g)).then(|| {
                format!("the camera reports gamma {g:.2}: the detector measures the clip only")
            }),
            ResponseForRun::Estimated => None,
        };
        if let Some(words) = words {
            self.log(Level::Info, &words);
        }
    }

    /// The bridge could not run the check (no camera, a camera error): a calibration
    /// waiting for it goes on, the operator warned.
    pub(super) fn on_light_unavailable(&mut self, message: &str) {
        self.log(Level::Warn, &format!("backlight check not run: {message}"));
        if let Some(run) = self.light_gate.pending.take() {
            self.runner = Some(run);
        }
    }

    /// The run ended before its check answered (STOP): nothing starts later.
    pub(super) fn drop_light_gate(&mut self) {
        self.light_gate.pending = None;
    }
}
