//! Camera intrinsics: chessboard corners ([`chessboard`]), Zhang's method and its refinement with a
//! chosen lens model ([`zhang`], [`model`]: the paper's division model by default, OpenCV's
//! radial-tangential models, the equidistant fisheye model), and the import of OpenCV calibrations
//! ([`opencv`]).

pub mod chessboard;
pub mod model;
pub mod opencv;
pub mod zhang;

pub use model::LensModel;

use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use serde_json::json;

use crate::error::{Error, Result};
use crate::image::read_image;
use crate::io;

/// Smallest accepted chessboard square side, metres (0.1 mm: a board printed smaller is not
/// detectable; a value below this is a unit mistake).
pub const MIN_SQUARE_M: f64 = 1e-4;

/// Largest accepted chessboard square side, metres (10 m).
pub const MAX_SQUARE_M: f64 = 10.0;

/// The result of calibrating from board photos.
#[derive(Debug, Clone)]
pub struct BoardCalibration {
    /// The calibration.
    pub result: zhang::IntrinsicCalibration,
    /// Images in which the board was not found, or whose board was left out of the fit as fitting
    /// badly ([`calibrate_views`]): one line each, naming the file.
    pub not_found: Vec<String>,
    /// Where the fit's RMS reprojection error is over [`POOR_FIT_RMS_PX`]: one sentence saying so
    /// and naming the views that fit worst (the calibration is still returned; the CLI prints it
    /// as a warning).
    pub poor_fit: Option<String>,
}

/// A view is left out of the fit where its largest corner error is over this many times the
/// lower quartile of the views' largest errors (and over [`OUTLIER_MIN_PX`]): a board cut off at
/// the frame's edge, or one whose corners were found wrongly, fits at 5-7 px where the others fit
/// at 0.4-0.6 px, and three such views among thirteen moved cy by 2 px with exit 0. The lower
/// quartile, not the median, so that the rule holds while up to three quarters of the views are
/// bad (with seven of thirteen the median was itself a bad view's and nothing was left out).
pub const OUTLIER_RATIO: f64 = 6.0;
/// The least largest corner error, pixels, of a view left out of the fit.
pub const OUTLIER_MIN_PX: f64 = 2.0;

/// An RMS reprojection error over this many pixels is reported as a poor fit
/// ([`BoardCalibration::poor_fit`]): sharp boards fit at 0.1-0.5 px (OpenCV's sample views at
/// 0.15-0.2); over 1 px the corners are blurred, cut off or found wrongly, the board's size or
/// flatness is off, or the lens is beyond the model.
pub const POOR_FIT_RMS_PX: f64 = 1.0;

/// How many of the worst-fitting views a poor-fit warning names.
const POOR_FIT_VIEWS_NAMED: usize = 3;

/// The boards found in a set of photos.
#[derive(Debug, Clone)]
pub struct BoardViews {
    /// The views in which the board was found, with its corners.
    pub views: Vec<zhang::BoardView>,
    /// Images in which the board was not found (one line each, naming the file).
    pub not_found: Vec<String>,
    /// The images' size (width, height), pixels.
    pub size: (u32, u32),
}

/// Finds a `cols x rows` board (inner corners, squares `square` metres, within [`MIN_SQUARE_M`] ..
/// [`MAX_SQUARE_M`]) in every image and calibrates with the lens `model`.
/// Views without the board are listed, not fatal, while three or more remain.
pub fn calibrate_from_boards(
    files: &[PathBuf],
    cols: usize,
    rows: usize,
    square: f64,
    model: LensModel,
) -> Result<BoardCalibration> {
    calibrate_views(find_boards(files, cols, rows, square)?, model)
}

