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
