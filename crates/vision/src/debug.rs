//! The detector's intermediate results, for display and diagnosis (each stage fills its part).

use crate::GrayImage;
use crate::geom::TipKind;
use crate::histogram::Threshold;

/// Intermediate results, for display and diagnosis.
#[derive(Debug, Clone, Default)]
pub struct DebugImages {
    /// The threshold used (thesis 3.2.2), when found.
    pub threshold: Option<Threshold>,
    /// Binary image (255 = tool), full size.
    pub binary: Option<GrayImage>,
    /// Canny edges in the tip region, full size (0 elsewhere).
    pub edges: Option<GrayImage>,
    /// Skeleton of the coarse silhouette (thesis 3.2.8), drawn at full size.
    pub skeleton: Option<GrayImage>,
    /// Coarse tip of thesis 3.3.3, pixels.
    pub coarse_tip: Option<(f64, f64)>,
    /// Sub-pixel outline points used by the refinement, pixels.
    pub edge_points: Vec<(f64, f64)>,
    /// Recognised tip shape.
    pub tip_kind: Option<TipKind>,
    /// Coarse block size, pixels.
    pub block: usize,
    /// The grey profile across the half-grey outline the response was estimated from:
    /// (distance from the crossing along the normal, px; mean grey 0..1; samples).
    pub edge_profile: Vec<(f64, f64, f64)>,
}
