//! Which dark object is the tool: specks are ignored, objects that do not reach the border
//! or that cross the image (touch the border in two separate places, like a cable) hold no
//! tip, and of the objects that enter from one place on the border the tool-like ones are
//! kept; two tool-like candidates are refused. Works on the coarse grid's labels, linear time.

use crate::components::Labels;
use crate::error::VisionError;

/// An object counts as tool-like when it reaches at least this share of its border contact
/// length away from the border (a fixture or cable along a border is long and shallow).
const MIN_TOOL_ELONGATION: f64 = 0.35;
/// Border contacts of one object separated by at most this many cells are one contact.
const CONTACT_GAP_CELLS: usize = 2;

/// A second border contact shorter than this share of the first is the tool's tip cut off
/// by the border (not a shank leaving the image).
const CUT_TIP_SHARE: f64 = 0.5;

/// A dark object entering from the border, with what the tip search needs.
#[derive(Debug, Clone)]
pub(crate) struct Candidate {
    /// Label of the object (1-based).
    pub(crate) id: u32,
    /// Centroid of its border cells, grid cells.
    pub(crate) contact: (f64, f64),
    /// Number of border cells.
    pub(crate) contact_cells: usize,
    /// Its cell farthest from `contact` and not on the image border, grid cells.
    pub(crate) far: (usize, usize),
    /// Distance from `contact` to `far`, cells.
    pub(crate) reach: f64,
    /// Largest distance of a cell from the image border, cells.
    pub(crate) depth: f64,
}

/// The grid cells of the border in order around the image (clockwise from the top-left).
fn perimeter(bw: usize, bh: usize) -> Vec<(usize, usize)> {
    let mut p = Vec::with_capacity(2 * (bw + bh));
    p.extend((0..bw).map(|i| (i, 0)));
    p.extend((1..bh).map(|j| (bw - 1, j)));
    if bh > 1 {
        p.extend((0..bw.saturating_sub(1)).rev().map(|i| (i, bh - 1)));
    }
    if bw > 1 {
        p.extend((1..bh.saturating_sub(1)).rev().map(|j| (0, j)));
    }
    p
}

/// Each object's contact with the image border, gathered along the perimeter: runs of
/// border cells (separated by at most [`CONTACT_GAP_CELLS`]) with their lengths, its number
/// of border cells and their centroid (grid cells).
struct Contacts {
    runs: Vec<usize>,
    run_len: Vec<Vec<usize>>,
    cells: Vec<usize>,
    centre: Vec<(f64, f64)>,
}

impl Contacts {
    /// The contacts of the objects `big` keeps (cyclic: the run that wraps around the start
    /// of the perimeter is one run, not two).
    fn of(labels: &Labels, bw: usize, bh: usize, big: impl Fn(u32) -> bool) -> Self {
        let per = perimeter(bw, bh);
        let n = labels.count;
        let mut runs = vec![0usize; n];
        let mut run_len: Vec<Vec<usize>> = vec![Vec::new(); n];
        let mut cells = vec![0usize; n];
        let mut sum = vec![(0.0f64, 0.0f64); n];
        let mut last_seen = vec![usize::MAX; n];
        let mut first_seen = vec![usize::MAX; n];
        for (k, &(i, j)) in per.iter().enumerate() {
            let id = labels.labels[j * bw + i];
            if !big(id) {
                continue;
            }
            let x = id as usize - 1;
            if last_seen[x] == usize::MAX || k - last_seen[x] > CONTACT_GAP_CELLS + 1 {
                runs[x] += 1;
                run_len[x].push(0);
            }
            if let Some(l) = run_len[x].last_mut() {
                *l += 1;
            }
            if first_seen[x] == usize::MAX {
                first_seen[x] = k;
            }
            last_seen[x] = k;
            cells[x] += 1;
            sum[x].0 += i as f64 + 0.5;
            sum[x].1 += j as f64 + 0.5;
        }
        for x in 0..n {
            if runs[x] > 1 && first_seen[x] + per.len() - last_seen[x] <= CONTACT_GAP_CELLS + 1 {
                runs[x] -= 1;
                let last = run_len[x].pop().unwrap_or(0);
                run_len[x][0] += last;
            }
        }
        let centre = (0..n)
            .map(|x| {
                let c = cells[x].max(1) as f64;
                (sum[x].0 / c, sum[x].1 / c)
            })
            .collect();
        Self {
            runs,
            run_len,
            cells,
            centre,
        }
    }

