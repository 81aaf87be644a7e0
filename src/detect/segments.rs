//! From accumulator peaks to plumb-line segments: peak extraction (two-bin support, non-maximum
//! suppression), segment extraction along each peak's line (a follower that tracks the edge's own
//! fit with hysteresis, split by the gap rule, at least the minimum length, the paper's D), a
//! sub-pixel least-squares refit of each segment on its edge points, and removal of duplicates. All
//! in undistorted pixels.

use nalgebra::Vector2;

use super::gradient::sobel_3x3;
use super::hough::VoteSpace;

/// A line in normal form `n . p = c` with `|n| = 1`, undistorted pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalLine {
    /// Unit normal.
    pub n: Vector2<f64>,
    /// Offset.
    pub c: f64,
}

impl NormalLine {
    /// Signed distance of `p` from the line.
    pub fn distance(&self, p: &Vector2<f64>) -> f64 {
        self.n.dot(p) - self.c
    }

    /// x on the line at row y (lines not horizontal).
    pub fn x_at(&self, y: f64) -> f64 {
        (self.c - self.n.y * y) / self.n.x
    }
}

/// A peak of the accumulator: its line and its votes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// The line of the peak's cell centre.
    pub line: NormalLine,
    /// Votes in the cell.
    pub votes: u32,
}

/// Peak half-window in rho bins (rho-theta; twice as many pencil bins of half the width). A line's
/// sub-pixel votes fill at most two neighbouring bins, so one bin either side suffices, and an
/// edge 2 px beside a stronger one (a window column just inside a facade's side) keeps its peak.
const PEAK_HALF_RHO: i64 = 1;
/// Peak half-window in theta bins.
const PEAK_HALF_THETA: i64 = 6;

/// The two-bin support of cell `i` of a row of bins (one theta of the rho-theta space, or the
/// pencil): its votes plus those of its larger neighbour, and the offset, in bins from the cell's
/// centre, of the pair's vote-weighted centre. A straight edge's sub-pixel votes fall in one bin, or
/// in two neighbours when its line runs near their boundary; the pair holds them all either way.
/// `None` unless the cell is the larger of its pair (ties: both): the pair is represented once.
#[inline]
fn pair_support(row: &[u32], i: usize) -> Option<(u32, f64)> {
    let v = row[i];
    let left = if i > 0 { row[i - 1] } else { 0 };
    let right = row.get(i + 1).copied().unwrap_or(0);
    let (other, side) = if right >= left {
        (right, 1.0)
    } else {
        (left, -1.0)
    };
    (v > 0 && v >= other).then(|| (v + other, side * other as f64 / (v + other) as f64))
}

