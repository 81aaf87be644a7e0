//! Detection and calibration on image files: the `detect` and `calibrate --images` jobs.
//!
//! Calibration from images runs in two rounds: detection without a calibration ((rho, theta) votes
//! plus vanishing-point consensus), the solver, then detection again with the vertical vanishing point
//! each view's reading predicts from that first estimate (pencil votes: tighter and more complete),
//! and the solver once more.

use std::path::{Path, PathBuf};

use nalgebra::Matrix3;

use super::{predicted_vanishing_point, Detection, Detector};
use crate::correct::image_files;
use crate::error::{Error, Result};
use crate::geometry::Reading;
use crate::image::{read_image_with, ReadOptions};
use crate::io::{image_key, ReadingRow};
use crate::solve::{calibrate, Calibration, ImageObservation, SolverOptions};

/// One image's detection.
#[derive(Debug, Clone)]
pub struct FileDetection {
    /// The file.
    pub path: PathBuf,
    /// Its file name (the readings' key).
    pub name: String,
    /// Its reading, when a readings file was given.
    pub reading: Option<Reading>,
    /// What was found.
    pub detection: Detection,
}

/// Expands folders into their image files (sorted); files are kept as given. Errors name a path that
/// is neither, or a folder without images.
pub fn expand_inputs(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let files = image_files(p)?;
            if files.is_empty() {
                return Err(Error::invalid(
                    p.display().to_string(),
                    "folder holds no images",
                ));
            }
            out.extend(files);
        } else if p.is_file() {
            out.push(p.clone());
        } else if let Ok(m) = std::fs::metadata(p) {
            return Err(Error::invalid(
                p.display().to_string(),
                format!(
                    "is not a regular file or folder ({}); images are read from files",
                    crate::io::file_kind(&m)
                ),
            ));
        } else {
            return Err(Error::io(
                p,
                std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
            ));
        }
    }
    if out.is_empty() {
        return Err(Error::invalid("images", "no images given"));
    }
    Ok(out)
}

/// The reading of every file; an error names the first file the readings file lacks.
pub fn readings_for(
    files: &[PathBuf],
    readings: &[ReadingRow],
    csv: &Path,
) -> Result<Vec<Reading>> {
    files
        .iter()
        .map(|f| {
            let key = image_key(&crate::io::file_name_of(f));
            readings
                .iter()
                .find(|r| image_key(&r.image) == key)
                .map(|r| r.reading)
                .ok_or_else(|| {
                    Error::invalid(
                        csv.display().to_string(),
                        format!("has no reading for image {}", crate::io::file_name_of(f)),
                    )
                })
        })
        .collect()
}

/// Detects plumb lines in every file; with `r_ic` and readings, each view votes about its predicted
/// vertical vanishing point. `progress(done, total)` is called after each image.
pub fn detect_files(
    detector: &mut Detector,
    files: &[PathBuf],
    readings: Option<&[Reading]>,
    r_ic: Option<&Matrix3<f64>>,
    progress: impl FnMut(usize, usize),
) -> Result<Vec<FileDetection>> {
    detect_files_with(detector, files, readings, r_ic.map(|r| (r, true)), progress)
}

