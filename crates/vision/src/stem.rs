//! A ball's axis from its stem: the midpoints of the stem's two edges on lines across the
//! axis behind the ball's centre, for a ball wider than its stem (whose own outline shows no
//! axis).

use crate::GrayImage;
use crate::geom::Frame;
use crate::response::LEVELS;

/// The image's levels as the outline sees them: grey, or light through a table.
pub(crate) struct Lit<'a> {
    pub(crate) img: &'a GrayImage,
    pub(crate) lut: Option<&'a [f64; LEVELS]>,
}

impl Lit<'_> {
    fn at(&self, i: usize, j: usize) -> Option<f64> {
        let g = self.img.get(i, j)?;
        Some(match self.lut {
            Some(t) => t[usize::from(g)],
            None => f64::from(g),
        })
    }
}

/// Stations behind a ball's centre where its stem is measured: from the ball's back (one
/// radius behind the centre, where the stem's sides are clear of the ball's outline) to
/// [`STEM_LAST_RADII`] radii, every [`STEM_STATIONS_PER_RADIUS`]-th of a radius. Dense
/// stations from the ball's back keep the axis measured when the view (a region of
/// interest) cuts the stem short behind the ball; those off the image are skipped.
const STEM_FIRST_RADII: f64 = 1.0;

/// The last stem station, ball radii behind the centre.
const STEM_LAST_RADII: f64 = 2.5;

/// Stem stations per ball radius.
const STEM_STATIONS_PER_RADIUS: f64 = 8.0;

/// Scan step along a line across the stem, px.
const STEM_SCAN_STEP_PX: f64 = 0.5;

/// Level at `p` (bilinear), `None` off the image.
pub(crate) fn bilinear(img: &Lit, p: (f64, f64)) -> Option<f64> {
    let (x, y) = (p.0 - 0.5, p.1 - 0.5);
    if x < 0.0 || y < 0.0 {
        return None;
    }
    let (i, j) = (x.floor() as usize, y.floor() as usize);
    if i + 1 >= img.img.width() || j + 1 >= img.img.height() {
        return None;
    }
    let (fx, fy) = (x - i as f64, y - j as f64);
    let g = |i: usize, j: usize| img.at(i, j);
    let (a, b, c, d) = (g(i, j)?, g(i + 1, j)?, g(i, j + 1)?, g(i + 1, j + 1)?);
    Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy)
}

/// The axis of a ball's stem (unit, towards the ball) and its 1-sigma angle, rad: the
/// midpoints of the stem's two edges (iso-level `mid` crossings, scanned from outside the
/// ball's width inwards) on lines across `dir` behind the ball's centre `c` (radius `r`,
/// px), fitted with the centre. `None` unless at least two stations show a stem narrower
/// than the ball.
pub(crate) fn stem_axis(
    img: &Lit,
    mid: f64,
    c: (f64, f64),
    r: f64,
    dir: (f64, f64),
) -> Option<((f64, f64), f64)> {
    let frame = Frame { o: c, d: dir };
    let mut pts = vec![(0.0, 0.0)];
    let stations =
        ((STEM_LAST_RADII - STEM_FIRST_RADII) * STEM_STATIONS_PER_RADIUS).round() as usize;
    for n in 0..=stations {
        let s = -(STEM_FIRST_RADII + n as f64 / STEM_STATIONS_PER_RADIUS) * r;
        // From the outside in: where the level first drops below `mid` on each side.
        let edge = |sign: f64| -> Option<f64> {
            let steps = (r / STEM_SCAN_STEP_PX).ceil() as usize;
            let mut prev = (r, bilinear(img, frame.image((s, sign * r)))?);
            if prev.1 < mid {
                return None;
            }
            for n in 1..=steps {
                let t = r - n as f64 * STEM_SCAN_STEP_PX;
                let v = bilinear(img, frame.image((s, sign * t)))?;
                if v < mid {
                    let f = (prev.1 - mid) / (prev.1 - v).max(1e-9);
                    return Some(sign * (prev.0 - f * STEM_SCAN_STEP_PX));
                }
                prev = (t, v);
            }
            None
        };
        if let (Some(a), Some(b)) = (edge(-1.0), edge(1.0))
            && b - a > 0.0
            && b - a < 1.9 * r
        {
            pts.push((s, 0.5 * (a + b)));
        }
    }
    if pts.len() < 3 {
        return None;
    }
    let line = crate::fit::fit_line(&pts)?;
    let d = if line.dir.0 < 0.0 {
        (-line.dir.0, -line.dir.1)
    } else {
        line.dir
    };
    let sd = line.rms.max(0.05) / line.sxx.max(1e-9).sqrt();
    Some((frame.image_dir(d), sd))
}
