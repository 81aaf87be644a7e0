//! The lens distortion models beside the paper's division model (eq. 21): OpenCV's radial-tangential
//! model (standard, 4 or 5 coefficients, and rational, 8) and the equidistant fisheye model
//! (Kannala-Brandt, OpenCV `cv::fisheye`). Each acts on focal-normalised coordinates and has both
//! directions:
//!
//! * **forward** (undistorted ray `(x, y, 1)` -> distorted normalised point), in closed form, used per
//!   output pixel by the warp and by projection;
//! * **inverse** (distorted -> undistorted), by Newton's method to [`INVERSE_TOLERANCE`] (in
//!   normalised units: about 1e-9 px for focal lengths up to 10^4 px), used by the solver and by
//!   detection.
//!
//! The formulas are OpenCV's (`projectPoints`, `fisheye::projectPoints`), term for term:
//!
//! * radtan: `r^2 = x^2 + y^2`, `f = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)`,
//!   `x' = x f + 2 p1 x y + p2 (r^2 + 2 x^2)`, `y' = y f + p1 (r^2 + 2 y^2) + 2 p2 x y`;
//! * equidistant: `theta = atan(r)`, `theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 +
//!   k4 theta^8)`, `(x', y') = (theta_d / r) (x, y)`.
//!
//! Beyond the radius where a model's radial profile turns back (`d r_d / d r_u <= 0`), or where the
//! Jacobian's determinant is not positive, the forward map is refused: a ray there would land on a
//! pixel that belongs to another ray (a ghost), so the warp leaves it empty.

use nalgebra::{Matrix2, Vector2};

/// Convergence of the inverse: the forward image of the solution is within this of the distorted
/// point (focal-normalised units).
pub const INVERSE_TOLERANCE: f64 = 1e-13;
/// Newton iterations of the inverse before it is declared not to converge.
const INVERSE_ITERATIONS: usize = 60;
/// Samples of the radial profile between the centre and a point when checking it is one-to-one there.
const PROFILE_SAMPLES: usize = 64;
/// Largest angle between a ray and the optical axis that the equidistant model maps (a pinhole
/// output view needs `tan(theta)` finite), degrees.
pub const MAX_RAY_ANGLE_DEG: f64 = 85.0;

/// The division model's forward map in closed form, `d = 2 u / (1 + sqrt(1 - 4 lambda |u|^2))`;
/// `None` where `1 - 4 lambda |u|^2 < 0` (no distorted point maps there).
pub fn division_forward(lambda: f64, u: &Vector2<f64>) -> Option<Vector2<f64>> {
    let disc = 1.0 - 4.0 * lambda * u.norm_squared();
    (disc >= 0.0).then(|| u * (2.0 / (1.0 + disc.sqrt())))
}

/// The division model's inverse map `u = d / (1 + lambda |d|^2)` differentiated at the distorted
/// point `d`: `du/dd = I / q - 2 lambda d d^T / q^2` with `q = 1 + lambda |d|^2`.
pub fn division_inverse_jacobian(lambda: f64, d: &Vector2<f64>) -> Matrix2<f64> {
    let q = 1.0 + lambda * d.norm_squared();
    Matrix2::identity() / q - (d * d.transpose()) * (2.0 * lambda / (q * q))
}

/// OpenCV's radial-tangential coefficients in OpenCV's order `[k1, k2, p1, p2, k3, k4, k5, k6]`
/// (unused ones zero).
pub type RadTanCoefficients = [f64; 8];

/// The radial-tangential forward map and its Jacobian at `u`.
pub fn radtan_forward(c: &RadTanCoefficients, u: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
    let [k1, k2, p1, p2, k3, k4, k5, k6] = *c;
    let (x, y) = (u.x, u.y);
    let r2 = x * x + y * y;
    let a = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    let b = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
    let f = a / b;
    // df / d(r^2).
    let da = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
    let db = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2);
    let df = (da * b - a * db) / (b * b);
    let d = Vector2::new(
        x * f + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * f + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    );
    let xy = 2.0 * x * y * df + 2.0 * p1 * x + 2.0 * p2 * y;
    let j = Matrix2::new(
        f + 2.0 * x * x * df + 2.0 * p1 * y + 6.0 * p2 * x,
        xy,
        xy,
        f + 2.0 * y * y * df + 6.0 * p1 * y + 2.0 * p2 * x,
    );
    (d, j)
}

/// The radial profile of the radtan model, `r_d(r) = r f(r^2)`, differentiated (tangential terms
/// aside).
fn radtan_profile_slope(c: &RadTanCoefficients, r: f64) -> f64 {
    let (_, j) = radtan_forward(
        &[c[0], c[1], 0.0, 0.0, c[4], c[5], c[6], c[7]],
        &Vector2::new(r, 0.0),
    );
    j[(0, 0)]
}

