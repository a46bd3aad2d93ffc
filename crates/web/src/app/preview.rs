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

    /// Draws the 3D view for the current time (only when what it shows changed, the
    /// animated arm's pose included).
    pub fn draw(&mut self, now_ms: f64) {
        let Some(renderer) = &self.renderer else {
            return;
        };
        // Redraw the 3D view only when what it shows changed: while a move is animated,
        // when the arm reaches the next point of its path (a short path has a few, not one
        // per display frame): WebGL in software rendering costs a core at 60 fps.
        let shown_point = self
            .planned
            .as_ref()
            .and_then(|p| animated_point(p, now_ms));
        let key = format!(
            "{:?}|{:?}|{:?}|{:?}|{}x{}",
            self.axes,
            self.orbit,
            self.planned
                .as_ref()
                .map(|p| (p.started_ms, p.path.len(), p.refused.is_some())),
            shown_point,
            renderer.css_size().0,
            renderer.css_size().1
        );
        if self.last_key.as_deref() == Some(key.as_str()) {
            return;
        }
        self.last_key = Some(key);
        let mut s = Scene::default();
        scene::add_floor(&mut s);
        scene::add_camera(&mut s, &self.scene);
        let (axes, tint) = match &self.planned {
            Some(p) if !p.path.is_empty() => {
                let color = if p.refused.is_some() {
                    scene::REFUSED
                } else {
                    scene::PATH
                };
                scene::add_path(&mut s, &p.path, &self.scene, color);
                let last = p.path[p.path.len() - 1];
                if let Some(i) = shown_point {
                    // The preview animation: the arm runs along the path.
                    (p.path[i], p.refused.as_ref().map(|_| scene::REFUSED))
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

/// The point of `p`'s path the animation shows at `now_ms`, None once it is over (the
/// target then stays as a ghost arm).
fn animated_point(p: &PlannedMove, now_ms: f64) -> Option<usize> {
    let t = ((now_ms - p.started_ms) / p.duration_ms.max(1.0)).clamp(0.0, 1.0);
    (t < 1.0 && !p.path.is_empty()).then(|| {
        let i = ((p.path.len() - 1) as f64 * t).round() as usize;
        i.min(p.path.len() - 1)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planned(points: usize) -> PlannedMove {
        PlannedMove {
            path: vec![tcpcal_robot::HOME; points],
            refused: None,
            started_ms: 1000.0,
            duration_ms: 450.0,
        }
    }

    #[test]
    fn the_animation_walks_the_path_then_ends() {
        let p = planned(4);
        assert_eq!(animated_point(&p, 1000.0), Some(0));
        assert_eq!(animated_point(&p, 1225.0), Some(2));
        assert_eq!(animated_point(&p, 1449.0), Some(3));
        assert_eq!(animated_point(&p, 1450.0), None);
        assert_eq!(animated_point(&planned(0), 1100.0), None);
    }

    #[test]
    fn a_short_path_shows_as_many_poses_as_it_has_points() {
        // At 60 frames per second the animation spans 27 display frames; a path of 4 points
        // changes what the view shows 4 times, and only then is it drawn again.
        let p = planned(4);
        let mut shown: Vec<Option<usize>> = (0..30)
            .map(|k| animated_point(&p, 1000.0 + f64::from(k) * 1000.0 / 60.0))
            .collect();
        shown.dedup();
        assert_eq!(shown, vec![Some(0), Some(1), Some(2), Some(3), None]);
    }
}
