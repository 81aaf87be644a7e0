//! Vanishing-point consensus: the plumb lines of one view all pass through the vertical vanishing
//! point (in the undistorted image), so the segments that agree on one point are kept and the others
//! (lines that are near vertical but not plumb) are rejected. RANSAC over segment pairs, deterministic
//! (every pair when there are few segments, a seeded sample otherwise), with a weighted least-squares
//! refinement of the point.

use nalgebra::{Matrix3, Vector3};

use super::segments::Segment;
use crate::synth::Rng;

/// Pairs tried when there are too many segments to try all.
const SAMPLED_PAIRS: usize = 4000;
/// Segments up to which every pair is tried.
const ALL_PAIRS_UP_TO: usize = 90;
/// Seed of the pair sample.
const CONSENSUS_SEED: u64 = 0x005E_ED0F_7011;

/// Largest perpendicular distance of a segment's endpoints from the line joining its midpoint to `v`.
pub fn vp_residual(s: &Segment, v: &Vector3<f64>) -> f64 {
    let m = (s.a + s.b) * 0.5;
    let l = Vector3::new(m.x, m.y, 1.0).cross(v);
    let norm = (l.x * l.x + l.y * l.y).sqrt();
    if norm == 0.0 {
        return 0.0;
    }
    let d = |p: &nalgebra::Vector2<f64>| (l.x * p.x + l.y * p.y + l.z).abs() / norm;
    d(&s.a).max(d(&s.b))
}

fn homogeneous(s: &Segment) -> Vector3<f64> {
    // n . p = c  <=>  (n, -c) . (p, 1) = 0; scaled so a point's residual is in pixels.
    Vector3::new(s.line.n.x, s.line.n.y, -s.line.c)
}

/// How closely a segment must agree with a vanishing point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Agreement {
    /// Largest endpoint distance from the line joining the segment's midpoint to the point, pixels.
    pub px: f64,
    /// Sine of the largest angle between the segment and that line: binding for short segments,
    /// whose endpoint distance allows a wide angle (1 px at the ends of a 30 px segment is 3.8
    /// degrees). Kept as a sine: the test runs for every segment at every candidate point.
    pub sin_angle: f64,
}

impl Agreement {
    /// Whether `s` agrees with `v`.
    pub fn holds(&self, s: &Segment, v: &Vector3<f64>) -> bool {
        vp_residual(s, v) <= self.px.min(0.5 * s.length() * self.sin_angle)
    }
}

fn score(segs: &[Segment], v: &Vector3<f64>, tol: &Agreement) -> f64 {
    segs.iter()
        .filter(|s| tol.holds(s, v))
        .map(|s| s.length())
        .sum()
}

/// Least-squares vanishing point of the inliers: the unit `v` minimising the length-weighted sum of
/// `(l_i . v)^2` after normalising for the point's distance.
fn refine(segs: &[Segment], inliers: &[bool]) -> Option<Vector3<f64>> {
    let mut m = Matrix3::zeros();
    for (s, _) in segs.iter().zip(inliers).filter(|(_, &k)| k) {
        let l = homogeneous(s);
        m += l * l.transpose() * s.length();
    }
    let eig = m.symmetric_eigen();
    let (i, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    Some(eig.eigenvectors.column(i).into_owned())
}

/// The consensus vanishing point and which segments agree with it (`tol`). `hint` (the predicted
/// point, when a calibration is known) is tried beside the pairs.
pub fn vanishing_consensus(
    segs: &[Segment],
    tol: &Agreement,
    hint: Option<Vector3<f64>>,
) -> (Option<Vector3<f64>>, Vec<bool>) {
    let n = segs.len();
    let mut candidates: Vec<Vector3<f64>> = hint.into_iter().collect();
    if n <= ALL_PAIRS_UP_TO {
        for i in 0..n {
            for j in i + 1..n {
                candidates.push(homogeneous(&segs[i]).cross(&homogeneous(&segs[j])));
            }
        }
    } else {
        let mut rng = Rng::new(CONSENSUS_SEED);
        for _ in 0..SAMPLED_PAIRS {
            let i = (rng.next_u64() % n as u64) as usize;
            let j = (rng.next_u64() % n as u64) as usize;
            if i != j {
                candidates.push(homogeneous(&segs[i]).cross(&homogeneous(&segs[j])));
            }
        }
    }
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for v in candidates {
        if v.norm() == 0.0 || !v.iter().all(|x| x.is_finite()) {
            continue;
        }
        let s = score(segs, &v, tol);
        if best.is_none_or(|(b, _)| s > b) {
            best = Some((s, v));
        }
    }
    let Some((_, mut v)) = best else {
        // Fewer than two segments: nothing to agree with.
        return (hint, vec![hint.is_none() || n == 1; n]);
    };
    let mut inliers: Vec<bool> = segs.iter().map(|s| tol.holds(s, &v)).collect();
    for _ in 0..2 {
        if inliers.iter().filter(|&&k| k).count() >= 2 {
            if let Some(r) = refine(segs, &inliers) {
                let refined: Vec<bool> = segs.iter().map(|s| tol.holds(s, &r)).collect();
                if refined.iter().filter(|&&k| k).count() >= inliers.iter().filter(|&&k| k).count()
                {
                    v = r;
                    inliers = refined;
                }
            }
        }
    }
    (Some(v), inliers)
}
