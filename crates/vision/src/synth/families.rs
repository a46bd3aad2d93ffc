//! Random tools of the families integrators use, in physical sizes at a random image scale
//! (0.005-0.05 mm/px), placed so that the end is in view and the tool enters from a border
//! or corner: the renders of the accuracy matrix and of the OpenCV benchmark.

use super::{RenderParams, Rng, TestImage, TipShape, ToolSpec, render_tool};

/// Finest and coarsest image scale drawn, mm per pixel (issue 14).
const MM_PER_PX: (f64, f64) = (0.005, 0.05);
/// The measured end of a tool (flat end, ball) spans at most this share of the shorter side.
const MAX_END_SHARE: f64 = 0.6;
/// Shortest visible tool length from the entry border to the tip, px (issue 14).
const MIN_VISIBLE_PX: f64 = 150.0;
/// Placement attempts before the scale is made coarser.
const ATTEMPTS: usize = 400;

/// A tool family of issue 14.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Family {
    /// Cones of 12-45 deg half angle on a 3-12 mm shank.
    Cone,
    /// Truncated cones (chisels) with a flat end edge.
    Chisel,
    /// Square rod ends, 0.8-6 mm.
    Flat,
    /// A ball of 1-8 mm on a thinner stem.
    Ball,
    /// A welding torch: 12-20 mm gas nozzle, 1.0-1.2 mm wire sticking out 10-20 mm.
    Torch,
    /// A dispensing needle of 0.4-1.5 mm from a 2-6 mm body.
    Needle,
}

impl Family {
    /// Every family, in table order.
    pub const ALL: [Family; 6] = [
        Family::Cone,
        Family::Chisel,
        Family::Flat,
        Family::Ball,
        Family::Torch,
        Family::Needle,
    ];

    /// Lower-case name for tables and file names.
    pub fn name(self) -> &'static str {
        match self {
            Family::Cone => "cone",
            Family::Chisel => "chisel",
            Family::Flat => "flat",
            Family::Ball => "ball",
            Family::Torch => "torch",
            Family::Needle => "needle",
        }
    }
}

/// One rendered case of a family.
#[derive(Debug, Clone, PartialEq)]
pub struct FamilyCase {
    /// The family drawn.
    pub family: Family,
    /// Image scale, mm per pixel.
    pub mm_per_px: f64,
    /// The image and its exact tip.
    pub test: TestImage,
}

/// Shape (in px) of a family at `mm_per_px`: shank width and end shape.
fn draw_shape(family: Family, rng: &mut Rng, mm_per_px: f64) -> (f64, TipShape) {
    let px = |mm: f64| mm / mm_per_px;
    match family {
        Family::Cone => (
            px(rng.range(3.0, 12.0)),
            TipShape::Cone {
                half_angle_deg: rng.range(12.0, 45.0),
            },
        ),
        Family::Chisel => {
            let w = rng.range(3.0, 12.0);
            (
                px(w),
                TipShape::Chisel {
                    half_angle_deg: rng.range(15.0, 45.0),
                    end_width_px: px(w * rng.range(0.25, 0.6)),
                },
            )
        }
        Family::Flat => (px(rng.range(0.8, 6.0)), TipShape::Flat),
        Family::Ball => {
            let d = rng.range(1.0, 8.0);
            (
                px(d * rng.range(0.4, 0.7)),
                TipShape::Ball { diameter_px: px(d) },
            )
        }
        Family::Torch => (
            px(rng.range(12.0, 20.0)),
            TipShape::Torch {
                wire_width_px: px(rng.range(1.0, 1.2)),
                stick_out_px: px(rng.range(10.0, 20.0)),
            },
        ),
        Family::Needle => (
            px(rng.range(2.0, 6.0)),
            TipShape::Needle {
                needle_width_px: px(rng.range(0.4, 1.5)),
                needle_length_px: px(rng.range(4.0, 15.0)),
                hub_half_angle_deg: rng.range(10.0, 30.0),
            },
        ),
    }
}

/// Width of the end that must fit in the image (flat end, ball), px.
fn end_extent(spec: &ToolSpec) -> f64 {
    match spec.shape {
        TipShape::Flat | TipShape::Rounded => spec.width_px,
        TipShape::Chisel { end_width_px, .. } => end_width_px,
        TipShape::Ball { diameter_px } => diameter_px,
        TipShape::Torch { wire_width_px, .. } => wire_width_px,
        TipShape::Needle {
            needle_width_px, ..
        } => needle_width_px,
        TipShape::Cone { .. } => 0.0,
    }
}

