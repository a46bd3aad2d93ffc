//! The tool's outline near the tip: the fit window along the coarse axis, the local tool and
//! background levels in it, and the sub-pixel iso-level crossings along rows and columns
//! inside it (only in coarse blocks near the outline, and only those the tool owns).

use crate::GrayImage;
use crate::filters;
use crate::geom::{EdgePoint, Frame};
use crate::grid::{BandCache, Grid};
use crate::prepare::MAX_BLUR_SIGMA_PX;
use crate::profile::Profile;
use crate::response::LEVELS;

/// The window extends this many (largest) blur sigmas beyond the outline.
const WINDOW_PAD_SIGMAS: f64 = 4.0;
/// The tool and background levels are measured this far behind the tip, px.
const LEVEL_BACK_PX: f64 = 64.0;

/// The fit window along the coarse axis: `s in [-back, margin]`, `|t| <= half_t` (px).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Window {
    /// Back to the first step in width (a torch nozzle, a needle's body), at most the
    /// profile's longest window.
    pub(crate) back: f64,
    /// Beyond the coarse tip.
    pub(crate) margin: f64,
    /// Across the widest part of it.
    pub(crate) half_t: f64,
}

impl Window {
    /// The window of the coarse width `profile` (grid block `bin` px).
    pub(crate) fn of(profile: &Profile, bin: f64) -> Self {
        let back = profile.window_back(bin);
        let half_t =
            profile.max_half_width(back, bin) + WINDOW_PAD_SIGMAS * MAX_BLUR_SIGMA_PX + 2.0 * bin;
        let margin = WINDOW_PAD_SIGMAS * MAX_BLUR_SIGMA_PX + 2.0 * bin;
        Self {
            back,
            margin,
            half_t,
        }
    }

    /// Its extent along the axis, `(s0, s1)`.
    pub(crate) fn s(&self) -> (f64, f64) {
        (-self.back, self.margin)
    }

    /// Local (tool, background) levels near the tip, which set the iso-level: from near the
    /// tip only, so an uneven backlight does not shift the iso-level; from the whole window
    /// when that has too few samples. The outline band of the whole window is computed
    /// first: the level windows lie inside it.
    pub(crate) fn levels(
        &self,
        img: &GrayImage,
        grid: &Grid,
        frame: &Frame,
        profile: &Profile,
        bands: &mut BandCache,
    ) -> Option<(f64, f64)> {
        let bin = grid.b as f64;
        let level_back = self.back.min(LEVEL_BACK_PX);
        let level_half = profile.max_half_width(level_back, bin) + self.margin;
        bands.get(grid, window_cells(grid, frame, self.s(), self.half_t));
        local_levels(
            img,
            grid,
            frame,
            (-level_back, self.margin),
            level_half,
            bands,
        )
        .or_else(|| local_levels(img, grid, frame, self.s(), self.half_t, bands))
    }
}

/// An outline point's owner is looked for this many cells around it.
const OWNER_REACH: i64 = 2;

/// sqrt(2 pi).
const SQRT_2PI: f64 = 2.506_628_274_631_000_7;

/// Fewest pixel samples for a local tool or background level.
const MIN_LEVEL_SAMPLES: usize = 16;

/// Which coarse cells an outline point belongs to: the nearest dark cell around it must be
/// the tool's (so specks and clutter next to the tool add no points).
pub(crate) struct Owner<'a> {
    pub(crate) labels: &'a [u32],
    pub(crate) grid: &'a Grid,
    pub(crate) id: u32,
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
pub(crate) struct Iso<'a> {
    pub(crate) level: f64,
    pub(crate) lut: Option<&'a [f64; LEVELS]>,
}

/// Iso-level crossings along rows and columns inside the tip window, visiting only
/// coarse blocks near the outline.
pub(crate) fn outline_points(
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
pub(crate) fn tip_edges(img: &GrayImage, frame: &Frame, s: (f64, f64), half_t: f64) -> GrayImage {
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

/// The outline points moved by `d` px along their normals (towards the background).
pub(crate) fn shifted(mut pts: Vec<EdgePoint>, d: f64) -> Vec<EdgePoint> {
    if d != 0.0 {
        for e in &mut pts {
            e.p = (e.p.0 + d * e.normal.0, e.p.1 + d * e.normal.1);
        }
    }
    pts
}

/// Total edge spread (blur and pixel), px, from the median peak slope of erf-shaped edges
/// of `contrast` (the slopes' units).
pub(crate) fn edge_sigma(pts: &[EdgePoint], contrast: f64) -> f64 {
    let slopes: Vec<f64> = pts.iter().map(|e| e.slope).collect();
    let slope = crate::fit::median_of(&slopes).max(1e-12);
    (contrast / (SQRT_2PI * slope)).clamp(0.4, MAX_BLUR_SIGMA_PX * 2.0)
}

/// What locating the outline needs besides the axis and the level: the image, the fit
/// window and the tool's cells.
pub(crate) struct Outliner<'a> {
    pub(crate) img: &'a GrayImage,
    pub(crate) win: Window,
    pub(crate) owner: Owner<'a>,
}

impl Outliner<'_> {
    /// The outline at `iso` in the window along `frame`.
    pub(crate) fn points(&self, frame: &Frame, iso: Iso, bands: &mut BandCache) -> Vec<EdgePoint> {
        outline_points(
            self.img,
            frame,
            self.win.s(),
            self.win.half_t,
            iso,
            bands,
            &self.owner,
        )
    }
}
