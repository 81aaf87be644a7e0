//! Import of an OpenCV calibration (`cv::FileStorage` YAML or JSON, or plain JSON with
//! `camera_matrix`, `distortion_coefficients` and the image size): `K` is kept and the division
//! `lambda` is fitted by least squares to OpenCV's model (`k1, k2, p1, p2[, k3[, k4, k5, k6]]`) over a
//! grid covering the image; the largest disagreement between the two models, in pixels, is reported.

use std::path::Path;

use nalgebra::{Matrix3, Vector2};

use crate::error::{Error, Result};
use crate::geometry::camera::{short_number, MAX_IMAGE_SIDE};
use crate::geometry::{Camera, Distortion};
use crate::io::json::{parse_json, Node};
use crate::io::read_text;

/// Largest magnitude accepted in the entries of an imported camera matrix that must be zero, relative
/// to the entry they are compared with: the skew `K[0][1]` to `fx`, `K[1][0]` to `fy`, and the bottom
/// row's `K[2][0]`, `K[2][1]` to `K[2][2]`. The camera model has no skew and `K` is upper triangular;
/// a file with more is refused, not silently truncated. (A `K[2][2]` other than 1 is a plain scale of
/// `K` and is divided out.)
pub const CAMERA_MATRIX_ZERO_TOLERANCE: f64 = 1e-6;

/// An OpenCV calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenCvCalibration {
    /// Image width and height.
    pub size: (u32, u32),
    /// The camera matrix, normalised to `K[2][2] = 1`.
    pub k: Matrix3<f64>,
    /// Distortion coefficients in OpenCV's order (`k1, k2, p1, p2, k3, k4, k5, k6`), missing ones 0.
    pub dist: [f64; 8],
}

/// `K` divided by `K[2][2]`, or why it is not a camera matrix without skew (values as given).
fn normalise_camera_matrix(k: &Matrix3<f64>) -> std::result::Result<Matrix3<f64>, String> {
    if let Some(v) = k.iter().find(|v| !v.is_finite()) {
        return Err(format!("entry {v} is not a finite number"));
    }
    let k22 = k[(2, 2)];
    if k22 == 0.0 {
        return Err("K[2][2] = 0: the matrix cannot be normalised to K[2][2] = 1".into());
    }
    let tol = CAMERA_MATRIX_ZERO_TOLERANCE;
    let (fx, fy) = (k[(0, 0)], k[(1, 1)]);
    if k[(0, 1)].abs() > tol * fx.abs() {
        return Err(format!(
            "skew K[0][1] = {} is not zero (at most {tol} x fx = {}); the camera model has no skew term",
            short_number(k[(0, 1)]),
            short_number(fx)
        ));
    }
    if k[(1, 0)].abs() > tol * fy.abs() {
        return Err(format!(
            "K[1][0] = {} must be zero (at most {tol} x fy = {})",
            short_number(k[(1, 0)]),
            short_number(fy)
        ));
    }
    if k[(2, 0)].abs() > tol * k22.abs() || k[(2, 1)].abs() > tol * k22.abs() {
        return Err(format!(
            "the bottom row [{}, {}, {}] must be [0, 0, K[2][2]]",
            short_number(k[(2, 0)]),
            short_number(k[(2, 1)]),
            short_number(k22)
        ));
    }
    let mut k = k / k22;
    k[(0, 1)] = 0.0;
    k[(1, 0)] = 0.0;
    k[(2, 0)] = 0.0;
    k[(2, 1)] = 0.0;
    Ok(k)
}

/// What either format gives: the image size, `K` and the distortion coefficients as listed.
struct Raw {
    size: (u32, u32),
    k: Vec<f64>,
    dist: Vec<f64>,
}

/// One `key: value` entry of a YAML block mapping: its line, the text after the colon (tag and
/// comment removed) and the lines below it that belong to it.
struct YamlEntry<'a> {
    key: String,
    line: usize,
    inline: String,
    children: Vec<(usize, &'a str)>,
}

fn indentation(line: &str) -> usize {
    line.len() - line.trim_start_matches([' ', '\t']).len()
}

/// Unclosed `[` in `text` (flow lists that go on to the next lines).
fn open_brackets(text: &str) -> i64 {
    text.chars().fold(0, |n, c| match c {
        '[' => n + 1,
        ']' => n - 1,
        _ => n,
    })
}