/// Cells whose two-bin support (a cell's votes plus its larger neighbour's) reaches `min_votes` and
/// is a maximum of their neighbourhood, strongest first; each peak's line runs through the pair's
/// weighted centre.
pub fn peaks(space: &VoteSpace, acc: &[u32], min_votes: u32) -> Vec<Peak> {
    let mut out = Vec::new();
    match space {
        VoteSpace::RhoTheta {
            theta_min,
            theta_step,
            thetas,
            rho_min,
            rho_step,
            rhos,
            centre,
        } => {
            let (nt, nr) = (*thetas as i64, *rhos as i64);
            let row = |t: i64| &acc[(t * nr) as usize..((t + 1) * nr) as usize];
            for t in 0..nt {
                for r in 0..nr {
                    // A pair's support is at most twice its larger cell's votes.
                    if 2 * acc[(t * nr + r) as usize] < min_votes {
                        continue;
                    }
                    let Some((v, offset)) = pair_support(row(t), r as usize) else {
                        continue;
                    };
                    if v < min_votes {
                        continue;
                    }
                    // Strict maximum against earlier cells, at least as large as later ones: one
                    // cell per plateau.
                    let mut is_max = true;
                    'scan: for dt in -PEAK_HALF_THETA..=PEAK_HALF_THETA {
                        for dr in -PEAK_HALF_RHO..=PEAK_HALF_RHO {
                            let (tt, rr) = (t + dt, r + dr);
                            if (dt, dr) == (0, 0) || tt < 0 || rr < 0 || tt >= nt || rr >= nr {
                                continue;
                            }
                            let w = pair_support(row(tt), rr as usize).map_or(0, |p| p.0);
                            let earlier = (dt, dr) < (0, 0);
                            if w > v || (earlier && w == v) {
                                is_max = false;
                                break 'scan;
                            }
                        }
                    }
                    if is_max {
                        let theta = *theta_min as f64 + t as f64 * *theta_step as f64;
                        let rho = *rho_min as f64 + (r as f64 + 0.5 + offset) * *rho_step as f64;
                        let n = Vector2::new(theta.cos(), theta.sin());
                        let c = rho + n.x * centre.0 as f64 + n.y * centre.1 as f64;
                        out.push(Peak {
                            line: NormalLine { n, c },
                            votes: v,
                        });
                    }
                }
            }
        }
        VoteSpace::Pencil {
            vp,
            y_ref,
            x_min,
            bin_px,
            bins,
        } => {
            let nb = *bins as i64;
            for b in 0..nb {
                if 2 * acc[b as usize] < min_votes {
                    continue;
                }
                let Some((v, offset)) = pair_support(acc, b as usize) else {
                    continue;
                };
                if v < min_votes {
                    continue;
                }
                let is_max = (-PEAK_HALF_RHO * 2..=PEAK_HALF_RHO * 2).all(|d| {
                    let bb = b + d;
                    d == 0 || bb < 0 || bb >= nb || {
                        let w = pair_support(acc, bb as usize).map_or(0, |p| p.0);
                        w < v || (d > 0 && w == v)
                    }
                });
                if is_max {
                    let x = *x_min as f64 + (b as f64 + 0.5 + offset) * *bin_px as f64;
                    let p = Vector2::new(x, *y_ref as f64);
                    let (vx, vy, vw) = (vp[0] as f64, vp[1] as f64, vp[2] as f64);
                    let d = Vector2::new(vx - p.x * vw, vy - p.y * vw);
                    if d.norm() == 0.0 {
                        continue;
                    }
                    let mut n = Vector2::new(d.y, -d.x).normalize();
                    if n.x < 0.0 {
                        n = -n;
                    }
                    out.push(Peak {
                        line: NormalLine { n, c: n.dot(&p) },
                        votes: v,
                    });
                }
            }
        }
    }
    out.sort_by_key(|p| std::cmp::Reverse(p.votes));
    out
}

/// Peaks of the (rho, theta) space whose lines cross a stronger kept peak's line inside the frame at
/// this angle or less, radians, may be its ridge siblings (see [`drop_ridge_siblings`]).
pub const SIBLING_MAX_ANGLE: f64 = 0.021;
/// A sibling's support is at most this multiple of what the stronger line's edge gives a cell it
/// crosses at that angle.
const SIBLING_SUPPORT_MARGIN: f64 = 1.25;

/// Drops the ridge siblings of stronger peaks (`peaks` strongest first, a `width` x `height` frame,
/// `rho_step` px bins). A straight edge votes for every line through its pixels: the cells of lines
/// crossing it at a small angle collect the votes of the stretch where they run within a bin pair of
/// it, `2 rho_step / sin(angle)` px, and outside the non-maximum window (the ridge of cells through
/// its middle shifts in rho as theta turns) they make peaks of their own. Following them finds only
/// parts of the stronger edge again (removed as duplicates later) at the cost of a walk down the
/// frame each. A peak is dropped when its line crosses a kept stronger line inside the frame at
/// under [`SIBLING_MAX_ANGLE`] and its support is no more than such a crossing explains.
pub fn drop_ridge_siblings(peaks: Vec<Peak>, width: f64, height: f64, rho_step: f64) -> Vec<Peak> {
    let mut kept: Vec<Peak> = Vec::with_capacity(peaks.len());
    for p in peaks {
        let sibling = kept.iter().any(|k| {
            let sin = k.line.n.perp(&p.line.n).abs();
            if sin > SIBLING_MAX_ANGLE.sin() || sin == 0.0 {
                return false;
            }
            // Where the lines cross: n1 . x = c1, n2 . x = c2.
            let det = k.line.n.x * p.line.n.y - k.line.n.y * p.line.n.x;
            let x = (k.line.c * p.line.n.y - p.line.c * k.line.n.y) / det;
            let y = (k.line.n.x * p.line.c - p.line.n.x * k.line.c) / det;
            let inside = (0.0..width).contains(&x) && (0.0..height).contains(&y);
            inside && (p.votes as f64) <= SIBLING_SUPPORT_MARGIN * 2.0 * rho_step / sin
        });
        if !sibling {
            kept.push(p);
        }
    }
    kept
}

