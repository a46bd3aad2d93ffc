//! The coarse grid of the detector: dark-pixel counts per block, block classes and the
//! band of blocks near the outline.

use crate::GrayImage;

/// Dark-pixel counts on a grid of `b x b` blocks.
pub(crate) struct Grid {
    pub(crate) b: usize,
    /// Rows counted: every `row_step`-th.
    pub(crate) row_step: usize,
    pub(crate) bw: usize,
    pub(crate) bh: usize,
    pub(crate) w: usize,
    pub(crate) h: usize,
    pub(crate) counts: Vec<u16>,
    /// Counted pixels of a block not cut by the image's right or bottom edge.
    full_area: u16,
}

impl Grid {
    pub(crate) fn new(img: &GrayImage, b: usize, level: u8) -> Self {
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
            } else if b == 4 {
                let mut chunks = dark.chunks_exact(4);
                for (c, chunk) in crow.iter_mut().zip(&mut chunks) {
                    let mut bytes = [0u8; 4];
                    bytes.copy_from_slice(chunk);
                    let x = u32::from_le_bytes(bytes);
                    *c += (x.wrapping_mul(0x0101_0101) >> 24) as u16;
                }
                if let Some(c) = crow.get_mut(w / 4) {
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
            full_area: (b * b.div_ceil(row_step)) as u16,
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
    pub(crate) fn area(&self, i: usize, j: usize) -> u16 {
        if i + 1 < self.bw && j + 1 < self.bh {
            return self.full_area;
        }
        let cw = (self.w - i * self.b).min(self.b);
        let ch = (self.h - j * self.b).min(self.b);
        (cw * ch.div_ceil(self.row_step)) as u16
    }

    pub(crate) fn is_dark(&self, i: usize, j: usize) -> bool {
        2 * self.counts[j * self.bw + i] > self.area(i, j)
    }

    /// 0 = no dark pixel, 2 = all dark, 1 = mixed.
    pub(crate) fn class(&self, i: usize, j: usize) -> u8 {
        let c = self.counts[j * self.bw + i];
        if c == 0 {
            0
        } else if c == self.area(i, j) {
            2
        } else {
            1
        }
    }

    /// Cells of the region `[gx0, gx1) x [gy0, gy1)` (grid cells) within `reach` cells
    /// (Chebyshev distance) of a change of class: where the outline can be. Works on the
    /// region grown by `reach` only (separable running maximum), so its cost is the
    /// region's, not the grid's.
    pub(crate) fn edge_band_in(&self, reach: usize, region: (usize, usize, usize, usize)) -> Band {
        let (bw, bh) = (self.bw, self.bh);
        let (gx0, gy0) = (region.0.min(bw), region.1.min(bh));
        let (gx1, gy1) = (region.2.clamp(gx0, bw), region.3.clamp(gy0, bh));
        // Changes are needed on the region grown by `reach`, classes one cell further.
        let (ex0, ey0) = (gx0.saturating_sub(reach), gy0.saturating_sub(reach));
        let (ex1, ey1) = ((gx1 + reach).min(bw), (gy1 + reach).min(bh));
        let (cx0, cy0) = (ex0.saturating_sub(1), ey0.saturating_sub(1));
        let (cx1, cy1) = ((ex1 + 1).min(bw), (ey1 + 1).min(bh));
        let (cw, ch) = (cx1 - cx0, cy1 - cy0);
        let mut cls = Vec::with_capacity(cw * ch);
        for j in cy0..cy1 {
            for i in cx0..cx1 {
                cls.push(self.class(i, j));
            }
        }
        // A change on the class region: mixed, or a class differing from an 8-neighbour's
        // (each neighbouring pair compared once, both marked).
        let mut mark = vec![false; cw * ch];
        for j in 0..ch {
            for i in 0..cw {
                let k = j * cw + i;
                let own = cls[k];
                if own == 1 {
                    mark[k] = true;
                }
                let mut pair = |q: usize| {
                    if cls[q] != own {
                        mark[k] = true;
                        mark[q] = true;
                    }
                };
                if i + 1 < cw {
                    pair(k + 1);
                }
                if j + 1 < ch {
                    pair(k + cw);
                    if i + 1 < cw {
                        pair(k + cw + 1);
                    }
                    if i > 0 {
                        pair(k + cw - 1);
                    }
                }
            }
        }
        let (ew, eh) = (ex1 - ex0, ey1 - ey0);
        let mut change = Vec::with_capacity(ew * eh);
        for j in ey0..ey1 {
            let row = (j - cy0) * cw;
            change.extend_from_slice(&mark[row + ex0 - cx0..row + ex1 - cx0]);
        }
        // Dilate rows, then columns, with prefix counts (over the grown region).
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
        let rows = dilate(&change, ew, eh, ew, 1);
        let grown = dilate(&rows, eh, ew, 1, ew);
        let (w, h) = (gx1 - gx0, gy1 - gy0);
        let mut bits = Vec::with_capacity(w * h);
        for j in gy0..gy1 {
            let row = (j - ey0) * ew;
            bits.extend_from_slice(&grown[row + gx0 - ex0..row + gx1 - ex0]);
        }
        Band {
            x0: gx0,
            y0: gy0,
            w,
            h,
            bits,
        }
    }

    pub(crate) fn cell_center(&self, i: usize, j: usize) -> (f64, f64) {
        let x = (i * self.b) as f64 + 0.5 * ((self.w - i * self.b).min(self.b)) as f64;
        let y = (j * self.b) as f64 + 0.5 * ((self.h - j * self.b).min(self.b)) as f64;
        (x, y)
    }
}

/// The outline band of a region of the grid (see [`Grid::edge_band_in`]).
pub(crate) struct Band {
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
    bits: Vec<bool>,
}

/// The last outline band computed, reused while the requested regions lie inside it (the
/// level and fit windows of one detection overlap; each band is computed on the union).
pub(crate) struct BandCache {
    reach: usize,
    band: Option<Band>,
}

impl BandCache {
    /// An empty cache for bands of `reach` cells.
    pub(crate) fn new(reach: usize) -> Self {
        Self { reach, band: None }
    }

    /// The band covering `region` (`[gx0, gx1) x [gy0, gy1)`, grid cells): the cached one
    /// when it covers the region, otherwise one computed on the union of both.
    pub(crate) fn get(&mut self, grid: &Grid, region: (usize, usize, usize, usize)) -> &Band {
        let region = (
            region.0.min(grid.bw),
            region.1.min(grid.bh),
            region.2.min(grid.bw),
            region.3.min(grid.bh),
        );
        let union = match &self.band {
            Some(b) if b.covers(region) => None,
            Some(b) => Some((
                b.x0.min(region.0),
                b.y0.min(region.1),
                (b.x0 + b.w).max(region.2),
                (b.y0 + b.h).max(region.3),
            )),
            None => Some(region),
        };
        if union.is_some() {
            self.band = None;
        }
        let (reach, r) = (self.reach, union.unwrap_or(region));
        self.band.get_or_insert_with(|| grid.edge_band_in(reach, r))
    }
}

impl Band {
    /// Whether the region `[gx0, gx1) x [gy0, gy1)` lies inside the band's (an empty one
    /// always does).
    fn covers(&self, r: (usize, usize, usize, usize)) -> bool {
        r.0 >= r.2
            || r.1 >= r.3
            || (r.0 >= self.x0
                && r.1 >= self.y0
                && r.2 <= self.x0 + self.w
                && r.3 <= self.y0 + self.h)
    }

    /// Whether grid cell `(i, j)` (inside the region) is near a change of class.
    pub(crate) fn at(&self, i: usize, j: usize) -> bool {
        self.bits[(j - self.y0) * self.w + (i - self.x0)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A band of a sub-region equals the direct definition: a change of class (mixed, or
    /// an 8-neighbour of another class) within `reach` cells.
    #[test]
    fn band_of_a_region_matches_the_definition() {
        let (w, h) = (203, 157);
        // A disc, a bar and a few specks, in 4 x 4 blocks (the last ones cut by the border).
        let img = GrayImage::new(
            w,
            h,
            (0..w * h)
                .map(|k| {
                    let (x, y) = ((k % w) as f64, (k / w) as f64);
                    let disc = (x - 80.0).powi(2) + (y - 70.0).powi(2) < 40.0f64.powi(2);
                    let bar = y > 130.0 && x > 20.0 && x < 190.0;
                    let speck = (k * 7919) % 997 == 0;
                    if disc || bar || speck { 20 } else { 220 }
                })
                .collect(),
        )
        .expect("valid size");
        let g = Grid::new(&img, 4, 128);
        let (bw, bh) = (g.bw as i64, g.bh as i64);
        let change = |i: i64, j: i64| {
            let own = g.class(i as usize, j as usize);
            own == 1
                || (-1..=1).any(|dj| {
                    (-1..=1).any(|di| {
                        let (ni, nj) = (i + di, j + dj);
                        ni >= 0
                            && nj >= 0
                            && ni < bw
                            && nj < bh
                            && g.class(ni as usize, nj as usize) != own
                    })
                })
        };
        for reach in [0usize, 1, 3] {
            for region in [
                (0, 0, g.bw, g.bh),
                (5, 7, 30, 22),
                (40, 30, 60, 50),
                (48, 0, 99, 3),
            ] {
                let band = g.edge_band_in(reach, region);
                let r = reach as i64;
                for j in region.1..region.3.min(g.bh) {
                    for i in region.0..region.2.min(g.bw) {
                        let want = ((j as i64 - r).max(0)..=(j as i64 + r).min(bh - 1)).any(|nj| {
                            ((i as i64 - r).max(0)..=(i as i64 + r).min(bw - 1))
                                .any(|ni| change(ni, nj))
                        });
                        assert_eq!(band.at(i, j), want, "cell ({i}, {j}), reach {reach}");
                    }
                }
            }
        }
    }
}