/// The entries of the block mapping made of `lines`, each key once (`parent` prefixes the key paths
/// in messages).
fn yaml_mapping<'a>(
    lines: &[(usize, &'a str)],
    parent: &str,
    file: &Path,
) -> Result<Vec<YamlEntry<'a>>> {
    let path = |key: &str| {
        if parent.is_empty() {
            key.to_string()
        } else {
            format!("{parent}.{key}")
        }
    };
    let indent = lines.iter().map(|(_, l)| indentation(l)).min().unwrap_or(0);
    let mut entries: Vec<YamlEntry<'a>> = Vec::new();
    let mut open = 0;
    for &(lineno, line) in lines {
        if let Some(last) = entries.last_mut() {
            if open > 0 || indentation(line) > indent {
                open += open_brackets(line);
                last.children.push((lineno, line));
                continue;
            }
        }
        let text = line.trim();
        let colon = text.char_indices().find(|&(i, c)| {
            c == ':' && text[i + 1..].chars().next().is_none_or(char::is_whitespace)
        });
        let Some((key, rest)) = colon.map(|(i, _)| (&text[..i], &text[i + 1..])) else {
            return Err(Error::parse(
                file,
                format!("line {lineno}: expected `key: value`, got {text:?}"),
            ));
        };
        let key = key.trim().trim_matches(['"', '\'']).to_string();
        if let Some(first) = entries.iter().find(|e| e.key == key) {
            return Err(Error::parse(
                file,
                format!(
                    "line {lineno}: key `{}` appears twice (first on line {})",
                    path(&key),
                    first.line
                ),
            ));
        }
        let mut inline = rest.trim();
        if inline.starts_with('!') {
            inline = inline.split_once(' ').map_or("", |(_, v)| v.trim());
        }
        if !inline.contains('[') {
            inline = inline.split_once(" #").map_or(inline, |(v, _)| v.trim());
        }
        open = open_brackets(inline);
        entries.push(YamlEntry {
            key,
            line: lineno,
            inline: inline.to_string(),
            children: Vec::new(),
        });
    }
    Ok(entries)
}

/// The numbers of a flow list `[a, b, ...]` in `text` (which may span lines); `key` names it.
fn yaml_numbers(text: &str, key: &str, file: &Path) -> Result<Vec<f64>> {
    let at = |m: String| Error::parse(file, format!("key `{key}`: {m}"));
    let open = text
        .find('[')
        .ok_or_else(|| at("has no data list [...]".into()))?;
    let close = text[open..]
        .find(']')
        .ok_or_else(|| at("unclosed data list".into()))?;
    text[open + 1..open + close]
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| at(format!("{t:?} is not a number")))
        })
        .collect()
}

/// The numbers of a YAML matrix entry: a `!!opencv-matrix` with `rows`, `cols` and `data`, or a bare
/// list.
fn yaml_matrix(entry: &YamlEntry<'_>, file: &Path) -> Result<Vec<f64>> {
    let key = &entry.key;
    let all = |first: &str, rest: &[(usize, &str)]| {
        std::iter::once(first)
            .chain(rest.iter().map(|(_, l)| *l))
            .collect::<Vec<_>>()
            .join("\n")
    };
    if entry.inline.starts_with('[') {
        return yaml_numbers(&all(&entry.inline, &entry.children), key, file);
    }
    let fields = yaml_mapping(&entry.children, key, file)?;
    let get = |name: &str| fields.iter().find(|e| e.key == name);
    let data =
        get("data").ok_or_else(|| Error::parse(file, format!("missing key `{key}.data`")))?;
    let numbers = yaml_numbers(
        &all(&data.inline, &data.children),
        &format!("{key}.data"),
        file,
    )?;
    let dim = |name: &str| -> Result<Option<u32>> {
        get(name)
            .map(|e| {
                whole_number(&e.inline).ok_or_else(|| {
                    Error::parse(
                        file,
                        format!(
                            "key `{key}.{name}`: expected a whole number, got {:?}",
                            e.inline
                        ),
                    )
                })
            })
            .transpose()
    };
    if let (Some(rows), Some(cols)) = (dim("rows")?, dim("cols")?) {
        if u64::from(rows) * u64::from(cols) != numbers.len() as u64 {
            return Err(Error::parse(
                file,
                format!(
                    "key `{key}`: {rows}x{cols} matrix but {} number(s) in `data`",
                    numbers.len()
                ),
            ));
        }
    }
    Ok(numbers)
}

/// A whole number written as an integer or as a float that is exactly one (`640`, `640.`).
fn whole_number(text: &str) -> Option<u32> {
    let text = text.trim();
    text.parse::<u32>().ok().or_else(|| {
        text.parse::<f64>()
            .ok()
            .filter(|v| v.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(v))
            .map(|v| v as u32)
    })
}

fn from_yaml(text: &str, file: &Path) -> Result<Raw> {
    let lines: Vec<(usize, &str)> = text
        .split('\n')
        .flat_map(|l| l.strip_suffix('\r').unwrap_or(l).split('\r'))
        .enumerate()
        .map(|(i, l)| (i + 1, l))
        .filter(|(_, l)| {
            let t = l.trim();
            !(t.is_empty()
                || t.starts_with('#')
                || l.starts_with('%')
                || t == "---"
                || t == "..."
                || t.starts_with("--- "))
        })
        .collect();
    let top = yaml_mapping(&lines, "", file)?;
    let get = |key: &str| {
        top.iter()
            .find(|e| e.key == key)
            .ok_or_else(|| Error::parse(file, format!("missing key `{key}`")))
    };
    let int = |key: &str| -> Result<u32> {
        let e = get(key)?;
        whole_number(&e.inline).ok_or_else(|| {
            Error::parse(
                file,
                format!("key `{key}`: expected a whole number, got {:?}", e.inline),
            )
        })
    };
    Ok(Raw {
        size: (int("image_width")?, int("image_height")?),
        k: yaml_matrix(get("camera_matrix")?, file)?,
        dist: yaml_matrix(get("distortion_coefficients")?, file)?,
    })
}