/// A refitted segment in undistorted pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Endpoints (top first), undistorted pixels.
    pub a: Vector2<f64>,
    /// Second endpoint.
    pub b: Vector2<f64>,
    /// The fitted line.
    pub line: NormalLine,
    /// Edge points used in the fit.
    pub points: usize,
    /// RMS distance of those points from the fitted line, pixels.
    pub rms_px: f64,
}

impl Segment {
    /// Length in pixels.
    pub fn length(&self) -> f64 {
        (self.a - self.b).norm()
    }
}

/// How segments are followed along a peak's line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentOptions {
    /// Shortest segment kept, pixels (the paper's D).
    pub min_length_px: f64,
    /// Largest run of rows without an edge point inside one segment.
    pub max_gap_rows: usize,
    /// Largest gap bridged where the edge's polarity flips across it (its contrast passed through
    /// zero), rows.
    pub max_flip_gap_rows: usize,
    /// Half-width of the search about the peak's line, pixels.
    pub search_px: f64,
    /// Smallest Sobel magnitude of an edge point that starts a line.
    pub threshold: f64,
    /// Smallest Sobel magnitude of an edge point that continues a tracked line (hysteresis).
    pub weak_threshold: f64,
    /// Largest angle between an edge point's gradient and the line's normal, radians.
    pub gate: f64,
    /// Edge points farther than this from the refitted line are dropped, pixels.
    pub refit_px: f64,
}

/// Length a segment loses at each end to the 3x3 gradient near a corner, pixels; a segment counts as
/// reaching the minimum length when its length plus twice this does (see [`corner_allowance_px`]).
pub const CORNER_ALLOWANCE_PX: f64 = 3.0;

/// The most of the minimum length the corner allowance may stand in for: without this cap a
/// minimum of 6 px or less would keep segments of a pixel or two, whose direction is noise.
const MAX_ALLOWANCE_FRACTION: f64 = 0.25;

/// What a segment's length is allowed short of `min_length_px` for its two ends (both corners):
/// `2 * CORNER_ALLOWANCE_PX`, but never more than a quarter of the minimum itself.
pub fn corner_allowance_px(min_length_px: f64) -> f64 {
    (2.0 * CORNER_ALLOWANCE_PX).min(MAX_ALLOWANCE_FRACTION * min_length_px)
}
/// Refit rounds (fit, drop far points, fit again).
const REFIT_ROUNDS: usize = 3;

/// Points along a peak's line (over all its runs) after which the follower tracks their own fit
/// rather than the peak's line.
pub const TRACK_MIN_POINTS: usize = 20;
/// A gap is bridged as a polarity flip only where the edge has faded on both sides: the mean Sobel
/// magnitude of the [`FLIP_CONFIRM_POINTS`] points either side of it under this multiple of the
/// start threshold (collinear window edges end at full contrast, at their corners).
pub const FADED_EDGE_FACTOR: f64 = 2.0;
/// The tracked guide is refitted when the points along it have changed by this many.
const GUIDE_REFIT_POINTS: usize = 8;
/// Points of a new run whose polarity decides whether it continues the run before its gap.
pub const FLIP_CONFIRM_POINTS: usize = 3;

/// An edge point: its sub-pixel position, its Sobel magnitude and its polarity across the line
/// (+1 or -1).
#[derive(Debug, Clone, Copy)]
struct EdgePoint {
    p: Vector2<f64>,
    magnitude: f64,
    polarity: i8,
}

/// Where the follower looks for the edge point of a row.
struct Search<'a> {
    /// The line the point must lie near.
    guide: &'a NormalLine,
    /// Largest distance from it, pixels.
    tolerance_px: f64,
    /// Smallest Sobel magnitude.
    threshold: f64,
}

/// Largest half-width of the follower's search about its guide, pixels (`search_px` beyond it is
/// refused by [`super::DetectOptions::validate`]); it sizes the per-row window of Sobel values.
pub const MAX_SEARCH_PX: f64 = 30.0;
/// Sobel values of a row's window: `2 search_px + 2` pixels and one either side.
const WINDOW_CAP: usize = 2 * MAX_SEARCH_PX as usize + 4;

