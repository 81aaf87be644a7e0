//! Import of a camera calibration made by another tool, keeping its model exactly:
//!
//! * OpenCV `cv::FileStorage` YAML, XML or JSON (or plain JSON): `camera_matrix`, `distortion_coefficients`
//!   (4, 5 or 8 numbers: OpenCV's radial-tangential model `k1, k2, p1, p2[, k3[, k4, k5, k6]]`; the 12-
//!   and 14-number thin-prism and tilted-sensor models are read where their extra terms are all 0, the
//!   8-number model exactly, and refused naming the first that is not), `image_width`,
//!   `image_height`, and an optional `distortion_model`: `fisheye` or `equidistant` make the four
//!   coefficients OpenCV's `cv::fisheye` model (as ROS and Kalibr name it);
//! * ROS `camera_info` YAML: the same keys with `camera_matrix` and `distortion_coefficients` as
//!   `{rows, cols, data}` and `distortion_model` one of `plumb_bob`, `rational_polynomial`, `equidistant`,
//!   or a `CameraInfo` message as `rostopic echo` prints it (`width`, `height`, `K`, `D`); the
//!   `binning_x`, `binning_y` and `roi` of either make the camera of the images it describes
//!   (binned or cut);
//! * Kalibr camchain YAML: one camera (`cam0` unless another is named) with `intrinsics: [fu, fv, pu,
//!   pv]`, `distortion_model: radtan | equidistant | none`, `distortion_coeffs` and `resolution: [w, h]`
//!   (`camera_model`, where given, must be `pinhole`).
//!
//! The result ([`OpenCvCalibration`]) holds the camera matrix (`K[2][2]` must be 1; skew is
//! refused) and the model with the file's numbers, bit for bit ([`OpenCvCalibration::camera`]).
//! Fitting the paper's one-parameter division model to it is a separate step, taken only when asked
//! ([`fit_division`]): it reports the largest disagreement between the two models in pixels. The
//! way back, a camera file written as OpenCV YAML, is [`export`].
//!
//! One YAML reader (the private `yaml` module: a subset of YAML, grown from the `FileStorage` reader
//! to nested mappings and block sequences) serves the three formats; `FileStorage` XML has its own
//! (the private `xml` module, on `roxmltree`) and JSON the crate's.

pub mod export;
mod published;
mod xml;
mod yaml;

use std::path::Path;

use nalgebra::{Matrix3, Vector2};

use crate::error::{quoted, Error, Result};
use crate::geometry::camera::{short_number, MAX_IMAGE_SIDE, RADTAN_COUNTS};
use crate::geometry::{Camera, Distortion};
use crate::io::json::{parse_json_with_comments, Node};
use crate::io::read_text;

/// Largest magnitude accepted in the entries of an imported camera matrix that must be zero, relative
/// to the entry they are compared with: the skew `K[0][1]` to `fx`, `K[1][0]` to `fy`, and the bottom
/// row's `K[2][0]`, `K[2][1]` to `K[2][2]` (which must be 1). The camera model has no skew and
/// `K` is upper triangular; a file with more is refused, not silently truncated. A `K[2][2]` other than 1 is refused too:
/// OpenCV (and ROS's `image_geometry`) read fx, fy, cx, cy as they stand and never look at it, while a
/// projective reading would divide `K` by it, so such a file means two different cameras.
pub const CAMERA_MATRIX_ZERO_TOLERANCE: f64 = 1e-6;

/// The Kalibr camera read when none is named.
pub const DEFAULT_KALIBR_CAMERA: &str = "cam0";

/// Coefficients of OpenCV's thin-prism model (`CALIB_THIN_PRISM_MODEL`: the rational model and
/// `s1..s4`): read as the rational model where `s1..s4` are all 0, refused naming one that is not.
pub const THIN_PRISM_COUNT: usize = 12;

/// Coefficients of OpenCV's tilted-sensor model (`CALIB_TILTED_MODEL`: the thin-prism model and
/// `tauX, tauY`): read as the rational model where the six are all 0, refused naming one that is not.
pub const TILTED_COUNT: usize = 14;

/// Coefficients of OpenCV's rational model (`CALIB_RATIONAL_MODEL`, `k1, k2, p1, p2, k3, k4, k5,
/// k6`), the first of the thin-prism and tilted-sensor models'.
const RATIONAL_COUNT: usize = 8;

/// The thin-prism and tilted-sensor models' terms after the rational model's, in OpenCV's order.
const PRISM_AND_TILT_TERMS: [&str; TILTED_COUNT - RATIONAL_COUNT] =
    ["s1", "s2", "s3", "s4", "tauX", "tauY"];

/// Coefficients of the equidistant (fisheye) model.
pub const EQUIDISTANT_COUNT: usize = 4;

/// The file formats a calibration is imported from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CalibrationFormat {
    /// OpenCV `cv::FileStorage` YAML, XML or JSON (or plain JSON with the same keys).
    #[default]
    OpenCv,
    /// ROS `camera_info` YAML (`camera_calibration_parsers`).
    Ros,
    /// Kalibr camchain YAML.
    Kalibr,
}

impl CalibrationFormat {
    /// The format's name in messages.
    pub fn name(self) -> &'static str {
        match self {
            CalibrationFormat::OpenCv => "OpenCV FileStorage",
            CalibrationFormat::Ros => "ROS camera_info",
            CalibrationFormat::Kalibr => "Kalibr camchain",
        }
    }

    /// The distortion model names the format uses, as a message lists them.
    fn model_names(self) -> &'static str {
        match self {
            CalibrationFormat::OpenCv => {
                "`fisheye` or `equidistant` (cv::fisheye), or `plumb_bob`, `rational_polynomial` or \
                 `radtan` (the default)"
            }
            CalibrationFormat::Ros => "`plumb_bob`, `rational_polynomial` or `equidistant`",
            CalibrationFormat::Kalibr => "`radtan`, `equidistant` or `none`",
        }
    }
}

