//! The tool-tip detector: the thesis pipeline on a coarse grid to find the tool, its
//! direction and a first tip (3.2-3.3), then sub-pixel refinement on the silhouette's
//! outline near the tip.
//!
//! Cost: two linear passes over the image (histogram, block counts); everything else works
//! on the tool (a coarse grid of the silhouette, and only the pixels along its outline near
//! the tip), so it grows with the tool's size, not with image size times thinning passes.
//!
//! Refinement: iso-level points (half way between the tool and background gray levels) are
//! found with 1-D linear interpolation between neighbouring pixels along rows and columns.
//! For a blurred straight edge that level lies exactly on the edge, so straight pieces of
//! the outline are fitted with lines: the two shank sides give the symmetry axis; the two
//! flanks give the cone apex; a flat end gives the chisel edge; a rounded end is fitted with
//! a circle whose radius is corrected for the blur's inward shift of a curved iso-line.
//! Points within a few blur widths of corners are left out, where blur bends the iso-line.

use crate::components::label;
use crate::endfit::{self, CORNER_PAD_PX, CORNER_SIGMAS};
use crate::error::VisionError;
pub use crate::geom::TipKind;
use crate::geom::{EdgePoint, Frame};
use crate::grid::{BandCache, Grid};
use crate::histogram::{Threshold, histogram_sampled, valley_threshold};
use crate::light::{GreyLevels, plan};
use crate::mask::Mask;
use crate::profile::Profile;
use crate::response::{CameraResponse, LEVELS, ResponseReport, ResponseSource};
use crate::select::pick_tool;
use crate::{GrayImage, filters};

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
/// The window extends this many (largest) blur sigmas beyond the outline.
const WINDOW_PAD_SIGMAS: f64 = 4.0;
/// Cells at least this share of the farthest cell's distance from the contact make the
/// first tip estimate.
const FAR_SHARE: f64 = 0.92;
/// The fine tip may lie this many blocks (plus [`COARSE_GAP_SIGMAS`] blur sigmas) from the
/// coarse one: a cell is dark from half coverage on, and blur rounds a sharp apex off.
const COARSE_GAP_BLOCKS: f64 = 4.0;
/// See [`COARSE_GAP_BLOCKS`].
const COARSE_GAP_SIGMAS: f64 = 8.0;
/// The fine tip of an end with a front (flat, chisel) may lie this many blocks (plus
/// [`FRONT_GAP_SIGMAS`] blur sigmas) from the coarse tip; farther, its sigma is that distance
/// (on the light test's renders, right fronts lie within 1.1 px, wrong ones 10-26 px away),
const FRONT_GAP_BLOCKS: f64 = 2.0;
/// See [`FRONT_GAP_BLOCKS`].
const FRONT_GAP_SIGMAS: f64 = 2.0;
/// ... when the fit's axis also turned this far from the coarse axis, deg (the wrong fronts
/// of the light test turned 17-22 deg; a right wide chisel of the accuracy matrix, 120 px
/// from a coarse end on a poor coarse axis, 9 deg).
const FRONT_TURN_DEG: f64 = 12.0;
/// The tool and background levels are measured this far behind the tip, px.
const LEVEL_BACK_PX: f64 = 64.0;
/// An outline point's owner is looked for this many cells around it.
const OWNER_REACH: i64 = 2;
/// sqrt(2 pi).
const SQRT_2PI: f64 = 2.506_628_274_631_000_7;
/// Fewest pixel samples for a local tool or background level.
const MIN_LEVEL_SAMPLES: usize = 16;
/// If the refined axis turns by more than this from the coarse one, the outline is sampled again, deg.
const RESAMPLE_ANGLE_DEG: f64 = 2.0;
/// A border contact longer than this share of the shorter image side, with the tool
/// reaching (from the contact's centre) less far than that contact is long, is a tool
/// wider than the view.
const WIDE_CONTACT_SHARE: f64 = 0.6;
/// An apex on a tool whose border contact spreads more than this many times as far along
/// its axis as across it (a tool entering within 14 deg of the border) is refused as a
/// corner of a tool cut lengthwise.
const CONTACT_ALONG_SHARE: f64 = 4.0;
/// An apex closer to its border contact's centre than this share of the contact's length
/// has no shank in view: a right-angled corner cut by the border gives at most 0.6, a
/// whole 45 deg cone with its shank's start in view more.
const STUB_REACH_SHARE: f64 = 0.65;
/// A non-linear response's edge doubt counts this many times in the tip's sigma: one response
/// moves every edge point the same way (nothing averages it out), and its estimate's
/// spread is itself estimated from one image.
const RESPONSE_COVER: f64 = 1.5;
/// The detected tool tip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Tip u, pixels (sub-pixel; pixel (i, j) covers [i, i+1) x [j, j+1)).
    pub u: f64,
    /// Tip v, pixels.
    pub v: f64,
    /// Direction the tool points (shank to tip), degrees from +u towards +v, in [0, 360).
    pub direction_deg: f64,
    /// Fit quality in [0, 1]: 1 / (1 + (rms / 0.25 px)^2) of the end model's worst
    /// residual RMS (a shape check, not a probability; use `sigma_px` for accuracy).
    pub confidence: f64,
    /// 1-sigma uncertainty of the tip, pixels (larger principal axis of the fit covariance
    /// propagated to the tip). The true tip lies within `TIP_95_FACTOR * sigma_px` in at
    /// least 90 % of the validation renders (tests/accuracy_matrix.rs).
    pub sigma_px: f64,
    /// For a ball or rounded end: the centre of its sphere, which stays one point of the tool
    /// however it turns (the silhouette's front does not: it is the pole only when the axis
    /// lies in the image plane). Calibrate this point and add the radius along the tool axis
    /// for the pole. `None` for other ends.
    pub ball: Option<BallEnd>,
}

/// The sphere of a ball or rounded end as the detector measured it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallEnd {
    /// Centre u, pixels.
    pub u: f64,
    /// Centre v, pixels.
    pub v: f64,
    /// Radius of the sphere's outline, pixels (corrected for the blur's inward shift).
    pub radius_px: f64,
    /// 1-sigma uncertainty of the centre, pixels (from the circle fit's residuals).
    pub sigma_px: f64,
}

