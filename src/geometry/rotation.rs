//! Rotations in SO(3): the exponential and logarithm maps, Euler angles, and the axis-aligned mounts.
//!
//! The solver perturbs rotations on the right, `R = R0 exp([w]x)`, which is also the convention of the
//! calibration file's covariance (`R_true = R_est exp([delta]x)`).
//!
//! Euler angles are reported in the **Z-Y-X (yaw-pitch-roll) intrinsic** convention:
//! `R = R_z(yaw) R_y(pitch) R_x(roll)`, the axes being those of the frame `R` maps into (for `R_ic`,
//! the inclinometer frame). Pitch lies in [-90°, 90°].

use nalgebra::{Matrix3, Rotation3, Vector3};

/// The skew-symmetric matrix `[v]x` with `[v]x u = v x u`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// `exp([w]x)` (Rodrigues' formula), accurate for small and large angles.
pub fn so3_exp(w: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::new(*w).into_inner()
}

/// The rotation vector `w` with `exp([w]x) = r` (angle in [0, pi]); stable at 0 and near pi.
pub fn so3_log(r: &Matrix3<f64>) -> Vector3<f64> {
    // sin(theta) * axis from the antisymmetric part, cos(theta) from the trace.
    let w = 0.5
        * Vector3::new(
            r[(2, 1)] - r[(1, 2)],
            r[(0, 2)] - r[(2, 0)],
            r[(1, 0)] - r[(0, 1)],
        );
    let s = w.norm();
    let c = ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    let theta = s.atan2(c);
    if theta < 1e-6 {
        return w * (1.0 + theta * theta / 6.0);
    }
    if std::f64::consts::PI - theta < 1e-4 {
        // Near a half-turn the antisymmetric part vanishes: take the axis from (R + R^T)/2 - c I
        // = (1 - c) a a^T, with the sign of the (small) antisymmetric part.
        let b = 0.5 * (r + r.transpose()) - Matrix3::identity() * c;
        let k = b.diagonal().imax();
        let mut axis: Vector3<f64> = b.column(k).into_owned();
        axis /= axis.norm().max(1e-300);
        if axis.dot(&w) < 0.0 {
            axis = -axis;
        }
        return axis * theta;
    }
    w * (theta / s)
}

/// How far `r` is from a rotation where it is not one to `tolerance`: `|R^T R - I|` (Frobenius)
/// and its determinant, `None` where the first is within `tolerance` and the second positive (a
/// non-finite entry is never a rotation).
pub fn rotation_defect(r: &Matrix3<f64>, tolerance: f64) -> Option<(f64, f64)> {
    let err = (r.transpose() * r - Matrix3::identity()).norm();
    let det = r.determinant();
    (!(err <= tolerance && det > 0.0)).then_some((err, det))
}

/// Angle in radians of the rotation `a^T b` (the geodesic distance between `a` and `b`).
pub fn rotation_angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    so3_log(&(a.transpose() * b)).norm()
}

/// Projects a near-rotation matrix onto SO(3) (closest in Frobenius norm), via SVD.
pub fn orthonormalize(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let d = (u * v_t).determinant().signum();
            u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t
        }
        _ => *m,
    }
}

/// Rotation about X by `a` radians.
pub fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Rotation about Y by `a` radians.
pub fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Rotation about Z by `a` radians.
pub fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Euler angles (radians) in the Z-Y-X convention of this module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerZyx {
    /// Rotation about Z, applied first in the product (outermost).
    pub yaw: f64,
    /// Rotation about the once-rotated Y, in [-pi/2, pi/2].
    pub pitch: f64,
    /// Rotation about the twice-rotated X.
    pub roll: f64,
}

