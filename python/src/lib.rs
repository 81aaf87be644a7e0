//! Python bindings of plumbline: the module `plumbline._plumbline`, re-exported by the `plumbline`
//! package (`python/plumbline/__init__.py`, typed by `__init__.pyi`).
//!
//! Conventions (README "Python"):
//! * Frames are numpy arrays of `uint8` or `uint16`, shape `(H, W)` or `(H, W, C)` with `C` in 1..=4
//!   (gray, gray+alpha, RGB, RGBA), C-contiguous. They are read in place, never copied: the library
//!   works on a borrowed view of the array's memory ([`plumbline::image::ImageView`]), 16-bit samples
//!   in the machine's order (numpy's native order; plumbline's own is little-endian, so big-endian
//!   machines are refused by name).
//! * The levelled frame is written straight into a new array, or into `out` when given (its shape and
//!   dtype must be those of the result).
//! * The GIL is released while the library works, so threads of one process level frames in parallel.
//! * Errors are Python exceptions carrying the library's one-line messages: `ValueError` for bad input
//!   (a file's content, a reading, an array's dtype, shape or layout), `OSError` for files that cannot
//!   be read, `RuntimeError` for GPU failures.

use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard, PoisonError};

use nalgebra::Matrix3;
use numpy::{
    IntoPyArray, PyArray2, PyArrayDyn, PyArrayMethods, PyReadonlyArray2, PyReadonlyArrayDyn,
    PyReadwriteArrayDyn, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{IntoPyDict, PyBool, PyDict, PyFloat, PyInt, PyList};

use plumbline::correct::CorrectorOptions;
use plumbline::detect::{predicted_vanishing_point, DetectOptions};
use plumbline::geometry::Reading;
use plumbline::image::{Image, ImageView, ImageViewMut, PixelFormat};
use plumbline::solve::{ImageObservation, SolverOptions};
use plumbline::warp::canvas::Canvas;
use plumbline::{BackendChoice, Error};

/// The library's error as the Python exception its kind calls for, with its message.
fn py_error(e: Error) -> PyErr {
    let message = e.to_string();
    // OSError's own subclasses where the kind says which (as Python's open() raises them).
    let kind = e.io_error().map(std::io::Error::kind);
    match e {
        Error::Io { .. } | Error::RawIo(_) => match kind {
            Some(std::io::ErrorKind::NotFound) => {
                pyo3::exceptions::PyFileNotFoundError::new_err(message)
            }
            Some(std::io::ErrorKind::IsADirectory) => {
                pyo3::exceptions::PyIsADirectoryError::new_err(message)
            }
            Some(std::io::ErrorKind::PermissionDenied) => {
                pyo3::exceptions::PyPermissionError::new_err(message)
            }
            _ => PyOSError::new_err(message),
        },
        // The library's hint names the command line's flag; here it is the argument.
        Error::DeviceLimit(_) => PyRuntimeError::new_err(
            message.replace("(--backend cpu)", "(backend=\"cpu\", or \"auto\")"),
        ),
        Error::NoAdapter(_) | Error::RequestDevice(_) | Error::Poll(_) | Error::Gpu(_) => {
            PyRuntimeError::new_err(message)
        }
        // A setting is named by the argument that set it ("min_length: minimum line length must
        // be > 0, got -5"), as the command-line tool names its flag.
        Error::Setting { field, .. } => match argument_for_setting(field) {
            Some(arg) => PyValueError::new_err(format!("{arg}: {message}")),
            None => PyValueError::new_err(message),
        },
        _ => PyValueError::new_err(message),
    }
}

/// The argument of this package that sets the library's options field `field`.
fn argument_for_setting(field: &str) -> Option<&'static str> {
    Some(match field {
        "min_length_px" => "min_length",
        "max_pixels" => "max_megapixels",
        "backend" => "backend",
        "canvas" => "canvas",
        _ => return None,
    })
}

/// The pixels of the budget `max_megapixels` (a number of megapixels above 0, as the command
/// line's `--max-megapixels` takes it); anything else a `ValueError` naming the argument.
fn budget_pixels(max_megapixels: f64) -> PyResult<u64> {
    if !(max_megapixels.is_finite() && max_megapixels > 0.0) {
        return Err(value_error(format!(
            "max_megapixels: the frame budget must be > 0 megapixels, got {max_megapixels}"
        )));
    }
    Ok((max_megapixels * 1e6).min(u64::MAX as f64) as u64)
}

/// A `ValueError` with `message`.
fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// A validated reading from the arguments `theta_deg` and `phi_deg`: numbers of degrees (a
/// Python or numpy float or int); a bool (`True` is 1 in Python) or anything else is a
/// `TypeError` naming the argument.
fn reading(theta_deg: &Bound<'_, PyAny>, phi_deg: &Bound<'_, PyAny>) -> PyResult<Reading> {
    named_reading(theta_deg, phi_deg, "")
}

/// The reading `(theta_deg, phi_deg)` given as one argument `reading`: a tuple, a list or an array
/// of two numbers.
fn reading_pair(pair: &Bound<'_, PyAny>) -> PyResult<Reading> {
    let parts: Vec<Bound<'_, PyAny>> = pair
        .extract()
        .ok()
        .filter(|p: &Vec<Bound<'_, PyAny>>| p.len() == 2)
        .ok_or_else(|| {
            let what = pair
                .get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_else(|_| "?".into());
            let len = pair
                .len()
                .map(|n| format!(" of length {n}"))
                .unwrap_or_default();
            PyTypeError::new_err(format!(
                "reading: expected (theta_deg, phi_deg), two numbers, got a {what}{len}"
            ))
        })?;
    named_reading(&parts[0], &parts[1], "reading: ")
}

/// [`reading`], its arguments named after `prefix` (`"view 2: "`) in errors.
fn named_reading(
    theta_deg: &Bound<'_, PyAny>,
    phi_deg: &Bound<'_, PyAny>,
    prefix: &str,
) -> PyResult<Reading> {
    let degrees = |v: &Bound<'_, PyAny>, name: &str| -> PyResult<f64> {
        let what = || {
            v.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_else(|_| "?".into())
        };
        if v.is_instance_of::<PyBool>() {
            return Err(PyTypeError::new_err(format!(
                "{prefix}{name}: expected a number of degrees, got a bool"
            )));
        }
        v.extract::<f64>().map_err(|_| {
            PyTypeError::new_err(format!(
                "{prefix}{name}: expected a number of degrees, got {}",
                what()
            ))
        })
    };
    let (theta, phi) = (
        degrees(theta_deg, "theta_deg")?,
        degrees(phi_deg, "phi_deg")?,
    );
    Reading::new(theta, phi).map_err(|e| match prefix {
        "" => py_error(e),
        _ => value_error(format!("{prefix}{e}")),
    })
}

/// The rows of a matrix, as a file and numpy hold them.
fn matrix_rows(m: &Matrix3<f64>) -> Vec<Vec<f64>> {
    (0..3)
        .map(|r| (0..3).map(|c| m[(r, c)]).collect())
        .collect()
}

/// A 3x3 numpy array of a matrix.
fn matrix_array<'py>(py: Python<'py>, m: &Matrix3<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray2::from_vec2(py, &matrix_rows(m)).map_err(|e| value_error(e.to_string()))
}