/// `TIP_95_FACTOR * sigma_px` is the 95 % radius of the tip (2-D normal: sqrt(chi2(2, 0.95))).
pub const TIP_95_FACTOR: f64 = 2.447_746_830_680_816;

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

/// Finds the tool tip. See the module documentation. The camera's response is estimated
/// from the image ([`detect_on_light`] with [`ResponseSource::Estimate`]).
pub fn detect(img: &GrayImage) -> Result<Detection, VisionError> {
    run(img, &ResponseSource::Estimate, None).map(|m| m.detection)
}

/// A detection and the camera response it was measured with.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// The tip (its `sigma_px` includes what the response leaves uncertain).
    pub detection: Detection,
    /// The response used, and the background's saturated share.
    pub response: ResponseReport,
    /// The tip's sigma from the end fit alone (before the response's share): what the two
    /// first-tip strategies of a wide tool are compared by.
    pub(crate) fit_sigma_px: f64,
}

/// Finds the tool tip on the light: edges located where the light is half way between tool
/// and background, through the response `source` gives (estimated or told).
pub fn detect_on_light(
    img: &GrayImage,
    source: &ResponseSource,
) -> Result<Measurement, VisionError> {
    run(img, source, None)
}

/// The camera response the detector uses for this image (estimated from its edges unless
/// `source` tells it) with the background's saturated share: the function the bridge calls
/// for a camera's response.
pub fn estimate_response(
    img: &GrayImage,
    source: &ResponseSource,
) -> Result<ResponseReport, VisionError> {
    run(img, source, None).map(|m| m.response)
}

/// Like [`detect`], also returning the intermediate images (binary, edges, skeleton) and
/// points; the debug output is filled as far as the pipeline got.
pub fn detect_with_debug(img: &GrayImage) -> (Result<Detection, VisionError>, DebugImages) {
    let mut dbg = DebugImages::default();
    let r = run(img, &ResponseSource::Estimate, Some(&mut dbg)).map(|m| m.detection);
    (r, dbg)
}

/// How the first tip estimate is found among the tool's coarse cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FirstTip {
    /// Farthest from the centre of the border contact (thesis 3.3.3).
    FromContactCentre,
    /// Farthest from the border contact measured inside the object (for tools wider than
    /// the view, whose contact centre says little).
    InsideFromContact,
}

/// Largest distance between the tips of the two first-tip strategies before a wide tool's
/// detection counts as ambiguous, px (its sigma becomes at least that distance).
const STRATEGY_AGREE_PX: f64 = 1.0;

fn run(
    img: &GrayImage,
    source: &ResponseSource,
    mut dbg: Option<&mut DebugImages>,
) -> Result<Measurement, VisionError> {
    let prep = prepare(img, dbg.as_deref_mut())?;
    let mut bands = BandCache::new(prep.band_reach);
    let first = finish(
        img,
        &prep,
        source,
        dbg,
        FirstTip::FromContactCentre,
        &mut bands,
    );
    if !prep.wide {
        return first;
    }
    // A tool wider than the view: the two ways of finding the end must agree.
    let second = finish(
        img,
        &prep,
        source,
        None,
        FirstTip::InsideFromContact,
        &mut bands,
    );
    match (first, second) {
        (Ok(a), Ok(b)) => {
            let (da, db) = (a.detection, b.detection);
            let d = ((da.u - db.u).powi(2) + (da.v - db.v).powi(2)).sqrt();
            let mut best = if a.fit_sigma_px <= b.fit_sigma_px {
                a
            } else {
                b
            };
            // Either may be the better one: their disagreement is part of the uncertainty.
            let s = &mut best.detection.sigma_px;
            *s = if d > STRATEGY_AGREE_PX {
                s.max(d)
            } else {
                s.max(0.5 * d)
            };
            Ok(best)
        }
        (Ok(a), Err(_)) | (Err(_), Ok(a)) => Ok(a),
        (Err(e), Err(_)) => Err(e),
    }
}

/// What the linear passes over the image found: levels, the coarse grid, its labels and
/// the tool among them.
struct Prepared {
    dark: f64,
    bright: f64,
    /// Share of the background's (histogram) pixels at grey 255.
    saturated_share: f64,
    grid: Grid,
    labels: crate::components::Labels,
    cand: crate::select::Candidate,
    wide: bool,
    cells: Vec<(usize, usize)>,
    /// Cells within this many cells of a change of class make the outline band (computed
    /// on the tip window only, see [`Grid::edge_band_in`]).
    band_reach: usize,
}