/// Rows of a gray frame as the segment follower reads them: a frame held whole ([`GrayFrame`]) or
/// one made tile by tile where it is read (detection's undistorted canvas, `super::LazyCanvas`).
pub trait GrayRows: Sync {
    /// Width and height, pixels.
    fn size(&self) -> (usize, usize);
    /// Pixels `x0 .. x0 + out.len()` of row `y` (inside the frame) into `out`.
    fn row_into(&self, y: usize, x0: usize, out: &mut [u8]);
}

/// A gray frame held whole, row-major.
#[derive(Debug, Clone, Copy)]
pub struct GrayFrame<'a> {
    /// The pixels.
    pub data: &'a [u8],
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
}

impl GrayRows for GrayFrame<'_> {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn row_into(&self, y: usize, x0: usize, out: &mut [u8]) {
        let start = y * self.width + x0;
        out.copy_from_slice(&self.data[start..start + out.len()]);
    }
}

/// The sub-pixel edge point nearest to the guide on row y, if any.
fn edge_point(
    frame: &impl GrayRows,
    y: usize,
    search: &Search,
    o: &SegmentOptions,
) -> Option<EdgePoint> {
    let (width, height) = frame.size();
    if y < 1 || y + 1 >= height {
        return None;
    }
    let line = search.guide;
    let xp = line.x_at(y as f64);
    let lo = (xp - search.tolerance_px).floor().max(2.0);
    let hi = (xp + search.tolerance_px).ceil().min(width as f64 - 3.0);
    if lo.is_nan() || hi.is_nan() || lo > hi {
        return None;
    }
    let (lo, hi) = (lo as usize, hi as usize);
    // The Sobel vectors and magnitudes of the window and one pixel either side, each computed once
    // (as `sobel_at`), from the three rows' pixels about them.
    let mut sobel = [(0i32, 0i32, 0f64); WINDOW_CAP];
    let n = hi - lo + 3;
    if n > sobel.len() {
        return None;
    }
    let mut rows = [[0u8; WINDOW_CAP + 2]; 3];
    for (dy, row) in rows.iter_mut().enumerate() {
        frame.row_into(y + dy - 1, lo - 2, &mut row[..n + 2]);
    }
    for (i, g) in sobel[..n].iter_mut().enumerate() {
        let (gx, gy) = sobel_3x3(|dx, dy| rows[dy][i + dx]);
        *g = (gx, gy, ((gx * gx + gy * gy) as f64).sqrt());
    }
    let cos_gate = o.gate.cos();
    let mut best: Option<(f64, EdgePoint)> = None;
    for x in lo..=hi {
        let i = x + 1 - lo;
        let (gx, gy, m) = sobel[i];
        if m < search.threshold {
            continue;
        }
        let (ml, mr) = (sobel[i - 1].2, sobel[i + 1].2);
        if m < ml || m <= mr {
            continue;
        }
        let across = gx as f64 * line.n.x + gy as f64 * line.n.y;
        if across.abs() / m < cos_gate {
            continue;
        }
        // Parabola through the three magnitudes along x.
        let den = ml - 2.0 * m + mr;
        let dx = if den < 0.0 {
            0.5 * (ml - mr) / den
        } else {
            0.0
        };
        let p = Vector2::new(x as f64 + dx.clamp(-0.5, 0.5), y as f64);
        let dist = line.distance(&p).abs();
        if dist <= search.tolerance_px && best.is_none_or(|(d, _)| dist < d) {
            let polarity = if across >= 0.0 { 1 } else { -1 };
            best = Some((
                dist,
                EdgePoint {
                    p,
                    magnitude: m,
                    polarity,
                },
            ));
        }
    }
    best.map(|(_, e)| e)
}

/// A total-least-squares line fit kept as running sums.
#[derive(Debug, Clone, Copy, Default)]
struct LineFit {
    n: f64,
    sx: f64,
    sy: f64,
    sxx: f64,
    sxy: f64,
    syy: f64,
}

impl LineFit {
    fn add(&mut self, p: &Vector2<f64>) {
        self.n += 1.0;
        self.sx += p.x;
        self.sy += p.y;
        self.sxx += p.x * p.x;
        self.sxy += p.x * p.y;
        self.syy += p.y * p.y;
    }