/// The numbers of a JSON matrix: an array (nested or flat) or an `opencv-matrix` object with `data`.
fn json_matrix(node: &Node<'_>) -> Result<Vec<f64>> {
    fn flatten(node: &Node<'_>, out: &mut Vec<f64>) -> Result<()> {
        if node.value.is_array() {
            for item in node.items()? {
                flatten(&item, out)?;
            }
            Ok(())
        } else {
            out.push(node.f64()?);
            Ok(())
        }
    }
    let mut out = Vec::new();
    if node.value.is_object() {
        let data = node.field("data")?;
        if !data.value.is_array() {
            return Err(data.error("expected an array of numbers"));
        }
        flatten(&data, &mut out)?;
        if let (Some(rows), Some(cols)) = (node.opt_field("rows")?, node.opt_field("cols")?) {
            let (rows, cols) = (rows.u32()?, cols.u32()?);
            if u64::from(rows) * u64::from(cols) != out.len() as u64 {
                return Err(node.error(format!(
                    "{rows}x{cols} matrix but {} number(s) in `data`",
                    out.len()
                )));
            }
        }
    } else if node.value.is_array() {
        flatten(node, &mut out)?;
    } else {
        return Err(node.error("expected an array of numbers or an opencv-matrix object"));
    }
    Ok(out)
}

fn from_json(text: &str, file: &Path) -> Result<Raw> {
    let value = parse_json(text, file)?;
    let root = Node::root(&value, file);
    let dim = |keys: [&str; 2], index: usize| -> Result<u32> {
        for key in keys {
            if let Some(n) = root.opt_field(key)? {
                return n.u32();
            }
        }
        match root.opt_field("image_size")? {
            Some(size) => {
                let items = size.items()?;
                match items.get(index) {
                    Some(n) if items.len() == 2 => n.u32(),
                    _ => Err(size.error("expected [width, height]")),
                }
            }
            None => Err(Error::parse(
                file,
                format!("missing key `{}` (or `image_size`)", keys[0]),
            )),
        }
    };
    Ok(Raw {
        size: (
            dim(["image_width", "width"], 0)?,
            dim(["image_height", "height"], 1)?,
        ),
        k: json_matrix(&root.field("camera_matrix")?)?,
        dist: json_matrix(&root.field("distortion_coefficients")?)?,
    })
}

/// Parses an OpenCV calibration; `file` names it in errors. A leading byte order mark is skipped; a
/// key given twice, a camera matrix with skew or a bottom row other than `[0, 0, s]`, and an
/// implausible camera are refused. `K` is divided by `K[2][2]`.
pub fn opencv_from_str(text: &str, file: &Path) -> Result<OpenCvCalibration> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let Raw { size, k, dist: d } = if text.trim_start().starts_with('{') {
        from_json(text, file)?
    } else {
        from_yaml(text, file)?
    };
    for (key, v) in [("image_width", size.0), ("image_height", size.1)] {
        if v == 0 || v > MAX_IMAGE_SIDE {
            return Err(Error::parse(
                file,
                format!("key `{key}`: must be between 1 and {MAX_IMAGE_SIDE} pixels, got {v}"),
            ));
        }
    }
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
    if let Some(v) = d.iter().find(|x| !x.is_finite()) {
        return Err(Error::parse(
            file,
            format!("key `distortion_coefficients`: {v} is not a finite number"),
        ));
    }
    let k = normalise_camera_matrix(&Matrix3::from_row_slice(&k))
        .map_err(|m| Error::parse(file, format!("key `camera_matrix`: {m}")))?;
    pinhole(size, &k).validate(&format!("{}: key `camera_matrix`", file.display()))?;
    let mut dist = [0.0; 8];
    dist[..d.len()].copy_from_slice(&d);
    Ok(OpenCvCalibration { size, k, dist })
}

/// The distortion-free camera of `K` for an image of `size`.
fn pinhole(size: (u32, u32), k: &Matrix3<f64>) -> Camera {
    Camera {
        width: size.0,
        height: size.1,
        fx: k[(0, 0)],
        fy: k[(1, 1)],
        cx: k[(0, 2)],
        cy: k[(1, 2)],
        distortion: Distortion::None,
    }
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
    let k = normalise_camera_matrix(&cal.k).map_err(|m| Error::invalid("camera matrix", m))?;
    pinhole(cal.size, &k).validate("imported camera")?;
    if let Some(v) = cal.dist.iter().find(|x| !x.is_finite()) {
        return Err(Error::invalid(
            "distortion coefficients",
            format!("{v} is not a finite number"),
        ));
    }
    let (fx, fy, cx, cy) = (k[(0, 0)], k[(1, 1)], k[(0, 2)], k[(1, 2)]);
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
