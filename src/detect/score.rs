//! Scoring a detection against known truth (rendered scenes): which detected lines lie on a true
//! plumb line, which true lines were found, and how far the detected endpoints are from the truth.
//! Distances are measured in undistorted pixels, where the lines are straight.

use nalgebra::Vector2;

use crate::geometry::Camera;

/// How a detection compares with the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionScore {
    /// True lines (at least the minimum length) found, over all of them.
    pub recall: f64,
    /// Detected lines lying on a true line, over all detected lines.
    pub precision: f64,
    /// Median perpendicular distance of matched detected endpoints from their true line, pixels.
    pub median_endpoint_px: f64,
    /// Counts: true lines at least the minimum length, those found, detected lines, matched detected
    /// lines.
    pub counts: [usize; 4],
}

/// Perpendicular distance tolerance of a match, pixels.
pub const MATCH_TOLERANCE_PX: f64 = 2.0;
/// Share of a true line a detection must cover for it to count as found.
pub const MATCH_COVERAGE: f64 = 0.5;

struct Undistorted {
    a: Vector2<f64>,
    dir: Vector2<f64>,
    len: f64,
}

fn undistort(camera: &Camera, l: &[f64; 4]) -> Undistorted {
    let a = camera.undistort_pixel(&Vector2::new(l[0], l[1]));
    let b = camera.undistort_pixel(&Vector2::new(l[2], l[3]));
    let len = (b - a).norm();
    Undistorted {
        a,
        dir: (b - a) / len.max(f64::MIN_POSITIVE),
        len,
    }
}

/// Scores `detected` against `truth` (both raw-pixel endpoints; `truth` should hold every visible
/// true line, however short). Recall counts the true lines at least `min_length_px` long; precision
/// counts a detected line as right when it lies on any true line.
pub fn score_detection(
    camera: &Camera,
    detected: &[[f64; 4]],
    truth: &[[f64; 4]],
    min_length_px: f64,
) -> DetectionScore {
    let t: Vec<Undistorted> = truth.iter().map(|l| undistort(camera, l)).collect();
    let d: Vec<Undistorted> = detected.iter().map(|l| undistort(camera, l)).collect();
    let mut covered: Vec<Vec<(f64, f64)>> = vec![Vec::new(); t.len()];
    let mut matched = 0;
    let mut errors = Vec::new();
    for di in &d {
        let pb = di.a + di.dir * di.len;
        let mut best: Option<(usize, f64, f64, (f64, f64))> = None;
        for (ti, tl) in t.iter().enumerate() {
            let perp = |p: &Vector2<f64>| {
                let v = p - tl.a;
                (v.x * tl.dir.y - v.y * tl.dir.x).abs()
            };
            let (ea, eb) = (perp(&di.a), perp(&pb));
            if ea.max(eb) > MATCH_TOLERANCE_PX {
                continue;
            }
            let s0 = (di.a - tl.a).dot(&tl.dir);
            let s1 = (pb - tl.a).dot(&tl.dir);
            let (lo, hi) = (s0.min(s1), s0.max(s1));
            let overlap = (hi.min(tl.len) - lo.max(0.0)).max(0.0);
            if overlap < 0.5 * di.len {
                continue;
            }
            if best.is_none_or(|b| ea.max(eb) < b.1.max(b.2)) {
                best = Some((ti, ea, eb, (lo.max(0.0), hi.min(tl.len))));
            }
        }
        if let Some((ti, ea, eb, span)) = best {
            matched += 1;
            errors.push(ea);
            errors.push(eb);
            covered[ti].push(span);
        }
    }
    let long: Vec<bool> = t.iter().map(|tl| tl.len >= min_length_px).collect();
    let wanted = long.iter().filter(|&&l| l).count();
    let found = covered
        .iter()
        .zip(&t)
        .zip(&long)
        .filter(|(_, &l)| l)
        .map(|(x, _)| x)
        .filter(|(spans, tl)| {
            let mut s = (*spans).clone();
            s.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut total = 0.0;
            let mut end = f64::NEG_INFINITY;
            for (lo, hi) in s {
                let lo = lo.max(end);
                if hi > lo {
                    total += hi - lo;
                }
                end = end.max(hi);
            }
            total >= MATCH_COVERAGE * tl.len
        })
        .count();
    errors.sort_by(f64::total_cmp);
    DetectionScore {
        recall: if wanted == 0 {
            1.0
        } else {
            found as f64 / wanted as f64
        },
        precision: if d.is_empty() {
            1.0
        } else {
            matched as f64 / d.len() as f64
        },
        median_endpoint_px: errors.get(errors.len() / 2).copied().unwrap_or(f64::NAN),
        counts: [wanted, found, d.len(), matched],
    }
}