    /// The fit of both sets of points.
    fn merged(&self, other: &LineFit) -> LineFit {
        LineFit {
            n: self.n + other.n,
            sx: self.sx + other.sx,
            sy: self.sy + other.sy,
            sxx: self.sxx + other.sxx,
            sxy: self.sxy + other.sxy,
            syy: self.syy + other.syy,
        }
    }

    /// The fitted line (as [`fit_line`]); `None` for fewer than two points.
    fn line(&self) -> Option<NormalLine> {
        if self.n < 2.0 {
            return None;
        }
        let mean = Vector2::new(self.sx / self.n, self.sy / self.n);
        let sxx = self.sxx - self.n * mean.x * mean.x;
        let sxy = self.sxy - self.n * mean.x * mean.y;
        let syy = self.syy - self.n * mean.y * mean.y;
        Some(normal_line(sxx, sxy, syy, &mean))
    }
}

/// The line through `mean` whose normal is the scatter matrix's smallest eigenvector (oriented to
/// +x).
fn normal_line(sxx: f64, sxy: f64, syy: f64, mean: &Vector2<f64>) -> NormalLine {
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let dir = Vector2::new(theta.cos(), theta.sin());
    let mut nrm = Vector2::new(-dir.y, dir.x);
    if nrm.x < 0.0 {
        nrm = -nrm;
    }
    NormalLine {
        n: nrm,
        c: nrm.dot(mean),
    }
}

/// Total least squares line through points; `None` for fewer than two.
pub fn fit_line(points: &[Vector2<f64>]) -> Option<NormalLine> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = p - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    Some(normal_line(sxx, sxy, syy, &mean))
}

/// Fits a run of edge points; `None` if it is too short once refitted.
fn refit(points: &[Vector2<f64>], o: &SegmentOptions) -> Option<Segment> {
    let mut kept: Vec<Vector2<f64>> = points.to_vec();
    let mut line = fit_line(&kept)?;
    for _ in 0..REFIT_ROUNDS {
        let next: Vec<Vector2<f64>> = points
            .iter()
            .copied()
            .filter(|p| line.distance(p).abs() <= o.refit_px)
            .collect();
        if next.len() < 2 {
            return None;
        }
        line = fit_line(&next)?;
        kept = next;
    }
    let dir = Vector2::new(-line.n.y, line.n.x);
    let project = |p: &Vector2<f64>| p - line.n * line.distance(p);
    let (mut tmin, mut tmax) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut pa, mut pb) = (kept[0], kept[0]);
    for p in &kept {
        let t = dir.dot(p);
        if t < tmin {
            tmin = t;
            pa = *p;
        }
        if t > tmax {
            tmax = t;
            pb = *p;
        }
    }
    let (mut a, mut b) = (project(&pa), project(&pb));
    if a.y > b.y {
        std::mem::swap(&mut a, &mut b);
    }
    let rms =
        (kept.iter().map(|p| line.distance(p).powi(2)).sum::<f64>() / kept.len() as f64).sqrt();
    let seg = Segment {
        a,
        b,
        line,
        points: kept.len(),
        rms_px: rms,
    };
    // Most rows of the segment must have contributed a point.
    let rows = (b.y - a.y).abs() + 1.0;
    (seg.length() + corner_allowance_px(o.min_length_px) >= o.min_length_px
        && kept.len() as f64 >= 0.5 * rows)
        .then_some(seg)
}

/// Whether `after`, whose first [`FLIP_CONFIRM_POINTS`] points are known, continues `before` across
/// a polarity flip: both faded at the gap, opposite polarities, the gap within `max_flip_gap_rows`.
fn flip_continues(before: &Run, after: &Run, o: &SegmentOptions) -> bool {
    let k = FLIP_CONFIRM_POINTS;
    before.faded(k, false, o)
        && after.faded(k, true, o)
        && before.polarity(k, false) == -after.polarity(k, true)
        && after.first_row - before.last_row <= o.max_flip_gap_rows
}

/// Whether the ended run `after` is a fragment inside `before`'s fade: shorter than a segment,
/// faded throughout, of `before`'s polarity, `before` faded at its end, within the flip gap.
fn fade_fragment(before: &Run, after: &Run, o: &SegmentOptions) -> bool {
    let k = FLIP_CONFIRM_POINTS;
    let rows = (after.last_row - after.first_row + 1) as f64;
    rows + corner_allowance_px(o.min_length_px) < o.min_length_px
        && after.faded(after.points.len(), true, o)
        && before.faded(k, false, o)
        && before.polarity(k, false) == after.polarity(after.points.len(), true)
        && after.first_row - before.last_row <= o.max_flip_gap_rows
}