/// The two families of distortion models a file can name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelFamily {
    /// OpenCV's radial-tangential model (4, 5 or 8 coefficients).
    RadTan,
    /// The equidistant fisheye model (4 coefficients).
    Equidistant,
}

impl ModelFamily {
    /// The family's name in camera files and messages.
    pub fn name(self) -> &'static str {
        match self {
            ModelFamily::RadTan => "radtan",
            ModelFamily::Equidistant => "equidistant",
        }
    }
}

/// How to read a calibration file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ImportOptions {
    /// The file's format.
    pub format: CalibrationFormat,
    /// The model family the caller expects: tells a four-coefficient fisheye file without a
    /// `distortion_model` key from a radtan one, and must agree with the key where the file has it.
    pub model: Option<ModelFamily>,
    /// The Kalibr camera to read ([`DEFAULT_KALIBR_CAMERA`] when `None`); other formats hold one.
    pub camera: Option<String>,
}

/// An imported calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenCvCalibration {
    /// Image width and height.
    pub size: (u32, u32),
    /// The camera matrix as the file gives it (checked to have `K[2][2] = 1` when used).
    pub k: Matrix3<f64>,
    /// The distortion model with the file's coefficients, unchanged.
    pub distortion: Distortion,
    /// The format it was read from.
    pub format: CalibrationFormat,
    /// How the model was told, for a report: the file's key and its value (`` `distortion_model`
    /// plumb_bob ``), or that the file has no such key and what was taken.
    pub model_name: String,
    /// For a ROS `CameraInfo` whose images are binned or cut (`binning_x`, `binning_y`, `roi`),
    /// what `size` and `k` describe, for a report: "the message's images: the 500x400 region at
    /// (100, 40) of the 640x480 calibration, binned 2x2, 250x200 pixels". `None` otherwise.
    pub published: Option<String>,
    /// The file's keys of each value, which a refusal names.
    keys: Keys,
}

impl OpenCvCalibration {
    /// The camera, exactly as the file describes it, validated (one-to-one over the image);
    /// `context` (the file) opens the message of a camera that is refused, which names the
    /// file's key of the value (`cam1.distortion_coeffs`, `camera_matrix`).
    pub fn camera(&self, context: &str) -> Result<Camera> {
        let k = normalise_camera_matrix(&self.k).map_err(|m| Error::invalid("camera matrix", m))?;
        let camera = Camera {
            distortion: self.distortion,
            ..pinhole(self.size, &k)
        };
        let keys = &self.keys;
        camera.validate_fields(&|name| {
            let key = match name {
                "width" => &keys.width,
                "height" => &keys.height,
                n if n.starts_with("distortion") => &keys.dist,
                _ => &keys.k,
            };
            format!("{context}: key `{key}`")
        })?;
        Ok(camera)
    }
}

/// `K` with its must-be-zero entries zeroed, or why it is not a camera matrix without skew with
/// `K[2][2] = 1` (values as given).
fn normalise_camera_matrix(k: &Matrix3<f64>) -> std::result::Result<Matrix3<f64>, String> {
    if let Some(v) = k.iter().find(|v| !v.is_finite()) {
        return Err(format!("entry {v} is not a finite number"));
    }
    let k22 = k[(2, 2)];
    if k22 != 1.0 {
        return Err(format!(
            "K[2][2] = {} is not 1: OpenCV reads fx, fy, cx, cy as they stand and ignores K[2][2], \
             a projective reading would divide K by it, so the file describes two different \
             cameras; write the intended K with K[2][2] = 1",
            short_number(k22)
        ));
    }
    let tol = CAMERA_MATRIX_ZERO_TOLERANCE;
    let (fx, fy) = (k[(0, 0)], k[(1, 1)]);
    if k[(0, 1)].abs() > tol * fx.abs() {
        return Err(format!(
            "skew K[0][1] = {} is not zero (at most {tol:e} x fx = {:.2e} px); the camera model has \
             no skew term",
            short_number(k[(0, 1)]),
            tol * fx.abs()
        ));
    }
    if k[(1, 0)].abs() > tol * fy.abs() {
        return Err(format!(
            "K[1][0] = {} must be zero (at most {tol:e} x fy = {:.2e} px)",
            short_number(k[(1, 0)]),
            tol * fy.abs()
        ));
    }
    if k[(2, 0)].abs() > tol || k[(2, 1)].abs() > tol {
        return Err(format!(
            "the bottom row [{}, {}, {}] must be [0, 0, 1]",
            short_number(k[(2, 0)]),
            short_number(k[(2, 1)]),
            short_number(k22)
        ));
    }
    let mut k = *k;
    k[(0, 1)] = 0.0;
    k[(1, 0)] = 0.0;
    k[(2, 0)] = 0.0;
    k[(2, 1)] = 0.0;
    Ok(k)
}

/// What every format gives: the image size, `K` and the distortion coefficients as listed, the
/// model's name where the file gives one, and the key paths of each for messages.
struct Raw {
    size: (u32, u32),
    k: Vec<f64>,
    dist: Vec<f64>,
    model: Option<String>,
    keys: Keys,
    /// OpenCV's calibration tutorial (`camera_calibration.cpp`) tags a `cv::fisheye` calibration
    /// with `fisheye_model: 1` instead of a `distortion_model`: the key's text, where present.
    fisheye_model: Option<String>,
    /// Whether the file holds `xi`, the mirror parameter of a `cv::omnidir` (Mei) calibration,
    /// whose `distortion_coefficients` are not a pinhole model's.
    omnidir_xi: bool,
    /// The part of the sensor a ROS `CameraInfo` message's images show, where not all of it at
    /// full resolution ([`published`]).
    published: Option<published::Published>,
}

/// The key OpenCV's calibration tutorial marks a fisheye calibration with.
const FISHEYE_FLAG_KEY: &str = "fisheye_model";
/// The key of the mirror parameter in `cv::omnidir` calibrations.
const OMNIDIR_XI_KEY: &str = "xi";