/// An (N, 4) float64 array of line endpoints `[x1, y1, x2, y2]` ((0, 4) for none).
fn lines_array<'py>(py: Python<'py>, lines: &[[f64; 4]]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    if lines.is_empty() {
        return Ok(PyArray2::zeros(py, [0, 4], false));
    }
    let rows: Vec<Vec<f64>> = lines.iter().map(|l| l.to_vec()).collect();
    PyArray2::from_vec2(py, &rows).map_err(|e| value_error(e.to_string()))
}

/// A camera: intrinsics and lens model, as the camera files of the command-line tool hold them.
#[pyclass(module = "plumbline", frozen)]
#[derive(Clone)]
struct Camera {
    inner: plumbline::geometry::Camera,
    /// The file's other keys (`calibrate-camera`'s `rms_reprojection_px`, `std`, `views`, ...),
    /// kept as they were: saving a loaded camera dropped them.
    others: serde_json::Map<String, serde_json::Value>,
}

impl Camera {
    /// A camera from a camera file's text (`file` names it in errors), its other keys kept.
    fn from_text(text: &str, file: &std::path::Path) -> PyResult<Self> {
        let inner = plumbline::io::camera_from_str(text, file).map_err(py_error)?;
        let own = plumbline::io::camera_to_json(&inner);
        let others = match serde_json::from_str::<serde_json::Value>(text) {
            Ok(serde_json::Value::Object(all)) => all
                .into_iter()
                .filter(|(k, _)| own.get(k).is_none())
                .collect(),
            _ => serde_json::Map::new(),
        };
        Ok(Camera { inner, others })
    }

    /// The camera file's document: the camera's keys, then the other keys it was read with.
    fn document(&self) -> serde_json::Value {
        let mut doc = plumbline::io::camera_to_json(&self.inner);
        if let Some(map) = doc.as_object_mut() {
            for (k, v) in &self.others {
                map.insert(k.clone(), v.clone());
            }
        }
        doc
    }
}

#[pymethods]
impl Camera {
    /// Reads a camera file (JSON: width, height, fx, fy, cx, cy, distortion); its other keys
    /// (`calibrate-camera`'s residuals and views) are kept for `to_dict` and `save`.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let text = plumbline::io::read_text(&path).map_err(py_error)?;
        Camera::from_text(&text, &path)
    }

    /// A camera from a dict with the camera file's keys (other keys are kept).
    #[staticmethod]
    fn from_dict(py: Python<'_>, d: &Bound<'_, PyDict>) -> PyResult<Self> {
        let text = dict_json(py, d, "camera dict")?;
        Camera::from_text(&text, std::path::Path::new("<dict>"))
    }

    /// The camera as a dict with the camera file's keys, and the other keys it was read with.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = self.document().to_string();
        py.import("json")?.call_method1("loads", (text,))
    }

    /// Writes the camera file (the command-line tool's JSON, the other keys it was read with
    /// kept), whole or not at all.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let text = plumbline::io::json_text(&self.document());
        detached(py, || plumbline::io::write_atomic(&path, &text)).map_err(py_error)
    }

    /// Pickling (multiprocessing, Ray): rebuilt by `Camera.from_dict` from the camera file's keys,
    /// which hold every value exactly.
    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyAny>,))> {
        let rebuild = py.get_type::<Camera>().getattr("from_dict")?;
        Ok((rebuild, (self.to_dict(py)?,)))
    }

    /// Image width, pixels.
    #[getter]
    fn width(&self) -> u32 {
        self.inner.width
    }

    /// Image height, pixels.
    #[getter]
    fn height(&self) -> u32 {
        self.inner.height
    }

    /// The intrinsic matrix K (3, 3).
    #[getter]
    #[allow(non_snake_case)]
    fn K<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_array(py, &self.inner.k())
    }

    /// The size, intrinsics and lens model (two cameras that differ only in their lens printed
    /// alike).
    fn __repr__(&self) -> String {
        let c = &self.inner;
        let coefficients: Vec<String> = c
            .distortion
            .coefficients()
            .iter()
            .map(|k| k.to_string())
            .collect();
        format!(
            "Camera({}x{}, fx={}, fy={}, cx={}, cy={}, distortion={}({}))",
            c.width,
            c.height,
            c.fx,
            c.fy,
            c.cx,
            c.cy,
            c.distortion.name(),
            coefficients.join(", ")
        )
    }
}

/// A dict as the JSON text of the file it stands for (`what` names it in errors): numpy arrays and
/// scalars in it are taken as lists and numbers, a `Decimal` as a float; a NaN or infinite float
/// (which JSON, and so the file, cannot hold), an integer beyond a float's range and a value of
/// any other type (a `Path`, a set) are refused naming its key (`distortion.lambda`,
/// `R_ic[0][2]`).
fn dict_json(py: Python<'_>, d: &Bound<'_, PyDict>, what: &str) -> PyResult<String> {
    let json = py.import("json")?;
    // Through JSON and back: numpy values become lists and floats, which `check_finite` walks;
    // a value JSON cannot hold becomes a marker naming its type, refused there with its key.
    let default = py.eval(
        c"lambda o: o.tolist() if hasattr(o, 'tolist') \
            else float(o) if isinstance(o, __import__('decimal').Decimal) \
            else {'__plumbline_unsupported__': type(o).__name__}",
        None,
        None,
    )?;
    let tolist = [("default", default)].into_py_dict(py)?;
    let plain = json.call_method1("loads", (json.call_method("dumps", (d,), Some(&tolist))?,))?;
    check_finite(&plain, "", what)?;
    json.call_method1("dumps", (plain,))?.extract()
}

/// Refuses a NaN or infinite float anywhere in `v`, naming its key path.
fn check_finite(v: &Bound<'_, PyAny>, key: &str, what: &str) -> PyResult<()> {
    if let Ok(d) = v.cast::<PyDict>() {
        if let Some(kind) = d.get_item("__plumbline_unsupported__")? {
            return Err(value_error(format!(
                "{what}: {key} must be a number, a string or a list of them, not a {kind}"
            )));
        }
        for (k, item) in d.iter() {
            let sub = if key.is_empty() {
                k.str()?.to_string()
            } else {
                format!("{key}.{}", k.str()?)
            };
            check_finite(&item, &sub, what)?;
        }
    } else if let Ok(l) = v.cast::<PyList>() {
        for (i, item) in l.iter().enumerate() {
            check_finite(&item, &format!("{key}[{i}]"), what)?;
        }
    } else if v.is_instance_of::<PyFloat>() {
        let x: f64 = v.extract()?;
        if !x.is_finite() {
            return Err(value_error(format!(
                "{what}: {key} must be a finite number, got {x}"
            )));
        }
    } else if v.is_instance_of::<PyInt>() && v.extract::<f64>().is_err() {
        return Err(value_error(format!(
            "{what}: {key} is {} digits long, beyond any number a camera or calibration file holds",
            v.str()?.len()?
        )));
    }
    Ok(())
}

/// How far a pickled rotation may lie from its file keys' re-orthonormalised one and still be taken
/// as it was (rounding moves the last bits only).
const PICKLED_ROTATION_TOLERANCE: f64 = 1e-12;

/// A mounting calibration: the rotation R_ic (camera -> inclinometer) and its covariance.
#[pyclass(module = "plumbline", frozen)]
#[derive(Clone)]
struct Calibration {
    r_ic: Matrix3<f64>,
    covariance_rad2: Option<Matrix3<f64>>,
    /// The fit's endpoint noise, pixels, when known (fitted here, or read from `calibrate`'s file).
    sigma_px: Option<f64>,
    /// The lines the fit used, when known.
    lines_used: Option<usize>,
    /// The calibration as its file holds it: what `save` writes, `to_dict` returns and pickling
    /// carries (a loaded file's every key, as read).
    document: serde_json::Value,
}

