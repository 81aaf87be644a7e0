//! The pinhole camera `K` (eq. 9) with its lens distortion model, both ways: the paper's
//! one-parameter division model (eq. 21), here in closed form, and OpenCV's radial-tangential and
//! equidistant (fisheye) models ([`super::lens`]).
//!
//! Conventions (see `README.md`, "Conventions"): pixel centres at integers, x right, y down; the division
//! model acts on coordinates normalised by the focal lengths, `d = ((x - cx)/fx, (y - cy)/fy)`:
//!
//! * distorted -> undistorted: `u = d / (1 + lambda |d|^2)`;
//! * undistorted -> distorted, closed form: `r_d = (1 - sqrt(1 - 4 lambda r_u^2)) / (2 lambda r_u)`,
//!   evaluated here in the rationalised, cancellation-free form `r_d = 2 r_u / (1 + sqrt(1 - 4 lambda r_u^2))`.
//!
//! A camera is valid only if its model is one-to-one over the whole image. Division: `1 + lambda
//! r_d^2 > 0` and `lambda r_d^2 <= 1` at every corner, which is exactly where the closed-form inverse
//! (with `1 - 4 lambda r_u^2 >= 0`) returns the original point. Radtan and equidistant: every point of
//! the image's border (every [`BORDER_STEP_PX`] pixels) inverts, and between the centre and its
//! undistorted position the radial profile rises and the Jacobian's determinant stays positive;
//! otherwise the error names the border pixel where the model folds.

use nalgebra::{Matrix2, Matrix3, Matrix3x2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::lens;
use crate::error::{Error, Result};

/// Spacing of the border points at which a radtan or equidistant camera is checked to be
/// one-to-one, pixels.
pub const BORDER_STEP_PX: f64 = 4.0;
/// How far beyond the farthest undistorted border point the warp applies a radtan or equidistant
/// model (an output canvas may reach past the image; past this, nothing of the image lies).
pub const FORWARD_REACH_FACTOR: f64 = 2.0;
/// Steps of the scan for the radius where a model's radial profile turns back.
const REACH_STEPS: usize = 1024;
/// Points checked between the centre and each border point's undistorted position (the Jacobian's
/// determinant must stay positive).
const FOLD_CHECK_SAMPLES: usize = 32;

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

/// Largest accepted ratio of the two focal lengths (`fx / fy` or `fy / fx`): anamorphic lenses
/// squeeze 2x, and 10x is no lens but a typing slip (`"fy": 50000` for 500).
pub const MAX_FOCAL_ASPECT: f64 = 10.0;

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
    /// OpenCV's radial-tangential model (ROS `plumb_bob` / `rational_polynomial`, Kalibr `radtan`):
    /// the standard model with 4 or 5 coefficients, the rational one with 8.
    #[serde(rename = "radtan")]
    RadTan {
        /// `[k1, k2, p1, p2, k3, k4, k5, k6]` in OpenCV's order; those beyond `count` are 0.
        coefficients: [f64; 8],
        /// How many coefficients the camera file gives: 4, 5 or 8.
        count: u8,
    },
    /// The equidistant fisheye model (OpenCV `cv::fisheye`, Kalibr `equidistant`, Kannala-Brandt).
    Equidistant {
        /// `[k1, k2, k3, k4]`.
        coefficients: [f64; 4],
    },
}

/// Coefficient counts of the radtan model: OpenCV's standard model without and with `k3`, and
/// its rational model.
pub const RADTAN_COUNTS: [usize; 3] = [4, 5, 8];

impl Distortion {
    /// The division parameter (0 for other models and for none).
    pub fn lambda(&self) -> f64 {
        match *self {
            Distortion::Division { lambda } => lambda,
            _ => 0.0,
        }
    }

    /// A radtan model from OpenCV's coefficient list (4, 5 or 8 numbers, OpenCV's order).
    pub fn radtan(coefficients: &[f64]) -> Result<Self> {
        if !RADTAN_COUNTS.contains(&coefficients.len()) {
            return Err(Error::invalid(
                "distortion.coefficients",
                format!(
                    "the radtan model takes 4, 5 or 8 coefficients ([k1, k2, p1, p2, k3, k4, k5, k6]), \
                     got {}",
                    coefficients.len()
                ),
            ));
        }
        let mut c = [0.0; 8];
        c[..coefficients.len()].copy_from_slice(coefficients);
        Ok(Distortion::RadTan {
            coefficients: c,
            count: coefficients.len() as u8,
        })
    }

