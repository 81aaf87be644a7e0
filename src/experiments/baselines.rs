//! The image-only tilt-correction baselines of Table 7, each estimating the image's roll from the
//! undistorted gray frame (no inclinometer, no calibration) and levelling by rotating about the
//! principal point:
//! * PCA: the principal axis of the gradient distribution of near-vertical edges (the doubled-angle
//!   covariance of their unit gradients, weighted by magnitude);
//! * Hough: the theta of the strongest (rho, theta) line within the band about the vertical (every edge
//!   pixel votes for every theta, as a plain Hough transform does);
//! * Radon: the projection angle whose projection of the edge magnitudes has the largest variance.
//!
//! They correct roll only: a camera pitched up or down keeps its converging verticals, which is what
//! the proposed method's full homography removes.

use nalgebra::{Matrix3, Vector2};

use crate::detect::gradient::sobel_at;

/// A baseline method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Baseline {
    /// Principal axis of the gradient distribution.
    Pca,
    /// Dominant Hough line angle.
    Hough,
    /// Radon projection variance.
    Radon,
}

impl Baseline {
    /// All three, in Table 7's order.
    pub const ALL: [Baseline; 3] = [Baseline::Pca, Baseline::Hough, Baseline::Radon];

    /// The name used in reports and folders.
    pub fn name(self) -> &'static str {
        match self {
            Baseline::Pca => "pca",
            Baseline::Hough => "hough",
            Baseline::Radon => "radon",
        }
    }
}

/// Angles searched about the vertical, radians.
const BAND: f64 = 20.0 * std::f64::consts::PI / 180.0;
/// Angular step of the Hough and Radon searches, radians (0.1 degree).
const STEP: f64 = 0.1 * std::f64::consts::PI / 180.0;
/// Edge magnitude threshold (Sobel units).
const EDGE_THRESHOLD: f64 = 40.0;

/// Edge pixels with near-horizontal gradients (near-vertical edges): (x, y, gx, gy, magnitude).
fn edges(gray: &[u8], w: usize, h: usize) -> Vec<(f64, f64, f64, f64, f64)> {
    let mut out = Vec::new();
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let (gx, gy) = sobel_at(gray, w, x, y);
            let (gx, gy) = if gx < 0 { (-gx, -gy) } else { (gx, gy) };
            let m = ((gx * gx + gy * gy) as f64).sqrt();
            if m >= EDGE_THRESHOLD && (gy.abs() as f64) <= (gx as f64) * (BAND + STEP).tan() {
                out.push((x as f64, y as f64, gx as f64, gy as f64, m));
            }
        }
    }
    out
}

/// The estimated roll: the angle of the vertical lines' normal from +x, radians (rotating the image
/// by its negative levels it).
pub fn estimate_roll(method: Baseline, gray: &[u8], w: usize, h: usize) -> f64 {
    let e = edges(gray, w, h);
    if e.is_empty() {
        return 0.0;
    }
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    match method {
        Baseline::Pca => {
            // Doubled-angle covariance: the principal axis of the unit gradients, sign-free.
            let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
            for &(_, _, gx, gy, m) in &e {
                let (ux, uy) = (gx / m, gy / m);
                sxx += m * ux * ux;
                sxy += m * ux * uy;
                syy += m * uy * uy;
            }
            0.5 * (2.0 * sxy).atan2(sxx - syy)
        }
        Baseline::Hough | Baseline::Radon => {
            let steps = (2.0 * BAND / STEP).round() as usize + 1;
            let half_diag = ((w * w + h * h) as f64).sqrt() / 2.0 + 2.0;
            let bins = (2.0 * half_diag).ceil() as usize + 1;
            let mut best = (f64::NEG_INFINITY, 0.0);
            let mut acc = vec![0.0f64; bins];
            for k in 0..steps {
                let t = -BAND + k as f64 * STEP;
                let (c, s) = (t.cos(), t.sin());
                acc.iter_mut().for_each(|v| *v = 0.0);
                for &(x, y, _, _, m) in &e {
                    let rho = (x - cx) * c + (y - cy) * s + half_diag;
                    let weight = if method == Baseline::Hough { 1.0 } else { m };
                    acc[rho as usize] += weight;
                }
                let score = if method == Baseline::Hough {
                    acc.iter().copied().fold(0.0, f64::max)
                } else {
                    acc.iter().map(|v| v * v).sum()
                };
                if score > best.0 {
                    best = (score, t);
                }
            }
            best.1
        }
    }
}

/// The levelling homography of a roll estimate: rotation by `-roll` about the principal point, in
/// undistorted pixels (to be fused with the undistortion like the proposed method's `H12`).
pub fn roll_homography(roll: f64, principal: Vector2<f64>) -> Matrix3<f64> {
    let (c, s) = ((-roll).cos(), (-roll).sin());
    let t = |dx: f64, dy: f64| Matrix3::new(1.0, 0.0, dx, 0.0, 1.0, dy, 0.0, 0.0, 1.0);
    t(principal.x, principal.y)
        * Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
        * t(-principal.x, -principal.y)
}
