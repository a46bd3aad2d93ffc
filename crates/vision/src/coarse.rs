//! The coarse tool axis and tip on the grid (thesis 3.3.3): from the border contact towards
//! the farthest cells, then the midline of the width profile near the tip, and the
//! outermost cell along it; plus the skeleton of the coarse silhouette (3.2.7-3.2.8) for
//! display.

use crate::GrayImage;
use crate::geom::Frame;
use crate::mask::Mask;
use crate::prepare::Prepared;
use crate::profile::Profile;

/// Cells at least this share of the farthest cell's distance from the contact make the
/// first tip estimate.
const FAR_SHARE: f64 = 0.92;
/// Rounds of the midline's correction of the axis.
const MIDLINE_ROUNDS: usize = 3;

/// How the first tip estimate is found among the tool's coarse cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum FirstTip {
    /// Farthest from the centre of the border contact (thesis 3.3.3).
    FromContactCentre,
    /// Farthest from the border contact measured inside the object (for tools wider than
    /// the view, whose contact centre says little).
    InsideFromContact,
}

/// The coarse silhouette's axis and end.
pub(crate) struct Coarse {
    /// Along the coarse axis, origin at the coarse tip.
    pub(crate) frame: Frame,
    /// The width profile along it.
    pub(crate) profile: Profile,
    /// The tool's cell centres, px, and whether each lies on the image border.
    pub(crate) centres: Vec<(f64, f64)>,
    pub(crate) border: Vec<bool>,
}

impl Coarse {
    /// The coarse axis and tip of the prepared silhouette, starting from `first_tip`.
    pub(crate) fn of(prep: &Prepared, first_tip: FirstTip) -> Self {
        let Prepared {
            grid,
            labels,
            cand,
            cells,
            ..
        } = prep;
        let bin = grid.b as f64;
        let at_border =
            |(i, j): (usize, usize)| i == 0 || j == 0 || i + 1 == grid.bw || j + 1 == grid.bh;
        // Cell centres and border flags, once (the profile passes below go over them often).
        let centres: Vec<(f64, f64)> = cells.iter().map(|&(i, j)| grid.cell_center(i, j)).collect();
        let border: Vec<bool> = cells.iter().map(|&c| at_border(c)).collect();
        // Thesis 3.3.3: the mean of the cells nearly as far as the farthest one (both corners
        // of a flat end, the cap of a ball), so the first axis points at the end's centre.
        let inside = match first_tip {
            FirstTip::FromContactCentre => None,
            FirstTip::InsideFromContact => Some(crate::select::contact_distance(
                labels, grid.bw, grid.bh, cand.id, cells,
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
        for &(i, j) in cells {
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
            grid.cell_center(cand.far.0, cand.far.1)
        };
        let contact = (cand.contact.0 * bin, cand.contact.1 * bin);
        let (dx, dy) = (tip0.0 - contact.0, tip0.1 - contact.1);
        let dn = (dx * dx + dy * dy).sqrt().max(1e-9);
        let mut frame = Frame {
            o: tip0,
            d: (dx / dn, dy / dn),
        };
        // Then the midline of the width profile near the tip (bins cut by the image border
        // left out), a few times.
        for _ in 0..MIDLINE_ROUNDS {
            let profile = Profile::of(&centres, &border, &frame, bin);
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
        let profile = Profile::of(&centres, &border, &frame, bin);
        Self {
            frame,
            profile,
            centres,
            border,
        }
    }
}

/// The skeleton of the coarse silhouette (thesis 3.2.7-3.2.8), drawn at full size
/// `w x h` (display only).
pub(crate) fn skeleton(prep: &Prepared, w: usize, h: usize) -> GrayImage {
    let Prepared {
        grid,
        labels,
        cand,
        cells,
        ..
    } = prep;
    let (b, id) = (grid.b, cand.id);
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
    sk
}