impl EulerZyx {
    /// Decomposes `r = R_z(yaw) R_y(pitch) R_x(roll)`.
    pub fn from_matrix(r: &Matrix3<f64>) -> Self {
        let pitch = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
        let (yaw, roll) = if r[(2, 0)].abs() < 1.0 - 1e-12 {
            (r[(1, 0)].atan2(r[(0, 0)]), r[(2, 1)].atan2(r[(2, 2)]))
        } else {
            // Gimbal lock: only yaw - roll (or yaw + roll) is defined; put it all in yaw.
            ((-r[(0, 1)]).atan2(r[(1, 1)]), 0.0)
        };
        EulerZyx { yaw, pitch, roll }
    }

    /// The rotation matrix `R_z(yaw) R_y(pitch) R_x(roll)`.
    pub fn to_matrix(&self) -> Matrix3<f64> {
        rot_z(self.yaw) * rot_y(self.pitch) * rot_x(self.roll)
    }

    /// As a vector `[yaw, pitch, roll]`.
    pub fn as_vector(&self) -> Vector3<f64> {
        Vector3::new(self.yaw, self.pitch, self.roll)
    }
}

/// The 24 rotations whose entries are 0 and ±1 (every axis-aligned way of bolting two frames together).
pub fn axis_aligned_rotations() -> Vec<Matrix3<f64>> {
    let perms = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut out = Vec::with_capacity(24);
    for p in perms {
        for signs in 0..8u32 {
            let mut m = Matrix3::zeros();
            for (row, &col) in p.iter().enumerate() {
                m[(row, col)] = if signs & (1 << row) != 0 { -1.0 } else { 1.0 };
            }
            if m.determinant() > 0.0 {
                out.push(m);
            }
        }
    }
    out
}

/// The axis-aligned rotation closest to `r`, and the angle (radians) between them.
pub fn nearest_axis_aligned(r: &Matrix3<f64>) -> (Matrix3<f64>, f64) {
    axis_aligned_rotations()
        .into_iter()
        .map(|a| {
            let angle = rotation_angle_between(&a, r);
            (a, angle)
        })
        .min_by(|x, y| x.1.total_cmp(&y.1))
        .unwrap_or((
            Matrix3::identity(),
            rotation_angle_between(&Matrix3::identity(), r),
        ))
}

/// A 3x3 matrix as three text rows `indent[ a b c ]`, newline-terminated.
pub fn format_matrix(m: &Matrix3<f64>, indent: &str) -> String {
    (0..3)
        .map(|i| {
            format!(
                "{indent}[{:>10.6} {:>10.6} {:>10.6}]\n",
                m[(i, 0)],
                m[(i, 1)],
                m[(i, 2)]
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_log_round_trip() {
        for w in [
            Vector3::new(1e-9, -2e-9, 3e-9),
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(2.0, 1.0, -0.5),
            Vector3::new(0.0, 0.0, 3.0),
            Vector3::new(1.0, -2.0, 0.5).normalize() * (std::f64::consts::PI - 1e-7),
        ] {
            let r = so3_exp(&w);
            assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
            assert!((so3_log(&r) - w).norm() < 1e-9, "{w:?}");
        }
    }

    #[test]
    fn log_of_a_numerically_perfect_identity_is_zero() {
        let mut r = Matrix3::identity();
        r[(1, 1)] = 1.0 + 4e-16;
        assert_eq!(rotation_angle_between(&r, &Matrix3::identity()), 0.0);
    }

    #[test]
    fn euler_round_trip() {
        let e = EulerZyx {
            yaw: 0.4,
            pitch: -0.3,
            roll: 2.9,
        };
        let back = EulerZyx::from_matrix(&e.to_matrix());
        assert!((back.as_vector() - e.as_vector()).norm() < 1e-12);
    }

    #[test]
    fn there_are_24_axis_aligned_rotations() {
        let all = axis_aligned_rotations();
        assert_eq!(all.len(), 24);
        for a in &all {
            assert!((a.determinant() - 1.0).abs() < 1e-12);
        }
        let r = so3_exp(&Vector3::new(0.01, 0.02, -0.01)) * all[7];
        let (nearest, angle) = nearest_axis_aligned(&r);
        assert_eq!(nearest, all[7]);
        assert!(angle < 0.03);
    }
}
