//! From accumulator peaks to plumb-line segments: peak extraction with non-maximum suppression,
//! segment extraction along each peak's line (split at gaps, at least the minimum length, the paper's
//! D), a sub-pixel least-squares refit of each segment on its edge points, and removal of duplicates.
//! All in undistorted pixels.

use nalgebra::Vector2;

use super::gradient::sobel_at;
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

/// Peak half-window in rho bins (rho-theta) or bins (pencil).
const PEAK_HALF_RHO: i64 = 2;
/// Peak half-window in theta bins.
const PEAK_HALF_THETA: i64 = 6;

/// Cells that are maxima of their neighbourhood with at least `min_votes`, strongest first.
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
            for t in 0..nt {
                for r in 0..nr {
                    let v = acc[(t * nr + r) as usize];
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
                            let w = acc[(tt * nr + rr) as usize];
                            let earlier = (dt, dr) < (0, 0);
                            if w > v || (earlier && w == v) {
                                is_max = false;
                                break 'scan;
                            }
                        }
                    }
                    if is_max {
                        let theta = *theta_min as f64 + t as f64 * *theta_step as f64;
                        let rho = *rho_min as f64 + (r as f64 + 0.5) * *rho_step as f64;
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
                let v = acc[b as usize];
                if v < min_votes {
                    continue;
                }
                let is_max = (-PEAK_HALF_RHO * 2..=PEAK_HALF_RHO * 2).all(|d| {
                    let bb = b + d;
                    d == 0
                        || bb < 0
                        || bb >= nb
                        || (acc[bb as usize] < v || (d > 0 && acc[bb as usize] == v))
                });
                if is_max {
                    let x = *x_min as f64 + (b as f64 + 0.5) * *bin_px as f64;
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
    /// Half-width of the search about the peak's line, pixels.
    pub search_px: f64,
    /// Smallest Sobel magnitude of an edge point.
    pub threshold: f64,
    /// Largest angle between an edge point's gradient and the line's normal, radians.
    pub gate: f64,
    /// Edge points farther than this from the refitted line are dropped, pixels.
    pub refit_px: f64,
}

/// Length a segment loses at each end to the 3x3 gradient near a corner, pixels; a segment counts as
/// reaching the minimum length when its length plus twice this does.
pub const CORNER_ALLOWANCE_PX: f64 = 3.0;
/// Refit rounds (fit, drop far points, fit again).
const REFIT_ROUNDS: usize = 3;

/// The sub-pixel edge point nearest to the line on row y, if any.
fn edge_point(
    gray: &[u8],
    width: usize,
    height: usize,
    line: &NormalLine,
    y: usize,
    o: &SegmentOptions,
) -> Option<Vector2<f64>> {
    if y < 1 || y + 1 >= height {
        return None;
    }
    let xp = line.x_at(y as f64);
    let lo = (xp - o.search_px).floor().max(2.0);
    let hi = (xp + o.search_px).ceil().min(width as f64 - 3.0);
    if lo > hi {
        return None;
    }
    let (lo, hi) = (lo as usize, hi as usize);
    let mag = |x: usize| {
        let (gx, gy) = sobel_at(gray, width, x, y);
        ((gx * gx + gy * gy) as f64).sqrt()
    };
    let cos_gate = o.gate.cos();
    let mut best: Option<(f64, Vector2<f64>)> = None;
    for x in lo..=hi {
        let (gx, gy) = sobel_at(gray, width, x, y);
        let m = ((gx * gx + gy * gy) as f64).sqrt();
        if m < o.threshold {
            continue;
        }
        let (ml, mr) = (mag(x - 1), mag(x + 1));
        if m < ml || m <= mr {
            continue;
        }
        let along_normal = (gx as f64 * line.n.x + gy as f64 * line.n.y).abs() / m;
        if along_normal < cos_gate {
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
        if best.is_none_or(|(d, _)| dist < d) {
            best = Some((dist, p));
        }
    }
    best.map(|(_, p)| p)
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
    // Normal = eigenvector of the smallest eigenvalue of the scatter matrix.
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let dir = Vector2::new(theta.cos(), theta.sin());
    let mut nrm = Vector2::new(-dir.y, dir.x);
    if nrm.x < 0.0 {
        nrm = -nrm;
    }
    Some(NormalLine {
        n: nrm,
        c: nrm.dot(&mean),
    })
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
    (seg.length() + 2.0 * CORNER_ALLOWANCE_PX >= o.min_length_px && kept.len() as f64 >= 0.5 * rows)
        .then_some(seg)
}

/// Segments along a peak's line in the undistorted gray image.
pub fn segments_along(
    gray: &[u8],
    width: usize,
    height: usize,
    line: &NormalLine,
    o: &SegmentOptions,
) -> Vec<Segment> {
    let mut out = Vec::new();
    let mut run: Vec<Vector2<f64>> = Vec::new();
    let mut gap = 0usize;
    let mut close = |run: &mut Vec<Vector2<f64>>| {
        if run.len() >= 2 {
            if let Some(s) = refit(run, o) {
                out.push(s);
            }
        }
        run.clear();
    };
    for y in 1..height.saturating_sub(1) {
        match edge_point(gray, width, height, line, y, o) {
            Some(p) => {
                gap = 0;
                run.push(p);
            }
            None => {
                gap += 1;
                if gap > o.max_gap_rows {
                    close(&mut run);
                }
            }
        }
    }
    close(&mut run);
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
