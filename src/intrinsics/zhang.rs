//! Zhang's calibration with the one-parameter division model (the paper's section 5.2, eq. 21).
//!
//! 1. Per view, the board -> image homography by the normalised DLT (Hartley).
//! 2. Zhang's closed form: `B = K^-T K^-1` from the two constraints each homography gives
//!    (`h1^T B h2 = 0`, `h1^T B h1 = h2^T B h2`), solved by SVD; `K` from `B` (zero skew).
//! 3. Poses from `K^-1 H` (rotation orthonormalised by SVD).
//! 4. Levenberg-Marquardt over `fx, fy, cx, cy`, the division `lambda` and every pose (rotation
//!    vector, translation), minimising the reprojection error in pixels; the projection is the
//!    camera model the rest of plumbline uses ([`Camera::project`]).
//! 5. Uncertainty: `sigma^2 (J^T J)^-1` with `sigma^2 = SSR / (2N - p)`; per-view RMS errors.

use nalgebra::{DMatrix, DVector, Matrix3, Vector2, Vector3, SVD};

use crate::error::{Error, Result};
use crate::geometry::rotation::{orthonormalize, so3_exp, so3_log};
use crate::geometry::{Camera, Distortion};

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
    /// The camera (K and the division lambda).
    pub camera: Camera,
    /// RMS reprojection error over all corners, pixels.
    pub rms_px: f64,
    /// Per view: (name, RMS px, largest error px).
    pub per_view: Vec<(String, f64, f64)>,
    /// Standard deviations of fx, fy, cx, cy (pixels) and lambda.
    pub std: [f64; 5],
    /// Levenberg-Marquardt iterations.
    pub iterations: usize,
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

/// Parameter vector: fx, fy, cx, cy, lambda, then per view (rotation vector, translation).
fn unpack(p: &DVector<f64>, width: u32, height: u32) -> Camera {
    Camera {
        width,
        height,
        fx: p[0],
        fy: p[1],
        cx: p[2],
        cy: p[3],
        distortion: Distortion::Division { lambda: p[4] },
    }
}

fn residuals(p: &DVector<f64>, views: &[BoardView], width: u32, height: u32) -> DVector<f64> {
    let cam = unpack(p, width, height);
    let n: usize = views.iter().map(|v| v.board.len()).sum();
    let mut r = DVector::zeros(2 * n);
    let mut k = 0;
    for (vi, v) in views.iter().enumerate() {
        let o = 5 + 6 * vi;
        let rot = so3_exp(&Vector3::new(p[o], p[o + 1], p[o + 2]));
        let t = Vector3::new(p[o + 3], p[o + 4], p[o + 5]);
        for (b, px) in v.board.iter().zip(&v.pixels) {
            let xc = rot * Vector3::new(b.x, b.y, 0.0) + t;
            // Outside the model's domain the residual is made large rather than undefined.
            let proj = cam.project(&xc).unwrap_or(Vector2::new(1e6, 1e6));
            r[k] = proj.x - px.x;
            r[k + 1] = proj.y - px.y;
            k += 2;
        }
    }
    r
}

/// Calibrates a camera of `width x height` from board views (at least 3).
pub fn calibrate_intrinsics(
    views: &[BoardView],
    width: u32,
    height: u32,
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
    let k = closed_form_k(&hs).ok_or_else(|| {
        Error::Degenerate(
            "the board views do not determine K (tilt the board differently between views)".into(),
        )
    })?;
    let np = 5 + 6 * views.len();
    let mut p = DVector::zeros(np);
    p[0] = k[(0, 0)];
    p[1] = k[(1, 1)];
    p[2] = k[(0, 2)];
    p[3] = k[(1, 2)];
    p[4] = 0.0;
    for (vi, h) in hs.iter().enumerate() {
        let (r, t) = pose_from(&k, h).ok_or_else(|| Error::Degenerate("singular K".into()))?;
        let w = so3_log(&r);
        for c in 0..3 {
            p[5 + 6 * vi + c] = w[c];
            p[5 + 6 * vi + 3 + c] = t[c];
        }
    }
    // Levenberg-Marquardt with a forward-difference Jacobian.
    let mut r = residuals(&p, views, width, height);
    let mut cost = r.norm_squared();
    let mut mu = 1e-3;
    let mut iterations = 0;
    let mut jac = DMatrix::zeros(r.len(), np);
    for _ in 0..MAX_ITERATIONS {
        iterations += 1;
        for c in 0..np {
            let h = FD_STEP * p[c].abs().max(1e-3);
            let mut q = p.clone();
            q[c] += h;
            let rq = residuals(&q, views, width, height);
            jac.set_column(c, &((rq - &r) / h));
        }
        let jtj = jac.transpose() * &jac;
        let jtr = jac.transpose() * &r;
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj.clone();
            for d in 0..np {
                a[(d, d)] += mu * jtj[(d, d)].max(1e-12);
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&(-&jtr))) else {
                mu *= 10.0;
                continue;
            };
            let q = &p + &step;
            let rq = residuals(&q, views, width, height);
            let c2 = rq.norm_squared();
            if c2 < cost {
                let rel = (cost - c2) / cost.max(f64::MIN_POSITIVE);
                p = q;
                r = rq;
                cost = c2;
                mu = (mu * 0.3).max(1e-12);
                improved = true;
                if rel < COST_TOLERANCE {
                    break;
                }
                break;
            }
            mu *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let camera = unpack(&p, width, height);
    camera.validate("calibrated camera")?;
    let n = r.len() / 2;
    let rms = (cost / n as f64).sqrt();
    let dof = (r.len() as f64 - np as f64).max(1.0);
    let sigma2 = cost / dof;
    let cov = (jac.transpose() * &jac).try_inverse().map(|m| m * sigma2);
    let std: [f64; 5] =
        std::array::from_fn(|i| cov.as_ref().map_or(f64::NAN, |c| c[(i, i)].max(0.0).sqrt()));
    let mut per_view = Vec::new();
    let mut k = 0;
    for v in views {
        let m = v.board.len();
        let errs: Vec<f64> = (0..m)
            .map(|i| (r[k + 2 * i].powi(2) + r[k + 2 * i + 1].powi(2)).sqrt())
            .collect();
        k += 2 * m;
        let rms_v = (errs.iter().map(|e| e * e).sum::<f64>() / m as f64).sqrt();
        per_view.push((
            v.name.clone(),
            rms_v,
            errs.iter().copied().fold(0.0, f64::max),
        ));
    }
    Ok(IntrinsicCalibration {
        camera,
        rms_px: rms,
        per_view,
        std,
        iterations,
    })
}