impl Raw {
    /// Takes the OpenCV tutorial's `fisheye_model` flag as the model where the file names none,
    /// and refuses an omnidirectional calibration by name.
    fn with_opencv_flags(mut self, file: &Path) -> Result<Self> {
        if self.omnidir_xi {
            return Err(Error::parse(
                file,
                format!(
                    "holds `{OMNIDIR_XI_KEY}`: an omnidirectional (cv::omnidir, Mei) calibration, whose \
                     distortion is not a pinhole camera's; plumbline supports radtan and cv::fisheye \
                     (equidistant) calibrations"
                ),
            ));
        }
        let Some(flag) = self.fisheye_model.take() else {
            return Ok(self);
        };
        let fisheye = match flag.trim() {
            "1" | "true" => true,
            "0" | "false" => false,
            other => {
                return Err(Error::parse(
                    file,
                    format!(
                        "key `{FISHEYE_FLAG_KEY}`: expected 0 or 1, got {}",
                        quoted(other)
                    ),
                ))
            }
        };
        match (&self.model, fisheye) {
            (None, _) => {
                self.model = Some(if fisheye { "fisheye" } else { "radtan" }.into());
                self.keys.model = FISHEYE_FLAG_KEY.into();
            }
            (Some(m), false) if matches!(m.as_str(), "fisheye" | "equidistant") => {
                return Err(Error::parse(
                    file,
                    format!(
                        "key `{FISHEYE_FLAG_KEY}` is 0 (not cv::fisheye) but `{}` names {m:?}",
                        self.keys.model
                    ),
                ))
            }
            (Some(m), true) if !matches!(m.as_str(), "fisheye" | "equidistant") => {
                return Err(Error::parse(
                    file,
                    format!(
                        "key `{FISHEYE_FLAG_KEY}` is 1 (cv::fisheye) but `{}` names {m:?}",
                        self.keys.model
                    ),
                ))
            }
            _ => {}
        }
        Ok(self)
    }
}

/// The key paths of a format's fields, for messages.
#[derive(Debug, Clone, PartialEq)]
struct Keys {
    width: String,
    height: String,
    k: String,
    dist: String,
    model: String,
}

impl Keys {
    /// OpenCV's and ROS's key names.
    fn opencv() -> Self {
        Keys {
            width: "image_width".into(),
            height: "image_height".into(),
            k: "camera_matrix".into(),
            dist: "distortion_coefficients".into(),
            model: "distortion_model".into(),
        }
    }

    /// The field names of a ROS `sensor_msgs/CameraInfo` message as `rostopic echo` (`K`, `D`) and
    /// `ros2 topic echo` (`k`, `d`) print it, where `top` is one (`width`, `height` and the flat
    /// camera matrix, no `image_width`).
    fn camera_info_message(top: &yaml::Mapping<'_>) -> Option<Self> {
        if top.get("image_width").is_some() || top.get("width").is_none() {
            return None;
        }
        let (k, d) = [("K", "D"), ("k", "d")]
            .into_iter()
            .find(|(k, d)| top.get(k).is_some() && top.get(d).is_some())?;
        Some(Keys {
            width: "width".into(),
            height: "height".into(),
            k: k.into(),
            dist: d.into(),
            model: "distortion_model".into(),
        })
    }
}

/// What a missing key's error says, without the file (added again by its caller).
fn e_message(e: &Error) -> String {
    match e {
        Error::Parse { message, .. } => message.clone(),
        other => other.to_string(),
    }
}

/// The top-level keys a file holds, for the error of one it lacks: a calibration saved under
/// other names (`K`/`D`, `cameraMatrix`/`distCoeffs`, stereo_calib's `M1`/`D1`) says so.
fn held_keys(top: &yaml::Mapping<'_>) -> String {
    let all: Vec<&str> = top.entries.iter().map(|e| e.key.as_ref()).collect();
    held_names(&all)
}

/// [`held_keys`] of any format: the clause naming the top-level keys `all` (a few).
fn held_names(all: &[&str]) -> String {
    let names = &all[..all.len().min(MAX_KEYS_LISTED)];
    match names.is_empty() {
        true => String::new(),
        false => {
            format!(
            " (the file holds {}{}; rename its entries to OpenCV's names, or give the camera's \
             numbers in a camera file)",
            names.join(", "),
            if all.len() > MAX_KEYS_LISTED { ", ..." } else { "" }
        )
        }
    }
}

/// Most keys listed in an error.
const MAX_KEYS_LISTED: usize = 12;

/// Whether a top-level mapping looks like a Kalibr camchain (a camera entry with `intrinsics`).
fn looks_like_kalibr(top: &yaml::Mapping<'_>, file: &Path) -> bool {
    top.entries
        .iter()
        .any(|e| e.is_mapping() && e.mapping(file).is_ok_and(|m| m.get("intrinsics").is_some()))
}

/// OpenCV `FileStorage` YAML and ROS `camera_info` YAML.
fn from_yaml(text: &str, file: &Path, format: CalibrationFormat) -> Result<Raw> {
    let lines = yaml::document_lines(text);
    let top = yaml::mapping(&lines, "", file)?;
    let keys = Keys::camera_info_message(&top).unwrap_or_else(Keys::opencv);
    let get = |key: &str| {
        top.require(key, "", file).map_err(|e| {
            if looks_like_kalibr(&top, file) {
                Error::parse(
                    file,
                    format!("missing key `{key}` (the file looks like a Kalibr camchain)"),
                )
            } else {
                Error::parse(file, format!("{}{}", e_message(&e), held_keys(&top)))
            }
        })
    };
    let model = match top.get(&keys.model) {
        Some(e) => Some(e.text(file)?),
        None if format == CalibrationFormat::Ros => {
            let kalibr = if looks_like_kalibr(&top, file) {
                "; the file looks like a Kalibr camchain, not a ROS camera_info file"
            } else {
                ""
            };
            return Err(Error::parse(
                file,
                format!(
                    "missing key `{}` ({}){kalibr}",
                    keys.model,
                    CalibrationFormat::Ros.model_names()
                ),
            ));
        }
        None => None,
    };
    let size = match top.get(IMAGE_SIZE_KEY) {
        Some(e) if top.get(&keys.width).is_none() && top.get(&keys.height).is_none() => {
            image_size(&e.matrix(file)?).map_err(|m| Error::parse(file, m))?
        }
        _ => (
            get(&keys.width)?.whole(file)?,
            get(&keys.height)?.whole(file)?,
        ),
    };
    Ok(Raw {
        size,
        k: get(&keys.k)?.matrix(file)?,
        dist: get(&keys.dist)?.matrix(file)?,
        model,
        keys,
        fisheye_model: top
            .get(FISHEYE_FLAG_KEY)
            .map(|e| e.text(file))
            .transpose()?,
        omnidir_xi: top.get(OMNIDIR_XI_KEY).is_some(),
        published: match format {
            CalibrationFormat::Ros => published::published_in_yaml(&top, file)?,
            _ => None,
        },
    })
}

