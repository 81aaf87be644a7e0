//! Import of an OpenCV calibration (`cv::FileStorage` YAML or JSON, or plain JSON with
//! `camera_matrix`, `distortion_coefficients` and the image size): `K` is kept and the division
//! `lambda` is fitted by least squares to OpenCV's model (`k1, k2, p1, p2[, k3[, k4, k5, k6]]`) over a
//! grid covering the image; the largest disagreement between the two models, in pixels, is reported.

use std::path::Path;

use nalgebra::{Matrix3, Vector2};

use crate::error::{Error, Result};
use crate::geometry::{Camera, Distortion};
use crate::io::read_text;

/// An OpenCV calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenCvCalibration {
    /// Image width and height.
    pub size: (u32, u32),
    /// The camera matrix.
    pub k: Matrix3<f64>,
    /// Distortion coefficients in OpenCV's order (`k1, k2, p1, p2, k3, k4, k5, k6`), missing ones 0.
    pub dist: [f64; 8],
}

fn numbers(s: &str) -> Vec<f64> {
    s.split(|c: char| c == ',' || c.is_whitespace() || c == '[' || c == ']')
        .filter(|t| !t.is_empty())
        .filter_map(|t| t.parse().ok())
        .collect()
}

/// The `data: [...]` list of a YAML `!!opencv-matrix` (or a bare `[...]`) under `key`.
fn yaml_matrix(text: &str, key: &str, file: &Path) -> Result<Vec<f64>> {
    let start = text
        .find(&format!("{key}:"))
        .ok_or_else(|| Error::parse(file, format!("missing key `{key}`")))?;
    let rest = &text[start + key.len() + 1..];
    let open = rest
        .find('[')
        .ok_or_else(|| Error::parse(file, format!("`{key}` has no data list")))?;
    let close = rest[open..]
        .find(']')
        .ok_or_else(|| Error::parse(file, format!("`{key}`: unclosed data list")))?;
    Ok(numbers(&rest[open..open + close + 1]))
}

fn yaml_int(text: &str, key: &str, file: &Path) -> Result<u32> {
    text.lines()
        .find_map(|l| l.trim().strip_prefix(&format!("{key}:")).map(str::trim))
        .ok_or_else(|| Error::parse(file, format!("missing key `{key}`")))?
        .parse()
        .map_err(|_| Error::parse(file, format!("`{key}` must be a whole number")))
}

fn json_numbers(v: &serde_json::Value) -> Vec<f64> {
    match v {
        serde_json::Value::Number(n) => n.as_f64().into_iter().collect(),
        serde_json::Value::Array(a) => a.iter().flat_map(json_numbers).collect(),
        serde_json::Value::Object(o) => o.get("data").map(json_numbers).unwrap_or_default(),
        _ => Vec::new(),
    }
}

/// Parses an OpenCV calibration; `file` names it in errors.
pub fn opencv_from_str(text: &str, file: &Path) -> Result<OpenCvCalibration> {
    let (size, k, d) = if text.trim_start().starts_with('{') {
        let v: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| Error::parse(file, format!("invalid JSON: {e}")))?;
        let get = |key: &str| {
            v.get(key)
                .ok_or_else(|| Error::parse(file, format!("missing key `{key}`")))
        };
        let dim = |keys: [&str; 2], index: usize| -> Result<u32> {
            let direct = keys.iter().find_map(|k| v.get(*k)).and_then(|x| x.as_u64());
            let from_size = v
                .get("image_size")
                .and_then(|s| s.get(index))
                .and_then(|x| x.as_u64());
            direct.or(from_size).map(|x| x as u32).ok_or_else(|| {
                Error::parse(file, format!("missing key `{}` (or `image_size`)", keys[0]))
            })
        };
        let size = (
            dim(["image_width", "width"], 0)?,
            dim(["image_height", "height"], 1)?,
        );
        (
            size,
            json_numbers(get("camera_matrix")?),
            json_numbers(get("distortion_coefficients")?),
        )
    } else {
        let size = (
            yaml_int(text, "image_width", file)?,
            yaml_int(text, "image_height", file)?,
        );
        (
            size,
            yaml_matrix(text, "camera_matrix", file)?,
            yaml_matrix(text, "distortion_coefficients", file)?,
        )
    };
    if k.len() != 9 {
        return Err(Error::parse(
            file,
            format!("`camera_matrix` must hold 9 numbers, got {}", k.len()),
        ));
    }
    if !(4..=8).contains(&d.len()) {
        return Err(Error::parse(
            file,
            format!(
                "`distortion_coefficients` must hold 4 to 8 numbers (k1, k2, p1, p2, ...), got {}",
                d.len()
            ),
        ));
    }
    if k.iter().chain(&d).any(|x| !x.is_finite()) {
        return Err(Error::parse(file, "a coefficient is not a finite number"));
    }
    let mut dist = [0.0; 8];
    dist[..d.len()].copy_from_slice(&d);
    Ok(OpenCvCalibration {
        size,
        k: Matrix3::from_row_slice(&k),
        dist,
    })
}

