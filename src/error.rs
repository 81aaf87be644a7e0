//! The library's one error type.
//!
//! Every fallible function of the crate returns [`Result<T>`]. Each variant renders as a single line
//! that names the file, field, reading or image at fault, so the command-line tool can print it as is.

use std::path::PathBuf;

/// Everything that can go wrong in plumbline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file involved.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },

    /// An I/O error with no file attached (e.g. standard streams).
    #[error(transparent)]
    RawIo(#[from] std::io::Error),

    /// A file's content is malformed: bad JSON/CSV syntax, a missing key, a wrong type.
    #[error("{path}: {message}")]
    Parse {
        /// The file at fault (or a pseudo-name such as `<string>`).
        path: PathBuf,
        /// What is wrong, naming the line, key or field.
        message: String,
    },

    /// A value is well formed but not acceptable (a negative focal length, NaN, out of domain).
    #[error("{context}: {message}")]
    Invalid {
        /// Where the value came from: a file and field, an image name, a reading.
        context: String,
        /// Why it is rejected.
        message: String,
    },

    /// A setting of an options struct is out of range. `field` is the struct field's name (stable, for
    /// callers that map it to their own vocabulary, as the command-line tool maps it to a flag); the
    /// message speaks of the value ("minimum line length must be > 0, got -5").
    #[error("{message}")]
    Setting {
        /// The options field at fault, e.g. `min_length_px`.
        field: &'static str,
        /// What is wrong, naming the quantity and the value.
        message: String,
    },

    /// An angle text that is neither decimal degrees nor degrees-minutes-seconds.
    #[error("reading {text:?}: {message}")]
    Angle {
        /// The text as given.
        text: String,
        /// Why it does not parse.
        message: String,
    },

    /// An inclinometer reading outside the domain of eqs. (2)-(6): `sin^2(phi) <= cos^2(theta)`.
    #[error(
        "inclinometer reading theta={theta_deg}°, phi={phi_deg}° is outside the sensor's domain \
         (needs sin²(phi) <= cos²(theta) and |theta| < 90°)"
    )]
    ReadingDomain {
        /// X_i-axis reading in degrees.
        theta_deg: f64,
        /// Y_i-axis reading in degrees.
        phi_deg: f64,
    },

    /// The data cannot determine the answer; the message says what to capture instead.
    #[error("degenerate input: {0}")]
    Degenerate(String),

    /// No GPU adapter could be opened.
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),

    /// The GPU device could not be created.
    #[cfg(feature = "gpu")]
    #[error("GPU device: {0}")]
    RequestDevice(#[from] wgpu::RequestDeviceError),

    /// Waiting for the GPU failed.
    #[cfg(feature = "gpu")]
    #[error("GPU wait: {0}")]
    Poll(#[from] wgpu::PollError),

    /// A GPU validation, memory or internal error caught in an error scope.
    #[error("GPU: {0}")]
    Gpu(String),

    /// An image codec error without a file attached.
    #[error("image: {0}")]
    Image(#[from] image::ImageError),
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

    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