fn prepare(img: &GrayImage, mut dbg: Option<&mut DebugImages>) -> Result<Prepared, VisionError> {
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
        let notch = crate::select::second_tip_prominence(&cells, grid.bw, grid.bh, &cand);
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

/// The fine tip from the prepared coarse silhouette, starting from `first_tip`.
fn finish(
    img: &GrayImage,
    prep: &Prepared,
    source: &ResponseSource,
    mut dbg: Option<&mut DebugImages>,
    first_tip: FirstTip,
    bands: &mut BandCache,
) -> Result<Measurement, VisionError> {
    let (w, h) = (img.width(), img.height());
    let Prepared {
        dark,
        bright,
        saturated_share,
        grid,
        labels,
        cand,
        wide,
        cells,
        band_reach: _,
    } = prep;
    let (dark, bright, wide) = (*dark, *bright, *wide);
    let id = cand.id;
    let b = grid.b;
    let bin = b as f64;
    let (fi, fj) = cand.far;
    if let Some(d) = dbg.as_deref_mut() {
        // Thesis 3.2.7-3.2.8 for display only: the skeleton of the coarse silhouette.
        let (cx0, cy0, cx1, cy1) = cells
            .iter()
            .fold((usize::MAX, usize::MAX, 0, 0), |a, &(i, j)| {
                (a.0.min(i), a.1.min(j), a.2.max(i), a.3.max(j))
            });
        let crop = Mask::from_fn(cx1 - cx0 + 3, cy1 - cy0 + 3, |i, j| {
            i >= 1 && j >= 1 && {
                let (gi, gj) = (i - 1 + cx0, j - 1 + cy0);
                gi <= cx1 && gj <= cy1 && labels.labels[gj * grid.bw + gi] == id
            }
        });
        let mut sk = GrayImage::filled(w, h, 0);
        for (i, j) in crate::thinning::thin(&crop).points() {
            let (gi, gj) = (i + cx0 - 1, j + cy0 - 1);
            for y in gj * b..((gj + 1) * b).min(h) {
                for x in gi * b..((gi + 1) * b).min(w) {
                    sk.set(x, y, 255);
                }
            }
        }
        d.skeleton = Some(sk);
    }
    let at_border =
        |(i, j): (usize, usize)| i == 0 || j == 0 || i + 1 == grid.bw || j + 1 == grid.bh;
    // Cell centres and border flags, once (the profile passes below go over them often).
    let centres: Vec<(f64, f64)> = cells.iter().map(|&(i, j)| grid.cell_center(i, j)).collect();
    let border: Vec<bool> = cells.iter().map(|&c| at_border(c)).collect();

    // Coarse axis: from the contact towards the farthest cell, then the midline of the
    // width profile near the tip (bins cut by the image border left out), twice.
    // Thesis 3.3.3: the mean of the cells nearly as far as the farthest one (both corners
    // of a flat end, the cap of a ball), so the first axis points at the end's centre.
    let inside = match first_tip {
        FirstTip::FromContactCentre => None,
        FirstTip::InsideFromContact => Some(crate::select::contact_distance(
            labels, grid.bw, grid.bh, id, cells,
        )),
    };
    let far_of = |i: usize, j: usize| -> f64 {
        match &inside {
            Some(dist) => dist.at(i, j),
            None => {
                let (x, y) = (
                    i as f64 + 0.5 - cand.contact.0,
                    j as f64 + 0.5 - cand.contact.1,
                );
                (x * x + y * y).sqrt()
            }
        }
    };
    let reach = cells
        .iter()
        .filter(|&&c| !at_border(c))
        .map(|&(i, j)| far_of(i, j))
        .fold(0.0, f64::max);
    let far_cut = FAR_SHARE * reach;
    let (mut sx, mut sy, mut nf) = (0.0, 0.0, 0.0);
    for &(i, j) in cells.iter() {
        if !at_border((i, j)) && far_of(i, j) >= far_cut {
            let c = grid.cell_center(i, j);
            sx += c.0;
            sy += c.1;
            nf += 1.0;
        }
    }
    let tip0 = if nf > 0.0 {
        (sx / nf, sy / nf)
    } else {
        grid.cell_center(fi, fj)
    };
    let contact = (cand.contact.0 * bin, cand.contact.1 * bin);
    let (dx, dy) = (tip0.0 - contact.0, tip0.1 - contact.1);
    let dn = (dx * dx + dy * dy).sqrt().max(1e-9);
    let mut frame = Frame {
        o: tip0,
        d: (dx / dn, dy / dn),
    };
    let mut profile;
    for _ in 0..3 {
        profile = Profile::of(&centres, &border, &frame, bin);
        let Some((a, c)) = profile.midline(bin) else {
            break;
        };
        let n = frame.n();
        let norm = (1.0 + c * c).sqrt();
        let d_new = ((frame.d.0 + c * n.0) / norm, (frame.d.1 + c * n.1) / norm);
        frame = Frame {
            o: (frame.o.0 + a * n.0, frame.o.1 + a * n.1),
            d: d_new,
        };
    }
    // The coarse tip: the outermost cell along the axis.
    let s_max = centres
        .iter()
        .map(|&c| frame.local(c).0)
        .fold(f64::MIN, f64::max);
    frame.o = frame.image((s_max + 0.5 * bin, 0.0));
    profile = Profile::of(&centres, &border, &frame, bin);
    if let Some(d) = dbg.as_deref_mut() {
        d.coarse_tip = Some(frame.o);
    }
    // Window: back to the first step in width (a torch nozzle, a needle's body), at most
    // MAX_WINDOW_BACK_PX, and across the widest part of it.
    let back = profile.window_back(bin);
    let half_t =
        profile.max_half_width(back, bin) + WINDOW_PAD_SIGMAS * MAX_BLUR_SIGMA_PX + 2.0 * bin;
    let margin = WINDOW_PAD_SIGMAS * MAX_BLUR_SIGMA_PX + 2.0 * bin;

    // Local levels near the tip set the iso-level (half way between tool and background).
    // Levels from near the tip only, so an uneven backlight does not shift the iso-level.
    let level_back = back.min(LEVEL_BACK_PX);
    let level_half = profile.max_half_width(level_back, bin) + margin;
    // The outline band of the whole fit window first: the level windows lie inside it.
    bands.get(grid, window_cells(grid, &frame, (-back, margin), half_t));
    let (dark, bright) = local_levels(img, grid, &frame, (-level_back, margin), level_half, bands)
        .or_else(|| local_levels(img, grid, &frame, (-back, margin), half_t, bands))
        .unwrap_or((dark, bright));
    let owner = Owner {
        labels: &labels.labels,
        grid,
        id,
    };

    let coarse_tip = frame.o;
    let coarse_dir = frame.d;
    let win = (-back, margin);
    // The light stage: the outline at half grey tells the response (estimated or told),
    // which says at which level (and with which shift) edges lie where the light puts them.
    let grey_mid = 0.5 * (dark + bright);
    let grey_pts = outline_points(
        img,
        &frame,
        win,
        half_t,
        Iso {
            level: grey_mid,
            lut: None,
        },
        bands,
        &owner,
    );
    let grey_sigma = edge_sigma(&grey_pts, bright - dark);
    let levels = GreyLevels {
        dark,
        bright,
        saturated_share: *saturated_share,
    };
    if let Some(d) = dbg.as_deref_mut() {
        d.edge_profile = crate::light::debug_profile(img, &grey_pts, grey_sigma);
    }
    let wide_back = (RESPONSE_BACK_SHARE * back).max(back + RESPONSE_BACK_PX);
    let wide_half = profile.max_half_width(wide_back, bin) + margin;
    let (light, relocated) = {
        let bands = std::cell::RefCell::new(&mut *bands);
        plan(
            img,
            &grey_pts,
            levels,
            grey_sigma,
            source,
            &mut |lut, lv| {
                outline_points(
                    img,
                    &frame,
                    win,
                    half_t,
                    Iso { level: lv, lut },
                    &mut bands.borrow_mut(),
                    &owner,
                )
            },
            &mut || {
                let win = (-wide_back, margin);
                outline_points(
                    img,
                    &frame,
                    win,
                    wide_half,
                    Iso {
                        level: grey_mid,
                        lut: None,
                    },
                    &mut bands.borrow_mut(),
                    &owner,
                )
            },
        )?
    };
    // The half-grey outline's blur is already known when it is the one used.
    let mut known_sigma = relocated.is_none().then_some(grey_sigma);
    let mut first_pts = Some(shifted(relocated.unwrap_or(grey_pts), light.shift_px));
    let mut refined = None;
    for pass in 0..2 {
        let pts = match first_pts.take() {
            Some(p) => p,
            None => shifted(
                outline_points(
                    img,
                    &frame,
                    win,
                    half_t,
                    Iso {
                        level: light.level,
                        lut: light.lut.as_ref(),
                    },
                    bands,
                    &owner,
                ),
                light.shift_px,
            ),
        };
        if let Some(d) = dbg.as_deref_mut() {
            d.edge_points = pts.iter().map(|e| e.p).collect();
        }
        // Total edge spread (blur and pixel), from the peak slope of an erf-shaped edge.
        let sigma = light
            .blur_px
            .or(known_sigma.take())
            .unwrap_or_else(|| edge_sigma(&pts, light.contrast))
            .clamp(0.4, MAX_BLUR_SIGMA_PX * 2.0);
        let r = endfit::refine(&pts, &frame, sigma)?;
        let turn = (r.dir.0 * frame.d.0 + r.dir.1 * frame.d.1).clamp(-1.0, 1.0);
        let again = pass == 0 && libm::acos(turn).to_degrees() > RESAMPLE_ANGLE_DEG;
        let tip = r.tip;
        let dir = r.dir;
        refined = Some((r, sigma, pts));
        if !again {
            break;
        }
        frame = Frame { o: tip, d: dir };
    }
    let Some((mut refined, sigma, pts)) = refined else {
        return Err(VisionError::TipNotMeasurable {
            reason: "the fit did not converge",
        });
    };
    let lit = Lit {
        img,
        lut: light.lut.as_ref(),
    };
    // A ball wider than its stem: the outline near it shows no axis (or a short piece of the
    // stem), the stem behind it does (midpoints of its two edges on lines across it, with the
    // ball's centre): the better measured axis is used.
    if let Some((c, r, sd)) = refined.ball
        && let Some((dir, sd_dir)) = stem_axis(&lit, light.level, c, r, refined.dir)
        && sd_dir < refined.ball_axis_sd
    {
        refined.dir = dir;
        refined.tip = (c.0 + r * dir.0, c.1 + r * dir.1);
        refined.sigma_px = (sd * sd + (r * sd_dir).powi(2)).sqrt();
        refined.ball_axis_sd = sd_dir;
    }
    if let Some(d) = dbg.as_deref_mut() {
        d.edges = Some(tip_edges(img, &frame, (-back, margin), half_t));
    }
    if let Some(d) = dbg {
        d.tip_kind = Some(refined.kind);
    }
    // An apex on a silhouette reaching less far into the view than its border contact is
    // long: a corner of something cut by the border (a rod entering with one corner in
    // view), whose outline there is the border's, not a tip's (issue 25).
    // An apex on a silhouette whose border contact runs along its axis rather than across
    // it: a tool cut lengthwise by the border (a rod with one corner in view), whose corner
    // there is the border's, not a tip's (issue 25).
    if refined.kind == TipKind::Cone
        && !wide
        && (cand.reach < STUB_REACH_SHARE * cand.contact_cells as f64
            || contact_along_axis(&centres, &border, refined.dir))
    {
        return Err(VisionError::TipNotMeasurable {
            reason: "the tool's border contact runs along its axis, like a tool cut lengthwise by the border; move the tool further into view",
        });
    }
    if wide && !refined.sides {
        return Err(VisionError::TipNotMeasurable {
            reason: "the tool is wider than most of the view",
        });
    }
    let fit_sigma_px = refined.sigma_px;
    // What the response leaves uncertain: the tip's move when every edge moves by its sigma.
    // An assumed response's doubt goes to a rounded end's pole only: the procedure measures
    // its centre, which a uniform edge shift does not move, and a thin needle (no straight
    // edge with room for its step) would otherwise always be refused.
    let edge_sd = if light.assumed && refined.kind != TipKind::Rounded {
        0.0
    } else if light.report.response == CameraResponse::Linear {
        light.edge_sd_px
    } else {
        RESPONSE_COVER * light.edge_sd_px
    };
    let (tip_sd, centre_sd) = response_spread(&pts, &frame, sigma, &refined, edge_sd);
    refined.sigma_px = libm::hypot(refined.sigma_px, tip_sd);
    if let Some(ball) = refined.ball.as_mut() {
        ball.2 = libm::hypot(ball.2, centre_sd);
    }
    let (u, v) = refined.tip;
    // A fine tip far from the coarse silhouette's end means a wrong model or segment: its
    // sigma is at least that distance, so no consumer takes it for an accurate tip.
    let gap_tol = COARSE_GAP_BLOCKS * bin + COARSE_GAP_SIGMAS * sigma;
    let gap = gap_to_tool(grid, &labels.labels, id, (u, v), gap_tol)
        .unwrap_or_else(|| ((u - coarse_tip.0).powi(2) + (v - coarse_tip.1).powi(2)).sqrt());
    let mut sigma_px = if gap > gap_tol {
        refined.sigma_px.max(gap)
    } else {
        refined.sigma_px
    };
    // The tip is the tool's end along its own direction: tool cells well beyond it mean the
    // fit measured some other corner of the silhouette; that distance becomes its sigma.
    let beyond = centres
        .iter()
        .map(|&c| (c.0 - u) * refined.dir.0 + (c.1 - v) * refined.dir.1)
        .fold(f64::MIN, f64::max);
    let beyond = beyond - refined.ahead_px;
    if beyond > gap_tol {
        sigma_px = sigma_px.max(beyond);
    }
    // An end with a front (flat, chisel) ends where its coarse silhouette does: only an apex
    // sets its coarse end back (by its blur over the sine of its half angle). A front far
    // from the coarse end, on an axis turned well away from the coarse one, is a wrong model
    // (a cone's flank taken for a chisel's front). A
    // tool wider than the view has no coarse end to compare with (its fit is checked by the
    // two first-tip strategies).
    let front_gap = ((u - coarse_tip.0).powi(2) + (v - coarse_tip.1).powi(2)).sqrt();
    let turn = (refined.dir.0 * coarse_dir.0 + refined.dir.1 * coarse_dir.1).clamp(-1.0, 1.0);
    if !wide
        && matches!(refined.kind, TipKind::Chisel | TipKind::Flat)
        && libm::acos(turn).to_degrees() > FRONT_TURN_DEG
        && front_gap > FRONT_GAP_BLOCKS * bin + FRONT_GAP_SIGMAS * sigma
    {
        sigma_px = sigma_px.max(front_gap);
    }
    let keep_off = CORNER_SIGMAS * sigma + CORNER_PAD_PX;
    if !(u.is_finite() && v.is_finite()) {
        return Err(VisionError::TipNotMeasurable {
            reason: "the fit did not converge",
        });
    }
    if u < keep_off || v < keep_off || u > w as f64 - keep_off || v > h as f64 - keep_off {
        return Err(VisionError::TipOutsideImage);
    }
    // The end cut by the image border (a rod's corner in view, an end half outside a crop):
    // the outline's corner there is no tip (issue 25; issue 14's f7 gave one 164 px off).
    let end_half = profile.max_half_width(back, bin);
    if end_cut_by_border(&centres, &border, (u, v), refined.dir, end_half, bin) {
        return Err(VisionError::TipOutsideImage);
    }
    let mut dir = libm::atan2(refined.dir.1, refined.dir.0).to_degrees();
    if dir < 0.0 {
        dir += 360.0;
    }
    if dir >= 360.0 {
        dir -= 360.0;
    }
    let detection = Detection {
        u,
        v,
        direction_deg: dir,
        confidence: refined.confidence,
        sigma_px,
        ball: refined.ball.map(|(c, r, sd)| BallEnd {
            u: c.0,
            v: c.1,
            radius_px: r,
            // A fit far from the silhouette's end (see above) is no measurement of it.
            sigma_px: if sigma_px > refined.sigma_px {
                sd.max(sigma_px)
            } else {
                sd
            },
        }),
    };
    Ok(Measurement {
        detection,
        response: light.report,
        fit_sigma_px,
    })
}

/// Whether the tool's border cells spread along `dir` more than [`CONTACT_ALONG_SHARE`]
/// times as far as across it: a whole tool enters across the border, one cut lengthwise
/// lies along it.
fn contact_along_axis(centres: &[(f64, f64)], border: &[bool], dir: (f64, f64)) -> bool {
    let on: Vec<(f64, f64)> = centres
        .iter()
        .zip(border)
        .filter(|&(_, &b)| b)
        .map(|(&c, _)| (c.0 * dir.0 + c.1 * dir.1, c.1 * dir.0 - c.0 * dir.1))
        .collect();
    let spread = |f: fn(&(f64, f64)) -> f64| {
        let (lo, hi) = on
            .iter()
            .map(f)
            .fold((f64::MAX, f64::MIN), |(lo, hi), x| (lo.min(x), hi.max(x)));
        (hi - lo).max(0.0)
    };
    !on.is_empty() && spread(|p| p.0) > CONTACT_ALONG_SHARE * spread(|p| p.1)
}

/// A tool cell on the image border this close to the tip (in end half widths, plus
/// [`END_CUT_PAD_BLOCKS`] blocks) and not behind the end ...
const END_CUT_HALF_WIDTHS: f64 = 2.0;
/// ... (see [`END_CUT_HALF_WIDTHS`]) ...
const END_CUT_PAD_BLOCKS: f64 = 4.0;
/// ... where behind the end means more than this many end half widths back along the axis.
const END_CUT_BACK_HALF_WIDTHS: f64 = 0.25;

/// Whether a tool cell on the image border lies beside or ahead of the tip (within
/// [`END_CUT_HALF_WIDTHS`] end half widths): the border cuts the end, and the outline's
/// end there is the border's, not the tool's.
fn end_cut_by_border(
    centres: &[(f64, f64)],
    border: &[bool],
    tip: (f64, f64),
    dir: (f64, f64),
    end_half: f64,
    bin: f64,
) -> bool {
    let reach = END_CUT_HALF_WIDTHS * end_half + END_CUT_PAD_BLOCKS * bin;
    let back = END_CUT_BACK_HALF_WIDTHS * end_half + END_CUT_PAD_BLOCKS * bin;
    centres.iter().zip(border).any(|(&c, &b)| {
        let (x, y) = (c.0 - tip.0, c.1 - tip.1);
        b && libm::hypot(x, y) < reach && x * dir.0 + y * dir.1 > -back
    })
}

/// Without straight edges in the tip window the response is estimated from a window this
/// many times as long (at least [`RESPONSE_BACK_PX`] longer) ...
const RESPONSE_BACK_SHARE: f64 = 3.0;
/// ... see [`RESPONSE_BACK_SHARE`], px.
const RESPONSE_BACK_PX: f64 = 120.0;

/// An edge sigma below this share of the fit's tip sigma is carried to the tip by the
/// end's gain instead of a second fit ...
const SMALL_EDGE_SHARE: f64 = 0.5;
/// ... at most this (1 / sin 15 deg: the sharpest cone of the families) ...
const MAX_SHIFT_GAIN: f64 = 3.9;
/// ... from the outline points whose normals face forward by more than this cosine.
const FORWARD_COS: f64 = 0.05;

/// Below this edge sigma (px) the response's share of the tip's uncertainty is not computed.
const MIN_EDGE_SD_PX: f64 = 1e-3;

/// How far the tip (and a ball's centre) move when every outline point moves by `edge_sd`
/// along its normal: the end fit run once more on the moved outline. A fit that fails on
/// it counts as a move of four edge sigmas.
fn response_spread(
    pts: &[EdgePoint],
    frame: &Frame,
    sigma: f64,
    refined: &endfit::Refined,
    edge_sd: f64,
) -> (f64, f64) {
    if edge_sd < MIN_EDGE_SD_PX {
        return (0.0, 0.0);
    }
    // Small beside the fit's own sigma: carried to the tip by the end's own gain, without
    // another fit. A rounded end's pole moves with its outline, its centre does not; an
    // apex moves by the shift over the sine of its half angle (the forward-facing normals'
    // share along the axis), a flat end by the shift.
    if edge_sd < SMALL_EDGE_SHARE * refined.sigma_px {
        if refined.kind == TipKind::Rounded {
            return (edge_sd, 0.0);
        }
        let ahead: Vec<f64> = pts
            .iter()
            .map(|e| e.normal.0 * refined.dir.0 + e.normal.1 * refined.dir.1)
            .filter(|&c| c > FORWARD_COS)
            .collect();
        let gain = if ahead.is_empty() {
            MAX_SHIFT_GAIN
        } else {
            1.0 / crate::fit::median_of(&ahead).max(1.0 / MAX_SHIFT_GAIN)
        };
        return (gain * edge_sd, gain * edge_sd);
    }
    let moved = shifted(pts.to_vec(), edge_sd);
    let Ok(r) = endfit::refine(&moved, frame, sigma) else {
        return (4.0 * edge_sd, 4.0 * edge_sd);
    };
    let tip = libm::hypot(r.tip.0 - refined.tip.0, r.tip.1 - refined.tip.1);
    let centre = match (r.ball, refined.ball) {
        (Some(a), Some(b)) => libm::hypot(a.0.0 - b.0.0, a.0.1 - b.0.1),
        _ => tip,
    };
    (tip, centre)
}

/// The outline points moved by `d` px along their normals (towards the background).
fn shifted(mut pts: Vec<EdgePoint>, d: f64) -> Vec<EdgePoint> {
    if d != 0.0 {
        for e in &mut pts {
            e.p = (e.p.0 + d * e.normal.0, e.p.1 + d * e.normal.1);
        }
    }
    pts
}

/// Total edge spread (blur and pixel), px, from the median peak slope of erf-shaped edges
/// of `contrast` (the slopes' units).
fn edge_sigma(pts: &[EdgePoint], contrast: f64) -> f64 {
    let slopes: Vec<f64> = pts.iter().map(|e| e.slope).collect();
    let slope = crate::fit::median_of(&slopes).max(1e-12);
    (contrast / (SQRT_2PI * slope)).clamp(0.4, MAX_BLUR_SIGMA_PX * 2.0)
}

/// The image's levels as the outline sees them: grey, or light through a table.
struct Lit<'a> {
    img: &'a GrayImage,
    lut: Option<&'a [f64; LEVELS]>,
}

