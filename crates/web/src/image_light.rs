//! The Image readiness light (issue 28), beside Bridge, Robot and Camera: green when the
//! live image is good for measuring, red with a plain-words reason when its light is wrong
//! (saturated, dim, too little contrast), amber while no tool is in view; and the last
//! backlight check's report in words.

use tcpcal_protocol::image::{BacklightReport, ImageReadiness, ImageStats, LightVerdict};
use tcpcal_vision::GrayImage;
use web_sys::Document;

use crate::dom::{by_id, set_text};
use crate::histogram;

/// The light's CSS class (`ok`, `wait`, `bad`) and its words for an image's readiness.
pub fn light_of(readiness: &ImageReadiness) -> (&'static str, String) {
    let class = if readiness.is_ready() {
        "ok"
    } else if readiness.is_bad_light() {
        "bad"
    } else {
        "wait"
    };
    (class, readiness.words())
}

/// Shows the histogram and the Image light of a live frame; its statistics.
pub fn show_frame(doc: &Document, frame: &GrayImage) -> ImageStats {
    let (hist, stats) = histogram::of_frame(frame);
    if let Some(canvas) = by_id::<web_sys::HtmlCanvasElement>(doc, "histogram") {
        histogram::draw(&canvas, &hist, &stats);
    }
    set_text(doc, "histogram-caption", &histogram::caption(&stats));
    let (class, words) = light_of(&stats.readiness());
    if let Some(li) = doc.get_element_by_id("light-image") {
        li.set_class_name(&format!("light {class}"));
        if let Some(why) = li.query_selector(".why").ok().flatten() {
            why.set_text_content(Some(&words));
        }
    }
    stats
}

/// The report in one paragraph for the live panel: the verdict, the settings left, the
/// levels and what to change.
pub fn report_words(report: &BacklightReport) -> String {
    let mut text = report.summary();
    if !report.lacks.is_empty() && !report.after.features.is_empty() {
        let names: Vec<&str> = report.lacks.iter().map(|f| f.genicam_name()).collect();
        text.push_str(&format!("; the camera lacks {}", names.join(", ")));
    }
    if let LightVerdict::Unmeasurable { reason } = &report.verdict {
        text.push_str(&format!(". Cannot measure: {reason}"));
    }
    for a in &report.advice {
        text.push_str(&format!(". {a}"));
    }
    text
}

/// Shows a backlight check's report under the histogram.
pub fn show_report(doc: &Document, report: &BacklightReport) {
    set_text(doc, "light-report", &report_words(report));
    if let Some(el) = doc.get_element_by_id("light-report") {
        let class = match report.verdict {
            LightVerdict::Ready => "light-report ok",
            LightVerdict::Advised => "light-report advised",
            LightVerdict::Unmeasurable { .. } => "light-report bad",
        };
        el.set_class_name(class);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_light_is_green_on_a_good_image_and_red_with_the_reason_when_saturated() {
        let good = ImageStats::of_pixels(&[[30u8; 200], [220u8; 200]].concat());
        assert_eq!(light_of(&good.readiness()).0, "ok");
        let over = ImageStats::of_pixels(&[[30u8; 200], [255u8; 200]].concat());
        let (class, words) = light_of(&over.readiness());
        assert_eq!(class, "bad");
        assert_eq!(
            words,
            "background saturated on 50 % of the image: lower the exposure or the backlight"
        );
        let empty = ImageStats::of_pixels(&[220u8; 400]);
        assert_eq!(light_of(&empty.readiness()).0, "wait");
    }
}
