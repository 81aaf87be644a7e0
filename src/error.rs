//! The library's one error type.
//!
//! Every fallible function of the crate returns [`Result<T>`]. Each variant renders as a single line
//! that names the file, field, reading or image at fault, so the command-line tool can print it as is:
//! line breaks inside a message (a multi-line GPU validation report, a path with a newline in it) are
//! folded into the line.
//!
//! A variant whose message already holds the text of the error beneath it (the operating system's, the
//! image codec's, wgpu's) does not also report that error as its [`std::error::Error::source`]: a
//! caller printing the whole chain (`anyhow`'s `{:#}`) would print that text twice. The operating
//! system's error stays reachable through [`Error::io_error`].

use std::borrow::Cow;
use std::path::{Path, PathBuf};

/// Everything that can go wrong in plumbline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {}", one_line_path(.path), one_line(.error))]
    Io {
        /// The file involved.
        path: PathBuf,
        /// What the operating system said (part of the message, so not the error's `source`; see
        /// [`Error::io_error`]).
        error: std::io::Error,
    },

    /// An I/O error with no file attached (e.g. standard streams).
    #[error(transparent)]
    RawIo(#[from] std::io::Error),

    /// A file's content is malformed: bad JSON/CSV syntax, a missing key, a wrong type.
    #[error("{}: {}", one_line_path(.path), one_line(.message))]
    Parse {
        /// The file at fault (or a pseudo-name such as `<string>`).
        path: PathBuf,
        /// What is wrong, naming the line, key or field.
        message: String,
    },

    /// A value is well formed but not acceptable (a negative focal length, NaN, out of domain).
    #[error("{}: {}", one_line(.context), one_line(.message))]
    Invalid {
        /// Where the value came from: a file and field, an image name, a reading.
        context: String,
        /// Why it is rejected.
        message: String,
    },

    /// A setting of an options struct is out of range. `field` is the struct field's name (stable, for
    /// callers that map it to their own vocabulary, as the command-line tool maps it to a flag); the
    /// message speaks of the value ("minimum line length must be > 0, got -5").
    #[error("{}", one_line(.message))]
    Setting {
        /// The options field at fault, e.g. `min_length_px`.
        field: &'static str,
        /// What is wrong, naming the quantity and the value.
        message: String,
    },

    /// An angle text that is neither decimal degrees nor degrees-minutes-seconds.
    #[error("reading {text:?}: {}", one_line(.message))]
    Angle {
        /// The text as given.
        text: String,
        /// Why it does not parse.
        message: String,
    },

    /// An inclinometer reading outside the domain of eqs. (2)-(6): `|theta| < 90°`, `|phi| <= 90°`,
    /// `sin^2(phi) <= cos^2(theta)`.
    #[error(
        "inclinometer reading theta={}°, phi={}° is outside the sensor's domain \
         (needs |theta| < 90°, |phi| <= 90° and sin²(phi) <= cos²(theta))",
        shown(*theta_deg),
        shown(*phi_deg)
    )]
    ReadingDomain {
        /// X_i-axis reading in degrees.
        theta_deg: f64,
        /// Y_i-axis reading in degrees.
        phi_deg: f64,
    },

    /// The data cannot determine the answer; the message says what to capture instead.
    #[error("degenerate input: {}", one_line(.0))]
    Degenerate(String),

    /// No GPU adapter could be opened.
    #[error("no GPU adapter: {}", one_line(.0))]
    NoAdapter(String),

    /// The GPU device could not be created (wgpu's text is the message, not the `source`).
    #[cfg(feature = "gpu")]
    #[error("GPU device: {}", one_line(.0))]
    RequestDevice(wgpu::RequestDeviceError),

    /// Waiting for the GPU failed (wgpu's text is the message, not the `source`).
    #[cfg(feature = "gpu")]
    #[error("GPU wait: {}", one_line(.0))]
    Poll(wgpu::PollError),

    /// A GPU validation, memory or internal error caught in an error scope.
    #[error("GPU: {}", one_line(.0))]
    Gpu(String),

    /// A frame the device cannot hold even one output row of (its binding size and largest texture
    /// side); the CPU twin levels it, and [`crate::BackendChoice::Auto`] hands it there itself.
    #[error("GPU: {}", one_line(.0))]
    DeviceLimit(String),

    /// An image codec error without a file attached (the codec's text is the message, not the
    /// `source`).
    #[error("image: {}", one_line(.0))]
    Image(image::ImageError),
}