/// One camera of a Kalibr camchain.
fn from_kalibr(text: &str, file: &Path, name: &str) -> Result<Raw> {
    let lines = yaml::document_lines(text);
    let top = yaml::mapping(&lines, "", file)?;
    let Some(entry) = top.get(name) else {
        let cameras: Vec<&str> = top
            .entries
            .iter()
            .filter(|e| e.is_mapping())
            .map(|e| e.key.as_str())
            .collect();
        let why = if top.get("camera_matrix").is_some() {
            " (the file looks like an OpenCV or ROS calibration, not a Kalibr camchain)".to_string()
        } else if cameras.is_empty() {
            String::new()
        } else {
            format!(" (the file has {})", cameras.join(", "))
        };
        return Err(Error::parse(file, format!("missing key `{name}`{why}")));
    };
    let cam = entry.mapping(file)?;
    let get = |key: &str| cam.require(key, name, file);
    if let Some(model) = cam.get("camera_model") {
        let model = model.text(file)?;
        if model != "pinhole" {
            return Err(Error::parse(
                file,
                format!(
                    "key `{name}.camera_model`: the {} camera model is not supported (only \
                     \"pinhole\", with radtan or equidistant distortion)",
                    quoted(&model)
                ),
            ));
        }
    }
    let intrinsics = get("intrinsics")?.numbers(file)?;
    let [fu, fv, pu, pv] = intrinsics[..] else {
        return Err(Error::parse(
            file,
            format!(
                "key `{name}.intrinsics`: expected 4 numbers [fu, fv, pu, pv], got {}",
                intrinsics.len()
            ),
        ));
    };
    let resolution = get("resolution")?.numbers(file)?;
    let size = match resolution[..] {
        [w, h] => whole_number_of(w).zip(whole_number_of(h)),
        _ => None,
    }
    .ok_or_else(|| {
        Error::parse(
            file,
            format!(
                "key `{name}.resolution`: expected [width, height] in whole pixels, got {:?}",
                resolution
            ),
        )
    })?;
    Ok(Raw {
        size,
        k: vec![fu, 0.0, pu, 0.0, fv, pv, 0.0, 0.0, 1.0],
        dist: get("distortion_coeffs")?.numbers(file)?,
        model: Some(get("distortion_model")?.text(file)?),
        keys: Keys {
            width: format!("{name}.resolution[0]"),
            height: format!("{name}.resolution[1]"),
            k: format!("{name}.intrinsics"),
            dist: format!("{name}.distortion_coeffs"),
            model: format!("{name}.distortion_model"),
        },
        fisheye_model: None,
        omnidir_xi: false,
        published: None,
    })
}

/// The key OpenCV writes a `cv::Size` under when a program saves the image size as one
/// (`fs << "image_size" << size`: `[ 640, 480 ]` in YAML and JSON, `640 480` in XML; Python's
/// `fs.write("image_size", (640, 480))` writes a 2x1 `opencv-matrix`, read too), read where
/// `image_width` and `image_height` are missing.
const IMAGE_SIZE_KEY: &str = "image_size";

/// An `image_size` value's numbers as (width, height), or why not.
fn image_size(numbers: &[f64]) -> std::result::Result<(u32, u32), String> {
    match numbers {
        [w, h] => whole_number_of(*w)
            .zip(whole_number_of(*h))
            .ok_or_else(|| format!("`{IMAGE_SIZE_KEY}`: expected [width, height] in whole pixels")),
        _ => Err(format!(
            "`{IMAGE_SIZE_KEY}`: expected [width, height], got {} number(s)",
            numbers.len()
        )),
    }
}

/// `v` as a whole number of pixels, if it is one.
fn whole_number_of(v: f64) -> Option<u32> {
    (v.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&v)).then_some(v as u32)
}

/// That a matrix of `rows x cols` holds the `count` numbers of its `data` (as the format writes
/// that key), or why not; every format's matrix is checked by this.
fn matrix_shape(rows: u64, cols: u64, count: usize, data: &str) -> std::result::Result<(), String> {
    if rows.checked_mul(cols) == Some(count as u64) {
        return Ok(());
    }
    Err(format!(
        "{rows}x{cols} matrix but {count} number(s) in {data}"
    ))
}

/// That a matrix's `dt` (OpenCV's element type) can hold its numbers as the file writes them, or
/// why not. OpenCV reads `data` as `dt` says: as integers for `u`, `c`, `w`, `s` and `i` (a camera
/// matrix of `dt: i` with `536.07` is read as 536, and with `dt: u` clipped to 255), so a file
/// whose numbers its `dt` cannot hold describes one camera to OpenCV and another to plumbline.
/// `f` and `d` (and a missing `dt`) hold any number.
fn matrix_type(dt: Option<&str>, numbers: &[f64]) -> std::result::Result<(), String> {
    let Some(dt) = dt.map(|d| d.trim().trim_matches(['"', '\''])) else {
        return Ok(());
    };
    let range = match dt {
        "f" | "d" => return Ok(()),
        "u" => 0.0..=255.0,
        "c" => -128.0..=127.0,
        "w" => 0.0..=65535.0,
        "s" => -32768.0..=32767.0,
        "i" => -2147483648.0..=2147483647.0,
        other => {
            return Err(format!(
                "`dt` {} is no OpenCV element type of one channel (u, c, w, s, i, f or d)",
                quoted(other)
            ))
        }
    };
    match numbers
        .iter()
        .find(|v| v.fract() != 0.0 || !range.contains(*v))
    {
        Some(v) => Err(format!(
            "`dt` is {dt:?}, an integer type, but `data` holds {}: OpenCV would read another \
             number there (its integer, or its type's limit), so the file means another camera \
             to it; write `dt: d`",
            crate::error::shown(*v)
        )),
        None => Ok(()),
    }
}

