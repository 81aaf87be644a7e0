//! The images a ROS `sensor_msgs/CameraInfo` message describes, where they are not the whole
//! sensor at full resolution: its `binning_x`, `binning_y` and `roi` fields.
//!
//! A `CameraInfo` holds the calibration of the full sensor (`width`, `height`, `K`, `D`) and says
//! which part of it the published images show: the region of interest `roi` (`x_offset`,
//! `y_offset`, `width`, `height`; all 0 is the whole sensor) read out and then binned by
//! `binning_x` x `binning_y` (0 or 1: no binning). A camera file describes the images plumbline
//! is given, so the import makes the published images' camera: full-resolution pixel `u` is
//! published pixel `(u - x_offset + 1/2) / binning_x - 1/2` (a binned pixel averages `binning_x`
//! sensor pixels and sits at their centre), so `fx / binning_x` and `cx' = (cx - x_offset + 1/2) /
//! binning_x - 1/2`, and the image `roi.width / binning_x` wide. ROS's `image_geometry` takes
//! `cx' = (cx - x_offset) / binning_x`, which differs by `(binning_x - 1) / (2 binning_x)` px
//! (a quarter pixel at 2x2). The distortion lives in normalised coordinates and is unchanged.
//! Files written by `camera_calibration_parsers` hold none of these fields: they describe the
//! calibrated images as they are; where a ROS file (YAML or JSON) holds them, they are read.

use std::path::Path;

use nalgebra::Matrix3;

use super::yaml;
use crate::error::{Error, Result};
use crate::io::json::Node;

/// The part of the sensor a `CameraInfo` message's images show, where it is not all of it at full
/// resolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Published {
    /// The region of interest's left column and top row on the full-resolution sensor.
    pub(super) offset: (u32, u32),
    /// The region's width and height in sensor pixels (0: to the sensor's edge).
    pub(super) size: (u32, u32),
    /// The binning along x and y (1: none).
    pub(super) binning: (u32, u32),
}

/// The message's `binning_x`, `binning_y` and `roi`, or `None` where they are absent or say the
/// whole sensor at full resolution; `top` reads the whole number of a top-level key and `roi` one
/// of the `roi` mapping, 0 where it is absent, in whichever syntax the file is written.
fn published_part(
    top: impl Fn(&str) -> Result<u32>,
    roi: impl Fn(&str) -> Result<u32>,
) -> Result<Option<Published>> {
    let binning = (top("binning_x")?.max(1), top("binning_y")?.max(1));
    let offset = (roi("x_offset")?, roi("y_offset")?);
    let size = (roi("width")?, roi("height")?);
    Ok(
        (binning != (1, 1) || offset != (0, 0) || size != (0, 0)).then_some(Published {
            offset,
            size,
            binning,
        }),
    )
}

/// [`published_part`] of a YAML file's top-level mapping.
pub(super) fn published_in_yaml(top: &yaml::Mapping<'_>, file: &Path) -> Result<Option<Published>> {
    let roi = top.get("roi").map(|e| e.mapping(file)).transpose()?;
    let whole = |m: Option<&yaml::Mapping<'_>>, key: &str| {
        m.and_then(|m| m.get(key)).map_or(Ok(0), |e| e.whole(file))
    };
    published_part(|key| whole(Some(top), key), |key| whole(roi.as_ref(), key))
}

/// [`published_part`] of a JSON file's top-level object.
pub(super) fn published_in_json(root: &Node<'_>) -> Result<Option<Published>> {
    let roi = root.opt_field("roi")?;
    let whole = |n: Option<&Node<'_>>, key: &str| match n {
        Some(n) => n.opt_field(key)?.map_or(Ok(0), |f| f.u32()),
        None => Ok(0),
    };
    published_part(|key| whole(Some(root), key), |key| whole(roi.as_ref(), key))
}

/// The published images' size and camera matrix for a full-resolution `full` x `k`, with a note
/// for the report, or why the fields do not fit the sensor.
pub(super) fn published_camera(
    full: (u32, u32),
    k: &Matrix3<f64>,
    p: Published,
    file: &Path,
) -> Result<((u32, u32), Matrix3<f64>, String)> {
    let axis = |name: &str, offset: u32, size: u32, sensor: u32| -> Result<u32> {
        let size = if size == 0 {
            sensor.saturating_sub(offset)
        } else {
            size
        };
        if size == 0 || u64::from(offset) + u64::from(size) > u64::from(sensor) {
            return Err(Error::parse(
                file,
                format!(
                    "key `roi`: {name} offset {offset} + size {size} does not fit the calibrated \
                     {sensor} pixels"
                ),
            ));
        }
        Ok(size)
    };
    let roi = (
        axis("x", p.offset.0, p.size.0, full.0)?,
        axis("y", p.offset.1, p.size.1, full.1)?,
    );
    let size = (roi.0 / p.binning.0, roi.1 / p.binning.1);
    if size.0 == 0 || size.1 == 0 {
        return Err(Error::parse(
            file,
            format!(
                "keys `binning_x`, `binning_y`: binning {}x{} of a {}x{} region leaves no pixel",
                p.binning.0, p.binning.1, roi.0, roi.1
            ),
        ));
    }
    let (bx, by) = (f64::from(p.binning.0), f64::from(p.binning.1));
    let mut out = *k;
    out[(0, 0)] /= bx;
    out[(1, 1)] /= by;
    out[(0, 2)] = (k[(0, 2)] - f64::from(p.offset.0) + 0.5) / bx - 0.5;
    out[(1, 2)] = (k[(1, 2)] - f64::from(p.offset.1) + 0.5) / by - 0.5;
    let note = format!(
        "the message's images: the {}x{} region at ({}, {}) of the {}x{} calibration, binned \
         {}x{}, {}x{} pixels",
        roi.0,
        roi.1,
        p.offset.0,
        p.offset.1,
        full.0,
        full.1,
        p.binning.0,
        p.binning.1,
        size.0,
        size.1
    );
    Ok((size, out, note))
}
