//! The twin camera (renders the twin robot's true pose) and a cheap test pattern.

use std::sync::Arc;
use std::time::Instant;

use tcpcal_geometry::KukaFrame;

use super::{CameraError, CameraSource, Image, pace};
use crate::twin::Twin;

/// Renders the twin's backlit tool from the robot's true flange pose (the cell's next
/// frame, rendered outside the twin's lock). A frame is rendered again only when the pose
/// changed; otherwise the last image is repeated.
pub struct SimCamera {
    twin: Arc<Twin>,
    size: (u32, u32),
    fps: f64,
    next: Instant,
    /// The last render with the pose and scene version it shows (reused while both hold).
    last: Option<(KukaFrame, u64, Vec<u8>)>,
}

impl SimCamera {
    /// The cell camera of `twin` at `fps`.
    pub fn new(twin: Arc<Twin>, fps: f64) -> Self {
        let camera = *twin.lock().camera();
        Self {
            twin,
            size: (camera.width_px as u32, camera.height_px as u32),
            fps,
            next: Instant::now(),
            last: None,
        }
    }
}

impl CameraSource for SimCamera {
    fn describe(&self) -> String {
        "sim".into()
    }
    fn size(&self) -> (u32, u32) {
        self.size
    }
    fn fps(&self) -> f64 {
        self.fps
    }
    fn grab(&mut self) -> Result<Image, CameraError> {
        pace(&mut self.next, self.fps);
        let flange = self.twin.true_flange();
        let scene = self.twin.scene_version();
        let (w, h) = self.size;
        let pixels = match &self.last {
            // The same pose of the same scene (a bent tool is another scene).
            Some((pose, version, px)) if *pose == flange && *version == scene => px.clone(),
            _ => {
                let exposure = self.twin.lock().expose(None);
                let px = exposure.render().into_data();
                self.last = Some((exposure.flange(), scene, px.clone()));
                px
            }
        };
        Ok(Image {
            width: w,
            height: h,
            pixels,
        })
    }
}

/// A moving diagonal gradient: costs almost nothing to make, so benchmarks measure the
/// bridge and not the renderer.
pub struct Pattern {
    width: u32,
    height: u32,
    fps: f64,
    next: Instant,
    frame: u32,
}

impl Pattern {
    /// A pattern of the given size at `fps`.
    pub fn new(width: u32, height: u32, fps: f64) -> Self {
        Self {
            width,
            height,
            fps,
            next: Instant::now(),
            frame: 0,
        }
    }
}

impl CameraSource for Pattern {
    fn describe(&self) -> String {
        format!("pattern:{}x{}", self.width, self.height)
    }
    fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
    fn fps(&self) -> f64 {
        self.fps
    }
    fn grab(&mut self) -> Result<Image, CameraError> {
        pace(&mut self.next, self.fps);
        self.frame = self.frame.wrapping_add(1);
        let (w, h) = (self.width as usize, self.height as usize);
        let mut pixels = vec![0u8; w * h];
        for (y, row) in pixels.chunks_exact_mut(w).enumerate() {
            let base = (y as u32).wrapping_add(self.frame * 4);
            for (x, p) in row.iter_mut().enumerate() {
                *p = (base.wrapping_add(x as u32) & 0xff) as u8;
            }
        }
        Ok(Image {
            width: self.width,
            height: self.height,
            pixels,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bent_tool_is_rendered_again_at_the_same_pose() {
        let twin = Twin::new(1);
        let mut cam = SimCamera::new(twin.clone(), 1000.0);
        let before = cam.grab().map(|i| i.pixels).unwrap_or_default();
        let again = cam.grab().map(|i| i.pixels).unwrap_or_default();
        assert_eq!(before, again, "the same pose of the same scene is reused");
        assert!(twin.bend_tool([0.5, 0.0, 0.0]).is_ok());
        let bent = cam.grab().map(|i| i.pixels).unwrap_or_default();
        assert!(!bent.is_empty());
        assert_ne!(
            before, bent,
            "the cached frame of the unbent tool was served"
        );
    }
}