impl Calibration {
    /// A calibration from the text of a calibration file (`file` names it in errors): `R_ic` and
    /// `covariance_rad2` checked by the file parser, `sigma_px` and `lines_used` taken when they are
    /// numbers of their kind (other keys are kept, unread, as the command-line tool ignores them).
    fn from_text(text: &str, file: &std::path::Path) -> PyResult<Self> {
        let stored = plumbline::io::calibration_from_str(text, file).map_err(py_error)?;
        let document: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| value_error(format!("{}: {e}", file.display())))?;
        let sigma_px = document
            .get("sigma_px")
            .and_then(serde_json::Value::as_f64)
            .filter(|s| s.is_finite() && *s >= 0.0);
        let lines_used = document
            .get("lines_used")
            .and_then(serde_json::Value::as_u64)
            .and_then(|n| usize::try_from(n).ok());
        Ok(Calibration {
            r_ic: stored.r_ic,
            covariance_rad2: stored.covariance_rad2,
            sigma_px,
            lines_used,
            document,
        })
    }
}

#[pymethods]
impl Calibration {
    /// Reads a calibration file (from `plumbline calibrate`, or any JSON with an "R_ic" key).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let text = plumbline::io::read_text(&path).map_err(py_error)?;
        Calibration::from_text(&text, &path)
    }

    /// A calibration from a dict with the calibration file's keys (as `to_dict` gives; `R_ic` may
    /// be a numpy array), checked as a file's is.
    #[staticmethod]
    fn from_dict(py: Python<'_>, d: &Bound<'_, PyDict>) -> PyResult<Self> {
        let text = dict_json(py, d, "calibration dict")?;
        Calibration::from_text(&text, std::path::Path::new("<dict>"))
    }

    /// A calibration from a rotation matrix (3, 3), checked and re-orthonormalised as a calibration
    /// file's is.
    #[staticmethod]
    #[allow(non_snake_case)]
    fn from_matrix(R_ic: &Bound<'_, PyAny>) -> PyResult<Self> {
        let R_ic = float_matrix(R_ic, "R_ic", Some(3), 3)?;
        let a = R_ic.as_array();
        if let Some(((r, c), v)) = a.indexed_iter().find(|(_, v)| !v.is_finite()) {
            return Err(value_error(format!(
                "R_ic[{r}][{c}]: must be a finite number, got {v}"
            )));
        }
        let rows: Vec<Vec<f64>> = (0..3)
            .map(|r| (0..3).map(|c| a[[r, c]]).collect())
            .collect();
        // Through the file parser, so that a matrix is checked exactly as a file's is.
        let text = serde_json::json!({ "R_ic": rows }).to_string();
        let mut cal = Calibration::from_text(&text, std::path::Path::new("R_ic"))?;
        // What to_dict and save give is the rotation used (re-orthonormalised), not the matrix
        // given: another tool reading the file gets a rotation.
        cal.document = serde_json::json!({ "R_ic": matrix_rows(&cal.r_ic) });
        Ok(cal)
    }

    /// The calibration as a dict with its file's keys (`calibrate`'s whole report for a fit).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?
            .call_method1("loads", (self.document.to_string(),))
    }

    /// Writes the calibration file (`plumbline calibrate`'s JSON, which `correct` reads), whole or
    /// not at all.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let text = plumbline::io::json_text(&self.document);
        detached(py, || plumbline::io::write_atomic(&path, &text)).map_err(py_error)
    }

    /// Pickling (multiprocessing, Ray): rebuilt from its file's keys and its rotation's exact
    /// values (the file parser re-orthonormalises, which may move the last bits).
    #[allow(clippy::type_complexity)]
    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyAny>, Vec<f64>))> {
        let rebuild = py.get_type::<Calibration>().getattr("_restore")?;
        Ok((rebuild, (self.to_dict(py)?, self.r_ic.as_slice().to_vec())))
    }

    /// The other half of pickling: `d` checked as a file's keys are, and the rotation taken as
    /// `r_ic` (column-major) holds it where that is the same rotation to rounding.
    #[staticmethod]
    fn _restore(py: Python<'_>, d: &Bound<'_, PyDict>, r_ic: Vec<f64>) -> PyResult<Self> {
        let mut c = Calibration::from_dict(py, d)?;
        if r_ic.len() == 9 {
            let exact = Matrix3::from_column_slice(&r_ic);
            if (exact - c.r_ic).norm() <= PICKLED_ROTATION_TOLERANCE {
                c.r_ic = exact;
            }
        }
        Ok(c)
    }

    /// The rotation R_ic (3, 3): X_i = R_ic X_c (the paper's eq. 1).
    #[getter]
    #[allow(non_snake_case)]
    fn R_ic<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_array(py, &self.r_ic)
    }

    /// Covariance (3, 3) of the rotation error, rad^2, or None when unknown.
    #[getter]
    fn covariance_rad2<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
        self.covariance_rad2
            .as_ref()
            .map(|c| matrix_array(py, c))
            .transpose()
    }

    /// Estimated endpoint noise of the fit, pixels (None unless fitted by `calibrate`, here or by
    /// the command-line tool, whose file holds it).
    #[getter]
    fn sigma_px(&self) -> Option<f64> {
        self.sigma_px
    }

    /// Lines the fit used (None unless fitted by `calibrate`, here or by the command-line tool).
    #[getter]
    fn lines_used(&self) -> Option<usize> {
        self.lines_used
    }

    fn __repr__(&self) -> String {
        let e = plumbline::geometry::rotation::EulerZyx::from_matrix(&self.r_ic);
        format!(
            "Calibration(yaw={:.4}°, pitch={:.4}°, roll={:.4}°)",
            e.yaw.to_degrees(),
            e.pitch.to_degrees(),
            e.roll.to_degrees()
        )
    }
}

/// The samples of a frame argument, borrowed read-only.
enum Samples<'py> {
    U8(PyReadonlyArrayDyn<'py, u8>),
    U16(PyReadonlyArrayDyn<'py, u16>),
}

/// The samples of an output argument, borrowed writable.
enum SamplesMut<'py> {
    U8(PyReadwriteArrayDyn<'py, u8>),
    U16(PyReadwriteArrayDyn<'py, u16>),
}

/// The dtype of an object, for messages.
fn dtype_name(obj: &Bound<'_, PyAny>) -> String {
    obj.getattr("dtype")
        .and_then(|d| d.str())
        .map(|s| s.to_string())
        .unwrap_or_else(|_| {
            obj.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_else(|_| "?".into())
        })
}

/// `what` as a numpy array of uint8 or uint16.
fn samples<'py>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<Samples<'py>> {
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'py, u8>>() {
        return Ok(Samples::U8(a));
    }
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'py, u16>>() {
        return Ok(Samples::U16(a));
    }
    Err(not_samples(obj, what))
}

