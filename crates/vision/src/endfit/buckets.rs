//! Bucket grid of outline points for the end fit's neighbour queries (which points lie
//! within a corner's reach of another group, which lie around a point), linear time.

/// Bucket grid of points for neighbour queries within `cell` px (linear time).
pub(super) struct Buckets {
    cell: f64,
    x0: f64,
    y0: f64,
    w: usize,
    h: usize,
    points: Vec<(f64, f64)>,
    /// Per bucket, the indices of its points.
    heads: Vec<Vec<usize>>,
}

impl Buckets {
    pub(super) fn new(pts: &[(f64, f64)], cell: f64) -> Self {
        let cell = cell.max(0.5);
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in pts {
            x0 = x0.min(p.0);
            y0 = y0.min(p.1);
            x1 = x1.max(p.0);
            y1 = y1.max(p.1);
        }
        if pts.is_empty() {
            (x0, y0, x1, y1) = (0.0, 0.0, 0.0, 0.0);
        }
        let w = (((x1 - x0) / cell) as usize + 1).min(4096);
        let h = (((y1 - y0) / cell) as usize + 1).min(4096);
        let mut b = Self {
            cell,
            x0,
            y0,
            w,
            h,
            points: pts.to_vec(),
            heads: vec![Vec::new(); w * h],
        };
        for (k, &p) in pts.iter().enumerate() {
            let (i, j) = b.idx(p);
            b.heads[j * w + i].push(k);
        }
        b
    }

    fn idx(&self, p: (f64, f64)) -> (usize, usize) {
        let i = (((p.0 - self.x0) / self.cell).max(0.0) as usize).min(self.w - 1);
        let j = (((p.1 - self.y0) / self.cell).max(0.0) as usize).min(self.h - 1);
        (i, j)
    }

    /// Indices (into the points given to [`Buckets::new`]) of the points within
    /// `self.cell` of `p`.
    pub(super) fn within(&self, p: (f64, f64)) -> impl Iterator<Item = usize> + '_ {
        let (i, j) = self.idx(p);
        let r2 = self.cell * self.cell;
        let cols = i.saturating_sub(1)..(i + 2).min(self.w);
        (j.saturating_sub(1)..(j + 2).min(self.h))
            .flat_map(move |jj| {
                cols.clone()
                    .flat_map(move |ii| self.heads[jj * self.w + ii].iter().copied())
            })
            .filter(move |&k| {
                let q = self.points[k];
                let (dx, dy) = (q.0 - p.0, q.1 - p.1);
                dx * dx + dy * dy < r2
            })
    }

    /// Whether any stored point lies within `self.cell` of `p`.
    pub(super) fn near(&self, p: (f64, f64)) -> bool {
        self.within(p).next().is_some()
    }
}
