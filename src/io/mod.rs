//! Files in and out: camera, observations and calibration JSON, readings CSV, atomic writes.
//!
//! Formats follow the project contract (README, "Files"). Unknown keys are ignored; a missing or
//! malformed required key is an error naming the file and the key's path (`images[2].lines[0]`).
//! Every output is written to a temporary file beside its target and renamed into place, so it is
//! whole or absent.

mod calibration;
mod camera;
mod homography;
pub(crate) mod json;
mod observations;
mod readings;

use std::io::Write;
use std::path::{Path, PathBuf};

pub use calibration::{
    calibration_from_str, calibration_to_json, read_calibration, write_calibration,
    StoredCalibration,
};
pub use camera::{camera_from_str, camera_to_json, read_camera, write_camera};
pub use homography::{homography_from_str, read_homography, write_homography};
pub use observations::{
    observations_from_str, observations_to_json, read_observations, write_observations,
};
pub use readings::{image_key, read_readings, readings_from_str, ReadingRow, ReadingsOptions};

use crate::error::{Error, Result};

/// Largest text input accepted (JSON or CSV), bytes: larger files are refused, not loaded.
pub const MAX_TEXT_FILE_BYTES: u64 = 1 << 30;

/// A path's file name as text ("" when it has none).
pub fn file_name_of(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// A path's file name without its extension ("" when it has none).
pub fn file_stem_of(path: &Path) -> String {
    path.file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Reads a UTF-8 text file, naming it in every error.
pub fn read_text(path: &Path) -> Result<String> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if meta.is_dir() {
        return Err(Error::parse(path, "is a directory, expected a file"));
    }
    if meta.len() > MAX_TEXT_FILE_BYTES {
        return Err(Error::parse(
            path,
            format!(
                "is {} bytes, more than the {MAX_TEXT_FILE_BYTES} accepted",
                meta.len()
            ),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    String::from_utf8(bytes).map_err(|e| {
        Error::parse(
            path,
            format!(
                "is not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// Writes `bytes` to `path` atomically (temporary file in the same folder, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::NotFound,
                format!("output folder {} does not exist", dir.display()),
            ),
        ));
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// Refuses to write `output` over any of `inputs` (the contract: an input is never overwritten).
pub fn ensure_not_input(output: &Path, inputs: &[&Path]) -> Result<()> {
    let out = std::fs::canonicalize(output).ok();
    for input in inputs {
        let same = match (&out, std::fs::canonicalize(input).ok()) {
            (Some(a), Some(b)) => *a == b,
            _ => output == *input,
        };
        if same {
            return Err(Error::invalid(
                output.display().to_string(),
                "output would overwrite an input file",
            ));
        }
    }
    Ok(())
}

/// Pretty JSON text with a trailing newline.
pub fn json_text(value: &serde_json::Value) -> Vec<u8> {
    let mut text = serde_json::to_string_pretty(value).unwrap_or_else(|_| "{}".into());
    text.push('\n');
    text.into_bytes()
}