/// Why `obj` is not a frame of uint8 or uint16 samples: its dtype or type, a numpy scalar, or an
/// array of a right dtype that another call is writing (numpy's borrow checker lends it to one).
fn not_samples(obj: &Bound<'_, PyAny>, what: &str) -> PyErr {
    let dtype = dtype_name(obj);
    let is_array = obj.cast::<numpy::PyUntypedArray>().is_ok();
    if is_array && (dtype == "uint8" || dtype == "uint16") {
        return value_error(format!(
            "{what}: is being written by another call at this moment (numpy lends an array to \
             one writer at a time): give each call its own array"
        ));
    }
    let kind = if is_array || !obj.hasattr("dtype").unwrap_or(false) {
        dtype
    } else {
        format!("a numpy scalar ({dtype})")
    };
    // A byte-swapped 16-bit array (`>u2`, from a big-endian file) is the right samples in the
    // wrong order.
    let hint = if kind == ">u2" {
        " (big-endian: `frame.astype('=u2')` gives the machine's order)"
    } else {
        ""
    };
    value_error(format!(
        "{what}: must be a numpy array of uint8 or uint16, not {kind}{hint}"
    ))
}

/// `what` as a writable numpy array of uint8 or uint16, written while `frame` is read.
fn samples_mut<'py>(
    obj: &Bound<'py, PyAny>,
    frame: &Bound<'py, PyAny>,
    what: &str,
) -> PyResult<SamplesMut<'py>> {
    if let Ok(a) = obj.extract::<PyReadwriteArrayDyn<'py, u8>>() {
        return Ok(SamplesMut::U8(a));
    }
    if let Ok(a) = obj.extract::<PyReadwriteArrayDyn<'py, u16>>() {
        return Ok(SamplesMut::U16(a));
    }
    let writable = obj
        .getattr("flags")
        .and_then(|f| f.getattr("writeable"))
        .and_then(|w| w.extract::<bool>())
        .unwrap_or(true);
    if !writable {
        return Err(value_error(format!("{what}: is read-only")));
    }
    let dtype = dtype_name(obj);
    if dtype == "uint8" || dtype == "uint16" {
        // A writable array of a right dtype that numpy's borrow checker refused: it shares memory
        // with the frame this call reads, or another call (on another thread) is writing into it.
        let overlaps = obj
            .py()
            .import("numpy")
            .and_then(|np| np.call_method1("may_share_memory", (obj, frame)))
            .and_then(|v| v.extract::<bool>())
            .unwrap_or(true);
        return Err(value_error(if overlaps {
            format!(
                "{what}: shares memory with the frame (a frame cannot be levelled in place: give \
                 another array)"
            )
        } else {
            format!(
                "{what}: another call is writing into this array at this moment (calls on one \
                 object take turns, but each needs an out array of its own: give each thread one)"
            )
        }));
    }
    Err(value_error(format!(
        "{what}: must be a numpy array of uint8 or uint16, not {dtype}"
    )))
}

/// The pixel type and size of an array of `shape`: `(H, W)` or `(H, W, C)`, C in 1..=4.
fn frame_layout(shape: &[usize], wide: bool, what: &str) -> PyResult<(u32, u32, PixelFormat)> {
    use PixelFormat::*;
    let bad = || {
        value_error(format!(
            "{what}: must have shape (H, W) or (H, W, C) with C = 1 to 4, not {}",
            shape_text(shape)
        ))
    };
    let channels = match shape.len() {
        2 => 1,
        3 => shape[2],
        _ => return Err(bad()),
    };
    let format = match (channels, wide) {
        (1, false) => Gray8,
        (2, false) => GrayAlpha8,
        (3, false) => Rgb8,
        (4, false) => Rgba8,
        (1, true) => Gray16,
        (2, true) => GrayAlpha16,
        (3, true) => Rgb16,
        (4, true) => Rgba16,
        _ => return Err(bad()),
    };
    let side = |n: usize| u32::try_from(n).ok().filter(|&n| n > 0);
    match (side(shape[1]), side(shape[0])) {
        (Some(w), Some(h)) => Ok((w, h, format)),
        _ if shape[0] == 0 || shape[1] == 0 => Err(value_error(format!(
            "{what}: is empty (shape {}): a frame has at least one row and one column",
            shape_text(shape)
        ))),
        _ => Err(bad()),
    }
}

/// `(3000, 4000, 3)` as Python prints a shape.
/// `value` (a numpy array of any number type, or nested lists of numbers) as a float64 matrix of
/// `rows` (any where `None`) x `cols`; `name` names it in errors.
fn float_matrix<'py>(
    value: &Bound<'py, PyAny>,
    name: &str,
    rows: Option<usize>,
    cols: usize,
) -> PyResult<PyReadonlyArray2<'py, f64>> {
    let numpy = value.py().import("numpy")?;
    // numpy drops an imaginary part with only a warning.
    let kind: Option<String> = numpy
        .call_method1("asarray", (value,))
        .and_then(|a| a.getattr("dtype")?.getattr("kind")?.extract())
        .ok();
    if kind.as_deref() == Some("c") {
        return Err(value_error(format!(
            "{name}: holds complex numbers; give real ones"
        )));
    }
    let array = numpy
        .call_method1("asarray", (value, "float64"))
        .map_err(|e| value_error(format!("{name}: is not an array of numbers ({e})")))?;
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    if shape.len() != 2 || shape[1] != cols || rows.is_some_and(|r| shape[0] != r) {
        let wanted = rows.map_or("N".to_string(), |r| r.to_string());
        return Err(value_error(format!(
            "{name}: must have shape ({wanted}, {cols}), not {}",
            shape_text(&shape)
        )));
    }
    array.extract()
}

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

fn not_contiguous(what: &str) -> PyErr {
    // A copy is the way out for a frame read; for `out`, the result would land in the copy.
    let way_out = if what == "out" {
        "give a C-contiguous array, e.g. numpy.empty(shape, dtype), and copy the result where it \
         is wanted"
    } else {
        "numpy.ascontiguousarray makes a contiguous copy"
    };
    value_error(format!("{what}: is not C-contiguous ({way_out})"))
}

/// plumbline's 16-bit samples are little-endian; numpy's are the machine's.
fn check_endian() -> PyResult<()> {
    if cfg!(target_endian = "big") {
        return Err(value_error(
            "16-bit frames: plumbline's samples are little-endian and this machine is not",
        ));
    }
    Ok(())
}

/// Refuses 16-bit samples at an odd address (a `numpy.memmap` or `frombuffer` at an odd offset):
/// they cannot be read as `u16`, and `numpy.ascontiguousarray` would hand the same array back.
fn check_aligned(data: *const u16, what: &str) -> PyResult<()> {
    if data as usize % std::mem::align_of::<u16>() != 0 {
        return Err(value_error(format!(
            "{what}: its 16-bit samples are not aligned to 2 bytes (an array at an odd byte \
             offset, as from numpy.memmap or frombuffer; .copy() makes an aligned one)"
        )));
    }
    Ok(())
}

impl Samples<'_> {
    /// The frame as a borrowed view of the array's memory (no copy).
    fn view(&self, what: &str) -> PyResult<ImageView<'_>> {
        if let Samples::U16(a) = self {
            check_aligned(a.data().cast_const(), what)?;
        }
        let c_order = match self {
            Samples::U8(a) => a.is_c_contiguous(),
            Samples::U16(a) => a.is_c_contiguous(),
        };
        if !c_order {
            return Err(not_contiguous(what));
        }
        let (shape, bytes): (&[usize], &[u8]) = match self {
            Samples::U8(a) => (a.shape(), a.as_slice().map_err(|_| not_contiguous(what))?),
            Samples::U16(a) => {
                check_endian()?;
                let s = a.as_slice().map_err(|_| not_contiguous(what))?;
                (a.shape(), bytemuck::cast_slice(s))
            }
        };
        let (w, h, format) = frame_layout(shape, matches!(self, Samples::U16(_)), what)?;
        ImageView::new(w, h, format, bytes).map_err(py_error)
    }

    fn ndim(&self) -> usize {
        match self {
            Samples::U8(a) => a.ndim(),
            Samples::U16(a) => a.ndim(),
        }
    }
}

