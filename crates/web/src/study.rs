//! Accuracy and precision studies on the in-page twin (thesis 5.2, 5.3): the state of
//! a study, one calibration at a time (the page schedules one per animation frame so it
//! stays responsive), and its plot. It takes the page only to draw.

use nalgebra::Vector3;
use tcpcal_procedure::{Procedure, ProcedureConfig};
use tcpcal_sim::study::cell_config;
use tcpcal_sim::{Driver, StudyKind, run};
use wasm_bindgen::JsCast;

use crate::dom::{self, set_text};

/// Sensor side of the studies' camera, px (the reference camera).
const SENSOR_PX: usize = tcpcal_sim::camera::SENSOR_PX;
/// Seed of the first calibration of a study; run i uses `FIRST_SEED + i`.
const FIRST_SEED: u64 = 1000;

/// A study in progress: how many calibrations, and the TCPs found so far.
#[derive(Debug, Clone, PartialEq)]
pub struct Study {
    accuracy: bool,
    runs: usize,
    done: usize,
    failed: usize,
    results: Vec<Vector3<f64>>,
    truth: Vector3<f64>,
}

impl Study {
    /// A study of `runs` calibrations; accuracy (against the ground truth, random start
    /// offsets) or precision (against the mean, the same start).
    pub fn new(accuracy: bool, runs: usize) -> Self {
        Self {
            accuracy,
            runs,
            done: 0,
            failed: 0,
            results: Vec::new(),
            truth: Vector3::zeros(),
        }
    }

    /// True for an accuracy study.
    pub fn is_accuracy(&self) -> bool {
        self.accuracy
    }

    /// Index of the next calibration.
    pub fn next_index(&self) -> usize {
        self.done + self.failed
    }

    /// True when every calibration has run.
    pub fn is_finished(&self) -> bool {
        self.next_index() >= self.runs
    }

    /// Runs the next calibration and records it; its failure, if any.
    pub fn step(&mut self) -> Result<(), String> {
        let seed = FIRST_SEED + self.next_index() as u64;
        self.record(calibrate_once(seed, self.accuracy))
    }

    /// Records one calibration: the TCP found and the true TCP, or why not.
    pub fn record(
        &mut self,
        result: Result<(Vector3<f64>, Vector3<f64>), String>,
    ) -> Result<(), String> {
        match result {
            Ok((t, truth)) => {
                self.done += 1;
                self.results.push(t);
                self.truth = truth;
                Ok(())
            }
            Err(e) => {
                self.failed += 1;
                Err(e)
            }
        }
    }

    /// The errors the plot shows, mm: TCP minus ground truth (accuracy) or minus the mean
    /// TCP (precision).
    pub fn errors(&self) -> Vec<Vector3<f64>> {
        if self.accuracy {
            self.results.iter().map(|r| r - self.truth).collect()
        } else {
            let n = self.results.len().max(1) as f64;
            let mean = self.results.iter().sum::<Vector3<f64>>() / n;
            self.results.iter().map(|r| r - mean).collect()
        }
    }

    /// Draws the study's plot and summary into the page.
    pub fn draw(&self, doc: &web_sys::Document) {
        let errors = self.errors();
        let title = if self.accuracy {
            "accuracy study: TCP minus ground truth"
        } else {
            "precision study: TCP minus mean TCP"
        };
        // The figures the plot shows, with the same names: the spread is the distance
        // from the mean TCP; an accuracy study also has the error against the truth.
        let spread = tcpcal_calib::PointStatistics::from_points(&errors)
            .map(|s| {
                format!(
                    "; largest distance from the mean {:.4} mm",
                    s.max_distance_mm
                )
            })
            .unwrap_or_default();
        let error = if self.accuracy {
            let max_e = errors
                .iter()
                .map(nalgebra::Matrix::norm)
                .fold(0.0, f64::max);
            format!("; largest error against the true TCP {max_e:.4} mm")
        } else {
            String::new()
        };
        set_text(
            doc,
            "study-text",
            &format!(
                "{title}: {} done, {} failed of {}{error}{spread}",
                self.done, self.failed, self.runs
            ),
        );
        paint(doc, &errors, title);
    }
}

/// Runs one whole calibration against a fresh cell through `tcpcal-sim`'s driver, with
/// the start pose of `tcpcal simulate`'s studies: the TCP found and the true TCP, or why not.
pub fn calibrate_once(seed: u64, accuracy: bool) -> Result<(Vector3<f64>, Vector3<f64>), String> {
    let kind = if accuracy {
        StudyKind::Accuracy
    } else {
        StudyKind::Precision
    };
    let mut twin = Driver::new(cell_config(kind, seed, SENSOR_PX)).map_err(|e| e.to_string())?;
    let mut procedure = Procedure::new(ProcedureConfig::default());
    let report = run(&mut procedure, &mut twin).map_err(|e| e.to_string())?;
    let truth = report.true_tcp_mm;
    report
        .outcome
        .map(|r| (Vector3::new(r.tool.x, r.tool.y, r.tool.z), truth))
        .map_err(|f| f.to_string())
}

/// Draws the study figure for `errors` (mm) into the study canvas.
fn paint(doc: &web_sys::Document, errors: &[Vector3<f64>], title: &str) {
    let Some(canvas) = dom::by_id::<web_sys::HtmlCanvasElement>(doc, "study-canvas") else {
        return;
    };
    let (w, h) = (
        canvas.client_width().max(300) as u32,
        canvas.client_height().max(200) as u32,
    );
    canvas.set_width(w);
    canvas.set_height(h);
    if let Ok(Some(ctx)) = canvas.get_context("2d")
        && let Ok(ctx) = ctx.dyn_into::<web_sys::CanvasRenderingContext2d>()
    {
        crate::plots::draw_study(&ctx, f64::from(w), f64::from(h), errors, title);
    }
}

/// Before any study: the canvas says what it will show and how to get it.
pub fn show_empty(doc: &web_sys::Document) {
    paint(doc, &[], "accuracy and precision studies: none run yet");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_are_against_the_truth_or_the_mean_and_failures_count_as_runs() {
        let truth = Vector3::new(1.0, 2.0, 3.0);
        let mut acc = Study::new(true, 3);
        assert!(acc.record(Ok((Vector3::new(1.5, 2.0, 3.0), truth))).is_ok());
        assert!(acc.record(Err("no tip".into())).is_err());
        assert!(!acc.is_finished());
        assert!(acc.record(Ok((Vector3::new(1.0, 1.0, 3.0), truth))).is_ok());
        assert!(acc.is_finished());
        assert_eq!(
            acc.errors(),
            vec![Vector3::new(0.5, 0.0, 0.0), Vector3::new(0.0, -1.0, 0.0)]
        );
        let mut pre = Study::new(false, 2);
        let _ = pre.record(Ok((Vector3::new(1.0, 0.0, 0.0), truth)));
        let _ = pre.record(Ok((Vector3::new(3.0, 0.0, 0.0), truth)));
        assert_eq!(
            pre.errors(),
            vec![Vector3::new(-1.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0)]
        );
    }
}