    /// Why no object enters from one place on the border: one whose second contact is short
    /// is a tool whose tip is cut by the border; one crossing the image holds no tip; else
    /// nothing reaches the border.
    fn no_entry_error(&self) -> VisionError {
        let n = self.runs.len();
        let cut_tip = (0..n).any(|x| {
            self.runs[x] == 2 && {
                let (a, b) = (self.run_len[x][0], self.run_len[x][1]);
                (a.min(b) as f64) < CUT_TIP_SHARE * a.max(b) as f64
            }
        });
        if cut_tip {
            VisionError::TipOutsideImage
        } else if (0..n).any(|x| self.runs[x] > 1) {
            VisionError::NoTipInView
        } else {
            VisionError::NotAtBorder
        }
    }
}

/// An object's farthest cell from its contact (grid cells) and its squared distance.
type Farthest = ((usize, usize), f64);

/// Per object entering from one place (`runs == 1`), its cell farthest from its contact's
/// centroid and not on the image border (cells on the border are the contact itself, never
/// the tip: a cone wider than the view has its contact's far ends on the border, its apex
/// inside), with the squared distance, and its largest distance from the border (one pass).
fn farthest_cells(
    labels: &Labels,
    bw: usize,
    bh: usize,
    c: &Contacts,
) -> (Vec<Farthest>, Vec<usize>) {
    let n = labels.count;
    let mut far = vec![((0usize, 0usize), -1.0f64); n];
    let mut depth = vec![0usize; n];
    for j in 0..bh {
        for i in 0..bw {
            let id = labels.labels[j * bw + i];
            if id == 0 {
                continue;
            }
            let x = id as usize - 1;
            if c.runs[x] != 1 {
                continue;
            }
            let edge = i.min(j).min(bw - 1 - i).min(bh - 1 - j);
            depth[x] = depth[x].max(edge);
            if edge == 0 {
                continue;
            }
            let (dx, dy) = (
                i as f64 + 0.5 - c.centre[x].0,
                j as f64 + 0.5 - c.centre[x].1,
            );
            let d2 = dx * dx + dy * dy;
            if d2 > far[x].1 {
                far[x] = ((i, j), d2);
            }
        }
    }
    (far, depth)
}

/// Picks the tool among the labelled objects of a `bw x bh` grid; objects smaller than
/// `min_cells` are specks.
pub(crate) fn pick_tool(
    labels: &Labels,
    bw: usize,
    bh: usize,
    min_cells: usize,
) -> Result<Candidate, VisionError> {
    let big = |id: u32| id > 0 && labels.sizes[id as usize - 1] >= min_cells;
    if !(1..=labels.count as u32).any(big) {
        return Err(VisionError::NoDarkObject);
    }
    let contacts = Contacts::of(labels, bw, bh, big);
    let entering: Vec<usize> = (0..labels.count)
        .filter(|&x| contacts.runs[x] == 1)
        .collect();
    if entering.is_empty() {
        return Err(contacts.no_entry_error());
    }
    let (far, depth) = farthest_cells(labels, bw, bh, &contacts);
    let all: Vec<Candidate> = entering
        .iter()
        .map(|&x| Candidate {
            id: x as u32 + 1,
            contact: contacts.centre[x],
            contact_cells: contacts.cells[x],
            far: far[x].0,
            reach: far[x].1.max(0.0).sqrt(),
            depth: depth[x] as f64,
        })
        .collect();
    if all.len() == 1 {
        return Ok(all[0].clone());
    }
    let toolish: Vec<&Candidate> = all
        .iter()
        .filter(|c| c.depth >= MIN_TOOL_ELONGATION * c.contact_cells as f64)
        .collect();
    match toolish.len() {
        1 => Ok(toolish[0].clone()),
        0 => Err(VisionError::TwoToolCandidates { count: all.len() }),
        k => Err(VisionError::TwoToolCandidates { count: k }),
    }
}

