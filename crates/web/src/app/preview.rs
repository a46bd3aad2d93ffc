//! The 3D preview as the page holds it: the renderer (none when WebGL is unavailable), the
//! viewpoint, what the scene shows besides the arm, the arm's motion check, the axes the arm
//! is drawn at and the move being previewed. It is redrawn only when what it shows changed.

use tcpcal_robot::{Axes, MotionConfig};

use crate::plan::PlannedMove;
use crate::scene::{self, Scene, SceneConfig};
use crate::view3d::{Orbit, Renderer};

/// The 3D preview (see the module doc).
pub struct Preview {
    /// The WebGL renderer, if the page has one.
    pub(super) renderer: Option<Renderer>,
    /// 3D viewpoint.
    pub orbit: Orbit,
    /// What the 3D preview shows besides the robot.
    pub scene: SceneConfig,
    /// The motion check of the arm the bridge drives (its robot model; the KR 10 until the
    /// bridge's hello says otherwise).
    pub arm_motion: MotionConfig,
    /// Axes the preview draws the robot at when no move is animated.
    pub axes: Axes,
    /// The move being previewed, if any.
    pub planned: Option<PlannedMove>,
    /// What the 3D view showed when last drawn (it is redrawn only on change).
    pub(super) last_key: Option<String>,
}

impl Preview {
    /// A preview of `scene` with `renderer`, the KR 10 at HOME until told otherwise.
    pub fn new(renderer: Option<Renderer>, scene: SceneConfig) -> Self {
        Self {
            renderer,
            orbit: Orbit::default(),
            scene,
            arm_motion: MotionConfig::default(),
            axes: tcpcal_robot::HOME,
            planned: None,
            last_key: None,
        }
    }

    /// Draws the 3D view for the current time (only when what it shows changed or a move
    /// is animating).
    pub fn draw(&mut self, now_ms: f64) {
        let Some(renderer) = &self.renderer else {
            return;
        };
        // Redraw the 3D view only when what it shows changed or a move is animating:
        // WebGL in software rendering costs a core at 60 fps.
        let animating = self
            .planned
            .as_ref()
            .is_some_and(|p| now_ms <= p.started_ms + p.duration_ms + 50.0);
        let key = format!(
            "{:?}|{:?}|{:?}|{}x{}",
            self.axes,
            self.orbit,
            self.planned
                .as_ref()
                .map(|p| (p.started_ms, p.path.len(), p.refused.is_some())),
            renderer.css_size().0,
            renderer.css_size().1
        );
        if !animating && self.last_key.as_deref() == Some(key.as_str()) {
            return;
        }
        self.last_key = Some(key);
        let mut s = Scene::default();
        scene::add_floor(&mut s);
        scene::add_camera(&mut s, &self.scene);
        let (axes, tint) = match &self.planned {
            Some(p) if !p.path.is_empty() => {
                let t = ((now_ms - p.started_ms) / p.duration_ms.max(1.0)).clamp(0.0, 1.0);
                let i = ((p.path.len() - 1) as f64 * t).round() as usize;
                let color = if p.refused.is_some() {
                    scene::REFUSED
                } else {
                    scene::PATH
                };
                scene::add_path(&mut s, &p.path, &self.scene, color);
                let last = p.path[p.path.len() - 1];
                if t < 1.0 {
                    // The preview animation: the arm runs along the path.
                    (
                        p.path[i.min(p.path.len() - 1)],
                        p.refused.as_ref().map(|_| scene::REFUSED),
                    )
                } else {
                    // Then the target stays as a ghost arm and the solid arm is where
                    // the robot is (step mode waits here for the confirmation).
                    let ghost = if p.refused.is_some() {
                        scene::REFUSED
                    } else {
                        scene::GHOST
                    };
                    scene::add_robot(&mut s, &last, &self.scene, Some(ghost));
                    (self.axes, None)
                }
            }
            _ => (self.axes, None),
        };
        scene::add_robot(&mut s, &axes, &self.scene, tint);
        renderer.draw(&s, &self.orbit);
    }
}
