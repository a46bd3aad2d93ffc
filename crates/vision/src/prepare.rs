//! The linear passes over the image: the histogram's levels and threshold (thesis 3.2.1-3.2.2),
//! the coarse grid of dark-pixel counts, its labelled objects and the tool among them
//! ([`crate::select`]), refused early when no tip can be in view.

use crate::GrayImage;
use crate::components::{Labels, label};
use crate::debug::DebugImages;
use crate::error::VisionError;
use crate::grid::Grid;
use crate::histogram::{Threshold, histogram_sampled, valley_threshold};
use crate::mask::Mask;
use crate::select::{Candidate, pick_tool, second_tip_prominence};

/// Smallest image side accepted, pixels.
pub const MIN_IMAGE_SIDE: usize = 32;

/// From this image side on the histogram samples every second row and column.
const HIST_SAMPLING_MIN_SIDE: usize = 1024;

/// Coarse grid cells per image side the block size aims at.
const COARSE_TARGET_CELLS: usize = 256;

/// Largest coarse block size, pixels: a 0.4 mm needle at 0.05 mm/px is 8 px wide and must
/// still fill whole blocks.
const MAX_BLOCK: usize = 4;

/// A second tip on the tool's object counts when the notch between it and the tip is at
/// least this share of the border contact's length (about half the tool's width) ...
const NOTCH_CONTACT_SHARE: f64 = 0.25;

/// ... and at least this many coarse cells (grid steps and staircases stay below).
const MIN_NOTCH_CELLS: f64 = 8.0;

/// Dark objects smaller than this (pixels) are ignored as dust.
const MIN_OBJECT_AREA_PX: usize = 150;

/// Largest blur the refinement margins are sized for, pixels.
pub(crate) const MAX_BLUR_SIGMA_PX: f64 = 3.0;

/// A border contact longer than this share of the shorter image side, with the tool
/// reaching (from the contact's centre) less far than that contact is long, is a tool
/// wider than the view.
const WIDE_CONTACT_SHARE: f64 = 0.6;

/// What the linear passes over the image found: levels, the coarse grid, its labels and
/// the tool among them.
pub(crate) struct Prepared {
    pub(crate) dark: f64,
    pub(crate) bright: f64,
    /// Share of the background's (histogram) pixels at grey 255.
    pub(crate) saturated_share: f64,
    pub(crate) grid: Grid,
    pub(crate) labels: Labels,
    pub(crate) cand: Candidate,
    pub(crate) wide: bool,
    pub(crate) cells: Vec<(usize, usize)>,
    /// Cells within this many cells of a change of class make the outline band (computed
    /// on the tip window only, see [`Grid::edge_band_in`]).
    pub(crate) band_reach: usize,
}

/// The linear passes over `img` and the tool among the coarse grid's objects, or why no
/// tip can be measured.
pub(crate) fn prepare(
    img: &GrayImage,
    mut dbg: Option<&mut DebugImages>,
) -> Result<Prepared, VisionError> {
    let (w, h) = (img.width(), img.height());
    if w < MIN_IMAGE_SIDE || h < MIN_IMAGE_SIDE {
        return Err(VisionError::ImageTooSmall {
            width: w,
            height: h,
            min: MIN_IMAGE_SIDE,
        });
    }
    // 3.2.1-3.2.2: histogram and valley threshold.
    // Large images: every second row and column is plenty for the histogram's shape.
    let step = if w.min(h) >= HIST_SAMPLING_MIN_SIDE {
        2
    } else {
        1
    };
    let hist = histogram_sampled(img, step);
    let thr = valley_threshold(&hist)?;
    let (dark, bright) = refined_levels(&hist, &thr);
    let saturated_share = saturated_share(&hist, thr.level);
    if let Some(d) = dbg.as_deref_mut() {
        d.threshold = Some(thr);
        d.binary = Some(crate::histogram::binarize(img, thr.level).to_image());
    }

    // Coarse grid: dark-pixel counts per block (one pass over the image).
    let b = (w.min(h) / COARSE_TARGET_CELLS).clamp(1, MAX_BLOCK);
    let grid = Grid::new(img, b, thr.level);
    if let Some(d) = dbg {
        d.block = b;
    }

    // The tool: the one dark object that enters from the border like a tool.
    let dark_mask = Mask::from_fn(grid.bw, grid.bh, |i, j| grid.is_dark(i, j));
    let labels = label(&dark_mask);
    let min_cells = MIN_OBJECT_AREA_PX.div_ceil(b * b).max(2);
    let cand = pick_tool(&labels, grid.bw, grid.bh, min_cells)?;
    let id = cand.id;
    let bin = b as f64;
    // Every cell of the object on the border: nothing of it is inside the view.
    if cand.reach <= 0.0 {
        return Err(VisionError::TipOutsideImage);
    }
    // A tool whose border contact spans most of the view: unless both sides of its end are
    // fitted (flanks of a cone or chisel, a rod's sides), neither the end's middle nor its
    // direction can be told from the silhouette (issue 14: refused, not guessed; checked
    // after the fit).
    let wide = cand.contact_cells as f64 * bin > WIDE_CONTACT_SHARE * w.min(h) as f64
        && cand.reach < cand.contact_cells as f64;
    let cells: Vec<(usize, usize)> = (0..grid.bw * grid.bh)
        .filter(|&k| labels.labels[k] == id)
        .map(|k| (k % grid.bw, k / grid.bw))
        .collect();
    // A second tip on the same object (another tool or a fixture merged with the tool's
    // silhouette): refused like two separate tools (issue 14).
    if !wide {
        let notch = second_tip_prominence(&cells, grid.bw, grid.bh, &cand);
        if notch >= (NOTCH_CONTACT_SHARE * cand.contact_cells as f64).max(MIN_NOTCH_CELLS) {
            return Err(VisionError::TwoTipsInOneObject {
                notch_px: (notch * bin) as usize,
            });
        }
    }
    let band_reach = ((3.0 * MAX_BLUR_SIGMA_PX) / bin).ceil() as usize;
    Ok(Prepared {
        dark,
        bright,
        saturated_share,
        grid,
        labels,
        cand,
        wide,
        cells,
        band_reach,
    })
}

/// Share of the background's pixels (above the threshold) at grey 255.
fn saturated_share(hist: &[u32; 256], level: u8) -> f64 {
    let bg: u64 = hist[usize::from(level) + 1..]
        .iter()
        .map(|&c| u64::from(c))
        .sum();
    if bg == 0 {
        return 0.0;
    }
    f64::from(hist[255]) / bg as f64
}

/// Mean gray levels of the dark and bright modes (within +-8 levels of each peak).
fn refined_levels(hist: &[u32; 256], thr: &Threshold) -> (f64, f64) {
    let mean_around = |p: u8| {
        let lo = usize::from(p).saturating_sub(8);
        let hi = (usize::from(p) + 8).min(255);
        let (mut s, mut n) = (0.0, 0.0);
        for (k, &c) in hist.iter().enumerate().take(hi + 1).skip(lo) {
            s += k as f64 * f64::from(c);
            n += f64::from(c);
        }
        if n > 0.0 { s / n } else { f64::from(p) }
    };
    (mean_around(thr.dark_peak), mean_around(thr.bright_peak))
}
