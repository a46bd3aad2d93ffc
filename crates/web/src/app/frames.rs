//! The camera frames as the page receives and analyses them: the newest one waiting, the
//! newest one analysed with its detection and its [`FrameStamp`] (what the runner's
//! freshness rule reads), the frame rate, and the bridge-to-page clock offset.

use std::collections::VecDeque;

use tcpcal_vision::{Detection, GrayImage};

use crate::runner::FrameStamp;

/// Frames used for the frame-rate estimate.
const FPS_WINDOW: usize = 30;

/// The frames of the live view (see the module doc).
#[derive(Debug, Default)]
pub struct Frames {
    /// The newest frame not yet analysed, with where it came from (its `analysed_ms` is
    /// set once it is analysed).
    pending: Option<(GrayImage, FrameStamp)>,
    /// The newest analysed frame with its detection.
    pub last: Option<(GrayImage, Result<Detection, String>)>,
    /// Where the newest analysed frame came from and when it was analysed.
    pub stamp: FrameStamp,
    /// Source id of the newest frame received (analysed or not).
    pub received_id: u64,
    /// Arrival times of the latest frames, ms since page load.
    times: VecDeque<f64>,
    /// Smallest (receipt time - capture stamp) seen, ms: the bridge-to-page clock offset
    /// plus the shortest delivery time.
    clock_offset_ms: Option<f64>,
}

impl Frames {
    fn arrived(&mut self, now_ms: f64) {
        self.times.push_back(now_ms);
        while self.times.len() > FPS_WINDOW {
            self.times.pop_front();
        }
    }

    /// A frame from the bridge: its source id and the bridge's stamp (us, its clock),
    /// received at `now_ms`; its capture time on the page's clock is estimated from the
    /// smallest offset seen.
    pub fn received(&mut self, frame: GrayImage, id: u64, stamp_us: u64, now_ms: f64) {
        self.received_id = self.received_id.max(id);
        let stamp_ms = stamp_us as f64 / 1000.0;
        let offset = self
            .clock_offset_ms
            .map_or(now_ms - stamp_ms, |o| o.min(now_ms - stamp_ms));
        self.clock_offset_ms = Some(offset);
        let stamp = FrameStamp {
            analysed_ms: 0.0,
            id,
            captured_ms: stamp_ms + offset,
            stamp_us: Some(stamp_us),
        };
        self.pending = Some((frame, stamp));
        self.arrived(now_ms);
    }

    /// A frame of the in-page twin, rendered at `now_ms`: numbered after the last one.
    pub fn rendered(&mut self, frame: GrayImage, now_ms: f64) {
        self.arrived(now_ms);
        self.received_id += 1;
        let stamp = FrameStamp {
            analysed_ms: 0.0,
            id: self.received_id,
            captured_ms: now_ms,
            stamp_us: None,
        };
        self.pending = Some((frame, stamp));
    }

    /// True while a received frame waits to be analysed.
    pub fn has_pending(&self) -> bool {
        self.pending.is_some()
    }

    /// The waiting frame, to analyse; its stamp becomes the analysed frame's.
    pub fn take_pending(&mut self) -> Option<GrayImage> {
        let (frame, stamp) = self.pending.take()?;
        self.stamp = FrameStamp {
            analysed_ms: self.stamp.analysed_ms,
            ..stamp
        };
        Some(frame)
    }

    /// `frame` was analysed at `now_ms` with `result`: the newest analysed frame.
    pub fn analysed(&mut self, frame: GrayImage, result: Result<Detection, String>, now_ms: f64) {
        self.last = Some((frame, result));
        self.stamp.analysed_ms = now_ms;
    }

    /// Forgets the waiting and the analysed frame (another cell is shown).
    pub fn clear(&mut self) {
        self.pending = None;
        self.last = None;
    }

    /// Frames per second over the latest arrivals (0 before two).
    pub fn fps(&self) -> f64 {
        match (self.times.front(), self.times.back()) {
            (Some(a), Some(b)) if b > a && self.times.len() > 1 => {
                (self.times.len() - 1) as f64 * 1000.0 / (b - a)
            }
            _ => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image() -> GrayImage {
        GrayImage::new(2, 2, vec![0; 4]).expect("2 x 2")
    }

    #[test]
    fn a_bridge_frame_is_stamped_on_the_page_clock_by_the_smallest_offset() {
        let mut f = Frames::default();
        f.received(image(), 7, 1_000_000, 5_000.0);
        // A later frame delivered faster: the offset shrinks to its 3990 ms.
        f.received(image(), 8, 2_000_000, 5_990.0);
        assert!(f.has_pending());
        assert_eq!(f.received_id, 8);
        assert!(f.take_pending().is_some());
        assert!(!f.has_pending());
        assert_eq!(f.stamp.id, 8);
        assert_eq!(f.stamp.stamp_us, Some(2_000_000));
        assert!((f.stamp.captured_ms - 5_990.0).abs() < 1e-9);
        f.analysed(image(), Err("no tip".into()), 6_000.0);
        assert_eq!(f.stamp.analysed_ms, 6_000.0);
        assert!((f.fps() - 1000.0 / 990.0).abs() < 1e-9);
    }

    #[test]
    fn twin_frames_are_numbered_in_order_and_clear_forgets_them() {
        let mut f = Frames::default();
        f.rendered(image(), 10.0);
        f.rendered(image(), 20.0);
        assert_eq!(f.received_id, 2);
        assert!(f.take_pending().is_some());
        assert_eq!((f.stamp.id, f.stamp.stamp_us), (2, None));
        assert_eq!(f.stamp.captured_ms, 20.0);
        f.analysed(image(), Err("no tip".into()), 30.0);
        f.rendered(image(), 40.0);
        f.clear();
        assert!(!f.has_pending() && f.last.is_none());
        // The analysed stamp stays until the next frame is analysed.
        assert_eq!(f.stamp.analysed_ms, 30.0);
    }
}