/// `theta_d(theta)` of the equidistant model and its derivative.
fn equidistant_theta_d(k: &[f64; 4], theta: f64) -> (f64, f64) {
    let t2 = theta * theta;
    let poly = 1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])));
    let dpoly = 1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])));
    (theta * poly, dpoly)
}

/// Step of [`equidistant_ray_angle`]'s walk along the profile, radians (0.05°).
pub const RAY_ANGLE_STEP: f64 = 0.05 * std::f64::consts::PI / 180.0;

/// The angle off the optical axis (radians, below 180°) of the ray the equidistant profile
/// `theta_d(theta)` maps to the distorted radius `theta_d`, found along the profile while it rises
/// from the centre (to [`RAY_ANGLE_STEP`]); `None` where it turns back first. For messages: a
/// lens one-to-one over the image whose corners lie beyond [`MAX_RAY_ANGLE_DEG`].
pub fn equidistant_ray_angle(k: &[f64; 4], theta_d: f64) -> Option<f64> {
    let mut theta = 0.0;
    while theta < std::f64::consts::PI {
        let (f, df) = equidistant_theta_d(k, theta);
        if f >= theta_d {
            return Some(theta);
        }
        if df.is_nan() || df <= 0.0 {
            return None;
        }
        theta += RAY_ANGLE_STEP;
    }
    None
}

/// The equidistant forward map and its Jacobian at `u`.
pub fn equidistant_forward(k: &[f64; 4], u: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
    let r2 = u.norm_squared();
    let r = r2.sqrt();
    if r < 1e-12 {
        return (*u, Matrix2::identity());
    }
    let theta = r.atan();
    let (theta_d, dtheta_d) = equidistant_theta_d(k, theta);
    let s = theta_d / r;
    // ds/dr = (theta_d'(theta) / (1 + r^2) - s) / r.
    let ds = (dtheta_d / (1.0 + r2) - s) / r;
    let j = Matrix2::identity() * s + (u * u.transpose()) * (ds / r);
    (u * s, j)
}

/// Whether the radial profile rises from the centre out to radius `r` (sampled at 64 points): the
/// model is one-to-one out there.
pub fn profile_rises(slope: impl Fn(f64) -> f64, r: f64) -> bool {
    (1..=PROFILE_SAMPLES).all(|i| slope(r * i as f64 / PROFILE_SAMPLES as f64) > 0.0)
}

/// The radial profile's slope of the radtan model at radius `r`.
pub fn radtan_slope(c: &RadTanCoefficients) -> impl Fn(f64) -> f64 + '_ {
    move |r| radtan_profile_slope(c, r)
}

/// The radial profile's slope of the equidistant model at (undistorted) radius `r`.
pub fn equidistant_slope(k: &[f64; 4]) -> impl Fn(f64) -> f64 + '_ {
    move |r| {
        let theta = r.atan();
        equidistant_theta_d(k, theta).1 / (1.0 + r * r)
    }
}

/// Newton's method on `forward(u) = d` from `start`; `None` if it does not converge to
/// [`INVERSE_TOLERANCE`] or meets a singular Jacobian.
pub fn newton_inverse(
    forward: impl Fn(&Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>),
    d: &Vector2<f64>,
    start: Vector2<f64>,
) -> Option<Vector2<f64>> {
    let mut u = start;
    for _ in 0..INVERSE_ITERATIONS {
        let (f, j) = forward(&u);
        let e = f - d;
        if !e.iter().all(|v| v.is_finite()) {
            return None;
        }
        if e.norm() <= INVERSE_TOLERANCE {
            return Some(u);
        }
        let step = j.try_inverse()? * e;
        // Damped where a full step would overshoot far (strong distortion near the edge).
        let limit = 0.5 * (1.0 + u.norm());
        let step = if step.norm() > limit {
            step * (limit / step.norm())
        } else {
            step
        };
        u -= step;
    }
    let (f, _) = forward(&u);
    ((f - d).norm() <= INVERSE_TOLERANCE * 100.0).then_some(u)
}

/// The equidistant inverse: `theta` from `theta_d = |d|` by one-dimensional Newton, then
/// `u = d tan(theta) / theta_d`.
pub fn equidistant_inverse(k: &[f64; 4], d: &Vector2<f64>) -> Option<Vector2<f64>> {
    let theta_d = d.norm();
    if theta_d < 1e-12 {
        return Some(*d);
    }
    let mut theta = theta_d;
    let max_theta = MAX_RAY_ANGLE_DEG.to_radians();
    for _ in 0..INVERSE_ITERATIONS {
        let (f, df) = equidistant_theta_d(k, theta);
        let e = f - theta_d;
        if e.abs() <= INVERSE_TOLERANCE {
            if !(0.0..=max_theta).contains(&theta) {
                return None;
            }
            return Some(d * (theta.tan() / theta_d));
        }
        // A non-positive (or NaN) slope: the profile turned back; no unique theta.
        if df.is_nan() || df <= 0.0 {
            return None;
        }
        theta = (theta - e / df).clamp(0.0, max_theta * 1.05);
    }
    None
}
