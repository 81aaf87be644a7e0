//! Detection and calibration on image files: the `detect` and `calibrate --images` jobs.
//!
//! Calibration from images runs in two rounds: detection without a calibration ((rho, theta) votes
//! plus vanishing-point consensus; about the image vertical and, for a camera mounted rolled,
//! [`ROLLED_SEARCHES_DEG`] off it, each rolled search's lines also split by the side of the vertical
//! they lean to, the hypothesis that calibrates best kept), the solver, then detection
//! again with the vertical vanishing point each view's reading predicts from that first estimate
//! (pencil votes: tighter and more complete), and the solver once more.

use std::path::{Path, PathBuf};

use nalgebra::Matrix3;

use super::{predicted_vanishing_point, Detection, Detector};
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
/// is neither, a folder without images, and an entry of a folder named as an image that is none:
/// a foreign format (`.webp`, `.heic`...), a dangling symlink or another kind of file (a view would
/// be left out without a word).
pub fn expand_inputs(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let files = crate::correct::image_entries(p)?;
            // Every entry left is an image file: the others are named.
            if let Some((entry, why)) = files
                .iter()
                .find_map(|e| crate::correct::not_a_frame(e).map(|why| (e, why)))
            {
                return Err(Error::invalid(entry.display().to_string(), why));
            }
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
    let mut found = Vec::with_capacity(files.len());
    let mut missing = Vec::new();
    for f in files {
        let key = image_key(&crate::io::file_name_of(f));
        match readings.iter().find(|r| image_key(&r.image) == key) {
            Some(r) => found.push(r.reading),
            None => {
                // A near miss is named: a name that differs in case, or the stem alone.
                let stem = crate::io::file_stem_of(f);
                let near = readings
                    .iter()
                    .map(|r| image_key(&r.image))
                    .find(|k| k.to_lowercase() == key.to_lowercase() || *k == stem);
                missing.push(match near {
                    Some(k) => format!("{key} (it names {k}, which differs from the file's name)"),
                    None => key,
                });
            }
        }
    }
    if missing.is_empty() {
        return Ok(found);
    }
    let more = missing.len().saturating_sub(MISSING_READINGS_NAMED);
    let mut named = missing[..missing.len().min(MISSING_READINGS_NAMED)].join(", ");
    if more > 0 {
        named += &format!(" and {more} more");
    }
    let hint = if missing.iter().any(|m| m.contains("it names")) {
        ": names are matched exactly, extension included"
    } else {
        ""
    };
    Err(Error::invalid(
        csv.display().to_string(),
        format!(
            "has no reading for image{} {named}{hint}",
            if missing.len() == 1 { "" } else { "s" }
        ),
    ))
}

/// Images without a reading that [`readings_for`]'s error names (the rest are counted).
const MISSING_READINGS_NAMED: usize = 5;

/// Detects plumb lines in every file; with `r_ic` and readings, each view votes about its predicted
/// vertical vanishing point. `progress(done, total)` is called after each image. Two files holding
/// the same pixels (a copy with other metadata, or recoded losslessly, `jpegtran -progressive`) are
/// refused as one photo given twice: as two views it would weigh twice in a fit.
pub fn detect_files(
    detector: &mut Detector,
    files: &[PathBuf],
    readings: Option<&[Reading]>,
    r_ic: Option<&Matrix3<f64>>,
    progress: impl FnMut(usize, usize),
) -> Result<Vec<FileDetection>> {
    let search = match r_ic {
        Some(r) => Search::Exact(r),
        None => Search::Band,
    };
    let mut rounds = detect_files_with(detector, files, readings, &[search], progress)?;
    Ok(rounds.pop().unwrap_or_default())
}