/// Calibrates with the lens `model` from the boards `found`; views whose corners fit badly
/// (largest error over [`OUTLIER_RATIO`] times the views' lower quartile and over
/// [`OUTLIER_MIN_PX`]) are
/// left out and the rest fitted again, while three or more remain, each named in
/// [`BoardCalibration::not_found`].
pub fn calibrate_views(found: BoardViews, model: LensModel) -> Result<BoardCalibration> {
    let (w, h) = found.size;
    let mut result = zhang::calibrate_intrinsics(&found.views, w, h, model)?;
    let mut not_found = found.not_found;
    let mut largest: Vec<f64> = result.per_view.iter().map(|v| v.2).collect();
    largest.sort_by(f64::total_cmp);
    let quartile = largest.get(largest.len() / 4).copied().unwrap_or(0.0);
    let limit = (OUTLIER_RATIO * quartile).max(OUTLIER_MIN_PX);
    let bad: Vec<(String, f64)> = result
        .per_view
        .iter()
        .filter(|v| v.2 > limit)
        .map(|v| (v.0.clone(), v.2))
        .collect();
    if !bad.is_empty() && found.views.len() - bad.len() >= 3 {
        let kept: Vec<zhang::BoardView> = found
            .views
            .into_iter()
            .filter(|v| bad.iter().all(|b| b.0 != v.name))
            .collect();
        result = zhang::calibrate_intrinsics(&kept, w, h, model)?;
        not_found.extend(bad.iter().map(|(name, max)| {
            format!(
                "{name}: left out of the fit: its corners fit badly (largest error {max:.2} px, \
                 where a quarter of the views fit within {quartile:.2} px): a board cut off at \
                 the frame's edge, found wrongly, or beyond what the {model} model follows"
            )
        }));
    }
    let poor_fit = poor_fit(&result);
    Ok(BoardCalibration {
        result,
        not_found,
        poor_fit,
    })
}

/// The poor-fit sentence of [`BoardCalibration::poor_fit`], where the RMS is over
/// [`POOR_FIT_RMS_PX`].
fn poor_fit(result: &zhang::IntrinsicCalibration) -> Option<String> {
    if result.rms_px <= POOR_FIT_RMS_PX {
        return None;
    }
    let mut views: Vec<&(String, f64, f64)> = result.per_view.iter().collect();
    views.sort_by(|a, b| b.1.total_cmp(&a.1));
    let worst: Vec<String> = views
        .iter()
        .take(POOR_FIT_VIEWS_NAMED)
        .map(|v| format!("{} (rms {:.2} px)", v.0, v.1))
        .collect();
    let lens = if result.model == LensModel::Equidistant {
        "a lens beyond the model"
    } else {
        "a lens the model cannot follow (a fisheye: --model equidistant)"
    };
    Some(format!(
        "the corners fit the {} model poorly: RMS reprojection error {:.2} px, over {POOR_FIT_RMS_PX} \
         px (sharp boards fit within 0.5 px); worst views {}: check them for blur, a board cut off \
         or bent, or {lens}",
        result.model,
        result.rms_px,
        worst.join(", ")
    ))
}

/// Refuses images of more than one size, naming the first whose size most of the others do not
/// share.
fn check_one_size(sizes: &[(&PathBuf, (u32, u32))]) -> Result<()> {
    let count = |s: (u32, u32)| sizes.iter().filter(|(_, t)| *t == s).count();
    let Some(&(_, most)) = sizes.iter().max_by_key(|(_, s)| count(*s)) else {
        return Ok(());
    };
    match sizes.iter().find(|(_, s)| *s != most) {
        None => Ok(()),
        Some((f, (w, h))) => Err(Error::invalid(
            f.display().to_string(),
            format!(
                "is {w}x{h} but {} of the {} images are {}x{}: the views of one calibration come \
                 from one camera at one resolution",
                count(most),
                sizes.len(),
                most.0,
                most.1
            ),
        )),
    }
}

