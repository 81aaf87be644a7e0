//! Starting rotations without a hand-given guess.
//!
//! All plumb lines of one view pass through the vertical vanishing point, so their plane normals are
//! perpendicular to the camera-frame vertical `v_i` (up to sign). We estimate `v_i` per view robustly
//! (MSAC over pairs of lines, then a weighted eigen-refit on the inliers), and since `R_ic v_i = g_i`
//! (the inclinometer's up vector from the reading), the rotation follows in closed form from Wahba's
//! problem (SVD). The common sign of the `v_i` is unknown, so both signs are handed to the solver, which
//! keeps the one with the lower cost.

use nalgebra::{Matrix3, Vector3};

use super::residual::PlumbLine;

/// Most line pairs tried as vanishing-direction hypotheses in one view.
pub const MAX_VP_HYPOTHESES: usize = 600;

/// Refits of the vanishing direction on its inliers.
const VP_REFITS: usize = 3;

/// A view's vertical vanishing direction in the camera frame.
#[derive(Debug, Clone, Copy)]
pub struct VanishingDirection {
    /// Unit direction (sign arbitrary).
    pub direction: Vector3<f64>,
    /// Lines within the inlier threshold.
    pub inliers: usize,
}

/// Robust vertical vanishing direction of one view's lines; `None` with fewer than two usable lines.
/// `inlier_px` is the weighted-residual threshold (pixels) of the MSAC score.
pub fn vertical_vanishing_direction(
    lines: &[&PlumbLine],
    inlier_px: f64,
) -> Option<VanishingDirection> {
    let n = lines.len();
    if n < 2 {
        return None;
    }
    let tau2 = inlier_px * inlier_px;
    let score = |v: &Vector3<f64>| -> f64 {
        lines
            .iter()
            .map(|l| l.weighted_residual(v).powi(2).min(tau2))
            .sum()
    };
    let total_pairs = n * (n - 1) / 2;
    let stride = total_pairs.div_ceil(MAX_VP_HYPOTHESES).max(1);
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let mut pair = 0usize;
    for i in 0..n {
        for j in (i + 1)..n {
            pair += 1;
            // Deterministic thinning of the pairs when there are many lines.
            if (pair.wrapping_mul(2654435761)) % stride != 0 {
                continue;
            }
            let v = lines[i].normal.cross(&lines[j].normal);
            let norm = v.norm();
            if norm <= 1e-15 || norm.is_nan() {
                continue;
            }
            let v = v / norm;
            let s = score(&v);
            if best.as_ref().is_none_or(|b| s < b.0) {
                best = Some((s, v));
            }
        }
    }
    let (_, mut v) = best?;
    let mut inliers = 0;
    for _ in 0..VP_REFITS {
        let mut m = Matrix3::zeros();
        inliers = 0;
        for l in lines {
            let s = l.residual_scale(&v);
            if (l.plumb_residual(&v) / s).powi(2) <= tau2 {
                let nn = l.normal / s;
                m += nn * nn.transpose();
                inliers += 1;
            }
        }
        if inliers < 2 {
            break;
        }
        let eig = m.symmetric_eigen();
        let k = eig.eigenvalues.imin();
        let mut refit: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
        if refit.dot(&v) < 0.0 {
            refit = -refit;
        }
        v = refit.normalize();
    }
    Some(VanishingDirection {
        direction: v,
        inliers,
    })
}

/// Wahba's problem: the rotation `R` minimising `sum w |g - R v|^2` over `(g, v, w)` triples.
pub fn wahba(pairs: &[(Vector3<f64>, Vector3<f64>, f64)]) -> Matrix3<f64> {
    let mut b = Matrix3::zeros();
    for (g, v, w) in pairs {
        b += *w * g * v.transpose();
    }
    let svd = b.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let d = (u * v_t).determinant().signum();
            u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t
        }
        _ => Matrix3::identity(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rotation::{rotation_angle_between, so3_exp};

    #[test]
    fn wahba_recovers_a_rotation() {
        let r = so3_exp(&Vector3::new(0.4, -2.0, 0.7));
        let vs = [
            Vector3::x(),
            Vector3::y(),
            Vector3::new(1.0, 1.0, 1.0).normalize(),
        ];
        let pairs: Vec<_> = vs.iter().map(|v| (r * v, *v, 1.0)).collect();
        assert!(rotation_angle_between(&wahba(&pairs), &r) < 1e-12);
    }
}
