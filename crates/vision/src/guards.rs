//! The checks a fitted tip must pass before it is taken for the tool's end: a silhouette cut
//! by the image border or lengthwise is refused (issue 25), and a tip far from the coarse
//! silhouette's end (a wrong model or segment) gets a sigma of at least that distance.

use crate::coarse::Coarse;
use crate::endfit::{CORNER_PAD_PX, CORNER_SIGMAS, Refined};
use crate::error::VisionError;
use crate::geom::TipKind;
use crate::grid::Grid;
use crate::prepare::Prepared;

/// An apex on a silhouette reaching less far into the view than its border contact is
/// long: a corner of something cut by the border (a rod entering with one corner in view),
/// whose outline there is the border's, not a tip's; so is an apex on a silhouette whose
/// border contact runs along its axis rather than across it: a tool cut lengthwise by the
/// border (issue 25). A tool wider than the view needs both sides of its end fitted.
pub(crate) fn refuse_cut_end(
    r: &Refined,
    prep: &Prepared,
    coarse: &Coarse,
) -> Result<(), VisionError> {
    let cand = &prep.cand;
    if r.kind == TipKind::Cone
        && !prep.wide
        && (cand.reach < STUB_REACH_SHARE * cand.contact_cells as f64
            || contact_along_axis(&coarse.centres, &coarse.border, r.dir))
    {
        return Err(VisionError::TipNotMeasurable {
            reason: "the tool's border contact runs along its axis, like a tool cut lengthwise by the border; move the tool further into view",
        });
    }
    // A tool wider than the view whose contact lies on two sides of the image, with a
    // right-angled apex: a rod cut lengthwise by one border and entering through the other
    // shows its end's corner in a wedge of the view exactly as a 45 deg cone's apex would
    // (issue 14's f7, seed 3706: 165 px off with a 95 % radius of 0.04 px). One image
    // cannot tell the two apart.
    if prep.wide && corner_like(r) && contact_sides(prep) >= 2 && wedge_filled(r, prep) {
        return Err(VisionError::TipNotMeasurable {
            reason: "a tool wider than the view touches two sides of the image: the corner of a rod cut lengthwise by the border looks like an apex; move the tool further into view",
        });
    }
    if prep.wide && !r.sides {
        return Err(VisionError::TipNotMeasurable {
            reason: "the tool is wider than most of the view",
        });
    }
    Ok(())
}

/// A side of the image holds part of the tool's border contact when this many of the
/// tool's cells lie on it (a flank ending a cell or two past an image corner does not count).
const SIDE_CONTACT_CELLS: usize = 3;

/// A rod's corner seen from the side is a right angle: a cone's half angle this close
/// to 45 deg, deg, could be one (projection and blur bend it by a few degrees).
const CORNER_HALF_TOL_DEG: f64 = 8.0;

/// Whether the fitted end is an apex whose flanks meet about as a rod's end face meets
/// its side.
fn corner_like(r: &Refined) -> bool {
    r.kind == TipKind::Cone
        && r.apex_half_deg
            .is_some_and(|h| (h - 45.0).abs() <= CORNER_HALF_TOL_DEG)
}

/// The wedge between an apex's flanks, narrowed by this much on each side, deg, and
/// without the cells this close to the apex, px (blur rounds it) ...
const WEDGE_MARGIN_DEG: f64 = 5.0;
const WEDGE_SKIP_PX: f64 = 24.0;
/// ... is filled by a rod's corner wherever it is in view; a cone on a rod whose shoulder
/// is in view leaves background in it. Filled means this share of its cells is the tool.
const WEDGE_FILLED_SHARE: f64 = 0.97;

/// Whether the tool fills the part of its apex's wedge that is in view, as the corner of a
/// rod cut lengthwise does (and a cone wider than the view, which one image cannot tell
/// from it).
fn wedge_filled(r: &Refined, prep: &Prepared) -> bool {
    let Some(half) = r.apex_half_deg else {
        return false;
    };
    let cos_in = libm::cos((half - WEDGE_MARGIN_DEG).max(1.0).to_radians());
    let (g, labels) = (&prep.grid, &prep.labels.labels);
    let (mut inside, mut tool) = (0usize, 0usize);
    for j in 0..g.bh {
        for i in 0..g.bw {
            let c = g.cell_center(i, j);
            let (x, y) = (c.0 - r.tip.0, c.1 - r.tip.1);
            let d = libm::hypot(x, y);
            // Behind the apex: against the direction it points in.
            if d < WEDGE_SKIP_PX || -(x * r.dir.0 + y * r.dir.1) < cos_in * d {
                continue;
            }
            inside += 1;
            tool += usize::from(labels[j * g.bw + i] == prep.cand.id);
        }
    }
    inside > 0 && tool as f64 >= WEDGE_FILLED_SHARE * inside as f64
}

/// How many sides of the image the tool's border contact lies on.
fn contact_sides(prep: &Prepared) -> usize {
    let g = &prep.grid;
    let mut on = [0usize; 4];
    for &(i, j) in &prep.cells {
        on[0] += usize::from(i == 0);
        on[1] += usize::from(i + 1 == g.bw);
        on[2] += usize::from(j == 0);
        on[3] += usize::from(j + 1 == g.bh);
    }
    on.iter().filter(|&&n| n >= SIDE_CONTACT_CELLS).count()
}