/// How far behind the tip the outline must be in view, px: the end and some side.
fn needed_back(spec: &ToolSpec) -> f64 {
    let w_end = end_extent(spec);
    match spec.shape {
        TipShape::Cone { .. } | TipShape::Chisel { .. } => spec.tip_length_px().clamp(20.0, 120.0),
        TipShape::Ball { diameter_px } => (0.6 * diameter_px).clamp(20.0, 150.0),
        TipShape::Torch { stick_out_px, .. } => stick_out_px.min((3.0 * w_end).max(40.0)),
        TipShape::Needle {
            needle_length_px, ..
        } => needle_length_px.min((3.0 * w_end).max(40.0)),
        TipShape::Flat | TipShape::Rounded => w_end.clamp(20.0, 150.0),
    }
}

/// Whether the tip end (`needed_back` px of outline) is inside with `margin`, and the tool's
/// visible length (tip to the border it enters from) is at least [`MIN_VISIBLE_PX`].
fn placed_well(spec: &ToolSpec, width: usize, height: usize, margin: f64) -> bool {
    let (d, n) = spec.frame();
    let (w, h) = (width as f64, height as f64);
    let inside = |p: (f64, f64), m: f64| p.0 >= m && p.1 >= m && p.0 <= w - m && p.1 <= h - m;
    let back = needed_back(spec);
    let samples = 16;
    for k in 0..=samples {
        let s = back * k as f64 / samples as f64;
        let hw = spec.half_width_at(s);
        for sign in [-1.0, 1.0] {
            let p = (
                spec.tip_u - s * d.0 + sign * hw * n.0,
                spec.tip_v - s * d.1 + sign * hw * n.1,
            );
            if !inside(p, margin) {
                return false;
            }
        }
    }
    // Visible length along the axis behind the tip.
    let mut s = 0.0;
    while s < MIN_VISIBLE_PX {
        s += 2.0;
        if !inside((spec.tip_u - s * d.0, spec.tip_v - s * d.1), 0.0) {
            return false;
        }
    }
    true
}

/// A random tool of `family` in a `width x height` image from `seed`; `blur_sigma_px`
/// overrides the drawn blur (0.3-3 px) when given.
pub fn family_case(
    family: Family,
    width: usize,
    height: usize,
    seed: u64,
    blur_sigma_px: Option<f64>,
) -> FamilyCase {
    let mut rng = Rng::new(seed ^ 0x0FA4_111E_5EED_0014);
    let blur = blur_sigma_px.unwrap_or_else(|| rng.range(0.3, 3.0));
    let noise = rng.range(0.0, 3.0);
    let background = rng.range(170.0, 245.0);
    let object = rng.range(5.0, 70.0);
    let side = width.min(height) as f64;
    let margin = 8.0 * blur + 8.0;
    let (lo, hi) = (libm::log(MM_PER_PX.0), libm::log(MM_PER_PX.1));
    let mut mm_per_px = libm::exp(rng.range(lo, hi));
    let mut spec = ToolSpec {
        tip_u: 0.5 * width as f64,
        tip_v: 0.5 * height as f64,
        direction_deg: 0.0,
        width_px: 10.0,
        shape: TipShape::Flat,
    };
    'scale: for _ in 0..12 {
        let (w_px, shape) = draw_shape(family, &mut rng, mm_per_px);
        spec.width_px = w_px;
        spec.shape = shape;
        if end_extent(&spec) > MAX_END_SHARE * side {
            mm_per_px = (mm_per_px * 1.5).min(MM_PER_PX.1);
            continue;
        }
        for _ in 0..ATTEMPTS {
            spec.tip_u = rng.range(margin, width as f64 - margin);
            spec.tip_v = rng.range(margin, height as f64 - margin);
            spec.direction_deg = rng.range(0.0, 360.0);
            if placed_well(&spec, width, height, margin) {
                break 'scale;
            }
        }
        mm_per_px = (mm_per_px * 1.5).min(MM_PER_PX.1);
    }
    let params = RenderParams {
        background,
        object,
        blur_sigma_px: blur,
        noise_sigma: noise,
        seed: rng.next_u64(),
    };
    FamilyCase {
        family,
        mm_per_px,
        test: render_tool(width, height, &spec, &params),
    }
}
