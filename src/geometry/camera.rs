//! The pinhole camera `K` (eq. 9) with the one-parameter division distortion model (eq. 21), both ways.
//!
//! Conventions (see `README.md`, "Conventions"): pixel centres at integers, x right, y down; the division
//! model acts on coordinates normalised by the focal lengths, `d = ((x - cx)/fx, (y - cy)/fy)`:
//!
//! * distorted -> undistorted: `u = d / (1 + lambda |d|^2)`;
//! * undistorted -> distorted, closed form: `r_d = (1 - sqrt(1 - 4 lambda r_u^2)) / (2 lambda r_u)`,
//!   evaluated here in the rationalised, cancellation-free form `r_d = 2 r_u / (1 + sqrt(1 - 4 lambda r_u^2))`.
//!
//! A camera is valid only if the model is one-to-one over the whole image: `1 + lambda r_d^2 > 0` and
//! `lambda r_d^2 <= 1` at every corner, which is exactly where the closed-form inverse (with
//! `1 - 4 lambda r_u^2 >= 0`) returns the original point.

use nalgebra::{Matrix3, Matrix3x2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Smallest accepted `1 + lambda r_d^2` at the image corners: below it the undistorted image would be
/// stretched by more than 1000x there (a fisheye beyond what one division parameter can model).
pub const MIN_DIVISION_DENOMINATOR: f64 = 1e-3;

/// Largest accepted image side, in pixels (a corrupt size field, not a camera).
pub const MAX_IMAGE_SIDE: u32 = 1 << 16;

/// Shortest accepted focal length (`fx`, `fy`), as a multiple of the image's larger side: 0.05 is a
/// field of view of about 169° across that side, beyond what a pinhole with one division parameter
/// can describe.
pub const MIN_FOCAL_RATIO: f64 = 0.05;

/// Longest accepted focal length (`fx`, `fy`), as a multiple of the image's larger side: 100 is a
/// field of view of about 0.57° across that side.
pub const MAX_FOCAL_RATIO: f64 = 100.0;

/// How far outside the image the principal point may lie, in image sizes along each axis: `cx` must
/// lie within `[-k w, (1 + k) w]` and `cy` within `[-k h, (1 + k) h]` for this `k` (the image widened
/// by its own size on each side).
pub const MAX_PRINCIPAL_POINT_OFFSET: f64 = 1.0;

/// The lens distortion model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "model", rename_all = "lowercase")]
pub enum Distortion {
    /// An ideal pinhole.
    #[default]
    None,
    /// The one-parameter division model of eq. (21) on focal-normalised coordinates.
    Division {
        /// The radial parameter (negative for barrel distortion).
        lambda: f64,
    },
}

impl Distortion {
    /// The division parameter (0 for no distortion).
    pub fn lambda(&self) -> f64 {
        match *self {
            Distortion::None => 0.0,
            Distortion::Division { lambda } => lambda,
        }
    }
}

/// A calibrated camera: image size, intrinsics and distortion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Lens distortion.
    #[serde(default)]
    pub distortion: Distortion,
}

impl Camera {
    /// Builds and validates a camera.
    pub fn new(
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        distortion: Distortion,
    ) -> Result<Self> {
        let cam = Camera {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion,
        };
        cam.validate("camera")?;
        Ok(cam)
    }

