//! Zhang's calibration with a chosen lens model ([`LensModel`]: the paper's one-parameter division
//! model of section 5.2, eq. 21, by default; OpenCV's radial-tangential models; the equidistant
//! fisheye model).
//!
//! 1. Per view, the board -> image homography by the normalised DLT (Hartley).
//! 2. Zhang's closed form: `B = K^-T K^-1` from the two constraints each homography gives
//!    (`h1^T B h2 = 0`, `h1^T B h1 = h2^T B h2`), solved by SVD; `K` from `B` (zero skew).
//! 3. Poses from `K^-1 H` (rotation orthonormalised by SVD).
//! 4. Levenberg-Marquardt over `fx, fy, cx, cy`, the model's coefficients and every pose (rotation
//!    vector, translation), minimising the reprojection error in pixels; the projection is the
//!    camera model the rest of plumbline uses ([`Camera::project`]). A step that would make the
//!    camera fold over the image ([`Camera::validate`]) is refused like one that raises the cost.
//!    The rational model (`radtan8`), badly conditioned with few views, starts from the
//!    five-coefficient fit with `k4 = k5 = k6 = 0`. The equidistant model also starts from
//!    cv::fisheye's start (a pure equidistant lens centred on the frame, poses from the corners'
//!    rays) and keeps the better fit: a wide fisheye's corners leave Zhang's pinhole start far off.
//! 5. Uncertainty: `sigma^2 (J^T J)^-1` with `sigma^2 = SSR / (2N - p)`; per-view RMS errors.

use nalgebra::{DMatrix, DVector, Matrix3, Vector2, Vector3, SVD};

pub use super::model::LensModel;
use crate::error::{Error, Result};
use crate::geometry::rotation::{orthonormalize, so3_exp, so3_log};
use crate::geometry::Camera;

/// One view: board points (metres, z = 0) and their pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardView {
    /// Name (for reports).
    pub name: String,
    /// Board coordinates (x, y) of the corners, metres.
    pub board: Vec<Vector2<f64>>,
    /// Their pixels.
    pub pixels: Vec<Vector2<f64>>,
}

/// The result.
#[derive(Debug, Clone, PartialEq)]
pub struct IntrinsicCalibration {
    /// The camera (K and the fitted distortion).
    pub camera: Camera,
    /// The lens model fitted.
    pub model: LensModel,
    /// RMS reprojection error over all corners, pixels: `sqrt(sum |e_i|^2 / N)` over the `N`
    /// corners (the statistic `cv::calibrateCamera` returns).
    pub rms_px: f64,
    /// Per view: (name, RMS px, largest error px).
    pub per_view: Vec<(String, f64, f64)>,
    /// Standard deviations in the order of [`IntrinsicCalibration::parameter_names`]: fx, fy, cx,
    /// cy (pixels), then the model's coefficients.
    pub std: Vec<f64>,
    /// Levenberg-Marquardt iterations (both stages for `radtan8`).
    pub iterations: usize,
}

impl IntrinsicCalibration {
    /// The names of the intrinsic parameters: `fx, fy, cx, cy`, then the model's coefficients.
    pub fn parameter_names(&self) -> Vec<&'static str> {
        let mut names = INTRINSIC_NAMES.to_vec();
        names.extend_from_slice(self.model.coefficient_names());
        names
    }

    /// The values of the intrinsic parameters, in the order of
    /// [`IntrinsicCalibration::parameter_names`].
    pub fn parameters(&self) -> Vec<f64> {
        let c = &self.camera;
        let mut values = vec![c.fx, c.fy, c.cx, c.cy];
        values.extend(model_coefficients(self.model, c));
        values
    }
}

/// The names of the pinhole parameters that lead the parameter vector.
pub const INTRINSIC_NAMES: [&str; 4] = ["fx", "fy", "cx", "cy"];

/// The model's coefficients of a camera, in the model's order (the rational model's eight, the
/// standard one's five).
fn model_coefficients(model: LensModel, camera: &Camera) -> Vec<f64> {
    let mut c = camera.distortion.coefficients();
    c.resize(model.len(), 0.0);
    c
}

