//! The levelling rotation and homography of Algorithm 1 (eqs. 7-13).
//!
//! `R_12 = R_h R_z(alpha) R_i(theta, phi) R_ic` (eq. 10) takes camera coordinates of the tilted camera to
//! those of a level camera; `H_12 = K_out R_12 K^-1` (eq. 11) maps an *undistorted* input pixel to the
//! output pixel. Unless the caller fixes `alpha`, it keeps the camera's heading: with
//! `d = R_i R_ic e_z` (the optical axis in the heading-free frame), `alpha = atan2(d_x, d_y)`, the smallest
//! rotation that levels the camera.

use nalgebra::{Matrix3, Vector3};

use super::camera::Camera;
use super::inclinometer::Reading;
use super::rotation::rot_z;
use crate::error::{Error, Result};

/// Smallest horizontal component of the optical axis for which the heading is defined (the camera
/// looks within 0.06° of straight up or down below it).
pub const MIN_HORIZONTAL_AXIS: f64 = 1e-3;

/// `R_h` of eq. (7): geodetic -> level camera, a +90° rotation about X_g (y down = -Z_g, z forward = Y_g).
pub fn horizontal_camera_rotation() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0)
}

/// The heading-preserving `alpha` (radians): `atan2(d_x, d_y)` with `d = R_i R_ic e_z`.
pub fn heading_preserving_alpha(r_i: &Matrix3<f64>, r_ic: &Matrix3<f64>) -> Result<f64> {
    let d = r_i * r_ic * Vector3::z();
    if d.x.hypot(d.y) < MIN_HORIZONTAL_AXIS {
        return Err(Error::Degenerate(format!(
            "the optical axis is within {:.2}° of vertical, so the heading that levelling keeps is \
             undefined; give alpha explicitly",
            MIN_HORIZONTAL_AXIS.asin().to_degrees()
        )));
    }
    Ok(d.x.atan2(d.y))
}

/// The levelling of one frame: `alpha`, `R_12` (eq. 10) and `H_12` (eq. 11).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Levelling {
    /// The heading rotation about Z_g used, radians.
    pub alpha: f64,
    /// `R_12 = R_h R_z(alpha) R_i R_ic`, tilted camera -> level camera.
    pub r12: Matrix3<f64>,
    /// `H_12 = K_out R_12 K^-1`, undistorted input pixel -> output pixel.
    pub h12: Matrix3<f64>,
}

/// `R_12` of eq. (10) for a given `alpha` (radians).
pub fn levelling_rotation(r_i: &Matrix3<f64>, r_ic: &Matrix3<f64>, alpha: f64) -> Matrix3<f64> {
    horizontal_camera_rotation() * rot_z(alpha) * r_i * r_ic
}

/// Computes the levelling of a frame taken at `reading` by a camera mounted with `r_ic`.
/// `alpha = None` keeps the heading; `k_out = None` uses the input camera's `K`.
pub fn level(
    camera: &Camera,
    r_ic: &Matrix3<f64>,
    reading: &Reading,
    alpha: Option<f64>,
    k_out: Option<&Matrix3<f64>>,
) -> Result<Levelling> {
    let r_i = reading.rotation()?;
    let alpha = match alpha {
        Some(a) => a,
        None => heading_preserving_alpha(&r_i, r_ic)?,
    };
    let r12 = levelling_rotation(&r_i, r_ic, alpha);
    let k = camera.k();
    let h12 = k_out.copied().unwrap_or(k) * r12 * camera.k_inv();
    Ok(Levelling { alpha, r12, h12 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::camera::Distortion;

    fn camera() -> Camera {
        Camera::new(
            4090,
            3072,
            6428.2619,
            6425.1360,
            2061.0438,
            1546.1847,
            Distortion::None,
        )
        .expect("camera")
    }

    #[test]
    fn eq_13_closed_form_of_k_rh_rz() {
        let c = camera();
        let a: f64 = 0.37;
        let (s, co) = a.sin_cos();
        let expected = Matrix3::new(
            c.fx * co + c.cx * s,
            -c.fx * s + c.cx * co,
            0.0,
            c.cy * s,
            c.cy * co,
            -c.fy,
            s,
            co,
            0.0,
        );
        let got = c.k() * horizontal_camera_rotation() * rot_z(a);
        assert!((got - expected).norm() < 1e-9);
    }

    #[test]
    fn level_camera_with_heading_kept_is_identity() {
        // Nominal System 1 mount (eq. 19) with zero tilt: already level, so R_12 = I and H = I.
        let r_ic = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
        let lv = level(
            &camera(),
            &r_ic,
            &Reading::new(0.0, 0.0).expect("reading"),
            None,
            None,
        )
        .expect("level");
        assert!((lv.r12 - Matrix3::identity()).norm() < 1e-12);
        assert!((lv.h12 - Matrix3::identity()).norm() < 1e-9);
    }

    #[test]
    fn levelled_optical_axis_is_horizontal_and_keeps_heading() {
        let r_ic = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
        let reading = Reading::new(5.0, -3.0).expect("reading");
        let lv = level(&camera(), &r_ic, &reading, None, None).expect("level");
        // The level camera's y axis is geodetic down: R_12 maps the tilted camera's view of
        // "up" (R_ic^T R_i^T e_z) to -e_y.
        let up_cam = r_ic.transpose() * reading.up_in_inclinometer().expect("up");
        assert!((lv.r12 * up_cam + Vector3::y()).norm() < 1e-12);
        // The optical axis after levelling has no x component (heading kept).
        let axis = lv.r12 * Vector3::z();
        assert!(axis.x.abs() < 1e-12 && axis.z > 0.0);
    }
}