#[cfg(feature = "gpu")]
impl From<wgpu::RequestDeviceError> for Error {
    fn from(e: wgpu::RequestDeviceError) -> Self {
        Error::RequestDevice(e)
    }
}

#[cfg(feature = "gpu")]
impl From<wgpu::PollError> for Error {
    fn from(e: wgpu::PollError) -> Self {
        Error::Poll(e)
    }
}

impl From<image::ImageError> for Error {
    fn from(e: image::ImageError) -> Self {
        Error::Image(e)
    }
}

/// `text` on one line: its lines trimmed, blank ones dropped, the rest joined by `"; "` (by `" "`
/// after a line ending in `:`), so that a multi-line report from another library stays readable.
fn one_line(text: &impl std::fmt::Display) -> String {
    let text = text.to_string();
    if !text.contains(['\n', '\r']) {
        return text;
    }
    let mut out = String::with_capacity(text.len());
    for line in text
        .split(['\n', '\r'])
        .map(str::trim)
        .filter(|l| !l.is_empty())
    {
        if !out.is_empty() {
            out.push_str(if out.ends_with(':') { " " } else { "; " });
        }
        out.push_str(line);
    }
    out
}

/// A path on one line: control characters (a newline in a file name) written as escapes.
fn one_line_path(path: &Path) -> Cow<'_, str> {
    let text = path.to_string_lossy();
    if !text.chars().any(char::is_control) {
        return text;
    }
    Cow::Owned(
        text.chars()
            .map(|c| {
                if c.is_control() {
                    c.escape_default().collect()
                } else {
                    c.to_string()
                }
            })
            .collect(),
    )
}

/// The crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(context: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            context: context.into(),
            message: message.into(),
        }
    }

    /// Shorthand for [`Error::Setting`].
    pub fn setting(field: &'static str, message: impl Into<String>) -> Self {
        Error::Setting {
            field,
            message: message.into(),
        }
    }

    /// Shorthand for [`Error::Parse`].
    pub fn parse(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Parse {
            path: path.into(),
            message: message.into(),
        }
    }

    /// The operating system's error behind an [`Error::Io`] or [`Error::RawIo`].
    pub fn io_error(&self) -> Option<&std::io::Error> {
        match self {
            Error::Io { error, .. } => Some(error),
            Error::RawIo(e) => Some(e),
            _ => None,
        }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            error,
        }
    }
}

/// A number from a user's file as an error shows it: as written where that is short, in
/// scientific notation beyond `1e15` in size (`1e308` printed in full is 309 digits, which turned a
/// one-line error into a screenful).
pub fn shown(v: f64) -> String {
    // Small ones too: `1e-300` printed in full is 300 digits after the point.
    if v.is_finite() && (v.abs() >= 1e15 || (v != 0.0 && v.abs() < 1e-6)) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// The most characters of a user's text that an error quotes ([`quoted`]).
pub const QUOTED_MAX_CHARS: usize = 60;

/// A user's text as an error quotes it: in quotes with escapes (`{:?}`), cut after
/// [`QUOTED_MAX_CHARS`] characters with a count of the rest (a 1 MB line of a file, or a file of
/// zero bytes read as one line, made an error line of megabytes).
pub fn quoted(text: &str) -> String {
    let n = text.chars().count();
    if n <= QUOTED_MAX_CHARS {
        return format!("{text:?}");
    }
    let head: String = text.chars().take(QUOTED_MAX_CHARS).collect();
    format!("{head:?}... ({} more characters)", n - QUOTED_MAX_CHARS)
}