/// [`detect_files`] with the mounting `(R_ic, exact)`: an exact one (a calibration) holds every
/// line to its predicted vanishing point, a rough one (`--initial`) only widens the band searched
/// ([`Detector::detect_roughly`]).
fn detect_files_with(
    detector: &mut Detector,
    files: &[PathBuf],
    readings: Option<&[Reading]>,
    mounting: Option<(&Matrix3<f64>, bool)>,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<FileDetection>> {
    let mut out = Vec::with_capacity(files.len());
    for (i, path) in files.iter().enumerate() {
        let reading = readings.map(|r| r[i]);
        let image = read_image_with(
            path,
            &ReadOptions {
                max_pixels: detector.options().max_pixels,
                expected_size: Some((detector.camera().width, detector.camera().height)),
            },
        )?;
        let predicted = match (mounting, reading) {
            (Some((r, exact)), Some(reading)) => Some((
                predicted_vanishing_point(detector.camera(), r, &reading)?,
                exact,
            )),
            _ => None,
        };
        let detection = match predicted {
            Some((v, false)) => detector.detect_roughly(&image, v),
            Some((v, true)) => detector.detect(&image, Some(v)),
            None => detector.detect(&image, None),
        }
        .map_err(|e| Error::invalid(path.display().to_string(), e.to_string()))?;
        out.push(FileDetection {
            path: path.clone(),
            name: crate::io::file_name_of(path),
            reading,
            detection,
        });
        progress(i + 1, files.len());
    }
    Ok(out)
}

/// Observations (what the solver reads) from detections that all have readings.
pub fn observations(detections: &[FileDetection]) -> Result<Vec<ImageObservation>> {
    detections
        .iter()
        .map(|d| {
            Ok(ImageObservation {
                name: d.name.clone(),
                reading: d
                    .reading
                    .ok_or_else(|| Error::invalid(d.name.clone(), "has no inclinometer reading"))?,
                lines: d.detection.plumb_lines(),
            })
        })
        .collect()
}

/// The result of calibrating from images.
#[derive(Debug, Clone)]
pub struct ImageCalibration {
    /// The calibration (second round).
    pub calibration: Calibration,
    /// The observations it used.
    pub observations: Vec<ImageObservation>,
    /// The second round's detections.
    pub detections: Vec<FileDetection>,
    /// Plumb lines found per image in the first round (no calibration yet).
    pub first_round_lines: Vec<usize>,
}

/// Detects, calibrates, re-detects with the predicted vanishing points and calibrates again.
pub fn calibrate_from_images(
    detector: &mut Detector,
    files: &[PathBuf],
    readings: &[Reading],
    solver: &SolverOptions,
    mut progress: impl FnMut(&str, usize, usize),
) -> Result<ImageCalibration> {
    // A starting mounting (`--initial`) predicts each view's vanishing point roughly: the first
    // round searches the band about it (a camera mounted rolled by 30° has no plumb lines in the
    // default band about the image vertical).
    let first = detect_files_with(
        detector,
        files,
        Some(readings),
        solver.initial.as_ref().map(|r| (r, false)),
        |d, t| progress("detecting", d, t),
    )?;
    let first_obs = observations(&first)?;
    if first_obs.iter().all(|o| o.lines.is_empty()) {
        return Err(Error::Degenerate(
            "no plumb lines were found in any image; photograph scenes with long vertical edges \
             (buildings, door frames) or lower the minimum line length (a camera mounted rolled by \
             more than 20° about its optical axis needs --initial with a rough mounting)"
                .into(),
        ));
    }
    let first_cal = calibrate(detector.camera(), &first_obs, solver)?;
    let second = detect_files(
        detector,
        files,
        Some(readings),
        Some(&first_cal.r_ic),
        |d, t| progress("refining", d, t),
    )?;
    let second_obs = observations(&second)?;
    let calibration = calibrate(
        detector.camera(),
        &second_obs,
        &SolverOptions {
            initial: Some(first_cal.r_ic),
            ..solver.clone()
        },
    )?;
    Ok(ImageCalibration {
        calibration,
        observations: second_obs,
        detections: second,
        first_round_lines: first_obs.iter().map(|o| o.lines.len()).collect(),
    })
}

/// The observations file of the contract for detections; images without a reading get `null`
/// angles (a calibration from that file will name them). Rejected lines are listed apart, under
/// `"rejected_lines"`, for people looking at the file.
pub fn detections_to_json(detections: &[FileDetection]) -> serde_json::Value {
    serde_json::json!({
        "images": detections.iter().map(|d| serde_json::json!({
            "name": d.name,
            "theta_deg": d.reading.map(|r| r.theta_deg),
            "phi_deg": d.reading.map(|r| r.phi_deg),
            "lines": d.detection.plumb_lines(),
            "rejected_lines": d.detection.lines.iter().filter(|l| !l.plumb).map(|l| l.raw).collect::<Vec<_>>(),
        })).collect::<Vec<_>>()
    })
}

/// Writes [`detections_to_json`] atomically.
pub fn write_detections(path: &Path, detections: &[FileDetection]) -> Result<()> {
    crate::io::write_atomic(path, &crate::io::json_text(&detections_to_json(detections)))
}