const _: () = assert!(plumbline::image::DEFAULT_MAX_MEGAPIXELS == 100);

/// The thread pool this process's calls run their parallel loops in. rayon's global pool does not
/// survive `fork()` (multiprocessing's default start on Linux): the child inherits the pool's
/// state but none of its threads, and its first parallel loop would wait forever. So every call
/// runs in a pool made by this process, and a forked child makes its own (the parent's, whose
/// threads the child lacks, is left alone, never dropped).
fn pool() -> Option<std::sync::Arc<rayon::ThreadPool>> {
    static POOL: Mutex<Option<(u32, std::sync::Arc<rayon::ThreadPool>)>> = Mutex::new(None);
    let pid = std::process::id();
    let mut held = lock(&POOL);
    if let Some((owner, pool)) = held.as_ref() {
        if *owner == pid {
            return Some(pool.clone());
        }
    }
    let pool = std::sync::Arc::new(rayon::ThreadPoolBuilder::new().build().ok()?);
    if let Some(inherited) = held.replace((pid, pool.clone())) {
        std::mem::forget(inherited);
    }
    Some(pool)
}

/// `f` with the GIL released, its parallel loops in this process's own pool ([`pool`]; where no
/// pool can be made, on the calling thread's default).
fn detached<T: Send>(py: Python<'_>, f: impl FnOnce() -> T + Send) -> T {
    py.detach(move || in_pool(f))
}

/// `f` in this process's own pool ([`pool`]), or on the calling thread where none can be made.
fn in_pool<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    match pool() {
        Some(p) => p.install(f),
        None => f(),
    }
}

/// `f` on the engine behind `m`, locked, with the GIL released and its parallel loops in this
/// process's own pool. The lock is taken before entering the pool, never inside it: a pool thread
/// waiting in a parallel loop may run another queued call, which would wait for the lock its own
/// thread holds.
fn detached_locked<C: Send, T: Send>(
    py: Python<'_>,
    m: &Mutex<C>,
    f: impl FnOnce(&mut C) -> T + Send,
) -> T {
    py.detach(move || {
        let mut held = lock(m);
        let engine: &mut C = &mut held;
        in_pool(move || f(engine))
    })
}

/// Refuses a GPU engine used in another process than the one that opened it (a `fork()` child):
/// the device's driver threads and mappings do not survive the fork, and a call would hang.
fn check_process(opened_in: u32, engine: &str, what: &str) -> PyResult<()> {
    if engine != "cpu" && std::process::id() != opened_in {
        return Err(PyRuntimeError::new_err(format!(
            "{what}: its GPU device ({engine}) was opened in process {opened_in}, before a fork; a \
             GPU device does not survive fork(): open a new {what} in this process, or start the \
             workers with multiprocessing's \"spawn\" or \"forkserver\" (pickling reopens it there)"
        )));
    }
    Ok(())
}

