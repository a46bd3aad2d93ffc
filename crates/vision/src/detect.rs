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
use crate::error::VisionError;
use crate::histogram::{Threshold, histogram_sampled, valley_threshold};
use crate::keypoint::{optimise_tip, tool_direction};
use crate::mask::Mask;
use crate::subpixel;
use crate::thinning::thin;
use crate::{GrayImage, filters};

/// Smallest image side accepted, pixels.
pub const MIN_IMAGE_SIDE: usize = 32;
/// From this image side on the histogram samples every second row and column.
const HIST_SAMPLING_MIN_SIDE: usize = 1024;
/// Coarse grid cells per image side the block size aims at.
const COARSE_TARGET_CELLS: usize = 256;
/// Largest coarse block size, pixels.
const MAX_BLOCK: usize = 8;
/// Dark objects smaller than this (pixels) are ignored as dust.
const MIN_OBJECT_AREA_PX: usize = 150;
/// Largest blur the refinement margins are sized for, pixels.
pub(crate) const MAX_BLUR_SIGMA_PX: f64 = 3.0;
/// The tip window reaches at least this far behind the shoulder, px: a thin tool's
/// 0.75 x width alone would leave too little straight shank for the side lines.
const MIN_WINDOW_BACK_PX: f64 = 24.0;
/// Fewest pixel samples for a local tool or background level.
const MIN_LEVEL_SAMPLES: usize = 16;
/// Corner exclusion: this many blur sigmas plus [`CORNER_PAD_PX`].
pub(crate) const CORNER_SIGMAS: f64 = 2.5;
/// Constant part of the corner exclusion, pixels.
pub(crate) const CORNER_PAD_PX: f64 = 1.0;
/// If the refined axis turns by more than this from the coarse one, the outline is sampled again, deg.
const RESAMPLE_ANGLE_DEG: f64 = 2.0;
/// The detected tool tip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Tip u, pixels (sub-pixel; pixel (i, j) covers [i, i+1) x [j, j+1)).
    pub u: f64,
    /// Tip v, pixels.
    pub v: f64,
    /// Direction the tool points (shank to tip), degrees from +u towards +v, in [0, 360).
    pub direction_deg: f64,
    /// Confidence in [0, 1]: how well the outline matches a symmetric tool model.
    pub confidence: f64,
}

/// Which end shape the refinement recognised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TipKind {
    /// Two flanks meeting at an apex.
    Cone,
    /// Flanks ending in a flat edge.
    Chisel,
    /// A rounded end.
    Rounded,
}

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
}

/// Finds the tool tip. See the module documentation.
pub fn detect(img: &GrayImage) -> Result<Detection, VisionError> {
    run(img, None)
}

/// Like [`detect`], also returning the intermediate images (binary, edges, skeleton) and
/// points; the debug output is filled as far as the pipeline got.
pub fn detect_with_debug(img: &GrayImage) -> (Result<Detection, VisionError>, DebugImages) {
    let mut dbg = DebugImages::default();
    let r = run(img, Some(&mut dbg));
    (r, dbg)
}

/// Orthonormal frame along the tool axis: `s` along `d` (to the tip), `t` along `n`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Frame {
    pub(crate) o: (f64, f64),
    pub(crate) d: (f64, f64),
}

impl Frame {
    fn n(&self) -> (f64, f64) {
        (-self.d.1, self.d.0)
    }
    pub(crate) fn local(&self, p: (f64, f64)) -> (f64, f64) {
        let (x, y) = (p.0 - self.o.0, p.1 - self.o.1);
        let n = self.n();
        (x * self.d.0 + y * self.d.1, x * n.0 + y * n.1)
    }
    pub(crate) fn image(&self, q: (f64, f64)) -> (f64, f64) {
        let n = self.n();
        (
            self.o.0 + q.0 * self.d.0 + q.1 * n.0,
            self.o.1 + q.0 * self.d.1 + q.1 * n.1,
        )
    }
}

/// One sub-pixel outline point.
#[derive(Debug, Clone, Copy)]
pub(crate) struct EdgePoint {
    pub(crate) p: (f64, f64),
    /// Intensity slope across the edge (gray levels / px, along the edge normal).
    pub(crate) slope: f64,
}