/// Most LM iterations.
const MAX_ITERATIONS: usize = 100;
/// Relative cost decrease that ends the iterations.
const COST_TOLERANCE: f64 = 1e-12;
/// Finite-difference step for the Jacobian, relative.
const FD_STEP: f64 = 1e-6;

fn normalisation(pts: &[Vector2<f64>]) -> Matrix3<f64> {
    let n = pts.len() as f64;
    let c = pts.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let d = pts.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    let s = if d > 0.0 {
        std::f64::consts::SQRT_2 / d
    } else {
        1.0
    };
    Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0)
}

/// The homography board -> image (normalised DLT).
pub fn homography(board: &[Vector2<f64>], pixels: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    if board.len() < 4 || board.len() != pixels.len() {
        return None;
    }
    let (ta, tb) = (normalisation(board), normalisation(pixels));
    let mut a = DMatrix::zeros(2 * board.len(), 9);
    for (k, (p, q)) in board.iter().zip(pixels).enumerate() {
        let p = ta * Vector3::new(p.x, p.y, 1.0);
        let q = tb * Vector3::new(q.x, q.y, 1.0);
        let (x, y, u, v) = (p.x / p.z, p.y / p.z, q.x / q.z, q.y / q.z);
        let r1 = [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u];
        let r2 = [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v];
        for c in 0..9 {
            a[(2 * k, c)] = r1[c];
            a[(2 * k + 1, c)] = r2[c];
        }
    }
    let svd = SVD::new(a.transpose() * &a, true, true);
    let v = svd.v_t?;
    let (i, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let h = v.row(i);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let out = tb.try_inverse()? * hn * ta;
    Some(out / out[(2, 2)])
}

fn v_ij(h: &Matrix3<f64>, i: usize, j: usize) -> [f64; 6] {
    let (hi, hj) = (h.column(i), h.column(j));
    [
        hi[0] * hj[0],
        hi[0] * hj[1] + hi[1] * hj[0],
        hi[1] * hj[1],
        hi[2] * hj[0] + hi[0] * hj[2],
        hi[2] * hj[1] + hi[1] * hj[2],
        hi[2] * hj[2],
    ]
}

/// Zhang's closed-form `K` from the homographies (zero skew).
pub fn closed_form_k(hs: &[Matrix3<f64>]) -> Option<Matrix3<f64>> {
    let mut v = DMatrix::zeros(2 * hs.len(), 6);
    for (k, h) in hs.iter().enumerate() {
        let a = v_ij(h, 0, 1);
        let b = v_ij(h, 0, 0);
        let c = v_ij(h, 1, 1);
        for m in 0..6 {
            v[(2 * k, m)] = a[m];
            v[(2 * k + 1, m)] = b[m] - c[m];
        }
    }
    let svd = SVD::new(v.transpose() * &v, true, true);
    let vt = svd.v_t?;
    let (i, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let b = vt.row(i);
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let v0 = (b12 * b13 - b11 * b23) / (b11 * b22 - b12 * b12);
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    let alpha = (lambda / b11).sqrt();
    let beta = (lambda * b11 / (b11 * b22 - b12 * b12)).sqrt();
    let gamma = -b12 * alpha * alpha * beta / lambda;
    let u0 = gamma * v0 / beta - b13 * alpha * alpha / lambda;
    let k = Matrix3::new(alpha, 0.0, u0, 0.0, beta, v0, 0.0, 0.0, 1.0);
    k.iter().all(|x| x.is_finite()).then_some(k)
}

fn pose_from(k: &Matrix3<f64>, h: &Matrix3<f64>) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let kinv = k.try_inverse()?;
    let (h1, h2, h3) = (
        h.column(0).into_owned(),
        h.column(1).into_owned(),
        h.column(2).into_owned(),
    );
    let s = 1.0 / (kinv * h1).norm();
    let mut r1 = kinv * h1 * s;
    let mut r2 = kinv * h2 * s;
    let mut t = kinv * h3 * s;
    if t.z < 0.0 {
        r1 = -r1;
        r2 = -r2;
        t = -t;
    }
    let r = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    Some((orthonormalize(&r), t))
}

/// Parameters per pose: rotation vector, translation.
const POSE_PARAMETERS: usize = 6;
/// Tries per Levenberg-Marquardt iteration (the damping grows tenfold after each refused step).
const STEP_TRIES: usize = 10;
/// The damping the iterations start with (relative to the diagonal of `J^T J`).
const INITIAL_DAMPING: f64 = 1e-3;
/// The damping's factor after an accepted step, and its floor.
const DAMPING_DECREASE: f64 = 0.3;
/// The smallest damping.
const MIN_DAMPING: f64 = 1e-12;
/// Bisections locating the boundary of valid cameras between the start and a folded free fit.
const BOUNDARY_BISECTIONS: usize = 30;
/// Pixel residual standing for a projection outside the model's domain (large rather than undefined).
const OUTSIDE_DOMAIN_PX: f64 = 1e6;
/// How much larger than the free fit's RMS reprojection error the nearest valid camera's may be,
/// as a factor and in pixels, before the valid camera is taken to misdescribe the lens rather than
/// to trim an extrapolation beyond the board's corners: over both the calibration is refused, with
/// the free fit's reason. (A wide fisheye whose corners lie beyond
/// [`crate::geometry::lens::MAX_RAY_ANGLE_DEG`], fitted inside it, gave 47% of the true focal
/// length at 1.90 px against the free fit's 0.48; a rational lens fitted with five radtan coefficients, 0.083 px against 0.060 and
/// its focal length within 0.6%, is kept.)
const MAX_HELD_RMS_RATIO: f64 = 2.0;
/// See [`MAX_HELD_RMS_RATIO`], pixels.
const MAX_HELD_EXTRA_RMS_PX: f64 = 0.5;

/// The parameter vector: `fx, fy, cx, cy`, the model's coefficients, then per view (rotation
/// vector, translation).
struct Layout {
    model: LensModel,
    width: u32,
    height: u32,
}

impl Layout {
    /// Where the poses begin.
    fn pose_offset(&self) -> usize {
        INTRINSIC_NAMES.len() + self.model.len()
    }

    /// The camera of a parameter vector.
    fn camera(&self, p: &DVector<f64>) -> Camera {
        let n = INTRINSIC_NAMES.len();
        let coefficients: Vec<f64> = (n..self.pose_offset()).map(|i| p[i]).collect();
        Camera {
            width: self.width,
            height: self.height,
            fx: p[0],
            fy: p[1],
            cx: p[2],
            cy: p[3],
            distortion: self.model.distortion(&coefficients),
        }
    }

    /// Whether the camera of `p` is valid (one-to-one over the image, plausible intrinsics).
    fn valid(&self, p: &DVector<f64>) -> bool {
        self.camera(p).validate("calibrated camera").is_ok()
    }
}

/// The residuals (projection minus pixel, x then y per corner) of one view at pose `pose` (rotation
/// vector, translation) into `out`.
fn view_residuals(cam: &Camera, pose: &[f64], view: &BoardView, out: &mut [f64]) {
    let rot = so3_exp(&Vector3::new(pose[0], pose[1], pose[2]));
    let t = Vector3::new(pose[3], pose[4], pose[5]);
    for (k, (b, px)) in view.board.iter().zip(&view.pixels).enumerate() {
        let xc = rot * Vector3::new(b.x, b.y, 0.0) + t;
        let proj = cam
            .project(&xc)
            .unwrap_or(Vector2::new(OUTSIDE_DOMAIN_PX, OUTSIDE_DOMAIN_PX));
        out[2 * k] = proj.x - px.x;
        out[2 * k + 1] = proj.y - px.y;
    }
}

/// The rows of each view in the residual vector.
fn view_rows(views: &[BoardView]) -> Vec<std::ops::Range<usize>> {
    let mut start = 0;
    views
        .iter()
        .map(|v| {
            let r = start..start + 2 * v.board.len();
            start = r.end;
            r
        })
        .collect()
}

fn residuals(p: &DVector<f64>, views: &[BoardView], layout: &Layout) -> DVector<f64> {
    let cam = layout.camera(p);
    let rows = view_rows(views);
    let mut r = DVector::zeros(rows.last().map_or(0, |x| x.end));
    let o = layout.pose_offset();
    for (vi, (v, range)) in views.iter().zip(rows).enumerate() {
        let pose = o + POSE_PARAMETERS * vi;
        view_residuals(
            &cam,
            &p.as_slice()[pose..pose + POSE_PARAMETERS],
            v,
            &mut r.as_mut_slice()[range],
        );
    }
    r
}

/// The forward-difference Jacobian of the residuals at `p` (`r` its residuals): the intrinsic
/// columns over every view, each pose's columns over its own view only (zero elsewhere).
fn jacobian(
    p: &DVector<f64>,
    r: &DVector<f64>,
    views: &[BoardView],
    layout: &Layout,
) -> DMatrix<f64> {
    let np = p.len();
    let mut jac = DMatrix::zeros(r.len(), np);
    let step = |x: f64| FD_STEP * x.abs().max(1e-3);
    for c in 0..layout.pose_offset() {
        let h = step(p[c]);
        let mut q = p.clone();
        q[c] += h;
        let rq = residuals(&q, views, layout);
        jac.set_column(c, &((rq - r) / h));
    }
    let cam = layout.camera(p);
    let o = layout.pose_offset();
    for (vi, (v, range)) in views.iter().zip(view_rows(views)).enumerate() {
        let at = o + POSE_PARAMETERS * vi;
        let mut out = vec![0.0; range.len()];
        for c in at..at + POSE_PARAMETERS {
            let h = step(p[c]);
            let mut pose = p.as_slice()[at..at + POSE_PARAMETERS].to_vec();
            pose[c - at] += h;
            view_residuals(&cam, &pose, v, &mut out);
            for (i, row) in range.clone().enumerate() {
                jac[(row, c)] = (out[i] - r[row]) / h;
            }
        }
    }
    jac
}

/// The state the refinement ends in.
struct Refined {
    p: DVector<f64>,
    r: DVector<f64>,
    cost: f64,
    iterations: usize,
}

/// Levenberg-Marquardt from `p` (Marquardt's scaling: the damping multiplies the diagonal of
/// `J^T J`). `constrained`: once the camera is valid, a step that makes it invalid is refused.
fn refine(mut p: DVector<f64>, views: &[BoardView], layout: &Layout, constrained: bool) -> Refined {
    let np = p.len();
    let mut r = residuals(&p, views, layout);
    let mut cost = r.norm_squared();
    let mut mu = INITIAL_DAMPING;
    let mut iterations = 0;
    for _ in 0..MAX_ITERATIONS {
        iterations += 1;
        let jac = jacobian(&p, &r, views, layout);
        let jtj = jac.transpose() * &jac;
        let jtr = jac.transpose() * &r;
        let keep_valid = constrained && layout.valid(&p);
        let mut improved = false;
        let mut converged = false;
        for _ in 0..STEP_TRIES {
            let mut a = jtj.clone();
            for d in 0..np {
                a[(d, d)] += mu * jtj[(d, d)].max(1e-12);
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&(-&jtr))) else {
                mu *= 10.0;
                continue;
            };
            let q = &p + &step;
            let rq = residuals(&q, views, layout);
            let c2 = rq.norm_squared();
            if c2 < cost && (!keep_valid || layout.valid(&q)) {
                converged = (cost - c2) / cost.max(f64::MIN_POSITIVE) < COST_TOLERANCE;
                p = q;
                r = rq;
                cost = c2;
                mu = (mu * DAMPING_DECREASE).max(MIN_DAMPING);
                improved = true;
                break;
            }
            mu *= 10.0;
        }
        if !improved || converged {
            break;
        }
    }
    Refined {
        p,
        r,
        cost,
        iterations,
    }
}