/// The numbers of a JSON matrix: an array (nested or flat) or an `opencv-matrix` object with `data`.
/// A nested array must be rectangular: `[[1, 0, 2], [0, 1], [0, 0, 1, 5]]` holds nine numbers but
/// is no 3x3 matrix, and read in order it would shift every number after the short row.
fn json_matrix(node: &Node<'_>) -> Result<Vec<f64>> {
    /// Appends the numbers of `node` to `out`; returns its shape (empty for a number).
    fn flatten(node: &Node<'_>, out: &mut Vec<f64>) -> Result<Vec<usize>> {
        if node.value.is_array() {
            let items = node.items()?;
            let mut first: Option<Vec<usize>> = None;
            for (i, item) in items.iter().enumerate() {
                let shape = flatten(item, out)?;
                match &first {
                    None => first = Some(shape),
                    Some(f) if *f != shape => {
                        return Err(node.error(format!(
                            "a ragged matrix: item {i} holds {} but item 0 holds {}",
                            shape_text(&shape),
                            shape_text(f)
                        )))
                    }
                    Some(_) => {}
                }
            }
            let mut shape = vec![items.len()];
            shape.extend(first.unwrap_or_default());
            Ok(shape)
        } else {
            // (OpenCV's and Python's non-finite numbers, strings after `opencv_json_text`, are
            // named as not finite by the number reader.)
            out.push(node.f64()?);
            Ok(Vec::new())
        }
    }
    /// "a number", "3 numbers", "2x3 numbers".
    fn shape_text(shape: &[usize]) -> String {
        if shape.is_empty() {
            return "a number".into();
        }
        let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
        format!("{} numbers", dims.join("x"))
    }
    let mut out = Vec::new();
    if node.value.is_object() {
        let data = node.field("data")?;
        if !data.value.is_array() {
            return Err(data.error("expected an array of numbers"));
        }
        flatten(&data, &mut out)?;
        if let (Some(rows), Some(cols)) = (node.opt_field("rows")?, node.opt_field("cols")?) {
            matrix_shape(rows.u32()?.into(), cols.u32()?.into(), out.len(), "`data`")
                .map_err(|m| node.error(m))?;
        }
        let dt = node
            .opt_field("dt")?
            .map(|d| d.value.as_str().map(str::to_string));
        let dt = match dt {
            Some(None) => return Err(node.error("`dt` must be a string such as \"d\"")),
            Some(Some(d)) => Some(d),
            None => None,
        };
        matrix_type(dt.as_deref(), &out).map_err(|m| node.error(m))?;
    } else if node.value.is_array() {
        flatten(node, &mut out)?;
    } else {
        return Err(node.error("expected an array of numbers or an opencv-matrix object"));
    }
    Ok(out)
}

/// OpenCV `FileStorage` XML (what OpenCV's calibration tutorial writes by default).
fn from_xml(text: &str, file: &Path) -> Result<Raw> {
    let storage = xml::Storage::parse(text, file)?;
    let keys = Keys::opencv();
    let size = match storage.get(IMAGE_SIZE_KEY)? {
        Some(e) if storage.get(&keys.width)?.is_none() && storage.get(&keys.height)?.is_none() => {
            image_size(&e.numbers()?).map_err(|m| Error::parse(file, m))?
        }
        _ => (
            storage.require(&keys.width)?.whole()?,
            storage.require(&keys.height)?.whole()?,
        ),
    };
    Ok(Raw {
        size,
        k: storage.require(&keys.k)?.numbers()?,
        dist: storage.require(&keys.dist)?.numbers()?,
        model: storage.get(&keys.model)?.map(|k| k.text()).transpose()?,
        keys,
        fisheye_model: storage
            .get(FISHEYE_FLAG_KEY)?
            .map(|k| k.text())
            .transpose()?,
        omnidir_xi: storage.get(OMNIDIR_XI_KEY)?.is_some(),
        published: None,
    })
}

/// OpenCV's own JSON as standard JSON: `cv::FileStorage` writes comments (`writeComment`, which
/// the calibration tutorial uses for its flags) as `//` lines, and non-finite numbers as `.Nan`,
/// `.Inf`, `-.Inf`. Comments become blanks (line numbers kept); the non-finite tokens become
/// strings, which the number reader names as not finite ([`crate::io::json::standard_json`]).
fn opencv_json_text(text: &str) -> String {
    crate::io::json::standard_json(text, true)
}

/// The JSON file's top-level `key`, or an error naming the keys it holds ([`held_names`]).
fn json_required<'a>(root: &Node<'a>, key: &str) -> Result<Node<'a>> {
    match root.opt_field(key)? {
        Some(n) => Ok(n),
        None => {
            let all: Vec<&str> = root
                .value
                .as_object()
                .map(|o| o.keys().map(String::as_str).collect())
                .unwrap_or_default();
            Err(Error::parse(
                root.file,
                format!("missing key `{key}`{}", held_names(&all)),
            ))
        }
    }
}