/// The first (`head`) or last `k` items of `v`.
fn ends<T>(v: &[T], k: usize, head: bool) -> &[T] {
    if head {
        &v[..k.min(v.len())]
    } else {
        &v[v.len().saturating_sub(k)..]
    }
}

/// A run of edge points along a peak's line and the row of its last point.
#[derive(Debug, Default)]
struct Run {
    points: Vec<Vector2<f64>>,
    polarities: Vec<i8>,
    magnitudes: Vec<f64>,
    first_row: usize,
    last_row: usize,
    /// The refit of `points`, once computed (cleared when the run is extended).
    refitted: Option<Option<Segment>>,
}

impl Run {
    fn push(&mut self, e: EdgePoint, y: usize) {
        if self.points.is_empty() {
            self.first_row = y;
        }
        self.points.push(e.p);
        self.polarities.push(e.polarity);
        self.magnitudes.push(e.magnitude);
        self.last_row = y;
        self.refitted = None;
    }

    /// The run's refitted segment, if it makes one: refitted once, whether it is asked at the
    /// run's end (to feed the guide) or when it is emitted.
    fn segment(&mut self, o: &SegmentOptions) -> Option<Segment> {
        *self.refitted.get_or_insert_with(|| refit(&self.points, o))
    }

    /// The sign of the polarity summed over the first (`head`) or last `k` points.
    fn polarity(&self, k: usize, head: bool) -> i32 {
        let part = ends(&self.polarities, k, head);
        part.iter().map(|&p| p as i32).sum::<i32>().signum()
    }

    /// The mean Sobel magnitude of the first (`head`) or last `k` points.
    fn magnitude(&self, k: usize, head: bool) -> f64 {
        let part = ends(&self.magnitudes, k, head);
        part.iter().sum::<f64>() / part.len().max(1) as f64
    }

    /// Whether the mean magnitude of the first (`head`) or last `k` points is under
    /// [`FADED_EDGE_FACTOR`] times the start threshold.
    fn faded(&self, k: usize, head: bool, o: &SegmentOptions) -> bool {
        self.magnitude(k, head) < FADED_EDGE_FACTOR * o.threshold
    }

    /// Appends `after` (a later run on the same line).
    fn extend(&mut self, after: Run) {
        self.points.extend(after.points);
        self.polarities.extend(after.polarities);
        self.magnitudes.extend(after.magnitudes);
        self.last_row = after.last_row;
        self.refitted = None;
    }
}

/// Segments along a peak's line in the undistorted gray image.
///
/// The follower walks the rows, taking on each the edge point nearest to its guide: at first the
/// peak's line (within `search_px`, magnitude at least `threshold`), and once [`TRACK_MIN_POINTS`]
/// points lie along it (in the current run and in the runs before it that made segments), their
/// fit (still within `search_px`, magnitude at least `weak_threshold`: the hysteresis that follows
/// an edge where its contrast fades). Tracking the points' own line keeps the follower on one edge
/// where a parallel one runs a pixel or two beside it (a window column just inside a facade's side,
/// whose peak the side's votes pull toward it), so the gaps between collinear segments stay gaps.
/// (A tolerance of `refit_px` about the fit instead cut real photos' slightly bowed edges into
/// pieces: York Urban calibration error 0.39 degrees against 0.24 at `search_px`, measured before
/// the ridge-sibling rule; README "Real photos".)
///
/// The gap rule: a run ends after more than `max_gap_rows` rows without a point, except that
/// a run that resumes with the opposite polarity within `max_flip_gap_rows`, where the edge has
/// faded on both sides of the gap ([`FADED_EDGE_FACTOR`]), continues it (the contrast passed
/// through zero, as a facade side's does against a sky that crosses its brightness).
pub fn segments_along(
    gray: &[u8],
    width: usize,
    height: usize,
    line: &NormalLine,
    o: &SegmentOptions,
) -> Vec<Segment> {
    segments_along_in(
        &GrayFrame {
            data: gray,
            width,
            height,
        },
        line,
        o,
    )
}

