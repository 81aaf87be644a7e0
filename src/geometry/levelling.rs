//! The levelling rotation and homography of Algorithm 1 (eqs. 7-13).
//!
//! `R_12 = R_h R_z(alpha) R_i(theta, phi) R_ic` (eq. 10) takes camera coordinates of the tilted camera to
//! those of a level camera; `H_12 = K_out R_12 K^-1` (eq. 11) maps an *undistorted* input pixel to the
//! output pixel. Unless the caller fixes `alpha`, it keeps the camera's heading: with
//! `d = R_i R_ic e_z` (the optical axis in the heading-free frame), `alpha = atan2(d_x, d_y)`, the smallest
//! rotation that levels the camera.
//!
//! Both ways to level share one core, [`level_with_rotation`], from the rotation `R_gc` taking camera
//! coordinates to the heading-free frame: [`level`] passes `R_gc = R_i R_ic` (a reading), and
//! [`level_from_up`] a rotation built from the camera-frame up direction alone (the image's own vertical
//! vanishing point, no reading); [`reading_from_up`] turns such a direction into the reading that would
//! have given it (eqs. 2-6 inverted), so a [`crate::correct::Corrector`] can apply it.

use nalgebra::{Matrix3, Vector3};

use super::camera::Camera;
use super::inclinometer::Reading;
use super::rotation::orthonormalize;
use super::rotation::rot_z;
use crate::error::{Error, Result};

/// Smallest horizontal component of the optical axis for which the heading is defined (the camera
/// looks within 0.06° of straight up or down below it).
pub const MIN_HORIZONTAL_AXIS: f64 = 1e-3;

/// `R_h` of eq. (7): geodetic -> level camera, a +90° rotation about X_g (y down = -Z_g, z forward = Y_g).
pub fn horizontal_camera_rotation() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0)
}

/// Smallest angle, degrees, between a frame's vertical (its up direction in camera coordinates) and the
/// camera's x-z plane for [`up_from_vanishing_point`] to tell up from down: the vertical must lie
/// within `90 - MIN_UPRIGHT_DEG` degrees of the image's up or down direction.
pub const MIN_UPRIGHT_DEG: f64 = 5.0;

/// The error of a heading that levelling cannot keep.
fn heading_undefined() -> Error {
    Error::Degenerate(format!(
        "the optical axis is within {:.2}° of vertical, so the heading that levelling keeps is \
         undefined; give alpha explicitly",
        MIN_HORIZONTAL_AXIS.asin().to_degrees()
    ))
}

/// The heading-preserving `alpha` (radians): `atan2(d_x, d_y)` with `d = R_i R_ic e_z`.
pub fn heading_preserving_alpha(r_i: &Matrix3<f64>, r_ic: &Matrix3<f64>) -> Result<f64> {
    heading_alpha(&(r_i * r_ic))
}