/// Chamfer weights of a straight and a diagonal grid step (3-4 chamfer, scaled to cells).
const CHAMFER: (f64, f64) = (1.0, 4.0 / 3.0);
/// Forward/backward chamfer sweeps at most (one pair is exact for convex objects; bends
/// need a few more, and a bound keeps the cost linear).
const CHAMFER_SWEEPS: usize = 4;

/// Per cell of one object, the distance (cells) to the nearest of its cells on the image
/// border, measured inside the object (chamfer sweeps that never leave it), on the object's
/// bounding box only (other objects never reach into its distances).
pub(crate) struct ContactDistance {
    /// Bounding box origin (grid cells) and width of the stored box, with a one-cell pad.
    x0: usize,
    y0: usize,
    pw: usize,
    /// Distances on the padded box; 0 outside the object.
    d: Vec<f64>,
}

impl ContactDistance {
    /// The distance of grid cell `(i, j)`, which must be one of the object's cells.
    pub(crate) fn at(&self, i: usize, j: usize) -> f64 {
        self.d[(j + 1 - self.y0) * self.pw + (i + 1 - self.x0)]
    }
}

/// See [`ContactDistance`]: `object` are the cells of label `id` on a `bw x bh` grid.
pub(crate) fn contact_distance(
    labels: &Labels,
    bw: usize,
    bh: usize,
    id: u32,
    object: &[(usize, usize)],
) -> ContactDistance {
    let (x0, y0, x1, y1) = object
        .iter()
        .fold((usize::MAX, usize::MAX, 0, 0), |a, &(i, j)| {
            (a.0.min(i), a.1.min(j), a.2.max(i), a.3.max(j))
        });
    if object.is_empty() {
        return ContactDistance {
            x0: 0,
            y0: 0,
            pw: 0,
            d: Vec::new(),
        };
    }
    // A one-cell pad around the box: neighbours there are never of the object, so the
    // sweeps need no bounds checks.
    let (pw, ph) = (x1 - x0 + 3, y1 - y0 + 3);
    let mut own = vec![false; pw * ph];
    let mut d = vec![0.0f64; pw * ph];
    for &(i, j) in object {
        let k = (j + 1 - y0) * pw + (i + 1 - x0);
        own[k] = labels.labels[j * bw + i] == id;
        if own[k] && !(i == 0 || j == 0 || i + 1 == bw || j + 1 == bh) {
            d[k] = f64::INFINITY;
        }
    }
    // Neighbour offsets of the forward sweep (the backward sweep mirrors them).
    let offs = [
        (1isize, CHAMFER.0),
        (pw as isize + 1, CHAMFER.1),
        (pw as isize, CHAMFER.0),
        (pw as isize - 1, CHAMFER.1),
    ];
    let relax = |d: &mut Vec<f64>, k: usize, sign: isize| -> bool {
        let mut best = d[k];
        for &(o, w) in &offs {
            let q = (k as isize - sign * o) as usize;
            // No NaN here (distances are finite or infinite): a plain comparison, cheaper
            // than f64::min and the same result.
            let c = d[q] + w;
            if own[q] && c < best {
                best = c;
            }
        }
        let changed = best < d[k];
        d[k] = best;
        changed
    };
    // The object's cells in raster order (the pad holds none).
    let order: Vec<usize> = (0..pw * ph).filter(|&k| own[k]).collect();
    for _ in 0..CHAMFER_SWEEPS {
        let mut changed = false;
        for &k in &order {
            changed |= relax(&mut d, k, 1);
        }
        for &k in order.iter().rev() {
            changed |= relax(&mut d, k, -1);
        }
        if !changed {
            break;
        }
    }
    // Cells no sweep reached (an object without border contact) keep no distance.
    for v in &mut d {
        if !v.is_finite() {
            *v = 0.0;
        }
    }
    ContactDistance { x0, y0, pw, d }
}