/// Refines from `p` freely (as OpenCV does: the path may cross cameras that fold over the image).
/// Where the camera it ends in folds over the image (a fit that extrapolates badly beyond the
/// board's corners), the constrained refinement (steps that would fold it refused) runs from two
/// valid starts and the lower cost wins: `p` itself, and the free fit with its coefficients drawn
/// back towards `p`'s as little as keeps the camera valid (by [`BOUNDARY_BISECTIONS`] bisections).
///
/// Refused when the valid camera reprojects the corners more than [`MAX_HELD_RMS_RATIO`] times and
/// [`MAX_HELD_EXTRA_RMS_PX`] worse than the free fit (the views need a camera plumbline cannot use,
/// and the valid one is not the lens), or when no valid camera is reached.
fn refine_valid(p: DVector<f64>, views: &[BoardView], layout: &Layout) -> Result<Refined> {
    let free = refine(p.clone(), views, layout, false);
    let Err(why) = layout.camera(&free.p).validate("the fitted camera") else {
        return Ok(free);
    };
    let mut iterations = free.iterations;
    let mut best: Option<Refined> = None;
    let coefficients = INTRINSIC_NAMES.len()..layout.pose_offset();
    let blend = |t: f64| {
        let mut q = free.p.clone();
        for i in coefficients.clone() {
            q[i] = p[i] + t * (free.p[i] - p[i]);
        }
        q
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..BOUNDARY_BISECTIONS {
        let mid = 0.5 * (lo + hi);
        if layout.valid(&blend(mid)) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    for start in [blend(lo), p] {
        let held = refine(start, views, layout, true);
        iterations += held.iterations;
        if layout.valid(&held.p) && best.as_ref().is_none_or(|b| held.cost < b.cost) {
            best = Some(held);
        }
    }
    let corners = (free.r.len() / 2).max(1) as f64;
    let rms = |cost: f64| (cost / corners).sqrt();
    let f = layout.camera(&free.p);
    // Corners the free fit throws beyond its model's domain stand at OUTSIDE_DOMAIN_PX: counted
    // apart, not in the RMS.
    let (outside, inside) = free
        .r
        .as_slice()
        .chunks(2)
        .fold((0usize, 0.0), |(n, sum), c| {
            let e = c[0] * c[0] + c[1] * c[1];
            match e.sqrt() >= 0.5 * OUTSIDE_DOMAIN_PX {
                true => (n + 1, sum),
                false => (n, sum + e),
            }
        });
    let beyond = if outside > 0 {
        format!(", {outside} corners beyond the model's reach left out of it")
    } else {
        String::new()
    };
    let unusable = format!(
        "the board views fit fx={:.1}, fy={:.1} (RMS {:.3} px{beyond}), a camera plumbline \
         cannot use ({why})",
        f.fx,
        f.fy,
        (inside / (corners - outside as f64).max(1.0)).sqrt()
    );
    match best {
        Some(held)
            if rms(held.cost) > MAX_HELD_RMS_RATIO * rms(free.cost)
                && rms(held.cost) > rms(free.cost) + MAX_HELD_EXTRA_RMS_PX =>
        {
            let h = layout.camera(&held.p);
            Err(Error::invalid(
                format!("--model {}", layout.model),
                format!(
                    "{unusable}; the nearest usable {} camera (fx={:.1}, fy={:.1}) reprojects \
                     them with RMS {:.3} px, so it would not describe this lens",
                    layout.model,
                    h.fx,
                    h.fy,
                    rms(held.cost)
                ),
            ))
        }
        Some(held) => Ok(Refined { iterations, ..held }),
        // No valid camera reached from either start (one that starts invalid, as the fisheye
        // start of a wide frame does, stays so).
        None => Err(Error::invalid(
            format!("--model {}", layout.model),
            unusable,
        )),
    }
}

/// Focal length of the fisheye start, as the frame's longer side over this (cv::fisheye's start:
/// a 180-degree circle as wide as the frame).
const FISHEYE_START_FOCAL_DIVISOR: f64 = std::f64::consts::PI;
/// Corners farther off the axis than this, radians, at the fisheye start are left out of their
/// view's starting pose (their pinhole points run off to infinity at 90 degrees).
const FISHEYE_START_MAX_ANGLE: f64 = 1.4;

/// The equidistant fit's second start, the one cv::fisheye takes: a pure equidistant lens (no
/// coefficients) of focal length the frame's longer side over [`FISHEYE_START_FOCAL_DIVISOR`]
/// centred, and each view's pose from the homography between its board and its corners' rays.
/// `None` where a view has too few corners within [`FISHEYE_START_MAX_ANGLE`] or no homography.
/// (Zhang's closed form on the raw corners of a 165-degree fisheye gave fx = 3108 for 275, and the
/// refinement stayed there at 2.4 px RMS; from this start it reached 0.06 px, as cv::fisheye.)
fn fisheye_start(views: &[BoardView], width: u32, height: u32) -> Option<DVector<f64>> {
    let f = f64::from(width.max(height)) / FISHEYE_START_FOCAL_DIVISOR;
    let (cx, cy) = (
        (f64::from(width) - 1.0) / 2.0,
        (f64::from(height) - 1.0) / 2.0,
    );
    let mut p = vec![f, f, cx, cy];
    p.extend([0.0; 4]);
    for v in views {
        let (board, rays): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) = v
            .board
            .iter()
            .zip(&v.pixels)
            .filter_map(|(b, px)| {
                let m = Vector2::new((px.x - cx) / f, (px.y - cy) / f);
                let theta = m.norm();
                let scale = if theta > 0.0 {
                    theta.tan() / theta
                } else {
                    1.0
                };
                (theta < FISHEYE_START_MAX_ANGLE).then_some((*b, m * scale))
            })
            .unzip();
        let h = homography(&board, &rays)?;
        let (r, t) = pose_from(&Matrix3::identity(), &h)?;
        p.extend(so3_log(&r).iter());
        p.extend(t.iter());
    }
    Some(DVector::from_vec(p))
}

/// The least angle, degrees, between the board's normals in two of the views (their largest
/// pairwise angle, through a nominal lens: focal length the frame's longer side): views whose
/// boards all face the camera alike (one pose photographed again, the board moved but not
/// turned) leave Zhang's closed form without a camera, and the fit's nonsense (fx and fy 29-fold
/// apart) was blamed on a mistyped number. Real calibration sets spread 30° and more.
const MIN_TILT_SPREAD_DEG: f64 = 3.0;

/// The largest angle, degrees, between the board's normals in two views of homographies `hs`, seen
/// through a nominal pinhole of the frame `width x height` (focal length its longer side, centred):
/// an angle between poses, not a measurement (`None` where a pose cannot be taken apart).
fn tilt_spread(hs: &[Matrix3<f64>], width: u32, height: u32) -> Option<f64> {
    let f = f64::from(width.max(height));
    let k = Matrix3::new(
        f,
        0.0,
        f64::from(width) / 2.0,
        0.0,
        f,
        f64::from(height) / 2.0,
        0.0,
        0.0,
        1.0,
    );
    let normals: Vec<Vector3<f64>> = hs
        .iter()
        .map(|h| pose_from(&k, h).map(|(r, _)| r.column(2).into_owned()))
        .collect::<Option<_>>()?;
    let mut widest: f64 = 0.0;
    for (i, a) in normals.iter().enumerate() {
        for b in &normals[i + 1..] {
            widest = widest.max(a.dot(b).clamp(-1.0, 1.0).acos().to_degrees());
        }
    }
    Some(widest)
}

/// Calibrates a camera of `width x height` with the lens `model` from board views (at least 3).
pub fn calibrate_intrinsics(
    views: &[BoardView],
    width: u32,
    height: u32,
    model: LensModel,
) -> Result<IntrinsicCalibration> {
    if views.len() < 3 {
        return Err(Error::Degenerate(format!(
            "camera calibration needs at least 3 views of the board, got {} (aim for 10 or more at varied angles)",
            views.len()
        )));
    }
    let hs: Vec<Matrix3<f64>> = views
        .iter()
        .map(|v| {
            homography(&v.board, &v.pixels)
                .ok_or_else(|| Error::Degenerate(format!("view {}: no homography", v.name)))
        })
        .collect::<Result<_>>()?;
    if let Some(spread) = tilt_spread(&hs, width, height).filter(|s| *s < MIN_TILT_SPREAD_DEG) {
        return Err(Error::Degenerate(format!(
            "the board faces the camera alike in every view (their tilts differ by {spread:.1}° at \
             most: one pose photographed again, or the board moved without turning it), which \
             does not determine the camera: tilt the board differently between views, by 20° or \
             more about both axes"
        )));
    }
    let closed_form = closed_form_k(&hs).ok_or_else(|| {
        Error::Degenerate(
            "the board views do not determine K: Zhang's closed form found no camera (tilt the \
             board differently between views; a lens too distorted for a pinhole start, such as \
             a wide fisheye, fails here too: use views where the board fills less of the frame)"
                .into(),
        )
    });
    // The rational model starts from the standard model's fit.
    let first = match model {
        LensModel::RadTan8 => LensModel::RadTan,
        m => m,
    };
    let stage = Layout {
        model: first,
        width,
        height,
    };
    let zhang = closed_form.and_then(|k| {
        let mut p = vec![k[(0, 0)], k[(1, 1)], k[(0, 2)], k[(1, 2)]];
        p.extend(first.start());
        for h in &hs {
            let (r, t) = pose_from(&k, h).ok_or_else(|| Error::Degenerate("singular K".into()))?;
            p.extend(so3_log(&r).iter());
            p.extend(t.iter());
        }
        refine_valid(DVector::from_vec(p), views, &stage)
    });
    // A fisheye's corners bend too far for a pinhole start: the equidistant fit also starts from
    // cv::fisheye's, and keeps the better of the two.
    let fisheye = (model == LensModel::Equidistant)
        .then(|| fisheye_start(views, width, height))
        .flatten()
        .map(|p| refine_valid(p, views, &stage));
    let mut refined = match (zhang, fisheye) {
        // (refine_valid gives only valid cameras.)
        (Ok(a), Some(Ok(b))) if b.cost < a.cost => b,
        (Ok(a), _) => a,
        (Err(_), Some(Ok(b))) => b,
        // Where neither start gives a usable camera, the fisheye start's reason: its free fit
        // is the lens (Zhang's start, stuck, named a focal length 20% off).
        (Err(_), Some(Err(e))) | (Err(e), None) => return Err(e),
    };
    let layout = Layout {
        model,
        width,
        height,
    };
    if first != model {
        // k4, k5, k6 = 0 inserted after the standard model's five coefficients.
        let at = stage.pose_offset();
        let extra = layout.pose_offset() - at;
        let start = refined.p.clone().insert_rows(at, extra, 0.0);
        let more = refine_valid(start, views, &layout)?;
        refined = Refined {
            iterations: refined.iterations + more.iterations,
            ..more
        };
    }
    let Refined {
        p,
        r,
        cost,
        iterations,
    } = refined;
    let camera = layout.camera(&p);
    camera.validate("calibrated camera")?;
    let np = p.len();
    let jac = jacobian(&p, &r, views, &layout);
    let n = r.len() / 2;
    let rms = (cost / n as f64).sqrt();
    let dof = (r.len() as f64 - np as f64).max(1.0);
    let sigma2 = cost / dof;
    let cov = (jac.transpose() * &jac).try_inverse().map(|m| m * sigma2);
    let std: Vec<f64> = (0..layout.pose_offset())
        .map(|i| cov.as_ref().map_or(f64::NAN, |c| c[(i, i)].max(0.0).sqrt()))
        .collect();
    let per_view = views
        .iter()
        .zip(view_rows(views))
        .map(|(v, range)| {
            let e = &r.as_slice()[range];
            let errs: Vec<f64> = e.chunks(2).map(|c| c[0].hypot(c[1])).collect();
            let m = errs.len().max(1) as f64;
            let rms_v = (errs.iter().map(|e| e * e).sum::<f64>() / m).sqrt();
            (
                v.name.clone(),
                rms_v,
                errs.iter().copied().fold(0.0, f64::max),
            )
        })
        .collect();
    Ok(IntrinsicCalibration {
        camera,
        model,
        rms_px: rms,
        per_view,
        std,
        iterations,
    })
}