/// An OpenCV or (`ros`) ROS calibration in JSON.
fn from_json(text: &str, file: &Path, ros: bool) -> Result<Raw> {
    let value = parse_json_with_comments(text, file)?;
    let root = Node::root(&value, file);
    let dim = |keys: [&str; 2], index: usize| -> Result<u32> {
        for key in keys {
            if let Some(n) = root.opt_field(key)? {
                return n.u32();
            }
        }
        match root.opt_field(IMAGE_SIZE_KEY)? {
            // `[w, h]`, or the 2x1 `opencv-matrix` Python's `fs.write("image_size", (w, h))`
            // writes.
            Some(size) => {
                let (w, h) = image_size(&json_matrix(&size)?).map_err(|m| size.error(m))?;
                Ok([w, h][index])
            }
            None => Err(Error::parse(
                file,
                format!("missing key `{}` (or `image_size`)", keys[0]),
            )),
        }
    };
    let keys = Keys::opencv();
    Ok(Raw {
        size: (
            dim(["image_width", "width"], 0)?,
            dim(["image_height", "height"], 1)?,
        ),
        k: json_matrix(&json_required(&root, &keys.k)?)?,
        dist: json_matrix(&json_required(&root, &keys.dist)?)?,
        model: root
            .opt_field(&keys.model)?
            .map(|n| n.str().map(str::to_string))
            .transpose()?,
        keys,
        fisheye_model: root.opt_field(FISHEYE_FLAG_KEY)?.map(|n| match n.value {
            serde_json::Value::String(s) => s.clone(),
            other => other.to_string(),
        }),
        omnidir_xi: root.opt_field(OMNIDIR_XI_KEY)?.is_some(),
        published: match ros {
            true => published::published_in_json(&root)?,
            false => None,
        },
    })
}

/// A distortion model named by a file: its family (or no distortion) and the coefficient counts
/// that name allows.
enum Named {
    RadTan(&'static [usize]),
    Equidistant,
    NoDistortion,
}

/// What `name` means in `format`, or why it is refused.
fn named_model(name: &str, format: CalibrationFormat) -> std::result::Result<Named, String> {
    use CalibrationFormat::{Kalibr, OpenCv, Ros};
    Ok(match (format, name) {
        (OpenCv, "radtan") => Named::RadTan(&RADTAN_COUNTS),
        (OpenCv | Ros | Kalibr, "equidistant") | (OpenCv, "fisheye") => Named::Equidistant,
        // ROS's names mean their counts wherever they are written.
        (OpenCv | Ros, "plumb_bob") => Named::RadTan(&[4, 5]),
        (OpenCv | Ros, "rational_polynomial") => Named::RadTan(&[8]),
        (Kalibr, "radtan") => Named::RadTan(&[4]),
        (Kalibr, "none") => Named::NoDistortion,
        (Kalibr, "fov") => return Err(
            "the FOV (arctangent) model is not supported: recalibrate with radtan or equidistant"
                .into(),
        ),
        _ => {
            return Err(format!(
                "unknown distortion model {} for a {} file (expected {})",
                quoted(name),
                format.name(),
                format.model_names()
            ))
        }
    })
}

/// The coefficients of a radtan list `d` that the model named `name` (allowing `counts`) keeps,
/// with a note for the report, or why they are refused. The thin-prism and tilted-sensor models
/// with those terms all 0 are the rational model exactly (calibration tools write all 14 numbers
/// whatever the flags); a list longer than its name takes whose extra terms are all 0 is the model
/// the name takes exactly (a `plumb_bob` of 8 or 14 numbers with k4..k6 0, as drivers publish
/// them), and one whose extra terms are not 0 is refused naming the first; an empty list (an
/// uncalibrated driver's `plumb_bob` with `D: []`) is no distortion, as ROS's image_geometry and
/// OpenCV read it.
fn radtan_kept<'d>(
    d: &'d [f64],
    counts: &[usize],
    name: &str,
) -> std::result::Result<(&'d [f64], String), String> {
    const TERMS: [&str; RATIONAL_COUNT] = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"];
    let n = d.len();
    if n == 0 {
        return Ok((d, "; no coefficients: no distortion".into()));
    }
    let mut note = String::new();
    let mut kept = d;
    if n == THIN_PRISM_COUNT || n == TILTED_COUNT {
        let what = if n == THIN_PRISM_COUNT {
            "thin-prism model (k1..k6, p1, p2 and s1..s4)"
        } else {
            "tilted-sensor model (the thin prism's s1..s4 and tauX, tauY)"
        };
        let (rational, extra) = d.split_at(RATIONAL_COUNT);
        if let Some((k, v)) = extra.iter().enumerate().find(|(_, &v)| v != 0.0) {
            return Err(format!(
                "{n} coefficients are OpenCV's {what}, and {} = {} is not 0: plumbline supports \
                 them only as 0 (the 8-number rational model); recalibrate with 4, 5 or 8 \
                 coefficients",
                PRISM_AND_TILT_TERMS[k],
                crate::error::shown(*v)
            ));
        }
        note = format!(
            "; {n} coefficients with {} all 0: the 8-number rational model",
            PRISM_AND_TILT_TERMS[..extra.len()].join(", ")
        );
        kept = rational;
    }
    if counts.contains(&kept.len()) {
        return Ok((kept, note));
    }
    let list = if counts == RADTAN_COUNTS {
        "4, 5 or 8 (k1, k2, p1, p2[, k3[, k4, k5, k6]])".to_string()
    } else {
        let list: Vec<String> = counts
            .iter()
            .map(|c| format!("{c} ({})", radtan_names(*c)))
            .collect();
        list.join(" or ")
    };
    let longest = counts.iter().copied().filter(|&c| c < kept.len()).max();
    let Some(c) = longest.filter(|_| kept.len() == RATIONAL_COUNT) else {
        return Err(format!(
            "the {name} model takes {list} coefficients, got {n}"
        ));
    };
    if let Some((k, v)) = kept[c..].iter().enumerate().find(|(_, &v)| v != 0.0) {
        return Err(format!(
            "the {name} model takes {list} coefficients, got {n}, and {} = {} is not 0 (the \
             rational model's terms: a file of that model names it rational_polynomial)",
            TERMS[c + k],
            crate::error::shown(*v)
        ));
    }
    let dropped = &TERMS[c..kept.len()];
    let extra = if note.is_empty() {
        format!("; {n} coefficients with {} all 0", dropped.join(", "))
    } else {
        format!(" with {} all 0 too", dropped.join(", "))
    };
    Ok((
        &kept[..c],
        format!("{note}{extra}: the {c}-number model {name} takes"),
    ))
}

