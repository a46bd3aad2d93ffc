//! The small types the detector's stages share: the tool-axis frame, the sub-pixel outline
//! points and the end shape (so the end fit and the width profile need nothing of detect.rs).

/// Orthonormal frame along the tool axis: `s` along `d` (to the tip), `t` along `n`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Frame {
    pub(crate) o: (f64, f64),
    pub(crate) d: (f64, f64),
}

impl Frame {
    pub(crate) fn n(&self) -> (f64, f64) {
        (-self.d.1, self.d.0)
    }
    /// A direction in image coordinates expressed in the frame.
    pub(crate) fn local_dir(&self, v: (f64, f64)) -> (f64, f64) {
        let n = self.n();
        (v.0 * self.d.0 + v.1 * self.d.1, v.0 * n.0 + v.1 * n.1)
    }
    /// A direction in the frame expressed in image coordinates.
    pub(crate) fn image_dir(&self, q: (f64, f64)) -> (f64, f64) {
        let n = self.n();
        (q.0 * self.d.0 + q.1 * n.0, q.0 * self.d.1 + q.1 * n.1)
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
    /// Unit edge normal, pointing from the tool to the background.
    pub(crate) normal: (f64, f64),
}

/// Which end shape the refinement recognised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TipKind {
    /// Two flanks meeting at an apex.
    Cone,
    /// Flanks ending in a flat edge.
    Chisel,
    /// Parallel sides ending in a flat edge (flat rod, torch wire, needle).
    Flat,
    /// A rounded end (hemisphere, ball).
    Rounded,
}

/// A point or a direction in the plane (image or tool-axis frame), px.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Vec2 {
    pub(crate) x: f64,
    pub(crate) y: f64,
}

impl Vec2 {
    pub(crate) const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    pub(crate) fn dot(self, o: Self) -> f64 {
        self.x * o.x + self.y * o.y
    }
    /// Turned a quarter left (`(-y, x)`): a line direction's normal.
    pub(crate) fn perp(self) -> Self {
        Self::new(-self.y, self.x)
    }
    pub(crate) fn norm(self) -> f64 {
        (self.x * self.x + self.y * self.y).sqrt()
    }
    /// A line direction (which has no sign) folded to point towards +x, the tip in the
    /// tool-axis frame: how two sides' or flanks' directions are compared and averaged.
    pub(crate) fn towards_tip(self) -> Self {
        if self.x < 0.0 { -self } else { self }
    }
    pub(crate) fn tuple(self) -> (f64, f64) {
        (self.x, self.y)
    }
    pub(crate) fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

impl From<(f64, f64)> for Vec2 {
    fn from(p: (f64, f64)) -> Self {
        Self::new(p.0, p.1)
    }
}

impl std::ops::Add for Vec2 {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self::new(self.x + o.x, self.y + o.y)
    }
}

impl std::ops::Sub for Vec2 {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self::new(self.x - o.x, self.y - o.y)
    }
}

impl std::ops::Neg for Vec2 {
    type Output = Self;
    fn neg(self) -> Self {
        Self::new(-self.x, -self.y)
    }
}

impl std::ops::Mul<f64> for Vec2 {
    type Output = Self;
    fn mul(self, k: f64) -> Self {
        Self::new(self.x * k, self.y * k)
    }
}

impl std::ops::Div<f64> for Vec2 {
    type Output = Self;
    fn div(self, k: f64) -> Self {
        Self::new(self.x / k, self.y / k)
    }
}

/// A 2 x 2 covariance of a point, px^2 (rows and columns x, y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Cov2(pub(crate) [[f64; 2]; 2]);

impl Cov2 {
    /// The crossing of two lines with normals `n1`, `n2` whose offsets at the crossing have
    /// variances `v1`, `v2` (infinite when the lines are parallel).
    pub(crate) fn crossing(n1: Vec2, n2: Vec2, v1: f64, v2: f64) -> Self {
        let det = n1.x * n2.y - n1.y * n2.x;
        if det.abs() < 1e-9 {
            return Self([[f64::INFINITY, 0.0], [0.0, f64::INFINITY]]);
        }
        // M = [n1; n2], M^-1 = 1/det [[n2.y, -n1.y], [-n2.x, n1.x]].
        let a = [[n2.y / det, -n1.y / det], [-n2.x / det, n1.x / det]];
        let mut c = [[0.0; 2]; 2];
        for r in 0..2 {
            for k in 0..2 {
                c[r][k] = a[r][0] * a[k][0] * v1 + a[r][1] * a[k][1] * v2;
            }
        }
        Self(c)
    }
    /// `J m J^T var` for a 2 x 3 Jacobian `j` of a point over three parameters whose
    /// (unscaled) covariance is `m`.
    pub(crate) fn through(j: [[f64; 3]; 2], m: [[f64; 3]; 3], var: f64) -> Self {
        let mut cov = [[0.0; 2]; 2];
        for r in 0..2 {
            for k in 0..2 {
                let mut acc = 0.0;
                for a in 0..3 {
                    for b in 0..3 {
                        acc += j[r][a] * m[a][b] * j[k][b];
                    }
                }
                cov[r][k] = acc * var;
            }
        }
        Self(cov)
    }
    /// Adds the variance `var` along the unit direction `n`.
    pub(crate) fn add_along(&mut self, n: Vec2, var: f64) {
        let nn = [n.x, n.y];
        for r in 0..2 {
            for k in 0..2 {
                self.0[r][k] += var * nn[r] * nn[k];
            }
        }
    }
    /// Larger principal standard deviation.
    pub(crate) fn principal_sigma(&self) -> f64 {
        let c = self.0;
        let tr = c[0][0] + c[1][1];
        let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
        let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
        (0.5 * tr + disc).max(0.0).sqrt()
    }
}