impl Lit<'_> {
    fn at(&self, i: usize, j: usize) -> Option<f64> {
        let g = self.img.get(i, j)?;
        Some(match self.lut {
            Some(t) => t[usize::from(g)],
            None => f64::from(g),
        })
    }
}

/// Stations behind a ball's centre where its stem is measured: from the ball's back (one
/// radius behind the centre, where the stem's sides are clear of the ball's outline) to
/// [`STEM_LAST_RADII`] radii, every [`STEM_STATIONS_PER_RADIUS`]-th of a radius. Dense
/// stations from the ball's back keep the axis measured when the view (a region of
/// interest) cuts the stem short behind the ball; those off the image are skipped.
const STEM_FIRST_RADII: f64 = 1.0;
/// The last stem station, ball radii behind the centre.
const STEM_LAST_RADII: f64 = 2.5;
/// Stem stations per ball radius.
const STEM_STATIONS_PER_RADIUS: f64 = 8.0;
/// Scan step along a line across the stem, px.
const STEM_SCAN_STEP_PX: f64 = 0.5;

/// Level at `p` (bilinear), `None` off the image.
fn bilinear(img: &Lit, p: (f64, f64)) -> Option<f64> {
    let (x, y) = (p.0 - 0.5, p.1 - 0.5);
    if x < 0.0 || y < 0.0 {
        return None;
    }
    let (i, j) = (x.floor() as usize, y.floor() as usize);
    if i + 1 >= img.img.width() || j + 1 >= img.img.height() {
        return None;
    }
    let (fx, fy) = (x - i as f64, y - j as f64);
    let g = |i: usize, j: usize| img.at(i, j);
    let (a, b, c, d) = (g(i, j)?, g(i + 1, j)?, g(i, j + 1)?, g(i + 1, j + 1)?);
    Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy)
}