/// Refuses an `out` whose memory overlaps the frame's, however the two arrays were made (numpy's
/// own check sees only views of one base array; two arrays over one `bytearray`, `mmap` or
/// shared-memory buffer pass it). Memory that neither array's numpy allocation owns may be one
/// file's bytes mapped twice (a `numpy.memmap` of a file opened `"r"` beside one opened `"r+"`, a
/// `SharedMemory` segment attached twice): one memory at two addresses, which the addresses alone
/// do not show; there the process's mappings are compared ([`shared_file_bytes`]).
fn check_disjoint(
    frame: (&Bound<'_, PyAny>, &[u8]),
    out: (&Bound<'_, PyAny>, &[u8]),
) -> PyResult<()> {
    let range = |s: &[u8]| {
        let start = s.as_ptr() as usize;
        start..start + s.len()
    };
    let (a, b) = (range(frame.1), range(out.1));
    let shared = if a.start < b.end && b.start < a.end {
        Some(None)
    } else if numpy_owned(frame.0) || numpy_owned(out.0) {
        None
    } else {
        shared_file_bytes(a, b).map(Some)
    };
    match shared {
        None => Ok(()),
        Some(file) => Err(value_error(format!(
            "out: shares memory with the frame{} (a frame cannot be levelled in place: give \
             another array)",
            file.map(|f| format!(" (both map the same bytes of {f})"))
                .unwrap_or_default()
        ))),
    }
}

/// Whether `array`'s memory is a numpy allocation (its own or, through views, a base array's): the
/// process's private memory, which no other address maps.
fn numpy_owned(array: &Bound<'_, PyAny>) -> bool {
    let mut at = array.clone();
    // A view's chain of bases is short; the bound only guards against a cycle.
    for _ in 0..MAX_BASE_CHAIN {
        let owns = at
            .getattr("flags")
            .and_then(|f| f.getattr("owndata"))
            .and_then(|o| o.extract::<bool>())
            .unwrap_or(false);
        if owns || rust_owned(&at) {
            return true;
        }
        match at.getattr("base") {
            Ok(base) if base.hasattr("flags").unwrap_or(false) => at = base,
            _ => return false,
        }
    }
    false
}

/// Whether `obj` is the container of a Rust-owned buffer handed to numpy (rust-numpy's
/// `PySliceContainer`, the base of every array this package returns): heap memory, as private as
/// numpy's own (reading the process's mappings for it cost 1-10 ms a call).
fn rust_owned(obj: &Bound<'_, PyAny>) -> bool {
    obj.getattr("base")
        .ok()
        .filter(|b| !b.is_none())
        .and_then(|b| b.get_type().qualname().ok())
        .is_some_and(|n| n == "PySliceContainer")
}

/// Longest chain of numpy bases [`numpy_owned`] follows.
const MAX_BASE_CHAIN: usize = 64;

/// The file whose same bytes the address ranges `a` and `b` both map, where one does, from the
/// process's mappings (`/proc/self/maps`: each line's addresses, file offset, device and inode);
/// `None` where none does, or where the mappings cannot be read (not Linux).
fn shared_file_bytes(a: std::ops::Range<usize>, b: std::ops::Range<usize>) -> Option<String> {
    let maps = std::fs::read_to_string("/proc/self/maps").ok()?;
    // (device, inode, file bytes, path) of every file mapping under `r`.
    let extents = |r: &std::ops::Range<usize>| -> Vec<(&str, u64, std::ops::Range<u64>, &str)> {
        maps.lines()
            .filter_map(|line| {
                let mut f = line.split_ascii_whitespace();
                let (lo, hi) = f.next()?.split_once('-')?;
                let (lo, hi) = (
                    usize::from_str_radix(lo, 16).ok()?,
                    usize::from_str_radix(hi, 16).ok()?,
                );
                let _perms = f.next()?;
                let offset = u64::from_str_radix(f.next()?, 16).ok()?;
                let device = f.next()?;
                let inode: u64 = f.next()?.parse().ok()?;
                let path = f.next().unwrap_or("");
                let (s, e) = (lo.max(r.start), hi.min(r.end));
                (inode != 0 && s < e).then(|| {
                    let at = offset + (s - lo) as u64;
                    (device, inode, at..at + (e - s) as u64, path)
                })
            })
            .collect()
    };
    let (ea, eb) = (extents(&a), extents(&b));
    ea.iter().find_map(|(dev, inode, bytes, path)| {
        eb.iter()
            .any(|(d, i, o, _)| {
                d == dev && i == inode && bytes.start < o.end && o.start < bytes.end
            })
            .then(|| path.to_string())
    })
}

/// `m` locked, whatever an earlier holder did: a call that panicked (PyO3 raised it as
/// `PanicException`) leaves only buffers that the next call sizes afresh.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The levelling engine, opened once: undistortion and the levelling homography in one pass, on the
/// GPU or the CPU. Calls on one object from several threads take turns (each waits, with the GIL
/// released, for the one before it); threads that level in parallel open one each.
#[pyclass(module = "plumbline", frozen)]
struct Corrector {
    inner: Mutex<plumbline::correct::Corrector>,
    camera: Camera,
    calibration: Calibration,
    /// The arguments it was opened with, for pickling.
    backend_arg: String,
    canvas_arg: String,
    max_megapixels: f64,
    /// The engine's name and why "auto" fell back, fixed when it opened.
    engine: String,
    fallback: Option<String>,
    /// The process that opened it ([`check_process`]).
    opened_in: u32,
}

#[pymethods]
impl Corrector {
    /// Opens the engine for `camera` and `calibration`. `backend`: "gpu", "cpu" or "auto" (the GPU
    /// when a hardware adapter opens, or a software one that WGPU_ADAPTER_NAME names, else the
    /// CPU); `canvas`: "same" (the input's size), "fit" (the whole
    /// levelled frame) or "crop" (the largest rectangle without empty pixels).
    #[new]
    #[pyo3(signature = (camera, calibration, backend = "auto", canvas = "same", max_megapixels = 100.0))]
    fn new(
        py: Python<'_>,
        camera: &Camera,
        calibration: &Calibration,
        backend: &str,
        canvas: &str,
        max_megapixels: f64,
    ) -> PyResult<Self> {
        let choice: BackendChoice = backend.parse().map_err(py_error)?;
        // Any case, as `backend` is taken.
        let shape = match canvas.to_ascii_lowercase().as_str() {
            "same" => Canvas::Same,
            "fit" => Canvas::Fit,
            "crop" => Canvas::Crop,
            other => {
                return Err(value_error(format!(
                    "canvas: must be \"same\", \"fit\" or \"crop\", not {other:?}"
                )))
            }
        };
        let options = CorrectorOptions {
            backend: choice,
            canvas: shape,
            max_pixels: budget_pixels(max_megapixels)?,
            ..CorrectorOptions::default()
        };
        let (cam, r_ic) = (camera.inner, calibration.r_ic);
        let inner = detached(py, || {
            plumbline::correct::Corrector::new(cam, r_ic, options)
        })
        .map_err(py_error)?;
        Ok(Corrector {
            engine: inner.engine_name(),
            fallback: inner.fallback_reason().map(str::to_string),
            inner: Mutex::new(inner),
            camera: camera.clone(),
            calibration: calibration.clone(),
            backend_arg: backend.to_string(),
            canvas_arg: canvas.to_string(),
            max_megapixels,
            opened_in: std::process::id(),
        })
    }

    /// What levels the frames: "cpu" or the GPU adapter's name.
    #[getter]
    fn backend(&self) -> String {
        self.engine.clone()
    }

    /// Why "auto" fell back to the CPU, or None.
    #[getter]
    fn fallback_reason(&self) -> Option<String> {
        self.fallback.clone()
    }

    /// How many frames "auto" levelled on the CPU because the GPU could not hold them (a 16-bit
    /// frame wider than the device's largest texture, turned by the levelling); "gpu" refuses them.
    #[getter]
    fn cpu_frames(&self) -> u64 {
        lock(&self.inner).cpu_frames()
    }

    /// The homography (3, 3) of a reading: undistorted input pixel -> output pixel.
    fn homography<'py>(
        &self,
        py: Python<'py>,
        theta_deg: &Bound<'py, PyAny>,
        phi_deg: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let r = reading(theta_deg, phi_deg)?;
        let (h, _) = detached_locked(py, &self.inner, |c| c.homography(&r)).map_err(py_error)?;
        matrix_array(py, &h)
    }

    /// The levelled frame's (width, height) for a reading (the input's size on the "same" canvas).
    fn output_size(
        &self,
        py: Python<'_>,
        theta_deg: &Bound<'_, PyAny>,
        phi_deg: &Bound<'_, PyAny>,
    ) -> PyResult<(u32, u32)> {
        let r = reading(theta_deg, phi_deg)?;
        let (_, size) = detached_locked(py, &self.inner, |c| c.homography(&r)).map_err(py_error)?;
        Ok(size)
    }

    /// Levels `frame` (uint8 or uint16, (H, W) or (H, W, C), the camera's size) for the reading
    /// (theta_deg, phi_deg). Writes into `out` when given (the result's shape and dtype; returned)
    /// or into a new array.
    #[pyo3(signature = (frame, theta_deg, phi_deg, out = None))]
    fn correct<'py>(
        &self,
        py: Python<'py>,
        frame: &Bound<'py, PyAny>,
        theta_deg: &Bound<'py, PyAny>,
        phi_deg: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        check_process(self.opened_in, &self.engine, "Corrector")?;
        let r = reading(theta_deg, phi_deg)?;
        let input = samples(frame, "frame")?;
        let src = input.view("frame")?;
        let (ow, oh) = detached_locked(py, &self.inner, |c| c.homography(&r))
            .map_err(py_error)?
            .1;
        let mut shape = vec![oh as usize, ow as usize];
        if input.ndim() == 3 {
            shape.push(src.format.channels() as usize);
        }
        let target = match out {
            Some(o) => o.clone(),
            None => match input {
                Samples::U8(_) => PyArrayDyn::<u8>::zeros(py, shape.clone(), false).into_any(),
                Samples::U16(_) => PyArrayDyn::<u16>::zeros(py, shape.clone(), false).into_any(),
            },
        };
        let mut written = samples_mut(&target, frame, "out")?;
        if let SamplesMut::U16(a) = &written {
            check_aligned(a.data().cast_const(), "out")?;
        }
        let c_order = match &written {
            SamplesMut::U8(a) => a.is_c_contiguous(),
            SamplesMut::U16(a) => a.is_c_contiguous(),
        };
        if !c_order {
            return Err(not_contiguous("out"));
        }
        let (dst_shape, dst): (Vec<usize>, &mut [u8]) = match (&input, &mut written) {
            (Samples::U8(_), SamplesMut::U8(a)) => (
                a.shape().to_vec(),
                a.as_slice_mut().map_err(|_| not_contiguous("out"))?,
            ),
            (Samples::U16(_), SamplesMut::U16(a)) => (
                a.shape().to_vec(),
                bytemuck::cast_slice_mut(a.as_slice_mut().map_err(|_| not_contiguous("out"))?),
            ),
            _ => {
                return Err(value_error(format!(
                    "out: must have the frame's dtype ({}), not {}",
                    dtype_name(frame),
                    dtype_name(&target)
                )))
            }
        };
        if dst_shape != shape {
            return Err(value_error(format!(
                "out: has shape {}, the levelled frame needs {}",
                shape_text(&dst_shape),
                shape_text(&shape)
            )));
        }
        check_disjoint((frame, src.data), (&target, dst))?;
        let dst = ImageViewMut::new(ow, oh, src.format, dst).map_err(py_error)?;
        detached_locked(py, &self.inner, |c| c.correct_view(src, &r, dst)).map_err(py_error)?;
        drop(written);
        Ok(target)
    }

    /// Pickling (multiprocessing, Ray): reopened in the receiving process with the same camera,
    /// calibration, backend choice and canvas.
    #[allow(clippy::type_complexity)]
    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(
        Bound<'py, PyAny>,
        (Camera, Calibration, String, String, f64),
    )> {
        Ok((
            py.get_type::<Corrector>().into_any(),
            (
                self.camera.clone(),
                self.calibration.clone(),
                self.backend_arg.clone(),
                self.canvas_arg.clone(),
                self.max_megapixels,
            ),
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "Corrector({}x{}, backend={:?}, canvas={:?})",
            self.camera.inner.width,
            self.camera.inner.height,
            self.engine,
            self.canvas_arg.to_ascii_lowercase()
        )
    }
}

/// Plumb-line detection, opened once (its buffers and GPU kernels reused from frame to frame).
/// Calls from several threads take turns, as `Corrector`'s do.
#[pyclass(module = "plumbline", frozen)]
struct Detector {
    inner: Mutex<plumbline::detect::Detector>,
    camera: Camera,
    min_length: f64,
    backend_arg: String,
    engine: String,
    /// The process that opened it ([`check_process`]).
    opened_in: u32,
}

#[pymethods]
impl Detector {
    /// Opens detection for `camera`: lines shorter than `min_length` pixels are dropped (the paper's
    /// D; `None`: the command line's default for the camera's frame size, 60 px from a shorter
    /// side of 768 px on, less below); `backend` as for `Corrector`.
    #[new]
    #[pyo3(signature = (camera, min_length = None, backend = "auto"))]
    fn new(
        py: Python<'_>,
        camera: &Camera,
        min_length: Option<f64>,
        backend: &str,
    ) -> PyResult<Self> {
        let choice: BackendChoice = backend.parse().map_err(py_error)?;
        let cam = camera.inner;
        let mut options = DetectOptions::for_frame(cam.width, cam.height);
        let min_length = min_length.unwrap_or(options.min_length_px);
        options.min_length_px = min_length;
        let inner = detached(py, || {
            plumbline::detect::Detector::new(cam, options, choice)
        })
        .map_err(py_error)?;
        Ok(Detector {
            engine: inner.engine_name(),
            inner: Mutex::new(inner),
            camera: camera.clone(),
            min_length,
            backend_arg: backend.to_string(),
            opened_in: std::process::id(),
        })
    }

    /// What detects: "cpu" or the GPU adapter's name.
    #[getter]
    fn backend(&self) -> String {
        self.engine.clone()
    }

    /// The plumb lines of `frame` as an (N, 4) float64 array of raw pixel endpoints x1, y1, x2, y2.
    /// With a calibration and a reading (theta_deg, phi_deg), lines are sought about the view's
    /// predicted vertical vanishing point.
    #[pyo3(signature = (frame, calibration = None, reading = None))]
    fn detect<'py>(
        &self,
        py: Python<'py>,
        frame: &Bound<'py, PyAny>,
        calibration: Option<&Calibration>,
        reading: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        check_process(self.opened_in, &self.engine, "Detector")?;
        let predicted = match (calibration, reading) {
            (Some(c), Some(pair)) => Some(
                predicted_vanishing_point(&self.camera.inner, &c.r_ic, &reading_pair(&pair)?)
                    .map_err(py_error)?,
            ),
            (None, None) => None,
            _ => {
                return Err(value_error(
                    "calibration and reading: give both (the predicted vanishing point needs both) or neither",
                ))
            }
        };
        let input = samples(frame, "frame")?;
        let src = input.view("frame")?;
        let lines: Vec<[f64; 4]> = detached_locked(py, &self.inner, |c| {
            c.detect(src, predicted).map(|d| d.plumb_lines())
        })
        .map_err(py_error)?;
        lines_array(py, &lines)
    }

    /// Pickling: reopened in the receiving process with the same camera, length and backend choice.
    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, (Camera, f64, String))> {
        Ok((
            py.get_type::<Detector>().into_any(),
            (
                self.camera.clone(),
                self.min_length,
                self.backend_arg.clone(),
            ),
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "Detector({}x{}, min_length={}, backend={:?})",
            self.camera.inner.width, self.camera.inner.height, self.min_length, self.engine
        )
    }
}