/// Finds a `cols x rows` board (inner corners, squares `square` metres, within [`MIN_SQUARE_M`] ..
/// [`MAX_SQUARE_M`]) in every image: the corners of each view found, and the images without it.
/// Fewer than three views found is an error naming the first miss.
pub fn find_boards(files: &[PathBuf], cols: usize, rows: usize, square: f64) -> Result<BoardViews> {
    if !(MIN_SQUARE_M..=MAX_SQUARE_M).contains(&square) {
        return Err(Error::setting(
            "square",
            format!(
                "square side must be a length between {MIN_SQUARE_M} and {MAX_SQUARE_M} metres, got {}",
                crate::geometry::camera::short_number(square)
            ),
        ));
    }
    if cols < 2 || rows < 2 {
        return Err(Error::setting(
            "board",
            format!("board {cols}x{rows}: need at least 2x2 inner corners"),
        ));
    }
    let mut views = Vec::new();
    let mut not_found = Vec::new();
    let mut larger = Vec::new();
    let mut size: Option<(u32, u32)> = None;
    // Every image's size: one of another size than the others is named once all are read (the
    // first need not be the odd one out).
    let mut sizes: Vec<(&PathBuf, (u32, u32))> = Vec::with_capacity(files.len());
    let mut pictures: std::collections::HashMap<u64, &PathBuf> = Default::default();
    for f in files {
        let img = read_image(f)?;
        if let Some(other) = pictures.insert(crate::image::picture_hash(&img), f) {
            return Err(crate::image::photo_given_twice(other, f));
        }
        sizes.push((f, (img.width, img.height)));
        match size {
            None => size = Some((img.width, img.height)),
            Some(s) if s != (img.width, img.height) => continue,
            _ => {}
        }
        let name = io::file_name_of(f);
        match chessboard::find_chessboard(&img, cols, rows) {
            Some(b) => {
                larger.push(b.larger);
                let square_at = |k: usize| {
                    Vector2::new((k % cols) as f64 * square, (k / cols) as f64 * square)
                };
                views.push(zhang::BoardView {
                    name,
                    board: (0..cols * rows).map(square_at).collect(),
                    pixels: b.points,
                });
            }
            None => not_found.push(format!(
                "{}: no {cols}x{rows} board found (the whole board must be visible, sharp and not too small)",
                f.display()
            )),
        }
    }
    check_one_size(&sizes)?;
    let (w, h) = size.ok_or_else(|| Error::invalid("images", "no images given"))?;
    // A board size one short along a side (8x6 for a 9x6 board) is found inside the real board in
    // every view, with a healthy RMS: refused where most views show the larger grid whole.
    if let Some(bigger) = mostly_larger(&larger, views.len()) {
        return Err(Error::invalid(
            "board",
            format!(
                "{} of {} views show a full {}x{} grid of corners around the {cols}x{rows} asked \
                 for: the board photographed is larger (at least {}x{}, perhaps more along either \
                 side); count its inner corners and give that",
                larger.iter().filter(|l| **l == Some(bigger)).count(),
                views.len(),
                bigger.0,
                bigger.1,
                bigger.0,
                bigger.1
            ),
        ));
    }
    if views.len() < 3 {
        return Err(Error::Degenerate(format!(
            "the board was found in {} of {} image(s); at least 3 are needed{}",
            views.len(),
            files.len(),
            not_found
                .first()
                .map(|n| format!(" (first miss: {n})"))
                .unwrap_or_default()
        )));
    }
    Ok(BoardViews {
        views,
        not_found,
        size: (w, h),
    })
}

/// The larger board size most views show whole around the one asked for, if more than half do.
fn mostly_larger(larger: &[Option<(usize, usize)>], views: usize) -> Option<(usize, usize)> {
    let mut counts: Vec<((usize, usize), usize)> = Vec::new();
    for l in larger.iter().flatten() {
        match counts.iter_mut().find(|(s, _)| s == l) {
            Some((_, n)) => *n += 1,
            None => counts.push((*l, 1)),
        }
    }
    counts
        .into_iter()
        .max_by_key(|(_, n)| *n)
        .filter(|(_, n)| 2 * n > views)
        .map(|(s, _)| s)
}

/// Writes the camera file of the contract with the quality figures beside it (unknown keys are
/// ignored by readers): `rms_reprojection_px`, `views` (name, RMS and largest error), `std` (the
/// standard deviation of every parameter by name: `fx, fy, cx, cy` and the model's coefficients,
/// `lambda` or `k1, k2, p1, p2, k3, ...`), and the images without a board.
pub fn write_calibrated_camera(
    path: &Path,
    cal: &BoardCalibration,
    board: (usize, usize, f64),
) -> Result<()> {
    let r = &cal.result;
    let mut v = io::camera_to_json(&r.camera);
    if let Some(o) = v.as_object_mut() {
        o.insert("rms_reprojection_px".into(), json!(r.rms_px));
        o.insert(
            "views".into(),
            json!(r
                .per_view
                .iter()
                .map(|(n, rms, max)| json!({"name": n, "rms_px": rms, "max_px": max}))
                .collect::<Vec<_>>()),
        );
        let std: serde_json::Map<String, serde_json::Value> = r
            .parameter_names()
            .into_iter()
            .zip(&r.std)
            .map(|(name, s)| (name.to_string(), json!(s)))
            .collect();
        o.insert("std".into(), serde_json::Value::Object(std));
        o.insert(
            "board".into(),
            json!({"inner_corners": [board.0, board.1], "square_m": board.2}),
        );
        o.insert("boards_not_found".into(), json!(cal.not_found));
        o.insert(
            "method".into(),
            json!(format!(
                "Zhang closed form + Levenberg-Marquardt, {}",
                r.model.description()
            )),
        );
    }
    io::write_atomic(path, &io::json_text(&v))
}