/// Reads an OpenCV calibration file.
pub fn read_opencv(path: &Path) -> Result<OpenCvCalibration> {
    opencv_from_str(&read_text(path)?, path)
}

/// OpenCV's distortion of normalised undistorted coordinates.
fn distort_opencv(d: &[f64; 8], u: Vector2<f64>) -> Vector2<f64> {
    let (x, y) = (u.x, u.y);
    let r2 = x * x + y * y;
    let radial = (1.0 + d[0] * r2 + d[1] * r2 * r2 + d[4] * r2 * r2 * r2)
        / (1.0 + d[5] * r2 + d[6] * r2 * r2 + d[7] * r2 * r2 * r2);
    Vector2::new(
        x * radial + 2.0 * d[2] * x * y + d[3] * (r2 + 2.0 * x * x),
        y * radial + d[2] * (r2 + 2.0 * y * y) + 2.0 * d[3] * x * y,
    )
}

/// OpenCV's undistortion by Newton's method on `distort(u) = dist` (more robust near the corners of
/// strongly distorted images than the fixed-point iteration of `cv::undistortPoints`).
fn undistort_opencv(d: &[f64; 8], dist: Vector2<f64>) -> Vector2<f64> {
    let mut u = dist;
    for _ in 0..UNDISTORT_ITERATIONS {
        let f = distort_opencv(d, u) - dist;
        if f.norm() < 1e-14 {
            break;
        }
        let e = 1e-7;
        let jx = (distort_opencv(d, u + Vector2::new(e, 0.0)) - distort_opencv(d, u)) / e;
        let jy = (distort_opencv(d, u + Vector2::new(0.0, e)) - distort_opencv(d, u)) / e;
        let j = nalgebra::Matrix2::from_columns(&[jx, jy]);
        match j.try_inverse() {
            Some(inv) => u -= inv * f,
            None => break,
        }
    }
    u
}

/// Iterations of the OpenCV undistortion.
const UNDISTORT_ITERATIONS: usize = 50;
/// Grid of the fit over the image (per side).
const FIT_GRID: usize = 41;

/// How well the division model matches OpenCV's over the image, undistorted pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disagreement {
    /// Largest difference (usually at a corner, where OpenCV's polynomial extrapolates).
    pub max_px: f64,
    /// RMS difference over the grid.
    pub rms_px: f64,
}

/// The imported camera and the disagreement between OpenCV's model and the fitted division model
/// over a grid covering the image.
pub fn fit_division(cal: &OpenCvCalibration) -> Result<(Camera, Disagreement)> {
    let (w, h) = cal.size;
    let (fx, fy, cx, cy) = (cal.k[(0, 0)], cal.k[(1, 1)], cal.k[(0, 2)], cal.k[(1, 2)]);
    // Samples: raw pixels over the image -> (distorted normalised d, OpenCV's undistorted u).
    let mut samples = Vec::new();
    for a in 0..FIT_GRID {
        for b in 0..FIT_GRID {
            let px = -0.5 + w as f64 * a as f64 / (FIT_GRID - 1) as f64;
            let py = -0.5 + h as f64 * b as f64 / (FIT_GRID - 1) as f64;
            let d = Vector2::new((px - cx) / fx, (py - cy) / fy);
            let u = undistort_opencv(&cal.dist, d);
            if u.iter().all(|v| v.is_finite()) {
                samples.push((d, u));
            }
        }
    }
    // Gauss-Newton on lambda, residuals in pixels.
    let scale = Vector2::new(fx, fy);
    let mut lambda = 0.0;
    for _ in 0..50 {
        let (mut jtj, mut jtr) = (0.0, 0.0);
        for (d, u) in &samples {
            let s = d.norm_squared();
            let q = 1.0 + lambda * s;
            let r = (d / q - u).component_mul(&scale);
            let j = (-d * s / (q * q)).component_mul(&scale);
            jtj += j.dot(&j);
            jtr += j.dot(&r);
        }
        if jtj <= 0.0 {
            break;
        }
        let step = -jtr / jtj;
        lambda += step;
        if step.abs() < 1e-14 {
            break;
        }
    }
    let errs: Vec<f64> = samples
        .iter()
        .map(|(d, u)| {
            (d / (1.0 + lambda * d.norm_squared()) - u)
                .component_mul(&scale)
                .norm()
        })
        .collect();
    let worst = Disagreement {
        max_px: errs.iter().copied().fold(0.0, f64::max),
        rms_px: (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt(),
    };
    let camera = Camera {
        width: w,
        height: h,
        fx,
        fy,
        cx,
        cy,
        distortion: if lambda == 0.0 {
            Distortion::None
        } else {
            Distortion::Division { lambda }
        },
    };
    camera.validate("imported camera")?;
    Ok((camera, worst))
}