/// The coefficient names of a radtan list of `n` numbers.
fn radtan_names(n: usize) -> &'static str {
    match n {
        4 => "k1, k2, p1, p2",
        5 => "k1, k2, p1, p2, k3",
        _ => "k1, k2, p1, p2, k3, k4, k5, k6",
    }
}

/// The distortion model of `raw`, with the file's coefficients, and its name for messages.
fn distortion(raw: &Raw, options: &ImportOptions, file: &Path) -> Result<(Distortion, String)> {
    let format = options.format;
    let keys = &raw.keys;
    let named = raw
        .model
        .as_deref()
        .map(|name| {
            named_model(name, format)
                .map_err(|m| Error::parse(file, format!("key `{}`: {m}", keys.model)))
        })
        .transpose()?;
    if let (Some(asked), Some(named), Some(name)) = (options.model, &named, &raw.model) {
        let agrees = matches!(
            (asked, named),
            (ModelFamily::RadTan, Named::RadTan(_))
                | (ModelFamily::Equidistant, Named::Equidistant)
        );
        if !agrees {
            return Err(Error::setting(
                "model",
                format!(
                    "{}: key `{}` names the {} model, not the {} model asked for",
                    file.display(),
                    keys.model,
                    quoted(name),
                    asked.name()
                ),
            ));
        }
    }
    let no_key = format!("no `{}` key", keys.model);
    let (named, name, mut told) = match (named, options.model) {
        (Some(n), _) => {
            let name = raw.model.clone().unwrap_or_default();
            let told = format!("`{}` {name}", keys.model);
            (n, name, told)
        }
        (None, Some(ModelFamily::Equidistant)) => (
            Named::Equidistant,
            "equidistant".into(),
            format!("{no_key}; equidistant as asked"),
        ),
        (None, Some(ModelFamily::RadTan)) => (
            Named::RadTan(&RADTAN_COUNTS),
            "radtan".into(),
            format!("{no_key}; radtan as asked"),
        ),
        // cv::fisheye writes four coefficients too, and so does a radtan calibration without k3:
        // read one as the other, a fisheye is off by a hundred pixels in the corners.
        (None, None) if raw.dist.len() == EQUIDISTANT_COUNT => {
            return Err(Error::parse(
                file,
                format!(
                    "key `{}` holds 4 coefficients and the file has {no_key}: OpenCV's radtan \
                     (k1, k2, p1, p2) and cv::fisheye (k1..k4) both write 4; say which with \
                     --model radtan or --model equidistant",
                    keys.dist
                ),
            ));
        }
        (None, None) => (
            Named::RadTan(&RADTAN_COUNTS),
            "radtan".into(),
            format!("{no_key}: OpenCV's radtan"),
        ),
    };
    let d = &raw.dist;
    let n = d.len();
    let at = |m: String| Error::parse(file, format!("key `{}`: {m}", keys.dist));
    if let Some(v) = d.iter().find(|x| !x.is_finite()) {
        return Err(at(format!("{v} is not a finite number")));
    }
    let model = match named {
        Named::RadTan(counts) => {
            let (kept, note) = radtan_kept(d, counts, &name).map_err(at)?;
            told += &note;
            if kept.is_empty() {
                Distortion::None
            } else {
                Distortion::radtan(kept)?
            }
        }
        Named::Equidistant => {
            let coefficients: [f64; EQUIDISTANT_COUNT] = d.as_slice().try_into().map_err(|_| {
                at(format!(
                    "the {name} model takes {EQUIDISTANT_COUNT} coefficients (k1, k2, k3, k4), got \
                     {n}"
                ))
            })?;
            Distortion::Equidistant { coefficients }
        }
        Named::NoDistortion => {
            if d.iter().any(|&v| v != 0.0) {
                return Err(at(format!(
                    "the {name} model takes no coefficients (or zeros), got {d:?}"
                )));
            }
            Distortion::None
        }
    };
    Ok((model, told))
}