/// [`segments_along`] on any [`GrayRows`] frame.
pub fn segments_along_in(
    frame: &impl GrayRows,
    line: &NormalLine,
    o: &SegmentOptions,
) -> Vec<Segment> {
    let height = frame.size().1;
    let mut out = Vec::new();
    let emit = |mut run: Run, out: &mut Vec<Segment>| out.extend(run.segment(o));
    // The guide's fit: the points of the runs along this peak that made segments (`committed`)
    // and those of the current run not yet in it (`current`). A run too short to be a segment (a
    // crossing pole's edge touching the peak's line) leaves no trace in the guide.
    let mut committed = LineFit::default();
    let mut current = LineFit::default();
    let mut run = Run::default();
    // A run ended by a gap, kept until the next run shows whether its polarity flipped.
    let mut pending: Option<Run> = None;
    let (mut tracked, mut guide_points): (Option<NormalLine>, f64) = (None, 0.0);
    for y in 1..height.saturating_sub(1) {
        let fit = committed.merged(&current);
        // The tracked line, refitted every GUIDE_REFIT_POINTS points (a fit per row costs more than
        // the search).
        if fit.n as usize >= TRACK_MIN_POINTS
            && (fit.n - guide_points).abs() >= GUIDE_REFIT_POINTS as f64
        {
            tracked = fit.line();
            guide_points = fit.n;
        } else if (fit.n as usize) < TRACK_MIN_POINTS {
            tracked = None;
            guide_points = 0.0;
        }
        // Once tracking, the search window (still `search_px` wide) is centred on the points' own
        // fit rather than on the peak's line, and a weaker edge continues the line.
        let (guide, threshold) = match &tracked {
            Some(fit) => (fit, o.weak_threshold),
            None => (line, o.threshold),
        };
        let search = Search {
            guide,
            tolerance_px: o.search_px,
            threshold,
        };
        if let Some(e) = edge_point(frame, y, &search, o) {
            run.push(e, y);
            current.add(&e.p);
            if run.points.len() == FLIP_CONFIRM_POINTS {
                if let Some(before) = pending.take() {
                    if flip_continues(&before, &run, o) {
                        let after = std::mem::take(&mut run);
                        run = before;
                        run.extend(after);
                    } else if run.faded(FLIP_CONFIRM_POINTS, true, o) {
                        // Same polarity but faded: perhaps a fragment inside a fade; settled
                        // when it ends.
                        pending = Some(before);
                    } else {
                        emit(before, &mut out);
                    }
                }
            }
            continue;
        }
        if !run.points.is_empty() && y - run.last_row > o.max_gap_rows {
            let mut ended = std::mem::take(&mut run);
            if ended.segment(o).is_some() {
                committed = committed.merged(&current);
            }
            current = LineFit::default();
            match pending.as_mut() {
                // Too short to show a polarity: a stray point in the pending run's gap.
                Some(_) if ended.points.len() < FLIP_CONFIRM_POINTS => {}
                Some(before) if fade_fragment(before, &ended, o) => before.extend(ended),
                _ => {
                    if let Some(before) = pending.replace(ended) {
                        emit(before, &mut out);
                    }
                }
            }
        }
        if run.points.is_empty() {
            if let Some(before) = pending.take_if(|p| y - p.last_row > o.max_flip_gap_rows) {
                emit(before, &mut out);
            }
        }
    }
    if let Some(before) = pending.take() {
        emit(before, &mut out);
    }
    emit(run, &mut out);
    out
}

/// Removes segments that repeat a longer one (both endpoints within `tolerance_px` of its line and
/// rows overlapping by more than half).
pub fn dedupe(mut segs: Vec<Segment>, tolerance_px: f64) -> Vec<Segment> {
    segs.sort_by(|a, b| b.length().total_cmp(&a.length()));
    let mut kept: Vec<Segment> = Vec::new();
    for s in segs {
        let dup = kept.iter().any(|k| {
            let near = k.line.distance(&s.a).abs() <= tolerance_px
                && k.line.distance(&s.b).abs() <= tolerance_px;
            let overlap = (s.b.y.min(k.b.y) - s.a.y.max(k.a.y)).max(0.0);
            near && overlap > 0.5 * (s.b.y - s.a.y)
        });
        if !dup {
            kept.push(s);
        }
    }
    kept
}