fn run(img: &GrayImage, mut dbg: Option<&mut DebugImages>) -> Result<Detection, VisionError> {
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
    if let Some(d) = dbg.as_deref_mut() {
        d.threshold = Some(thr);
        d.binary = Some(crate::histogram::binarize(img, thr.level).to_image());
    }

    // Coarse grid: dark-pixel counts per block (one pass over the image).
    let b = (w.min(h) / COARSE_TARGET_CELLS).clamp(1, MAX_BLOCK);
    let grid = Grid::new(img, b, thr.level);
    if let Some(d) = dbg.as_deref_mut() {
        d.block = b;
    }

    // The tool: the one significant connected dark object.
    let dark_mask = Mask::from_fn(grid.bw, grid.bh, |i, j| grid.is_dark(i, j));
    let labels = label(&dark_mask);
    let min_cells = MIN_OBJECT_AREA_PX.div_ceil(b * b).max(2);
    let big: Vec<usize> = (0..labels.count)
        .filter(|&k| labels.sizes[k] >= min_cells)
        .collect();
    if big.is_empty() {
        return Err(VisionError::NoDarkObject);
    }
    if big.len() > 1 {
        return Err(VisionError::SeveralObjects { count: big.len() });
    }
    let id = big[0] as u32 + 1;
    let cells: Vec<(usize, usize)> = (0..grid.bw * grid.bh)
        .filter(|&k| labels.labels[k] == id)
        .map(|k| (k % grid.bw, k / grid.bw))
        .collect();

    // Thinning (3.2.7-3.2.8) of the coarse silhouette and its largest Hough line (3.3.1.2).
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
    let skeleton = thin(&crop);
    if let Some(d) = dbg.as_deref_mut() {
        let mut sk = GrayImage::filled(w, h, 0);
        for (i, j) in skeleton.points() {
            let (gi, gj) = (i + cx0 - 1, j + cy0 - 1);
            for y in gj * b..((gj + 1) * b).min(h) {
                for x in gi * b..((gi + 1) * b).min(w) {
                    sk.set(x, y, 255);
                }
            }
        }
        d.skeleton = Some(sk);
    }
    let line = tool_direction(&skeleton).ok_or(VisionError::TipNotMeasurable {
        reason: "the silhouette has no skeleton",
    })?;
    let mut axis_rad = shank_direction(&grid, &labels.labels, id, &cells)
        .unwrap_or_else(|| line.line_direction_deg().to_radians());

    // Orientation: the tip is the end without border contact (3.3.2).
    let centers: Vec<(f64, f64)> = cells.iter().map(|&(i, j)| grid.cell_center(i, j)).collect();
    let centroid = centers
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let centroid = (
        centroid.0 / centers.len() as f64,
        centroid.1 / centers.len() as f64,
    );
    let f0 = Frame {
        o: centroid,
        d: (libm::cos(axis_rad), libm::sin(axis_rad)),
    };
    let s_of: Vec<f64> = centers.iter().map(|&p| f0.local(p).0).collect();
    let smin = s_of.iter().copied().fold(f64::MAX, f64::min);
    let smax = s_of.iter().copied().fold(f64::MIN, f64::max);
    let length = (smax - smin).max(b as f64);
    let area_px = (cells.len() * b * b) as f64;
    let width_est = area_px / length;
    let zone = (1.5 * width_est).max(2.0 * b as f64).min(0.4 * length);
    let (mut c_lo, mut c_hi) = (0usize, 0usize);
    for (k, &(i, j)) in cells.iter().enumerate() {
        if i == 0 || j == 0 || i + 1 == grid.bw || j + 1 == grid.bh {
            if s_of[k] < smin + zone {
                c_lo += 1;
            }
            if s_of[k] > smax - zone {
                c_hi += 1;
            }
        }
    }
    match (c_lo > 0, c_hi > 0) {
        (false, false) => return Err(VisionError::NotAtBorder),
        (true, true) => {
            let reach = (c_lo.min(c_hi) * b) as f64;
            return Err(if reach >= 0.5 * width_est {
                VisionError::NoTipInView
            } else {
                VisionError::TipOutsideImage
            });
        }
        (false, true) => axis_rad += std::f64::consts::PI,
        (true, false) => {}
    }
    // 3.3.2-3.3.3 on the coarse cells: extreme point and mean of its neighbours.
    let coarse_tip =
        optimise_tip(&centers, centroid, axis_rad, b as f64).ok_or(VisionError::NoDarkObject)?;
    if let Some(d) = dbg.as_deref_mut() {
        d.coarse_tip = Some(coarse_tip);
    }
    let frame = Frame {
        o: coarse_tip,
        d: (libm::cos(axis_rad), libm::sin(axis_rad)),
    };

    // Coarse width profile along the axis -> shank width and shoulder position.
    let bin = b as f64;
    let nbins = ((length / bin).ceil() as usize + 2).min(100_000);
    // Extent across the axis per bin (robust against cell/bin aliasing).
    let mut lo_t = vec![f64::MAX; nbins];
    let mut hi_t = vec![f64::MIN; nbins];
    for &p in &centers {
        let q = frame.local(p);
        let s = -q.0;
        if s >= -bin {
            let k = ((s + bin) / bin) as usize;
            if k < nbins {
                lo_t[k] = lo_t[k].min(q.1);
                hi_t[k] = hi_t[k].max(q.1);
            }
        }
    }
    let widths: Vec<f64> = (0..nbins)
        .map(|k| {
            if hi_t[k] >= lo_t[k] {
                hi_t[k] - lo_t[k] + bin
            } else {
                0.0
            }
        })
        .collect();
    let look = ((4.0 * width_est / bin) as usize + 2).min(nbins);
    let w_max = widths[..look]
        .iter()
        .copied()
        .fold(0.0, f64::max)
        .max(2.0 * bin);
    let shoulder_bin = (0..look).find(|&k| widths[k] >= 0.9 * w_max).unwrap_or(0);
    let shoulder_back = (shoulder_bin as f64 * bin - bin).max(0.0); // distance tip -> shoulder
    let half_w0 = 0.5 * w_max;
    let margin = 6.0 * MAX_BLUR_SIGMA_PX.min(2.5) + 2.0 * bin;
    let back =
        (shoulder_back + (0.75 * w_max).max(MIN_WINDOW_BACK_PX) + 2.0 * bin).min(length + bin);

    // Local levels near the tip set the iso-level (half way between tool and background).
    let reach = ((3.0 * MAX_BLUR_SIGMA_PX) / bin).ceil() as usize;
    let band = grid.edge_band(reach);
    let (dark, bright) = local_levels(
        img,
        &grid,
        &frame,
        (-back, margin + half_w0),
        2.0 * half_w0 + margin,
        &band,
    )
    .unwrap_or((dark, bright));
    let mid = 0.5 * (dark + bright);

    // Sub-pixel outline points in the tip window.
    let contrast = bright - dark;
    let mut frame = frame;
    let mut pass = 0;
    let refined = loop {
        let pts = outline_points(
            img,
            &grid,
            &frame,
            (-back, margin),
            half_w0 + margin,
            mid,
            &band,
        );
        if let Some(d) = dbg.as_deref_mut() {
            d.edge_points = pts.iter().map(|e| e.p).collect();
        }
        let refined = subpixel::refine(&pts, &frame, half_w0, shoulder_back, bin, contrast)?;
        let turn = (refined.dir.0 * frame.d.0 + refined.dir.1 * frame.d.1).clamp(-1.0, 1.0);
        pass += 1;
        if pass >= 3 || libm::acos(turn).to_degrees() < RESAMPLE_ANGLE_DEG {
            break refined;
        }
        let f = Frame {
            o: refined.axis_o,
            d: refined.dir,
        };
        let s0 = f.local(frame.o).0;
        frame = Frame {
            o: f.image((s0, 0.0)),
            d: refined.dir,
        };
    };
    if let Some(d) = dbg.as_deref_mut() {
        d.edges = Some(tip_edges(img, &frame, (-back, margin), half_w0 + margin));
    }
    if let Some(d) = dbg {
        d.tip_kind = Some(refined.kind);
    }
    let (u, v) = refined.tip;
    let keep_off = CORNER_SIGMAS * refined.sigma + CORNER_PAD_PX;
    if !(u.is_finite() && v.is_finite()) {
        return Err(VisionError::TipNotMeasurable {
            reason: "the fit did not converge",
        });
    }
    if u < keep_off || v < keep_off || u > w as f64 - keep_off || v > h as f64 - keep_off {
        return Err(VisionError::TipOutsideImage);
    }
    let mut dir = libm::atan2(refined.dir.1, refined.dir.0).to_degrees();
    if dir < 0.0 {
        dir += 360.0;
    }
    if dir >= 360.0 {
        dir -= 360.0;
    }
    Ok(Detection {
        u,
        v,
        direction_deg: dir,
        confidence: refined.confidence,
    })
}