/// Parses a calibration file's text in the format of `options`; `file` names it in errors. A
/// leading byte order mark is skipped; a key given twice, a camera matrix with skew or a bottom row
/// other than `[0, 0, 1]`, a model or coefficient count that is not supported, a number that is not
/// finite and an implausible camera are refused. `K[2][2]` must be 1. The model is checked
/// to be one-to-one over the image only by [`OpenCvCalibration::camera`].
pub fn import_from_str(
    text: &str,
    file: &Path,
    options: &ImportOptions,
) -> Result<OpenCvCalibration> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    if text.trim().is_empty() {
        return Err(Error::parse(
            file,
            format!(
                "is empty; expected {} calibration data",
                options.format.name()
            ),
        ));
    }
    let json = text.trim_start().starts_with('{');
    let xml = text.trim_start().starts_with('<');
    // A document that is one flow mapping: JSON (which is YAML too), or flow-style YAML (unquoted
    // keys, as PyYAML's `default_flow_style=True` writes), which the YAML reader does not take.
    let strict_json =
        json && serde_json::from_str::<serde_json::Value>(&opencv_json_text(text)).is_ok();
    if json && !strict_json && !text.contains("\"") {
        return Err(Error::parse(
            file,
            "is one flow-style YAML mapping (`{key: value, ...}` around the whole file), which \
             plumbline's YAML reader does not take: write it in block style (PyYAML \
             `default_flow_style=False`) or as JSON",
        ));
    }
    let raw = match options.format {
        CalibrationFormat::OpenCv if json => from_json(text, file, false)?,
        CalibrationFormat::OpenCv if xml => from_xml(text, file)?,
        // A ROS camera_info as JSON: the same keys as OpenCV's.
        CalibrationFormat::Ros if strict_json => from_json(text, file, true)?,
        _ if json || xml => {
            return Err(Error::parse(
                file,
                format!(
                    "is {}, but a {} file is YAML",
                    if json { "JSON" } else { "XML" },
                    options.format.name()
                ),
            ))
        }
        CalibrationFormat::OpenCv | CalibrationFormat::Ros => {
            from_yaml(text, file, options.format)?
        }
        CalibrationFormat::Kalibr => from_kalibr(
            text,
            file,
            options.camera.as_deref().unwrap_or(DEFAULT_KALIBR_CAMERA),
        )?,
    };
    // The calibration tutorial's flags, in any of OpenCV's three syntaxes.
    let raw = match options.format {
        CalibrationFormat::OpenCv => raw.with_opencv_flags(file)?,
        _ => raw,
    };
    let keys = &raw.keys;
    for (key, v) in [(&keys.width, raw.size.0), (&keys.height, raw.size.1)] {
        if v == 0 || v > MAX_IMAGE_SIDE {
            return Err(Error::parse(
                file,
                format!("key `{key}`: must be between 1 and {MAX_IMAGE_SIDE} pixels, got {v}"),
            ));
        }
    }
    if raw.k.len() != 9 {
        return Err(Error::parse(
            file,
            format!("`{}` must hold 9 numbers, got {}", keys.k, raw.k.len()),
        ));
    }
    let k = normalise_camera_matrix(&Matrix3::from_row_slice(&raw.k))
        .map_err(|m| Error::parse(file, format!("key `{}`: {m}", keys.k)))?;
    pinhole(raw.size, &k).validate(&format!("{}: key `{}`", file.display(), keys.k))?;
    let (distortion, model_name) = distortion(&raw, options, file)?;
    let (size, k, published) = match raw.published {
        None => (raw.size, k, None),
        Some(p) => {
            let (size, k, note) = published::published_camera(raw.size, &k, p, file)?;
            (size, k, Some(note))
        }
    };
    Ok(OpenCvCalibration {
        size,
        k,
        distortion,
        format: options.format,
        model_name,
        published,
        keys: raw.keys.clone(),
    })
}

/// Parses an OpenCV `FileStorage` calibration (the model from its `distortion_model` key, radtan
/// where it has none); see [`import_from_str`].
pub fn opencv_from_str(text: &str, file: &Path) -> Result<OpenCvCalibration> {
    import_from_str(text, file, &ImportOptions::default())
}

/// Reads a calibration file in the format of `options`.
pub fn read_calibration(path: &Path, options: &ImportOptions) -> Result<OpenCvCalibration> {
    import_from_str(&read_text(path)?, path, options)
}

/// Reads an OpenCV `FileStorage` calibration file.
pub fn read_opencv(path: &Path) -> Result<OpenCvCalibration> {
    read_calibration(path, &ImportOptions::default())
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

/// Grid of the fits over the image (samples per side).
const FIT_GRID: usize = 41;
/// Gauss-Newton iterations of the division fit.
const FIT_ITERATIONS: usize = 50;
/// Step of lambda below which the division fit has converged.
const FIT_STEP_TOLERANCE: f64 = 1e-14;

/// How well a fitted model matches the file's over the image, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disagreement {
    /// Largest difference (usually at a corner, where a polynomial extrapolates).
    pub max_px: f64,
    /// RMS difference over the grid.
    pub rms_px: f64,
}

impl Disagreement {
    /// The largest and RMS length of pixel differences.
    fn of(errors: &[f64]) -> Self {
        Disagreement {
            max_px: errors.iter().copied().fold(0.0, f64::max),
            rms_px: (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt(),
        }
    }
}

/// Raw pixels on a [`FIT_GRID`] grid over the image (pixel edges included), focal-normalised.
fn fit_samples(camera: &Camera) -> Vec<Vector2<f64>> {
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let step = (FIT_GRID - 1) as f64;
    (0..FIT_GRID * FIT_GRID)
        .map(|i| {
            let (a, b) = ((i / FIT_GRID) as f64, (i % FIT_GRID) as f64);
            camera.normalize(&Vector2::new(-0.5 + w * a / step, -0.5 + h * b / step))
        })
        .collect()
}

/// The camera with the paper's division model fitted by least squares to the imported model (its
/// undistorted points over a grid covering the image), and the disagreement between the two in
/// undistorted pixels. Only for a caller who asks: [`OpenCvCalibration::camera`] keeps the model.
pub fn fit_division(cal: &OpenCvCalibration) -> Result<(Camera, Disagreement)> {
    let k = normalise_camera_matrix(&cal.k).map_err(|m| Error::invalid("camera matrix", m))?;
    let base = pinhole(cal.size, &k);
    base.validate("imported camera")?;
    if let Some(v) = cal
        .distortion
        .coefficients()
        .iter()
        .find(|x| !x.is_finite())
    {
        return Err(Error::invalid(
            "distortion coefficients",
            format!("{v} is not a finite number"),
        ));
    }
    // Samples: raw pixels over the image -> (distorted normalised d, the model's undistorted u).
    let samples: Vec<(Vector2<f64>, Vector2<f64>)> = fit_samples(&base)
        .into_iter()
        .filter_map(|d| cal.distortion.inverse(&d).map(|u| (d, u)))
        .filter(|(_, u)| u.iter().all(|v| v.is_finite()))
        .collect();
    // Gauss-Newton on lambda, residuals in pixels.
    let scale = Vector2::new(base.fx, base.fy);
    let mut lambda = 0.0;
    for _ in 0..FIT_ITERATIONS {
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
        if step.abs() < FIT_STEP_TOLERANCE {
            break;
        }
    }
    let errors: Vec<f64> = samples
        .iter()
        .map(|(d, u)| {
            (d / (1.0 + lambda * d.norm_squared()) - u)
                .component_mul(&scale)
                .norm()
        })
        .collect();
    let camera = Camera {
        distortion: if lambda == 0.0 {
            Distortion::None
        } else {
            Distortion::Division { lambda }
        },
        ..base
    };
    camera.validate("imported camera")?;
    Ok((camera, Disagreement::of(&errors)))
}