    /// Checks every field; `context` names the source (e.g. the file) in the error.
    pub fn validate(&self, context: &str) -> Result<()> {
        let field = |name: &str| format!("{context}: field `{name}`");
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if v == 0 || v > MAX_IMAGE_SIDE {
                return Err(Error::invalid(
                    field(name),
                    format!("must be between 1 and {MAX_IMAGE_SIDE} pixels, got {v}"),
                ));
            }
        }
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let side = w.max(h);
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    field(name),
                    format!(
                        "focal length must be a positive finite number of pixels, got {}",
                        short_number(v)
                    ),
                ));
            }
            let (lo, hi) = (MIN_FOCAL_RATIO * side, MAX_FOCAL_RATIO * side);
            if !(lo..=hi).contains(&v) {
                return Err(Error::invalid(
                    field(name),
                    format!(
                        "focal length {} px is implausible for a {}x{} image: it must lie between {} \
                         and {} px ({MIN_FOCAL_RATIO} to {MAX_FOCAL_RATIO} times the larger side)",
                        short_number(v),
                        self.width,
                        self.height,
                        short_number(lo),
                        short_number(hi)
                    ),
                ));
            }
        }
        for (name, v, size, axis) in [("cx", self.cx, w, "width"), ("cy", self.cy, h, "height")] {
            if !v.is_finite() {
                return Err(Error::invalid(
                    field(name),
                    format!("must be finite, got {v}"),
                ));
            }
            let (lo, hi) = (
                -MAX_PRINCIPAL_POINT_OFFSET * size,
                (1.0 + MAX_PRINCIPAL_POINT_OFFSET) * size,
            );
            if !(lo..=hi).contains(&v) {
                return Err(Error::invalid(
                    field(name),
                    format!(
                        "principal point {} px lies too far outside the image ({axis} {size}): it must \
                         lie between {} and {} px (the image widened by {MAX_PRINCIPAL_POINT_OFFSET} \
                         times its {axis} on each side)",
                        short_number(v),
                        short_number(lo),
                        short_number(hi)
                    ),
                ));
            }
        }
        let lambda = self.distortion.lambda();
        if !lambda.is_finite() {
            return Err(Error::invalid(
                field("distortion.lambda"),
                format!("must be finite, got {lambda}"),
            ));
        }
        let r2 = self.max_distorted_radius_sq();
        let denominator = 1.0 + lambda * r2;
        if denominator < MIN_DIVISION_DENOMINATOR {
            return Err(Error::invalid(
                field("distortion.lambda"),
                format!(
                    "lambda={lambda} is too strong for this image: 1 + lambda*r_d^2 = {denominator:.4} at the \
                     corners (the undistorted image would be unbounded)"
                ),
            ));
        }
        if lambda * r2 > 1.0 {
            return Err(Error::invalid(
                field("distortion.lambda"),
                format!(
                    "lambda={lambda} folds the image over: lambda*r_d^2 = {:.4} > 1 at the corners, so the \
                     model is not invertible there (1 - 4*lambda*r_u^2 >= 0 fails for the inverse)",
                    lambda * r2
                ),
            ));
        }
        Ok(())
    }

    /// Largest squared normalised radius over the image (attained at a corner's outer pixel edge).
    pub fn max_distorted_radius_sq(&self) -> f64 {
        let xs = [-0.5, self.width as f64 - 0.5];
        let ys = [-0.5, self.height as f64 - 0.5];
        let mut best: f64 = 0.0;
        for x in xs {
            for y in ys {
                best = best.max(self.normalize(&Vector2::new(x, y)).norm_squared());
            }
        }
        best
    }

    /// The intrinsic matrix `K` of eq. (9).
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// `K^-1`.
    pub fn k_inv(&self) -> Matrix3<f64> {
        Matrix3::new(
            1.0 / self.fx,
            0.0,
            -self.cx / self.fx,
            0.0,
            1.0 / self.fy,
            -self.cy / self.fy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// Pixel -> focal-normalised coordinates `((x - cx)/fx, (y - cy)/fy)`.
    pub fn normalize(&self, p: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new((p.x - self.cx) / self.fx, (p.y - self.cy) / self.fy)
    }

    /// Focal-normalised coordinates -> pixel.
    pub fn denormalize(&self, n: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(n.x * self.fx + self.cx, n.y * self.fy + self.cy)
    }

    /// Distorted -> undistorted, normalised coordinates: `u = d / (1 + lambda |d|^2)` (eq. 21).
    pub fn undistort_normalized(&self, d: &Vector2<f64>) -> Vector2<f64> {
        d / (1.0 + self.distortion.lambda() * d.norm_squared())
    }

    /// Undistorted -> distorted, normalised coordinates, in closed form. `None` where
    /// `1 - 4 lambda r_u^2 < 0` (no distorted point maps there).
    pub fn distort_normalized(&self, u: &Vector2<f64>) -> Option<Vector2<f64>> {
        let disc = 1.0 - 4.0 * self.distortion.lambda() * u.norm_squared();
        if disc < 0.0 {
            return None;
        }
        Some(u * (2.0 / (1.0 + disc.sqrt())))
    }

    /// Raw (distorted) pixel -> undistorted pixel.
    pub fn undistort_pixel(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.denormalize(&self.undistort_normalized(&self.normalize(p)))
    }

    /// Undistorted pixel -> raw (distorted) pixel.
    pub fn distort_pixel(&self, p: &Vector2<f64>) -> Option<Vector2<f64>> {
        self.distort_normalized(&self.normalize(p))
            .map(|d| self.denormalize(&d))
    }

    /// The viewing ray `K^-1 [u; 1]` of a raw pixel (undistorted first), with third coordinate 1.
    pub fn ray(&self, p: &Vector2<f64>) -> Vector3<f64> {
        let u = self.undistort_normalized(&self.normalize(p));
        Vector3::new(u.x, u.y, 1.0)
    }

    /// Derivative of [`Camera::ray`] with respect to the raw pixel (3x2, last row zero).
    pub fn ray_jacobian(&self, p: &Vector2<f64>) -> Matrix3x2<f64> {
        let d = self.normalize(p);
        let lambda = self.distortion.lambda();
        let q = 1.0 + lambda * d.norm_squared();
        // du/dd = I/q - 2 lambda d d^T / q^2, then dd/dp = diag(1/fx, 1/fy).
        let a = 1.0 / q;
        let b = 2.0 * lambda / (q * q);
        let (sx, sy) = (1.0 / self.fx, 1.0 / self.fy);
        Matrix3x2::new(
            (a - b * d.x * d.x) * sx,
            (-b * d.x * d.y) * sy,
            (-b * d.y * d.x) * sx,
            (a - b * d.y * d.y) * sy,
            0.0,
            0.0,
        )
    }

    /// Projects a camera-frame point to a raw (distorted) pixel; `None` behind the camera or outside
    /// the distortion model's domain.
    pub fn project(&self, x: &Vector3<f64>) -> Option<Vector2<f64>> {
        if x.z <= 0.0 {
            return None;
        }
        let u = Vector2::new(x.x / x.z, x.y / x.z);
        self.distort_normalized(&u).map(|d| self.denormalize(&d))
    }

    /// Whether a raw pixel lies in the image (pixel edges at -0.5 and size - 0.5) widened by `margin`.
    pub fn contains(&self, p: &Vector2<f64>, margin: f64) -> bool {
        p.x >= -0.5 - margin
            && p.y >= -0.5 - margin
            && p.x <= self.width as f64 - 0.5 + margin
            && p.y <= self.height as f64 - 0.5 + margin
    }
}

/// A number for a message: plain when moderate, in exponent form when huge or tiny (`1e300`, not
/// three hundred digits).
pub(crate) fn short_number(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e9).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(lambda: f64) -> Camera {
        Camera::new(
            4090,
            3072,
            6428.2619,
            6425.1360,
            2061.0438,
            1546.1847,
            Distortion::Division { lambda },
        )
        .expect("valid camera")
    }

    #[test]
    fn division_model_round_trips_over_the_image() {
        for lambda in [-0.5, -0.0994, 0.0, 0.3] {
            let c = cam(lambda);
            for &(x, y) in &[
                (0.0, 0.0),
                (4089.0, 3071.0),
                (2000.0, 100.0),
                (2061.0438, 1546.1847),
            ] {
                let p = Vector2::new(x, y);
                let u = c.undistort_pixel(&p);
                let back = c.distort_pixel(&u).expect("inside domain");
                assert!(
                    (back - p).norm() < 1e-9,
                    "lambda {lambda}: {p:?} -> {back:?}"
                );
            }
        }
    }

    #[test]
    fn ray_jacobian_matches_finite_differences() {
        let c = cam(-0.3);
        let p = Vector2::new(300.0, 2900.0);
        let j = c.ray_jacobian(&p);
        let h = 1e-4;
        for k in 0..2 {
            let mut dp = Vector2::zeros();
            dp[k] = h;
            let num = (c.ray(&(p + dp)) - c.ray(&(p - dp))) / (2.0 * h);
            assert!((num - j.column(k)).norm() < 1e-10);
        }
    }

    #[test]
    fn rejects_bad_fields() {
        let good = cam(0.0);
        let mut c = good;
        c.fx = -1.0;
        assert!(c
            .validate("cam.json")
            .unwrap_err()
            .to_string()
            .contains("`fx`"));
        c = good;
        c.cy = f64::NAN;
        assert!(c
            .validate("cam.json")
            .unwrap_err()
            .to_string()
            .contains("`cy`"));
        c = good;
        c.width = 0;
        assert!(c.validate("cam.json").is_err());
        c = good;
        c.distortion = Distortion::Division { lambda: 20.0 };
        assert!(c
            .validate("cam.json")
            .unwrap_err()
            .to_string()
            .contains("not invertible"));
        c.distortion = Distortion::Division { lambda: -20.0 };
        assert!(c
            .validate("cam.json")
            .unwrap_err()
            .to_string()
            .contains("too strong"));
    }
}