/// Direction (radians, modulo pi) of the shank from the coarse outline: the strongest pair of
/// nearly parallel Hough lines of the silhouette's boundary (image borders excluded) that lie
/// at least a third of the mean width apart. `None` when there is no such pair; the skeleton
/// direction of thesis 3.3.1.2 is used then.
fn shank_direction(grid: &Grid, labels: &[u32], id: u32, cells: &[(usize, usize)]) -> Option<f64> {
    let inside = |i: i64, j: i64| {
        i >= 0
            && j >= 0
            && (i as usize) < grid.bw
            && (j as usize) < grid.bh
            && labels[j as usize * grid.bw + i as usize] == id
    };
    let in_grid =
        |i: i64, j: i64| i >= 0 && j >= 0 && (i as usize) < grid.bw && (j as usize) < grid.bh;
    let boundary: Vec<(f64, f64)> = cells
        .iter()
        .filter(|&&(i, j)| {
            let (i, j) = (i as i64, j as i64);
            [(1, 0), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .any(|&(di, dj)| in_grid(i + di, j + dj) && !inside(i + di, j + dj))
        })
        .map(|&(i, j)| (i as f64, j as f64))
        .collect();
    if boundary.len() < 8 {
        return None;
    }
    let acc = crate::hough::hough_lines(&boundary);
    let lines = acc.lines(6.0);
    let mean_width = cells.len() as f64 / (boundary.len() as f64 * 0.5).max(1.0);
    let mut best: Option<(u32, f64)> = None;
    for (a, la) in lines.iter().enumerate().take(40) {
        for lb in lines.iter().skip(a + 1).take(40) {
            let mut dt = (la.theta_deg - lb.theta_deg).abs();
            let flipped = dt > 90.0;
            if flipped {
                dt = 180.0 - dt;
            }
            if dt > PARALLEL_TOL_DEG {
                continue;
            }
            let rb = if flipped { -lb.r } else { lb.r };
            if (la.r - rb).abs() < mean_width / 3.0 {
                continue;
            }
            let score = la.votes.min(lb.votes);
            if best.is_none_or(|b| score > b.0) {
                let (ta, mut tb) = (la.theta_deg, lb.theta_deg);
                if flipped {
                    tb += if tb < ta { 180.0 } else { -180.0 };
                }
                best = Some((score, 0.5 * (ta + tb) + 90.0));
            }
        }
    }
    best.map(|(_, deg)| deg.to_radians())
}

/// Two boundary lines count as the parallel shank sides within this angle, degrees.
const PARALLEL_TOL_DEG: f64 = 4.0;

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

/// Dark-pixel counts on a grid of `b x b` blocks.
struct Grid {
    b: usize,
    /// Rows counted: every `row_step`-th.
    row_step: usize,
    bw: usize,
    bh: usize,
    w: usize,
    h: usize,
    counts: Vec<u16>,
}

impl Grid {
    fn new(img: &GrayImage, b: usize, level: u8) -> Self {
        let (w, h) = (img.width(), img.height());
        let (bw, bh) = (w.div_ceil(b), h.div_ceil(b));
        let mut counts = vec![0u16; bw * bh];
        let mut dark = vec![0u8; w];
        // Blocks of 4 px and more: every second row is counted (the outline band around
        // mixed blocks is wide enough to cover what a skipped row hides).
        let row_step = if b >= 4 { 2 } else { 1 };
        for j in (0..h).step_by(row_step) {
            // Compare into a 0/1 buffer (vectorises), then add up per block.
            for (d, &p) in dark.iter_mut().zip(img.row(j)) {
                *d = u8::from(p <= level);
            }
            let crow = &mut counts[(j / b) * bw..(j / b + 1) * bw];
            if b == 8 {
                let mut chunks = dark.chunks_exact(8);
                for (c, chunk) in crow.iter_mut().zip(&mut chunks) {
                    let mut bytes = [0u8; 8];
                    bytes.copy_from_slice(chunk);
                    // Bytes are 0 or 1, so the byte sum is the top byte of x * 0x0101...01.
                    let x = u64::from_le_bytes(bytes);
                    *c += (x.wrapping_mul(0x0101_0101_0101_0101) >> 56) as u16;
                }
                if let Some(c) = crow.get_mut(w / 8) {
                    *c += chunks
                        .remainder()
                        .iter()
                        .map(|&v| u16::from(v))
                        .sum::<u16>();
                }
            } else {
                for (c, chunk) in crow.iter_mut().zip(dark.chunks(b)) {
                    *c += chunk.iter().map(|&v| u16::from(v)).sum::<u16>();
                }
            }
        }
        Self {
            b,
            row_step,
            bw,
            bh,
            w,
            h,
            counts,
        }
    }

    /// Number of counted pixels of block `(i, j)`.
    fn area(&self, i: usize, j: usize) -> u16 {
        let cw = (self.w - i * self.b).min(self.b);
        let ch = (self.h - j * self.b).min(self.b);
        (cw * ch.div_ceil(self.row_step)) as u16
    }

    fn is_dark(&self, i: usize, j: usize) -> bool {
        2 * self.counts[j * self.bw + i] > self.area(i, j)
    }

    /// 0 = no dark pixel, 2 = all dark, 1 = mixed.
    fn class(&self, i: usize, j: usize) -> u8 {
        let c = self.counts[j * self.bw + i];
        if c == 0 {
            0
        } else if c == self.area(i, j) {
            2
        } else {
            1
        }
    }

    /// Cells within `reach` cells (Chebyshev distance) of a change of class: where the
    /// outline can be. Linear time (separable running maximum).
    fn edge_band(&self, reach: usize) -> Vec<bool> {
        let (bw, bh) = (self.bw, self.bh);
        let mut change = vec![false; bw * bh];
        for j in 0..bh {
            for i in 0..bw {
                let own = self.class(i, j);
                let mut c = own == 1;
                for (di, dj) in [(1i64, 0i64), (0, 1), (1, 1), (1, -1)] {
                    let (ni, nj) = (i as i64 + di, j as i64 + dj);
                    if ni >= 0 && nj >= 0 && (ni as usize) < bw && (nj as usize) < bh {
                        let other = self.class(ni as usize, nj as usize);
                        if other != own {
                            c = true;
                            change[nj as usize * bw + ni as usize] = true;
                        }
                    }
                }
                if c {
                    change[j * bw + i] = true;
                }
            }
        }
        // Dilate rows, then columns, with prefix counts.
        let dilate =
            |src: &[bool], len: usize, count: usize, stride: usize, step: usize| -> Vec<bool> {
                let mut out = vec![false; src.len()];
                let mut prefix = vec![0u32; len + 1];
                for line in 0..count {
                    for k in 0..len {
                        prefix[k + 1] = prefix[k] + u32::from(src[line * stride + k * step]);
                    }
                    for k in 0..len {
                        let lo = k.saturating_sub(reach);
                        let hi = (k + reach + 1).min(len);
                        out[line * stride + k * step] = prefix[hi] > prefix[lo];
                    }
                }
                out
            };
        let rows = dilate(&change, bw, bh, bw, 1);
        dilate(&rows, bh, bw, 1, bw)
    }

    fn cell_center(&self, i: usize, j: usize) -> (f64, f64) {
        let x = (i * self.b) as f64 + 0.5 * ((self.w - i * self.b).min(self.b)) as f64;
        let y = (j * self.b) as f64 + 0.5 * ((self.h - j * self.b).min(self.b)) as f64;
        (x, y)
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

/// Tool and background gray levels near the tip: means of sampled pixels of blocks away
/// from the outline inside the window (so an uneven backlight does not shift the iso-level).
/// `None` when either side has too few samples.
fn local_levels(
    img: &GrayImage,
    grid: &Grid,
    frame: &Frame,
    s: (f64, f64),
    half_t: f64,
    band: &[bool],
) -> Option<(f64, f64)> {
    let (w, h) = (img.width(), img.height());
    let (x0, y0, x1, y1) = window_bbox(frame, s, half_t, w, h);
    let b = grid.b;
    let (gx0, gy0) = (x0 / b, y0 / b);
    let (gx1, gy1) = (x1.div_ceil(b).min(grid.bw), y1.div_ceil(b).min(grid.bh));
    let (mut sd, mut nd, mut sb, mut nb) = (0.0, 0usize, 0.0, 0usize);
    for gj in gy0..gy1 {
        for gi in gx0..gx1 {
            if band[gj * grid.bw + gi] {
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

/// Iso-level crossings along rows and columns inside the tip window, visiting only
/// coarse blocks near the outline.
fn outline_points(
    img: &GrayImage,
    grid: &Grid,
    frame: &Frame,
    s: (f64, f64),
    half_t: f64,
    mid: f64,
    band: &[bool],
) -> Vec<EdgePoint> {
    let (w, h) = (img.width(), img.height());
    let (x0, y0, x1, y1) = window_bbox(frame, s, half_t, w, h);
    let b = grid.b;
    let (gx0, gy0) = (x0 / b, y0 / b);
    let (gx1, gy1) = (x1.div_ceil(b).min(grid.bw), y1.div_ceil(b).min(grid.bh));
    let d = img.data();
    let px = |i: usize, j: usize| f64::from(d[j * w + i]);
    let mut out = Vec::new();
    let in_window = |p: (f64, f64)| {
        let q = frame.local(p);
        q.0 >= s.0 && q.0 <= s.1 && q.1.abs() <= half_t
    };
    for gj in gy0..gy1 {
        for gi in gx0..gx1 {
            // Skip blocks whose whole neighbourhood is uniformly tool or background.
            if !band[gj * grid.bw + gi] {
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
                                if in_window(p) {
                                    out.push(EdgePoint { p, slope: g });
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
                                if in_window(p) {
                                    out.push(EdgePoint { p, slope: g });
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
