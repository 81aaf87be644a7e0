//! The plumb-line residual of eq. (17), its scale in pixels and its Jacobian on SO(3).
//!
//! With `[X Y Z]^T = R_i R_ic K^-1 [x y 1]^T` (eq. 15) for the two undistorted endpoints, eq. (17) is
//! `X1 Y2 - X2 Y1 = e_z . (R_i R_ic (m1 x m2)) = h . n`, where `m = K^-1 [u; 1]` are the endpoint rays,
//! `n = m1 x m2` is the normal of the plane through the camera centre and the line, and
//! `h = R_ic^T R_i^T e_z` is geodetic "up" seen from the camera. A plumb line's plane contains the
//! vertical, so `h . n = 0`.
//!
//! Raw eq. (17) has no unit and weighs long lines, lines far from the centre and different focal lengths
//! differently. We divide it by its first-order standard deviation under unit pixel noise on each raw
//! endpoint coordinate (the Sampson approximation): the weighted residual is, to first order, the
//! smallest endpoint displacement in pixels that makes the line plumb. So its RMS is in pixels, the
//! least-squares fit is the maximum-likelihood one for Gaussian endpoint noise, and the covariance from
//! the normal matrix is honest.

use nalgebra::{Matrix3x2, Vector2, Vector3};

use crate::geometry::Camera;

/// Floor on the residual scale, guarding against a zero-length line (rejected earlier anyway).
const MIN_SCALE: f64 = 1e-300;

/// One line prepared for the solver: endpoint rays and their derivatives with respect to raw pixels.
#[derive(Debug, Clone, Copy)]
pub struct PlumbLine {
    /// Index of the image the line belongs to.
    pub image: usize,
    /// Index of the line within its image.
    pub index: usize,
    /// Ray of the first endpoint, `K^-1 [u1; 1]`.
    pub m1: Vector3<f64>,
    /// Ray of the second endpoint.
    pub m2: Vector3<f64>,
    /// `d m1 / d p1` (raw pixels).
    pub a1: Matrix3x2<f64>,
    /// `d m2 / d p2`.
    pub a2: Matrix3x2<f64>,
    /// Interpretation-plane normal `n = m1 x m2`.
    pub normal: Vector3<f64>,
}

impl PlumbLine {
    /// Prepares a line from its raw (distorted) endpoints `[x1, y1, x2, y2]`.
    pub fn new(camera: &Camera, image: usize, index: usize, endpoints: [f64; 4]) -> Self {
        let p1 = Vector2::new(endpoints[0], endpoints[1]);
        let p2 = Vector2::new(endpoints[2], endpoints[3]);
        let m1 = camera.ray(&p1);
        let m2 = camera.ray(&p2);
        PlumbLine {
            image,
            index,
            m1,
            m2,
            a1: camera.ray_jacobian(&p1),
            a2: camera.ray_jacobian(&p2),
            normal: m1.cross(&m2),
        }
    }

    /// Eq. (17): `X1 Y2 - X2 Y1 = h . (m1 x m2)` for camera-frame up direction `h`.
    pub fn plumb_residual(&self, up_in_camera: &Vector3<f64>) -> f64 {
        up_in_camera.dot(&self.normal)
    }

    /// Standard deviation of [`PlumbLine::plumb_residual`] per pixel of endpoint noise (first order).
    pub fn residual_scale(&self, up_in_camera: &Vector3<f64>) -> f64 {
        // d r / d p1 = A1^T (m2 x h), d r / d p2 = A2^T (h x m1).
        let g1 = self.a1.transpose() * self.m2.cross(up_in_camera);
        let g2 = self.a2.transpose() * up_in_camera.cross(&self.m1);
        (g1.norm_squared() + g2.norm_squared())
            .sqrt()
            .max(MIN_SCALE)
    }

    /// The weighted residual in pixels.
    pub fn weighted_residual(&self, up_in_camera: &Vector3<f64>) -> f64 {
        self.plumb_residual(up_in_camera) / self.residual_scale(up_in_camera)
    }

    /// Weighted residual (pixels) and its gradient with respect to `w` in `R_ic = R0 exp([w]x)`,
    /// where `up_in_camera = R0^T g`. The scale is held fixed in the derivative (it varies slowly).
    pub fn weighted_with_jacobian(&self, up_in_camera: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let s = self.residual_scale(up_in_camera);
        // h(w) = exp(-[w]x) h0  =>  d(h . n)/dw = n x h0.
        let j = self.normal.cross(up_in_camera) / s;
        (self.plumb_residual(up_in_camera) / s, j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rotation::so3_exp;
    use crate::geometry::Distortion;
    use nalgebra::Matrix3;

    fn camera() -> Camera {
        Camera::new(
            2048,
            2048,
            1343.9,
            1345.1,
            984.7,
            1051.8,
            Distortion::Division { lambda: -0.2 },
        )
        .expect("camera")
    }

    #[test]
    fn eq_17_equals_x1y2_minus_x2y1() {
        let cam = camera();
        let line = PlumbLine::new(&cam, 0, 0, [100.0, 200.0, 180.0, 1500.0]);
        let r = so3_exp(&Vector3::new(0.1, -1.4, 0.3)); // R_i R_ic
        let v1 = r * line.m1;
        let v2 = r * line.m2;
        let h = r.transpose() * Vector3::z();
        assert!((line.plumb_residual(&h) - (v1.x * v2.y - v2.x * v1.y)).abs() < 1e-12);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let cam = camera();
        let line = PlumbLine::new(&cam, 0, 0, [100.0, 200.0, 180.0, 1500.0]);
        let r0 = so3_exp(&Vector3::new(1.5, 0.1, -0.2));
        let g = Vector3::new(0.05, -0.03, 1.0).normalize();
        let (_, j) = line.weighted_with_jacobian(&(r0.transpose() * g));
        let s = line.residual_scale(&(r0.transpose() * g));
        let f = |w: Vector3<f64>| {
            let r: Matrix3<f64> = r0 * so3_exp(&w);
            line.plumb_residual(&(r.transpose() * g)) / s
        };
        let h = 1e-7;
        for k in 0..3 {
            let mut dw = Vector3::zeros();
            dw[k] = h;
            let num = (f(dw) - f(-dw)) / (2.0 * h);
            assert!(
                (num - j[k]).abs() < 1e-5 * j.norm().max(1.0),
                "{k}: {num} vs {}",
                j[k]
            );
        }
    }

    #[test]
    fn weighted_residual_is_in_pixels() {
        // A vertical line seen by a level camera displaced 1 px sideways at one end: residual ~ 1/sqrt(2).
        let cam =
            Camera::new(1000, 1000, 800.0, 800.0, 500.0, 500.0, Distortion::None).expect("camera");
        let up = -Vector3::y(); // level camera: up is -y
        let plumb = PlumbLine::new(&cam, 0, 0, [500.0, 100.0, 500.0, 900.0]);
        assert!(plumb.weighted_residual(&up).abs() < 1e-12);
        let tilted = PlumbLine::new(&cam, 0, 0, [501.0, 100.0, 500.0, 900.0]);
        assert!((tilted.weighted_residual(&up).abs() - 1.0 / 2f64.sqrt()).abs() < 1e-3);
    }
}
