//! 8-connected component labelling of a mask (to find the tool and count separate objects).

use crate::mask::Mask;

/// Labels of a mask's 8-connected components.
#[derive(Debug, Clone, PartialEq)]
pub struct Labels {
    /// Label per pixel: 0 = background, 1..=count = component.
    pub labels: Vec<u32>,
    /// Number of components.
    pub count: usize,
    /// Pixel count of each component (index = label - 1).
    pub sizes: Vec<usize>,
}

/// Labels the 8-connected components of `m` (runs per row joined with a union-find, linear
/// time). Labels are numbered in the raster order of each component's first pixel.
pub fn label(m: &Mask) -> Labels {
    let (w, h) = (m.width(), m.height());
    let d = m.data();
    // Runs of set pixels, row by row: (row, start, end exclusive).
    let mut runs: Vec<(usize, usize, usize)> = Vec::new();
    let mut row_start = Vec::with_capacity(h + 1);
    for j in 0..h {
        row_start.push(runs.len());
        let row = &d[j * w..(j + 1) * w];
        let mut i = 0;
        while i < w {
            if row[i] == 0 {
                i += 1;
                continue;
            }
            let s = i;
            while i < w && row[i] != 0 {
                i += 1;
            }
            runs.push((j, s, i));
        }
    }
    row_start.push(runs.len());
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            let p = parent[x as usize];
            parent[x as usize] = parent[p as usize];
            x = p;
        }
        x
    }
    let mut parent: Vec<u32> = (0..runs.len() as u32).collect();
    for j in 1..h {
        let (prev, cur) = (
            row_start[j - 1]..row_start[j],
            row_start[j]..row_start[j + 1],
        );
        let mut q = prev.start;
        for r in cur {
            let (_, rs, re) = runs[r];
            // Runs of the row above that touch [rs, re) including diagonals.
            while q < prev.end && runs[q].2 < rs {
                q += 1;
            }
            let mut k = q;
            while k < prev.end && runs[k].1 <= re {
                let (a, b) = (find(&mut parent, r as u32), find(&mut parent, k as u32));
                if a != b {
                    // The earlier run is the root, so roots are first in raster order.
                    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                    parent[hi as usize] = lo;
                }
                k += 1;
            }
        }
    }
    let mut labels = vec![0u32; w * h];
    let mut id_of = vec![0u32; runs.len()];
    let mut sizes: Vec<usize> = Vec::new();
    for (r, &(j, s, e)) in runs.iter().enumerate() {
        let root = find(&mut parent, r as u32) as usize;
        if id_of[root] == 0 {
            sizes.push(0);
            id_of[root] = sizes.len() as u32;
        }
        let id = id_of[root];
        sizes[id as usize - 1] += e - s;
        labels[j * w + s..j * w + e].fill(id);
    }
    Labels {
        count: sizes.len(),
        labels,
        sizes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_separate_blobs_and_joins_diagonals() {
        let m = Mask::from_fn(10, 6, |i, j| {
            (i < 3 && j < 3) || (i == 3 && j == 3) || (i > 6 && j > 3)
        });
        let l = label(&m);
        assert_eq!(l.count, 2);
        assert_eq!(l.sizes, vec![10, 6]);
    }

    /// The run-based labelling equals a plain flood fill (labels numbered by first pixel in
    /// raster order) on blobby random masks.
    #[test]
    fn runs_label_like_a_flood_fill() {
        fn flood(m: &Mask) -> Labels {
            let (w, h) = (m.width(), m.height());
            let mut labels = vec![0u32; w * h];
            let mut sizes = Vec::new();
            for start in 0..w * h {
                if !m.get(start % w, start / w) || labels[start] != 0 {
                    continue;
                }
                let id = sizes.len() as u32 + 1;
                let mut stack = vec![start];
                labels[start] = id;
                let mut size = 0;
                while let Some(p) = stack.pop() {
                    size += 1;
                    let (pi, pj) = ((p % w) as i64, (p / w) as i64);
                    for nj in pj - 1..=pj + 1 {
                        for ni in pi - 1..=pi + 1 {
                            if ni < 0 || nj < 0 || ni >= w as i64 || nj >= h as i64 {
                                continue;
                            }
                            let q = nj as usize * w + ni as usize;
                            if m.get(ni as usize, nj as usize) && labels[q] == 0 {
                                labels[q] = id;
                                stack.push(q);
                            }
                        }
                    }
                }
                sizes.push(size);
            }
            Labels {
                count: sizes.len(),
                labels,
                sizes,
            }
        }
        let mut x = 12345u64;
        for (w, h, density) in [
            (37, 23, 40u64),
            (64, 64, 55),
            (1, 9, 50),
            (9, 1, 50),
            (50, 31, 62),
        ] {
            let m = Mask::from_fn(w, h, |_, _| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (x >> 33) % 100 < density
            });
            assert_eq!(label(&m), flood(&m), "{w} x {h}, {density} %");
        }
        // A spiral and a U: components whose runs join late.
        let u = Mask::from_fn(20, 12, |i, j| (i == 2 || i == 17 || j == 10) && j >= 1);
        assert_eq!(label(&u), flood(&u));
        assert_eq!(label(&u).count, 1);
    }
}
