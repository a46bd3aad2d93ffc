//! Clutter in a backlit image: dark objects that are not the tool (fixture edges and cables
//! that touch the border, dust specks), rendered together with the tool.

use super::{GrayImage, RenderParams, TestImage, ToolSpec, reach_for, render_polygons};

/// Segments of a speck's polygon.
const SPECK_SEGMENTS: usize = 24;

/// A dark object in view that is not the tool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Clutter {
    /// A straight bar (a cable, a fixture edge) from `from` to `to` with square ends; put the
    /// ends outside the image for an object that crosses it or enters from a border.
    Bar {
        /// One end, pixels.
        from: (f64, f64),
        /// The other end, pixels.
        to: (f64, f64),
        /// Width, pixels.
        width_px: f64,
    },
    /// A round dust speck.
    Speck {
        /// Centre, pixels.
        center: (f64, f64),
        /// Diameter, pixels.
        diameter_px: f64,
    },
}

impl Clutter {
    /// The object's polygon, pixels.
    pub fn polygon(&self) -> Vec<(f64, f64)> {
        match *self {
            Clutter::Bar { from, to, width_px } => {
                let (dx, dy) = (to.0 - from.0, to.1 - from.1);
                let len = (dx * dx + dy * dy).sqrt().max(1e-9);
                let (nx, ny) = (-dy / len * 0.5 * width_px, dx / len * 0.5 * width_px);
                vec![
                    (from.0 + nx, from.1 + ny),
                    (to.0 + nx, to.1 + ny),
                    (to.0 - nx, to.1 - ny),
                    (from.0 - nx, from.1 - ny),
                ]
            }
            Clutter::Speck {
                center,
                diameter_px,
            } => (0..SPECK_SEGMENTS)
                .map(|k| {
                    let a = 2.0 * std::f64::consts::PI * k as f64 / SPECK_SEGMENTS as f64;
                    (
                        center.0 + 0.5 * diameter_px * libm::cos(a),
                        center.1 + 0.5 * diameter_px * libm::sin(a),
                    )
                })
                .collect(),
        }
    }
}

/// Renders a tool (optional) together with clutter into a `width x height` image; the tip
/// of the result is the tool's (the image centre when there is no tool).
pub fn render_scene(
    width: usize,
    height: usize,
    tool: Option<&ToolSpec>,
    clutter: &[Clutter],
    params: &RenderParams,
) -> TestImage {
    let mut polys: Vec<Vec<(f64, f64)>> = clutter.iter().map(Clutter::polygon).collect();
    if let Some(spec) = tool {
        polys.push(spec.outline(reach_for(width, height, spec)));
    }
    let image: GrayImage = render_polygons(width, height, &polys, params);
    let spec = tool.copied().unwrap_or(ToolSpec {
        tip_u: 0.5 * width as f64,
        tip_v: 0.5 * height as f64,
        direction_deg: 0.0,
        width_px: 0.0,
        shape: super::TipShape::Flat,
    });
    TestImage {
        image,
        tip: spec.tip(),
        spec,
        params: *params,
    }
}
