//! The observations file (plumb-line endpoints, raw pixels):
//! `{"images": [{"name", "theta_deg", "phi_deg", "lines": [[x1, y1, x2, y2], ...]}, ...]}`.
//!
//! `theta_deg` / `phi_deg` may also be strings in decimal or degrees-minutes-seconds form.

use std::path::Path;

use serde_json::json;

use super::json::{parse_json, Node};
use super::{json_text, read_text, write_atomic};
use crate::error::{Error, Result};
use crate::geometry::Reading;
use crate::solve::ImageObservation;

/// Parses observations from JSON text; `file` names it in errors.
pub fn observations_from_str(text: &str, file: &Path) -> Result<Vec<ImageObservation>> {
    let value = parse_json(text, file)?;
    let root = Node::root(&value, file);
    let mut out: Vec<ImageObservation> = Vec::new();
    for img in root.field("images")?.items()? {
        let name = img.field("name")?.str()?.to_string();
        if name.trim().is_empty() {
            // Every message about the view names it.
            return Err(img
                .field("name")?
                .error("is empty; name each view (its image's file name)"));
        }
        if let Some(why) = named_before(&out, &name) {
            return Err(img.field("name")?.error(why));
        }
        for key in ["theta_deg", "phi_deg"] {
            let field = img.field(key)?;
            if field.value.is_null() {
                // What `detect` writes without --readings: the lines are there, the reading not.
                return Err(field.error(format!(
                    "view {name:?} has no reading (null, as `detect` writes it without \
                     --readings): run detect with --readings CSV, or fill in each view's reading"
                )));
            }
        }
        let theta = img.field("theta_deg")?.angle_deg()?;
        let phi = img.field("phi_deg")?.angle_deg()?;
        let reading = Reading::new(theta, phi)
            .map_err(|e| Error::parse(file, format!("image {name:?}: {e}")))?;
        let mut lines = Vec::new();
        for line in img.field("lines")?.items()? {
            lines.push(line.numbers::<4>("[x1, y1, x2, y2]")?);
        }
        out.push(ImageObservation {
            name,
            reading,
            lines,
        });
    }
    Ok(out)
}

/// Why a view named `name` cannot follow the views `earlier` (one of them has its name), if it
/// cannot: one view given twice (perhaps with two readings) would count its lines twice.
fn named_before(earlier: &[ImageObservation], name: &str) -> Option<String> {
    let k = earlier.iter().position(|o| o.name == name)?;
    Some(format!(
        "{name:?} is also images[{k}]'s name; each view appears once"
    ))
}

/// Reads an observations file.
pub fn read_observations(path: &Path) -> Result<Vec<ImageObservation>> {
    observations_from_str(&read_text(path)?, path)
}

/// Observations as the contract's JSON.
pub fn observations_to_json(images: &[ImageObservation]) -> serde_json::Value {
    json!({
        "images": images.iter().map(|img| json!({
            "name": img.name,
            "theta_deg": img.reading.theta_deg,
            "phi_deg": img.reading.phi_deg,
            "lines": img.lines,
        })).collect::<Vec<_>>()
    })
}

/// Writes an observations file atomically. Views whose name is blank or given twice are refused
/// (naming the path and both views), as the file's reader would refuse the file: nothing is
/// written then.
pub fn write_observations(path: &Path, images: &[ImageObservation]) -> Result<()> {
    for (i, img) in images.iter().enumerate() {
        let context = || format!("{}: images[{i}]", path.display());
        if img.name.trim().is_empty() {
            return Err(Error::invalid(
                context(),
                "the view's name is empty; name each view (its image's file name)",
            ));
        }
        if let Some(why) = named_before(&images[..i], &img.name) {
            return Err(Error::invalid(context(), why));
        }
    }
    write_atomic(path, &json_text(&observations_to_json(images)))
}
