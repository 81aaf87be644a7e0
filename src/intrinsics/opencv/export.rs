//! A camera written as OpenCV `cv::FileStorage` YAML, which `cv::FileStorage` (and so
//! `cv2.FileStorage` in Python) reads back and [`super::import_from_str`] reads back bit for bit;
//! `assets/opencv/left.yml` imported and exported gives:
//!
//! ```yaml
//! %YAML:1.0
//! ---
//! image_width: 640
//! image_height: 480
//! camera_matrix: !!opencv-matrix
//!    rows: 3
//!    cols: 3
//!    dt: d
//!    data: [ 536.0734331789157, 0.0, 342.3704732593645, 0.0,
//!        536.0163414217114, 235.53687503804318, 0.0, 0.0,
//!        1.0 ]
//! distortion_model: radtan
//! distortion_coefficients: !!opencv-matrix
//!    rows: 1
//!    cols: 5
//!    dt: d
//!    data: [ -0.26509009, -0.04674442, 0.00183303, -0.00031469,
//!        0.2523162 ]
//! ```
//!
//! A path ending in `.xml` gets the same entries as `FileStorage` XML ([`opencv_xml`]), one ending in
//! `.json` as `FileStorage` JSON ([`opencv_json`]), which both read back just as well.
//!
//! Numbers are written in Rust's shortest form that reads back to the same `f64`. The radtan model
//! keeps its 4, 5 or 8 coefficients (`distortion_model: radtan`); the equidistant model is written
//! with `distortion_model: fisheye`, as `cv::fisheye` calibrations are tagged; no distortion is five
//! zeros. The division model has no OpenCV counterpart: [`fit_radtan`] fits OpenCV's five-coefficient
//! model to it, reporting the disagreement, and only then can it be written.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Matrix3, Vector2, Vector3};

use super::{fit_samples, Disagreement};
use crate::error::{Error, Result};
use crate::geometry::{Camera, Distortion};
use crate::io::write_atomic;

/// Numbers per line in a written `data` list.
const NUMBERS_PER_LINE: usize = 4;

/// Coefficients written for a camera without distortion (OpenCV's standard five, all zero).
const NO_DISTORTION_COUNT: usize = 5;

/// `data`'s numbers, [`NUMBERS_PER_LINE`] a line, separated by `sep`, each in the shortest form that
/// reads back to the same `f64`.
fn number_lines(data: &[f64], sep: &str) -> Vec<String> {
    data.chunks(NUMBERS_PER_LINE)
        .map(|c| {
            c.iter()
                .map(|v| format!("{v:?}"))
                .collect::<Vec<_>>()
                .join(sep)
        })
        .collect()
}

/// One `!!opencv-matrix` entry of `rows x cols` doubles, as `cv::FileStorage` writes it.
fn matrix(out: &mut String, key: &str, rows: usize, cols: usize, data: &[f64]) {
    let lines = number_lines(data, ", ");
    // `let _`: writing to a String cannot fail.
    let _ = write!(
        out,
        "{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n",
        lines.join(",\n       ")
    );
}

/// One `opencv-matrix` element of `rows x cols` doubles, as `cv::FileStorage` writes it in XML.
fn xml_matrix(out: &mut String, key: &str, rows: usize, cols: usize, data: &[f64]) {
    let lines = number_lines(data, " ");
    let _ = write!(
        out,
        "<{key} type_id=\"opencv-matrix\">\n  <rows>{rows}</rows>\n  <cols>{cols}</cols>\n  \
         <dt>d</dt>\n  <data>\n    {}</data></{key}>\n",
        lines.join("\n    ")
    );
}

/// What a camera's OpenCV file holds: `distortion_model`, the coefficients and `K` row-major.
fn entries(camera: &Camera) -> Result<(&'static str, Vec<f64>, Vec<f64>)> {
    let (model, coefficients) = match camera.distortion {
        Distortion::Division { lambda } => {
            return Err(Error::invalid(
                "camera",
                format!(
                    "the division model (lambda {lambda}) has no OpenCV counterpart: fit OpenCV's \
                     radtan model to it first"
                ),
            ))
        }
        Distortion::None => ("radtan", vec![0.0; NO_DISTORTION_COUNT]),
        Distortion::RadTan { .. } => ("radtan", camera.distortion.coefficients()),
        Distortion::Equidistant { .. } => ("fisheye", camera.distortion.coefficients()),
    };
    let k = camera.k();
    Ok((
        model,
        coefficients,
        (0..9).map(|i| k[(i / 3, i % 3)]).collect(),
    ))
}

/// The camera as OpenCV `FileStorage` YAML; a division camera is refused (fit a radtan model to it
/// first with [`fit_radtan`]).
pub fn opencv_yaml(camera: &Camera) -> Result<String> {
    let (model, coefficients, k) = entries(camera)?;
    let mut out = format!(
        "%YAML:1.0\n---\nimage_width: {}\nimage_height: {}\n",
        camera.width, camera.height
    );
    matrix(&mut out, "camera_matrix", 3, 3, &k);
    out.push_str(&format!("distortion_model: {model}\n"));
    matrix(
        &mut out,
        "distortion_coefficients",
        1,
        coefficients.len(),
        &coefficients,
    );
    Ok(out)
}