/// The heading-preserving `alpha` for a camera -> heading-free rotation `r_gc`: `atan2(d_x, d_y)`
/// with `d = r_gc e_z`.
fn heading_alpha(r_gc: &Matrix3<f64>) -> Result<f64> {
    let d = r_gc * Vector3::z();
    if d.x.hypot(d.y) < MIN_HORIZONTAL_AXIS {
        return Err(heading_undefined());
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
    level_with_rotation(camera, &(reading.rotation()? * r_ic), alpha, k_out)
}

/// The levelling core that [`level`] and [`level_from_up`] share: `R_12 = R_h R_z(alpha) R_gc` (eq. 10
/// with `R_gc = R_i R_ic`, camera -> heading-free frame) and `H_12 = K_out R_12 K^-1` (eq. 11).
/// `alpha = None` keeps the heading (`atan2(d_x, d_y)`, `d = R_gc e_z`); `k_out = None` uses the
/// input camera's `K`.
pub fn level_with_rotation(
    camera: &Camera,
    r_gc: &Matrix3<f64>,
    alpha: Option<f64>,
    k_out: Option<&Matrix3<f64>>,
) -> Result<Levelling> {
    let alpha = match alpha {
        Some(a) => a,
        None => heading_alpha(r_gc)?,
    };
    let r12 = horizontal_camera_rotation() * rot_z(alpha) * r_gc;
    let k = camera.k();
    let h12 = k_out.copied().unwrap_or(k) * r12 * camera.k_inv();
    Ok(Levelling { alpha, r12, h12 })
}

/// `v` scaled to unit length; an error naming `what` where it is not a finite non-zero vector.
fn unit(v: &Vector3<f64>, what: &str) -> Result<Vector3<f64>> {
    let n = v.norm();
    if !(n.is_finite() && n > 0.0) {
        return Err(Error::invalid(
            what,
            format!(
                "must be a finite non-zero vector, got ({}, {}, {})",
                v.x, v.y, v.z
            ),
        ));
    }
    Ok(v / n)
}

/// A camera -> heading-free rotation `R_gc` for a camera whose up direction (geodetic `Z_g`) is
/// `up_cam` in camera coordinates (any length): its `Z_o` is `up_cam`, its `Y_o` the horizontal part of
/// the optical axis, so the camera's own heading is 0 (`R_gc e_z` has no x component). An error where
/// `up_cam` is not a finite non-zero vector or the optical axis is (nearly) vertical.
pub fn rotation_from_up(up_cam: &Vector3<f64>) -> Result<Matrix3<f64>> {
    let z_o = unit(up_cam, "up direction")?;
    let horizontal = Vector3::z() - z_o * z_o.z;
    if horizontal.norm() < MIN_HORIZONTAL_AXIS {
        return Err(heading_undefined());
    }
    let y_o = horizontal.normalize();
    let x_o = y_o.cross(&z_o);
    // Rows: the heading-free axes in camera coordinates.
    Ok(orthonormalize(&Matrix3::from_rows(&[
        x_o.transpose(),
        y_o.transpose(),
        z_o.transpose(),
    ])))
}

/// The levelling of a frame from its camera-frame up direction alone (no reading, no `R_ic`): the
/// same rotation and homography as [`level`] from the reading that direction implies, whenever the
/// heading is kept (`alpha = None`). A given `alpha` is measured from the camera's own heading (its
/// optical axis's horizontal part), since without an inclinometer there is no other.
pub fn level_from_up(
    camera: &Camera,
    up_cam: &Vector3<f64>,
    alpha: Option<f64>,
    k_out: Option<&Matrix3<f64>>,
) -> Result<Levelling> {
    level_with_rotation(camera, &rotation_from_up(up_cam)?, alpha, k_out)
}

/// The camera-frame up direction (unit) of a vertical vanishing point `v` (undistorted pixels,
/// homogeneous): `K^-1 v`, signed so that it points to the image top (camera y is down) as it does for
/// a roughly upright camera. An error where `v` is not finite or the direction lies within
/// [`MIN_UPRIGHT_DEG`] of the camera's x-z plane, where up and down cannot be told apart.
pub fn up_from_vanishing_point(camera: &Camera, v: &Vector3<f64>) -> Result<Vector3<f64>> {
    let d = unit(&(camera.k_inv() * v), "vanishing point's direction K^-1 v")?;
    if d.y.abs() < MIN_UPRIGHT_DEG.to_radians().sin() {
        return Err(Error::Degenerate(format!(
            "the vertical vanishing point's direction lies {:.1}° from the camera's x-z plane, within \
             {MIN_UPRIGHT_DEG}° of it, so up cannot be told from down",
            d.y.abs().asin().to_degrees()
        )));
    }
    Ok(if d.y > 0.0 { -d } else { d })
}

/// The reading `(theta, phi)` at which a camera mounted with `r_ic` sees up along `up_cam` (camera
/// coordinates, any length): eqs. (2)-(6) inverted, `R_i^T e_z = R_ic up_cam = (sin theta, sin phi,
/// nu cos theta)`. With it a [`crate::correct::Corrector`] levels the frame exactly as
/// [`level_from_up`] does when the heading is kept. An error where the inclinometer's `Z_i` would point
/// below the horizon (no reading describes that).
pub fn reading_from_up(r_ic: &Matrix3<f64>, up_cam: &Vector3<f64>) -> Result<Reading> {
    let u = unit(&(r_ic * up_cam), "up direction")?;
    if u.z <= 0.0 {
        return Err(Error::Degenerate(format!(
            "the up direction lies {:.1}° from the inclinometer's Z_i axis, beyond 90°: no reading \
             describes it",
            u.z.clamp(-1.0, 1.0).acos().to_degrees()
        )));
    }
    Reading::new(
        u.x.clamp(-1.0, 1.0).asin().to_degrees(),
        u.y.clamp(-1.0, 1.0).asin().to_degrees(),
    )
}

/// The camera's roll in a view, radians: the angle from the image's up (`-y`) to the world's up at
/// the principal point, `(fx u_x, fy u_y)` with `u = (R_i R_ic)^T e_z` (the up direction in camera
/// coordinates), positive clockwise as the image is shown (toward `+x`), in `(-pi, pi]`. It is
/// about the angle the levelling turns the frame by: near 0 for an upright camera, near 90° for a
/// portrait one, near 180° where the levelled frame comes out upside down from the camera's own
/// image (a camera mounted so, or readings with their axes swapped or a sign flipped, which fit a
/// mounting turned a half-turn as well as the true one). `None` where the camera looks within
/// [`MIN_UPRIGHT_DEG`] of straight up or down (the roll is undefined there).
pub fn image_roll(camera: &Camera, r_ic: &Matrix3<f64>, reading: &Reading) -> Result<Option<f64>> {
    let up = (reading.rotation()? * r_ic).transpose() * Vector3::z();
    let (x, y) = (camera.fx * up.x, camera.fy * up.y);
    let across = (up.x * up.x + up.y * up.y).sqrt();
    Ok((across > MIN_UPRIGHT_DEG.to_radians().sin()).then(|| x.atan2(-y)))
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

    #[test]
    fn level_from_up_is_level_from_the_reading_it_implies() {
        let r_ic = crate::synth::system1_r_ic();
        for (theta, phi) in [(5.0, -3.0), (-12.0, 7.5), (0.0, 0.0), (30.0, 20.0)] {
            let reading = Reading::new(theta, phi).expect("reading");
            let up_cam = r_ic.transpose() * reading.up_in_inclinometer().expect("up");
            let a = level(&camera(), &r_ic, &reading, None, None).expect("level");
            // Any length of the up direction gives the same levelling.
            let b = level_from_up(&camera(), &(up_cam * 3.5), None, None).expect("from up");
            assert!((a.r12 - b.r12).norm() < 1e-12, "{theta} {phi}");
            assert!((a.h12 - b.h12).norm() < 1e-6 * a.h12.norm());
            let back = reading_from_up(&r_ic, &up_cam).expect("reading back");
            assert!((back.theta_deg - theta).abs() < 1e-9 && (back.phi_deg - phi).abs() < 1e-9);
            // The vanishing point of up, then back to the direction (either sign of v).
            let v = camera().k() * up_cam;
            for s in [1.0, -2.0] {
                let u = up_from_vanishing_point(&camera(), &(v * s)).expect("up");
                assert!((u - up_cam.normalize()).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn level_from_up_refuses_what_it_cannot_decide() {
        // The optical axis straight up: no heading to keep.
        assert!(level_from_up(&camera(), &Vector3::z(), None, None).is_err());
        assert!(level_from_up(&camera(), &Vector3::zeros(), None, None).is_err());
        // A vertical in the camera's x-z plane: up cannot be told from down.
        let v = camera().k() * Vector3::new(1.0, 0.01, 0.2);
        assert!(up_from_vanishing_point(&camera(), &v).is_err());
        // Up below the inclinometer's horizon.
        let r_ic = Matrix3::identity();
        assert!(reading_from_up(&r_ic, &Vector3::new(0.0, 0.2, -1.0)).is_err());
    }

    /// A camera on the nominal mount (eq. 19) rolled by `a` about its optical axis: its roll in an
    /// unrolled reading is `-a` (the world's up turns the other way in the image), a half-turn
    /// included; looking straight up it has none.
    #[test]
    fn image_roll_is_the_turn_about_the_optical_axis() {
        let square =
            Camera::new(1000, 800, 900.0, 900.0, 500.0, 400.0, Distortion::None).expect("camera");
        let r0 = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
        let level = Reading::new(0.0, 0.0).expect("reading");
        for a in [0.0f64, 30.0, -45.0, 90.0, 179.0] {
            let r_ic = r0 * rot_z(a.to_radians());
            let roll = image_roll(&square, &r_ic, &level)
                .expect("roll")
                .expect("defined");
            assert!(
                (roll.to_degrees() + a).abs() < 1e-9,
                "{a}°: {}",
                roll.to_degrees()
            );
        }
        let up = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert_eq!(image_roll(&square, &up, &level).expect("roll"), None);
    }
}