/// Resolution of the axial coordinate in [`second_tip_prominence`]: buckets per cell.
const AXIAL_BUCKETS_PER_CELL: f64 = 2.0;

/// How far (cells, along the tool direction) a second tip of the candidate's object stands
/// out: the largest prominence of a local maximum of the axial coordinate other than the
/// tip itself (how far one must go back towards the contact to reach the higher tip from
/// it). A tool ends in one tip (flat faces and nozzle rims are plateaus, prominence about
/// one cell); a second tool or a fixture merged with it shows a notch. Linear: counting
/// sort of the object's cells by axial coordinate, then union-find (topographic
/// persistence) over 8-neighbours.
pub(crate) fn second_tip_prominence(
    object: &[(usize, usize)],
    bw: usize,
    bh: usize,
    cand: &Candidate,
) -> f64 {
    let (fx, fy) = (cand.far.0 as f64 + 0.5, cand.far.1 as f64 + 0.5);
    let (dx, dy) = (fx - cand.contact.0, fy - cand.contact.1);
    let norm = (dx * dx + dy * dy).sqrt();
    if norm.is_nan() || norm <= 0.0 {
        return 0.0;
    }
    let (ux, uy) = (dx / norm, dy / norm);
    let axial = |k: usize| {
        let (i, j) = (k % bw, k / bw);
        (i as f64 + 0.5 - cand.contact.0) * ux + (j as f64 + 0.5 - cand.contact.1) * uy
    };
    let cells: Vec<usize> = object.iter().map(|&(i, j)| j * bw + i).collect();
    if cells.len() < 3 {
        return 0.0;
    }
    let lo = cells
        .iter()
        .map(|&k| axial(k))
        .fold(f64::INFINITY, f64::min);
    let bucket = |k: usize| ((axial(k) - lo) * AXIAL_BUCKETS_PER_CELL) as usize;
    let nb = cells.iter().map(|&k| bucket(k)).max().unwrap_or(0) + 1;
    // Counting sort, highest bucket first.
    let mut start = vec![0usize; nb + 1];
    for &k in &cells {
        start[nb - bucket(k)] += 1;
    }
    for b in 1..=nb {
        start[b] += start[b - 1];
    }
    let mut order = vec![0usize; cells.len()];
    for &k in &cells {
        let b = nb - 1 - bucket(k);
        order[start[b]] = k;
        start[b] += 1;
    }
    // Union-find over compact indices; `slot[k]` is the compact index of grid cell k once
    // it has been reached in the descending sweep.
    const NONE: u32 = u32::MAX;
    let mut slot = vec![NONE; bw * bh];
    let mut parent: Vec<u32> = Vec::with_capacity(cells.len());
    let mut peak: Vec<f64> = Vec::with_capacity(cells.len());
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            let p = parent[x as usize];
            parent[x as usize] = parent[p as usize];
            x = p;
        }
        x
    }
    let mut best = 0.0f64;
    for &k in &order {
        let s = axial(k);
        let me = parent.len() as u32;
        parent.push(me);
        peak.push(s);
        slot[k] = me;
        let (i, j) = ((k % bw) as i64, (k / bw) as i64);
        for (di, dj) in [
            (-1, -1),
            (0, -1),
            (1, -1),
            (-1, 0),
            (1, 0),
            (-1, 1),
            (0, 1),
            (1, 1),
        ] {
            let (ni, nj) = (i + di, j + dj);
            if ni < 0 || nj < 0 || ni as usize >= bw || nj as usize >= bh {
                continue;
            }
            let other = slot[nj as usize * bw + ni as usize];
            if other == NONE {
                continue;
            }
            let (a, b) = (find(&mut parent, me), find(&mut parent, other));
            if a == b {
                continue;
            }
            let (low, high) = if peak[a as usize] < peak[b as usize] {
                (a, b)
            } else {
                (b, a)
            };
            best = best.max(peak[low as usize] - s);
            parent[low as usize] = high;
        }
    }
    best
}