/// The axis of a ball's stem (unit, towards the ball) and its 1-sigma angle, rad: the
/// midpoints of the stem's two edges (iso-level `mid` crossings, scanned from outside the
/// ball's width inwards) on lines across `dir` behind the ball's centre `c` (radius `r`,
/// px), fitted with the centre. `None` unless at least two stations show a stem narrower
/// than the ball.
fn stem_axis(
    img: &Lit,
    mid: f64,
    c: (f64, f64),
    r: f64,
    dir: (f64, f64),
) -> Option<((f64, f64), f64)> {
    let frame = Frame { o: c, d: dir };
    let mut pts = vec![(0.0, 0.0)];
    let stations =
        ((STEM_LAST_RADII - STEM_FIRST_RADII) * STEM_STATIONS_PER_RADIUS).round() as usize;
    for n in 0..=stations {
        let s = -(STEM_FIRST_RADII + n as f64 / STEM_STATIONS_PER_RADIUS) * r;
        // From the outside in: where the level first drops below `mid` on each side.
        let edge = |sign: f64| -> Option<f64> {
            let steps = (r / STEM_SCAN_STEP_PX).ceil() as usize;
            let mut prev = (r, bilinear(img, frame.image((s, sign * r)))?);
            if prev.1 < mid {
                return None;
            }
            for n in 1..=steps {
                let t = r - n as f64 * STEM_SCAN_STEP_PX;
                let v = bilinear(img, frame.image((s, sign * t)))?;
                if v < mid {
                    let f = (prev.1 - mid) / (prev.1 - v).max(1e-9);
                    return Some(sign * (prev.0 - f * STEM_SCAN_STEP_PX));
                }
                prev = (t, v);
            }
            None
        };
        if let (Some(a), Some(b)) = (edge(-1.0), edge(1.0))
            && b - a > 0.0
            && b - a < 1.9 * r
        {
            pts.push((s, 0.5 * (a + b)));
        }
    }
    if pts.len() < 3 {
        return None;
    }
    let line = crate::fit::fit_line(&pts)?;
    let d = if line.dir.0 < 0.0 {
        (-line.dir.0, -line.dir.1)
    } else {
        line.dir
    };
    let sd = line.rms.max(0.05) / line.sxx.max(1e-9).sqrt();
    Some((frame.image_dir(d), sd))
}