/// The camera as OpenCV `FileStorage` XML, the entries of [`opencv_yaml`]; a division camera is
/// refused likewise.
pub fn opencv_xml(camera: &Camera) -> Result<String> {
    let (model, coefficients, k) = entries(camera)?;
    let mut out = format!(
        "<?xml version=\"1.0\"?>\n<opencv_storage>\n<image_width>{}</image_width>\n\
         <image_height>{}</image_height>\n",
        camera.width, camera.height
    );
    xml_matrix(&mut out, "camera_matrix", 3, 3, &k);
    let _ = writeln!(out, "<distortion_model>{model}</distortion_model>");
    xml_matrix(
        &mut out,
        "distortion_coefficients",
        1,
        coefficients.len(),
        &coefficients,
    );
    out.push_str("</opencv_storage>\n");
    Ok(out)
}

/// The camera as OpenCV `FileStorage` JSON (what `cv::FileStorage` writes for a `.json` name), the
/// entries of [`opencv_yaml`]; a division camera is refused likewise.
pub fn opencv_json(camera: &Camera) -> Result<String> {
    let (model, coefficients, k) = entries(camera)?;
    let json_matrix = |rows: usize, cols: usize, data: &[f64]| {
        format!(
            "{{\n        \"type_id\": \"opencv-matrix\",\n        \"rows\": {rows},\n        \
             \"cols\": {cols},\n        \"dt\": \"d\",\n        \"data\": [ {} ]\n    }}",
            number_lines(data, ", ").join(",\n            ")
        )
    };
    Ok(format!(
        "{{\n    \"image_width\": {},\n    \"image_height\": {},\n    \"camera_matrix\": {},\n    \
         \"distortion_model\": \"{model}\",\n    \"distortion_coefficients\": {}\n}}\n",
        camera.width,
        camera.height,
        json_matrix(3, 3, &k),
        json_matrix(1, coefficients.len(), &coefficients)
    ))
}

/// Writes the camera as OpenCV `FileStorage` YAML, or XML or JSON where `path` ends in `.xml` or
/// `.json` (any case), as `cv::FileStorage` picks its format by name, atomically (see
/// [`opencv_yaml`], [`opencv_xml`], [`opencv_json`]). A compressed name (`.gz`, which
/// `cv::FileStorage` would gzip) is refused: the file would not be what its name says.
pub fn write_opencv(path: &Path, camera: &Camera) -> Result<()> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let text =
        match ext.as_deref() {
            Some("xml") => opencv_xml(camera)?,
            Some("json") => opencv_json(camera)?,
            Some("gz") => return Err(Error::invalid(
                path.display().to_string(),
                "a compressed FileStorage (.gz) is not written: write the .yml, .xml or .json and \
                 gzip it",
            )),
            _ => opencv_yaml(camera)?,
        };
    write_atomic(path, text.as_bytes())
}

/// The camera with OpenCV's five-coefficient radtan model `(k1, k2, 0, 0, k3)` fitted by linear
/// least squares to its division model (a radial model: the tangential terms are zero), with the
/// disagreement between the two in raw pixels over a grid covering the image. A camera of another
/// model is returned as it is, with no disagreement.
pub fn fit_radtan(camera: &Camera) -> Result<(Camera, Disagreement)> {
    if !matches!(camera.distortion, Distortion::Division { .. }) {
        let exact = Disagreement {
            max_px: 0.0,
            rms_px: 0.0,
        };
        return Ok((*camera, exact));
    }
    camera.validate("camera")?;
    let scale = Vector2::new(camera.fx, camera.fy);
    // Raw pixel d and its undistorted point u: radtan maps u to u (1 + k1 r^2 + k2 r^4 + k3 r^6), so
    // the residual in pixels, (u (k1 r^2 + k2 r^4 + k3 r^6) - (d - u)) * f, is linear in k.
    let pairs: Vec<(Vector2<f64>, Vector2<f64>)> = fit_samples(camera)
        .into_iter()
        .filter_map(|d| camera.distortion.inverse(&d).map(|u| (d, u)))
        .collect();
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (d, u) in &pairs {
        let r2 = u.norm_squared();
        for axis in 0..2 {
            let f = scale[axis];
            let a = Vector3::new(r2, r2 * r2, r2 * r2 * r2) * (u[axis] * f);
            ata += a * a.transpose();
            atb += a * ((d[axis] - u[axis]) * f);
        }
    }
    let k = ata.lu().solve(&atb).ok_or_else(|| {
        Error::invalid(
            "camera",
            "cannot fit a radtan model to the division model (singular normal equations)",
        )
    })?;
    let fitted = Camera {
        distortion: Distortion::radtan(&[k[0], k[1], 0.0, 0.0, k[2]])?,
        ..*camera
    };
    fitted.validate("fitted radtan camera")?;
    let errors: Vec<f64> = pairs
        .iter()
        .filter_map(|(d, u)| {
            let (p, _) = fitted.distortion.forward(u)?;
            Some((p - d).component_mul(&scale).norm())
        })
        .collect();
    Ok((fitted, Disagreement::of(&errors)))
}
