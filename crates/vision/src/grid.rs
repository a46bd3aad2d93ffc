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

    /// Cells within `reach` cells (Chebyshev distance) of a change of class: where the
    /// outline can be. Linear time (separable running maximum).
    pub(crate) fn edge_band(&self, reach: usize) -> Vec<bool> {
        let (bw, bh) = (self.bw, self.bh);
        let mut cls = Vec::with_capacity(bw * bh);
        for j in 0..bh {
            for i in 0..bw {
                cls.push(self.class(i, j));
            }
        }
        let mut change = vec![false; bw * bh];
        for j in 0..bh {
            for i in 0..bw {
                let own = cls[j * bw + i];
                let mut c = own == 1;
                for (di, dj) in [(1i64, 0i64), (0, 1), (1, 1), (1, -1)] {
                    let (ni, nj) = (i as i64 + di, j as i64 + dj);
                    if ni >= 0 && nj >= 0 && (ni as usize) < bw && (nj as usize) < bh {
                        let other = cls[nj as usize * bw + ni as usize];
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

    pub(crate) fn cell_center(&self, i: usize, j: usize) -> (f64, f64) {
        let x = (i * self.b) as f64 + 0.5 * ((self.w - i * self.b).min(self.b)) as f64;
        let y = (j * self.b) as f64 + 0.5 * ((self.h - j * self.b).min(self.b)) as f64;
        (x, y)
    }
}