/// Distance from `p` to the nearest of the tool's coarse cells (their squares), when one is
/// within `reach` px: a fine tip on the silhouette's outline is within a cell of it.
fn gap_to_tool(grid: &Grid, labels: &[u32], id: u32, p: (f64, f64), reach: f64) -> Option<f64> {
    let b = grid.b as f64;
    let r = (reach / b).ceil() as i64 + 1;
    let (ci, cj) = ((p.0 / b).floor() as i64, (p.1 / b).floor() as i64);
    let mut best: Option<f64> = None;
    for j in (cj - r).max(0)..=(cj + r).min(grid.bh as i64 - 1) {
        for i in (ci - r).max(0)..=(ci + r).min(grid.bw as i64 - 1) {
            if labels[j as usize * grid.bw + i as usize] != id {
                continue;
            }
            let (x0, y0) = (i as f64 * b, j as f64 * b);
            let dx = (x0 - p.0).max(p.0 - (x0 + b)).max(0.0);
            let dy = (y0 - p.1).max(p.1 - (y0 + b)).max(0.0);
            let d = (dx * dx + dy * dy).sqrt();
            if best.is_none_or(|x| d < x) {
                best = Some(d);
            }
        }
    }
    best.filter(|&d| d <= reach)
}

/// Which coarse cells an outline point belongs to: the nearest dark cell around it must be
/// the tool's (so specks and clutter next to the tool add no points).
struct Owner<'a> {
    labels: &'a [u32],
    grid: &'a Grid,
    id: u32,
}