/// The tip's sigma, at least its distance from the coarse silhouette's end when that is
/// far (a wrong model or segment, so no consumer takes it for an accurate tip); `sigma` is
/// the edge blur, px.
pub(crate) fn sigma_off_the_end(r: &Refined, prep: &Prepared, coarse: &Coarse, sigma: f64) -> f64 {
    let (grid, bin) = (&prep.grid, prep.grid.b as f64);
    let (u, v) = r.tip;
    let coarse_tip = coarse.frame.o;
    let gap_tol = coarse_gap_tol(bin, sigma);
    let gap = gap_to_tool(grid, &prep.labels.labels, prep.cand.id, (u, v), gap_tol)
        .unwrap_or_else(|| ((u - coarse_tip.0).powi(2) + (v - coarse_tip.1).powi(2)).sqrt());
    let mut sigma_px = if gap > gap_tol {
        r.sigma_px.max(gap)
    } else {
        r.sigma_px
    };
    // The tip is the tool's end along its own direction: tool cells well beyond it mean the
    // fit measured some other corner of the silhouette; that distance becomes its sigma.
    let beyond = coarse
        .centres
        .iter()
        .map(|&c| (c.0 - u) * r.dir.0 + (c.1 - v) * r.dir.1)
        .fold(f64::MIN, f64::max);
    let beyond = beyond - r.ahead_px;
    if beyond > gap_tol {
        sigma_px = sigma_px.max(beyond);
    }
    // An end with a front (flat, chisel) ends where its coarse silhouette does: only an apex
    // sets its coarse end back (by its blur over the sine of its half angle). A front far
    // from the coarse end, on an axis turned well away from the coarse one, is a wrong model
    // (a cone's flank taken for a chisel's front). A tool wider than the view has no coarse
    // end to compare with (its fit is checked by the two first-tip strategies).
    let coarse_dir = coarse.frame.d;
    let front_gap = ((u - coarse_tip.0).powi(2) + (v - coarse_tip.1).powi(2)).sqrt();
    let turn = (r.dir.0 * coarse_dir.0 + r.dir.1 * coarse_dir.1).clamp(-1.0, 1.0);
    if !prep.wide
        && matches!(r.kind, TipKind::Chisel | TipKind::Flat)
        && libm::acos(turn).to_degrees() > FRONT_TURN_DEG
        && front_gap > FRONT_GAP_BLOCKS * bin + FRONT_GAP_SIGMAS * sigma
    {
        sigma_px = sigma_px.max(front_gap);
    }
    sigma_px
}

/// Refuses a tip that did not converge, one within a corner's reach of the image border
/// (`w x h`), and an end cut by the border (a rod's corner in view, an end half outside a
/// crop: the outline's corner there is no tip; issue 25, issue 14's f7 gave one 164 px off).
pub(crate) fn refuse_outside(
    r: &Refined,
    prep: &Prepared,
    coarse: &Coarse,
    (w, h): (usize, usize),
    sigma: f64,
) -> Result<(), VisionError> {
    let (u, v) = r.tip;
    let keep_off = CORNER_SIGMAS * sigma + CORNER_PAD_PX;
    if !(u.is_finite() && v.is_finite()) {
        return Err(VisionError::TipNotMeasurable {
            reason: "the fit did not converge",
        });
    }
    let bin = prep.grid.b as f64;
    let inside = |(x, y): (f64, f64), by: f64| {
        x >= by && y >= by && x <= w as f64 - by && y <= h as f64 - by
    };
    if !inside((u, v), keep_off) {
        // A tip fitted far outside a silhouette whose end lies well inside the view is an
        // end no model fits (a wire's parallel sides taken for a cone's flanks), not a tool
        // to jog.
        let gap_tol = coarse_gap_tol(bin, sigma);
        let c = coarse.frame.o;
        if inside(c, gap_tol) && libm::hypot(u - c.0, v - c.1) > gap_tol {
            return Err(VisionError::TipNotMeasurable {
                reason: "no end model fits the silhouette's end",
            });
        }
        return Err(VisionError::TipOutsideImage);
    }
    let end_half = coarse
        .profile
        .max_half_width(coarse.profile.window_back(bin), bin);
    if end_cut_by_border(
        &coarse.centres,
        &coarse.border,
        (u, v),
        r.dir,
        end_half,
        bin,
    ) {
        return Err(VisionError::TipOutsideImage);
    }
    Ok(())
}

/// The fine tip may lie this many blocks (plus [`COARSE_GAP_SIGMAS`] blur sigmas) from the
/// coarse one: a cell is dark from half coverage on, and blur rounds a sharp apex off.
const COARSE_GAP_BLOCKS: f64 = 4.0;

/// See [`COARSE_GAP_BLOCKS`].
const COARSE_GAP_SIGMAS: f64 = 8.0;

/// How far the fine tip may lie from the coarse one on a grid of `bin` px blocks under an
/// edge blur of `sigma` px (see [`COARSE_GAP_BLOCKS`]).
fn coarse_gap_tol(bin: f64, sigma: f64) -> f64 {
    COARSE_GAP_BLOCKS * bin + COARSE_GAP_SIGMAS * sigma
}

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

/// An apex on a tool whose border contact spreads more than this many times as far along
/// its axis as across it (a tool entering within 14 deg of the border) is refused as a
/// corner of a tool cut lengthwise.
const CONTACT_ALONG_SHARE: f64 = 4.0;

/// An apex closer to its border contact's centre than this share of the contact's length
/// has no shank in view: a right-angled corner cut by the border gives at most 0.6, a
/// whole 45 deg cone with its shank's start in view more.
const STUB_REACH_SHARE: f64 = 0.65;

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
