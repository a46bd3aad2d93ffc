//! The tool silhouettes of the renderer: a straight body entering the image and one of the
//! end shapes integrators use (cones, chisels, flat ends, balls, a welding torch's wire, a
//! dispensing needle), each with its exactly known tip.

/// Maximum chord sagitta (px) when a curve is discretised into a polygon.
const ARC_MAX_SAGITTA_PX: f64 = 1e-3;

/// Shape of the tool's end as seen in the silhouette.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TipShape {
    /// A cone: two straight flanks meeting at the apex (the tip).
    Cone {
        /// Half opening angle of the cone, degrees (between a flank and the axis).
        half_angle_deg: f64,
    },
    /// A chisel / truncated cone: straight flanks ending in a flat end edge perpendicular to
    /// the axis; the tip is the midpoint of that edge.
    Chisel {
        /// Angle between a flank and the axis, degrees (90 gives a square rod end).
        half_angle_deg: f64,
        /// Length of the flat end edge, pixels.
        end_width_px: f64,
    },
    /// A hemispherical (ball) end of radius `width / 2`; the tip is its extreme point along the axis.
    Rounded,
    /// A square (flat) rod end; the tip is the midpoint of the end edge.
    Flat,
    /// A ball of `diameter_px` (larger than the stem `width_px`) at the end of the stem; the
    /// tip is the ball's extreme point along the axis.
    Ball {
        /// Ball diameter, pixels.
        diameter_px: f64,
    },
    /// A welding torch: a gas nozzle of `width_px` with a flat front, and the wire of
    /// `wire_width_px` sticking out `stick_out_px` beyond it; the tip is the centre of the
    /// wire's flat end.
    Torch {
        /// Wire diameter, pixels.
        wire_width_px: f64,
        /// Wire length beyond the nozzle front, pixels.
        stick_out_px: f64,
    },
    /// A dispensing needle: a body of `width_px` tapering with a conical hub into a needle
    /// of `needle_width_px` and `needle_length_px`; the tip is the centre of its flat end.
    Needle {
        /// Needle diameter, pixels.
        needle_width_px: f64,
        /// Free needle length from the hub to the end, pixels.
        needle_length_px: f64,
        /// Half angle of the conical hub, degrees.
        hub_half_angle_deg: f64,
    },
}

/// A rod-shaped tool in the image: a straight shank of constant width coming from outside
/// the image and ending in a tip of the given shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolSpec {
    /// Tip position, u (pixels).
    pub tip_u: f64,
    /// Tip position, v (pixels).
    pub tip_v: f64,
    /// Direction in which the tool points (from shank to tip), degrees from the +u axis
    /// towards +v (clockwise on screen, since v points down).
    pub direction_deg: f64,
    /// Shank width (diameter), pixels.
    pub width_px: f64,
    /// Shape of the end.
    pub shape: TipShape,
}

impl ToolSpec {
    /// The exactly known tip `(u, v)`.
    pub fn tip(&self) -> (f64, f64) {
        (self.tip_u, self.tip_v)
    }

    /// Unit axis vector (pointing to the tip) and unit normal (90 deg clockwise on screen).
    pub(crate) fn frame(&self) -> ((f64, f64), (f64, f64)) {
        let a = self.direction_deg.to_radians();
        let d = (libm::cos(a), libm::sin(a));
        (d, (-d.1, d.0))
    }

    /// Distance from the tip back to where the shank reaches its full width, pixels.
    pub fn tip_length_px(&self) -> f64 {
        let h = 0.5 * self.width_px;
        match self.shape {
            TipShape::Cone { half_angle_deg } => h / libm::tan(half_angle_deg.to_radians()),
            TipShape::Chisel {
                half_angle_deg,
                end_width_px,
            } => (h - 0.5 * end_width_px).max(0.0) / libm::tan(half_angle_deg.to_radians()),
            TipShape::Rounded => h,
            TipShape::Flat => 0.0,
            TipShape::Ball { diameter_px } => {
                let r = 0.5 * diameter_px.max(self.width_px);
                r + (r * r - h * h).max(0.0).sqrt()
            }
            TipShape::Torch { stick_out_px, .. } => stick_out_px,
            TipShape::Needle {
                needle_width_px,
                needle_length_px,
                hub_half_angle_deg,
            } => {
                needle_length_px
                    + (h - 0.5 * needle_width_px).max(0.0)
                        / libm::tan(hub_half_angle_deg.to_radians())
            }
        }
    }