impl Owner<'_> {
    fn is_tool(&self, p: (f64, f64)) -> bool {
        let b = self.grid.b as f64;
        let (ci, cj) = ((p.0 / b) as i64, (p.1 / b) as i64);
        // Only the tool's label (or none) around: the answer is whether there is any,
        // without comparing distances.
        let (mut any, mut other) = (false, false);
        for j in (cj - OWNER_REACH).max(0)..=(cj + OWNER_REACH).min(self.grid.bh as i64 - 1) {
            for i in (ci - OWNER_REACH).max(0)..=(ci + OWNER_REACH).min(self.grid.bw as i64 - 1) {
                let l = self.labels[j as usize * self.grid.bw + i as usize];
                any |= l != 0;
                other |= l != 0 && l != self.id;
            }
        }
        if !other {
            return any;
        }
        let mut best = (f64::MAX, 0u32);
        for dj in -OWNER_REACH..=OWNER_REACH {
            for di in -OWNER_REACH..=OWNER_REACH {
                let (i, j) = (ci + di, cj + dj);
                if i < 0 || j < 0 || i as usize >= self.grid.bw || j as usize >= self.grid.bh {
                    continue;
                }
                let l = self.labels[j as usize * self.grid.bw + i as usize];
                if l == 0 {
                    continue;
                }
                let c = self.grid.cell_center(i as usize, j as usize);
                let d2 = (c.0 - p.0).powi(2) + (c.1 - p.1).powi(2);
                if d2 < best.0 {
                    best = (d2, l);
                }
            }
        }
        best.1 == self.id
    }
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

/// Axis-aligned pixel bounding box of the window `s in [s0, s1], |t| <= half_t`.
fn window_bbox(
    frame: &Frame,
    s: (f64, f64),
    half_t: f64,
    w: usize,
    h: usize,
) -> (usize, usize, usize, usize) {
    let corners = [
        frame.image((s.0, -half_t)),
        frame.image((s.0, half_t)),
        frame.image((s.1, -half_t)),
        frame.image((s.1, half_t)),
    ];
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for c in corners {
        x0 = x0.min(c.0);
        y0 = y0.min(c.1);
        x1 = x1.max(c.0);
        y1 = y1.max(c.1);
    }
    let cl = |v: f64, hi: usize| v.floor().clamp(0.0, hi as f64) as usize;
    (cl(x0, w), cl(y0, h), cl(x1 + 1.0, w), cl(y1 + 1.0, h))
}

/// The grid cells `[gx0, gx1) x [gy0, gy1)` covering the window `s in [s0, s1], |t| <= half_t`.
fn window_cells(
    grid: &Grid,
    frame: &Frame,
    s: (f64, f64),
    half_t: f64,
) -> (usize, usize, usize, usize) {
    let (x0, y0, x1, y1) = window_bbox(frame, s, half_t, grid.w, grid.h);
    let b = grid.b;
    (
        x0 / b,
        y0 / b,
        x1.div_ceil(b).min(grid.bw),
        y1.div_ceil(b).min(grid.bh),
    )
}