/// How a round of detection searches each view.
#[derive(Debug, Clone, Copy)]
enum Search<'a> {
    /// The band about the image vertical (the detector's setting).
    Band,
    /// Widened to the directions toward the vanishing points a rough mounting (`--initial`)
    /// predicts ([`Detector::detect_roughly`]).
    Rough(&'a Matrix3<f64>),
    /// Every line held to the vanishing point a calibration predicts.
    Exact(&'a Matrix3<f64>),
    /// Widened to lines slanted this many degrees off the image vertical, toward a vanishing point
    /// at infinity (a camera mounted rolled about its optical axis, no mounting known yet).
    Rolled(f64),
}

/// [`detect_files`] with each of `searches`, every file read once: one list of detections per
/// search, in order.
fn detect_files_with(
    detector: &mut Detector,
    files: &[PathBuf],
    readings: Option<&[Reading]>,
    searches: &[Search<'_>],
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<Vec<FileDetection>>> {
    let mut out: Vec<Vec<FileDetection>> = searches
        .iter()
        .map(|_| Vec::with_capacity(files.len()))
        .collect();
    let mut pictures: std::collections::HashMap<u64, &PathBuf> = Default::default();
    for (i, path) in files.iter().enumerate() {
        let reading = readings.map(|r| r[i]);
        let image = read_image_with(
            path,
            &ReadOptions {
                max_pixels: detector.options().max_pixels,
                expected_size: Some((detector.camera().width, detector.camera().height)),
            },
        )?;
        if let Some(other) = pictures.insert(crate::image::picture_hash(&image), path) {
            return Err(crate::image::photo_given_twice(other, path));
        }
        for (search, found) in searches.iter().zip(&mut out) {
            let vp = |r: &Matrix3<f64>| match reading {
                Some(reading) => {
                    predicted_vanishing_point(detector.camera(), r, &reading).map(Some)
                }
                None => Ok(None),
            };
            let detection = match *search {
                Search::Rough(r) => match vp(r)? {
                    Some(v) => detector.detect_roughly(&image, v),
                    None => detector.detect(&image, None),
                },
                Search::Exact(r) => {
                    let v = vp(r)?;
                    detector.detect(&image, v)
                }
                Search::Rolled(deg) => {
                    let a = deg.to_radians();
                    detector.detect_roughly(&image, nalgebra::Vector3::new(a.sin(), a.cos(), 0.0))
                }
                Search::Band => detector.detect(&image, None),
            }
            .map_err(|e| Error::invalid(path.display().to_string(), e.to_string()))?;
            found.push(FileDetection {
                path: path.clone(),
                name: crate::io::file_name_of(path),
                reading,
                detection,
            });
        }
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
    /// Where the first round found the lines it went on with, when not about the image vertical
    /// nor a starting mounting: the slant searched, degrees ([`ROLLED_SEARCHES_DEG`]; a camera
    /// mounted rolled about its optical axis).
    pub first_round_rolled_deg: Option<f64>,
}

/// Where the first round looks besides the band about the image vertical when no starting mounting
/// is given, degrees off the vertical: toward lines slanted 30° (the band widens to 45°) and 60°
/// (the transposed frame, 45° about the horizontal), which cover a camera mounted rolled by any
/// angle about its optical axis (portrait included). The search whose lines calibrate with the
/// smallest residual wins ([`ROLLED_SIGMA_RATIO`]): a camera's plumb lines fit one mounting to a
/// few hundredths of a pixel on rendered views, while a building's horizontals (what a search about
/// the wrong direction finds) leave two mountings a half-turn apart (degenerate) or fit with
/// residuals of a pixel or more.
pub const ROLLED_SEARCHES_DEG: [f64; 2] = [30.0, 60.0];
/// A rolled search replaces the band about the vertical only where its residual is under this
/// share of the band's: an upright camera's lines fit about equally from both (0.031 / 0.030 px
/// on rendered views rolled 25°), a rolled camera's band catches a few lines or a building's
/// horizontals (1.7 px against 0.031 at 70°, 0.68 against 0.030 at 120°).
pub const ROLLED_SIGMA_RATIO: f64 = 0.5;

/// A rolled search is calibrated only where it found at least this many times the lines the band
/// about the vertical found: a rolled camera's band finds none, a few or a building's horizontals
/// (0, 10 and 119 lines against the winning rolled search's 315, 352 and 355 on rendered views
/// rolled 45°, 120° and 70°), while an upright camera's rolled searches find the band's own lines
/// again (390 and 390), whose one-sided halves could fit a wrong mounting closely: the demo's views
/// at half size, whose 93 lines the band left two mountings a half-turn apart, were calibrated 42°
/// off the truth from one side of the rolled search's same 93, with a residual of 0.18 px.
pub const ROLLED_MIN_LINE_GAIN: f64 = 1.5;

/// A one-sided hypothesis of a rolled search (its lines slanted one way off the image vertical)
/// is calibrated only where it keeps at least this share of the search's lines: a camera rolled
/// about 45° has its plumb lines on one side and a building's horizontals, as many, on the other
/// (both families together leave two mountings a half-turn apart), while a side holding a few
/// stray lines could fit some mounting closely by chance.
pub const ROLLED_SIDE_MIN_SHARE: f64 = 0.3;

/// What a search's lines offer the solver: all of them and, for a rolled search, each side of the
/// image vertical alone (lines leaning right, lines leaning left; an upright line belongs to both)
/// where it keeps [`ROLLED_SIDE_MIN_SHARE`] of the lines.
fn hypotheses<'a>(
    obs: Vec<ImageObservation>,
    search: Search<'a>,
) -> Vec<(Vec<ImageObservation>, Search<'a>)> {
    let mut out = Vec::with_capacity(3);
    if let Search::Rolled(_) = search {
        let total: usize = obs.iter().map(|o| o.lines.len()).sum();
        for sign in [1.0, -1.0] {
            let side: Vec<ImageObservation> = obs
                .iter()
                .map(|o| ImageObservation {
                    lines: o
                        .lines
                        .iter()
                        .filter(|l| sign * (l[2] - l[0]) * (l[3] - l[1]) >= 0.0)
                        .copied()
                        .collect(),
                    ..o.clone()
                })
                .collect();
            let kept: usize = side.iter().map(|o| o.lines.len()).sum();
            if kept < total && kept as f64 >= ROLLED_SIDE_MIN_SHARE * total as f64 {
                out.push((side, search));
            }
        }
    }
    out.insert(0, (obs, search));
    out
}

/// Detects, calibrates, re-detects with the predicted vanishing points and calibrates again. The
/// first round searches about a starting mounting (`solver.initial`) where one is given, otherwise
/// about the image vertical and [`ROLLED_SEARCHES_DEG`] off it, each image read once, and goes on
/// with the search that calibrates best (a rolled one only where it finds
/// [`ROLLED_MIN_LINE_GAIN`] times the band's lines).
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
    let searches: Vec<Search<'_>> = match solver.initial.as_ref() {
        Some(r) => vec![Search::Rough(r)],
        None => std::iter::once(Search::Band)
            .chain(ROLLED_SEARCHES_DEG.map(Search::Rolled))
            .collect(),
    };
    let rounds = detect_files_with(detector, files, Some(readings), &searches, |d, t| {
        progress("detecting", d, t)
    })?;
    // The band about the vertical (or the starting mounting's) stands unless a rolled search
    // calibrates clearly better; of the rolled ones, the best.
    let mut best: Option<(Calibration, Vec<ImageObservation>, Search<'_>)> = None;
    let mut first_error: Option<(usize, Error)> = None;
    let lines_of = |obs: &[ImageObservation]| obs.iter().map(|o| o.lines.len()).sum::<usize>();
    let mut band_lines: Option<usize> = None;
    for (detections, search) in rounds.iter().zip(searches) {
        let obs = observations(detections)?;
        match search {
            Search::Rolled(_) => {
                let gain = ROLLED_MIN_LINE_GAIN * band_lines.unwrap_or(0) as f64;
                if (lines_of(&obs) as f64) < gain {
                    continue;
                }
            }
            _ => band_lines = Some(lines_of(&obs)),
        }
        for (obs, search) in hypotheses(obs, search) {
            if obs.iter().all(|o| o.lines.is_empty()) {
                continue;
            }
            match calibrate(detector.camera(), &obs, solver) {
                Ok(c) => {
                    let better = match &best {
                        None => true,
                        Some((b, _, Search::Rolled(_))) => c.sigma_px < b.sigma_px,
                        Some((b, _, _)) => c.sigma_px < ROLLED_SIGMA_RATIO * b.sigma_px,
                    };
                    if better {
                        best = Some((c, obs, search));
                    }
                }
                Err(e) => {
                    // The error of the hypothesis with the most lines: "only 4 plumb lines" from
                    // the band about the vertical said nothing of a rolled camera's 160.
                    let lines = lines_of(&obs);
                    if first_error.as_ref().is_none_or(|(n, _)| lines > *n) {
                        first_error = Some((lines, e));
                    }
                }
            }
        }
    }
    let Some((first_cal, first_obs, search)) = best else {
        return Err(first_error.map(|(_, e)| e).unwrap_or_else(|| {
            Error::Degenerate(
                "no plumb lines were found in any image; photograph scenes with long vertical \
                 edges (buildings, door frames) or lower the minimum line length"
                    .into(),
            )
        }));
    };
    let first_round_rolled_deg = match search {
        Search::Rolled(deg) => Some(deg),
        _ => None,
    };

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
        first_round_rolled_deg,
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