    /// Half width of the silhouette `back_px` behind the tip (0 beyond the tip), pixels.
    pub fn half_width_at(&self, back_px: f64) -> f64 {
        if back_px < 0.0 {
            return 0.0;
        }
        let h = 0.5 * self.width_px;
        let x = back_px;
        match self.shape {
            TipShape::Cone { half_angle_deg } => {
                (x * libm::tan(half_angle_deg.to_radians())).min(h)
            }
            TipShape::Chisel {
                half_angle_deg,
                end_width_px,
            } => (0.5 * end_width_px + x * libm::tan(half_angle_deg.to_radians())).min(h),
            TipShape::Rounded => {
                if x >= h {
                    h
                } else {
                    (h * h - (h - x) * (h - x)).max(0.0).sqrt()
                }
            }
            TipShape::Flat => h,
            TipShape::Ball { diameter_px } => {
                let r = 0.5 * diameter_px.max(self.width_px);
                if x >= 2.0 * r {
                    h
                } else {
                    (r * r - (r - x) * (r - x))
                        .max(0.0)
                        .sqrt()
                        .max(if x > r { h } else { 0.0 })
                }
            }
            TipShape::Torch {
                wire_width_px,
                stick_out_px,
            } => {
                if x < stick_out_px {
                    0.5 * wire_width_px
                } else {
                    h
                }
            }
            TipShape::Needle {
                needle_width_px,
                needle_length_px,
                hub_half_angle_deg,
            } => {
                let hn = 0.5 * needle_width_px;
                if x < needle_length_px {
                    hn
                } else {
                    (hn + (x - needle_length_px) * libm::tan(hub_half_angle_deg.to_radians()))
                        .min(h)
                }
            }
        }
    }

    /// The silhouette polygon; the shank extends `reach_px` back from the tip.
    pub fn outline(&self, reach_px: f64) -> Vec<(f64, f64)> {
        let (d, n) = self.frame();
        let t = (self.tip_u, self.tip_v);
        let h = 0.5 * self.width_px;
        let at = |s: f64, q: f64| (t.0 + s * d.0 + q * n.0, t.1 + s * d.1 + q * n.1);
        let lc = self.tip_length_px();
        // Half profile from the tip backwards as (s, +t) vertices; mirrored for the -t side.
        let mut half: Vec<(f64, f64)> = Vec::new();
        match self.shape {
            TipShape::Cone { .. } => {
                half.push((0.0, 0.0));
                half.push((-lc, h));
            }
            TipShape::Chisel { end_width_px, .. } => {
                let e = 0.5 * end_width_px.min(self.width_px);
                half.push((0.0, e));
                half.push((-lc, h));
            }
            TipShape::Flat => half.push((0.0, h)),
            TipShape::Rounded => {
                let steps = arc_half_steps(h);
                for k in 0..=steps {
                    let phi = std::f64::consts::FRAC_PI_2 * k as f64 / steps as f64;
                    half.push((h * libm::cos(phi) - h, h * libm::sin(phi)));
                }
                half[0] = (0.0, 0.0);
            }
            TipShape::Ball { diameter_px } => {
                let r = 0.5 * diameter_px.max(self.width_px);
                let hs = h.min(r);
                let phi_max = std::f64::consts::PI - libm::asin(hs / r);
                let steps = 2 * arc_half_steps(r);
                for k in 0..=steps {
                    let phi = phi_max * k as f64 / steps as f64;
                    half.push((r * libm::cos(phi) - r, r * libm::sin(phi)));
                }
                half[0] = (0.0, 0.0);
            }
            TipShape::Torch {
                wire_width_px,
                stick_out_px,
            } => {
                let hw = 0.5 * wire_width_px.min(self.width_px);
                half.push((0.0, hw));
                half.push((-stick_out_px, hw));
                half.push((-stick_out_px, h));
            }
            TipShape::Needle {
                needle_width_px,
                needle_length_px,
                ..
            } => {
                let hn = 0.5 * needle_width_px.min(self.width_px);
                half.push((0.0, hn));
                half.push((-needle_length_px, hn));
                half.push((-lc, h));
            }
        }
        let shank = (-reach_px.max(lc + 1.0), h);
        let mut pts: Vec<(f64, f64)> = Vec::with_capacity(2 * half.len() + 2);
        pts.extend(half.iter().map(|&(s, q)| at(s, q)));
        pts.push(at(shank.0, shank.1));
        pts.push(at(shank.0, -shank.1));
        // The -t side, from the back to the tip; skip the tip vertex when it lies on the axis.
        for &(s, q) in half.iter().rev() {
            if q == 0.0 {
                continue;
            }
            pts.push(at(s, -q));
        }
        pts
    }
}

/// Number of arc segments per quarter circle so that the chord sagitta stays below
/// [`ARC_MAX_SAGITTA_PX`].
fn arc_half_steps(radius: f64) -> usize {
    if radius <= ARC_MAX_SAGITTA_PX {
        return 1;
    }
    let max_angle = 2.0 * libm::acos(1.0 - ARC_MAX_SAGITTA_PX / radius);
    ((std::f64::consts::FRAC_PI_2 / max_angle).ceil() as usize).clamp(4, 4096)
}
