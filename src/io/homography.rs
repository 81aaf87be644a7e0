//! The homography file: `{"H": [[h11, h12, h13], [h21, h22, h23], [h31, h32, h33]]}`, mapping an input
//! pixel to an output pixel (for `correct`, the undistorted input pixel).

use std::path::Path;

use nalgebra::Matrix3;
use serde_json::json;

use super::json::{matrix_json, parse_json, Node};
use super::{json_text, read_text, write_atomic};
use crate::error::Result;

/// Parses a homography from JSON text; `file` names it in errors.
pub fn homography_from_str(text: &str, file: &Path) -> Result<Matrix3<f64>> {
    let value = parse_json(text, file)?;
    Node::root(&value, file).field("H")?.matrix3()
}

/// Reads a homography file.
pub fn read_homography(path: &Path) -> Result<Matrix3<f64>> {
    homography_from_str(&read_text(path)?, path)
}

/// A homography file's bytes (for writing it together with its frame).
pub fn homography_json(h: &Matrix3<f64>) -> Vec<u8> {
    json_text(&json!({ "H": matrix_json(h) }))
}

/// Writes a homography file atomically.
pub fn write_homography(path: &Path, h: &Matrix3<f64>) -> Result<()> {
    write_atomic(path, &homography_json(h))
}