    /// The model's name in camera files.
    pub fn name(&self) -> &'static str {
        match self {
            Distortion::None => "none",
            Distortion::Division { .. } => "division",
            Distortion::RadTan { .. } => "radtan",
            Distortion::Equidistant { .. } => "equidistant",
        }
    }

    /// The coefficients as the camera file lists them (empty for none, `[lambda]` for division).
    pub fn coefficients(&self) -> Vec<f64> {
        match *self {
            Distortion::None => Vec::new(),
            Distortion::Division { lambda } => vec![lambda],
            Distortion::RadTan {
                coefficients,
                count,
            } => coefficients[..(count as usize).min(8)].to_vec(),
            Distortion::Equidistant { coefficients } => coefficients.to_vec(),
        }
    }

    /// Whether the model is the identity.
    pub fn is_identity(&self) -> bool {
        match self {
            Distortion::None => true,
            Distortion::Division { lambda } => *lambda == 0.0,
            Distortion::RadTan { coefficients, .. } => coefficients.iter().all(|&c| c == 0.0),
            Distortion::Equidistant { .. } => false,
        }
    }

    /// Undistorted -> distorted, focal-normalised coordinates, with the Jacobian of the map; `None`
    /// outside the model's domain (division: `1 - 4 lambda r_u^2 < 0`; radtan and equidistant:
    /// beyond where the radial profile turns back or the Jacobian's determinant is not positive).
    pub fn forward(&self, u: &Vector2<f64>) -> Option<(Vector2<f64>, Matrix2<f64>)> {
        match self {
            Distortion::None => Some((*u, Matrix2::identity())),
            Distortion::Division { lambda } => {
                let d = lens::division_forward(*lambda, u)?;
                Some((
                    d,
                    lens::division_inverse_jacobian(*lambda, &d).try_inverse()?,
                ))
            }
            Distortion::RadTan { coefficients, .. } => {
                let r = u.norm();
                if !lens::profile_rises(lens::radtan_slope(coefficients), r) {
                    return None;
                }
                let (d, j) = lens::radtan_forward(coefficients, u);
                (j.determinant() > 0.0).then_some((d, j))
            }
            Distortion::Equidistant { coefficients } => {
                let r = u.norm();
                if r.atan() > lens::MAX_RAY_ANGLE_DEG.to_radians()
                    || !lens::profile_rises(lens::equidistant_slope(coefficients), r)
                {
                    return None;
                }
                let (d, j) = lens::equidistant_forward(coefficients, u);
                (j.determinant() > 0.0).then_some((d, j))
            }
        }
    }

    /// Distorted -> undistorted, focal-normalised coordinates (closed form for division, Newton's
    /// method to [`lens::INVERSE_TOLERANCE`] otherwise); `None` where it does not converge.
    pub fn inverse(&self, d: &Vector2<f64>) -> Option<Vector2<f64>> {
        match self {
            Distortion::None => Some(*d),
            Distortion::Division { lambda } => Some(d / (1.0 + lambda * d.norm_squared())),
            Distortion::RadTan { coefficients, .. } => {
                lens::newton_inverse(|u| lens::radtan_forward(coefficients, u), d, *d)
            }
            Distortion::Equidistant { coefficients } => lens::equidistant_inverse(coefficients, d),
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
    /// Whether a `width` x `height` frame is this camera's size, or the error naming `what` (the
    /// frame argument, or the file it was read from) that every command and the library give.
    pub fn check_size(&self, what: impl Into<String>, width: u32, height: u32) -> Result<()> {
        if (width, height) == (self.width, self.height) {
            return Ok(());
        }
        Err(Error::invalid(
            what,
            format!(
                "is {width}x{height} but the camera file describes {}x{} images",
                self.width, self.height
            ),
        ))
    }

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
        self.validate_fields(&|name| format!("{context}: field `{name}`"))
    }

    /// [`Camera::validate`] with the error naming what `field` makes of a camera file's field
    /// (`width`, `height`, `fx`, `fy`, `cx`, `cy`, `distortion.lambda`,
    /// `distortion.coefficients`): the key of another format's file the value came from.
    pub fn validate_fields(&self, field: &dyn Fn(&str) -> String) -> Result<()> {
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
        let aspect = self.fx.max(self.fy) / self.fx.min(self.fy);
        if aspect > MAX_FOCAL_ASPECT {
            return Err(Error::invalid(
                field("fy"),
                format!(
                    "fx = {} and fy = {} px differ {:.0}-fold, more than the {MAX_FOCAL_ASPECT}x \
                     of any lens (an anamorphic one squeezes 2x): is one of them mistyped?",
                    short_number(self.fx),
                    short_number(self.fy),
                    aspect
                ),
            ));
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
        match self.distortion {
            Distortion::None => Ok(()),
            Distortion::Division { lambda } => self.validate_division(lambda, &field),
            Distortion::RadTan {
                coefficients,
                count,
            } => {
                if !RADTAN_COUNTS.contains(&(count as usize)) {
                    return Err(Error::invalid(
                        field("distortion.coefficients"),
                        format!("the radtan model takes 4, 5 or 8 coefficients, got {count}"),
                    ));
                }
                self.validate_coefficients(&coefficients, &field)?;
                if coefficients[count as usize..].iter().any(|&c| c != 0.0) {
                    return Err(Error::invalid(
                        field("distortion.coefficients"),
                        format!("coefficients beyond the {count} given must be 0"),
                    ));
                }
                self.validate_one_to_one(&field)
            }
            Distortion::Equidistant { coefficients } => {
                self.validate_coefficients(&coefficients, &field)?;
                self.validate_one_to_one(&field)
            }
        }
    }

    fn validate_coefficients(&self, c: &[f64], field: &dyn Fn(&str) -> String) -> Result<()> {
        match c.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(Error::invalid(
                field(&format!("distortion.coefficients[{i}]")),
                format!("must be finite, got {}", c[i]),
            )),
            None => Ok(()),
        }
    }

    fn validate_division(&self, lambda: f64, field: &dyn Fn(&str) -> String) -> Result<()> {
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
                    "lambda={} is too strong for this image: 1 + lambda*r_d^2 = {} at the \
                     corners (the undistorted image would be unbounded)",
                    crate::error::shown(lambda),
                    crate::error::shown((denominator * 1e4).round() / 1e4)
                ),
            ));
        }
        if lambda * r2 > 1.0 {
            return Err(Error::invalid(
                field("distortion.lambda"),
                format!(
                    "lambda={} folds the image over: lambda*r_d^2 = {} > 1 at the corners, so the \
                     model is not invertible there (1 - 4*lambda*r_u^2 >= 0 fails for the inverse)",
                    crate::error::shown(lambda),
                    crate::error::shown((lambda * r2 * 1e4).round() / 1e4)
                ),
            ));
        }
        Ok(())
    }

    /// Largest squared undistorted normalised radius at which the forward model is used by the warp:
    /// division and none, unbounded (the closed form's own domain applies); radtan and equidistant,
    /// where the radial profile first turns back, at most [`FORWARD_REACH_FACTOR`] times the farthest
    /// undistorted border point (and, for equidistant, [`lens::MAX_RAY_ANGLE_DEG`] off the axis).
    /// Beyond the fold a ray would land on another ray's pixel; the warp leaves it empty.
    pub fn forward_reach_sq(&self) -> f64 {
        let slope: Box<dyn Fn(f64) -> f64> = match &self.distortion {
            Distortion::None | Distortion::Division { .. } => return f64::INFINITY,
            Distortion::RadTan { coefficients, .. } => Box::new(lens::radtan_slope(coefficients)),
            Distortion::Equidistant { coefficients } => {
                Box::new(lens::equidistant_slope(coefficients))
            }
        };
        let farthest = self
            .border_points()
            .iter()
            .map(|b| self.undistort_normalized(&self.normalize(b)).norm())
            .filter(|r| r.is_finite())
            .fold(0.0, f64::max);
        let mut reach = FORWARD_REACH_FACTOR * farthest;
        if let Distortion::Equidistant { .. } = self.distortion {
            reach = reach.min(lens::MAX_RAY_ANGLE_DEG.to_radians().tan());
        }
        let steps = REACH_STEPS;
        for i in 1..=steps {
            let r = reach * i as f64 / steps as f64;
            let s = slope(r);
            if s.is_nan() || s <= 0.0 {
                reach = reach * (i - 1) as f64 / steps as f64;
                break;
            }
        }
        reach * reach
    }

    /// The image's border, every [`BORDER_STEP_PX`] pixels and at the corners (pixel edges).
    pub fn border_points(&self) -> Vec<Vector2<f64>> {
        let (x1, y1) = (self.width as f64 - 0.5, self.height as f64 - 0.5);
        let along = |len: f64| {
            let n = (len / BORDER_STEP_PX).ceil().max(1.0) as usize;
            (0..=n).map(move |i| -0.5 + len * i as f64 / n as f64)
        };
        let mut out = Vec::new();
        for x in along(x1 + 0.5) {
            out.push(Vector2::new(x, -0.5));
            out.push(Vector2::new(x, y1));
        }
        for y in along(y1 + 0.5) {
            out.push(Vector2::new(-0.5, y));
            out.push(Vector2::new(x1, y));
        }
        out
    }

    /// Radtan and equidistant: every border point inverts, and the forward map is one-to-one
    /// between the centre and its undistorted position.
    fn validate_one_to_one(&self, field: &dyn Fn(&str) -> String) -> Result<()> {
        let model = self.distortion.name();
        for b in self.border_points() {
            let d = self.normalize(&b);
            let folds = |why: String| {
                Error::invalid(
                    field("distortion.coefficients"),
                    format!(
                        "the {model} model is not one-to-one over the image: it folds at raw pixel \
                         ({:.1}, {:.1}) ({why})",
                        b.x, b.y
                    ),
                )
            };
            let Some(u) = self.distortion.inverse(&d) else {
                // A wide fisheye is one-to-one there but its ray lies beyond what a pinhole view
                // holds: say that, not that it folds.
                if let Distortion::Equidistant { coefficients } = &self.distortion {
                    let max = lens::MAX_RAY_ANGLE_DEG;
                    if let Some(angle) = lens::equidistant_ray_angle(coefficients, d.norm())
                        .map(f64::to_degrees)
                        .filter(|a| *a > max)
                    {
                        return Err(Error::invalid(
                            field("distortion.coefficients"),
                            format!(
                                "the equidistant model maps raw pixel ({:.1}, {:.1}) to a ray \
                                 {angle:.1}° off the optical axis, beyond the {max}° a levelled \
                                 (pinhole) view can hold; plumbline cannot level this lens's \
                                 whole field (crop the frames to within {max}°)",
                                b.x, b.y
                            ),
                        ));
                    }
                }
                return Err(folds("no undistorted point maps there".into()));
            };
            for i in 1..=FOLD_CHECK_SAMPLES {
                let t = i as f64 / FOLD_CHECK_SAMPLES as f64;
                if self.distortion.forward(&(u * t)).is_none() {
                    return Err(folds(format!(
                        "the map turns back at {:.0}% of the way from the centre, undistorted radius \
                         {:.4}",
                        t * 100.0,
                        (u * t).norm()
                    )));
                }
            }
            let back = self.distortion.forward(&u).map(|(f, _)| f);
            if back.is_none_or(|f| (f - d).norm() > 1e-9) {
                return Err(folds("the inverse does not return to it".into()));
            }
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

    /// Distorted -> undistorted, normalised coordinates: for division `u = d / (1 + lambda |d|^2)`
    /// (eq. 21); for radtan and equidistant Newton's method ([`Distortion::inverse`]). NaN where no
    /// undistorted point maps to `d` (never inside a valid camera's image).
    pub fn undistort_normalized(&self, d: &Vector2<f64>) -> Vector2<f64> {
        self.distortion
            .inverse(d)
            .unwrap_or(Vector2::new(f64::NAN, f64::NAN))
    }

    /// Undistorted -> distorted, normalised coordinates, in closed form. `None` outside the model's
    /// domain ([`Distortion::forward`]).
    pub fn distort_normalized(&self, u: &Vector2<f64>) -> Option<Vector2<f64>> {
        match self.distortion {
            // The division model's closed form without its Jacobian (the warp's reference).
            Distortion::Division { lambda } => lens::division_forward(lambda, u),
            _ => self.distortion.forward(u).map(|(d, _)| d),
        }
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

    /// Derivative of [`Camera::ray`] with respect to the raw pixel (3x2, last row zero): for
    /// division in closed form, otherwise the inverse of the forward map's Jacobian at the ray.
    pub fn ray_jacobian(&self, p: &Vector2<f64>) -> Matrix3x2<f64> {
        let d = self.normalize(p);
        let du_dd = match self.distortion {
            Distortion::None => Matrix2::identity(),
            Distortion::Division { lambda } => lens::division_inverse_jacobian(lambda, &d),
            _ => {
                let u = self.undistort_normalized(&d);
                self.distortion
                    .forward(&u)
                    .and_then(|(_, j)| j.try_inverse())
                    .unwrap_or(Matrix2::from_element(f64::NAN))
            }
        };
        // Then dd/dp = diag(1/fx, 1/fy).
        let (sx, sy) = (1.0 / self.fx, 1.0 / self.fy);
        Matrix3x2::new(
            du_dd[(0, 0)] * sx,
            du_dd[(0, 1)] * sy,
            du_dd[(1, 0)] * sx,
            du_dd[(1, 1)] * sy,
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

    /// A wide 2048 x 1536 lens of each model (fx = 0.75 width for radtan, an about 145 degree diagonal
    /// fisheye for equidistant).
    fn wide(distortion: Distortion) -> Camera {
        let f = match distortion {
            Distortion::Equidistant { .. } => 1000.0,
            _ => 1536.0,
        };
        Camera::new(2048, 1536, f, f * 1.001, 1030.5, 765.25, distortion).expect("valid camera")
    }

    fn wide_models() -> Vec<Distortion> {
        vec![
            Distortion::radtan(&[-0.28, 0.09, 0.0012, -0.0008]).expect("radtan4"),
            Distortion::radtan(&[-0.3, 0.12, 0.0012, -0.0008, -0.02]).expect("radtan5"),
            Distortion::radtan(&[0.8, -0.2, 0.001, 0.0005, 0.01, 1.1, -0.05, 0.02])
                .expect("radtan8"),
            Distortion::Equidistant {
                coefficients: [-0.01, 0.03, -0.02, 0.004],
            },
            Distortion::Division { lambda: -0.2 },
        ]
    }

    #[test]
    fn every_model_round_trips_over_the_image_to_1e6_px() {
        for model in wide_models() {
            let c = wide(model);
            let mut worst: f64 = 0.0;
            for i in 0..=40 {
                for j in 0..=30 {
                    let p = Vector2::new(
                        -0.5 + 2048.0 * i as f64 / 40.0,
                        -0.5 + 1536.0 * j as f64 / 30.0,
                    );
                    let u = c.undistort_pixel(&p);
                    let back = c.distort_pixel(&u).expect("inside the domain");
                    worst = worst.max((back - p).norm());
                }
            }
            assert!(worst < 1e-6, "{model:?}: round trip {worst:e} px");
        }
    }

    #[test]
    fn every_models_ray_jacobian_matches_finite_differences() {
        for model in wide_models() {
            let c = wide(model);
            for p in [Vector2::new(10.0, 20.0), Vector2::new(1500.0, 900.0)] {
                let j = c.ray_jacobian(&p);
                let h = 1e-3;
                for k in 0..2 {
                    let mut dp = Vector2::zeros();
                    dp[k] = h;
                    let num = (c.ray(&(p + dp)) - c.ray(&(p - dp))) / (2.0 * h);
                    assert!(
                        (num - j.column(k)).norm() < 1e-9 * (1.0 + num.norm()) + 1e-10,
                        "{model:?} at {p:?}: {num:?} vs {:?}",
                        j.column(k)
                    );
                }
                // The forward Jacobian against finite differences too.
                let u = c.normalize(&c.undistort_pixel(&p));
                let (_, jf) = c.distortion.forward(&u).expect("forward");
                for k in 0..2 {
                    let mut du = Vector2::zeros();
                    du[k] = 1e-6;
                    let a = c.distortion.forward(&(u + du)).expect("forward").0;
                    let b = c.distortion.forward(&(u - du)).expect("forward").0;
                    let num = (a - b) / 2e-6;
                    assert!((num - jf.column(k)).norm() < 1e-7, "{model:?}: {num:?}");
                }
            }
        }
    }

    #[test]
    fn a_model_that_folds_inside_the_image_is_refused_naming_where() {
        // k1 = -0.6 with nothing to balance it turns back at r = 1/sqrt(1.8) = 0.75, inside a
        // 2048-wide image at fx = 1000 (corner radius 1.28).
        let c = Camera {
            width: 2048,
            height: 1536,
            fx: 1000.0,
            fy: 1000.0,
            cx: 1024.0,
            cy: 768.0,
            distortion: Distortion::radtan(&[-0.6, 0.0, 0.0, 0.0]).expect("radtan"),
        };
        let e = c.validate("cam.json").unwrap_err().to_string();
        assert!(
            e.contains("cam.json") && e.contains("folds at raw pixel"),
            "{e}"
        );
        let mut bad = c;
        bad.distortion = Distortion::RadTan {
            coefficients: [0.1, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            count: 4,
        };
        let e = bad.validate("cam.json").unwrap_err().to_string();
        assert!(e.contains("distortion.coefficients[1]"), "{e}");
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