/// Tool and background gray levels near the tip: means of sampled pixels of blocks away
/// from the outline inside the window (so an uneven backlight does not shift the iso-level).
/// `None` when either side has too few samples.
fn local_levels(
    img: &GrayImage,
    grid: &Grid,
    frame: &Frame,
    s: (f64, f64),
    half_t: f64,
    bands: &mut BandCache,
) -> Option<(f64, f64)> {
    let b = grid.b;
    let (gx0, gy0, gx1, gy1) = window_cells(grid, frame, s, half_t);
    let band = bands.get(grid, (gx0, gy0, gx1, gy1));
    let (mut sd, mut nd, mut sb, mut nb) = (0.0, 0usize, 0.0, 0usize);
    for gj in gy0..gy1 {
        for gi in gx0..gx1 {
            if band.at(gi, gj) {
                continue;
            }
            let (i, j) = (gi * b + b / 2, gj * b + b / 2);
            let Some(v) = img.get(i, j) else { continue };
            match grid.class(gi, gj) {
                0 => {
                    sb += f64::from(v);
                    nb += 1;
                }
                2 => {
                    sd += f64::from(v);
                    nd += 1;
                }
                _ => {}
            }
        }
    }
    (nd >= MIN_LEVEL_SAMPLES && nb >= MIN_LEVEL_SAMPLES).then(|| (sd / nd as f64, sb / nb as f64))
}

/// The level outline points are located at, and the table that makes grey levels light
/// (`None`: the grey levels themselves).
#[derive(Clone, Copy)]
struct Iso<'a> {
    level: f64,
    lut: Option<&'a [f64; LEVELS]>,
}

/// Iso-level crossings along rows and columns inside the tip window, visiting only
/// coarse blocks near the outline.
fn outline_points(
    img: &GrayImage,
    frame: &Frame,
    s: (f64, f64),
    half_t: f64,
    iso: Iso,
    bands: &mut BandCache,
    owner: &Owner,
) -> Vec<EdgePoint> {
    let Iso { level: mid, lut } = iso;
    let grid = owner.grid;
    let (w, h) = (img.width(), img.height());
    let b = grid.b;
    let (gx0, gy0, gx1, gy1) = window_cells(grid, frame, s, half_t);
    let band = bands.get(grid, (gx0, gy0, gx1, gy1));
    let d = img.data();
    let grey = |i: usize, j: usize| f64::from(d[j * w + i]);
    let light = |i: usize, j: usize| lut.map_or(0.0, |t| t[usize::from(d[j * w + i])]);
    let px = |i: usize, j: usize| {
        if lut.is_some() {
            light(i, j)
        } else {
            grey(i, j)
        }
    };
    let mut out = Vec::new();
    let in_window = |p: (f64, f64)| {
        let q = frame.local(p);
        q.0 >= s.0 && q.0 <= s.1 && q.1.abs() <= half_t
    };
    for gj in gy0..gy1 {
        for gi in gx0..gx1 {
            // Skip blocks whose whole neighbourhood is uniformly tool or background.
            if !band.at(gi, gj) {
                continue;
            }
            for j in gj * b..((gj + 1) * b).min(h) {
                for i in gi * b..((gi + 1) * b).min(w) {
                    let a = px(i, j);
                    // Horizontal neighbour.
                    if i + 1 < w && j >= 1 && j + 1 < h {
                        let c = px(i + 1, j);
                        if (a < mid) != (c < mid) {
                            let gx = c - a;
                            let gy = 0.25
                                * (px(i, j + 1) - px(i, j - 1) + px(i + 1, j + 1)
                                    - px(i + 1, j - 1));
                            let g = (gx * gx + gy * gy).sqrt();
                            if gx.abs() >= 0.4 * g {
                                let p = (i as f64 + 0.5 + (mid - a) / gx, j as f64 + 0.5);
                                if in_window(p) && owner.is_tool(p) {
                                    out.push(EdgePoint {
                                        p,
                                        slope: g,
                                        normal: (gx / g, gy / g),
                                    });
                                }
                            }
                        }
                    }
                    // Vertical neighbour.
                    if j + 1 < h && i >= 1 && i + 1 < w {
                        let c = px(i, j + 1);
                        if (a < mid) != (c < mid) {
                            let gy = c - a;
                            let gx = 0.25
                                * (px(i + 1, j) - px(i - 1, j) + px(i + 1, j + 1)
                                    - px(i - 1, j + 1));
                            let g = (gx * gx + gy * gy).sqrt();
                            if gy.abs() >= 0.4 * g {
                                let p = (i as f64 + 0.5, j as f64 + 0.5 + (mid - a) / gy);
                                if in_window(p) && owner.is_tool(p) {
                                    out.push(EdgePoint {
                                        p,
                                        slope: g,
                                        normal: (gx / g, gy / g),
                                    });
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    out
}

/// Canny edges (3.2.5) of the tip window, pasted into a full-size image (debug only).
fn tip_edges(img: &GrayImage, frame: &Frame, s: (f64, f64), half_t: f64) -> GrayImage {
    let (w, h) = (img.width(), img.height());
    let (x0, y0, x1, y1) = window_bbox(frame, s, half_t, w, h);
    let (cw, ch) = (x1 - x0, y1 - y0);
    let mut out = GrayImage::filled(w, h, 0);
    if cw < 3 || ch < 3 {
        return out;
    }
    let mut data = Vec::with_capacity(cw * ch);
    for j in y0..y1 {
        data.extend_from_slice(&img.row(j)[x0..x1]);
    }
    let Ok(crop) = GrayImage::new(cw, ch, data) else {
        return out;
    };
    let e = filters::canny(&crop, 1.0, 100.0, 250.0);
    for (i, j) in e.points() {
        out.set(i + x0, j + y0, 255);
    }
    out
}
