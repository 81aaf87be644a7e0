//! Files in and out: camera, observations and calibration JSON, readings CSV (by image name or by
//! time), atomic writes.
//!
//! Formats follow the project contract (README, "Files"). Unknown keys are ignored; a missing or
//! malformed required key is an error naming the file and the key's path (`images[2].lines[0]`).
//! Every output is written to a temporary file created exclusively beside its target and renamed
//! into place, so it is whole or absent; no output may be, hold or lie inside an input (see `safe`:
//! [`check_outputs`], [`write_atomic`], [`write_atomic_all`]).

mod calibration;
mod camera;
mod homography;
pub(crate) mod json;
mod observations;
mod readings;
mod safe;

use std::path::Path;

pub use calibration::{
    calibration_from_str, calibration_to_json, read_calibration, write_calibration,
    StoredCalibration, ROTATION_TOLERANCE,
};
pub use camera::{camera_from_str, camera_to_json, read_camera, write_camera};
pub use homography::{homography_from_str, homography_json, read_homography, write_homography};
pub use observations::{
    observations_from_str, observations_to_json, read_observations, write_observations,
};
pub use readings::{
    frame_time, image_key, parse_readings, read_readings, read_readings_file, readings_from_str,
    ReadingRow, ReadingSource, Readings, ReadingsOptions, TimedReadings, TimedRow,
    SLERP_MIN_ANGLE_RAD, TIME_TOLERANCE_S,
};
#[cfg(feature = "app")]
pub(crate) use safe::is_temporary;
pub(crate) use safe::resolve;
pub use safe::{
    check_output_kinds, check_outputs, file_id, remove_pending_temporaries, stage_atomic,
    stage_atomic_parts, write_atomic, write_atomic_all, write_atomic_contents, write_atomic_parts,
    Contents, FileId, Runs, Staged, Temporary, TEMP_MARKER,
};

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

/// What a file is, for messages: "a regular file", "a folder", "a FIFO", "a socket", "a block device",
/// "a character device" or "a special file".
pub fn file_kind(meta: &std::fs::Metadata) -> &'static str {
    let t = meta.file_type();
    if t.is_file() {
        return "a regular file";
    }
    if t.is_dir() {
        return "a folder";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO";
        } else if t.is_socket() {
            return "a socket";
        } else if t.is_block_device() {
            return "a block device";
        } else if t.is_char_device() {
            return "a character device";
        }
    }
    "a special file"
}

/// Reads a UTF-8 text file, naming it in every error. Only regular files (or symlinks to them) are
/// read: a FIFO, a device or a folder is refused before it is opened, so no read ever blocks.
pub fn read_text(path: &Path) -> Result<String> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    // I/O errors (the file cannot be read as text at all), not a content's.
    if meta.is_dir() {
        return Err(Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::IsADirectory,
                "is a directory, expected a file",
            ),
        ));
    }
    if !meta.is_file() {
        return Err(Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("is not a regular file ({})", file_kind(&meta)),
            ),
        ));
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
    if bytes.starts_with(&[0x1f, 0x8b]) {
        // OpenCV reads `.yml.gz` itself; plumbline reads text.
        return Err(Error::parse(
            path,
            "is gzip-compressed: decompress it first (`gunzip -k FILE`)",
        ));
    }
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

/// Pretty JSON text with a trailing newline.
pub fn json_text(value: &serde_json::Value) -> Vec<u8> {
    let mut text = serde_json::to_string_pretty(value).unwrap_or_else(|_| "{}".into());
    text.push('\n');
    text.into_bytes()
}