/// The plumb lines of `frame` (see `Detector.detect`), with a detector opened for this call.
#[pyfunction]
#[pyo3(signature = (frame, camera, min_length = None, calibration = None, reading = None, backend = "auto"))]
fn detect<'py>(
    py: Python<'py>,
    frame: &Bound<'py, PyAny>,
    camera: &Camera,
    min_length: Option<f64>,
    calibration: Option<&Calibration>,
    reading: Option<Bound<'py, PyAny>>,
    backend: &str,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let detector = Detector::new(py, camera, min_length, backend)?;
    detector.detect(py, frame, calibration, reading)
}

/// View `i` of a list of views: `(theta_deg, phi_deg, lines)` or `(name, theta_deg, phi_deg,
/// lines)` (as `read_observations` gives them), a tuple or a list (views loaded from JSON are
/// lists), `lines` an (N, 4) array-like of raw pixel endpoints; errors name the view (by its name
/// where it has one).
fn observation(i: usize, view: &Bound<'_, PyAny>) -> PyResult<ImageObservation> {
    let parts: Vec<Bound<'_, PyAny>> = view
        .extract()
        .ok()
        .filter(|p: &Vec<Bound<'_, PyAny>>| p.len() == 3 || p.len() == 4)
        .ok_or_else(|| {
            PyTypeError::new_err(format!(
                "views[{i}]: expected (theta_deg, phi_deg, lines) or (name, theta_deg, phi_deg, \
                 lines), got {}",
                view.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_else(|_| "?".into())
            ))
        })?;
    let (name, rest) = match parts.len() {
        4 => {
            let name: String = parts[0].extract().map_err(|_| {
                PyTypeError::new_err(format!("views[{i}]: the name must be a string"))
            })?;
            if name.trim().is_empty() {
                return Err(value_error(format!("views[{i}]: the name is empty")));
            }
            (name, &parts[1..])
        }
        _ => (format!("view {i}"), &parts[..]),
    };
    let reading = named_reading(&rest[0], &rest[1], &format!("{name}: "))?;
    let lines = float_matrix(&rest[2], &format!("{name}: lines"), None, 4)?;
    let shape = lines.shape();
    let a = lines.as_array();
    let lines: Vec<[f64; 4]> = (0..shape[0])
        .map(|r| [a[[r, 0]], a[[r, 1]], a[[r, 2]], a[[r, 3]]])
        .collect();
    Ok(ImageObservation {
        name,
        reading,
        lines,
    })
}

/// A view as `read_observations` gives it: (name, theta_deg, phi_deg, lines).
type NamedView<'py> = (String, f64, f64, Bound<'py, PyArray2<f64>>);

/// Reads an observations file (what `plumbline detect` writes, and `plumbline calibrate` reads)
/// as a list of views `(name, theta_deg, phi_deg, lines)`, `lines` an (N, 4) float64 array of raw
/// pixel endpoints: `calibrate(camera, read_observations(path))` fits what `plumbline calibrate
/// --observations path` fits. A view without a reading (`detect` without `--readings`) is refused
/// naming it, as the command-line tool refuses it.
#[pyfunction]
fn read_observations<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Vec<NamedView<'py>>> {
    let images = detached(py, || plumbline::io::read_observations(&path)).map_err(py_error)?;
    images
        .into_iter()
        .map(|o| {
            let lines = lines_array(py, &o.lines)?;
            Ok((o.name, o.reading.theta_deg, o.reading.phi_deg, lines))
        })
        .collect()
}

/// Writes views (as `calibrate` takes them; a view without a name is named `view i`) as an
/// observations file, atomically: the file `plumbline calibrate --observations` reads. Views named
/// twice are refused, as the file's reader refuses them.
#[pyfunction]
fn write_observations(py: Python<'_>, path: PathBuf, views: Vec<Bound<'_, PyAny>>) -> PyResult<()> {
    let images = views
        .iter()
        .enumerate()
        .map(|(i, view)| observation(i, view))
        .collect::<PyResult<Vec<_>>>()?;
    detached(py, || plumbline::io::write_observations(&path, &images)).map_err(py_error)
}

/// Fits R_ic from views, each `(theta_deg, phi_deg, lines)` or `(name, theta_deg, phi_deg,
/// lines)` (as `read_observations` gives them) with `lines` an (N, 4) array of raw pixel endpoints
/// of plumb lines (as `detect` returns). `robust` (the default, as the command-line tool's)
/// rejects lines that are not plumb; False uses every line as given.
#[pyfunction]
#[pyo3(signature = (camera, views, robust = true))]
fn calibrate(
    py: Python<'_>,
    camera: &Camera,
    views: Vec<Bound<'_, PyAny>>,
    robust: bool,
) -> PyResult<Calibration> {
    let images = views
        .iter()
        .enumerate()
        .map(|(i, view)| observation(i, view))
        .collect::<PyResult<Vec<_>>>()?;
    let cam = camera.inner;
    let fitted = detached(py, || {
        let options = SolverOptions {
            robust,
            ..SolverOptions::default()
        };
        plumbline::solve::calibrate(&cam, &images, &options)
    })
    .map_err(py_error)?;
    Ok(Calibration {
        r_ic: fitted.r_ic,
        covariance_rad2: Some(fitted.covariance_rad2),
        sigma_px: Some(fitted.sigma_px),
        lines_used: Some(fitted.lines_used),
        document: plumbline::io::calibration_to_json(&fitted, &images),
    })
}

/// A decoded frame as a numpy array: (H, W) for gray, else (H, W, C); uint8 or uint16.
fn image_array<'py>(py: Python<'py>, img: Image) -> PyResult<Bound<'py, PyAny>> {
    let (w, h, c) = (
        img.width as usize,
        img.height as usize,
        img.format.channels() as usize,
    );
    let shape: Vec<usize> = if c == 1 { vec![h, w] } else { vec![h, w, c] };
    let shaped = |e: numpy::ndarray::ShapeError| value_error(e.to_string());
    if img.format.bytes_per_channel() == 1 {
        // The decoded buffer becomes the array's memory: no copy.
        let a = numpy::ndarray::Array::from_shape_vec(shape, img.data).map_err(shaped)?;
        Ok(a.into_pyarray(py).into_any())
    } else {
        check_endian()?;
        let samples: Vec<u16> = bytemuck::pod_collect_to_vec(&img.data);
        let a = numpy::ndarray::Array::from_shape_vec(shape, samples).map_err(shaped)?;
        Ok(a.into_pyarray(py).into_any())
    }
}

/// Reads an image file (PNG, JPEG, TIFF, PNM; the format sniffed from its content) as a numpy array,
/// keeping its pixel type; damaged or truncated files are refused, never padded. `max_megapixels`
/// bounds what a header may claim before anything is allocated.
#[pyfunction]
// The default written out, so that help() and inspect show it (a path shows as `...`); it is the
// library's, as the assertion below keeps it.
#[pyo3(signature = (path, max_megapixels = 100.0))]
fn read_image<'py>(
    py: Python<'py>,
    path: PathBuf,
    max_megapixels: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let options = plumbline::image::ReadOptions {
        max_pixels: budget_pixels(max_megapixels)?,
        ..plumbline::image::ReadOptions::default()
    };
    let img =
        detached(py, || plumbline::image::read_image_with(&path, &options)).map_err(py_error)?;
    image_array(py, img)
}

/// Writes a frame to `path` in the format its extension names (.png, .jpg, .tif, .pgm, .ppm, .pnm,
/// .pam), whole or not at all (a temporary renamed into place), refusing a pixel type the format
/// cannot hold. With `metadata_from` (the input file the frame came from), the output carries that
/// file's ICC profile and EXIF block where its format holds them, the EXIF made true of the frame
/// (its size, no thumbnail) and, where `upright` (a levelled frame is upright as stored), its
/// orientation written as 1; `path` may not be that file.
#[pyfunction]
#[pyo3(signature = (path, frame, metadata_from = None, upright = true))]
fn write_image(
    py: Python<'_>,
    path: PathBuf,
    frame: &Bound<'_, PyAny>,
    metadata_from: Option<PathBuf>,
    upright: bool,
) -> PyResult<()> {
    let input = samples(frame, "frame")?;
    let view = input.view("frame")?;
    detached(py, || {
        let metadata = match &metadata_from {
            Some(from) => {
                plumbline::io::check_outputs(&[from.as_path()], &[path.as_path()])?;
                plumbline::image::Metadata {
                    upright,
                    ..plumbline::image::read_metadata(from)?
                }
            }
            None => plumbline::image::Metadata::default(),
        };
        plumbline::image::write_image_with(&view.to_image(), &path, &metadata)
    })
    .map_err(py_error)
}

/// The entries of the folder `folder` that a batch (`plumbline correct --input`) takes as frames, in
/// its order: files with an image extension (`IMAGE_EXTENSIONS`) and entries of image formats
/// plumbline does not read (which a batch names as failed where they have a reading), hidden names
/// left out, in natural order (`frame2` before `frame10`).
#[pyfunction]
fn batch_entries(py: Python<'_>, folder: PathBuf) -> PyResult<Vec<PathBuf>> {
    detached(py, || plumbline::correct::image_entries(&folder)).map_err(py_error)
}

/// Reads a readings CSV keyed by image (`image,theta,phi`; decimal degrees or DMS, as the
/// command-line tool reads it) as a list of `(image file name, theta_deg, phi_deg)`.
#[pyfunction]
fn read_readings(path: PathBuf) -> PyResult<Vec<(String, f64, f64)>> {
    let rows = plumbline::io::read_readings(&path, &plumbline::io::ReadingsOptions::default())
        .map_err(py_error)?;
    Ok(rows
        .into_iter()
        .map(|r| (r.image, r.reading.theta_deg, r.reading.phi_deg))
        .collect())
}

#[pymodule]
fn _plumbline(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // At import, before any adapter is opened: Mesa's stray `error:` lines on stderr.
    plumbline::backend::quiet_device_select();
    m.add_function(wrap_pyfunction!(read_readings, m)?)?;
    m.add_function(wrap_pyfunction!(read_observations, m)?)?;
    m.add_function(wrap_pyfunction!(write_observations, m)?)?;
    m.add_function(wrap_pyfunction!(batch_entries, m)?)?;
    m.add(
        "IMAGE_EXTENSIONS",
        plumbline::correct::IMAGE_EXTENSIONS.to_vec(),
    )?;
    m.add_function(wrap_pyfunction!(read_image, m)?)?;
    m.add_function(wrap_pyfunction!(write_image, m)?)?;
    m.add_class::<Camera>()?;
    m.add_class::<Calibration>()?;
    m.add_class::<Corrector>()?;
    m.add_class::<Detector>()?;
    m.add_function(wrap_pyfunction!(detect, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
